//! Gain scheduling on the size of the error, as a time rescaling of the whole closed loop.
//!
//! Far from the goal the law's default gains keep the target in view (a slower pan and
//! tilt kept `visp-2.5d`'s points in the image, `BENCHMARKS.md`); near it they make the
//! last decades of the error slow: at
//! `gamma_1 = 1/s` the rotation needs `ln(10) = 2.3 s` per decade. The schedule is ViSP's
//! adaptive gain (`vpAdaptiveGain`, `lambda(|e|) = (lambda_0 - lambda_inf)
//! exp(-lambda'_0 |e| / (lambda_0 - lambda_inf)) + lambda_inf`), normalized to
//! `lambda_inf = 1` and written with the error at which it is halfway:
//!
//! ```text
//!   k(|e|) = 1 + (k_0 - 1) 2^(-|e| / e_half),    |e| = |(theta_bar u_bar', e_v')|
//! ```
//!
//! (conditioned units: radians and pixels over the image width). **Why the Lyapunov
//! argument holds.** `k` multiplies the whole twist and every update rate of (38) and
//! (40), as the saturation's factor does (`super::adaptive`): every `Y_i` and every
//! right-hand side of (38) is linear in the applied twist, so the closed loop, plant and
//! estimates alike, runs `k` times faster along the same trajectory. `k >= 1 > 0` is a
//! function of the state, so `dV_w/dt` (47) and `dV_v/dt` (54) are multiplied by `k` and
//! keep their sign. What `k` changes in discrete time is the step: `k gamma dt` at most
//! `3 x 3 / 30 = 0.3` with the defaults, far inside the explicit Euler step's stability.

/// `k(|e|)` (module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GainSchedule {
    /// `k_0`, the factor at the goal (`1`: no scheduling).
    pub at_goal: f64,
    /// `e_half`, the error at which the factor is halfway from `k_0` to 1.
    pub half_error: f64,
}

impl GainSchedule {
    /// No scheduling: `k = 1` everywhere.
    pub const NONE: GainSchedule = GainSchedule {
        at_goal: 1.0,
        half_error: 1.0,
    };

    /// The factor at error `error` (conditioned units); 1 for a non-finite error or a
    /// schedule that is not `k_0 >= 1, e_half > 0`.
    ///
    /// ```
    /// use avs_core::control::GainSchedule;
    ///
    /// let k = GainSchedule { at_goal: 3.0, half_error: 0.02 };
    /// assert_eq!(k.factor(0.0), 3.0);
    /// assert!((k.factor(0.02) - 2.0).abs() < 1e-12);
    /// assert!(k.factor(1.0) < 1.0 + 1e-12);
    /// assert_eq!(GainSchedule::NONE.factor(0.0), 1.0);
    /// ```
    pub fn factor(&self, error: f64) -> f64 {
        if !(self.at_goal >= 1.0 && self.half_error > 0.0 && error.is_finite()) {
            return 1.0;
        }
        1.0 + (self.at_goal - 1.0) * (-error.abs() / self.half_error).exp2()
    }
}

impl Default for GainSchedule {
    /// `k_0 = 3`, `e_half = 0.02` (about 1.1 degrees, or 13 px at 640 px wide).
    fn default() -> Self {
        GainSchedule {
            at_goal: 3.0,
            half_error: 0.02,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_factor_falls_from_k0_to_one_monotonically() {
        let k = GainSchedule::default();
        let mut last = k.factor(0.0);
        assert_eq!(last, 3.0);
        for i in 1..200 {
            let f = k.factor(i as f64 * 0.002);
            assert!(f < last && f >= 1.0, "at {}: {f}", i as f64 * 0.002);
            last = f;
        }
        assert!(k.factor(0.4) - 1.0 < 1e-5);
        for bad in [
            GainSchedule {
                at_goal: 0.5,
                half_error: 0.02,
            },
            GainSchedule {
                at_goal: 3.0,
                half_error: 0.0,
            },
            GainSchedule {
                at_goal: f64::NAN,
                half_error: 0.02,
            },
        ] {
            assert_eq!(bad.factor(0.0), 1.0, "{bad:?}");
        }
        assert_eq!(k.factor(f64::NAN), 1.0);
    }
}
