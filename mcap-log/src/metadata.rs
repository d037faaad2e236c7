//! The run's metadata and summary as MCAP metadata records (string maps), both ways.
//!
//! Numbers are written with Rust's shortest round-trip formatting and parsed back exactly, so
//! a value read from the file is the value that was written.

use std::collections::BTreeMap;
use std::path::Path;
use std::str::FromStr;

use analysis::Metrics;
use mcap::records::Metadata;

use super::run_info::{
    ClockAnchor, HostInfo, HotPathWaits, RunInfo, RunMetadata, RunSummary, SoftwareInfo, Verdict,
};
use super::LogError;

pub const META_RUN: &str = "spoolbench.run";
pub const META_CONFIG: &str = "spoolbench.config";
pub const META_CONTROLLER: &str = "spoolbench.controller";
pub const META_PLANT: &str = "spoolbench.plant";
pub const META_SOFTWARE: &str = "spoolbench.software";
pub const META_HOST: &str = "spoolbench.host";
pub const META_EXTRA: &str = "spoolbench.extra";
pub const META_SUMMARY: &str = "spoolbench.summary";

/// Written into `spoolbench.run` so that the file documents its own time axis.
const TIME_AXIS_DOC: &str = "log_time = publish_time = stamp = ns since the Unix epoch: \
     clock.cycle0_unix_ns + (CLOCK_MONOTONIC - clock.cycle0_monotonic_ns); /control is stamped \
     with the cycle's nominal time clock.cycle0_unix_ns + cycle * period_ns";

/// The key holding a parameter set's whole JSON text (the other keys are its flattened view).
const JSON_KEY: &str = "json";

type Map = BTreeMap<String, String>;

fn record(name: &str, entries: Map) -> Metadata {
    Metadata {
        name: name.to_owned(),
        metadata: entries,
    }
}

fn map<const N: usize>(entries: [(&str, String); N]) -> Map {
    entries
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect()
}

/// Flattens a JSON value into dotted keys (`observer.omega_rad_s`), leaves as their JSON text
/// (strings without quotes), so that viewers that show metadata as a table show every value.
fn flatten_json(prefix: &str, value: &serde_json::Value, out: &mut Map) {
    let join = |k: &str| {
        if prefix.is_empty() {
            k.to_owned()
        } else {
            format!("{prefix}.{k}")
        }
    };
    match value {
        serde_json::Value::Object(obj) => {
            for (k, v) in obj {
                flatten_json(&join(k), v, out);
            }
        }
        serde_json::Value::Array(items) => {
            for (i, v) in items.iter().enumerate() {
                flatten_json(&join(&i.to_string()), v, out);
            }
        }
        serde_json::Value::String(s) => {
            out.insert(prefix.to_owned(), s.clone());
        }
        other => {
            out.insert(prefix.to_owned(), other.to_string());
        }
    }
}

fn params_record(name: &str, value: &serde_json::Value) -> Metadata {
    let mut entries = Map::new();
    flatten_json("", value, &mut entries);
    // A top-level key named "json" in the parameters would collide; the whole text wins.
    entries.insert(JSON_KEY.to_owned(), value.to_string());
    record(name, entries)
}

/// The metadata records written at the start of a run, in file order.
pub(crate) fn start_records(meta: &RunMetadata) -> Vec<Metadata> {
    let run = &meta.run;
    vec![
        record(
            META_RUN,
            map([
                ("run_id", run.run_id.clone()),
                ("case", run.case.to_string()),
                ("controller", run.controller.clone()),
                ("rate_hz", run.rate_hz.to_string()),
                ("period_ns", run.period_ns.to_string()),
                ("delay_periods", run.delay_periods.to_string()),
                ("duration_s", run.duration_s.to_string()),
                ("cycles", run.cycles.to_string()),
                ("transient_s", run.transient_s.to_string()),
                ("axes", run.axes.to_string()),
                (
                    "clock.cycle0_monotonic_ns",
                    meta.clock.cycle0_monotonic_ns.to_string(),
                ),
                (
                    "clock.cycle0_unix_ns",
                    meta.clock.cycle0_unix_ns.to_string(),
                ),
                ("clock.time_axis", TIME_AXIS_DOC.to_owned()),
            ]),
        ),
        record(META_CONFIG, map([("toml", meta.config_toml.clone())])),
        params_record(META_CONTROLLER, &meta.controller_params),
        params_record(META_PLANT, &meta.plant_params),
        record(
            META_SOFTWARE,
            map([
                ("version", meta.software.version.clone()),
                ("git_revision", meta.software.git_revision.clone()),
                ("mcap_library", mcap::LIBRARY_IDENTIFIER.to_owned()),
            ]),
        ),
        record(
            META_HOST,
            map([
                ("hostname", meta.host.hostname.clone()),
                ("kernel", meta.host.kernel.clone()),
                ("clock_source", meta.host.clock_source.clone()),
            ]),
        ),
        record(META_EXTRA, meta.extra.clone()),
    ]
}

/// Extra facts the writer adds to the summary record about its own work.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct WriterFacts {
    pub records_written: u64,
    pub records_dropped: u64,
}

pub(crate) const KEY_RECORDS_WRITTEN: &str = "log.records_written";
pub(crate) const KEY_RECORDS_DROPPED: &str = "log.records_dropped";

fn opt_f64(v: Option<f64>) -> String {
    v.map_or_else(|| "none".to_owned(), |x| x.to_string())
}

pub(crate) fn summary_record(s: &RunSummary, facts: WriterFacts) -> Metadata {
    let m = &s.metrics;
    record(
        META_SUMMARY,
        map([
            ("metrics.max_err_pct", m.max_err_pct.to_string()),
            ("metrics.rms_err_pct", m.rms_err_pct.to_string()),
            ("metrics.max_abs_err_m", m.max_abs_err_m.to_string()),
            ("metrics.dist_est_err_pct", opt_f64(m.dist_est_err_pct)),
            ("metrics.stable", m.stable.to_string()),
            ("metrics.samples", m.samples.to_string()),
            ("verdict", s.verdict.as_str().to_owned()),
            ("end_reason", s.end_reason.clone()),
            ("lost_frames", s.lost_frames.to_string()),
            ("late_frames", s.late_frames.to_string()),
            ("rejected_frames", s.rejected_frames.to_string()),
            ("overruns", s.overruns.to_string()),
            ("missed_feedback", s.missed_feedback.to_string()),
            ("cycles_expected", s.cycles_expected.to_string()),
            ("cycles_logged", s.cycles_logged.to_string()),
            ("foreign_frames", s.foreign_frames.to_string()),
            ("sensor_stuck", s.sensor_stuck.to_string()),
            ("sensor_saturated", s.sensor_saturated.to_string()),
            ("alive_mismatches", s.alive_mismatches.to_string()),
            ("refused_commands", s.refused_commands.to_string()),
            ("triggers_sent", s.triggers_sent.to_string()),
            (
                "missed.triggers_unsent",
                s.missed_triggers_unsent.to_string(),
            ),
            ("missed.core_late", s.missed_core_late.to_string()),
            (
                "missed.feedback_rejected",
                s.missed_feedback_rejected.to_string(),
            ),
            (
                "missed.feedback_missing",
                s.missed_feedback_missing.to_string(),
            ),
            ("missed.at_end", s.missed_at_end.to_string()),
            ("waits.core_spun", s.waits.core_spun.to_string()),
            ("waits.core_blocked", s.waits.core_blocked.to_string()),
            ("waits.daemon_spun", s.waits.daemon_spun.to_string()),
            ("waits.daemon_blocked", s.waits.daemon_blocked.to_string()),
            (KEY_RECORDS_WRITTEN, facts.records_written.to_string()),
            (KEY_RECORDS_DROPPED, facts.records_dropped.to_string()),
        ]),
    )
}

/// Typed access to one metadata record, with errors that name the file, record and key.
struct Fields<'a> {
    path: &'a Path,
    record: &'a str,
    map: &'a Map,
}

impl Fields<'_> {
    fn err(&self, key: &str, problem: String) -> LogError {
        LogError::BadMetadata {
            path: self.path.to_owned(),
            record: self.record.to_owned(),
            key: key.to_owned(),
            problem,
        }
    }

    fn text(&self, key: &str) -> Result<String, LogError> {
        self.map
            .get(key)
            .cloned()
            .ok_or_else(|| self.err(key, "missing".to_owned()))
    }

    fn parse<T: FromStr>(&self, key: &str) -> Result<T, LogError>
    where
        T::Err: std::fmt::Display,
    {
        let raw = self.text(key)?;
        raw.parse()
            .map_err(|e| self.err(key, format!("cannot parse {raw:?}: {e}")))
    }

    fn parse_or_zero(&self, key: &str) -> Result<u64, LogError> {
        if self.map.contains_key(key) {
            self.parse(key)
        } else {
            Ok(0)
        }
    }

    fn opt_f64(&self, key: &str) -> Result<Option<f64>, LogError> {
        if self.text(key)? == "none" {
            Ok(None)
        } else {
            self.parse(key).map(Some)
        }
    }

    fn json(&self) -> Result<serde_json::Value, LogError> {
        let raw = self.text(JSON_KEY)?;
        serde_json::from_str(&raw).map_err(|e| self.err(JSON_KEY, format!("invalid JSON: {e}")))
    }
}

/// Rebuilds the run's metadata from the records read; `None` when `spoolbench.run` is absent
/// (a file not written by spoolbench, or cut before its first flush).
pub(crate) fn parse_start(
    path: &Path,
    records: &BTreeMap<String, Map>,
) -> Result<Option<RunMetadata>, LogError> {
    let empty = Map::new();
    let get = |name: &'static str| Fields {
        path,
        record: name,
        map: records.get(name).unwrap_or(&empty),
    };
    if !records.contains_key(META_RUN) {
        return Ok(None);
    }
    let run = get(META_RUN);
    let software = get(META_SOFTWARE);
    let host = get(META_HOST);
    let (rate_hz, duration_s): (f64, f64) = (run.parse("rate_hz")?, run.parse("duration_s")?);
    // logs written before the cycle count was recorded: as the run's timing counts them
    let cycles = match run.map.contains_key("cycles") {
        true => run.parse("cycles")?,
        false => timing::RunTiming::new(rate_hz).map_or(0, |t| t.cycles_unchecked(duration_s)),
    };
    // logs written before axes were recorded: one axis
    let axes = match run.map.contains_key("axes") {
        true => run.parse("axes")?,
        false => 1,
    };
    Ok(Some(RunMetadata {
        run: RunInfo {
            run_id: run.text("run_id")?,
            case: run.parse("case")?,
            controller: run.text("controller")?,
            rate_hz,
            period_ns: run.parse("period_ns")?,
            delay_periods: run.parse("delay_periods")?,
            duration_s,
            cycles,
            transient_s: run.parse("transient_s")?,
            axes,
        },
        clock: ClockAnchor {
            cycle0_monotonic_ns: run.parse("clock.cycle0_monotonic_ns")?,
            cycle0_unix_ns: run.parse("clock.cycle0_unix_ns")?,
        },
        config_toml: get(META_CONFIG).text("toml")?,
        controller_params: get(META_CONTROLLER).json()?,
        plant_params: get(META_PLANT).json()?,
        software: SoftwareInfo {
            version: software.text("version")?,
            git_revision: software.text("git_revision")?,
        },
        host: HostInfo {
            hostname: host.text("hostname")?,
            kernel: host.text("kernel")?,
            clock_source: host.text("clock_source")?,
        },
        extra: records.get(META_EXTRA).cloned().unwrap_or_default(),
    }))
}

/// The recorded summary and the writer's own counts, if the file has a summary record.
pub(crate) fn parse_summary(
    path: &Path,
    records: &BTreeMap<String, Map>,
) -> Result<Option<(RunSummary, WriterFacts)>, LogError> {
    let Some(map) = records.get(META_SUMMARY) else {
        return Ok(None);
    };
    let f = Fields {
        path,
        record: META_SUMMARY,
        map,
    };
    let verdict_text = f.text("verdict")?;
    let verdict = Verdict::parse(&verdict_text)
        .ok_or_else(|| f.err("verdict", format!("unknown verdict {verdict_text:?}")))?;
    let summary = RunSummary {
        metrics: Metrics {
            max_err_pct: f.parse("metrics.max_err_pct")?,
            rms_err_pct: f.parse("metrics.rms_err_pct")?,
            max_abs_err_m: f.parse("metrics.max_abs_err_m")?,
            dist_est_err_pct: f.opt_f64("metrics.dist_est_err_pct")?,
            stable: f.parse("metrics.stable")?,
            samples: f.parse("metrics.samples")?,
        },
        verdict,
        end_reason: f.text("end_reason")?,
        lost_frames: f.parse("lost_frames")?,
        late_frames: f.parse("late_frames")?,
        rejected_frames: f.parse("rejected_frames")?,
        overruns: f.parse("overruns")?,
        missed_feedback: f.parse("missed_feedback")?,
        cycles_expected: f.parse("cycles_expected")?,
        cycles_logged: f.parse("cycles_logged")?,
        // absent in logs written before these counts existed: 0
        foreign_frames: f.parse_or_zero("foreign_frames")?,
        sensor_stuck: f.parse_or_zero("sensor_stuck")?,
        sensor_saturated: f.parse_or_zero("sensor_saturated")?,
        alive_mismatches: f.parse_or_zero("alive_mismatches")?,
        refused_commands: f.parse_or_zero("refused_commands")?,
        triggers_sent: f.parse_or_zero("triggers_sent")?,
        missed_triggers_unsent: f.parse_or_zero("missed.triggers_unsent")?,
        missed_core_late: f.parse_or_zero("missed.core_late")?,
        missed_feedback_rejected: f.parse_or_zero("missed.feedback_rejected")?,
        missed_feedback_missing: f.parse_or_zero("missed.feedback_missing")?,
        missed_at_end: f.parse_or_zero("missed.at_end")?,
        waits: HotPathWaits {
            core_spun: f.parse_or_zero("waits.core_spun")?,
            core_blocked: f.parse_or_zero("waits.core_blocked")?,
            daemon_spun: f.parse_or_zero("waits.daemon_spun")?,
            daemon_blocked: f.parse_or_zero("waits.daemon_blocked")?,
        },
    };
    let facts = WriterFacts {
        records_written: f.parse(KEY_RECORDS_WRITTEN)?,
        records_dropped: f.parse(KEY_RECORDS_DROPPED)?,
    };
    Ok(Some((summary, facts)))
}
