//! Stage 1: the four planar target points `O_1..O_4` in pixels, frame after frame.
//!
//! **Takes** the desired image once ([`teach()`], from what is known of the target:
//! [`TargetPrior`]), then one 8-bit gray frame at a time ([`Tracker::process`]).
//! **Gives** the [`TargetModel`] taught, then per frame an [`Observation`]: `O_1..O_4`
//! labelled as in the desired image, each measured or lost with its reason, or a
//! [`TargetError`]. The four points are what the signals stage fits `G_n` to
//! (`docs/design.md §2.1`); for a parallelogram their sides also give the target plane's
//! vanishing line `l*` (`docs/design.md §2.2`, mode (b)). Teaching, detection and tracking
//! are described in `docs/stages.md`.
//!
//! ```text
//!  frame ─┬─ no track ─> detect:  threshold + outlines (bridge) -> disk candidates
//!         │                        -> quadruples consistent with one homography of the
//!         │                           model (sizes and shapes of all four ellipses)
//!         │                        -> labels (mark, marker id, or least rotation from
//!         │                           the reference = desired image)
//!         └─ track ────> predict (constant velocity; lost points from the others)
//!                         -> gray-level moments in a local window ([`moments`])
//!                         -> consistency (area, shape, background) -> lost / re-acquired
//!  then   ellipse centres -> projected disk centres (pole of the vanishing line)
//! ```
//!
//! The stage knows the *design* of the target ([`TargetModel`]: disk radius over side,
//! polarity, mark, marker dictionary and id), never the camera's intrinsics.

pub mod detect;
pub(crate) mod marker;
pub mod moments;
pub mod teach;
pub mod track;

pub use detect::{detect, Detection};
pub use teach::teach;
pub use track::Tracker;

use crate::bridge::CvError;
use avs_core::geometry::conic::parallelogram_vanishing_line;
use avs_core::geometry::homography::square_to_quad;
use avs_core::geometry::{Mat3, PixelPoint, Vec3};

pub use avs_core::design::{
    DiskLayout, DiskPrior, MarkerDictionary, MarkerPrior, Polarity, TargetPrior, MARK_FRACTION, MARK_RADIUS_RATIO,
    MODEL_CORNERS, PRINTED_RADIUS_OVER_SIDE,
};

/// What the desired image taught: the target as it looks there. Every later frame is
/// detected and tracked against it, with no other prior: the plane maps the desired image
/// to the current one by the homography `G` of the four points, and carries each dot's
/// image conic exactly, `C = G^-T C* G^-1`.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetModel {
    /// `O_1..O_4` in the desired image, labelled (projected dot centres, marker corners).
    pub points: [PixelPoint; 4],
    /// How well each point was measured there (dot: contrast and ink area; marker corner:
    /// edge contrast and edge samples of its two sides).
    pub quality: [PointQuality; 4],
    /// The target plane's vanishing line in the desired image (pixels, unit), when known.
    pub vanishing_line: Option<Vec3>,
    /// Where `vanishing_line` comes from.
    pub plane: PlaneLine,
    /// Dots or marker.
    pub kind: ModelKind,
}

/// How the target plane's vanishing line is known.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlaneLine {
    /// The four points form a parallelogram (a square, a rectangle, a marker): the line
    /// through the meets of opposite sides, exact in every frame.
    Parallelogram,
    /// From the layout's plate coordinates (the homography plate -> image).
    Layout,
    /// From the dots' ellipses alone (they are images of circles of one plane).
    Circles,
}

/// The target's kind, with what later frames are matched against.
// One model per run, never moved in a loop: the dots' fits stay inline.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum ModelKind {
    /// Four dots.
    Disks {
        /// Dark dots on a light plate, or light on dark.
        polarity: Polarity,
        /// The dots as measured in the desired image, in label order.
        fits: [moments::DiskFit; 4],
        /// Whether the `avs target` mark was seen (then it labels every detection).
        marked: bool,
    },
    /// A square fiducial marker.
    Marker {
        /// Its dictionary.
        dictionary: MarkerDictionary,
        /// Its id.
        id: u32,
        /// Cells per side, border included.
        cells: usize,
    },
}

impl TargetModel {
    /// `disks` or `marker`.
    pub fn kind_name(&self) -> &'static str {
        match self.kind {
            ModelKind::Disks { .. } => "disks",
            ModelKind::Marker { .. } => "marker",
        }
    }

    /// One line for people: `4 light dots (marked)`, `marker apriltag_36h11 id 7`.
    pub fn describe(&self) -> String {
        match &self.kind {
            ModelKind::Disks { polarity, marked, .. } => {
                format!(
                    "4 {} dots{}",
                    polarity_name(*polarity),
                    if *marked { " (marked)" } else { "" }
                )
            }
            ModelKind::Marker { dictionary, id, .. } => format!("marker {dictionary} id {id}"),
        }
    }

    /// The homography `G` from the desired image to a frame whose labelled points are
    /// `points` (exact for four points).
    pub(crate) fn homography_to(&self, points: &[PixelPoint; 4]) -> Option<Mat3> {
        let to = square_to_quad(points)?;
        let from = square_to_quad(&self.points)?;
        Some(to * from.try_inverse()?)
    }

    /// The target plane's vanishing line in a frame whose labelled points are `points`:
    /// `G^-T l*` (for a parallelogram, straight from the four points: the same line).
    pub(crate) fn vanishing_line_for(&self, points: &[PixelPoint; 4]) -> Option<Vec3> {
        match self.plane {
            PlaneLine::Parallelogram => parallelogram_vanishing_line(points),
            PlaneLine::Layout | PlaneLine::Circles => {
                let l = self.vanishing_line?;
                let g = self.homography_to(points)?;
                let m = g.try_inverse()?.transpose() * l;
                let n = m.norm();
                (n > 0.0 && n.is_finite()).then(|| m / n)
            }
        }
    }
}

/// `dark` or `light`.
pub fn polarity_name(p: Polarity) -> &'static str {
    match p {
        Polarity::Dark => "dark",
        Polarity::Light => "light",
    }
}

/// Why a point is not measured in this frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LossReason {
    /// The point (or the neighbourhood needed to measure it) is outside the image.
    OutOfImage,
    /// Nothing of the right contrast where it must be (occluded, too dark).
    NotFound,
    /// Something else touches it (a distractor, an occluder's edge).
    Merged,
    /// Its size or shape no longer agrees with the other points.
    ShapeChanged,
}

/// Per-point status.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case", tag = "status", content = "reason")]
pub enum PointStatus {
    /// Measured in this frame.
    Measured,
    /// Not measured; the pixel is a prediction.
    Lost(LossReason),
}

/// How much to trust a measured point.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct PointQuality {
    /// Contrast between feature and background, gray levels.
    pub contrast: f64,
    /// Support: ink area in px^2 (disk) or edge samples (marker corner).
    pub support: f64,
}

/// One labelled target point in one frame.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TargetPoint {
    /// Measured position, or the prediction when lost.
    pub pixel: PixelPoint,
    /// Measured or lost.
    pub status: PointStatus,
    /// Zero when lost.
    pub quality: PointQuality,
}

/// The frame as a whole.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameStatus {
    /// Found from scratch in this frame.
    Detected,
    /// All four tracked from the previous frame.
    Tracked,
    /// Some points lost (their pixels are predictions).
    Partial,
}

/// What the target stage hands on for one frame.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Observation {
    /// `O_1..O_4`, labelled as in the desired image.
    pub points: [TargetPoint; 4],
    /// Detected, tracked or partial.
    pub status: FrameStatus,
}

impl Observation {
    /// The four pixels if all four are measured.
    pub(crate) fn all_measured(&self) -> Option<[PixelPoint; 4]> {
        self.points
            .iter()
            .all(|p| p.status == PointStatus::Measured)
            .then(|| self.points.map(|p| p.pixel))
    }
}

/// Why the stage produced no observation.
#[derive(Debug, thiserror::Error)]
pub enum TargetError {
    /// The frame is empty or too small.
    #[error("image {width}x{height} is too small")]
    BadImage {
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
    },
    /// No arrangement of candidates looks like the target.
    #[error("target not found ({candidates} candidate blobs, none forming the target)")]
    NotFound {
        /// Candidates considered.
        candidates: usize,
    },
    /// Nothing in the desired image looks like a target of the kinds allowed.
    #[error("no target found: {0}")]
    NothingFound(NoTargetReason),
    /// The requested marker is not in view.
    #[error("{wanted} not found ({seen})")]
    MarkerNotFound {
        /// What was looked for (`marker id 7 of apriltag_36h11`).
        wanted: String,
        /// What was seen instead (`seen: apriltag_36h11 ids 0, 3` or `no marker seen`).
        seen: String,
    },
    /// Several candidates fit equally well; each is listed with its pixel positions.
    #[error("{} candidates fit equally well: {}", .0.len(), describe_candidates(.0))]
    Ambiguous(Vec<Candidate>),
    /// Four points were given to pick the target, but they do not pick one.
    #[error("the given points do not pick a target: {0}")]
    BadPoints(BadPointsReason),
    /// Fewer than two points left to predict the others from.
    #[error("track lost: {measured} of 4 points measured")]
    TrackLost {
        /// Points still measured.
        measured: usize,
    },
    /// The frame repeats the previous one (not measured again).
    #[error("the frame repeats the previous one")]
    Duplicate,
    /// OpenCV failed.
    #[error(transparent)]
    Cv(#[from] CvError),
}

/// Why the desired image holds no target ([`TargetError::NothingFound`]).
#[derive(Debug, thiserror::Error)]
pub enum NoTargetReason {
    /// No four blobs of one polarity are images of equal circles on one plane.
    #[error("no four equal dots on one plane among {blobs} blobs")]
    NoDots {
        /// Blobs considered (both polarities).
        blobs: usize,
    },
    /// No marker of any predefined dictionary, and the dots' reason.
    #[error("no marker of the {count} predefined dictionaries, and {0}", count = MarkerDictionary::ALL.len())]
    NoMarkerNorDots(Box<NoTargetReason>),
    /// The chosen dots' ellipses have no conics.
    #[error("degenerate dot ellipses")]
    DegenerateEllipses,
    /// The mark is seen on a side where the given layout cannot have it.
    #[error("four dots found but the mark is not on the side the layout puts it")]
    MarkOffLayout,
    /// The target is described with a mark, and the dots found have none.
    #[error("four dots found but not the mark the target is described with")]
    NoMark,
    /// The layout's plate points fix no homography.
    #[error("the layout's points are degenerate")]
    DegenerateLayout,
    /// The dots' ellipses are not rectified by any vanishing line.
    #[error("the dots do not rectify")]
    NotRectifiable,
    /// A marker's cells could not be drawn to check its reading.
    #[error(transparent)]
    MarkerBits(#[from] crate::bridge::aruco::MarkerError),
}

/// Why four given points pick no target ([`TargetError::BadPoints`]).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum BadPointsReason {
    /// No blob of one polarity lies near each of the points (given here).
    #[error("no four dots of one polarity near {}", list_points(.0))]
    NoDotsNear([PixelPoint; 4]),
    /// The dots near the points, in the given order, do not go around a convex
    /// quadrilateral.
    #[error("the four dots are not the corners of a convex quadrilateral, in order")]
    NotConvex,
}

/// `(u1, v1) (u2, v2) ...`, whole pixels.
fn list_points(p: &[PixelPoint; 4]) -> String {
    p.iter()
        .map(|q| format!("({:.0}, {:.0})", q.u, q.v))
        .collect::<Vec<_>>()
        .join(" ")
}

/// One candidate target in an image, for messages: its kind and pixel positions.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Candidate {
    /// `4 light dots`, `marker aruco_4x4_50 id 3`.
    pub what: String,
    /// Its four points, px.
    pub points: [PixelPoint; 4],
}

fn describe_candidates(c: &[Candidate]) -> String {
    c.iter()
        .map(|c| {
            let pts: Vec<String> = c.points.iter().map(|p| format!("({:.0}, {:.0})", p.u, p.v)).collect();
            format!("{} at {}", c.what, pts.join(" "))
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// Parameters of the stage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// Disk measurement.
    pub fit: moments::DiskFitParams,
    /// Threshold window as a fraction of the image width (odd pixel count, at least 15).
    pub threshold_window_frac: f64,
    /// Threshold offset from the local mean, gray levels.
    pub threshold_offset: f64,
    /// Least disk radius considered, px.
    pub min_radius_px: f64,
    /// Most quadruples scored in one detection (bounds the time on cluttered frames).
    pub max_quadruples: usize,
    /// Largest per-frame change of a disk's area relative to the others' (log ratio).
    pub max_relative_area_change: f64,
    /// Largest change of a disk's normalized shape since the previous frame
    /// (`tr(P^-1 M) / (2 sqrt det(P^-1 M)) - 1`; 0.03 is an axis ratio changing by 1.4).
    pub max_shape_change: f64,
    /// Largest fraction of the background ring that may be something else.
    pub max_ring_outliers: f64,
    /// Iterations of the ellipse-centre correction.
    pub center_correction_iterations: usize,
    /// Tracking: while a point is lost the whole target is searched for every 5 frames;
    /// each failed search of a view that held since the last failed one doubles the wait,
    /// up to this many frames (5 or less, e.g. `0`: every 5 frames, as recorded frames
    /// want, whose camera no controller holds).
    pub max_search_every: usize,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            fit: moments::DiskFitParams::default(),
            threshold_window_frac: 0.05,
            threshold_offset: 6.0,
            min_radius_px: 2.5,
            max_quadruples: 20_000,
            max_relative_area_change: 0.12,
            max_shape_change: 0.03,
            max_ring_outliers: 0.2,
            center_correction_iterations: 3,
            max_search_every: 80,
        }
    }
}

/// The labelled points of `reference` cyclically shifted by `s` so that the rotation from
/// `reference` to `points` is smallest: returns `s` such that label `k` is `points[(k + s) % 4]`.
/// Both quadrilaterals go around in the same direction.
pub(crate) fn least_rotation_shift(points: &[PixelPoint; 4], reference: &[PixelPoint; 4]) -> usize {
    let center = |p: &[PixelPoint; 4]| {
        let (u, v) = p.iter().fold((0.0, 0.0), |a, q| (a.0 + q.u / 4.0, a.1 + q.v / 4.0));
        PixelPoint::new(u, v)
    };
    let (cp, cr) = (center(points), center(reference));
    let mut best = (f64::INFINITY, 0);
    for s in 0..4 {
        // arg sum q_{k+s} conj(r_k): the rotation of the best similarity.
        let (mut re, mut im) = (0.0, 0.0);
        for k in 0..4 {
            let q = points[(k + s) % 4];
            let r = reference[k];
            let (qx, qy) = (q.u - cp.u, q.v - cp.v);
            let (rx, ry) = (r.u - cr.u, r.v - cr.v);
            re += qx * rx + qy * ry;
            im += qy * rx - qx * ry;
        }
        let angle = im.atan2(re).abs();
        if angle < best.0 {
            best = (angle, s);
        }
    }
    best.1
}

/// The model square in image axes, as a reference for the canonical labelling (the
/// labelling of least image rotation from the target frame).
pub(crate) fn canonical_reference() -> [PixelPoint; 4] {
    MODEL_CORNERS.map(|(x, y)| PixelPoint::new(x, y))
}
