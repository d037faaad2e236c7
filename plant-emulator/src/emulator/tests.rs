//! The emulator against a plant driven the offline simulation's way, and its state machine.

use super::*;
use ::timing::RunTiming;
use can_protocol::codec::PilotCommand;
use can_protocol::scale::quantise_position;
use valve_model::ValvePlant;

fn cmd(cycle: u64, enable: bool, pilot_v: f64) -> PilotCommand {
    PilotCommand::new(cycle as u32, enable, pilot_v).unwrap()
}

/// A command sequence that moves the spool and saturates now and then.
fn u_of(k: u64) -> f64 {
    can_protocol::scale::quantise_pilot(12.0 * ((k as f64) * 0.2).sin())
}

const RATE_HZ: f64 = 2000.0;

fn timing() -> RunTiming {
    RunTiming::new(RATE_HZ).unwrap()
}

fn cfg(delay_periods: f64) -> EmulatorConfig {
    EmulatorConfig {
        rate_hz: Some(RATE_HZ),
        delay_periods,
        ..EmulatorConfig::default()
    }
}

#[test]
fn on_time_commands_reproduce_the_offline_timing_model_bit_for_bit() {
    for delay in [1.0, 0.5, 0.0] {
        let cfg = cfg(delay);
        let mut emu = Emulator::new(cfg.clone()).unwrap();
        let mut plant = ValvePlant::new(cfg.plant).unwrap();
        let (period_s, delay_s) = (timing().period_s(), timing().delay_s(delay));
        let mut u_prev = 0.0;
        for k in 0..400u64 {
            let reply = emu.on_sync(k as u32).unwrap();
            let y = quantise_position(plant.lvdt_position_m());
            assert!(y.abs() < 0.02, "test leaves the bus range");
            assert_eq!(reply.feedback.position_m(), y, "cycle {k}, delay {delay}");
            let u = u_of(k);
            assert_eq!(
                emu.on_command(&cmd(k, true, u.clamp(-10.0, 10.0))),
                CommandOutcome::OnTime
            );
            plant
                .advance_cycle(timing().t_s(k), period_s, delay_s, u_prev, u)
                .unwrap();
            u_prev = u;
        }
        assert_eq!(emu.counters().commands_on_time, 400);
        assert_eq!(emu.counters().commands_late, 0);
        assert_eq!(emu.state(), ValveState::Active);
    }
}

#[test]
fn a_late_command_is_counted_and_the_previous_one_stays_in_force() {
    let cfg = cfg(1.0);
    let mut emu = Emulator::new(cfg.clone()).unwrap();
    let mut plant = ValvePlant::new(cfg.plant).unwrap();
    let period_s = timing().period_s();
    emu.on_sync(0).unwrap();
    emu.on_command(&cmd(0, true, 2.0));
    plant
        .advance_cycle(0.0, period_s, period_s, 0.0, 2.0)
        .unwrap();
    emu.on_sync(1).unwrap();
    // command 1 misses Sync(2): 2 V stays in force for cycle 1
    plant
        .advance_cycle(period_s, period_s, period_s, 2.0, 2.0)
        .unwrap();
    let r = emu.on_sync(2).unwrap();
    assert_eq!(emu.on_command(&cmd(1, true, -3.0)), CommandOutcome::Late);
    assert_eq!(
        r.feedback.position_m(),
        quantise_position(plant.lvdt_position_m())
    );
    assert_eq!(emu.counters().commands_late, 1);
    assert_eq!(emu.counters().commands_missing, 1);
    assert_eq!(emu.state(), ValveState::Hold);
    assert_eq!(emu.on_command(&cmd(2, true, 1.0)), CommandOutcome::OnTime);
    assert_eq!(emu.state(), ValveState::Active);
}

#[test]
fn skipped_syncs_are_integrated_with_the_command_in_force() {
    let cfg = cfg(1.0);
    let mut emu = Emulator::new(cfg.clone()).unwrap();
    let mut plant = ValvePlant::new(cfg.plant).unwrap();
    let period_s = timing().period_s();
    emu.on_sync(0).unwrap();
    emu.on_command(&cmd(0, true, 4.0));
    plant
        .advance_cycle(0.0, period_s, period_s, 0.0, 4.0)
        .unwrap();
    for c in 1..3u64 {
        plant
            .advance_cycle(timing().t_s(c), period_s, period_s, 4.0, 4.0)
            .unwrap();
    }
    let r = emu.on_sync(3).unwrap();
    assert_eq!(
        r.feedback.position_m(),
        quantise_position(plant.lvdt_position_m())
    );
    assert_eq!(emu.counters().syncs_skipped, 2);
}

#[test]
fn watchdog_faults_and_only_an_explicit_disable_re_enables() {
    let mut cfg = cfg(1.0);
    cfg.watchdog_cycles = 3;
    let mut emu = Emulator::new(cfg.clone()).unwrap();
    emu.on_sync(0).unwrap();
    emu.on_command(&cmd(0, true, 1.0));
    // Sync(1) closes cycle 0 (commanded); Syncs 2, 3, 4 close three cycles without one
    for k in 1..=3 {
        emu.on_sync(k).unwrap();
        assert_ne!(emu.state(), ValveState::Fault, "tripped early at Sync({k})");
    }
    emu.on_sync(4).unwrap();
    assert_eq!(emu.state(), ValveState::Fault);
    assert_eq!(emu.fault(), FaultCode::CommandWatchdog);
    assert_eq!(emu.status().fault, FaultCode::CommandWatchdog);
    assert_eq!(emu.plant().pilot_acting_v(), 0.0);
    // enabled commands are refused in Fault
    assert_eq!(emu.on_command(&cmd(4, true, 1.0)), CommandOutcome::Refused);
    emu.on_sync(5).unwrap();
    assert_eq!(emu.state(), ValveState::Fault);
    // a new run does not clear it either
    emu.on_sync(0).unwrap();
    assert_eq!(emu.state(), ValveState::Fault);
    assert_eq!(
        emu.on_command(&cmd(0, false, 0.0)),
        CommandOutcome::Disabled
    );
    assert_eq!(emu.state(), ValveState::Disabled);
    emu.on_sync(1).unwrap();
    assert_eq!(emu.on_command(&cmd(1, true, 1.0)), CommandOutcome::OnTime);
    assert_eq!(emu.state(), ValveState::Active);
    assert_eq!(emu.counters().watchdog_faults, 1);
}

#[test]
fn wall_clock_watchdog_trips_only_when_enabled() {
    let mut emu = Emulator::new(cfg(1.0)).unwrap();
    emu.on_sync(0).unwrap();
    let waiting = emu.state();
    assert!(!emu.on_command_timeout());
    emu.on_command(&cmd(0, true, 1.0));
    assert!(emu.on_command_timeout());
    assert_eq!(emu.state(), ValveState::Fault);
    // both silences recorded, with the state that decided whether to trip
    let s = emu.command_silences();
    assert_eq!(emu.counters().command_silences, 2);
    assert_eq!((s[0].state, s[0].tripped), (waiting.name(), false));
    assert_eq!(
        (s[1].state, s[1].tripped, s[1].after_sync),
        ("Active", true, Some(0))
    );
    assert_eq!(emu.counters().watchdog_faults, 1);
}

#[test]
fn a_sync_back_at_zero_restarts_the_plant() {
    let cfg = cfg(1.0);
    let mut emu = Emulator::new(cfg.clone()).unwrap();
    let y0 = emu.on_sync(0).unwrap().feedback.position_m();
    for k in 0..50u64 {
        emu.on_command(&cmd(k, true, 5.0));
        emu.on_sync(k as u32 + 1).unwrap();
    }
    assert_ne!(quantise_position(emu.plant().lvdt_position_m()), y0);
    let again = emu.on_sync(0).unwrap().feedback.position_m();
    assert_eq!(again, y0);
    assert_eq!(emu.state(), ValveState::Disabled);
    assert_eq!(emu.counters().runs, 2);
}

#[test]
fn future_and_duplicate_commands_are_refused() {
    let mut emu = Emulator::new(cfg(1.0)).unwrap();
    emu.on_sync(10).unwrap();
    assert_eq!(emu.on_command(&cmd(11, true, 1.0)), CommandOutcome::Future);
    assert_eq!(emu.on_command(&cmd(10, true, 1.0)), CommandOutcome::OnTime);
    assert_eq!(
        emu.on_command(&cmd(10, true, 2.0)),
        CommandOutcome::Duplicate
    );
    assert_eq!(emu.counters().commands_future, 1);
    assert_eq!(emu.counters().commands_duplicate, 1);
}

#[test]
fn skipped_syncs_do_not_trip_the_cycle_watchdog() {
    let mut cfg = cfg(1.0);
    cfg.watchdog_cycles = 3;
    let mut emu = Emulator::new(cfg.clone()).unwrap();
    emu.on_sync(0).unwrap();
    emu.on_command(&cmd(0, true, 1.0));
    emu.on_sync(1).unwrap();
    emu.on_command(&cmd(1, true, 1.0));
    // the bench skipped cycles 2..9 (an overrun), then goes on
    emu.on_sync(10).unwrap();
    assert_eq!(emu.state(), ValveState::Hold);
    assert_eq!(emu.counters().syncs_skipped, 8);
    assert_eq!(emu.counters().commands_missing, 0);
    assert_eq!(emu.on_command(&cmd(10, true, 1.0)), CommandOutcome::OnTime);
    assert_eq!(emu.state(), ValveState::Active);
}

fn config(sequence: u8, rate_hz: f64) -> CycleConfig {
    CycleConfig {
        sequence,
        rate_mhz: RunTiming::new(rate_hz).unwrap().rate_mhz(),
    }
}

/// The first `cycles` feedback positions of a run at `rate_hz` driven by `u_of`, after the
/// valve got `cfg` and (if given) the bench's rate.
fn positions(emu: &mut Emulator, cycles: u64) -> Vec<f64> {
    (0..cycles)
        .map(|k| {
            let y = emu.on_sync(k as u32).unwrap().feedback.position_m();
            emu.on_command(&cmd(k, true, u_of(k).clamp(-10.0, 10.0)));
            y
        })
        .collect()
}

#[test]
fn a_valve_without_a_rate_takes_the_runs_and_integrates_at_it() {
    let free = EmulatorConfig {
        rate_hz: None,
        ..cfg(1.0)
    };
    let mut emu = Emulator::new(free).unwrap();
    assert_eq!(emu.timing(), None);
    // no rate, no answer, nothing integrated
    assert_eq!(emu.on_sync(0), Err(SyncError::NoRate));
    assert_eq!(emu.counters().syncs_without_rate, 1);
    assert_eq!(emu.counters().syncs_answered, 0);
    let ack = emu.on_cycle_config(&config(4, 2000.0));
    assert_eq!(
        ack,
        CycleConfigAck {
            sequence: 4,
            result: ConfigResult::Accepted,
            rate_mhz: 2_000_000
        }
    );
    assert_eq!(emu.timing(), Some(timing()));
    // the run equals one on a valve fixed at that rate, bit for bit
    let learnt = positions(&mut emu, 300);
    let mut fixed = Emulator::new(cfg(1.0)).unwrap();
    assert_eq!(learnt, positions(&mut fixed, 300));
    // the next run at another rate: a new time base, integrated at the new period
    assert_eq!(
        emu.on_cycle_config(&config(5, 1000.0)).result,
        ConfigResult::Accepted
    );
    let mut at_1k = Emulator::new(EmulatorConfig {
        rate_hz: Some(1000.0),
        ..cfg(1.0)
    })
    .unwrap();
    assert_eq!(positions(&mut emu, 300), positions(&mut at_1k, 300));
    assert_eq!(emu.counters().runs, 2);
    assert_eq!(emu.counters().configs_accepted, 2);
    // every Sync is either answered or counted unanswered with its reason
    let c = emu.counters();
    assert_eq!(c.syncs_answered, 600);
    assert_eq!(
        c.syncs,
        c.syncs_answered + c.syncs_without_rate + c.syncs_plant_refused
    );
}

#[test]
fn a_valve_with_a_fixed_rate_refuses_another_and_says_its_own() {
    let mut emu = Emulator::new(cfg(1.0)).unwrap();
    let ack = emu.on_cycle_config(&config(1, 1000.0));
    assert_eq!(ack.result, ConfigResult::FixedRate);
    assert_eq!(ack.rate_mhz, timing().rate_mhz());
    assert_eq!(emu.timing(), Some(timing()));
    assert_eq!(
        emu.on_cycle_config(&config(2, RATE_HZ)).result,
        ConfigResult::Accepted
    );
    // a rate outside the bench's range is refused by a valve that takes the bench's rate
    let mut free = Emulator::new(EmulatorConfig {
        rate_hz: None,
        ..cfg(1.0)
    })
    .unwrap();
    let ack = free.on_cycle_config(&CycleConfig {
        sequence: 3,
        rate_mhz: ::timing::MAX_RATE_MHZ + 1,
    });
    assert_eq!((ack.result, ack.rate_mhz), (ConfigResult::Unsupported, 0));
    assert_eq!(emu.counters().configs_refused, 1);
}
