//! A two-axis device on the relay: both positions forwarded in one Feedback, both pilots sent in
//! the cycle's command, both axes logged; a run whose axis count the profile does not carry is
//! refused by name.

use can_protocol::{CanFrame, CanId, ValveState};
use ipc_contract::MAX_AXES;

use super::super::profile::{
    Axes, AxisSpec, CycleFeedback, DeviceError, DeviceEvent, DeviceRx, Frames, Refusal, SensorSpec,
    Stream, ValveAux,
};
use super::super::spoolbench::SpoolbenchProfile;
use super::*;
use crate::config::Supervision;

const TRIGGER: u16 = 0x80;
const FEEDBACK: u16 = 0x181;
/// Axis i's command frame is `COMMAND + i`: [enable, pilot as f32 LE].
const COMMAND: u16 = 0x201;

/// A test device of `axes` axes, PDO-like: one trigger frame, one feedback frame with every
/// position as an f32 (its cycle the last trigger's), one command frame per axis.
struct TestAxes {
    axes: usize,
    last_trigger: Option<u64>,
    bring_up: Option<Result<(), DeviceError>>,
}

impl TestAxes {
    fn new(axes: usize) -> Self {
        Self {
            axes,
            last_trigger: None,
            bring_up: None,
        }
    }

    fn frame(id: u16, data: &[u8]) -> CanFrame {
        CanFrame::new_data(CanId::Standard(id), data).unwrap()
    }
}

impl DeviceProfile for TestAxes {
    fn name(&self) -> &'static str {
        "test-axes"
    }
    fn axes(&self) -> Axes<AxisSpec> {
        let axis = SpoolbenchProfile::axis();
        let spec = AxisSpec {
            sensor: SensorSpec {
                limit_m: 1.0,
                resolution_m: 1e-9,
            },
            ..axis
        };
        Axes::from_slice(&[spec; MAX_AXES][..self.axes]).unwrap()
    }
    fn begin_bring_up(&mut self, _now_ns: u64, _timing: &RunTiming) {
        self.bring_up = Some(Ok(()));
    }
    fn poll_bring_up(&mut self) -> Option<Result<(), DeviceError>> {
        self.bring_up.take()
    }
    fn end_run(&mut self, _now_ns: u64) {}
    fn trigger(&mut self, cycle: u64) -> Frames {
        self.last_trigger = Some(cycle);
        Frames::one(Self::frame(TRIGGER, &[cycle as u8]))
    }
    fn command(
        &mut self,
        _cycle: u64,
        enable: bool,
        pilot_v: &Axes<f64>,
    ) -> Result<Frames, Refusal> {
        Refusal::unless_axes(pilot_v, self.axes)?;
        let mut frames = Frames::none();
        for (i, v) in pilot_v.as_slice().iter().enumerate() {
            let mut data = [u8::from(enable), 0, 0, 0, 0];
            data[1..].copy_from_slice(&(*v as f32).to_le_bytes());
            frames.push(Self::frame(COMMAND + i as u16, &data));
        }
        Ok(frames)
    }
    fn safe_command(&mut self, cycle: u64) -> Frames {
        self.command(
            cycle,
            false,
            &Axes::from_slice(&[0.0; MAX_AXES][..self.axes]).unwrap(),
        )
        .unwrap_or_else(|_| Frames::none())
    }
    fn on_frame(&mut self, t_rx_ns: u64, frame: &CanFrame) -> DeviceRx {
        if frame.id() != CanId::Standard(FEEDBACK) {
            return DeviceRx::Foreign;
        }
        let positions: Vec<f64> = frame
            .data()
            .chunks_exact(4)
            .map(|b| f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])))
            .collect();
        DeviceRx::Periodic {
            stream: Stream(0),
            cycle: self.last_trigger,
            alive_lost: None,
            feedback: self.last_trigger.map(|cycle| CycleFeedback {
                cycle,
                t_rx_ns,
                positions_m: Axes::from_slice(&positions).unwrap(),
                state: ValveState::Active,
                aux: ValveAux::UNKNOWN,
            }),
        }
    }
    fn on_timeout(&mut self, _now_ns: u64) {}
    fn poll_timeout(&self) -> Option<u64> {
        None
    }
    fn poll_transmit(&mut self) -> Option<CanFrame> {
        None
    }
    fn poll_event(&mut self) -> Option<DeviceEvent> {
        None
    }
}

fn feedback_frame(positions_m: &[f32]) -> CanFrame {
    let data: Vec<u8> = positions_m.iter().flat_map(|p| p.to_le_bytes()).collect();
    TestAxes::frame(FEEDBACK, &data)
}

fn two_axis_run() -> Harness<TestAxes> {
    let mut h = Harness::of(TestAxes::new(2), Supervision::default());
    let req = RunRequest {
        axes: 2,
        ..request(1.0)
    };
    h.relay.start_run(h.now, req).unwrap();
    h.drain();
    assert!(
        matches!(h.actions.last(), Some(Action::StartCore)),
        "{:?}",
        h.actions
    );
    h.relay.core_started(h.now);
    h.drain();
    h
}

/// The pilots of the device's last command frames (axis order) and their enable bytes.
fn pilots_sent(h: &Harness<TestAxes>) -> Vec<(u16, bool, f32)> {
    let mut out: Vec<(u16, bool, f32)> = h
        .sent
        .iter()
        .rev()
        .take(2)
        .map(|t| {
            let d = t.frame.data();
            let id = t.frame.id().raw() as u16;
            (id, d[0] == 1, f32::from_le_bytes([d[1], d[2], d[3], d[4]]))
        })
        .collect();
    out.reverse();
    out
}

fn two_axis_command(k: u64, pilots_v: [f64; 2], positions_m: [f64; 2]) -> Command {
    let mut cmd = command(k, positions_m[0], pilots_v[0]);
    cmd.axes = 2;
    cmd.axis[1].pilot_v = pilots_v[1];
    cmd.axis[1].position_m = positions_m[1];
    cmd.axis[1].ref_position_m = -REF_M;
    cmd
}

#[test]
fn both_axes_go_to_the_core_and_back_to_the_device_and_into_the_log() {
    let mut h = two_axis_run();
    h.cycle_start(0);
    h.frame(feedback_frame(&[1.5e-3, -2.5e-3]));
    let fb = *h.fed.last().expect("feedback forwarded");
    assert_eq!((fb.cycle, fb.axes, fb.measured), (0, 2, 0b11));
    assert_eq!(fb.position_of(0), Some(f64::from(1.5e-3f32)));
    assert_eq!(fb.position_of(1), Some(f64::from(-2.5e-3f32)));
    h.core_sends(&two_axis_command(
        0,
        [2.0, -3.0],
        [fb.position_m[0], fb.position_m[1]],
    ));
    assert_eq!(
        pilots_sent(&h),
        vec![(COMMAND, true, 2.0), (COMMAND + 1, true, -3.0)]
    );
    // axis 0's record with the cycle's timing, then axis 1's
    let control: Vec<mcap_log::CycleRecord> = h
        .log
        .iter()
        .filter_map(|r| match r {
            LogRecord::Cycle(c, _) | LogRecord::AxisCycle(c) => Some(*c),
            _ => None,
        })
        .collect();
    assert_eq!(control.len(), 2);
    assert_eq!((control[0].axis, control[0].pilot_command_v), (0, 2.0));
    assert_eq!((control[1].axis, control[1].pilot_command_v), (1, -3.0));
    assert_eq!(control[1].ref_position_m, -REF_M);
    assert!(control
        .iter()
        .all(|c| c.cycle == 0 && c.enabled && !c.stale));
}

#[test]
fn a_non_finite_pilot_on_one_axis_sends_the_safe_command_on_both() {
    let mut h = two_axis_run();
    h.cycle_start(0);
    h.frame(feedback_frame(&[0.0, 0.0]));
    h.core_sends(&two_axis_command(0, [2.0, f64::NAN], [0.0, 0.0]));
    assert_eq!(
        pilots_sent(&h),
        vec![(COMMAND, false, 0.0), (COMMAND + 1, false, 0.0)]
    );
}

#[test]
fn a_run_whose_axes_the_profile_does_not_carry_is_refused_by_name() {
    // our own protocol's profile as built for one spool (`SpoolbenchProfile::new`)
    let mut h = Harness::new();
    let req = RunRequest {
        axes: 2,
        ..request(1.0)
    };
    let e = h.relay.start_run(h.now, req).unwrap_err().to_string();
    assert!(
        e.contains("2 axes asked") && e.contains("spoolbench profile carries 1"),
        "{e}"
    );
    assert!(!h.relay.is_busy());
    let mut h = Harness::of(TestAxes::new(2), Supervision::default());
    let e = h
        .relay
        .start_run(h.now, request(1.0))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("1 axes asked") && e.contains("test-axes profile carries 2"),
        "{e}"
    );
}
