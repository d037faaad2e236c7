//! The live web dashboard on the control API's loopback listener: `GET /` (and `/live`) serves
//! the page built in `dashboards/web/` (its committed `dist/`, embedded here so that the Rust
//! build never needs node), `GET /live/ws` streams the [`LiveHub`]'s messages as JSON.

use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use tokio::sync::broadcast::error::RecvError;

use super::live::{LiveHub, LiveMsg};

/// The built page (`npm run build` in dashboards/web; the test script checks that the
/// committed files are what a fresh build makes).
const INDEX_HTML: &str = include_str!("../../../dashboards/web/dist/index.html");
const APP_JS: &str = include_str!("../../../dashboards/web/dist/app.js");
const APP_CSS: &str = include_str!("../../../dashboards/web/dist/app.css");

/// The page's routes, with the hub as their state (merged into the API's router).
pub fn router(hub: LiveHub) -> Router {
    Router::new()
        .route("/", get(index))
        .route("/live", get(index))
        .route("/live/app.js", get(app_js))
        .route("/live/app.css", get(app_css))
        .route("/live/ws", get(ws))
        .with_state(hub)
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

async fn ws(State(hub): State<LiveHub>, upgrade: WebSocketUpgrade) -> Response {
    upgrade.on_upgrade(move |socket| stream(socket, hub))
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
async fn stream(mut socket: WebSocket, hub: LiveHub) {
    let mut rx = hub.subscribe();
    if let Some(msg) = hub.current_run().as_ref().and_then(json_text) {
        if socket.send(msg).await.is_err() {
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
                if socket.send(out).await.is_err() {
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
