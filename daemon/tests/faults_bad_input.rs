//! Bad input: hostile control-API requests against a real daemon process (path traversal in
//! run names, oversized and malformed bodies, wrong types, unknown fields; sent with the daemon's
//! token, as the owner's buggy script would: `api_guard.rs` covers clients without it) get clear
//! 4xx errors
//! naming the problem, nothing is written outside the log directory and the daemon keeps
//! serving; malformed bench, emulator and fault-plan files stop the processes with an error
//! naming the file, the line or the field. The same loaders are fuzzed by
//! `fuzz/fuzz_targets/config_*.rs`.

mod faults_support;

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use daemon::BenchConfig;
use faults_support::*;
use plant_emulator::emulator::EmulatorConfig;
use plant_emulator::faults::FaultPlan;

fn agent() -> ureq::Agent {
    ureq::Agent::config_builder()
        .timeout_global(Some(Duration::from_secs(10)))
        .http_status_as_error(false)
        .build()
        .into()
}

/// `Authorization: Bearer` with the daemon's token (as the CLI finds it).
fn bearer(addr: std::net::SocketAddr) -> String {
    let (t, _) = daemon::token::find(addr).expect("the daemon's token file");
    format!("Bearer {}", t.expose())
}

/// POSTs `body` to `path`; returns the status and the body text.
fn post(addr: std::net::SocketAddr, path: &str, body: &[u8]) -> (u16, String) {
    let mut r = agent()
        .post(format!("http://{addr}{path}"))
        .header("authorization", bearer(addr))
        .content_type("application/json")
        .send(body)
        .expect("the daemon answers");
    let status = r.status().as_u16();
    (status, r.body_mut().read_to_string().unwrap_or_default())
}

/// POSTs a body of `len` bytes over a raw socket (the server may answer and close before the
/// body is sent: write errors are expected) and returns the status code of the answer.
fn oversized_post(addr: std::net::SocketAddr, len: usize) -> (u16, String) {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let head = format!(
        "POST /runs HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\n\
         Authorization: {}\r\nContent-Length: {len}\r\nConnection: close\r\n\r\n",
        bearer(addr)
    );
    s.write_all(head.as_bytes()).unwrap();
    let chunk = vec![b' '; 64 * 1024];
    let mut sent = 0;
    while sent < len {
        match s.write(&chunk) {
            Ok(n) => sent += n,
            Err(_) => break,
        }
    }
    let mut answer = String::new();
    let _ = s.read_to_string(&mut answer);
    let status = answer
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("no HTTP answer to an oversized body: {answer:?}"));
    (status, answer)
}

fn files_under(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out = vec![];
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(files_under(&p));
        } else {
            out.push(p);
        }
    }
    out
}

#[test]
fn hostile_api_requests_get_clear_errors_and_write_nothing() {
    let _g = serial();
    let bench = Bench::new("api");
    let daemon = bench.daemon("api");
    let addr = bench.cfg.api;
    assert!(addr.ip().is_loopback());
    let outside = bench
        .dir
        .parent()
        .unwrap()
        .join(format!("spoolbench-faults-escape-{}", std::process::id()));
    let escape = outside.file_name().unwrap().to_str().unwrap().to_owned();
    let scenario = |name: &str| {
        serde_json::json!({
            "case": 3, "controller": "C1-pred", "rate_hz": 1000.0, "delay_periods": 1.0,
            "duration_s": 0.5, "name": name
        })
        .to_string()
    };
    for name in [
        format!("../{escape}"),
        format!("../../tmp/{escape}"),
        "/etc/passwd".to_owned(),
        "a/b".to_owned(),
        ".hidden".to_owned(),
        "x\0y".to_owned(),
        "a".repeat(1000),
        String::new(),
    ] {
        let (status, body) = post(addr, "/runs", scenario(&name).as_bytes());
        assert_eq!(status, 400, "name {name:?}: {status} {body}");
        assert!(body.contains("name"), "name {name:?}: {body}");
    }
    for (body, what) in [
        (
            r#"{"case": "three", "controller": "C1", "rate_hz": 1000, "delay_periods": 1}"#,
            "case",
        ),
        (
            r#"{"case": 3, "controller": "C1", "rate_hz": "fast", "delay_periods": 1}"#,
            "rate_hz",
        ),
        (
            r#"{"case": 3, "controller": "C1", "rate_hz": 1000, "delay_periods": 1, "path": "/x"}"#,
            "path",
        ),
        (
            r#"{"case": 3, "controller": "C9", "rate_hz": 1000, "delay_periods": 1}"#,
            "controller",
        ),
        (
            r#"{"case": 3, "controller": "C1", "rate_hz": 1e9, "delay_periods": 1}"#,
            "rate_hz",
        ),
        (
            r#"{"case": 3, "controller": "C1", "rate_hz": 1000, "delay_periods": -1}"#,
            "delay_periods",
        ),
        ("not json at all", "scenario"),
        ("[1, 2, 3]", "scenario"),
    ] {
        let (status, text) = post(addr, "/runs", body.as_bytes());
        assert_eq!(status, 400, "{body}: {status} {text}");
        assert!(text.contains(what), "{body}: {text}");
    }
    // far beyond any scenario: refused without being buffered whole
    let (status, answer) = oversized_post(addr, 8 << 20);
    assert_eq!(status, 413, "an 8 MiB body: {answer}");
    assert!(answer.contains("limit"), "{answer}");
    let r = agent()
        .get(format!("http://{addr}/../../etc/passwd"))
        .call()
        .unwrap();
    assert_eq!(r.status().as_u16(), 404);

    // still serving, nothing written outside the log directory, no run log made
    let status = daemon.api.status().expect("the daemon still answers");
    assert_eq!(status.runs_completed, 0);
    assert!(!outside.exists(), "{} was written", outside.display());
    let mcaps: Vec<_> = files_under(&bench.dir)
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    assert!(mcaps.is_empty(), "{mcaps:?}");
    let daemon_log = daemon.daemon_log.clone();
    drop(daemon);
    assert_no_panic(&[&daemon_log]);
}

#[test]
fn malformed_bench_configs_name_the_file_line_and_field() {
    for (text, needles) in [
        ("bench_id = \"b\"\nbogus = 1\n", vec!["line 2", "bogus"]),
        ("[core]\npriority = \"high\"\n", vec!["line 2", "priority"]),
        ("api = \"0.0.0.0:7878\"\n", vec!["api", "loopback"]),
        ("transport = \"tcp://x\"\n", vec!["transport"]),
        ("bench_id = \"../etc\"\n", vec!["bench_id"]),
        ("[core\n", vec!["line 1"]),
    ] {
        let err = BenchConfig::parse(text, Path::new("bench/evil.toml"))
            .expect_err(text)
            .to_string();
        assert!(err.contains("bench/evil.toml"), "{text}: {err}");
        for n in needles {
            assert!(err.contains(n), "{text}: {err} lacks {n}");
        }
    }
}

#[test]
fn malformed_emulator_configs_and_fault_plans_name_the_field() {
    for (text, needles) in [
        ("[faults.loss]\nrate = 2.0\n", vec!["faults.loss.rate"]),
        (
            "[faults.silence]\nfrom_cycle = -5\n",
            vec!["line 2", "from_cycle"],
        ),
        ("[faults]\nbogus = true\n", vec!["line 2", "bogus"]),
        (
            "[faults.crash]\nmode = \"meteor\"\n",
            vec!["line 2", "meteor"],
        ),
        ("[faults.delay]\njitter_us = 9e99\n", vec!["jitter_us"]),
        (
            "[faults]\nstuck_lvdt = [{}, {}, {}, {}, {}]\n",
            vec!["line 2", "`faults.stuck_lvdt`: 5 entries, at most 4"],
        ),
        (
            "[[faults.stuck_lvdt]]\ncycles = 9\n[[faults.stuck_lvdt]]\nfrom_cycle = 8\n",
            vec![
                "`faults.stuck_lvdt[1]`",
                "`faults.stuck_lvdt[0]` (cycles 0..9)",
            ],
        ),
        (
            "axes = 2\n[[faults.noise]]\naxis = 1\n[[faults.noise]]\naxis = 2\n",
            vec!["`faults.noise[1].axis` = 2"],
        ),
    ] {
        let err = EmulatorConfig::parse(text, Path::new("plant.toml"))
            .expect_err(text)
            .to_string();
        assert!(err.contains("plant.toml"), "{text}: {err}");
        for n in needles {
            assert!(err.contains(n), "{text}: {err} lacks {n}");
        }
    }
    let err = FaultPlan::parse("[noise]\nstd_m = nan\n", Path::new("f.toml"))
        .expect_err("NaN noise")
        .to_string();
    assert!(err.contains("faults.noise.std_m"), "{err}");
}

#[test]
fn processes_refuse_bad_files_with_a_clear_message() {
    let _g = serial();
    let dir = scratch_dir("badfiles");
    let bench = dir.join("bench.toml");
    std::fs::write(
        &bench,
        "log_dir = \"runs\"\n[supervision]\ncore_silence = 5\n",
    )
    .unwrap();
    let out = Command::new(bins().dir.join("spoolbench-daemon"))
        .arg("--config")
        .arg(&bench)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("bench.toml") && err.contains("core_silence") && err.contains("line 3"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");

    // a valve's EDS whose set-point cannot be mapped: refused at start, naming file and object
    let eds = dir.join("valve.eds");
    let text = canopen::shipped::CIA408_VALVE.text.replace(
        "[6300sub1]\nParameterName=Set-point\nObjectType=0x7\nDataType=0x0003\nAccessType=rww\nDefaultValue=0\nPDOMapping=1",
        "[6300sub1]\nParameterName=Set-point\nObjectType=0x7\nDataType=0x0003\nAccessType=rww\nDefaultValue=0\nPDOMapping=0",
    );
    assert_ne!(
        text,
        canopen::shipped::CIA408_VALVE.text,
        "the EDS was edited"
    );
    std::fs::write(&eds, text).unwrap();
    let bench408 = dir.join("bench408.toml");
    std::fs::write(
        &bench408,
        "log_dir = \"runs\"\n[device]\nprofile = \"cia408\"\neds = \"valve.eds\"\n",
    )
    .unwrap();
    let out = Command::new(bins().dir.join("spoolbench-daemon"))
        .arg("--config")
        .arg(&bench408)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("valve.eds") && err.contains("0x6300") && err.contains("device.eds"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");

    let plant = dir.join("plant.toml");
    std::fs::write(&plant, "[faults.loss]\nburst_frames = 0\n").unwrap();
    let out = Command::new(&bins().emulator)
        .arg("--config")
        .arg(&plant)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("plant.toml") && err.contains("faults.loss.burst_frames"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
