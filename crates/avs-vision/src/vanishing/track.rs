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

use super::correspond::{correspond, estimate, Prior};
use super::families::{self, Family};
use super::segments::{self, Segment};
use super::{check_image, FamilyStatus, FrameResult, Mode, Params, Reference, VanishingError};
use avs_core::geometry::homography::{self, apply};
use avs_core::geometry::{Mat3, PixelPoint};
use image::GrayImage;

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
}

/// Whether a partly tracked frame's `R_bar` comes by a mode as good as `last`'s: (a) and
/// (b) use two or more off-plane pairs, (c) one (and is the least precise).
fn keeps_mode(result: &FrameResult, last: Option<Mode>) -> bool {
    matches!(
        (result.estimate.as_ref().map(|e| e.mode), last),
        (Ok(Mode::Paper | Mode::Plane), _) | (Ok(Mode::Single), Some(Mode::Single))
    )
}

/// How good a frame's `R_bar` is: none 0, by mode (c) 1, by mode (a) or (b) 2.
fn mode_rank(result: &FrameResult) -> u8 {
    match result.estimate.as_ref().map(|e| e.mode) {
        Err(_) => 0,
        Ok(Mode::Single) => 1,
        Ok(Mode::Paper | Mode::Plane) => 2,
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
    }

    /// Process one frame. `target` is the current frame's `O_1..O_4` when all four are
    /// measured (mode (b) and the in-plane labels need it).
    pub fn process(&mut self, image: &GrayImage, target: Option<&[PixelPoint; 4]>) -> FrameResult {
        let g_px = self.target_homography(target);
        self.process_with_homography(image, g_px.as_ref())
    }

    /// [`Self::process`] with the target's desired-to-current homography `G_n` (pixels,
    /// `g33 = 1`) already fitted, as the per-frame pipeline does (one fit for both stages).
    pub(crate) fn process_with_homography(&mut self, image: &GrayImage, g_n: Option<&Mat3>) -> FrameResult {
        if let Err(e) = check_image(image, Some(self.reference.size)) {
            return self.failed(e);
        }
        self.prior = self
            .prior
            .take()
            .map(|(r, age)| (r, age + 1))
            .filter(|(_, age)| *age <= self.params.prior_max_age);
        let g_px = g_n.filter(|g| g.iter().all(|x| x.is_finite())).copied();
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
        self.tracked_frames = 0;
        let kept = self.last.clone();
        let detected = self.detect(image, g_px.as_ref());
        // The tracked frame stands if the detection gives no R_bar, or a worse mode (a
        // detection that misses an off-plane family the tracker kept would leave mode (c),
        // the least precise, to be tracked until the next detection).
        match partial {
            Some(result) if mode_rank(&detected) < mode_rank(&result) => {
                self.last = kept;
                result
            }
            _ => detected,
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
