//! Reads a run log front to back without needing its footer, so that a file cut short by a
//! crash gives back every complete chunk; says whether the file is complete.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{ErrorKind, Read};
use std::path::{Path, PathBuf};

use analysis::{Metrics, MetricsAccumulator, DEFAULT_TRANSIENT_S};
use mcap::records::{op, Record};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::McapError;

use super::metadata;
use super::records::{
    CycleRecord, Direction, EventRecord, FrameRecord, HistogramRecord, TimingRecord,
};
use super::run_info::{RunMetadata, RunSummary};
use super::schema::{self, Topic};
use super::LogError;

/// Largest record the reader accepts: far above the writer's 1 MiB chunks, far below what a
/// corrupt length field could make it allocate.
const RECORD_LENGTH_LIMIT: usize = 256 * 1024 * 1024;

/// How much of the file was readable.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Completeness {
    /// The footer and end magic were read and every CRC (chunks, data and summary section)
    /// matched.
    pub footer_ok: bool,
    /// The `spoolbench.summary` record is present (the run ended through `RunLog::finish`).
    pub summary_present: bool,
    /// Why reading stopped before the end, when it did (with the last good byte offset).
    pub problem: Option<String>,
}

impl Completeness {
    pub fn is_complete(&self) -> bool {
        self.footer_ok && self.summary_present && self.problem.is_none()
    }
}

/// Everything a run log holds.
#[derive(Debug, Clone)]
pub struct RunFile {
    pub path: PathBuf,
    pub file_bytes: u64,
    /// The MCAP header's `library` string (which writer made the file).
    pub library: String,
    /// `None` when the file lacks `spoolbench.run` (not written by spoolbench).
    pub metadata: Option<RunMetadata>,
    /// Every metadata record by name, as read (the start records, the summary, any others).
    pub metadata_records: BTreeMap<String, BTreeMap<String, String>>,
    /// `/control` of axis 0 (a one-axis run's every record), in file order.
    pub cycles: Vec<CycleRecord>,
    /// `/control` of the further axes (1..) of a multi-axis run, in file order.
    pub other_axes: Vec<CycleRecord>,
    pub timing: Vec<TimingRecord>,
    pub histograms: Vec<HistogramRecord>,
    pub frames: Vec<FrameRecord>,
    pub events: Vec<EventRecord>,
    /// Messages on channels whose schema this reader does not know.
    pub unknown_messages: u64,
    pub summary: Option<RunSummary>,
    /// The writer's own counts from the summary record.
    pub writer_records_written: Option<u64>,
    pub writer_records_dropped: Option<u64>,
    pub completeness: Completeness,
}

/// Counts of one CAN id in one direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FrameIdStats {
    pub count: u64,
    pub first_monotonic_ns: u64,
    pub last_monotonic_ns: u64,
    pub payload_bytes: u64,
}

impl FrameIdStats {
    /// Mean frame rate between the first and the last frame, as reports print it ("-" when
    /// there are fewer than two frames or no time between them).
    pub fn rate_text(&self) -> String {
        let span_s = (self.last_monotonic_ns - self.first_monotonic_ns) as f64 * 1e-9;
        if span_s > 0.0 && self.count > 1 {
            format!("{:.1}", (self.count - 1) as f64 / span_s)
        } else {
            "-".to_owned()
        }
    }
}

/// A CAN id as reports print it: 3 hex digits for a standard id, 8 for an extended one.
pub fn can_id_text(id: u32, extended: bool) -> String {
    if extended {
        format!("{id:#010x}")
    } else {
        format!("{id:#05x}")
    }
}

/// Frame statistics of a run.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct FrameStats {
    pub rx: u64,
    pub tx: u64,
    pub error_frames: u64,
    pub rtr_frames: u64,
    pub fd_frames: u64,
    pub extended_frames: u64,
    /// Keyed by (direction, id, extended).
    pub by_id: BTreeMap<(&'static str, u32, bool), FrameIdStats>,
}

/// What the `/control` channel says about the cycles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CycleStats {
    pub logged: u64,
    pub first_cycle: Option<u64>,
    pub last_cycle: Option<u64>,
    /// Cycle numbers between the first and the last that never appear.
    pub missing: u64,
    /// Records whose cycle is not above the previous one (duplicates, reordering).
    pub out_of_order: u64,
    pub stale: u64,
    pub disabled: u64,
}

/// Recomputed metrics against the recorded summary, field by field.
#[derive(Debug, Clone, PartialEq)]
pub struct SummaryComparison {
    pub recomputed: Metrics,
    pub recorded: Metrics,
    /// Names of the fields that differ (floats compared bit for bit, NaN equal to NaN).
    pub differing: Vec<&'static str>,
}

impl RunFile {
    pub fn is_complete(&self) -> bool {
        self.completeness.is_complete()
    }

    /// The start-up window the metrics exclude: the run's own, else the core's default.
    pub fn transient_s(&self) -> f64 {
        self.metadata
            .as_ref()
            .map_or(DEFAULT_TRANSIENT_S, |m| m.run.transient_s)
    }

    /// The run's metrics from the `/control` messages alone, through the same accumulator the
    /// simulation and the daemon use (see [`CycleRecord::push_metrics`] for the one rule).
    pub fn recompute_metrics(&self) -> Metrics {
        let mut acc = MetricsAccumulator::new(self.transient_s());
        for c in &self.cycles {
            c.push_metrics(&mut acc);
        }
        acc.finish()
    }

    /// Axis `axis`'s metrics from its `/control` records alone (axis 0: [`Self::recompute_metrics`]).
    pub fn axis_metrics(&self, axis: u8) -> Metrics {
        let mut acc = MetricsAccumulator::new(self.transient_s());
        for c in self.axis_cycles(axis) {
            c.push_metrics(&mut acc);
        }
        acc.finish()
    }

    /// The recomputed metrics next to the recorded ones; `None` without a summary.
    pub fn compare_with_summary(&self) -> Option<SummaryComparison> {
        let recorded = self.summary.as_ref()?.metrics;
        let recomputed = self.recompute_metrics();
        let same = |a: f64, b: f64| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
        let mut differing = Vec::new();
        if !same(recomputed.max_err_pct, recorded.max_err_pct) {
            differing.push("max_err_pct");
        }
        if !same(recomputed.rms_err_pct, recorded.rms_err_pct) {
            differing.push("rms_err_pct");
        }
        if !same(recomputed.max_abs_err_m, recorded.max_abs_err_m) {
            differing.push("max_abs_err_m");
        }
        match (recomputed.dist_est_err_pct, recorded.dist_est_err_pct) {
            (Some(a), Some(b)) if same(a, b) => {}
            (None, None) => {}
            _ => differing.push("dist_est_err_pct"),
        }
        if recomputed.stable != recorded.stable {
            differing.push("stable");
        }
        if recomputed.samples != recorded.samples {
            differing.push("samples");
        }
        Some(SummaryComparison {
            recomputed,
            recorded,
            differing,
        })
    }

    pub fn frame_stats(&self) -> FrameStats {
        let mut s = FrameStats::default();
        for f in &self.frames {
            match f.direction {
                Direction::Rx => s.rx += 1,
                Direction::Tx => s.tx += 1,
            }
            s.error_frames += u64::from(f.error_frame);
            s.rtr_frames += u64::from(f.rtr);
            s.fd_frames += u64::from(f.fd);
            s.extended_frames += u64::from(f.extended);
            let e = s
                .by_id
                .entry((f.direction.as_str(), f.id, f.extended))
                .or_insert(FrameIdStats {
                    first_monotonic_ns: f.t_monotonic_ns,
                    ..Default::default()
                });
            e.count += 1;
            e.first_monotonic_ns = e.first_monotonic_ns.min(f.t_monotonic_ns);
            e.last_monotonic_ns = e.last_monotonic_ns.max(f.t_monotonic_ns);
            e.payload_bytes += f.data().len() as u64;
        }
        s
    }

    /// The `/control` records of axis `axis`, in file order.
    pub fn axis_cycles(&self, axis: u8) -> impl Iterator<Item = &CycleRecord> {
        let from = if axis == 0 {
            &self.cycles
        } else {
            &self.other_axes
        };
        from.iter().filter(move |c| c.axis == axis)
    }

    pub fn cycle_stats(&self) -> CycleStats {
        let mut s = CycleStats::default();
        let mut seen: Vec<u64> = Vec::with_capacity(self.cycles.len());
        let mut prev: Option<u64> = None;
        for c in &self.cycles {
            s.logged += 1;
            s.stale += u64::from(c.stale);
            s.disabled += u64::from(!c.enabled);
            if prev.is_some_and(|p| c.cycle <= p) {
                s.out_of_order += 1;
            }
            prev = Some(c.cycle);
            seen.push(c.cycle);
        }
        seen.sort_unstable();
        seen.dedup();
        if let (Some(&first), Some(&last)) = (seen.first(), seen.last()) {
            s.first_cycle = Some(first);
            s.last_cycle = Some(last);
            s.missing = (last - first + 1) - seen.len() as u64;
        }
        s
    }

    /// Events counted by code.
    pub fn event_counts(&self) -> BTreeMap<String, u64> {
        let mut counts = BTreeMap::new();
        for e in &self.events {
            *counts.entry(e.code.as_str().to_owned()).or_insert(0) += 1;
        }
        counts
    }
}

struct Channel {
    topic: String,
    schema_id: u16,
}

/// Reads the run log at `path`. A file cut short (a crash) is not an error: the result has
/// every complete chunk and `completeness` says what is missing. Errors are a missing or
/// unreadable file, a file that is not MCAP, and malformed spoolbench records.
pub fn read_run(path: &Path) -> Result<RunFile, LogError> {
    let open_err = |source| LogError::Open {
        path: path.to_owned(),
        source,
    };
    let mut file = File::open(path).map_err(open_err)?;
    let file_bytes = file.metadata().map_err(open_err)?.len();
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_prevalidate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_record_length_limit(RECORD_LENGTH_LIMIT),
    );

    let mut out = RunFile {
        path: path.to_owned(),
        file_bytes,
        library: String::new(),
        metadata: None,
        metadata_records: BTreeMap::new(),
        cycles: Vec::new(),
        other_axes: Vec::new(),
        timing: Vec::new(),
        histograms: Vec::new(),
        frames: Vec::new(),
        events: Vec::new(),
        unknown_messages: 0,
        summary: None,
        writer_records_written: None,
        writer_records_dropped: None,
        completeness: Completeness {
            footer_ok: false,
            summary_present: false,
            problem: None,
        },
    };
    let mut schemas: BTreeMap<u16, String> = BTreeMap::new();
    let mut channels: BTreeMap<u16, Channel> = BTreeMap::new();
    let mut per_topic: BTreeMap<Topic, u64> = BTreeMap::new();
    let mut bytes_fed: u64 = 0;
    let mut records_seen: u64 = 0;
    let mut footer_seen = false;

    while let Some(event) = reader.next_event() {
        let event = match event {
            Ok(event) => event,
            Err(err) => {
                if records_seen == 0 {
                    let problem = match err {
                        McapError::BadMagic => "it does not start with the MCAP magic".to_owned(),
                        McapError::UnexpectedEof => {
                            format!("it ends after {file_bytes} bytes, before its first record")
                        }
                        other => other.to_string(),
                    };
                    return Err(LogError::NotMcap {
                        path: path.to_owned(),
                        problem,
                    });
                }
                out.completeness.problem = Some(match err {
                    McapError::UnexpectedEof => format!(
                        "the file ends inside or after a record at byte {bytes_fed} of \
                         {file_bytes}, without its footer (the writer did not finish)"
                    ),
                    other => format!("reading stopped near byte {bytes_fed}: {other}"),
                });
                break;
            }
        };
        match event {
            LinearReadEvent::ReadRequest(need) => {
                let buf = reader.insert(need);
                let n = loop {
                    match file.read(buf) {
                        Ok(n) => break n,
                        Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                        Err(e) => return Err(open_err(e)),
                    }
                };
                bytes_fed += n as u64;
                reader.notify_read(n);
            }
            LinearReadEvent::Record { data, opcode } => {
                records_seen += 1;
                if opcode == op::FOOTER {
                    footer_seen = true;
                    continue;
                }
                let record = match mcap::parse_record(opcode, data) {
                    Ok(r) => r,
                    Err(err) => {
                        out.completeness.problem = Some(format!(
                            "record with opcode {opcode:#04x} is malformed: {err}"
                        ));
                        break;
                    }
                };
                match record {
                    Record::Header(h) => out.library = h.library,
                    Record::Schema { header, .. } => {
                        schemas.insert(header.id, header.name);
                    }
                    Record::Channel(c) => {
                        channels.insert(
                            c.id,
                            Channel {
                                topic: c.topic,
                                schema_id: c.schema_id,
                            },
                        );
                    }
                    Record::Metadata(m) => {
                        out.metadata_records.insert(m.name, m.metadata);
                    }
                    Record::Message { header, data } => {
                        let channel = channels.get(&header.channel_id);
                        let schema_name = channel.and_then(|c| schemas.get(&c.schema_id));
                        let Some(topic) = schema_name.and_then(|s| Topic::from_schema_name(s))
                        else {
                            out.unknown_messages += 1;
                            continue;
                        };
                        let index = per_topic.entry(topic).or_insert(0);
                        let bad = |source| LogError::BadMessage {
                            path: path.to_owned(),
                            topic: format!(
                                "{} ({})",
                                channel.map_or("?", |c| c.topic.as_str()),
                                topic.schema_name()
                            ),
                            index: *index,
                            source: Box::new(source),
                        };
                        match topic {
                            Topic::Control => {
                                let c = schema::decode_cycle(&data).map_err(bad)?;
                                match c.axis {
                                    0 => out.cycles.push(c),
                                    _ => out.other_axes.push(c),
                                }
                            }
                            Topic::Timing => {
                                out.timing.push(schema::decode_timing(&data).map_err(bad)?)
                            }
                            Topic::Histogram => out
                                .histograms
                                .push(schema::decode_histogram(&data).map_err(bad)?),
                            Topic::Frames => {
                                out.frames.push(schema::decode_frame(&data).map_err(bad)?)
                            }
                            Topic::Events => {
                                out.events.push(schema::decode_event(&data).map_err(bad)?)
                            }
                        }
                        *index += 1;
                    }
                    _ => {}
                }
            }
        }
    }

    out.completeness.footer_ok = footer_seen && out.completeness.problem.is_none();
    out.metadata = metadata::parse_start(path, &out.metadata_records)?;
    if let Some((summary, facts)) = metadata::parse_summary(path, &out.metadata_records)? {
        out.summary = Some(summary);
        out.writer_records_written = Some(facts.records_written);
        out.writer_records_dropped = Some(facts.records_dropped);
    }
    out.completeness.summary_present = out.summary.is_some();
    Ok(out)
}
