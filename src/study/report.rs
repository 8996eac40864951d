//! The study's report: per controller, how often it converged, how fast, how close, how
//! often the target left the image, how straight the path was, and why it failed when it
//! did; converged fractions by initial rotation and by calibration error.
//!
//! Everything but [`Report::timing`] is a function of the study's parameters and the
//! trials' outcomes in index order, so one seed gives one report, however it was sharded.

use super::{Failure, Outcome, ShardResults, StudyParams};
use avs_core::control::ControllerKind;
use avs_core::stats::percentile;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// Upper edges of the initial-rotation bins, degrees.
const ROTATION_BINS: [f64; 5] = [30.0, 60.0, 90.0, 120.0, 150.0];
/// Upper edges of the calibration-error bins (`|A^-1 A_hat - I|_2`).
const CALIBRATION_BINS: [f64; 5] = [0.1, 0.25, 0.5, 1.0, f64::INFINITY];

/// One controller's line of the results table.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Row {
    /// The controller.
    pub controller: ControllerKind,
    /// Trials run.
    pub trials: usize,
    /// Trials converged.
    pub converged: usize,
    /// `converged / trials`.
    pub converged_fraction: f64,
    /// Frames to converge, median over the converged trials.
    pub frames_median: Option<f64>,
    /// Frames to converge, 95th percentile over the converged trials.
    pub frames_p95: Option<f64>,
    /// Final point error, px: median and worst over the converged trials.
    pub final_pixel_px: (Option<f64>, Option<f64>),
    /// Final rotation error, degrees: median and worst over the converged trials.
    pub final_rotation_deg: (Option<f64>, Option<f64>),
    /// Final translation error, mm: median and worst over the converged trials.
    pub final_translation_mm: (Option<f64>, Option<f64>),
    /// Trials in which a target point left the image at some time.
    pub target_left_image: usize,
    /// Path length over the straight line, median over the converged trials.
    pub path_ratio_median: Option<f64>,
    /// Failed trials by cause.
    pub failures: BTreeMap<Failure, usize>,
    /// The failed trials' indices.
    pub failed_trials: Vec<usize>,
}

/// Converged counts in one bin of a trial property.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Bin {
    /// `[low, high)` of the bin.
    pub range: (f64, f64),
    /// Trials in the bin.
    pub trials: usize,
    /// Converged trials per controller, in the study's order.
    pub converged: Vec<usize>,
}

/// Measured time per frame of one controller's runs (chain and controller, no renderer).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Timing {
    /// The controller.
    pub controller: ControllerKind,
    /// Mean over the runs' mean times, microseconds.
    pub mean_us: Option<f64>,
    /// Largest run mean, microseconds.
    pub worst_run_us: Option<f64>,
    /// Median over the runs of each run's median frame, microseconds.
    pub p50_us: Option<f64>,
    /// Median over the runs of each run's 99th percentile frame, microseconds.
    pub p99_us: Option<f64>,
    /// The slowest frame of any run, microseconds.
    pub worst_frame_us: Option<f64>,
}

/// The report.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Report {
    /// The study.
    pub study: StudyParams,
    /// The command that reproduces it.
    pub command: String,
    /// One per controller.
    pub results: Vec<Row>,
    /// Converged counts by initial rotation (degrees).
    pub by_rotation: Vec<Bin>,
    /// Converged counts by calibration error.
    pub by_calibration: Vec<Bin>,
    /// Measured, machine-dependent: not part of the seeded results.
    pub timing: Vec<Timing>,
}

use avs_core::stats::median;

fn worst(values: &[f64]) -> Option<f64> {
    values.iter().copied().reduce(f64::max)
}

fn bins(results: &ShardResults, edges: &[f64], value: impl Fn(&super::Trial) -> f64) -> Vec<Bin> {
    let n = results.study.controllers.len();
    let mut out: Vec<Bin> = edges
        .iter()
        .enumerate()
        .map(|(k, &hi)| Bin {
            range: (if k == 0 { 0.0 } else { edges[k - 1] }, hi),
            trials: 0,
            converged: vec![0; n],
        })
        .collect();
    for t in &results.trials {
        let x = value(&t.trial);
        let k = edges.iter().position(|&hi| x < hi).unwrap_or(edges.len() - 1);
        out[k].trials += 1;
        for (c, o) in t.outcomes.iter().enumerate() {
            out[k].converged[c] += o.converged as usize;
        }
    }
    out
}

impl Report {
    /// The report of a whole study (or of one shard's trials).
    pub fn new(results: &ShardResults) -> Report {
        let study = &results.study;
        let mut rows = Vec::new();
        let mut timing = Vec::new();
        for (c, &controller) in study.controllers.iter().enumerate() {
            let outcomes: Vec<&super::Outcome> = results.trials.iter().map(|t| &t.outcomes[c]).collect();
            let converged: Vec<&&super::Outcome> = outcomes.iter().filter(|o| o.converged).collect();
            let of = |f: &dyn Fn(&super::Outcome) -> Option<f64>| -> Vec<f64> {
                converged.iter().filter_map(|o| f(o)).collect()
            };
            let frames = of(&|o| o.frames_to_converge.map(|k| k as f64));
            let pixel = of(&|o| o.final_pixel_error_px);
            let rotation = of(&|o| o.final_rotation_error_deg);
            let translation = of(&|o| o.final_translation_error_m.map(|m| m * 1e3));
            let mut failures = BTreeMap::new();
            let mut failed_trials = Vec::new();
            for (t, o) in results.trials.iter().zip(&outcomes) {
                if let Some(f) = o.failure {
                    *failures.entry(f).or_insert(0) += 1;
                    failed_trials.push(t.trial.index);
                }
            }
            let n = outcomes.len();
            rows.push(Row {
                controller,
                trials: n,
                converged: converged.len(),
                converged_fraction: if n == 0 { 0.0 } else { converged.len() as f64 / n as f64 },
                frames_median: median(&frames),
                frames_p95: percentile(&frames, 0.95),
                final_pixel_px: (median(&pixel), worst(&pixel)),
                final_rotation_deg: (median(&rotation), worst(&rotation)),
                final_translation_mm: (median(&translation), worst(&translation)),
                target_left_image: outcomes.iter().filter(|o| o.target_left_image).count(),
                path_ratio_median: median(&of(&|o| o.path_ratio)),
                failures,
                failed_trials,
            });
            let us = |f: fn(&Outcome) -> Option<f64>| -> Vec<f64> {
                outcomes.iter().filter_map(|o| f(o).map(|ms| ms * 1e3)).collect()
            };
            let means = us(|o| o.frame_ms);
            timing.push(Timing {
                controller,
                mean_us: (!means.is_empty()).then(|| means.iter().sum::<f64>() / means.len() as f64),
                worst_run_us: worst(&means),
                p50_us: median(&us(|o| o.frame_ms_p50)),
                p99_us: median(&us(|o| o.frame_ms_p99)),
                worst_frame_us: worst(&us(|o| o.frame_ms_max)),
            });
        }
        Report {
            study: study.clone(),
            command: study.command(),
            results: rows,
            by_rotation: bins(results, &ROTATION_BINS, |t| t.initial_rotation_deg),
            by_calibration: bins(results, &CALIBRATION_BINS, |t| t.calibration_error),
            timing,
        }
    }

    /// The Markdown report: the seeded results, then the measured timing under
    /// [`TIMING_HEADING`].
    pub fn markdown(&self) -> String {
        let mut md = self.results_markdown();
        md.push_str(&self.timing_markdown());
        md
    }

    /// The seeded results as Markdown: what was run, the results table, the failures by
    /// cause, and the converged fractions by bin.
    pub fn results_markdown(&self) -> String {
        let mut md = String::new();
        self.method_markdown(&mut md);
        self.results_table(&mut md);
        self.failures_table(&mut md);
        let controllers = &self.study.controllers;
        bin_table(
            &mut md,
            "initial rotation",
            "rotation, deg",
            controllers,
            &self.by_rotation,
        );
        bin_table(
            &mut md,
            "calibration error of the baselines' A_hat",
            "|A^-1 A_hat - I|",
            controllers,
            &self.by_calibration,
        );
        md
    }

    /// The title, the command that reproduces the study and what a trial is.
    fn method_markdown(&self, md: &mut String) {
        let s = &self.study;
        let _ = writeln!(
            md,
            "# avs bench: {} trials, {} measurement, seed {}\n",
            s.trials,
            s.measure.name(),
            s.seed
        );
        let _ = writeln!(md, "Reproduce: `{}`\n", self.command);
        let _ = writeln!(
            md,
            "Each trial draws a true camera (focal 300-1500 px, aspect 0.8-1.25, principal point in the \
             central half, skew up to 5% of a1, 640x480), a world (alcove or floor), a target (disks or \
             AprilTag), a start (up to 0.6 m and 150 degrees away, target in view{}), and a sensor; every \
             controller runs the same trials for {} s at 30 frames/s. `converged`: from some frame to the end, \
             every true error meets the criteria of `avs simulate --measure {}` (see the README).\n",
            if s.measure == crate::closed_loop::Measure::Pixels {
                ", the whole plate hidden by nothing, every line family in view"
            } else {
                ""
            },
            s.duration_s,
            s.measure.name()
        );
    }

    /// One line per controller: converged, how fast, how close, how straight.
    fn results_table(&self, md: &mut String) {
        md.push_str(
            "| controller | converged | frames to converge, median / p95 | final point error px, median / worst | \
             final rotation deg, median / worst | final translation mm, median / worst | target left image | \
             path / straight line, median |\n|---|---|---|---|---|---|---|---|\n",
        );
        for r in &self.results {
            let _ = writeln!(
                md,
                "| {} | {} of {} ({:.1}%) | {} / {} | {} | {} | {} | {} | {} |",
                r.controller.name(),
                r.converged,
                r.trials,
                100.0 * r.converged_fraction,
                num(r.frames_median, 0),
                num(r.frames_p95, 0),
                pair(r.final_pixel_px, 4),
                pair(r.final_rotation_deg, 4),
                pair(r.final_translation_mm, 3),
                r.target_left_image,
                num(r.path_ratio_median, 2),
            );
        }
    }

    /// One line per controller: its failed trials by cause, and the first of them.
    fn failures_table(&self, md: &mut String) {
        md.push_str("\n## Failures by cause\n\n| controller |");
        for f in Failure::ALL {
            let _ = write!(md, " {} |", f.name());
        }
        md.push_str(" failed trials |\n|---|");
        md.push_str(&"---|".repeat(Failure::ALL.len() + 1));
        md.push('\n');
        for r in &self.results {
            let _ = write!(md, "| {} |", r.controller.name());
            for f in Failure::ALL {
                let _ = write!(md, " {} |", r.failures.get(&f).copied().unwrap_or(0));
            }
            let shown: Vec<String> = r
                .failed_trials
                .iter()
                .take(FAILED_TRIALS_SHOWN)
                .map(|i| i.to_string())
                .collect();
            let more = if r.failed_trials.len() > FAILED_TRIALS_SHOWN {
                ", ..."
            } else {
                ""
            };
            let _ = writeln!(md, " {}{more} |", shown.join(", "));
        }
    }

    /// The measured timing as Markdown.
    fn timing_markdown(&self) -> String {
        let mut md = format!(
            "\n{TIMING_HEADING}\n\nMean time per frame of the measurement chain and the controller (renderer \
             excluded), measured while the study ran on every core of this machine; per frame, the median \
             and 99th percentile are the median over the runs of each run's, the worst frame is the slowest \
             of all.\n\n| controller | mean µs | worst run mean µs | median frame µs | p99 frame µs | worst \
             frame µs |\n|---|---|---|---|---|---|\n"
        );
        for t in &self.timing {
            let f = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.1}"));
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} |",
                t.controller.name(),
                f(t.mean_us),
                f(t.worst_run_us),
                f(t.p50_us),
                f(t.p99_us),
                f(t.worst_frame_us)
            );
        }
        md
    }
}

/// How many failed trials a controller's line lists.
const FAILED_TRIALS_SHOWN: usize = 20;

/// `x` with `digits` decimals, or two significant digits where those would show zero
/// (`-` for none).
fn num(x: Option<f64>, digits: usize) -> String {
    x.map_or("-".to_string(), |v| {
        if v != 0.0 && v.abs() < 0.5 * 10f64.powi(-(digits as i32)) {
            format!("{v:.1e}")
        } else {
            format!("{v:.digits$}")
        }
    })
}

/// `median / worst`, each as [`num`].
fn pair(p: (Option<f64>, Option<f64>), digits: usize) -> String {
    format!("{} / {}", num(p.0, digits), num(p.1, digits))
}

/// The converged fraction of each controller per bin of a trial property.
fn bin_table(md: &mut String, title: &str, unit: &str, controllers: &[ControllerKind], bins: &[Bin]) {
    let _ = write!(md, "\n## Converged fraction by {title}\n\n| {unit} | trials |");
    for c in controllers {
        let _ = write!(md, " {} |", c.name());
    }
    md.push_str("\n|---|---|");
    md.push_str(&"---|".repeat(controllers.len()));
    md.push('\n');
    for b in bins {
        let hi = if b.range.1.is_finite() {
            format!("{}", b.range.1)
        } else {
            "inf".into()
        };
        let _ = write!(md, "| {}-{hi} | {} |", b.range.0, b.trials);
        for &k in &b.converged {
            if b.trials == 0 {
                md.push_str(" - |");
            } else {
                let _ = write!(md, " {:.0}% |", 100.0 * k as f64 / b.trials as f64);
            }
        }
        md.push('\n');
    }
}

/// The heading of the report's measured (machine-dependent) section.
pub const TIMING_HEADING: &str = "## Time per frame (measured, not seeded)";
