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

pub mod plots;
mod record;
mod summary;

pub use record::{FrameRecord, LOG_HEADER};
pub use summary::{Criteria, Summary};

use avs_core::control::{self, Controller, ControllerKind, ControllerParams};
use avs_core::geometry::{se3, Pose};
use avs_core::signals::Signals;
use avs_sim::faults::{Delivery, FaultPlan};
use avs_sim::scenario::Scenario;
use avs_sim::{ideal, lyapunov, TrueCamera, Truth, World};
use avs_vision::overlay::Overlay;
use avs_vision::pipeline::{self, FrameOutput, Pipeline, StageTimes};
use std::time::Instant;

/// Where the controller's signals come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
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
    /// The desired view could not be taught from its rendered image.
    #[error("scenario '{0}': {1}")]
    Teach(String, String),
    /// The scenario's `[[faults]]` cannot be injected.
    #[error("scenario '{0}': {1}")]
    Faults(String, String),
    /// The observer failed (e.g. the log could not be written).
    #[error(transparent)]
    Observer(#[from] ObserverError),
}

/// What stopped an observer: what it writes to failed (a log, a frame, a video). The loop
/// ends with it as [`RunError::Observer`], its message the observer's own.
#[derive(Debug, thiserror::Error)]
#[error(transparent)]
pub struct ObserverError(Box<dyn std::error::Error + Send + Sync>);

impl ObserverError {
    /// An observer's failure: any error, or a message.
    pub fn new(error: impl Into<Box<dyn std::error::Error + Send + Sync>>) -> Self {
        Self(error.into())
    }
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
    /// Convergence criteria (by default those of the measure, see [`Criteria`]).
    pub criteria: Criteria,
    /// The point of `e_v` (the pipeline's default unless set).
    pub servo_point: avs_core::signals::ServoPoint,
}

impl RunSpec {
    /// The scenario's own parameters and the default criteria.
    pub fn new(scenario: Scenario, controller: ControllerKind, measure: Measure) -> Self {
        let params = scenario.controller_params();
        let criteria = Criteria::for_measure(measure, scenario.desired.distance_m, scenario.fps);
        Self {
            scenario,
            controller,
            measure,
            params,
            criteria,
            servo_point: avs_core::signals::ServoPoint::default(),
        }
    }
}

/// What is measured each frame: the oracle, or rendered pixels through the chain.
enum Measurement {
    Ideal,
    Pixels {
        pipeline: Box<Pipeline>,
        params: avs_sim::RenderParams,
        faults: FaultPlan,
        /// The last image the camera delivered (what a repeated frame repeats).
        last: Option<image::GrayImage>,
        /// The last radiance traced: a camera that holds still is not traced again.
        cache: Box<avs_sim::render::RadianceCache>,
    },
}

/// What a run reports to as it goes: every frame's record, and (if it asks, on pixel
/// measurement) every rendered frame with its overlay.
pub trait Observer {
    /// A frame's record, as soon as it is made.
    fn record(&mut self, record: &FrameRecord) -> Result<(), ObserverError>;
    /// Whether [`Observer::frame`] is wanted (rendering the overlay costs time).
    fn wants_frames(&self) -> bool {
        false
    }
    /// A rendered frame and what to draw on it.
    fn frame(&mut self, _index: usize, _image: &image::GrayImage, _overlay: &Overlay) -> Result<(), ObserverError> {
        Ok(())
    }
}

impl<F: FnMut(&FrameRecord) -> Result<(), ObserverError>> Observer for F {
    fn record(&mut self, record: &FrameRecord) -> Result<(), ObserverError> {
        self(record)
    }
}

/// Run the loop; `observer` receives every frame's record as soon as it is made.
///
/// Two seconds of the built-in default scenario, on the oracle's signals:
///
/// ```
/// use avs::closed_loop::{self, FrameRecord, Measure, RunSpec};
/// use avs_core::control::ControllerKind;
/// use avs_sim::scenario::Scenario;
///
/// let mut scenario = Scenario::load("default")?;
/// scenario.duration_s = 2.0;
/// let spec = RunSpec::new(scenario, ControllerKind::Adaptive, Measure::Ideal);
/// let mut point_errors = Vec::new();
/// let summary = closed_loop::run(&spec, &mut |r: &FrameRecord| {
///     point_errors.push(r.point_err_px);
///     Ok(())
/// })?;
/// assert_eq!(summary.frames, point_errors.len());
/// assert!(point_errors.last() < point_errors.first(), "the error decreased");
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn run(spec: &RunSpec, observer: &mut dyn Observer) -> Result<Summary, RunError> {
    let mut session = Session::new(spec)?;
    let mut records = Vec::with_capacity(spec.scenario.frames());
    for frame in 0..spec.scenario.frames() {
        let record = session.step(frame, observer)?;
        observer.record(&record)?;
        records.push(record);
    }
    Ok(Summary::from_records(spec, &session.camera, &session.world, &records))
}

/// A loop in progress: the world, the true camera and pose, the measurement and the
/// controller. [`run`] steps it through a scenario; a long run can also move the goal
/// ([`Session::set_desired`]).
pub(crate) struct Session {
    spec: RunSpec,
    world: World,
    camera: TrueCamera,
    measurement: Measurement,
    controller: Box<dyn Controller>,
    dt: f64,
    camera_from_desired: Pose,
    /// How many times the goal was moved (selects the desired image's noise).
    teachings: u64,
}

impl Session {
    /// Build the world, teach the desired view (pixels) and start at the initial pose.
    pub(crate) fn new(spec: &RunSpec) -> Result<Session, RunError> {
        let scenario = &spec.scenario;
        let world = scenario
            .world()
            .map_err(|e| RunError::World(scenario.name.clone(), e.to_string()))?;
        let camera = scenario.true_camera();
        let faults = FaultPlan::new(&scenario.faults, scenario.fps, &world)
            .map_err(|e| RunError::Faults(scenario.name.clone(), e.to_string()))?;
        let measurement = match spec.measure {
            Measure::Ideal if !faults.is_empty() => {
                return Err(RunError::Faults(
                    scenario.name.clone(),
                    "[[faults]] are injected in rendered frames: use --measure pixels".into(),
                ))
            }
            Measure::Ideal => Measurement::Ideal,
            Measure::Pixels => {
                let params = scenario.render_params();
                Measurement::Pixels {
                    pipeline: Box::new(teach(spec, &world, &camera, &params, 0)?),
                    params,
                    faults,
                    last: None,
                    cache: Default::default(),
                }
            }
        };
        Ok(Session {
            controller: control::build(spec.controller, &spec.params, camera.width, camera.height),
            dt: 1.0 / scenario.fps,
            camera_from_desired: scenario.initial_desired_from_camera().inverse(),
            spec: spec.clone(),
            world,
            camera,
            measurement,
            teachings: 0,
        })
    }

    /// One frame: measure, command, move. The record is not sent to `observer` (the
    /// caller does, so it can add to it); rendered frames are.
    pub(crate) fn step(&mut self, frame: usize, observer: &mut dyn Observer) -> Result<FrameRecord, RunError> {
        let (spec, camera, world) = (&self.spec, &self.camera, &self.world);
        let truth = Truth::new(camera, world, &self.camera_from_desired);
        let place = Place {
            camera,
            world,
            camera_from_desired: &self.camera_from_desired,
        };
        let mut measured = self
            .measurement
            .measure(frame, &truth, &place, spec.servo_point, observer.wants_frames());
        // The Lyapunov values of this frame, with the estimates the command is computed from.
        let controller = self.controller.as_mut();
        let (v_w, v_v) = lyapunov_values(controller, &truth, spec, camera);
        let estimates = controller.adaptive_state().map(|s| (s.eta_norm(), s.phi_norm()));
        let t0 = Instant::now();
        let command = controller.command(&measured.signals, self.dt);
        measured.times.control = Some(t0.elapsed().as_secs_f64() * 1e3);
        if let Some((image, out)) = &measured.shown {
            self.measurement.show(frame, image, out, &command, observer)?;
        }
        let mut record = FrameRecord::new(
            frame,
            frame as f64 * self.dt,
            &truth,
            &measured.signals,
            &command,
            estimates,
            (v_w, v_v),
            measured.times,
            camera,
            spec.servo_point,
        );
        record.vanishing = measured.vanishing;
        record.fault = measured.fault;
        self.camera_from_desired = se3::integrate_twist(&self.camera_from_desired, &command.twist, self.dt);
        Ok(record)
    }

    /// Move the goal to `desired_from_world` without moving the camera: on pixels the new
    /// desired view is rendered and taught (a new reference for the pipeline); the
    /// controller keeps its state (the adaptive estimates go on from where they are).
    pub(crate) fn set_desired(&mut self, desired_from_world: Pose) -> Result<(), RunError> {
        let camera_from_world = self.camera_from_desired * self.world.desired_from_world;
        let mut world = self.world.clone();
        world.desired_from_world = desired_from_world;
        self.teachings += 1;
        if let Measurement::Pixels {
            pipeline,
            params,
            last,
            cache,
            ..
        } = &mut self.measurement
        {
            **pipeline = teach(&self.spec, &world, &self.camera, params, self.teachings)?;
            *last = None;
            cache.clear();
        }
        self.world = world;
        self.camera_from_desired = camera_from_world * desired_from_world.inverse();
        Ok(())
    }

    /// The world (its `desired_from_world` is the current goal).
    pub(crate) fn world(&self) -> &World {
        &self.world
    }

    /// The true camera (simulator side).
    pub(crate) fn camera(&self) -> &TrueCamera {
        &self.camera
    }
}

/// Frames of the still camera at the goal whose mean is taught: a single desired frame's
/// noise would move the goal (`avs_vision::pipeline::mean_frame`).
pub const TEACH_FRAMES: u64 = 16;

/// Teach the pipeline the desired view of `world` from the mean of [`TEACH_FRAMES`] of its
/// rendered images (`teaching` selects their noise realizations: 0 for a scenario's own
/// goal, `k` for the goal moved the `k`-th time; none is a run frame's).
fn teach(
    spec: &RunSpec,
    world: &World,
    camera: &TrueCamera,
    params: &avs_sim::RenderParams,
    teaching: u64,
) -> Result<Pipeline, RunError> {
    let indices: Vec<u64> = (0..TEACH_FRAMES)
        .map(|k| u64::MAX - (teaching * TEACH_FRAMES + k))
        .collect();
    let frames = avs_sim::render_still(world, camera, &world.desired_from_world, params, &indices);
    let desired =
        pipeline::mean_frame(&frames).map_err(|e| RunError::Teach(spec.scenario.name.clone(), e.to_string()))?;
    let mut stages = pipeline::Params::default();
    stages.signals.servo_point = spec.servo_point;
    Pipeline::teach(&desired, &spec.scenario.target_prior(), None, stages)
        .map(|(pipeline, _)| pipeline)
        .map_err(|e| RunError::Teach(spec.scenario.name.clone(), e.to_string()))
}

/// Where the camera is: the world, the true camera and its pose relative to the goal.
struct Place<'a> {
    camera: &'a TrueCamera,
    world: &'a World,
    camera_from_desired: &'a Pose,
}

/// What one frame measured.
struct Measured {
    signals: Signals,
    times: StageTimes,
    /// The vanishing stage's summary ([`vanishing_summary`]; pixels, with a frame).
    vanishing: Option<(&'static str, usize, bool)>,
    /// The injected faults of the frame (`+`-joined; empty if none).
    fault: String,
    /// The delivered image and the pipeline's output, kept when the observer wants frames.
    shown: Option<(image::GrayImage, FrameOutput)>,
}

impl Measured {
    /// Signals without anything else (ideal measurement).
    fn signals(signals: Signals, times: StageTimes) -> Self {
        Measured {
            signals,
            times,
            vanishing: None,
            fault: String::new(),
            shown: None,
        }
    }
}

impl Measurement {
    /// Measure frame `frame`: the oracle's signals, or the frame the camera delivers
    /// (faults injected) through the pipeline.
    fn measure(
        &mut self,
        frame: usize,
        truth: &Truth,
        place: &Place,
        servo_point: avs_core::signals::ServoPoint,
        wants_frames: bool,
    ) -> Measured {
        let Measurement::Pixels {
            pipeline,
            params,
            faults,
            last,
            cache,
        } = self
        else {
            return Measured::signals(ideal::signals(truth, servo_point), StageTimes::default());
        };
        let t0 = Instant::now();
        let camera_from_world = *place.camera_from_desired * place.world.desired_from_world;
        let fault = faults.label(frame);
        let delivered = match faults.deliver(
            frame,
            (place.world, place.camera),
            &camera_from_world,
            (params, frame as u64 + 1),
            cache,
        ) {
            Delivery::Frame(image) => Some(image),
            Delivery::Repeat => last.clone(),
            Delivery::Dropped => None,
        };
        let render_ms = t0.elapsed().as_secs_f64() * 1e3;
        let Some(image) = delivered else {
            let mut measured = Measured::signals(
                no_frame_signals(pipeline, servo_point),
                StageTimes {
                    render: Some(render_ms),
                    ..StageTimes::default()
                },
            );
            measured.fault = fault;
            return measured;
        };
        let out = pipeline.process(&image);
        let measured = Measured {
            signals: out.signals.clone(),
            times: StageTimes {
                render: Some(render_ms),
                ..out.times
            },
            vanishing: out.vanishing.as_ref().map(vanishing_summary),
            fault,
            shown: wants_frames.then(|| (image.clone(), out)),
        };
        *last = Some(image);
        measured
    }

    /// Show a rendered frame to `observer`, with what the pipeline found and the command.
    fn show(
        &self,
        frame: usize,
        image: &image::GrayImage,
        out: &FrameOutput,
        command: &control::Command,
        observer: &mut dyn Observer,
    ) -> Result<(), ObserverError> {
        let Measurement::Pixels { pipeline, .. } = self else {
            return Ok(());
        };
        let conditioning = pipeline.vanishing_reference().map(|r| r.conditioning);
        let overlay = Overlay::from_frame(out, pipeline.desired_points(), conditioning.as_ref(), command);
        observer.frame(frame, image, &overlay)
    }
}

/// The signals of a frame the camera did not deliver: none, for want of a frame.
fn no_frame_signals(pipeline: &Pipeline, servo_point: avs_core::signals::ServoPoint) -> Signals {
    let params = avs_core::signals::Params {
        servo_point,
        ..Default::default()
    };
    let status = avs_core::signals::Status::NoFrame("the camera delivered no frame".into());
    Signals::unavailable(pipeline.desired_points(), status, &params)
}

/// `(V_w, V_v)` of this frame from the truth and the controller's estimates (adaptive
/// controllers only).
fn lyapunov_values(
    controller: &dyn Controller,
    truth: &Truth,
    spec: &RunSpec,
    camera: &TrueCamera,
) -> (Option<f64>, Option<f64>) {
    match controller.adaptive_state() {
        Some(state) => {
            let (a, b) = lyapunov::values(truth, spec.servo_point, camera, state, &spec.params.adaptive);
            (Some(a), Some(b))
        }
        None => (None, None),
    }
}

/// `(mode, matched families, tracked)` of a vanishing-stage result.
fn vanishing_summary(v: &avs_vision::vanishing::FrameResult) -> (&'static str, usize, bool) {
    let mode = match &v.estimate {
        Ok(e) => match e.mode {
            avs_vision::vanishing::Mode::Paper => "a",
            avs_vision::vanishing::Mode::Plane => "b",
            avs_vision::vanishing::Mode::Single => "c",
        },
        Err(_) => "",
    };
    (mode, v.pairs().len(), v.tracked)
}
