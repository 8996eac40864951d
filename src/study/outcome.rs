//! What one controller did on one trial, and why a run that did not converge failed.
//!
//! A run that did not converge is given one cause, from its last frame and its last second,
//! checked in this order:
//!
//! | cause | when |
//! |---|---|
//! | `diverged` | a non-finite value, or the camera ended farther from the goal than `2 d0 + 0.1 m` (`d0` the initial distance) |
//! | `target-left-image` | a true target point is outside the image at the end |
//! | `target-hidden` | the loop holds at the end because the target is not found, and the scene hides it (a true ray to the plate meets a wall or the floor first: a path through the room's surfaces) |
//! | `tracking-lost` | the loop holds at the end because the target is not found, while it is in view and nothing hides it |
//! | `vanishing-lost` | the loop holds at the end for lack of `R_bar` (too few vanishing points) |
//! | `signals-invalid` | the loop holds at the end for another reason (degenerate target, `G_n` not rank one, a depth not positive) |
//! | `controller-hold` | the loop holds at the end on valid signals: the law refused them (2.5D: the homography has no physical decomposition under its nominal `A_hat`) |
//! | `settled-off-goal` | the camera has stopped (median speed over the last second below 1 mm/s and 0.05 deg/s) away from the goal, and its errors no longer shrink (the last second's median point and rotation errors both above 90% of the second before's) |
//! | `still-moving` | none of the above: the run ended on its way (or still creeping in) before it converged |
//! | `not-started` | the desired view could not be taught (pixels) or the world not built |

use crate::closed_loop::{FrameRecord, Summary};
use avs_core::control::ControllerKind;

/// Why a run did not converge.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Failure {
    /// The camera ran away (or a value was not finite).
    Diverged,
    /// A target point left the image.
    TargetLeftImage,
    /// The scene hid the target (the camera's path went behind a wall or under the floor).
    TargetHidden,
    /// The target stage lost the target while it was in view.
    TrackingLost,
    /// Too few vanishing points for `R_bar`.
    VanishingLost,
    /// The signals could not be formed for another reason.
    SignalsInvalid,
    /// The control law refused valid signals.
    ControllerHold,
    /// Stopped away from the goal.
    SettledOffGoal,
    /// Still on its way at the end of the run.
    StillMoving,
    /// The run could not start.
    NotStarted,
}

impl Failure {
    /// Every cause, in the order of the reports.
    pub(crate) const ALL: [Failure; 10] = [
        Failure::TargetLeftImage,
        Failure::TargetHidden,
        Failure::TrackingLost,
        Failure::VanishingLost,
        Failure::SignalsInvalid,
        Failure::ControllerHold,
        Failure::Diverged,
        Failure::SettledOffGoal,
        Failure::StillMoving,
        Failure::NotStarted,
    ];

    /// The report's name.
    pub(crate) fn name(&self) -> &'static str {
        match self {
            Failure::Diverged => "diverged",
            Failure::TargetLeftImage => "target-left-image",
            Failure::TargetHidden => "target-hidden",
            Failure::TrackingLost => "tracking-lost",
            Failure::VanishingLost => "vanishing-lost",
            Failure::SignalsInvalid => "signals-invalid",
            Failure::ControllerHold => "controller-hold",
            Failure::SettledOffGoal => "settled-off-goal",
            Failure::StillMoving => "still-moving",
            Failure::NotStarted => "not-started",
        }
    }
}

/// One controller on one trial.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Outcome {
    /// The controller.
    pub controller: ControllerKind,
    /// See [`crate::closed_loop::Summary`].
    pub converged: bool,
    /// First frame from which the criteria hold to the end.
    pub frames_to_converge: Option<usize>,
    /// Largest true point error, px (median over the last second); `None` if not finite.
    pub final_pixel_error_px: Option<f64>,
    /// True rotation error, degrees (median over the last second).
    pub final_rotation_error_deg: Option<f64>,
    /// True translation error, m (median over the last second).
    pub final_translation_error_m: Option<f64>,
    /// Whether a true target point was ever outside the image.
    pub target_left_image: bool,
    /// Camera path length over the straight line from the start to the goal.
    pub path_ratio: Option<f64>,
    /// Why it did not converge.
    pub failure: Option<Failure>,
    /// What stopped the run before it started.
    pub error: Option<String>,
    /// Measured mean time per frame of the measurement chain and the controller (renderer
    /// excluded), ms. Machine-dependent: not part of the seeded results (nor are the three
    /// below).
    pub frame_ms: Option<f64>,
    /// The run's median time per frame, ms.
    #[serde(default)]
    pub frame_ms_p50: Option<f64>,
    /// The run's 99th percentile time per frame, ms.
    #[serde(default)]
    pub frame_ms_p99: Option<f64>,
    /// The run's slowest frame, ms.
    #[serde(default)]
    pub frame_ms_max: Option<f64>,
}

/// `diverged`: the camera ended farther from the goal than this factor of the initial
/// distance plus [`DIVERGED_MARGIN_M`].
const DIVERGED_FACTOR: f64 = 2.0;
/// `diverged`: the margin added, m.
const DIVERGED_MARGIN_M: f64 = 0.1;
/// `settled-off-goal`: median speed below this, m/s...
const STOPPED_SPEED_M_S: f64 = 1e-3;
/// ...and median rate below this, degrees/s.
const STOPPED_RATE_DEG_S: f64 = 0.05;
/// `settled-off-goal`: the errors no longer shrink when the last second's medians are
/// above this fraction of the second before's.
const SHRINK_RATIO: f64 = 0.9;
/// The path ratio is given for starts at least this far from the goal, m.
const MIN_STRAIGHT_LINE_M: f64 = 1e-9;

/// The median (NaN for none).
fn median(v: Vec<f64>) -> f64 {
    avs_core::stats::median(&v).unwrap_or(f64::NAN)
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

impl Outcome {
    /// A run that could not start.
    pub(crate) fn not_started(controller: ControllerKind, error: String) -> Self {
        Outcome {
            controller,
            converged: false,
            frames_to_converge: None,
            final_pixel_error_px: None,
            final_rotation_error_deg: None,
            final_translation_error_m: None,
            target_left_image: false,
            path_ratio: None,
            failure: Some(Failure::NotStarted),
            error: Some(error),
            frame_ms: None,
            frame_ms_p50: None,
            frame_ms_p99: None,
            frame_ms_max: None,
        }
    }

    /// From a finished run; `hidden_at_end`: the scene hides the target from the last pose
    /// ([`avs_sim::oracle::target_occluded`]).
    pub fn from_run(
        controller: ControllerKind,
        summary: &Summary,
        records: &[FrameRecord],
        hidden_at_end: bool,
    ) -> Self {
        let failure = (!summary.converged).then(|| classify(summary, records, hidden_at_end));
        let times: Vec<f64> = records.iter().map(|r| r.times.chain_ms()).collect();
        Outcome {
            controller,
            converged: summary.converged,
            frames_to_converge: summary.frames_to_converge,
            final_pixel_error_px: finite(summary.final_pixel_error_px),
            final_rotation_error_deg: finite(summary.final_rotation_error_deg),
            final_translation_error_m: finite(summary.final_translation_error_m),
            target_left_image: summary.frames_outside > 0,
            path_ratio: (summary.straight_line_m > MIN_STRAIGHT_LINE_M)
                .then(|| summary.path_length_m / summary.straight_line_m)
                .and_then(finite),
            failure,
            error: None,
            frame_ms: (!times.is_empty()).then(|| times.iter().sum::<f64>() / times.len() as f64),
            frame_ms_p50: avs_core::stats::median(&times),
            frame_ms_p99: avs_core::stats::percentile(&times, 0.99),
            frame_ms_max: times.iter().copied().reduce(f64::max),
        }
    }
}

/// The cause of a failed run (module table).
fn classify(summary: &Summary, records: &[FrameRecord], hidden_at_end: bool) -> Failure {
    let (Some(first), Some(last)) = (records.first(), records.last()) else {
        return Failure::NotStarted;
    };
    let finite_run = records
        .iter()
        .all(|r| r.twist.iter().all(|x| x.is_finite()) && r.trans_err_m.is_finite());
    let start = first.trans_err_m;
    if !finite_run || !(last.trans_err_m <= DIVERGED_FACTOR * start + DIVERGED_MARGIN_M) {
        return Failure::Diverged;
    }
    if last.outside_px > 0.0 {
        return Failure::TargetLeftImage;
    }
    if last.command == "hold" {
        return match last.status {
            "no-target" if hidden_at_end => Failure::TargetHidden,
            "no-target" => Failure::TrackingLost,
            "no-rotation" => Failure::VanishingLost,
            "valid" => Failure::ControllerHold,
            _ => Failure::SignalsInvalid,
        };
    }
    let second = (summary.fps.round() as usize).max(1);
    let window = &records[records.len().saturating_sub(second)..];
    let before = &records[records.len().saturating_sub(2 * second)..records.len().saturating_sub(second)];
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let speed = median(window.iter().map(|r| norm(&r.twist[..3])).collect());
    let rate = median(window.iter().map(|r| norm(&r.twist[3..])).collect());
    let med = |rs: &[FrameRecord], f: fn(&FrameRecord) -> f64| median(rs.iter().map(f).collect());
    // NaN (no second before) counts as not shrinking.
    let shrinking = |f: fn(&FrameRecord) -> f64| med(window, f) < SHRINK_RATIO * med(before, f);
    let creeping = shrinking(|r| r.point_err_px) || shrinking(|r| r.rot_err_deg);
    if speed < STOPPED_SPEED_M_S && rate < STOPPED_RATE_DEG_S.to_radians() && !creeping {
        Failure::SettledOffGoal
    } else {
        Failure::StillMoving
    }
}
