//! Scenario files: TOML, strict. Unknown keys and out-of-range values are errors naming
//! the key. Every key except the `[camera]` table has a default (see the README).

use crate::faults::Fault;
use crate::render::{AntiAliasing, RenderParams};
use crate::trajectory;
use crate::world::{Layout, TargetKind, TargetSpec, World, WorldSpec};
use crate::TrueCamera;
pub use avs_core::design::{
    DesignError, LayoutShape, MarkerDictionary, PolarityChoice, Purpose, TargetDesign, TargetKindName,
};
use avs_core::geometry::{Pose, Vec3};
use avs_vision::bridge::aruco::MarkerError;
use serde::Deserialize;
use std::path::Path;

mod validate;

/// Built-in scenarios, embedded in the binary: `(name, TOML text)`.
pub const BUILTIN: &[(&str, &str)] = &[
    ("default", include_str!("../../scenarios/default.toml")),
    ("marker", include_str!("../../scenarios/marker.toml")),
    ("plate", include_str!("../../scenarios/plate.toml")),
    ("rot90-z", include_str!("../../scenarios/rot90-z.toml")),
    ("rot180-z", include_str!("../../scenarios/rot180-z.toml")),
    ("zoom", include_str!("../../scenarios/zoom.toml")),
    ("visp-2.5d", include_str!("../../scenarios/visp-2.5d.toml")),
    ("calib-50", include_str!("../../scenarios/calib-50.toml")),
    ("faults-track", include_str!("../../scenarios/faults-track.toml")),
    ("faults-image", include_str!("../../scenarios/faults-image.toml")),
];

/// What can go wrong with a scenario.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// Neither a built-in name nor a readable file.
    #[error("scenario '{0}': not a built-in scenario ({1}) and not a readable file")]
    NotFound(String, String),
    /// A target description that is no readable file.
    #[error("target '{0}': not auto, disks or marker, and not a readable file")]
    TargetNotFound(String),
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// TOML syntax, unknown key, missing key or wrong type (the message names the key).
    #[error("{origin}: {message}")]
    Parse {
        /// File or built-in name.
        origin: String,
        /// The TOML parser's message, with line and key.
        message: String,
    },
    /// A target design that is not valid (the message names the key).
    #[error("{origin}: {source}")]
    Design {
        /// File or built-in name.
        origin: String,
        /// What is wrong.
        source: DesignError,
    },
    /// A value out of its range.
    #[error("{origin}: key '{key}' = {value}: {expected}")]
    Range {
        /// File or built-in name.
        origin: String,
        /// Dotted key, e.g. `camera.a[0]`.
        key: String,
        /// The value found.
        value: String,
        /// What is allowed.
        expected: String,
    },
}

/// A whole scenario.
///
/// ```
/// use avs_sim::scenario::Scenario;
///
/// let scenario = Scenario::load("default")?;
/// assert_eq!(scenario.frames(), 360); // 30 fps for 12 s
/// let world = scenario.world()?;
/// // Four target points, all in front of the desired camera, on a plane 1 m away.
/// let (_, d) = world.target_plane_in_desired();
/// assert!((d - scenario.desired.distance_m).abs() < 1e-12);
/// for o in &world.target_points_in_world {
///     assert!(world.desired_from_world.transform_point(o)[2] > 0.0);
/// }
/// assert_eq!(world.target_points_in_world.len(), 4);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name (defaults to the file stem or built-in name).
    #[serde(default)]
    pub name: String,
    /// Frames per second.
    #[serde(default = "defaults::fps")]
    pub fps: f64,
    /// Duration in seconds.
    #[serde(default = "defaults::duration")]
    pub duration_s: f64,
    /// Seed of everything random (clutter, noise, lighting).
    #[serde(default = "defaults::seed")]
    pub seed: u64,
    /// The true camera (required).
    pub camera: CameraSection,
    /// The desired pose.
    #[serde(default)]
    pub desired: DesiredSection,
    /// The initial pose.
    #[serde(default)]
    pub initial: InitialSection,
    /// The target's design (rendered: a definite polarity; an absent `marker_id` is 0).
    #[serde(default)]
    pub target: TargetDesign,
    /// The world around the target.
    #[serde(default)]
    pub world: WorldSection,
    /// Rendering and sensor.
    #[serde(default)]
    pub render: RenderSection,
    /// Gains and limits of the adaptive controller (and the limits of every controller).
    #[serde(default)]
    pub controller: ControllerSection,
    /// What the baselines are told: a nominal calibration and desired depth.
    #[serde(default)]
    pub baseline: BaselineSection,
    /// Faults injected in the rendered frames (`[[faults]]`, pixel measurement only).
    #[serde(default)]
    pub faults: Vec<Fault>,
}

/// A diagonal gain matrix: one number for every entry, or one number per entry.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum Diagonal {
    /// The same value on the whole diagonal.
    Scalar(f64),
    /// One value per entry.
    Entries(Vec<f64>),
}

impl Diagonal {
    fn to_array<const N: usize>(&self) -> Option<[f64; N]> {
        match self {
            Diagonal::Scalar(x) => Some([*x; N]),
            Diagonal::Entries(v) => v.as_slice().try_into().ok(),
        }
    }

    /// The numbers given: one for [`Diagonal::Scalar`].
    fn as_slice(&self) -> &[f64] {
        match self {
            Diagonal::Scalar(x) => std::slice::from_ref(x),
            Diagonal::Entries(v) => v,
        }
    }
}

/// `[controller]`: the paper's gains (37)-(40) and the velocity limits. See the README.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerSection {
    /// `gamma_1..3` of (37), 1/s.
    pub rotation_gains: [f64; 3],
    /// `gamma_4..6` of (38).
    pub eta_update_gains: [f64; 3],
    /// `gamma_7..9` of (39).
    pub translation_gains: [f64; 3],
    /// Diagonal of `Gamma_1` (15 entries) of (40).
    pub phi1_update_gains: Diagonal,
    /// Diagonal of `Gamma_2` (13 entries).
    pub phi2_update_gains: Diagonal,
    /// Diagonal of `Gamma_3` (5 entries).
    pub phi3_update_gains: Diagonal,
    /// Initial `eta^`.
    pub eta_initial: [f64; 3],
    /// Initial `phi^_1` (15 numbers; default zero).
    pub phi1_initial: Option<Vec<f64>>,
    /// Initial `phi^_2` (13 numbers; default zero).
    pub phi2_initial: Option<Vec<f64>>,
    /// Initial `phi^_3` (5 numbers; default zero).
    pub phi3_initial: Option<Vec<f64>>,
    /// Largest camera speed, m/s.
    pub max_speed_m_s: f64,
    /// Largest camera rotation rate, degrees/s.
    pub max_rate_deg_s: f64,
    /// The gain schedule's factor at the goal, `k_0` (1: none).
    pub schedule_at_goal: f64,
    /// The error at which the schedule's factor is halfway to 1, `e_half`.
    pub schedule_half_error: f64,
    /// The view guard's slowing margin, a fraction of the shorter image side (0, the
    /// default: no guard).
    pub view_slow_margin: f64,
    /// The view guard's margin of the least factor (below `view_slow_margin`).
    pub view_stop_margin: f64,
    /// The view guard's least factor on the rotation, in (0, 1].
    pub view_least_factor: f64,
}

impl Default for ControllerSection {
    fn default() -> Self {
        let g = avs_core::control::AdaptiveGains::default();
        let s = avs_core::control::Saturation::default();
        Self {
            schedule_at_goal: g.schedule.at_goal,
            schedule_half_error: g.schedule.half_error,
            // Off unless a margin is given; then the measured stop margin and factor.
            view_slow_margin: g.view.slow_margin,
            view_stop_margin: avs_core::control::ViewGuard::TENTH.stop_margin,
            view_least_factor: avs_core::control::ViewGuard::TENTH.least_factor,
            rotation_gains: g.rotation,
            eta_update_gains: g.eta_update,
            translation_gains: g.translation,
            phi1_update_gains: Diagonal::Scalar(g.phi1_update[0]),
            phi2_update_gains: Diagonal::Scalar(g.phi2_update[0]),
            phi3_update_gains: Diagonal::Scalar(g.phi3_update[0]),
            eta_initial: g.eta0,
            phi1_initial: None,
            phi2_initial: None,
            phi3_initial: None,
            max_speed_m_s: s.max_speed,
            max_rate_deg_s: s.max_rate.to_degrees(),
        }
    }
}

/// `[baseline]`: the nominal guesses of the baselines (IBVS, 2.5D), wrong by default.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct BaselineSection {
    /// `A_hat = [a1, a2, a3, a4, a5]`; default: focal `1.25 x width`, no skew, image centre.
    pub a_hat: Option<[f64; 5]>,
    /// `Z_hat*`, metres; default `1.25 x desired.distance_m`.
    pub desired_depth_m: Option<f64>,
    /// Proportional gain `lambda`, 1/s.
    pub gain: f64,
    /// IBVS interaction matrix depths: `current`, `desired` or `mean`.
    pub depth: avs_core::control::DepthEstimate,
}

impl Default for BaselineSection {
    fn default() -> Self {
        let b = avs_core::control::BaselineParams::default();
        Self {
            a_hat: None,
            desired_depth_m: None,
            gain: b.gain,
            depth: b.depth,
        }
    }
}

/// `[camera]`: the TRUE camera, `A = [[a1, a2, a4], [0, a3, a5], [0, 0, 1]]`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraSection {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// `[a1, a2, a3, a4, a5]`.
    pub a: [f64; 5],
}

/// `[desired]`: on the target's normal, looking at its centre, then turned.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DesiredSection {
    /// Distance to the target plane, metres.
    pub distance_m: f64,
    /// Rotation vector about the camera's own axes, degrees.
    pub rotation_deg: [f64; 3],
}

/// `[initial]`: the camera frame `F` seen from `F*`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct InitialSection {
    /// Origin of `F` in `F*` coordinates, metres.
    pub position_m: [f64; 3],
    /// Rotation vector of `F` relative to `F*`, degrees.
    pub rotation_deg: [f64; 3],
}

/// `[world]`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct WorldSection {
    /// `alcove` or `plate`.
    pub layout: Layout,
    /// How much dimensions, periods and grays vary with the seed, `0..=1`.
    pub variation: f64,
}

/// `[render]`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RenderSection {
    /// Additive Gaussian noise, gray levels.
    pub noise_sigma: f64,
    /// Gaussian PSF sigma, pixels.
    pub blur_sigma_px: f64,
    /// Anti-aliasing samples for edge pixels, `1..=1024`.
    pub samples_per_pixel: u32,
    /// Distractor density, `0` (none) to `1`.
    pub clutter: f64,
    /// Signal-dependent noise, variance per gray level.
    pub shot_noise: f64,
    /// Gain.
    pub gain: f64,
    /// Offset, gray levels.
    pub offset: f64,
    /// Vignetting strength `0..=0.9`.
    pub vignetting: f64,
    /// Uneven light amplitude `0..=0.9`.
    pub uneven_light: f64,
    /// `samples` or `exact-area` ([`crate::render::AntiAliasing`]).
    pub anti_aliasing: AntiAliasing,
}

fn initial_or<const N: usize>(given: &Option<Vec<f64>>, default: [f64; N]) -> [f64; N] {
    given
        .as_deref()
        .and_then(|v| <[f64; N]>::try_from(v).ok())
        .unwrap_or(default)
}

/// The defaults of keys a scenario may leave out (those of `[controller]` and `[baseline]`
/// are `avs_core::control`'s own defaults).
mod defaults {
    /// `fps`, frames per second.
    pub const FPS: f64 = 30.0;
    /// `duration_s`, seconds.
    pub const DURATION_S: f64 = 10.0;
    /// `seed`.
    pub const SEED: u64 = 1;
    /// `desired.distance_m`, metres.
    pub const DESIRED_DISTANCE_M: f64 = 1.0;
    /// `initial.position_m`, metres.
    pub const INITIAL_POSITION_M: [f64; 3] = [0.1, -0.08, -0.3];
    /// `initial.rotation_deg`, degrees.
    pub const INITIAL_ROTATION_DEG: [f64; 3] = [10.0, -15.0, 30.0];
    /// `render.clutter`, `0..=1`.
    pub const CLUTTER: f64 = 0.3;
    /// `baseline.desired_depth_m` over the true `desired.distance_m`: the baselines' guess
    /// of `Z*` is 25% too far.
    pub const NOMINAL_DEPTH_OVER_TRUE: f64 = 1.25;

    pub fn fps() -> f64 {
        FPS
    }
    pub fn duration() -> f64 {
        DURATION_S
    }
    pub fn seed() -> u64 {
        SEED
    }
}

impl Default for DesiredSection {
    fn default() -> Self {
        Self {
            distance_m: defaults::DESIRED_DISTANCE_M,
            rotation_deg: [0.0; 3],
        }
    }
}

impl Default for InitialSection {
    fn default() -> Self {
        Self {
            position_m: defaults::INITIAL_POSITION_M,
            rotation_deg: defaults::INITIAL_ROTATION_DEG,
        }
    }
}

impl Default for WorldSection {
    fn default() -> Self {
        Self {
            layout: Layout::Alcove,
            variation: 0.0,
        }
    }
}

impl Default for RenderSection {
    /// The renderer's defaults ([`RenderParams::default`]) and some clutter.
    fn default() -> Self {
        let r = RenderParams::default();
        Self {
            noise_sigma: r.noise_sigma,
            blur_sigma_px: r.blur_sigma_px,
            samples_per_pixel: r.samples_per_pixel,
            clutter: defaults::CLUTTER,
            shot_noise: r.shot_noise,
            gain: r.gain,
            offset: r.offset,
            vignetting: r.vignetting,
            uneven_light: r.uneven_light,
            anti_aliasing: r.anti_aliasing,
        }
    }
}

/// Why a design gives no renderer target.
#[derive(Debug, thiserror::Error)]
pub enum TargetBuildError {
    /// The design does not check.
    #[error(transparent)]
    Design(#[from] DesignError),
    /// The marker's cells are not in OpenCV's dictionary.
    #[error(transparent)]
    Marker(#[from] MarkerError),
}

/// Check `design` for `purpose` as a scenario or target file does (`origin` names it in
/// messages): [`TargetDesign::check`], and a marker id within its dictionary (OpenCV's).
pub fn check_design(design: &TargetDesign, purpose: Purpose, origin: &str) -> Result<(), ScenarioError> {
    design.check(purpose).map_err(|source| ScenarioError::Design {
        origin: origin.to_string(),
        source,
    })?;
    if let (TargetKindName::Marker, Some(id)) = (design.kind, design.marker_id) {
        // A dictionary OpenCV cannot give is left to the renderer's own error.
        if let Ok(size) = avs_vision::bridge::aruco::dictionary_size(design.dictionary) {
            if id as usize >= size {
                return Err(ScenarioError::Range {
                    origin: origin.to_string(),
                    key: "target.marker_id".into(),
                    value: id.to_string(),
                    expected: format!("{} has {size} markers: ids 0 to {}", design.dictionary, size - 1),
                });
            }
        }
    }
    Ok(())
}

/// The renderer's (and the printer's) target for `design`: its points, features and, for
/// a marker, the cells of OpenCV's dictionary.
pub fn target_spec_for(design: &TargetDesign) -> Result<TargetSpec, TargetBuildError> {
    let points = design.points_m()?;
    let kind = match design.kind {
        TargetKindName::Disks => TargetKind::Disks {
            radius: design.radius_m,
            polarity: design.made_polarity(),
            mark: design.mark,
            center_disk: design.center_disk,
        },
        TargetKindName::Marker => TargetKind::Marker {
            bits: avs_vision::bridge::aruco::marker_bits(design.dictionary, design.made_marker_id())?,
        },
    };
    Ok(TargetSpec { points, kind })
}

/// A target description file: a `[target]` table with the scenario's keys, checked as
/// strictly.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
struct TargetFile {
    target: TargetDesign,
}

/// The design in TOML `text` holding a `[target]` table, checked for `purpose` (`origin`
/// names it in messages).
fn parse_target_design(text: &str, origin: &str, purpose: Purpose) -> Result<TargetDesign, ScenarioError> {
    let file: TargetFile = toml::from_str(text).map_err(|e| ScenarioError::Parse {
        origin: origin.to_string(),
        message: toml_message(text, &e),
    })?;
    check_design(&file.target, purpose, origin)?;
    Ok(file.target)
}

/// The design in a TOML file holding a `[target]` table, checked for `purpose`.
pub fn target_design_file(path: &Path, purpose: Purpose) -> Result<TargetDesign, ScenarioError> {
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
        path: origin.clone(),
        source,
    })?;
    parse_target_design(&text, &origin, purpose)
}

/// The prior described by a TOML file holding a `[target]` table (a target to find:
/// `polarity = "auto"` allowed, an absent `marker_id` is any id).
pub fn target_file(path: &Path) -> Result<avs_vision::fiducial::TargetPrior, ScenarioError> {
    if !path.is_file() {
        return Err(ScenarioError::TargetNotFound(path.display().to_string()));
    }
    Ok(target_design_file(path, Purpose::Find)?.prior())
}

/// A TOML error on one line: `line L, column C: <what>` and the dotted key it is about
/// (`camera.width`), found from the error's position in `text` (the parser's own message
/// quotes the source over several lines and does not name the key).
fn toml_message(text: &str, e: &toml::de::Error) -> String {
    let what = e.message().trim().replace('\n', "; ");
    // `missing field `a`` and `unknown field `noise`, ...` name the field.
    let field = ["missing field `", "unknown field `"]
        .iter()
        .find_map(|p| what.strip_prefix(p))
        .and_then(|rest| rest.split('`').next())
        .map(str::to_string);
    let Some(span) = e.span() else {
        return match field {
            Some(f) => format!("key '{f}': {what}"),
            None => what,
        };
    };
    let start = span.start.min(text.len());
    let line_no = text[..start].matches('\n').count();
    let line_start = text[..start].rfind('\n').map_or(0, |i| i + 1);
    let column = text[line_start..start].chars().count() + 1;
    let line = text[line_start..].lines().next().unwrap_or("").trim();
    // The table in effect: the last `[table]` or `[[table]]` header at or above the line.
    let table = text
        .lines()
        .take(line_no + 1)
        .filter_map(|l| {
            let l = l.split('#').next().unwrap_or("").trim();
            let inner = l.strip_prefix('[')?.split(']').next()?;
            Some(inner.trim_start_matches('[').trim().to_string())
        })
        .last();
    let join = |a: Option<String>, b: Option<String>| match (a, b) {
        (Some(a), Some(b)) => Some(format!("{a}.{b}")),
        (a, b) => a.or(b),
    };
    let on_line = line
        .split_once('=')
        .map(|(k, _)| k.trim().trim_matches('"').to_string())
        .filter(|k| !k.is_empty() && !line.starts_with('['));
    let key = if what.starts_with("missing field") {
        // About a table: its header, an inline table on the line, or the whole file.
        let whole_file = span.start == 0 && span.end >= text.trim_end().len();
        if whole_file {
            field
        } else if line.starts_with('[') {
            join(table, field)
        } else if line.contains('{') {
            join(join(table, on_line), field)
        } else {
            field
        }
    } else {
        join(table, on_line.or(field))
    };
    match key {
        Some(k) => format!("line {}, column {column}: key '{k}': {what}", line_no + 1),
        None => format!("line {}, column {column}: {what}", line_no + 1),
    }
}

impl Scenario {
    /// A built-in name or a path to a TOML file.
    pub fn load(name_or_path: &str) -> Result<Scenario, ScenarioError> {
        if let Some((name, text)) = BUILTIN.iter().find(|(n, _)| *n == name_or_path) {
            return Scenario::parse(text, name);
        }
        let path = Path::new(name_or_path);
        if !path.exists() {
            let names: Vec<&str> = BUILTIN.iter().map(|(n, _)| *n).collect();
            return Err(ScenarioError::NotFound(name_or_path.into(), names.join(", ")));
        }
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("scenario");
        let mut s = Scenario::parse_with_origin(&text, &path.display().to_string())?;
        if s.name.is_empty() {
            s.name = stem.to_string();
        }
        Ok(s)
    }

    /// Parse TOML text; `name` is the default name and the origin in messages.
    pub fn parse(text: &str, name: &str) -> Result<Scenario, ScenarioError> {
        let mut s = Scenario::parse_with_origin(text, name)?;
        if s.name.is_empty() {
            s.name = name.to_string();
        }
        Ok(s)
    }

    fn parse_with_origin(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
        let s: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            origin: origin.to_string(),
            message: toml_message(text, &e),
        })?;
        s.check(origin)?;
        Ok(s)
    }

    /// Check every value of a scenario built or edited in code, as [`Scenario::parse`] does
    /// for a file (`origin` names it in messages).
    pub fn check(&self, origin: &str) -> Result<(), ScenarioError> {
        validate::validate(self, origin)
    }

    /// The true camera. For the simulator, renderer and test oracles only.
    pub fn true_camera(&self) -> TrueCamera {
        TrueCamera::new(self.camera.width, self.camera.height, self.camera.a)
    }

    /// The initial pose `desired_from_camera` of `[initial]`.
    pub fn initial_desired_from_camera(&self) -> Pose {
        trajectory::desired_from_camera(self.initial.position_m, self.initial.rotation_deg)
    }

    /// Number of frames: `round(fps * duration_s)`, at least 1.
    pub fn frames(&self) -> usize {
        ((self.fps * self.duration_s).round() as usize).max(1)
    }

    /// The target of `[target]` (a marker's cells come from OpenCV's dictionary).
    fn target_spec(&self) -> Result<TargetSpec, TargetBuildError> {
        target_spec_for(&self.target)
    }

    /// What the pipeline is told about the target: its design, never the camera (a
    /// marker's id is the rendered one).
    pub fn target_prior(&self) -> avs_vision::fiducial::TargetPrior {
        match self.target.prior() {
            avs_vision::fiducial::TargetPrior::Marker(m) => {
                avs_vision::fiducial::TargetPrior::Marker(avs_vision::fiducial::MarkerPrior {
                    id: Some(self.target.made_marker_id()),
                    ..m
                })
            }
            other => other,
        }
    }

    /// The world of this scenario (the simulator's side).
    pub fn world(&self) -> Result<World, TargetBuildError> {
        let spec = WorldSpec {
            layout: self.world.layout,
            clutter: self.render.clutter,
            variation: self.world.variation,
            seed: self.seed,
            desired_distance: self.desired.distance_m,
            desired_rotation: Vec3::from(self.desired.rotation_deg).map(f64::to_radians),
        };
        Ok(World::build(&spec, self.target_spec()?, self.target.made_polarity()))
    }

    /// Controller parameters of `[controller]` and `[baseline]`.
    pub fn controller_params(&self) -> avs_core::control::ControllerParams {
        use avs_core::control::{AdaptiveGains, BaselineParams, ControllerParams, NominalCalibration, Saturation};
        let c = &self.controller;
        let defaults = AdaptiveGains::default();
        let adaptive = AdaptiveGains {
            rotation: c.rotation_gains,
            eta_update: c.eta_update_gains,
            translation: c.translation_gains,
            phi1_update: c.phi1_update_gains.to_array().unwrap_or(defaults.phi1_update),
            phi2_update: c.phi2_update_gains.to_array().unwrap_or(defaults.phi2_update),
            phi3_update: c.phi3_update_gains.to_array().unwrap_or(defaults.phi3_update),
            eta0: c.eta_initial,
            phi1_0: initial_or(&c.phi1_initial, defaults.phi1_0),
            phi2_0: initial_or(&c.phi2_initial, defaults.phi2_0),
            phi3_0: initial_or(&c.phi3_initial, defaults.phi3_0),
            schedule: avs_core::control::GainSchedule {
                at_goal: c.schedule_at_goal,
                half_error: c.schedule_half_error,
            },
            view: avs_core::control::ViewGuard {
                slow_margin: c.view_slow_margin,
                stop_margin: c.view_stop_margin,
                least_factor: c.view_least_factor,
            },
        };
        let b = &self.baseline;
        ControllerParams {
            adaptive,
            baseline: BaselineParams {
                nominal: b
                    .a_hat
                    .map(|a| NominalCalibration(avs_core::geometry::Intrinsics::new(a))),
                desired_depth: b
                    .desired_depth_m
                    .unwrap_or(defaults::NOMINAL_DEPTH_OVER_TRUE * self.desired.distance_m),
                gain: b.gain,
                depth: b.depth,
            },
            saturation: Saturation {
                max_speed: c.max_speed_m_s,
                max_rate: c.max_rate_deg_s.to_radians(),
            },
        }
    }

    /// Renderer parameters of `[render]`.
    pub fn render_params(&self) -> RenderParams {
        let r = &self.render;
        RenderParams {
            samples_per_pixel: r.samples_per_pixel,
            noise_sigma: r.noise_sigma,
            shot_noise: r.shot_noise,
            blur_sigma_px: r.blur_sigma_px,
            gain: r.gain,
            offset: r.offset,
            vignetting: r.vignetting,
            uneven_light: r.uneven_light,
            seed: self.seed,
            anti_aliasing: r.anti_aliasing,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = "[camera]\nwidth = 640\nheight = 480\na = [800, 0, 800, 320, 240]\n";

    #[test]
    fn builtins_parse() {
        for (name, _) in BUILTIN {
            let s = Scenario::load(name).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(&s.name, name);
        }
    }

    #[test]
    fn minimal_file_takes_defaults() {
        let s = Scenario::parse(MINIMAL, "minimal").unwrap();
        assert_eq!(s.fps, 30.0);
        assert_eq!(s.desired, DesiredSection::default());
        assert_eq!(s.render.samples_per_pixel, 16);
    }

    #[test]
    fn anti_aliasing_is_samples_unless_exact_areas_are_asked_for() {
        let s = Scenario::parse(MINIMAL, "minimal").unwrap();
        assert_eq!(s.render_params().anti_aliasing, AntiAliasing::Samples);
        let exact = Scenario::parse(&format!("{MINIMAL}[render]\nanti_aliasing = \"exact-area\"\n"), "x").unwrap();
        assert_eq!(exact.render_params().anti_aliasing, AntiAliasing::ExactArea);
        let e = Scenario::parse(&format!("{MINIMAL}[render]\nanti_aliasing = \"exact\"\n"), "x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("exact-area"), "{e}");
    }

    #[test]
    fn unknown_key_is_named() {
        let e = Scenario::parse(&format!("{MINIMAL}[render]\nnoise = 2\n"), "x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("noise"), "{e}");
    }

    #[test]
    fn missing_camera_is_named() {
        let e = Scenario::parse("fps = 30\n", "x").unwrap_err().to_string();
        assert!(e.contains("camera"), "{e}");
    }

    #[test]
    fn wrong_type_is_named() {
        let e = Scenario::parse(&format!("fps = \"fast\"\n{MINIMAL}"), "x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("fps"), "{e}");
    }

    #[test]
    fn controller_and_baseline_tables_map_to_the_parameters() {
        let text = format!(
            "{MINIMAL}[controller]\nrotation_gains = [1, 2, 3]\nphi2_update_gains = 0.5\n\
             phi3_update_gains = [1, 2, 3, 4, 5]\nphi3_initial = [0, 0, 0, 0, 0.25]\nmax_rate_deg_s = 45\nschedule_at_goal = 2\n\
             view_slow_margin = 0.15\n\
             [baseline]\na_hat = [700, 0, 710, 300, 200]\ndepth = \"mean\"\n"
        );
        let s = Scenario::parse(&text, "x").unwrap();
        let p = s.controller_params();
        assert_eq!(p.adaptive.rotation, [1.0, 2.0, 3.0]);
        assert_eq!(p.adaptive.phi2_update, [0.5; 13]);
        assert_eq!(p.adaptive.phi3_update, [1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(p.adaptive.phi3_0[4], 0.25);
        assert!((p.saturation.max_rate - 45f64.to_radians()).abs() < 1e-15);
        assert_eq!(p.adaptive.schedule.at_goal, 2.0);
        assert_eq!(p.adaptive.schedule.half_error, 0.02);
        assert_eq!(p.adaptive.view.slow_margin, 0.15);
        assert_eq!(p.adaptive.view.least_factor, 0.1);
        assert_eq!(p.baseline.nominal.unwrap().0.a, [700.0, 0.0, 710.0, 300.0, 200.0]);
        assert_eq!(p.baseline.depth, avs_core::control::DepthEstimate::Mean);
        // Z_hat* defaults to 1.25 times the true desired distance.
        assert!((p.baseline.desired_depth - 1.25).abs() < 1e-15);
        for (bad, key) in [
            (
                "[controller]\nphi1_update_gains = [1, 2]\n",
                "controller.phi1_update_gains",
            ),
            (
                "[controller]\nrotation_gains = [1, -2, 3]\n",
                "controller.rotation_gains[1]",
            ),
            ("[controller]\nphi2_initial = [1]\n", "controller.phi2_initial"),
            ("[controller]\nschedule_at_goal = 0.5\n", "controller.schedule_at_goal"),
            ("[controller]\nview_least_factor = 0\n", "controller.view_least_factor"),
            (
                "[controller]\nview_slow_margin = 0.1\nview_stop_margin = 0.2\n",
                "controller.view_stop_margin",
            ),
            ("[baseline]\na_hat = [0, 0, 800, 320, 240]\n", "baseline.a_hat[0]"),
            ("[baseline]\ndepth = \"far\"\n", "depth"),
        ] {
            let e = Scenario::parse(&format!("{MINIMAL}{bad}"), "x")
                .unwrap_err()
                .to_string();
            assert!(e.contains(key), "expected '{key}' in: {e}");
        }
    }

    #[test]
    fn out_of_range_values_are_named() {
        let cases = [
            (
                "[camera]\nwidth = 640\nheight = 480\na = [-800, 0, 800, 320, 240]\n",
                "camera.a[0]",
            ),
            (&format!("duration_s = 0\n{MINIMAL}") as &str, "duration_s"),
            (&format!("fps = nan\n{MINIMAL}"), "fps"),
            (&format!("{MINIMAL}[render]\nnoise_sigma = -1\n"), "render.noise_sigma"),
            (
                &format!("{MINIMAL}[initial]\nposition_m = [0, 0, 1.5]\n"),
                "initial.position_m",
            ),
        ];
        for (text, key) in cases {
            let e = Scenario::parse(text, "x").unwrap_err().to_string();
            assert!(e.contains(key), "expected '{key}' in: {e}");
        }
    }
    /// The one-line message of parsing `MINIMAL` plus `target`.
    fn target_error(target: &str) -> String {
        Scenario::parse(&format!("{MINIMAL}[target]\n{target}"), "x")
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn every_layout_parses_to_its_points_and_renders_them() {
        for (table, expected) in [
            (
                "side_m = 0.3\n",
                [(-0.15, -0.15), (0.15, -0.15), (0.15, 0.15), (-0.15, 0.15)],
            ),
            (
                "layout = \"rectangle\"\nwidth_m = 0.3\nheight_m = 0.2\n",
                [(-0.15, -0.1), (0.15, -0.1), (0.15, 0.1), (-0.15, 0.1)],
            ),
            (
                "layout = \"points\"\npoints_m = [[0, 0], [0.3, 0], [0.25, 0.2], [0.05, 0.2]]\nradius_m = 0.015\n",
                [(-0.15, -0.1), (0.15, -0.1), (0.1, 0.1), (-0.1, 0.1)],
            ),
        ] {
            let s =
                Scenario::parse(&format!("{MINIMAL}[target]\n{table}"), "x").unwrap_or_else(|e| panic!("{table}: {e}"));
            let world = s.world().unwrap();
            for ((got, o), want) in s
                .target
                .points_m()
                .unwrap()
                .iter()
                .zip(&world.target_points_in_world)
                .zip(&expected)
            {
                assert!(
                    (got.0 - want.0).abs() < 1e-15 && (got.1 - want.1).abs() < 1e-15,
                    "{table}: {got:?}"
                );
                assert_eq!((o[0], o[1]), *got);
            }
        }
        // The built-in marker: a square of its side, the rendered id told to the stage.
        let s = Scenario::load("marker").unwrap();
        assert_eq!(s.world().unwrap().target.shortest_side(), 0.18);
        assert_eq!(
            s.target_prior(),
            avs_vision::fiducial::TargetPrior::Marker(avs_vision::fiducial::MarkerPrior {
                dictionary: Some(MarkerDictionary::AprilTag36h11),
                id: Some(7)
            })
        );
    }

    #[test]
    fn target_design_errors_are_one_line_naming_the_key() {
        let names: Vec<String> = MarkerDictionary::ALL.iter().map(|d| format!("`{d}`")).collect();
        let unknown_dictionary = format!(
            "x: line 7, column 14: key 'target.dictionary': unknown variant `aruco_3x3_50`, expected one of {}",
            names.join(", ")
        );
        for (table, expected) in [
            (
                "layout = \"hexagon\"\n",
                "x: line 6, column 10: key 'target.layout': unknown variant `hexagon`, expected one of `square`, `rectangle`, `points`",
            ),
            (
                "layout = \"rectangle\"\nheight_m = 0.2\n",
                "x: key 'target.width_m' is missing: layout \"rectangle\" needs width_m and height_m",
            ),
            (
                "layout = \"points\"\npoints_m = [[0, 0], [0.2, 0], [0.2, 0.2]]\n",
                "x: key 'target.points_m' = [[0, 0], [0.2, 0], [0.2, 0.2]]: must be four dot centres [[x, y], ...] in order O_1..O_4 (3 given)",
            ),
            (
                "layout = \"points\"\npoints_m = [[0, 0], [0.2, 0], [0.05, 0.05], [0, 0.2]]\n",
                "x: key 'target.points_m' = [[0, 0], [0.2, 0], [0.05, 0.05], [0, 0.2]]: not convex: the corner at O_3 points inwards (the dots must be the corners of a convex quadrilateral)",
            ),
            (
                "layout = \"points\"\npoints_m = [[0, 0], [0.2, 0.2], [0.2, 0], [0, 0.2]]\n",
                "x: key 'target.points_m' = [[0, 0], [0.2, 0.2], [0.2, 0], [0, 0.2]]: the sides O_1O_2 and O_3O_4 cross (self-intersecting): give the centres in order around the quadrilateral",
            ),
            (
                "polarity = \"auto\"\n",
                "x: key 'target.polarity' = \"auto\": a target to render or print needs \"dark\" or \"light\" (\"auto\" is for a target to find)",
            ),
            ("kind = \"marker\"\ndictionary = \"aruco_3x3_50\"\n", &unknown_dictionary),
            (
                "kind = \"marker\"\ndictionary = \"aruco_4x4_50\"\nmarker_id = 50\n",
                "x: key 'target.marker_id' = 50: aruco_4x4_50 has 50 markers: ids 0 to 49",
            ),
            (
                "side_m = 0.2\nwidth_m = 0.3\n",
                "x: key 'target.width_m' is not used: layout \"square\" takes side_m",
            ),
            (
                "kind = \"marker\"\nlayout = \"rectangle\"\n",
                "x: key 'target.layout' = \"rectangle\": a marker is square: give its side as side_m",
            ),
            ("radius_m = 0.04\n", "x: key 'target.radius_m' = 0.04: must be positive and at most side_m / 6"),
        ] {
            assert_eq!(target_error(table), expected, "{table}");
        }
    }

    #[test]
    fn a_target_file_describes_a_target_to_find() {
        let find = |table: &str| parse_target_design(&format!("[target]\n{table}"), "t.toml", Purpose::Find);
        // `auto` polarity: either; no marker id: any.
        let d = find("layout = \"rectangle\"\nwidth_m = 0.3\nheight_m = 0.2\npolarity = \"auto\"\n").unwrap();
        let avs_vision::fiducial::TargetPrior::Disks(p) = d.prior() else {
            panic!("dots")
        };
        assert_eq!(p.polarity, None);
        assert_eq!(
            p.layout.unwrap().corners,
            [(-0.15, -0.1), (0.15, -0.1), (0.15, 0.1), (-0.15, 0.1)]
        );
        let m = find("kind = \"marker\"\ndictionary = \"aruco_5x5_100\"\n").unwrap();
        assert_eq!(
            m.prior(),
            avs_vision::fiducial::TargetPrior::Marker(avs_vision::fiducial::MarkerPrior {
                dictionary: Some(MarkerDictionary::Aruco5x5_100),
                id: None
            })
        );
        // Still as strict: an id beyond the dictionary, a key of no table.
        let e = find("kind = \"marker\"\ndictionary = \"aruco_5x5_100\"\nmarker_id = 100\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "t.toml: key 'target.marker_id' = 100: aruco_5x5_100 has 100 markers: ids 0 to 99"
        );
        let e = find("sides = 4\n").unwrap_err().to_string();
        assert!(
            e.starts_with("t.toml: line 2, column 1: key 'target.sides': unknown field `sides`"),
            "{e}"
        );
    }
}
