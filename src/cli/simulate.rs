//! `avs simulate`: the closed loop of a scenario, with `log.csv` and `summary.json`.

use anyhow::Context;
use avs::closed_loop::{self, FrameRecord, Measure, RunSpec, Summary, LOG_HEADER};
use avs::control::ControllerKind;
use avs::scenario::Scenario;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Arguments of `avs simulate`.
#[derive(Debug, clap::Args)]
pub struct SimulateArgs {
    /// Built-in scenario name or TOML file.
    #[arg(long, default_value = "default")]
    pub scenario: String,
    /// `adaptive`, `adaptive-frozen`, `ibvs` or `2.5d`.
    #[arg(long, default_value = "adaptive", value_parser = parse_controller)]
    pub controller: ControllerKind,
    /// `pixels` (rendered frames through the pipeline) or `ideal` (the oracle's signals).
    #[arg(long, default_value = "pixels", value_parser = parse_measure)]
    pub measure: Measure,
    /// Output folder (default `out/simulate/<scenario>/`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Override the scenario's seed.
    #[arg(long)]
    pub seed: Option<u64>,
}

fn parse_controller(s: &str) -> Result<ControllerKind, String> {
    ControllerKind::parse(s).ok_or_else(|| {
        let names: Vec<&str> = ControllerKind::ALL.iter().map(|k| k.name()).collect();
        format!("unknown controller '{s}' (one of: {})", names.join(", "))
    })
}

fn parse_measure(s: &str) -> Result<Measure, String> {
    match s {
        "ideal" => Ok(Measure::Ideal),
        "pixels" => Ok(Measure::Pixels),
        _ => Err(format!("unknown measure '{s}' (ideal or pixels)")),
    }
}

/// Write `text` to `path` atomically (a temporary file, then a rename).
pub fn write_atomic(path: &Path, text: &str) -> anyhow::Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// Run `avs simulate`.
pub fn run(args: &SimulateArgs) -> anyhow::Result<()> {
    let mut scenario = Scenario::load(&args.scenario)?;
    if let Some(seed) = args.seed {
        scenario.seed = seed;
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out/simulate").join(&scenario.name));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let log_path = out.join("log.csv");
    let file = std::fs::File::create(&log_path).with_context(|| format!("cannot write {}", log_path.display()))?;
    let mut log = std::io::BufWriter::new(file);
    writeln!(log, "{LOG_HEADER}").with_context(|| format!("cannot write {}", log_path.display()))?;
    let spec = RunSpec::new(scenario, args.controller, args.measure);
    let started = std::time::Instant::now();
    let mut observer = |r: &FrameRecord| -> Result<(), String> {
        writeln!(log, "{}", r.csv_row())
            .and_then(|_| log.flush())
            .map_err(|e| format!("cannot write {}: {e}", log_path.display()))
    };
    let summary = closed_loop::run(&spec, &mut observer)?;
    let summary_path = out.join("summary.json");
    write_atomic(&summary_path, &(serde_json::to_string_pretty(&summary)? + "\n"))?;
    // stdout may be a closed pipe (`| head`): the outputs are written, so say it if we can.
    let mut stdout = std::io::stdout().lock();
    let _ = print_summary(&mut stdout, &summary, started.elapsed().as_secs_f64())
        .and_then(|_| writeln!(stdout, "wrote {} and {}", log_path.display(), summary_path.display()));
    Ok(())
}

fn print_summary(out: &mut impl Write, s: &Summary, seconds: f64) -> std::io::Result<()> {
    let verdict = match s.frames_to_converge {
        Some(k) => format!("converged at frame {k} ({:.2} s)", k as f64 / s.fps),
        None => "did NOT converge".to_string(),
    };
    writeln!(
        out,
        "{} / {} / {}: {verdict}; {} frames in {seconds:.1} s",
        s.scenario,
        s.controller,
        s.measure.name(),
        s.frames
    )?;
    writeln!(
        out,
        "final: points {:.3e} px, rotation {:.3e} deg, translation {:.3e} m; max speed {:.3} m/s, max rate {:.1} deg/s; \
         held frames {}; points outside the image {:.1} px at most",
        s.final_pixel_error_px,
        s.final_rotation_error_deg,
        s.final_translation_error_m,
        s.max_speed_m_s,
        s.max_rate_deg_s,
        s.lost_frames,
        s.max_outside_px
    )
}
