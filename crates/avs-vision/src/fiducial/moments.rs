//! Sub-pixel measurement of one disk's image from its gray levels.
//!
//! The image of a disk is (up to blur) a uniformly filled ellipse. With `B(x)` the
//! background level and `F(x)` the disk level at pixel `x`, the ink fraction of a pixel is
//!
//! ```text
//!   w(x) = (B(x) - I(x)) / (B(x) - F(x))      (0 outside, 1 inside, the covered fraction on the edge)
//! ```
//!
//! which holds for either polarity and for any illumination that is locally affine in the
//! reflectance. `B` is a plane fitted (robustly) to a ring just outside the ellipse, `F` a
//! plane fitted to its core, or, when the core has too few pixels for a plane, `F = k B`
//! (illumination multiplies reflectance). Then over the ellipse grown by a gap that holds
//! the blur,
//!
//! ```text
//!   area = sum w,   centre = sum w x / area,   Sigma = sum w (x - c)(x - c)^T / area - I/12
//! ```
//!
//! (`I/12` is the box of one pixel). A symmetric blur moves neither the centroid nor the
//! area; it adds its variance to `Sigma`. The boundary conic is
//! `(x - c)^T (4 Sigma)^-1 (x - c) = 1`. The centre is the ellipse's centre, *not* the
//! projection of the disk's centre: [`avs_core::geometry::conic`] corrects for that.
//!
//! Only the pixels inside the outer ellipse are visited, row span by row span.

use super::Polarity;
use avs_core::geometry::{Mat3, PixelPoint};
use image::GrayImage;
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

/// How a disk is measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiskFitParams {
    /// Gap between the ellipse and the background ring, px (must hold the blur).
    pub gap_px: f64,
    /// Width of the background ring, px.
    pub ring_px: f64,
    /// Least `|B - F|` at the centre, gray levels.
    pub min_contrast: f64,
    /// Least fraction of the core's pixels that must be ink.
    pub min_fill: f64,
    /// Measure at most this many times, re-centring on the last estimate.
    pub iterations: usize,
}

impl Default for DiskFitParams {
    fn default() -> Self {
        Self {
            gap_px: 2.5,
            ring_px: 2.5,
            min_contrast: 12.0,
            min_fill: 0.85,
            iterations: 8,
        }
    }
}

/// Why a disk could not be measured.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum FitError {
    /// The measurement region leaves the image.
    #[error("the disk's neighbourhood leaves the image")]
    OutOfImage,
    /// Disk and background are too alike (or of the wrong polarity).
    #[error("contrast {contrast:.1} gray levels is too low")]
    LowContrast {
        /// Measured `B - F` (signed for the polarity), gray levels.
        contrast: f64,
    },
    /// The inside is not uniformly ink (a ring, a partly covered or merged blob).
    #[error("only {fill:.2} of the core is ink")]
    NotFilled {
        /// Fraction of core pixels with `w > 0.5`.
        fill: f64,
    },
    /// No positive area or covariance.
    #[error("degenerate moments")]
    Degenerate,
    /// The estimate kept moving (no single disk under the region).
    #[error("the measurement did not settle")]
    NotConverged,
}

/// A disk's image measured from gray levels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiskFit {
    /// Centre of the image ellipse (the ink centroid), px.
    pub center: PixelPoint,
    /// Second central moments of the ink, px^2 (pixel box removed, blur included).
    pub covariance: Matrix2<f64>,
    /// Ink area, px^2.
    pub area: f64,
    /// Background level `B` at the centre, gray levels.
    pub background: f64,
    /// `B - F` at the centre, signed for the polarity (positive = right polarity), gray levels.
    pub contrast: f64,
    /// Fraction of the core's pixels that are ink.
    pub fill: f64,
    /// Fraction of the background ring rejected as outliers (something else nearby).
    pub ring_outliers: f64,
}

impl DiskFit {
    /// The boundary conic `(x - c)^T (4 Sigma)^-1 (x - c) = 1` as a 3x3 symmetric matrix.
    pub(crate) fn conic(&self) -> Option<Mat3> {
        ellipse_conic(self.center, &self.covariance)
    }

    /// Area of the ellipse with these second moments: `4 pi sqrt(det Sigma)`.
    #[cfg(test)]
    pub(crate) fn moment_area(&self) -> f64 {
        4.0 * std::f64::consts::PI * self.covariance.determinant().max(0.0).sqrt()
    }
}

/// The boundary conic of the uniform ellipse with centre `c` and second moments `Sigma`.
pub(crate) fn ellipse_conic(c: PixelPoint, covariance: &Matrix2<f64>) -> Option<Mat3> {
    let m = (4.0 * covariance).try_inverse()?;
    let cv = Vector2::new(c.u, c.v);
    let mc = m * cv;
    Some(Matrix3::new(
        m[(0, 0)],
        m[(0, 1)],
        -mc[0],
        m[(1, 0)],
        m[(1, 1)],
        -mc[1],
        -mc[0],
        -mc[1],
        cv.dot(&mc) - 1.0,
    ))
}

/// `a + b du + c dv`, coordinates relative to the fit's centre.
#[derive(Debug, Clone, Copy, Default)]
struct Plane(Vector3<f64>);

impl Plane {
    fn at(&self, du: f64, dv: f64) -> f64 {
        self.0[0] + self.0[1] * du + self.0[2] * dv
    }

    /// Least squares through `(du, dv, gray)` samples, then once more without those
    /// farther than `max(3 sigma, floor)` (sigma from the median absolute residual).
    /// Returns the plane and the rejected fraction.
    fn fit_robust(samples: &[[f32; 3]], floor: f64) -> Option<(Plane, f64)> {
        let plane = Self::fit(samples.iter())?;
        let mut residuals: Vec<f32> = samples
            .iter()
            .map(|s| (s[2] as f64 - plane.at(s[0] as f64, s[1] as f64)).abs() as f32)
            .collect();
        let mid = residuals.len() / 2;
        let mad = *residuals.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1 as f64;
        let limit = (3.0 * 1.4826 * mad).max(floor);
        let kept = samples
            .iter()
            .filter(|s| (s[2] as f64 - plane.at(s[0] as f64, s[1] as f64)).abs() <= limit);
        let n_kept = kept.clone().count();
        if n_kept == samples.len() {
            return Some((plane, 0.0));
        }
        let rejected = 1.0 - n_kept as f64 / samples.len() as f64;
        Some((Self::fit(kept)?, rejected))
    }

    fn fit<'a>(samples: impl Iterator<Item = &'a [f32; 3]>) -> Option<Plane> {
        let mut ata = Matrix3::zeros();
        let mut atb = Vector3::zeros();
        for s in samples {
            let a = Vector3::new(1.0, s[0] as f64, s[1] as f64);
            ata += a * a.transpose();
            atb += a * s[2] as f64;
        }
        if ata[(0, 0)] < MIN_PLANE_SAMPLES {
            return None;
        }
        ata.try_inverse().map(|inv| Plane(inv * atb))
    }
}

/// Running least-squares sums for a plane `g = a + b du + c dv`.
#[derive(Debug, Clone, Copy, Default)]
struct PlaneSums {
    n: f64,
    u: f64,
    v: f64,
    uu: f64,
    uv: f64,
    vv: f64,
    g: f64,
    ug: f64,
    vg: f64,
}

impl PlaneSums {
    #[inline]
    fn add(&mut self, du: f64, dv: f64, g: f64) {
        self.n += 1.0;
        self.u += du;
        self.v += dv;
        self.uu += du * du;
        self.uv += du * dv;
        self.vv += dv * dv;
        self.g += g;
        self.ug += du * g;
        self.vg += dv * g;
    }

    fn solve(&self) -> Option<Plane> {
        if self.n < MIN_PLANE_SAMPLES {
            return None;
        }
        let ata = Matrix3::new(
            self.n, self.u, self.v, self.u, self.uu, self.uv, self.v, self.uv, self.vv,
        );
        ata.try_inverse()
            .map(|inv| Plane(inv * Vector3::new(self.g, self.ug, self.vg)))
    }
}

/// The `du` interval (relative to the centre) of `du, dv` with `[du dv] M [du dv]^T <= rho2`.
fn row_span(m: &Matrix2<f64>, dv: f64, rho2: f64) -> Option<(f64, f64)> {
    let b = m[(0, 1)] * dv;
    let disc = b * b - m[(0, 0)] * (m[(1, 1)] * dv * dv - rho2);
    if disc < 0.0 {
        return None;
    }
    let r = disc.sqrt();
    Some(((-b - r) / m[(0, 0)], (-b + r) / m[(0, 0)]))
}

/// The first passes of [`fit_disk`] move the region all the way to the new estimate; later
/// ones halfway.
const FULL_MOVES: usize = 3;
/// The measurement has settled when the centre moves by less than this, px,
const SETTLED_MOVE_PX: f64 = 0.03;
/// and the trace of `Sigma` changes by less than this fraction.
const SETTLED_GROWTH: f64 = 0.02;
/// Fewest samples a gray-level plane is fitted to.
const MIN_PLANE_SAMPLES: f64 = 6.0;

/// Measure the disk whose image is near the ellipse (`center`, `covariance`).
pub fn fit_disk(
    image: &GrayImage,
    center: PixelPoint,
    covariance: &Matrix2<f64>,
    polarity: Polarity,
    params: &DiskFitParams,
) -> Result<DiskFit, FitError> {
    // Re-centre until the region stops moving: a start off the disk truncates the first
    // estimates (too small, pulled towards the start), and each pass recovers more.
    // Past the first passes the region is moved only halfway, which damps the two-cycles
    // that pixel membership at the region's edge can cause.
    let (mut c, mut cov) = (center, *covariance);
    for pass in 0..params.iterations.max(1) {
        let fit = fit_once(image, c, &cov, polarity, params)?;
        let moved = (fit.center.u - c.u).hypot(fit.center.v - c.v);
        let grown = (fit.covariance.trace() / cov.trace() - 1.0).abs();
        if pass < FULL_MOVES {
            (c, cov) = (fit.center, fit.covariance);
        } else {
            c = PixelPoint::new(0.5 * (c.u + fit.center.u), 0.5 * (c.v + fit.center.v));
            cov = 0.5 * (cov + fit.covariance);
        }
        // Settled. (Stopping earlier, with the region a fraction of the gap off, is as good
        // for a sharp disk, but not for a smeared one the region truncates.)
        if moved < SETTLED_MOVE_PX && grown < SETTLED_GROWTH {
            // Judged once centred.
            if fit.fill < params.min_fill {
                return Err(FitError::NotFilled { fill: fit.fill });
            }
            return Ok(fit);
        }
    }
    Err(FitError::NotConverged)
}

/// The boundary ellipse `4 Sigma` must have both eigenvalues above this, px^2 (semi-axes
/// of half a pixel at least).
const MIN_BOUNDARY_EIGENVALUE: f64 = 0.25;
/// The core is the ellipse shrunk by the gap, but by at most this fraction of its minor
/// semi-axis.
const MAX_CORE_SHRINK: f64 = 0.6;
/// The background plane's robust refit keeps ring samples within `max(3 sigma, this)` of
/// the first plane, gray levels.
const RING_OUTLIER_FLOOR: f64 = 6.0;
/// Least fraction of the background ring that must lie inside the image: a disk near the
/// border is measured from the part of its ring the image holds, as long as the plane
/// `B` is fitted to a good part of the way round.
const MIN_RING_INSIDE: f64 = 0.6;
/// Near the border, the part of the gap that must be inside the image beyond the ellipse,
/// px: the blurred edge's inner tail. What the border cuts of the gap beyond it is the
/// edge's faint outer tail.
const MIN_EDGE_BAND_PX: f64 = 1.0;
/// With at least this many core pixels the disk level `F` is a plane fitted to the core;
/// with fewer, `F = k B`.
const CORE_PLANE_PIXELS: f64 = 40.0;
/// A pixel's weight is defined only where `B - F` (signed) is at least this fraction of
/// `min_contrast`.
const MIN_STEP_FRACTION: f64 = 0.5;
/// A core pixel counts as ink for the fill when its weight exceeds this.
const FILL_WEIGHT: f64 = 0.5;
/// A core pixel is solid ink when its weight exceeds this,
const SOLID_WEIGHT: f64 = 0.85;
/// and the core is summed in closed form when more than this fraction of it is solid.
const SOLID_CORE_FRACTION: f64 = 0.98;

/// One measurement of the disk near the ellipse (`c`, `covariance`): the ring's and the
/// core's samples ([`sample_ring_and_core`]), the levels `B` and `F`
/// ([`background_and_disk_levels`]), the contrast and fill tests, then the ink moments
/// ([`ink_moments`]) and from them the centre, area and `Sigma` (module doc).
fn fit_once(
    image: &GrayImage,
    c: PixelPoint,
    covariance: &Matrix2<f64>,
    polarity: Polarity,
    params: &DiskFitParams,
) -> Result<DiskFit, FitError> {
    let regions = Regions::new(image, c, covariance, params)?;
    let (ring, core_sums, core) = sample_ring_and_core(image, &regions);
    if (ring.len() as f64) < MIN_RING_INSIDE * regions.ring_area {
        return Err(FitError::OutOfImage);
    }
    let sign = match polarity {
        Polarity::Dark => 1.0,
        Polarity::Light => -1.0,
    };
    let (background, ring_outliers, foreground) = background_and_disk_levels(&ring, &core_sums, &core)?;
    let contrast = sign * (background.at(0.0, 0.0) - foreground.at(0.0, 0.0));
    if !(contrast >= params.min_contrast) {
        return Err(FitError::LowContrast { contrast });
    }

    let min_step = MIN_STEP_FRACTION * params.min_contrast;
    let weight = |du: f64, dv: f64, g: f64| {
        let bg = background.at(du, dv);
        let step = bg - foreground.at(du, dv);
        (sign * step >= min_step).then(|| (bg - g) / step)
    };
    let fraction_above = |limit: f64| {
        core.iter()
            .filter(|s| weight(s[0] as f64, s[1] as f64, s[2] as f64).is_some_and(|wt| wt > limit))
            .count() as f64
            / core.len() as f64
    };
    let fill = fraction_above(FILL_WEIGHT);
    // A smeared or partly covered disk has a core that is not all ink: it is visited
    // pixel by pixel too.
    let closed_core = fraction_above(SOLID_WEIGHT) > SOLID_CORE_FRACTION;
    let m = ink_moments(image, &regions, &weight, closed_core);
    if !(m.s0 > 1.0) {
        return Err(FitError::Degenerate);
    }
    let (mu, mv) = (m.su / m.s0, m.sv / m.s0);
    let box_var = 1.0 / 12.0;
    let covariance = Matrix2::new(
        m.suu / m.s0 - mu * mu - box_var,
        m.suv / m.s0 - mu * mv,
        m.suv / m.s0 - mu * mv,
        m.svv / m.s0 - mv * mv - box_var,
    );
    if !(covariance.determinant() > 0.0 && covariance[(0, 0)] > 0.0) {
        return Err(FitError::Degenerate);
    }
    Ok(DiskFit {
        center: PixelPoint::new(c.u + mu, c.v + mv),
        covariance,
        area: m.s0,
        background: background.at(mu, mv),
        contrast,
        fill,
        ring_outliers,
    })
}

/// The regions of one measurement around the centre `c`, as `[du dv] M [du dv]^T <= 1`.
///
/// The boundary ellipse has semi-axes `a >= b` along the eigenvectors of `4 Sigma`. The
/// regions are that ellipse with both semi-axes grown (or shrunk) by a fixed number of
/// pixels, so that the margins are pixels wide all round, also on a steep view.
struct Regions {
    c: PixelPoint,
    /// Grown by the gap: the ink is summed inside.
    inner: Matrix2<f64>,
    /// Grown by the gap and the ring: the background ring lies between `inner` and it.
    outer: Matrix2<f64>,
    /// Shrunk by the gap (at most [`MAX_CORE_SHRINK`] of the minor semi-axis): the core.
    core: Matrix2<f64>,
    /// The rows `v0..=v1` the outer ellipse spans inside the image.
    rows: (i64, i64),
    /// The image's width, px.
    width: i64,
    /// The ring's area, px^2, of which the image holds at least [`MIN_RING_INSIDE`].
    ring_area: f64,
}

/// The pixel box `(u0, v0, u1, v1)` around the ellipse `[du dv] M [du dv]^T <= 1` at `c`.
fn bounding_box(c: PixelPoint, m: &Matrix2<f64>) -> Result<(i64, i64, i64, i64), FitError> {
    let extent = m.try_inverse().ok_or(FitError::Degenerate)?;
    let (ext_u, ext_v) = (extent[(0, 0)].sqrt(), extent[(1, 1)].sqrt());
    Ok((
        (c.u - ext_u).floor() as i64,
        (c.v - ext_v).floor() as i64,
        (c.u + ext_u).ceil() as i64,
        (c.v + ext_v).ceil() as i64,
    ))
}

impl Regions {
    /// The regions, if the ellipse is not degenerate and the ellipse grown by
    /// [`MIN_EDGE_BAND_PX`] is inside the image (the rest of the gap and the ring may be cut
    /// by the border: see [`MIN_RING_INSIDE`]).
    fn new(
        image: &GrayImage,
        c: PixelPoint,
        covariance: &Matrix2<f64>,
        params: &DiskFitParams,
    ) -> Result<Regions, FitError> {
        let boundary = 4.0 * covariance;
        let eig = avs_core::geometry::symmetric_eigen(boundary).ok_or(FitError::Degenerate)?;
        let (l0, l1) = (eig.eigenvalues[0], eig.eigenvalues[1]);
        if !(l0.min(l1) > MIN_BOUNDARY_EIGENVALUE) || !c.u.is_finite() || !c.v.is_finite() {
            return Err(FitError::Degenerate);
        }
        let (s0_axis, s1_axis) = (l0.sqrt(), l1.sqrt());
        let vecs = eig.eigenvectors;
        // `[du dv] M [du dv]^T <= 1` for the ellipse with semi-axes grown by `g`.
        let grown = |g: f64| -> Matrix2<f64> {
            let d = Matrix2::new(1.0 / (s0_axis + g).powi(2), 0.0, 0.0, 1.0 / (s1_axis + g).powi(2));
            vecs * d * vecs.transpose()
        };
        let shrink = params.gap_px.min(MAX_CORE_SHRINK * s0_axis.min(s1_axis));
        let inner = grown(params.gap_px);
        let outer = grown(params.gap_px + params.ring_px);
        let core = grown(-shrink);
        let (w, h) = (image.width() as i64, image.height() as i64);
        // The ink must be whole, with [`MIN_EDGE_BAND_PX`] of its gap; the rest of the gap
        // and the ring may be cut by the image's border (their samples are those inside).
        let band = params.gap_px.min(MIN_EDGE_BAND_PX);
        let (iu0, iv0, iu1, iv1) = bounding_box(c, &grown(band))?;
        if iu0 < 0 || iv0 < 0 || iu1 >= w || iv1 >= h {
            return Err(FitError::OutOfImage);
        }
        let (_, v0, _, v1) = bounding_box(c, &outer)?;
        let ring_area = std::f64::consts::PI
            * ((s0_axis + params.gap_px + params.ring_px) * (s1_axis + params.gap_px + params.ring_px)
                - (s0_axis + params.gap_px) * (s1_axis + params.gap_px));
        Ok(Regions {
            c,
            inner,
            outer,
            core,
            rows: (v0.max(0), v1.min(h - 1)),
            width: w,
            ring_area,
        })
    }

    /// The columns of the row `dv` (relative to the centre) inside `m`, within the image.
    fn span(&self, m: &Matrix2<f64>, dv: f64) -> Option<(i64, i64)> {
        row_span(m, dv, 1.0).map(|(a, b)| {
            (
                ((self.c.u + a).ceil() as i64).max(0),
                ((self.c.u + b).floor() as i64).min(self.width - 1),
            )
        })
    }
}

/// Pass 1: the background ring's samples `(du, dv, gray)`, and the core's: every core
/// pixel enters the disk-level plane's sums; every other one of every other row is kept
/// to judge the fill (and whether the core can be summed in closed form).
fn sample_ring_and_core(image: &GrayImage, r: &Regions) -> (Vec<[f32; 3]>, PlaneSums, Vec<[f32; 3]>) {
    let (c, w) = (r.c, r.width);
    let raw = image.as_raw();
    let gray = |u: i64, v: i64| raw[(v * w + u) as usize] as f64;
    let mut ring: Vec<[f32; 3]> = Vec::with_capacity(512);
    let mut core_sums = PlaneSums::default();
    let mut core: Vec<[f32; 3]> = Vec::with_capacity(256);
    for v in r.rows.0..=r.rows.1 {
        let dv = v as f64 - c.v;
        let Some((ua, ub)) = r.span(&r.outer, dv) else { continue };
        let (ia, ib) = r.span(&r.inner, dv).unwrap_or((ub + 1, ub));
        let sample = |u: i64| [(u as f64 - c.u) as f32, dv as f32, gray(u, v) as f32];
        ring.extend((ua..ia.min(ub + 1)).map(sample));
        ring.extend((ib.max(ua - 1) + 1..=ub).map(sample));
        if let Some((ca, cb)) = r.span(&r.core, dv) {
            for u in ca..=cb {
                core_sums.add(u as f64 - c.u, dv, gray(u, v));
            }
            if v % 2 == 0 {
                core.extend((ca + (ca & 1)..=cb).step_by(2).map(sample));
            }
        }
    }
    (ring, core_sums, core)
}

/// The background plane `B` fitted robustly to the ring (with the fraction of the ring
/// it rejected), and the disk level `F`: a plane fitted to the core when it has
/// [`CORE_PLANE_PIXELS`] pixels, else `F = k B` with `k` the core's mean gray over `B`'s
/// mean there (illumination multiplies reflectance).
fn background_and_disk_levels(
    ring: &[[f32; 3]],
    core_sums: &PlaneSums,
    core: &[[f32; 3]],
) -> Result<(Plane, f64, Plane), FitError> {
    let (background, ring_outliers) = Plane::fit_robust(ring, RING_OUTLIER_FLOOR).ok_or(FitError::Degenerate)?;
    if core.is_empty() {
        return Err(FitError::Degenerate);
    }
    let foreground = if core_sums.n >= CORE_PLANE_PIXELS {
        core_sums.solve().ok_or(FitError::Degenerate)?
    } else {
        // `B` is a plane, so its mean over the core is its value at the core's centroid.
        let n = core_sums.n;
        let mean_b = background.at(core_sums.u / n, core_sums.v / n);
        if mean_b.abs() < 1e-6 {
            return Err(FitError::LowContrast { contrast: 0.0 });
        }
        Plane(background.0 * (core_sums.g / n / mean_b))
    };
    Ok((background, ring_outliers, foreground))
}

/// Sums of `w`, `w du`, `w dv`, `w du^2`, `w du dv`, `w dv^2` over the ink, relative to
/// the region's centre.
#[derive(Debug, Clone, Copy, Default)]
struct InkMoments {
    s0: f64,
    su: f64,
    sv: f64,
    suu: f64,
    suv: f64,
    svv: f64,
}

/// Pass 2: ink moments over the ellipse grown by the gap, with the weight
/// `w = (B - I) / (B - F)` (`weight(du, dv, gray)`). When the core is all ink
/// (`closed_core`) it is summed in closed form with `w = 1`: `F` is fitted to the core, so
/// its residuals (the core's deviations of `w` from 1) have zero sum and zero first
/// moments, and only the edge band between core and gap is visited pixel by pixel.
fn ink_moments(
    image: &GrayImage,
    r: &Regions,
    weight: &impl Fn(f64, f64, f64) -> Option<f64>,
    closed_core: bool,
) -> InkMoments {
    let (c, w) = (r.c, r.width);
    let raw = image.as_raw();
    let gray = |u: i64, v: i64| raw[(v * w + u) as usize] as f64;
    let mut m = InkMoments::default();
    for v in r.rows.0..=r.rows.1 {
        let dv = v as f64 - c.v;
        let Some((ua, ub)) = r.span(&r.inner, dv) else { continue };
        let (ca, cb) = match r.span(&r.core, dv) {
            Some((ca, cb)) if closed_core && ca <= cb => (ca.max(ua), cb.min(ub)),
            _ => (ub + 1, ub),
        };
        let mut pixel = |u: i64| {
            let du = u as f64 - c.u;
            if let Some(wt) = weight(du, dv, gray(u, v)) {
                m.s0 += wt;
                m.su += wt * du;
                m.sv += wt * dv;
                m.suu += wt * du * du;
                m.suv += wt * du * dv;
                m.svv += wt * dv * dv;
            }
        };
        (ua..ca.min(ub + 1)).for_each(&mut pixel);
        (cb.max(ua - 1) + 1..=ub).for_each(&mut pixel);
        if ca <= cb {
            // sum over u in [ca, cb] of 1, du, du^2 with du = u - c.u.
            let (p, q) = (ca as f64, cb as f64);
            let n = q - p + 1.0;
            let s1 = 0.5 * (p + q) * n;
            let s2 = (q * (q + 1.0) * (2.0 * q + 1.0) - (p - 1.0) * p * (2.0 * p - 1.0)) / 6.0;
            let sdu = s1 - n * c.u;
            let sdu2 = s2 - 2.0 * c.u * s1 + n * c.u * c.u;
            m.s0 += n;
            m.su += sdu;
            m.sv += n * dv;
            m.suu += sdu2;
            m.suv += dv * sdu;
            m.svv += n * dv * dv;
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An anti-aliased ellipse (16x16 supersampled) on a background with a linear light ramp.
    fn ellipse_image(c: (f64, f64), axes: (f64, f64), angle: f64, ramp: f64, polarity: Polarity) -> GrayImage {
        let (s, co) = angle.sin_cos();
        let (bg, ink) = match polarity {
            Polarity::Dark => (220.0, 30.0),
            Polarity::Light => (25.0, 210.0),
        };
        GrayImage::from_fn(120, 100, |u, v| {
            let mut cover = 0.0;
            for j in 0..16 {
                for i in 0..16 {
                    let x = u as f64 - 0.5 + (i as f64 + 0.5) / 16.0 - c.0;
                    let y = v as f64 - 0.5 + (j as f64 + 0.5) / 16.0 - c.1;
                    let (a, b) = (co * x + s * y, -s * x + co * y);
                    if (a / axes.0).powi(2) + (b / axes.1).powi(2) <= 1.0 {
                        cover += 1.0 / 256.0;
                    }
                }
            }
            let light = 1.0 + ramp * (u as f64 - 60.0);
            image::Luma([((bg + (ink - bg) * cover) * light).round().clamp(0.0, 255.0) as u8])
        })
    }

    #[test]
    fn centre_area_and_moments_of_an_ellipse_under_a_light_ramp() {
        for polarity in [Polarity::Dark, Polarity::Light] {
            for (c, axes, angle) in [
                ((50.3, 47.8), (14.0, 9.0), 0.4),
                ((61.71, 52.06), (6.0, 5.0), -1.1),
                ((55.5, 50.25), (25.0, 12.0), 2.0),
            ] {
                // 0.4% per pixel: across a 50-pixel disk the light changes by 20%.
                let img = ellipse_image(c, axes, angle, 0.004, polarity);
                // A start like an outline's: 10% off in size, 0.1 rad off in angle, 0.7 px off.
                let rot = nalgebra::Rotation2::new(angle + 0.1).into_inner();
                let guess =
                    rot * Matrix2::new(axes.0 * axes.0 / 4.9, 0.0, 0.0, axes.1 * axes.1 / 3.4) * rot.transpose();
                let fit = fit_disk(
                    &img,
                    PixelPoint::new(c.0 + 0.6, c.1 - 0.4),
                    &guess,
                    polarity,
                    &DiskFitParams::default(),
                )
                .unwrap_or_else(|e| panic!("{polarity:?} {axes:?}: {e}"));
                let err = (fit.center.u - c.0).hypot(fit.center.v - c.1);
                assert!(err < 0.02, "{polarity:?} {axes:?}: centre off by {err}");
                let area = std::f64::consts::PI * axes.0 * axes.1;
                assert!((fit.area / area - 1.0).abs() < 0.01, "area {} vs {area}", fit.area);
                assert!((fit.moment_area() / area - 1.0).abs() < 0.02);
                assert!(fit.fill > 0.99 && fit.ring_outliers < 0.01);
            }
        }
    }

    #[test]
    fn a_disk_whose_ring_the_border_cuts_is_measured_from_the_rest_of_the_ring() {
        // Radius 12 under a 0.4%/px ramp: the ring (gap 2.5, width 2.5) reaches 17 px from
        // the centre. At 15.5 px from the left border a part of the ring is cut, at 13.6 px
        // also a part of the gap; at 12.5 px the ink comes within a pixel of the border.
        let cov = Matrix2::identity() * (12.0f64 * 12.0 / 4.0);
        let params = DiskFitParams::default();
        for polarity in [Polarity::Dark, Polarity::Light] {
            for c in [(15.5, 50.2), (14.9, 37.3), (13.6, 44.1)] {
                let img = ellipse_image(c, (12.0, 12.0), 0.0, 0.004, polarity);
                let fit = fit_disk(&img, PixelPoint::new(c.0 + 0.5, c.1 - 0.3), &cov, polarity, &params)
                    .unwrap_or_else(|e| panic!("{polarity:?} at {c:?}: {e}"));
                let err = (fit.center.u - c.0).hypot(fit.center.v - c.1);
                assert!(err < 0.03, "{polarity:?} at {c:?}: centre off by {err}");
                let area = std::f64::consts::PI * 144.0;
                assert!((fit.area / area - 1.0).abs() < 0.01, "area {} vs {area}", fit.area);
            }
            let img = ellipse_image((12.5, 50.0), (12.0, 12.0), 0.0, 0.004, polarity);
            assert_eq!(
                fit_disk(&img, PixelPoint::new(12.5, 50.0), &cov, polarity, &params),
                Err(FitError::OutOfImage)
            );
        }
    }

    #[test]
    fn a_ring_is_not_a_disk_and_wrong_polarity_has_no_contrast() {
        let outer = ellipse_image((60.0, 50.0), (15.0, 15.0), 0.0, 0.0, Polarity::Dark);
        let inner = ellipse_image((60.0, 50.0), (8.0, 8.0), 0.0, 0.0, Polarity::Dark);
        // Outer disk with a light hole.
        let ring = GrayImage::from_fn(120, 100, |u, v| {
            let (o, i) = (outer.get_pixel(u, v)[0] as i32, inner.get_pixel(u, v)[0] as i32);
            image::Luma([(o + (220 - i)).clamp(0, 255) as u8])
        });
        let cov = Matrix2::identity() * (15.0f64 * 15.0 / 4.0);
        let p = DiskFitParams::default();
        let c = PixelPoint::new(60.0, 50.0);
        assert!(matches!(
            fit_disk(&ring, c, &cov, Polarity::Dark, &p),
            Err(FitError::NotFilled { .. })
        ));
        assert!(matches!(
            fit_disk(&outer, c, &cov, Polarity::Light, &p),
            Err(FitError::LowContrast { .. })
        ));
        assert_eq!(
            fit_disk(&outer, PixelPoint::new(3.0, 50.0), &cov, Polarity::Dark, &p),
            Err(FitError::OutOfImage)
        );
    }
}
