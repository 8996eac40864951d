//! The per-frame chain on real pixels: target -> vanishing -> signals, taught once from the
//! desired image. The controller is applied by the caller (closed loop, `avs process`,
//! `avs live`), so the same chain serves every way of running.
//!
//! **Takes** the desired image once ([`Pipeline::teach`], with a
//! [`TargetPrior`]), then gray frames of its size
//! ([`Pipeline::process`]). **Gives** the [`Taught`] target, then per frame a
//! [`FrameOutput`]: the fiducial stage's observation, the vanishing stage's result and the
//! controller's [`Signals`] (`docs/design.md §2`: `G_n` §2.1, `R_bar` §2.2, `theta_bar`
//! and `u_bar` §2.3-2.4, `g33` and `alpha_i` §2.5, `e_v` §2.6), with the time per stage.
//!
//! ```text
//!  desired image --teach--> labelled p_i*, reference line families (vanishing::Reference)
//!  frame --> fiducial::Tracker ---------------------> p_i       (ms_detect)
//!        --> G_n = fit_homography(p_i*, p_i)  (once, for both stages below)
//!        --> vanishing::Estimator (G_n) ---------> R_bar     (ms_vp)
//!        --> signals::compute_with_homography --> Signals   (ms_signals)
//! ```
//!
//! A stage that cannot run leaves its outputs empty and the status says why; the later
//! stages still run on what they have (a frame without `R_bar` still has its points and
//! `G_n`). Nothing here knows the intrinsics.

mod mean;
pub mod record;

pub use mean::{mean_frame, MeanFrameError};

use crate::fiducial::{self, Observation, TargetError, TargetModel, TargetPrior, Tracker};
use crate::vanishing::{self, Estimator, FrameResult, Need, Reference, TargetPlane, VanishingError};
use avs_core::geometry::PixelPoint;
use avs_core::signals::{self, Signals};
use image::GrayImage;
use std::sync::Arc;
use std::time::Instant;

/// Parameters of every stage.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Params {
    /// Stage 1.
    pub fiducial: fiducial::Params,
    /// Stage 2.
    pub vanishing: vanishing::Params,
    /// Stage 3.
    pub signals: signals::Params,
    /// Process a frame identical to the previous one like any other (by default it is
    /// `duplicate-frame`: a camera that repeats a buffer has measured nothing new).
    pub accept_duplicates: bool,
}

impl Params {
    /// For recorded frames, which no control path waits on and no controller held: every
    /// frame answered in full, its vanishing points detected in the frame when tracking
    /// cannot give them (`detect_beside = 0`), and neither stage's detections paced after
    /// failures (`max_retry_wait`, `max_retry_wait_unseen` and `max_search_every` at 0).
    /// A robot loop keeps the defaults.
    pub fn recorded() -> Self {
        let mut params = Self::default();
        params.vanishing.detect_beside = 0;
        params.vanishing.max_retry_wait = 0;
        params.vanishing.max_retry_wait_unseen = 0;
        params.fiducial.max_search_every = 0;
        params
    }
}

/// Milliseconds spent per stage in a frame, or their mean over a run (`None`: the stage
/// did not run).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct StageTimes {
    /// Target detection and tracking.
    pub detect: Option<f64>,
    /// Vanishing points and `R_bar`.
    pub vanishing: Option<f64>,
    /// Homography and signals.
    pub signals: Option<f64>,
    /// The controller.
    pub control: Option<f64>,
    /// Rendering (simulation only).
    pub render: Option<f64>,
}

impl StageTimes {
    /// The measurement chain and the controller (no rendering), ms.
    pub fn chain_ms(&self) -> f64 {
        [self.detect, self.vanishing, self.signals, self.control]
            .iter()
            .flatten()
            .sum()
    }
}

/// Why the desired image could not be taught.
#[derive(Debug, thiserror::Error)]
pub enum TeachError {
    /// The target is not in the desired image.
    #[error("desired image: {0}")]
    Target(#[from] TargetError),
}

/// Why the desired image gave no vanishing reference (then no frame gets `R_bar`).
#[derive(Debug, Clone, thiserror::Error)]
pub enum NoReference {
    /// Fewer than two line families (this many).
    #[error("the desired image shows {0} line families, at least {min} are needed", min = MIN_REFERENCE_FAMILIES)]
    TooFewFamilies(usize),
    /// The vanishing stage failed on the desired image (shared: [`Taught`] is cloned).
    #[error(transparent)]
    Vanishing(Arc<VanishingError>),
}

/// Line families the desired image must show for a vanishing reference: two directions
/// at least, or no mode can form `R_bar`.
const MIN_REFERENCE_FAMILIES: usize = 2;

/// What the desired image gave.
#[derive(Debug, Clone)]
pub struct Taught {
    /// `p_1*..p_4*`, labelled.
    pub points: [PixelPoint; 4],
    /// The target as taught (kind, dots or marker, plane line).
    pub model: TargetModel,
    /// Why the vanishing reference is missing (then no frame gets `R_bar`).
    pub vanishing_error: Option<NoReference>,
}

/// One frame through the chain.
#[derive(Debug)]
pub struct FrameOutput {
    /// Stage 1.
    pub observation: Result<Observation, TargetError>,
    /// Stage 2 (`None` when there is no vanishing reference).
    pub vanishing: Option<FrameResult>,
    /// Stage 3.
    pub signals: Signals,
    /// Per-stage time (`control` and `render` are the caller's).
    pub times: StageTimes,
}

/// The taught chain.
///
/// Taught from a hand-drawn desired image: four dark disks at the corners of a square on a
/// light plate, and the `avs target` mark (a small disk on the side from the first disk to
/// the second) that labels them. The image has no straight edges, so there is no vanishing
/// reference: the frame's points and `G_n` are measured, `R_bar` is not.
///
/// ```
/// use avs_vision::fiducial::{PointStatus, TargetPrior, MARK_FRACTION, MARK_RADIUS_RATIO};
/// use avs_vision::pipeline::{Params, Pipeline};
/// use image::{GrayImage, Luma};
///
/// let centres = [(100.0, 60.0), (220.0, 60.0), (220.0, 180.0), (100.0, 180.0)];
/// let radius = 12.0;
/// let (a, b) = (centres[0], centres[1]);
/// let mark = (a.0 + MARK_FRACTION * (b.0 - a.0), a.1 + MARK_FRACTION * (b.1 - a.1));
/// let mut desired = GrayImage::from_pixel(320, 240, Luma([220]));
/// for y in 0..240 {
///     for x in 0..320 {
///         let inside = |c: (f64, f64), r: f64| (x as f64 - c.0).hypot(y as f64 - c.1) <= r;
///         if centres.iter().any(|&c| inside(c, radius)) || inside(mark, MARK_RADIUS_RATIO * radius) {
///             desired.put_pixel(x, y, Luma([30]));
///         }
///     }
/// }
///
/// let (mut pipeline, taught) = Pipeline::teach(&desired, &TargetPrior::Auto, None, Params::default())?;
/// assert_eq!(taught.model.describe(), "4 dark dots (marked)");
/// // Labelled by the mark: O_1 is the disk it follows, the others clockwise on screen.
/// for (p, c) in taught.points.iter().zip(centres) {
///     assert!((p.u - c.0).hypot(p.v - c.1) < 0.05, "{p:?} {c:?}");
/// }
/// assert!(taught.vanishing_error.is_some());
///
/// // The desired view seen again: every point measured where it was taught, no R_bar.
/// let out = pipeline.process(&desired);
/// let observation = out.observation?;
/// assert!(observation.points.iter().all(|p| p.status == PointStatus::Measured));
/// assert!(out.signals.g_n.is_some() && out.signals.r_bar.is_none());
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone)]
pub struct Pipeline {
    params: Params,
    size: (u32, u32),
    desired: [PixelPoint; 4],
    tracker: Tracker,
    estimator: Option<Estimator>,
    /// Why every frame lacks `R_bar` when there is no vanishing reference, as the signals
    /// stage is told it (formed once, at teaching).
    no_reference: String,
    /// The last frame's pixels (duplicate detection), and its signals if they were not
    /// valid (a repeat of it keeps its reason; a repeat of a valid frame is `Duplicate`).
    last_frame: Vec<u8>,
    last_hold: Option<Signals>,
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

impl Pipeline {
    /// Teach the desired view: find and label the target from what `prior` says of it
    /// (`points`: rough pixel positions of `O_1..O_4` that pick it), and the reference line
    /// families. Fails only if the target is not found; missing line families leave the
    /// chain without `R_bar` (every frame then says `no-rotation`).
    pub fn teach(
        desired: &GrayImage,
        prior: &TargetPrior,
        points: Option<&[PixelPoint; 4]>,
        params: Params,
    ) -> Result<(Pipeline, Taught), TeachError> {
        let model = fiducial::teach(desired, prior, points, &params.fiducial)?;
        let points = model.points;
        let plane = TargetPlane {
            points,
            vanishing_line: model.vanishing_line,
        };
        let (estimator, vanishing_error) = match Reference::from_image(desired, Some(plane), &params.vanishing) {
            Ok(reference) if reference.families.len() >= MIN_REFERENCE_FAMILIES => {
                (Some(Estimator::new(reference, params.vanishing.clone())), None)
            }
            Ok(reference) => (None, Some(NoReference::TooFewFamilies(reference.families.len()))),
            Err(e) => (None, Some(NoReference::Vanishing(Arc::new(e)))),
        };
        let pipeline = Pipeline {
            tracker: Tracker::new(model.clone(), params.fiducial),
            params,
            size: (desired.width(), desired.height()),
            desired: points,
            estimator,
            no_reference: format!(
                "no vanishing reference: {}",
                vanishing_error
                    .as_ref()
                    .map_or_else(|| "not taught".to_string(), NoReference::to_string)
            ),
            last_frame: Vec::new(),
            last_hold: None,
        };
        Ok((
            pipeline,
            Taught {
                points,
                model,
                vanishing_error,
            },
        ))
    }

    /// The desired points.
    pub fn desired_points(&self) -> &[PixelPoint; 4] {
        &self.desired
    }

    /// The desired image's size.
    pub fn size(&self) -> (u32, u32) {
        self.size
    }

    /// The vanishing reference, if the desired image gave one.
    pub fn vanishing_reference(&self) -> Option<&Reference> {
        self.estimator.as_ref().map(|e| e.reference())
    }

    /// Forget every track (the next frame is detected from scratch).
    pub fn reset(&mut self) {
        self.tracker.reset();
        if let Some(e) = self.estimator.as_mut() {
            e.reset();
        }
        self.last_frame.clear();
        self.last_hold = None;
    }

    /// Whether `frame` repeats the last frame's pixels exactly (sensor noise makes two
    /// real exposures differ); remembers `frame` otherwise. A compare that stops at the
    /// first differing byte, then a copy: a repeated frame costs 23 us at 640x480, 103 us
    /// at 1280x720 (`cargo bench --bench pipeline -- duplicate`).
    fn repeats_last(&mut self, frame: &GrayImage) -> bool {
        let raw = frame.as_raw();
        if !self.params.accept_duplicates && !self.last_frame.is_empty() && self.last_frame == *raw {
            return true;
        }
        self.last_frame.clear();
        self.last_frame.extend_from_slice(raw);
        false
    }

    /// One frame through the chain. A frame identical to the previous one is
    /// `duplicate-frame` (or repeats the previous frame's status if that was not valid:
    /// nothing new, so the same reason holds); no stage runs on it.
    pub fn process(&mut self, frame: &GrayImage) -> FrameOutput {
        let mut times = StageTimes::default();
        let t = Instant::now();
        if self.repeats_last(frame) {
            let signals = match &self.last_hold {
                Some(last) => last.clone(),
                None => Signals::unavailable(&self.desired, signals::Status::Duplicate, &self.params.signals),
            };
            times.detect = Some(ms(t));
            return FrameOutput {
                observation: Err(TargetError::Duplicate),
                vanishing: None,
                signals,
                times,
            };
        }
        let observation = if (frame.width(), frame.height()) == self.size {
            self.tracker.process(frame)
        } else {
            self.tracker.reset();
            Err(TargetError::BadImage {
                width: frame.width(),
                height: frame.height(),
            })
        };
        times.detect = Some(ms(t));
        let points = observation.as_ref().ok().and_then(|o| o.all_measured());
        let t = Instant::now();
        let g_n = points.map(|p| signals::fit_homography(&self.desired, &p, self.params.signals.refine_iterations));
        let mut signals_ms = ms(t);
        let t = Instant::now();
        // Without the four points the frame's signals cannot be valid: its vanishing
        // points are not waited for.
        let need = if points.is_some() { Need::Now } else { Need::Later };
        let vanishing = self.estimator.as_mut().map(|e| {
            let g = g_n.as_ref().and_then(|g| g.as_ref().ok());
            e.process_with_homography(frame, g, need)
        });
        times.vanishing = vanishing.as_ref().map(|_| ms(t));
        let t = Instant::now();
        // The reason, not a copy of its text: the signals stage keeps it only when R_bar is
        // missing.
        let rotation: Result<_, &dyn std::fmt::Display> = match &vanishing {
            Some(v) => v.estimate.as_ref().map(|est| &est.rotation).map_err(|e| e as _),
            None => Err(&self.no_reference),
        };
        let signals = signals::compute_with_homography(
            &self.desired,
            points.as_ref().map(|p| p.as_slice()),
            g_n,
            rotation,
            &self.params.signals,
        );
        signals_ms += ms(t);
        times.signals = Some(signals_ms);
        self.last_hold = (signals.status != signals::Status::Valid).then(|| signals.clone());
        FrameOutput {
            observation,
            vanishing,
            signals,
            times,
        }
    }
}
