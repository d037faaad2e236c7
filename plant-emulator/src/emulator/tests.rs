//! The emulator against a plant driven the offline simulation's way, and its state machine.

use super::*;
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

fn cfg(delay_periods: f64) -> EmulatorConfig {
    EmulatorConfig {
        rate_hz: 2000.0,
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
        let (period_s, delay_s) = (
            1.0 / cfg.rate_hz,
            (delay * (1.0 / cfg.rate_hz)).min(1.0 / cfg.rate_hz),
        );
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
                .advance_cycle(k as f64 * period_s, period_s, delay_s, u_prev, u)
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
    let period_s = 1.0 / cfg.rate_hz;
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
    let period_s = 1.0 / cfg.rate_hz;
    emu.on_sync(0).unwrap();
    emu.on_command(&cmd(0, true, 4.0));
    plant
        .advance_cycle(0.0, period_s, period_s, 0.0, 4.0)
        .unwrap();
    for c in 1..3u64 {
        plant
            .advance_cycle(c as f64 * period_s, period_s, period_s, 4.0, 4.0)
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
    assert!(!emu.on_command_timeout());
    emu.on_command(&cmd(0, true, 1.0));
    assert!(emu.on_command_timeout());
    assert_eq!(emu.state(), ValveState::Fault);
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
