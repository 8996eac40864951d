//! Sub-pixel straight edges, shared by the stages that measure them (the marker's border in
//! `target`, the scene's line segments in `vanishing`): bilinear sampling, the
//! area-under-step edge locator and a robust total-least-squares line.
//!
//! Across a straight step from `I_0` to `I_1` blurred by any symmetric PSF, sampled on
//! `t in [-w, w]` with only this edge inside, the edge sits at
//!
//! ```text
//!   t_e = w - integral_{-w}^{w} (I(t) - I_0) / (I_1 - I_0) dt
//! ```
//!
//! (the area under the normalized step). Unlike a gradient-peak fit it has no bias for a
//! symmetric blur and uses every sample, so noise averages down.

use crate::geometry::{PixelPoint, Vec3};
use image::GrayImage;

/// Bilinear gray level at a sub-pixel position; `None` outside the image.
#[inline]
pub fn bilinear(image: &GrayImage, p: PixelPoint) -> Option<f64> {
    let (w, h) = (image.width() as i64, image.height() as i64);
    // `as` truncates toward zero, which is the floor for the non-negative coordinates
    // kept here (and much cheaper than `floor` without SSE4.1).
    if !(p.u >= 0.0 && p.v >= 0.0 && p.u < (w - 1) as f64 && p.v < (h - 1) as f64) {
        return None;
    }
    let (u0, v0) = (p.u as i64, p.v as i64);
    let (fu, fv) = (p.u - u0 as f64, p.v - v0 as f64);
    let raw = image.as_raw();
    let k = (v0 * w + u0) as usize;
    let (g00, g01) = (raw[k] as f64, raw[k + 1] as f64);
    let (g10, g11) = (raw[k + w as usize] as f64, raw[k + w as usize + 1] as f64);
    Some((1.0 - fv) * ((1.0 - fu) * g00 + fu * g01) + fv * ((1.0 - fu) * g10 + fu * g11))
}

/// A step edge located on a profile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepEdge {
    /// Position along the profile from its centre, in profile units.
    pub offset: f64,
    /// `I_1 - I_0` (end level minus start level), gray levels; its sign is the polarity.
    pub contrast: f64,
}

/// The step edge of `profile` (samples `step` apart, centred on the middle sample) by the
/// area under the normalized step; end levels from the outer fifth of each half. `None`
/// when the contrast is below `min_contrast` or the edge falls outside the profile.
pub fn locate_step(profile: &[f64], step: f64, min_contrast: f64) -> Option<StepEdge> {
    let n = profile.len();
    if n < 5 {
        return None;
    }
    let half = (n - 1) as f64 * 0.5 * step;
    let tail = (((n - 1) / 2) as f64 * 0.2).ceil().max(1.0) as usize;
    let start = profile[..tail].iter().sum::<f64>() / tail as f64;
    let end = profile[n - tail..].iter().sum::<f64>() / tail as f64;
    let contrast = end - start;
    if !(contrast.abs() >= min_contrast) {
        return None;
    }
    // Trapezoid integral of the normalized step over [-w, w].
    let mut area = 0.0;
    for pair in profile.windows(2) {
        area += 0.5 * ((pair[0] - start) + (pair[1] - start)) / contrast * step;
    }
    let offset = half - area;
    (offset.abs() < half).then_some(StepEdge { offset, contrast })
}

/// The step edge of a long profile (samples `step` apart, centred on the middle sample)
/// nearest the strongest gradient within `search` of the centre, by the area under the
/// step in a window **centred on the edge** and narrower than the gap to the neighbouring
/// edges (at most `max_half_width`).
///
/// A window that cuts the blurred step asymmetrically, or takes in part of the next edge
/// (thin bands, which narrow along a receding stripe), biases the area estimate; centring
/// it by iteration and keeping it within half the distance to the next gradient peak on
/// either side removes both. Windows are resampled from the profile by linear
/// interpolation. `None` without a clear edge of at least `min_contrast`.
pub fn locate_edge(
    profile: &[f64],
    step: f64,
    search: f64,
    max_half_width: f64,
    min_contrast: f64,
) -> Option<StepEdge> {
    let n = profile.len();
    if n < 7 {
        return None;
    }
    let mid = (n - 1) / 2;
    let grad = |i: usize| profile[i + 1] - profile[i - 1];
    let reach = ((search / step).round() as usize).min(mid - 1);
    let (mut peak, mut best) = (mid, 0.0f64);
    for i in mid - reach..=mid + reach {
        if grad(i).abs() > best {
            best = grad(i).abs();
            peak = i;
        }
    }
    if !(best > 0.0) {
        return None;
    }
    let sign = grad(peak).signum();
    // Distance to the next edge on either side: the first local maximum of |gradient|
    // beyond the main peak's flank that is at least a fifth of it.
    let neighbour = |dir: i64| -> f64 {
        let mut i = peak as i64;
        let mut falling = true;
        loop {
            i += dir;
            if i < 1 || i as usize >= n - 1 {
                return (i - peak as i64).abs() as f64 * step;
            }
            let g = grad(i as usize).abs();
            let previous = grad((i - dir) as usize).abs();
            if falling {
                if g > previous {
                    falling = false;
                }
            } else if g < previous && previous >= 0.2 * best {
                return ((i - dir) - peak as i64).abs() as f64 * step;
            }
        }
    };
    let gap = neighbour(-1).min(neighbour(1));
    let half = (0.5 * gap).min(max_half_width);
    if !(half >= 1.0) {
        return None;
    }
    let count = (2 * (half / step).floor() as usize + 1).min(MAX_WINDOW);
    let mut storage = [0.0; MAX_WINDOW];
    let window = &mut storage[..count];
    let mut centre = (peak as f64 - mid as f64) * step;
    let mut contrast = 0.0;
    for _ in 0..4 {
        // The window's samples sit a whole number of profile steps apart, so they share
        // one interpolation fraction.
        let first = centre / step + mid as f64 - ((count - 1) / 2) as f64;
        if !(first >= 0.0 && first + ((count - 1) as f64) < (n - 1) as f64) {
            return None;
        }
        let base = first as usize;
        let f = first - base as f64;
        for (k, slot) in window.iter_mut().enumerate() {
            *slot = profile[base + k] * (1.0 - f) + profile[base + k + 1] * f;
        }
        let e = locate_step(window, step, min_contrast)?;
        if e.contrast.signum() != sign {
            return None;
        }
        centre += e.offset;
        contrast = e.contrast;
        if e.offset.abs() < 0.005 {
            break;
        }
    }
    (centre.abs() <= search + half).then_some(StepEdge {
        offset: centre,
        contrast,
    })
}

/// Most samples in a [`locate_edge`] window (an odd number).
const MAX_WINDOW: usize = 63;

/// A line `n . x = c` with unit normal `n`, in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Line2 {
    /// Unit normal.
    pub n: (f64, f64),
    /// Offset.
    pub c: f64,
}

impl Line2 {
    /// Total least squares through points; `None` if fewer than two.
    pub fn fit(points: &[(f64, f64)]) -> Option<Line2> {
        if points.len() < 2 {
            return None;
        }
        let k = points.len() as f64;
        let (mx, my) = points.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0 / k, a.1 + p.1 / k));
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for p in points {
            let (dx, dy) = (p.0 - mx, p.1 - my);
            sxx += dx * dx;
            sxy += dx * dy;
            syy += dy * dy;
        }
        // Direction = eigenvector of the larger eigenvalue of the scatter matrix.
        let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        let n = (-angle.sin(), angle.cos());
        Some(Line2 {
            n,
            c: n.0 * mx + n.1 * my,
        })
    }

    /// Signed distance of a point.
    #[inline]
    pub fn distance(&self, p: (f64, f64)) -> f64 {
        self.n.0 * p.0 + self.n.1 * p.1 - self.c
    }

    /// Unit direction `(n_2, -n_1)`.
    pub fn direction(&self) -> (f64, f64) {
        (self.n.1, -self.n.0)
    }

    /// Homogeneous line `l` with `l . [u, v, 1] = ` signed distance.
    pub fn homogeneous(&self) -> Vec3 {
        Vec3::new(self.n.0, self.n.1, -self.c)
    }

    /// Foot of the perpendicular from `p`.
    pub fn project(&self, p: PixelPoint) -> PixelPoint {
        let d = self.distance((p.u, p.v));
        PixelPoint::new(p.u - d * self.n.0, p.v - d * self.n.1)
    }

    /// Where two lines meet; `None` if (nearly) parallel.
    pub fn meet(&self, other: &Line2) -> Option<PixelPoint> {
        let x = self.homogeneous().cross(&other.homogeneous());
        (x[2].abs() > 1e-9).then(|| PixelPoint::new(x[0] / x[2], x[1] / x[2]))
    }
}

/// A line fitted to edge points, once more without outliers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineFit {
    /// The line.
    pub line: Line2,
    /// RMS distance of the kept points, px.
    pub rms: f64,
    /// Points kept.
    pub kept: usize,
}

/// TLS line through `points`, refitted without the points farther than
/// `max(3 * 1.4826 * MAD, floor)` (a speck of dirt, a reflection, a crossing edge).
pub fn fit_line_robust(points: &[(f64, f64)], floor: f64) -> Option<LineFit> {
    let mut line = Line2::fit(points)?;
    let mut dist: Vec<f64> = points.iter().map(|p| line.distance(*p).abs()).collect();
    let mid = dist.len() / 2;
    let mad = *dist.select_nth_unstable_by(mid, |x, y| x.total_cmp(y)).1;
    let limit = (3.0 * 1.4826 * mad).max(floor);
    let kept: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|p| line.distance(*p).abs() <= limit)
        .collect();
    if kept.len() >= 2 && kept.len() < points.len() {
        line = Line2::fit(&kept)?;
    }
    let rms = (kept.iter().map(|p| line.distance(*p).powi(2)).sum::<f64>() / kept.len().max(1) as f64).sqrt();
    Some(LineFit {
        line,
        rms,
        kept: kept.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_locator_finds_a_blurred_step_of_either_polarity() {
        // A step at t = 0.37 blurred into a linear ramp of width 2 (symmetric PSF).
        let step = 0.5;
        let at = |t: f64, lo: f64, hi: f64| {
            let s = ((t - 0.37) / 2.0 + 0.5).clamp(0.0, 1.0);
            lo + (hi - lo) * s
        };
        for (lo, hi) in [(40.0, 200.0), (210.0, 30.0)] {
            let profile: Vec<f64> = (-8..=8).map(|i| at(i as f64 * step, lo, hi)).collect();
            let e = locate_step(&profile, step, 10.0).unwrap();
            assert!((e.offset - 0.37).abs() < 1e-9, "{e:?}");
            assert!((e.contrast - (hi - lo)).abs() < 1e-9);
        }
        let flat = vec![100.0; 17];
        assert!(locate_step(&flat, step, 10.0).is_none());
    }

    /// A blurred band profile: edges at `a` (rising) and `b` (falling), Gaussian blur `sigma`.
    fn band(t: f64, a: f64, b: f64, sigma: f64) -> f64 {
        let phi = |x: f64| 0.5 * (1.0 + erf(x / (sigma * std::f64::consts::SQRT_2)));
        40.0 + 160.0 * (phi(t - a) - phi(t - b))
    }

    fn erf(x: f64) -> f64 {
        // Abramowitz-Stegun 7.1.26 (|error| < 1.5e-7).
        let t = 1.0 / (1.0 + 0.327_591_1 * x.abs());
        let y = 1.0
            - (((((1.061_405_429 * t - 1.453_152_027) * t) + 1.421_413_741) * t - 0.284_496_736) * t + 0.254_829_592)
                * t
                * (-x * x).exp();
        y.copysign(x)
    }

    #[test]
    fn edge_locator_is_unbiased_next_to_a_close_edge() {
        // A 3.2 px band (a fixed 3 px window would take in the far edge, a bias of tenths
        // of a pixel): the far edge's blur tail leaves under 0.02 px; an 8 px band, nothing.
        let step = 0.5;
        for (width, tolerance) in [(3.2, 0.02), (8.0, 0.002)] {
            for a in [-0.3, 0.0, 0.21, 0.45] {
                let profile: Vec<f64> = (-20..=20).map(|i| band(i as f64 * step, a, a + width, 0.7)).collect();
                let e = locate_edge(&profile, step, 1.0, 3.0, 10.0).unwrap();
                assert!(
                    (e.offset - a).abs() < tolerance,
                    "edge at {a}, band {width}: found {}",
                    e.offset
                );
                assert!(e.contrast > 0.0);
            }
        }
        // No edge: nothing.
        assert!(locate_edge(&[100.0; 41], step, 1.0, 3.0, 10.0).is_none());
    }

    #[test]
    fn robust_fit_ignores_an_outlier() {
        let mut pts: Vec<(f64, f64)> = (0..20).map(|i| (i as f64, 0.5 * i as f64 + 3.0)).collect();
        pts[7].1 += 4.0;
        let f = fit_line_robust(&pts, 0.1).unwrap();
        assert_eq!(f.kept, 19);
        assert!(f.rms < 1e-9);
        assert!(f.line.distance((10.0, 8.0)).abs() < 1e-9);
    }
}
