//! The signals stage: exact algebra against the oracle, `G_n` against OpenCV, accuracy on
//! rendered frames through the whole pixel pipeline, degenerate inputs.
//!
//! Figures for BENCHMARKS.md: `cargo test --release --test signals -- --nocapture`.

use avs_core::geometry::{Mat3, PixelPoint, Pose, Vec3};
use avs_core::signals::{compute, Params, Status};
use avs_sim::oracle::Truth;
use avs_sim::trajectory::viewing_pose;
use avs_sim::world::{Layout, World, WorldSpec};
use avs_sim::{render, RenderParams, TrueCamera};
use avs_vision::fiducial;
use avs_vision::vanishing::{self, Estimator, Reference, RotationSurrogate};
use rand::{Rng, SeedableRng};

use crate::common::*;

fn relative(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

fn matrix_relative(a: &Mat3, b: &Mat3) -> f64 {
    (a - b).norm() / b.norm()
}

/// A random true camera: focal 300 to 1500 px, principal point anywhere in the central
/// half of a 640x480 image, skew up to 5% of `a1`.
fn wide_camera(rng: &mut impl Rng) -> TrueCamera {
    let f = rng.gen_range(300.0..1500.0);
    TrueCamera::new(
        640,
        480,
        [
            f,
            f * rng.gen_range(-0.05..0.05),
            f * rng.gen_range(0.9..1.1),
            rng.gen_range(160.0..480.0),
            rng.gen_range(120.0..360.0),
        ],
    )
}

#[test]
fn exact_algebra_recovers_g_n_g33_and_alpha_to_1e9() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
    let (mut worst_g, mut worst_g33, mut worst_alpha) = (0.0f64, 0.0f64, 0.0f64);
    for i in 0..1000 {
        let world = World::build(
            &WorldSpec {
                layout: Layout::Plate,
                clutter: 0.0,
                variation: 0.0,
                seed: i,
                desired_distance: rng.gen_range(0.5..3.0),
                desired_rotation: Vec3::new(
                    rng.gen_range(-0.3..0.3),
                    rng.gen_range(-0.3..0.3),
                    rng.gen_range(-3.0..3.0),
                ),
            },
            crate::common::alcove(0).target.clone(),
            avs_vision::fiducial::Polarity::Dark,
        );
        let camera = wide_camera(&mut rng);
        let camera_from_world = viewing_pose(
            rng.gen_range(0.4..3.0),
            rng.gen_range(0.0..60f64.to_radians()),
            rng.gen_range(0.0..std::f64::consts::TAU),
            rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI),
            (rng.gen_range(-0.1..0.1), rng.gen_range(-0.1..0.1)),
        );
        let truth = Truth::new(
            &camera,
            &world,
            &(camera_from_world * world.desired_from_world.inverse()),
        );
        let rotation = RotationSurrogate::from_r_bar(truth.r_bar, 0.0);
        let s = compute(
            &truth.desired_points,
            Some(&truth.points),
            Ok(&rotation),
            &Params::default(),
        );
        assert_eq!(s.status, Status::Valid, "view {i}");
        worst_g = worst_g.max(matrix_relative(&s.g_n.unwrap(), &truth.g_n));
        worst_g33 = worst_g33.max(relative(s.g33.unwrap(), truth.g33));
        for (a, t) in s.alpha.unwrap().iter().zip(&truth.alpha) {
            worst_alpha = worst_alpha.max(relative(*a, *t));
        }
    }
    println!("exact algebra, 1000 views: worst relative error G_n {worst_g:.1e}, g33 {worst_g33:.1e}, alpha {worst_alpha:.1e}");
    assert!(worst_g <= 1e-9 && worst_g33 <= 1e-9 && worst_alpha <= 1e-9);
}

/// OpenCV converts the points to 32-bit floats before it solves, so the comparison uses
/// points that 32-bit floats hold exactly: four random pairs (the homography through four
/// points is unique, whatever the method), and for more points an exact map that keeps
/// quarter pixels exact (an affine one with binary coefficients).
#[test]
fn g_n_equals_opencv_find_homography() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(6);
    let quarter = |x: f64| (x * 4.0).round() / 4.0;
    let mut worst = 0.0f64;
    for _ in 0..100 {
        let corners = [(100.0, 100.0), (540.0, 100.0), (540.0, 380.0), (100.0, 380.0)];
        let jitter = |rng: &mut rand_pcg::Pcg64, (u, v): (f64, f64), r: f64| {
            PixelPoint::new(quarter(u + rng.gen_range(-r..r)), quarter(v + rng.gen_range(-r..r)))
        };
        let desired: Vec<PixelPoint> = corners.iter().map(|&c| jitter(&mut rng, c, 60.0)).collect();
        let current: Vec<PixelPoint> = corners.iter().map(|&c| jitter(&mut rng, c, 90.0)).collect();
        let ours = avs_core::signals::fit_homography(&desired, &current, 10).unwrap();
        let theirs = avs_vision::bridge::homography::find_homography(&desired, &current).unwrap();
        worst = worst.max(matrix_relative(&ours, &theirs));
    }
    for n in [6usize, 9] {
        for _ in 0..20 {
            let (a, b, c, d) = (1.25, -0.5, 0.375, 0.875);
            let (tx, ty) = (rng.gen_range(-40..40) as f64, rng.gen_range(-40..40) as f64);
            let desired: Vec<PixelPoint> = (0..n)
                .map(|_| PixelPoint::new(rng.gen_range(40..500) as f64, rng.gen_range(40..400) as f64))
                .collect();
            let current: Vec<PixelPoint> = desired
                .iter()
                .map(|p| PixelPoint::new(a * p.u + b * p.v + tx, c * p.u + d * p.v + ty))
                .collect();
            let ours = avs_core::signals::fit_homography(&desired, &current, 10).unwrap();
            let theirs = avs_vision::bridge::homography::find_homography(&desired, &current).unwrap();
            worst = worst.max(matrix_relative(&ours, &theirs));
        }
    }
    println!("G_n against findHomography (method 0), 4, 6 and 9 points: worst relative difference {worst:.1e}");
    assert!(worst <= 1e-9);
}

#[test]
fn more_points_are_refined_on_the_symmetric_transfer_error() {
    // Noisy points: the refined fit must not be worse than the DLT on the transfer error.
    let mut rng = rand_pcg::Pcg64::seed_from_u64(8);
    let h = Mat3::new(1.1, 0.1, 20.0, -0.05, 0.95, -10.0, 2e-4, -1e-4, 1.0);
    let desired: Vec<PixelPoint> = (0..12)
        .map(|_| PixelPoint::new(rng.gen_range(50.0..590.0), rng.gen_range(50.0..430.0)))
        .collect();
    let current: Vec<PixelPoint> = desired
        .iter()
        .map(|p| {
            let q = avs_core::geometry::homography::apply(&h, (p.u, p.v)).unwrap();
            PixelPoint::new(q.u + rng.gen_range(-0.5..0.5), q.v + rng.gen_range(-0.5..0.5))
        })
        .collect();
    let dlt = avs_core::signals::fit_homography(&desired, &current, 0).unwrap();
    let refined = avs_core::signals::fit_homography(&desired, &current, 10).unwrap();
    let e = |g: &Mat3| avs_core::signals::symmetric_transfer_rms(g, &desired, &current).unwrap();
    println!(
        "12 noisy points: transfer RMS {:.6} px (DLT) -> {:.6} px (refined)",
        e(&dlt),
        e(&refined)
    );
    assert!(e(&refined) < e(&dlt), "the refinement must lower the transfer error");
}

/// RMS over a 9x9 grid on the target square (in the desired image) of the distance
/// between its images by two homographies, px.
fn transfer_against_truth(g: &Mat3, truth: &Mat3, corners: &[PixelPoint]) -> f64 {
    let h = avs_core::geometry::homography::square_to_quad(&[corners[0], corners[1], corners[2], corners[3]]).unwrap();
    let mut sum = 0.0;
    let mut n = 0.0;
    for i in 0..9 {
        for j in 0..9 {
            let (x, y) = (-0.5 + i as f64 / 8.0, -0.5 + j as f64 / 8.0);
            let p = avs_core::geometry::homography::apply(&h, (x, y)).unwrap();
            let a = avs_core::geometry::homography::apply(g, (p.u, p.v)).unwrap();
            let b = avs_core::geometry::homography::apply(truth, (p.u, p.v)).unwrap();
            sum += (a.u - b.u).powi(2) + (a.v - b.v).powi(2);
            n += 1.0;
        }
    }
    (sum / n).sqrt()
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

struct Rendered {
    alpha_median: f64,
    alpha_p95: f64,
    transfer_rms: f64,
    invalid: usize,
    with_alpha: usize,
}

/// Random views through the whole pixel pipeline (target, vanishing, signals) until 200
/// of them give depth ratios (the others lack `R_bar`: the vanishing stage's misses).
fn rendered(seed: u64, render_params: RenderParams, title: &str) -> Rendered {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let (mut alpha_errors, mut transfers) = (Vec::new(), Vec::new());
    let (mut no_rotation, mut invalid) = (0, 0);
    // Views until 200 of them have R_bar (and so depth ratios), at most 300.
    let mut n = 0;
    for i in 0..300 {
        if alpha_errors.len() + invalid >= 200 {
            break;
        }
        n += 1;
        let world = alcove(seed * 1000 + i as u64);
        let camera = random_camera(&mut rng);
        let camera_from_world = random_pose(&mut rng, &world, &camera, 1.0);
        let desired = render(&world, &camera, &world.desired_from_world, &render_params, 2 * i as u64);
        let image = render(&world, &camera, &camera_from_world, &render_params, 2 * i as u64 + 1);
        let truth = Truth::new(
            &camera,
            &world,
            &(camera_from_world * world.desired_from_world.inverse()),
        );
        let p_star = fiducial::teach(&desired, &prior(), None, &fiducial::Params::default())
            .unwrap()
            .points;
        let p = fiducial::teach(&image, &prior(), None, &fiducial::Params::default())
            .unwrap()
            .points;
        let params = vanishing::Params::default();
        let mut estimator = Estimator::new(
            Reference::from_image(&desired, Some(p_star.into()), &params).unwrap(),
            params,
        );
        let result = estimator.process(&image, Some(&p));
        let rotation = result.estimate.as_ref().map(|e| &e.rotation).map_err(|e| e.to_string());
        let s = compute(
            &p_star,
            Some(&p),
            rotation.as_deref().map_err(|e| e as _),
            &Params::default(),
        );
        transfers.push(transfer_against_truth(
            &s.g_n.unwrap(),
            &truth.g_n,
            &truth.desired_points,
        ));
        match s.status {
            Status::Valid => alpha_errors.push(relative(s.alpha.unwrap()[0], truth.alpha[0])),
            Status::NoRotation(_) => no_rotation += 1,
            _ => invalid += 1,
        }
    }
    let alpha_median = median(&mut alpha_errors);
    let alpha_p95 = alpha_errors[(alpha_errors.len() - 1) * 95 / 100];
    let transfer_rms = (transfers.iter().map(|t| t * t).sum::<f64>() / transfers.len() as f64).sqrt();
    println!(
        "{title}: {n} views; G_n transfer error over the target {transfer_rms:.4} px RMS (worst {:.4}); alpha_1 relative error median {:.4}%, p95 {:.4}% over {} views; {no_rotation} without R_bar, {invalid} other statuses",
        transfers.iter().cloned().fold(0.0, f64::max),
        100.0 * alpha_median,
        100.0 * alpha_p95,
        alpha_errors.len()
    );
    Rendered {
        alpha_median,
        alpha_p95,
        transfer_rms,
        invalid,
        with_alpha: alpha_errors.len(),
    }
}

#[test]
fn rendered_frames_give_depth_ratios_to_a_tenth_of_a_percent() {
    let r = rendered(
        41,
        RenderParams {
            samples_per_pixel: 64,
            anti_aliasing: avs_sim::AntiAliasing::Samples,
            ..RenderParams::default()
        },
        "rendered, noise-free",
    );
    assert!(r.transfer_rms <= 0.05, "transfer {}", r.transfer_rms);
    assert!(r.alpha_median <= 1e-3, "alpha median {}", r.alpha_median);
    assert!(r.with_alpha >= 200, "only {} views with depth ratios", r.with_alpha);
    assert_eq!(r.invalid, 0, "a frame with R_bar gave no depth ratios");
}

#[test]
fn rendered_frames_with_noise_and_blur() {
    let r = rendered(
        42,
        RenderParams {
            noise_sigma: 2.0,
            blur_sigma_px: 0.8,
            ..RenderParams::default()
        },
        "rendered, noise 2, blur 0.8",
    );
    // Reported in BENCHMARKS.md; asserted loosely (five times the noise-free tolerances).
    assert!(r.transfer_rms <= 0.25, "transfer {}", r.transfer_rms);
    assert!(
        r.alpha_median <= 5e-3 && r.alpha_p95 < 0.05,
        "alpha {} / {}",
        r.alpha_median,
        r.alpha_p95
    );
    assert_eq!(r.invalid, 0, "a frame with R_bar gave no depth ratios");
}

fn square() -> Vec<PixelPoint> {
    vec![
        PixelPoint::new(200.0, 150.0),
        PixelPoint::new(420.0, 160.0),
        PixelPoint::new(410.0, 350.0),
        PixelPoint::new(190.0, 340.0),
    ]
}

#[test]
fn degenerate_inputs_give_statuses_not_panics() {
    let desired = square();
    let rotation = RotationSurrogate::from_r_bar(Mat3::identity(), 0.0);
    let params = Params::default();
    // Three collinear points.
    let mut collinear = square();
    collinear[2] = PixelPoint::new(310.0, 155.0);
    let s = compute(&desired, Some(&collinear), Ok(&rotation), &params);
    assert!(matches!(s.status, Status::DegenerateTarget(_)), "{:?}", s.status);
    assert!(s.g_n.is_none() && s.alpha.is_none() && s.e_v.is_none());
    // A point at infinity (non-finite coordinates).
    let mut infinite = square();
    infinite[1] = PixelPoint::new(f64::INFINITY, 160.0);
    let s = compute(&desired, Some(&infinite), Ok(&rotation), &params);
    assert!(matches!(s.status, Status::DegenerateTarget(_)), "{:?}", s.status);
    // No target, no R_bar.
    assert_eq!(compute(&desired, None, Ok(&rotation), &params).status, Status::NoTarget);
    let moved: Vec<PixelPoint> = square().iter().map(|p| PixelPoint::new(p.u + 5.0, p.v - 3.0)).collect();
    let s = compute(&desired, Some(&moved), Err(&"no vanishing points"), &params);
    assert!(matches!(s.status, Status::NoRotation(_)));
    assert!(s.g_n.is_some() && s.g33.is_none() && s.alpha.is_none() && s.theta_u.is_none());
    // A rotation of 180 degrees about the optical axis with the image centre fixed, and a
    // pure translation: G_n is then a shift, and R_bar = -I in the image plane sends the
    // depth ratios negative.
    let half_turn = Mat3::new(-1.0, 0.0, 640.0, 0.0, -1.0, 480.0, 0.0, 0.0, 1.0);
    let s = compute(
        &desired,
        Some(&moved),
        Ok(&RotationSurrogate::from_r_bar(half_turn, 0.0)),
        &params,
    );
    assert_eq!(s.status, Status::DepthNotPositive);
    assert!(s.g33.is_none() && s.alpha.is_none() && s.e_v.is_none());
    // A good frame: everything present.
    let s = compute(&desired, Some(&moved), Ok(&rotation), &params);
    assert_eq!(s.status, Status::Valid);
    assert!(s.e_v.unwrap()[2].abs() < 1e-9, "a pure image shift has alpha = 1");
    let _ = Pose::identity();
}
