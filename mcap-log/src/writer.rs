//! The run-log writer: a dedicated thread owns the MCAP file and is fed by a bounded queue, so
//! that the daemon's CAN path never waits for the disk.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError, SyncSender, TryRecvError, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mcap::records::MessageHeader;
use mcap::write::NoSeek;
use mcap::{Compression, WriteOptions, Writer};

use super::cdr::CdrWriter;
use super::metadata::{self, WriterFacts};
use super::records::{CycleRecord, EventRecord, FrameRecord, HistogramRecord, TimingRecord};
use super::run_info::{ClockAnchor, RunMetadata, RunSummary};
use super::schema::{self, Topic, MESSAGE_ENCODING, SCHEMA_ENCODING};
use super::LogError;

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogCompression {
    None,
    Lz4,
    Zstd,
}

/// zstd level of the chunks. Level 1 (zstd's `fast` strategy) instead of the default 3
/// (`dfast`): 8 % fewer writer instructions at 10 kHz, and the log is no larger (315 against
/// 319 bytes a cycle in the paced bench: these small, repetitive records gain nothing from the
/// second hash table). Issue 8, BENCHMARKS.md section 4. Ignored by lz4.
const ZSTD_LEVEL: u32 = 1;

/// Tuning of the writer; [`Default`] suits 1-10 kHz runs.
#[derive(Debug, Clone)]
pub struct LogOptions {
    /// Records the queue holds before `log_*` starts dropping (and counting) them. 65536 is
    /// over a second of a 10 kHz run at four records per cycle, enough to ride out an fsync.
    pub queue_capacity: usize,
    /// Longest time between two chunk closes: the most a crash can lose. Half the issue's
    /// one-second budget, to leave room for the write itself.
    pub flush_interval: Duration,
    /// Uncompressed chunk size at which a chunk is closed early (bounds the writer's memory).
    pub chunk_size_bytes: u64,
    /// `fdatasync` after each flush, so that the flushed part also survives a power cut,
    /// not only a crash of the process.
    pub fsync: bool,
    pub compression: LogCompression,
    /// Message index records after each chunk. They are about 30 % of a compressed 10 kHz
    /// log, but readers use them to seek inside chunks and some (python `mcap` < 1.4) find no
    /// messages at all without them, so they stay on unless disk space matters more.
    pub message_indexes: bool,
}

impl Default for LogOptions {
    fn default() -> Self {
        Self {
            queue_capacity: 65_536,
            flush_interval: Duration::from_millis(500),
            chunk_size_bytes: 1024 * 1024,
            fsync: true,
            compression: LogCompression::Zstd,
            message_indexes: true,
        }
    }
}

/// What the writer did, returned by [`RunLog::finish`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogStats {
    pub path: PathBuf,
    /// Size of the finished file.
    pub bytes: u64,
    /// Messages written per topic.
    pub messages: BTreeMap<Topic, u64>,
    /// Records dropped because the queue was full or the writer had failed.
    pub dropped: u64,
    pub chunks: u32,
    pub flushes: u64,
}

enum Item {
    Cycle(CycleRecord),
    Timing(TimingRecord),
    Histogram(HistogramRecord),
    Frame(FrameRecord),
    Event(EventRecord),
    Finish(RunSummary),
}

#[derive(Debug, Default)]
struct Shared {
    dropped: AtomicU64,
    bytes: AtomicU64,
    /// Records written as of the last completed flush: what a crash now would keep.
    durable: AtomicU64,
    failed: AtomicBool,
}

/// A cloneable, non-blocking way into a run log, for the daemon's tasks. Every `log_*` returns
/// whether the record was queued; a `false` is counted in [`LogHandle::dropped`] and in the
/// file's summary.
#[derive(Debug, Clone)]
pub struct LogHandle {
    tx: SyncSender<Item>,
    shared: Arc<Shared>,
}

impl LogHandle {
    fn push(&self, item: Item) -> bool {
        match self.tx.try_send(item) {
            Ok(()) => true,
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }
    pub fn log_cycle(&self, record: &CycleRecord) -> bool {
        self.push(Item::Cycle(*record))
    }
    pub fn log_timing(&self, record: &TimingRecord) -> bool {
        self.push(Item::Timing(*record))
    }
    pub fn log_histogram(&self, record: &HistogramRecord) -> bool {
        self.push(Item::Histogram(record.clone()))
    }
    pub fn log_frame(&self, record: &FrameRecord) -> bool {
        self.push(Item::Frame(*record))
    }
    pub fn log_event(&self, record: &EventRecord) -> bool {
        self.push(Item::Event(record.clone()))
    }
    /// Records dropped so far.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }
    /// Bytes handed to the file so far (flushed or in its write buffer).
    pub fn bytes_written(&self) -> u64 {
        self.shared.bytes.load(Ordering::Relaxed)
    }
    /// Records on disk as of the last completed flush (all of them survive a crash now).
    pub fn durable_records(&self) -> u64 {
        self.shared.durable.load(Ordering::Relaxed)
    }
    /// Whether a write failed; later records are dropped and [`RunLog::finish`] returns the error.
    pub fn failed(&self) -> bool {
        self.shared.failed.load(Ordering::Relaxed)
    }
}

/// One run's MCAP log. Create it before the first cycle, feed it from any thread or task (via
/// [`RunLog::handle`] clones), and [`finish`](RunLog::finish) it with the summary.
///
/// Dropping it without `finish` (or losing every handle) still closes the MCAP properly, but
/// without `spoolbench.summary`: the report then calls the run incomplete.
#[derive(Debug)]
pub struct RunLog {
    handle: LogHandle,
    thread: JoinHandle<Result<LogStats, LogError>>,
    path: PathBuf,
}

/// The file under the MCAP writer: buffered, counting, and optionally fsyncing on flush.
struct FileSink {
    out: BufWriter<File>,
    fsync: bool,
    shared: Arc<Shared>,
}

impl Write for FileSink {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.out.write(buf)?;
        self.shared.bytes.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()?;
        if self.fsync {
            self.out.get_ref().sync_data()?;
        }
        Ok(())
    }
}

type McapWriter = Writer<NoSeek<FileSink>>;

impl RunLog {
    /// Creates `path` (it must not exist: a run log is never overwritten) and writes the
    /// metadata and channel definitions, flushed, before returning.
    pub fn create(path: &Path, meta: &RunMetadata) -> Result<RunLog, LogError> {
        Self::create_with_options(path, meta, &LogOptions::default())
    }

    pub fn create_with_options(
        path: &Path,
        meta: &RunMetadata,
        options: &LogOptions,
    ) -> Result<RunLog, LogError> {
        let write_err = |source| LogError::Write {
            path: path.to_owned(),
            source,
        };
        let file = File::create_new(path).map_err(|source| LogError::Create {
            path: path.to_owned(),
            source,
        })?;
        let shared = Arc::new(Shared::default());
        let sink = FileSink {
            out: BufWriter::with_capacity(256 * 1024, file),
            fsync: options.fsync,
            shared: Arc::clone(&shared),
        };
        let compression = match options.compression {
            LogCompression::None => None,
            LogCompression::Lz4 => Some(Compression::Lz4),
            LogCompression::Zstd => Some(Compression::Zstd),
        };
        // Buffered chunks (no seeking): a chunk reaches the file only once complete, so a
        // crash never leaves a chunk with a placeholder header on disk. Compression stays on
        // the writer thread (no zstd worker pool) to keep off the core's CPU.
        let mut writer = WriteOptions::new()
            .profile("ros2")
            .library(format!(
                "spoolbench {} ({})",
                env!("CARGO_PKG_VERSION"),
                mcap::LIBRARY_IDENTIFIER
            ))
            .compression(compression)
            .compression_level(ZSTD_LEVEL)
            .compression_threads(0)
            .chunk_size(Some(options.chunk_size_bytes))
            .disable_seeking(true)
            .emit_message_indexes(options.message_indexes)
            .create(NoSeek::new(sink))
            .map_err(write_err)?;
        for record in metadata::start_records(meta) {
            writer.write_metadata(&record).map_err(write_err)?;
        }
        let mut channels = [0u16; TOPICS];
        for topic in Topic::ALL {
            let schema_id = writer
                .add_schema(
                    topic.schema_name(),
                    SCHEMA_ENCODING,
                    topic.schema_text().as_bytes(),
                )
                .map_err(write_err)?;
            let channel_id = writer
                .add_channel(schema_id, topic.topic(), MESSAGE_ENCODING, &BTreeMap::new())
                .map_err(write_err)?;
            channels[topic as usize] = channel_id;
        }
        writer.flush().map_err(write_err)?;

        let (tx, rx) = mpsc::sync_channel(options.queue_capacity.max(1));
        let mut worker = Worker {
            path: path.to_owned(),
            writer,
            channels,
            sequences: [0; TOPICS],
            anchor: meta.clock,
            period_ns: meta.run.period_ns,
            cdr: CdrWriter::default(),
            shared: Arc::clone(&shared),
            error: None,
            written: 0,
            flushes: 1,
        };
        let flush_interval = options.flush_interval;
        let thread = std::thread::Builder::new()
            .name("mcap-writer".to_owned())
            .spawn(move || worker.run(rx, flush_interval))
            .map_err(|source| LogError::Spawn {
                path: path.to_owned(),
                source,
            })?;
        Ok(RunLog {
            handle: LogHandle { tx, shared },
            thread,
            path: path.to_owned(),
        })
    }

    /// A handle for another task or thread.
    pub fn handle(&self) -> LogHandle {
        self.handle.clone()
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn log_cycle(&self, record: &CycleRecord) -> bool {
        self.handle.log_cycle(record)
    }
    pub fn log_timing(&self, record: &TimingRecord) -> bool {
        self.handle.log_timing(record)
    }
    pub fn log_histogram(&self, record: &HistogramRecord) -> bool {
        self.handle.log_histogram(record)
    }
    pub fn log_frame(&self, record: &FrameRecord) -> bool {
        self.handle.log_frame(record)
    }
    pub fn log_event(&self, record: &EventRecord) -> bool {
        self.handle.log_event(record)
    }
    pub fn dropped(&self) -> u64 {
        self.handle.dropped()
    }
    pub fn durable_records(&self) -> u64 {
        self.handle.durable_records()
    }

    /// Writes everything queued so far, then the summary, the MCAP summary and footer, and
    /// waits for the file to be closed. This blocks (a disk write and an fsync): from tokio,
    /// call it inside `spawn_blocking`. Records logged through other handles after this call
    /// are dropped.
    pub fn finish(self, summary: &RunSummary) -> Result<LogStats, LogError> {
        let RunLog {
            handle,
            thread,
            path,
        } = self;
        // A blocking send: the summary must not be dropped for a full queue. It only fails if
        // the writer thread has ended, which `join` reports.
        let _ = handle.tx.send(Item::Finish(summary.clone()));
        drop(handle);
        thread
            .join()
            .map_err(|_| LogError::WriterPanicked { path })?
    }
}

/// Number of topics: per-topic tables are arrays indexed by `topic as usize` (a map lookup
/// per record was ~5 % of the writer's instructions).
const TOPICS: usize = Topic::ALL.len();

/// Records written between two looks at the clock for the flush deadline while the queue is
/// not empty (reading the clock per record was ~5 % of the writer's instructions). At 10 kHz
/// and ~7 records a cycle this is under 2 ms, against a 500 ms flush interval.
const RECORDS_PER_CLOCK_CHECK: u32 = 128;

/// Pause after the queue has been drained, before waiting on it again. Without it the writer
/// blocked on the queue after every record or two at 10 kHz: a futex wake-up and context switch
/// per record in both threads (most of the writer's system time). With it the writer wakes
/// ~500 times a second and takes ~140 records a time; the queue (65536 records by default)
/// holds 0.9 s of a 10 kHz run, so 2 ms costs no drops, and a flush is at most 2 ms later.
const BATCH_PAUSE: Duration = Duration::from_millis(2);

struct Worker {
    path: PathBuf,
    writer: McapWriter,
    /// MCAP channel id per topic.
    channels: [u16; TOPICS],
    /// Next sequence number per topic.
    sequences: [u32; TOPICS],
    anchor: ClockAnchor,
    period_ns: u64,
    cdr: CdrWriter,
    shared: Arc<Shared>,
    /// The first write error; later records are dropped.
    error: Option<mcap::McapError>,
    written: u64,
    flushes: u64,
}

impl Worker {
    fn run(
        &mut self,
        rx: mpsc::Receiver<Item>,
        flush_interval: Duration,
    ) -> Result<LogStats, LogError> {
        let mut last_flush = Instant::now();
        let mut dirty = false;
        let summary = 'run: loop {
            let wait = flush_interval.saturating_sub(last_flush.elapsed());
            match rx.recv_timeout(wait) {
                Ok(Item::Finish(summary)) => break Some(summary),
                Ok(item) => {
                    self.write_item(&item);
                    dirty = true;
                    // Then whatever else is queued, up to a batch, before the clock is read.
                    let mut drained = false;
                    for _ in 1..RECORDS_PER_CLOCK_CHECK {
                        match rx.try_recv() {
                            Ok(Item::Finish(summary)) => break 'run Some(summary),
                            Ok(item) => self.write_item(&item),
                            Err(TryRecvError::Empty) => {
                                drained = true;
                                break;
                            }
                            Err(TryRecvError::Disconnected) => break 'run None,
                        }
                    }
                    if drained {
                        let to_flush = flush_interval.saturating_sub(last_flush.elapsed());
                        std::thread::sleep(BATCH_PAUSE.min(to_flush));
                    }
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break None,
            }
            if last_flush.elapsed() >= flush_interval {
                if dirty {
                    let result = self.writer.flush();
                    if result.is_ok() {
                        self.shared.durable.store(self.written, Ordering::Relaxed);
                    }
                    self.check(result);
                    self.flushes += 1;
                    dirty = false;
                }
                last_flush = Instant::now();
            }
        };
        if let Some(summary) = summary {
            let facts = WriterFacts {
                records_written: self.written,
                records_dropped: self.shared.dropped.load(Ordering::Relaxed),
            };
            let result = self
                .writer
                .write_metadata(&metadata::summary_record(&summary, facts));
            self.check(result);
        }
        let finished = if self.error.is_none() {
            self.writer.finish()
        } else {
            Err(mcap::McapError::AttemptedWriteAfterFailure)
        };
        let mcap_summary = match (self.error.take(), finished) {
            (Some(source), _) | (None, Err(source)) => {
                return Err(LogError::Write {
                    path: self.path.clone(),
                    source,
                })
            }
            (None, Ok(s)) => s,
        };
        let stats = mcap_summary.stats.unwrap_or_default();
        let messages = Topic::ALL
            .iter()
            .map(|&topic| {
                let id = self.channels[topic as usize];
                let n = stats.channel_message_counts.get(&id).copied().unwrap_or(0);
                (topic, n)
            })
            .collect();
        Ok(LogStats {
            path: self.path.clone(),
            bytes: self.shared.bytes.load(Ordering::Relaxed),
            messages,
            dropped: self.shared.dropped.load(Ordering::Relaxed),
            chunks: stats.chunk_count,
            flushes: self.flushes,
        })
    }

    fn check(&mut self, result: mcap::McapResult<()>) {
        if let Err(err) = result {
            if self.error.is_none() {
                self.error = Some(err);
                self.shared.failed.store(true, Ordering::Relaxed);
            }
        }
    }

    fn write_item(&mut self, item: &Item) {
        if self.error.is_some() {
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        let (topic, t_unix_ns) = match item {
            Item::Cycle(r) => {
                let t = schema::cycle_time_unix_ns(&self.anchor, self.period_ns, r.cycle);
                schema::encode_cycle(&mut self.cdr, t, r);
                (Topic::Control, t)
            }
            Item::Timing(r) => {
                let t = self.anchor.to_unix_ns(r.t_monotonic_ns);
                schema::encode_timing(&mut self.cdr, t, r);
                (Topic::Timing, t)
            }
            Item::Histogram(r) => {
                let t = self.anchor.to_unix_ns(r.t_monotonic_ns);
                schema::encode_histogram(&mut self.cdr, t, r);
                (Topic::Histogram, t)
            }
            Item::Frame(r) => {
                let t = self.anchor.to_unix_ns(r.t_monotonic_ns);
                schema::encode_frame(&mut self.cdr, t, r);
                (Topic::Frames, t)
            }
            Item::Event(r) => {
                let t = self.anchor.to_unix_ns(r.t_monotonic_ns);
                schema::encode_event(&mut self.cdr, t, r);
                (Topic::Events, t)
            }
            Item::Finish(_) => return,
        };
        let sequence = &mut self.sequences[topic as usize];
        let header = MessageHeader {
            channel_id: self.channels[topic as usize],
            sequence: *sequence,
            log_time: t_unix_ns,
            publish_time: t_unix_ns,
        };
        *sequence = sequence.wrapping_add(1);
        let result = self
            .writer
            .write_to_known_channel(&header, self.cdr.bytes());
        if result.is_ok() {
            self.written += 1;
        }
        self.check(result);
    }
}
