//! Keeping the target in view: the rotation slowed while a point nears the image's border.
//!
//! With `phi^` still far from `phi`, the translation law does not yet cancel what the
//! rotation does to the servo point's image (the `Y_i phi_i` terms of (32)), so a fast
//! early rotation drags the target across the image, and a corner of a large or off-centre
//! target can leave it. The guard slows the rotation while a target point is nearer the
//! border than it will be at the goal and than a margin:
//!
//! ```text
//!   d_k   = distance of p_k to the nearest image border, over the shorter image side
//!   m_k   = min(slow_margin, d_k*)              (d_k* the same for the desired p_k*)
//!   f_k   = clamp((d_k - stop_margin) / (m_k - stop_margin), least_factor, 1)
//!   s_w   = min_k f_k                            (1 when no point is nearer than m_k)
//! ```
//!
//! and `w_c` of (37) is multiplied by `s_w`, `(38)` integrated with the scaled `w_c`.
//!
//! **Why the Lyapunov argument holds.** The rotation subsystem, `e_w` and `eta^`, is
//! autonomous: `d/dt e_w` depends on `w_c` alone, and (38) is linear in `w_c`. Scaling
//! `w_c` and (38) by `s_w > 0` runs that subsystem `s_w` times slower along the same
//! trajectory, so `dV_w/dt` (47) is multiplied by `s_w` and keeps its sign. The
//! translation law (39)-(40) takes `w_c` as an input: it is computed *after* the
//! scaling, with the scaled `w_c` in every `Y_i`, so its cancellation, and `dV_v/dt`
//! (54), are those of the unmodified law for that input. The guard only gives the
//! translation more time to bring the servo point home while the rotation is under way;
//! `least_factor > 0` keeps the rotation going, so the guard cannot stall the loop.
//! (Slowing the translation instead would break (54): its compensating term `Y phi^`
//! must be applied in full.)

use crate::geometry::PixelPoint;

/// The rotation's factor by the points' distance to the image border (module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewGuard {
    /// Below this distance to the border (a fraction of the shorter image side) the
    /// rotation slows, unless the point's desired position is nearer still.
    pub slow_margin: f64,
    /// At this distance the factor reaches `least_factor`.
    pub stop_margin: f64,
    /// The smallest factor, in `(0, 1]`: the rotation never stops.
    pub least_factor: f64,
}

/// The image-border distances of points (fractions of the shorter side).
fn border_distances<'a>(points: &'a [PixelPoint], width: u32, height: u32) -> impl Iterator<Item = f64> + 'a {
    let (w, h) = (width as f64, height as f64);
    let side = w.min(h);
    points
        .iter()
        .map(move |p| p.u.min(p.v).min(w - 1.0 - p.u).min(h - 1.0 - p.v) / side)
}

impl ViewGuard {
    /// No guard: the factor is 1 everywhere.
    pub const NONE: ViewGuard = ViewGuard {
        slow_margin: 0.0,
        stop_margin: 0.0,
        least_factor: 1.0,
    };

    /// `s_w` for the current points `current` and the desired points `desired` (same
    /// order) in a `width x height` image; 1 for a guard that is not `0 <= stop < slow`,
    /// `0 < least <= 1`, and for points that are not finite.
    ///
    /// ```
    /// use avs_core::control::ViewGuard;
    /// use avs_core::geometry::PixelPoint;
    ///
    /// let guard = ViewGuard { slow_margin: 0.1, stop_margin: 0.02, least_factor: 0.1 };
    /// let desired = [PixelPoint::new(320.0, 240.0)];
    /// let at = |u: f64| [PixelPoint::new(u, 240.0)];
    /// // 480 px is the shorter side: the rotation slows below 48 px, most at 9.6 px.
    /// assert_eq!(guard.factor(&at(100.0), &desired, 640, 480), 1.0);
    /// assert!((guard.factor(&at(28.8), &desired, 640, 480) - 0.5).abs() < 1e-9);
    /// assert_eq!(guard.factor(&at(3.0), &desired, 640, 480), 0.1);
    /// // A point whose goal is 20 px from the border slows the rotation only nearer than that.
    /// assert_eq!(guard.factor(&at(25.0), &at(20.0), 640, 480), 1.0);
    /// ```
    pub fn factor(&self, current: &[PixelPoint], desired: &[PixelPoint], width: u32, height: u32) -> f64 {
        let valid = 0.0 <= self.stop_margin
            && self.stop_margin < self.slow_margin
            && self.least_factor > 0.0
            && self.least_factor <= 1.0;
        if !valid || width == 0 || height == 0 {
            return 1.0;
        }
        border_distances(current, width, height)
            .zip(border_distances(desired, width, height))
            .map(|(d, d_star)| {
                let margin = self.slow_margin.min(d_star);
                if !(d < margin) || !(margin > self.stop_margin) {
                    return 1.0;
                }
                ((d - self.stop_margin) / (margin - self.stop_margin)).clamp(self.least_factor, 1.0)
            })
            .fold(1.0, f64::min)
    }
}

impl ViewGuard {
    /// The measured choice when the guard is on: slow below a tenth of the shorter side,
    /// least (a tenth of the rate) at 2% (`BENCHMARKS.md`, the pixel study).
    pub const TENTH: ViewGuard = ViewGuard {
        slow_margin: 0.1,
        stop_margin: 0.02,
        least_factor: 0.1,
    };
}

impl Default for ViewGuard {
    /// Off ([`ViewGuard::NONE`]): on the pixel study the guard kept one start's target in
    /// the image and cost another its convergence, and its paths meet views where `R_bar`
    /// falls back to its single-pair mode (`BENCHMARKS.md`). [`ViewGuard::TENTH`] turns it on.
    fn default() -> Self {
        ViewGuard::NONE
    }
}
