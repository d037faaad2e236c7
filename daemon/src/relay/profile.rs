//! The device-profile seam: [`DeviceProfile`], "how one kind of device is driven" (the cycle's
//! trigger, its feedback decoded, a command encoded, the safe command, the bring-up before a
//! run, the device's own liveness and state), and the plain per-axis values it trades with the
//! relay. Our own E2E protocol is the first profile (`super::spoolbench`).
//!
//! # How CANopen plugs in (CiA 408 valve, CiA 401 I/O module)
//!
//! A `Cia408Profile` wraps the `canopen` crate's state machines, all driven with `now_ns` like
//! this trait, and converts its `canopen::Frame`s to and from `CanFrame` inside the profile:
//!
//! - [`DeviceProfile::axes`]: from the bench TOML's scaling of 100 % (pilot volts, metres of
//!   stroke) and the EDS: `cia408::Scale` gives the limit and the step (`Scale::resolution`) of
//!   the INT16 set-point and actual value; the core is built from them, as from ours.
//! - [`DeviceProfile::begin_bring_up`]: `NmtMaster::expect_boot` (or a reset communication),
//!   then on the boot-up `Configurator::new(node, sdo, plan(&od, &DeviceConfig { .. }))` with the
//!   run's period in 0x1006 (`RunTiming::period_ns() / 1000`; a rate whose period is no whole
//!   microsecond is refused there, by name), the SYNC COB-ID, heartbeat, PDO records and the
//!   RPDO event timer, each written and read back; then NMT start and `cia408::ValveController`
//!   to DISABLED. [`DeviceProfile::poll_bring_up`] reports `Ok` once the status word says so, or
//!   the first `ConfigError`/boot timeout as a [`DeviceError`] naming object and abort code.
//!   The SDO transcript goes to the run log as [`DeviceEvent::Note`]s.
//! - [`DeviceProfile::trigger`]: `SyncProducer::frame_now()` at t_k.
//! - [`DeviceProfile::command`]: the RPDO with the control word (`ValveController::next`
//!   towards ACTIVE or DISABLED) and `Scale::to_raw` of the pilot; [`DeviceProfile::safe_command`]
//!   the same towards DISABLED with set-point 0.
//! - [`DeviceProfile::on_frame`]: the TPDO (status word + actual value) is the cycle's
//!   [`DeviceRx::Periodic`] with the feedback, its cycle the last SYNC's (PDOs carry none) and
//!   no alive counter; a status-word change is also a [`DeviceRx::Status`] (CiA 408 states
//!   mapped onto `ValveState`: DISABLED, HOLD, DEVICE_MODE_ACTIVE, the FAULT states); heartbeat,
//!   NMT and SDO frames are [`DeviceRx::Consumed`] (they keep the device alive); another node's
//!   frame is [`DeviceRx::Foreign`].
//! - its own liveness: the heartbeat consumer's and the boot timeout's deadlines are its
//!   [`DeviceProfile::poll_timeout`]; a silent device or an unexpected boot-up is
//!   [`DeviceEvent::Lost`], an EMCY [`DeviceEvent::Fault`]: the relay logs them and latches the
//!   safe state. NMT, SDO and heartbeat-producer frames leave through
//!   [`DeviceProfile::poll_transmit`].
//!
//! None of this changes the relay: it only ever sees this trait.

use std::fmt;

use can_protocol::{CanFrame, CanId, DecodeError, EncodeError, ValveState};
use controllers::Actuator;
pub use ipc_contract::{Axes, MAX_AXES};
use timing::RunTiming;

/// Most frames one trigger or command takes.
pub const MAX_FRAMES: usize = 4;
/// Most periodic frame streams (one frame per cycle each) a profile accounts for.
pub const MAX_STREAMS: usize = 4;

/// A position sensor as the device reports it.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct SensorSpec {
    /// Largest |position| reported, m.
    pub limit_m: f64,
    /// One step of the reported position, m.
    pub resolution_m: f64,
}

impl SensorSpec {
    /// Whether `position_m` is the largest reading the sensor reports (within half a step):
    /// a spool beyond the range reads there, saturated.
    pub fn at_full_scale(&self, position_m: f64) -> bool {
        self.limit_m > 0.0 && position_m.abs() >= self.limit_m - 0.5 * self.resolution_m
    }
}

/// What one axis is to the controller: the command path it drives and the sensor it reads.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct AxisSpec {
    pub name: &'static str,
    /// The command path's range and step: the core's controller saturates and quantises to it.
    pub actuator: Actuator,
    pub sensor: SensorSpec,
}

/// The axes' names when a device carries more than one, slot i first (the frames' `Position0`,
/// `Position1`; a CiA 401 module's channel pairs; a CiA 408 valve per node). One axis keeps
/// its profile's own name (`spool`).
pub const AXIS_NAMES: [&str; MAX_AXES] = ["spool0", "spool1"];

impl AxisSpec {
    /// `axes` axes (1..=`MAX_AXES`) of this spec: one keeps its name, more are [`AXIS_NAMES`].
    pub fn named(self, axes: usize) -> Axes<AxisSpec> {
        if axes <= 1 {
            return Axes::one(self);
        }
        let named = AXIS_NAMES.map(|name| AxisSpec { name, ..self });
        Axes::from_slice(&named[..axes.min(MAX_AXES)]).unwrap_or_else(|| Axes::one(self))
    }
}

impl Default for AxisSpec {
    /// The filler of an unused axis slot (no command path).
    fn default() -> Self {
        Self {
            name: "",
            actuator: Actuator {
                limit_v: 0.0,
                resolution_v: 0.0,
            },
            sensor: SensorSpec::default(),
        }
    }
}

/// The frames of one trigger or command, in send order (allocation-free).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frames {
    len: u8,
    frames: [CanFrame; MAX_FRAMES],
}

impl Frames {
    /// No frame.
    pub fn none() -> Self {
        // a placeholder never handed out: only the first `len` frames are
        let blank = CanFrame::new_data(CanId::Standard(0), &[]).unwrap_or_else(|_| unreachable!());
        Self {
            len: 0,
            frames: [blank; MAX_FRAMES],
        }
    }

    /// One frame.
    pub fn one(frame: CanFrame) -> Self {
        let mut f = Self::none();
        f.push(frame);
        f
    }

    /// Appends `frame`; returns false (and drops it) when `MAX_FRAMES` are there already.
    pub fn push(&mut self, frame: CanFrame) -> bool {
        let Some(slot) = self.frames.get_mut(usize::from(self.len)) else {
            return false;
        };
        *slot = frame;
        self.len += 1;
        true
    }

    pub fn as_slice(&self) -> &[CanFrame] {
        &self.frames[..usize::from(self.len)]
    }
}

/// Device-wide measurements beside the axes' positions (NaN: not measured).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValveAux {
    pub supply_pa: f64,
    pub load_pa: f64,
    pub oil_temperature_c: f64,
}

impl ValveAux {
    /// Nothing measured.
    pub const UNKNOWN: ValveAux = ValveAux {
        supply_pa: f64::NAN,
        load_pa: f64::NAN,
        oil_temperature_c: f64::NAN,
    };
}

/// One cycle's measurement, decoded: what the core needs for cycle `cycle`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleFeedback {
    /// The full cycle it was sampled at.
    pub cycle: u64,
    /// Received, CLOCK_MONOTONIC ns.
    pub t_rx_ns: u64,
    /// Each axis's position, m.
    pub positions_m: Axes<f64>,
    /// The device's state in the bench's vocabulary.
    pub state: ValveState,
    pub aux: ValveAux,
}

/// A periodic frame stream of a profile (one frame per cycle), for lost-frame accounting.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stream(pub u8);

/// Why a device frame was not used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reject {
    /// Our protocol's checks (frame kind, DLC, CRC, alive counter, range).
    Decode(DecodeError),
    /// Another profile's named check (e.g. a PDO of the wrong length).
    Malformed(&'static str),
}

impl fmt::Display for Reject {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Reject::Decode(e) => e.fmt(f),
            Reject::Malformed(what) => f.write_str(what),
        }
    }
}

/// What one received frame means to the relay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DeviceRx {
    /// Not this device's (another node, an unknown identifier): counted, ignored.
    Foreign,
    /// This device's, failing a check: counted, never used. `counter_seen`: the frame's alive
    /// counter (if the protocol has one) was taken, so the next good frame shows no gap for it.
    Rejected {
        stream: Option<Stream>,
        counter_seen: bool,
        why: Reject,
    },
    /// A frame of a periodic stream answering cycle `cycle` (None: no trigger sent yet), with
    /// the frames its alive counter says were lost before it (None: the protocol has none),
    /// and the cycle's feedback if this frame completes it.
    Periodic {
        stream: Stream,
        cycle: Option<u64>,
        alive_lost: Option<u8>,
        feedback: Option<CycleFeedback>,
    },
    /// The device's state (a heartbeat, a status word); `fault` None: not reported by this
    /// frame; `lost`: frames of it the alive counter says were lost.
    Status {
        state: ValveState,
        fault: Option<&'static str>,
        lost: u64,
    },
    /// Taken by the profile itself (bring-up answers, NMT, SDO, heartbeat): the device is alive.
    Consumed,
}

/// A command the device cannot carry (never clamped: the relay sends the safe command).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Refusal {
    /// Our protocol's encoder refused a value.
    Encode(EncodeError),
    /// The command has another number of axes than the device.
    Axes { got: usize, device: usize },
}

impl Refusal {
    /// `Ok` when the command has the device's number of axes, else the refusal naming both.
    pub fn unless_axes(pilot_v: &Axes<f64>, device: usize) -> Result<(), Refusal> {
        if pilot_v.len() == device {
            Ok(())
        } else {
            Err(Refusal::Axes {
                got: pilot_v.len(),
                device,
            })
        }
    }
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Refusal::Encode(e) => e.fmt(f),
            Refusal::Axes { got, device } => {
                write!(f, "{got} axes commanded, the device has {device}")
            }
        }
    }
}

/// Why a device is not ready for a run, named (object, value, both rates, ...).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct DeviceError(pub String);

/// Something the device's own supervision or bring-up reports (rare; the text allocates).
#[derive(Debug, Clone, PartialEq)]
pub enum DeviceEvent {
    /// The device's liveness supervision (heartbeat, boot-up) says the device is gone or
    /// restarted: the relay latches the safe state.
    Lost(String),
    /// The device reports a fault of its own (EMCY): the relay latches the safe state.
    Fault(String),
    /// For the run log (a bring-up step, an SDO write read back, an NMT state change).
    Note(String),
}

/// How one kind of device is driven. I/O-free like the relay: every input takes the time
/// (`now_ns`, CLOCK_MONOTONIC or a virtual clock), frames go out through the return values and
/// [`DeviceProfile::poll_transmit`].
///
/// Per cycle the relay calls [`trigger`](DeviceProfile::trigger) at CycleStart(k),
/// [`on_frame`](DeviceProfile::on_frame) for every received frame, and
/// [`command`](DeviceProfile::command) at Command(k); none of them may allocate, lock or log.
/// Before a run it calls [`begin_bring_up`](DeviceProfile::begin_bring_up) and polls
/// [`poll_bring_up`](DeviceProfile::poll_bring_up) after every input until it answers.
pub trait DeviceProfile {
    /// The profile's name, as the bench configuration names it.
    fn name(&self) -> &'static str;

    /// The device's axes: fixed for a configuration and known before bring-up, since the core is
    /// built from them.
    fn axes(&self) -> Axes<AxisSpec>;

    /// Starts bringing the device up for a run at `timing` (resets whatever the last run left).
    fn begin_bring_up(&mut self, now_ns: u64, timing: &RunTiming);

    /// Once, when bring-up has finished: `Ok` the device is ready for cycles, `Err` it is not
    /// (the run does not start). None while it is under way (or none was begun).
    #[must_use]
    fn poll_bring_up(&mut self) -> Option<Result<(), DeviceError>>;

    /// The run ended (or its bring-up was abandoned): the device's end-of-run steps begin.
    fn end_run(&mut self, now_ns: u64);

    /// Whether the end-of-run steps [`DeviceProfile::end_run`] began are still under way (a
    /// CANopen device's outputs made safe by SDO, then NMT): the run's log stays open for
    /// them. They end on their own, done or timed out.
    #[must_use]
    fn is_closing(&self) -> bool {
        false
    }

    /// The frames that start cycle `cycle` (sent at t_k).
    #[must_use]
    fn trigger(&mut self, cycle: u64) -> Frames;

    /// The frames of cycle `cycle`'s command: `enable` and one pilot voltage per axis.
    fn command(&mut self, cycle: u64, enable: bool, pilot_v: &Axes<f64>)
        -> Result<Frames, Refusal>;

    /// The device's safe command (disabled, no drive), as sent for cycle `cycle`.
    #[must_use]
    fn safe_command(&mut self, cycle: u64) -> Frames;

    /// What the frame received at `t_rx_ns` (CLOCK_MONOTONIC) means.
    #[must_use]
    fn on_frame(&mut self, t_rx_ns: u64, frame: &CanFrame) -> DeviceRx;

    /// Its deadline passed (see [`DeviceProfile::poll_timeout`]).
    fn on_timeout(&mut self, now_ns: u64);

    /// When [`DeviceProfile::on_timeout`] must next be called, CLOCK_MONOTONIC ns.
    #[must_use]
    fn poll_timeout(&self) -> Option<u64>;

    /// Frames of the profile's own (bring-up requests and their repeats, NMT, heartbeat).
    #[must_use]
    fn poll_transmit(&mut self) -> Option<CanFrame>;

    /// What the profile's own supervision found.
    #[must_use]
    fn poll_event(&mut self) -> Option<DeviceEvent>;

    /// Syncs per frame of `stream`: 1 (every cycle, the default), or N for a stream the
    /// device sends on cycles k % N == 0 only (lost frames are counted on that grid).
    fn stream_every(&self, _stream: Stream) -> u64 {
        1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_keep_order_and_capacity() {
        let f = |i: u16| CanFrame::new_data(CanId::Standard(i), &[i as u8]).unwrap();
        let mut frames = Frames::none();
        for i in 0..MAX_FRAMES as u16 {
            assert!(frames.push(f(i)));
        }
        assert!(!frames.push(f(99)));
        let ids: Vec<u32> = frames.as_slice().iter().map(|x| x.id().raw()).collect();
        assert_eq!(ids, vec![0, 1, 2, 3]);
        assert_eq!(Frames::one(f(7)).as_slice(), &[f(7)]);
    }
}
