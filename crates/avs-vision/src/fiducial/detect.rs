//! Detection from scratch in a frame after the desired one: find the taught target
//! ([`TargetModel`]) with no other prior.
//!
//! Dots: every outer boundary of the thresholded frame whose area matches the ellipse of
//! its own second moments is a blob. Two blobs can be two of the dots if each lies, in
//! the other's ellipse metric, about as far as some two dots did in the desired image
//! (that distance is affine-invariant, so it changes only with perspective). Cliques of
//! four are ordered around their centroid; for each cyclic labelling, the homography `G`
//! of the desired points onto them predicts every dot's image conic `G^-T C*_k G^-1`, and
//! a quadruple is the target when all four measured ellipses agree with those
//! predictions in size and shape. The best few are measured from their gray levels
//! ([`super::moments`]) and scored again. Labels: the mark if the target has one, else the
//! labelling that fits best, else (a symmetric layout) the least rotation from the
//! reference. A marker is found by its dictionary and id.

use super::moments::{fit_disk, DiskFit};
use super::{
    least_rotation_shift, marker, DiskLayout, ModelKind, Params, PointQuality, Polarity, TargetError, TargetModel,
    MARK_FRACTION, MARK_RADIUS_RATIO,
};
use crate::bridge::blobs::{self, Outline, ThresholdParams};
use crate::edge::bilinear;
use crate::fiducial::moments::ellipse_conic;
use avs_core::geometry::conic::{circle_center_from_conic, ellipse_from_conic};
use avs_core::geometry::homography::square_to_quad;
use avs_core::geometry::{Mat3, PixelPoint, Vec3};
use image::GrayImage;
use nalgebra::{Matrix2, Vector3};

/// A target found in a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// `O_1..O_4`, labelled.
    pub points: [PixelPoint; 4],
    /// The disks' measurements, in label order (`None` for a marker).
    pub disks: Option<[DiskFit; 4]>,
    /// Per-point quality.
    pub quality: [PointQuality; 4],
    /// Candidate blobs considered.
    pub candidates: usize,
}

/// Find the taught target in `image`. `reference` holds labelled points the labels of a
/// symmetric target rotate least from (the last tracked frame); without one, the desired
/// image's points. A mark or a marker id labels regardless of the reference.
pub fn detect(
    image: &GrayImage,
    model: &TargetModel,
    params: &Params,
    reference: Option<&[PixelPoint; 4]>,
) -> Result<Detection, TargetError> {
    if image.width() < 16 || image.height() < 16 {
        return Err(TargetError::BadImage {
            width: image.width(),
            height: image.height(),
        });
    }
    match &model.kind {
        ModelKind::Disks { polarity, fits, marked } => {
            match DotModel::new(model, fits, *polarity, *marked) {
                Some(dots) => detect_disks(image, &dots, params, reference.unwrap_or(&model.points)),
                // No homography or conic to predict the dots with: nothing fits.
                None => Err(TargetError::NotFound {
                    candidates: blobs(image, *polarity, params)?.len(),
                }),
            }
        }
        ModelKind::Marker { dictionary, id, .. } => marker::detect_marker(image, *dictionary, *id),
    }
}

/// A blob of the thresholded frame that may be a dot.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Blob {
    pub center: PixelPoint,
    pub covariance: Matrix2<f64>,
    pub inverse: Matrix2<f64>,
    pub area: f64,
    /// The boundary conic of its moment ellipse.
    pub conic: Mat3,
}

/// The threshold window is at least this many pixels wide.
const MIN_THRESHOLD_WINDOW_PX: i32 = 15;
/// Outlines under this fraction of the area of a disk of `min_radius_px` are not read.
const MIN_AREA_FRACTION: f64 = 0.5;
/// A blob's area over that of the ellipse of its second moments (1 for a filled ellipse;
/// the boundary polygon is coarse).
const BLOB_FILL: std::ops::RangeInclusive<f64> = 0.82..=1.18;
/// The boundary polygon runs through pixel centres: about this much inside the edge, px.
const OUTLINE_INSET_PX: f64 = 0.5;
/// A blob's minor semi-axis (plus the inset) is at least this fraction of `min_radius_px`.
const MIN_MINOR_FRACTION: f64 = 0.5;
/// A blob's major semi-axis is at most this many times its minor one.
const MAX_BLOB_ELONGATION: f64 = 4.5;

/// Every blob of `polarity` in `image` that can be a dot.
pub(crate) fn blobs(image: &GrayImage, polarity: Polarity, params: &Params) -> Result<Vec<Blob>, TargetError> {
    let block = ((image.width() as f64 * params.threshold_window_frac).round() as i32).max(MIN_THRESHOLD_WINDOW_PX) | 1;
    let r = params.min_radius_px;
    let min_area = MIN_AREA_FRACTION * std::f64::consts::PI * r * r;
    let found = blobs::outlines(
        image,
        polarity,
        &ThresholdParams {
            block,
            offset: params.threshold_offset,
        },
        min_area,
    )?;
    let (w, h) = (image.width() as i32, image.height() as i32);
    Ok(found.into_iter().filter_map(|o| blob(&o, w, h, r)).collect())
}

fn blob(o: &Outline, w: i32, h: i32, min_radius: f64) -> Option<Blob> {
    if o.bbox.0 <= 0 || o.bbox.1 <= 0 || o.bbox.2 >= w - 1 || o.bbox.3 >= h - 1 {
        return None;
    }
    let det = o.covariance.determinant();
    if !(det > 0.0) {
        return None;
    }
    // A filled ellipse has exactly the area of the ellipse of its second moments.
    let fill = o.area / (4.0 * std::f64::consts::PI * det.sqrt());
    let eig = avs_core::geometry::symmetric_eigen(o.covariance)?.eigenvalues;
    let (minor, major) = (2.0 * eig.min().sqrt(), 2.0 * eig.max().sqrt());
    // The boundary polygon runs through pixel centres: about half a pixel inside.
    if !BLOB_FILL.contains(&fill)
        || minor + OUTLINE_INSET_PX < min_radius * MIN_MINOR_FRACTION
        || major > MAX_BLOB_ELONGATION * minor
    {
        return None;
    }
    Some(Blob {
        center: o.centroid,
        covariance: o.covariance,
        inverse: o.covariance.try_inverse()?,
        area: o.area,
        conic: ellipse_conic(o.centroid, &o.covariance)?,
    })
}

impl Blob {
    /// Mahalanobis distance of `other` from this blob, in this blob's ellipse metric.
    pub fn metric_distance(&self, other: &Blob) -> f64 {
        let d = nalgebra::Vector2::new(other.center.u - self.center.u, other.center.v - self.center.v);
        (d.transpose() * self.inverse * d)[0].sqrt()
    }
}

/// How far four measured ellipses (in label order) are from the predicted ones
/// (`predicted(k)`, computed only as far as needed): `None` if inconsistent beyond the
/// tolerances, else a score (lower is better). `log_scale_range` bounds the mean log size
/// ratio (measured over predicted, a fourth of the log of the determinant ratio),
/// `max_residual` each ellipse's deviation from that mean, `max_shape` each one's shape
/// mismatch. An ellipse of the wrong shape ends the test at once: most quadruples of
/// clutter fail at their first dot.
fn conic_consistency(
    predicted: impl Fn(usize) -> Option<Matrix2<f64>>,
    covariances: &[Matrix2<f64>; 4],
    log_scale_range: (f64, f64),
    max_residual: f64,
    max_shape: f64,
) -> Option<f64> {
    let mut logs = [0.0; 4];
    let mut shape = 0.0;
    for k in 0..4 {
        let m = predicted(k)?.try_inverse()? * covariances[k];
        let det = m.determinant();
        if !(det > 0.0) {
            return None;
        }
        let s = m.trace() / (2.0 * det.sqrt()) - 1.0;
        if s > max_shape {
            return None;
        }
        logs[k] = 0.25 * det.ln();
        shape += s;
    }
    let mean = logs.iter().sum::<f64>() / 4.0;
    if mean < log_scale_range.0 || mean > log_scale_range.1 {
        return None;
    }
    let mut resid = 0.0;
    for l in logs {
        if (l - mean).abs() > max_residual {
            return None;
        }
        resid += (l - mean).powi(2);
    }
    Some(resid + shape)
}

/// [`conic_consistency`] against a known layout: the dots' conics under the homography of
/// the layout's centres onto `centers` (in label order).
fn layout_consistency(
    centers: &[PixelPoint; 4],
    covariances: &[Matrix2<f64>; 4],
    layout: &DiskLayout,
    tolerances: ((f64, f64), f64, f64),
) -> Option<f64> {
    let plate = layout.corners.map(|(x, y)| PixelPoint::new(x, y));
    let h = square_to_quad(centers)? * square_to_quad(&plate)?.try_inverse()?;
    let predicted = |k: usize| {
        let conic = avs_core::geometry::conic::image_conic(&h, layout.corners[k], layout.radius)?;
        Some(ellipse_from_conic(&conic)?.1)
    };
    conic_consistency(predicted, covariances, tolerances.0, tolerances.1, tolerances.2)
}

/// The cyclic labellings `s` of four dots in convex order (label `k` is dot `(k + s) % 4`)
/// under which they agree with `layout` within `tolerances`, with their scores, best
/// first. A layout without symmetry has one labelling that fits; a rectangle two, a
/// square four.
pub(crate) fn layout_scores(
    centers: &[PixelPoint; 4],
    covariances: &[Matrix2<f64>; 4],
    layout: &DiskLayout,
    tolerances: ((f64, f64), f64, f64),
) -> Vec<(usize, f64)> {
    let mut scores: Vec<(usize, f64)> = (0..4)
        .filter_map(|s| {
            let shifted = |k: usize| (k + s) % 4;
            layout_consistency(
                &[0, 1, 2, 3].map(|k| centers[shifted(k)]),
                &[0, 1, 2, 3].map(|k| covariances[shifted(k)]),
                layout,
                tolerances,
            )
            .map(|score| (s, score))
        })
        .collect();
    scores.sort_by(|a, b| a.1.total_cmp(&b.1));
    scores
}

/// The labellings of `scores` (best first) about as good as the best: those the layout's
/// symmetry cannot tell apart.
pub(crate) fn equally_good(scores: &[(usize, f64)]) -> Vec<usize> {
    let Some(&(_, best)) = scores.first() else {
        return Vec::new();
    };
    scores
        .iter()
        .filter(|(_, score)| *score <= EQUAL_SCORE_FACTOR * best + SCORE_FLOOR)
        .map(|(s, _)| *s)
        .collect()
}

/// [`conic_consistency`] against the taught dots: their desired-image conics `C*_k`
/// carried by the homography `G` of the desired points onto `centers` (in label order),
/// `G^-T C*_k G^-1`.
fn model_consistency(
    dots: &DotModel,
    centers: &[PixelPoint; 4],
    covariances: &[Matrix2<f64>; 4],
    tolerances: ((f64, f64), f64, f64),
) -> Option<f64> {
    // G = (square to frame) (square to desired)^-1, as `TargetModel::homography_to`.
    let g_inv = (square_to_quad(centers)? * dots.square_from_desired).try_inverse()?;
    let g_inv_t = g_inv.transpose();
    let predicted = |k: usize| Some(ellipse_from_conic(&(g_inv_t * dots.conics[k] * g_inv))?.1);
    conic_consistency(predicted, covariances, tolerances.0, tolerances.1, tolerances.2)
}

/// Two blobs can be two of the dots when their metric distances lie within these factors
/// of the shortest and longest between the model's dots (perspective changes them).
pub(crate) const METRIC_RANGE_FACTORS: (f64, f64) = (0.35, 2.2);
/// Outline moments run through boundary pixel centres: a little small.
pub(crate) const OUTLINE_TOLERANCES: ((f64, f64), f64, f64) = ((-0.9, 0.3), 0.3, 0.08);
/// Gray-level fits.
pub(crate) const FIT_TOLERANCES: ((f64, f64), f64, f64) = ((-0.4, 0.6), 0.12, 0.04);
/// Labellings whose score is within this factor of the best one's (plus
/// [`SCORE_FLOOR`]) are equally good: the layout is symmetric for them.
const EQUAL_SCORE_FACTOR: f64 = 2.0;
/// Scores below this are measurement noise.
const SCORE_FLOOR: f64 = 2e-3;

/// Order four points around their centroid (increasing image angle: clockwise on
/// screen, the model's order as seen from the front); `None` unless strictly convex.
pub(crate) fn order_convex(points: [usize; 4], centers: &[PixelPoint]) -> Option<[usize; 4]> {
    let (mu, mv) = points
        .iter()
        .fold((0.0, 0.0), |a, &i| (a.0 + centers[i].u / 4.0, a.1 + centers[i].v / 4.0));
    let angle = points.map(|i| pseudo_angle(centers[i].u - mu, centers[i].v - mv));
    let mut order = [0, 1, 2, 3];
    order.sort_by(|&a, &b| angle[a].total_cmp(&angle[b]));
    let idx = order.map(|k| points[k]);
    for k in 0..4 {
        let (p0, p1, p2) = (centers[idx[k]], centers[idx[(k + 1) % 4]], centers[idx[(k + 2) % 4]]);
        let cross = (p1.u - p0.u) * (p2.v - p1.v) - (p1.v - p0.v) * (p2.u - p1.u);
        if !(cross > 0.0) {
            return None;
        }
    }
    Some(idx)
}

/// A pseudo-angle that orders directions as `atan2(dy, dx)` does on `(-pi, pi]`, with the
/// same cut (the negative `x` axis, `dy = -0.0` below it as for `atan2`), without a
/// transcendental call: `dx / (|dx| + |dy|)` runs from 1 to -1 over each half-plane. In
/// `[-2, 2]`. Up to rounding: directions within about 1e-16 rad of each other (and `dy =
/// ±0.0` on the positive `x` axis) may compare equal where `atan2` tells them apart, and
/// the origin gives 0. Neither changes [`order_convex`]: two vertices on one ray from
/// their centroid, or one at it, make four points that are not strictly convex.
fn pseudo_angle(dx: f64, dy: f64) -> f64 {
    let sum = dx.abs() + dy.abs();
    if !(sum > 0.0) {
        return 0.0;
    }
    let r = dx / sum;
    if dy.is_sign_negative() {
        r - 1.0
    } else {
        1.0 - r
    }
}

/// The range of metric distances (each dot from another in its ellipse metric) that two
/// blobs may be apart: the desired image's, widened for perspective.
fn metric_range(desired: &[DiskFit; 4]) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for a in desired {
        let inv = a.covariance.try_inverse()?;
        for b in desired {
            let d = nalgebra::Vector2::new(b.center.u - a.center.u, b.center.v - a.center.v);
            let m = (d.transpose() * inv * d)[0].sqrt();
            if m > 0.0 {
                lo = lo.min(m);
                hi = hi.max(m);
            }
        }
    }
    (lo.is_finite() && hi > 0.0).then_some((METRIC_RANGE_FACTORS.0 * lo, METRIC_RANGE_FACTORS.1 * hi))
}

/// The taught dots, as detection matches candidates against them.
#[derive(Debug, Clone, Copy)]
struct DotModel<'a> {
    model: &'a TargetModel,
    /// The dots as measured in the desired image, in label order.
    desired: &'a [DiskFit; 4],
    polarity: Polarity,
    /// Whether the `avs target` mark labels the dots.
    marked: bool,
    /// The inverse of the map of the unit square onto the desired points (every
    /// candidate's `G` shares it).
    square_from_desired: Mat3,
    /// The desired dots' boundary conics `C*_k`.
    conics: [Mat3; 4],
}

impl<'a> DotModel<'a> {
    /// `None` if the desired points or dots are degenerate (no `G` or `C*_k`).
    fn new(model: &'a TargetModel, desired: &'a [DiskFit; 4], polarity: Polarity, marked: bool) -> Option<Self> {
        let [c0, c1, c2, c3] = desired.each_ref().map(DiskFit::conic);
        Some(Self {
            model,
            desired,
            polarity,
            marked,
            square_from_desired: square_to_quad(&model.points)?.try_inverse()?,
            conics: [c0?, c1?, c2?, c3?],
        })
    }
}

/// Two blobs can be two of the dots only if their areas are within this factor (equal
/// dots at depths up to a factor 2 apart).
pub(crate) const MAX_AREA_RATIO: f64 = 8.0;
/// Quadruples measured from their gray levels, best outline scores first.
const MEASURED_QUADRUPLES: usize = 6;

/// The taught dots in `image`: candidate blobs ([`blobs`]), the pairs that can be two
/// dots ([`adjacency`]), quadruples scored by their outlines ([`outline_quadruples`]);
/// the best [`MEASURED_QUADRUPLES`] are measured from their gray levels and the first
/// with a labelling ([`labelling`]) is the detection, its points the projected centres.
fn detect_disks(
    image: &GrayImage,
    dots: &DotModel,
    params: &Params,
    reference: &[PixelPoint; 4],
) -> Result<Detection, TargetError> {
    let mut cands = blobs(image, dots.polarity, params)?;
    // Largest first: the cap on quadruples drops faint clutter, not the target.
    cands.sort_by(|a, b| b.area.total_cmp(&a.area));
    let n = cands.len();
    let not_found = TargetError::NotFound { candidates: n };
    let Some((lo, hi)) = metric_range(dots.desired) else {
        return Err(not_found);
    };
    let adjacent = adjacency(&cands, lo, hi);
    let scored = outline_quadruples(dots, &cands, &adjacent, params.max_quadruples);
    for (_, order) in scored.iter().take(MEASURED_QUADRUPLES) {
        let Some(fits) = measure(image, order.map(|q| cands[q]), dots.polarity, params) else {
            continue;
        };
        let Some(shift) = labelling(image, dots, &fits, reference) else {
            continue;
        };
        let fits = [0, 1, 2, 3].map(|k| fits[(k + shift) % 4]);
        let points = corrected_centers(
            &fits,
            |p| dots.model.vanishing_line_for(p),
            params.center_correction_iterations,
        );
        return Ok(Detection {
            points,
            disks: Some(fits),
            quality: fits.map(|f| PointQuality {
                contrast: f.contrast,
                support: f.area,
            }),
            candidates: n,
        });
    }
    Err(not_found)
}

/// Which pairs of candidates can be two of the dots (row-major, `n x n`): areas within
/// [`MAX_AREA_RATIO`], and each within `[lo, hi]` of the other in the other's ellipse
/// metric.
fn adjacency(cands: &[Blob], lo: f64, hi: f64) -> Vec<bool> {
    let n = cands.len();
    let mut adjacent = vec![false; n * n];
    for i in 0..n {
        for j in i + 1..n {
            let (a, b) = (&cands[i], &cands[j]);
            let ratio = a.area / b.area;
            if !(1.0 / MAX_AREA_RATIO..=MAX_AREA_RATIO).contains(&ratio) {
                continue;
            }
            let (dij, dji) = (a.metric_distance(b), b.metric_distance(a));
            if dij >= lo && dij <= hi && dji >= lo && dji <= hi {
                adjacent[i * n + j] = true;
                adjacent[j * n + i] = true;
            }
        }
    }
    adjacent
}

/// Every quadruple of mutually adjacent candidates that is strictly convex, in convex
/// order, scored by the best of its four cyclic labellings against the taught dots'
/// conics from the outlines ([`model_consistency`], [`OUTLINE_TOLERANCES`]); best first.
/// At most `max_quadruples` are tried.
fn outline_quadruples(
    dots: &DotModel,
    cands: &[Blob],
    adjacent: &[bool],
    max_quadruples: usize,
) -> Vec<(f64, [usize; 4])> {
    let n = cands.len();
    let centers: Vec<PixelPoint> = cands.iter().map(|c| c.center).collect();
    let mut scored: Vec<(f64, [usize; 4])> = Vec::new();
    let mut tried = 0usize;
    'outer: for i in 0..n {
        for j in i + 1..n {
            if !adjacent[i * n + j] {
                continue;
            }
            for k in j + 1..n {
                if !(adjacent[i * n + k] && adjacent[j * n + k]) {
                    continue;
                }
                for l in k + 1..n {
                    if !(adjacent[i * n + l] && adjacent[j * n + l] && adjacent[k * n + l]) {
                        continue;
                    }
                    tried += 1;
                    if tried > max_quadruples {
                        break 'outer;
                    }
                    let Some(order) = order_convex([i, j, k, l], &centers) else {
                        continue;
                    };
                    // The best of the four cyclic labellings.
                    let best = (0..4)
                        .filter_map(|s| {
                            let o = [0, 1, 2, 3].map(|k| order[(k + s) % 4]);
                            let c = o.map(|q| cands[q].center);
                            let v = o.map(|q| cands[q].covariance);
                            model_consistency(dots, &c, &v, OUTLINE_TOLERANCES)
                        })
                        .fold(f64::INFINITY, f64::min);
                    if best.is_finite() {
                        scored.push((best, order));
                    }
                }
            }
        }
    }
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    scored
}

/// The labelling of four measured dots in convex order, as the cyclic shift `s` (label
/// `k` is dot `(k + s) % 4`): of the shifts that fit the taught dots about as well as the
/// best ([`model_consistency`] on the gray-level fits, [`equally_good`]), the one the mark
/// gives, else the only one, else (a symmetric layout) the one of least rotation from
/// `reference`. `None` if no shift fits.
fn labelling(image: &GrayImage, dots: &DotModel, fits: &[DiskFit; 4], reference: &[PixelPoint; 4]) -> Option<usize> {
    let mut scores: Vec<(usize, f64)> = (0..4)
        .filter_map(|s| {
            let f = [0, 1, 2, 3].map(|k| fits[(k + s) % 4]);
            model_consistency(dots, &f.map(|f| f.center), &f.map(|f| f.covariance), FIT_TOLERANCES)
                .map(|score| (s, score))
        })
        .collect();
    scores.sort_by(|a, b| a.1.total_cmp(&b.1));
    let equal = equally_good(&scores);
    if equal.is_empty() {
        return None;
    }
    let c = fits.map(|f| f.center);
    let mark = if dots.marked {
        // The plane's line from the points in a labelling that fits (it is the same
        // image line for every labelling that fits).
        let labelled = [0, 1, 2, 3].map(|k| c[(k + equal[0]) % 4]);
        dots.model
            .vanishing_line_for(&labelled)
            .and_then(|l| mark_position(image, &l, fits, dots.polarity))
    } else {
        None
    };
    Some(match mark {
        Some(k) => k,
        None if equal.len() == 1 => equal[0],
        None => {
            // Symmetric for these labellings: the one of least rotation from the reference.
            let s = least_rotation_shift(&c, reference);
            if equal.contains(&s) {
                s
            } else {
                equal[0]
            }
        }
    })
}

/// Gray-level measurement of four blobs.
pub(crate) fn measure(
    image: &GrayImage,
    cands: [Blob; 4],
    polarity: Polarity,
    params: &Params,
) -> Option<[DiskFit; 4]> {
    let mut out = [None; 4];
    for (o, c) in out.iter_mut().zip(cands) {
        *o = Some(fit_disk(image, c.center, &c.covariance, polarity, &params.fit).ok()?);
    }
    Some(out.map(|f| f.expect("all four measured")))
}

/// The projected centre of a dot is at most this many of its radii from its ellipse
/// centre; a larger correction is a degenerate fit.
pub(crate) const MAX_CENTRE_SHIFT_RADII: f64 = 0.5;

/// Projected dot centres from the four measured ellipses (labelled): start from the
/// ellipse centres, move each to the pole `C^-1 l` of the plane's vanishing line
/// `l = line_at(points)`, repeat (the line depends on the points unless it is fixed).
/// The ellipse centres if that is degenerate or moves a point by more than half a radius.
pub(crate) fn corrected_centers(
    fits: &[DiskFit; 4],
    line_at: impl Fn(&[PixelPoint; 4]) -> Option<Vec3>,
    iterations: usize,
) -> [PixelPoint; 4] {
    let centers = fits.map(|f| f.center);
    let conics = fits.map(|f| f.conic());
    let mut points = centers;
    for _ in 0..iterations {
        let Some(l) = line_at(&points) else {
            return centers;
        };
        let mut next = points;
        for k in 0..4 {
            match conics[k].as_ref().and_then(|c| circle_center_from_conic(c, &l)) {
                Some(p) => next[k] = p,
                None => return centers,
            }
        }
        points = next;
    }
    // The correction is a fraction of the radius; anything else is a degenerate fit.
    let radius = fits
        .iter()
        .map(|f| f.covariance.trace().sqrt())
        .fold(f64::INFINITY, f64::min);
    let max_shift = points
        .iter()
        .zip(&centers)
        .map(|(p, c)| (p.u - c.u).hypot(p.v - c.v))
        .fold(0.0, f64::max);
    if max_shift < MAX_CENTRE_SHIFT_RADII * radius {
        points
    } else {
        centers
    }
}

/// The image of the plane point a fraction `t` of the way from the plane point imaged at
/// `a` to the one imaged at `b`, given the plane's vanishing line `l` (oriented so that
/// `l . a > 0`): ratios along a line hold in the affine view where `l` is at infinity.
pub(crate) fn along(a: PixelPoint, b: PixelPoint, t: f64, l: &Vec3) -> Option<PixelPoint> {
    let (ha, hb) = (a.to_homogeneous(), b.to_homogeneous());
    let (wa, wb) = (l.dot(&ha), l.dot(&hb));
    if !(wa * wb > 0.0) {
        return None;
    }
    // Affine coordinates x / (l . x); interpolate there and map back.
    let p: Vector3<f64> = ha / wa * (1.0 - t) + hb / wb * t;
    // p is a point with l . p = 1 on the plane's affine chart: its pixel is p itself.
    (p[2].abs() > 1e-12).then(|| PixelPoint::new(p[0] / p[2], p[1] / p[2]))
}

/// Which side carries the `avs target` mark: `k` such that the mark lies 35% of the way
/// from the dot at position `k` to the one at `k + 1` (on the plate). `None` unless
/// exactly one side has it. `l` is the plate's vanishing line.
pub(crate) fn mark_position(image: &GrayImage, l: &Vec3, fits: &[DiskFit; 4], polarity: Polarity) -> Option<usize> {
    // `DiskFit::contrast` is `B - F` times this sign.
    let sign = match polarity {
        Polarity::Dark => 1.0,
        Polarity::Light => -1.0,
    };
    let l = if l.dot(&fits[0].center.to_homogeneous()) < 0.0 {
        -l
    } else {
        *l
    };
    let mut ink = [0.0; 4];
    for k in 0..4 {
        let (a, b) = (&fits[k], &fits[(k + 1) % 4]);
        let t = MARK_FRACTION;
        let m = along(a.center, b.center, t, &l)?;
        // Background and disk levels interpolated between the two disks.
        let bg = (1.0 - t) * a.background + t * b.background;
        let step = (1.0 - t) * a.contrast + t * b.contrast;
        // Samples inside the mark: its centre and four points 0.35 of its radius out,
        // along the axes of the dots' ellipses there (the local affine view of the plate).
        let sigma = a.covariance * (1.0 - t) + b.covariance * t;
        let axes = avs_core::geometry::symmetric_eigen(sigma)?;
        let mut sum = 0.0;
        let mut count = 0.0;
        for (i, s) in [(0usize, 0.0), (0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)] {
            // Semi-axis of the dot's ellipse along eigenvector i: 2 sqrt(lambda_i).
            let half = 2.0 * axes.eigenvalues[i].max(0.0).sqrt();
            let r = MARK_SAMPLE_RADII * MARK_RADIUS_RATIO * half * s;
            let e = axes.eigenvectors.column(i);
            sum += bilinear(image, PixelPoint::new(m.u + r * e[0], m.v + r * e[1]))?;
            count += 1.0;
        }
        let level = sum / count;
        // Ink fraction (B - I) / (B - F).
        ink[k] = (bg - level) / (sign * step);
    }
    let best = (0..4).max_by(|&a, &b| ink[a].total_cmp(&ink[b]))?;
    let second = (0..4)
        .filter(|&k| k != best)
        .map(|k| ink[k])
        .fold(f64::NEG_INFINITY, f64::max);
    (ink[best] > MARK_INK && second < NO_MARK_INK).then_some(best)
}

/// The mark is sampled at its centre and this fraction of its radius out.
const MARK_SAMPLE_RADII: f64 = 0.35;
/// A side has the mark when its ink fraction there exceeds this,
const MARK_INK: f64 = 0.45;
/// and every other side's is under this.
const NO_MARK_INK: f64 = 0.25;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conic_ellipse_inverts_ellipse_conic() {
        let c = PixelPoint::new(12.5, -3.0);
        let cov = Matrix2::new(9.0, 2.0, 2.0, 4.0);
        let conic = ellipse_conic(c, &cov).unwrap();
        let (c2, cov2) = ellipse_from_conic(&(conic * -3.0)).unwrap();
        assert!((c2.u - c.u).abs() < 1e-12 && (c2.v - c.v).abs() < 1e-12);
        assert!((cov2 - cov).norm() < 1e-12);
    }

    #[test]
    fn along_keeps_plane_ratios_under_perspective() {
        use avs_core::geometry::homography::apply;
        let h = Mat3::new(700.0, 10.0, 300.0, -20.0, 650.0, 240.0, 0.4, -0.3, 1.0);
        let l = h.try_inverse().unwrap().transpose() * Vec3::z();
        let (a, b) = ((-0.2, 0.1), (0.3, -0.15));
        let (pa, pb) = (apply(&h, a).unwrap(), apply(&h, b).unwrap());
        let l = if l.dot(&pa.to_homogeneous()) < 0.0 { -l } else { l };
        for t in [0.0, 0.35, 0.5, 1.0] {
            let want = apply(&h, (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1))).unwrap();
            let got = along(pa, pb, t, &l).unwrap();
            assert!(
                (got.u - want.u).abs() < 1e-9 && (got.v - want.v).abs() < 1e-9,
                "{t}: {got:?} {want:?}"
            );
        }
    }

    #[test]
    fn order_convex_goes_around_and_rejects_a_dart() {
        let pts = [
            PixelPoint::new(10.0, 10.0),
            PixelPoint::new(0.0, 10.0),
            PixelPoint::new(10.0, 0.0),
            PixelPoint::new(0.0, 0.0),
            PixelPoint::new(7.0, 7.0),
        ];
        assert_eq!(order_convex([0, 1, 2, 3], &pts), Some([3, 2, 0, 1]));
        assert_eq!(order_convex([0, 1, 2, 4], &pts), None);
    }

    #[test]
    fn the_pseudo_angle_orders_directions_as_atan2_does() {
        // Directions all around (both sides of the cut at the negative x axis, the axes
        // themselves, lengths from 1e-3 to 1e3): any two compare as their atan2 values.
        let mut dirs: Vec<(f64, f64)> = Vec::new();
        for i in 0..720 {
            let a = -std::f64::consts::PI + (i as f64 + 0.5) * std::f64::consts::PI / 360.0;
            let r = 10f64.powi(i % 7 - 3);
            dirs.push((r * a.cos(), r * a.sin()));
        }
        dirs.extend([
            (1.0, 0.0),
            (0.0, 1.0),
            (-1.0, 0.0),
            (0.0, -1.0),
            (-1.0, -0.0),
            (-2.0, 1e-300),
        ]);
        for &(x1, y1) in &dirs {
            for &(x2, y2) in &dirs {
                let by_atan2 = y1.atan2(x1).partial_cmp(&y2.atan2(x2));
                let by_pseudo = pseudo_angle(x1, y1).partial_cmp(&pseudo_angle(x2, y2));
                assert_eq!(by_atan2, by_pseudo, "({x1}, {y1}) against ({x2}, {y2})");
            }
        }
    }
}
