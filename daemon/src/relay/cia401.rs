//! A CiA 401 I/O module (CANopen) as a device profile: the LVDT conditioner's voltage on an
//! analog input (0x6401 sub n, TPDO1), the pilot amplifier's input on an analog output
//! (0x6411 sub n, RPDO1), each through its calibration (can-protocol's profile); the CiA 301
//! bring-up, SYNC and supervision are `cia301.rs`'s.

use can_protocol::profile::DeviceProfile as Scaling;
use can_protocol::{CanFrame, ValveState};
use canopen::cia401::AnalogChannel;
use canopen::cia401::Calibration;
use timing::RunTiming;

use super::cia301::{rpdo1_pilot_v, Cia301Link, ProfileObjects};
use super::cia408::Cia408Profile;
use super::profile::{
    Axes, AxisSpec, CycleFeedback, DeviceError, DeviceEvent, DeviceProfile, DeviceRx, Frames,
    Refusal, Reject, Stream, ValveAux,
};
use crate::device_settings::{DeviceSettings, DeviceSettingsError, LoadedEds};

/// TPDO1's frames (the analog input), one per SYNC.
pub const FEEDBACK: Stream = Stream(0);

/// The CiA 401 module as the bench drives it (master side, I/O-free).
#[derive(Debug)]
pub struct Cia401Profile {
    link: Cia301Link,
    scaling: Scaling,
    input: AnalogChannel,
    output: AnalogChannel,
    /// The last command enabled the output: a module has no device state of its own, so the
    /// state the bench reports is what it commands (ACTIVE, or DISABLED = 0 V).
    enabled: bool,
}

/// The channels `[device.cia401]` names; their calibrations are can-protocol's (one
/// definition, shared with the emulator and the simulation).
fn channels(scaling: &Scaling) -> (AnalogChannel, AnalogChannel) {
    let cal = |l: can_protocol::profile::Linear| Calibration::new(l.step, l.offset);
    (
        AnalogChannel::input(scaling.cia401.input_channel, cal(scaling.position())),
        AnalogChannel::output(scaling.cia401.output_channel, cal(scaling.pilot())),
    )
}

impl Cia401Profile {
    /// The profile `settings` (validated) describe, with the module's `eds`: both channels
    /// must exist as PDO-mappable INTEGER16 objects, refused by index and name otherwise.
    pub fn new(settings: &DeviceSettings, eds: LoadedEds) -> Result<Self, DeviceSettingsError> {
        let scaling = settings.scaling();
        let (input, output) = channels(&scaling);
        let zero_v = scaling.pilot().to_raw(0.0) as i16;
        let objects = ProfileObjects {
            rpdo: vec![output.mapping_entry()],
            tpdo: vec![input.mapping_entry()],
            writes: vec![],
            check: None,
            // the output to 0 V (the last RPDO acts only at a SYNC, and none follows)
            safe_writes: vec![(output.index(), output.sub, zero_v.to_le_bytes().to_vec())],
        };
        Ok(Self {
            link: Cia301Link::new(settings, eds, objects)?,
            scaling,
            input,
            output,
            enabled: false,
        })
    }

    /// The EDS file and its SHA-256 (hex).
    pub fn eds(&self) -> (&str, &str) {
        self.link.eds()
    }

    /// The one axis: the output's range and step, the input's (from can-protocol's profile;
    /// the same construction as CiA 408's).
    pub fn axis(scaling: &Scaling) -> AxisSpec {
        Cia408Profile::axis(scaling)
    }

    #[cfg(test)]
    fn plan(&self, period_us: u32) -> Result<Vec<canopen::ConfigStep>, canopen::config::PlanError> {
        self.link.plan(period_us)
    }

    fn on_tpdo(&mut self, t_rx_ns: u64, data: &[u8]) -> DeviceRx {
        let [a0, a1] = *data else {
            return DeviceRx::Rejected {
                stream: Some(FEEDBACK),
                counter_seen: false,
                why: Reject::Malformed("TPDO1 is not 2 bytes (analog input 0x6401)"),
            };
        };
        let raw = i16::from_le_bytes([a0, a1]);
        let last_sync = self.link.last_sync();
        let state = if self.enabled {
            ValveState::Active
        } else {
            ValveState::Disabled
        };
        DeviceRx::Periodic {
            stream: FEEDBACK,
            cycle: last_sync,
            alive_lost: None,
            feedback: last_sync.map(|cycle| CycleFeedback {
                cycle,
                t_rx_ns,
                // the Linear the simulation quantises with (bit for bit), not `input`'s
                // Calibration: the same gain and offset, one evaluation order
                positions_m: Axes::one(self.scaling.position().to_physical(i32::from(raw))),
                state,
                aux: ValveAux::UNKNOWN,
            }),
        }
    }
}

impl DeviceProfile for Cia401Profile {
    fn name(&self) -> &'static str {
        "cia401"
    }

    fn axes(&self) -> Axes<AxisSpec> {
        Axes::one(Self::axis(&self.scaling))
    }

    fn begin_bring_up(&mut self, now_ns: u64, timing: &RunTiming) {
        self.enabled = false;
        self.link.note(format!(
            "CiA 401: LVDT on analog input 0x{:04X} sub {} ({} m/count, {} m at 0), pilot on \
             analog output 0x{:04X} sub {} ({} V/count)",
            self.input.index(),
            self.input.sub,
            self.input.calibration.gain,
            self.input.calibration.offset,
            self.output.index(),
            self.output.sub,
            self.output.calibration.gain,
        ));
        self.link.begin_bring_up(now_ns, timing);
    }

    fn poll_bring_up(&mut self) -> Option<Result<(), DeviceError>> {
        self.link.poll_bring_up()
    }

    fn end_run(&mut self, now_ns: u64) {
        self.enabled = false;
        self.link.end_run(now_ns);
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
            "analog output 0x6411 (beyond its range)",
        )?;
        self.enabled = enable;
        let pilot = self.scaling.pilot();
        // within the limit the INT16 holds it: no saturation
        let raw = pilot.to_raw(if enable { v } else { 0.0 }) as i16;
        Ok(self.link.rpdo(&raw.to_le_bytes()))
    }

    fn safe_command(&mut self, _cycle: u64) -> Frames {
        self.enabled = false;
        if self.link.last_sync().is_none() {
            // before the first SYNC the output is at its power-on 0 V, and an RPDO now would
            // start its event timer (the module's command watchdog) before the core's first
            return Frames::none();
        }
        let raw = self.scaling.pilot().to_raw(0.0) as i16;
        self.link.rpdo(&raw.to_le_bytes())
    }

    fn on_frame(&mut self, t_rx_ns: u64, frame: &CanFrame) -> DeviceRx {
        match self.link.on_frame(t_rx_ns, frame) {
            Err(tpdo) => self.on_tpdo(t_rx_ns, &tpdo),
            Ok(true) => DeviceRx::Consumed,
            Ok(false) => DeviceRx::Foreign,
        }
    }

    fn on_timeout(&mut self, now_ns: u64) {
        self.link.on_timeout(now_ns);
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
#[path = "cia401_tests.rs"]
mod tests;
