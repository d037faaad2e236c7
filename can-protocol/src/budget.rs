//! Bus-load budget of each profile's frame set (spoolbench, CiA 408, CiA 401): bits per frame
//! with worst-case bit stuffing, the load a control rate puts on a bitrate, the highest rate
//! within a load limit, and the check that refuses a planned load above 50 % on a real bus (and
//! only warns on vcan / UDP).
//!
//! Bits per classic frame including the 3-bit inter-frame space, worst-case stuffing:
//! 55 + 10 n for 11-bit identifiers and 80 + 10 n for 29-bit ones (n data bytes): Eq. (1) of
//! Davis et al., "Controller Area Network (CAN) schedulability analysis", Real-Time Systems 35
//! (2007), g + 8n + 13 + floor((g + 8n - 1) / 4) with g = 34 or 54.

use crate::frame::{CanFrame, FrameKind, CLASSIC_MAX_LEN};
use crate::profile::Profile;
use crate::spec;
use thiserror::Error;

/// The planned load a real bus may carry without `--force`: 50 %, the usual margin that keeps
/// worst-case queueing latency of the lowest-priority frame well below one control period.
pub const MAX_PLANNED_LOAD: f64 = 0.5;

/// Default heartbeat (ValveStatus) rate, Hz: the DBC's `GenMsgCycleTime` of 100 ms.
pub const DEFAULT_HEARTBEAT_HZ: f64 = 1000.0 / spec::VALVE_STATUS.cycle_time_ms as f64;

/// Worst-case bits of a classic frame with `data_len` bytes, inter-frame space included.
pub fn frame_bits(extended_id: bool, data_len: usize) -> u32 {
    let n = data_len.min(CLASSIC_MAX_LEN) as u32;
    if extended_id {
        80 + 10 * n
    } else {
        55 + 10 * n
    }
}

/// Worst-case bits of a frame on the wire; `None` for FD frames (their two bit rates need a
/// different model) and error frames (not scheduled traffic).
pub fn bits_of(frame: &CanFrame) -> Option<u32> {
    match frame.kind() {
        FrameKind::Data => Some(frame_bits(frame.id().is_extended(), frame.len())),
        // A remote frame has a DLC but no data field.
        FrameKind::Remote => Some(frame_bits(frame.id().is_extended(), 0)),
        FrameKind::Fd { .. } | FrameKind::Error => None,
    }
}

/// The traffic plan of a bench run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrafficPlan {
    /// Control rate, Hz: one Sync, ValveFeedback and PilotCommand per cycle.
    pub rate_hz: f64,
    /// Bus bitrate, bit/s.
    pub bitrate: u32,
    /// Heartbeat rate, Hz (ValveStatus; the CANopen heartbeats of each node; at most one per
    /// cycle).
    pub heartbeat_hz: f64,
    /// ValvePressures every this many cycles (1 = every cycle; spoolbench profile only).
    pub pressures_every: u32,
}

impl TrafficPlan {
    /// The default plan at a rate: 1 Mbit/s, 10 Hz heartbeat, pressures every cycle.
    pub fn at_rate(rate_hz: f64) -> Self {
        Self {
            rate_hz,
            bitrate: spec::DEFAULT_BITRATE,
            heartbeat_hz: DEFAULT_HEARTBEAT_HZ,
            pressures_every: 1,
        }
    }
}

/// The frame set of a profile: which frames a cycle carries.
///
/// - spoolbench: Sync, ValveFeedback, PilotCommand every cycle (2 axes: ValveFeedback2 and
///   PilotCommand2, 8 bytes each, instead), ValvePressures every `pressures_every` cycles,
///   ValveStatus at the heartbeat rate (one valve).
/// - CiA 408: SYNC (0 bytes, 1 with the counter) every cycle; per valve (one node each) one
///   RPDO (control word + set-point, 4 bytes) and one TPDO (status word + actual value, 4
///   bytes) every cycle, and its heartbeat (1 byte).
/// - CiA 401: SYNC; one module whose RPDOs carry the axes' analog outputs (2 bytes each, up to
///   8 bytes a frame) and whose TPDOs carry their analog inputs, and its heartbeat.
///
/// Plus, for the CANopen profiles, the master's own heartbeat (consumed by the devices as their
/// watchdog of the master, 0x1016), 1 byte. EMCY and SDO are not scheduled traffic (events,
/// and configuration before the run) and are not counted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProfileFrames {
    /// The profile.
    pub profile: Profile,
    /// Valves (axes) on the bus: the spoolbench profile's valve has 1 or 2 (spools).
    pub axes: u8,
    /// Node id of the first device (CiA 408: the others follow), for the identifiers shown.
    pub first_node: u8,
    /// The master's node id (its heartbeat's identifier).
    pub master_node: u8,
    /// SYNC carries the 1-byte counter (0x1019 > 0).
    pub sync_counter: bool,
    /// The master produces a heartbeat.
    pub master_heartbeat: bool,
    /// RPDO bytes per axis as mapped; `None`: the profile's usual mapping (4 for CiA 408, 2 for
    /// CiA 401).
    pub rpdo_bytes_per_axis: Option<u8>,
    /// TPDO bytes per axis as mapped; `None`: 4 for CiA 408, 2 for CiA 401.
    pub tpdo_bytes_per_axis: Option<u8>,
}

impl ProfileFrames {
    /// The usual frame set of `profile`: one axis, device node 32, master node 1, SYNC without
    /// counter, the master's heartbeat on.
    pub fn of(profile: Profile) -> Self {
        Self {
            profile,
            axes: 1,
            first_node: 32,
            master_node: 1,
            sync_counter: false,
            master_heartbeat: true,
            rpdo_bytes_per_axis: None,
            tpdo_bytes_per_axis: None,
        }
    }
}

/// One row of the budget.
#[derive(Debug, Clone, PartialEq)]
pub struct BudgetLine {
    /// The frame's name (the DBC message, or the CANopen object and node).
    pub name: String,
    /// 11-bit identifier.
    pub id: u16,
    /// Data bytes.
    pub dlc: u8,
    /// Worst-case bits per frame.
    pub bits: u32,
    /// Frames per second.
    pub frames_per_s: f64,
    /// Bits per second.
    pub bits_per_s: f64,
    /// Fraction of the bitrate (0.1 = 10 %).
    pub share: f64,
    /// Sent at the heartbeat rate (not with each cycle).
    pub heartbeat: bool,
}

/// The budget of a plan.
#[derive(Debug, Clone, PartialEq)]
pub struct BusBudget {
    /// The plan.
    pub plan: TrafficPlan,
    /// The frame set.
    pub frames: ProfileFrames,
    /// One row per frame, cyclic frames in identifier order, then the heartbeats.
    pub lines: Vec<BudgetLine>,
    /// Total load, fraction of the bitrate.
    pub load: f64,
}

/// A plan that makes no sense.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum PlanError {
    /// Rate not finite and positive.
    #[error("control rate {0} Hz must be finite and > 0")]
    Rate(f64),
    /// Bitrate zero or above CAN FD's 8 Mbit/s data phase (classic CAN tops out at 1 Mbit/s).
    #[error("bitrate {0} bit/s must be in 1..=1000000 for classic CAN")]
    Bitrate(u32),
    /// Heartbeat rate negative or not finite.
    #[error("heartbeat rate {0} Hz must be finite and >= 0")]
    Heartbeat(f64),
    /// `pressures_every` is 0.
    #[error("ValvePressures divider must be >= 1")]
    PressuresEvery,
    /// An axis count the profile's frame set cannot carry.
    #[error("{profile} profile: {axes} axes; it carries {need}")]
    Axes {
        /// The profile.
        profile: Profile,
        /// Axes asked.
        axes: u8,
        /// What it carries.
        need: &'static str,
    },
    /// A PDO mapping longer than a classic frame or empty.
    #[error("{profile} profile: {bytes} PDO bytes per axis must be within 1..=8")]
    PdoBytes {
        /// The profile.
        profile: Profile,
        /// Bytes asked.
        bytes: u8,
    },
    /// A node id outside 1..=127 (or devices running past 127).
    #[error("node id {0} is outside 1..=127")]
    Node(u16),
}

/// One frame of the set.
struct Entry {
    name: String,
    id: u16,
    dlc: u8,
    /// Frames per cycle (`None`: one per heartbeat period).
    per_cycle: Option<f64>,
}

fn frame_set(f: &ProfileFrames, plan: &TrafficPlan) -> Result<Vec<Entry>, PlanError> {
    let cyc = |name: String, id: u16, dlc: u8, n: f64| Entry {
        name,
        id,
        dlc,
        per_cycle: Some(n),
    };
    let hb = |name: String, id: u16| Entry {
        name,
        id,
        dlc: 1,
        per_cycle: None,
    };
    if f.profile == Profile::Spoolbench {
        if !(1..=2).contains(&f.axes) {
            return Err(PlanError::Axes {
                profile: f.profile,
                axes: f.axes,
                need: "1 or 2 (one valve's spools)",
            });
        }
        return Ok(spec::MESSAGES
            .iter()
            // the run's configuration is sent once per run: no share of the cyclic load; a
            // 2-axis run sends ValveFeedback2/PilotCommand2 instead of the 1-axis pair
            .filter(|m| spec::is_periodic(m) && spec::carried_with_axes(m, f.axes))
            .map(|m| Entry {
                name: m.name.to_owned(),
                id: m.id,
                dlc: m.dlc,
                per_cycle: match m.id {
                    spec::VALVE_STATUS_ID => None,
                    spec::VALVE_PRESSURES_ID => Some(1.0 / f64::from(plan.pressures_every)),
                    _ => Some(1.0),
                },
            })
            .collect());
    }
    let node = |n: u16| -> Result<u16, PlanError> {
        if (1..=127).contains(&n) {
            Ok(n)
        } else {
            Err(PlanError::Node(n))
        }
    };
    let first = node(u16::from(f.first_node))?;
    let master = node(u16::from(f.master_node))?;
    let (rpdo_default, tpdo_default) = match f.profile {
        Profile::Cia408 => (4, 4),
        _ => (2, 2),
    };
    let rpdo = f.rpdo_bytes_per_axis.unwrap_or(rpdo_default);
    let tpdo = f.tpdo_bytes_per_axis.unwrap_or(tpdo_default);
    for b in [rpdo, tpdo] {
        if !(1..=8).contains(&b) {
            return Err(PlanError::PdoBytes {
                profile: f.profile,
                bytes: b,
            });
        }
    }
    let mut out = vec![cyc(
        "SYNC".to_owned(),
        CANOPEN_SYNC_COB,
        u8::from(f.sync_counter),
        1.0,
    )];
    match f.profile {
        Profile::Cia408 => {
            if f.axes == 0 {
                return Err(PlanError::Axes {
                    profile: f.profile,
                    axes: f.axes,
                    need: "one valve (node) per axis, at least one",
                });
            }
            let last = node(first + u16::from(f.axes) - 1)?;
            for n in first..=last {
                out.push(cyc(format!("TPDO1 node {n}"), 0x180 + n, tpdo, 1.0));
                out.push(cyc(format!("RPDO1 node {n}"), 0x200 + n, rpdo, 1.0));
            }
            for n in first..=last {
                out.push(hb(format!("heartbeat node {n}"), 0x700 + n));
            }
        }
        _ => {
            // one module; its PDOs pack the axes' channels, 8 bytes a frame, at most 4 PDOs
            let per_frame = |b: u8| usize::from(8 / b);
            let frames = |b: u8| usize::from(f.axes).div_ceil(per_frame(b));
            if f.axes == 0 || frames(rpdo) > 4 || frames(tpdo) > 4 {
                return Err(PlanError::Axes {
                    profile: f.profile,
                    axes: f.axes,
                    need: "1 axis or more, within 4 RPDOs and 4 TPDOs of 8 bytes",
                });
            }
            for (kind, base, bytes) in [("TPDO", 0x180u16, tpdo), ("RPDO", 0x200, rpdo)] {
                let mut left = usize::from(f.axes);
                for i in 0..frames(bytes) {
                    let here = left.min(per_frame(bytes));
                    left -= here;
                    out.push(cyc(
                        format!("{kind}{} node {first}", i + 1),
                        base + 0x100 * i as u16 + first,
                        (here * usize::from(bytes)) as u8,
                        1.0,
                    ));
                }
            }
            out.push(hb(format!("heartbeat node {first}"), 0x700 + first));
        }
    }
    if f.master_heartbeat {
        out.push(hb(format!("heartbeat master {master}"), 0x700 + master));
    }
    Ok(out)
}

/// CANopen SYNC COB-ID (CiA 301 predefined connection set; 0x1005's default).
const CANOPEN_SYNC_COB: u16 = 0x080;

impl BusBudget {
    /// The budget of a plan with the spoolbench frame set.
    pub fn of(plan: TrafficPlan) -> Result<Self, PlanError> {
        Self::for_profile(&ProfileFrames::of(Profile::Spoolbench), plan)
    }

    /// The budget of a plan with a profile's frame set: the one function every user of the
    /// budget calls (the CLI, the bench's enforcement).
    pub fn for_profile(frames: &ProfileFrames, plan: TrafficPlan) -> Result<Self, PlanError> {
        if !(plan.rate_hz.is_finite() && plan.rate_hz > 0.0) {
            return Err(PlanError::Rate(plan.rate_hz));
        }
        if plan.bitrate == 0 || plan.bitrate > 1_000_000 {
            return Err(PlanError::Bitrate(plan.bitrate));
        }
        if !(plan.heartbeat_hz.is_finite() && plan.heartbeat_hz >= 0.0) {
            return Err(PlanError::Heartbeat(plan.heartbeat_hz));
        }
        if plan.pressures_every == 0 {
            return Err(PlanError::PressuresEvery);
        }
        let bitrate = f64::from(plan.bitrate);
        let lines: Vec<BudgetLine> = frame_set(frames, &plan)?
            .into_iter()
            .map(|e| {
                let bits = frame_bits(false, usize::from(e.dlc));
                let frames_per_s = match e.per_cycle {
                    Some(n) => plan.rate_hz * n,
                    None => plan.heartbeat_hz.min(plan.rate_hz),
                };
                let bits_per_s = f64::from(bits) * frames_per_s;
                BudgetLine {
                    name: e.name,
                    id: e.id,
                    dlc: e.dlc,
                    bits,
                    frames_per_s,
                    bits_per_s,
                    share: bits_per_s / bitrate,
                    heartbeat: e.per_cycle.is_none(),
                }
            })
            .collect();
        let load = lines.iter().map(|l| l.share).sum();
        Ok(Self {
            plan,
            frames: *frames,
            lines,
            load,
        })
    }

    /// Bits per second in total.
    pub fn bits_per_s(&self) -> f64 {
        self.lines.iter().map(|l| l.bits_per_s).sum()
    }

    /// Worst-case bits of the frames of one control cycle (heartbeats excluded).
    pub fn bits_per_cycle(&self) -> f64 {
        self.lines
            .iter()
            .filter(|l| !l.heartbeat)
            .map(|l| f64::from(l.bits) * l.frames_per_s / self.plan.rate_hz)
            .sum()
    }

    /// The highest control rate whose load stays within `limit` (fraction) at this plan's
    /// bitrate, heartbeat and pressure divider. The heartbeat is taken at its own rate (which
    /// is below any rate this returns for sensible limits).
    pub fn max_rate_hz(&self, limit: f64) -> f64 {
        let heartbeat: f64 = self
            .lines
            .iter()
            .filter(|l| l.heartbeat)
            .map(|l| f64::from(l.bits) * self.plan.heartbeat_hz)
            .sum();
        ((limit * f64::from(self.plan.bitrate) - heartbeat) / self.bits_per_cycle()).max(0.0)
    }
}

/// A planned load the bench will not run on a real bus without being forced.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
#[error(
    "planned CAN bus load {:.1} % at {rate_hz} Hz on {bitrate} bit/s exceeds the {:.0} % limit; \
     the highest control rate within it is {:.0} Hz (lower the rate, raise the bitrate, or \
     force)",
    load * 100.0,
    limit * 100.0,
    max_rate_hz.floor()
)]
pub struct LoadError {
    /// Planned load, fraction.
    pub load: f64,
    /// The limit, fraction.
    pub limit: f64,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Bitrate, bit/s.
    pub bitrate: u32,
    /// Highest rate within the limit, Hz.
    pub max_rate_hz: f64,
}

/// The outcome of [`check_planned_load`] when the run may go ahead.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoadVerdict {
    /// Within the limit on a real bus.
    Ok,
    /// Run, but tell the user: the medium has no bit timing (vcan, UDP), so the budget is
    /// advisory and the same plan may not fit a real bus.
    WarnNoBitTiming {
        /// Planned load, fraction.
        load: f64,
        /// Whether it would exceed the limit on a real bus.
        over_limit: bool,
    },
    /// Over the limit on a real bus, run anyway because forced.
    Forced(LoadError),
}

/// Refuses a planned load above [`MAX_PLANNED_LOAD`] on a medium with bit timing unless
/// `force`; on media without bit timing it only warns.
pub fn check_planned_load(
    budget: &BusBudget,
    has_bit_timing: bool,
    force: bool,
) -> Result<LoadVerdict, LoadError> {
    let over = budget.load > MAX_PLANNED_LOAD;
    if !has_bit_timing {
        return Ok(LoadVerdict::WarnNoBitTiming {
            load: budget.load,
            over_limit: over,
        });
    }
    if !over {
        return Ok(LoadVerdict::Ok);
    }
    let error = LoadError {
        load: budget.load,
        limit: MAX_PLANNED_LOAD,
        rate_hz: budget.plan.rate_hz,
        bitrate: budget.plan.bitrate,
        max_rate_hz: budget.max_rate_hz(MAX_PLANNED_LOAD),
    };
    if force {
        Ok(LoadVerdict::Forced(error))
    } else {
        Err(error)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::CanId;

    #[test]
    fn frame_bits_follow_the_formula() {
        assert_eq!(frame_bits(false, 0), 55);
        assert_eq!(frame_bits(false, 8), 135);
        assert_eq!(frame_bits(true, 8), 160);
        let f = CanFrame::new_data(CanId::Extended(1), &[0; 3]).unwrap();
        assert_eq!(bits_of(&f), Some(110));
        let r = CanFrame::new_remote(CanId::Standard(1), 8).unwrap();
        assert_eq!(bits_of(&r), Some(55));
        let fd = CanFrame::new_fd(CanId::Standard(1), &[0; 12], false, false).unwrap();
        assert_eq!(bits_of(&fd), None);
    }

    #[test]
    fn load_sums_the_frames_of_a_cycle() {
        let b = BusBudget::of(TrafficPlan::at_rate(1000.0)).unwrap();
        let per_cycle: u32 = spec::MESSAGES
            .iter()
            .filter(|m| {
                m.id != spec::VALVE_STATUS_ID
                    && spec::is_periodic(m)
                    && spec::carried_with_axes(m, 1)
            })
            .map(|m| 55 + 10 * u32::from(m.dlc))
            .sum();
        let heartbeat = 55 + 10 * u32::from(spec::VALVE_STATUS.dlc);
        let expected = (f64::from(per_cycle) * 1000.0 + f64::from(heartbeat) * 10.0) / 1e6;
        assert!(
            (b.load - expected).abs() < 1e-12,
            "{} vs {expected}",
            b.load
        );
        assert!((b.bits_per_s() / 1e6 - b.load).abs() < 1e-12);
        // At the max rate the load is exactly the limit.
        let max = b.max_rate_hz(MAX_PLANNED_LOAD);
        let at_max = BusBudget::of(TrafficPlan::at_rate(max)).unwrap();
        assert!((at_max.load - MAX_PLANNED_LOAD).abs() < 1e-9);
        // Sending pressures less often raises the max rate.
        let mut sparse = TrafficPlan::at_rate(1000.0);
        sparse.pressures_every = 10;
        assert!(BusBudget::of(sparse).unwrap().max_rate_hz(0.5) > max);
    }

    #[test]
    fn refusal_and_warnings() {
        let high = BusBudget::of(TrafficPlan::at_rate(5000.0)).unwrap();
        assert!(high.load > MAX_PLANNED_LOAD);
        let err = check_planned_load(&high, true, false).unwrap_err();
        assert_eq!(err.rate_hz, 5000.0);
        assert_eq!(err.max_rate_hz, high.max_rate_hz(0.5));
        let text = err.to_string();
        assert!(text.contains("exceeds the 50 % limit"), "{text}");
        assert!(matches!(
            check_planned_load(&high, true, true),
            Ok(LoadVerdict::Forced(_))
        ));
        assert_eq!(
            check_planned_load(&high, false, false),
            Ok(LoadVerdict::WarnNoBitTiming {
                load: high.load,
                over_limit: true
            })
        );
        let low = BusBudget::of(TrafficPlan::at_rate(100.0)).unwrap();
        assert_eq!(check_planned_load(&low, true, false), Ok(LoadVerdict::Ok));
    }

    #[test]
    fn canopen_frame_sets_count_sync_pdos_and_heartbeats() {
        let plan = TrafficPlan::at_rate(1000.0);
        // CiA 408, one valve: SYNC (0 bytes) + RPDO (4) + TPDO (4) per cycle, two heartbeats
        let b = BusBudget::for_profile(&ProfileFrames::of(Profile::Cia408), plan).unwrap();
        assert_eq!(b.bits_per_cycle(), f64::from(55 + 95 + 95));
        let expected = (245.0 * 1000.0 + 2.0 * 65.0 * 10.0) / 1e6;
        assert!((b.load - expected).abs() < 1e-12, "{}", b.load);
        let ids: Vec<u16> = b.lines.iter().map(|l| l.id).collect();
        assert_eq!(ids, [0x080, 0x1A0, 0x220, 0x720, 0x701]);
        let max = b.max_rate_hz(MAX_PLANNED_LOAD);
        let at_max = BusBudget::for_profile(&b.frames, TrafficPlan::at_rate(max)).unwrap();
        assert!((at_max.load - MAX_PLANNED_LOAD).abs() < 1e-9);
        // the counter byte and a second valve cost what their frames cost
        let mut two = ProfileFrames::of(Profile::Cia408);
        two.axes = 2;
        two.sync_counter = true;
        let b2 = BusBudget::for_profile(&two, plan).unwrap();
        assert_eq!(b2.bits_per_cycle(), f64::from(65 + 4 * 95));
        // CiA 401: one module packs the axes' 2-byte channels into 8-byte PDOs
        let mut io = ProfileFrames::of(Profile::Cia401);
        let b1 = BusBudget::for_profile(&io, plan).unwrap();
        assert_eq!(b1.bits_per_cycle(), f64::from(55 + 75 + 75));
        io.axes = 5;
        let b5 = BusBudget::for_profile(&io, plan).unwrap();
        let tpdos: Vec<(u16, u8)> = b5
            .lines
            .iter()
            .filter(|l| l.name.starts_with("TPDO"))
            .map(|l| (l.id, l.dlc))
            .collect();
        assert_eq!(tpdos, [(0x1A0, 8), (0x2A0, 2)]);
        io.axes = 17;
        assert!(matches!(
            BusBudget::for_profile(&io, plan),
            Err(PlanError::Axes { .. })
        ));
        let mut sb = ProfileFrames::of(Profile::Spoolbench);
        for axes in [0, 3] {
            sb.axes = axes;
            assert!(matches!(
                BusBudget::for_profile(&sb, plan),
                Err(PlanError::Axes { axes: a, .. }) if a == axes
            ));
        }
        // the spoolbench frame set through the profile function is the old budget
        assert_eq!(
            BusBudget::for_profile(&ProfileFrames::of(Profile::Spoolbench), plan).unwrap(),
            BusBudget::of(plan).unwrap()
        );
    }

    #[test]
    fn two_spools_swap_the_feedback_and_command_for_their_8_byte_forms() {
        let plan = TrafficPlan::at_rate(1000.0);
        let mut two = ProfileFrames::of(Profile::Spoolbench);
        two.axes = 2;
        let b2 = BusBudget::for_profile(&two, plan).unwrap();
        let b1 = BusBudget::of(plan).unwrap();
        let ids = |b: &BusBudget| b.lines.iter().map(|l| l.id).collect::<Vec<_>>();
        assert_eq!(
            ids(&b2),
            [
                spec::SYNC_ID,
                spec::VALVE_FEEDBACK2_ID,
                spec::PILOT_COMMAND2_ID,
                spec::VALVE_PRESSURES_ID,
                spec::VALVE_STATUS_ID
            ]
        );
        assert_eq!(ids(&b1).len(), ids(&b2).len());
        // two 6-byte frames became 8-byte ones: 2 x 20 bits more a cycle
        let extra = 2.0 * f64::from(frame_bits(false, 8) - frame_bits(false, 6));
        assert!((b2.bits_per_cycle() - b1.bits_per_cycle() - extra).abs() < 1e-9);
        assert!(b2.max_rate_hz(MAX_PLANNED_LOAD) < b1.max_rate_hz(MAX_PLANNED_LOAD));
        // above 50 % at 1 kHz unless ValvePressures goes every other cycle
        assert!(b2.load > MAX_PLANNED_LOAD);
        let mut sparse = plan;
        sparse.pressures_every = 2;
        assert!(BusBudget::for_profile(&two, sparse).unwrap().load < MAX_PLANNED_LOAD);
    }

    #[test]
    fn bad_plans_are_rejected() {
        assert_eq!(
            BusBudget::of(TrafficPlan::at_rate(0.0)),
            Err(PlanError::Rate(0.0))
        );
        let mut p = TrafficPlan::at_rate(1000.0);
        p.bitrate = 0;
        assert_eq!(BusBudget::of(p), Err(PlanError::Bitrate(0)));
        p.bitrate = 500_000;
        p.pressures_every = 0;
        assert_eq!(BusBudget::of(p), Err(PlanError::PressuresEvery));
    }
}
