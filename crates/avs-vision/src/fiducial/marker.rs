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

use super::detect::Detection;
use super::{MarkerDictionary, PointQuality, TargetError};
use crate::bridge::aruco;
use crate::edge::{bilinear, fit_line_robust, locate_step, Line2};
use avs_core::geometry::PixelPoint;
use image::GrayImage;

/// Why the edges of a marker could not be measured.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub(crate) enum EdgeError {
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
/// Rounds of measuring the four sides from the corners and the corners from the sides.
const REFINE_ROUNDS: usize = 2;
/// The corners have settled when none moves by more than this, px.
const SETTLED_PX: f64 = 0.01;
/// A round that moves a corner by a quarter of the diagonal or more found other edges.
const MAX_MOVE_DIAGONALS: f64 = 0.25;
/// The shortest side measured, px.
const MIN_SIDE_PX: f64 = 6.0;
/// Half-width of the profiles across a side: this fraction of a cell,
const PROFILE_HALF_CELLS: f64 = 0.45;
/// within these bounds, px.
const PROFILE_HALF_WIDTH_PX: (f64, f64) = (1.0, 8.0);
/// Sample spacing along a profile, px.
const PROFILE_STEP: f64 = 0.5;
/// Profiles cover the central part of a side, this fraction of it (away from the corners),
const SIDE_COVERED: f64 = 0.76;
/// one profile per this many pixels,
const PROFILE_SPACING_PX: f64 = 1.5;
/// and between these many profiles.
const SIDE_PROFILES: (usize, usize) = (6, 64);
/// Fewest edge points of a side (and at least half its profiles).
const MIN_SIDE_POINTS: usize = 4;
/// The side's robust line keeps points within `max(3 * 1.4826 MAD, this)`, px.
const OUTLIER_FLOOR_PX: f64 = 0.15;

/// Measured corners of a marker from approximate ones (in order, clockwise on screen),
/// dark border on a light surround or (inverted) light on dark. `cells` is the marker's
/// cells per side.
pub(crate) fn refine_corners(
    image: &GrayImage,
    approx: &[PixelPoint; 4],
    cells: usize,
) -> Result<([PixelPoint; 4], [PointQuality; 4]), EdgeError> {
    let mut corners = *approx;
    let mut quality = [PointQuality::default(); 4];
    for _ in 0..REFINE_ROUNDS {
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
        if !(moved < MAX_MOVE_DIAGONALS * side) {
            return Err(EdgeError::Degenerate);
        }
        corners = next;
        if moved < SETTLED_PX {
            break;
        }
    }
    Ok((corners, quality))
}

/// One side from `a` to `b` (`cell`: a cell's width across it, px): the fitted line, the
/// mean edge contrast, the points used.
fn fit_side(image: &GrayImage, a: PixelPoint, b: PixelPoint, cell: f64) -> Result<(Line2, f64, usize), EdgeError> {
    let (du, dv) = (b.u - a.u, b.v - a.v);
    let len = du.hypot(dv);
    if !(len > MIN_SIDE_PX) {
        return Err(EdgeError::Degenerate);
    }
    let (tu, tv) = (du / len, dv / len);
    // Outward normal for a clockwise-on-screen quadrilateral.
    let (nu, nv) = (tv, -tu);
    let w = (PROFILE_HALF_CELLS * cell).clamp(PROFILE_HALF_WIDTH_PX.0, PROFILE_HALF_WIDTH_PX.1);
    let step = PROFILE_STEP;
    let m = (w / step).round() as i64;
    let samples = ((len * SIDE_COVERED / PROFILE_SPACING_PX) as usize).clamp(SIDE_PROFILES.0, SIDE_PROFILES.1);
    // (signed contrast, edge point) of every profile with a step.
    let mut steps = Vec::with_capacity(samples);
    let mut profile = vec![0.0; (2 * m + 1) as usize];
    for s in 0..samples {
        let f = 0.5 * (1.0 - SIDE_COVERED) + SIDE_COVERED * (s as f64 + 0.5) / samples as f64;
        let (pu, pv) = (a.u + f * du, a.v + f * dv);
        for (i, slot) in profile.iter_mut().enumerate() {
            let t = (i as i64 - m) as f64 * step;
            *slot = bilinear(image, PixelPoint::new(pu + t * nu, pv + t * nv)).ok_or(EdgeError::OutOfImage)?;
        }
        let Some(edge) = locate_step(&profile, step, MIN_EDGE_CONTRAST) else {
            continue;
        };
        if edge.offset.abs() > w {
            continue;
        }
        steps.push((edge.contrast, (pu + edge.offset * nu, pv + edge.offset * nv)));
    }
    // Dark border inside a light surround, the step rising outward; or a light (inverted)
    // marker on a dark surround, falling. The side's edge is the steps of the majority's
    // sign (a step of the other sign is a cell's edge or clutter).
    let rising = steps.iter().filter(|s| s.0 > 0.0).count();
    let outward_rise = 2 * rising >= steps.len();
    let kept = || steps.iter().filter(|s| (s.0 > 0.0) == outward_rise);
    let points: Vec<(f64, f64)> = kept().map(|s| s.1).collect();
    let contrast_sum: f64 = kept().map(|s| s.0.abs()).sum();
    if points.len() < samples / 2 || points.len() < MIN_SIDE_POINTS {
        let mean = if points.is_empty() {
            0.0
        } else {
            contrast_sum / points.len() as f64
        };
        return Err(EdgeError::LowContrast(mean));
    }
    let fit = fit_line_robust(&points, OUTLIER_FLOOR_PX).ok_or(EdgeError::Degenerate)?;
    let (line, rms) = (fit.line, fit.rms);
    if rms > MAX_EDGE_RMS {
        return Err(EdgeError::NotStraight(rms));
    }
    Ok((line, contrast_sum / points.len() as f64, fit.kept))
}

/// Sub-samples per cell side in [`read_cells`].
const CELL_SUBSAMPLES: usize = 3;
/// The sub-samples cover the central part of a cell, this fraction of its side.
const CELL_SAMPLED_FRACTION: f64 = 0.6;
/// At most this fraction of a marker's cells may be non-uniform (a cell on the edge of a
/// blur or a specular spot); a grid read with the wrong cell count straddles cells.
const MAX_MIXED_CELLS: f64 = 0.08;

/// The cells of the marker whose outer corners are `corners` (dictionary order), read with
/// `cells` per side (border included): `true` for black, row-major. Each cell is sampled
/// at [`CELL_SUBSAMPLES`]^2 points of its centre, thresholded halfway between the darkest
/// and the brightest sample; `None` if more than [`MAX_MIXED_CELLS`] of the cells are
/// mixed (the grid does not fit: another dictionary's marker, or no marker) or a sample
/// leaves the image.
pub(crate) fn read_cells(image: &GrayImage, corners: &[PixelPoint; 4], cells: usize) -> Option<Vec<bool>> {
    let h = avs_core::geometry::homography::square_to_quad(corners)?;
    let n = CELL_SUBSAMPLES;
    let mut samples = vec![0.0; cells * cells * n * n];
    for r in 0..cells {
        for c in 0..cells {
            for i in 0..n {
                for j in 0..n {
                    let offset = |k: usize| {
                        0.5 - 0.5 * CELL_SAMPLED_FRACTION + CELL_SAMPLED_FRACTION * (k as f64 + 0.5) / n as f64
                    };
                    let x = (c as f64 + offset(j)) / cells as f64 - 0.5;
                    let y = (r as f64 + offset(i)) / cells as f64 - 0.5;
                    let p = avs_core::geometry::homography::apply(&h, (x, y))?;
                    samples[((r * cells + c) * n + i) * n + j] = bilinear(image, p)?;
                }
            }
        }
    }
    let lo = samples.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = samples.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !(hi - lo > MIN_EDGE_CONTRAST) {
        return None;
    }
    let threshold = 0.5 * (lo + hi);
    let mut mixed = 0usize;
    let black: Vec<bool> = samples
        .chunks(n * n)
        .map(|cell| {
            let dark = cell.iter().filter(|v| **v < threshold).count();
            if dark != 0 && dark != cell.len() {
                mixed += 1;
            }
            2 * dark > cell.len()
        })
        .collect();
    (mixed as f64 <= MAX_MIXED_CELLS * (cells * cells) as f64).then_some(black)
}

/// Find marker `id` of `dictionary` and measure its corners.
pub(crate) fn detect_marker(
    image: &GrayImage,
    dictionary: MarkerDictionary,
    id: u32,
) -> Result<Detection, TargetError> {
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
