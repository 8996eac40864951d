//! Detection from scratch: find the target in a whole frame with no prior.
//!
//! Disks: every outer boundary of the thresholded frame whose area matches the ellipse
//! of its own second moments is a candidate. Two candidates can be neighbours on the
//! target if each lies, in the other's ellipse metric, about as far as the model says:
//! in the local affine frame of disk `i`, `d^T Sigma_i^-1 d = (2 s / r)^2` for a neighbour
//! along a side (`s` side, `r` radius), twice that across the diagonal. Cliques of four
//! are ordered around their centroid, and the homography `H` of the model square onto
//! them predicts every disk's image conic `H^-T C_k H^-1`; a quadruple is the target when
//! all four measured ellipses agree with those predictions in size and shape. The best
//! few are measured from their gray levels ([`super::moments`]) and scored again.

use super::moments::{fit_disk, DiskFit};
use super::{
    canonical_reference, least_rotation_shift, marker, Params, PointQuality, Polarity, TargetError, TargetModel,
    MARK_FRACTION, MARK_RADIUS_RATIO, MODEL_CORNERS,
};
use crate::bridge::blobs::{self, Outline, ThresholdParams};
use crate::edge::bilinear;
use crate::geometry::conic::{image_conic, square_centers_from_conics};
use crate::geometry::homography::{apply, square_to_quad};
use crate::geometry::{Mat3, PixelPoint};
use image::GrayImage;
use nalgebra::Matrix2;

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

/// Find the target in `image`. `reference` holds labelled points the labels must rotate
/// least from (the desired image, or the last tracked frame); without one the canonical
/// labelling is used. A mark or a marker id labels regardless of the reference.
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
    match *model {
        TargetModel::Disks {
            radius_over_side,
            polarity,
            marked,
        } => detect_disks(image, radius_over_side, polarity, marked, params, reference),
        TargetModel::Marker { dictionary, id } => marker::detect_marker(image, dictionary, id),
    }
}

/// A candidate disk image.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    center: PixelPoint,
    covariance: Matrix2<f64>,
    inverse: Matrix2<f64>,
    area: f64,
}

fn candidates(image: &GrayImage, polarity: Polarity, params: &Params) -> Result<Vec<Candidate>, TargetError> {
    let block = ((image.width() as f64 * params.threshold_window_frac).round() as i32).max(15) | 1;
    let r = params.min_radius_px;
    let min_area = 0.5 * std::f64::consts::PI * r * r;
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
    Ok(found.into_iter().filter_map(|o| candidate(&o, w, h, r)).collect())
}

fn candidate(o: &Outline, w: i32, h: i32, min_radius: f64) -> Option<Candidate> {
    if o.bbox.0 <= 0 || o.bbox.1 <= 0 || o.bbox.2 >= w - 1 || o.bbox.3 >= h - 1 {
        return None;
    }
    let det = o.covariance.determinant();
    if !(det > 0.0) {
        return None;
    }
    // A filled ellipse has exactly the area of the ellipse of its second moments.
    let fill = o.area / (4.0 * std::f64::consts::PI * det.sqrt());
    let eig = crate::geometry::symmetric_eigen(o.covariance)?.eigenvalues;
    let (minor, major) = (2.0 * eig.min().sqrt(), 2.0 * eig.max().sqrt());
    // The boundary polygon runs through pixel centres: about half a pixel inside.
    if !(0.82..=1.18).contains(&fill) || minor + 0.5 < min_radius * 0.5 || major > 4.5 * minor {
        return None;
    }
    Some(Candidate {
        center: o.centroid,
        covariance: o.covariance,
        inverse: o.covariance.try_inverse()?,
        area: o.area,
    })
}

/// Mahalanobis distance of `b` from `a` in `a`'s ellipse metric.
fn metric_distance(a: &Candidate, b: &Candidate) -> f64 {
    let d = nalgebra::Vector2::new(b.center.u - a.center.u, b.center.v - a.center.v);
    (d.transpose() * a.inverse * d)[0].sqrt()
}

/// Centre and second moments of the ellipse bounded by `conic`.
pub(crate) fn conic_ellipse(conic: &Mat3) -> Option<(PixelPoint, Matrix2<f64>)> {
    let a = conic.fixed_view::<2, 2>(0, 0).into_owned();
    let b = nalgebra::Vector2::new(conic[(0, 2)], conic[(1, 2)]);
    let a_inv = a.try_inverse()?;
    let x0 = -a_inv * b;
    let kappa = b.dot(&(a_inv * b)) - conic[(2, 2)];
    let cov = a_inv * (kappa / 4.0);
    (cov.determinant() > 0.0 && cov[(0, 0)] > 0.0).then(|| (PixelPoint::new(x0[0], x0[1]), cov))
}

/// How far four measured ellipses (ordered as the model's corners) are from the images of
/// the model's disks under the homography through their centres. `None` if inconsistent
/// beyond the tolerances. Returns the score and the homography.
fn consistency(
    centers: &[PixelPoint; 4],
    covariances: &[Matrix2<f64>; 4],
    radius: f64,
    log_scale_range: (f64, f64),
    max_residual: f64,
    max_shape: f64,
) -> Option<(f64, Mat3)> {
    let h = square_to_quad(centers)?;
    let mut logs = [0.0; 4];
    let mut shape = 0.0;
    for k in 0..4 {
        let (_, predicted) = conic_ellipse(&image_conic(&h, MODEL_CORNERS[k], radius)?)?;
        let m = predicted.try_inverse()? * covariances[k];
        let det = m.determinant();
        if !(det > 0.0) {
            return None;
        }
        logs[k] = 0.25 * det.ln();
        let s = m.trace() / (2.0 * det.sqrt()) - 1.0;
        if s > max_shape {
            return None;
        }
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
    Some((resid + shape, h))
}

/// Order four points around their centroid (increasing image angle: clockwise on
/// screen, the model's order as seen from the front); `None` unless strictly convex.
fn order_convex(points: [usize; 4], centers: &[PixelPoint]) -> Option<[usize; 4]> {
    let (mu, mv) = points
        .iter()
        .fold((0.0, 0.0), |a, &i| (a.0 + centers[i].u / 4.0, a.1 + centers[i].v / 4.0));
    let mut idx = points;
    idx.sort_by(|&a, &b| {
        let ang = |i: usize| (centers[i].v - mv).atan2(centers[i].u - mu);
        ang(a).total_cmp(&ang(b))
    });
    for k in 0..4 {
        let (p0, p1, p2) = (centers[idx[k]], centers[idx[(k + 1) % 4]], centers[idx[(k + 2) % 4]]);
        let cross = (p1.u - p0.u) * (p2.v - p1.v) - (p1.v - p0.v) * (p2.u - p1.u);
        if !(cross > 0.0) {
            return None;
        }
    }
    Some(idx)
}

fn detect_disks(
    image: &GrayImage,
    radius: f64,
    polarity: Polarity,
    marked: bool,
    params: &Params,
    reference: Option<&[PixelPoint; 4]>,
) -> Result<Detection, TargetError> {
    let cands = candidates(image, polarity, params)?;
    let n = cands.len();
    let not_found = TargetError::NotFound { candidates: n };
    // Neighbour test in each other's ellipse metric (see the module doc).
    let side_metric = 2.0 / radius;
    let (lo, hi) = (0.35 * side_metric, 2.2 * std::f64::consts::SQRT_2 * side_metric);
    let mut adjacent = vec![false; n * n];
    for i in 0..n {
        for j in i + 1..n {
            let (a, b) = (&cands[i], &cands[j]);
            let ratio = a.area / b.area;
            if !(1.0 / 8.0..=8.0).contains(&ratio) {
                continue;
            }
            let (dij, dji) = (metric_distance(a, b), metric_distance(b, a));
            if dij >= lo && dij <= hi && dji >= lo && dji <= hi {
                adjacent[i * n + j] = true;
                adjacent[j * n + i] = true;
            }
        }
    }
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
                    if tried > params.max_quadruples {
                        break 'outer;
                    }
                    let Some(order) = order_convex([i, j, k, l], &centers) else {
                        continue;
                    };
                    let c = order.map(|q| cands[q].center);
                    let s = order.map(|q| cands[q].covariance);
                    // Outline moments run through boundary pixel centres: a little small.
                    if let Some((score, _)) = consistency(&c, &s, radius, (-0.9, 0.3), 0.3, 0.08) {
                        scored.push((score, order));
                    }
                }
            }
        }
    }
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (_, order) in scored.iter().take(6) {
        let Some(fits) = measure(image, order.map(|q| cands[q]), polarity, params) else {
            continue;
        };
        let c = fits.map(|f| f.center);
        let s = fits.map(|f| f.covariance);
        let Some((_, h)) = consistency(&c, &s, radius, (-0.4, 0.6), 0.12, 0.04) else {
            continue;
        };
        // `order` starts anywhere on the square: choose the labels.
        let shift = if marked {
            match mark_position(image, &h, &fits, radius, polarity) {
                Some(k) => k,
                None => match reference {
                    Some(r) => least_rotation_shift(&c, r),
                    None => return Err(TargetError::Ambiguous("the mark is not visible")),
                },
            }
        } else {
            least_rotation_shift(&c, reference.unwrap_or(&canonical_reference()))
        };
        let fits = [0, 1, 2, 3].map(|k| fits[(k + shift) % 4]);
        let points = corrected_centers(&fits, params.center_correction_iterations);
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

/// Gray-level measurement of four candidates.
fn measure(image: &GrayImage, cands: [Candidate; 4], polarity: Polarity, params: &Params) -> Option<[DiskFit; 4]> {
    let mut out = [None; 4];
    for (o, c) in out.iter_mut().zip(cands) {
        *o = Some(fit_disk(image, c.center, &c.covariance, polarity, &params.fit).ok()?);
    }
    Some(out.map(|f| f.expect("all four measured")))
}

/// Projected disk centres from the four measured ellipses (labelled): the poles of the
/// square's vanishing line ([`square_centers_from_conics`]); the ellipse centres if that
/// is degenerate.
pub(crate) fn corrected_centers(fits: &[DiskFit; 4], iterations: usize) -> [PixelPoint; 4] {
    let conics = fits.map(|f| f.conic());
    if conics.iter().all(|c| c.is_some()) {
        let conics = conics.map(|c| c.expect("checked"));
        if let Some(p) = square_centers_from_conics(&conics, iterations) {
            let max_shift = p
                .iter()
                .zip(fits)
                .map(|(p, f)| (p.u - f.center.u).hypot(p.v - f.center.v))
                .fold(0.0, f64::max);
            // The correction is a fraction of the radius; anything else is a degenerate fit.
            let radius = fits
                .iter()
                .map(|f| f.covariance.trace().sqrt())
                .fold(f64::INFINITY, f64::min);
            if max_shift < 0.5 * radius {
                return p;
            }
        }
    }
    fits.map(|f| f.center)
}

/// Which side carries the mark: `k` such that the mark lies 35% of the way from the
/// point at position `k` to the one at `k + 1`. `None` unless exactly one side has it.
fn mark_position(image: &GrayImage, h: &Mat3, fits: &[DiskFit; 4], radius: f64, polarity: Polarity) -> Option<usize> {
    // `DiskFit::contrast` is `B - F` times this sign.
    let sign = match polarity {
        Polarity::Dark => 1.0,
        Polarity::Light => -1.0,
    };
    let mr = MARK_RADIUS_RATIO * radius;
    let mut ink = [0.0; 4];
    for k in 0..4 {
        let (a, b) = (MODEL_CORNERS[k], MODEL_CORNERS[(k + 1) % 4]);
        let m = (a.0 + MARK_FRACTION * (b.0 - a.0), a.1 + MARK_FRACTION * (b.1 - a.1));
        // Background and disk levels interpolated between the two disks.
        let t = MARK_FRACTION;
        let bg = (1.0 - t) * fits[k].background + t * fits[(k + 1) % 4].background;
        let step = (1.0 - t) * fits[k].contrast + t * fits[(k + 1) % 4].contrast;
        let offsets = [(0.0, 0.0), (0.35, 0.0), (-0.35, 0.0), (0.0, 0.35), (0.0, -0.35)];
        let mut sum = 0.0;
        for (dx, dy) in offsets {
            let p = apply(h, (m.0 + dx * mr, m.1 + dy * mr))?;
            sum += bilinear(image, p)?;
        }
        let level = sum / offsets.len() as f64;
        // Ink fraction (B - I) / (B - F).
        ink[k] = (bg - level) / (sign * step);
    }
    let best = (0..4).max_by(|&a, &b| ink[a].total_cmp(&ink[b]))?;
    let second = (0..4)
        .filter(|&k| k != best)
        .map(|k| ink[k])
        .fold(f64::NEG_INFINITY, f64::max);
    (ink[best] > 0.45 && second < 0.25).then_some(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conic_ellipse_inverts_ellipse_conic() {
        let c = PixelPoint::new(12.5, -3.0);
        let cov = Matrix2::new(9.0, 2.0, 2.0, 4.0);
        let conic = crate::target::moments::ellipse_conic(c, &cov).unwrap();
        let (c2, cov2) = conic_ellipse(&(conic * -3.0)).unwrap();
        assert!((c2.u - c.u).abs() < 1e-12 && (c2.v - c.v).abs() < 1e-12);
        assert!((cov2 - cov).norm() < 1e-12);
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
}
