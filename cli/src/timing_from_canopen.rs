//! `spoolbench sim --timing-from RUN.mcap` for a run of a CANopen profile (CiA 408 valves, a
//! CiA 401 module): the emulator's own CANopen devices fed the daemon's frames as it sent them.
//!
//! A SYNC and a TPDO carry no cycle number (CiA 301), so the log pairs them with the core's
//! cycles: the daemon's n-th SYNC is the n-th cycle the core ran, checked against each cycle's
//! own stamp of its SYNC (`/timing`'s `t_sync_tx_ns`, the frame record's send stamp); a cycle's
//! RPDOs end at its `t_pilot_tx_ns` (the last frame of a command carries the stamp). Three things are then compared bit for bit: what each
//! device sampled at a cycle's SYNC (its actual value / analog input, through the bench's own
//! scaling) with the bench's measurement; the controllers, driven by the core's rules, with
//! `/control`; and the set-point each of a cycle's RPDOs carries (read through the RPDO mapping
//! the device holds, as the master configured it) with the offline command through the bench's
//! scaling. Fed the frames the daemon sent, the devices run as on the bench, so the three
//! together are the closed loop offline.
//!
//! A TPDO that came after the next SYNC is the bench's measurement of a later cycle (the daemon
//! takes a TPDO as the answer to the last SYNC sent): the offline loop takes the device's answer
//! to that earlier SYNC, as the bench did, and counts it
//! ([`super::timing_from::TimingFromOutcome::stale_feedback`]).

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use anyhow::{anyhow, Context};
use can_protocol::profile::{DeviceProfile, Profile};
use canopen::cob;
use daemon::config::BenchConfig;
use mcap_log::{Direction, FrameRecord, RunFile, META_EXTRA};
use plant_emulator::canopen_bus::CanopenBus;
use sim::replay::{Divergence, LoggedCycle, ValveReplay};

use crate::replay::{logged_setup, SetupParts};
use crate::timing_from::{finish, logged_emulator, TimingFromOutcome};

/// Device timers handled between two frames at the most (a device whose timer does not move
/// on would otherwise hold the replay forever).
const MAX_TIMEOUTS_BETWEEN_FRAMES: usize = 100_000;

/// The closed loop offline of a CANopen run (`profile`, the log's `[device] profile`).
pub fn timing_from(file: &RunFile, profile: Profile) -> anyhow::Result<TimingFromOutcome> {
    let meta = file
        .metadata
        .as_ref()
        .ok_or_else(|| anyhow!("the log has no `spoolbench.run` metadata"))?;
    let bench = BenchConfig::parse(&meta.config_toml, Path::new("the log's spoolbench.config"))
        .context("the run's bench configuration")?;
    let device = bench.device;
    if device.profile != profile {
        return Err(anyhow!(
            "the log's bench configuration drives `{}`, its `device_profile` says `{profile}`",
            device.profile
        ));
    }
    let SetupParts {
        timing,
        max_misses,
        names,
        mut controllers,
        trajectories,
        cycles,
    } = logged_setup(file)?.into_parts();
    let n = names.len();

    // the devices the bench started: its emulator's configuration with the command line the
    // daemon gave it (`orchestrate`: --rate, --delay, --axes, --profile, --node-id, --eds)
    let mut emu_cfg = logged_emulator(file)?;
    emu_cfg.delay_periods = meta.run.delay_periods;
    emu_cfg.rate_hz = Some(meta.run.rate_hz);
    if n > 1 {
        emu_cfg.axes = n;
    }
    emu_cfg.device.profile = profile;
    emu_cfg.device.node_id = device.node_id;
    emu_cfg.device.eds = device.eds.clone();
    let eds = device.load_eds().context("the run's EDS")?;
    if let Some(logged) = meta.extra.get("device_eds_sha256") {
        if *logged != eds.sha256_hex {
            return Err(anyhow!(
                "the EDS {} is not the run's: its SHA-256 is {}, metadata `{META_EXTRA}` key \
                 `device_eds_sha256` is {logged}",
                eds.file,
                eds.sha256_hex
            ));
        }
    }
    let mut bus = CanopenBus::new(&emu_cfg).map_err(|e| anyhow!("the offline devices: {e}"))?;
    if bus.axes() != n {
        return Err(anyhow!(
            "the offline devices have {} spool(s), the run {n} axes",
            bus.axes()
        ));
    }
    let reading = Reading::of(&device.scaling(), &bus);

    let frames = DeviceFrames::of(file, &cycles[0], &bus)?;
    let mut out = TimingFromOutcome {
        axes: vec![],
        late_commands: 0,
        stale_feedback: 0,
        first_difference: None,
        difference_axis: None,
    };
    let valve = match frames.run(&mut bus, &reading) {
        Ok(v) => v,
        Err(d) => {
            out.first_difference = Some(d);
            return Ok(finish(out, &ValveReplay::new(n, max_misses), &names));
        }
    };
    out.late_commands = valve.late_commands;

    let enabled: BTreeMap<u64, bool> = file.cycles.iter().map(|c| (c.cycle, c.enabled)).collect();
    let pilot = device.scaling().pilot();
    let mut reference = |i: usize, k: u64| trajectories[i].sample(timing.t_s(k));
    let mut core = ValveReplay::new(n, max_misses);
    let rows = cycles.iter().map(Vec::len).min().unwrap_or(0);
    let mut source = vec![None; n];
    let name_of = |i: usize| (n > 1).then(|| names[i].clone());
    for j in 0..rows {
        let k = cycles[0][j].cycle;
        let mut row = Vec::with_capacity(n);
        for (i, axis) in cycles.iter().enumerate() {
            match valve.closed_loop_cycle(&axis[j], i, &mut source) {
                Ok((c, stale)) => {
                    out.stale_feedback += u64::from(stale);
                    row.push(c);
                }
                Err(why) => {
                    out.first_difference = Some(Divergence { cycle: k, why });
                    out.difference_axis = name_of(i);
                    return Ok(finish(out, &core, &names));
                }
            }
        }
        let u = match core.cycle(&mut controllers, &mut reference, &row) {
            Ok(u) => u,
            Err(d) => {
                out.first_difference = Some(d.divergence);
                out.difference_axis = name_of(d.axis);
                return Ok(finish(out, &core, &names));
            }
        };
        // what the daemon sent: the offline command where it sent the core's (a latched safe
        // state or a refusal sends its own safe command)
        if enabled.get(&k) != Some(&true) {
            continue;
        }
        let Some(sent) = valve.set_points.get(&k) else {
            // the core's command was handed to the transport (its stamp is logged) but the
            // frame log has no frame at that stamp
            if frames.command_stamped.contains(&k) {
                out.first_difference = Some(Divergence {
                    cycle: k,
                    why: "the cycle's timing record stamps its RPDO, the frame log has no frame \
                          at that stamp: the frame log is incomplete"
                        .to_owned(),
                });
                return Ok(finish(out, &core, &names));
            }
            continue;
        };
        if let Some(i) = (0..n).find(|&i| Some(i64::from(pilot.to_raw(u[i]) as i16)) != sent[i]) {
            out.first_difference = Some(Divergence {
                cycle: k,
                why: format!(
                    "the offline command {} V is set-point {} through the bench's scaling, the \
                     RPDO the daemon sent carries {}",
                    u[i],
                    pilot.to_raw(u[i]) as i16,
                    sent[i].map_or("none for this axis".to_owned(), |r| r.to_string())
                ),
            });
            out.difference_axis = name_of(i);
            return Ok(finish(out, &core, &names));
        }
    }
    if let Some(i) = (0..n).find(|&i| cycles[i].len() > rows) {
        out.first_difference = Some(Divergence {
            cycle: cycles[i][rows].cycle,
            why: "the log has a record of this axis for this cycle but not of every axis (a cut \
                  log)"
                .to_owned(),
        });
        out.difference_axis = name_of(i);
    }
    Ok(finish(out, &core, &names))
}

/// Where each axis's measurement and set-point live in the devices' dictionaries, and the
/// bench's scaling of the measurement (the daemon reads its TPDO through it).
struct Reading {
    /// (slot of the node, index, sub-index) of each axis's measurement and set-point.
    measurement: Vec<(usize, u16, u8)>,
    set_point: Vec<(usize, u16, u8)>,
    position: can_protocol::profile::Linear,
}

impl Reading {
    fn of(scaling: &DeviceProfile, bus: &CanopenBus) -> Self {
        let axes = bus.axes();
        let (measurement, set_point) = match scaling.profile {
            // one valve per axis, each its own actual value and set-point
            Profile::Cia408 => {
                let (ai, asub) = canopen::cia408::objects::ACTUAL_VALUE;
                let (si, ssub) = canopen::cia408::objects::SET_POINT;
                (
                    (0..axes).map(|s| (s, ai, asub)).collect(),
                    (0..axes).map(|s| (s, si, ssub)).collect(),
                )
            }
            // one module, a channel pair per axis from the bench's first channels on
            _ => {
                let c = &scaling.cia401;
                (
                    (0..axes)
                        .map(|i| {
                            let sub = c.input_channel.saturating_add(i as u8);
                            (0, canopen::cia401::ANALOG_INPUT_16, sub)
                        })
                        .collect(),
                    (0..axes)
                        .map(|i| {
                            let sub = c.output_channel.saturating_add(i as u8);
                            (0, canopen::cia401::ANALOG_OUTPUT_16, sub)
                        })
                        .collect(),
                )
            }
        };
        Self {
            measurement,
            set_point,
            position: scaling.position(),
        }
    }

    /// The set-points an RPDO to the device in `slot` carries, by the RPDO mapping the device
    /// holds (as the master configured it), into the axes of that device.
    fn set_points_in(&self, bus: &CanopenBus, slot: usize, data: &[u8], out: &mut [Option<i64>]) {
        let Some(map) = bus.nodes()[slot]
            .store()
            .pdo_mapping(canopen::pdo::Direction::Rpdo, 0)
        else {
            return;
        };
        let mut raw = [0u64; 8];
        let entries = map.entries().len().min(raw.len());
        if map.unpack(data, &mut raw[..entries]).is_err() {
            return;
        }
        for (axis, &(s, index, sub)) in self.set_point.iter().enumerate() {
            if s != slot {
                continue;
            }
            if let Some(e) = map
                .entries()
                .iter()
                .position(|e| e.index == index && e.sub == sub)
            {
                out[axis] = Some(i64::from(raw[e] as u16 as i16));
            }
        }
    }

    fn read(bus: &CanopenBus, at: &[(usize, u16, u8)]) -> Vec<i64> {
        at.iter()
            .map(|&(slot, index, sub)| bus.nodes()[slot].store().get_i64(index, sub) as i16 as i64)
            .collect()
    }
}

/// The daemon's frames to the devices, in send order, and which cycle each SYNC and each
/// command's first RPDO is of.
struct DeviceFrames<'a> {
    tx: Vec<&'a FrameRecord>,
    /// index into `tx` -> the cycle whose SYNC it is
    syncs: BTreeMap<usize, u64>,
    /// index into `tx` -> the cycle whose command it starts
    commands: BTreeMap<usize, u64>,
    /// cycles whose command the timing records stamp as sent
    command_stamped: BTreeSet<u64>,
    /// the node id of each slot (a TPDO's COB-ID is 0x180 + it)
    nodes: Vec<u16>,
}

impl<'a> DeviceFrames<'a> {
    fn of(file: &'a RunFile, cycles: &[LoggedCycle], bus: &CanopenBus) -> anyhow::Result<Self> {
        let tx: Vec<&FrameRecord> = file
            .frames
            .iter()
            .filter(|f| {
                f.direction == Direction::Tx && !f.extended && !f.rtr && !f.error_frame && !f.fd
            })
            .collect();
        let hops: BTreeMap<u64, (u64, u64)> = file
            .timing
            .iter()
            .filter(|t| t.cycles_in_batch == 1)
            .map(|t| (t.cycle, (t.hops.t_sync_tx_ns, t.hops.t_pilot_tx_ns)))
            .collect();
        if hops.is_empty() && !cycles.is_empty() {
            return Err(anyhow!(
                "the log has no per-cycle `/timing` records ([log] per_cycle = false): a SYNC and \
                 an RPDO carry no cycle number, and without each cycle's stamps they cannot be \
                 paired with the core's cycles"
            ));
        }
        let sync_at: Vec<usize> = tx
            .iter()
            .enumerate()
            .filter(|(_, f)| f.id == u32::from(cob::SYNC) && f.data().is_empty())
            .map(|(i, _)| i)
            .collect();
        // the n-th SYNC is the n-th cycle the core ran (one trigger a cycle)
        let mut syncs = BTreeMap::new();
        for (&i, c) in sync_at.iter().zip(cycles) {
            let stamped = hops.get(&c.cycle).map_or(0, |h| h.0);
            if stamped != 0 && stamped != tx[i].t_monotonic_ns {
                return Err(anyhow!(
                    "cycle {}: its timing record stamps its SYNC at {stamped} ns, the frame log's \
                     SYNC number {} in order was sent at {} ns: the SYNCs do not pair with the \
                     core's cycles (a frame log with a gap, or a SYNC the transport refused)",
                    c.cycle,
                    syncs.len() + 1,
                    tx[i].t_monotonic_ns
                ));
            }
            syncs.insert(i, c.cycle);
        }
        let pilot_at: BTreeMap<u64, u64> = hops
            .iter()
            .filter(|(_, h)| h.1 != 0)
            .map(|(&k, h)| (h.1, k))
            .collect();
        // a command's frames are queued together, the last one stamped: the RPDOs to the
        // other devices just before it are the same command's
        let nodes: Vec<u16> = bus
            .nodes()
            .iter()
            .map(|n| u16::from(n.node().get()))
            .collect();
        let rpdo_slot = |f: &FrameRecord| {
            nodes
                .iter()
                .position(|&n| f.id == u32::from(cob::RPDO[0] + n))
        };
        let mut commands = BTreeMap::new();
        for (i, f) in tx.iter().enumerate() {
            let Some(&k) = pilot_at
                .get(&f.t_monotonic_ns)
                .filter(|_| !syncs.contains_key(&i))
            else {
                continue;
            };
            let mut first = i;
            let mut slots: Vec<usize> = rpdo_slot(f).into_iter().collect();
            while let Some(s) = first.checked_sub(1).and_then(|p| rpdo_slot(tx[p])) {
                if slots.contains(&s) {
                    break;
                }
                slots.push(s);
                first -= 1;
            }
            commands.insert(first, k);
        }
        Ok(Self {
            tx,
            syncs,
            commands,
            command_stamped: pilot_at.values().copied().collect(),
            nodes,
        })
    }

    /// Every frame to the devices at its send time, their timers in between.
    fn run(&self, bus: &mut CanopenBus, reading: &Reading) -> Result<ValveRun, Divergence> {
        let mut v = ValveRun {
            measured: BTreeMap::new(),
            set_points: BTreeMap::new(),
            late_commands: 0,
        };
        let Some(first) = self.tx.first() else {
            return Ok(v);
        };
        // the emulator was on before the daemon's first frame (its boot-up went to nobody)
        bus.power_on(first.t_monotonic_ns);
        drain(bus);
        let mut last_sync: Option<u64> = None;
        // the command in progress: its cycle, the slots its RPDOs went to, each axis's
        // set-point as they carry it
        let mut pending: Option<(u64, Vec<usize>, Vec<Option<i64>>)> = None;
        for (i, f) in self.tx.iter().enumerate() {
            let now = f.t_monotonic_ns;
            let mut guard = 0;
            while let Some(t) = bus.poll_timeout().filter(|&t| t <= now) {
                bus.handle_timeout(t);
                drain(bus);
                guard += 1;
                if guard > MAX_TIMEOUTS_BETWEEN_FRAMES {
                    return Err(Divergence {
                        cycle: last_sync.unwrap_or(0),
                        why: format!(
                            "the offline devices' timers did not advance past {t} ns (frame {} of \
                             the log)",
                            i + 1
                        ),
                    });
                }
            }
            let sync_of = self.syncs.get(&i).copied();
            let command_of = self.commands.get(&i).copied();
            // a cycle's set-points are what its RPDOs (one to each device) left: taken before
            // a frame that may change them (the next SYNC or command, a second RPDO to one
            // device, an SDO request or NMT command: the end of a run)
            let rpdo_to = self
                .nodes
                .iter()
                .position(|&n| f.id == u32::from(cob::RPDO[0] + n));
            let changes_devices = f.id == u32::from(cob::NMT)
                || self
                    .nodes
                    .iter()
                    .any(|&n| f.id == u32::from(cob::SDO_RX + n));
            let ends_command = match (&pending, rpdo_to) {
                (None, _) => false,
                (Some(_), _) if sync_of.is_some() || command_of.is_some() => true,
                (Some((_, seen, _)), Some(slot)) => seen.contains(&slot),
                (Some(_), None) => changes_devices,
            };
            if ends_command {
                if let Some((k, _, sp)) = pending.take() {
                    v.set_points.insert(k, sp);
                }
            }
            if let Some(k) = command_of {
                if last_sync.is_some_and(|s| s > k) {
                    v.late_commands += 1;
                }
                pending = Some((k, Vec::new(), vec![None; reading.set_point.len()]));
            }
            if let (Some((_, seen, sp)), Some(slot)) = (&mut pending, rpdo_to) {
                seen.push(slot);
                reading.set_points_in(bus, slot, f.data(), sp);
            }
            let Ok(frame) = u16::try_from(f.id)
                .map_err(|_| ())
                .and_then(|id| canopen::Frame::new(id, f.data()).map_err(|_| ()))
            else {
                continue;
            };
            bus.handle_frame(now, &frame);
            let sent = drain(bus);
            if let Some(k) = sync_of {
                last_sync = Some(k);
                // an axis whose device sent no TPDO at this SYNC has no measurement of k
                let raw = Reading::read(bus, &reading.measurement);
                let y = reading
                    .measurement
                    .iter()
                    .zip(raw)
                    .map(|(&(slot, _, _), r)| {
                        let tpdo = cob::TPDO[0] + self.nodes[slot];
                        sent.contains(&tpdo)
                            .then(|| reading.position.to_physical(r as i32))
                    })
                    .collect();
                v.measured.insert(k, y);
            }
        }
        if let Some((k, _, sp)) = pending {
            v.set_points.insert(k, sp);
        }
        Ok(v)
    }
}

/// The devices' frames out (their COB-IDs) and events, taken so that nothing piles up.
fn drain(bus: &mut CanopenBus) -> Vec<u16> {
    let mut sent = Vec::new();
    while let Some(f) = bus.poll_transmit() {
        sent.push(f.cob_id());
    }
    while bus.poll_event().is_some() {}
    sent
}

/// What the devices did with the daemon's frames.
struct ValveRun {
    /// cycle -> each axis's measurement at its SYNC (None: no TPDO of that axis's device)
    measured: BTreeMap<u64, Vec<Option<f64>>>,
    /// cycle -> each axis's set-point raw value as the cycle's RPDOs carry it
    set_points: BTreeMap<u64, Vec<Option<i64>>>,
    late_commands: u64,
}

impl ValveRun {
    /// Axis `axis`'s logged cycle with the offline measurement in place of the logged one, and
    /// whether it is the answer to an earlier SYNC (a late TPDO, as the bench took it); an
    /// error when none equals the bench's. `source[axis]`: the SYNC whose answer the axis's last
    /// measurement was (TPDOs arrive in order: a later one answers a later SYNC).
    fn closed_loop_cycle(
        &self,
        c: &LoggedCycle,
        axis: usize,
        source: &mut [Option<u64>],
    ) -> Result<(LoggedCycle, bool), String> {
        let Some(logged) = c.position_m else {
            return Ok((*c, false));
        };
        let at = |k: &u64| {
            self.measured
                .get(k)
                .and_then(|y| y.get(axis).copied().flatten())
        };
        let is_logged = |k: &u64| at(k).is_some_and(|y| y.to_bits() == logged.to_bits());
        let own = at(&c.cycle);
        if is_logged(&c.cycle) {
            source[axis] = Some(c.cycle);
            return Ok((*c, false));
        }
        // the bench took the answer to the oldest SYNC still unanswered when this cycle's was
        // sent (a host stall can hold several): so does the offline loop
        let after = source[axis].map_or(0, |s| s + 1);
        if let Some(j) = self
            .measured
            .range(after..c.cycle)
            .map(|(j, _)| *j)
            .find(is_logged)
        {
            source[axis] = Some(j);
            return Ok((*c, true));
        }
        Err(match (self.measured.contains_key(&c.cycle), own) {
            (false, _) => "the core had feedback for this cycle but the frame log has no SYNC \
                           of it: the frame log is incomplete"
                .to_owned(),
            (true, None) => format!(
                "the offline device sent no TPDO at this cycle's SYNC, the bench measured \
                 {logged:e} m (the device's state differs: a frame it never got, or a fault of an \
                 emulator the daemon did not start)"
            ),
            (true, Some(y)) => format!(
                "the offline device sampled {y:e} m at this cycle's SYNC, the bench's measurement \
                 was {logged:e} m (the plant, or what the log does not describe: the fault plan or \
                 configuration of an emulator the daemon did not start, a frame sent that never \
                 reached the device)"
            ),
        })
    }
}
