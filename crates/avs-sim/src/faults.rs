//! Fault injection in the renderer: the `[[faults]]` of a scenario.
//!
//! ```text
//!  frame k --> active faults (at_s <= k / fps < at_s + frames / fps)
//!          --> drop-frames       no frame at all             (the loop sees `no-frame`)
//!          --> duplicate-frames  the last delivered image again (the pipeline sees a repeat)
//!          --> world:  occlude-point, occlude-target (an opaque square in front of the
//!                      target), occlude-family (that family's texture painted over)
//!          --> pose:   target-out-of-view (the sensor sees the scene panned by the field of
//!                      view plus 10 degrees; the true pose is unchanged)
//!          --> sensor: brightness (gain, offset), noise (sigma), motion-blur (the exposure
//!                      swept by a yaw of `blur_px` pixels at the image centre)
//! ```
//!
//! A fault changes only what the camera delivers, never the true pose: the loop is judged
//! on the truth, so a fault that moved the camera would be a different experiment.

use super::render::{render, render_motion_blurred, RadianceCache, RenderParams};
use super::world::TargetKind;
use super::{TrueCamera, World};
use avs_core::geometry::{so3, Pose, Vec3};
use image::GrayImage;
use serde::Deserialize;

/// What a fault does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// An opaque square hides target point `point` (1..=4).
    OccludePoint,
    /// An opaque square hides the whole target plate.
    OccludeTarget,
    /// The target is out of the image: the frame shows the scene beside it.
    TargetOutOfView,
    /// The lines of line family `family` are painted over.
    OccludeFamily,
    /// No frame arrives.
    DropFrames,
    /// The previous frame arrives again.
    DuplicateFrames,
    /// The sensor's gain and offset jump (`gain` times, `offset` gray levels added).
    Brightness,
    /// Motion blur of `blur_px` pixels.
    MotionBlur,
    /// Sensor noise of `noise_sigma` gray levels.
    Noise,
}

impl FaultKind {
    /// The name in scenario files and in `log.csv`'s `fault` column.
    pub fn name(&self) -> &'static str {
        match self {
            FaultKind::OccludePoint => "occlude-point",
            FaultKind::OccludeTarget => "occlude-target",
            FaultKind::TargetOutOfView => "target-out-of-view",
            FaultKind::OccludeFamily => "occlude-family",
            FaultKind::DropFrames => "drop-frames",
            FaultKind::DuplicateFrames => "duplicate-frames",
            FaultKind::Brightness => "brightness",
            FaultKind::MotionBlur => "motion-blur",
            FaultKind::Noise => "noise",
        }
    }

    /// The keys this kind needs (beyond `kind`, `at_s`, `frames`) and the ones it allows.
    fn keys(&self) -> (&'static [&'static str], &'static [&'static str]) {
        match self {
            FaultKind::OccludePoint => (&["point"], &["point"]),
            FaultKind::OccludeFamily => (&["family"], &["family"]),
            FaultKind::Brightness => (&[], &["gain", "offset"]),
            FaultKind::MotionBlur => (&["blur_px"], &["blur_px"]),
            FaultKind::Noise => (&["noise_sigma"], &["noise_sigma"]),
            _ => (&[], &[]),
        }
    }
}

/// One `[[faults]]` entry.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// What happens.
    pub kind: FaultKind,
    /// When it starts, seconds from the start of the run.
    pub at_s: f64,
    /// For how many frames.
    pub frames: u32,
    /// `occlude-point`: which point, 1..=4.
    #[serde(default)]
    pub point: Option<u32>,
    /// `occlude-family`: the family's name (`x`, `y`, `z`, `roof-diagonal`, `floor-a`, ...).
    #[serde(default)]
    pub family: Option<String>,
    /// `brightness`: gain factor (default 1).
    #[serde(default)]
    pub gain: Option<f64>,
    /// `brightness`: offset added, gray levels (default 0).
    #[serde(default)]
    pub offset: Option<f64>,
    /// `motion-blur`: smear length at the image centre, pixels.
    #[serde(default)]
    pub blur_px: Option<f64>,
    /// `noise`: Gaussian noise sigma, gray levels (replaces the scenario's).
    #[serde(default)]
    pub noise_sigma: Option<f64>,
}

/// A `[[faults]]` entry that is not usable: one key and what is wrong with its value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("key '{key}' = {value}: {expected}")]
pub struct FaultKeyError {
    /// Dotted key, e.g. `faults[0].point`.
    pub key: String,
    /// The value found (`given` or `missing` for a key of the wrong kind).
    pub value: String,
    /// What is allowed.
    pub expected: String,
}

/// Why the `[[faults]]` of a run cannot be injected ([`FaultPlan::new`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FaultError {
    /// An entry with a key its kind does not take, without one it needs, or with a value
    /// out of range.
    #[error(transparent)]
    Key(#[from] FaultKeyError),
    /// An `occlude-family` fault names a family the world does not have.
    #[error("key 'faults[{index}].family' = '{name}': this world's families are {}", .families.join(", "))]
    UnknownFamily {
        /// Index of the entry in `[[faults]]`.
        index: usize,
        /// The family named.
        name: String,
        /// The families of the world.
        families: Vec<String>,
    },
}

/// Latest start of a fault, seconds.
const MAX_AT_S: f64 = 3600.0;
/// Longest fault, frames.
const MAX_FRAMES: u32 = 100_000;
/// The optional numeric keys of a fault and their allowed intervals `[lo, hi]`:
/// `brightness` gain (factor) and offset (gray levels), `motion-blur` smear (pixels),
/// `noise` sigma (gray levels).
const VALUE_RANGES: [(&str, f64, f64); 4] = [
    ("gain", 0.05, 20.0),
    ("offset", -255.0, 255.0),
    ("blur_px", 0.0, 200.0),
    ("noise_sigma", 0.0, 100.0),
];

/// Half side of the square hiding one point, in dot radii.
const POINT_OCCLUDER_RADII: f64 = 1.8;
/// A marker's stand-in for a dot radius, as a fraction of its side (for
/// [`POINT_OCCLUDER_RADII`]).
const MARKER_RADIUS_OVER_SIDE: f64 = 0.08;
/// Half side of the square hiding the plate, relative to the plate's larger half extent.
const TARGET_OCCLUDER_OVER_PLATE: f64 = 1.05;
/// How far in front of the target an occluder hangs, metres.
const OCCLUDER_STANDOFF_M: f64 = 0.01;
/// Gray of an occluder (albedo, `0..=1`).
const OCCLUDER_GRAY: f32 = 0.45;
/// `target-out-of-view`: the pan beyond the horizontal field of view, degrees.
const OUT_OF_VIEW_MARGIN_DEG: f64 = 10.0;
/// `motion-blur`: the smear per rendered pose, pixels (fewer poses would show steps).
const BLUR_PX_PER_POSE: f64 = 1.5;
/// `motion-blur`: fewest and most poses rendered for one exposure.
const BLUR_POSES: (usize, usize) = (2, 24);

impl Fault {
    /// Check one entry (`index` names it: `faults[index].key`).
    pub(crate) fn check(&self, index: usize) -> Result<(), FaultKeyError> {
        let bad = |k: &str, value: String, expected: &str| {
            Err(FaultKeyError {
                key: format!("faults[{index}].{k}"),
                value,
                expected: expected.to_string(),
            })
        };
        if !(self.at_s.is_finite() && (0.0..=MAX_AT_S).contains(&self.at_s)) {
            return bad("at_s", self.at_s.to_string(), "must be in [0, 3600] seconds");
        }
        if !(1..=MAX_FRAMES).contains(&self.frames) {
            return bad("frames", self.frames.to_string(), "must be in 1..=100000");
        }
        let given: [(&str, bool); 6] = [
            ("point", self.point.is_some()),
            ("family", self.family.is_some()),
            ("gain", self.gain.is_some()),
            ("offset", self.offset.is_some()),
            ("blur_px", self.blur_px.is_some()),
            ("noise_sigma", self.noise_sigma.is_some()),
        ];
        let (needed, allowed) = self.kind.keys();
        for (k, present) in given {
            if present && !allowed.contains(&k) {
                return bad(
                    k,
                    "given".into(),
                    &format!("is not a key of kind '{}'", self.kind.name()),
                );
            }
            if !present && needed.contains(&k) {
                return bad(
                    k,
                    "missing".into(),
                    &format!("is needed by kind '{}'", self.kind.name()),
                );
            }
        }
        if let Some(p) = self.point {
            if !(1..=4).contains(&p) {
                return bad("point", p.to_string(), "must be 1, 2, 3 or 4");
            }
        }
        let values = [self.gain, self.offset, self.blur_px, self.noise_sigma];
        for ((k, lo, hi), value) in VALUE_RANGES.into_iter().zip(values) {
            if let Some(v) = value {
                if !(v.is_finite() && v >= lo && v <= hi) {
                    return bad(k, v.to_string(), &format!("must be in [{lo}, {hi}]"));
                }
            }
        }
        Ok(())
    }

    fn covers(&self, frame: usize, fps: f64) -> bool {
        let start = (self.at_s * fps).round() as usize;
        frame >= start && frame < start + self.frames as usize
    }
}

/// What the camera delivers in one frame.
#[derive(Debug, Clone)]
pub enum Delivery {
    /// A new image.
    Frame(GrayImage),
    /// Nothing.
    Dropped,
    /// The previous image again.
    Repeat,
}

/// The faults of a run, checked against its world.
#[derive(Debug, Clone, Default)]
pub struct FaultPlan {
    faults: Vec<Fault>,
    fps: f64,
}

impl FaultPlan {
    /// The plan of `faults` at `fps`; a family must exist in `world`.
    pub fn new(faults: &[Fault], fps: f64, world: &World) -> Result<FaultPlan, FaultError> {
        for (i, f) in faults.iter().enumerate() {
            f.check(i)?;
            if let Some(name) = &f.family {
                if !world.families.iter().any(|fam| &fam.name == name) {
                    return Err(FaultError::UnknownFamily {
                        index: i,
                        name: name.clone(),
                        families: world.family_names().into_iter().map(String::from).collect(),
                    });
                }
            }
        }
        Ok(FaultPlan {
            faults: faults.to_vec(),
            fps,
        })
    }

    /// No faults.
    pub fn is_empty(&self) -> bool {
        self.faults.is_empty()
    }

    /// The faults active in `frame`.
    fn active(&self, frame: usize) -> impl Iterator<Item = &Fault> {
        self.faults.iter().filter(move |f| f.covers(frame, self.fps))
    }

    /// The names of the faults active in `frame`, joined by `+` (empty when none).
    pub fn label(&self, frame: usize) -> String {
        let names: Vec<&str> = self.active(frame).map(|f| f.kind.name()).collect();
        names.join("+")
    }

    /// What the camera delivers at `frame` from the true pose `camera_from_world`
    /// (`noise_index` selects the noise realization, as in [`render`]); a frame
    /// with no fault is rendered through `cache` (a camera that has not moved is not traced
    /// again).
    pub fn deliver(
        &self,
        frame: usize,
        (world, camera): (&World, &TrueCamera),
        camera_from_world: &Pose,
        (params, noise_index): (&RenderParams, u64),
        cache: &mut RadianceCache,
    ) -> Delivery {
        let active: Vec<&Fault> = self.active(frame).collect();
        if active.is_empty() {
            return Delivery::Frame(cache.render(world, camera, camera_from_world, params, noise_index));
        }
        if active.iter().any(|f| f.kind == FaultKind::DropFrames) {
            return Delivery::Dropped;
        }
        if active.iter().any(|f| f.kind == FaultKind::DuplicateFrames) {
            return Delivery::Repeat;
        }
        let mut exposure = Exposure {
            world: None,
            params: *params,
            pose: *camera_from_world,
            blur_px: 0.0,
        };
        for f in &active {
            exposure.apply(f, world, camera);
        }
        exposure.deliver(world, camera, noise_index)
    }
}

/// The exposure of one frame as its faults leave it: the camera still renders from its
/// true pose, but the world, the sensor or where it looks may differ.
struct Exposure {
    /// The world with occluders or painted-over families, once a fault changes it.
    world: Option<World>,
    /// The sensor.
    params: RenderParams,
    /// Where the camera looks (`camera_from_world`).
    pose: Pose,
    /// Smear at the image centre, pixels (`0`: none).
    blur_px: f64,
}

impl Exposure {
    /// Let fault `f` act (`world` is the run's world).
    fn apply(&mut self, f: &Fault, world: &World, camera: &TrueCamera) {
        let target = &world.target;
        match f.kind {
            FaultKind::OccludePoint => {
                let p = world.target_points_in_world[f.point.unwrap_or(1).clamp(1, 4) as usize - 1];
                let radius = match &target.kind {
                    TargetKind::Disks { radius, .. } => *radius,
                    TargetKind::Marker { .. } => MARKER_RADIUS_OVER_SIDE * target.shortest_side(),
                };
                self.world_from(world).add_occluder(
                    p[0],
                    p[1],
                    POINT_OCCLUDER_RADII * radius,
                    OCCLUDER_STANDOFF_M,
                    OCCLUDER_GRAY,
                );
            }
            FaultKind::OccludeTarget => {
                let w = self.world_from(world);
                let plate = target.plate();
                let half = plate.half.0.max(plate.half.1);
                w.add_occluder(
                    plate.center.0,
                    plate.center.1,
                    TARGET_OCCLUDER_OVER_PLATE * half,
                    OCCLUDER_STANDOFF_M,
                    OCCLUDER_GRAY,
                );
            }
            FaultKind::OccludeFamily => {
                let _ = self.world_from(world).hide_family(f.family.as_deref().unwrap_or(""));
            }
            FaultKind::TargetOutOfView => {
                // Every direction within the horizontal field of view F turns by F plus
                // the margin: what was in the image is out of it.
                let a1 = camera.true_intrinsics().a[0];
                let fov = 2.0 * (camera.width as f64 / (2.0 * a1)).atan();
                let pan = so3::exp(&Vec3::new(0.0, fov + OUT_OF_VIEW_MARGIN_DEG.to_radians(), 0.0));
                self.pose = Pose::new(pan, Vec3::zeros()) * self.pose;
            }
            FaultKind::Brightness => {
                self.params.gain *= f.gain.unwrap_or(1.0);
                self.params.offset += f.offset.unwrap_or(0.0);
            }
            FaultKind::Noise => self.params.noise_sigma = f.noise_sigma.unwrap_or(self.params.noise_sigma),
            FaultKind::MotionBlur => self.blur_px = self.blur_px.max(f.blur_px.unwrap_or(0.0)),
            FaultKind::DropFrames | FaultKind::DuplicateFrames => {}
        }
    }

    /// The world to change: a copy of `world`, made at the first change.
    fn world_from(&mut self, world: &World) -> &mut World {
        self.world.get_or_insert_with(|| world.clone())
    }

    /// Render the exposure (`world` is the run's world, used when no fault changed it).
    fn deliver(self, world: &World, camera: &TrueCamera, noise_index: u64) -> Delivery {
        let world = self.world.as_ref().unwrap_or(world);
        if self.blur_px > 0.0 {
            let path = yaw_sweep(&self.pose, self.blur_px, camera.true_intrinsics().a[0]);
            Delivery::Frame(render_motion_blurred(world, camera, &path, &self.params, noise_index))
        } else {
            Delivery::Frame(render(world, camera, &self.pose, &self.params, noise_index))
        }
    }
}

/// The poses of an exposure smeared by `blur_px` pixels at the image centre: a yaw sweep
/// of `blur_px / a1` radians centred on `pose`, one pose per [`BLUR_PX_PER_POSE`] pixels.
fn yaw_sweep(pose: &Pose, blur_px: f64, a1: f64) -> Vec<Pose> {
    let sweep = blur_px / a1;
    let n = ((blur_px / BLUR_PX_PER_POSE).ceil() as usize).clamp(BLUR_POSES.0, BLUR_POSES.1);
    (0..n)
        .map(|k| {
            let s = (k as f64 / (n - 1) as f64 - 0.5) * sweep;
            Pose::new(so3::exp(&Vec3::new(0.0, s, 0.0)), Vec3::zeros()) * *pose
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fault(kind: FaultKind) -> Fault {
        Fault {
            kind,
            at_s: 1.0,
            frames: 3,
            point: None,
            family: None,
            gain: None,
            offset: None,
            blur_px: None,
            noise_sigma: None,
        }
    }

    #[test]
    fn a_fault_covers_its_frames_only() {
        let f = fault(FaultKind::DropFrames);
        let covered: Vec<usize> = (0..100).filter(|&k| f.covers(k, 30.0)).collect();
        assert_eq!(covered, [30, 31, 32]);
    }

    #[test]
    fn keys_are_checked_per_kind() {
        let mut f = fault(FaultKind::OccludePoint);
        assert_eq!(f.check(2).unwrap_err().key, "faults[2].point", "point is needed");
        f.point = Some(5);
        assert_eq!(f.check(0).unwrap_err().key, "faults[0].point");
        f.point = Some(4);
        assert!(f.check(0).is_ok());
        f.noise_sigma = Some(3.0);
        let e = f.check(1).unwrap_err();
        assert_eq!(e.key, "faults[1].noise_sigma");
        assert!(e.expected.contains("occlude-point"), "{e:?}");
        let mut g = fault(FaultKind::Brightness);
        g.gain = Some(f64::NAN);
        assert_eq!(g.check(0).unwrap_err().key, "faults[0].gain");
        g.gain = Some(1.8);
        assert!(g.check(0).is_ok());
        g.frames = 0;
        assert_eq!(g.check(0).unwrap_err().key, "faults[0].frames");
    }
}
