//! A CiA 401 I/O module (CANopen) as a device profile: per axis (slot i of the bench's
//! `[[axes]]`), the LVDT conditioner's voltage on analog input 0x6401 sub `input_channel + i`
//! and the pilot amplifier's input on analog output 0x6411 sub `output_channel + i`, all axes'
//! inputs in TPDO1 and outputs in RPDO1 (INTEGER16 each: two axes fill 4 bytes), each through
//! its calibration (can-protocol's profile); the CiA 301 bring-up, SYNC and supervision are
//! `cia301.rs`'s.

use can_protocol::profile::DeviceProfile as Scaling;
use can_protocol::{CanFrame, ValveState};
use canopen::cia401::AnalogChannel;
use canopen::cia401::Calibration;
use timing::RunTiming;

use super::cia301::{Cia301Link, ProfileObjects};
use super::cia408::Cia408Profile;
use super::pdo_data::rpdo1_pilots_v;
use super::profile::{
    Axes, AxisSpec, CycleFeedback, DeviceError, DeviceEvent, DeviceProfile, DeviceRx, Frames,
    Refusal, Reject, Stream, ValveAux, AXIS_NAMES, MAX_AXES,
};
use crate::device_settings::{DeviceSettings, DeviceSettingsError, LoadedEds};

/// TPDO1's frames (the analog inputs), one per SYNC.
pub const FEEDBACK: Stream = Stream(0);

/// One axis's channels: the LVDT's analog input, the pilot's analog output.
#[derive(Debug, Clone, Copy)]
struct AxisChannels {
    input: AnalogChannel,
    output: AnalogChannel,
}

/// The CiA 401 module as the bench drives it (master side, I/O-free).
#[derive(Debug)]
pub struct Cia401Profile {
    link: Cia301Link,
    scaling: Scaling,
    /// Axis i's channels (slot i), in PDO order.
    channels: Vec<AxisChannels>,
    /// The last command enabled the outputs: a module has no device state of its own, so the
    /// state the bench reports is what it commands (ACTIVE, or DISABLED = 0 V).
    enabled: bool,
}

/// The channels of `axes` axes from `[device.cia401]`'s first ones (slot i: the first + i);
/// their calibrations are can-protocol's (one definition, shared with the emulator and the
/// simulation). Each must exist in `eds` (refused naming the axis's slot and the object).
fn channels(
    scaling: &Scaling,
    axes: usize,
    eds: &LoadedEds,
) -> Result<Vec<AxisChannels>, DeviceSettingsError> {
    if !(1..=MAX_AXES).contains(&axes) {
        return Err(DeviceSettingsError {
            field: "axes",
            problem: format!("{axes} axes; the CiA 401 profile carries 1..={MAX_AXES}"),
        });
    }
    let cal = |l: can_protocol::profile::Linear| Calibration::new(l.step, l.offset);
    let c = &scaling.cia401;
    (0..axes)
        .map(|slot| {
            let sub = |first: u8, what: &str| {
                u8::try_from(usize::from(first) + slot)
                    .ok()
                    .filter(|&s| s <= 254)
                    .ok_or_else(|| DeviceSettingsError {
                        field: "axes",
                        problem: format!(
                            "axis slot {slot}: {what} channel {first} + {slot} is beyond \
                             sub-index 254"
                        ),
                    })
            };
            let ch = AxisChannels {
                input: AnalogChannel::input(
                    sub(c.input_channel, "input")?,
                    cal(scaling.position()),
                ),
                output: AnalogChannel::output(
                    sub(c.output_channel, "output")?,
                    cal(scaling.pilot()),
                ),
            };
            for (what, a) in [
                ("the LVDT's analog input", ch.input),
                ("the pilot's analog output", ch.output),
            ] {
                if eds.od.variable(a.index(), a.sub).is_none() {
                    return Err(DeviceSettingsError {
                        field: "device.eds",
                        problem: format!(
                            "{}: axis slot {slot}: {what} {} is missing (the first channel + \
                             the slot: [device.cia401] and [[axes]] slot)",
                            eds.file,
                            eds.od.describe(a.index(), a.sub)
                        ),
                    });
                }
            }
            Ok(ch)
        })
        .collect()
}

impl Cia401Profile {
    /// The profile `settings` (validated) describe for `axes` axes, with the module's `eds`:
    /// every axis's channels must exist as PDO-mappable INTEGER16 objects, refused by slot,
    /// index and name otherwise.
    pub fn new(
        settings: &DeviceSettings,
        eds: LoadedEds,
        axes: usize,
    ) -> Result<Self, DeviceSettingsError> {
        let scaling = settings.scaling();
        let channels = channels(&scaling, axes, &eds)?;
        let zero_v = scaling.pilot().to_raw(0.0) as i16;
        let objects = ProfileObjects {
            rpdo: channels.iter().map(|c| c.output.mapping_entry()).collect(),
            tpdo: channels.iter().map(|c| c.input.mapping_entry()).collect(),
            writes: vec![],
            check: None,
            // the outputs to 0 V (the last RPDO acts only at a SYNC, and none follows)
            safe_writes: channels
                .iter()
                .map(|c| {
                    (
                        c.output.index(),
                        c.output.sub,
                        zero_v.to_le_bytes().to_vec(),
                    )
                })
                .collect(),
        };
        Ok(Self {
            link: Cia301Link::new(settings, eds, objects)?,
            scaling,
            channels,
            enabled: false,
        })
    }

    /// The EDS file and its SHA-256 (hex).
    pub fn eds(&self) -> (&str, &str) {
        self.link.eds()
    }

    /// One axis: the output's range and step, the input's (from can-protocol's profile; the
    /// same construction as CiA 408's). Every axis of the module has the same.
    pub fn axis(scaling: &Scaling) -> AxisSpec {
        Cia408Profile::axis(scaling)
    }

    #[cfg(test)]
    fn plan(&self, period_us: u32) -> Result<Vec<canopen::ConfigStep>, canopen::config::PlanError> {
        self.link.plan(period_us)
    }

    /// RPDO1 with each axis's raw output (on the stack: a command allocates nothing).
    fn rpdo(&self, raw: impl Iterator<Item = i16>) -> Frames {
        let mut data = [0u8; 2 * MAX_AXES];
        let mut len = 0;
        for (slot, r) in data.chunks_exact_mut(2).zip(raw) {
            slot.copy_from_slice(&r.to_le_bytes());
            len += 2;
        }
        self.link.rpdo(&data[..len])
    }

    fn on_tpdo(&mut self, t_rx_ns: u64, data: &[u8]) -> DeviceRx {
        if data.len() != 2 * self.channels.len() {
            return DeviceRx::Rejected {
                stream: Some(FEEDBACK),
                counter_seen: false,
                why: Reject::Malformed(if self.channels.len() == 1 {
                    "TPDO1 is not 2 bytes (analog input 0x6401)"
                } else {
                    "TPDO1 is not 2 bytes per axis (analog inputs 0x6401)"
                }),
            };
        }
        // the Linear the simulation quantises with (bit for bit), not the channels'
        // Calibration: the same gain and offset, one evaluation order
        let position = self.scaling.position();
        let mut positions = [0.0; MAX_AXES];
        for (p, b) in positions.iter_mut().zip(data.chunks_exact(2)) {
            *p = position.to_physical(i32::from(i16::from_le_bytes([b[0], b[1]])));
        }
        let positions = &positions[..self.channels.len()];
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
                // 1..=MAX_AXES channels (checked at construction)
                positions_m: Axes::from_slice(positions).unwrap_or_else(|| Axes::one(positions[0])),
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
        Self::axis(&self.scaling).named(self.channels.len())
    }

    fn begin_bring_up(&mut self, now_ns: u64, timing: &RunTiming) {
        self.enabled = false;
        let many = self.channels.len() > 1;
        for (slot, c) in self.channels.clone().iter().enumerate() {
            let axis = if many {
                format!(" axis {} (slot {slot})", AXIS_NAMES[slot])
            } else {
                String::new()
            };
            self.link.note(format!(
                "CiA 401{axis}: LVDT on analog input 0x{:04X} sub {} ({} m/count, {} m at 0), \
                 pilot on analog output 0x{:04X} sub {} ({} V/count)",
                c.input.index(),
                c.input.sub,
                c.input.calibration.gain,
                c.input.calibration.offset,
                c.output.index(),
                c.output.sub,
                c.output.calibration.gain,
            ));
        }
        self.link.begin_bring_up(now_ns, timing);
    }

    fn poll_bring_up(&mut self) -> Option<Result<(), DeviceError>> {
        self.link.poll_bring_up()
    }

    fn end_run(&mut self, now_ns: u64) {
        self.enabled = false;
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
        let v = rpdo1_pilots_v(
            pilot_v,
            self.channels.len(),
            self.scaling.pilot_limit_v(),
            "analog output 0x6411 (beyond its range)",
        )?;
        self.enabled = enable;
        let pilot = self.scaling.pilot();
        // within the limit the INT16 holds it: no saturation
        let raw = v
            .as_slice()
            .iter()
            .map(|&v| pilot.to_raw(if enable { v } else { 0.0 }) as i16);
        Ok(self.rpdo(raw))
    }

    fn safe_command(&mut self, _cycle: u64) -> Frames {
        self.enabled = false;
        if self.link.last_sync().is_none() {
            // before the first SYNC the output is at its power-on 0 V, and an RPDO now would
            // start its event timer (the module's command watchdog) before the core's first
            return Frames::none();
        }
        let raw = self.scaling.pilot().to_raw(0.0) as i16;
        self.rpdo(self.channels.iter().map(|_| raw))
    }

    fn on_frame(&mut self, t_rx_ns: u64, frame: &CanFrame) -> DeviceRx {
        match self.link.on_frame(t_rx_ns, frame) {
            Err(tpdo) => self.on_tpdo(t_rx_ns, tpdo.as_slice()),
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
