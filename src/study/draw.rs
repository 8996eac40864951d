//! The random trials of a study: a true camera, a world, a start and a sensor, each drawn
//! from the trial's own seed (so any slice of a study can be run anywhere).
//!
//! | what | drawn |
//! |---|---|
//! | focal `a1` | uniform 300-1500 px |
//! | aspect `a3 / a1` | uniform 0.8-1.25 |
//! | principal point `(a4, a5)` | uniform in the central half of the 640x480 image |
//! | skew `a2` | uniform within +-5% of `a1` |
//! | start: rotation angle | uniform 0-150 degrees |
//! | start: rotation axis, translation | uniform axis; uniform in a ball of 0.6 m around the desired pose; redrawn until the target is in view |
//! | world | alcove or floor (two or four line families), variation 0.5, clutter 0-0.5 |
//! | target | marked disks (dark or light) or, one trial in four, an AprilTag 36h11 |
//! | desired pose | 1 m from the target, tilted up to 15 degrees |
//! | sensor | noise sigma 0.5-3 gray levels, blur 0.3-1 px, gain 0.6-1.2, uneven light 0-0.4, vignetting 0-0.3 |
//!
//! The angle is drawn first and kept, so the angles stay uniform however often the view
//! constraint sends the axis back (large angles end up mostly about the optical axis).
//! A start is kept when the target is in view: on ideal measurement its four
//! points are in front of the camera and inside the image; on pixels the whole plate is in
//! the image, big enough to measure (disks at least 4 px in radius, a marker at least 40 px
//! across), and every line family of the world shows at least 300 px of resolvable edges,
//! in the desired view and at the start (a setting whose desired view fails this is
//! redrawn). The sensor is drawn on ideal measurement too, and unused.

use super::StudyParams;
use crate::closed_loop::Measure;
use avs_core::control::NominalCalibration;
use avs_core::geometry::{Mat3, Pose, Vec3};
use avs_sim::hash::{splitmix64, GOLDEN_GAMMA};
use avs_sim::scenario::{PolarityChoice, Scenario, ScenarioError, TargetKindName};
use avs_sim::world::Layout;
use avs_sim::{oracle, trajectory, TrueCamera, World};
use rand::{Rng, SeedableRng};
use std::ops::Range;

/// Image size of every trial.
const IMAGE_SIZE: [u32; 2] = [640, 480];
/// Largest initial translation, m.
const MAX_TRANSLATION_M: f64 = 0.6;
/// Largest initial rotation, degrees.
const MAX_ROTATION_DEG: f64 = 150.0;
/// Least resolvable edge length per line family on pixels, px.
const MIN_FAMILY_PX: f64 = 300.0;
/// Settings (camera, world, sensor) tried before a trial is given up.
const MAX_SETTINGS: usize = 200;
/// Starts tried per setting before the setting is redrawn.
const POSE_DRAWS: usize = 2000;

// The draws (the module table).
/// Focal length `a1`, px.
const FOCAL_PX: Range<f64> = 300.0..1500.0;
/// Skew `a2` over `a1`.
const SKEW_OVER_FOCAL: Range<f64> = -0.05..0.05;
/// Aspect `a3 / a1`.
const ASPECT: Range<f64> = 0.8..1.25;
/// Principal point, as a fraction of the image's width and height (the central half).
const PRINCIPAL_POINT_FRACTION: Range<f64> = 0.25..0.75;
/// Probability of the alcove (else the floor).
const ALCOVE_PROBABILITY: f64 = 0.5;
/// Probability of an AprilTag (else marked disks).
const MARKER_PROBABILITY: f64 = 0.25;
/// Probability of light features (else dark).
const LIGHT_PROBABILITY: f64 = 0.25;
/// Largest tilt of the desired pose, degrees.
const MAX_TILT_DEG: f64 = 15.0;
/// Sensor noise sigma, gray levels.
const NOISE_SIGMA: Range<f64> = 0.5..3.0;
/// Blur sigma, px.
const BLUR_SIGMA_PX: Range<f64> = 0.3..1.0;
/// Sensor gain.
const GAIN: Range<f64> = 0.6..1.2;
/// Uneven light amplitude.
const UNEVEN_LIGHT: Range<f64> = 0.0..0.4;
/// Vignetting.
const VIGNETTING: Range<f64> = 0.0..0.3;
/// Clutter density.
const CLUTTER: Range<f64> = 0.0..0.5;
/// Distance of the desired pose from the target, m.
const DESIRED_DISTANCE_M: f64 = 1.0;
/// The worlds' variation (`[world] variation`).
const WORLD_VARIATION: f64 = 0.5;
/// Shortest draw of a random direction before normalizing (shorter ones are redrawn).
const MIN_DIRECTION_NORM: f64 = 0.1;

// The view constraint.
/// Least depth of a target point (or plate corner) in front of the camera, m.
const MIN_DEPTH_M: f64 = 0.1;
/// On pixels the plate's corners stay this far inside the image, px (from the first and
/// last pixel centres).
const PLATE_INSET_PX: f64 = 2.0;
/// Least imaged disk radius, px.
const MIN_DISK_RADIUS_PX: f64 = 4.0;
/// Least imaged marker side, px.
const MIN_MARKER_SIDE_PX: f64 = 40.0;
/// A family's edges count from this far inside the image, px.
const FAMILY_MARGIN_PX: f64 = 5.0;

/// One trial: everything a run needs, from the trial's seed.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Trial {
    /// Index in the study, `0..trials`.
    pub index: usize,
    /// The trial's own seed (world, clutter, sensor noise).
    pub seed: u64,
    /// The true `[a1, a2, a3, a4, a5]` (simulator side only).
    pub camera: [f64; 5],
    /// World layout.
    pub layout: Layout,
    /// `disks` or `marker`.
    pub target: String,
    /// `dark` or `light` features.
    pub polarity: String,
    /// Desired camera rotation about its own axes, degrees.
    pub desired_rotation_deg: [f64; 3],
    /// Start: origin of `F` in `F*`, m.
    pub position_m: [f64; 3],
    /// Start: rotation vector of `F` relative to `F*`, degrees.
    pub rotation_deg: [f64; 3],
    /// `|position_m|`, m.
    pub initial_distance_m: f64,
    /// `|rotation_deg|`, degrees.
    pub initial_rotation_deg: f64,
    /// Sensor noise sigma, gray levels.
    pub noise_sigma: f64,
    /// Blur sigma, px.
    pub blur_sigma_px: f64,
    /// Sensor gain.
    pub gain: f64,
    /// Uneven light amplitude.
    pub uneven_light: f64,
    /// Vignetting.
    pub vignetting: f64,
    /// Clutter density.
    pub clutter: f64,
    /// How wrong the baselines' nominal calibration `A_hat` is: `|A^-1 A_hat - I|_2`
    /// (0 when exact; a focal length 50% off alone gives 0.5).
    pub calibration_error: f64,
    /// Draws made until this one was kept.
    pub draws: usize,
}

/// The trial seed: SplitMix64 of the study seed and the index, so trials are independent
/// of how a study is sliced.
fn trial_seed(study_seed: u64, index: usize) -> u64 {
    /// Offsets the study seed's stream from the trial index's (the fractional bits of
    /// sqrt 2); `splitmix64` adds the golden gamma itself, hence the subtraction.
    const STREAM: u64 = 0x6A09_E667_F3BC_C909;
    splitmix64(
        study_seed
            .wrapping_mul(GOLDEN_GAMMA)
            .wrapping_add(index as u64)
            .wrapping_add(STREAM)
            .wrapping_sub(GOLDEN_GAMMA),
    )
}

/// `|A^-1 A_hat - I|_2`, the relative error of a calibration guess.
fn calibration_error(a_true: &Mat3, a_hat: &Mat3) -> f64 {
    let Some(inv) = a_true.try_inverse() else {
        return f64::INFINITY;
    };
    (inv * a_hat - Mat3::identity())
        .singular_values()
        .iter()
        .copied()
        .fold(0.0, f64::max)
}

fn unit_vector(rng: &mut impl Rng) -> Vec3 {
    loop {
        let v = Vec3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        );
        let n = v.norm();
        if n > MIN_DIRECTION_NORM && n <= 1.0 {
            return v / n;
        }
    }
}

impl Trial {
    /// Draw trial `index` of a study: a setting (camera, world, target, sensor), then a
    /// start with the target in view; a setting without one is redrawn.
    pub fn draw(params: &StudyParams, index: usize) -> Result<Trial, ScenarioError> {
        let seed = trial_seed(params.seed, index);
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let base = Scenario::load("default")?;
        // The angle first, kept through every redraw: the start's rotation angle is uniform
        // over 0-150 degrees whatever the view constraint does to the axes.
        let angle = rng.gen_range(0.0..MAX_ROTATION_DEG);
        let mut draws = 0;
        for _ in 0..MAX_SETTINGS {
            let mut trial = Trial::draw_setting(&mut rng, index, seed, angle);
            let Ok(scenario) = trial.scenario_from(base.clone(), params) else {
                continue;
            };
            let Ok(world) = scenario.world() else {
                continue;
            };
            let camera = scenario.true_camera();
            if params.measure == Measure::Pixels && !in_view_on_pixels(&world, &camera, &world.desired_from_world) {
                continue;
            }
            if trial.draw_start(&mut rng, params, &base, &world, &camera, &mut draws) {
                return Ok(trial);
            }
        }
        Err(ScenarioError::Range {
            origin: format!("trial {index}"),
            key: "initial".into(),
            value: format!("{draws} draws"),
            expected: "a start with the target in view".into(),
        })
    }

    /// A setting: the camera, the world, the target and the sensor (no start yet).
    fn draw_setting(rng: &mut rand_pcg::Pcg64, index: usize, seed: u64, angle: f64) -> Trial {
        let [w, h] = IMAGE_SIZE;
        let f = rng.gen_range(FOCAL_PX);
        let camera = [
            f,
            rng.gen_range(SKEW_OVER_FOCAL) * f,
            f * rng.gen_range(ASPECT),
            rng.gen_range(PRINCIPAL_POINT_FRACTION) * w as f64,
            rng.gen_range(PRINCIPAL_POINT_FRACTION) * h as f64,
        ];
        let layout = if rng.gen_bool(ALCOVE_PROBABILITY) {
            Layout::Alcove
        } else {
            Layout::Floor
        };
        let target = if rng.gen_bool(MARKER_PROBABILITY) {
            "marker"
        } else {
            "disks"
        };
        let polarity = if rng.gen_bool(LIGHT_PROBABILITY) {
            "light"
        } else {
            "dark"
        };
        let tilt = unit_vector(rng) * rng.gen_range(0.0..MAX_TILT_DEG);
        let a_true = avs_core::geometry::Intrinsics::new(camera).matrix();
        let a_hat = NominalCalibration::typical(w, h).0.matrix();
        // Field by field, in this order: the sensor's draws follow the tilt's.
        Trial {
            index,
            seed,
            camera,
            layout,
            target: target.into(),
            polarity: polarity.into(),
            desired_rotation_deg: [tilt[0], tilt[1], 0.0],
            position_m: [0.0; 3],
            rotation_deg: [0.0; 3],
            initial_distance_m: 0.0,
            initial_rotation_deg: angle,
            noise_sigma: rng.gen_range(NOISE_SIGMA),
            blur_sigma_px: rng.gen_range(BLUR_SIGMA_PX),
            gain: rng.gen_range(GAIN),
            uneven_light: rng.gen_range(UNEVEN_LIGHT),
            vignetting: rng.gen_range(VIGNETTING),
            clutter: rng.gen_range(CLUTTER),
            calibration_error: calibration_error(&a_true, &a_hat),
            draws: 0,
        }
    }

    /// Draw the start (axis and translation; the angle is the trial's) until the target
    /// is in view and the scenario rules accept it, at most [`POSE_DRAWS`] times; `draws`
    /// counts every draw of the trial. Whether a start was found.
    fn draw_start(
        &mut self,
        rng: &mut rand_pcg::Pcg64,
        params: &StudyParams,
        base: &Scenario,
        world: &World,
        camera: &TrueCamera,
        draws: &mut usize,
    ) -> bool {
        let angle = self.initial_rotation_deg;
        for _ in 0..POSE_DRAWS {
            *draws += 1;
            let position = unit_vector(rng) * (MAX_TRANSLATION_M * rng.gen::<f64>().cbrt());
            let rotation = unit_vector(rng) * angle;
            let start =
                trajectory::desired_from_camera(position.into(), rotation.into()).inverse() * world.desired_from_world;
            let seen = match params.measure {
                Measure::Ideal => points_in_view(world, camera, &start),
                Measure::Pixels => in_view_on_pixels(world, camera, &start),
            };
            if !seen {
                continue;
            }
            self.position_m = position.into();
            self.rotation_deg = rotation.into();
            self.initial_distance_m = position.norm();
            self.draws = *draws;
            // A start the scenario rules refuse is redrawn.
            if self.scenario_from(base.clone(), params).is_ok() {
                return true;
            }
        }
        false
    }

    /// The trial as a scenario (the study's duration, 30 frames/s).
    pub fn scenario(&self, params: &StudyParams) -> Result<Scenario, ScenarioError> {
        self.scenario_from(Scenario::load("default")?, params)
    }

    /// The trial on the default scenario's remaining settings (controller gains, limits).
    fn scenario_from(&self, mut s: Scenario, params: &StudyParams) -> Result<Scenario, ScenarioError> {
        s.name = format!("trial-{:04}", self.index);
        s.duration_s = params.duration_s;
        s.seed = self.seed;
        s.camera.width = IMAGE_SIZE[0];
        s.camera.height = IMAGE_SIZE[1];
        s.camera.a = self.camera;
        s.desired.distance_m = DESIRED_DISTANCE_M;
        s.desired.rotation_deg = self.desired_rotation_deg;
        s.initial.position_m = self.position_m;
        s.initial.rotation_deg = self.rotation_deg;
        s.world.layout = self.layout;
        s.world.variation = WORLD_VARIATION;
        s.target.kind = if self.target == "marker" {
            TargetKindName::Marker
        } else {
            TargetKindName::Disks
        };
        s.target.polarity = if self.polarity == "light" {
            PolarityChoice::Light
        } else {
            PolarityChoice::Dark
        };
        let r = &mut s.render;
        r.noise_sigma = self.noise_sigma;
        r.blur_sigma_px = self.blur_sigma_px;
        r.gain = self.gain;
        r.uneven_light = self.uneven_light;
        r.vignetting = self.vignetting;
        r.clutter = self.clutter;
        r.anti_aliasing = params.anti_aliasing;
        s.check(&s.name)?;
        Ok(s)
    }
}

/// On pixels: the whole plate in view and hidden by nothing, and every line family in view.
pub(crate) fn in_view_on_pixels(world: &World, camera: &TrueCamera, camera_from_world: &Pose) -> bool {
    plate_in_view(world, camera, camera_from_world)
        && oracle::target_unoccluded(world, camera, camera_from_world)
        && families_in_view(world, camera, camera_from_world)
}

/// The four target points in front of the camera and inside the image.
fn points_in_view(world: &World, camera: &TrueCamera, camera_from_world: &Pose) -> bool {
    let (w, h) = (camera.width as f64, camera.height as f64);
    world.target_points_in_world.iter().all(|o| {
        let m = camera_from_world.transform_point(o);
        m[2] > MIN_DEPTH_M
            && camera
                .project(&m)
                .is_some_and(|p| p.u >= 0.0 && p.v >= 0.0 && p.u <= w - 1.0 && p.v <= h - 1.0)
    })
}

/// The whole plate in the image (2 px in) and the features big enough to measure.
fn plate_in_view(world: &World, camera: &TrueCamera, camera_from_world: &Pose) -> bool {
    let (w, h) = (camera.width as f64, camera.height as f64);
    let corners = world.target.plate().corners().map(|(x, y)| Vec3::new(x, y, 0.0));
    let (lo, hi) = (PLATE_INSET_PX, (w - 1.0 - PLATE_INSET_PX, h - 1.0 - PLATE_INSET_PX));
    let inside = corners.iter().all(|c| {
        let m = camera_from_world.transform_point(c);
        m[2] > MIN_DEPTH_M
            && camera
                .project(&m)
                .is_some_and(|p| p.u >= lo && p.v >= lo && p.u <= hi.0 && p.v <= hi.1)
    });
    let focal = camera.true_intrinsics().a[0].min(camera.true_intrinsics().a[2]);
    let big_enough = world.target_points_in_world.iter().all(|o| {
        let z = camera_from_world.transform_point(o)[2];
        match &world.target.kind {
            avs_sim::world::TargetKind::Disks { radius, .. } => focal * radius / z >= MIN_DISK_RADIUS_PX,
            avs_sim::world::TargetKind::Marker { .. } => focal * world.target.shortest_side() / z >= MIN_MARKER_SIDE_PX,
        }
    });
    inside && big_enough
}

/// Every line family of the world with [`MIN_FAMILY_PX`] of resolvable edges in view.
fn families_in_view(world: &World, camera: &TrueCamera, camera_from_world: &Pose) -> bool {
    oracle::visible_family_lengths(world, camera, camera_from_world, FAMILY_MARGIN_PX)
        .iter()
        .all(|&l| l >= MIN_FAMILY_PX)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(measure: Measure) -> StudyParams {
        StudyParams {
            trials: 20,
            measure,
            ..StudyParams::default()
        }
    }

    #[test]
    fn the_study_s_anti_aliasing_reaches_its_trials_and_its_command() {
        let samples = params(Measure::Pixels);
        let exact = StudyParams {
            anti_aliasing: avs_sim::AntiAliasing::ExactArea,
            ..samples.clone()
        };
        let render = |p: &StudyParams| Trial::draw(p, 3).unwrap().scenario(p).unwrap().render_params();
        assert_eq!(render(&samples).anti_aliasing, avs_sim::AntiAliasing::Samples);
        assert_eq!(render(&exact).anti_aliasing, avs_sim::AntiAliasing::ExactArea);
        assert_eq!(Trial::draw(&samples, 3).unwrap(), Trial::draw(&exact, 3).unwrap());
        assert!(!samples.command().contains("anti-aliasing"));
        assert!(
            exact.command().ends_with(" --anti-aliasing exact-area"),
            "{}",
            exact.command()
        );
        // A journal written before the setting existed reads as samples.
        let mut old = serde_json::to_value(&samples).unwrap();
        old.as_object_mut().unwrap().remove("anti_aliasing");
        assert_eq!(serde_json::from_value::<StudyParams>(old).unwrap(), samples);
    }

    #[test]
    fn trial_seeds_are_distinct_and_do_not_depend_on_slicing() {
        let seeds: std::collections::BTreeSet<u64> = (0..10_000).map(|i| trial_seed(1, i)).collect();
        assert_eq!(seeds.len(), 10_000);
        assert_ne!(trial_seed(1, 0), trial_seed(2, 0));
        let p = params(Measure::Ideal);
        assert_eq!(Trial::draw(&p, 7).unwrap(), Trial::draw(&p, 7).unwrap());
    }

    #[test]
    fn draws_stay_in_their_ranges_and_keep_the_target_in_view() {
        for measure in [Measure::Ideal, Measure::Pixels] {
            let p = params(measure);
            for i in 0..p.trials {
                let t = Trial::draw(&p, i).unwrap();
                let [a1, a2, a3, a4, a5] = t.camera;
                assert!((300.0..1500.0).contains(&a1), "{t:?}");
                assert!((0.8..1.25).contains(&(a3 / a1)) && a2.abs() <= 0.05 * a1, "{t:?}");
                assert!((160.0..480.0).contains(&a4) && (120.0..360.0).contains(&a5), "{t:?}");
                assert!(t.initial_distance_m <= MAX_TRANSLATION_M && t.initial_rotation_deg <= MAX_ROTATION_DEG);
                let s = t.scenario(&p).unwrap();
                let world = s.world().unwrap();
                let start = s.initial_desired_from_camera().inverse() * world.desired_from_world;
                assert!(points_in_view(&world, &s.true_camera(), &start), "{t:?}");
                if measure == Measure::Pixels {
                    assert!(families_in_view(&world, &s.true_camera(), &start), "{t:?}");
                }
            }
        }
    }

    #[test]
    fn calibration_error_of_a_focal_alone_is_its_relative_error() {
        let a = avs_core::geometry::Intrinsics::new([800.0, 0.0, 800.0, 320.0, 240.0]).matrix();
        let a_hat = avs_core::geometry::Intrinsics::new([1200.0, 0.0, 1200.0, 320.0, 240.0]).matrix();
        assert!((calibration_error(&a, &a_hat) - 0.5).abs() < 1e-12);
        assert!(calibration_error(&a, &a).abs() < 1e-12);
    }
}
