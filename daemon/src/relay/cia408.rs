//! A CiA 408 proportional valve (CANopen) as a device profile: bring-up = NMT reset node, the
//! boot-up, the SDO configuration read back (`canopen::Configurator`, checked against the EDS),
//! the status word read as DISABLED, NMT start; the trigger is SYNC, the feedback TPDO1 (status
//! word, actual value), the command RPDO1 (control word, set-point); heartbeat loss, an EMCY,
//! an unexpected boot-up, leaving Operational or a FAULT status word are device events.

use can_protocol::profile::DeviceProfile as Scaling;
use can_protocol::CanFrame;
use canopen::cia408::{self, cw, ValveController, ValveState as Cia408State};
use canopen::Value;
use controllers::Actuator;
use timing::RunTiming;

use super::cia301::{rpdo1_pilot_v, Cia301Link, ProfileObjects};
use super::profile::{
    Axes, AxisSpec, CycleFeedback, DeviceError, DeviceEvent, DeviceProfile, DeviceRx, Frames,
    Refusal, Reject, SensorSpec, Stream, ValveAux,
};
use crate::device_settings::{DeviceSettings, DeviceSettingsError, LoadedEds};

/// TPDO1's frames (status word + actual value), one per SYNC.
pub const FEEDBACK: Stream = Stream(0);
pub use super::cia301::SYNC_COB_ID;

/// The CiA 408 valve as the bench drives it (master side, I/O-free).
#[derive(Debug)]
pub struct Cia408Profile {
    link: Cia301Link,
    scaling: Scaling,
    controller: ValveController,
    /// The last status word received (0: none yet).
    status_word: u16,
    last_state: Option<Cia408State>,
}

/// What CiA 408 maps and writes: RPDO1 control word + set-point, TPDO1 status word + actual
/// value; device mode = set-point via bus, spool open loop, DISABLED before the start; the
/// status word read before NMT start; DISABLED by SDO at the end of a run.
fn objects() -> ProfileObjects {
    ProfileObjects {
        rpdo: vec![cia408::mapping::CONTROL_WORD, cia408::mapping::SET_POINT],
        tpdo: vec![cia408::mapping::STATUS_WORD, cia408::mapping::ACTUAL_VALUE],
        writes: vec![
            (
                cia408::objects::DEVICE_MODE.0,
                0,
                Value::Int(i64::from(cia408::DEVICE_MODE_BUS_SET_POINT)),
            ),
            (
                cia408::objects::CONTROL_MODE.0,
                0,
                Value::Int(cia408::ControlMode::SpoolOpenLoop as i64),
            ),
            // INIT -> DISABLED before the start: the run begins from the safe state
            (
                cia408::objects::CONTROL_WORD.0,
                0,
                Value::Uint(u64::from(cw::D)),
            ),
        ],
        check: Some(cia408::objects::STATUS_WORD),
        safe_writes: vec![(
            cia408::objects::CONTROL_WORD.0,
            cia408::objects::CONTROL_WORD.1,
            cw::D.to_le_bytes().to_vec(),
        )],
    }
}

impl Cia408Profile {
    /// The profile `settings` (validated) describe, with the device's `eds`: the PDO mapping
    /// and every object written are checked against it here, refused by index and name.
    pub fn new(settings: &DeviceSettings, eds: LoadedEds) -> Result<Self, DeviceSettingsError> {
        Ok(Self {
            link: Cia301Link::new(settings, eds, objects())?,
            scaling: settings.scaling(),
            controller: ValveController::new(),
            status_word: 0,
            last_state: None,
        })
    }

    /// The one axis: the set-point's range and step (100 % = `set_point_100pct_v`, INT16),
    /// the actual value's (100 % = `actual_value_100pct_m`), from can-protocol's profile.
    pub fn axis(scaling: &Scaling) -> AxisSpec {
        let pos = scaling.position();
        AxisSpec {
            name: "spool",
            actuator: Actuator {
                limit_v: scaling.pilot_limit_v(),
                resolution_v: scaling.pilot_step_v(),
            },
            sensor: SensorSpec {
                limit_m: pos.to_physical(pos.raw_max),
                resolution_m: scaling.position_step_m(),
            },
        }
    }

    /// The EDS file and its SHA-256 (hex).
    pub fn eds(&self) -> (&str, &str) {
        self.link.eds()
    }

    #[cfg(test)]
    fn plan(&self, period_us: u32) -> Result<Vec<canopen::ConfigStep>, canopen::config::PlanError> {
        self.link.plan(period_us)
    }

    /// The status word read before NMT start: DISABLED, or the bring-up fails.
    fn on_check(&mut self, now_ns: u64) {
        let Some(result) = self.link.take_check() else {
            return;
        };
        let node = self.link.node();
        let word = match result {
            Ok(b) if b.len() == 2 => u16::from_le_bytes([b[0], b[1]]),
            Ok(b) => {
                return self.link.fail(format!(
                    "node {node}: status word 0x6041 read back {} bytes, not 2",
                    b.len()
                ))
            }
            Err(e) => {
                return self
                    .link
                    .fail(format!("node {node}: reading the status word 0x6041: {e}"))
            }
        };
        let state = Cia408State::from_status_word(word);
        let name = state.map_or("no CiA 408 state", Cia408State::name);
        if state != Some(Cia408State::Disabled) {
            return self.link.fail(format!(
                "node {node}: status word 0x6041 = 0x{word:04X} ({name}) after control word \
                 DISABLED, expected DISABLED (is the valve in local mode, 0x604F, or faulted?)"
            ));
        }
        self.status_word = word;
        self.last_state = state;
        self.link.note(format!(
            "node {node}: status word 0x{word:04X} ({name}); NMT start"
        ));
        self.link.start(now_ns);
    }

    fn on_tpdo(&mut self, t_rx_ns: u64, data: &[u8]) -> DeviceRx {
        let [s0, s1, a0, a1] = *data else {
            return DeviceRx::Rejected {
                stream: Some(FEEDBACK),
                counter_seen: false,
                why: Reject::Malformed("TPDO1 is not 4 bytes (status word, actual value)"),
            };
        };
        let word = u16::from_le_bytes([s0, s1]);
        let raw = i16::from_le_bytes([a0, a1]);
        self.status_word = word;
        let state = Cia408State::from_status_word(word);
        if state != self.last_state {
            self.last_state = state;
            let name = state.map_or("no CiA 408 state", Cia408State::name);
            if self.link.supervising() && state.is_none_or(Cia408State::is_fault) {
                let node = self.link.node();
                self.link.event(DeviceEvent::Fault(format!(
                    "node {node}: status word 0x{word:04X} ({name})"
                )));
            }
        }
        let last_sync = self.link.last_sync();
        DeviceRx::Periodic {
            stream: FEEDBACK,
            cycle: last_sync,
            alive_lost: None,
            feedback: last_sync.map(|cycle| CycleFeedback {
                cycle,
                t_rx_ns,
                positions_m: Axes::one(self.scaling.position().to_physical(i32::from(raw))),
                state: bench_state(state),
                aux: ValveAux::UNKNOWN,
            }),
        }
    }

    fn rpdo(&self, control_word: u16, set_point: i16) -> Frames {
        let mut data = [0u8; 4];
        data[..2].copy_from_slice(&control_word.to_le_bytes());
        data[2..].copy_from_slice(&set_point.to_le_bytes());
        self.link.rpdo(&data)
    }
}

/// A CiA 408 state in the bench's vocabulary.
fn bench_state(state: Option<Cia408State>) -> can_protocol::ValveState {
    use can_protocol::ValveState as B;
    match state {
        Some(Cia408State::Disabled) => B::Disabled,
        Some(Cia408State::Hold) => B::Hold,
        Some(Cia408State::Active) => B::Active,
        Some(Cia408State::NotReady | Cia408State::Init) => B::Init,
        Some(_) | None => B::Fault,
    }
}

impl DeviceProfile for Cia408Profile {
    fn name(&self) -> &'static str {
        "cia408"
    }

    fn axes(&self) -> Axes<AxisSpec> {
        Axes::one(Self::axis(&self.scaling))
    }

    fn begin_bring_up(&mut self, now_ns: u64, timing: &RunTiming) {
        self.controller = ValveController::new();
        self.status_word = 0;
        self.last_state = None;
        self.link.begin_bring_up(now_ns, timing);
    }

    fn poll_bring_up(&mut self) -> Option<Result<(), DeviceError>> {
        self.link.poll_bring_up()
    }

    fn end_run(&mut self, now_ns: u64) {
        self.link.end_run(now_ns);
    }

    fn is_closing(&self) -> bool {
        self.link.is_closing()
    }

    fn trigger(&mut self, cycle: u64) -> Frames {
        self.link.trigger(cycle)
    }

    fn command(
        &mut self,
        _cycle: u64,
        enable: bool,
        pilot_v: &Axes<f64>,
    ) -> Result<Frames, Refusal> {
        let v = rpdo1_pilot_v(
            pilot_v,
            self.scaling.pilot_limit_v(),
            "set-point 0x6300:1 (beyond 100 %)",
        )?;
        // within 100 %, the INT16 holds it: no saturation
        let raw = self.scaling.pilot().to_raw(v) as i16;
        let want = if enable {
            Cia408State::Active
        } else {
            Cia408State::Disabled
        };
        let word = self.controller.next(self.status_word, want);
        Ok(self.rpdo(word, if enable { raw } else { 0 }))
    }

    fn safe_command(&mut self, _cycle: u64) -> Frames {
        if self.link.last_sync().is_none() {
            // before the run's first SYNC the valve is DISABLED by the bring-up's SDO write,
            // and an RPDO now would start its event timer (the device's command watchdog)
            // long before the core's first command: it would fault
            return Frames::none();
        }
        let word = self
            .controller
            .next(self.status_word, Cia408State::Disabled);
        self.rpdo(word, 0)
    }

    fn on_frame(&mut self, t_rx_ns: u64, frame: &CanFrame) -> DeviceRx {
        let rx = match self.link.on_frame(t_rx_ns, frame) {
            Err(tpdo) => self.on_tpdo(t_rx_ns, &tpdo),
            Ok(true) => DeviceRx::Consumed,
            Ok(false) => DeviceRx::Foreign,
        };
        self.on_check(t_rx_ns);
        rx
    }

    fn on_timeout(&mut self, now_ns: u64) {
        self.link.on_timeout(now_ns);
        self.on_check(now_ns);
    }

    fn poll_timeout(&self) -> Option<u64> {
        self.link.poll_timeout()
    }

    fn poll_transmit(&mut self) -> Option<CanFrame> {
        self.link.poll_transmit()
    }

    fn poll_event(&mut self) -> Option<DeviceEvent> {
        self.link.poll_event()
    }
}

#[cfg(test)]
#[path = "cia408_tests.rs"]
mod tests;
