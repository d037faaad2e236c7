//! VM probe: proves inside the test VM that a static binary can move CAN frames on vcan0
//! (socketcan 4 + tokio), use iceoryx2 0.10 shared memory, and reports clock and timer costs.

use std::process::ExitCode;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, ensure, Context, Result};
use clap::{Parser, Subcommand};
use iceoryx2::prelude::*;
use socketcan::{EmbeddedFrame, Id, StandardId};

#[derive(Parser)]
#[command(about = "Checks SocketCAN, iceoryx2 and timers inside the spoolbench test VM")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Sends FRAMES numbered frames on IFACE and receives them back on a second socket.
    Can {
        #[arg(long, default_value = "vcan0")]
        iface: String,
        #[arg(long, default_value_t = 10_000)]
        frames: u32,
        /// 11-bit identifier of the probe frames (hex, e.g. 0x123).
        #[arg(long, default_value = "0x123", value_parser = parse_hex_u16)]
        id: u16,
        /// Frames in flight at most: bounds what a slow reader (candump) must buffer.
        #[arg(long, default_value_t = 64)]
        window: u64,
        #[arg(long, default_value_t = 120)]
        timeout_s: u64,
    },
    /// Loan-send-receive of SAMPLES iceoryx2 samples by one publisher/subscriber in one thread.
    IpcLocal {
        #[arg(long, default_value_t = 10_000)]
        samples: u64,
    },
    /// Publishes SAMPLES numbered samples to SERVICE once a subscriber is connected.
    IpcPub {
        #[arg(long, default_value = "spoolbench/vm-probe")]
        service: String,
        #[arg(long, default_value_t = 1000)]
        samples: u64,
        #[arg(long, default_value_t = 60)]
        timeout_s: u64,
    },
    /// Receives SAMPLES numbered samples from SERVICE and checks that none is missing.
    IpcSub {
        #[arg(long, default_value = "spoolbench/vm-probe")]
        service: String,
        #[arg(long, default_value_t = 1000)]
        samples: u64,
        #[arg(long, default_value_t = 60)]
        timeout_s: u64,
    },
    /// Cost of reading the monotonic clock, and lateness of a periodic sleep loop at PERIOD_US.
    Timing {
        #[arg(long, default_value_t = 1000)]
        period_us: u64,
        #[arg(long, default_value_t = 2000)]
        ticks: u64,
    },
}

fn parse_hex_u16(s: &str) -> Result<u16, String> {
    let digits = s.trim_start_matches("0x").trim_start_matches("0X");
    u16::from_str_radix(digits, 16).map_err(|e| format!("'{s}' is not a hex CAN id: {e}"))
}

/// Probe payload: the sequence number and its complement, so content errors are detectable.
fn probe_payload(seq: u32) -> [u8; 8] {
    let mut data = [0u8; 8];
    data[..4].copy_from_slice(&seq.to_le_bytes());
    data[4..].copy_from_slice(&(seq ^ 0xA5A5_A5A5).to_le_bytes());
    data
}

async fn can_roundtrip(
    iface: &str,
    frames: u32,
    id: u16,
    window: u64,
    timeout_s: u64,
) -> Result<()> {
    let sid = StandardId::new(id).with_context(|| format!("CAN id {id:#x} is not an 11-bit id"))?;
    let rx =
        socketcan::tokio::CanSocket::open(iface).with_context(|| format!("open {iface} (rx)"))?;
    let tx =
        socketcan::tokio::CanSocket::open(iface).with_context(|| format!("open {iface} (tx)"))?;
    let received = Arc::new(AtomicU64::new(0));
    let progress = Arc::new(tokio::sync::Notify::new());

    let rx_task = {
        let received = Arc::clone(&received);
        let progress = Arc::clone(&progress);
        tokio::spawn(async move {
            let mut expected: u32 = 0;
            let mut foreign: u64 = 0;
            while expected < frames {
                let frame = rx.read_frame().await.context("read_frame")?;
                if frame.id() != Id::Standard(sid) {
                    foreign += 1;
                    continue;
                }
                ensure!(
                    frame.data() == probe_payload(expected),
                    "frame {expected}: got data {:02x?}, expected {:02x?}",
                    frame.data(),
                    probe_payload(expected)
                );
                expected += 1;
                received.store(u64::from(expected), Ordering::Release);
                progress.notify_one();
            }
            Ok::<u64, anyhow::Error>(foreign)
        })
    };

    let t0 = Instant::now();
    let send_all = async {
        for seq in 0..frames {
            while u64::from(seq) >= received.load(Ordering::Acquire) + window {
                progress.notified().await;
            }
            let frame =
                socketcan::CanFrame::new(sid, &probe_payload(seq)).context("build CAN frame")?;
            tx.write_frame(frame)
                .await
                .with_context(|| format!("write frame {seq}"))?;
        }
        Ok::<(), anyhow::Error>(())
    };
    let limit = Duration::from_secs(timeout_s);
    tokio::time::timeout(limit, send_all)
        .await
        .with_context(|| format!("sending {frames} frames took more than {timeout_s} s"))??;
    let foreign = tokio::time::timeout(limit, rx_task)
        .await
        .with_context(|| {
            format!(
                "received only {} of {frames} frames within {timeout_s} s",
                received.load(Ordering::Acquire)
            )
        })???;
    let elapsed_s = t0.elapsed().as_secs_f64();
    println!(
        "PROBE can iface={iface} frames={frames} id={id:#x} foreign={foreign} elapsed_s={elapsed_s:.3} frames_per_s={:.0}",
        f64::from(frames) / elapsed_s
    );
    Ok(())
}

fn ipc_local(samples: u64) -> Result<()> {
    let node = NodeBuilder::new()
        .create::<ipc::Service>()
        .context("create iceoryx2 node")?;
    let service = node
        .service_builder(
            &"spoolbench/vm-probe-local"
                .try_into()
                .context("service name")?,
        )
        .publish_subscribe::<u64>()
        .open_or_create()
        .context("create service")?;
    let publisher = service
        .publisher_builder()
        .create()
        .context("create publisher")?;
    let subscriber = service
        .subscriber_builder()
        .create()
        .context("create subscriber")?;
    let t0 = Instant::now();
    for seq in 0..samples {
        let sample = publisher.loan_uninit().context("loan")?;
        sample.write_payload(seq).send().context("send")?;
        let got = subscriber
            .receive()
            .context("receive")?
            .with_context(|| format!("sample {seq} not received"))?;
        ensure!(*got == seq, "sample {seq}: received {}", *got);
    }
    let per_sample_us = t0.elapsed().as_secs_f64() * 1e6 / samples.max(1) as f64;
    println!("PROBE ipc-local samples={samples} loan_send_receive_us={per_sample_us:.2}");
    Ok(())
}

fn ipc_pub(service_name: &str, samples: u64, timeout_s: u64) -> Result<()> {
    let node = NodeBuilder::new()
        .create::<ipc::Service>()
        .context("create iceoryx2 node")?;
    let service = node
        .service_builder(&service_name.try_into().context("service name")?)
        .publish_subscribe::<u64>()
        .subscriber_max_buffer_size(64)
        .open_or_create()
        .context("open or create service")?;
    let publisher = service
        .publisher_builder()
        .create()
        .context("create publisher")?;
    let deadline = Instant::now() + Duration::from_secs(timeout_s);
    while service.dynamic_config().number_of_subscribers() == 0 {
        ensure!(
            Instant::now() < deadline,
            "no subscriber on '{service_name}' within {timeout_s} s"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let t0 = Instant::now();
    for seq in 0..samples {
        // The publisher connects to a new subscriber on its next send, so the first sends can
        // reach nobody: repeat a sample until it was delivered to a subscriber.
        loop {
            let sample = publisher.loan_uninit().context("loan")?;
            if sample.write_payload(seq).send().context("send")? > 0 {
                break;
            }
            ensure!(
                Instant::now() < deadline,
                "sample {seq} reached no subscriber within {timeout_s} s"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
        // Paced so that the subscriber's buffer of 64 never overflows on a slow emulated CPU.
        std::thread::sleep(Duration::from_micros(200));
    }
    println!(
        "PROBE ipc-pub service={service_name} samples={samples} elapsed_s={:.3}",
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

fn ipc_sub(service_name: &str, samples: u64, timeout_s: u64) -> Result<()> {
    let node = NodeBuilder::new()
        .create::<ipc::Service>()
        .context("create iceoryx2 node")?;
    let service = node
        .service_builder(&service_name.try_into().context("service name")?)
        .publish_subscribe::<u64>()
        .subscriber_max_buffer_size(64)
        .open_or_create()
        .context("open or create service")?;
    let subscriber = service
        .subscriber_builder()
        .create()
        .context("create subscriber")?;
    let deadline = Instant::now() + Duration::from_secs(timeout_s);
    let mut expected = 0u64;
    while expected < samples {
        match subscriber.receive().context("receive")? {
            Some(sample) => {
                ensure!(
                    *sample == expected,
                    "expected sample {expected}, got {}",
                    *sample
                );
                expected += 1;
            }
            None => {
                if Instant::now() > deadline {
                    bail!("received {expected} of {samples} samples within {timeout_s} s");
                }
                std::thread::sleep(Duration::from_micros(100));
            }
        }
    }
    println!("PROBE ipc-sub service={service_name} samples={samples} in_order=true");
    Ok(())
}

fn timing(period_us: u64, ticks: u64) -> Result<()> {
    ensure!(
        period_us > 0 && ticks > 0,
        "--period-us and --ticks must be positive"
    );
    const CLOCK_READS: u32 = 100_000;
    let t0 = Instant::now();
    let mut last = t0;
    for _ in 0..CLOCK_READS {
        last = std::hint::black_box(Instant::now());
    }
    let clock_read_ns = (last - t0).as_secs_f64() * 1e9 / f64::from(CLOCK_READS);

    let period = Duration::from_micros(period_us);
    let start = Instant::now();
    let mut late_max = Duration::ZERO;
    let mut late_sum = Duration::ZERO;
    let mut overruns = 0u64;
    for k in 1..=ticks {
        let deadline = start + period * u32::try_from(k).context("too many ticks")?;
        if let Some(wait) = deadline.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let late = Instant::now().saturating_duration_since(deadline);
        late_max = late_max.max(late);
        late_sum += late;
        if late > period {
            overruns += 1;
        }
    }
    let clocksource =
        std::fs::read_to_string("/sys/devices/system/clocksource/clocksource0/current_clocksource")
            .unwrap_or_else(|_| "unknown".into());
    println!(
        "PROBE timing clocksource={} clock_read_ns={clock_read_ns:.0} period_us={period_us} ticks={ticks} late_mean_us={:.1} late_max_us={:.1} overruns={overruns}",
        clocksource.trim(),
        late_sum.as_secs_f64() * 1e6 / ticks as f64,
        late_max.as_secs_f64() * 1e6
    );
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.cmd {
        Cmd::Can {
            iface,
            frames,
            id,
            window,
            timeout_s,
        } => tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .build()
            .context("build tokio runtime")
            .and_then(|rt| rt.block_on(can_roundtrip(&iface, frames, id, window, timeout_s))),
        Cmd::IpcLocal { samples } => ipc_local(samples),
        Cmd::IpcPub {
            service,
            samples,
            timeout_s,
        } => ipc_pub(&service, samples, timeout_s),
        Cmd::IpcSub {
            service,
            samples,
            timeout_s,
        } => ipc_sub(&service, samples, timeout_s),
        Cmd::Timing { period_us, ticks } => timing(period_us, ticks),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("PROBE ERROR: {e:#}");
            ExitCode::FAILURE
        }
    }
}
