//! What the DBC tests share: the physical value our typed message holds for each signal of the
//! DBC, by the signal's name.

use can_protocol::codec::Message;

/// The physical value the typed message holds for `signal`; None: the message has no such
/// signal.
pub fn typed_value(msg: &Message, signal: &str) -> Option<f64> {
    Some(match (msg, signal) {
        (Message::Sync(m), "Cycle") => f64::from(m.cycle),
        (Message::ValveFeedback(m), "ValveState") => f64::from(m.state as u8),
        (Message::ValveFeedback(m), "Cycle") => f64::from(m.cycle_low),
        (Message::ValveFeedback(m), "Position") => m.position_m(),
        (Message::ValvePressures(m), "Cycle") => f64::from(m.cycle_low),
        (Message::ValvePressures(m), "SupplyPressure") => m.supply_pa(),
        (Message::ValvePressures(m), "LoadPressure") => m.load_pa(),
        (Message::ValvePressures(m), "OilTemperature") => m.oil_temperature_c(),
        (Message::PilotCommand(m), "Enable") => f64::from(u8::from(m.enable)),
        (Message::PilotCommand(m), "Cycle") => f64::from(m.cycle_low),
        (Message::PilotCommand(m), "PilotVoltage") => m.pilot_v(),
        (Message::ValveStatus(m), "ValveState") => f64::from(m.state as u8),
        (Message::ValveStatus(m), "FaultCode") => f64::from(m.fault as u8),
        (Message::ValveStatus(m), "Cycle") => f64::from(m.cycle_low),
        (Message::CycleConfig(m), "Sequence") => f64::from(m.sequence),
        // the raw unit (mHz) times the DBC factor; the bench's own conversion is RunTiming's
        (Message::CycleConfig(m), "Rate") => f64::from(m.rate_mhz) * 0.001,
        (Message::CycleConfigAck(m), "Result") => f64::from(m.result as u8),
        (Message::CycleConfigAck(m), "Sequence") => f64::from(m.sequence),
        (Message::CycleConfigAck(m), "Rate") => f64::from(m.rate_mhz) * 0.001,
        (Message::ValveFeedback2(m), "ValveState") => f64::from(m.state as u8),
        (Message::ValveFeedback2(m), "Cycle") => f64::from(m.cycle_mod8),
        (Message::ValveFeedback2(m), "Position0") => m.positions_m()[0],
        (Message::ValveFeedback2(m), "Position1") => m.positions_m()[1],
        (Message::PilotCommand2(m), "Enable") => f64::from(u8::from(m.enable)),
        (Message::PilotCommand2(m), "Cycle") => f64::from(m.cycle_mod8),
        (Message::PilotCommand2(m), "PilotVoltage0") => m.pilot_v()[0],
        (Message::PilotCommand2(m), "PilotVoltage1") => m.pilot_v()[1],
        _ => return None,
    })
}
