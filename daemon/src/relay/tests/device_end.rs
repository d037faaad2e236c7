//! The end of a run with a device that has end-of-run steps (a CiA 408 valve, the plant
//! emulator's `CanopenValve`): the run is summarised only when its SDO writes and NMT are done,
//! so they are in the run's log; a shutdown that cannot wait says which were not done.

use std::path::Path;

use can_protocol::profile::Profile;
use plant_emulator::canopen_valve::CanopenValve;
use plant_emulator::emulator::EmulatorConfig;

use super::super::cia408::Cia408Profile;
use super::*;
use crate::canopen_link::{from_can, to_can};
use crate::device_settings::DeviceSettings;

/// The relay on a CiA 408 profile, the emulated valve, and how many of the relay's frames the
/// valve has been handed.
struct Bench {
    h: Harness<Cia408Profile>,
    valve: CanopenValve,
    delivered: usize,
}

impl Bench {
    fn new() -> Self {
        let s = DeviceSettings {
            profile: Profile::Cia408,
            ..DeviceSettings::default()
        };
        let p = Cia408Profile::new(&s, s.load_eds().unwrap(), 1).unwrap();
        let cfg = EmulatorConfig::parse("[device]\nprofile = \"cia408\"", Path::new("plant.toml"))
            .unwrap();
        let mut valve = CanopenValve::new(&cfg).unwrap();
        valve.power_on(0);
        while valve.poll_transmit().is_some() {}
        Self {
            h: Harness::of(p, Supervision::default()),
            valve,
            delivered: 0,
        }
    }

    /// Frames both ways until the bus is quiet.
    fn exchange(&mut self) {
        loop {
            let mut moved = false;
            while let Some(t) = self.h.sent.get(self.delivered) {
                if let Some(f) = from_can(&t.frame) {
                    self.valve.handle_frame(self.h.now, &f);
                }
                self.delivered += 1;
                moved = true;
            }
            while let Some(f) = self.valve.poll_transmit() {
                self.h.frame(to_can(&f));
                moved = true;
            }
            if !moved {
                return;
            }
        }
    }

    /// Both sides' timers, then the bus, for `ms` of virtual time in 1 ms steps.
    fn run_for(&mut self, ms: u64) {
        for _ in 0..ms {
            self.h.now += T_NS;
            if self.valve.poll_timeout().is_some_and(|t| t <= self.h.now) {
                self.valve.handle_timeout(self.h.now);
            }
            if self.h.relay.poll_timeout().is_some_and(|t| t <= self.h.now) {
                self.h.relay.on_timeout(self.h.now);
                self.h.drain();
            }
            self.exchange();
        }
    }

    fn ended(&self) -> bool {
        self.h
            .actions
            .iter()
            .any(|a| matches!(a, Action::RunEnded(_)))
    }

    /// A run brought up, `cycles` cycles closed through the valve, and the core's FINAL.
    fn run_and_finish(&mut self, cycles: u64) {
        self.h.relay.start_run(self.h.now, request(1.0)).unwrap();
        self.h.drain();
        for _ in 0..5_000 {
            if self
                .h
                .actions
                .iter()
                .any(|a| matches!(a, Action::StartCore))
            {
                break;
            }
            self.run_for(1);
        }
        assert!(
            self.h
                .actions
                .iter()
                .any(|a| matches!(a, Action::StartCore)),
            "bring-up: {:?}",
            self.h.events("device")
        );
        self.h.relay.core_started(self.h.now);
        self.h.drain();
        for k in 0..cycles {
            self.h.cycle_start(k);
            self.exchange();
            let y = self.h.fed.last().map_or(0.0, |f| f.position_m[0]);
            self.h.core_sends(&command(k, y, 0.5));
            self.exchange();
        }
        let final_cmd = Command {
            run_id: RUN_ID,
            flags: command_flags::FINAL,
            ..Command::SAFE
        };
        self.h.core_sends(&final_cmd);
        self.h.relay.on_stats(self.h.now, &stats(true));
        self.h.drain();
    }

    /// The run's events as `code: text`, in the log's order.
    fn events(&self) -> Vec<String> {
        self.h
            .log
            .iter()
            .filter_map(|r| match r {
                LogRecord::Event(e) => Some(format!("{}: {}", e.code.as_str(), e.text)),
                _ => None,
            })
            .collect()
    }
}

#[test]
fn the_run_is_summarised_after_its_device_end_steps_which_are_in_its_log() {
    let mut b = Bench::new();
    b.run_and_finish(20);
    // the safe write is on its way, unanswered: the run is not over yet
    assert!(!b.ended(), "{:?}", b.events());
    assert!(b.h.relay.is_busy());
    b.exchange();
    b.run_for(10);
    assert!(b.ended(), "{:?}", b.events());
    assert_eq!(b.valve.nmt_state(), canopen::NmtState::PreOperational);
    let ev = b.events();
    let stop = ev.iter().position(|t| t.starts_with("run_stop: ")).unwrap();
    let after: Vec<&String> = ev[stop..].iter().collect();
    let node = DeviceSettings::default().node_id;
    for step in [
        "device: end of run: SDO write 0x6040 sub 0: done".to_owned(),
        "device: end of run: SDO write 0x1016 sub 1: done".to_owned(),
        format!("device: end of run: node {node}: NMT enter pre-operational"),
    ] {
        assert!(after.iter().any(|t| **t == step), "{step}: {ev:?}");
    }
    assert!(!ev.iter().any(|t| t.contains("not finished")), "{ev:?}");
    assert_eq!(b.h.run_end().reason.to_string(), "completed");
}

#[test]
fn a_shutdown_that_cannot_wait_logs_the_end_steps_not_done_and_summarises_the_run() {
    let mut b = Bench::new();
    b.run_and_finish(5);
    assert!(!b.ended());
    // the valve never hears the safe write: the daemon gives up on it
    b.h.relay
        .abandon_closing(b.h.now, "the daemon is shutting down");
    b.h.drain();
    assert!(b.ended());
    assert!(!b.h.relay.is_busy());
    let ev = b.events();
    let stop = ev.iter().position(|t| t.starts_with("run_stop: ")).unwrap();
    assert_eq!(
        ev[stop + 1..],
        [
            "device: end of run: not finished (the daemon is shutting down): no step after the \
          notes above was done; the device may still be operational"
                .to_owned()
        ]
    );
}
