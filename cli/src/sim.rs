//! `spoolbench sim`: the paper's four cases x its controllers, simulated offline faster than real
//! time on all cores, printed beside the paper's numbers (table) or as one JSON array; with
//! `--loss`/`--burst`/`--skip`, the loss and jitter study (`sim::loss`).

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use analysis::RunSummary;
use anyhow::{bail, Context};
use can_protocol::profile::{DeviceProfile, Profile};
use controllers::ControllerKind;
use indicatif::{ProgressBar, ProgressStyle};
use reference::Case;
use serde::Serialize;
use sim::loss::LossConfig;
use sim::paper::paper_result;
use sim::{SimConfig, SimOutcome};

use super::plots;

/// Arguments of `spoolbench sim`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Test case(s), a comma-separated list or all [default: the --config file's `case` if the
    /// file sets one, else all].
    #[arg(long, value_delimiter = ',', value_parser = crate::app::case_values(true))]
    pub case: Vec<String>,
    /// Controller(s), a comma-separated list or all [default: the --config file's `controller`
    /// if the file sets one, else all].
    #[arg(long, value_delimiter = ',', ignore_case = true,
          value_parser = crate::app::controller_values(true))]
    pub controller: Vec<String>,
    /// Control rate(s), Hz [default: the config's, 10000]; e.g. 1000,2000,5000,10000.
    #[arg(long, value_delimiter = ',')]
    pub rate: Vec<f64>,
    /// Actuation delay(s), in control periods within [0, 1] [default: the config's, 0].
    #[arg(long, value_delimiter = ',')]
    pub delay: Vec<f64>,
    /// Device profile(s) whose quantisation the loop sees: spoolbench (our frames: 0.1 um,
    /// 10 uV), cia408 (INT16 set-point and actual value, 16384 = 100 %), cia401 (16-bit analog
    /// input and output), or all; scaling from the --config file's `[device]` tables
    /// [default: the config's, spoolbench].
    #[arg(long, value_delimiter = ',')]
    pub profile: Vec<String>,
    /// Simulated time per run, s [default: per case, 10 s for cases 1-3 and 50 s for case 4];
    /// the metrics skip its first 0.1 s (`transient_s`), so a run must be longer.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Table)]
    pub format: Format,
    /// Write SVG plots (tracking, error, disturbance estimate) into this directory.
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// Base configuration (TOML, the fields of `SimConfig`); the flags above override it. Its
    /// `case` and `controller` are run only when the file sets them and no flag does; what
    /// was taken from it is said on stderr.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Worker threads [default: the number of cores].
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Feedback loss, % of cycles lost at random (a list runs each): e.g. 0,0.1,1,5. Any of
    /// --loss, --burst, --skip turns the loss study on (every combination of their values).
    #[arg(long, value_delimiter = ',')]
    pub loss: Vec<f64>,
    /// Loss bursts: this many consecutive cycles without feedback, --bursts-per-s on average
    /// (0: none; a list runs each).
    #[arg(long, value_delimiter = ',')]
    pub burst: Vec<u32>,
    /// Skipped cycles (grid points the loop skips after an overrun), % (a list runs each).
    #[arg(long, value_delimiter = ',')]
    pub skip: Vec<f64>,
    /// Mean number of loss bursts per second of run.
    #[arg(long, default_value_t = LossConfig::default().bursts_per_s)]
    pub bursts_per_s: f64,
    /// Misses in a row after which the loop sends the safe command (the core's max_misses).
    #[arg(long, default_value_t = LossConfig::default().max_misses)]
    pub max_misses: u32,
    /// Seed of the loss model's generator (ChaCha8).
    #[arg(long, default_value_t = LossConfig::default().seed)]
    pub seed: u64,
    /// What the model leaves out, in the true plant, and the robustness study.
    #[command(flatten)]
    pub effects: crate::sim_effects::EffectArgs,
    /// Instead of the study: the closed loop offline with the recorded timing of this bench run
    /// (skipped cycles, missed or late feedback, commands late at the valve), every cycle of its
    /// /control compared bit for bit (`timing_from`); exit 1 when one differs.
    #[arg(long, value_name = "RUN.mcap", conflicts_with_all = [
        "case", "controller", "rate", "delay", "profile", "duration", "config", "loss", "burst",
        "skip", "plots", "pilot_stage_hz", "lvdt_filter_hz", "lvdt_noise", "dead_band", "friction",
        "mismatch", "robustness",
    ])]
    pub timing_from: Option<PathBuf>,
    /// One axis of the valve (repeat per axis: `--axis hp --axis lp:controller=C1,case=1`),
    /// all run in the same cycle, one row each; its controller and case default to the single
    /// `--controller`/`--case` (`sim_axes`).
    #[arg(long = "axis", value_parser = crate::axis_flag::parse_axis)]
    pub axes: Vec<daemon::scenario::ScenarioAxis>,
}

/// How results are printed on stdout.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// One line per run, the paper's numbers beside ours.
    Table,
    /// One JSON array of `RunSummary` objects.
    Json,
    /// A Markdown table, one row per (rate, delay, case) and one column per controller
    /// (docs/reproduction.md is made of these).
    Markdown,
    /// A Markdown table, one row per (profile, rate, delay, case) and one column per
    /// controller, cells `max % / rms %` (the README's table of what each profile costs).
    MarkdownRms,
}

/// One run of the grid (the controller is `cfg.controller`).
#[derive(Debug, Clone)]
pub struct Job {
    pub cfg: SimConfig,
    /// The loss model of the loss study (None: every sample arrives).
    pub loss: Option<LossConfig>,
}

/// A finished run.
#[derive(Debug, Clone)]
pub struct JobResult {
    pub job: Job,
    pub outcome: SimOutcome,
    pub summary: RunSummary,
}

/// A `--config` file: the configuration, and which of the grid's keys it sets itself.
#[derive(Debug, Clone, Default)]
pub struct BaseConfig {
    pub cfg: SimConfig,
    /// The file sets `case`.
    pub sets_case: bool,
    /// The file sets `controller`.
    pub sets_controller: bool,
}

impl BaseConfig {
    /// Reads and parses a `--config` file; errors name it (and toml's, the line and field).
    pub fn load(path: &std::path::Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading --config {}", path.display()))?;
        let cfg = toml::from_str::<SimConfig>(&text)
            .with_context(|| format!("parsing --config {}", path.display()))?;
        let keys = toml::from_str::<toml::Table>(&text)
            .with_context(|| format!("parsing --config {}", path.display()))?;
        Ok(Self {
            cfg,
            sets_case: keys.contains_key("case"),
            sets_controller: keys.contains_key("controller"),
        })
    }
}

/// Runs `spoolbench sim`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if let Some(path) = &args.timing_from {
        return crate::timing_from::run(path);
    }
    let base = match &args.config {
        Some(path) => {
            let b = BaseConfig::load(path)?;
            let mut taken = Vec::new();
            if args.case.is_empty() && b.sets_case {
                taken.push(format!("case {}", b.cfg.case));
            }
            if args.controller.is_empty() && b.sets_controller {
                taken.push(format!("controller {}", b.cfg.controller));
            }
            if !taken.is_empty() {
                eprintln!(
                    "spoolbench sim: {} from {} (--case/--controller run others)",
                    taken.join(", "),
                    path.display()
                );
            }
            b
        }
        None => BaseConfig::default(),
    };
    if args.effects.robustness {
        return crate::sim_effects::run_robustness(&args, &base.cfg);
    }
    let base = BaseConfig {
        cfg: args.effects.apply(base.cfg)?,
        ..base
    };
    if !args.axes.is_empty() {
        return crate::sim_axes::run(&args, &base.cfg);
    }
    let on = crate::sim_effects::describe(&base.cfg);
    if !on.is_empty() {
        eprintln!("spoolbench sim: the true plant has: {on}");
    }
    let jobs = grid(&args, &base)?;
    for j in &jobs {
        let c = &j.cfg;
        let simulated_s = c.cycles() as f64 / c.rate_hz;
        if simulated_s <= c.transient_s {
            eprintln!(
                "spoolbench sim: case {} {}: the run is {simulated_s} s, not longer than the \
                 {} s start-up transient the metrics skip (transient_s): nothing is measured \
                 (metrics `-`); give --duration above {} s",
                c.case, c.controller, c.transient_s, c.transient_s
            );
        }
    }
    let trace = args.plots.is_some();
    let threads = args.jobs.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(2, std::num::NonZeroUsize::get)
    });
    let results = run_grid(&jobs, threads, trace)?;
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let study = jobs.iter().any(|j| j.loss.is_some());
    match args.format {
        Format::Json if study => {
            let rows: Vec<LossRow> = results.iter().map(LossRow::new).collect();
            serde_json::to_writer_pretty(&mut out, &rows)?;
            writeln!(out)?;
        }
        Format::Table if study => print_loss_table(&mut out, &results)?,
        Format::Markdown if study => print_loss_markdown(&mut out, &results)?,
        Format::Json => {
            serde_json::to_writer_pretty(&mut out, &json_rows(&results)?)?;
            writeln!(out)?;
        }
        Format::Table => print_table(&mut out, &results)?,
        Format::Markdown => print_markdown(&mut out, &results)?,
        Format::MarkdownRms => print_markdown_rms(&mut out, &results)?,
    }
    if let Some(dir) = &args.plots {
        let written = plots::write_all(dir, &results)?;
        eprintln!(
            "spoolbench sim: wrote {} plots into {}",
            written.len(),
            dir.display()
        );
    }
    for r in &results {
        if let Some(why) = &r.outcome.diverged {
            eprintln!(
                "spoolbench sim: {} case {} {} at {} Hz, delay {}: diverged: {why}",
                r.job.cfg.device.profile,
                r.job.cfg.case,
                r.job.cfg.controller,
                r.job.cfg.rate_hz,
                r.job.cfg.delay_periods
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The case x controller x rate x delay grid the arguments ask for, in print order.
/// Without `--case`/`--controller`, the config file's own `case`/`controller` when it sets one,
/// else all of them.
pub fn grid(args: &Args, base_file: &BaseConfig) -> anyhow::Result<Vec<Job>> {
    let base = &base_file.cfg;
    let cases = if args.case.is_empty() {
        if base_file.sets_case {
            vec![base.case]
        } else {
            Case::ALL.to_vec()
        }
    } else {
        parse_all(&args.case, "--case", &Case::ALL)?
    };
    let controllers = if args.controller.is_empty() {
        if base_file.sets_controller {
            vec![base.controller]
        } else {
            ControllerKind::ALL.to_vec()
        }
    } else {
        parse_all(&args.controller, "--controller", &ControllerKind::ALL)?
    };
    let rates = if args.rate.is_empty() {
        vec![base.rate_hz]
    } else {
        args.rate.clone()
    };
    let delays = if args.delay.is_empty() {
        vec![base.delay_periods]
    } else {
        args.delay.clone()
    };
    let profiles = if args.profile.is_empty() {
        vec![base.device.profile]
    } else {
        parse_all(&args.profile, "--profile", &Profile::ALL)?
    };
    let losses = loss_grid(args)?;
    let mut jobs = Vec::new();
    for &profile in &profiles {
        for &rate_hz in &rates {
            for &delay_periods in &delays {
                for &case in &cases {
                    for loss in &losses {
                        for &controller in &controllers {
                            let cfg = SimConfig {
                                case,
                                controller,
                                rate_hz,
                                delay_periods,
                                duration_s: args.duration.or(base.duration_s),
                                device: DeviceProfile {
                                    profile,
                                    ..base.device
                                },
                                ..base.clone()
                            };
                            cfg.validate().with_context(|| {
                            format!(
                                "{profile} case {case} {controller} at {rate_hz} Hz, delay {delay_periods}"
                            )
                        })?;
                            jobs.push(Job { cfg, loss: *loss });
                        }
                    }
                }
            }
        }
    }
    Ok(jobs)
}

/// The loss settings the arguments ask for: `[None]` without --loss/--burst/--skip, else every
/// combination of their values (a flag not given contributes 0).
fn loss_grid(args: &Args) -> anyhow::Result<Vec<Option<LossConfig>>> {
    if args.loss.is_empty() && args.burst.is_empty() && args.skip.is_empty() {
        return Ok(vec![None]);
    }
    let or_zero = |v: &[f64]| if v.is_empty() { vec![0.0] } else { v.to_vec() };
    let bursts = if args.burst.is_empty() {
        vec![0]
    } else {
        args.burst.clone()
    };
    let mut out = Vec::new();
    for &skip_pct in &or_zero(&args.skip) {
        for &burst_cycles in &bursts {
            for &loss_pct in &or_zero(&args.loss) {
                let cfg = LossConfig {
                    loss_pct,
                    burst_cycles,
                    bursts_per_s: args.bursts_per_s,
                    skip_pct,
                    max_misses: args.max_misses,
                    seed: args.seed,
                };
                cfg.validate().with_context(|| {
                    format!("--loss {loss_pct} --burst {burst_cycles} --skip {skip_pct}")
                })?;
                out.push(Some(cfg));
            }
        }
    }
    Ok(out)
}

pub(crate) fn parse_all<T>(words: &[String], flag: &str, all: &[T]) -> anyhow::Result<Vec<T>>
where
    T: Copy + PartialEq + std::str::FromStr,
    T::Err: std::fmt::Display,
{
    let mut out = Vec::new();
    for w in words {
        if w.trim().eq_ignore_ascii_case("all") {
            out.extend_from_slice(all);
        } else {
            match w.parse::<T>() {
                Ok(v) => out.push(v),
                Err(e) => bail!("{flag} {w}: {e}"),
            }
        }
    }
    let mut unique = Vec::new();
    for v in out {
        if !unique.contains(&v) {
            unique.push(v);
        }
    }
    if unique.is_empty() {
        bail!("{flag}: nothing to run");
    }
    Ok(unique)
}

/// Plot traces keep at least this many samples per run (every cycle up to it: the plots
/// decimate by min/max, so peaks survive, and case 4's zoom on its 0.1 s ramp stays sharp).
const TRACE_SAMPLES: u64 = 200_000;
/// Cycles between progress-bar updates.
const PROGRESS_CHUNK: u64 = 20_000;

/// Runs every job on `threads` worker threads with one progress bar (stderr); results in job
/// order.
pub fn run_grid(jobs: &[Job], threads: usize, trace: bool) -> anyhow::Result<Vec<JobResult>> {
    let total: u64 = jobs.iter().map(|j| j.cfg.cycles()).sum();
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} sim [{elapsed_precise}] {wide_bar} {percent:>3}% {msg} (eta {eta})",
        )
        .expect("static template"),
    );
    // each job is deterministic and shares nothing: the results (and so the output) are a
    // serial run's whatever the thread count (`cli/tests/sim_parallel.rs`)
    let results = sim::parallel::map_in_order(jobs, threads, |job| run_job(job, trace, &bar));
    bar.finish_and_clear();
    results.into_iter().collect()
}

fn run_job(job: &Job, trace: bool, bar: &ProgressBar) -> anyhow::Result<JobResult> {
    let cfg = &job.cfg;
    let controller = cfg
        .build_controller()
        .with_context(|| format!("building {}", cfg.controller))?;
    let trace_every = if trace {
        (cfg.cycles() / TRACE_SAMPLES).max(1)
    } else {
        0
    };
    let mut sim = sim::Simulation::new(cfg, controller, trace_every)
        .with_context(|| format!("case {} {}", cfg.case, cfg.controller))?;
    if let Some(loss) = job.loss {
        sim = sim.with_loss(loss)?;
    }
    while !sim.is_done() {
        let ran = sim.run_cycles(PROGRESS_CHUNK);
        bar.inc(ran);
    }
    // A diverged run stops early: count its remaining cycles as done.
    bar.inc(sim.cycles_total().saturating_sub(sim.cycles_done()));
    let outcome = sim.finish();
    let summary = RunSummary::new(
        cfg.case.number(),
        cfg.controller.name(),
        cfg.rate_hz,
        cfg.delay_periods,
        &outcome.metrics,
    );
    Ok(JobResult {
        job: job.clone(),
        outcome,
        summary,
    })
}

/// The JSON rows: `RunSummary` objects, with a `profile` key on rows of a profile other than
/// spoolbench (so the spoolbench rows stay what they always were).
fn json_rows(results: &[JobResult]) -> anyhow::Result<Vec<serde_json::Value>> {
    results
        .iter()
        .map(|r| {
            let mut v = serde_json::to_value(&r.summary)?;
            let profile = r.job.cfg.device.profile;
            if let (Profile::Cia408 | Profile::Cia401, Some(obj)) = (profile, v.as_object_mut()) {
                obj.insert("profile".to_owned(), profile.name().into());
            }
            Ok(v)
        })
        .collect()
}

/// Rows (profile, rate, delay, case) x one column per controller, cells `max % / rms %` or
/// `**UNSTABLE**`; a line per profile with its resolutions under the table.
fn print_markdown_rms(out: &mut impl Write, results: &[JobResult]) -> std::io::Result<()> {
    let mut controllers: Vec<&str> = Vec::new();
    let mut rows: Vec<(Profile, u64, u64, u8)> = Vec::new();
    for r in results {
        if !controllers.contains(&r.summary.controller.as_str()) {
            controllers.push(&r.summary.controller);
        }
        let key = (
            r.job.cfg.device.profile,
            r.summary.rate_hz.to_bits(),
            r.summary.delay_periods.to_bits(),
            r.summary.case,
        );
        if !rows.contains(&key) {
            rows.push(key);
        }
    }
    write!(out, "| profile | rate (Hz) | delay (periods) | case |")?;
    for c in &controllers {
        write!(out, " {c} |")?;
    }
    writeln!(out)?;
    write!(out, "|---|---:|---:|---:|")?;
    for _ in &controllers {
        write!(out, "---|")?;
    }
    writeln!(out)?;
    for (profile, rate_bits, delay_bits, case) in &rows {
        write!(
            out,
            "| {profile} | {} | {} | {case} |",
            f64::from_bits(*rate_bits),
            f64::from_bits(*delay_bits)
        )?;
        for c in &controllers {
            let cell = results.iter().find(|r| {
                r.job.cfg.device.profile == *profile
                    && r.summary.rate_hz.to_bits() == *rate_bits
                    && r.summary.delay_periods.to_bits() == *delay_bits
                    && r.summary.case == *case
                    && r.summary.controller == *c
            });
            let text = match cell {
                None => String::new(),
                Some(r) if !r.summary.stable => "**UNSTABLE**".to_owned(),
                Some(r) => format!(
                    "{} / {}",
                    pct(Some(r.summary.max_err_pct)),
                    pct(Some(r.summary.rms_err_pct))
                ),
            };
            write!(out, " {text} |")?;
        }
        writeln!(out)?;
    }
    writeln!(
        out,
        "\nCells: max tracking error % / rms tracking error % (**UNSTABLE**: diverged or max|e| >= max|x1d|)."
    )?;
    let mut seen: Vec<Profile> = Vec::new();
    for r in results {
        let d = &r.job.cfg.device;
        if seen.contains(&d.profile) {
            continue;
        }
        seen.push(d.profile);
        writeln!(
            out,
            "{}: pilot step {:.4} mV (range +-{:.3} V), position step {:.4} um.",
            d.profile,
            d.pilot_step_v() * 1e3,
            d.pilot_limit_v(),
            d.position_step_m() * 1e6
        )?;
    }
    Ok(())
}

fn pct(x: Option<f64>) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{v:.2}"),
        _ => "-".to_owned(),
    }
}

/// Width of the table's controller column: the longest name of every controller.
fn controller_width() -> usize {
    ControllerKind::ALL
        .iter()
        .map(|k| k.name().len())
        .max()
        .unwrap_or(4)
        .max("ctrl".len())
}

fn print_table(out: &mut impl Write, results: &[JobResult]) -> std::io::Result<()> {
    // a profile column only where a profile other than ours was run (the usual table unchanged)
    let show_profile = results
        .iter()
        .any(|r| r.job.cfg.device.profile != Profile::Spoolbench);
    let profile_of = |r: &JobResult| {
        if show_profile {
            format!(" {:>10}", r.job.cfg.device.profile.name())
        } else {
            String::new()
        }
    };
    let w = controller_width();
    writeln!(
        out,
        "{:>4} {:>w$} {:>7} {:>5} | {:>9} {:>9} {:>9} {:>12} | {:>9} {:>10} {:>6}{}",
        "case",
        "ctrl",
        "rate",
        "delay",
        "max_err%",
        "rms_err%",
        "dist_err%",
        "max_err_um",
        "paper_max",
        "paper_dist",
        "stable",
        if show_profile {
            format!(" {:>10}", "profile")
        } else {
            String::new()
        }
    )?;
    for r in results {
        let s = &r.summary;
        let paper = paper_result(r.job.cfg.case, &s.controller);
        let paper_max = match paper {
            Some(p) if !p.stable => "unstable".to_owned(),
            Some(p) => pct(p.max_err_pct),
            None => "-".to_owned(),
        };
        // no sample after the transient: nothing measured, not "unstable"
        let stable = match (r.outcome.metrics.samples, s.stable) {
            (0, _) => "-",
            (_, true) => "yes",
            (_, false) => "NO",
        };
        writeln!(
            out,
            "{:>4} {:>w$} {:>7} {:>5} | {:>9} {:>9} {:>9} {:>12} | {:>9} {:>10} {:>6}{}",
            s.case,
            s.controller,
            s.rate_hz,
            s.delay_periods,
            pct(Some(s.max_err_pct)),
            pct(Some(s.rms_err_pct)),
            pct(s.dist_est_err_pct),
            pct(Some(s.max_abs_err_m * 1e6)),
            paper_max,
            pct(paper.and_then(|p| p.dist_est_err_pct)),
            stable,
            profile_of(r),
        )?;
    }
    let transient_s = results.first().map_or(0.0, |r| r.job.cfg.transient_s);
    writeln!(
        out,
        "max_err% = 100 max|y - x1d| / max|x1d|, rms likewise, dist_err% = 100 max|D^ - D| / max|D|, \
         all over t >= {transient_s} s; paper: Section 4 and Conclusions."
    )?;
    Ok(())
}

/// `max_err% / dist_err%` per cell, `**UNSTABLE**` where the run is; the paper's value in
/// brackets at 10 kHz without delay (the paper's setting).
fn print_markdown(out: &mut impl Write, results: &[JobResult]) -> std::io::Result<()> {
    let mut controllers: Vec<&str> = Vec::new();
    for r in results {
        if !controllers.contains(&r.summary.controller.as_str()) {
            controllers.push(&r.summary.controller);
        }
    }
    write!(out, "| rate (Hz) | delay (periods) | case |")?;
    for c in &controllers {
        write!(out, " {c} |")?;
    }
    writeln!(out)?;
    write!(out, "|---:|---:|---:|")?;
    for _ in &controllers {
        write!(out, "---|")?;
    }
    writeln!(out)?;
    let mut rows: Vec<(u64, u64, u8)> = Vec::new();
    for r in results {
        let key = (
            r.summary.rate_hz.to_bits(),
            r.summary.delay_periods.to_bits(),
            r.summary.case,
        );
        if !rows.contains(&key) {
            rows.push(key);
        }
    }
    for (rate_bits, delay_bits, case) in rows {
        let (rate_hz, delay) = (f64::from_bits(rate_bits), f64::from_bits(delay_bits));
        write!(out, "| {rate_hz} | {delay} | {case} |")?;
        for c in &controllers {
            let cell = results.iter().find(|r| {
                r.summary.rate_hz.to_bits() == rate_bits
                    && r.summary.delay_periods.to_bits() == delay_bits
                    && r.summary.case == case
                    && r.summary.controller == *c
            });
            let text = match cell {
                None => String::new(),
                Some(r) => {
                    let s = &r.summary;
                    let mut t = if s.stable {
                        pct(Some(s.max_err_pct))
                    } else {
                        format!("**UNSTABLE** ({})", pct(Some(s.max_err_pct)))
                    };
                    if let Some(d) = s.dist_est_err_pct {
                        t.push_str(&format!(" / {d:.1}"));
                    }
                    let paper_setting = rate_hz == 10_000.0 && delay == 0.0;
                    if let (true, Some(p)) =
                        (paper_setting, paper_result(r.job.cfg.case, &s.controller))
                    {
                        let max = if p.stable {
                            pct(p.max_err_pct)
                        } else {
                            "unstable".into()
                        };
                        match p.dist_est_err_pct {
                            Some(d) => t.push_str(&format!(" [paper {max} / {d}]")),
                            None => t.push_str(&format!(" [paper {max}]")),
                        }
                    }
                    t
                }
            };
            write!(out, " {text} |")?;
        }
        writeln!(out)?;
    }
    writeln!(
        out,
        "\nCells: max tracking error % / disturbance-estimation error % (C3 has no observer)."
    )?;
    Ok(())
}

/// One run of the loss study, as `--format json` prints it: the run's summary and what the
/// loss model did.
#[derive(Debug, Serialize)]
pub struct LossRow<'a> {
    #[serde(flatten)]
    pub summary: &'a RunSummary,
    pub loss: LossConfig,
    pub lost_cycles: u64,
    pub skipped_cycles: u64,
    /// When the safe state was commanded (null: never).
    pub safe_state_at_s: Option<f64>,
}

impl<'a> LossRow<'a> {
    fn new(r: &'a JobResult) -> Self {
        Self {
            summary: &r.summary,
            loss: r.job.loss.unwrap_or_default(),
            lost_cycles: r.outcome.lost_cycles,
            skipped_cycles: r.outcome.skipped_cycles,
            safe_state_at_s: r.outcome.safe_state_at_s,
        }
    }
}

/// The loss-free run of the same case, controller, rate and delay in `results`, if any.
fn loss_free<'a>(results: &'a [JobResult], r: &JobResult) -> Option<&'a JobResult> {
    results.iter().find(|o| {
        o.job
            .loss
            .is_some_and(|l| l.loss_pct == 0.0 && l.burst_cycles == 0 && l.skip_pct == 0.0)
            && o.job.cfg.case == r.job.cfg.case
            && o.job.cfg.controller == r.job.cfg.controller
            && o.job.cfg.rate_hz.to_bits() == r.job.cfg.rate_hz.to_bits()
            && o.job.cfg.delay_periods.to_bits() == r.job.cfg.delay_periods.to_bits()
    })
}

/// A cell of the loss study: the max error %, its ratio to the loss-free run where there is
/// one, or why the run is not stable.
fn loss_cell(results: &[JobResult], r: &JobResult) -> String {
    let s = &r.summary;
    if let Some(t) = r.outcome.safe_state_at_s {
        return format!("**SAFE** at {t:.3} s");
    }
    if !s.stable {
        return format!("**UNSTABLE** ({})", pct(Some(s.max_err_pct)));
    }
    let mut t = pct(Some(s.max_err_pct));
    if let Some(free) = loss_free(results, r).filter(|f| f.summary.stable) {
        if !std::ptr::eq(free, r) && free.summary.max_err_pct > 0.0 {
            t.push_str(&format!(
                " (x{:.2})",
                s.max_err_pct / free.summary.max_err_pct
            ));
        }
    }
    t
}

fn print_loss_table(out: &mut impl Write, results: &[JobResult]) -> std::io::Result<()> {
    writeln!(
        out,
        "{:>4} {:>7} {:>7} {:>5} {:>6} {:>5} {:>5} | {:>9} {:>9} {:>6} {:>7} | result",
        "case",
        "ctrl",
        "rate",
        "delay",
        "loss%",
        "burst",
        "skip%",
        "max_err%",
        "rms_err%",
        "lost",
        "skipped",
    )?;
    for r in results {
        let s = &r.summary;
        let l = r.job.loss.unwrap_or_default();
        writeln!(
            out,
            "{:>4} {:>7} {:>7} {:>5} {:>6} {:>5} {:>5} | {:>9} {:>9} {:>6} {:>7} | {}",
            s.case,
            s.controller,
            s.rate_hz,
            s.delay_periods,
            l.loss_pct,
            l.burst_cycles,
            l.skip_pct,
            pct(Some(s.max_err_pct)),
            pct(Some(s.rms_err_pct)),
            r.outcome.lost_cycles,
            r.outcome.skipped_cycles,
            loss_cell(results, r),
        )?;
    }
    Ok(())
}

/// One row per (rate, delay, case, loss setting), one column per controller.
fn print_loss_markdown(out: &mut impl Write, results: &[JobResult]) -> std::io::Result<()> {
    let mut controllers: Vec<&str> = Vec::new();
    for r in results {
        if !controllers.contains(&r.summary.controller.as_str()) {
            controllers.push(&r.summary.controller);
        }
    }
    write!(
        out,
        "| rate (Hz) | delay | case | loss % | burst | skip % |"
    )?;
    for c in &controllers {
        write!(out, " {c} |")?;
    }
    writeln!(out)?;
    write!(out, "|---:|---:|---:|---:|---:|---:|")?;
    for _ in &controllers {
        write!(out, "---|")?;
    }
    writeln!(out)?;
    let key = |r: &JobResult| {
        let l = r.job.loss.unwrap_or_default();
        (
            r.job.cfg.rate_hz.to_bits(),
            r.job.cfg.delay_periods.to_bits(),
            r.job.cfg.case.number(),
            l.loss_pct.to_bits(),
            l.burst_cycles,
            l.skip_pct.to_bits(),
        )
    };
    let mut rows = Vec::new();
    for r in results {
        if !rows.contains(&key(r)) {
            rows.push(key(r));
        }
    }
    for row in rows {
        let (rate, delay, case, loss, burst, skip) = row;
        write!(
            out,
            "| {} | {} | {case} | {} | {burst} | {} |",
            f64::from_bits(rate),
            f64::from_bits(delay),
            f64::from_bits(loss),
            f64::from_bits(skip)
        )?;
        for c in &controllers {
            let cell = results
                .iter()
                .find(|r| key(r) == row && r.summary.controller == *c)
                .map_or_else(String::new, |r| loss_cell(results, r));
            write!(out, " {cell} |")?;
        }
        writeln!(out)?;
    }
    let (bursts_per_s, max_misses, seed) = results
        .first()
        .and_then(|r| r.job.loss)
        .map_or((0.0, 0, 0), |l| (l.bursts_per_s, l.max_misses, l.seed));
    writeln!(
        out,
        "\nCells: max tracking error % (x its loss-free value); bursts {bursts_per_s} per second; \
         safe state after {max_misses} misses in a row; seed {seed}."
    )?;
    Ok(())
}
