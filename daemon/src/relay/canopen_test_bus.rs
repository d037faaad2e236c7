//! A CANopen run profile and the plant emulator's CANopen devices (`CanopenBus`: a module, or a
//! valve per spool) on one lossless virtual-clock bus, for the profiles' tests (CiA 408, CiA 401).

use std::path::Path;

use can_protocol::profile::DeviceProfile as Scaling;
use can_protocol::CanFrame;
use controllers::{Controller, ControllerKind};
use plant_emulator::canopen_bus::CanopenBus;
use plant_emulator::canopen_valve::CanopenValve;
use plant_emulator::emulator::EmulatorConfig;
use reference::{Case, Reference, DEFAULT_CORNER_WIDTH_S};
use timing::RunTiming;

use super::profile::{Axes, CycleFeedback, DeviceError, DeviceEvent, DeviceProfile, DeviceRx};
use crate::canopen_link::{from_can, to_can};

pub const MS: u64 = 1_000_000;

/// The profile and the emulated valve on one lossless bus with no transit time.
pub struct Bus<P: DeviceProfile> {
    pub now: u64,
    pub p: P,
    pub nodes: CanopenBus,
    pub events: Vec<DeviceEvent>,
    pub rx: Vec<DeviceRx>,
    /// Every frame the profile put on the bus: (time, COB-ID).
    pub sent: Vec<(u64, u16)>,
}

impl<P: DeviceProfile> Bus<P> {
    /// The emulator configured by `device` (its `[device]` tables) with `faults` (its
    /// `[faults]` lines), and `p`.
    pub fn new(device: &str, faults: &str, p: P) -> Self {
        let text = format!(
            "{device}\n{}",
            if faults.is_empty() {
                String::new()
            } else {
                format!("[faults]\n{faults}\n")
            }
        );
        let cfg = EmulatorConfig::parse(&text, Path::new("plant.toml")).unwrap();
        let mut nodes = CanopenBus::new(&cfg).unwrap();
        nodes.power_on(0);
        while nodes.poll_transmit().is_some() {}
        Self {
            now: 0,
            p,
            nodes,
            events: vec![],
            rx: vec![],
            sent: vec![],
        }
    }

    /// The first node (the one device of a one-node bus).
    pub fn valve(&self) -> &CanopenValve {
        self.nodes.first()
    }

    /// Delivers frames both ways until the bus is quiet.
    pub fn exchange(&mut self) {
        loop {
            let mut moved = false;
            while let Some(f) = self.p.poll_transmit() {
                moved = true;
                self.send(&f);
            }
            while let Some(f) = self.nodes.poll_transmit() {
                moved = true;
                let rx = self.p.on_frame(self.now, &to_can(&f));
                self.rx.push(rx);
            }
            while let Some(e) = self.p.poll_event() {
                self.events.push(e);
            }
            if !moved {
                return;
            }
        }
    }

    pub fn send(&mut self, f: &CanFrame) {
        if let Some(f) = from_can(f) {
            self.sent.push((self.now, f.cob_id()));
            self.nodes.handle_frame(self.now, &f);
        }
    }

    /// Runs both sides' timers up to `t`.
    pub fn advance(&mut self, t: u64) {
        loop {
            let next = [self.p.poll_timeout(), self.nodes.poll_timeout()]
                .into_iter()
                .flatten()
                .min()
                .filter(|&n| n <= t);
            let Some(n) = next else { break };
            self.now = self.now.max(n);
            if self.p.poll_timeout().is_some_and(|d| d <= self.now) {
                self.p.on_timeout(self.now);
            }
            self.nodes.handle_timeout(self.now);
            self.exchange();
        }
        self.now = self.now.max(t);
    }

    /// Bring-up at `rate_hz`; its result.
    pub fn bring_up(&mut self, rate_hz: f64) -> Result<(), DeviceError> {
        self.p
            .begin_bring_up(self.now, &RunTiming::new(rate_hz).unwrap());
        for _ in 0..10_000 {
            self.exchange();
            if let Some(r) = self.p.poll_bring_up() {
                return r;
            }
            self.advance(self.now + MS);
        }
        panic!("bring-up never finished");
    }

    pub fn notes(&self) -> Vec<&str> {
        self.events
            .iter()
            .filter_map(|e| match e {
                DeviceEvent::Note(t) => Some(t.as_str()),
                _ => None,
            })
            .collect()
    }

    /// One cycle at `t`: SYNC, the TPDO's feedback, the command from `u(feedback)`.
    pub fn cycle(&mut self, k: u64, t: u64, u: impl FnOnce(Option<CycleFeedback>) -> f64) {
        self.cycle_axes(k, t, |fb| Axes::one(u(fb)));
    }

    /// As [`Self::cycle`], with one command per axis.
    pub fn cycle_axes(
        &mut self,
        k: u64,
        t: u64,
        u: impl FnOnce(Option<CycleFeedback>) -> Axes<f64>,
    ) {
        self.advance(t);
        let sync = self.p.trigger(k);
        self.send(&sync.as_slice()[0]);
        let i = self.rx.len();
        self.exchange();
        let fb = self.rx[i..].iter().find_map(|r| match r {
            DeviceRx::Periodic { feedback, .. } => *feedback,
            _ => None,
        });
        let v = u(fb);
        self.advance(t + MS / 2);
        let cmd = self.p.command(k, true, &v).unwrap();
        for f in cmd.as_slice() {
            self.send(f);
        }
        self.exchange();
    }
}

/// Each axis of `bus` (brought up at 1 kHz first) driven for `cycles` cycles by its own controller on
/// its own case (`axes`, slot order), through the profile and the emulated device(s) with
/// `device`'s quantisation; every axis's positions and pilots equal `sim --profile` of that
/// axis alone, bit for bit, and no device event but notes. Returns each axis's positions.
pub fn axes_equal_their_offline_simulations<P: DeviceProfile>(
    bus: &mut Bus<P>,
    device: Scaling,
    axes: &[(ControllerKind, Case)],
    cycles: u64,
) -> Vec<Vec<f64>> {
    let run = RunTiming::new(1000.0).unwrap();
    let actuator = sim::profile_actuator(&device).unwrap();
    let mut ctrls: Vec<_> = axes
        .iter()
        .map(|(kind, _)| {
            let mut c = controllers::build(
                *kind,
                &valve_model::ValveParams::TABLE_2,
                &actuator,
                &run,
                1.0,
            )
            .unwrap();
            c.reset();
            c
        })
        .collect();
    let refs: Vec<Reference> = axes
        .iter()
        .map(|(_, case)| Reference::with_corner_width(*case, DEFAULT_CORNER_WIDTH_S).unwrap())
        .collect();
    let t0 = bus.now + MS;
    let (mut ys, mut us) = (vec![vec![]; axes.len()], vec![vec![]; axes.len()]);
    for k in 0..cycles {
        bus.cycle_axes(k, t0 + k * MS, |fb| {
            let fb = fb.expect("the cycle's feedback");
            assert_eq!(fb.cycle, k);
            assert_eq!(fb.positions_m.len(), axes.len());
            let u: Vec<f64> = ctrls
                .iter_mut()
                .zip(&refs)
                .enumerate()
                .map(|(a, (c, r))| {
                    let y = fb.positions_m.as_slice()[a];
                    let u = c.step(y, &r.sample(run.t_s(k)));
                    ys[a].push(y);
                    us[a].push(u);
                    u
                })
                .collect();
            Axes::from_slice(&u).unwrap()
        });
    }
    assert!(bus.events.iter().all(|e| matches!(e, DeviceEvent::Note(_))));
    for (a, (kind, case)) in axes.iter().enumerate() {
        let cfg = sim::SimConfig {
            case: *case,
            controller: *kind,
            rate_hz: 1000.0,
            delay_periods: 1.0,
            duration_s: Some(cycles as f64 / 1000.0),
            device,
            ..sim::SimConfig::default()
        };
        let out = sim::run(&cfg, 1).unwrap();
        assert_eq!(out.trace.len(), ys[a].len());
        for (k, s) in out.trace.iter().enumerate() {
            assert_eq!(
                s.position_m.to_bits(),
                ys[a][k].to_bits(),
                "axis {a}: y({k})"
            );
            assert_eq!(s.pilot_v.to_bits(), us[a][k].to_bits(), "axis {a}: u({k})");
        }
        assert!(ys[a].iter().any(|y| y.abs() > 2e-4), "axis {a} followed");
    }
    ys
}
