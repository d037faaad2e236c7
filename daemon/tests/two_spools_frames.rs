//! The lowest layer of a 2-axis bench run on our profile, in one process: the relay's profile
//! (`SpoolbenchProfile::with_axes(2)`) and the plant emulator's 2-spool valve trade real frames
//! (CycleConfig, Sync, ValveFeedback2, PilotCommand2) through the codec, and each spool follows
//! exactly what a 1-spool emulator does with the same pilots: the frames carry both axes
//! unchanged.

use can_protocol::{Decoder, Encoder, Message};
use daemon::relay::profile::{Axes, DeviceProfile, DeviceRx};
use daemon::relay::spoolbench::SpoolbenchProfile;
use plant_emulator::emulator::{CommandOutcome, Emulator, EmulatorConfig};
use timing::RunTiming;

fn valve(axes: usize) -> Emulator {
    Emulator::new(EmulatorConfig {
        axes,
        ..EmulatorConfig::default()
    })
    .unwrap()
}

#[test]
fn both_spools_close_their_loops_through_our_2_axis_frames() {
    let timing = RunTiming::new(1000.0).unwrap();
    let mut bench = SpoolbenchProfile::with_axes(2).unwrap();
    let mut emu = valve(2);
    let mut one = [valve(1), valve(1)];
    let (mut valve_rx, mut valve_tx) = (Decoder::new(), Encoder::new());

    bench.begin_bring_up(0, &timing);
    let req = bench.poll_transmit().expect("CycleConfig");
    let Ok(Message::CycleConfig(c)) = valve_rx.decode(&req) else {
        panic!("{req:?}")
    };
    let ack = valve_tx
        .encode(&Message::CycleConfigAck(emu.on_cycle_config(&c)))
        .unwrap();
    for v in &mut one {
        v.on_cycle_config(&c);
    }
    assert_eq!(bench.on_frame(1, &ack), DeviceRx::Consumed);
    assert_eq!(bench.poll_bring_up(), Some(Ok(())));

    let refs_m = [1e-3, -0.5e-3];
    let mut last = [0.0; 2];
    for k in 0..300u64 {
        let sync = bench.trigger(k);
        let Ok(Message::Sync(s)) = valve_rx.decode(&sync.as_slice()[0]) else {
            panic!()
        };
        let reply = emu.on_sync(s.cycle).unwrap();
        let lone = [
            one[0].on_sync(s.cycle).unwrap(),
            one[1].on_sync(s.cycle).unwrap(),
        ];
        let both = reply.feedback2.expect("ValveFeedback2");
        let frame = valve_tx.encode(&Message::ValveFeedback2(both)).unwrap();
        let DeviceRx::Periodic {
            feedback: Some(fb),
            alive_lost: Some(0),
            ..
        } = bench.on_frame(10 + k, &frame)
        else {
            panic!("cycle {k}")
        };
        assert_eq!(fb.cycle, k);
        let y = fb.positions_m.to_array();
        assert_eq!(
            y,
            [lone[0].feedback.position_m(), lone[1].feedback.position_m()]
        );
        // a proportional law per spool, as the core would run one controller per axis
        let u = [0, 1].map(|i| 200.0 * (refs_m[i] - y[i]));
        let cmd = bench
            .command(k, true, &Axes::from_slice(&u).unwrap())
            .unwrap();
        let Ok(Message::PilotCommand2(c)) = valve_rx.decode(&cmd.as_slice()[0]) else {
            panic!()
        };
        assert_eq!(emu.on_command2(&c), CommandOutcome::OnTime, "cycle {k}");
        for (i, v) in one.iter_mut().enumerate() {
            let single = can_protocol::PilotCommand::new(k as u32, true, c.pilot_v()[i]).unwrap();
            assert_eq!(v.on_command(&single), CommandOutcome::OnTime);
        }
        last = y;
    }
    // the spools moved, each its own way (their own references and pilots)
    assert!(
        last.iter().all(|y| *y != 0.0) && last[0] != last[1],
        "{last:?}"
    );
}
