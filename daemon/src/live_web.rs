//! The live web dashboard on the control API's loopback listener: `GET /` (and `/live`) serves
//! the page built in `dashboards/web/` (its committed `dist/`, embedded here so that the Rust
//! build never needs node), `GET /live/ws` streams the [`LiveHub`]'s messages as JSON to at most
//! `[live] max_viewers` viewers at once.

use std::sync::Arc;
use std::time::Duration;

use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use tokio::sync::broadcast::error::RecvError;
use tokio::sync::{OwnedSemaphorePermit, Semaphore};

use super::config::LiveSettings;
use super::live::{LiveHub, LiveMsg};

/// The built page (`npm run build` in dashboards/web; the test script checks that the
/// committed files are what a fresh build makes).
const INDEX_HTML: &str = include_str!("../../dashboards/web/dist/index.html");
const APP_JS: &str = include_str!("../../dashboards/web/dist/app.js");
const APP_CSS: &str = include_str!("../../dashboards/web/dist/app.css");

/// The page's static files: no data in them, so they never need the token (the page must load
/// to present it); `daemon::guard` is told so.
pub const PUBLIC_PATHS: &[&str] = &["/", "/live", "/live/app.js", "/live/app.css"];

/// The WebSocket subprotocol of the live stream; the server selects it when the page offers it
/// (beside the token entry, `guard::TOKEN_PROTOCOL_PREFIX`, which is never echoed).
pub const LIVE_PROTOCOL: &str = "spoolbench.live.v1";

/// A viewer that takes no message for this long is dropped (it holds one of the viewer slots).
const VIEWER_SEND_TIMEOUT: Duration = Duration::from_secs(10);
/// The page sends nothing but control frames; anything larger is a bad client.
const MAX_INCOMING_MESSAGE_BYTES: usize = 4096;

#[derive(Clone)]
struct LiveWeb {
    hub: LiveHub,
    viewers: Arc<Semaphore>,
    max_viewers: usize,
}

/// The page's routes for at most `max_viewers` live viewers at once (merged into the API's
/// router).
pub fn router(hub: LiveHub, max_viewers: usize) -> Router {
    Router::new()
        .route("/", get(index))
        .route("/live", get(index))
        .route("/live/app.js", get(app_js))
        .route("/live/app.css", get(app_css))
        .route("/live/ws", get(ws))
        .with_state(LiveWeb {
            hub,
            viewers: Arc::new(Semaphore::new(max_viewers)),
            max_viewers,
        })
}

/// `app` with the page's routes merged in, unless the config turns the page off
/// (`[live] web = false`).
pub fn with_dashboard(app: Router, settings: &LiveSettings, hub: &LiveHub) -> Router {
    if settings.web {
        app.merge(router(hub.clone(), settings.max_viewers))
    } else {
        app
    }
}

fn asset(content_type: &'static str, body: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, content_type),
            // a daemon upgrade must not leave an old page in the browser's cache
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
        .into_response()
}

async fn index() -> Response {
    asset("text/html; charset=utf-8", INDEX_HTML)
}

async fn app_js() -> Response {
    asset("text/javascript; charset=utf-8", APP_JS)
}

async fn app_css() -> Response {
    asset("text/css; charset=utf-8", APP_CSS)
}

async fn ws(State(live): State<LiveWeb>, upgrade: WebSocketUpgrade) -> Response {
    let Ok(permit) = Arc::clone(&live.viewers).try_acquire_owned() else {
        return (
            StatusCode::SERVICE_UNAVAILABLE,
            Json(serde_json::json!({
                "error": format!("too many live viewers ({} connected)", live.max_viewers),
                "refused": "viewers",
            })),
        )
            .into_response();
    };
    let hub = live.hub;
    upgrade
        .protocols([LIVE_PROTOCOL])
        .max_message_size(MAX_INCOMING_MESSAGE_BYTES)
        .max_frame_size(MAX_INCOMING_MESSAGE_BYTES)
        .on_upgrade(move |socket| stream(socket, hub, permit))
}

/// Sends `msg`; false when the viewer is gone or has taken nothing for [`VIEWER_SEND_TIMEOUT`].
async fn send(socket: &mut WebSocket, msg: Message) -> bool {
    matches!(
        tokio::time::timeout(VIEWER_SEND_TIMEOUT, socket.send(msg)).await,
        Ok(Ok(()))
    )
}

fn json_text(msg: &LiveMsg) -> Option<Message> {
    match serde_json::to_string(msg) {
        Ok(text) => Some(Message::Text(text.into())),
        Err(e) => {
            tracing::error!("live message not serialisable: {e}");
            None
        }
    }
}

/// One viewer: the run in progress first (if any), then every message of the hub. A viewer that
/// falls behind loses the oldest batches (the hub's channel is bounded and the bridge never
/// waits); it is told with `{"type":"lagged","batches":N}` and the hub counts them.
/// The viewer's slot (`permit`) is held until it leaves.
async fn stream(mut socket: WebSocket, hub: LiveHub, _permit: OwnedSemaphorePermit) {
    let mut rx = hub.subscribe();
    if let Some(msg) = hub.current_run().as_ref().and_then(json_text) {
        if !send(&mut socket, msg).await {
            return;
        }
    }
    loop {
        tokio::select! {
            m = rx.recv() => {
                let out = match m {
                    Ok(msg) => match json_text(&msg) {
                        Some(out) => out,
                        None => continue,
                    },
                    Err(RecvError::Lagged(n)) => {
                        hub.note_lagged(n);
                        tracing::warn!(
                            "a live viewer fell behind: {n} batches dropped ({} in all)",
                            hub.lagged_batches()
                        );
                        Message::Text(format!(r#"{{"type":"lagged","batches":{n}}}"#).into())
                    }
                    Err(RecvError::Closed) => return,
                };
                if !send(&mut socket, out).await {
                    return;
                }
            }
            r = socket.recv() => match r {
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => return,
                // pings are answered by axum; the page sends nothing else
                Some(Ok(_)) => {}
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use futures_util::StreamExt;
    use mcap_log::CycleRecord;
    use tokio_tungstenite::tungstenite::Message as WsMessage;

    fn cycle(k: u64) -> CycleRecord {
        CycleRecord {
            cycle: k,
            t_s: k as f64 * 1e-3,
            ref_position_m: 0.0,
            ref_velocity_m_s: 0.0,
            position_m: 0.0,
            error_m: 0.0,
            x2_hat_m_s: f64::NAN,
            x3_hat_m_s2: f64::NAN,
            x4_hat_m_s3: f64::NAN,
            true_disturbance_m_s3: f64::NAN,
            pilot_command_v: 0.0,
            enabled: true,
            stale: false,
            core: None,
            axis: 0,
        }
    }

    /// The error plot's title says what `LiveSample::error_m` is (the window's sample of
    /// largest |e|, with its sign), in the page source and in the embedded build of it.
    #[test]
    fn the_error_plot_is_titled_as_the_signed_error_it_plots() {
        let source = include_str!("../../dashboards/web/src/main.js");
        let title = |js: &str| -> Option<String> {
            let at = js
                .find("title: 'Tracking error")
                .or_else(|| js.find("title:\"Tracking error"))?;
            let rest = js[at + "title:".len()..].trim_start();
            let q = rest.chars().next()?;
            let end = rest[1..].find(q)?;
            Some(rest[1..=end].to_owned())
        };
        let t = title(source).expect("the error plot in main.js");
        assert!(t.contains("signed") && t.contains("e = y"), "{t}");
        // dist/ is rebuilt from the source (esbuild keeps the string, escaping non-ASCII)
        let built = title(APP_JS).expect("the error plot in dist/app.js");
        let ascii = |s: &str| s.chars().filter(char::is_ascii).collect::<String>();
        assert_eq!(
            ascii(&built.replace("\\u2212", "")),
            ascii(&t),
            "dist/ is not built from src/"
        );
    }

    #[test]
    fn the_config_turns_the_page_off() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let hub = LiveHub::new(1000.0);
        let get = |settings: LiveSettings, path: &'static str| {
            let app = with_dashboard(Router::new(), &settings, &hub);
            rt.block_on(async move {
                let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
                let addr = listener.local_addr().unwrap();
                tokio::spawn(async move { axum::serve(listener, app).await });
                tokio::task::spawn_blocking(move || {
                    let agent: ureq::Agent = ureq::Agent::config_builder()
                        .http_status_as_error(false)
                        .build()
                        .into();
                    agent
                        .get(format!("http://{addr}{path}"))
                        .call()
                        .unwrap()
                        .status()
                        .as_u16()
                })
                .await
                .unwrap()
            })
        };
        let on = LiveSettings::default();
        assert!(on.web);
        let off = LiveSettings {
            web: false,
            ..LiveSettings::default()
        };
        for path in ["/", "/live", "/live/app.js", "/live/app.css"] {
            assert_eq!(get(on.clone(), path), 200, "{path}");
            assert_eq!(get(off.clone(), path), 404, "{path}");
        }
        // a plain GET of the socket is refused as not an upgrade, not missing
        assert_ne!(get(on, "/live/ws"), 404);
        assert_eq!(get(off, "/live/ws"), 404);
    }

    /// The next JSON message.
    async fn next<S>(ws: &mut S) -> serde_json::Value
    where
        S: futures_util::Stream<Item = Result<WsMessage, tokio_tungstenite::tungstenite::Error>>
            + Unpin,
    {
        loop {
            if let WsMessage::Text(t) = ws.next().await.expect("open").expect("frame") {
                return serde_json::from_str(t.as_str()).unwrap();
            }
        }
    }

    /// On a single-threaded runtime the viewer's task cannot run while the test pushes a run's
    /// cycles synchronously, so its receiver overflows exactly as a slow browser's would.
    #[test]
    fn a_viewer_sees_the_run_in_progress_first_and_is_told_what_it_lost() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async {
            let hub = LiveHub::new(1000.0);
            let mut feed = hub.run_started("r1", "C1", 3, 1000.0);
            let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
            let addr = listener.local_addr().unwrap();
            let app = router(hub.clone(), 4);
            tokio::spawn(async move { axum::serve(listener, app).await });
            let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/live/ws"))
                .await
                .unwrap();
            // joined mid-run: the run comes first
            let first = next(&mut ws).await;
            assert_eq!(first["type"], "run_started");
            assert_eq!(first["name"], "r1");
            assert_eq!(first["decimation"], 1);
            // 10 s of a 1 kHz run (400 batches) while the viewer cannot read
            for k in 0..10_000 {
                feed.push_cycle(&cycle(k), 0, 0, 0);
            }
            feed.end("completed");
            let lagged = next(&mut ws).await;
            assert_eq!(lagged["type"], "lagged", "{lagged}");
            let lost = lagged["batches"].as_u64().unwrap();
            assert!(lost > 0);
            assert_eq!(hub.lagged_batches(), lost);
            // the newest batches follow, in order, then the end of the run
            let mut last_cycle = None;
            loop {
                let m = next(&mut ws).await;
                match m["type"].as_str() {
                    Some("samples") => {
                        for s in m["samples"].as_array().unwrap() {
                            let c = s["cycle"].as_u64().unwrap();
                            assert!(last_cycle.is_none_or(|l| c > l));
                            last_cycle = Some(c);
                        }
                    }
                    Some("run_ended") => {
                        assert_eq!(m["reason"], "completed");
                        break;
                    }
                    other => panic!("unexpected {other:?}: {m}"),
                }
            }
            assert_eq!(last_cycle, Some(9_999));
        });
    }
}
