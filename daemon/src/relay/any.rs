//! The profile chosen at run time (`[device] profile`): one enum over the implementations, so
//! the relay and the bridge stay one concrete type.

use can_protocol::CanFrame;
use timing::RunTiming;

use super::cia401::Cia401Profile;
use super::cia408::Cia408Profile;
use super::profile::{
    Axes, AxisSpec, DeviceError, DeviceEvent, DeviceProfile, DeviceRx, Frames, Refusal, Stream,
};
use super::spoolbench::SpoolbenchProfile;
use crate::device_settings::{DeviceSettings, DeviceSettingsError};

/// One of the bench's device profiles.
#[derive(Debug)]
// one value per daemon, driven in place (never moved per cycle): boxing our profile would only
// add an indirection to every frame
#[allow(clippy::large_enum_variant)]
pub enum AnyProfile {
    Spoolbench(SpoolbenchProfile),
    Cia408(Box<Cia408Profile>),
    Cia401(Box<Cia401Profile>),
}

impl AnyProfile {
    /// The profile `[device]` names (its EDS loaded and checked for a CANopen one).
    pub fn from_settings(s: &DeviceSettings, axes: usize) -> Result<Self, DeviceSettingsError> {
        s.validate()?;
        use can_protocol::profile::Profile;
        Ok(match s.profile {
            Profile::Spoolbench => {
                let p = SpoolbenchProfile::with_axes(axes).map_err(|e| DeviceSettingsError {
                    field: "axes",
                    problem: e.to_string(),
                })?;
                AnyProfile::Spoolbench(p.with_pressures_every(s.pressures_every))
            }
            Profile::Cia408 => {
                AnyProfile::Cia408(Box::new(Cia408Profile::new(s, s.load_eds()?, axes)?))
            }
            Profile::Cia401 => {
                AnyProfile::Cia401(Box::new(Cia401Profile::new(s, s.load_eds()?, axes)?))
            }
        })
    }

    /// A CANopen profile's EDS file and SHA-256 (for the run log); None for ours.
    pub fn canopen_eds(&self) -> Option<(&str, &str)> {
        match self {
            AnyProfile::Spoolbench(_) => None,
            AnyProfile::Cia408(p) => Some(p.eds()),
            AnyProfile::Cia401(p) => Some(p.eds()),
        }
    }
}

macro_rules! each {
    ($self:ident, $p:ident => $e:expr) => {
        match $self {
            AnyProfile::Spoolbench($p) => $e,
            AnyProfile::Cia408($p) => $e,
            AnyProfile::Cia401($p) => $e,
        }
    };
}

impl DeviceProfile for AnyProfile {
    fn name(&self) -> &'static str {
        each!(self, p => p.name())
    }
    fn axes(&self) -> Axes<AxisSpec> {
        each!(self, p => p.axes())
    }
    fn begin_bring_up(&mut self, now_ns: u64, timing: &RunTiming) {
        each!(self, p => p.begin_bring_up(now_ns, timing))
    }
    fn poll_bring_up(&mut self) -> Option<Result<(), DeviceError>> {
        each!(self, p => p.poll_bring_up())
    }
    fn end_run(&mut self, now_ns: u64) {
        each!(self, p => p.end_run(now_ns))
    }
    fn is_closing(&self) -> bool {
        each!(self, p => p.is_closing())
    }
    fn trigger(&mut self, cycle: u64) -> Frames {
        each!(self, p => p.trigger(cycle))
    }
    fn command(
        &mut self,
        cycle: u64,
        enable: bool,
        pilot_v: &Axes<f64>,
    ) -> Result<Frames, Refusal> {
        each!(self, p => p.command(cycle, enable, pilot_v))
    }
    fn safe_command(&mut self, cycle: u64) -> Frames {
        each!(self, p => p.safe_command(cycle))
    }
    fn on_frame(&mut self, t_rx_ns: u64, frame: &CanFrame) -> DeviceRx {
        each!(self, p => p.on_frame(t_rx_ns, frame))
    }
    fn on_timeout(&mut self, now_ns: u64) {
        each!(self, p => p.on_timeout(now_ns))
    }
    fn poll_timeout(&self) -> Option<u64> {
        each!(self, p => p.poll_timeout())
    }
    fn poll_transmit(&mut self) -> Option<CanFrame> {
        each!(self, p => p.poll_transmit())
    }
    fn poll_event(&mut self) -> Option<DeviceEvent> {
        each!(self, p => p.poll_event())
    }
    fn stream_every(&self, stream: Stream) -> u64 {
        each!(self, p => p.stream_every(stream))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use can_protocol::profile::Profile;

    fn of(profile: Profile) -> DeviceSettings {
        DeviceSettings {
            profile,
            ..DeviceSettings::default()
        }
    }

    #[test]
    fn two_axes_run_on_every_profile_and_three_are_refused_by_name() {
        for profile in Profile::ALL {
            let p = AnyProfile::from_settings(&of(profile), 2).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(p.axes().len(), 2, "{profile}");
            let names: Vec<_> = p.axes().as_slice().iter().map(|a| a.name).collect();
            assert_eq!(names, ["spool0", "spool1"], "{profile}");
            let e = AnyProfile::from_settings(&of(profile), 3).unwrap_err();
            assert_eq!(e.field, "axes", "{profile}: {e}");
        }
        // CiA 408: a valve per axis, node_id + slot; slot 1 may not be the master's node
        let mut s = of(Profile::Cia408);
        s.master_node_id = s.node_id + 1;
        let e = AnyProfile::from_settings(&s, 2).unwrap_err();
        assert_eq!(e.field, "device.node_id", "{e}");
        assert!(e.problem.contains("master"), "{e}");
        s.master_node_id = 1;
        s.node_id = 127;
        let e = AnyProfile::from_settings(&s, 2).unwrap_err();
        assert!(e.problem.contains("node 128"), "{e}");
    }
}
