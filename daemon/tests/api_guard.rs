//! The control API's defences, attacked over real TCP on loopback (the daemon's own stack:
//! `api::app` behind the guard, served by `listener::serve`, its token in its 0600 file), against
//! a stand-in bridge that records every control it receives: forged Host (DNS rebinding) and
//! Origin (another site's page) on every state-changing route and on the live WebSocket, missing
//! and wrong credentials, bad bodies and content types, slow and idle clients, too many
//! connections and viewers. Each refusal is checked with its status and named reason, and the
//! stand-in bridge shows that nothing reached it; the owner's client works throughout.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use daemon::bridge::{Ctl, RearmError};
use daemon::client::ApiClient;
use daemon::config::ApiGuardSettings;
use daemon::live::LiveHub;
use daemon::token::{Token, TokenFile};
use daemon::{api, listener, BenchConfig, Scenario, Status};

/// A daemon's HTTP side on a free port with a stand-in bridge.
struct StandIn {
    addr: SocketAddr,
    token: Token,
    /// What the bridge received: "start NAME", "stop", "rearm".
    seen: Arc<Mutex<Vec<String>>>,
    _token_file: TokenFile,
    _rt: tokio::runtime::Runtime,
}

fn status() -> Status {
    Status::idle("guard", "udp://127.0.0.1:1", "runs")
}

impl StandIn {
    fn start(cfg: BenchConfig) -> Self {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .unwrap();
        let listener = rt
            .block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))
            .unwrap();
        let addr = listener.local_addr().unwrap();
        let token = Token::generate().unwrap();
        let token_file = TokenFile::write(&token, addr).unwrap();
        let (ctl_tx, mut ctl_rx) = tokio::sync::mpsc::unbounded_channel();
        let hub = LiveHub::new(1000.0);
        let app = api::app(
            ctl_tx,
            Arc::new(Mutex::new(status())),
            &cfg,
            &hub,
            addr,
            token.clone(),
            token_file.path().display().to_string(),
        );
        rt.spawn(listener::serve(
            listener,
            app,
            listener::Limits::from(&cfg.api_guard),
        ));
        let seen = Arc::new(Mutex::new(Vec::new()));
        let log = Arc::clone(&seen);
        rt.spawn(async move {
            while let Some(c) = ctl_rx.recv().await {
                let mut log = log.lock().unwrap();
                match c {
                    Ctl::Start(sc, reply) => {
                        log.push(format!("start {}", sc.name));
                        let _ = reply.send(Ok((sc.name.clone(), "runs/x.mcap".into())));
                    }
                    Ctl::Stop(reply) => {
                        log.push("stop".into());
                        let _ = reply.send(Some("r".into()));
                    }
                    Ctl::Rearm(reply) => {
                        log.push("rearm".into());
                        let _ = reply.send(Err(RearmError::NoRun));
                    }
                    other => log.push(format!("{other:?}")),
                }
            }
        });
        Self {
            addr,
            token,
            seen,
            _token_file: token_file,
            _rt: rt,
        }
    }

    fn seen(&self) -> Vec<String> {
        self.seen.lock().unwrap().clone()
    }

    fn host(&self) -> String {
        self.addr.to_string()
    }
}

fn cfg(guard: ApiGuardSettings) -> BenchConfig {
    let mut c = BenchConfig {
        api_guard: guard,
        ..BenchConfig::default()
    };
    c.live.max_viewers = 2;
    c
}

/// Sends `raw` and reads until the server closes or `limit` passes; returns the status code
/// (0: no response) and the whole answer.
fn exchange(addr: SocketAddr, raw: &[u8], limit: Duration) -> (u16, String) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(limit)).unwrap();
    let _ = s.write_all(raw);
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    while let Ok(n) = s.read(&mut buf) {
        if n == 0 {
            break;
        }
        out.extend_from_slice(&buf[..n]);
    }
    let text = String::from_utf8_lossy(&out).into_owned();
    (status_of(&text), text)
}

fn status_of(text: &str) -> u16 {
    text.strip_prefix("HTTP/1.1 ")
        .and_then(|r| r.get(..3))
        .and_then(|c| c.parse().ok())
        .unwrap_or(0)
}

/// A request with `Connection: close` and a body if given.
fn request(method: &str, path: &str, headers: &[(&str, &str)], body: &str) -> Vec<u8> {
    let mut r = format!("{method} {path} HTTP/1.1\r\nconnection: close\r\n");
    for (k, v) in headers {
        r.push_str(&format!("{k}: {v}\r\n"));
    }
    if !body.is_empty() || method == "POST" {
        r.push_str(&format!("content-length: {}\r\n", body.len()));
    }
    r.push_str("\r\n");
    r.push_str(body);
    r.into_bytes()
}

const SCENARIO: &str = r#"{"case":3,"controller":"C1","rate_hz":1000,"delay_periods":1,"duration_s":1,"name":"forged"}"#;
const SECOND: Duration = Duration::from_secs(5);

/// The JSON body of an answer.
fn body_json(answer: &str) -> serde_json::Value {
    let body = answer.split_once("\r\n\r\n").map_or("", |(_, b)| b);
    serde_json::from_str(body).unwrap_or(serde_json::Value::Null)
}

fn ws_upgrade(headers: &[(&str, &str)]) -> Vec<u8> {
    let mut h = vec![
        ("upgrade", "websocket"),
        ("sec-websocket-version", "13"),
        ("sec-websocket-key", "dGhlIHNhbXBsZSBub25jZQ=="),
    ];
    h.extend_from_slice(headers);
    let mut r = "GET /live/ws HTTP/1.1\r\nconnection: upgrade\r\n".to_owned();
    for (k, v) in h {
        r.push_str(&format!("{k}: {v}\r\n"));
    }
    r.push_str("\r\n");
    r.into_bytes()
}

#[test]
fn forged_host_and_origin_are_refused_and_change_nothing() {
    let d = StandIn::start(cfg(ApiGuardSettings::default()));
    let bearer = format!("Bearer {}", d.token.expose());
    let host = d.host();
    let posts = [("/runs", SCENARIO), ("/runs/stop", ""), ("/runs/rearm", "")];
    let json = ("content-type", "application/json");
    // DNS rebinding: the browser names the attacker's host; even with the token (which such a
    // page cannot have) nothing passes
    for forged in [
        "evil.example.com",
        &format!("evil.example.com:{}", d.addr.port()),
    ] {
        for (path, body) in posts {
            let raw = request(
                "POST",
                path,
                &[("host", forged), json, ("authorization", &bearer)],
                body,
            );
            let (code, answer) = exchange(d.addr, &raw, SECOND);
            assert_eq!(code, 421, "{path} Host {forged}: {answer}");
            assert_eq!(body_json(&answer)["refused"], "host", "{answer}");
        }
        let (code, _) = exchange(
            d.addr,
            &request("GET", "/status", &[("host", forged)], ""),
            SECOND,
        );
        assert_eq!(code, 421);
        let (code, answer) = exchange(d.addr, &ws_upgrade(&[("host", forged)]), SECOND);
        assert_eq!(code, 421, "{answer}");
    }
    // another site's page (CSRF, cross-site WebSocket): Host right, Origin foreign
    for origin in ["http://evil.example.com", "null"] {
        for (path, body) in posts {
            let raw = request(
                "POST",
                path,
                &[
                    ("host", &host),
                    ("origin", origin),
                    json,
                    ("authorization", &bearer),
                ],
                body,
            );
            let (code, answer) = exchange(d.addr, &raw, SECOND);
            assert_eq!(code, 403, "{path} Origin {origin}: {answer}");
            assert_eq!(body_json(&answer)["refused"], "origin", "{answer}");
        }
        let (code, answer) = exchange(
            d.addr,
            &ws_upgrade(&[("host", &host), ("origin", origin)]),
            SECOND,
        );
        assert_eq!(code, 403, "{answer}");
    }
    assert!(d.seen().is_empty(), "the bridge received {:?}", d.seen());
    // the daemon's own page: its origin is accepted, on the upgrade too
    let own = format!("http://{host}");
    let (code, answer) = exchange(
        d.addr,
        &ws_upgrade(&[("host", &host), ("origin", &own)]),
        Duration::from_millis(500),
    );
    assert_eq!(code, 101, "{answer}");
    let raw = request(
        "POST",
        "/runs/stop",
        &[
            ("host", &host),
            ("origin", &own),
            ("authorization", &bearer),
        ],
        "",
    );
    assert_eq!(exchange(d.addr, &raw, SECOND).0, 202);
    assert_eq!(d.seen(), vec!["stop".to_owned()]);
}

#[test]
fn only_the_token_holder_changes_state() {
    let d = StandIn::start(cfg(ApiGuardSettings::default()));
    let host = d.host();
    let json = ("content-type", "application/json");
    let other = Token::generate().unwrap();
    let wrong = format!("Bearer {}", other.expose());
    for (path, body) in [("/runs", SCENARIO), ("/runs/stop", ""), ("/runs/rearm", "")] {
        for (auth, what) in [
            (None, "missing"),
            (Some(wrong.as_str()), "wrong"),
            (Some("Basic eDp5"), "malformed"),
        ] {
            let mut h = vec![("host", host.as_str()), json];
            if let Some(a) = auth {
                h.push(("authorization", a));
            }
            let (code, answer) = exchange(d.addr, &request("POST", path, &h, body), SECOND);
            assert_eq!(code, 401, "{path} {what}: {answer}");
            let v = body_json(&answer);
            assert_eq!(v["refused"], "credential");
            assert!(v["error"].as_str().unwrap().starts_with(what), "{v}");
            assert!(
                answer
                    .to_ascii_lowercase()
                    .contains("www-authenticate: bearer"),
                "{answer}"
            );
        }
    }
    assert!(d.seen().is_empty(), "{:?}", d.seen());
    // reads are open on loopback (the default); the page's files too
    assert_eq!(
        exchange(
            d.addr,
            &request("GET", "/status", &[("host", &host)], ""),
            SECOND
        )
        .0,
        200
    );
    assert_eq!(
        exchange(d.addr, &request("GET", "/", &[("host", &host)], ""), SECOND).0,
        200
    );
    // a state-changing route does not answer GET
    for path in ["/runs", "/runs/stop", "/runs/rearm"] {
        assert_eq!(
            exchange(
                d.addr,
                &request("GET", path, &[("host", &host)], ""),
                SECOND
            )
            .0,
            405,
            "{path}"
        );
    }
    // the owner's client finds the token by itself
    let c = ApiClient::new(d.addr);
    let sc = Scenario {
        case: 3,
        controller: "C1".into(),
        rate_hz: 1000.0,
        delay_periods: 1.0,
        duration_s: Some(1.0),
        name: Some("owner".into()),
        stimulus: None,
        axes: vec![],
    };
    assert_eq!(c.start(&sc).unwrap(), "owner");
    c.stop().unwrap();
    let e = c.rearm().unwrap_err().to_string();
    assert!(e.contains("409"), "{e}");
    assert_eq!(d.seen(), vec!["start owner", "stop", "rearm"]);
    let url = c.dashboard_url().unwrap();
    assert_eq!(
        url,
        format!("http://{}/#token={}", d.addr, d.token.expose())
    );
}

#[test]
fn private_reads_need_the_token_and_the_owner_still_reads() {
    let d = StandIn::start(cfg(ApiGuardSettings {
        private_reads: true,
        ..ApiGuardSettings::default()
    }));
    let host = d.host();
    assert_eq!(
        exchange(
            d.addr,
            &request("GET", "/status", &[("host", &host)], ""),
            SECOND
        )
        .0,
        401
    );
    let (code, _) = exchange(d.addr, &ws_upgrade(&[("host", &host)]), SECOND);
    assert_eq!(code, 401);
    // the page's way on the WebSocket: the token as a subprotocol entry; the server selects
    // the live protocol and never echoes the token
    let proto = format!("spoolbench.live.v1, spoolbench.token.{}", d.token.expose());
    let (code, answer) = exchange(
        d.addr,
        &ws_upgrade(&[("host", &host), ("sec-websocket-protocol", &proto)]),
        Duration::from_millis(500),
    );
    assert_eq!(code, 101, "{answer}");
    assert!(
        answer
            .to_ascii_lowercase()
            .contains("sec-websocket-protocol: spoolbench.live.v1"),
        "{answer}"
    );
    assert!(!answer.contains(d.token.expose()), "{answer}");
    assert_eq!(
        exchange(d.addr, &request("GET", "/", &[("host", &host)], ""), SECOND).0,
        200
    );
    assert_eq!(ApiClient::new(d.addr).status().unwrap().bench_id, "guard");
}

#[test]
fn bad_bodies_are_refused_with_a_named_error() {
    let d = StandIn::start(cfg(ApiGuardSettings {
        max_body_bytes: 4096,
        body_timeout_ms: 300,
        ..ApiGuardSettings::default()
    }));
    let bearer = format!("Bearer {}", d.token.expose());
    let host = d.host();
    let h = |ct: &'static str| {
        vec![
            ("host", host.clone()),
            ("authorization", bearer.clone()),
            ("content-type", ct.to_owned()),
        ]
    };
    let send = |headers: Vec<(&str, String)>, body: &str| {
        let hs: Vec<(&str, &str)> = headers.iter().map(|(k, v)| (*k, v.as_str())).collect();
        let (code, answer) = exchange(d.addr, &request("POST", "/runs", &hs, body), SECOND);
        (code, body_json(&answer))
    };
    let (code, v) = send(h("text/plain"), SCENARIO);
    assert_eq!(code, 415, "{v}");
    assert!(
        v["error"].as_str().unwrap().contains("application/json"),
        "{v}"
    );
    let (code, v) = send(h("application/json"), "{\"case\": 3,");
    assert_eq!(code, 400, "{v}");
    assert!(
        v["error"].as_str().unwrap().starts_with("bad scenario"),
        "{v}"
    );
    let (code, v) = send(
        h("application/json"),
        &SCENARIO.replace("\"case\":3", "\"case\":\"three\""),
    );
    assert_eq!(code, 400, "{v}");
    assert!(v["error"].as_str().unwrap().contains("case"), "{v}");
    let (code, v) = send(
        h("application/json"),
        &SCENARIO.replace("\"case\":3", "\"case\":3,\"log_dir\":\"/\""),
    );
    assert_eq!(code, 400, "{v}");
    assert!(v["error"].as_str().unwrap().contains("log_dir"), "{v}");
    let (code, v) = send(h("application/json"), &" ".repeat(5000));
    assert_eq!((code, v["refused"].as_str()), (413, Some("body")), "{v}");
    // a body that is announced and never sent
    let raw = format!(
        "POST /runs HTTP/1.1\r\nhost: {host}\r\nauthorization: {bearer}\r\ncontent-type: application/json\r\ncontent-length: 100\r\n\r\n{{\"case\""
    );
    let (code, answer) = exchange(d.addr, raw.as_bytes(), SECOND);
    assert_eq!(code, 408, "{answer}");
    assert!(d.seen().is_empty(), "{:?}", d.seen());
}

/// Opens a connection that sends half a request header and then nothing.
fn slowloris(addr: SocketAddr, host: &str) -> TcpStream {
    let mut s = TcpStream::connect(addr).unwrap();
    s.write_all(format!("GET /status HTTP/1.1\r\nhost: {host}\r\nx-slow: ").as_bytes())
        .unwrap();
    s
}

/// Whether the server closed `s` (EOF or reset) within `limit`.
fn closed_within(s: &mut TcpStream, limit: Duration) -> bool {
    s.set_read_timeout(Some(limit)).unwrap();
    let mut buf = [0u8; 1024];
    loop {
        match s.read(&mut buf) {
            Ok(0) => return true,
            Ok(_) => continue,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                return false
            }
            Err(_) => return true,
        }
    }
}

#[test]
fn slow_idle_and_surplus_clients_are_shed() {
    const MAX: usize = 6;
    let d = StandIn::start(cfg(ApiGuardSettings {
        max_connections: MAX,
        header_timeout_ms: 400,
        ..ApiGuardSettings::default()
    }));
    let host = d.host();
    // an idle keep-alive connection is closed (the header timeout restarts after a response)
    let mut idle = TcpStream::connect(d.addr).unwrap();
    idle.write_all(format!("GET /status HTTP/1.1\r\nhost: {host}\r\n\r\n").as_bytes())
        .unwrap();
    let mut buf = [0u8; 4096];
    idle.set_read_timeout(Some(SECOND)).unwrap();
    let n = idle.read(&mut buf).unwrap();
    assert_eq!(status_of(&String::from_utf8_lossy(&buf[..n])), 200);
    let t0 = Instant::now();
    assert!(
        closed_within(&mut idle, Duration::from_secs(10)),
        "an idle connection stayed open"
    );
    // slowloris: the cap is taken by connections that never finish their header ...
    let mut slow: Vec<TcpStream> = (0..MAX).map(|_| slowloris(d.addr, &host)).collect();
    std::thread::sleep(Duration::from_millis(100));
    // ... so the next ones are told so (503 with the reason), not queued
    let (code, answer) = exchange(
        d.addr,
        &request("GET", "/status", &[("host", &host)], ""),
        SECOND,
    );
    assert_eq!(code, 503, "{answer}");
    assert_eq!(body_json(&answer)["refused"], "connections", "{answer}");
    // ... until the header timeout closes them: then the owner is served again
    for s in &mut slow {
        assert!(
            closed_within(s, Duration::from_secs(10)),
            "a slowloris connection stayed open"
        );
    }
    let c = ApiClient::new(d.addr);
    assert_eq!(
        c.wait_ready(Duration::from_secs(10)).unwrap().bench_id,
        "guard"
    );
    // headers beyond the size limit
    let huge = "x".repeat(20_000);
    let (code, _) = exchange(
        d.addr,
        &request("GET", "/status", &[("host", &host), ("x-big", &huge)], ""),
        SECOND,
    );
    assert_eq!(code, 431);
    eprintln!("idle connection closed after {:?}", t0.elapsed());
}

#[test]
fn live_viewers_are_capped() {
    let d = StandIn::start(cfg(ApiGuardSettings::default()));
    let host = d.host();
    // two viewers (the cap in `cfg`) hold their sockets open
    let mut viewers = Vec::new();
    for _ in 0..2 {
        let mut s = TcpStream::connect(d.addr).unwrap();
        s.write_all(&ws_upgrade(&[("host", &host)])).unwrap();
        s.set_read_timeout(Some(SECOND)).unwrap();
        let mut buf = [0u8; 1024];
        let n = s.read(&mut buf).unwrap();
        assert_eq!(status_of(&String::from_utf8_lossy(&buf[..n])), 101);
        viewers.push(s);
    }
    let (code, answer) = exchange(d.addr, &ws_upgrade(&[("host", &host)]), SECOND);
    assert_eq!(code, 503, "{answer}");
    assert_eq!(body_json(&answer)["refused"], "viewers");
    // one leaves: its slot is free again
    drop(viewers.pop());
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let (code, _) = exchange(
            d.addr,
            &ws_upgrade(&[("host", &host)]),
            Duration::from_millis(300),
        );
        if code == 101 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the viewer's slot was not freed ({code})"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}
