//! `avs bench`: a seeded Monte-Carlo study of the closed loop over random cameras, worlds
//! and starts, every listed controller on the same trials.
//!
//! ```text
//!  seed, index --> Trial::draw (camera, world, start, sensor) --> Scenario
//!      --> closed_loop::run, per controller --> Outcome (converged? else why)
//!  outcomes of every trial --> Report (Markdown table, JSON, plot)
//! ```
//!
//! Each trial is drawn from its own seed (SplitMix64 of the study's seed and the trial's
//! index), so a study can be cut into
//! shards ([`Shard`]) that run anywhere and merge into the report of a single run: the
//! report is a function of the study's parameters and the trials' outcomes in index order.
//! The only measured, machine-dependent figure is the time per frame, kept apart from
//! the seeded results ([`report::Report::timing`]).

pub(crate) mod draw;
pub mod journal;
mod outcome;
pub mod plots;
pub mod report;

pub use draw::Trial;
pub use journal::{Journal, JournalError, JOURNAL_FILE};
pub use outcome::{Failure, Outcome};
pub use report::Report;

use crate::closed_loop::{self, FrameRecord, Measure, RunSpec};
use avs_core::control::ControllerKind;
use avs_sim::scenario::ScenarioError;
use avs_sim::AntiAliasing;
use rayon::prelude::*;

/// What a study runs.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StudyParams {
    /// Number of trials.
    pub trials: usize,
    /// The controllers, each run on every trial.
    pub controllers: Vec<ControllerKind>,
    /// Ideal or pixel measurement.
    pub measure: Measure,
    /// The study's seed.
    pub seed: u64,
    /// Length of each run, s (30 frames/s).
    pub duration_s: f64,
    /// How the renderer anti-aliases the pixel study's frames (absent from the journals
    /// and reports of studies before it: `samples`).
    #[serde(default)]
    pub anti_aliasing: AntiAliasing,
}

/// Default run length on ideal measurement, s.
const IDEAL_DURATION_S: f64 = 60.0;
/// Default run length on pixels, s.
const PIXELS_DURATION_S: f64 = 20.0;

impl Default for StudyParams {
    fn default() -> Self {
        Self {
            trials: 200,
            controllers: ControllerKind::ALL.to_vec(),
            measure: Measure::Ideal,
            seed: 1,
            duration_s: Self::default_duration(Measure::Ideal),
            anti_aliasing: AntiAliasing::Samples,
        }
    }
}

impl StudyParams {
    /// Default run length: 60 s on ideal measurement (cheap; slow baselines get time),
    /// 20 s on pixels.
    pub fn default_duration(measure: Measure) -> f64 {
        match measure {
            Measure::Ideal => IDEAL_DURATION_S,
            Measure::Pixels => PIXELS_DURATION_S,
        }
    }

    /// The command that reproduces the study.
    pub fn command(&self) -> String {
        let names: Vec<&str> = self.controllers.iter().map(|c| c.name()).collect();
        let anti_aliasing = match self.anti_aliasing {
            AntiAliasing::Samples => "",
            AntiAliasing::ExactArea => " --anti-aliasing exact-area",
        };
        format!(
            "avs bench --trials {} --measure {} --seed {} --controllers {} --duration {}{anti_aliasing}",
            self.trials,
            self.measure.name(),
            self.seed,
            names.join(","),
            self.duration_s
        )
    }
}

/// Slice `index` (1-based) of `count` of a study's trials.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Shard {
    /// Which slice, `1..=count`.
    pub index: usize,
    /// Number of slices.
    pub count: usize,
}

impl Shard {
    /// The whole study.
    pub const WHOLE: Shard = Shard { index: 1, count: 1 };

    /// Parse `I/N`.
    pub fn parse(text: &str) -> Result<Shard, ShardError> {
        let bad = || ShardError(text.to_string());
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let (index, count) = (
            i.trim().parse::<usize>().map_err(|_| bad())?,
            n.trim().parse::<usize>().map_err(|_| bad())?,
        );
        if index == 0 || index > count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    /// The trial indices of this slice: a contiguous range, the slices of `count` covering
    /// `0..trials` once.
    pub fn range(&self, trials: usize) -> std::ops::Range<usize> {
        let at = |k: usize| k * trials / self.count;
        at(self.index - 1)..at(self.index)
    }
}

/// A `--shard` that is not `I/N` with `1 <= I <= N`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("shard '{0}': expected I/N with 1 <= I <= N, e.g. 2/8")]
pub struct ShardError(String);

/// What stops a study before it runs.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// The study lists no controller.
    #[error("no controller to run")]
    NoController,
    /// A trial could not be drawn.
    #[error(transparent)]
    Trial(#[from] ScenarioError),
    /// A finished trial could not be journaled (the study stopped; the journal holds
    /// every trial finished before).
    #[error(transparent)]
    Journal(#[from] JournalError),
}

/// Why shards do not merge into one study.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MergeError {
    /// No shard given.
    #[error("nothing to merge")]
    Nothing,
    /// Shards of two studies (their commands).
    #[error("shards of different studies: '{0}' and '{1}'")]
    DifferentStudies(String, String),
    /// A trial's outcomes are not one per controller of the study, in order.
    #[error("trial {trial}: outcomes of {found:?}, the study runs {expected:?}")]
    Outcomes {
        /// The trial's index.
        trial: usize,
        /// The controllers of its outcomes.
        found: Vec<ControllerKind>,
        /// The study's controllers.
        expected: Vec<ControllerKind>,
    },
    /// A trial index past the study's trials.
    #[error("trial {trial} is beyond the study's {trials} trials")]
    BeyondStudy {
        /// The trial's index.
        trial: usize,
        /// The study's trials.
        trials: usize,
    },
    /// A trial in two shards.
    #[error("trial {0} appears in more than one shard")]
    Duplicate(usize),
    /// Trials in no shard.
    #[error(
        "{} of {trials} trials missing (trials {}): is a shard left out?",
        missing.len(),
        first_of(missing)
    )]
    Missing {
        /// The missing trials' indices.
        missing: Vec<usize>,
        /// The study's trials.
        trials: usize,
    },
}

/// How many missing trials [`MergeError::Missing`] lists.
const MISSING_SHOWN: usize = 10;

/// The first [`MISSING_SHOWN`] of `indices`, then `...` if there are more.
fn first_of(indices: &[usize]) -> String {
    let shown: Vec<String> = indices.iter().take(MISSING_SHOWN).map(|i| i.to_string()).collect();
    let more = if indices.len() > MISSING_SHOWN { ", ..." } else { "" };
    format!("{}{more}", shown.join(", "))
}

/// A trial and every controller's outcome on it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrialResult {
    /// The draw.
    pub trial: Trial,
    /// One per controller, in the study's order.
    pub outcomes: Vec<Outcome>,
}

/// What a study (or a shard of it) writes: its parameters, the slice, and the trials.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ShardResults {
    /// The study.
    pub study: StudyParams,
    /// Which slice these are.
    pub shard: Shard,
    /// The trials of the slice, in index order.
    pub trials: Vec<TrialResult>,
}

/// Run one controller on one trial.
fn run_one(params: &StudyParams, trial: &Trial, controller: ControllerKind) -> Outcome {
    let scenario = match trial.scenario(params) {
        Ok(s) => s,
        Err(e) => return Outcome::not_started(controller, e.to_string()),
    };
    let spec = RunSpec::new(scenario, controller, params.measure);
    let mut records: Vec<FrameRecord> = Vec::with_capacity(spec.scenario.frames());
    let result = closed_loop::run(&spec, &mut |r: &FrameRecord| {
        records.push(r.clone());
        Ok(())
    });
    match result {
        Ok(summary) => Outcome::from_run(controller, &summary, &records, hidden_at_end(&spec, &records)),
        Err(e) => Outcome::not_started(controller, e.to_string()),
    }
}

/// Whether the scene hides the target from the last pose of a run (a surface in front of
/// a part of the plate in the image, not the plate reaching out of it; false without
/// frames).
pub fn hidden_at_end(spec: &RunSpec, records: &[FrameRecord]) -> bool {
    let (Some(last), Ok(world)) = (records.last(), spec.scenario.world()) else {
        return false;
    };
    let camera_from_world = last.camera_from_desired * world.desired_from_world;
    avs_sim::oracle::target_occluded(&world, &spec.scenario.true_camera(), &camera_from_world)
}

/// Run a slice of a study on every core; `progress` is called once per finished run.
pub fn run(params: &StudyParams, shard: Shard, progress: &(dyn Fn() + Sync)) -> Result<ShardResults, StudyError> {
    run_resumed(params, shard, Vec::new(), progress, &|_| Ok(()))
}

/// Run the trials of a slice that `done` does not hold yet, on every core, and return
/// them with `done`'s in index order. `progress` is called once per finished run,
/// `finished` once per trial whose every controller has run, as soon as it has (to
/// journal it: [`Journal::append`]); the first error it returns stops the study once the
/// runs in flight end.
pub fn run_resumed(
    params: &StudyParams,
    shard: Shard,
    done: Vec<TrialResult>,
    progress: &(dyn Fn() + Sync),
    finished: &(dyn Fn(&TrialResult) -> Result<(), JournalError> + Sync),
) -> Result<ShardResults, StudyError> {
    if params.controllers.is_empty() {
        return Err(StudyError::NoController);
    }
    let have: std::collections::BTreeSet<usize> = done.iter().map(|t| t.trial.index).collect();
    let trials: Vec<Trial> = shard
        .range(params.trials)
        .filter(|i| !have.contains(i))
        .collect::<Vec<_>>()
        .into_par_iter()
        .map(|i| Trial::draw(params, i))
        .collect::<Result<_, _>>()?;
    let per = params.controllers.len();
    // The outcomes of each trial as its runs end; a trial is handed on when its last ends.
    let pending: Vec<std::sync::Mutex<Vec<Option<Outcome>>>> =
        trials.iter().map(|_| std::sync::Mutex::new(vec![None; per])).collect();
    let failed: std::sync::Mutex<Option<JournalError>> = std::sync::Mutex::new(None);
    let stopped = || failed.lock().map_or(true, |f| f.is_some());
    // One job per (trial, controller): long and short runs spread over the cores.
    let jobs: Vec<(usize, usize)> = (0..trials.len()).flat_map(|t| (0..per).map(move |c| (t, c))).collect();
    let finished_trials: Vec<TrialResult> = jobs
        .par_iter()
        .filter_map(|&(t, c)| {
            if stopped() {
                return None;
            }
            let outcome = run_one(params, &trials[t], params.controllers[c]);
            progress();
            let complete = {
                let mut slot = pending[t].lock().unwrap_or_else(|p| p.into_inner());
                slot[c] = Some(outcome);
                slot.iter()
                    .all(Option::is_some)
                    .then(|| slot.iter().flatten().cloned().collect())
            }?;
            let result = TrialResult {
                trial: trials[t].clone(),
                outcomes: complete,
            };
            if let Err(e) = finished(&result) {
                failed.lock().unwrap_or_else(|p| p.into_inner()).get_or_insert(e);
            }
            Some(result)
        })
        .collect();
    if let Some(e) = failed.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(StudyError::Journal(e));
    }
    let mut all = done;
    all.extend(finished_trials);
    all.sort_by_key(|t| t.trial.index);
    Ok(ShardResults {
        study: params.clone(),
        shard,
        trials: all,
    })
}

/// Combine the slices of one study into the results of the whole study: the same study
/// parameters everywhere, every trial exactly once.
pub fn merge(parts: Vec<ShardResults>) -> Result<ShardResults, MergeError> {
    let Some(first) = parts.first() else {
        return Err(MergeError::Nothing);
    };
    let study = first.study.clone();
    for p in &parts {
        if p.study != study {
            return Err(MergeError::DifferentStudies(study.command(), p.study.command()));
        }
    }
    let mut trials: Vec<TrialResult> = parts.into_iter().flat_map(|p| p.trials).collect();
    // One outcome per controller, in the study's order (a hand-edited file may differ).
    for t in &trials {
        let order: Vec<ControllerKind> = t.outcomes.iter().map(|o| o.controller).collect();
        if order != study.controllers {
            return Err(MergeError::Outcomes {
                trial: t.trial.index,
                found: order,
                expected: study.controllers.clone(),
            });
        }
        if t.trial.index >= study.trials {
            return Err(MergeError::BeyondStudy {
                trial: t.trial.index,
                trials: study.trials,
            });
        }
    }
    trials.sort_by_key(|t| t.trial.index);
    let mut missing = Vec::new();
    let mut next = 0;
    for t in &trials {
        if t.trial.index < next {
            return Err(MergeError::Duplicate(t.trial.index));
        }
        missing.extend(next..t.trial.index);
        next = t.trial.index + 1;
    }
    missing.extend(next..study.trials);
    if !missing.is_empty() {
        return Err(MergeError::Missing {
            missing,
            trials: study.trials,
        });
    }
    Ok(ShardResults {
        study,
        shard: Shard::WHOLE,
        trials,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_cover_every_trial_once() {
        for trials in [0, 1, 7, 200] {
            for count in 1..=9 {
                let mut all = Vec::new();
                for index in 1..=count {
                    all.extend(Shard { index, count }.range(trials));
                }
                assert_eq!(all, (0..trials).collect::<Vec<_>>(), "{trials} trials in {count}");
            }
        }
    }

    #[test]
    fn merge_refuses_outcomes_that_do_not_match_the_study() {
        let params = StudyParams {
            trials: 1,
            controllers: vec![ControllerKind::Adaptive],
            duration_s: 1.0,
            ..StudyParams::default()
        };
        let mut part = run(&params, Shard::WHOLE, &|| {}).unwrap();
        assert!(merge(vec![part.clone()]).is_ok());
        part.trials[0].outcomes.clear();
        assert!(merge(vec![part.clone()])
            .unwrap_err()
            .to_string()
            .contains("outcomes of []"));
        part.trials.clear();
        assert_eq!(
            merge(vec![part]).unwrap_err().to_string(),
            "1 of 1 trials missing (trials 0): is a shard left out?"
        );
    }

    #[test]
    fn shard_syntax() {
        assert_eq!(Shard::parse("2/8"), Ok(Shard { index: 2, count: 8 }));
        for bad in ["0/3", "4/3", "3", "a/b", "1/0", ""] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
    }
}
