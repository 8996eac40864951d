//! Stage 1: the four planar target points `O_1..O_4` in pixels, frame after frame.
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
pub mod marker;
pub mod moments;
pub mod track;

pub use detect::{detect, Detection};
pub use track::Tracker;

use crate::bridge::CvError;
use crate::geometry::PixelPoint;

/// Dark features on a light plate, or light features on a dark plate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Polarity {
    /// Dark features on a light plate.
    Dark,
    /// Light features on a dark plate.
    Light,
}

/// Marker dictionaries (OpenCV `aruco` names).
#[derive(Debug, Clone, Copy, serde::Deserialize, serde::Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum MarkerDictionary {
    /// AprilTag 36h11.
    #[serde(rename = "apriltag_36h11")]
    AprilTag36h11,
    /// ArUco 4x4, 50 ids.
    #[serde(rename = "aruco_4x4_50")]
    Aruco4x4_50,
    /// ArUco 6x6, 250 ids.
    #[serde(rename = "aruco_6x6_250")]
    Aruco6x6_250,
}

/// What the target looks like, in its own plane (side of the square = 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TargetModel {
    /// Four disks centred on the corners of the square.
    Disks {
        /// Disk radius divided by the square's side.
        radius_over_side: f64,
        /// Disk/plate contrast.
        polarity: Polarity,
        /// A dot of radius `0.4 r` on side `O_1 -> O_2`, 35% of the way from `O_1`.
        marked: bool,
    },
    /// A square fiducial marker; its outer corners, in the dictionary's order, are `O_1..O_4`.
    Marker {
        /// The dictionary.
        dictionary: MarkerDictionary,
        /// The marker's id.
        id: u32,
    },
}

/// `O_1..O_4` in the target plane with side 1: `x` right, `y` down, centred.
pub const MODEL_CORNERS: [(f64, f64); 4] = [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)];

/// Where the mark sits in the model plane: 35% of the way from `O_1` to `O_2`.
pub const MARK_FRACTION: f64 = 0.35;
/// Mark radius over disk radius.
pub const MARK_RADIUS_RATIO: f64 = 0.4;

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
    pub fn all_measured(&self) -> Option<[PixelPoint; 4]> {
        self.points
            .iter()
            .all(|p| p.status == PointStatus::Measured)
            .then(|| self.points.map(|p| p.pixel))
    }

    /// How many points are measured.
    pub fn measured_count(&self) -> usize {
        self.points.iter().filter(|p| p.status == PointStatus::Measured).count()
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
    /// The target was found but its labels cannot be told apart (mark not visible).
    #[error("target found but its labelling is ambiguous: {0}")]
    Ambiguous(&'static str),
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
        }
    }
}

/// The labelled points of `reference` cyclically shifted by `s` so that the rotation from
/// `reference` to `points` is smallest: returns `s` such that label `k` is `points[(k + s) % 4]`.
/// Both quadrilaterals go around in the same direction.
pub fn least_rotation_shift(points: &[PixelPoint; 4], reference: &[PixelPoint; 4]) -> usize {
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
pub fn canonical_reference() -> [PixelPoint; 4] {
    MODEL_CORNERS.map(|(x, y)| PixelPoint::new(x, y))
}
