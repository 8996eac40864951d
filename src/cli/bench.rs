//! `avs bench`: the seeded Monte-Carlo study, and `avs bench merge` of its shards.
//!
//! A whole study writes `trials.json` (every trial and outcome), `report.md`,
//! `report.json` and `report.png` into `--out`. A shard (`--shard I/N`) writes only its
//! `trials.json`; `avs bench merge DIR...` reads the shards' and writes the whole report.
//! While it runs, each finished trial is appended to `trials.jsonl` in `--out`
//! ([`avs::study::journal`]); `--resume` runs only the trials that journal does not hold.

use super::choice::{parse_anti_aliasing, parse_controller};
use anyhow::{bail, Context};
use avs::closed_loop::Measure;
use avs::output::write_text;
use avs::study::{self, Journal, Report, Shard, ShardResults, StudyParams, JOURNAL_FILE};
use avs_core::control::ControllerKind;
use avs_sim::AntiAliasing;
use std::path::{Path, PathBuf};

/// Arguments of `avs bench`.
#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct BenchArgs {
    /// `merge`, or nothing to run a study.
    #[command(subcommand)]
    pub merge: Option<BenchCommand>,
    /// The study.
    #[command(flatten)]
    pub run: RunArgs,
}

/// `avs bench` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum BenchCommand {
    /// Combine the shards of one study (their output folders) into its report.
    Merge(MergeArgs),
}

/// Arguments of a study.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Number of trials.
    #[arg(long, default_value_t = 200)]
    pub trials: usize,
    /// Comma-separated controllers (default: all).
    #[arg(long, value_delimiter = ',', value_parser = parse_controller)]
    pub controllers: Vec<ControllerKind>,
    /// `ideal` (the oracle's signals) or `pixels` (rendered frames through the pipeline).
    #[arg(long, default_value = "ideal", value_parser = super::choice::parse_measure)]
    pub measure: Measure,
    /// The study's seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Length of each run, s (default 60 on ideal measurement, 20 on pixels).
    #[arg(long)]
    pub duration: Option<f64>,
    /// How rendered frames are anti-aliased: `samples` (16 per edge pixel) or `exact-area`
    /// (each pixel's exact mean albedo where it sees one surface).
    #[arg(long, default_value = "samples", value_parser = parse_anti_aliasing)]
    pub anti_aliasing: AntiAliasing,
    /// Run only slice I of N of the trials (writes `trials.json` for `avs bench merge`).
    #[arg(long, value_parser = Shard::parse)]
    pub shard: Option<Shard>,
    /// Output folder.
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
    /// Go on with the study journaled in `--out` (`trials.jsonl`): run only the trials it
    /// does not hold yet. The same study and shard are required; with no journal there,
    /// the study starts.
    #[arg(long)]
    pub resume: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Arguments of `avs bench merge`.
#[derive(Debug, clap::Args)]
pub struct MergeArgs {
    /// The shards' output folders (each with its `trials.json`).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Output folder of the merged report.
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
}

/// The longest run `--duration` accepts, s.
const MAX_DURATION_S: f64 = 3600.0;
/// Without a terminal, progress is this many lines over a study.
const PROGRESS_LINES: usize = 10;
/// The progress bar's look.
const PROGRESS_TEMPLATE: &str = "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} runs  eta {eta}";

/// Run `avs bench`.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    match &args.merge {
        Some(BenchCommand::Merge(m)) => merge(m),
        None => run_study(&args.run),
    }
}

fn run_study(args: &RunArgs) -> anyhow::Result<()> {
    let duration_s = args.duration.unwrap_or(StudyParams::default_duration(args.measure));
    if !(duration_s > 0.0 && duration_s <= MAX_DURATION_S) {
        bail!("--duration {duration_s}: must be in (0, {MAX_DURATION_S}] seconds");
    }
    let params = StudyParams {
        trials: args.trials,
        controllers: if args.controllers.is_empty() {
            ControllerKind::ALL.to_vec()
        } else {
            args.controllers.clone()
        },
        measure: args.measure,
        seed: args.seed,
        duration_s,
        anti_aliasing: args.anti_aliasing,
    };
    let shard = args.shard.unwrap_or(Shard::WHOLE);
    create_dir(&args.out)?;
    let journal_path = args.out.join(JOURNAL_FILE);
    let (journal, done) = if args.resume {
        Journal::resume(&journal_path, &params, shard)?
    } else {
        (Journal::create(&journal_path, &params, shard)?, Vec::new())
    };
    let runs = (shard.range(params.trials).len() - done.len()) * params.controllers.len();
    let bar = if args.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::with_draw_target(Some(runs as u64), indicatif::ProgressDrawTarget::stderr())
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(PROGRESS_TEMPLATE)
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    eprintln!(
        "avs bench: {} (trials {:?} of {}, {} runs on {} threads)",
        params.command(),
        shard.range(params.trials),
        params.trials,
        runs,
        rayon::current_num_threads()
    );
    if args.resume {
        eprintln!(
            "resuming {}: {} of {} trials already there",
            journal_path.display(),
            done.len(),
            shard.range(params.trials).len()
        );
    }
    // Without a terminal (a batch job's log) the bar is not drawn: a line per tenth instead.
    use std::io::IsTerminal;
    let log_lines = !args.quiet && !std::io::stderr().is_terminal();
    let counted = std::sync::atomic::AtomicUsize::new(0);
    let started = std::time::Instant::now();
    let progress = || {
        bar.inc(1);
        let k = counted.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        let step = |k: usize| k * PROGRESS_LINES / runs.max(1);
        if log_lines && (step(k) != step(k - 1) || k == runs) {
            eprintln!("{k}/{runs} runs, {:.0} s", started.elapsed().as_secs_f64());
        }
    };
    let results = study::run_resumed(&params, shard, done, &progress, &|t| journal.append(t))?;
    bar.finish_and_clear();
    write_results(&args.out, &results)?;
    if shard == Shard::WHOLE {
        write_report(&args.out, &results)
    } else {
        eprintln!(
            "shard {}/{} written to {}; combine the shards with `avs bench merge DIR...`",
            shard.index,
            shard.count,
            args.out.join("trials.json").display()
        );
        Ok(())
    }
}

fn merge(args: &MergeArgs) -> anyhow::Result<()> {
    let mut parts = Vec::new();
    for dir in &args.dirs {
        let path = dir.join("trials.json");
        let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
        let part: ShardResults =
            serde_json::from_str(&text).with_context(|| format!("{}: not a study's trials.json", path.display()))?;
        parts.push(part);
    }
    let results = study::merge(parts)?;
    create_dir(&args.out)?;
    write_results(&args.out, &results)?;
    write_report(&args.out, &results)
}

fn create_dir(dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create the output folder {}", dir.display()))
}

fn write_results(dir: &Path, results: &ShardResults) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(results).context("trials.json")?;
    write_text(&dir.join("trials.json"), &text)
}

fn write_report(dir: &Path, results: &ShardResults) -> anyhow::Result<()> {
    let report = Report::new(results);
    write_text(&dir.join("report.md"), &report.markdown())?;
    let json = serde_json::to_string_pretty(&report).context("report.json")?;
    write_text(&dir.join("report.json"), &json)?;
    study::plots::write(&dir.join("report.png"), &report)?;
    println!("{}", report.results_markdown());
    eprintln!(
        "report: {}, {}, {} (trials: {})",
        dir.join("report.md").display(),
        dir.join("report.json").display(),
        dir.join("report.png").display(),
        dir.join("trials.json").display()
    );
    Ok(())
}
