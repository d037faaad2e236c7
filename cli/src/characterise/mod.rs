//! `spoolbench characterise`: the data-sheet tests (step response, frequency response,
//! hysteresis, threshold) of whichever controller closes the loop, offline through the
//! simulation (in parallel) or on the HIL bench with `--bench`, printed as a table, one JSON
//! array or a Markdown table, with the Bode plot, step responses and hysteresis loop as SVG and
//! in one HTML report (`--plots DIR`).

pub mod bench;
pub mod format;
pub mod plots;

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::str::FromStr;

use anyhow::{bail, Context};
use controllers::ControllerKind;
use sim::characterise::{
    offline_loop, plan_jobs, FrequencyMethod, Job, Test, TestResult, TestSpec,
};
use sim::SimConfig;
use valve_model::Disturbance;

/// Arguments of `spoolbench characterise`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The test(s): step, frequency-response, hysteresis, threshold; a comma-separated list is
    /// accepted.
    #[arg(long, value_delimiter = ',', required = true)]
    pub test: Vec<String>,
    /// Controller(s): C1, C2, C3, C1-pred, C1-qs or all; a comma-separated list is accepted.
    #[arg(long, value_delimiter = ',', default_value = "C1-qs")]
    pub controller: Vec<String>,
    /// Control rate(s), Hz.
    #[arg(long, value_delimiter = ',', default_value = "1000")]
    pub rate: Vec<f64>,
    /// Actuation delay(s), in control periods within [0, 1].
    #[arg(long, value_delimiter = ',', default_value = "1")]
    pub delay: Vec<f64>,
    /// Amplitude(s), % of the valve's stroke (6 mm), one run each; for the threshold the
    /// reversal amplitudes of its one run [default: 5,25,90 for steps and frequency responses;
    /// 90 for hysteresis; 0.002 growing by 1.6 to 0.9 for the threshold].
    #[arg(long = "amplitude-pct", value_delimiter = ',')]
    pub amplitude_pct: Vec<f64>,
    /// Centre of every stimulus, % of the stroke (reached by a slow move before the test).
    #[arg(
        long = "offset-pct",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    pub offset_pct: f64,
    /// The frequency response's frequencies, Hz [default: 1 Hz to a tenth of the rate or
    /// 1000 Hz, 5 per decade]; at most a fifth of the Nyquist frequency.
    #[arg(long, value_delimiter = ',')]
    pub frequencies: Vec<f64>,
    /// How the frequency response is measured: sine dwells or one chirp.
    #[arg(long, value_enum, default_value_t = Method::Dwell)]
    pub method: Method,
    /// Keep the paper's disturbance d2 in the plant (default: none, as on a test stand).
    #[arg(long)]
    pub with_disturbance: bool,
    /// Run on the HIL bench: alone, a private UDP-on-loopback bench with an emulator (as
    /// `spoolbench run` starts one); with a bench configuration (TOML), that bench.
    #[arg(long, num_args = 0..=1, value_name = "TOML")]
    pub bench: Option<Option<PathBuf>>,
    /// Where a private bench writes its run logs.
    #[arg(long, default_value = "runs")]
    pub log_dir: PathBuf,
    /// On the bench: run even if the planned bus load exceeds 50 % of a real bus.
    #[arg(long)]
    pub force: bool,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Table)]
    pub format: Format,
    /// Write the figures (SVG) and the HTML report (`report.html`) into this directory.
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// Worker threads for the offline runs [default: the number of cores].
    #[arg(long)]
    pub jobs: Option<usize>,
}

/// `--method`.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    Dwell,
    Chirp,
}

/// `--format`.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// One line per run with its figures, the reason for each missing one.
    Table,
    /// One JSON array: per run, what ran and the analysis's figures under their stable keys.
    Json,
    /// One Markdown table: a row per controller, rate, delay and amplitude, a column per figure.
    Markdown,
}

/// Every value of a comma list, `all` expanding to every controller.
fn controllers_of(words: &[String]) -> anyhow::Result<Vec<ControllerKind>> {
    let mut out = Vec::new();
    for w in words {
        let found: Vec<ControllerKind> = if w.trim().eq_ignore_ascii_case("all") {
            ControllerKind::ALL.to_vec()
        } else {
            vec![ControllerKind::from_str(w.trim())
                .map_err(|e| anyhow::anyhow!("--controller {w}: {e}"))?]
        };
        for k in found {
            if !out.contains(&k) {
                out.push(k);
            }
        }
    }
    Ok(out)
}

/// The loops of the grid: controllers outermost, then rates, then delays.
pub fn loops(
    controllers: &[ControllerKind],
    rates: &[f64],
    delays: &[f64],
    with_disturbance: bool,
) -> anyhow::Result<Vec<SimConfig>> {
    let mut out = Vec::new();
    for &c in controllers {
        for &rate in rates {
            for &delay in delays {
                let cfg = SimConfig {
                    disturbance: if with_disturbance {
                        Disturbance::PAPER
                    } else {
                        Disturbance::NONE
                    },
                    ..offline_loop(c, rate, delay)
                };
                cfg.validate()
                    .with_context(|| format!("{c} at {rate} Hz, delay {delay}"))?;
                out.push(cfg);
            }
        }
    }
    Ok(out)
}

/// The test specs the arguments ask for.
fn specs(args: &Args) -> anyhow::Result<Vec<TestSpec>> {
    let mut out: Vec<TestSpec> = Vec::new();
    for w in &args.test {
        let test = Test::from_str(w).map_err(|e| anyhow::anyhow!("--test: {e}"))?;
        if out.iter().any(|s| s.test == test) {
            continue;
        }
        out.push(TestSpec {
            amplitudes_pct: if args.amplitude_pct.is_empty() {
                test.default_amplitudes_pct()
            } else {
                args.amplitude_pct.clone()
            },
            offset_pct: args.offset_pct,
            frequencies_hz: (!args.frequencies.is_empty()).then(|| args.frequencies.clone()),
            method: match args.method {
                Method::Dwell => FrequencyMethod::Dwell,
                Method::Chirp => FrequencyMethod::Chirp,
            },
            ..TestSpec::new(test)
        });
    }
    if out.is_empty() {
        bail!("--test: nothing to run");
    }
    Ok(out)
}

/// The jobs of the arguments, every stimulus checked.
pub fn jobs_of(args: &Args) -> anyhow::Result<Vec<Job>> {
    let loops = loops(
        &controllers_of(&args.controller)?,
        &args.rate,
        &args.delay,
        args.with_disturbance,
    )?;
    Ok(plan_jobs(&loops, &specs(args)?)?)
}

/// Runs the jobs offline on `threads` workers; the first error stops the command.
pub fn run_offline(jobs: &[Job], threads: usize) -> anyhow::Result<Vec<TestResult>> {
    sim::characterise::run_jobs(jobs, threads)
        .into_iter()
        .zip(jobs)
        .map(|(r, j)| {
            r.with_context(|| {
                format!(
                    "{} {} at {} Hz, delay {}",
                    j.test.flag_name(),
                    j.base.controller,
                    j.base.rate_hz,
                    j.base.delay_periods
                )
            })
        })
        .collect()
}

/// Writes the figures and `report.html` into `dir`; returns the files.
pub fn write_plots(dir: &std::path::Path, results: &[TestResult]) -> anyhow::Result<Vec<PathBuf>> {
    let figures = plots::figures(results)?;
    let mut written = plots::write_svgs(dir, &figures)?;
    let html = crate::report_html::characterise::render(results, &figures);
    let path = dir.join("report.html");
    std::fs::write(&path, html).with_context(|| format!("writing {}", path.display()))?;
    written.push(path);
    Ok(written)
}

/// Runs `spoolbench characterise`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let jobs = jobs_of(&args)?;
    let results = match &args.bench {
        None => {
            let threads = args.jobs.unwrap_or_else(sim::parallel::default_threads);
            eprintln!(
                "spoolbench characterise: {} runs offline on {threads} threads",
                jobs.len()
            );
            run_offline(&jobs, threads)?
        }
        Some(config) => {
            let target = bench::BenchTarget {
                config: config.clone(),
                force: args.force,
                with_disturbance: args.with_disturbance,
                ..bench::BenchTarget::private(args.log_dir.clone(), "char-")
            };
            eprintln!(
                "spoolbench characterise: {} runs on the bench ({})",
                jobs.len(),
                config
                    .as_ref()
                    .map_or("a private loopback bench".to_owned(), |p| p
                        .display()
                        .to_string())
            );
            bench::run_jobs(&jobs, &target)?
        }
    };
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    match args.format {
        Format::Json => {
            serde_json::to_writer_pretty(&mut out, &results)?;
            writeln!(out)?;
        }
        Format::Table => out.write_all(format::table(&results).as_bytes())?,
        Format::Markdown => out.write_all(format::markdown(&results).as_bytes())?,
    }
    if let Some(dir) = &args.plots {
        let written = write_plots(dir, &results)?;
        eprintln!(
            "spoolbench characterise: wrote {} files into {} (report.html)",
            written.len(),
            dir.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}
