//! The local control API (HTTP/JSON on a loopback address): `POST /runs` starts a scenario,
//! `POST /runs/stop` stops the run in progress, `GET /status` reads the state and last result.
//! Run names are checked so that no request can write outside the log directory.

use std::sync::{Arc, Mutex};

use axum::extract::rejection::JsonRejection;
use axum::extract::State;
use axum::http::StatusCode;
use axum::routing::{get, post};
use axum::{Json, Router};
use serde_json::{json, Value};
use tokio::sync::{mpsc, oneshot};

use super::bridge::{Ctl, StartError};
use super::scenario::{Scenario, Status};

#[derive(Clone)]
struct ApiState {
    ctl: mpsc::UnboundedSender<Ctl>,
    status: Arc<Mutex<Status>>,
}

type Reply = (StatusCode, Json<Value>);

fn error(code: StatusCode, message: String) -> Reply {
    (code, Json(json!({ "error": message })))
}

/// The API's routes.
pub fn router(ctl: mpsc::UnboundedSender<Ctl>, status: Arc<Mutex<Status>>) -> Router {
    Router::new()
        .route("/status", get(get_status))
        .route("/runs", post(start_run))
        .route("/runs/stop", post(stop_run))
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
            return error(
                StatusCode::BAD_REQUEST,
                format!("bad scenario: {}", e.body_text()),
            )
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
