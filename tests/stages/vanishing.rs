//! The vanishing-point stage against the renderer's ground truth: vanishing-point
//! directions, `theta_bar` and the sign of `u_bar` over random poses and cameras, both
//! modes, noise and blur, degenerate worlds.
//!
//! The true `A` appears here only to compare: `A^-1 v` is a 3D direction, and the angle
//! between the estimated and the true direction is the error of a vanishing point.

use avs_core::geometry::{Mat3, PixelPoint, Pose, Vec3};
use avs_sim::oracle::{visible_family_lengths, Truth};
use avs_sim::world::{Layout, World};
use avs_sim::{render, RenderParams, TrueCamera};
use avs_vision::fiducial::{self, TargetPrior};
use avs_vision::pipeline::{Params as PipelineParams, Pipeline};
use avs_vision::vanishing::{Estimator, FamilyStatus, Mode, Params, Reference, VanishingError};
use rand::SeedableRng;

use crate::common::*;

/// The stage detecting in the frame that needs it (these tests look at one frame's answer;
/// detection beside the control path has its own tests).
fn in_frame(params: Params) -> Params {
    Params {
        detect_beside: 0,
        ..params
    }
}

/// Angle between two projective points after `A^-1`, degrees.
fn direction_error(a_inv: &Mat3, est: &Vec3, truth: &Vec3) -> f64 {
    let (p, q) = ((a_inv * est).normalize(), (a_inv * truth).normalize());
    p.cross(&q).norm().atan2(p.dot(&q).abs()).to_degrees()
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

#[derive(Default)]
struct Report {
    views: usize,
    vp_errors: Vec<f64>,
    spurious: usize,
    theta: [Vec<f64>; 2],
    rotation: [Vec<f64>; 2],
    sign_checked: [usize; 2],
    sign_wrong: [usize; 2],
    failures: [usize; 2],
    mislabelled: usize,
    final_plane: usize,
}

impl Report {
    fn print(&mut self, title: &str) {
        println!(
            "{title}: {} views, vanishing-point direction error median {:.4} deg, p95 {:.4} deg over {} points ({} spurious); {} mislabelled views",
            self.views,
            percentile(&mut self.vp_errors, 0.5),
            percentile(&mut self.vp_errors, 0.95),
            self.vp_errors.len(),
            self.spurious,
            self.mislabelled
        );
        for (m, name) in ["mode (a) paper", "mode (b) plane"].iter().enumerate() {
            println!(
                "  {name}: theta error median {:.4} deg, p95 {:.4} deg, max {:.4}; R error median {:.4} deg, p95 {:.4}, max {:.4}; u sign wrong {}/{}; failures {}",
                percentile(&mut self.theta[m], 0.5),
                percentile(&mut self.theta[m], 0.95),
                percentile(&mut self.theta[m], 1.0),
                percentile(&mut self.rotation[m], 0.5),
                percentile(&mut self.rotation[m], 0.95),
                percentile(&mut self.rotation[m], 1.0),
                self.sign_wrong[m],
                self.sign_checked[m],
                self.failures[m]
            );
        }
        println!(
            "  final estimate by mode (b) in {}/{} views",
            self.final_plane, self.views
        );
    }
}

/// Process `n` random views (each its own world and camera) and compare with the truth.
/// For investigation: `AVS_ONLY=i` processes view `i` only, `AVS_DEBUG=1` prints each
/// view's families, labels and estimate, `AVS_DEBUG_DIR=dir` writes family overlays.
fn run(n: usize, seed: u64, render_params: RenderParams) -> Report {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let mut report = Report::default();
    // `AVS_LINE_DETECTOR=lsd|fld|ed-lines` compares the detectors (BENCHMARKS.md).
    let detector = match std::env::var("AVS_LINE_DETECTOR").as_deref() {
        Ok("lsd") => avs_vision::vanishing::LineDetector::Lsd,
        Ok("ed-lines") => avs_vision::vanishing::LineDetector::EdLines,
        _ => avs_vision::vanishing::LineDetector::Fld,
    };
    let params = Params {
        detector,
        ..Params::default()
    };
    for i in 0..n {
        let world = alcove(seed * 1000 + i as u64);
        let camera = random_camera(&mut rng);
        let camera_from_world = random_pose(&mut rng, &world, &camera, 1.0);
        if std::env::var("AVS_ONLY").is_ok_and(|v| v.parse::<usize>().ok() != Some(i)) {
            continue;
        }
        let desired_image = render(&world, &camera, &world.desired_from_world, &render_params, 2 * i as u64);
        let image = render(&world, &camera, &camera_from_world, &render_params, 2 * i as u64 + 1);
        let truth = Truth::new(
            &camera,
            &world,
            &(camera_from_world * world.desired_from_world.inverse()),
        );
        let a = camera.true_intrinsics().matrix();
        let a_inv = camera.true_intrinsics().inverse_matrix();
        let desired_target = fiducial::teach(&desired_image, &prior(), None, &fiducial::Params::default())
            .expect("target in the desired image");
        let current_target = fiducial::teach(&image, &prior(), None, &fiducial::Params::default());
        if std::env::var("AVS_DEBUG").is_ok() {
            if let Err(e) = &current_target {
                println!("target not found: {e}");
            }
        }
        let reference = Reference::from_image(&desired_image, Some(desired_target.points.into()), &params).unwrap();
        let mut estimator = Estimator::new(reference.clone(), in_frame(params.clone()));
        let result = estimator.process(&image, current_target.as_ref().ok().map(|d| &d.points));
        report.views += 1;
        let s = reference.conditioning;
        // Each current family against the nearest true vanishing point.
        let true_vps: Vec<Vec3> = truth.vanishing_points.iter().map(|v| v.vector()).collect();
        let nearest = |v: &Vec3, set: &[Vec3]| {
            set.iter()
                .enumerate()
                .map(|(k, t)| (k, direction_error(&a_inv, v, t)))
                .min_by(|x, y| x.1.total_cmp(&y.1))
                .unwrap()
        };
        let mut family_of_current = Vec::new();
        for f in &result.families {
            let v = s.unapply(&f.vanishing.direction);
            let (k, e) = nearest(&v, &true_vps);
            if e < 1.0 {
                report.vp_errors.push(e);
                family_of_current.push(Some(k));
            } else {
                report.spurious += 1;
                family_of_current.push(None);
            }
        }
        // Labels must pair the same world family.
        let desired_true: Vec<Vec3> = truth.desired_vanishing_points.iter().map(|v| v.vector()).collect();
        let mislabelled = result.status.iter().enumerate().any(|(r, st)| match st {
            FamilyStatus::Matched { current } => {
                let v = s.unapply(&reference.families[r].family.vanishing.direction);
                let (k, e) = nearest(&v, &desired_true);
                e < 1.0 && family_of_current[*current] != Some(k)
            }
            FamilyStatus::Lost => false,
        });
        if mislabelled {
            report.mislabelled += 1;
        }
        if std::env::var("AVS_DEBUG").is_ok() {
            println!(
                "view {i}: theta {:.1} deg, ref families {} (in-plane {:?}), current {} -> truth {:?}, status {:?}, estimate {:?}, target {}",
                truth.theta.to_degrees(),
                reference.families.len(),
                reference.families.iter().map(|f| f.in_plane).collect::<Vec<_>>(),
                result.families.len(),
                family_of_current,
                result.pairs(),
                result.estimate.as_ref().map(|e| (e.mode, e.rotation.theta_bar.to_degrees(), e.rotation.defect)).map_err(|e| e.to_string()),
                current_target.is_ok()
            );
            let ref_truth: Vec<_> = reference
                .families
                .iter()
                .map(|f| {
                    let v = s.unapply(&f.family.vanishing.direction);
                    let (k, e) = nearest(&v, &desired_true);
                    (
                        k,
                        (e * 1000.0).round() / 1000.0,
                        (f.family.vanishing.sigma().to_degrees() * 1000.0).round() / 1000.0,
                        f.family.segments.len(),
                    )
                })
                .collect();
            println!(
                "   visible {:?}",
                visible_family_lengths(&world, &camera, &camera_from_world, 5.0)
                    .iter()
                    .map(|x| *x as i64)
                    .collect::<Vec<_>>()
            );
            println!(
                "   reference -> truth {ref_truth:?}, supports {:?}",
                reference
                    .families
                    .iter()
                    .map(|f| f.family.support as i64)
                    .collect::<Vec<_>>()
            );
        }
        if let Ok(dir) = std::env::var("AVS_DEBUG_DIR") {
            draw(
                &desired_image,
                &reference.families.iter().map(|f| f.family.clone()).collect::<Vec<_>>(),
                &format!("{dir}/view{i}_desired.png"),
            );
            draw(&image, &result.families, &format!("{dir}/view{i}_current.png"));
        }
        let estimate = result.estimate.as_ref().ok();
        if estimate.is_some_and(|e| e.mode == Mode::Plane) {
            report.final_plane += 1;
        }
        for m in 0..2 {
            let r = estimate.and_then(|e| if m == 0 { e.paper } else { e.plane });
            let Some(r) = r else {
                report.failures[m] += 1;
                continue;
            };
            report.theta[m].push((r.theta_bar - truth.theta).abs().to_degrees());
            let r_est = a_inv * r.r_bar * a;
            let diff = r_est.transpose() * truth.camera_from_desired.rotation;
            report.rotation[m].push(avs_core::geometry::so3::angle_axis(&diff).theta.to_degrees());
            if truth.theta > 1f64.to_radians() {
                report.sign_checked[m] += 1;
                if r.u_bar.dot(&(a * truth.axis)) <= 0.0 {
                    report.sign_wrong[m] += 1;
                }
            }
        }
    }
    report
}

impl Report {
    fn success(&self, m: usize) -> f64 {
        1.0 - self.failures[m] as f64 / self.views as f64
    }

    /// The accuracy targets, for both modes: vanishing-point direction error median, theta
    /// error median and 95th percentile (degrees), the sign of `u_bar` right in every view
    /// with theta above 1 degree, and no accepted `R_bar` off by more than 1 degree.
    fn assert_targets(&mut self, vp_median: f64, theta_median: f64, theta_p95: f64) {
        let vp = percentile(&mut self.vp_errors, 0.5);
        assert!(vp <= vp_median, "vanishing-point median {vp}");
        for m in 0..2 {
            let (median, p95, max) = (
                percentile(&mut self.theta[m], 0.5),
                percentile(&mut self.theta[m], 0.95),
                percentile(&mut self.theta[m], 1.0),
            );
            assert!(median <= theta_median, "mode {m}: theta median {median}");
            assert!(p95 <= theta_p95, "mode {m}: theta p95 {p95}");
            assert!(max <= 1.0, "mode {m}: an accepted theta_bar off by {max} deg");
            let worst_rotation = percentile(&mut self.rotation[m], 1.0);
            assert!(
                worst_rotation <= 1.0,
                "mode {m}: an accepted R_bar off by {worst_rotation} deg"
            );
            assert_eq!(self.sign_wrong[m], 0, "mode {m}: u_bar sign wrong");
        }
    }
}

/// Figures for BENCHMARKS.md: `cargo test --release --test vanishing -- --nocapture`.
/// Noise-free frames are rendered with 64 anti-aliasing samples, so that the renderer's
/// own sampling noise (about 0.005 px on an edge) is well below what is measured.
#[test]
fn rotation_surrogate_over_random_poses_noise_free() {
    let mut r = run(
        200,
        11,
        RenderParams {
            samples_per_pixel: 64,
            anti_aliasing: avs_sim::AntiAliasing::Samples,
            ..RenderParams::default()
        },
    );
    r.print("noise-free");
    r.assert_targets(0.05, 0.05, 0.2);
    assert!(r.success(1) >= 0.85 && r.success(0) >= 0.85, "success rates");
}

#[test]
fn rotation_surrogate_over_random_poses_with_noise_and_blur() {
    let params = RenderParams {
        noise_sigma: 2.0,
        blur_sigma_px: 0.8,
        ..RenderParams::default()
    };
    let mut r = run(200, 12, params);
    r.print("noise 2, blur 0.8");
    r.assert_targets(0.05, 0.05, 0.2);
    assert!(r.success(1) >= 0.85 && r.success(0) >= 0.8, "success rates");
}

/// A degenerate world must give a readable error and no `R_bar`, never a panic.
fn degenerate(layout: Layout) -> Result<(), VanishingError> {
    let world = world(layout, 5, 0.3);
    let camera = TrueCamera::new(640, 480, [800.0, 0.0, 790.0, 320.0, 240.0]);
    let desired = render(&world, &camera, &world.desired_from_world, &RenderParams::default(), 0);
    let pose = avs_sim::trajectory::viewing_pose(0.9, 0.35, 0.7, 0.5, (0.02, -0.03));
    let image = render(&world, &camera, &pose, &RenderParams::default(), 1);
    let model = prior();
    let p_star = fiducial::teach(&desired, &model, None, &fiducial::Params::default())
        .unwrap()
        .points;
    let p = fiducial::teach(&image, &model, None, &fiducial::Params::default())
        .unwrap()
        .points;
    let params = Params::default();
    let mut estimator = Estimator::new(
        Reference::from_image(&desired, Some(p_star.into()), &params).unwrap(),
        in_frame(params),
    );
    let result = estimator.process(&image, Some(&p));
    result.estimate.map(|_| ())
}

#[test]
fn directions_all_parallel_to_the_target_give_no_r_bar() {
    // The wall: the target's edges, the stripes and the blobs' edges all lie in one plane,
    // so every vanishing point is on one line.
    match degenerate(Layout::Wall) {
        Err(VanishingError::CoplanarDirections(_)) | Err(VanishingError::TooFewVanishingPoints { .. }) => {}
        other => panic!("expected a degenerate-directions error, got {other:?}"),
    }
}

#[test]
fn a_lone_plate_gives_too_few_vanishing_points() {
    match degenerate(Layout::Plate) {
        Err(VanishingError::TooFewVanishingPoints { off_plane: 0, .. })
        | Err(VanishingError::CoplanarDirections(_)) => {}
        other => panic!("expected too few vanishing points, got {other:?}"),
    }
}

/// Index of the reference family whose vanishing point is the true one of world family
/// `k` (within 1 degree after `A^-1`), if any.
fn reference_label(reference: &Reference, camera: &TrueCamera, world: &World, k: usize) -> Option<usize> {
    let truth = Truth::new(camera, world, &Pose::identity());
    let a_inv = camera.true_intrinsics().inverse_matrix();
    let t = truth.desired_vanishing_points[k].vector();
    reference.families.iter().position(|f| {
        let v = reference.conditioning.unapply(&f.family.vanishing.direction);
        direction_error(&a_inv, &v, &t) < 1.0
    })
}

/// The reference taught from the desired image of `world` (noise-free render, target
/// detected by the target stage), with the target model and default parameters.
fn teach(world: &World, camera: &TrueCamera) -> (Reference, TargetPrior, Params) {
    let desired = render(world, camera, &world.desired_from_world, &RenderParams::default(), 0);
    let model = prior();
    let p_star = fiducial::teach(&desired, &model, None, &fiducial::Params::default())
        .unwrap()
        .points;
    let params = Params::default();
    let reference = Reference::from_image(&desired, Some(p_star.into()), &params).unwrap();
    (reference, model, params)
}

#[test]
fn an_occluded_family_is_reported_lost_and_gives_no_r_bar() {
    let mut world = alcove(21);
    let camera = TrueCamera::new(640, 480, [820.0, 2.0, 800.0, 325.0, 236.0]);
    let (reference, model, params) = teach(&world, &camera);
    let roof = reference_label(&reference, &camera, &world, 3).expect("the roof family in the desired image");
    // A board in front of the alcove's top hides the sloped roof, not the target.
    world.add_occluder(0.0, -0.31, 0.2, 0.3, 0.5);
    let pose = Pose::from_rotation_vector(Vec3::new(0.02, -0.03, 0.3), Vec3::new(0.02, -0.01, 0.05))
        * world.desired_from_world;
    let image = render(&world, &camera, &pose, &RenderParams::default(), 1);
    let p = fiducial::teach(&image, &model, None, &fiducial::Params::default())
        .unwrap()
        .points;
    let mut estimator = Estimator::new(reference, in_frame(params));
    let result = estimator.process(&image, Some(&p));
    assert_eq!(result.status[roof], FamilyStatus::Lost, "{:?}", result.status);
    match result.estimate {
        Err(VanishingError::TooFewVanishingPoints { off_plane, .. }) => assert!(off_plane <= 1),
        other => panic!("expected too few vanishing points, got {other:?}"),
    }
}

/// A 60-frame approach from a random pose to the desired one (noise 1, blur 0.5 px): the
/// desired image and the reference taught from it, and per frame the image, the tracked
/// target points and the true `theta`.
struct Approach {
    desired: image::GrayImage,
    reference: Reference,
    frames: Vec<(image::GrayImage, [avs_core::geometry::PixelPoint; 4], f64)>,
}

impl Approach {
    fn new() -> Approach {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(31);
        let world = alcove(31);
        let camera = random_camera(&mut rng);
        let start = random_pose(&mut rng, &world, &camera, 0.5);
        let desired_from_camera = (start * world.desired_from_world.inverse()).inverse();
        let path = avs_sim::trajectory::smooth_path(&desired_from_camera, 60, 30.0);
        let render_params = RenderParams {
            noise_sigma: 1.0,
            blur_sigma_px: 0.5,
            ..RenderParams::default()
        };
        let desired = render(&world, &camera, &world.desired_from_world, &render_params, 1000);
        let model = prior();
        let taught = fiducial::teach(&desired, &model, None, &fiducial::Params::default()).unwrap();
        let reference = Reference::from_image(&desired, Some(taught.points.into()), &Params::default()).unwrap();
        let mut tracker = fiducial::Tracker::new(taught, fiducial::Params::default());
        let frames = path
            .iter()
            .enumerate()
            .map(|(k, step)| {
                let camera_from_desired = step.desired_from_camera.inverse();
                let pose = camera_from_desired * world.desired_from_world;
                let image = render(&world, &camera, &pose, &render_params, k as u64);
                let observation = tracker.process(&image).expect("target tracked");
                let points = observation.points.map(|p| p.pixel);
                let theta = Truth::new(&camera, &world, &camera_from_desired).theta;
                (image, points, theta)
            })
            .collect();
        Approach {
            desired,
            reference,
            frames,
        }
    }
}

/// [`Approach`] with the stage detecting in the frame that needs it: most frames after the
/// first are tracked, no label is lost or changed (a tracked frame may only lose a family until
/// the next detection, and a detection labels every family the first frame did, and may
/// find one it missed) and `theta_bar` stays within 0.1 degree.
#[test]
fn tracking_follows_the_families_along_an_approach() {
    let approach = Approach::new();
    let mut estimator = Estimator::new(approach.reference.clone(), in_frame(Params::default()));
    let (mut tracked, mut worst, mut labels, mut first_labels) = (0, 0.0f64, None::<Vec<usize>>, None::<Vec<usize>>);
    let (mut detections, mut more) = (0, 0);
    for (k, (image, points, theta)) in approach.frames.iter().enumerate() {
        let result = estimator.process(image, Some(points));
        let estimate = result.estimate.as_ref().unwrap_or_else(|e| panic!("frame {k}: {e}"));
        worst = worst.max((estimate.rotation.theta_bar - theta).abs().to_degrees());
        if result.tracked {
            tracked += 1;
        }
        let pairs: Vec<usize> = result.pairs().iter().map(|p| p.0).collect();
        // A tracked frame labels no family the frame before did not (a family the tracker
        // loses waits for the next detection); a detection labels every family the first
        // frame did, and may label one the first frame's noise hid.
        match (&labels, &first_labels) {
            (Some(previous), _) if result.tracked => {
                assert!(
                    pairs.iter().all(|p| previous.contains(p)),
                    "frame {k}: {pairs:?} after {previous:?}"
                )
            }
            (_, Some(first)) => {
                assert!(
                    first.iter().all(|p| pairs.contains(p)),
                    "frame {k}: {pairs:?}, first {first:?}"
                );
                detections += 1;
                more += usize::from(pairs.len() > first.len());
            }
            _ => first_labels = Some(pairs.clone()),
        }
        labels = Some(pairs);
    }
    println!("tracking: {tracked}/59 frames tracked, worst theta error {worst:.4} deg, {more} of {detections} detections labelled a family the first frame missed");
    // A family that has lost half its segments since it was detected (they leave the
    // image as the camera approaches) sends a frame back to detection, by design.
    assert!(tracked >= 50, "only {tracked} of 59 frames tracked");
    assert!(worst <= 0.1, "worst theta error {worst} deg");
}

/// [`Approach`] with detections beside the control path (the default: joined at the frame
/// after their own). Every answer is the same, bit for bit, whether each detection's thread
/// is long done at its join (frames 40 ms apart) or still running (frames back to back);
/// `theta_bar` stays within 0.1 degree as in the frame. By default a frame with nothing to
/// track (the first) is detected in the frame, so every frame has `R_bar`; waiting for the
/// detection then too (`beside_when_lost`), the first frame has none and says why.
#[test]
fn detections_beside_the_control_path_join_at_a_fixed_frame() {
    let approach = Approach::new();
    let defaults = Params::default();
    assert_eq!(
        (defaults.detect_beside, defaults.beside_when_lost),
        (1, false),
        "the defaults"
    );
    let run = |params: &Params, pause: std::time::Duration| {
        let mut estimator = Estimator::new(approach.reference.clone(), params.clone());
        let mut answers = Vec::new();
        for (image, points, _) in &approach.frames {
            let result = estimator.process(image, Some(points));
            answers.push((
                result
                    .estimate
                    .as_ref()
                    .map(|e| e.rotation.theta_bar.to_bits())
                    .map_err(|e| e.to_string()),
                result.pairs().iter().map(|p| p.0).collect::<Vec<_>>(),
                result.tracked,
            ));
            std::thread::sleep(pause);
        }
        answers
    };
    let waiting = Params {
        beside_when_lost: true,
        ..defaults.clone()
    };
    for (params, first_answered) in [(&defaults, 0), (&waiting, 1)] {
        let back_to_back = run(params, std::time::Duration::ZERO);
        let paused = run(params, std::time::Duration::from_millis(40));
        assert_eq!(back_to_back, paused, "the answers depend on the threads' timing");
        let mut worst = 0.0f64;
        for (k, ((estimate, _, _), (_, _, theta))) in back_to_back.iter().zip(&approach.frames).enumerate() {
            match estimate {
                Err(e) if k < first_answered => assert!(e.contains("beside the control path"), "frame {k}: {e}"),
                Err(e) => panic!("frame {k}: {e}"),
                Ok(bits) => {
                    assert!(k >= first_answered, "frame {k} has R_bar");
                    worst = worst.max((f64::from_bits(*bits) - theta).abs().to_degrees());
                }
            }
        }
        let tracked = back_to_back.iter().filter(|a| a.2).count();
        println!(
            "beside (waiting when lost: {}): {tracked} of {} frames tracked, worst theta error {worst:.4} deg",
            params.beside_when_lost,
            back_to_back.len()
        );
        assert!(worst <= 0.1, "worst theta error {worst} deg");
    }
}

#[test]
fn bad_frames_give_errors_not_panics() {
    let world = alcove(3);
    let camera = TrueCamera::new(640, 480, [800.0, 0.0, 790.0, 320.0, 240.0]);
    let (reference, model, params) = teach(&world, &camera);
    let mut estimator = Estimator::new(reference, in_frame(params));
    let pose = Pose::from_rotation_vector(Vec3::new(0.02, -0.03, 0.2), Vec3::new(0.02, -0.01, 0.05))
        * world.desired_from_world;
    let good = render(&world, &camera, &pose, &RenderParams::default(), 1);
    let p = fiducial::teach(&good, &model, None, &fiducial::Params::default())
        .unwrap()
        .points;
    for image in [
        image::GrayImage::new(8, 8),
        image::GrayImage::new(320, 240),
        image::GrayImage::from_pixel(640, 480, image::Luma([128])),
    ] {
        // A good frame first, so that the bad one meets a tracking state.
        let first = estimator.process(&good, Some(&p));
        assert!(first.estimate.is_ok(), "{:?}", first.estimate);
        let result = estimator.process(&image, Some(&p));
        assert!(result.estimate.is_err(), "a bad frame gave R_bar");
        assert!(result.status.iter().all(|s| *s == FamilyStatus::Lost));
        // And the state after it is not a stale track.
        let next = estimator.process(&good, Some(&p));
        assert!(!next.tracked && next.estimate.is_ok(), "{:?}", next.estimate);
    }
}

/// Debug overlay (`AVS_DEBUG_DIR`): each family's segments in its own colour on the
/// dimmed image.
fn draw(image: &image::GrayImage, families: &[avs_vision::vanishing::Family], path: &str) {
    let mut out = image::RgbImage::new(image.width(), image.height());
    for (x, y, p) in image.enumerate_pixels() {
        let g = p[0] / 2;
        out.put_pixel(x, y, image::Rgb([g, g, g]));
    }
    let colors = [
        [255, 0, 0],
        [0, 255, 0],
        [0, 128, 255],
        [255, 255, 0],
        [255, 0, 255],
        [0, 255, 255],
        [255, 128, 0],
        [128, 0, 255],
    ];
    for (k, f) in families.iter().enumerate() {
        for s in &f.segments {
            let n = s.length().ceil() as usize;
            for i in 0..=n {
                let t = i as f64 / n.max(1) as f64;
                let (u, v) = (s.a.u + t * (s.b.u - s.a.u), s.a.v + t * (s.b.v - s.a.v));
                if u >= 0.0 && v >= 0.0 && (u as u32) < out.width() && (v as u32) < out.height() {
                    out.put_pixel(u as u32, v as u32, image::Rgb(colors[k % colors.len()]));
                }
            }
        }
    }
    out.save(path).unwrap();
}

/// Trial `index` of the seed-1 pixel study (`avs bench --measure pixels`), at its goal.
struct TrialAtGoal {
    scenario: avs_sim::scenario::Scenario,
    world: World,
    camera: TrueCamera,
    render: RenderParams,
}

impl TrialAtGoal {
    fn new(index: usize) -> Self {
        let params = avs::study::StudyParams {
            measure: avs::closed_loop::Measure::Pixels,
            ..Default::default()
        };
        let scenario = avs::study::Trial::draw(&params, index)
            .unwrap()
            .scenario(&params)
            .unwrap();
        let (world, camera, render) = (
            scenario.world().unwrap(),
            scenario.true_camera(),
            scenario.render_params(),
        );
        TrialAtGoal {
            scenario,
            world,
            camera,
            render,
        }
    }

    /// Frames of the camera held at the goal, one per noise index.
    fn frames(&self, indices: std::ops::Range<u64>) -> Vec<image::GrayImage> {
        let indices: Vec<u64> = indices.collect();
        let goal = self.world.desired_from_world;
        avs_sim::render_still(&self.world, &self.camera, &goal, &self.render, &indices)
    }

    /// The mean of `TEACH_FRAMES` of them, as the closed loop teaches.
    fn mean_frame(&self) -> image::GrayImage {
        let n = avs::closed_loop::TEACH_FRAMES;
        avs_vision::pipeline::mean_frame(&self.frames(1000..1000 + n)).unwrap()
    }

    fn teach(
        &self,
        desired: &image::GrayImage,
        stages: avs_vision::pipeline::Params,
    ) -> avs_vision::pipeline::Pipeline {
        avs_vision::pipeline::Pipeline::teach(desired, &self.scenario.target_prior(), None, stages)
            .unwrap()
            .0
    }
}

/// The mean rotation error of the measured `R_bar` (before it is made a conjugate
/// rotation) over `frames` noisy frames at the goal itself, degrees: `R_bar` there is
/// `A exp([b]x) A^-1` for a small `b`, and `b = vee(skew(A^-1 R_bar A))` to first order.
fn bias_at_goal(pipeline: &mut avs_vision::pipeline::Pipeline, frames: &[image::GrayImage], a: &Mat3) -> (f64, usize) {
    let a_inv = a.try_inverse().unwrap();
    let mut sum = Vec3::zeros();
    let mut n = 0;
    for f in frames {
        let Some(Ok(est)) = pipeline.process(f).vanishing.map(|v| v.estimate) else {
            continue;
        };
        let m = a_inv * est.rotation.measured * a - Mat3::identity();
        let skew = (m - m.transpose()) / 2.0;
        sum += Vec3::new(skew[(2, 1)], skew[(0, 2)], skew[(1, 0)]);
        n += 1;
    }
    ((sum / n.max(1) as f64).norm().to_degrees(), n)
}

#[test]
fn teaching_from_the_mean_of_frames_takes_the_noise_out_of_the_goal() {
    // Trial 11 of the seed-1 pixel study: a 315 px camera, the floor world's oblique line
    // families, sensor noise 2 gray levels. Every frame is compared with the desired one,
    // so the desired frame's own noise is a bias at the goal that no averaging over later
    // frames removes; the mean of 16 desired frames has a small part of it.
    use avs::closed_loop::TEACH_FRAMES;
    let trial = TrialAtGoal::new(11);
    let a = trial.camera.true_intrinsics().matrix();
    let later = trial.frames(100..124);
    let mut stages = avs_vision::pipeline::Params::default();
    stages.vanishing = in_frame(stages.vanishing);
    let teach = |desired: &image::GrayImage| trial.teach(desired, stages.clone());
    let single = trial.frames(0..1);
    let (single_bias, n1) = bias_at_goal(&mut teach(&single[0]), &later, &a);
    let (mean_bias, n16) = bias_at_goal(&mut teach(&trial.mean_frame()), &later, &a);
    eprintln!("R_bar bias at the goal: one desired frame {single_bias:.3} deg ({n1} frames), mean of {TEACH_FRAMES} {mean_bias:.3} deg ({n16} frames)");
    assert!(n1 >= 20 && n16 >= 20, "R_bar in {n1} and {n16} of 24 frames");
    // Measured 0.154 and 0.009 degrees (the loop's rotation criterion is 0.05); with the
    // sensor's noise drawn by a ziggurat before, 0.257 and 0.072.
    assert!(single_bias > 0.1, "one desired frame: {single_bias} deg");
    assert!(
        mean_bias < 0.1 && mean_bias < single_bias / 2.0,
        "mean of {TEACH_FRAMES}: {mean_bias} deg"
    );
}

#[test]
fn oblique_off_plane_families_of_the_floor_world_are_labelled_at_the_goal() {
    // Trial 1 of the seed-1 pixel study (a 759 px camera, the floor world's two tile
    // families seen obliquely): at the goal itself the better off-plane pair is known to
    // 0.33 degrees (0.22 in the desired image, 0.25 in the frame). A labelling seed needs
    // one pair known to strong_sigma; at 0.25 degrees no frame had R_bar (0 of 24), at the
    // default 0.4 every one has, within 0.05 degrees of the identity.
    let trial = TrialAtGoal::new(1);
    let desired = trial.mean_frame();
    let later = trial.frames(100..124);
    let with_strong_sigma = |strong_sigma: f64| {
        let mut stages = avs_vision::pipeline::Params::default();
        stages.vanishing = in_frame(stages.vanishing);
        stages.vanishing.strong_sigma = strong_sigma;
        let mut pipeline = trial.teach(&desired, stages);
        let thetas: Vec<f64> = later
            .iter()
            .filter_map(|f| pipeline.process(f).signals.theta_bar)
            .collect();
        (thetas.len(), thetas.iter().fold(0.0f64, |a, t| a.max(t.to_degrees())))
    };
    let (strict, _) = with_strong_sigma(0.25);
    let default_sigma = Params::default().strong_sigma;
    let (found, worst) = with_strong_sigma(default_sigma);
    eprintln!("R_bar at the goal: strong_sigma 0.25 in {strict} of 24 frames, {default_sigma} in {found} (worst {worst:.4} deg)");
    assert_eq!(strict, 0, "the stricter seed rule");
    assert_eq!(found, 24, "strong_sigma {default_sigma}");
    assert!(worst < 0.05, "{worst} deg");
}

/// Detections of a frame with nothing to track that keep failing are paced while the view
/// holds (a camera held for want of `R_bar`): of 40 featureless frames that see the
/// target, those detected are the first two, then one after waits of 1, 3, 7 and at most
/// `max_retry_wait` (9) frames; of 70 that do not see it, the waits go on doubling (1, 3,
/// 7, 15, 31, up to `max_retry_wait_unseen`); the others say when the next detection is. A
/// frame whose target points moved by more than a pixel, or that sees the target where the
/// last failed frame did not, is detected at once, and a rendered view during a wait has
/// `R_bar` on its first frame. The same with the detection in the frame (`detect_beside =
/// 0`) and with lost frames waiting for the detection beside them (`beside_when_lost`,
/// whose first failure is counted when the detection joins). With both waits `0` every
/// frame is detected.
#[test]
fn detections_that_keep_failing_are_paced_while_the_view_holds() {
    let world = alcove(7);
    let camera = TrueCamera::new(640, 480, [820.0, 2.0, 800.0, 325.0, 236.0]);
    let (reference, model, params) = teach(&world, &camera);
    let blank = image::GrayImage::from_pixel(640, 480, image::Luma([128]));
    let paced =
        |result: &avs_vision::vanishing::FrameResult| matches!(result.estimate, Err(VanishingError::Retrying { .. }));
    let detected = |estimator: &mut Estimator, frames: usize, target: Option<&[PixelPoint; 4]>| {
        (0..frames)
            .filter(|_| {
                let result = estimator.process(&blank, target);
                assert!(result.estimate.is_err(), "a featureless frame has no R_bar");
                !paced(&result)
            })
            .count()
    };
    let image = render(&world, &camera, &world.desired_from_world, &RenderParams::default(), 1);
    let points = fiducial::teach(&image, &model, None, &fiducial::Params::default())
        .unwrap()
        .points;
    let desired = reference.target.expect("the reference saw the target");
    let moved = desired.map(|p| PixelPoint::new(p.u + 2.0, p.v));
    let ways = [
        ("beside", params.clone()),
        ("in the frame", in_frame(params.clone())),
        (
            "waiting when lost",
            Params {
                beside_when_lost: true,
                ..params.clone()
            },
        ),
    ];
    for (way, params) in ways {
        let mut seen = Estimator::new(reference.clone(), params.clone());
        let frames: Vec<usize> = (0..40)
            .filter(|_| !paced(&seen.process(&blank, Some(&desired))))
            .collect();
        assert_eq!(
            frames,
            [0, 1, 3, 7, 15, 25, 35],
            "{way}: the frames detected, target seen"
        );
        let mut estimator = Estimator::new(reference.clone(), params);
        let frames: Vec<usize> = (0..70).filter(|_| !paced(&estimator.process(&blank, None))).collect();
        assert_eq!(
            frames,
            [0, 1, 3, 7, 15, 31, 63],
            "{way}: the frames detected, target unseen"
        );
        // The target's points seen where the last failed frame saw none: detected at
        // once; then held, paced again; moved by 2 px, detected at once.
        assert_eq!(
            detected(&mut estimator, 1, Some(&desired)),
            1,
            "{way}: the target came into view"
        );
        assert_eq!(
            detected(&mut estimator, 8, Some(&desired)),
            3,
            "{way}: held, paced again (0, 1, 3)"
        );
        assert_eq!(
            detected(&mut estimator, 2, Some(&moved)),
            2,
            "{way}: moved 2 px, then its retry"
        );
        // A wait of one frame is running: a view with lines ends it, with R_bar at once.
        let result = estimator.process(&image, Some(&points));
        assert!(
            result.estimate.is_ok(),
            "{way}: the rendered view: {:?}",
            result.estimate.err()
        );
    }
    let no_wait = Params {
        max_retry_wait: 0,
        ..params.clone()
    };
    let mut every = Estimator::new(reference.clone(), no_wait.clone());
    assert_eq!(detected(&mut every, 20, Some(&desired)), 20, "max_retry_wait = 0, seen");
    let mut unseen = Estimator::new(reference.clone(), no_wait.clone());
    assert_eq!(
        detected(&mut unseen, 20, None),
        5,
        "max_retry_wait = 0, unseen: 0, 1, 3, 7, 15"
    );
    let mut every = Estimator::new(
        reference,
        Params {
            max_retry_wait_unseen: 0,
            ..no_wait
        },
    );
    assert_eq!(detected(&mut every, 20, None), 20, "both waits 0, unseen");
}

/// A family the tracker loses while the rest still gives `R_bar` by mode (a) or (b) does
/// not send the frame to a full detection (which a family lost frame after frame would do
/// every frame); the next periodic detection finds it again.
#[test]
fn a_family_lost_by_the_tracker_waits_for_the_periodic_detection() {
    let world = alcove(7);
    let camera = TrueCamera::new(640, 480, [820.0, 2.0, 800.0, 325.0, 236.0]);
    let (reference, model, params) = teach(&world, &camera);
    let every = params.redetect_every;
    let in_plane = reference
        .families
        .iter()
        .position(|f| f.in_plane)
        .expect("an in-plane family");
    let mut estimator = Estimator::new(reference, in_frame(params));
    let frame = |k: u64| {
        let pose = Pose::from_rotation_vector(
            Vec3::new(0.02, -0.03, 0.2 + 0.001 * k as f64),
            Vec3::new(0.02, -0.01, 0.05),
        ) * world.desired_from_world;
        render(&world, &camera, &pose, &RenderParams::default(), k)
    };
    let points = |image: &image::GrayImage| {
        fiducial::teach(image, &model, None, &fiducial::Params::default())
            .unwrap()
            .points
    };
    let first = frame(0);
    let detected = estimator.process(&first, Some(&points(&first)));
    let FamilyStatus::Matched { current } = detected.status[in_plane] else {
        panic!("the in-plane family in the first frame: {:?}", detected.status);
    };
    assert!(!detected.tracked && detected.estimate.is_ok());
    // The next frame with that family's edges painted over: it cannot be tracked.
    let mut hidden = frame(1);
    let gray = image::Luma([hidden.get_pixel(5, 5)[0]]);
    for seg in &detected.families[current].segments {
        let steps = (seg.b.u - seg.a.u).hypot(seg.b.v - seg.a.v).ceil() as usize + 1;
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let (u, v) = (seg.a.u + t * (seg.b.u - seg.a.u), seg.a.v + t * (seg.b.v - seg.a.v));
            for du in -6i64..=6 {
                for dv in -6i64..=6 {
                    let (x, y) = (u.round() as i64 + du, v.round() as i64 + dv);
                    if (0..640).contains(&x) && (0..480).contains(&y) {
                        hidden.put_pixel(x as u32, y as u32, gray);
                    }
                }
            }
        }
    }
    let lost = estimator.process(&hidden, Some(&points(&hidden)));
    assert_eq!(lost.status[in_plane], FamilyStatus::Lost, "{:?}", lost.status);
    let mode = lost.estimate.as_ref().map(|e| e.mode).expect("R_bar from the rest");
    assert!(matches!(mode, Mode::Paper | Mode::Plane), "{mode:?}");
    assert!(lost.tracked, "the frame was sent to a detection");
    // Tracked without it until the periodic detection, which finds it again.
    for k in 2..=every as u64 {
        let image = frame(k);
        let result = estimator.process(&image, Some(&points(&image)));
        assert!(result.estimate.is_ok(), "frame {k}: {:?}", result.estimate);
        if k < every as u64 {
            assert!(
                result.tracked && result.status[in_plane] == FamilyStatus::Lost,
                "frame {k}: {:?}",
                result.status
            );
        } else {
            assert!(!result.tracked, "frame {k}: the periodic detection");
            assert!(
                matches!(result.status[in_plane], FamilyStatus::Matched { .. }),
                "frame {k}: {:?}",
                result.status
            );
        }
    }
}

/// [`Approach`] through the whole chain, with the target painted out of its first frames
/// (a uniform box over the plate): those frames cannot give valid signals, so their
/// vanishing points are not waited for. Each is tracked, launches a detection beside the
/// control path or waits for the next (detections that failed are paced), never one in
/// the frame (the first frame, with nothing to track, would be detected in it if its
/// `R_bar` were needed). From the first frame with the target back,
/// every frame has `R_bar` within 0.1 degree; waiting for detections when lost
/// (`beside_when_lost`), that first frame waits too (the frames before it did not wait,
/// so tracking is not failing), and every frame after it has `R_bar`.
#[test]
fn a_frame_without_the_target_does_not_wait_for_its_vanishing_points() {
    let approach = Approach::new();
    let hidden = 6;
    for beside_when_lost in [false, true] {
        let mut params = PipelineParams::default();
        params.vanishing.beside_when_lost = beside_when_lost;
        let (mut pipeline, _) = Pipeline::teach(&approach.desired, &prior(), None, params).unwrap();
        let first_answered = if beside_when_lost { hidden + 1 } else { hidden };
        let mut worst = 0.0f64;
        for (k, (image, points, theta)) in approach.frames.iter().enumerate() {
            let mut frame = image.clone();
            if k < hidden {
                paint_out(&mut frame, points);
            }
            let out = pipeline.process(&frame);
            assert_eq!(
                out.observation.is_err(),
                k < hidden,
                "frame {k}: the target is painted out of {hidden}"
            );
            let vanishing = out.vanishing.expect("the desired image gave a reference");
            if k < first_answered {
                assert!(
                    vanishing.tracked
                        || matches!(
                            vanishing.estimate,
                            Err(VanishingError::Detecting { .. } | VanishingError::Retrying { .. })
                        ),
                    "frame {k}: detected in the frame ({:?})",
                    vanishing.estimate.map(|e| e.mode)
                );
            } else {
                let estimate = vanishing.estimate.unwrap_or_else(|e| panic!("frame {k}: {e}"));
                worst = worst.max((estimate.rotation.theta_bar - theta).abs().to_degrees());
            }
        }
        println!(
            "target back at frame {hidden} (waiting when lost: {beside_when_lost}): worst theta error {worst:.4} deg"
        );
        assert!(worst <= 0.1, "worst theta error {worst} deg");
    }
}

/// The gray painted over the target by [`paint_out`].
const PAINT_GRAY: u8 = 128;
/// How far around the target's points [`paint_out`] paints, px.
const PAINT_MARGIN_PX: f64 = 30.0;

/// Paint [`PAINT_GRAY`] over the target's four points and [`PAINT_MARGIN_PX`] around them.
fn paint_out(image: &mut image::GrayImage, points: &[avs_core::geometry::PixelPoint; 4]) {
    let span = |coordinate: fn(&avs_core::geometry::PixelPoint) -> f64, size: u32| {
        let (lo, hi) = points
            .iter()
            .map(coordinate)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
        (lo - PAINT_MARGIN_PX).max(0.0) as u32..((hi + PAINT_MARGIN_PX) as u32).min(size)
    };
    for y in span(|p| p.v, image.height()) {
        for x in span(|p| p.u, image.width()) {
            image.put_pixel(x, y, image::Luma([PAINT_GRAY]));
        }
    }
}
