//! `spoolbench-daemon`: the bench daemon. Bridges the core's iceoryx2 samples to CAN frames and
//! back, writes one MCAP log per run, supervises the core, and serves the local control API.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use daemon::{server, BenchConfig};

#[derive(Debug, Parser)]
#[command(
    version,
    about = "The spoolbench daemon: iceoryx2 <-> CAN bridge, MCAP logs, control API"
)]
struct Args {
    /// Bench configuration (TOML); built-in defaults without it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override the config's transport URL.
    #[arg(long)]
    transport: Option<String>,
    /// Override the config's API address (loopback only).
    #[arg(long)]
    api: Option<std::net::SocketAddr>,
    /// Override the config's log directory.
    #[arg(long)]
    log_dir: Option<PathBuf>,
    /// Override the config's bench id.
    #[arg(long)]
    bench: Option<String>,
    /// Log format on stderr.
    #[arg(long, value_enum, default_value = "human")]
    log_format: LogFormat,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum LogFormat {
    Human,
    Json,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    // colour only for a person at a terminal: a log file or a journal gets plain text
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr);
    match args.log_format {
        LogFormat::Human => builder.init(),
        LogFormat::Json => builder.json().init(),
    }
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let result = (|| -> anyhow::Result<()> {
        let (mut cfg, text) = match &args.config {
            Some(p) => BenchConfig::load(p)?,
            None => (BenchConfig::default(), String::new()),
        };
        let origin = args.config.clone().unwrap_or_else(|| "<defaults>".into());
        if let Some(t) = &args.transport {
            cfg.transport = t.clone();
        }
        if let Some(a) = args.api {
            cfg.api = a;
        }
        if let Some(d) = &args.log_dir {
            cfg.log_dir = d.clone();
        }
        if let Some(b) = &args.bench {
            cfg.bench_id = b.clone();
        }
        cfg.validate(&origin)?;
        // the bridge has its own thread and runtime (`server`); this one serves the API
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .context("tokio runtime")?;
        rt.block_on(server::serve(cfg, text))
    })();
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("spoolbench-daemon: error: {}", daemon::error_chain(&e));
            ExitCode::from(2)
        }
    }
}
