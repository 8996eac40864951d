//! The controllers: the regressor identity, hand-derived cases, and the ideal-measurement
//! closed loop (Lyapunov values, convergence over random cameras and starts, hard cases).

// Index loops read like the equations here.
#![allow(clippy::needless_range_loop)]

use avs::closed_loop::{self, FrameRecord, Measure, RunSpec, Summary};
use avs_core::control::regressors::{self, RegressorPoint};
use avs_core::control::ControllerKind;
use avs_core::geometry::{so3, Intrinsics, Mat3, Vec3};
use avs_core::signals::ServoPoint;
use avs_sim::scenario::Scenario;
use avs_sim::ControllerTruth;

/// The servo point of the closed loop's default signals.
const SERVO: ServoPoint = ServoPoint::Center;
use rand::{Rng, SeedableRng};

/// The right-hand sides of (33) computed directly from `A`, `z1*` and the signals, with
/// `m_1 = A^-1 p_1` and `A_e` of (28).
fn rhs_33(k: &Intrinsics, z: f64, p: &RegressorPoint, vc: Vec3, w: Vec3) -> [f64; 3] {
    let [a1, a2, a3, a4, a5] = k.a;
    let m1 = k.inverse_matrix() * Vec3::new(p.u, p.v, 1.0);
    let a_e = Mat3::new(a1, a2, a4 - p.u, 0.0, a3, a5 - p.v, 0.0, 0.0, 1.0);
    let y_phi = a_e * so3::skew(&m1) * w; // (31)
    [
        z / a1 * y_phi[0] - p.alpha * a2 / a1 * vc[1] + (p.u - a4) / a1 * p.alpha * vc[2],
        z / a3 * y_phi[1] + (p.v - a5) / a3 * p.alpha * vc[2],
        z * y_phi[2],
    ]
}

#[test]
fn regressors_times_true_constants_equal_equation_33() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(33);
    let mut worst: f64 = 0.0;
    for _ in 0..1000 {
        let a1 = rng.gen_range(300.0..1500.0);
        let k = Intrinsics::new([
            a1,
            rng.gen_range(-0.05..0.05) * a1,
            a1 * rng.gen_range(0.8..1.25),
            rng.gen_range(160.0..480.0),
            rng.gen_range(120.0..360.0),
        ]);
        let z = rng.gen_range(0.3..3.0);
        let p = RegressorPoint {
            u: rng.gen_range(0.0..640.0),
            v: rng.gen_range(0.0..480.0),
            alpha: rng.gen_range(0.3..3.0),
        };
        let mut r3 = || {
            Vec3::new(
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
            )
        };
        let (vc, w) = (r3(), r3());
        let ct = ControllerTruth::new(&k, z);
        let got = [
            regressors::dot(&regressors::y1(&p, vc[1], vc[2], &w), &ct.phi1),
            regressors::dot(&regressors::y2(&p, vc[2], &w), &ct.phi2),
            regressors::dot(&regressors::y3(&p, &w), &ct.phi3),
        ];
        let rhs = rhs_33(&k, z, &p, vc, w);
        for i in 0..3 {
            let err = (got[i] - rhs[i]).abs() / (1.0 + rhs[i].abs());
            worst = worst.max(err);
            assert!(err <= 1e-9, "row {i}: {} vs {}", got[i], rhs[i]);
        }
    }
    assert_eq!(regressors::TERMS, [15, 13, 5]);
    assert_eq!(
        [
            regressors::Y1_TERMS.len(),
            regressors::Y2_TERMS.len(),
            regressors::Y3_TERMS.len()
        ],
        regressors::TERMS
    );
    println!("regressor identity: worst relative error {worst:.2e} over 1000 draws");
}

/// A scenario with the given true camera and initial pose, ideal-measurement length.
fn scenario(a: [f64; 5], position: Vec3, rotation_deg: Vec3, duration: f64) -> Option<Scenario> {
    let text = format!(
        "name = \"random\"\nduration_s = {duration}\n[camera]\nwidth = 640\nheight = 480\na = {a:?}\n\
         [initial]\nposition_m = [{}, {}, {}]\nrotation_deg = [{}, {}, {}]\n",
        position[0], position[1], position[2], rotation_deg[0], rotation_deg[1], rotation_deg[2]
    );
    Scenario::parse(&text, "random").ok()
}

/// A random trial: focal 300-1500 px, principal point in the central half,
/// skew up to 5% of a1; start up to 0.6 m and 120 degrees away, every target point at
/// least 0.1 m in front of the camera.
fn random_trial(rng: &mut rand_pcg::Pcg64, duration: f64) -> Scenario {
    loop {
        let f = rng.gen_range(300.0..1500.0);
        let a = [
            f,
            rng.gen_range(-0.05..0.05) * f,
            f * rng.gen_range(0.9..1.1),
            rng.gen_range(160.0..480.0),
            rng.gen_range(120.0..360.0),
        ];
        let unit = |rng: &mut dyn rand::RngCore| loop {
            let v = Vec3::new(
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
            );
            if v.norm() > 0.1 && v.norm() <= 1.0 {
                return v.normalize();
            }
        };
        let t = unit(rng) * (0.6 * rng.gen::<f64>().cbrt());
        let r = unit(rng) * rng.gen_range(0.0..120.0);
        let Some(text_ok) = scenario(a, t, r, duration) else {
            continue;
        };
        let camera_from_desired = text_ok.initial_desired_from_camera().inverse();
        let world = text_ok.world().unwrap();
        let in_front = world.target_points_in_world.iter().all(|o| {
            let m = camera_from_desired.transform_point(&world.desired_from_world.transform_point(o));
            m[2] > 0.1
        });
        if in_front {
            return text_ok;
        }
    }
}

fn run(s: Scenario, controller: ControllerKind) -> (Summary, Vec<FrameRecord>) {
    let spec = RunSpec::new(s, controller, Measure::Ideal);
    let mut records = Vec::new();
    let summary = closed_loop::run(&spec, &mut |r: &FrameRecord| {
        records.push(r.clone());
        Ok(())
    })
    .unwrap();
    (summary, records)
}

/// One frame-to-frame step of the Lyapunov functions and its discretization bound.
#[derive(Debug)]
struct LyapunovStep {
    v_w: f64,
    v_v: f64,
    dv_w: f64,
    dv_v: f64,
    delta_w: f64,
    delta_v: f64,
}

/// The frame-to-frame changes of `V_w` and `V_v` and their discretization bounds.
///
/// In continuous time `dV/dt <= 0` ((47), (54)). Over one frame the twist is held and the
/// estimates take one Euler step, so with `E` the error part of `V` (`theta^2 / 2`, or the
/// weighted `e_v` squares) and `P` the estimate part:
///
/// `dV_k = dt dV/dt(t_k) + int_0^dt (dE/dt(t_k + s) - dE/dt(t_k)) ds + (1/2) dP_k^T W dP_k`
///
/// where the first term is `<= 0` (the continuous-time derivative at the frame) and the
/// last is the quadratic part of `P` over the Euler step (`W` the weights of (46), (52)).
/// Over a step `dE/dt` is smooth and monotone, so the middle term is at most
/// `dt |dE/dt(t_k+1^-) - dE/dt(t_k)|`, with `dE/dt(t_k+1^-)` the derivative at the next
/// frame's true state under the *held* twist. The bound is `delta = dt |...| + (1/2) dP^T W dP`,
/// of order `dt^2`; a wrong law (sign, order, regressor, erratum) breaks the first-order
/// cancellation and shows as an increase of order `dt`.
fn lyapunov_steps(s: &Scenario, records: &[FrameRecord]) -> Vec<LyapunovStep> {
    use avs_core::control::adaptive::conditioning_for;
    use avs_sim::{ideal, lyapunov, Truth};
    let camera = s.true_camera();
    let world = s.world().unwrap();
    let gains = s.controller_params().adaptive;
    let cond = conditioning_for(camera.width, camera.height);
    let k = lyapunov::conditioned_intrinsics(&camera, &cond);
    let dt = 1.0 / s.fps;
    let truths: Vec<Truth> = records
        .iter()
        .map(|r| Truth::new(&camera, &world, &r.camera_from_desired))
        .collect();
    let ct = ControllerTruth::new(&k, truths[0].servo(SERVO).desired_depth);
    let b3 = k.b()[2];
    let sc = cond.scale;
    // Conditioned e_v' and p_1' of a truth.
    let ev = |t: &Truth| {
        let e = t.servo(SERVO).e_v;
        Vec3::new(e[0] / sc, e[1] / sc, e[2])
    };
    let point = |t: &Truth| {
        let servo = t.servo(SERVO);
        let p = cond.point(&servo.point);
        RegressorPoint {
            u: p[0],
            v: p[1],
            alpha: servo.alpha,
        }
    };
    // dE_v/dt = sum_i e_i (c_i de_i/dt) with c_i de_i/dt = Y_i phi_i - alpha_1 v_ci (32).
    let de_v = |t: &Truth, v: &Vec3, w: &Vec3| {
        let (e, p) = (ev(t), point(t));
        e[0] * (regressors::dot(&regressors::y1(&p, v[1], v[2], w), &ct.phi1) - p.alpha * v[0])
            + e[1] * (regressors::dot(&regressors::y2(&p, v[2], w), &ct.phi2) - p.alpha * v[1])
            + e[2] * (regressors::dot(&regressors::y3(&p, w), &ct.phi3) - p.alpha * v[2])
    };
    // dE_w/dt = -(theta u)^T w_c ((22) and e_w^T L_w = e_w^T).
    let de_w = |t: &Truth, w: &Vec3| -(t.axis * t.theta).dot(w);
    let mut out = Vec::new();
    for i in 0..records.len() - 1 {
        let (r, t0, t1) = (&records[i], &truths[i], &truths[i + 1]);
        let v = Vec3::new(r.twist[0], r.twist[1], r.twist[2]);
        let w = Vec3::new(r.twist[3], r.twist[4], r.twist[5]);
        let (e, p) = (ev(t0), point(t0));
        let quad = |y: &[f64], gamma: &[f64], e: f64| {
            y.iter().zip(gamma).map(|(y, g)| g * (y * e) * (y * e)).sum::<f64>() * dt * dt * 0.5
        };
        let jump_v = quad(&regressors::y1(&p, v[1], v[2], &w), &gains.phi1_update, e[0])
            + quad(&regressors::y2(&p, v[2], &w), &gains.phi2_update, e[1])
            + quad(&regressors::y3(&p, &w), &gains.phi3_update, e[2]);
        let sig = ideal::signals(t0, SERVO);
        let u_c = cond.apply(&sig.u_bar.unwrap());
        let th = u_c * (sig.theta_bar.unwrap() / u_c.norm());
        let g = gains.eta_update;
        let eta_dot = [-g[0] * th[1] * w[0], -g[1] * th[2] * w[0], -g[2] * th[2] * w[1]];
        let jump_w =
            0.5 * dt * dt * (b3 / g[0] * eta_dot[0].powi(2) + eta_dot[1].powi(2) / g[1] + eta_dot[2].powi(2) / g[2]);
        let next = &records[i + 1];
        out.push(LyapunovStep {
            v_w: r.v_w.unwrap(),
            v_v: r.v_v.unwrap(),
            dv_w: next.v_w.unwrap() - r.v_w.unwrap(),
            dv_v: next.v_v.unwrap() - r.v_v.unwrap(),
            delta_w: dt * (de_w(t1, &w) - de_w(t0, &w)).abs() + jump_w,
            delta_v: dt * (de_v(t1, &v, &w) - de_v(t0, &v, &w)).abs() + jump_v,
        });
    }
    out
}

#[test]
fn random_ideal_runs_converge_and_lyapunov_never_increases() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(6);
    let mut frames = Vec::new();
    let mut failures = Vec::new();
    let (mut worst_w, mut worst_v) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
    let (mut rises_w, mut rises_v, mut steps) = (0, 0, 0);
    for trial in 0..200 {
        let s = random_trial(&mut rng, 60.0);
        let a = s.camera.a;
        let init = (s.initial.position_m, s.initial.rotation_deg);
        let s_copy = s.clone();
        let (summary, records) = run(s, ControllerKind::Adaptive);
        for step in lyapunov_steps(&s_copy, &records) {
            // Increases beyond rounding, as a fraction of the bound.
            if step.dv_w > 1e-12 * step.v_w {
                worst_w = worst_w.max(step.dv_w / step.delta_w);
                rises_w += 1;
            }
            if step.dv_v > 1e-12 * step.v_v {
                worst_v = worst_v.max(step.dv_v / step.delta_v);
                if std::env::var("AVS_DEBUG").is_ok() && step.dv_v > 0.5 * step.delta_v {
                    println!("trial {trial}: {step:?}");
                }
                rises_v += 1;
            }
            assert!(step.dv_w <= step.delta_w + 1e-12 * step.v_w, "trial {trial}: {step:?}");
            assert!(step.dv_v <= step.delta_v + 1e-12 * step.v_v, "trial {trial}: {step:?}");
            steps += 1;
        }
        match summary.frames_to_converge {
            Some(k) => frames.push(k),
            None => failures.push(format!(
                "trial {trial}: a {a:?} start {init:?}: final px {:.3e} rot {:.3e} held {}",
                summary.final_pixel_error_px, summary.final_rotation_error_deg, summary.lost_frames
            )),
        }
    }
    frames.sort();
    let q = |p: usize| {
        frames
            .get((frames.len() * p / 100).min(frames.len().saturating_sub(1)))
            .copied()
            .unwrap_or(0)
    };
    println!(
        "converged {}/200; frames to converge (30 frames/s): min {} p10 {} p25 {} median {} p75 {} p90 {} p95 {} max {}",
        frames.len(),
        q(0),
        q(10),
        q(25),
        q(50),
        q(75),
        q(90),
        q(95),
        frames.last().unwrap_or(&0)
    );
    let ratio = |n: usize, r: f64| if n == 0 { "none".to_string() } else { format!("{r:.3}") };
    println!(
        "Lyapunov over {steps} steps: V_w rose (beyond 1e-12 V) in {rises_w}, V_v in {rises_v}; \
         largest increase / bound: V_w {}, V_v {}",
        ratio(rises_w, worst_w),
        ratio(rises_v, worst_v)
    );
    for f in &failures {
        println!("{f}");
    }
    assert!(failures.is_empty());
}

// ---------------------------------------------------------------------------------------
// Hand-derived cases.

use avs_core::control::adaptive::conditioning_for;
use avs_core::control::{
    build, Adaptive, BaselineParams, Controller, ControllerParams, DepthEstimate, Ibvs, NominalCalibration, Saturation,
    TwoHalfD,
};
use avs_core::geometry::{se3, Pose, Twist};
use avs_sim::{ideal, Truth};

/// The default scenario's camera and world, and the truth at `camera_from_desired`.
fn default_world() -> (avs_sim::TrueCamera, avs_sim::World) {
    let s = Scenario::load("default").unwrap();
    (s.true_camera(), s.world().unwrap())
}

fn no_limits() -> Saturation {
    Saturation {
        max_speed: 1e9,
        max_rate: 1e9,
    }
}

#[test]
fn zero_error_gives_zero_twist_for_every_controller() {
    let (camera, world) = default_world();
    let truth = Truth::new(&camera, &world, &Pose::identity());
    for kind in ControllerKind::ALL {
        let mut c = build(kind, &ControllerParams::default(), camera.width, camera.height);
        let cmd = c.command(&ideal::signals(&truth, SERVO), 1.0 / 30.0);
        assert!(
            cmd.twist.v.norm() < 1e-12 && cmd.twist.w.norm() < 1e-12,
            "{kind}: {:?}",
            cmd
        );
        assert_eq!(cmd.status, avs_core::control::CommandStatus::Ok, "{kind}");
    }
}

#[test]
fn adaptive_with_zero_estimates_turns_about_a_u_not_u() {
    let (camera, world) = default_world();
    // A pure rotation: x_f = 0.
    let pose = Pose::from_rotation_vector(Vec3::new(0.3, -0.5, 0.4), Vec3::zeros());
    let truth = Truth::new(&camera, &world, &pose);
    let signals = ideal::signals(&truth, SERVO);
    let gains = avs_core::control::AdaptiveGains {
        rotation: [1.5, 1.0, 0.5],
        translation: [0.7, 0.8, 0.9],
        // The law itself: the points of this view are near the border.
        view: avs_core::control::ViewGuard::NONE,
        ..Default::default()
    };
    let mut c = Adaptive::new(gains.clone(), no_limits(), camera.width, camera.height);
    let cmd = c.command(&signals, 1.0 / 30.0);
    // u_bar' along S A u (the controller's conditioned pixels), unit.
    let s = conditioning_for(camera.width, camera.height);
    let a = camera.true_intrinsics().matrix();
    let u_bar = (s.matrix() * a * truth.axis).normalize();
    let expected = Vec3::new(1.5 * u_bar[0], 1.0 * u_bar[1], 0.5 * u_bar[2]) * truth.theta;
    // 1e-9: u_bar is the SVD null vector of R_bar - I in raw pixels (entries up to ~1e3).
    assert!(
        (cmd.twist.w - expected).norm() < 1e-9,
        "{:?} vs {expected:?}",
        cmd.twist.w
    );
    // ... which is not a rotation about u: the true axis and S A u differ by several degrees.
    let angle = u_bar.angle(&truth.axis).to_degrees();
    assert!(angle > 5.0, "S A u and u only {angle} degrees apart");
    // With phi^ = 0, (39) is v_i = gamma_{6+i} e_vi' / alpha_1.
    let servo = truth.servo(SERVO);
    let ev = Vec3::new(servo.e_v[0] / s.scale, servo.e_v[1] / s.scale, servo.e_v[2]);
    let v = Vec3::new(0.7 * ev[0], 0.8 * ev[1], 0.9 * ev[2]) / servo.alpha;
    assert!((cmd.twist.v - v).norm() < 1e-12, "{:?} vs {v:?}", cmd.twist.v);
}

#[test]
fn the_gain_schedule_rescales_time_near_the_goal() {
    // The scheduled law's twist and its estimates' first step are k(|e|) times the
    // unscheduled law's, k the schedule's factor at |(theta_bar u_bar', e_v')|: about 2.5
    // at 0.3 degrees and 2 mm from the goal, 1 (within 1e-6) far away.
    let (camera, world) = default_world();
    let dt = 1.0 / 30.0;
    let s = conditioning_for(camera.width, camera.height);
    for (pose, k_range) in [
        (
            Pose::from_rotation_vector(Vec3::new(0.003, -0.002, 0.004), Vec3::new(0.002, -0.001, 0.001)),
            (2.0, 3.0),
        ),
        (
            Pose::from_rotation_vector(Vec3::new(0.2, -0.3, 0.6), Vec3::new(0.05, -0.04, 0.1)),
            (1.0, 1.0 + 1e-6),
        ),
    ] {
        let signals = ideal::signals(&Truth::new(&camera, &world, &pose), SERVO);
        let scheduled = avs_core::control::AdaptiveGains::default();
        let schedule = scheduled.schedule;
        let plain = avs_core::control::AdaptiveGains {
            schedule: avs_core::control::GainSchedule::NONE,
            ..scheduled.clone()
        };
        let mut a = Adaptive::new(scheduled, no_limits(), camera.width, camera.height);
        let mut b = Adaptive::new(plain, no_limits(), camera.width, camera.height);
        let (ca, cb) = (a.command(&signals, dt), b.command(&signals, dt));
        let u_c = s.apply(&signals.u_bar.unwrap());
        let e = u_c * (signals.theta_bar.unwrap() / u_c.norm());
        let ev = signals.e_v.unwrap();
        let e_v = Vec3::new(ev[0] / s.scale, ev[1] / s.scale, ev[2]);
        let k = schedule.factor(e.norm().hypot(e_v.norm()));
        assert!(k >= k_range.0 && k <= k_range.1, "k = {k}");
        assert!((ca.twist.v - cb.twist.v * k).norm() <= 1e-12 * ca.twist.v.norm());
        assert!((ca.twist.w - cb.twist.w * k).norm() <= 1e-12 * ca.twist.w.norm());
        // One Euler step from zero estimates: k times the unscheduled one.
        let (sa, sb) = (a.adaptive_state().unwrap(), b.adaptive_state().unwrap());
        assert!((sa.phi_norm() - k * sb.phi_norm()).abs() <= 1e-9 * sa.phi_norm());
        assert!((sa.eta_norm() - k * sb.eta_norm()).abs() <= 1e-9 * sa.eta_norm());
    }
}

#[test]
fn adaptive_estimates_take_one_euler_step_of_38_and_40_and_frozen_ones_do_not() {
    let (camera, world) = default_world();
    let pose = Pose::from_rotation_vector(Vec3::new(0.2, -0.3, 0.6), Vec3::new(0.05, -0.04, 0.1));
    let truth = Truth::new(&camera, &world, &pose);
    let signals = ideal::signals(&truth, SERVO);
    let gains = avs_core::control::AdaptiveGains::default();
    let dt = 0.02;
    let mut c = Adaptive::new(gains.clone(), no_limits(), camera.width, camera.height);
    let cmd = c.command(&signals, dt);
    let st = c.adaptive_state().unwrap().clone();
    let s = conditioning_for(camera.width, camera.height);
    let u_c = s.apply(&signals.u_bar.unwrap());
    let e = u_c * (signals.theta_bar.unwrap() / u_c.norm());
    let w = cmd.twist.w;
    let g = gains.eta_update;
    let eta = [-g[0] * e[1] * w[0], -g[1] * e[2] * w[0], -g[2] * e[2] * w[1]].map(|x| x * dt);
    for i in 0..3 {
        assert!((st.eta_hat[i] - eta[i]).abs() < 1e-15, "eta {i}");
    }
    let servo = truth.servo(SERVO);
    let p = s.point(&servo.point);
    let point = RegressorPoint {
        u: p[0],
        v: p[1],
        alpha: servo.alpha,
    };
    let y3 = regressors::y3(&point, &w);
    let ev3 = servo.e_v[2];
    for i in 0..5 {
        assert!((st.phi3_hat[i] - dt * gains.phi3_update[i] * y3[i] * ev3).abs() < 1e-15);
    }
    let y1 = regressors::y1(&point, cmd.twist.v[1], cmd.twist.v[2], &w);
    let ev1 = servo.e_v[0] / s.scale;
    for i in 0..15 {
        assert!((st.phi1_hat[i] - dt * gains.phi1_update[i] * y1[i] * ev1).abs() < 1e-15);
    }
    let mut frozen = Adaptive::frozen(gains.clone(), no_limits(), camera.width, camera.height);
    let cmd_frozen = frozen.command(&signals, dt);
    assert_eq!(cmd_frozen.twist, cmd.twist, "same law on the first frame");
    let fs = frozen.adaptive_state().unwrap();
    assert!(fs.eta_norm() == 0.0 && fs.phi_norm() == 0.0);
    // reset() returns to the initial estimates.
    c.reset();
    assert!(c.adaptive_state().unwrap().phi_norm() == 0.0);
}

/// The normalized true points of a truth (`A^-1 p`), and their depths.
fn normalized(camera: &avs_sim::TrueCamera, t: &Truth) -> Vec<Vec3> {
    t.points
        .iter()
        .map(|p| camera.true_intrinsics().inverse_matrix() * p.to_homogeneous())
        .collect()
}

fn true_baseline(camera: &avs_sim::TrueCamera, distance: f64) -> BaselineParams {
    BaselineParams {
        nominal: Some(NominalCalibration(*camera.true_intrinsics())),
        desired_depth: distance,
        gain: 0.8,
        depth: DepthEstimate::Current,
    }
}

#[test]
fn ibvs_with_the_true_calibration_is_the_textbook_law() {
    let (camera, world) = default_world();
    let pose = Pose::from_rotation_vector(Vec3::new(0.1, -0.2, 0.3), Vec3::new(0.05, -0.03, 0.15));
    let truth = Truth::new(&camera, &world, &pose);
    let mut c = Ibvs::new(true_baseline(&camera, 1.0), no_limits(), camera.width, camera.height);
    let cmd = c.command(&ideal::signals(&truth, SERVO), 1.0 / 30.0);
    // Reference: L from the true normalized points and depths, e = x - x*, v = -lambda L^+ e.
    let (x, xs) = (normalized(&camera, &truth), {
        let k = camera.true_intrinsics().inverse_matrix();
        truth
            .desired_points
            .iter()
            .map(|p| k * p.to_homogeneous())
            .collect::<Vec<_>>()
    });
    let mut l = nalgebra::DMatrix::zeros(8, 6);
    let mut e = nalgebra::DVector::zeros(8);
    for i in 0..4 {
        let (px, py, z) = (x[i][0], x[i][1], truth.depths[i]);
        let rows = [
            [-1.0 / z, 0.0, px / z, px * py, -(1.0 + px * px), py],
            [0.0, -1.0 / z, py / z, 1.0 + py * py, -px * py, -px],
        ];
        for (r, row) in rows.iter().enumerate() {
            for (k, v) in row.iter().enumerate() {
                l[(2 * i + r, k)] = *v;
            }
        }
        e[2 * i] = px - xs[i][0];
        e[2 * i + 1] = py - xs[i][1];
    }
    let xi = -(l.clone().pseudo_inverse(1e-12).unwrap() * &e) * 0.8;
    let got = [
        cmd.twist.v[0],
        cmd.twist.v[1],
        cmd.twist.v[2],
        cmd.twist.w[0],
        cmd.twist.w[1],
        cmd.twist.w[2],
    ];
    for k in 0..6 {
        assert!((got[k] - xi[k]).abs() < 1e-9, "component {k}: {} vs {}", got[k], xi[k]);
    }
    // And L predicts how the true features move under that twist (finite difference).
    let h = 1e-5;
    let moved = Truth::new(&camera, &world, &se3::integrate_twist(&pose, &cmd.twist, h));
    let x1 = normalized(&camera, &moved);
    let predicted = &l * &xi;
    for i in 0..4 {
        for r in 0..2 {
            let fd = (x1[i][r] - x[i][r]) / h;
            assert!(
                (fd - predicted[2 * i + r]).abs() < 1e-4 * (1.0 + fd.abs()),
                "point {i} row {r}"
            );
        }
    }
}

#[test]
fn two_half_d_with_the_true_calibration_is_the_textbook_law() {
    let (camera, world) = default_world();
    let pose = Pose::from_rotation_vector(Vec3::new(0.2, -0.3, 0.5), Vec3::new(0.08, -0.05, 0.2));
    let truth = Truth::new(&camera, &world, &pose);
    let lambda = 0.8;
    let mut c = TwoHalfD::new(true_baseline(&camera, 1.0), no_limits(), camera.width, camera.height);
    let cmd = c.command(&ideal::signals(&truth, SERVO), 1.0 / 30.0);
    // w = lambda theta u of the true R.
    let theta_u = so3::log(&pose.rotation);
    assert!((cmd.twist.w - theta_u * lambda).norm() < 1e-9, "{:?}", cmd.twist.w);
    // d/dt e_v = -lambda e_v and d/dt theta u = -lambda theta u (finite difference).
    let ev = |t: &Truth| {
        let servo = t.servo(SERVO);
        let k = camera.true_intrinsics().inverse_matrix();
        let (m, ms) = (k * servo.point.to_homogeneous(), k * servo.desired.to_homogeneous());
        Vec3::new(m[0] - ms[0], m[1] - ms[1], servo.e_v[2])
    };
    let h = 1e-5;
    let next = se3::integrate_twist(&pose, &cmd.twist, h);
    let moved = Truth::new(&camera, &world, &next);
    let rate = (ev(&moved) - ev(&truth)) / h;
    assert!((rate + ev(&truth) * lambda).norm() < 1e-4, "{rate:?}");
    let rate_w = (so3::log(&next.rotation) - theta_u) / h;
    assert!((rate_w + theta_u * lambda).norm() < 1e-4, "{rate_w:?}");
}

#[test]
fn invalid_signals_give_a_zero_twist_with_a_reason() {
    let (camera, world) = default_world();
    let truth = Truth::new(
        &camera,
        &world,
        &Pose::from_rotation_vector(Vec3::new(0.0, 0.0, 0.3), Vec3::zeros()),
    );
    let mut signals = ideal::signals(&truth, SERVO);
    signals.status = avs_core::signals::Status::NoTarget;
    signals.points = None;
    signals.g_n = None;
    for kind in ControllerKind::ALL {
        let mut c = build(kind, &ControllerParams::default(), camera.width, camera.height);
        let cmd = c.command(&signals, 1.0 / 30.0);
        assert_eq!(cmd.twist, Twist::zero(), "{kind}");
        assert!(
            matches!(cmd.status, avs_core::control::CommandStatus::Hold(ref why) if !why.is_empty()),
            "{kind}"
        );
    }
}

/// The hard cases of docs/design.md §6 (and the default scenario) on ideal measurement, with
/// every controller; the adaptive law must converge on all. Prints the table of
/// BENCHMARKS.md.
#[test]
fn hard_cases_on_ideal_measurement() {
    println!("| scenario | controller | converged | frames to converge | final points (px) | final rotation (deg) | final translation (m) | camera path (m) | straight line (m) | largest excursion outside the image (px) |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for name in ["default", "rot90-z", "rot180-z", "zoom", "visp-2.5d", "calib-50"] {
        for kind in ControllerKind::ALL {
            let s = Scenario::load(name).unwrap();
            let (summary, records) = run(s, kind);
            println!(
                "| {name} | {kind} | {} | {} | {:.2e} | {:.2e} | {:.2e} | {:.3} | {:.3} | {:.0} |",
                if summary.converged { "yes" } else { "no" },
                summary.frames_to_converge.map(|k| k.to_string()).unwrap_or("-".into()),
                summary.final_pixel_error_px,
                summary.final_rotation_error_deg,
                summary.final_translation_error_m,
                summary.path_length_m,
                summary.straight_line_m,
                summary.max_outside_px,
            );
            assert!(records.iter().all(|r| r.twist.iter().all(|x| x.is_finite())));
            if matches!(kind, ControllerKind::Adaptive) {
                assert!(summary.converged, "{name}: adaptive did not converge: {summary:?}");
            }
            if name == "rot180-z" && kind == ControllerKind::Ibvs {
                // Chaumette's conundrum: IBVS retreats along the optical axis and never turns.
                assert!(!summary.converged && summary.final_translation_error_m > 1.0);
                assert!(summary.final_rotation_error_deg > 179.0);
            }
        }
    }
}

/// The smallest distance of a true target point to the image border over a run, px
/// (negative: outside).
fn closest_to_border(s: &Scenario, records: &[FrameRecord]) -> f64 {
    let (world, camera) = (s.world().unwrap(), s.true_camera());
    let k = camera.true_intrinsics();
    let (w, h) = (camera.width as f64 - 1.0, camera.height as f64 - 1.0);
    records
        .iter()
        .flat_map(|r| {
            let camera_from_world = r.camera_from_desired * world.desired_from_world;
            world
                .target_points_in_world
                .iter()
                .map(move |o| k.project(&camera_from_world.transform_point(o)))
                .collect::<Vec<_>>()
        })
        .map(|p| p.u.min(p.v).min(w - p.u).min(h - p.v))
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn the_view_guard_keeps_a_study_start_in_the_image() {
    // Trial 29 of the seed-1 200-trial pixel study, run on ideal measurement: 54 degrees and 0.57 m from the goal, a short
    // (692 px) camera. Without the guard the early rotation, which phi^ = 0 does not yet
    // compensate, drags a corner 31 px out of the image (20 px per frame); with it the
    // corner stays 22 px inside. Both converge on ideal measurement, V_w never rising
    // (checked over many more runs above).
    let params = avs::study::StudyParams {
        trials: 200,
        controllers: vec![ControllerKind::Adaptive],
        measure: Measure::Pixels,
        seed: 1,
        duration_s: 30.0,
        anti_aliasing: avs_sim::AntiAliasing::Samples,
    };
    let trial = avs::study::Trial::draw(&params, 29).unwrap();
    let unguarded = trial.scenario(&params).unwrap();
    let mut guarded = unguarded.clone();
    guarded.controller.view_slow_margin = avs_core::control::ViewGuard::TENTH.slow_margin;
    let mut closest = Vec::new();
    for s in [unguarded, guarded] {
        let (summary, records) = run(s.clone(), ControllerKind::Adaptive);
        assert!(
            summary.converged,
            "guard margin {}: did not converge",
            s.controller.view_slow_margin
        );
        for step in lyapunov_steps(&s, &records) {
            assert!(step.dv_w <= step.delta_w + 1e-12 * step.v_w, "{step:?}");
            assert!(step.dv_v <= step.delta_v + 1e-12 * step.v_v, "{step:?}");
        }
        closest.push(closest_to_border(&s, &records));
    }
    assert!(closest[0] < -20.0, "without the guard: {:.1} px", closest[0]);
    assert!(closest[1] > 15.0, "with the guard: {:.1} px", closest[1]);
}
