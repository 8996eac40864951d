//! Teaching: find the target in the desired image from what is known of it, possibly
//! nothing, and keep what every later frame is matched against ([`TargetModel`]).
//!
//! ```text
//!  desired image ─┬─ markers: every predefined dictionary (or the one named); the one
//!                 │           with the requested id, else the one nearest the centre
//!                 └─ dots:    blobs of either polarity -> quadruples whose ellipses are
//!                             images of four circles of one radius on one plane
//!                             (geometry::circles), or of the layout when it is known
//!  -> one candidate, or a typed error naming them all (Ambiguous) or why none
//!  -> labels: the mark, else the least rotation from the image axes (or the order of
//!     the points given)  -> projected dot centres (poles of the plane's vanishing line)
//! ```
//!
//! **Which dots are the target.** Four blobs are a candidate when their image ellipses are
//! images of coplanar circles of one radius: rectified by the plane's vanishing line, they
//! have one shape ([`MAX_SHAPE_RMS`]) and one area ([`MAX_AREA_RMS`]). A central disk,
//! the mark or other dots of another size fail the area test; blobs of another surface
//! fail the shape test. Of the candidates left, the most prominent (largest dots) is
//! taken, unless another, different set has dots at least [`EQUAL_PROMINENCE`] as large:
//! then the image holds several equally good targets and the error lists them.

use super::detect::{blobs, corrected_centers, mark_position, measure, order_convex, Blob};
use super::marker::refine_corners;
use super::moments::DiskFit;
use super::{
    canonical_reference, least_rotation_shift, Candidate, DiskLayout, DiskPrior, MarkerDictionary, MarkerPrior,
    ModelKind, Params, PlaneLine, Polarity, TargetError, TargetModel, TargetPrior,
};
use crate::bridge::aruco;
use crate::geometry::circles::{rectify, shape_rms_at, Radii};
use crate::geometry::conic::parallelogram_vanishing_line;
use crate::geometry::homography::square_to_quad;
use crate::geometry::{Mat3, PixelPoint, Vec3};
use image::GrayImage;

/// Loose shape test on the blobs' outline moments (boundary polygons are coarse).
pub const MAX_OUTLINE_SHAPE_RMS: f64 = 0.12;
/// Loose area test on the outline moments (RMS of log areas).
pub const MAX_OUTLINE_AREA_RMS: f64 = 0.3;
/// Shape test on the gray-level fits: RMS of the rectified normalized second moments'
/// entries about their mean (0.05 is an axis ratio off by about 5%).
pub const MAX_SHAPE_RMS: f64 = 0.1;
/// Area test on the gray-level fits: RMS of the log rectified areas (0.12: radii within
/// about 6%).
pub const MAX_AREA_RMS: f64 = 0.12;
/// Candidates measured from their gray levels, best outline scores first.
const MEASURED_CANDIDATES: usize = 12;
/// Another candidate whose dots are at least this fraction of the chosen one's area is
/// as good a target: the image is ambiguous.
pub const EQUAL_PROMINENCE: f64 = 0.5;
/// A point given to pick a dot must lie within this many dot radii of it (or 12 px).
const HINT_RADII: f64 = 3.0;
/// Two markers whose corners are this close, px, are one (seen in two dictionaries).
const SAME_MARKER_PX: f64 = 3.0;
/// Error correction allowed when every dictionary is scanned (OpenCV's default 0.6 is
/// for a dictionary that is known): fewer false markers in clutter.
const SCAN_ERROR_CORRECTION: f64 = 0.2;

/// Find the target in the desired image `image`.
///
/// `prior` says what is known of it ([`TargetPrior::Auto`]: nothing); `points`, rough
/// pixel positions of `O_1..O_4` in this image, pick the target where several fit (and
/// fix its labels in that order).
pub fn teach(
    image: &GrayImage,
    prior: &TargetPrior,
    points: Option<&[PixelPoint; 4]>,
    params: &Params,
) -> Result<TargetModel, TargetError> {
    if image.width() < 16 || image.height() < 16 {
        return Err(TargetError::BadImage {
            width: image.width(),
            height: image.height(),
        });
    }
    match prior {
        TargetPrior::Disks(d) => teach_disks(image, d, points, &[], params).map(|f| f.into_model()),
        TargetPrior::Marker(m) => teach_marker(image, m, points),
        TargetPrior::Auto => teach_auto(image, points, params),
    }
}

fn teach_auto(
    image: &GrayImage,
    points: Option<&[PixelPoint; 4]>,
    params: &Params,
) -> Result<TargetModel, TargetError> {
    let any_disks = DiskPrior::default();
    if let Some(p) = points {
        // The points name four dots, or a marker's corners.
        return match teach_disks(image, &any_disks, Some(p), &[], params) {
            Ok(found) => Ok(found.into_model()),
            Err(disk_error) => teach_marker(image, &MarkerPrior::default(), Some(p)).map_err(|_| disk_error),
        };
    }
    let markers = scan_markers(image, &MarkerPrior::default())?;
    // Blobs inside a marker are its cells, not dots.
    let outlines: Vec<[PixelPoint; 4]> = markers.iter().map(|m| m.corners).collect();
    let disks = teach_disks(image, &any_disks, None, &outlines, params);
    let marker = nearest_centre(image, &markers).map(|m| refined_marker(image, m));
    match (marker, disks) {
        (Some(Ok(m)), Err(TargetError::NothingFound(_))) => Ok(m),
        (Some(Ok(m)), Ok(d)) => Err(TargetError::Ambiguous(vec![
            Candidate {
                what: m.describe(),
                points: m.points,
            },
            d.candidate(),
        ])),
        (Some(Ok(m)), Err(TargetError::Ambiguous(mut list))) => {
            list.insert(
                0,
                Candidate {
                    what: m.describe(),
                    points: m.points,
                },
            );
            Err(TargetError::Ambiguous(list))
        }
        (_, Ok(d)) => Ok(d.into_model()),
        (Some(Err(e)), Err(TargetError::NothingFound(_))) => Err(e),
        (_, Err(TargetError::NothingFound(why))) => Err(TargetError::NothingFound(format!(
            "no marker of the {} predefined dictionaries, and {why}",
            MarkerDictionary::ALL.len()
        ))),
        (_, Err(e)) => Err(e),
    }
}

// ---------------------------------------------------------------------------------------
// Dots

/// Four dots found in the desired image.
#[derive(Debug, Clone)]
struct FoundDisks {
    polarity: Polarity,
    /// Gray-level fits in label order.
    fits: [DiskFit; 4],
    /// Projected centres in label order.
    points: [PixelPoint; 4],
    vanishing_line: Option<Vec3>,
    plane: PlaneLine,
    marked: bool,
}

impl FoundDisks {
    fn into_model(self) -> TargetModel {
        TargetModel {
            points: self.points,
            quality: self.fits.map(|f| super::PointQuality {
                contrast: f.contrast,
                support: f.area,
            }),
            vanishing_line: self.vanishing_line,
            plane: self.plane,
            kind: ModelKind::Disks {
                polarity: self.polarity,
                fits: self.fits,
                marked: self.marked,
            },
        }
    }

    fn candidate(&self) -> Candidate {
        Candidate {
            what: format!("4 {} dots", super::polarity_name(self.polarity)),
            points: self.points,
        }
    }
}

/// A quadruple that passed the tests, in convex order (not yet labelled).
#[derive(Debug, Clone)]
struct Quad {
    polarity: Polarity,
    fits: [DiskFit; 4],
    /// Mean dot area, px^2: how prominent it is.
    prominence: f64,
}

fn teach_disks(
    image: &GrayImage,
    prior: &DiskPrior,
    points: Option<&[PixelPoint; 4]>,
    exclude: &[[PixelPoint; 4]],
    params: &Params,
) -> Result<FoundDisks, TargetError> {
    let polarities = match prior.polarity {
        Some(p) => vec![p],
        None => vec![Polarity::Dark, Polarity::Light],
    };
    let mut quads = Vec::new();
    let mut blob_count = 0;
    for polarity in polarities {
        let mut found = blobs(image, polarity, params)?;
        found.retain(|b| !exclude.iter().any(|q| inside(q, b.center)));
        blob_count += found.len();
        match points {
            Some(p) => quads.extend(pick_by_points(image, &found, p, polarity, params)),
            None => quads.extend(quadruples(image, &found, polarity, prior.layout.as_ref(), params)),
        }
    }
    let quad = match points {
        Some(p) => quads
            .into_iter()
            .next()
            .ok_or_else(|| TargetError::BadPoints(format!("no four dots of one polarity near {}", list_points(p))))?,
        None => choose(quads, blob_count)?,
    };
    label(image, quad, prior, points, params)
}

fn list_points(p: &[PixelPoint; 4]) -> String {
    p.iter()
        .map(|q| format!("({:.0}, {:.0})", q.u, q.v))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Whether `p` is inside the convex quadrilateral `q` (either orientation).
fn inside(q: &[PixelPoint; 4], p: PixelPoint) -> bool {
    let side = |a: PixelPoint, b: PixelPoint| (b.u - a.u) * (p.v - a.v) - (b.v - a.v) * (p.u - a.u);
    let s: Vec<f64> = (0..4).map(|k| side(q[k], q[(k + 1) % 4])).collect();
    s.iter().all(|x| *x > 0.0) || s.iter().all(|x| *x < 0.0)
}

/// Every quadruple of blobs that can be the four dots, measured and tested.
fn quadruples(
    image: &GrayImage,
    found: &[Blob],
    polarity: Polarity,
    layout: Option<&DiskLayout>,
    params: &Params,
) -> Vec<Quad> {
    let n = found.len();
    let radius = |b: &Blob| (b.area / std::f64::consts::PI).sqrt();
    let mut pair_ok = vec![false; n * n];
    for i in 0..n {
        for j in i + 1..n {
            let (a, b) = (&found[i], &found[j]);
            let ratio = a.area / b.area;
            // Equal dots at depths up to a factor 2 apart: areas within a factor 8.
            let distance = (a.center.u - b.center.u).hypot(a.center.v - b.center.v);
            let ok = (1.0 / 8.0..=8.0).contains(&ratio) && distance > 2.5 * radius(a).max(radius(b));
            pair_ok[i * n + j] = ok;
            pair_ok[j * n + i] = ok;
        }
    }
    let centers: Vec<PixelPoint> = found.iter().map(|b| b.center).collect();
    let mut scored: Vec<(f64, [usize; 4])> = Vec::new();
    let mut tried = 0usize;
    'outer: for i in 0..n {
        for j in (i + 1..n).filter(|&j| pair_ok[i * n + j]) {
            for k in (j + 1..n).filter(|&k| pair_ok[i * n + k] && pair_ok[j * n + k]) {
                for l in (k + 1..n).filter(|&l| pair_ok[i * n + l] && pair_ok[j * n + l] && pair_ok[k * n + l]) {
                    tried += 1;
                    if tried > params.max_quadruples {
                        break 'outer;
                    }
                    let Some(order) = order_convex([i, j, k, l], &centers) else {
                        continue;
                    };
                    let conics = order.map(|q| found[q].conic);
                    if let Some(score) = outline_score(&conics, &order.map(|q| found[q].covariance), layout) {
                        scored.push((score, order));
                    }
                }
            }
        }
    }
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    if std::env::var_os("AVS_DEBUG_TEACH").is_some() {
        eprintln!("{polarity:?}: {n} blobs, {tried} quads, {} scored", scored.len());
        for b in found {
            eprintln!("  blob ({:.1},{:.1}) area {:.1}", b.center.u, b.center.v, b.area);
        }
        for (s, o) in scored.iter().take(20) {
            let c = o.map(|q| found[q].center);
            let fits = measure(image, o.map(|q| found[q]), polarity, params);
            let r = fits.and_then(|f| conics_of(&f)).and_then(|c| rectify(&c, Radii::Equal));
            eprintln!(
                "  {s:.3} {:?} fit: {:?}",
                c.map(|p| (p.u.round(), p.v.round())),
                r.map(|r| (r.shape_rms, r.area_rms()))
            );
        }
    }
    scored
        .iter()
        .take(MEASURED_CANDIDATES)
        .filter_map(|(_, order)| {
            let fits = measure(image, order.map(|q| found[q]), polarity, params)?;
            fits_pass(&fits, layout).then(|| Quad {
                polarity,
                fits,
                prominence: fits.iter().map(|f| f.area).sum::<f64>() / 4.0,
            })
        })
        .collect()
}

/// The outline test: a score (lower is better) or `None`.
fn outline_score(
    conics: &[Mat3; 4],
    covariances: &[nalgebra::Matrix2<f64>; 4],
    layout: Option<&DiskLayout>,
) -> Option<f64> {
    match layout {
        Some(layout) => {
            let centers = conics.map(|c| crate::geometry::conic::ellipse_from_conic(&c).map(|e| e.0));
            let centers = [centers[0]?, centers[1]?, centers[2]?, centers[3]?];
            // Outline moments run through boundary pixel centres: a little small.
            super::detect::layout_consistency(&centers, covariances, layout, (-0.9, 0.3), 0.3, 0.08).map(|(s, _)| s)
        }
        None => {
            let r = rectify(conics, Radii::Equal)?;
            let (shape, area) = (r.shape_rms, r.area_rms());
            (shape <= MAX_OUTLINE_SHAPE_RMS && area <= MAX_OUTLINE_AREA_RMS)
                .then(|| (shape / MAX_SHAPE_RMS).powi(2) + (area / MAX_AREA_RMS).powi(2))
        }
    }
}

/// The strict test on the gray-level fits.
fn fits_pass(fits: &[DiskFit; 4], layout: Option<&DiskLayout>) -> bool {
    match layout {
        Some(layout) => super::detect::layout_consistency(
            &fits.map(|f| f.center),
            &fits.map(|f| f.covariance),
            layout,
            (-0.4, 0.6),
            0.12,
            0.04,
        )
        .is_some(),
        None => {
            let Some(conics) = conics_of(fits) else { return false };
            rectify(&conics, Radii::Equal).is_some_and(|r| r.shape_rms <= MAX_SHAPE_RMS && r.area_rms() <= MAX_AREA_RMS)
        }
    }
}

fn conics_of(fits: &[DiskFit; 4]) -> Option<[Mat3; 4]> {
    let c = fits.map(|f| f.conic());
    Some([c[0]?, c[1]?, c[2]?, c[3]?])
}

/// The four blobs nearest the given points (one each, distinct), measured.
fn pick_by_points(
    image: &GrayImage,
    found: &[Blob],
    points: &[PixelPoint; 4],
    polarity: Polarity,
    params: &Params,
) -> Option<Quad> {
    let mut chosen = [0usize; 4];
    for (k, p) in points.iter().enumerate() {
        let (best, d) = found
            .iter()
            .enumerate()
            .map(|(i, b)| (i, (b.center.u - p.u).hypot(b.center.v - p.v)))
            .min_by(|a, b| a.1.total_cmp(&b.1))?;
        let r = (found[best].area / std::f64::consts::PI).sqrt();
        if d > (HINT_RADII * r).max(12.0) || chosen[..k].contains(&best) {
            return None;
        }
        chosen[k] = best;
    }
    let fits = measure(image, chosen.map(|q| found[q]), polarity, params)?;
    Some(Quad {
        polarity,
        fits,
        prominence: fits.iter().map(|f| f.area).sum::<f64>() / 4.0,
    })
}

/// The most prominent candidate, unless another is about as prominent.
fn choose(mut quads: Vec<Quad>, blob_count: usize) -> Result<Quad, TargetError> {
    if quads.is_empty() {
        return Err(TargetError::NothingFound(format!(
            "no four equal dots on one plane among {blob_count} blobs"
        )));
    }
    quads.sort_by(|a, b| b.prominence.total_cmp(&a.prominence));
    let same_set = |a: &Quad, b: &Quad| {
        a.fits.iter().all(|f| {
            b.fits
                .iter()
                .any(|g| (f.center.u - g.center.u).hypot(f.center.v - g.center.v) < 1.0)
        })
    };
    let best = &quads[0];
    let rivals: Vec<&Quad> = quads[1..]
        .iter()
        .filter(|q| q.prominence >= EQUAL_PROMINENCE * best.prominence && !same_set(q, best))
        .collect();
    if rivals.is_empty() {
        return Ok(quads.swap_remove(0));
    }
    let describe = |q: &Quad| Candidate {
        what: format!("4 {} dots", super::polarity_name(q.polarity)),
        points: q.fits.map(|f| f.center),
    };
    let mut list = vec![describe(best)];
    list.extend(rivals.into_iter().take(5).map(describe));
    Err(TargetError::Ambiguous(list))
}

/// Labels, the plane's vanishing line and the projected centres of a chosen quadruple.
fn label(
    image: &GrayImage,
    quad: Quad,
    prior: &DiskPrior,
    points: Option<&[PixelPoint; 4]>,
    params: &Params,
) -> Result<FoundDisks, TargetError> {
    let mut fits = quad.fits;
    if points.is_some() {
        // The given order is the labelling; make it clockwise on screen, keeping O_1.
        let c = fits.map(|f| f.center);
        let cross = (c[1].u - c[0].u) * (c[2].v - c[1].v) - (c[1].v - c[0].v) * (c[2].u - c[1].u);
        if order_convex([0, 1, 2, 3], &c).is_none() && order_convex([0, 3, 2, 1], &c).is_none() {
            return Err(TargetError::BadPoints(
                "the four dots are not the corners of a convex quadrilateral, in order".into(),
            ));
        }
        if cross < 0.0 {
            fits = [fits[0], fits[3], fits[2], fits[1]];
        }
    }
    let conics = conics_of(&fits).ok_or_else(|| TargetError::NothingFound("degenerate dot ellipses".into()))?;
    let (plane, line_at) = plane_line(&conics, &fits, prior.layout.as_ref())?;
    let centers = fits.map(|f| f.center);
    let desired_line = line_at(&centers);
    let mut marked = false;
    if points.is_none() {
        let shift = match prior.marked {
            Some(false) => None,
            _ => desired_line.and_then(|l| mark_position(image, &l, &fits, quad.polarity)),
        };
        let shift = match (shift, prior.marked) {
            (Some(k), _) => {
                marked = true;
                k
            }
            (None, Some(true)) => {
                return Err(TargetError::NothingFound(
                    "four dots found but not the mark the target is described with".into(),
                ))
            }
            (None, _) => least_rotation_shift(&centers, &canonical_reference()),
        };
        fits = [0, 1, 2, 3].map(|k| fits[(k + shift) % 4]);
    }
    let points = corrected_centers(&fits, |p| line_at(p), params.center_correction_iterations);
    Ok(FoundDisks {
        polarity: quad.polarity,
        fits,
        points,
        vanishing_line: line_at(&points),
        plane,
        marked,
    })
}

type LineAt = Box<dyn Fn(&[PixelPoint; 4]) -> Option<Vec3>>;

/// How the plane's vanishing line follows from four labelled points of this image.
fn plane_line(
    conics: &[Mat3; 4],
    fits: &[DiskFit; 4],
    layout: Option<&DiskLayout>,
) -> Result<(PlaneLine, LineAt), TargetError> {
    if let Some(layout) = layout {
        if layout.is_parallelogram() {
            return Ok((PlaneLine::Parallelogram, Box::new(parallelogram_vanishing_line)));
        }
        let plate = layout.corners.map(|(x, y)| PixelPoint::new(x, y));
        let plate_to_square = square_to_quad(&plate)
            .and_then(|h| h.try_inverse())
            .ok_or_else(|| TargetError::NothingFound("the layout's points are degenerate".into()))?;
        let line_at = move |p: &[PixelPoint; 4]| {
            let image_from_plate = square_to_quad(p)? * plate_to_square;
            let l = image_from_plate.try_inverse()?.transpose() * Vec3::z();
            Some(l / l.norm())
        };
        return Ok((PlaneLine::Layout, Box::new(line_at)));
    }
    let rectified =
        rectify(conics, Radii::Equal).ok_or_else(|| TargetError::NothingFound("the dots do not rectify".into()))?;
    // A parallelogram's line explains the ellipses about as well as the best line: take
    // it (exact in every frame, no ellipse noise).
    let centers = fits.map(|f| f.center);
    if let Some(l) = parallelogram_vanishing_line(&centers) {
        if shape_rms_at(conics, &l).is_some_and(|s| s <= (2.0 * rectified.shape_rms).max(PARALLELOGRAM_SHAPE_FLOOR)) {
            return Ok((PlaneLine::Parallelogram, Box::new(parallelogram_vanishing_line)));
        }
    }
    let line = rectified.vanishing_line;
    Ok((PlaneLine::Circles, Box::new(move |_| Some(line))))
}

/// A parallelogram's vanishing line is taken when it rectifies the dots' ellipses to this
/// shape RMS (or twice the best line's): the ellipse noise of small dots.
const PARALLELOGRAM_SHAPE_FLOOR: f64 = 0.015;

// ---------------------------------------------------------------------------------------
// Markers

/// A marker seen in the image.
#[derive(Debug, Clone, Copy)]
struct SeenMarker {
    dictionary: MarkerDictionary,
    id: u32,
    /// OpenCV's corner estimates.
    corners: [PixelPoint; 4],
}

fn scan_markers(image: &GrayImage, prior: &MarkerPrior) -> Result<Vec<SeenMarker>, TargetError> {
    let (dictionaries, correction) = match prior.dictionary {
        Some(d) => (vec![d], None),
        None => (MarkerDictionary::ALL.to_vec(), Some(SCAN_ERROR_CORRECTION)),
    };
    let mut seen: Vec<SeenMarker> = Vec::new();
    for dictionary in dictionaries {
        for (id, corners) in aruco::detect_markers_with(image, dictionary, correction)? {
            let same = |m: &SeenMarker| {
                m.corners
                    .iter()
                    .zip(&corners)
                    .all(|(a, b)| (a.u - b.u).hypot(a.v - b.v) < SAME_MARKER_PX)
            };
            if !seen.iter().any(same) {
                seen.push(SeenMarker {
                    dictionary,
                    id,
                    corners,
                });
            }
        }
    }
    Ok(seen)
}

fn nearest_centre<'a>(image: &GrayImage, markers: &'a [SeenMarker]) -> Option<&'a SeenMarker> {
    let (cu, cv) = (0.5 * (image.width() as f64 - 1.0), 0.5 * (image.height() as f64 - 1.0));
    markers.iter().min_by(|a, b| {
        let d = |m: &SeenMarker| {
            let (u, v) = m
                .corners
                .iter()
                .fold((0.0, 0.0), |s, p| (s.0 + p.u / 4.0, s.1 + p.v / 4.0));
            (u - cu).hypot(v - cv)
        };
        d(a).total_cmp(&d(b))
    })
}

fn refined_marker(image: &GrayImage, m: &SeenMarker) -> Result<TargetModel, TargetError> {
    let cells = aruco::marker_cells(m.dictionary)?;
    let (points, quality) = refine_corners(image, &m.corners, cells).map_err(|e| TargetError::MarkerNotFound {
        wanted: format!("marker {} id {}", m.dictionary, m.id),
        seen: format!("seen, but its edges cannot be measured: {e}"),
    })?;
    Ok(TargetModel {
        points,
        quality,
        vanishing_line: parallelogram_vanishing_line(&points),
        plane: PlaneLine::Parallelogram,
        kind: ModelKind::Marker {
            dictionary: m.dictionary,
            id: m.id,
            cells,
        },
    })
}

fn teach_marker(
    image: &GrayImage,
    prior: &MarkerPrior,
    points: Option<&[PixelPoint; 4]>,
) -> Result<TargetModel, TargetError> {
    let seen = scan_markers(image, prior)?;
    let wanted: Vec<SeenMarker> = seen
        .iter()
        .copied()
        .filter(|m| prior.id.is_none_or(|id| m.id == id))
        .collect();
    let chosen = match points {
        Some(p) => wanted
            .iter()
            .min_by(|a, b| hint_distance(a, p).total_cmp(&hint_distance(b, p))),
        None => nearest_centre(image, &wanted),
    };
    let Some(chosen) = chosen else {
        return Err(TargetError::MarkerNotFound {
            wanted: describe_wanted(prior),
            seen: describe_seen(&seen),
        });
    };
    refined_marker(image, chosen)
}

/// Sum over the given points of the distance to the nearest corner.
fn hint_distance(m: &SeenMarker, points: &[PixelPoint; 4]) -> f64 {
    points
        .iter()
        .map(|p| {
            m.corners
                .iter()
                .map(|c| (c.u - p.u).hypot(c.v - p.v))
                .fold(f64::INFINITY, f64::min)
        })
        .sum()
}

fn describe_wanted(prior: &MarkerPrior) -> String {
    match (prior.id, prior.dictionary) {
        (Some(id), Some(d)) => format!("marker id {id} of {d}"),
        (Some(id), None) => format!("marker id {id} (any dictionary)"),
        (None, Some(d)) => format!("a marker of {d}"),
        (None, None) => "a marker".into(),
    }
}

fn describe_seen(seen: &[SeenMarker]) -> String {
    if seen.is_empty() {
        return "no marker seen".into();
    }
    let mut by_dictionary: Vec<(MarkerDictionary, Vec<u32>)> = Vec::new();
    for m in seen {
        match by_dictionary.iter_mut().find(|(d, _)| *d == m.dictionary) {
            Some((_, ids)) => ids.push(m.id),
            None => by_dictionary.push((m.dictionary, vec![m.id])),
        }
    }
    let parts: Vec<String> = by_dictionary
        .into_iter()
        .map(|(d, mut ids)| {
            ids.sort_unstable();
            let ids: Vec<String> = ids.iter().map(u32::to_string).collect();
            format!("{d} id{} {}", if ids.len() > 1 { "s" } else { "" }, ids.join(", "))
        })
        .collect();
    format!("seen: {}", parts.join("; "))
}
