//! Renderer against exact geometry: disk images, marker corners, anti-aliased edges,
//! determinism, and nothing drawn from behind the camera.

use avs_core::geometry::{conic, so3, Mat3, Pose, Vec3};
use avs_sim::trajectory::viewing_pose;
use avs_sim::world::{Layout, MarkerBits, Polarity, TargetKind, TargetSpec, World, WorldSpec};
use avs_sim::{render, render_motion_blurred, AntiAliasing, RenderParams, TrueCamera};
use image::GrayImage;
use rand::{Rng, SeedableRng};

/// Plate and ink gray levels as rendered: albedo `0.9` and `0.08` (as `f32`: 229.49999 and
/// 20.39999 gray levels), rounded to 8 bits.
const PLATE: f64 = 229.0;
const INK: f64 = 20.0;

fn plate_world(kind: TargetKind) -> World {
    World::build(
        &WorldSpec {
            layout: Layout::Plate,
            clutter: 0.0,
            variation: 0.0,
            seed: 3,
            desired_distance: 1.0,
            desired_rotation: Vec3::zeros(),
        },
        TargetSpec::square(0.2, kind),
        Polarity::Dark,
    )
}

fn disks(radius: f64) -> TargetKind {
    TargetKind::Disks {
        radius,
        polarity: Polarity::Dark,
        mark: false,
        center_disk: false,
    }
}

/// `spp` samples on every edge pixel.
fn exact(spp: u32) -> RenderParams {
    RenderParams {
        samples_per_pixel: spp,
        anti_aliasing: AntiAliasing::Samples,
        ..RenderParams::default()
    }
}

/// Exact-area anti-aliasing, at the default samples for the blocks it leaves to them.
fn exact_areas() -> RenderParams {
    RenderParams {
        anti_aliasing: AntiAliasing::ExactArea,
        ..RenderParams::default()
    }
}

/// 0.3 m in front of the plate, turned half a turn: only sky in view.
fn facing_away_from_the_plate() -> Pose {
    Pose::new(
        so3::exp(&Vec3::new(0.0, std::f64::consts::PI, 0.0)),
        Vec3::new(0.0, 0.0, -0.3),
    )
    .inverse()
}

/// Pixel-from-plate homography `A [r1 r2 t]` of the target plane `z = 0`.
fn image_from_plate(camera: &TrueCamera, camera_from_world: &Pose) -> Mat3 {
    let r = camera_from_world.rotation;
    let m = Mat3::from_columns(&[
        r.column(0).into_owned(),
        r.column(1).into_owned(),
        camera_from_world.translation,
    ]);
    camera.true_intrinsics().matrix() * m
}

/// Coverage-weighted moments `[sum w, sum w u, sum w v, sum w u^2, sum w v^2, sum w u v]` of
/// dark ink over the pixels whose centres map (through `image_from_plate^-1`) into the
/// plate-space window `keep(x, y)`: the window stays on the plate, away from its edge.
fn ink_moments(img: &GrayImage, image_from_plate: &Mat3, keep: impl Fn(f64, f64) -> bool) -> [f64; 6] {
    let plate_from_image = image_from_plate.try_inverse().unwrap();
    let mut m = [0.0; 6];
    for (u, v, px) in img.enumerate_pixels() {
        let q = plate_from_image * Vec3::new(u as f64, v as f64, 1.0);
        if q[2].abs() < 1e-12 || !keep(q[0] / q[2], q[1] / q[2]) {
            continue;
        }
        let w = (PLATE - px[0] as f64) / (PLATE - INK);
        let (x, y) = (u as f64, v as f64);
        for (k, t) in [1.0, x, y, x * x, y * y, x * y].iter().enumerate() {
            m[k] += w * t;
        }
    }
    m
}

#[test]
fn disk_centroids_match_the_exact_ellipse_centres() {
    let camera = TrueCamera::new(640, 480, [700.0, 3.0, 690.0, 322.0, 236.0]);
    let world = plate_world(disks(0.02));
    let mut rng = rand_pcg::Pcg64::seed_from_u64(20);
    let (mut worst, mut largest_shift, mut checked) = ([0.0f64; 2], 0.0f64, 0);
    for _ in 0..12 {
        let pose = viewing_pose(
            rng.gen_range(0.5..1.6),
            rng.gen_range(0.0..60f64.to_radians()),
            rng.gen_range(0.0..std::f64::consts::TAU),
            rng.gen_range(-3.1..3.1),
            (rng.gen_range(-0.05..0.05), rng.gen_range(-0.05..0.05)),
        );
        // 256 samples per edge pixel, and exact areas.
        for (way, params) in [exact(256), exact_areas()].iter().enumerate() {
            let img = render(&world, &camera, &pose, params, 0);
            if params.anti_aliasing == AntiAliasing::ExactArea {
                let sampled = render(&world, &camera, &pose, &exact(16), 0);
                assert_ne!(img, sampled, "exact areas shaded nothing");
            }
            let h = image_from_plate(&camera, &pose);
            for i in 0..4 {
                let o = world.target.point(i);
                let e = conic::ellipse_center(&h, (o[0], o[1]), 0.02).unwrap();
                let (du, dv) = conic::ellipse_center_shift(&h, (o[0], o[1]), 0.02).unwrap();
                largest_shift = largest_shift.max(du.hypot(dv));
                // A plate-space window around the disk (radius 0.02 m, margin to the plate edge 0.03 m).
                let m = ink_moments(&img, &h, |x, y| (x - o[0]).hypot(y - o[1]) < 0.027);
                let (cu, cv) = (m[1] / m[0], m[2] / m[0]);
                let err = (cu - e.u).hypot(cv - e.v);
                worst[way] = worst[way].max(err);
                checked += 1;
                assert!(
                    err < 0.02,
                    "{:?} disk {i}: centroid ({cu:.4}, {cv:.4}) vs ellipse centre ({:.4}, {:.4}): {err:.4} px",
                    params.anti_aliasing,
                    e.u,
                    e.v
                );
            }
        }
    }
    eprintln!(
        "{} disks: worst centroid error {:.4} px (256 samples), {:.4} px (exact areas); largest perspective shift {largest_shift:.4} px",
        checked / 2,
        worst[0],
        worst[1]
    );
    assert!(
        largest_shift > 0.02,
        "the poses must include tilts where the ellipse bias matters"
    );
}

/// Exact area, centroid and second central moments of a simple polygon (Green's theorem).
fn polygon_moments(p: &[(f64, f64)]) -> [f64; 6] {
    let (mut a, mut cx, mut cy, mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for i in 0..p.len() {
        let (x0, y0) = p[i];
        let (x1, y1) = p[(i + 1) % p.len()];
        let c = x0 * y1 - x1 * y0;
        a += c / 2.0;
        cx += (x0 + x1) * c / 6.0;
        cy += (y0 + y1) * c / 6.0;
        sxx += (x0 * x0 + x0 * x1 + x1 * x1) * c / 12.0;
        syy += (y0 * y0 + y0 * y1 + y1 * y1) * c / 12.0;
        sxy += (x0 * y1 + 2.0 * x0 * y0 + 2.0 * x1 * y1 + x1 * y0) * c / 24.0;
    }
    let (mx, my) = (cx / a, cy / a);
    [a.abs(), mx, my, sxx / a - mx * mx, syy / a - my * my, sxy / a - mx * my]
}

#[test]
fn marker_corners_bound_exactly_the_projected_square() {
    // A marker whose cells are all black: its image is the quadrilateral of the projected
    // corners O_1..O_4, so area, centroid and second moments pin the corners down.
    let kind = TargetKind::Marker {
        bits: MarkerBits {
            cells: 8,
            black: vec![true; 64],
        },
    };
    let camera = TrueCamera::new(640, 480, [650.0, 0.0, 660.0, 318.0, 244.0]);
    let world = plate_world(kind);
    let mut rng = rand_pcg::Pcg64::seed_from_u64(21);
    for _ in 0..8 {
        let pose = viewing_pose(
            rng.gen_range(0.6..1.4),
            rng.gen_range(0.0..55f64.to_radians()),
            rng.gen_range(0.0..std::f64::consts::TAU),
            rng.gen_range(-3.1..3.1),
            (0.0, 0.0),
        );
        for params in [exact(256), exact_areas()] {
            let img = render(&world, &camera, &pose, &params, 0);
            let corners: Vec<(f64, f64)> = (0..4)
                .map(|i| {
                    let p = camera.project(&pose.transform_point(&world.target.point(i))).unwrap();
                    (p.u, p.v)
                })
                .collect();
            let exact = polygon_moments(&corners);
            // Ink coverage over the square and half its white quiet zone (one cell, side / 8).
            let h = image_from_plate(&camera, &pose);
            let reach = 0.1 + 0.2 / 16.0;
            let m = ink_moments(&img, &h, |x, y| x.abs() < reach && y.abs() < reach);
            let (mu, mv) = (m[1] / m[0], m[2] / m[0]);
            let measured = [
                m[0],
                mu,
                mv,
                m[3] / m[0] - mu * mu,
                m[4] / m[0] - mv * mv,
                m[5] / m[0] - mu * mv,
            ];
            assert!(
                (measured[0] - exact[0]).abs() / exact[0] < 5e-4,
                "area {} vs {}",
                measured[0],
                exact[0]
            );
            assert!(
                (measured[1] - exact[1]).abs() < 0.02,
                "centroid u {} vs {}",
                measured[1],
                exact[1]
            );
            assert!(
                (measured[2] - exact[2]).abs() < 0.02,
                "centroid v {} vs {}",
                measured[2],
                exact[2]
            );
            let scale = exact[3].abs().max(exact[4].abs());
            for k in 3..6 {
                assert!(
                    (measured[k] - exact[k]).abs() / scale < 1e-3,
                    "moment {k}: {} vs {}",
                    measured[k],
                    exact[k]
                );
            }
        }
    }
}

#[test]
fn anti_aliased_edge_pixels_hold_the_covered_fraction() {
    // Fronto-parallel plate: its left edge is a vertical line at a known sub-pixel column.
    let camera = TrueCamera::new(320, 240, [400.0, 0.0, 400.0, 160.3, 120.0]);
    let world = plate_world(disks(0.02));
    let pose = Pose::new(Mat3::identity(), Vec3::new(0.0, 0.0, 1.0));
    let img = render(&world, &camera, &pose, &exact(1024), 0);
    let half = world.target.plate().half.0;
    let edge_u = 160.3 - 400.0 * half;
    let col = edge_u.round() as u32;
    // Pixel `col` covers [col - 0.5, col + 0.5]; the plate lies right of the edge.
    let covered = (col as f64 + 0.5 - edge_u).clamp(0.0, 1.0);
    let expected = 0.5 * 255.0 * (1.0 - covered) + 0.9 * 255.0 * covered;
    let got = img.get_pixel(col, 120)[0] as f64;
    assert!(
        (got - expected).abs() <= 1.0,
        "edge pixel {got} vs {expected:.2} (coverage {covered:.3})"
    );
}

#[test]
fn same_seed_same_frame_gives_identical_pixels() {
    let camera = TrueCamera::new(320, 240, [400.0, 0.0, 400.0, 160.0, 120.0]);
    let world = World::build(
        &WorldSpec {
            layout: Layout::Alcove,
            clutter: 0.5,
            variation: 0.5,
            seed: 9,
            desired_distance: 1.0,
            desired_rotation: Vec3::zeros(),
        },
        TargetSpec::square(0.2, disks(0.02)),
        Polarity::Dark,
    );
    let params = RenderParams {
        noise_sigma: 2.0,
        shot_noise: 0.1,
        blur_sigma_px: 0.8,
        uneven_light: 0.3,
        vignetting: 0.2,
        seed: 5,
        ..RenderParams::default()
    };
    let pose = world.desired_from_world;
    let a = render(&world, &camera, &pose, &params, 3);
    let b = render(&world, &camera, &pose, &params, 3);
    assert_eq!(a.as_raw(), b.as_raw());
    let c = render(&world, &camera, &pose, &params, 4);
    assert_ne!(a.as_raw(), c.as_raw(), "another frame gets another noise realization");
}

#[test]
fn nothing_behind_the_camera_is_drawn() {
    let camera = TrueCamera::new(320, 240, [300.0, 0.0, 300.0, 160.0, 120.0]);
    let world = plate_world(disks(0.02));
    let sky = (world.sky as f64 * 255.0).round() as u8;
    // Facing away from the plate, 0.3 m in front of it.
    let away = facing_away_from_the_plate();
    let img = render(&world, &camera, &away, &exact(16), 0);
    assert!(
        img.pixels().all(|p| p[0] == sky),
        "a blank sky behind the camera has no stray pixels"
    );

    // The plate crossing the camera's plane: 5 cm in front of the plate, looking along world
    // +x, camera x = world -z. Pixels left of the principal point look towards world +z
    // (where the plate is); the right half looks away and must be pure sky.
    let world_from_camera = Pose::new(
        Mat3::from_columns(&[Vec3::new(0.0, 0.0, -1.0), Vec3::y(), Vec3::x()]),
        Vec3::new(0.0, 0.0, -0.05),
    );
    let img = render(&world, &camera, &world_from_camera.inverse(), &exact(16), 0);
    for (u, _, p) in img.enumerate_pixels() {
        if u as f64 > 160.5 {
            assert_eq!(p[0], sky, "column {u} looks away from the plate");
        }
    }
    let plate_pixels = img
        .enumerate_pixels()
        .filter(|(u, _, p)| (*u as f64) < 159.5 && p[0] != sky)
        .count();
    assert!(
        plate_pixels > 1000,
        "the part of the plate in front is drawn ({plate_pixels} px)"
    );
}

#[test]
fn sensor_noise_vignetting_and_blur_do_what_they_say() {
    let camera = TrueCamera::new(320, 240, [400.0, 0.0, 400.0, 160.0, 120.0]);
    let world = plate_world(disks(0.02));
    let sky = world.sky as f64 * 255.0;
    // Facing away: a uniform sky, so every pixel is the same signal.
    let away = facing_away_from_the_plate();
    let noisy = RenderParams {
        noise_sigma: 3.0,
        shot_noise: 0.05,
        seed: 11,
        ..exact(4)
    };
    let img = render(&world, &camera, &away, &noisy, 0);
    let n = (img.width() * img.height()) as f64;
    let mean = img.pixels().map(|p| p[0] as f64).sum::<f64>() / n;
    let var = img.pixels().map(|p| (p[0] as f64 - mean).powi(2)).sum::<f64>() / n;
    // Expected variance: sigma^2 + k * signal + 1/12 (8-bit rounding).
    let expected = 9.0 + 0.05 * sky + 1.0 / 12.0;
    assert!((mean - sky).abs() < 0.1, "mean {mean} vs {sky}");
    assert!(
        (var / expected - 1.0).abs() < 0.03,
        "variance {var:.3} vs {expected:.3}"
    );

    let vignetted = RenderParams {
        vignetting: 0.4,
        gain: 0.8,
        offset: 10.0,
        ..exact(4)
    };
    let img = render(&world, &camera, &away, &vignetted, 0);
    let centre = img.get_pixel(160, 120)[0] as f64;
    let corner = img.get_pixel(0, 0)[0] as f64;
    assert!(
        (centre - (sky * 0.8 + 10.0)).abs() <= 1.0,
        "gain and offset at the centre: {centre}"
    );
    assert!(
        ((corner - 10.0) / (centre - 10.0) - 0.6).abs() < 0.02,
        "corner loses 40%: {corner}"
    );

    // A symmetric PSF moves no centroid: blurred disk centroids stay on the ellipse centres.
    // At 0.6 m, 3 sigma of blur is under 5 mm: the window (25 mm) holds the blurred disk
    // (20 mm) and none of the blurred plate edge (30 mm).
    let pose = viewing_pose(0.6, 40f64.to_radians(), 0.7, 0.3, (0.02, -0.01));
    let blurred = RenderParams {
        blur_sigma_px: 1.0,
        ..exact(64)
    };
    let img = render(&world, &camera, &pose, &blurred, 0);
    let h = image_from_plate(&camera, &pose);
    for i in 0..4 {
        let o = world.target.point(i);
        let e = conic::ellipse_center(&h, (o[0], o[1]), 0.02).unwrap();
        let m = ink_moments(&img, &h, |x, y| (x - o[0]).hypot(y - o[1]) < 0.025);
        let err = (m[1] / m[0] - e.u).hypot(m[2] / m[0] - e.v);
        assert!(err < 0.02, "blurred disk {i}: {err:.4} px");
    }
}

#[test]
fn motion_blur_averages_the_exposure_path() {
    let camera = TrueCamera::new(320, 240, [400.0, 0.0, 400.0, 160.0, 120.0]);
    let world = plate_world(disks(0.02));
    let base = Pose::new(Mat3::identity(), Vec3::new(0.0, 0.0, 1.0));
    // A sideways sweep of 2 cm (8 px) during the exposure, 33 sub-poses.
    let path: Vec<Pose> = (0..33)
        .map(|k| Pose::new(Mat3::identity(), Vec3::new(-0.01 + 0.02 * k as f64 / 32.0, 0.0, 1.0)))
        .collect();
    let params = exact(16);
    let still = render_motion_blurred(&world, &camera, &[base], &params, 0);
    assert_eq!(still.as_raw(), render(&world, &camera, &base, &params, 0).as_raw());
    let blurred = render_motion_blurred(&world, &camera, &path, &params, 0);
    let h = image_from_plate(&camera, &base);
    for i in 0..4 {
        let o = world.target.point(i);
        let expected = h * Vec3::new(o[0], o[1], 1.0);
        // The smear extends the disk by 1 cm each way along x: a wider plate-space window.
        let m = ink_moments(&blurred, &h, |x, y| {
            (x - o[0]).abs() < 0.029 && (y - o[1]).abs() < 0.025
        });
        let (cu, cv) = (m[1] / m[0], m[2] / m[0]);
        assert!((cu - expected[0] / expected[2]).abs() < 0.02 && (cv - expected[1] / expected[2]).abs() < 0.02);
        // Smeared: the disk's centre pixel is no longer full ink, its edge is.
        let (u, v) = (
            (expected[0] / expected[2]).round() as u32,
            (expected[1] / expected[2]).round() as u32,
        );
        assert!(
            blurred.get_pixel(u + 9, v)[0] < still.get_pixel(u + 9, v)[0],
            "smear reaches past the still edge"
        );
    }
}

#[test]
fn an_occluder_hides_one_target_point() {
    let camera = TrueCamera::new(320, 240, [400.0, 0.0, 400.0, 160.0, 120.0]);
    let mut world = plate_world(disks(0.02));
    let pose = Pose::new(Mat3::identity(), Vec3::new(0.0, 0.0, 1.0));
    let o1 = camera.project(&pose.transform_point(&world.target.point(0))).unwrap();
    let o3 = camera.project(&pose.transform_point(&world.target.point(2))).unwrap();
    world.add_occluder(-0.1, -0.1, 0.035, 0.05, 0.5);
    let img = render(&world, &camera, &pose, &exact(16), 0);
    assert_eq!(
        img.get_pixel(o1.u.round() as u32, o1.v.round() as u32)[0],
        128,
        "O_1 is covered"
    );
    assert!(
        img.get_pixel(o3.u.round() as u32, o3.v.round() as u32)[0] < 40,
        "O_3 is still seen"
    );
    world.clear_occluders();
    let img = render(&world, &camera, &pose, &exact(16), 0);
    assert!(
        img.get_pixel(o1.u.round() as u32, o1.v.round() as u32)[0] < 40,
        "O_1 seen again"
    );
}

#[test]
fn the_unoccluded_oracle_sees_what_hides_the_target() {
    use avs_sim::oracle::{target_occluded, target_unoccluded};
    let scenario = avs_sim::scenario::Scenario::load("default").unwrap();
    let mut world = scenario.world().unwrap();
    let camera = scenario.true_camera();
    let desired = world.desired_from_world;
    assert!(target_unoccluded(&world, &camera, &desired), "the desired view");
    // Seen steeply from below and aside, the alcove's front wall hides part of the plate
    // although its projection stays in the image.
    let steep = viewing_pose(0.8, 55f64.to_radians(), 0.0, 0.0, (0.0, 0.0));
    for o in &world.target_points_in_world {
        let p = camera.project(&steep.transform_point(o)).unwrap();
        assert!(
            p.u > 0.0 && p.v > 0.0 && p.u < 639.0 && p.v < 479.0,
            "{p:?} in the image"
        );
    }
    assert!(!target_unoccluded(&world, &camera, &steep), "hidden by the alcove");
    assert!(target_occluded(&world, &camera, &steep), "hidden by the alcove");
    let mild = viewing_pose(0.8, 15f64.to_radians(), 0.0, 0.0, (0.0, 0.0));
    assert!(target_unoccluded(&world, &camera, &mild), "a mild tilt sees it all");
    assert!(!target_occluded(&world, &camera, &mild));
    // From 0.3 m the plate reaches out of the image: not all seen, but nothing hides it.
    let near = viewing_pose(0.3, 0.0, 0.0, 0.0, (0.0, 0.0));
    assert!(
        !target_unoccluded(&world, &camera, &near),
        "the plate overflows the image"
    );
    assert!(!target_occluded(&world, &camera, &near), "nothing hides it");
    // An occluder over one disk.
    let o = world.target_points_in_world[2];
    world.add_occluder(o[0], o[1], 0.03, 0.01, 0.5);
    assert!(!target_unoccluded(&world, &camera, &desired), "occluded disk");
    assert!(target_occluded(&world, &camera, &desired), "occluded disk");
    world.clear_occluders();
    assert!(target_unoccluded(&world, &camera, &desired));
}
