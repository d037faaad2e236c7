//! The daemon process's body: opens the transport, starts the iceoryx2 thread, the bridge and
//! the control API, and shuts down cleanly on SIGINT/SIGTERM (a run in progress is stopped and
//! its MCAP finished with the summary).

use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::Context;
use can_protocol::AnyTransport;
use tokio::signal::unix::{signal, SignalKind};
use tokio::sync::{mpsc, oneshot};

use super::api;
use super::bridge::{Bridge, Ctl};
use super::config::BenchConfig;
use super::ipc_side::IpcSide;
use super::live::LiveHub;
use super::relay::any::AnyProfile;
use super::scenario::Status;
use super::token::{Token, TokenFile};
use std::io::IsTerminal;

/// Runs the daemon until SIGINT/SIGTERM.
pub async fn serve(cfg: BenchConfig, config_text: String) -> anyhow::Result<()> {
    std::fs::create_dir_all(&cfg.log_dir)
        .with_context(|| format!("cannot create the log directory {}", cfg.log_dir.display()))?;
    let status = Arc::new(Mutex::new(Status::idle(
        cfg.bench_id.clone(),
        cfg.transport.clone(),
        cfg.log_dir.clone(),
    )));
    let (ctl_tx, ctl_rx) = mpsc::unbounded_channel();
    let listener = tokio::net::TcpListener::bind(cfg.api)
        .await
        .with_context(|| format!("cannot listen on {} for the control API", cfg.api))?;
    let api_addr = listener.local_addr()?;
    // the credential of this start, written only once the address is ours (a second daemon on
    // the same address fails above and leaves the first one's token alone)
    let token = Token::generate()?;
    let token_file =
        TokenFile::write(&token, api_addr).context("cannot write the control API's token file")?;
    // what the daemon serves is announced once every part of it is up (below): a daemon that
    // cannot start says only why
    let started = format!(
        "spoolbench daemon: bench {}, transport {}, logs in {}, API http://{} (token in {})",
        cfg.bench_id,
        cfg.transport,
        cfg.log_dir.display(),
        api_addr,
        token_file.path().display()
    );
    // the live samples of every run: the web dashboard and the Foxglove server subscribe
    let live = LiveHub::new(cfg.live.max_rate_hz);
    let foxglove = match cfg.foxglove {
        Some(addr) => {
            Some(super::foxglove_live::FoxgloveLive::start(addr, &cfg.bench_id, &live).await?)
        }
        None => None,
    };
    // the page and its WebSocket share the API's listener (loopback only, one port) and its
    // guard
    let app = api::app(
        ctl_tx.clone(),
        Arc::clone(&status),
        &cfg,
        &live,
        api_addr,
        token.clone(),
        token_file.path().display().to_string(),
    );
    let live_web = cfg.live.web;
    let limits = super::listener::Limits::from(&cfg.api_guard);
    let (ready_tx, ready_rx) = oneshot::channel();
    let bridge = BridgeArgs {
        status,
        ctl_tx: ctl_tx.clone(),
        ctl_rx,
        live: live.clone(),
    };
    let bridge_thread = spawn_bridge_thread(cfg, config_text, bridge, ready_tx)?;
    ready_rx
        .await
        .map_err(|_| anyhow::anyhow!("the bridge thread ended during start-up"))??;
    tracing::info!("{started}");
    if let Some(f) = &foxglove {
        tracing::info!("Foxglove live view: {} (foxglove.sdk.v1)", f.url());
    }
    if live_web {
        tracing::info!(
            "live dashboard: http://{api_addr}/ (read-only; with start/stop: the URL \
             `spoolbench ctl dashboard` prints)"
        );
        // the owner's own terminal may see the credential; a log file or journal may not
        if std::io::stderr().is_terminal() {
            eprintln!(
                "live dashboard with start/stop: http://{api_addr}/#token={}",
                token.expose()
            );
        }
    }
    let (ended_tx, mut ended_rx) = oneshot::channel::<()>();
    std::thread::spawn(move || {
        let _ = bridge_thread.join();
        let _ = ended_tx.send(());
    });
    let api_task = tokio::spawn(super::listener::serve(listener, app, limits));
    let mut sigint = signal(SignalKind::interrupt())?;
    let mut sigterm = signal(SignalKind::terminate())?;
    let why = tokio::select! {
        _ = sigint.recv() => "SIGINT",
        _ = sigterm.recv() => "SIGTERM",
        _ = &mut ended_rx => {
            api_task.abort();
            anyhow::bail!("the bridge stopped");
        }
    };
    tracing::info!("{why}: stopping");
    let (done_tx, done_rx) = oneshot::channel();
    let _ = ctl_tx.send(Ctl::Shutdown(done_tx));
    let _ = tokio::time::timeout(Duration::from_secs(6), done_rx).await;
    let _ = tokio::time::timeout(Duration::from_secs(1), ended_rx).await;
    api_task.abort();
    if let Some(f) = foxglove {
        f.stop().await;
    }
    drop(token_file);
    Ok(())
}

/// What the bridge thread gets from the daemon besides its configuration.
struct BridgeArgs {
    status: Arc<Mutex<Status>>,
    ctl_tx: mpsc::UnboundedSender<Ctl>,
    ctl_rx: mpsc::UnboundedReceiver<Ctl>,
    live: LiveHub,
}

/// The bridge's own thread: SCHED_FIFO (if configured), a single-threaded tokio runtime that
/// owns the transport and the iceoryx2 ports (not `Send`), so that a cycle's frames and samples
/// never cross a thread.
fn spawn_bridge_thread(
    cfg: BenchConfig,
    config_text: String,
    args: BridgeArgs,
    ready: oneshot::Sender<anyhow::Result<()>>,
) -> anyhow::Result<std::thread::JoinHandle<()>> {
    let BridgeArgs {
        status,
        ctl_tx,
        ctl_rx,
        live,
    } = args;
    std::thread::Builder::new()
        .name("bridge".into())
        .spawn(move || {
            let rt = rt_setup::apply(&rt_setup::RtConfig::scheduling(
                cfg.bridge_priority,
                cfg.bridge_cpu,
            ));
            for (step, why) in rt.failures() {
                tracing::warn!(
                    "the bridge thread runs without {step} (latency will suffer): {why}"
                );
            }
            let rt = match tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            {
                Ok(rt) => rt,
                Err(e) => {
                    let _ = ready.send(Err(anyhow::anyhow!("bridge runtime: {e}")));
                    return;
                }
            };
            rt.block_on(async move {
                let opened = async {
                    let transport = AnyTransport::open(&cfg.transport)
                        .await
                        .with_context(|| format!("transport {}", cfg.transport))?;
                    let silence = Duration::from_millis(cfg.supervision.core_silence_ms);
                    let ipc = IpcSide::open(&cfg.bench_id, silence)
                        .map_err(|e| anyhow::anyhow!("iceoryx2: {e}"))?;
                    let profile = AnyProfile::from_settings(&cfg.device, cfg.axis_count())
                        .map_err(|e| anyhow::anyhow!("bench config: {e}"))?;
                    anyhow::Ok((transport, ipc, profile))
                }
                .await;
                let (transport, ipc, profile) = match opened {
                    Ok(x) => x,
                    Err(e) => {
                        let _ = ready.send(Err(e));
                        return;
                    }
                };
                let _ = ready.send(Ok(()));
                Bridge::new(cfg, config_text, transport, ipc, profile, status, ctl_tx)
                    .with_live_hub(live)
                    .serve(ctl_rx)
                    .await;
            });
        })
        .context("cannot start the bridge thread")
}
