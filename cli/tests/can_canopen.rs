//! `spoolbench can scan` and `spoolbench can sdo` against the plant emulator as a CiA 408 valve
//! and as a CiA 401 module over UDP loopback: what they print are the values of the shipped EDS
//! files (read here from the EDS), a write reads back, a read-only object aborts by name, a
//! silent node times out with a non-zero exit status.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

use canopen::{NodeId, ObjectDictionary};
use daemon::orchestrate::free_udp_port;

fn release_bins() -> PathBuf {
    daemon::launch::test_release_bins().to_owned()
}

/// The emulator as a CANopen device on UDP; killed (by its pid) when dropped.
struct Emulator {
    child: Child,
    port: u16,
}

impl Emulator {
    fn start(bins: &Path, profile: &str, node: u8, faults: Option<&Path>) -> Self {
        let port = free_udp_port().unwrap();
        let mut cmd = Command::new(bins.join("spoolbench-plant-emulator"));
        cmd.args(["--profile", profile, "--node-id", &node.to_string()])
            .arg("--transport")
            .arg(format!("udp://127.0.0.1:{port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        if let Some(f) = faults {
            cmd.arg("--faults").arg(f);
        }
        let child = cmd.spawn().expect("start the emulator");
        // it binds at once; the first datagram (ours) locks its peer
        std::thread::sleep(std::time::Duration::from_millis(300));
        Self { child, port }
    }

    /// A transport URL to it from a fixed local port (the emulator talks to one peer).
    fn url(&self, local: u16) -> String {
        format!("udp://127.0.0.1:{local}?remote=127.0.0.1:{}", self.port)
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn spoolbench(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_spoolbench"))
        .args(args)
        .output()
        .expect("run spoolbench")
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn default_u32(od: &ObjectDictionary, node: u8, index: u16, sub: u8) -> u32 {
    let v = od.variable(index, sub).unwrap();
    v.default_value(NodeId::new(node).unwrap())
        .as_u64()
        .unwrap() as u32
}

fn default_text(od: &ObjectDictionary, index: u16) -> String {
    match od
        .variable(index, 0)
        .unwrap()
        .default_value(NodeId::new(1).unwrap())
    {
        canopen::Value::Text(t) => t,
        other => panic!("{other:?}"),
    }
}

/// Scan and SDO against one emulated device whose dictionary is `od`.
fn check_device(bins: &Path, profile: &str, od: &ObjectDictionary, node: u8) {
    let emu = Emulator::start(bins, profile, node, None);
    let url = emu.url(free_udp_port().unwrap());

    let out = spoolbench(&["can", "scan", &url, "--timeout-ms", "1000"]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stdout}{stderr}");
    let row = stdout
        .lines()
        .find(|l| l.trim_start().starts_with(&format!("{node} ")))
        .unwrap_or_else(|| panic!("no row for node {node}: {stdout}"));
    let device_type = default_u32(od, node, 0x1000, 0);
    assert!(row.contains(&format!("0x{device_type:08X}")), "{row}");
    for sub in 1..=4 {
        let v = default_u32(od, node, 0x1018, sub);
        assert!(
            row.contains(&format!("0x{v:08X}")),
            "0x1018 sub {sub}: {row}"
        );
    }
    // 0x1008 is longer than 4 bytes: a segmented upload
    let name = default_text(od, 0x1008);
    assert!(name.len() > 4);
    assert!(row.contains(&format!("{name:?}")), "{row}");
    // the emulator's heartbeat is off until the master sets 0x1017 (the EDS default 0)
    assert!(row.contains("heartbeat off"), "{row}");
    assert!(
        stdout.contains(&format!("1 of 127 nodes answered on {url}")),
        "{stdout}"
    );

    // a write, then the read-back, typed by the EDS
    let out = spoolbench(&[
        "can",
        "sdo",
        &url,
        &node.to_string(),
        "write",
        "0x1017",
        "100",
        "--eds",
        profile,
    ]);
    assert!(out.status.success(), "{:?}", text(&out));
    let out = spoolbench(&[
        "can",
        "sdo",
        &url,
        &node.to_string(),
        "read",
        "0x1017",
        "--eds",
        profile,
    ]);
    let (stdout, _) = text(&out);
    assert!(out.status.success());
    assert_eq!(
        stdout.trim(),
        "0x1017 \"Producer heartbeat time\": 100 (0x64)"
    );
    // segmented download and upload of a string with --type
    let label = "bench valve under test";
    let out = spoolbench(&[
        "can",
        "sdo",
        &url,
        &node.to_string(),
        "write",
        "0x2002",
        label,
        "--type",
        "str",
    ]);
    assert!(out.status.success(), "{:?}", text(&out));
    let out = spoolbench(&[
        "can",
        "sdo",
        &url,
        &node.to_string(),
        "read",
        "0x2002",
        "--type",
        "str",
    ]);
    assert_eq!(text(&out).0.trim(), format!("0x2002 sub 0: {label:?}"));
    // the scan now sees the heartbeat's state
    let out = spoolbench(&[
        "can",
        "scan",
        &url,
        "--nodes",
        &format!("{}-{}", node - 1, node + 1),
    ]);
    let (stdout, _) = text(&out);
    assert!(stdout.contains("pre-operational"), "{stdout}");
    assert!(stdout.contains("1 of 3 nodes answered"), "{stdout}");

    // a read-only object aborts, by name, exit status 1, the object named
    let out = spoolbench(&[
        "can",
        "sdo",
        &url,
        &node.to_string(),
        "write",
        "0x1000",
        "1",
        "--eds",
        profile,
    ]);
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("0x06010002 (attempt to write a read only object)")
            && stderr.contains("0x1000 \"Device type\""),
        "{stderr}"
    );
    // an object the device does not have
    let out = spoolbench(&["can", "sdo", &url, &node.to_string(), "read", "0x5555:3"]);
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr.contains("0x06020000 (object does not exist in the object dictionary)"),
        "{stderr}"
    );
    // nobody is node + 1: a timeout, named, exit status 1
    let other = (node + 1).to_string();
    let out = spoolbench(&[
        "can",
        "sdo",
        &url,
        &other,
        "read",
        "0x1000",
        "--timeout-ms",
        "300",
    ]);
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("no answer within 300 ms") && stderr.contains("0x1000"),
        "{stderr}"
    );
}

#[test]
fn scan_and_sdo_against_the_cia408_and_cia401_emulators() {
    let bins = release_bins();
    check_device(
        &bins,
        "cia408",
        &canopen::shipped::CIA408_VALVE.load().unwrap(),
        32,
    );
    check_device(
        &bins,
        "cia401",
        &canopen::shipped::CIA401_IO.load().unwrap(),
        5,
    );
}

#[test]
fn a_node_that_never_boots_is_not_found_and_the_scan_fails() {
    let bins = release_bins();
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("can-canopen-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let faults = dir.join("no-boot.toml");
    std::fs::write(&faults, "no_boot = {}\n").unwrap();
    let emu = Emulator::start(&bins, "cia408", 32, Some(&faults));
    let url = emu.url(free_udp_port().unwrap());
    let out = spoolbench(&[
        "can",
        "scan",
        &url,
        "--nodes",
        "30-34",
        "--timeout-ms",
        "300",
    ]);
    let (stdout, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(1), "{stdout}{stderr}");
    assert!(stdout.contains("0 of 5 nodes answered"), "{stdout}");
    assert!(
        stderr.contains("no node answered within 300 ms"),
        "{stderr}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
