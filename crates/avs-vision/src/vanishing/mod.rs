//! Stage 2: vanishing points and the rotation surrogate `R_bar = A R A^-1`.
//!
//! **Takes** the desired image once, with its target points and line `l*` when known
//! ([`Reference::from_image`]), then per frame the gray frame and, when all four target
//! points are measured, their homography `G_n` ([`Estimator::process`]). **Gives** per
//! frame a [`FrameResult`]: the frame's line families, each reference family matched or
//! lost, and `R_bar` with the mode that formed it ([`Estimate`]), or a
//! [`VanishingError`]. It implements `docs/design.md §2.2`: `G_inf = R_bar` from
//! vanishing-point pairs by mode (a) (the paper's DLT), (b) (the target plane) or (c) (one
//! off-plane direction), its scale and rotation check, and the vanishing points as unit
//! vectors in conditioned pixels (`docs/design.md §3.4`).
//!
//! Per frame, with the desired image's [`Reference`] taught once:
//!
//! ```text
//!  gray frame -> segments    OpenCV detector (bridge), re-measured to ~0.02 px   (segments.rs)
//!             -> families    sequential RANSAC, vanishing points + covariance   (families.rs)
//!             -> labels      desired <-> current vanishing points, no oracle     (correspond.rs)
//!             -> R_bar       mode (a) DLT on >= 4 pairs, mode (b) target plane   (rotation.rs)
//!                            + >= 2 off-plane pairs; theta_bar, signed u_bar
//! ```
//!
//! Next frames are *tracked* ([`Estimator`]): each labelled segment is searched again
//! near its predicted line instead of running the detector, which is several times faster;
//! a family that cannot be followed sends the frame back to full detection.
//!
//! Nothing here knows the intrinsics: vanishing points live in pixel coordinates
//! conditioned by the image size only ([`Conditioning`]).

pub mod correspond;
pub mod families;
pub use avs_core::signals::rotation;
pub mod segments;
mod track;

pub use crate::bridge::lines::LineDetector;
pub use families::{Family, VanishingPoint};
pub use rotation::{RotationError, RotationSurrogate};
pub use segments::Segment;
pub use track::Estimator;
pub(crate) use track::Need;

use crate::bridge::CvError;
use avs_core::geometry::conic::parallelogram_vanishing_line;
use avs_core::geometry::{Conditioning, PixelPoint, Vec3};
use image::GrayImage;

/// Tunable parameters of the stage.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    /// Which OpenCV detector finds the segments (see [`segments`] for the choice).
    pub detector: LineDetector,
    /// Shortest segment kept, px.
    pub min_segment_length: f64,
    /// Half-width of the profiles across a segment, px (under half the gap to the next edge).
    pub profile_half_width: f64,
    /// Distance between profiles along a segment, px.
    pub profile_spacing: f64,
    /// Most profiles per segment.
    pub max_profiles: usize,
    /// Fewest profiles with an edge for a segment to count.
    pub min_profiles: usize,
    /// Distance kept from a segment's ends, px.
    pub end_margin: f64,
    /// Least gray-level step across an edge.
    pub min_edge_contrast: f64,
    /// Largest RMS distance of edge points from their line, px (curved edges fail).
    pub max_edge_rms: f64,
    /// RANSAC inlier test: end points within this of the line through the centroid and
    /// the vanishing point, px.
    pub inlier_distance: f64,
    /// Final membership: a segment belongs to the family it fits best if its squared
    /// normalized residual is at most this (times the family's reduced chi-square,
    /// clamped to `[1, 4]`).
    pub membership_chi2: f64,
    /// Most RANSAC hypotheses per family.
    pub ransac_iterations: usize,
    /// Fewest RANSAC hypotheses per family.
    pub ransac_min_iterations: usize,
    /// Fewest segments in a family.
    pub min_family_segments: usize,
    /// Least total segment length of a family, px.
    pub min_family_support: f64,
    /// Largest standard deviation of a family's vanishing point on the sphere, degrees.
    pub max_vanishing_sigma: f64,
    /// Most families per frame.
    pub max_families: usize,
    /// Seed of the RANSAC draws (results are reproducible).
    pub seed: u64,
    /// A desired vanishing point this close to the target's vanishing line is in-plane,
    /// degrees. (All angle tolerances are angles between unit vectors in conditioned
    /// pixel coordinates, not 3D angles, which would need the intrinsics.)
    pub in_plane_tolerance: f64,
    /// A mode (b) labelling seed needs one pair at least this certain (combined standard
    /// deviation, degrees). 0.4: the floor world's oblique tile families seen by a 759 px
    /// camera have their better pair at 0.33 at the goal itself, and at 0.25 no frame there
    /// was labelled (`tests/stages/vanishing.rs`).
    pub strong_sigma: f64,
    /// Vanishing points less certain than this (standard deviation, degrees) are not labelled.
    pub max_pair_sigma: f64,
    /// Two vanishing points this close (plus five combined sigmas) can match, degrees.
    pub match_tolerance: f64,
    /// Modes (a) and (b), when both are formed, must agree to this, degrees.
    pub mode_agreement: f64,
    /// Largest eigenvalue-modulus defect of an accepted `R_bar`.
    pub max_defect: f64,
    /// Tracking: search for each segment this far from its predicted line, px.
    pub track_search: f64,
    /// Tracking: most profiles per segment (many segments share a vanishing point, so
    /// fewer per segment cost little accuracy and much time).
    pub track_profiles: usize,
    /// Tracking: a family is followed while at least this fraction of its segments is found.
    pub track_keep: f64,
    /// Tracking: detect from scratch at least every this many frames (0: never while
    /// tracking succeeds).
    pub redetect_every: usize,
    /// Tracking: a detection (periodic, or of a frame that lost a family but keeps its mode
    /// of `R_bar`) runs on its own thread beside the control path, and its families join the tracking this many
    /// frames after the frame it was launched on, whatever the threads' timing (`0`: the
    /// frame is detected on the spot, and waits for it).
    pub detect_beside: usize,
    /// Tracking, with `detect_beside > 0`: whether a frame with no family left to track
    /// (and its four target points measured) waits for the detection beside the control
    /// path too (held: no frame costs a detection), rather than being detected in the
    /// frame (answered late rather than not at all, the better choice when a detection
    /// fits in the frame period). A frame without its four points never waits.
    pub beside_when_lost: bool,
    /// Tracking: after a detection of a frame with no family left to track that gave no
    /// `R_bar`, how many such frames pass before the next detection: none after the first
    /// failure, then 1, 3, 7, ... (`2^k - 1`), at most this many (`0`, with
    /// [`Params::max_retry_wait_unseen`] `0` too: every such frame is detected, as
    /// recorded frames want). A camera held for want of `R_bar` keeps seeing
    /// the scene a detection failed on; a frame whose target points moved by more than a
    /// pixel since the last failure, or came into or out of view, is detected at once
    /// (while the target stays unseen the view counts as held, and
    /// [`Params::max_retry_wait_unseen`] bounds the waits instead).
    pub max_retry_wait: usize,
    /// [`Params::max_retry_wait`] when the failed frame did not see the whole target of a
    /// reference that has one: its `R_bar` could serve no command, and the target coming
    /// into view ends the waits, so they may grow longer (`0`: every such frame is
    /// detected).
    pub max_retry_wait_unseen: usize,
    /// Mode (c): a root is chosen by continuity only if it is this close to the last
    /// frame's `R_bar` (relative rotation angle, degrees).
    pub prior_tolerance: f64,
    /// Mode (c): the last `R_bar` serves as the prior for this many frames.
    pub prior_max_age: usize,
    /// Mode (c) without a last `R_bar`: the identity is the prior, within this many degrees.
    pub start_tolerance: f64,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            detector: LineDetector::default(),
            min_segment_length: 15.0,
            profile_half_width: 3.0,
            profile_spacing: 1.5,
            max_profiles: 24,
            min_profiles: 6,
            end_margin: 3.0,
            min_edge_contrast: 12.0,
            max_edge_rms: 0.5,
            inlier_distance: 1.0,
            membership_chi2: 25.0,
            ransac_iterations: 500,
            ransac_min_iterations: 200,
            min_family_segments: 3,
            min_family_support: 120.0,
            max_vanishing_sigma: 5.0,
            max_families: 8,
            seed: 7,
            in_plane_tolerance: 0.5,
            strong_sigma: 0.4,
            max_pair_sigma: 1.0,
            match_tolerance: 0.1,
            mode_agreement: 1.0,
            max_defect: 0.05,
            track_search: 4.0,
            track_profiles: 24,
            track_keep: 0.5,
            redetect_every: 10,
            detect_beside: 1,
            beside_when_lost: false,
            max_retry_wait: 9,
            max_retry_wait_unseen: 255,
            prior_tolerance: 10.0,
            prior_max_age: 30,
            start_tolerance: 60.0,
        }
    }
}

/// Why a frame gave no `R_bar`.
#[derive(Debug, thiserror::Error)]
pub enum VanishingError {
    /// The image is smaller than 16 px on a side.
    #[error("bad image: {width}x{height} is too small")]
    TooSmall {
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
    },
    /// The frame's size differs from the reference's.
    #[error("bad image: frame is {}x{}, the reference {}x{}", .frame.0, .frame.1, .reference.0, .reference.1)]
    WrongSize {
        /// The frame's width and height, px.
        frame: (u32, u32),
        /// The reference's, px.
        reference: (u32, u32),
    },
    /// OpenCV failed.
    #[error(transparent)]
    Cv(#[from] CvError),
    /// Too few matched vanishing points for either mode.
    #[error("{matched} vanishing points matched ({off_plane} off the target plane): mode (a) needs 4, mode (b) the target and 2 off-plane")]
    TooFewVanishingPoints {
        /// Matched pairs.
        matched: usize,
        /// Of which off the target plane.
        off_plane: usize,
    },
    /// The matched directions do not fix the rotation (three coplanar directions).
    #[error("coplanar directions: the matched vanishing points do not fix the rotation ({0})")]
    CoplanarDirections(RotationError),
    /// No family is tracked, and the detection that will find them runs beside the
    /// control path ([`Params::detect_beside`]).
    #[error("the line families are being detected beside the control path ({frames_left} frames to go)")]
    Detecting {
        /// Frames until its families join the tracking.
        frames_left: usize,
    },
    /// No family is tracked, the last detections of such frames gave no `R_bar`, and the
    /// next is due in a few frames ([`Params::max_retry_wait`],
    /// [`Params::max_retry_wait_unseen`]).
    #[error("no line family to track, and the last detection found none to use: the next in {frames_left} frames")]
    Retrying {
        /// Frames until the next detection.
        frames_left: usize,
    },
    /// The estimate is not a conjugate rotation (a bad match or a bad measurement).
    #[error("R_bar rejected: {0}")]
    NotARotation(RotationError),
    /// The labelled pairs or the two modes disagree with the estimate (a wrong label).
    #[error("R_bar rejected: {0}")]
    Inconsistent(Disagreement),
}

/// How the labelled pairs, or the two modes, disagree with an estimated `R_bar`.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Disagreement {
    /// A labelled pair is this many of its tolerances off `R_bar`.
    #[error("a labelled vanishing point is {0:.1} tolerances off R_bar")]
    PairOff(f64),
    /// Mode (b) is a rotation, mode (a) on the same pairs is not (its eigenvalue-modulus
    /// defect).
    #[error("mode (b) is a rotation but mode (a) on the same pairs is not (defect {0:.3})")]
    PaperNotARotation(f64),
    /// Mode (a) is a rotation, mode (b) on the same pairs is not.
    #[error("mode (a) is a rotation but mode (b) on the same pairs is not ({0})")]
    PlaneNotARotation(RotationError),
    /// Modes (a) and (b) differ by this relative rotation angle, degrees.
    #[error("modes (a) and (b) differ by {0:.2} deg")]
    ModesDiffer(f64),
}

/// A vanishing point of the desired image, with what the reference knows about it.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceFamily {
    /// The family in the desired image.
    pub family: Family,
    /// On the target plane's vanishing line (its direction is parallel to the target).
    pub in_plane: bool,
}

/// The target in the desired image as the vanishing stage needs it: its four labelled
/// points and its plane's vanishing line `l*` (pixels), when known.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetPlane {
    /// `p_1*..p_4*`.
    pub points: [PixelPoint; 4],
    /// `l*` in pixels (any scale); `None` when the plane's line is unknown.
    pub vanishing_line: Option<Vec3>,
}

impl From<[PixelPoint; 4]> for TargetPlane {
    /// A parallelogram target (points in order around it): `l*` from its sides.
    fn from(points: [PixelPoint; 4]) -> Self {
        TargetPlane {
            points,
            vanishing_line: parallelogram_vanishing_line(&points),
        }
    }
}

/// What is taught from the desired image: its line families, and the target's vanishing
/// line `l*` when the target is given.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    /// Image size.
    pub size: (u32, u32),
    /// Pixel conditioning of this image size.
    pub conditioning: Conditioning,
    /// The desired families, strongest first; their indices are the labels.
    pub families: Vec<ReferenceFamily>,
    /// The desired target points `p_i*`.
    pub target: Option<[PixelPoint; 4]>,
    /// `l*` in conditioned coordinates, unit.
    pub vanishing_line: Option<Vec3>,
}

impl Reference {
    /// Learn the reference from the desired image and (optionally) the desired target.
    pub fn from_image(
        image: &GrayImage,
        target: Option<TargetPlane>,
        params: &Params,
    ) -> Result<Reference, VanishingError> {
        check_image(image, None)?;
        let conditioning = Conditioning::for_image(image.width(), image.height());
        let segs = segments::detect(image, params)?;
        let found = families::group(&segs, &conditioning, params);
        Ok(Self::from_families(
            found,
            (image.width(), image.height()),
            target,
            params,
        ))
    }

    /// The reference from already measured families.
    pub fn from_families(
        found: Vec<Family>,
        size: (u32, u32),
        target: Option<TargetPlane>,
        params: &Params,
    ) -> Reference {
        let conditioning = Conditioning::for_image(size.0, size.1);
        let vanishing_line = target
            .and_then(|t| t.vanishing_line)
            .map(|l| (conditioning.inverse_matrix().transpose() * l).normalize());
        let target = target.map(|t| t.points);
        let families = found
            .into_iter()
            .map(|family| {
                let in_plane = vanishing_line.is_some_and(|l| {
                    let off = l.dot(&family.vanishing.direction).abs().asin();
                    off <= params.in_plane_tolerance.to_radians() + IN_PLANE_SIGMAS * family.vanishing.sigma()
                });
                ReferenceFamily { family, in_plane }
            })
            .collect();
        Reference {
            size,
            conditioning,
            families,
            target,
            vanishing_line,
        }
    }
}

/// A vanishing point is on a vanishing line when its angle from it (conditioned, on the
/// sphere) is at most `in_plane_tolerance` plus this many of its standard deviations.
pub(crate) const IN_PLANE_SIGMAS: f64 = 3.0;

/// The smallest image side the stage measures, px.
pub(crate) const MIN_IMAGE_SIDE: u32 = 16;

/// The image is large enough, and of the reference's `size` when one is given.
fn check_image(image: &GrayImage, size: Option<(u32, u32)>) -> Result<(), VanishingError> {
    let (width, height) = (image.width(), image.height());
    if width < MIN_IMAGE_SIDE || height < MIN_IMAGE_SIDE {
        return Err(VanishingError::TooSmall { width, height });
    }
    match size {
        Some(reference) if reference != (width, height) => Err(VanishingError::WrongSize {
            frame: (width, height),
            reference,
        }),
        _ => Ok(()),
    }
}

/// Which way `R_bar` was formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// (a): DLT on four or more vanishing-point pairs (the paper's way).
    Paper,
    /// (b): target homography and vanishing line plus two or more off-plane pairs.
    Plane,
    /// (c): target homography and vanishing line, one off-plane pair and the
    /// conjugate-rotation constraint (roots told apart by the last frame's `R_bar`).
    Single,
}

/// What became of one reference family in this frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FamilyStatus {
    /// Matched to `current` (index into [`FrameResult::families`]).
    Matched {
        /// Index of the current family.
        current: usize,
    },
    /// Not found in this frame.
    Lost,
}

/// `R_bar` with how it was obtained.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    /// The surrogate used downstream.
    pub rotation: RotationSurrogate,
    /// The mode that produced it.
    pub mode: Mode,
    /// Mode (a)'s result when it could be formed (the same as `rotation` if `mode` is `Paper`).
    pub paper: Option<RotationSurrogate>,
    /// Mode (b)'s result when it could be formed.
    pub plane: Option<RotationSurrogate>,
    /// Why mode (a) could not be formed, if it could not.
    pub paper_error: Option<RotationError>,
    /// Why mode (b) could not be formed, if it could not.
    pub plane_error: Option<RotationError>,
}

/// Everything the stage says about one frame.
#[derive(Debug)]
pub struct FrameResult {
    /// The current frame's families.
    pub families: Vec<Family>,
    /// Per reference family: matched or lost.
    pub status: Vec<FamilyStatus>,
    /// Whether the families were tracked (true) or detected from scratch.
    pub tracked: bool,
    /// `R_bar`, or why not.
    pub estimate: Result<Estimate, VanishingError>,
}

impl FrameResult {
    /// Matched `(reference, current)` label pairs.
    pub fn pairs(&self) -> Vec<(usize, usize)> {
        self.status
            .iter()
            .enumerate()
            .filter_map(|(r, s)| match s {
                FamilyStatus::Matched { current } => Some((r, *current)),
                FamilyStatus::Lost => None,
            })
            .collect()
    }
}
