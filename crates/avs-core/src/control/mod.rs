//! Stage 4: the camera twist from the signals. The paper's adaptive law and the baselines
//! it is compared with, behind one [`Controller`] trait.
//!
//! ```text
//!  Signals (pixels)  -> adaptive         (37)-(40): theta_bar u_bar, e_v, alpha_1; no A at all
//!                    -> adaptive-frozen  the same law, update laws off (ablation)
//!                    -> ibvs             v = -lambda L^+ (x - x*), with a nominal A_hat, Z_hat
//!                    -> 2.5d             Malis-Chaumette on the decomposition of A_hat^-1 G A_hat
//!                    => Command { twist (v_c, w_c) in F, status }
//! ```
//!
//! Every controller ends in [`Saturation::apply`]: the whole twist is scaled by one factor
//! so that `|v_c| <= max_speed` and `|w_c| <= max_rate`, keeping its direction. A frame
//! whose signals lack what a law needs gives a zero twist and [`CommandStatus::Hold`] with
//! the reason; a non-finite value is never emitted.
//!
//! Only the baselines hold a calibration, and only a nominal one ([`NominalCalibration`]);
//! the adaptive controller's constructor takes the image size (for the fixed conditioning
//! `S`) and its gains, nothing else.

pub mod adaptive;
pub mod baseline;
pub mod ibvs;
pub mod regressors;
pub mod schedule;
pub mod two_half_d;
pub mod view;

pub use adaptive::{Adaptive, AdaptiveGains, AdaptiveState};
pub use baseline::{BaselineParams, DepthEstimate, NominalCalibration};
pub use ibvs::Ibvs;
pub use schedule::GainSchedule;
pub use two_half_d::TwoHalfD;
pub use view::ViewGuard;

use crate::geometry::{Twist, Vec3};
use crate::signals::Signals;

/// Why a frame's command is zero, or how it was limited.
#[derive(Debug, Clone, PartialEq)]
pub enum CommandStatus {
    /// The law's command, within the limits.
    Ok,
    /// The law's command scaled down by this factor in `(0, 1)` to meet the limits.
    Saturated(f64),
    /// Zero twist: what the law needs is missing or invalid (the reason).
    Hold(String),
}

impl CommandStatus {
    /// A short label for logs: `ok`, `saturated`, `hold`.
    pub fn label(&self) -> &'static str {
        match self {
            CommandStatus::Ok => "ok",
            CommandStatus::Saturated(_) => "saturated",
            CommandStatus::Hold(_) => "hold",
        }
    }
}

/// The output of a controller for one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Command {
    /// `(v_c, w_c)` in the camera frame `F`, m/s and rad/s. Always finite.
    pub twist: Twist,
    /// Limited or held, and why.
    pub status: CommandStatus,
}

impl Command {
    /// The zero twist, with a reason.
    pub fn hold(reason: impl Into<String>) -> Self {
        Self {
            twist: Twist::zero(),
            status: CommandStatus::Hold(reason.into()),
        }
    }
}

/// Velocity limits. The defaults suit a tabletop arm at about one metre from the target.
///
/// ```
/// use avs_core::control::{CommandStatus, Saturation};
/// use avs_core::geometry::Vec3;
///
/// let limits = Saturation { max_speed: 0.5, max_rate: 1.0 };
/// // 5 m/s is ten times too fast: the whole twist is scaled by 0.1, direction kept.
/// let c = limits.apply(Vec3::new(3.0, 0.0, 4.0), Vec3::new(0.0, 0.5, 0.0));
/// assert!(matches!(c.status, CommandStatus::Saturated(s) if (s - 0.1).abs() < 1e-15));
/// assert!((c.twist.v.norm() - 0.5).abs() < 1e-15 && (c.twist.w.norm() - 0.05).abs() < 1e-15);
/// // A non-finite twist is never emitted.
/// let c = limits.apply(Vec3::new(f64::NAN, 0.0, 0.0), Vec3::zeros());
/// assert!(matches!(c.status, CommandStatus::Hold(_)) && c.twist.is_finite());
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Saturation {
    /// Largest `|v_c|`, m/s (default 0.5).
    pub max_speed: f64,
    /// Largest `|w_c|`, rad/s (default 90 deg/s).
    pub max_rate: f64,
}

impl Default for Saturation {
    fn default() -> Self {
        Self {
            max_speed: 0.5,
            max_rate: 90f64.to_radians(),
        }
    }
}

impl Saturation {
    /// The factor `s = min(1, max_speed / |v|, max_rate / |w|)` that brings `(v, w)` within
    /// the limits, or `None` if the twist is not finite.
    pub fn factor(&self, v: &Vec3, w: &Vec3) -> Option<f64> {
        let (nv, nw) = (v.norm(), w.norm());
        if !(nv.is_finite() && nw.is_finite()) {
            return None;
        }
        let mut s: f64 = 1.0;
        if nv > self.max_speed {
            s = s.min(self.max_speed / nv);
        }
        if nw > self.max_rate {
            s = s.min(self.max_rate / nw);
        }
        (s.is_finite() && s > 0.0).then_some(s)
    }

    /// Scale `(v, w)` by [`Self::factor`]; a non-finite twist is a hold.
    pub fn apply(&self, v: Vec3, w: Vec3) -> Command {
        match self.factor(&v, &w) {
            Some(s) if s < 1.0 => Command {
                twist: Twist { v: v * s, w: w * s },
                status: CommandStatus::Saturated(s),
            },
            Some(_) => Command {
                twist: Twist { v, w },
                status: CommandStatus::Ok,
            },
            None => Command::hold("the law gave a non-finite twist"),
        }
    }
}

/// One control law: per frame, signals in, camera twist out.
pub trait Controller: Send {
    /// The name used on the command line (`adaptive`, `adaptive-frozen`, `ibvs`, `2.5d`).
    fn name(&self) -> &'static str;
    /// The command for this frame; `dt` is the time to the next frame, s (the adaptive
    /// estimates are integrated over it once per frame).
    fn command(&mut self, signals: &Signals, dt: f64) -> Command;
    /// Forget the history (the adaptive estimates go back to their initial values).
    fn reset(&mut self);
    /// The adaptive estimates, for logs and Lyapunov values; `None` for the baselines.
    fn adaptive_state(&self) -> Option<&AdaptiveState> {
        None
    }
}

/// The controllers by command-line name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum ControllerKind {
    /// (37)-(40).
    #[serde(rename = "adaptive")]
    Adaptive,
    /// (37), (39) with the estimates frozen at their initial values.
    #[serde(rename = "adaptive-frozen")]
    AdaptiveFrozen,
    /// Image-based visual servoing with a nominal calibration.
    #[serde(rename = "ibvs")]
    Ibvs,
    /// 2.5D visual servoing with a nominal calibration.
    #[serde(rename = "2.5d")]
    TwoHalfD,
}

impl ControllerKind {
    /// Every controller, in the order of the reports.
    pub const ALL: [ControllerKind; 4] = [
        ControllerKind::Adaptive,
        ControllerKind::AdaptiveFrozen,
        ControllerKind::Ibvs,
        ControllerKind::TwoHalfD,
    ];

    /// The command-line name.
    pub fn name(&self) -> &'static str {
        match self {
            ControllerKind::Adaptive => "adaptive",
            ControllerKind::AdaptiveFrozen => "adaptive-frozen",
            ControllerKind::Ibvs => "ibvs",
            ControllerKind::TwoHalfD => "2.5d",
        }
    }

    /// From a command-line name.
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }
}

impl std::fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Everything needed to build any controller. The adaptive law reads `adaptive` and
/// `saturation` only; the baselines read `baseline` and `saturation`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ControllerParams {
    /// Gains and initial estimates of (37)-(40).
    pub adaptive: AdaptiveGains,
    /// Nominal calibration and gain of the baselines.
    pub baseline: BaselineParams,
    /// Velocity limits (all controllers).
    pub saturation: Saturation,
}

/// Build a controller for `width x height` images.
pub fn build(kind: ControllerKind, params: &ControllerParams, width: u32, height: u32) -> Box<dyn Controller> {
    match kind {
        ControllerKind::Adaptive => Box::new(Adaptive::new(params.adaptive.clone(), params.saturation, width, height)),
        ControllerKind::AdaptiveFrozen => Box::new(Adaptive::frozen(
            params.adaptive.clone(),
            params.saturation,
            width,
            height,
        )),
        ControllerKind::Ibvs => Box::new(Ibvs::new(params.baseline.clone(), params.saturation, width, height)),
        ControllerKind::TwoHalfD => Box::new(TwoHalfD::new(params.baseline.clone(), params.saturation, width, height)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn saturation_keeps_the_direction_and_meets_both_limits() {
        let sat = Saturation {
            max_speed: 0.5,
            max_rate: 1.0,
        };
        let (v, w) = (Vec3::new(3.0, 0.0, 4.0), Vec3::new(0.0, 0.5, 0.0));
        let c = sat.apply(v, w);
        assert!(matches!(c.status, CommandStatus::Saturated(s) if (s - 0.1).abs() < 1e-15));
        assert!((c.twist.v.norm() - 0.5).abs() < 1e-15);
        assert!((c.twist.v.normalize() - v.normalize()).norm() < 1e-15);
        assert!((c.twist.w - w * 0.1).norm() < 1e-15);
        let c = sat.apply(Vec3::new(0.1, 0.0, 0.0), Vec3::new(0.0, 0.0, 2.0));
        assert!((c.twist.w.norm() - 1.0).abs() < 1e-15 && (c.twist.v[0] - 0.05).abs() < 1e-15);
        let c = sat.apply(Vec3::new(0.1, 0.0, 0.0), Vec3::zeros());
        assert_eq!(c.status, CommandStatus::Ok);
        let c = sat.apply(Vec3::new(f64::NAN, 0.0, 0.0), Vec3::zeros());
        assert!(matches!(c.status, CommandStatus::Hold(_)) && c.twist == Twist::zero());
        let c = sat.apply(Vec3::new(f64::INFINITY, 0.0, 0.0), Vec3::zeros());
        assert!(matches!(c.status, CommandStatus::Hold(_)) && c.twist.is_finite());
    }

    #[test]
    fn names_round_trip() {
        for k in ControllerKind::ALL {
            assert_eq!(ControllerKind::parse(k.name()), Some(k));
        }
        assert_eq!(ControllerKind::parse("pid"), None);
    }
}
