//! `spoolbench can`: bus tools: the bus-load budget of each profile (`budget`), the DBC
//! (`dbc`), a monitor that prints a transport's traffic as candump log lines with the decoded
//! messages (`dump`), and the CANopen tools (`scan`, `sdo`: `canopen_tools`).

pub mod canopen_tools;

use anyhow::Context as _;
use can_protocol::budget::{self, BusBudget, LoadVerdict, ProfileFrames, TrafficPlan};
use can_protocol::candump::{Interface, Precision, Record};
use can_protocol::profile::Profile;
use can_protocol::transport::{AnyTransport, CanTransport, Received, TransportConfig};
use can_protocol::{decode_unchecked, spec};
use std::io::Write as _;
use std::process::ExitCode;

/// Arguments of `spoolbench can`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand, Debug)]
enum Command {
    /// Bus-load budget of the frame set at a control rate, worst-case bit stuffing.
    Budget(BudgetArgs),
    /// Print spoolbench.dbc (the bus definition, for cantools, SavvyCAN, CANalyzer, ...).
    Dbc,
    /// Print frames received on a transport as candump log lines, with the decoded message.
    Dump(DumpArgs),
    /// List the CANopen nodes that answer: NMT state (heartbeat / boot-up), device type 0x1000,
    /// identity 0x1018, device name 0x1008. Exit status 1 when none answers.
    Scan(canopen_tools::ScanArgs),
    /// One SDO read or write: `sdo TRANSPORT NODE read|write INDEX[:SUB] [VALUE] [--type T]`;
    /// abort codes by name; exit status 1 on an abort or a timeout.
    Sdo(canopen_tools::SdoArgs),
}

#[derive(clap::Args, Debug)]
struct BudgetArgs {
    /// Control rate, Hz (one cycle of the profile's frame set).
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// Bus bitrate, bit/s.
    #[arg(long, default_value_t = spec::DEFAULT_BITRATE)]
    bitrate: u32,
    /// ValveStatus heartbeat rate, Hz.
    #[arg(long, default_value_t = budget::DEFAULT_HEARTBEAT_HZ)]
    heartbeat_hz: f64,
    /// Send ValvePressures every N cycles.
    #[arg(long, default_value_t = 1)]
    pressures_every: u32,
    /// Check the plan for this transport (socketcan:IFACE or udp://...): refuse > 50 % on a
    /// real bus, warn on vcan/UDP. Exit status 1 when refused.
    #[arg(long)]
    transport: Option<String>,
    /// Accept a load above 50 % on a real bus.
    #[arg(long)]
    force: bool,
    /// The device profile whose frame set is budgeted: spoolbench (our frames), cia408 (SYNC,
    /// RPDO control word + set-point, TPDO status word + actual value, heartbeats) or cia401
    /// (SYNC, analog output RPDO, analog input TPDO, heartbeats).
    #[arg(long, default_value = "spoolbench")]
    profile: Profile,
    /// Valves (axes) on the bus: spoolbench 1 or 2 spools (2: ValveFeedback2/PilotCommand2),
    /// CiA 408 one node each, CiA 401 one module's channels.
    #[arg(long, default_value_t = 1)]
    axes: u8,
    /// CANopen: the SYNC carries its 1-byte counter (0x1019 > 0).
    #[arg(long)]
    sync_counter: bool,
    /// CANopen: the master sends no heartbeat of its own.
    #[arg(long)]
    no_master_heartbeat: bool,
}

#[derive(clap::Args, Debug)]
struct DumpArgs {
    /// Transport URL: socketcan:vcan0 or udp://LOCAL:PORT[?remote=PEER:PORT].
    transport: String,
    /// Stop after this many frames or events.
    #[arg(long)]
    count: Option<u64>,
    /// Timestamps with 9 fraction digits instead of 6.
    #[arg(long)]
    nanos: bool,
}

/// Runs `spoolbench can`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.command {
        Command::Budget(a) => run_budget(a),
        Command::Dbc => {
            print!("{}", spec::DBC);
            Ok(ExitCode::SUCCESS)
        }
        Command::Dump(a) => run_dump(a),
        Command::Scan(a) => canopen_tools::run_scan(a),
        Command::Sdo(a) => canopen_tools::run_sdo(a),
    }
}

fn run_budget(a: BudgetArgs) -> anyhow::Result<ExitCode> {
    let plan = TrafficPlan {
        rate_hz: a.rate,
        bitrate: a.bitrate,
        heartbeat_hz: a.heartbeat_hz,
        pressures_every: a.pressures_every,
    };
    let frames = ProfileFrames {
        axes: a.axes,
        sync_counter: a.sync_counter,
        master_heartbeat: !a.no_master_heartbeat,
        ..ProfileFrames::of(a.profile)
    };
    let b = BusBudget::for_profile(&frames, plan)?;
    print!("{}", render_budget(&b));
    let Some(url) = a.transport else {
        return Ok(ExitCode::SUCCESS);
    };
    let config: TransportConfig = url.parse()?;
    match budget::check_planned_load(&b, config.has_bit_timing(), a.force) {
        Ok(LoadVerdict::Ok) => {
            println!(
                "{config}: planned load within the {:.0} % limit",
                budget::MAX_PLANNED_LOAD * 100.0
            );
            Ok(ExitCode::SUCCESS)
        }
        Ok(LoadVerdict::WarnNoBitTiming { load, over_limit }) => {
            eprintln!(
                "warning: {config} has no bit timing (virtual bus or UDP): the {:.1} % load is advisory{}",
                load * 100.0,
                if over_limit {
                    "; it would be refused on a real bus"
                } else {
                    ""
                }
            );
            Ok(ExitCode::SUCCESS)
        }
        Ok(LoadVerdict::Forced(e)) => {
            eprintln!("warning: forced: {e}");
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            eprintln!("spoolbench: refused on {config}: {e}");
            Ok(ExitCode::from(1))
        }
    }
}

/// The budget table as printed by `spoolbench can budget`.
pub fn render_budget(b: &BusBudget) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let p = &b.plan;
    let _ = writeln!(
        s,
        "CAN bus budget, profile {} ({} {}): control rate {} Hz, bitrate {} bit/s, classic CAN 11-bit ids, worst-case bit stuffing",
        b.frames.profile,
        b.frames.axes,
        if b.frames.axes == 1 { "axis" } else { "axes" },
        p.rate_hz,
        p.bitrate
    );
    let _ = writeln!(
        s,
        "{:<6} {:<20} {:>3} {:>5} {:>10} {:>10} {:>8}",
        "id", "name", "dlc", "bits", "frames/s", "bit/s", "share"
    );
    for l in &b.lines {
        let _ = writeln!(
            s,
            "0x{:03X}  {:<20} {:>3} {:>5} {:>10.1} {:>10.0} {:>7.2} %",
            l.id,
            l.name,
            l.dlc,
            l.bits,
            l.frames_per_s,
            l.bits_per_s,
            l.share * 100.0
        );
    }
    let _ = writeln!(
        s,
        "{:<6} {:<20} {:>3} {:>5} {:>10.1} {:>10.0} {:>7.2} %",
        "total",
        "",
        "",
        "",
        b.lines.iter().map(|l| l.frames_per_s).sum::<f64>(),
        b.bits_per_s(),
        b.load * 100.0
    );
    let _ = writeln!(
        s,
        "max control rate within {:.0} % load: {:.0} Hz ({:.0} bits per cycle)",
        budget::MAX_PLANNED_LOAD * 100.0,
        b.max_rate_hz(budget::MAX_PLANNED_LOAD).floor(),
        b.bits_per_cycle()
    );
    s
}

fn run_dump(a: DumpArgs) -> anyhow::Result<ExitCode> {
    let config: TransportConfig = a.transport.parse()?;
    let iface_name = match &config {
        TransportConfig::SocketCan { interface } => interface.clone(),
        TransportConfig::Udp { .. } => "udp".to_owned(),
    };
    let interface = Interface::new(&iface_name)?;
    let precision = if a.nanos {
        Precision::Nanos
    } else {
        Precision::Micros
    };
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    runtime.block_on(async move {
        let mut transport = AnyTransport::open_config(&config).await?;
        let mut out = std::io::stdout().lock();
        let mut seen = 0u64;
        // Ctrl-C ends the monitor cleanly (exit 0, every line printed), also when the shell
        // that started it left SIGINT ignored (a background job without job control)
        let interrupted = tokio::signal::ctrl_c();
        tokio::pin!(interrupted);
        while a.count.is_none_or(|n| seen < n) {
            let received = tokio::select! {
                r = transport.recv() => r?,
                _ = &mut interrupted => break,
            };
            seen += 1;
            let (frame, rx_time_ns) = match received {
                Received::Frame { frame, rx_time_ns } => (frame, rx_time_ns),
                Received::Event {
                    error_frame,
                    rx_time_ns,
                    ..
                } => (error_frame, rx_time_ns),
            };
            let record = Record {
                timestamp_ns: rx_time_ns,
                interface,
                frame,
                direction: None,
            };
            let decoded = match received {
                Received::Event { event, .. } => format!("{event:?}"),
                Received::Frame { .. } => match decode_unchecked(&frame) {
                    Ok((msg, alive)) => format!("{msg:?} alive={alive}"),
                    Err(e) => format!("undecoded: {e}"),
                },
            };
            writeln!(out, "{}  ; {decoded}", record.text(precision))?;
        }
        anyhow::Ok(ExitCode::SUCCESS)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn budget_table_lists_every_message_and_the_total() {
        let b = BusBudget::of(TrafficPlan::at_rate(1000.0)).unwrap();
        let text = render_budget(&b);
        // the cyclic frames (the run's configuration is sent once per run, not budgeted)
        // one axis: the 2-axis frames are not in it
        for m in spec::MESSAGES.iter().filter(|m| spec::is_periodic(m)) {
            if !spec::carried_with_axes(m, 1) {
                assert!(!text.contains(m.name), "{}: {text}", m.name);
                continue;
            }
            assert!(text.contains(m.name), "{text}");
            assert!(text.contains(&format!("0x{:03X}", m.id)), "{text}");
        }
        assert!(text.contains(&format!("{:.2} %", b.load * 100.0)), "{text}");
        assert!(
            text.contains(&format!("{:.0} Hz", b.max_rate_hz(0.5).floor())),
            "{text}"
        );
        for profile in [Profile::Cia408, Profile::Cia401] {
            let b =
                BusBudget::for_profile(&ProfileFrames::of(profile), TrafficPlan::at_rate(1000.0))
                    .unwrap();
            let text = render_budget(&b);
            assert!(text.contains(&format!("profile {profile}")), "{text}");
            for l in &b.lines {
                assert!(text.contains(&l.name), "{text}");
                assert!(text.contains(&format!("0x{:03X}", l.id)), "{text}");
            }
            assert!(
                text.contains(&format!("{:.0} Hz", b.max_rate_hz(0.5).floor())),
                "{text}"
            );
        }
    }
}
