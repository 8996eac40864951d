//! The adaptive controller of the paper, (37)-(40), with no knowledge of `A` at all.
//!
//! **Coordinates.** The law runs on conditioned pixels `p' = S p` (docs/design.md §3):
//! `S` subtracts the image centre and divides by the image width, known from the image
//! size alone. `A' = S A` is upper triangular with a positive diagonal, so the theory holds
//! for it unchanged, and the regressors stay of order one (in raw pixels `u^2 w2` is about
//! 1e5 times `w2` and the update laws would be stiff at 30 Hz). Consequently `R_bar' =
//! S R_bar S^-1`, `u_bar' ~ S u_bar`, `e_v' = [(u1 - u1*) / s, (v1 - v1*) / s, -ln alpha_1]`
//! (with `s` the width; `O_1` is the signals' servo point, the target's centre by
//! default), and the unknown constants are those of `A'` (see
//! `avs_sim::ControllerTruth`).
//!
//! **Rotation (37)-(38)**, in this order, with `e = theta_bar u_bar'` (`u_bar'` unit, signed
//! by `det[u_bar, w, R_bar w] > 0`):
//!
//! ```text
//!   w1 = g1 e1
//!   w2 = g2 e2 - eta1^ w1
//!   w3 = g3 e3 - eta2^ w1 - eta3^ w2
//!   d/dt eta1^ = -g4 e2 w1,   d/dt eta2^ = -g5 e3 w1,   d/dt eta3^ = -g6 e3 w2
//! ```
//!
//! **Translation (39)-(40)**, `v3` first (`Y_3` needs `w_c` only), then `v2` (`Y_2` needs
//! `v3`), then `v1` (`Y_1` needs `v2, v3`):
//!
//! ```text
//!   v_i = (g_{6+i} e_vi + Y_i . phi_i^) / alpha_1,     d/dt phi_i^ = Gamma_i Y_i^T e_vi
//! ```
//!
//! **Discrete time.** The command uses the estimates of this frame; then the estimates are
//! integrated once over `dt` (explicit Euler), with the regressors of the twist actually
//! applied.
//!
//! **Saturation is a time rescaling.** The twist is scaled by one factor `s in (0, 1]`.
//! Every `Y_i` is linear in `(v_c, w_c)` and so are the right-hand sides of (38), so
//! updating with the applied (scaled) twist multiplies every rate of the closed loop,
//! plant and estimates alike, by `s`: the Lyapunov derivatives (47) and (54) are scaled by
//! `s >= 0` and keep their sign. Scaling `v_c` alone, or clipping components, would not.
//! The gain schedule ([`super::schedule`]) is the same rescaling by a factor `k >= 1` that
//! grows as the error shrinks; the twist is scaled by `k` first, then saturated. The view
//! guard ([`super::view`]) rescales the rotation subsystem alone, before (39) is formed
//! with the scaled `w_c`.

use super::regressors::{self, RegressorPoint};
use super::{Command, CommandStatus, Controller, GainSchedule, Saturation, ViewGuard};
use crate::geometry::{Conditioning, PixelPoint, Vec3};
use crate::signals::{Signals, Status};

/// Gains and initial estimates of (37)-(40). The defaults converge on every built-in
/// scenario on pixels (`BENCHMARKS.md`, "Closed loop on rendered pixels").
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptiveGains {
    /// `gamma_1, gamma_2, gamma_3` of (37), 1/s.
    pub rotation: [f64; 3],
    /// `gamma_4, gamma_5, gamma_6` of (38).
    pub eta_update: [f64; 3],
    /// `gamma_7, gamma_8, gamma_9` of (39), in the conditioned units.
    pub translation: [f64; 3],
    /// Diagonal of `Gamma_1`.
    pub phi1_update: [f64; 15],
    /// Diagonal of `Gamma_2`.
    pub phi2_update: [f64; 13],
    /// Diagonal of `Gamma_3`.
    pub phi3_update: [f64; 5],
    /// Initial `eta^` (zero unless given).
    pub eta0: [f64; 3],
    /// Initial `phi^_1` (zero unless given).
    pub phi1_0: [f64; 15],
    /// Initial `phi^_2`.
    pub phi2_0: [f64; 13],
    /// Initial `phi^_3`.
    pub phi3_0: [f64; 5],
    /// The factor on the whole loop by the size of the error (`super::schedule`).
    pub schedule: GainSchedule,
    /// The factor on the rotation by the points' distance to the border (`super::view`).
    pub view: ViewGuard,
}

impl Default for AdaptiveGains {
    fn default() -> Self {
        Self {
            rotation: [1.0, 1.0, 1.5],
            eta_update: [1.0, 1.0, 1.0],
            translation: [3.0, 3.0, 2.0],
            phi1_update: [1.0; 15],
            phi2_update: [1.0; 13],
            phi3_update: [1.0; 5],
            eta0: [0.0; 3],
            phi1_0: [0.0; 15],
            phi2_0: [0.0; 13],
            phi3_0: [0.0; 5],
            schedule: GainSchedule::default(),
            view: ViewGuard::default(),
        }
    }
}

/// The adaptive estimates and what they are expressed in.
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptiveState {
    /// `eta^_1..3`.
    pub eta_hat: [f64; 3],
    /// `phi^_1` (15).
    pub phi1_hat: [f64; 15],
    /// `phi^_2` (13).
    pub phi2_hat: [f64; 13],
    /// `phi^_3` (5).
    pub phi3_hat: [f64; 5],
    /// The conditioning `S` the law runs in (the estimates are those of `S A`).
    pub conditioning: Conditioning,
}

impl AdaptiveState {
    /// `|eta^|`.
    pub fn eta_norm(&self) -> f64 {
        Vec3::from(self.eta_hat).norm()
    }

    /// `|(phi^_1, phi^_2, phi^_3)|`.
    pub fn phi_norm(&self) -> f64 {
        self.phi1_hat
            .iter()
            .chain(&self.phi2_hat)
            .chain(&self.phi3_hat)
            .map(|x| x * x)
            .sum::<f64>()
            .sqrt()
    }
}

/// Why a frame gives the law nothing to act on: the reason of its [`CommandStatus::Hold`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
enum InputError {
    /// The signals stage did not form every value.
    #[error("signals not valid: {0:?}")]
    NotValid(Status),
    /// A value the status promises is missing.
    #[error("signals marked valid but incomplete")]
    Incomplete,
    /// `S u_bar` vanishes or `theta_bar` is not finite.
    #[error("u_bar is degenerate")]
    DegenerateAxis,
    /// An input is not finite, or `alpha_1` is not positive.
    #[error("non-finite or non-positive inputs")]
    NotFinite,
}

/// The adaptive controller (or, frozen, its ablation).
///
/// ```
/// use avs_core::control::{Adaptive, AdaptiveGains, CommandStatus, Controller, Saturation};
/// use avs_core::geometry::{Mat3, PixelPoint};
/// use avs_core::signals::{compute, rotation::RotationSurrogate, Params, Signals, Status};
///
/// // The target 5 px right of and 3 px above where it should be, no rotation.
/// let desired = [(270.0, 190.0), (370.0, 190.0), (370.0, 290.0), (270.0, 290.0)]
///     .map(|(u, v)| PixelPoint::new(u, v));
/// let current = desired.map(|p| PixelPoint::new(p.u + 5.0, p.v - 3.0));
/// let r_bar = RotationSurrogate::from_r_bar(Mat3::identity(), 0.0);
/// let signals = compute(&desired, Some(&current), Ok(&r_bar), &Params::default());
///
/// let mut law = Adaptive::new(AdaptiveGains::default(), Saturation::default(), 640, 480);
/// let command = law.command(&signals, 1.0 / 30.0);
/// assert_eq!(command.status, CommandStatus::Ok);
/// assert!(command.twist.is_finite() && command.twist.v.norm() > 0.0 && command.twist.w.norm() == 0.0);
/// // The estimates were integrated once over the frame.
/// assert!(law.adaptive_state().unwrap().phi_norm() > 0.0);
/// // A frame without the signals the law needs gives a zero twist, and says why.
/// let lost = Signals::unavailable(&desired, Status::NoTarget, &Params::default());
/// let held = law.command(&lost, 1.0 / 30.0);
/// assert_eq!(held.status, CommandStatus::Hold("signals not valid: NoTarget".into()));
/// assert!(held.twist.v.norm() == 0.0 && held.twist.w.norm() == 0.0);
/// ```
#[derive(Debug, Clone)]
pub struct Adaptive {
    gains: AdaptiveGains,
    saturation: Saturation,
    frozen: bool,
    state: AdaptiveState,
    /// The image's width and height, px (for the view guard).
    image: (u32, u32),
}

/// The controller's conditioning for `width x height` images: centre at the image centre,
/// `s` = the width (docs/design.md §3).
pub fn conditioning_for(width: u32, height: u32) -> Conditioning {
    Conditioning {
        center: PixelPoint::new((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0),
        scale: width.max(1) as f64,
    }
}

impl Adaptive {
    /// (37)-(40) for `width x height` images.
    pub fn new(gains: AdaptiveGains, saturation: Saturation, width: u32, height: u32) -> Self {
        let state = AdaptiveState {
            eta_hat: gains.eta0,
            phi1_hat: gains.phi1_0,
            phi2_hat: gains.phi2_0,
            phi3_hat: gains.phi3_0,
            conditioning: conditioning_for(width, height),
        };
        Self {
            gains,
            saturation,
            frozen: false,
            state,
            image: (width, height),
        }
    }

    /// The same law with (38) and (40) switched off: the estimates stay at their initial values.
    pub fn frozen(gains: AdaptiveGains, saturation: Saturation, width: u32, height: u32) -> Self {
        Self {
            frozen: true,
            ..Self::new(gains, saturation, width, height)
        }
    }

    /// What the law reads from a frame's signals, in conditioned coordinates:
    /// `(theta_bar u_bar', e_v', p_1', alpha_1)`.
    fn inputs(&self, signals: &Signals) -> Result<(Vec3, Vec3, RegressorPoint), InputError> {
        if signals.status != Status::Valid {
            return Err(InputError::NotValid(signals.status.clone()));
        }
        let missing = InputError::Incomplete;
        let (theta, u_bar) = (
            signals.theta_bar.ok_or(missing.clone())?,
            signals.u_bar.ok_or(missing.clone())?,
        );
        let (e_v, alpha) = (
            signals.e_v.ok_or(missing.clone())?,
            signals.servo_alpha.ok_or(missing.clone())?,
        );
        let p1 = signals.servo_point.ok_or(missing)?;
        let s = &self.state.conditioning;
        // u_bar' = S u_bar / |S u_bar|: S has a positive determinant, so the sign test of
        // docs/design.md §2.4 carries over.
        let u_c = s.apply(&u_bar);
        let n = u_c.norm();
        if !(n > 0.0 && theta.is_finite()) {
            return Err(InputError::DegenerateAxis);
        }
        let e = u_c * (theta / n);
        let e_v = Vec3::new(e_v[0] / s.scale, e_v[1] / s.scale, e_v[2]);
        let p = s.point(&p1);
        let point = RegressorPoint {
            u: p[0],
            v: p[1],
            alpha,
        };
        let finite = e.iter().chain(e_v.iter()).all(|x| x.is_finite()) && point.alpha > 0.0;
        if !(finite && point.u.is_finite() && point.v.is_finite() && point.alpha.is_finite()) {
            return Err(InputError::NotFinite);
        }
        Ok((e, e_v, point))
    }
}

impl Controller for Adaptive {
    fn name(&self) -> &'static str {
        if self.frozen {
            "adaptive-frozen"
        } else {
            "adaptive"
        }
    }

    fn command(&mut self, signals: &Signals, dt: f64) -> Command {
        let (e, e_v, p) = match self.inputs(signals) {
            Ok(x) => x,
            Err(why) => return Command::hold(why.to_string()),
        };
        let g = &self.gains;
        let st = &self.state;
        let eta = st.eta_hat;
        // (37), in order.
        let w1 = g.rotation[0] * e[0];
        let w2 = g.rotation[1] * e[1] - eta[0] * w1;
        let w3 = g.rotation[2] * e[2] - eta[1] * w1 - eta[2] * w2;
        // The view guard slows the rotation subsystem (a time rescaling of it alone);
        // (39) and (38) below use the scaled w.
        let (width, height) = self.image;
        let points = signals.points.as_deref().unwrap_or(&[]);
        let s_w = g.view.factor(points, &signals.desired_points, width, height);
        let w = Vec3::new(w1, w2, w3) * s_w;
        let (w1, w2) = (w[0], w[1]);
        // (39): v3, then v2, then v1.
        let y3 = regressors::y3(&p, &w);
        let v3 = (g.translation[2] * e_v[2] + regressors::dot(&y3, &st.phi3_hat)) / p.alpha;
        let y2 = regressors::y2(&p, v3, &w);
        let v2 = (g.translation[1] * e_v[1] + regressors::dot(&y2, &st.phi2_hat)) / p.alpha;
        let y1 = regressors::y1(&p, v2, v3, &w);
        let v1 = (g.translation[0] * e_v[0] + regressors::dot(&y1, &st.phi1_hat)) / p.alpha;
        // The schedule's factor, then the saturation's: both rescale time.
        let scale = g.schedule.factor(e.norm().hypot(e_v.norm()));
        let cmd = self.saturation.apply(Vec3::new(v1, v2, v3) * scale, w * scale);
        let s = match cmd.status {
            CommandStatus::Ok => 1.0,
            CommandStatus::Saturated(s) => s,
            CommandStatus::Hold(_) => return cmd,
        };
        if !self.frozen && dt > 0.0 && dt.is_finite() {
            // (38) and (40) with the applied twist: every regressor is linear in it, so
            // the rates are scale * s times those of the law as computed.
            let k = dt * scale * s;
            let mut next = self.state.clone();
            next.eta_hat[0] -= k * g.eta_update[0] * e[1] * w1;
            next.eta_hat[1] -= k * g.eta_update[1] * e[2] * w1;
            next.eta_hat[2] -= k * g.eta_update[2] * e[2] * w2;
            for (i, y) in y1.iter().enumerate() {
                next.phi1_hat[i] += k * g.phi1_update[i] * y * e_v[0];
            }
            for (i, y) in y2.iter().enumerate() {
                next.phi2_hat[i] += k * g.phi2_update[i] * y * e_v[1];
            }
            for (i, y) in y3.iter().enumerate() {
                next.phi3_hat[i] += k * g.phi3_update[i] * y * e_v[2];
            }
            let finite = next.eta_hat.iter().all(|x| x.is_finite()) && next.phi_norm().is_finite();
            if finite {
                self.state = next;
            }
        }
        cmd
    }

    fn reset(&mut self) {
        let fresh = Self::new(self.gains.clone(), self.saturation, 1, 1);
        self.state = AdaptiveState {
            conditioning: self.state.conditioning,
            ..fresh.state
        };
    }

    fn adaptive_state(&self) -> Option<&AdaptiveState> {
        Some(&self.state)
    }
}
