//! The closed loop of a scenario: measure, command, move, repeat.
//!
//! ```text
//!  pose (truth) --> Truth (oracle) --+--> ideal::signals          (--measure ideal)
//!                                    +--> render -> pipeline      (--measure pixels)
//!                 Signals --> Controller --> twist --> integrate_twist(pose, twist, dt)
//! ```
//!
//! Per frame a [`FrameRecord`] (the `log.csv` row) goes to an observer as soon as it is
//! made, so nothing is lost when a run is interrupted; the [`Summary`] (`summary.json`)
//! follows at the end. Convergence is judged on the truth ([`Criteria`]).

mod record;
mod summary;

pub use record::{FrameRecord, LOG_HEADER};
pub use summary::{Criteria, Summary};

use crate::control::{self, Controller, ControllerKind, ControllerParams};
use crate::geometry::{se3, Pose};
use crate::scenario::Scenario;
use crate::signals::Signals;
use crate::sim::{ideal, lyapunov, TrueCamera, Truth, World};
use std::time::Instant;

/// Where the controller's signals come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Measure {
    /// The oracle's exact signals (no rendering).
    Ideal,
    /// Rendered frames through the pixel pipeline.
    Pixels,
}

impl Measure {
    /// The command-line name.
    pub fn name(&self) -> &'static str {
        match self {
            Measure::Ideal => "ideal",
            Measure::Pixels => "pixels",
        }
    }
}

/// What can stop a run before it starts.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The scenario's world cannot be built.
    #[error("scenario '{0}': {1}")]
    World(String, String),
    /// The measurement is not available.
    #[error("{0}")]
    Unsupported(String),
    /// The observer failed (e.g. the log could not be written).
    #[error("{0}")]
    Observer(String),
}

/// Milliseconds spent per stage in a frame (`None`: the stage did not run).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    /// Target detection and tracking.
    pub detect: Option<f64>,
    /// Vanishing points and `R_bar`.
    pub vanishing: Option<f64>,
    /// Homography and signals.
    pub signals: Option<f64>,
    /// The controller.
    pub control: Option<f64>,
    /// Rendering.
    pub render: Option<f64>,
}

/// One closed-loop run.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// The scenario.
    pub scenario: Scenario,
    /// The control law.
    pub controller: ControllerKind,
    /// Ideal or pixel measurement.
    pub measure: Measure,
    /// Controller parameters (by default the scenario's).
    pub params: ControllerParams,
    /// Convergence criteria (by default [`Criteria::for_measure`]).
    pub criteria: Criteria,
}

impl RunSpec {
    /// The scenario's own parameters and the default criteria.
    pub fn new(scenario: Scenario, controller: ControllerKind, measure: Measure) -> Self {
        let params = scenario.controller_params();
        let criteria = Criteria::for_measure(measure, scenario.desired.distance_m);
        Self {
            scenario,
            controller,
            measure,
            params,
            criteria,
        }
    }
}

/// Run the loop; `observer` receives every frame's record as soon as it is made.
pub fn run(spec: &RunSpec, observer: &mut dyn FnMut(&FrameRecord) -> Result<(), String>) -> Result<Summary, RunError> {
    let scenario = &spec.scenario;
    let world = scenario
        .world()
        .map_err(|e| RunError::World(scenario.name.clone(), e.to_string()))?;
    let camera = scenario.true_camera();
    if spec.measure == Measure::Pixels {
        return Err(RunError::Unsupported(
            "pixel measurement is not available in this build; use --measure ideal".into(),
        ));
    }
    let mut controller = control::build(spec.controller, &spec.params, camera.width, camera.height);
    let dt = 1.0 / scenario.fps;
    let mut camera_from_desired = scenario.initial_desired_from_camera().inverse();
    let mut records = Vec::with_capacity(scenario.frames());
    for frame in 0..scenario.frames() {
        let record = step(
            frame,
            dt,
            &camera,
            &world,
            &mut camera_from_desired,
            controller.as_mut(),
            spec,
        );
        observer(&record).map_err(RunError::Observer)?;
        records.push(record);
    }
    Ok(Summary::from_records(spec, &camera, &records))
}

fn step(
    frame: usize,
    dt: f64,
    camera: &TrueCamera,
    world: &World,
    camera_from_desired: &mut Pose,
    controller: &mut dyn Controller,
    spec: &RunSpec,
) -> FrameRecord {
    let truth = Truth::new(camera, world, camera_from_desired);
    let signals: Signals = ideal::signals(&truth);
    let times = StageTimes::default();
    // The Lyapunov values of this frame, with the estimates the command is computed from.
    let (v_w, v_v) = match controller.adaptive_state() {
        Some(state) => {
            let (a, b) = lyapunov::values(&truth, camera, state, &spec.params.adaptive);
            (Some(a), Some(b))
        }
        None => (None, None),
    };
    let estimates = controller.adaptive_state().map(|s| (s.eta_norm(), s.phi_norm()));
    let t0 = Instant::now();
    let command = controller.command(&signals, dt);
    let times = StageTimes {
        control: Some(t0.elapsed().as_secs_f64() * 1e3),
        ..times
    };
    let record = FrameRecord::new(
        frame,
        frame as f64 * dt,
        &truth,
        &signals,
        &command,
        estimates,
        (v_w, v_v),
        times,
        camera,
    );
    *camera_from_desired = se3::integrate_twist(camera_from_desired, &command.twist, dt);
    record
}
