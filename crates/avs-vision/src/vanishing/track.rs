//! The stage's per-frame driver: detect or track the families, label them, form `R_bar`.
//!
//! **Tracking.** Once a frame is labelled, the next one starts from its labelled segments:
//! each is moved by the frame-to-frame target homography when the target is seen (exact for
//! lines on the target plane, close for the rest at servoing speeds), then measured again
//! by searching its profiles within `track_search` px ([`super::segments::measure`]). A
//! family that keeps at least `track_keep` of its segments keeps its label and gets its
//! vanishing point refitted, provided it still meets the labelling's standards (its
//! uncertainty at most `max_pair_sigma`, its fit consistent with its segments). If a
//! family is lost and the tracked rest still gives `R_bar` by a mode as good as the last
//! frame's, the rest is used and the family is looked for at the next periodic detection
//! (every `redetect_every` frames); otherwise the frame is processed from scratch
//! (families back in view are found again), and the tracked rest is used if that fails
//! or gives `R_bar` only by a worse mode; if `R_bar` cannot be formed from the
//! tracked families, the frame is processed from scratch. The last accepted `R_bar` is
//! kept for `prior_max_age` frames as mode (c)'s prior. `track_keep` counts against the family's size when it was last detected, so a
//! family cannot thin out frame by frame.
//!
//! **Detection beside the control path.** A detection costs about ten times a tracked
//! frame. With `detect_beside = D > 0` it does not hold up a frame that tracking still
//! answers (the periodic detection, or a family lost while the rest gives `R_bar` by as
//! good a mode): the
//! frame is answered from the tracked families, the detection of it runs on its own
//! thread, and `D` frames
//! later its labelled families replace the tracked ones (unless theirs is a worse mode)
//! and are tracked into that frame like the last frame's. The join is at a fixed frame,
//! waiting for the thread if it is not done, so a sequence gives the same results however
//! the threads are timed. A frame with no family left to track (the first, or after a
//! loss) is detected in the frame: answered late rather than not at all; so is one whose
//! tracked families give `R_bar` only by a worse mode than the last frame's (mode (c) left
//! after mode (b): it can be tenths of a degree off), the tracked answer standing if the
//! detection does no better. One whose target
//! points are not all measured is not (the pipeline says so, [`Need::Later`]: its signals
//! cannot be valid, so nothing waits for its `R_bar`); it launches its detection beside.
//! With `beside_when_lost` a frame with nothing to track waits for the detection beside
//! too (the loop holds it), except
//! while tracking is failing (since a frame waited, none was answered by tracking alone:
//! blur or fast motion, where each frame needs its own detection), so the loop holds one
//! frame per episode, not one in two.
//!
//! **Detections that keep failing are paced.** After a detection of a frame with nothing to
//! track that gives no `R_bar`, the next such frame is detected, then the stage waits 1, 3,
//! 7, ... frames (`2^k - 1`, at most `max_retry_wait`) between detections while the view
//! holds (the target's points within [`SAME_VIEW_PX`] of where the last failed frame saw
//! them, as the target stage's pacing asks, or unseen in both): a camera held for want of
//! `R_bar` sees the scene the detection failed on. While the target is unseen the waits
//! may grow to `max_retry_wait_unseen` (such a frame's `R_bar` serves no command, and the
//! target coming back into view ends them). A frame between is answered
//! [`VanishingError::Retrying`].
//!
//! [`SAME_VIEW_PX`]: crate::fiducial::track::SAME_VIEW_PX

use super::correspond::{correspond, estimate, Prior};
use super::families::{self, Family};
use super::segments::{self, Segment};
use super::{check_image, FamilyStatus, FrameResult, Mode, Params, Reference, VanishingError};
use crate::fiducial::track::same_view;
use avs_core::geometry::homography::{self, apply};
use avs_core::geometry::{Mat3, PixelPoint};
use image::GrayImage;
use std::sync::{Arc, Condvar, Mutex};

/// Whether a frame's `R_bar` is needed now ([`Estimator::process_with_homography`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Need {
    /// It is answered as the stage's parameters say.
    Now,
    /// Nothing can use it now (the frame's target points are not all measured, so its
    /// signals cannot be valid): with detections beside the control path, a frame with
    /// no family left to track starts a detection beside it and is not detected in the
    /// frame (its families are tracked on if they can be labelled without the target).
    /// Only the pipeline asks for it; [`Estimator::process`] always needs `R_bar` now.
    Later,
}

/// Labelled families of the last frame.
#[derive(Debug, Clone)]
struct Tracked {
    /// `(reference label, family, its segment count when it was last detected)`.
    families: Vec<(usize, Family, usize)>,
    /// Target homography desired -> that frame, pixels.
    g_n: Option<Mat3>,
    /// The mode of that frame's `R_bar`.
    mode: Mode,
}

/// The stateful vanishing-point stage.
#[derive(Debug, Clone)]
pub struct Estimator {
    reference: Reference,
    params: Params,
    last: Option<Tracked>,
    /// The last accepted `R_bar'` (conditioned, measured) and how many frames ago: mode
    /// (c)'s prior.
    prior: Option<(Mat3, usize)>,
    /// Frames tracked since the last detection.
    tracked_frames: usize,
    /// The detection running beside the control path, if any.
    pending: Option<Pending>,
    /// Whether tracking is failing: since a frame had nothing to track and waited for a
    /// detection beside the control path, no frame was answered from tracking alone.
    struggling: bool,
    /// Detections in a row of frames with nothing to track that gave no `R_bar`, where
    /// the last of them saw the target (if it did), and how many such frames still pass
    /// before the next ([`Params::max_retry_wait`], [`Params::max_retry_wait_unseen`]).
    retries: Retries,
}

/// The pacing of detections while they keep failing ([`Params::max_retry_wait`],
/// [`Params::max_retry_wait_unseen`]).
#[derive(Debug, Clone, Copy, Default)]
struct Retries {
    failures: u32,
    /// Where the last failed detection's frame saw the target's points (`None`: it did
    /// not see them all).
    target: Option<[PixelPoint; 4]>,
    wait: usize,
}

/// A detection running on its own thread, with what its frame's labelling needs.
#[derive(Debug, Clone)]
struct Pending {
    /// Its families, when done.
    found: Slot,
    /// Its frame's target homography, pixels.
    g_px: Option<Mat3>,
    /// Mode (c)'s prior state at its frame.
    prior: Option<(Mat3, usize)>,
    /// Frames until it joins the tracking.
    frames_left: usize,
    /// Whether its frame had nothing to track (a failure then paces the next detections,
    /// [`Params::max_retry_wait`]).
    lost: bool,
}

/// The families a detection thread found (`None`: none, the detection failed), once it is
/// done. Shared, so that a clone of the stage waits for the same thread.
#[derive(Debug, Clone, Default)]
struct Slot(Arc<(Mutex<Found>, Condvar)>);

/// A detection's outcome, once known: its families (`None`: it failed).
type Found = Option<Option<Vec<Family>>>;

impl Slot {
    /// Fill the slot (once).
    fn fill(&self, found: Option<Vec<Family>>) {
        let (lock, done) = &*self.0;
        let mut slot = lock.lock().unwrap_or_else(|e| e.into_inner());
        slot.get_or_insert(found);
        done.notify_all();
    }

    /// Wait until the slot is filled; its families.
    fn wait(&self) -> Option<Vec<Family>> {
        let (lock, done) = &*self.0;
        let mut slot = lock.lock().unwrap_or_else(|e| e.into_inner());
        loop {
            if let Some(found) = slot.as_ref() {
                return found.clone();
            }
            slot = done.wait(slot).unwrap_or_else(|e| e.into_inner());
        }
    }
}

/// Fills its slot with "no families" if the job ends without a result (a panic, or a
/// thread that could not be spawned), so that the join cannot wait for ever.
struct FillOnDrop(Slot);

impl Drop for FillOnDrop {
    fn drop(&mut self) {
        self.0.fill(None);
    }
}

/// Whether a partly tracked frame's `R_bar` comes by a mode as good as `last`'s: (a) and
/// (b) use two or more off-plane pairs, (c) one (and is the least precise).
fn keeps_mode(result: &FrameResult, last: Option<Mode>) -> bool {
    matches!(
        (result.estimate.as_ref().map(|e| e.mode), last),
        (Ok(Mode::Paper | Mode::Plane), _) | (Ok(Mode::Single), Some(Mode::Single))
    )
}

/// How good a frame's `R_bar` is ([`rank`]).
fn mode_rank(result: &FrameResult) -> u8 {
    rank(result.estimate.as_ref().ok().map(|e| e.mode))
}

/// How good an `R_bar` by `mode` is: none 0, by mode (c) 1, by mode (a) or (b) 2.
fn rank(mode: Option<Mode>) -> u8 {
    match mode {
        None => 0,
        Some(Mode::Single) => 1,
        Some(Mode::Paper | Mode::Plane) => 2,
    }
}

impl Estimator {
    /// A stage for this reference.
    pub fn new(reference: Reference, params: Params) -> Self {
        Estimator {
            reference,
            params,
            last: None,
            prior: None,
            tracked_frames: 0,
            pending: None,
            struggling: false,
            retries: Retries::default(),
        }
    }

    /// The reference.
    pub(crate) fn reference(&self) -> &Reference {
        &self.reference
    }

    /// Forget the last frame (the next one is processed from scratch).
    pub fn reset(&mut self) {
        self.last = None;
        self.prior = None;
        self.pending = None;
        self.struggling = false;
        self.retries = Retries::default();
    }

    /// Process one frame. `target` is the current frame's `O_1..O_4` when all four are
    /// measured (mode (b) and the in-plane labels need it).
    pub fn process(&mut self, image: &GrayImage, target: Option<&[PixelPoint; 4]>) -> FrameResult {
        let g_px = self.target_homography(target);
        self.process_with_homography(image, g_px.as_ref(), Need::Now)
    }

    /// [`Self::process`] with the target's desired-to-current homography `G_n` (pixels,
    /// `g33 = 1`) already fitted, as the per-frame pipeline does (one fit for both stages),
    /// and whether the frame's `R_bar` is needed now.
    pub(crate) fn process_with_homography(&mut self, image: &GrayImage, g_n: Option<&Mat3>, need: Need) -> FrameResult {
        if let Err(e) = check_image(image, Some(self.reference.size)) {
            return self.failed(e);
        }
        self.prior = self
            .prior
            .take()
            .map(|(r, age)| (r, age + 1))
            .filter(|(_, age)| *age <= self.params.prior_max_age);
        let g_px = g_n.filter(|g| g.iter().all(|x| x.is_finite())).copied();
        if self.params.detect_beside > 0 {
            return self.process_detecting_beside(image, g_px, need);
        }
        // Every family tracked: done. Some lost: detect again (families that came back
        // into view are found), falling back on the partly tracked frame if that fails.
        // Every `redetect_every` frames the frame is detected anyway: the families of a
        // detection are the segments the reference was fitted to when the view is close to
        // the desired one, so their measurement biases cancel in R_bar.
        //
        // A family lost while the tracked rest still gives `R_bar` by a mode as good as
        // the last frame's waits for that periodic detection: a family the tracker loses
        // frame after frame (one that a detection finds again, and the next frame loses
        // again) would otherwise cost a full detection every frame.
        let due = self.params.redetect_every > 0 && self.tracked_frames + 1 >= self.params.redetect_every;
        let last_mode = self.last.as_ref().map(|t| t.mode);
        let partial = match self.track(image, g_px.as_ref()) {
            Some((result, complete)) if !due && (complete || keeps_mode(&result, last_mode)) => {
                self.tracked_frames += 1;
                return result;
            }
            Some((result, _)) => Some(result),
            None => None,
        };
        if partial.is_none() {
            if let Some(waiting) = self.wait_to_retry(g_px.as_ref()) {
                return waiting;
            }
        }
        self.tracked_frames = 0;
        self.detect_unless_worse(image, g_px.as_ref(), partial)
    }

    /// The answer to a frame with nothing to track while detections keep failing and the
    /// next is not due ([`Params::max_retry_wait`]; `None`: detect it). A frame that sees
    /// the target where the last failed one did not, or not where it did (not
    /// [`same_view`]), or no longer sees it, ends the waits: the view changed.
    fn wait_to_retry(&mut self, g_px: Option<&Mat3>) -> Option<FrameResult> {
        let changed = match (self.target_seen(g_px), self.retries.target) {
            (Some(now), Some(then)) => !same_view(&then, &now),
            (None, None) => false,
            _ => true,
        };
        if changed {
            self.retries = Retries::default();
        }
        if self.retries.wait == 0 {
            return None;
        }
        self.retries.wait -= 1;
        let frames_left = self.retries.wait + 1;
        Some(self.failed(VanishingError::Retrying { frames_left }))
    }

    /// Count a detection of a frame with nothing to track: one with `R_bar` ends the
    /// waits, one without lengthens them (0, 1, 3, 7, ... frames, at most
    /// [`Params::max_retry_wait`], or [`Params::max_retry_wait_unseen`] if the frame did
    /// not see the whole target of a reference that has one).
    fn count_detection(&mut self, found: bool, g_px: Option<&Mat3>) {
        if found {
            self.retries = Retries::default();
            return;
        }
        let failures = self.retries.failures.saturating_add(1);
        let doubled = (1usize << (failures - 1).min(usize::BITS - 2)) - 1;
        let target = self.target_seen(g_px);
        // Without the whole target in view the frame's `R_bar` serves no command (in a
        // reference without the target, mode (a) needs none: the usual bound).
        let max_wait = match (target, self.reference.target) {
            (None, Some(_)) => self.params.max_retry_wait_unseen,
            _ => self.params.max_retry_wait,
        };
        self.retries = Retries {
            failures,
            target,
            wait: doubled.min(max_wait),
        };
    }

    /// The reference's target points as a frame with the target homography `g_px` sees
    /// them.
    fn target_seen(&self, g_px: Option<&Mat3>) -> Option<[PixelPoint; 4]> {
        let (desired, g) = (self.reference.target?, g_px?);
        let mut seen = desired;
        for (point, p) in seen.iter_mut().zip(&desired) {
            *point = apply(g, (p.u, p.v))?;
        }
        Some(seen)
    }

    /// Detect `image` from scratch; the `tracked` frame stands if the detection gives no
    /// `R_bar`, or a worse mode (a detection that misses an off-plane family the tracker
    /// kept would leave mode (c), the least precise, to be tracked until the next
    /// detection). With nothing tracked, the detection paces the next ones
    /// ([`Self::count_detection`]).
    fn detect_unless_worse(
        &mut self,
        image: &GrayImage,
        g_px: Option<&Mat3>,
        tracked: Option<FrameResult>,
    ) -> FrameResult {
        let kept = self.last.clone();
        let detected = self.detect(image, g_px);
        if tracked.is_none() {
            self.count_detection(detected.estimate.is_ok(), g_px);
        }
        match tracked {
            Some(result) if mode_rank(&detected) < mode_rank(&result) => {
                self.last = kept;
                result
            }
            _ => detected,
        }
    }

    /// [`Self::process_with_homography`] with detections beside the control path (the
    /// module documentation): the same choices, but a frame that needs a detection launches
    /// one and is answered from tracking; one whose `R_bar` is not needed now is never
    /// detected in the frame.
    fn process_detecting_beside(&mut self, image: &GrayImage, g_px: Option<Mat3>, need: Need) -> FrameResult {
        self.join_due_detection();
        let due = self.params.redetect_every > 0 && self.tracked_frames + 1 >= self.params.redetect_every;
        let last_mode = self.last.as_ref().map(|t| t.mode);
        let tracked = self.track(image, g_px.as_ref());
        self.tracked_frames += 1;
        let tracked = match tracked {
            Some((result, complete)) if !due && (complete || keeps_mode(&result, last_mode)) => {
                self.struggling = false;
                return result;
            }
            other => other,
        };
        if tracked.is_none() {
            if let Some(waiting) = self.wait_to_retry(g_px.as_ref()) {
                return waiting;
            }
        }
        // Detected here: a frame with nothing to track, unless asked to wait, and when
        // waiting, not again since a frame waited (the families a detection found could not
        // be followed into the next frame: fast motion, blur), or the loop would wait frame
        // after frame; and a frame whose tracking kept `R_bar` by a worse mode than the last
        // frame's (a family lost, mode (c) left), the tracked answer standing if the
        // detection does no better. A detection still running beside (`D > 1`) is dropped,
        // as the detection in the frame is the newer.
        let detect_here = need == Need::Now
            && match &tracked {
                None => !self.params.beside_when_lost || self.struggling,
                Some((result, _)) => !keeps_mode(result, last_mode),
            };
        if detect_here {
            self.pending = None;
            self.tracked_frames = 0;
            return self.detect_unless_worse(image, g_px.as_ref(), tracked.map(|(result, _)| result));
        }
        if self.pending.is_none() {
            self.launch(image, g_px, tracked.is_none());
            self.tracked_frames = 0;
        }
        match tracked {
            Some((result, _)) => result,
            None => {
                // A frame that needed its `R_bar` waited for it; one that did not says
                // nothing of how tracking fares.
                if need == Need::Now {
                    self.struggling = true;
                }
                let frames_left = self.pending.as_ref().map_or(0, |p| p.frames_left);
                self.failed(VanishingError::Detecting { frames_left })
            }
        }
    }

    /// Start detecting `image` on its own thread. If no thread can be had, the detection
    /// ends without families (its slot filled by the dropped guard), as a failed one does.
    fn launch(&mut self, image: &GrayImage, g_px: Option<Mat3>, lost: bool) {
        let found = Slot::default();
        let (image, params, s, guard) = (
            image.clone(),
            self.params.clone(),
            self.reference.conditioning,
            FillOnDrop(found.clone()),
        );
        let job = move || {
            let families = segments::detect(&image, &params)
                .ok()
                .map(|segs| families::group(&segs, &s, &params));
            guard.0.fill(families);
        };
        // A failed spawn drops the job, and with it the guard.
        let _ = std::thread::Builder::new().name("avs-vanishing".into()).spawn(job);
        self.pending = Some(Pending {
            found,
            g_px,
            prior: self.prior,
            frames_left: self.params.detect_beside,
            lost,
        });
    }

    /// Count down the pending detection; at its frame, label its families as of the frame
    /// it was launched on and let them replace the tracked ones unless theirs is a worse
    /// mode.
    fn join_due_detection(&mut self) {
        if let Some(pending) = self.pending.as_mut() {
            pending.frames_left = pending.frames_left.saturating_sub(1);
        }
        let Some(pending) = self.pending.take_if(|p| p.frames_left == 0) else {
            return;
        };
        let Some(found) = pending.found.wait() else {
            if pending.lost {
                self.count_detection(false, pending.g_px.as_ref());
            }
            return;
        };
        let (tracked, prior) = (self.last.take(), self.prior);
        // Labelled with its own frame's homography and prior, as it would have been there.
        self.prior = pending.prior;
        let g_c = self.conditioned(pending.g_px.as_ref());
        let labels = correspond(
            &self.reference,
            &found,
            g_c.as_ref(),
            self.prior_for_mode_c().as_ref(),
            &self.params,
        );
        let detected = self.finish(found, labels, pending.g_px.as_ref(), false, None);
        if pending.lost {
            self.count_detection(detected.estimate.is_ok(), pending.g_px.as_ref());
        }
        // Mode (c)'s prior: the detection's `R_bar` (as old as its frame) or the one before,
        // whichever is younger.
        let age = self.params.detect_beside;
        let from_detection = detected
            .estimate
            .is_ok()
            .then_some(self.prior)
            .flatten()
            .map(|(r, _)| (r, age));
        self.prior = match (prior, from_detection) {
            (Some(before), Some(found)) => Some(if before.1 <= age { before } else { found }),
            (before, found) => before.or(found),
        };
        let worse = tracked
            .as_ref()
            .is_some_and(|t| mode_rank(&detected) < rank(Some(t.mode)));
        if worse || self.last.is_none() {
            self.last = tracked;
        }
    }

    /// A frame that could not be processed: every family lost, no tracking state kept.
    fn failed(&mut self, error: VanishingError) -> FrameResult {
        self.last = None;
        FrameResult {
            families: Vec::new(),
            status: vec![FamilyStatus::Lost; self.reference.families.len()],
            tracked: false,
            estimate: Err(error),
        }
    }

    /// Desired -> current homography of the target, pixels (`g33 = 1`).
    fn target_homography(&self, target: Option<&[PixelPoint; 4]>) -> Option<Mat3> {
        let (desired, now) = (self.reference.target?, target?);
        let plane: Vec<(f64, f64)> = desired.iter().map(|p| (p.u, p.v)).collect();
        let g = homography::fit(&plane, now)?;
        (g[(2, 2)].abs() > 1e-12).then(|| g / g[(2, 2)])
    }

    /// The last accepted `R_bar'` within `prior_tolerance`; without one (at the start, or
    /// after `prior_max_age` frames without `R_bar`), the identity within `start_tolerance`,
    /// which only chooses among the roots of one labelling: a camera is started nearer its
    /// goal than the other roots are.
    fn prior_for_mode_c(&self) -> Option<Prior> {
        Some(match self.prior {
            Some((rotation, _)) => Prior {
                rotation,
                tolerance: self.params.prior_tolerance.to_radians(),
                measured: true,
            },
            None => Prior {
                rotation: Mat3::identity(),
                tolerance: self.params.start_tolerance.to_radians(),
                measured: false,
            },
        })
    }

    fn conditioned(&self, g_px: Option<&Mat3>) -> Option<Mat3> {
        let s = &self.reference.conditioning;
        g_px.map(|g| s.matrix() * g * s.inverse_matrix())
    }

    fn finish(
        &mut self,
        found: Vec<Family>,
        labels: Vec<Option<usize>>,
        g_px: Option<&Mat3>,
        tracked: bool,
        detected_sizes: Option<Vec<usize>>,
    ) -> FrameResult {
        let g_c = self.conditioned(g_px);
        let prior = self.prior_for_mode_c();
        let result = estimate(
            &self.reference,
            &found,
            &labels,
            g_c.as_ref(),
            prior.as_ref(),
            &self.params,
        );
        if let Ok(est) = &result {
            let s = &self.reference.conditioning;
            self.prior = Some((s.matrix() * est.rotation.measured * s.inverse_matrix(), 0));
        }
        let status = labels
            .iter()
            .map(|l| match l {
                Some(c) => FamilyStatus::Matched { current: *c },
                None => FamilyStatus::Lost,
            })
            .collect();
        self.last = result.as_ref().ok().map(|est| Tracked {
            families: labels
                .iter()
                .enumerate()
                .filter_map(|(r, c)| {
                    let c = (*c)?;
                    // Sizes are those at detection, so a family cannot thin out frame by frame.
                    let size = detected_sizes.as_ref().map_or(found[c].segments.len(), |d| d[c]);
                    Some((r, found[c].clone(), size))
                })
                .collect(),
            g_n: g_px.copied(),
            mode: est.mode,
        });
        FrameResult {
            families: found,
            status,
            tracked,
            estimate: result,
        }
    }

    fn detect(&mut self, image: &GrayImage, g_px: Option<&Mat3>) -> FrameResult {
        let s = self.reference.conditioning;
        let found = match segments::detect(image, &self.params) {
            Ok(segs) => families::group(&segs, &s, &self.params),
            Err(e) => return self.failed(e),
        };
        let g_c = self.conditioned(g_px);
        let prior = self.prior_for_mode_c();
        let labels = correspond(&self.reference, &found, g_c.as_ref(), prior.as_ref(), &self.params);
        self.finish(found, labels, g_px, false, None)
    }

    /// The frame from the last frame's families, and whether all of them were kept.
    fn track(&mut self, image: &GrayImage, g_px: Option<&Mat3>) -> Option<(FrameResult, bool)> {
        let last = self.last.take()?;
        // Frame-to-frame motion of the target plane.
        let motion = match (g_px, last.g_n) {
            (Some(now), Some(before)) => before.try_inverse().map(|b| now * b),
            _ => None,
        };
        let moved = |p: PixelPoint| motion.and_then(|m| apply(&m, (p.u, p.v))).unwrap_or(p);
        let s = self.reference.conditioning;
        let mut found = Vec::with_capacity(last.families.len());
        let mut labels = vec![None; self.reference.families.len()];
        let mut sizes = Vec::with_capacity(last.families.len());
        let mut complete = true;
        for (label, family, detected) in &last.families {
            let segs: Vec<Segment> = family
                .segments
                .iter()
                .filter_map(|seg| {
                    segments::measure_profiles(
                        image,
                        moved(seg.a),
                        moved(seg.b),
                        self.params.track_search,
                        self.params.track_profiles,
                        &self.params,
                    )
                })
                .collect();
            let needed =
                ((*detected as f64 * self.params.track_keep).ceil() as usize).max(self.params.min_family_segments);
            if segs.len() < needed {
                complete = false;
                continue;
            }
            let Some(fitted) = families::fit_family(segs, Some(family.vanishing.direction), &s) else {
                complete = false;
                continue;
            };
            // The labelling's own standards: a family this uncertain, or fitting its
            // segments this badly, would not have been labelled.
            if !(fitted.vanishing.sigma() <= self.params.max_pair_sigma.to_radians())
                || !(fitted.rms_normalized <= families::CONTAMINATED_RMS)
            {
                complete = false;
                continue;
            }
            labels[*label] = Some(found.len());
            found.push(fitted);
            sizes.push(*detected);
        }
        let result = self.finish(found, labels, g_px, true, Some(sizes));
        result.estimate.is_ok().then_some((result, complete))
    }
}
