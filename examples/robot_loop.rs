//! Drive your own robot loop with the pipeline and the adaptive controller.
//!
//! ```text
//! cargo run --release --example robot_loop
//! ```
//!
//! The loop is the whole job:
//!
//! ```text
//! teach: desired = mean_frame(16 x robot.camera_at_goal()); pipeline = Pipeline::teach(desired)
//! loop { frame = robot.camera(); out = pipeline.process(frame);
//!        twist = controller.command(out.signals); robot.send_twist(twist, dt) }
//! ```
//!
//! The robot and its camera here are a stand-in, [`SimulatedRobot`], built from avs-sim's
//! default scenario: a true camera (intrinsics `a = [1040, 12, 980, 352, 218]`), the world
//! and the renderer. **It is the part you replace with your own hardware**: a camera that
//! gives 8-bit gray frames and an arm that moves its camera by a twist given in the
//! camera frame. Only the stand-in knows the true intrinsics; the pipeline and the
//! controller are told nothing about the camera but its image size.
//!
//! Every [`PRINT_EVERY`] frames the measured image error is printed (the largest distance
//! of a target point from its desired position, pixels). The run converges when that
//! error stays below [`CONVERGED_PX`] for [`SETTLE_FRAMES`] consecutive frames: it then
//! prints a last line and exits 0. If it has not converged after [`BUDGET_S`] seconds of
//! robot time, it exits 1.

use avs_core::control::{self, CommandStatus, ControllerKind, ControllerParams};
use avs_core::geometry::Twist;
use avs_core::signals::{Signals, Status};
use avs_vision::fiducial::TargetPrior;
use avs_vision::pipeline::{mean_frame, Params, Pipeline};
use std::process::ExitCode;

/// Converged: every target point within this distance of its desired position, pixels.
const CONVERGED_PX: f64 = 0.1;
/// ... for this many consecutive frames (1 s at 30 frames/s).
const SETTLE_FRAMES: usize = 30;
/// Print the image error every this many frames.
const PRINT_EVERY: usize = 15;
/// Give up after this much robot time, seconds.
const BUDGET_S: f64 = 12.0;

/// The measured image error of a frame: `max_i |p_i - p_i*|`, pixels (`None`: the
/// target points were not measured).
fn image_error(signals: &Signals) -> Option<f64> {
    let points = signals.points.as_ref()?;
    let distances = points
        .iter()
        .zip(&signals.desired_points)
        .map(|(p, d)| (p.u - d.u).hypot(p.v - d.v));
    Some(distances.fold(0.0, f64::max))
}

fn main() -> ExitCode {
    // The stand-in for your robot and camera (see below).
    let mut robot = match SimulatedRobot::new() {
        Ok(robot) => robot,
        Err(why) => {
            eprintln!("robot_loop: {why}");
            return ExitCode::FAILURE;
        }
    };
    let dt = robot.frame_period_s();

    // Teach once, at the goal: put the camera where it must end and grab a few frames.
    // Their mean keeps one frame's sensor noise out of the goal.
    let still: Vec<image::GrayImage> = (0..avs::closed_loop::TEACH_FRAMES)
        .map(|k| robot.camera_at_goal(k))
        .collect();
    let desired = match mean_frame(&still) {
        Ok(mean) => mean,
        Err(e) => {
            eprintln!("robot_loop: {e}");
            return ExitCode::FAILURE;
        }
    };
    let (mut pipeline, taught) = match Pipeline::teach(&desired, &TargetPrior::Auto, None, Params::default()) {
        Ok(taught) => taught,
        Err(e) => {
            eprintln!("robot_loop: {e}");
            return ExitCode::FAILURE;
        }
    };
    println!("taught {}", taught.model.describe());

    // The adaptive law knows the image size and its gains, nothing about the camera.
    let (width, height) = pipeline.size();
    let mut controller = control::build(ControllerKind::Adaptive, &ControllerParams::default(), width, height);

    let budget_frames = (BUDGET_S / dt).round() as usize;
    let mut settled = 0;
    let mut last_error = f64::NAN;
    for frame in 0..budget_frames {
        let image = robot.camera();
        let out = pipeline.process(&image); // fiducial -> vanishing -> signals
        let command = controller.command(&out.signals, dt);
        robot.send_twist(&command.twist, dt); // camera frame, m/s and rad/s
        if let CommandStatus::Hold(why) = &command.status {
            // Zero twist: nothing valid was measured in this frame.
            eprintln!("frame {frame}: hold: {why}");
        }

        let error = image_error(&out.signals);
        last_error = error.unwrap_or(f64::NAN);
        let valid = out.signals.status == Status::Valid;
        settled = if valid && error.is_some_and(|e| e < CONVERGED_PX) {
            settled + 1
        } else {
            0
        };
        let t = frame as f64 * dt;
        if frame % PRINT_EVERY == 0 {
            println!(
                "frame {frame:4}  t {t:5.2} s  image error {last_error:9.4} px  {:<12} |v| {:.4} m/s  |w| {:.3} deg/s",
                out.signals.status.label(),
                command.twist.v.norm(),
                command.twist.w.norm().to_degrees()
            );
        }
        if settled >= SETTLE_FRAMES {
            let (metres, degrees) = robot.true_error();
            println!(
                "converged at frame {frame} (t = {t:.2} s): image error {last_error:.4} px \
                 (below {CONVERGED_PX} px for {SETTLE_FRAMES} frames); \
                 the stand-in's truth: {:.3} mm, {degrees:.4} deg from the goal",
                metres * 1e3
            );
            return ExitCode::SUCCESS;
        }
    }
    println!("not converged within {BUDGET_S} s: image error {last_error:.4} px");
    ExitCode::FAILURE
}

// ---------------------------------------------------------------------------------------
// The stand-in: replace everything below with your robot and camera.
// ---------------------------------------------------------------------------------------

/// A simulated robot holding a camera, from avs-sim's built-in `default` scenario: the true
/// camera (with the intrinsics nobody else sees), the world and the renderer, and the true
/// pose of the camera. Replace it with your own hardware.
struct SimulatedRobot {
    world: avs_sim::World,
    camera: avs_sim::TrueCamera,
    render: avs_sim::RenderParams,
    /// The true pose of the camera relative to the goal.
    camera_from_desired: avs_core::geometry::Pose,
    fps: f64,
    /// Frames grabbed so far (each gets its own sensor noise).
    frames: u64,
}

impl SimulatedRobot {
    /// The default scenario, at its initial pose (0.31 m and 45 deg from the goal).
    fn new() -> Result<SimulatedRobot, String> {
        let scenario = avs_sim::scenario::Scenario::load("default").map_err(|e| e.to_string())?;
        Ok(SimulatedRobot {
            world: scenario.world().map_err(|e| e.to_string())?,
            camera: scenario.true_camera(),
            render: scenario.render_params(),
            camera_from_desired: scenario.initial_desired_from_camera().inverse(),
            fps: scenario.fps,
            frames: 0,
        })
    }

    /// Time between two frames, seconds.
    fn frame_period_s(&self) -> f64 {
        1.0 / self.fps
    }

    /// The `k`-th frame taken with the camera held at the goal (on a real robot: jog it
    /// there, grab frames); its sensor noise is none of the run's frames'.
    fn camera_at_goal(&self, k: u64) -> image::GrayImage {
        avs_sim::render(
            &self.world,
            &self.camera,
            &self.world.desired_from_world,
            &self.render,
            u64::MAX - k,
        )
    }

    /// The camera's next frame, 8-bit gray.
    fn camera(&mut self) -> image::GrayImage {
        self.frames += 1;
        let camera_from_world = self.camera_from_desired * self.world.desired_from_world;
        avs_sim::render(&self.world, &self.camera, &camera_from_world, &self.render, self.frames)
    }

    /// Move the camera with `twist` (camera frame, m/s and rad/s) for `dt` seconds.
    fn send_twist(&mut self, twist: &Twist, dt: f64) {
        self.camera_from_desired = avs_core::geometry::se3::integrate_twist(&self.camera_from_desired, twist, dt);
    }

    /// What only a simulator knows: the distance (m) and angle (deg) to the goal.
    fn true_error(&self) -> (f64, f64) {
        let rotation = avs_core::geometry::so3::log(&self.camera_from_desired.rotation);
        (
            self.camera_from_desired.translation.norm(),
            rotation.norm().to_degrees(),
        )
    }
}
