//! Body of the control API's fuzz target (`fuzz/fuzz_targets/api_request.rs`): arbitrary bytes as the
//! whole input of one HTTP/1 connection, served by the daemon's own stack (hyper's HTTP/1 server
//! as `listener` configures it, the guard, the API and live-page routes) against a
//! stand-in bridge. Kept in the library so `cargo test` runs it over the seed corpus.
//!
//! Properties checked for every input (a panic is a finding): the answer is empty or HTTP/1.x;
//! it never shows the token to an input that did not carry it; a control reaches the bridge only
//! if the input presents the token. (The guard's refusals repeat nothing of the request at all:
//! the first run of this target found a Host value echoed into its 421.) The seed test also checks each seed's expected status (the first three characters of
//! its file name).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Duration;

use axum::Router;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

use crate::bridge::{Ctl, RearmError};
use crate::config::BenchConfig;
use crate::live::LiveHub;
use crate::scenario::Status;
use crate::token::Token;

/// The stand-in daemon's token: fixed, so that seeds can carry it and the fuzzer can reach the
/// routes behind the credential.
pub const FUZZ_TOKEN: &str = "5b0011be9c4a6d2e8f7a1c3b5d7e9f0a2b4c6d8e0f1a3b5c7d9e1f2a4b6c8d0e";
/// The stand-in daemon's address (what a valid Host names).
pub const FUZZ_API: &str = "127.0.0.1:7878";

struct Harness {
    rt: tokio::runtime::Runtime,
    app: Router,
    /// Controls the stand-in bridge has received.
    controls: Arc<AtomicU64>,
}

fn harness() -> &'static Harness {
    static H: OnceLock<Harness> = OnceLock::new();
    H.get_or_init(|| {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("a tokio runtime");
        let (ctl_tx, mut ctl_rx) = tokio::sync::mpsc::unbounded_channel();
        let controls = Arc::new(AtomicU64::new(0));
        let seen = Arc::clone(&controls);
        rt.spawn(async move {
            while let Some(c) = ctl_rx.recv().await {
                seen.fetch_add(1, Ordering::Relaxed);
                match c {
                    Ctl::Start(sc, reply) => {
                        let _ = reply.send(Ok((sc.name.clone(), "runs/fuzz.mcap".into())));
                    }
                    Ctl::Stop(reply) => {
                        let _ = reply.send(None);
                    }
                    Ctl::Rearm(reply) => {
                        let _ = reply.send(Err(RearmError::NoRun));
                    }
                    _ => {}
                }
            }
        });
        let status = Status::idle("fuzz", "udp://127.0.0.1:1", "runs");
        let mut cfg = BenchConfig::default();
        cfg.api_guard.body_timeout_ms = 200;
        let token = Token::parse(FUZZ_TOKEN).expect("FUZZ_TOKEN is a token");
        let app = crate::api::app(
            ctl_tx,
            Arc::new(Mutex::new(status)),
            &cfg,
            &LiveHub::new(1000.0),
            FUZZ_API.parse().expect("FUZZ_API is an address"),
            token,
            "fuzz.token".into(),
        );
        Harness { rt, app, controls }
    })
}

/// What one input did (for the seed test).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Outcome {
    /// The status of the first response, if any.
    pub first_status: Option<u16>,
    /// Controls that reached the bridge.
    pub controls: u64,
    /// Whether the answer holds the token.
    pub shows_token: bool,
}

/// Serves `data` as one connection's input and checks the properties above.
pub fn api_request(data: &[u8]) -> Outcome {
    let h = harness();
    let before = h.controls.load(Ordering::Relaxed);
    let out = h.rt.block_on(async {
        let (client, server) = tokio::io::duplex(1 << 16);
        let mut b = hyper::server::conn::http1::Builder::new();
        // half_close: the input ends with EOF right after its requests; without it hyper may
        // close on that EOF before answering, and the properties would see no answer at all
        b.timer(TokioTimer::new())
            .half_close(true)
            .header_read_timeout(Duration::from_millis(200))
            .max_header_size(crate::listener::MAX_HEADER_BYTES);
        let conn = b
            .serve_connection(
                TokioIo::new(server),
                TowerToHyperService::new(h.app.clone()),
            )
            .with_upgrades();
        let (mut rd, mut wr) = tokio::io::split(client);
        let write = async {
            let _ = wr.write_all(data).await;
            let _ = wr.shutdown().await;
        };
        let read = async {
            let mut out = Vec::new();
            let _ = rd.read_to_end(&mut out).await;
            out
        };
        let all = async {
            let (_, _, out) = tokio::join!(conn, write, read);
            out
        };
        tokio::time::timeout(Duration::from_secs(5), all)
            .await
            .unwrap_or_default()
    });
    let controls = h.controls.load(Ordering::Relaxed) - before;
    assert!(
        out.is_empty() || out.starts_with(b"HTTP/1."),
        "not an HTTP answer: {:?}",
        String::from_utf8_lossy(&out[..out.len().min(200)])
    );
    // disclosure: the token in an answer to an input that did not carry it
    assert!(
        contains(data, FUZZ_TOKEN.as_bytes()) || !contains(&out, FUZZ_TOKEN.as_bytes()),
        "the answer shows the token to a client that did not send it"
    );
    assert!(
        controls == 0 || contains(data, FUZZ_TOKEN.as_bytes()),
        "{controls} control(s) reached the bridge from an input without the token"
    );
    let first_status = out
        .get(9..12)
        .and_then(|c| std::str::from_utf8(c).ok())
        .and_then(|c| c.parse().ok());
    Outcome {
        first_status,
        controls,
        shows_token: contains(&out, FUZZ_TOKEN.as_bytes()),
    }
}

fn contains(hay: &[u8], needle: &[u8]) -> bool {
    hay.windows(needle.len()).any(|w| w == needle)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every seed runs clean and gets the status its name starts with; the authenticated
    /// starts reach the bridge and nothing else does.
    #[test]
    fn seeds_run_clean_with_their_expected_status() {
        let dir =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/seeds/api_request");
        let mut entries: Vec<_> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .collect();
        entries.sort();
        assert!(entries.len() >= 10, "{} seeds", entries.len());
        let mut reached = 0;
        for p in &entries {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            let data = std::fs::read(p).unwrap();
            let o = api_request(&data);
            let expected: Option<u16> = name.get(..3).and_then(|c| c.parse().ok());
            match expected {
                Some(code) => assert_eq!(o.first_status, Some(code), "{name}: {o:?}"),
                // "none-...": the connection is closed unanswered
                None => assert_eq!(o.first_status, None, "{name}: {o:?}"),
            }
            if name.contains("-not-echoed") {
                assert!(!o.shows_token, "{name}: the refusal repeats the request");
            }
            if name.contains("-reaches-bridge") {
                assert!(o.controls > 0, "{name}: {o:?}");
                reached += 1;
            } else {
                assert_eq!(o.controls, 0, "{name}: {o:?}");
            }
        }
        assert!(reached >= 2, "seeds reaching the bridge: {reached}");
    }
}
