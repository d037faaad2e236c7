//! The transport faults without I/O: for each frame the emulator sends, decides whether it is
//! lost, delayed (until when) or altered (CRC, alive counter), from the plan, the current Sync
//! cycle and a seeded generator, so that every decision is reproducible and unit-testable.

use std::time::{Duration, Instant};

use can_protocol::codec::{decode_unchecked, Message};
use can_protocol::e2e::{self, ALIVE_MODULUS};
use can_protocol::{CanFrame, FrameKind, MessageKind};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use serde::Serialize;

use super::plan::FaultPlan;

/// What the injector did, per fault (printed with the emulator's exit counters).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct FaultStats {
    /// Frames lost at random (single losses).
    pub lost_random: u64,
    /// Frames lost in bursts.
    pub lost_burst: u64,
    /// Bursts started.
    pub bursts: u64,
    /// Frames not sent because of a silence window.
    pub silenced: u64,
    /// Frames sent late on purpose.
    pub delayed: u64,
    /// Frames sent with a wrong CRC.
    pub crc_corrupted: u64,
    /// Frames sent with the previous frame's alive counter.
    pub alive_repeated: u64,
    /// Alive-counter jumps.
    pub alive_skipped: u64,
    /// Foreign frames (another node's identifier) sent.
    pub foreign_sent: u64,
    /// Of the frames lost or silenced, those that were ValveFeedback (the bench's measurement:
    /// what its count of feedback that never came is compared with).
    pub feedback_dropped: u64,
}

/// The fate of one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Send it now (possibly altered).
    Send(CanFrame),
    /// Send it at `at`, not before (frames keep their order: `at` never decreases).
    Delay { frame: CanFrame, at: Instant },
    /// Do not send it.
    Drop,
}

/// Decides the fate of the emulator's frames.
#[derive(Debug)]
pub struct FaultInjector {
    plan: FaultPlan,
    rng: ChaCha8Rng,
    cycle: u64,
    burst_left: u32,
    /// Added to each kind's alive counter (skips add, repeats subtract), mod 16.
    alive_offset: [u8; MessageKind::COUNT],
    /// The alive counter last sent per kind.
    last_alive: [Option<u8>; MessageKind::COUNT],
    /// Release time of the last delayed frame (order keeping).
    last_release: Option<Instant>,
    stats: FaultStats,
}

/// Rewrites the alive counter of a protected frame of `kind`, with a fresh CRC.
fn with_alive(frame: &CanFrame, kind: MessageKind, alive: u8) -> CanFrame {
    let mut payload = [0u8; 8];
    let n = frame.len().min(8);
    payload[..n].copy_from_slice(&frame.data()[..n]);
    if n >= 2 {
        e2e::protect(kind.spec().data_id, alive, &mut payload[..n]);
    }
    CanFrame::new_data(frame.id(), &payload[..n]).unwrap_or(*frame)
}

impl FaultInjector {
    pub fn new(plan: FaultPlan) -> Self {
        Self {
            plan,
            rng: ChaCha8Rng::seed_from_u64(plan.seed),
            cycle: 0,
            burst_left: 0,
            alive_offset: [0; MessageKind::COUNT],
            last_alive: [None; MessageKind::COUNT],
            last_release: None,
            stats: FaultStats::default(),
        }
    }

    pub fn plan(&self) -> &FaultPlan {
        &self.plan
    }

    pub fn stats(&self) -> FaultStats {
        self.stats
    }

    /// The Sync cycle windows are judged against.
    pub fn cycle(&self) -> u64 {
        self.cycle
    }

    pub fn set_cycle(&mut self, cycle: u64) {
        self.cycle = cycle;
    }

    /// Looks at a received frame: a valid Sync sets the current cycle.
    pub fn observe_received(&mut self, frame: &CanFrame) {
        if frame.id() == can_protocol::CanId::Standard(can_protocol::spec::SYNC.id) {
            if let Ok((Message::Sync(s), _)) = decode_unchecked(frame) {
                self.cycle = u64::from(s.cycle);
            }
        }
    }

    fn chance(&mut self, p: f64) -> bool {
        // p was validated into [0, 1]; 0 and 1 draw nothing, so a plan's other faults do not
        // shift the generator by being present with rate 1
        if p <= 0.0 {
            false
        } else if p >= 1.0 {
            true
        } else {
            self.rng.random_bool(p)
        }
    }

    /// The foreign frame to send after `frame` (which was not dropped), if the plan says so.
    pub fn foreign_after(&mut self, frame: &CanFrame) -> Option<CanFrame> {
        let f = self.plan.foreign?;
        let kind = match frame.kind() {
            FrameKind::Data => MessageKind::from_id(frame.id()),
            _ => None,
        };
        if !(f.target.hits(kind) && f.window().contains(self.cycle) && self.chance(f.rate)) {
            return None;
        }
        // validated: a standard identifier the DBC does not use
        let id = can_protocol::CanId::standard(f.id).ok()?;
        let low = self.cycle as u8;
        let frame = CanFrame::new_data(id, &[0xF0, low, 0x55, 0xAA]).ok()?;
        self.stats.foreign_sent += 1;
        Some(frame)
    }

    /// The fate of `frame`, sent at `now`.
    pub fn on_send(&mut self, frame: &CanFrame, now: Instant) -> Verdict {
        let kind = match frame.kind() {
            FrameKind::Data => MessageKind::from_id(frame.id()),
            _ => None,
        };
        let verdict = self.decide(frame, kind, now);
        if verdict == Verdict::Drop && kind == Some(MessageKind::ValveFeedback) {
            self.stats.feedback_dropped += 1;
        }
        verdict
    }

    /// [`Self::on_send`]'s decision.
    fn decide(&mut self, frame: &CanFrame, kind: Option<MessageKind>, now: Instant) -> Verdict {
        let cycle = self.cycle;
        let plan = self.plan;

        if let Some(s) = plan.silence {
            if s.target.hits(kind) && s.window().contains(cycle) {
                self.stats.silenced += 1;
                return Verdict::Drop;
            }
        }
        if let Some(l) = plan.loss {
            if l.target.hits(kind) && l.window().contains(cycle) {
                if self.burst_left > 0 {
                    self.burst_left -= 1;
                    self.stats.lost_burst += 1;
                    return Verdict::Drop;
                }
                if self.chance(l.burst_rate) {
                    self.burst_left = l.burst_frames - 1;
                    self.stats.bursts += 1;
                    self.stats.lost_burst += 1;
                    return Verdict::Drop;
                }
                if self.chance(l.rate) {
                    self.stats.lost_random += 1;
                    return Verdict::Drop;
                }
            }
        }

        let mut out = *frame;
        if let Some(k) = kind.filter(|_| frame.len() >= 2) {
            let i = k as usize;
            let mut offset = self.alive_offset[i];
            let mut repeated = false;
            if let Some(r) = plan.repeat_alive {
                if r.target.hits(kind)
                    && r.window().contains(cycle)
                    && self.last_alive[i].is_some()
                    && self.chance(r.rate)
                {
                    // this frame takes the previous frame's counter; the ones after continue
                    // from there, so the receiver sees exactly one repeat
                    offset = (offset + ALIVE_MODULUS - 1) % ALIVE_MODULUS;
                    repeated = true;
                    self.stats.alive_repeated += 1;
                }
            }
            if let Some(s) = plan.skip_alive {
                if !repeated
                    && s.target.hits(kind)
                    && s.window().contains(cycle)
                    && self.chance(s.rate)
                {
                    offset = (offset + s.skip) % ALIVE_MODULUS;
                    self.stats.alive_skipped += 1;
                }
            }
            self.alive_offset[i] = offset;
            let alive = (e2e::alive_of(frame.data()) + offset) % ALIVE_MODULUS;
            if offset != 0 {
                out = with_alive(frame, k, alive);
            }
            self.last_alive[i] = Some(alive);
        }
        if let Some(c) = plan.corrupt_crc {
            if c.target.hits(kind)
                && c.window().contains(cycle)
                && !out.is_empty()
                && self.chance(c.rate)
            {
                let mut payload = [0u8; 64];
                let n = out.len().min(64);
                payload[..n].copy_from_slice(&out.data()[..n]);
                // any non-zero xor makes the CRC8 wrong
                payload[0] ^= 0xA5;
                if let Ok(f) = CanFrame::new_data(out.id(), &payload[..n]) {
                    out = f;
                    self.stats.crc_corrupted += 1;
                }
            }
        }

        let mut release = None;
        if let Some(d) = plan.delay {
            if d.target.hits(kind) && d.window().contains(cycle) {
                let jitter_us = if d.jitter_us > 0 {
                    self.rng.random_range(0..d.jitter_us)
                } else {
                    0
                };
                release = Some(now + Duration::from_micros(d.delay_us + jitter_us));
                self.stats.delayed += 1;
            }
        }
        // a frame behind a delayed one waits for it: CAN keeps the order of one sender
        if let Some(last) = self.last_release.filter(|&t| t > now) {
            release = Some(release.map_or(last, |r| r.max(last)));
        }
        match release {
            Some(at) => {
                self.last_release = Some(at);
                Verdict::Delay { frame: out, at }
            }
            None => Verdict::Send(out),
        }
    }
}
