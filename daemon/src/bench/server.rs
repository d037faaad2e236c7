//! The daemon process's body: opens the transport, starts the iceoryx2 thread, the bridge and
//! the control API, and shuts down cleanly on SIGINT/SIGTERM (a run in progress is stopped and
//! its MCAP finished with the summary).

use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::Context;
use spoolbench_can::AnyTransport;
use tokio::signal::unix::{signal, SignalKind};
use tokio::sync::{mpsc, oneshot};

use super::bridge::{Bridge, Ctl};
use super::config::BenchConfig;
use super::scenario::Status;
use super::{api, ipc_thread};

/// Runs the daemon until SIGINT/SIGTERM.
pub async fn serve(cfg: BenchConfig, config_text: String) -> anyhow::Result<()> {
    std::fs::create_dir_all(&cfg.log_dir)
        .with_context(|| format!("cannot create the log directory {}", cfg.log_dir.display()))?;
    let transport = AnyTransport::open(&cfg.transport)
        .await
        .with_context(|| format!("transport {}", cfg.transport))?;
    let status = Arc::new(Mutex::new(Status {
        bench_id: cfg.bench_id.clone(),
        transport: cfg.transport.clone(),
        log_dir: cfg.log_dir.clone(),
        state: "idle".into(),
        current: None,
        cycle: None,
        valve_state: None,
        valve_fault: None,
        runs_completed: 0,
        last_result: None,
        foreign_frames_total: 0,
    }));
    let (ipc_tx, ipc_rx) = mpsc::unbounded_channel();
    let silence = Duration::from_millis(cfg.supervision.core_silence_ms);
    let (feedback, _ipc_thread) = ipc_thread::spawn(cfg.bench_id.clone(), silence, ipc_tx)
        .context("cannot start the iceoryx2 thread")?;
    let (ctl_tx, ctl_rx) = mpsc::unbounded_channel();
    let listener = tokio::net::TcpListener::bind(cfg.api)
        .await
        .with_context(|| format!("cannot listen on {} for the control API", cfg.api))?;
    tracing::info!(
        "spoolbench daemon: bench {}, transport {}, logs in {}, API http://{}",
        cfg.bench_id,
        cfg.transport,
        cfg.log_dir.display(),
        cfg.api
    );
    let app = api::router(ctl_tx.clone(), Arc::clone(&status));
    let bridge = Bridge::new(
        cfg,
        config_text,
        transport,
        feedback,
        status,
        ctl_tx.clone(),
    );
    let mut bridge_task = tokio::spawn(bridge.serve(ipc_rx, ctl_rx));
    let api_task = tokio::spawn(async move { axum::serve(listener, app).await });
    let mut sigint = signal(SignalKind::interrupt())?;
    let mut sigterm = signal(SignalKind::terminate())?;
    let why = tokio::select! {
        _ = sigint.recv() => "SIGINT",
        _ = sigterm.recv() => "SIGTERM",
        r = &mut bridge_task => {
            api_task.abort();
            r.context("bridge task")?;
            anyhow::bail!("the bridge stopped");
        }
    };
    tracing::info!("{why}: stopping");
    let (done_tx, done_rx) = oneshot::channel();
    let _ = ctl_tx.send(Ctl::Shutdown(done_tx));
    let _ = tokio::time::timeout(Duration::from_secs(6), done_rx).await;
    let _ = tokio::time::timeout(Duration::from_secs(1), bridge_task).await;
    api_task.abort();
    Ok(())
}
