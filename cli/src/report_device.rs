//! The device profile's part of `spoolbench report` (CANopen runs): the profile, the EDS file
//! and its SHA-256, and the device's own events in order (bring-up, the SDO configuration
//! transcript with each write and read-back, NMT state changes, EMCY frames, FAULT states, the
//! end-of-run steps).

use mcap_log::RunFile;

/// The event codes the device profile logs under (`daemon::relay`'s device events).
const DEVICE_CODES: [&str; 5] = [
    "device",
    "device_ready",
    "device_not_ready",
    "device_lost",
    "fault",
];

/// The profile, EDS and digest from the run's metadata; None for our own profile (or a log
/// without it).
fn profile(file: &RunFile) -> Option<(&str, Option<&str>, Option<&str>)> {
    let extra = &file.metadata.as_ref()?.extra;
    let p = extra.get("device_profile")?;
    if p == "spoolbench" {
        return None;
    }
    Some((
        p.as_str(),
        extra.get("device_eds").map(String::as_str),
        extra.get("device_eds_sha256").map(String::as_str),
    ))
}

fn device_events(file: &RunFile) -> impl Iterator<Item = &mcap_log::EventRecord> {
    file.events
        .iter()
        .filter(|e| DEVICE_CODES.contains(&e.code.as_str()))
}

/// The `device` object of the JSON report.
pub fn device_json(file: &RunFile) -> Option<serde_json::Value> {
    let (p, eds, sha) = profile(file)?;
    let events: Vec<serde_json::Value> = device_events(file)
        .map(|e| serde_json::json!({ "cycle": e.cycle, "code": e.code.as_str(), "text": e.text }))
        .collect();
    Some(serde_json::json!({
        "profile": p, "eds": eds, "eds_sha256": sha, "events": events,
    }))
}

/// The `device:` lines of the text report.
pub fn device_text(file: &RunFile) -> Option<String> {
    let (p, eds, sha) = profile(file)?;
    let mut s = format!(
        "device:    {p}, EDS {} (sha256 {})\n",
        eds.unwrap_or("not recorded"),
        sha.unwrap_or("not recorded")
    );
    for e in device_events(file) {
        s.push_str(&format!(
            "  {:<16} cycle {:>6}: {}\n",
            e.code.as_str(),
            e.cycle,
            e.text
        ));
    }
    Some(s)
}
