//! The square fiducial marker: OpenCV's `aruco` finds it and reads its id (bridge); its
//! four outer corners are then measured again from the four straight edges of the black
//! border, which is far more accurate than a contour polygon.
//!
//! Along each side, away from the corners, the gray profile across the edge is sampled
//! over `[-w, w]` (`w` under half a cell, so only this edge is inside). For a step from
//! `I_in` to `I_out` blurred by any symmetric PSF, the edge sits at
//!
//! ```text
//!   t_e = w - integral_{-w}^{w} (I(t) - I_in) / (I_out - I_in) dt
//! ```
//!
//! (the area under the normalized step). A total-least-squares line through the edge
//! points of a side, refitted without outliers, gives the side; consecutive sides meet
//! at the corners. Straight lines stay straight under perspective, so nothing here
//! depends on the camera.

use super::detect::{bilinear, Detection};
use super::{MarkerDictionary, PointQuality, TargetError};
use crate::bridge::aruco;
use crate::geometry::{PixelPoint, Vec3};
use image::GrayImage;

/// Why the edges of a marker could not be measured.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum EdgeError {
    /// A profile leaves the image.
    #[error("a marker edge leaves the image")]
    OutOfImage,
    /// The edge contrast is too low.
    #[error("edge contrast {0:.1} gray levels is too low")]
    LowContrast(f64),
    /// The edge points do not lie on a line.
    #[error("edge points are {0:.2} px RMS off a line")]
    NotStraight(f64),
    /// Sides are parallel or too short.
    #[error("degenerate marker geometry")]
    Degenerate,
}

/// Least edge contrast, gray levels.
const MIN_EDGE_CONTRAST: f64 = 15.0;
/// Largest RMS distance of edge points from their line, px.
const MAX_EDGE_RMS: f64 = 0.6;

/// A line `n . x = c` with unit `n`.
#[derive(Debug, Clone, Copy)]
struct Line {
    n: (f64, f64),
    c: f64,
}

impl Line {
    /// Total least squares through points; `None` if fewer than two or coincident.
    fn fit(points: &[(f64, f64)]) -> Option<Line> {
        let k = points.len() as f64;
        if points.len() < 2 {
            return None;
        }
        let (mx, my) = points.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0 / k, a.1 + p.1 / k));
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for p in points {
            let (dx, dy) = (p.0 - mx, p.1 - my);
            sxx += dx * dx;
            sxy += dx * dy;
            syy += dy * dy;
        }
        // Normal = eigenvector of the smaller eigenvalue of the scatter matrix.
        let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy); // direction of the line
        let n = (-angle.sin(), angle.cos());
        Some(Line {
            n,
            c: n.0 * mx + n.1 * my,
        })
    }

    fn distance(&self, p: (f64, f64)) -> f64 {
        self.n.0 * p.0 + self.n.1 * p.1 - self.c
    }

    fn meet(&self, other: &Line) -> Option<PixelPoint> {
        let a = Vec3::new(self.n.0, self.n.1, -self.c);
        let b = Vec3::new(other.n.0, other.n.1, -other.c);
        let x = a.cross(&b);
        (x[2].abs() > 1e-9).then(|| PixelPoint::new(x[0] / x[2], x[1] / x[2]))
    }
}

/// Measured corners of a marker from approximate ones (in order, clockwise on screen),
/// dark border on a light surround. `cells` is the marker's cells per side.
pub fn refine_corners(
    image: &GrayImage,
    approx: &[PixelPoint; 4],
    cells: usize,
) -> Result<([PixelPoint; 4], [PointQuality; 4]), EdgeError> {
    let mut corners = *approx;
    let mut quality = [PointQuality::default(); 4];
    for _ in 0..2 {
        let mut lines = [None; 4];
        let mut side_quality = [(0.0, 0.0); 4];
        for k in 0..4 {
            let (a, b) = (corners[k], corners[(k + 1) % 4]);
            // One cell measured across this edge: the neighbouring sides' extent along
            // its normal (on a steep view that is much less than a cell along it).
            let (du, dv) = (b.u - a.u, b.v - a.v);
            let len = du.hypot(dv).max(1e-9);
            let (nu, nv) = (dv / len, -du / len);
            let across = |p: PixelPoint, q: PixelPoint| ((q.u - p.u) * nu + (q.v - p.v) * nv).abs();
            let depth =
                across(corners[(k + 1) % 4], corners[(k + 2) % 4]).min(across(corners[(k + 3) % 4], corners[k]));
            let (line, contrast, n) = fit_side(image, a, b, depth / cells as f64)?;
            lines[k] = Some(line);
            side_quality[k] = (contrast, n as f64);
        }
        let lines = lines.map(|l| l.expect("all four sides fitted"));
        let mut next = corners;
        for k in 0..4 {
            // Corner k joins side k-1 (into it) and side k (out of it).
            next[k] = lines[(k + 3) % 4].meet(&lines[k]).ok_or(EdgeError::Degenerate)?;
            let (a, b) = (side_quality[(k + 3) % 4], side_quality[k]);
            quality[k] = PointQuality {
                contrast: 0.5 * (a.0 + b.0),
                support: a.1 + b.1,
            };
        }
        let moved = next
            .iter()
            .zip(&corners)
            .map(|(a, b)| (a.u - b.u).hypot(a.v - b.v))
            .fold(0.0, f64::max);
        let side = (approx[0].u - approx[2].u).hypot(approx[0].v - approx[2].v);
        if !(moved < 0.25 * side) {
            return Err(EdgeError::Degenerate);
        }
        corners = next;
        if moved < 0.01 {
            break;
        }
    }
    Ok((corners, quality))
}

/// One side from `a` to `b` (`cell`: a cell's width across it, px): the fitted line, the
/// mean edge contrast, the points used.
fn fit_side(image: &GrayImage, a: PixelPoint, b: PixelPoint, cell: f64) -> Result<(Line, f64, usize), EdgeError> {
    let (du, dv) = (b.u - a.u, b.v - a.v);
    let len = du.hypot(dv);
    if !(len > 6.0) {
        return Err(EdgeError::Degenerate);
    }
    let (tu, tv) = (du / len, dv / len);
    // Outward normal for a clockwise-on-screen quadrilateral.
    let (nu, nv) = (tv, -tu);
    let w = (0.45 * cell).clamp(1.0, 8.0);
    let step = 0.5;
    let m = (w / step).round() as i64;
    let samples = ((len * 0.76 / 1.5) as usize).clamp(6, 64);
    let mut points = Vec::with_capacity(samples);
    let mut contrast_sum = 0.0;
    let mut profile = vec![0.0; (2 * m + 1) as usize];
    for s in 0..samples {
        let f = 0.12 + 0.76 * (s as f64 + 0.5) / samples as f64;
        let (pu, pv) = (a.u + f * du, a.v + f * dv);
        for (i, slot) in profile.iter_mut().enumerate() {
            let t = (i as i64 - m) as f64 * step;
            *slot = bilinear(image, PixelPoint::new(pu + t * nu, pv + t * nv)).ok_or(EdgeError::OutOfImage)?;
        }
        // End levels from the outer fifth of each half.
        let tail = ((m as f64 * 0.2).ceil() as usize).max(1);
        let n = profile.len();
        let inside = profile[..tail].iter().sum::<f64>() / tail as f64;
        let outside = profile[n - tail..].iter().sum::<f64>() / tail as f64;
        let contrast = outside - inside;
        if contrast < MIN_EDGE_CONTRAST {
            continue;
        }
        // Trapezoid integral of the normalized step over [-w, w].
        let mut area = 0.0;
        for i in 0..n - 1 {
            let (y0, y1) = ((profile[i] - inside) / contrast, (profile[i + 1] - inside) / contrast);
            area += 0.5 * (y0 + y1) * step;
        }
        let t_e = m as f64 * step - area;
        if t_e.abs() > w {
            continue;
        }
        contrast_sum += contrast;
        points.push((pu + t_e * nu, pv + t_e * nv));
    }
    if points.len() < samples / 2 || points.len() < 4 {
        let mean = if points.is_empty() {
            0.0
        } else {
            contrast_sum / points.len() as f64
        };
        return Err(EdgeError::LowContrast(mean));
    }
    let mut line = Line::fit(&points).ok_or(EdgeError::Degenerate)?;
    // Once more without the outliers (a speck of dirt, a reflection).
    let mut dist: Vec<f64> = points.iter().map(|p| line.distance(*p).abs()).collect();
    let mid = dist.len() / 2;
    let mad = *dist.select_nth_unstable_by(mid, |x, y| x.total_cmp(y)).1;
    let limit = (3.0 * 1.4826 * mad).max(0.15);
    let kept: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|p| line.distance(*p).abs() <= limit)
        .collect();
    if kept.len() >= 4 && kept.len() < points.len() {
        line = Line::fit(&kept).ok_or(EdgeError::Degenerate)?;
    }
    let rms = (kept.iter().map(|p| line.distance(*p).powi(2)).sum::<f64>() / kept.len().max(1) as f64).sqrt();
    if rms > MAX_EDGE_RMS {
        return Err(EdgeError::NotStraight(rms));
    }
    Ok((line, contrast_sum / points.len() as f64, kept.len()))
}

/// Find marker `id` of `dictionary` and measure its corners.
pub fn detect_marker(image: &GrayImage, dictionary: MarkerDictionary, id: u32) -> Result<Detection, TargetError> {
    let found = aruco::detect_markers(image, dictionary)?;
    let n = found.len();
    let (_, approx) = found
        .into_iter()
        .find(|(i, _)| *i == id)
        .ok_or(TargetError::NotFound { candidates: n })?;
    let cells = aruco::marker_cells(dictionary)?;
    let (points, quality) =
        refine_corners(image, &approx, cells).map_err(|_| TargetError::NotFound { candidates: n })?;
    Ok(Detection {
        points,
        disks: None,
        quality,
        candidates: n,
    })
}
