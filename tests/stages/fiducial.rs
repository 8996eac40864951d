//! The target stage against the renderer's ground truth: sub-pixel accuracy over random
//! views, labels, tracking through hard sequences, occlusion.

use avs_core::geometry::{PixelPoint, Pose, Vec3};
use avs_sim::trajectory::viewing_pose;
use avs_sim::world::{Layout, TargetKind, TargetSpec, World, WorldSpec};
use avs_sim::{render, AntiAliasing, RenderParams, TrueCamera};
use avs_vision::fiducial::{
    detect, teach, DiskLayout, DiskPrior, LossReason, MarkerDictionary, MarkerPrior, Params, PointStatus, Polarity,
    TargetModel, TargetPrior, Tracker,
};
use rand::{Rng, SeedableRng};

use crate::common::{RADIUS, SIDE};

fn disk_world(seed: u64, mark: bool, polarity: Polarity) -> World {
    crate::common::disk_world(Layout::Wall, 0.4, 0.4, seed, polarity, mark)
}

/// The design of [`disk_world`]'s target, as the stage is told it.
fn disk_model(mark: bool, polarity: Polarity) -> TargetPrior {
    TargetPrior::Disks(DiskPrior {
        polarity: Some(polarity),
        marked: Some(mark),
        layout: Some(DiskLayout::square(RADIUS / SIDE)),
    })
}

/// True pixels of `O_1..O_4`.
fn truth(camera: &TrueCamera, world: &World, camera_from_world: &Pose) -> Option<[PixelPoint; 4]> {
    let mut out = [PixelPoint::default(); 4];
    for (o, p) in out.iter_mut().zip(&world.target_points_in_world) {
        *o = camera.project(&camera_from_world.transform_point(p))?;
    }
    Some(out)
}

/// A random camera and view: tilt up to 60 degrees, distance 0.4 to 3 times the desired
/// 1 m, any roll, the target off-centre; kept only if the whole plate is in the image and
/// every disk's image radius is at least 5 px.
fn random_view(rng: &mut impl Rng, world: &World) -> (TrueCamera, Pose) {
    loop {
        let f = rng.gen_range(500.0..1100.0);
        let a = [
            f,
            rng.gen_range(-5.0..5.0),
            f * rng.gen_range(0.95..1.05),
            rng.gen_range(300.0..340.0),
            rng.gen_range(220.0..260.0),
        ];
        let camera = TrueCamera::new(640, 480, a);
        let pose = viewing_pose(
            rng.gen_range(0.4..3.0),
            rng.gen_range(0.0..60f64.to_radians()),
            rng.gen_range(0.0..std::f64::consts::TAU),
            rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI),
            (rng.gen_range(-0.08..0.08), rng.gen_range(-0.08..0.08)),
        );
        let plate_in_image = world.target.plate().corners().iter().all(|&(x, y)| {
            camera
                .project(&pose.transform_point(&Vec3::new(x, y, 0.0)))
                .is_some_and(|p| p.u > 2.0 && p.v > 2.0 && p.u < 637.0 && p.v < 477.0)
        });
        let big_enough = world
            .target_points_in_world
            .iter()
            .all(|p| f * RADIUS / pose.transform_point(p)[2] >= 5.0);
        if plate_in_image && big_enough {
            return (camera, pose);
        }
    }
}

/// Per-label distance between found and true points, px.
fn errors(found: &[PixelPoint; 4], expected: &[PixelPoint; 4]) -> [f64; 4] {
    [0, 1, 2, 3].map(|k| (found[k].u - expected[k].u).hypot(found[k].v - expected[k].v))
}

/// [`errors`] under the cyclic relabelling that fits best (a target without a mark has
/// no first point of its own: its labels come from the desired image).
fn cyclic_errors(found: &[PixelPoint; 4], expected: &[PixelPoint; 4]) -> [f64; 4] {
    (0..4)
        .map(|s| errors(&[0, 1, 2, 3].map(|k| found[(k + s) % 4]), expected))
        .min_by(|a, b| a.iter().sum::<f64>().total_cmp(&b.iter().sum::<f64>()))
        .expect("four shifts")
}

struct Accuracy {
    rms: f64,
    worst: f64,
    failures: usize,
}

/// Detect the target in `n` random views of the worlds `world(seed)`; RMS against truth.
fn detection_accuracy(
    n: usize,
    seed: u64,
    render_params: RenderParams,
    world: impl Fn(u64) -> World,
    model: &TargetPrior,
) -> Accuracy {
    found_accuracy(n, seed, render_params, world, model, |found, _| found, errors)
}

/// Find the target with `prior` in `n` random views of `world(seed)`; `check` sees each
/// model found (and may assert on it), `compare` gives the per-point errors.
fn found_accuracy(
    n: usize,
    seed: u64,
    render_params: RenderParams,
    world: impl Fn(u64) -> World,
    model: &TargetPrior,
    check: impl Fn(TargetModel, usize) -> TargetModel,
    compare: fn(&[PixelPoint; 4], &[PixelPoint; 4]) -> [f64; 4],
) -> Accuracy {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let (mut sum2, mut count, mut worst, mut failures) = (0.0, 0, 0.0f64, 0);
    for i in 0..n {
        let world = world(seed + i as u64);
        let (camera, pose) = random_view(&mut rng, &world);
        let image = render(&world, &camera, &pose, &render_params, i as u64);
        let expected = truth(&camera, &world, &pose).unwrap();
        match teach(&image, model, None, &Params::default()) {
            Ok(found) => {
                let found = check(found, i);
                for e in compare(&found.points, &expected) {
                    sum2 += e * e;
                    count += 1;
                    worst = worst.max(e);
                }
            }
            Err(e) => {
                eprintln!("view {i}: {e}");
                if let Some(dir) = std::env::var_os("AVS_DEBUG_SAVE") {
                    image
                        .save(std::path::Path::new(&dir).join(format!("view_{seed}_{i}.png")))
                        .unwrap();
                }
                failures += 1;
            }
        }
    }
    Accuracy {
        rms: (sum2 / count.max(1) as f64).sqrt(),
        worst,
        failures,
    }
}

fn disk_accuracy(n: usize, seed: u64, render_params: RenderParams) -> Accuracy {
    let world = |s| disk_world(s, true, Polarity::Dark);
    detection_accuracy(n, seed, render_params, world, &disk_model(true, Polarity::Dark))
}

#[test]
fn disk_detection_is_sub_pixel_accurate_noise_free() {
    let acc = disk_accuracy(200, 1000, RenderParams::default());
    eprintln!(
        "noise-free: RMS {:.4} px, worst {:.4} px, {} failures of 200",
        acc.rms, acc.worst, acc.failures
    );
    assert_eq!(acc.failures, 0);
    assert!(acc.rms <= 0.03, "RMS {} px", acc.rms);
}

#[test]
fn disk_detection_is_sub_pixel_accurate_with_noise_and_blur() {
    let params = RenderParams {
        noise_sigma: 2.0,
        blur_sigma_px: 0.8,
        ..RenderParams::default()
    };
    let acc = disk_accuracy(200, 2000, params);
    eprintln!(
        "noise 2, blur 0.8: RMS {:.4} px, worst {:.4} px, {} failures of 200",
        acc.rms, acc.worst, acc.failures
    );
    assert_eq!(acc.failures, 0);
    assert!(acc.rms <= 0.05, "RMS {} px", acc.rms);
}

#[test]
fn ellipse_centre_correction_removes_the_perspective_bias() {
    // Views close and steep, where the ellipse centre is farthest from the projected centre.
    let mut rng = rand_pcg::Pcg64::seed_from_u64(77);
    let model = disk_model(true, Polarity::Dark);
    let raw = Params {
        center_correction_iterations: 0,
        ..Params::default()
    };
    let (mut corrected2, mut raw2, mut n) = (0.0, 0.0, 0);
    for i in 0..40 {
        let world = disk_world(500 + i, true, Polarity::Dark);
        let (camera, pose) = loop {
            let (c, p) = random_view(&mut rng, &world);
            let depth = p.transform_point(&Vec3::zeros())[2];
            if depth < 0.9 && p.rotation[(2, 2)].acos() > 35f64.to_radians() {
                break (c, p);
            }
        };
        let image = render(&world, &camera, &pose, &RenderParams::default(), 0);
        let expected = truth(&camera, &world, &pose).unwrap();
        let a = teach(&image, &model, None, &Params::default()).unwrap();
        let b = teach(&image, &model, None, &raw).unwrap();
        corrected2 += errors(&a.points, &expected).iter().map(|e| e * e).sum::<f64>();
        raw2 += errors(&b.points, &expected).iter().map(|e| e * e).sum::<f64>();
        n += 4;
    }
    let (c, r) = ((corrected2 / n as f64).sqrt(), (raw2 / n as f64).sqrt());
    eprintln!("close steep views: RMS {c:.4} px corrected, {r:.4} px at the ellipse centres");
    assert!(c <= 0.03, "{c}");
    assert!(r > 3.0 * c, "the correction must matter here: {r} vs {c}");
}

#[test]
fn symmetric_target_takes_the_labels_of_least_rotation_from_the_desired_image() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(31);
    let model = disk_model(false, Polarity::Light);
    for i in 0..40 {
        let world = disk_world(900 + i, false, Polarity::Light);
        let camera = TrueCamera::new(640, 480, [820.0, 0.0, 800.0, 322.0, 236.0]);
        let desired = world.desired_from_world;
        let reference_image = render(&world, &camera, &desired, &RenderParams::default(), 0);
        let taught = teach(&reference_image, &model, None, &Params::default()).unwrap();
        let reference = taught.points;
        // Canonical labels in the desired image: the true ones (the desired view is upright).
        let desired_truth = truth(&camera, &world, &desired).unwrap();
        assert!(errors(&reference, &desired_truth).iter().all(|e| *e < 0.1));
        let pose = viewing_pose(
            rng.gen_range(0.6..2.0),
            rng.gen_range(0.0..35f64.to_radians()),
            rng.gen_range(0.0..std::f64::consts::TAU),
            rng.gen_range(-38f64.to_radians()..38f64.to_radians()),
            (rng.gen_range(-0.05..0.05), rng.gen_range(-0.05..0.05)),
        );
        let image = render(&world, &camera, &pose, &RenderParams::default(), 1);
        let found = detect(&image, &taught, &Params::default(), None).unwrap();
        let expected = truth(&camera, &world, &pose).unwrap();
        for (k, e) in errors(&found.points, &expected).iter().enumerate() {
            assert!(*e < 0.1, "view {i}, O_{}: {e} px (label swapped?)", k + 1);
        }
    }
}

/// A rendered sequence: per frame, the image and the true points.
struct Frame {
    image: image::GrayImage,
    truth: [PixelPoint; 4],
}

/// Noise and blur of the tracking sequences.
const TRACKING_RENDER: RenderParams = RenderParams {
    samples_per_pixel: 16,
    noise_sigma: 1.5,
    shot_noise: 0.0,
    blur_sigma_px: 0.6,
    gain: 1.0,
    offset: 0.0,
    vignetting: 0.0,
    uneven_light: 0.0,
    seed: 0,
    anti_aliasing: AntiAliasing::Samples,
};

/// Frames `0..=last` rendered at `pose_at(i)` with [`TRACKING_RENDER`], with their truth.
fn sequence(world: &World, camera: &TrueCamera, last: u64, pose_at: impl Fn(u64) -> Pose) -> Vec<Frame> {
    (0..=last)
        .map(|i| {
            let pose = pose_at(i);
            Frame {
                image: render(world, camera, &pose, &TRACKING_RENDER, i),
                truth: truth(camera, world, &pose).unwrap(),
            }
        })
        .collect()
}

fn track_camera() -> TrueCamera {
    TrueCamera::new(640, 480, [760.0, 3.0, 745.0, 330.0, 228.0])
}

/// The target taught from the desired image (canonical labels from the desired view).
fn reference(world: &World, camera: &TrueCamera, model: &TargetPrior) -> TargetModel {
    let image = render(world, camera, &world.desired_from_world, &RenderParams::default(), 0);
    teach(&image, model, None, &Params::default()).unwrap()
}

/// Track a sequence; return per frame the statuses and the errors per label.
fn track(frames: &[Frame], model: TargetModel) -> Vec<([PointStatus; 4], [f64; 4])> {
    let mut tracker = Tracker::new(model, Params::default());
    frames
        .iter()
        .map(|f| {
            let obs = tracker.process(&f.image).expect("an observation every frame");
            (
                obs.points.map(|p| p.status),
                errors(&obs.points.map(|p| p.pixel), &f.truth),
            )
        })
        .collect()
}

/// Every frame: all four measured, each within `tolerance` px of its own true point
/// (a swapped label would be tens of pixels off).
fn assert_tracked(name: &str, result: &[([PointStatus; 4], [f64; 4])], tolerance: f64) {
    let mut worst = 0.0f64;
    for (i, (status, err)) in result.iter().enumerate() {
        assert!(
            status.iter().all(|s| *s == PointStatus::Measured),
            "{name}: frame {i} lost a point: {status:?}"
        );
        for (k, e) in err.iter().enumerate() {
            assert!(*e < tolerance, "{name}: frame {i}, O_{} off by {e} px", k + 1);
            worst = worst.max(*e);
        }
    }
    eprintln!("{name}: {} frames, worst error {worst:.3} px", result.len());
}

fn symmetric_world(seed: u64) -> (World, TargetPrior) {
    (
        disk_world(seed, false, Polarity::Dark),
        disk_model(false, Polarity::Dark),
    )
}

#[test]
fn tracks_a_full_turn_about_the_optical_axis_without_swapping_labels() {
    let (world, model) = symmetric_world(41);
    let camera = track_camera();
    // 4 degrees per frame: a full turn in 90 frames, tilted 25 degrees.
    let frames = sequence(&world, &camera, 90, |i| {
        viewing_pose(
            1.1,
            25f64.to_radians(),
            0.7,
            (4.0 * i as f64).to_radians(),
            (0.02, -0.01),
        )
    });
    let result = track(&frames, reference(&world, &camera, &model));
    assert_tracked("full turn", &result, 0.15);
}

#[test]
fn tracks_a_threefold_change_of_scale() {
    let (world, model) = symmetric_world(42);
    let camera = track_camera();
    // From 1.8 m to 0.6 m and back out to 1.2 m, while turning a little.
    let frames = sequence(&world, &camera, 120, |i| {
        let t = i as f64 / 120.0;
        let d = if t < 0.75 {
            1.8 - 1.2 * t / 0.75
        } else {
            0.6 + 0.6 * (t - 0.75) / 0.25
        };
        viewing_pose(d, 20f64.to_radians(), 2.0, 0.3 * t, (0.0, 0.0))
    });
    let result = track(&frames, reference(&world, &camera, &model));
    assert_tracked("threefold scale", &result, 0.15);
}

#[test]
fn tracks_through_motion_blur() {
    use avs_sim::render_motion_blurred;
    let (world, model) = symmetric_world(43);
    let camera = track_camera();
    let params = RenderParams {
        noise_sigma: 1.5,
        ..RenderParams::default()
    };
    // The target sweeps sideways and back from rest, up to about 12 px per frame; the shutter is
    // open the whole frame, so the disks smear by as much. Truth at mid-exposure.
    let pose_at = |t: f64| {
        let s = 0.5 * (1.0 - (t * std::f64::consts::TAU / 30.0).cos());
        viewing_pose(1.0, 15f64.to_radians(), 0.3, 0.1 * s, (0.15 * s - 0.05, 0.03 * s))
    };
    let frames: Vec<Frame> = (0..60)
        .map(|i| {
            let path: Vec<Pose> = (0..8)
                .map(|j| pose_at(i as f64 + (j as f64 + 0.5) / 8.0 - 0.5))
                .collect();
            Frame {
                image: render_motion_blurred(&world, &camera, &path, &params, i),
                truth: truth(&camera, &world, &pose_at(i as f64)).unwrap(),
            }
        })
        .collect();
    let result = track(&frames, reference(&world, &camera, &model));
    // A smeared disk's centroid is the mean of its positions, not the mid-exposure one
    // (0.1 px here at the turning points), and its smeared conic misleads the perspective
    // correction (up to 0.7 px at full speed): labels and track are what this asserts.
    assert_tracked("motion blur", &result, 1.0);
}

#[test]
fn tracks_through_a_lighting_ramp() {
    let (world, model) = symmetric_world(44);
    let camera = track_camera();
    // The light falls to a quarter and comes back, uneven over the scene, with vignetting.
    let frames: Vec<Frame> = (0..=80)
        .map(|i| {
            let t = i as f64 / 80.0;
            let gain = 1.1 - 0.85 * (std::f64::consts::PI * t).sin();
            let params = RenderParams {
                gain,
                uneven_light: 0.6,
                vignetting: 0.3,
                seed: 5,
                ..TRACKING_RENDER
            };
            let pose = viewing_pose(1.2, 30f64.to_radians(), 1.0, 0.5 * t, (0.03 * t, 0.0));
            Frame {
                image: render(&world, &camera, &pose, &params, i),
                truth: truth(&camera, &world, &pose).unwrap(),
            }
        })
        .collect();
    let result = track(&frames, reference(&world, &camera, &model));
    assert_tracked("lighting ramp", &result, 0.2);
}

#[test]
fn an_occluded_point_is_lost_for_exactly_those_frames_then_reacquired() {
    let (world, model) = symmetric_world(45);
    let camera = track_camera();
    let params = TRACKING_RENDER;
    let occluded = 15..25;
    let frames: Vec<Frame> = (0..45)
        .map(|i| {
            let t = i as f64 / 45.0;
            let pose = viewing_pose(1.1, 20f64.to_radians(), 0.5, 0.4 * t, (0.02 * t, 0.01 * t));
            let mut w = world.clone();
            if occluded.contains(&i) {
                // A gray card 3 cm in front of O_3, hiding it and its surroundings.
                let o3 = world.target_points_in_world[2];
                w.add_occluder(o3[0] + 0.004 * (i % 3) as f64, o3[1], 0.035, 0.03, 0.35);
            }
            Frame {
                image: render(&w, &camera, &pose, &params, i as u64),
                truth: truth(&camera, &world, &pose).unwrap(),
            }
        })
        .collect();
    let result = track(&frames, reference(&world, &camera, &model));
    let mut lost_frames = Vec::new();
    for (i, (status, err)) in result.iter().enumerate() {
        for k in [0, 1, 3] {
            assert_eq!(
                status[k],
                PointStatus::Measured,
                "frame {i}: O_{} must stay tracked",
                k + 1
            );
            assert!(err[k] < 0.15, "frame {i}: O_{} off by {} px", k + 1, err[k]);
        }
        match status[2] {
            PointStatus::Measured => assert!(err[2] < 0.15, "frame {i}: O_3 off by {} px", err[2]),
            PointStatus::Lost(reason) => {
                assert_ne!(reason, LossReason::OutOfImage);
                lost_frames.push(i);
            }
        }
    }
    eprintln!("occluded frames {occluded:?}, O_3 reported lost in {lost_frames:?}");
    // Lost during exactly the occluded frames, within one frame at each end.
    for i in occluded.start + 1..occluded.end - 1 {
        assert!(
            lost_frames.contains(&i),
            "frame {i} is occluded but O_3 not reported lost"
        );
    }
    assert!(lost_frames
        .iter()
        .all(|&i| i + 1 >= occluded.start && i <= occluded.end));
}

/// While a point is hidden and the camera holds, the tracker's searches for the whole
/// target (each a detection from scratch) come ever further apart: 5 frames after the
/// first, then waits of 10, 20 and 40 frames (up to 80) while they fail and the tracked
/// points hold within a pixel; once the camera moves (1 mm a frame, several pixels) they
/// come every 5 frames again. The hidden point stays lost and the others measured
/// throughout.
#[test]
fn searches_for_a_hidden_point_are_paced_while_the_view_holds() {
    let (world, model) = symmetric_world(45);
    let camera = track_camera();
    let (visible, held, moving) = (8usize, 100usize, 30usize);
    let pose_at = |i: usize| {
        let shift = 0.001 * i.saturating_sub(visible + held) as f64;
        viewing_pose(1.1, 20f64.to_radians(), 0.5, 0.1, (0.01 + shift, 0.005))
    };
    let mut hidden = world.clone();
    let o3 = world.target_points_in_world[2];
    hidden.add_occluder(o3[0], o3[1], 0.035, 0.03, 0.35);
    let mut tracker = Tracker::new(reference(&world, &camera, &model), Params::default());
    let mut searched = Vec::new();
    for i in 0..visible + held + moving {
        let scene = if i < visible { &world } else { &hidden };
        let image = render(scene, &camera, &pose_at(i), &TRACKING_RENDER, i as u64);
        let before = tracker.detections();
        let observation = tracker.process(&image).expect("an observation every frame");
        if tracker.detections() > before {
            searched.push(i);
        }
        let statuses = observation.points.map(|p| p.status);
        if i > visible {
            assert!(matches!(statuses[2], PointStatus::Lost(_)), "frame {i}: O_3 is hidden");
            for k in [0, 1, 3] {
                assert_eq!(statuses[k], PointStatus::Measured, "frame {i}: O_{}", k + 1);
            }
        }
    }
    eprintln!("detections from scratch at frames {searched:?}");
    assert_eq!(searched[0], 0, "the first frame is detected");
    let gaps: Vec<usize> = searched.windows(2).map(|w| w[1] - w[0]).collect();
    // While held: the first search about 5 frames after the loss, then 5, 10, 20, 40.
    let held_searches: Vec<usize> = searched[1..].iter().copied().filter(|&i| i < visible + held).collect();
    assert_eq!(held_searches.len(), 5, "searches while held: {held_searches:?}");
    assert!(
        (visible + 4..=visible + 6).contains(&held_searches[0]),
        "{held_searches:?}"
    );
    assert_eq!(&gaps[1..5], &[5, 10, 20, 40], "gaps while held: {gaps:?}");
    // Moving: every 5 frames again.
    let moving_searches: Vec<usize> = searched.iter().copied().filter(|&i| i >= visible + held).collect();
    assert!(moving_searches.len() >= 5, "searches while moving: {moving_searches:?}");
    assert!(
        moving_searches.windows(2).all(|w| w[1] - w[0] == 5),
        "searches while moving: {moving_searches:?}"
    );
}

fn marker_world(seed: u64) -> World {
    marker_world_of(seed, MarkerDictionary::AprilTag36h11, 17)
}

fn marker_world_of(seed: u64, dictionary: MarkerDictionary, id: u32) -> World {
    marker_world_with(seed, dictionary, id, Polarity::Dark)
}

/// A marker on a wall; `Polarity::Light` is a light marker on a dark plate (every cell
/// inverted).
fn marker_world_with(seed: u64, dictionary: MarkerDictionary, id: u32, polarity: Polarity) -> World {
    let bits = avs_vision::bridge::aruco::marker_bits(dictionary, id).unwrap();
    World::build(
        &WorldSpec {
            layout: Layout::Wall,
            clutter: 0.4,
            variation: 0.4,
            seed,
            desired_distance: 1.0,
            desired_rotation: Vec3::zeros(),
        },
        TargetSpec::square(SIDE, TargetKind::Marker { bits }),
        polarity,
    )
}

const MARKER: TargetPrior = TargetPrior::Marker(MarkerPrior {
    dictionary: Some(MarkerDictionary::AprilTag36h11),
    id: Some(17),
});

#[test]
fn marker_corners_from_edge_lines_are_sub_pixel_accurate() {
    for (name, params, tolerance) in [
        ("noise-free", RenderParams::default(), 0.03),
        (
            "noise 2, blur 0.8",
            RenderParams {
                noise_sigma: 2.0,
                blur_sigma_px: 0.8,
                ..RenderParams::default()
            },
            0.05,
        ),
    ] {
        let acc = detection_accuracy(200, 3000, params, marker_world, &MARKER);
        eprintln!(
            "marker, {name}: RMS {:.4} px, worst {:.4} px, {} failures of 200",
            acc.rms, acc.worst, acc.failures
        );
        assert_eq!(acc.failures, 0, "{name}");
        assert!(acc.rms <= tolerance, "{name}: RMS {} px", acc.rms);
    }
}

#[test]
fn light_markers_on_dark_plates_are_found_and_measured() {
    // Every cell inverted: OpenCV decodes it only when asked to, the border's edge falls
    // outward instead of rising, and read cell by cell every bit is the other way. With
    // the dictionary named, and with a marker of any dictionary (every one scanned).
    let world = |s| marker_world_with(s, MarkerDictionary::AprilTag36h11, 17, Polarity::Light);
    let noisy = RenderParams {
        noise_sigma: 2.0,
        blur_sigma_px: 0.8,
        ..RenderParams::default()
    };
    let any_marker = TargetPrior::Marker(MarkerPrior::default());
    for (name, prior) in [("named", &MARKER), ("any dictionary", &any_marker)] {
        let acc = detection_accuracy(40, 5100, noisy, world, prior);
        eprintln!(
            "light marker, {name}: RMS {:.4} px, worst {:.4} px, {} failures of 40",
            acc.rms, acc.worst, acc.failures
        );
        assert_eq!(acc.failures, 0, "{name}");
        assert!(acc.rms <= 0.05, "{name}: RMS {} px", acc.rms);
    }
}

#[test]
fn tracks_a_marker_through_a_turn_and_an_approach() {
    let world = marker_world(46);
    let camera = track_camera();
    let frames = sequence(&world, &camera, 90, |i| {
        let t = i as f64 / 90.0;
        viewing_pose(
            1.6 - 0.9 * t,
            30f64.to_radians(),
            1.2,
            4.0 * (i as f64).to_radians(),
            (0.0, 0.0),
        )
    });
    let result = track(&frames, reference(&world, &camera, &MARKER));
    assert_tracked("marker turn and approach", &result, 0.15);
}

#[test]
fn bad_frames_give_typed_errors_or_statuses_never_a_panic() {
    use avs_vision::fiducial::TargetError;
    let model = disk_model(true, Polarity::Dark);
    let tiny = image::GrayImage::new(8, 8);
    assert!(matches!(
        teach(&tiny, &model, None, &Params::default()),
        Err(TargetError::BadImage { .. })
    ));
    let disk_world = disk_world(48, true, Polarity::Dark);
    let mut tracker = Tracker::new(reference(&disk_world, &track_camera(), &model), Params::default());
    assert!(matches!(tracker.process(&tiny), Err(TargetError::BadImage { .. })));
    // Uniform, pure noise, saturated: no target.
    let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
    let noise = image::GrayImage::from_fn(640, 480, |_, _| image::Luma([rng.gen::<u8>()]));
    for img in [
        image::GrayImage::new(640, 480),
        image::GrayImage::from_pixel(640, 480, image::Luma([255])),
        noise,
    ] {
        assert!(matches!(tracker.process(&img), Err(TargetError::NotFound { .. })));
        assert!(matches!(
            teach(&img, &MARKER, None, &Params::default()),
            Err(TargetError::MarkerNotFound { .. })
        ));
        assert!(matches!(
            teach(&img, &TargetPrior::Auto, None, &Params::default()),
            Err(TargetError::NothingFound(_))
        ));
    }
    // A tracked target that leaves the image: its points are reported out of the image.
    let (world, model) = symmetric_world(47);
    let camera = track_camera();
    let mut tracker = Tracker::new(reference(&world, &camera, &model), Params::default());
    let mut left = false;
    for i in 0..40 {
        let pose = viewing_pose(1.0, 0.0, 0.0, 0.0, (0.012 * i as f64, 0.0));
        let image = render(&world, &camera, &pose, &RenderParams::default(), i);
        match tracker.process(&image) {
            Ok(obs) => {
                let expected = truth(&camera, &world, &pose).unwrap();
                for (k, p) in obs.points.iter().enumerate() {
                    if p.status == PointStatus::Measured {
                        assert!(errors(&obs.points.map(|p| p.pixel), &expected)[k] < 0.15);
                    } else {
                        left |= p.status == PointStatus::Lost(LossReason::OutOfImage);
                    }
                }
            }
            Err(e) => assert!(matches!(e, TargetError::NotFound { .. }), "{e}"),
        }
    }
    assert!(left, "a point leaving the image is reported as out of the image");
}

/// Noise, blur, gain, vignetting and uneven light: the renderer's sensor model.
const SENSOR: RenderParams = RenderParams {
    samples_per_pixel: 16,
    noise_sigma: 2.0,
    shot_noise: 0.05,
    blur_sigma_px: 0.8,
    gain: 0.8,
    offset: 5.0,
    vignetting: 0.3,
    uneven_light: 0.3,
    seed: 0,
    anti_aliasing: AntiAliasing::Samples,
};

#[test]
fn with_no_prior_the_printed_target_is_found_and_labelled_by_its_mark() {
    // The design `avs target` prints: dark dots, radius a tenth of the side, the mark;
    // this world also has a larger centre disk and clutter around the plate.
    let world = |s| disk_world(s, true, Polarity::Dark);
    let check = |found: TargetModel, i| {
        assert_eq!(found.describe(), "4 dark dots (marked)", "view {i}");
        found
    };
    let acc = found_accuracy(60, 7000, SENSOR, world, &TargetPrior::Auto, check, errors);
    eprintln!(
        "printed target, no prior, sensor model: RMS {:.4} px, worst {:.4} px, {} failures of 60",
        acc.rms, acc.worst, acc.failures
    );
    assert_eq!(acc.failures, 0);
    assert!(acc.rms <= 0.05, "RMS {} px", acc.rms);
}

#[test]
fn with_no_prior_unmarked_dots_of_either_polarity_are_found_beside_a_larger_centre_disk() {
    for polarity in [Polarity::Light, Polarity::Dark] {
        let world = move |s| disk_world(s, false, polarity);
        let check = move |found: TargetModel, i| {
            let want = format!("4 {} dots", avs_vision::fiducial::polarity_name(polarity));
            assert_eq!(found.describe(), want, "view {i}");
            found
        };
        let acc = found_accuracy(
            40,
            7100,
            RenderParams::default(),
            world,
            &TargetPrior::Auto,
            check,
            cyclic_errors,
        );
        eprintln!(
            "unmarked {polarity:?} dots, no prior: RMS {:.4} px, worst {:.4} px, {} failures of 40",
            acc.rms, acc.worst, acc.failures
        );
        assert_eq!(acc.failures, 0, "{polarity:?}");
        assert!(acc.rms <= 0.03, "{polarity:?}: RMS {} px", acc.rms);
    }
}

#[test]
fn with_no_prior_markers_of_any_dictionary_and_id_are_found() {
    for (dictionary, id) in [
        (MarkerDictionary::Aruco4x4_50, 3),
        (MarkerDictionary::Aruco6x6_250, 201),
        (MarkerDictionary::ArucoOriginal, 12),
        (MarkerDictionary::AprilTag25h9, 30),
        (MarkerDictionary::AprilTag36h11, 400),
    ] {
        let world = move |s| marker_world_of(s, dictionary, id);
        let check = move |found: TargetModel, i| {
            assert_eq!(found.describe(), format!("marker {dictionary} id {id}"), "view {i}");
            found
        };
        let acc = found_accuracy(
            12,
            7200,
            RenderParams::default(),
            world,
            &TargetPrior::Auto,
            check,
            errors,
        );
        eprintln!(
            "{dictionary} id {id}, no prior: RMS {:.4} px, worst {:.4} px, {} failures of 12",
            acc.rms, acc.worst, acc.failures
        );
        assert_eq!(acc.failures, 0, "{dictionary}");
        assert!(acc.rms <= 0.05, "{dictionary}: RMS {} px", acc.rms);
    }
}

/// A plain gray page with anti-aliased dots of `radius` px at `centers` (16 x 16 samples
/// a pixel), dark on light.
fn dots_page(width: u32, height: u32, centers: &[(f64, f64)], radius: f64) -> image::GrayImage {
    image::GrayImage::from_fn(width, height, |x, y| {
        let mut ink = 0.0f64;
        for sy in 0..16 {
            for sx in 0..16 {
                let (u, v) = (
                    x as f64 - 0.5 + (sx as f64 + 0.5) / 16.0,
                    y as f64 - 0.5 + (sy as f64 + 0.5) / 16.0,
                );
                if centers.iter().any(|c| (u - c.0).hypot(v - c.1) <= radius) {
                    ink += 1.0 / 256.0;
                }
            }
        }
        image::Luma([(210.0 - 170.0 * ink).round() as u8])
    })
}

#[test]
fn two_equal_targets_are_ambiguous_until_points_choose_one() {
    use avs_vision::fiducial::TargetError;
    let left = [(60.0, 80.0), (180.0, 80.0), (180.0, 200.0), (60.0, 200.0)];
    let right = [(400.0, 60.0), (560.0, 100.0), (540.0, 260.0), (380.0, 220.0)];
    let all: Vec<(f64, f64)> = left.iter().chain(&right).copied().collect();
    let page = dots_page(640, 320, &all, 14.0);
    match teach(&page, &TargetPrior::Auto, None, &Params::default()) {
        Err(TargetError::Ambiguous(list)) => {
            // On one plain page, any four equal dots with no other inside are a target
            // (the two quadrilaterals and those bridging them): several are listed, each
            // four of the eight dots.
            assert!(list.len() >= 2, "{list:?}");
            let dots: Vec<PixelPoint> = all.iter().map(|&(u, v)| PixelPoint::new(u, v)).collect();
            for c in &list {
                assert!(
                    c.points.iter().all(|p| dots.iter().any(|d| d.distance(p) < 0.2)),
                    "{c:?}"
                );
            }
            let message = TargetError::Ambiguous(list).to_string();
            assert!(
                message.contains("candidates fit equally well: 4 dark dots at (") && !message.contains('\n'),
                "{message}"
            );
        }
        other => panic!("expected ambiguity, got {other:?}"),
    }
    // Rough clicks (8 px off) pick the right-hand quadrilateral, labelled in their order.
    let rough = [right[2], right[3], right[0], right[1]].map(|(u, v)| PixelPoint::new(u + 6.0, v - 5.0));
    let found = teach(&page, &TargetPrior::Auto, Some(&rough), &Params::default()).unwrap();
    let want = [right[2], right[3], right[0], right[1]].map(|(u, v)| PixelPoint::new(u, v));
    for (k, e) in errors(&found.points, &want).iter().enumerate() {
        assert!(*e < 0.1, "O_{}: {e} px", k + 1);
    }
    // The same dots in a crossing order (O_1, O_3, O_2, O_4) are refused, not folded.
    let crossing = [right[0], right[2], right[1], right[3]].map(|(u, v)| PixelPoint::new(u, v));
    assert!(matches!(
        teach(&page, &TargetPrior::Auto, Some(&crossing), &Params::default()),
        Err(TargetError::BadPoints(_))
    ));
    // Counter-clockwise points are taken clockwise, keeping O_1.
    let ccw = [right[0], right[3], right[2], right[1]].map(|(u, v)| PixelPoint::new(u, v));
    let found = teach(&page, &TargetPrior::Auto, Some(&ccw), &Params::default()).unwrap();
    let want = right.map(|(u, v)| PixelPoint::new(u, v));
    assert!(
        errors(&found.points, &want).iter().all(|e| *e < 0.1),
        "{:?}",
        found.points
    );
    // Points far from any dot pick nothing.
    let nowhere = [(300.0, 20.0), (320.0, 20.0), (320.0, 40.0), (300.0, 40.0)].map(|(u, v)| PixelPoint::new(u, v));
    assert!(matches!(
        teach(&page, &TargetPrior::Auto, Some(&nowhere), &Params::default()),
        Err(TargetError::BadPoints(_))
    ));
    // One target alone is not ambiguous; a smaller set of dots beside it does not compete.
    let single = dots_page(640, 320, &left, 14.0);
    assert!(teach(&single, &TargetPrior::Auto, None, &Params::default()).is_ok());
    let (big, small) = (dots_page(640, 320, &left, 14.0), dots_page(640, 320, &right, 6.0));
    let page = image::GrayImage::from_fn(640, 320, |x, y| {
        image::Luma([big.get_pixel(x, y)[0].min(small.get_pixel(x, y)[0])])
    });
    let found = teach(&page, &TargetPrior::Auto, None, &Params::default()).unwrap();
    let want = left.map(|(u, v)| PixelPoint::new(u, v));
    assert!(
        cyclic_errors(&found.points, &want).iter().all(|e| *e < 0.1),
        "{:?}",
        found.points
    );
}
