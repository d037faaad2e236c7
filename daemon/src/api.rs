//! The local control API (HTTP/JSON on a loopback address): `POST /runs` starts a scenario,
//! `POST /runs/stop` stops the run in progress, `POST /runs/rearm` clears a latched safe state
//! of the run in progress (the explicit re-enable), `GET /status` reads the state and last result.
//! Run names are checked so that no request can write outside the log directory. Every route
//! that acts is a POST and every GET only reads: `daemon::guard`, in front of all of them
//! ([`app`]), requires the daemon's token for every method but GET/HEAD.

use std::net::SocketAddr;
use std::sync::{Arc, Mutex};

use axum::extract::rejection::JsonRejection;
use axum::extract::State;
use axum::http::StatusCode;
use axum::routing::{get, post};
use axum::{Json, Router};
use serde_json::{json, Value};
use tokio::sync::{mpsc, oneshot};

use super::bridge::{Ctl, StartError};
use super::config::BenchConfig;
use super::guard::Guard;
use super::live::LiveHub;
use super::scenario::{Scenario, Status};
use super::token::Token;

#[derive(Clone)]
struct ApiState {
    ctl: mpsc::UnboundedSender<Ctl>,
    status: Arc<Mutex<Status>>,
}

type Reply = (StatusCode, Json<Value>);

fn error(code: StatusCode, message: String) -> Reply {
    (code, Json(json!({ "error": message })))
}

/// The daemon's whole HTTP surface: the API's routes, the live page's (unless `[live] web =
/// false`), all behind the guard for the API listening on `api` with `token`.
pub fn app(
    ctl: mpsc::UnboundedSender<Ctl>,
    status: Arc<Mutex<Status>>,
    cfg: &BenchConfig,
    hub: &LiveHub,
    api: SocketAddr,
    token: Token,
    token_hint: String,
) -> Router {
    let routes = super::live_web::with_dashboard(router(ctl, status), &cfg.live, hub);
    Guard::new(
        api,
        token,
        token_hint,
        &cfg.api_guard,
        super::live_web::PUBLIC_PATHS,
    )
    .protect(routes)
}

/// The API's routes (without the guard: [`app`] is what the daemon serves).
pub fn router(ctl: mpsc::UnboundedSender<Ctl>, status: Arc<Mutex<Status>>) -> Router {
    Router::new()
        .route("/status", get(get_status))
        .route("/runs", post(start_run))
        .route("/runs/stop", post(stop_run))
        .route("/runs/rearm", post(rearm_run))
        .with_state(ApiState { ctl, status })
}

async fn get_status(State(s): State<ApiState>) -> Json<Status> {
    Json(s.status.lock().unwrap_or_else(|p| p.into_inner()).clone())
}

async fn start_run(
    State(s): State<ApiState>,
    body: Result<Json<Scenario>, JsonRejection>,
) -> Reply {
    let Json(scenario) = match body {
        Ok(b) => b,
        Err(e) => {
            // 413 (size) and 415 (not JSON) keep their codes: a client must know what was
            // refused; every other rejection (syntax, a field's type, an unknown field) is a 400
            // whose text names the field
            let code = match e {
                JsonRejection::MissingJsonContentType(_) => StatusCode::UNSUPPORTED_MEDIA_TYPE,
                _ if e.status() == StatusCode::PAYLOAD_TOO_LARGE => e.status(),
                _ => StatusCode::BAD_REQUEST,
            };
            return error(code, format!("bad scenario: {}", e.body_text()));
        }
    };
    let now_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let valid = match scenario.validate(now_s) {
        Ok(v) => v,
        Err(e) => return error(StatusCode::BAD_REQUEST, e.to_string()),
    };
    let (tx, rx) = oneshot::channel();
    if s.ctl.send(Ctl::Start(Box::new(valid), tx)).is_err() {
        return error(
            StatusCode::SERVICE_UNAVAILABLE,
            "the bridge has stopped".into(),
        );
    }
    match rx.await {
        Ok(Ok((name, mcap))) => (
            StatusCode::ACCEPTED,
            Json(json!({ "name": name, "mcap": mcap })),
        ),
        Ok(Err(e @ (StartError::Busy(_) | StartError::Exists(_)))) => {
            error(StatusCode::CONFLICT, e.to_string())
        }
        Ok(Err(e)) => error(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()),
        Err(_) => error(
            StatusCode::SERVICE_UNAVAILABLE,
            "the bridge has stopped".into(),
        ),
    }
}

async fn stop_run(State(s): State<ApiState>) -> Reply {
    let (tx, rx) = oneshot::channel();
    if s.ctl.send(Ctl::Stop(tx)).is_err() {
        return error(
            StatusCode::SERVICE_UNAVAILABLE,
            "the bridge has stopped".into(),
        );
    }
    match rx.await {
        Ok(Some(name)) => (StatusCode::ACCEPTED, Json(json!({ "stopping": name }))),
        Ok(None) => error(StatusCode::CONFLICT, "no run in progress".into()),
        Err(_) => error(
            StatusCode::SERVICE_UNAVAILABLE,
            "the bridge has stopped".into(),
        ),
    }
}

/// 202 with the run's name; 409 when there is no run, nothing latched, or the core is still
/// in its safe state.
async fn rearm_run(State(s): State<ApiState>) -> Reply {
    let (tx, rx) = oneshot::channel();
    if s.ctl.send(Ctl::Rearm(tx)).is_err() {
        return error(
            StatusCode::SERVICE_UNAVAILABLE,
            "the bridge has stopped".into(),
        );
    }
    match rx.await {
        Ok(Ok(name)) => (StatusCode::ACCEPTED, Json(json!({ "rearmed": name }))),
        Ok(Err(e)) => error(StatusCode::CONFLICT, e.to_string()),
        Err(_) => error(
            StatusCode::SERVICE_UNAVAILABLE,
            "the bridge has stopped".into(),
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bridge::RearmError;
    use crate::client::ApiClient;
    use crate::scenario::Scenario;

    fn status() -> Status {
        Status::idle("t", "udp://127.0.0.1:1", "runs")
    }

    /// The API against a stand-in bridge that accepts every start and has no run to stop.
    #[test]
    fn bad_requests_are_refused_before_reaching_the_bridge() {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .unwrap();
        let (ctl_tx, mut ctl_rx) = mpsc::unbounded_channel();
        let app = router(ctl_tx, Arc::new(Mutex::new(status())));
        let listener = rt
            .block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))
            .unwrap();
        let addr = listener.local_addr().unwrap();
        rt.spawn(async move { axum::serve(listener, app).await });
        let names = Arc::new(Mutex::new(Vec::new()));
        let seen = Arc::clone(&names);
        rt.spawn(async move {
            while let Some(c) = ctl_rx.recv().await {
                match c {
                    Ctl::Start(sc, reply) => {
                        seen.lock().unwrap().push(sc.name.clone());
                        let _ = reply.send(Ok((
                            sc.name.clone(),
                            format!("runs/{}.mcap", sc.name).into(),
                        )));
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
        let client_thread = std::thread::spawn(move || {
            let c = ApiClient::new(addr);
            assert_eq!(c.status().unwrap().bench_id, "t");
            let mut sc = Scenario {
                case: 3,
                controller: "C1".into(),
                rate_hz: 1000.0,
                delay_periods: 1.0,
                duration_s: Some(1.0),
                name: Some("../../etc/x".into()),
                stimulus: None,
                axes: vec![],
            };
            let e = c.start(&sc).unwrap_err().to_string();
            assert!(e.contains("400") && e.contains("name"), "{e}");
            sc.name = Some("ok-run".into());
            sc.rate_hz = 1e6;
            let e = c.start(&sc).unwrap_err().to_string();
            assert!(e.contains("400") && e.contains("rate_hz"), "{e}");
            sc.rate_hz = 1000.0;
            assert_eq!(c.start(&sc).unwrap(), "ok-run");
            let e = c.stop().unwrap_err().to_string();
            assert!(e.contains("409"), "{e}");
            let e = c.rearm().unwrap_err().to_string();
            assert!(e.contains("409") && e.contains("no run"), "{e}");
            // an unknown field is refused by the schema (deny_unknown_fields)
            let agent: ureq::Agent = ureq::Agent::config_builder()
                .http_status_as_error(false)
                .build()
                .into();
            let r = agent
                .post(format!("http://{addr}/runs"))
                .header("content-type", "application/json")
                .send(r#"{"case":3,"controller":"C1","rate_hz":1000,"delay_periods":1,"log_dir":"/"}"#)
                .unwrap();
            assert_eq!(r.status(), 400);
        });
        client_thread.join().unwrap();
        // the stand-in bridge saw exactly the one valid start
        assert_eq!(*names.lock().unwrap(), vec!["ok-run".to_owned()]);
    }
}
