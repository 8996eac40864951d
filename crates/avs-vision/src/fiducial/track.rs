//! Frame-to-frame tracking of the four labelled points.
//!
//! Per frame, for a disk target:
//!
//! 1. **Predict** each point: constant image velocity from its last two measurements. A
//!    lost point is predicted from the measured ones: the last model-to-image homography
//!    `H` carries `O_k` to where it was; the affine map that moves the measured points'
//!    old images to their predictions moves it to where it must be now.
//! 2. **Measure** each disk by gray-level moments around its prediction, seeded with its
//!    last ellipse ([`fit_disk`]).
//! 3. **Check**: the fit must stay near the prediction, its background ring must be
//!    clean (else something touches it: `Merged`), and its area relative to the other
//!    disks' must be what it was (else it is partly hidden or not the disk:
//!    `ShapeChanged`). A lost point comes back only when all of this holds at its
//!    predicted place, so labels never swap.
//! 4. **Correct** the ellipse centres to projected disk centres (pole of the vanishing line).
//!
//! With fewer than two points left the track is dropped, and the frame is detected from
//! scratch with the last labelled points as the reference for the labels (and, if that
//! fails, every next frame until the target is found).
//!
//! While a point is lost the whole target is searched for now and then (a detection from
//! scratch, taken if it agrees with the measured points): on the fifth frame of the loss,
//! then every 5 frames, and while the searches fail and the points hold within
//! [`SAME_VIEW_PX`] of where the last failed search saw them (a camera held for want of the
//! lost point sees the same frame) the waits double, up to [`Params::max_search_every`];
//! points that move bring the waits back to 5 (a search at once if 5 frames have passed).
//! [`Tracker::detections`] counts the detections run.
//!
//! A marker is tracked by re-measuring its four edges around the predicted corners; if
//! that fails it is detected again.

use super::detect::{detect, Detection, MAX_CENTRE_SHIFT_RADII};
use super::marker::refine_corners;
use super::moments::{fit_disk, DiskFit, FitError};
use super::{
    FrameStatus, LossReason, ModelKind, Observation, Params, PointQuality, PointStatus, Polarity, TargetError,
    TargetModel, TargetPoint, MODEL_CORNERS,
};
use avs_core::geometry::conic::circle_center_from_conic;
use avs_core::geometry::homography::{apply, square_to_quad};
use avs_core::geometry::{Mat3, PixelPoint};
use image::GrayImage;
use nalgebra::{Matrix2, Matrix3, Vector3};

/// What the tracker remembers between frames.
#[derive(Debug, Clone)]
struct State {
    /// Last pixel of each point (measured, or predicted when lost).
    points: [PixelPoint; 4],
    /// Velocity of each point, px per frame (zero unless measured in the last two frames).
    velocity: [(f64, f64); 4],
    /// Measured in the last frame.
    measured: [bool; 4],
    /// Last good measurement of each disk.
    disks: Option<[DiskFit; 4]>,
    /// Each disk's area over the mean of the four, at the last frame with all four.
    relative_area: [f64; 4],
    /// Model square to image, at the last frame.
    image_from_model: Option<Mat3>,
    /// Frames since the last full detection attempt while some point is lost.
    frames_since_search: usize,
    /// Frames from one such search to the next ([`SEARCH_EVERY_FRAMES`], doubled by a
    /// failed search of a view that held since the last failed one, at most
    /// [`Params::max_search_every`]).
    search_every: usize,
    /// The points at the last failed search (`None`: none since all four were measured,
    /// or the view changed since).
    searched: Option<[PixelPoint; 4]>,
}

/// Detects, then tracks, the target; one [`Observation`] per frame.
#[derive(Debug, Clone)]
pub struct Tracker {
    model: TargetModel,
    params: Params,
    state: Option<State>,
    /// Last labelled points, kept when the track is dropped (labels for re-detection).
    last_labelled: Option<[PixelPoint; 4]>,
    /// Detections from scratch run so far ([`Tracker::detections`]).
    detections: usize,
}

impl Tracker {
    /// A tracker of the target taught from the desired image (see [`super::teach()`]).
    pub fn new(model: TargetModel, params: Params) -> Self {
        Self {
            model,
            params,
            state: None,
            last_labelled: None,
            detections: 0,
        }
    }

    /// How many detections from scratch this tracker has run, found or not: the first
    /// frame's and every re-acquisition, and the searches for the whole target while a
    /// point is lost. Each costs a full detection (milliseconds in clutter), a tracked
    /// frame tens of microseconds.
    pub fn detections(&self) -> usize {
        self.detections
    }

    /// [`detect`], counted.
    fn detect_counted(
        &mut self,
        image: &GrayImage,
        reference: Option<&[PixelPoint; 4]>,
    ) -> Result<Detection, TargetError> {
        self.detections += 1;
        detect(image, &self.model, &self.params, reference)
    }

    /// Forget the track: the next frame is detected from scratch.
    pub(crate) fn reset(&mut self) {
        self.state = None;
        self.last_labelled = None;
    }

    /// Process one frame.
    pub fn process(&mut self, image: &GrayImage) -> Result<Observation, TargetError> {
        if image.width() < 16 || image.height() < 16 {
            return Err(TargetError::BadImage {
                width: image.width(),
                height: image.height(),
            });
        }
        if self.state.is_none() {
            return self.acquire(image);
        }
        match self.model.kind {
            ModelKind::Disks { polarity, .. } => self.track_disks(image, polarity),
            ModelKind::Marker { cells, .. } => self.track_marker(image, cells),
        }
    }

    fn acquire(&mut self, image: &GrayImage) -> Result<Observation, TargetError> {
        let reference = self.last_labelled;
        let found = self.detect_counted(image, reference.as_ref())?;
        Ok(self.start(&found))
    }

    fn start(&mut self, found: &Detection) -> Observation {
        let relative_area = found.disks.map(|d| relative_areas(&d)).unwrap_or([1.0; 4]);
        self.state = Some(State {
            points: found.points,
            velocity: [(0.0, 0.0); 4],
            measured: [true; 4],
            disks: found.disks,
            relative_area,
            image_from_model: square_to_quad(&found.points),
            frames_since_search: 0,
            search_every: SEARCH_EVERY_FRAMES,
            searched: None,
        });
        self.last_labelled = Some(found.points);
        Observation {
            points: [0, 1, 2, 3].map(|k| TargetPoint {
                pixel: found.points[k],
                status: PointStatus::Measured,
                quality: found.quality[k],
            }),
            status: FrameStatus::Detected,
        }
    }

    fn track_marker(&mut self, image: &GrayImage, cells: usize) -> Result<Observation, TargetError> {
        let st = self.state.as_ref().expect("tracking");
        let predicted = [0, 1, 2, 3].map(|k| {
            let (du, dv) = st.velocity[k];
            PixelPoint::new(st.points[k].u + du, st.points[k].v + dv)
        });
        match refine_corners(image, &predicted, cells) {
            Ok((points, quality)) => {
                let st = self.state.as_mut().expect("tracking");
                for ((vel, new), old) in st.velocity.iter_mut().zip(&points).zip(&st.points) {
                    *vel = (new.u - old.u, new.v - old.v);
                }
                st.points = points;
                st.image_from_model = square_to_quad(&points);
                self.last_labelled = Some(points);
                Ok(Observation {
                    points: [0, 1, 2, 3].map(|k| TargetPoint {
                        pixel: points[k],
                        status: PointStatus::Measured,
                        quality: quality[k],
                    }),
                    status: FrameStatus::Tracked,
                })
            }
            Err(_) => {
                self.state = None;
                match self.acquire(image) {
                    Ok(obs) => Ok(obs),
                    Err(TargetError::NotFound { .. }) => Ok(lost_everywhere(&predicted, image)),
                    Err(e) => Err(e),
                }
            }
        }
    }

    /// One frame of a disk track (steps as in the module doc): measure each disk at its
    /// prediction ([`measure_disks`]), check sizes, shapes and twins, correct the centres,
    /// and remember ([`Self::remember`]).
    fn track_disks(&mut self, image: &GrayImage, polarity: Polarity) -> Result<Observation, TargetError> {
        let params = self.params;
        let st = self.state.as_ref().expect("tracking").clone();
        let last = st.disks.expect("disk tracks hold disk fits");
        let predicted = predict(&st);
        let mut fits = measure_disks(image, &st, &last, &predicted, polarity, &params);
        // 3. Size and shape against the others; never two labels on one disk.
        check_areas(&mut fits, &st, &last, params.max_relative_area_change);
        check_shapes(&mut fits, &st, &last, params.max_shape_change);
        reject_twins(&mut fits);
        // 4. Projected centres; lost points stay at their predictions.
        let points = corrected_points(&self.model, &fits, &predicted, params.center_correction_iterations);
        let observation = frame_observation(&fits, &points);
        Ok(self.remember(image, &st, last, &fits, points, observation))
    }

    /// Keep what the next frame needs, and hand on `observation`. With fewer than
    /// [`MIN_TRACKED_POINTS`] measured the track is dropped and the target found again in
    /// this frame, labelled by least rotation from where it just was. Otherwise the new
    /// state (velocities of the points measured in both frames); and while a point is
    /// lost, every [`SEARCH_EVERY_FRAMES`] frames the whole target is detected again and
    /// taken if it agrees with the measured points to [`AGREE_PX`]; while such searches
    /// fail and the points hold still, the waits between them double (at most
    /// [`Params::max_search_every`]).
    fn remember(
        &mut self,
        image: &GrayImage,
        st: &State,
        last: [DiskFit; 4],
        fits: &[Result<DiskFit, LossReason>; 4],
        points: [PixelPoint; 4],
        observation: Observation,
    ) -> Observation {
        let measured = fits.each_ref().map(|f| f.is_ok());
        let count = measured.iter().filter(|m| **m).count();
        if count < MIN_TRACKED_POINTS {
            // Too little left to predict from: find the target again in this frame,
            // labelled by least rotation from where it just was.
            self.state = None;
            self.last_labelled = Some(points);
            if let Ok(found) = self.detect_counted(image, Some(&st.points)) {
                return self.start(&found);
            }
            return observation;
        }
        let mut disks = last;
        let mut velocity = [(0.0, 0.0); 4];
        for k in 0..4 {
            if let Ok(f) = &fits[k] {
                disks[k] = *f;
                if st.measured[k] {
                    velocity[k] = (points[k].u - st.points[k].u, points[k].v - st.points[k].v);
                }
            }
        }
        let mut next = State {
            points,
            velocity,
            measured,
            disks: Some(disks),
            relative_area: if count == 4 {
                relative_areas(&disks)
            } else {
                st.relative_area
            },
            image_from_model: square_to_quad(&points).or(st.image_from_model),
            frames_since_search: if count == 4 { 0 } else { st.frames_since_search + 1 },
            search_every: st.search_every,
            searched: st.searched,
        };
        // All four measured, or the view moved since the last failed search: searches are
        // due at the first pace again.
        if count == 4 || next.searched.is_some_and(|then| !same_view(&then, &points)) {
            next.search_every = SEARCH_EVERY_FRAMES;
            next.searched = None;
        }
        self.last_labelled = Some(points);
        // A point lost for a while may be far from its prediction: look for the whole
        // target now and then, and take it only if it agrees with the measured points.
        if count < 4 && next.frames_since_search >= next.search_every {
            next.frames_since_search = 0;
            if let Ok(found) = self.detect_counted(image, Some(&points)) {
                let agrees = (0..4)
                    .filter(|&k| measured[k])
                    .all(|k| (found.points[k].u - points[k].u).hypot(found.points[k].v - points[k].v) < AGREE_PX);
                if agrees {
                    return self.start(&found);
                }
            }
            // Failed: a held camera sees the same frame again, so the next search of this
            // view waits twice as long.
            if next.searched.is_some() {
                let longest = self.params.max_search_every.max(SEARCH_EVERY_FRAMES);
                next.search_every = (2 * next.search_every).min(longest);
            }
            next.searched = Some(points);
        }
        self.state = Some(next);
        observation
    }
}

/// With fewer measured points than this the track is dropped.
const MIN_TRACKED_POINTS: usize = 2;
/// While a point is lost, the whole target is detected again every this many frames
/// (a failed search of a view that held since the last failed one doubles it, up to
/// [`Params::max_search_every`]: a camera held for want of the lost points keeps seeing
/// what the search failed on),
const SEARCH_EVERY_FRAMES: usize = 5;
/// and taken if every measured point is within this of its detection, px.
const AGREE_PX: f64 = 1.5;
/// A view holds while every point stays within this of where the last failed search saw
/// it, px: far above the noise of a held camera's points (hundredths of a pixel), far
/// below a moving camera's motion (the vanishing stage's pacing uses it too).
pub(crate) const SAME_VIEW_PX: f64 = 1.0;
/// A disk's fit must lie within this fraction of its minor semi-axis of its prediction,
const GATE_MINOR_FRACTION: f64 = 0.5;
/// or within this many pixels.
const MIN_GATE_PX: f64 = 2.0;
/// A disk not where it was predicted is searched for in a window of half-side this many
/// major semi-axes,
const SEARCH_MAJORS: f64 = 2.5;
/// or this many pixels.
const MIN_SEARCH_HALF_PX: f64 = 12.0;
/// Two fits this close, px, are one disk.
const TWIN_PX: f64 = 2.0;

/// Step 2: each disk measured around its prediction ([`measure_at`]) within a gate of
/// [`GATE_MINOR_FRACTION`] of its minor semi-axis (at least [`MIN_GATE_PX`]); a point
/// measured in the last frame that is not found there is searched for in a window of
/// half-side [`SEARCH_MAJORS`] major semi-axes (at least [`MIN_SEARCH_HALF_PX`],
/// [`search_blob`]) and measured where it is found.
fn measure_disks(
    image: &GrayImage,
    st: &State,
    last: &[DiskFit; 4],
    predicted: &[PixelPoint; 4],
    polarity: Polarity,
    params: &Params,
) -> [Result<DiskFit, LossReason>; 4] {
    let (w, h) = (image.width() as f64, image.height() as f64);
    let mut fits: [Result<DiskFit, LossReason>; 4] = [Err(LossReason::NotFound); 4];
    for k in 0..4 {
        let p = predicted[k];
        if !(p.u >= 0.0 && p.v >= 0.0 && p.u <= w - 1.0 && p.v <= h - 1.0) {
            fits[k] = Err(LossReason::OutOfImage);
            continue;
        }
        // A covariance without eigenvalues (not finite) gives NaN axes and the fallback gate.
        let eig = avs_core::geometry::symmetric_eigen(last[k].covariance)
            .map_or(nalgebra::Vector2::repeat(f64::NAN), |e| e.eigenvalues);
        let (minor, major) = (2.0 * eig.min().max(0.0).sqrt(), 2.0 * eig.max().max(0.0).sqrt());
        let gate = (GATE_MINOR_FRACTION * minor).max(MIN_GATE_PX);
        fits[k] = measure_at(image, p, &last[k].covariance, gate, polarity, params);
        if fits[k].is_err() && st.measured[k] && fits[k] != Err(LossReason::OutOfImage) {
            let half = (SEARCH_MAJORS * major).max(MIN_SEARCH_HALF_PX);
            if let Some((c, cov)) = search_blob(image, p, &last[k], polarity, half) {
                if let ok @ Ok(_) = measure_at(image, c, &cov, gate, polarity, params) {
                    fits[k] = ok;
                }
            }
        }
    }
    fits
}

/// Never two labels on one disk: a fit within [`TWIN_PX`] of another still measured one
/// is `Merged` (in label order).
fn reject_twins(fits: &mut [Result<DiskFit, LossReason>; 4]) {
    for k in 0..4 {
        let Ok(f) = fits[k] else { continue };
        let twin = (0..4).any(|j| {
            j != k
                && fits[j]
                    .as_ref()
                    .is_ok_and(|g| (g.center.u - f.center.u).hypot(g.center.v - f.center.v) < TWIN_PX)
        });
        if twin {
            fits[k] = Err(LossReason::Merged);
        }
    }
}

/// The frame's observation: measured points with their quality, lost ones at their
/// predictions with the reason; `Tracked` when all four are measured, else `Partial`.
fn frame_observation(fits: &[Result<DiskFit, LossReason>; 4], points: &[PixelPoint; 4]) -> Observation {
    let count = fits.iter().filter(|f| f.is_ok()).count();
    Observation {
        points: [0, 1, 2, 3].map(|k| match &fits[k] {
            Ok(f) => TargetPoint {
                pixel: points[k],
                status: PointStatus::Measured,
                quality: PointQuality {
                    contrast: f.contrast,
                    support: f.area,
                },
            },
            Err(reason) => TargetPoint {
                pixel: points[k],
                status: PointStatus::Lost(*reason),
                quality: PointQuality::default(),
            },
        }),
        status: if count == 4 {
            FrameStatus::Tracked
        } else {
            FrameStatus::Partial
        },
    }
}

/// Measure a disk near `p`: it must be found within `gate` px with a clean background.
fn measure_at(
    image: &GrayImage,
    p: PixelPoint,
    covariance: &Matrix2<f64>,
    gate: f64,
    polarity: Polarity,
    params: &Params,
) -> Result<DiskFit, LossReason> {
    match fit_disk(image, p, covariance, polarity, &params.fit) {
        Ok(f) if (f.center.u - p.u).hypot(f.center.v - p.v) > gate => Err(LossReason::Merged),
        Ok(f) if f.ring_outliers > params.max_ring_outliers => Err(LossReason::Merged),
        Ok(f) => Ok(f),
        Err(FitError::OutOfImage) => Err(LossReason::OutOfImage),
        Err(FitError::NotFilled { .. } | FitError::NotConverged) => Err(LossReason::ShapeChanged),
        Err(FitError::LowContrast { .. } | FitError::Degenerate) => Err(LossReason::NotFound),
    }
}

/// Look for the disk in a window of half-side `half` around `p`: threshold halfway between
/// its last background and disk levels, and take the connected region nearest to `p`
/// whose area and fill are those of the last measurement. Returns its centroid and
/// second moments (binary), a seed for [`fit_disk`].
fn search_blob(
    image: &GrayImage,
    p: PixelPoint,
    last: &DiskFit,
    polarity: Polarity,
    half: f64,
) -> Option<(PixelPoint, Matrix2<f64>)> {
    let (w, h) = (image.width() as i64, image.height() as i64);
    let u0 = ((p.u - half).floor() as i64).max(0);
    let v0 = ((p.v - half).floor() as i64).max(0);
    let u1 = ((p.u + half).ceil() as i64).min(w - 1);
    let v1 = ((p.v + half).ceil() as i64).min(h - 1);
    if u1 - u0 < MIN_SEARCH_WINDOW_PX || v1 - v0 < MIN_SEARCH_WINDOW_PX {
        return None;
    }
    let (ww, wh) = ((u1 - u0 + 1) as usize, (v1 - v0 + 1) as usize);
    let mut mask = ink_mask(image, (u0, v0, u1, v1), last, polarity);
    let mut best: Option<(f64, PixelPoint, Matrix2<f64>)> = None;
    let mut stack = Vec::new();
    for start in 0..mask.len() {
        if mask[start] != 1 {
            continue;
        }
        let region = flood(&mut mask, &mut stack, start, (ww, wh));
        let Some((mu, mv, cov)) = region.as_disk(last) else {
            continue;
        };
        let c = PixelPoint::new(u0 as f64 + mu, v0 as f64 + mv);
        let d = (c.u - p.u).hypot(c.v - p.v);
        if best.as_ref().is_none_or(|b| d < b.0) {
            best = Some((d, c, cov));
        }
    }
    best.map(|(_, c, cov)| (c, cov))
}

/// The search window must be at least this many pixels wide and high (plus one).
const MIN_SEARCH_WINDOW_PX: i64 = 4;
/// A region found by the search has between these fractions of the last measured area,
const SEARCH_AREA_RANGE: (f64, f64) = (0.4, 2.5);
/// and this area over that of the ellipse of its second moments (a filled ellipse: 1).
const SEARCH_FILL: std::ops::RangeInclusive<f64> = 0.8..=1.2;

/// The window `(u0, v0, u1, v1)` (inclusive) thresholded halfway between the disk's last
/// background and disk levels, row-major: 1 ink, 0 background.
fn ink_mask(image: &GrayImage, (u0, v0, u1, v1): (i64, i64, i64, i64), last: &DiskFit, polarity: Polarity) -> Vec<u8> {
    let w = image.width() as i64;
    let sign = match polarity {
        Polarity::Dark => 1.0,
        Polarity::Light => -1.0,
    };
    let threshold = last.background - sign * 0.5 * last.contrast;
    let raw = image.as_raw();
    let mut mask: Vec<u8> = Vec::with_capacity(((u1 - u0 + 1) * (v1 - v0 + 1)) as usize);
    for v in v0..=v1 {
        let row = &raw[(v * w + u0) as usize..=(v * w + u1) as usize];
        mask.extend(row.iter().map(|&g| u8::from(sign * (threshold - g as f64) > 0.0)));
    }
    mask
}

/// A connected region of a mask: pixel count, sums of `x`, `y`, `x^2`, `x y`, `y^2`
/// (window coordinates), and whether it touches the window's border.
#[derive(Debug, Clone, Copy, Default)]
struct Region {
    n: f64,
    su: f64,
    sv: f64,
    suu: f64,
    suv: f64,
    svv: f64,
    touches: bool,
}

impl Region {
    /// The region as a seed for the disk last measured as `last`: its centroid (window
    /// coordinates) and second moments with the pixel box added (`+ 1/12`), if it does not
    /// touch the border, its area is within [`SEARCH_AREA_RANGE`] of the last one and its
    /// fill within [`SEARCH_FILL`].
    fn as_disk(&self, last: &DiskFit) -> Option<(f64, f64, Matrix2<f64>)> {
        let n = self.n;
        if self.touches || !(n > SEARCH_AREA_RANGE.0 * last.area && n < SEARCH_AREA_RANGE.1 * last.area) {
            return None;
        }
        let (mu, mv) = (self.su / n, self.sv / n);
        let cov = Matrix2::new(
            self.suu / n - mu * mu + 1.0 / 12.0,
            self.suv / n - mu * mv,
            self.suv / n - mu * mv,
            self.svv / n - mv * mv + 1.0 / 12.0,
        );
        let det = cov.determinant();
        let fill = n / (4.0 * std::f64::consts::PI * det.max(1e-12).sqrt());
        SEARCH_FILL.contains(&fill).then_some((mu, mv, cov))
    }
}

/// The 4-connected region of ink (1) in `mask` (`size` = width, height) from `start`, marked
/// visited (2) on the way; `stack` is scratch space.
fn flood(mask: &mut [u8], stack: &mut Vec<usize>, start: usize, (ww, wh): (usize, usize)) -> Region {
    mask[start] = 2;
    stack.push(start);
    let mut r = Region::default();
    while let Some(i) = stack.pop() {
        let (x, y) = (i % ww, i / ww);
        let (fx, fy) = (x as f64, y as f64);
        r.n += 1.0;
        r.su += fx;
        r.sv += fy;
        r.suu += fx * fx;
        r.suv += fx * fy;
        r.svv += fy * fy;
        r.touches |= x == 0 || y == 0 || x == ww - 1 || y == wh - 1;
        let mut visit = |j: usize| {
            if mask[j] == 1 {
                mask[j] = 2;
                stack.push(j);
            }
        };
        if x > 0 {
            visit(i - 1);
        }
        if x + 1 < ww {
            visit(i + 1);
        }
        if y > 0 {
            visit(i - ww);
        }
        if y + 1 < wh {
            visit(i + ww);
        }
    }
    r
}

/// Whether every point of `now` is within [`SAME_VIEW_PX`] of its place in `then` (the
/// vanishing stage's pacing asks it too).
pub(crate) fn same_view(then: &[PixelPoint; 4], now: &[PixelPoint; 4]) -> bool {
    then.iter()
        .zip(now)
        .all(|(a, b)| (a.u - b.u).hypot(a.v - b.v) <= SAME_VIEW_PX)
}

/// Every point lost at its prediction (the whole target disappeared).
fn lost_everywhere(predicted: &[PixelPoint; 4], image: &GrayImage) -> Observation {
    let (w, h) = (image.width() as f64, image.height() as f64);
    Observation {
        points: predicted.map(|p| TargetPoint {
            pixel: p,
            status: PointStatus::Lost(if p.u < 0.0 || p.v < 0.0 || p.u > w - 1.0 || p.v > h - 1.0 {
                LossReason::OutOfImage
            } else {
                LossReason::NotFound
            }),
            quality: PointQuality::default(),
        }),
        status: FrameStatus::Partial,
    }
}

/// Each disk's area over the mean of the four.
fn relative_areas(disks: &[DiskFit; 4]) -> [f64; 4] {
    let mean = disks.iter().map(|d| d.area).sum::<f64>() / 4.0;
    disks.map(|d| d.area / mean)
}

/// Step 1: predictions (see the module doc).
fn predict(st: &State) -> [PixelPoint; 4] {
    let mut predicted = [0, 1, 2, 3].map(|k| {
        let (du, dv) = st.velocity[k];
        PixelPoint::new(st.points[k].u + du, st.points[k].v + dv)
    });
    let Some(h) = st.image_from_model else { return predicted };
    let known: Vec<usize> = (0..4).filter(|&k| st.measured[k]).collect();
    if known.len() == 4 || known.len() < 2 {
        return predicted;
    }
    // Old images of the model corners under the last homography.
    let Some(old) = MODEL_CORNERS.iter().map(|c| apply(&h, *c)).collect::<Option<Vec<_>>>() else {
        return predicted;
    };
    let from: Vec<PixelPoint> = known.iter().map(|&k| old[k]).collect();
    let to: Vec<PixelPoint> = known.iter().map(|&k| predicted[k]).collect();
    if let Some(a) = affine_or_similarity(&from, &to) {
        for k in (0..4).filter(|k| !st.measured[*k]) {
            let p = a * Vector3::new(old[k].u, old[k].v, 1.0);
            predicted[k] = PixelPoint::new(p[0], p[1]);
        }
    }
    predicted
}

/// The affine map through three correspondences, or the similarity through two.
fn affine_or_similarity(from: &[PixelPoint], to: &[PixelPoint]) -> Option<Matrix3<f64>> {
    match from.len() {
        3 => {
            let src = Matrix3::from_columns(&from.iter().map(|p| p.to_homogeneous()).collect::<Vec<_>>());
            let dst = Matrix3::from_columns(&to.iter().map(|p| p.to_homogeneous()).collect::<Vec<_>>());
            Some(dst * src.try_inverse()?)
        }
        2 => {
            // z' = a z + b with complex a, b.
            let (z0, z1) = ((from[0].u, from[0].v), (from[1].u, from[1].v));
            let (w0, w1) = ((to[0].u, to[0].v), (to[1].u, to[1].v));
            let dz = (z1.0 - z0.0, z1.1 - z0.1);
            let dw = (w1.0 - w0.0, w1.1 - w0.1);
            let n = dz.0 * dz.0 + dz.1 * dz.1;
            if n < 1e-9 {
                return None;
            }
            let a = ((dw.0 * dz.0 + dw.1 * dz.1) / n, (dw.1 * dz.0 - dw.0 * dz.1) / n);
            let b = (w0.0 - (a.0 * z0.0 - a.1 * z0.1), w0.1 - (a.0 * z0.1 + a.1 * z0.0));
            Some(Matrix3::new(a.0, -a.1, b.0, a.1, a.0, b.1, 0.0, 0.0, 1.0))
        }
        _ => None,
    }
}

/// Step 3, size: each measured disk's area against what the others say it should be.
fn check_areas(fits: &mut [Result<DiskFit, LossReason>; 4], st: &State, last: &[DiskFit; 4], tolerance: f64) {
    // Scale of the target now, from each measured disk: area / relative area.
    let scales: Vec<(usize, f64)> = (0..4)
        .filter_map(|k| fits[k].as_ref().ok().map(|f| (k, f.area / st.relative_area[k])))
        .collect();
    for &(k, _) in &scales {
        let others: Vec<f64> = scales.iter().filter(|(j, _)| *j != k).map(|(_, s)| *s).collect();
        let area = fits[k].as_ref().map(|f| f.area).unwrap_or(0.0);
        let expected = if others.is_empty() {
            last[k].area
        } else {
            median(others) * st.relative_area[k]
        };
        // With only one other disk, one of the two is wrong: both fail, which is right
        // (there is nothing to say which).
        if (area / expected).ln().abs() > tolerance {
            fits[k] = Err(LossReason::ShapeChanged);
        }
    }
}

/// The median (NaN for none).
fn median(v: Vec<f64>) -> f64 {
    avs_core::stats::median(&v).unwrap_or(f64::NAN)
}

/// Step 3, shape: a disk tracked in the last frame whose shape changed by more than
/// `tolerance` *and* much more than the others' did (motion blur or a turn changes them
/// all alike; an occluder or a distractor changes one).
fn check_shapes(fits: &mut [Result<DiskFit, LossReason>; 4], st: &State, last: &[DiskFit; 4], tolerance: f64) {
    let changes: Vec<(usize, f64)> = (0..4)
        .filter(|&k| st.measured[k])
        .filter_map(|k| {
            fits[k]
                .as_ref()
                .ok()
                .map(|f| (k, shape_change(&last[k].covariance, &f.covariance)))
        })
        .collect();
    for &(k, s) in &changes {
        let others: Vec<f64> = changes.iter().filter(|(j, _)| *j != k).map(|(_, c)| *c).collect();
        let typical = if others.is_empty() { 0.0 } else { median(others) };
        if s > tolerance && s > SHAPE_CHANGE_FACTOR * typical {
            fits[k] = Err(LossReason::ShapeChanged);
        }
    }
}

/// A disk's shape changed alone when its change exceeds the others' median by this factor.
const SHAPE_CHANGE_FACTOR: f64 = 3.0;

/// `tr(P^-1 M) / (2 sqrt det(P^-1 M)) - 1`: zero iff the ellipses have the same shape and
/// orientation (whatever their sizes).
fn shape_change(previous: &Matrix2<f64>, current: &Matrix2<f64>) -> f64 {
    let Some(inv) = previous.try_inverse() else {
        return f64::INFINITY;
    };
    let m = inv * current;
    let det = m.determinant();
    if det > 0.0 {
        m.trace() / (2.0 * det.sqrt()) - 1.0
    } else {
        f64::INFINITY
    }
}

/// Step 4: measured disks move from their ellipse centres to the poles of the plane's
/// vanishing line where the points are (measured centres, predictions for lost points).
fn corrected_points(
    model: &TargetModel,
    fits: &[Result<DiskFit, LossReason>; 4],
    predicted: &[PixelPoint; 4],
    iterations: usize,
) -> [PixelPoint; 4] {
    let mut points = [0, 1, 2, 3].map(|k| fits[k].as_ref().map(|f| f.center).unwrap_or(predicted[k]));
    let centers = points;
    let conics = fits.each_ref().map(|f| f.as_ref().ok().and_then(|f| f.conic()));
    for _ in 0..iterations {
        let Some(l) = model.vanishing_line_for(&points) else {
            return centers;
        };
        let mut next = points;
        for k in 0..4 {
            if let Some(c) = &conics[k] {
                match circle_center_from_conic(c, &l) {
                    Some(p) => next[k] = p,
                    None => return centers,
                }
            }
        }
        points = next;
    }
    // The correction is a small fraction of a radius; anything larger is a bad fit.
    for k in 0..4 {
        if let Ok(f) = &fits[k] {
            let radius = f.covariance.trace().sqrt();
            if (points[k].u - centers[k].u).hypot(points[k].v - centers[k].v) > MAX_CENTRE_SHIFT_RADII * radius {
                return centers;
            }
        }
    }
    points
}
