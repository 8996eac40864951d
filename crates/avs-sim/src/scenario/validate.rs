//! The checks of a scenario, by table: [`CHECKS`] lists every check in the order it runs
//! (only the first failure is reported, so the order is part of the messages).
//!
//! Most rows are a numeric key and its allowed interval ([`Check::Range`]); array sizes
//! are [`Check::Count`] rows; checks that involve several keys, or another module's own
//! checks, are functions ([`Check::Rule`]).

use super::{check_design, Purpose, Scenario, ScenarioError};
use avs_core::control::regressors::{Y1_TERMS, Y2_TERMS, Y3_TERMS};
use avs_core::geometry::{Pose, Vec3};
use Allowed::{Closed, Finite, Open, OpenClosed};
use Values::{Each, One, Optional};

/// The values allowed under a key (always finite as well: a NaN fails every interval).
#[derive(Debug, Clone, Copy)]
enum Allowed {
    /// `(lo, hi)`.
    Open(f64, f64),
    /// `(lo, hi]`.
    OpenClosed(f64, f64),
    /// `[lo, hi]`.
    Closed(f64, f64),
    /// Any finite value.
    Finite,
}

impl Allowed {
    fn contains(self, v: f64) -> bool {
        let inside = match self {
            Allowed::Open(lo, hi) => v > lo && v < hi,
            Allowed::OpenClosed(lo, hi) => v > lo && v <= hi,
            Allowed::Closed(lo, hi) => v >= lo && v <= hi,
            Allowed::Finite => true,
        };
        inside && v.is_finite()
    }
}

/// Where the values of a [`Check::Range`] row are.
#[derive(Clone, Copy)]
enum Values {
    /// One number, named by the key.
    One(fn(&Scenario) -> f64),
    /// One number if present (an absent optional key is not checked).
    Optional(fn(&Scenario) -> Option<f64>),
    /// Every entry of an array, named `key[i]`.
    Each(fn(&Scenario) -> &[f64]),
}

/// One row of [`CHECKS`].
#[derive(Clone, Copy)]
enum Check {
    /// Every value of `values` in `allowed`, else `key = value: expected`.
    Range {
        key: &'static str,
        values: Values,
        allowed: Allowed,
        expected: &'static str,
    },
    /// An array of `n` numbers (or one number, when `scalar`); an absent one is not checked.
    Count {
        key: &'static str,
        entries: fn(&Scenario) -> Option<&[f64]>,
        n: usize,
        scalar: bool,
    },
    /// A check of its own.
    Rule(fn(&Scenario, &str) -> Result<(), ScenarioError>),
}

const fn range(key: &'static str, values: Values, allowed: Allowed, expected: &'static str) -> Check {
    Check::Range {
        key,
        values,
        allowed,
        expected,
    }
}

/// A focal length, pixels.
const FOCAL: Allowed = Open(1.0, 1e5);
/// Message of [`FOCAL`].
const FOCAL_MESSAGE: &str = "focal length must be in (1, 1e5) pixels";
/// A principal point coordinate or a skew, pixels.
const OFFSET_PX: Allowed = Open(-1e5, 1e5);
/// An image side, pixels.
const IMAGE_SIDE: Allowed = Closed(16.0, 8192.0);
/// A gain of the adaptive law (37)-(40).
const ADAPTIVE_GAIN: Allowed = OpenClosed(0.0, 1e4);
/// Message of [`ADAPTIVE_GAIN`].
const ADAPTIVE_GAIN_MESSAGE: &str = "must be in (0, 1e4]";
/// An initial estimate `phi^_i(0)`.
const PHI_INITIAL: Allowed = Closed(-1e6, 1e6);
/// Message of [`PHI_INITIAL`].
const PHI_INITIAL_MESSAGE: &str = "must be in [-1e6, 1e6]";
/// Largest skew relative to the focal length: `|a2| <= a1 / 2`.
const MAX_SKEW_OVER_FOCAL: f64 = 0.5;
/// Smallest depth of a target point at the initial pose, metres.
const MIN_INITIAL_DEPTH_M: f64 = 0.02;

/// Every check of a scenario, in order.
const CHECKS: &[Check] = &[
    range("fps", One(|s| s.fps), OpenClosed(0.0, 1000.0), "must be in (0, 1000]"),
    range(
        "duration_s",
        One(|s| s.duration_s),
        OpenClosed(0.0, 3600.0),
        "must be in (0, 3600]",
    ),
    range(
        "camera.width",
        One(|s| s.camera.width as f64),
        IMAGE_SIDE,
        "must be in 16..=8192",
    ),
    range(
        "camera.height",
        One(|s| s.camera.height as f64),
        IMAGE_SIDE,
        "must be in 16..=8192",
    ),
    range("camera.a[0]", One(|s| s.camera.a[0]), FOCAL, FOCAL_MESSAGE),
    Check::Rule(skew),
    range("camera.a[2]", One(|s| s.camera.a[2]), FOCAL, FOCAL_MESSAGE),
    range(
        "camera.a[3]",
        One(|s| s.camera.a[3]),
        OFFSET_PX,
        "principal point must be finite and within 1e5 pixels",
    ),
    range(
        "camera.a[4]",
        One(|s| s.camera.a[4]),
        OFFSET_PX,
        "principal point must be finite and within 1e5 pixels",
    ),
    range(
        "desired.distance_m",
        One(|s| s.desired.distance_m),
        OpenClosed(0.05, 4.0),
        "must be in (0.05, 4] metres",
    ),
    range(
        "desired.rotation_deg",
        Each(|s| &s.desired.rotation_deg),
        Closed(-80.0, 80.0),
        "must be in [-80, 80] degrees",
    ),
    range(
        "initial.position_m",
        Each(|s| &s.initial.position_m),
        Closed(-3.0, 3.0),
        "must be in [-3, 3] metres",
    ),
    range(
        "initial.rotation_deg",
        Each(|s| &s.initial.rotation_deg),
        Finite,
        "must be finite",
    ),
    range(
        "initial.rotation_deg",
        One(|s| Vec3::from(s.initial.rotation_deg).norm()),
        Closed(0.0, 180.0),
        "rotation angle must be at most 180 degrees",
    ),
    Check::Rule(|s, origin| check_design(&s.target, Purpose::Make, origin)),
    range(
        "world.variation",
        One(|s| s.world.variation),
        Closed(0.0, 1.0),
        "must be in [0, 1]",
    ),
    range(
        "render.noise_sigma",
        One(|s| s.render.noise_sigma),
        Closed(0.0, 100.0),
        "must be in [0, 100]",
    ),
    range(
        "render.blur_sigma_px",
        One(|s| s.render.blur_sigma_px),
        Closed(0.0, 20.0),
        "must be in [0, 20]",
    ),
    range(
        "render.samples_per_pixel",
        One(|s| s.render.samples_per_pixel as f64),
        Closed(1.0, 1024.0),
        "must be in 1..=1024",
    ),
    range(
        "render.clutter",
        One(|s| s.render.clutter),
        Closed(0.0, 1.0),
        "must be in [0, 1]",
    ),
    range(
        "render.shot_noise",
        One(|s| s.render.shot_noise),
        Closed(0.0, 10.0),
        "must be in [0, 10]",
    ),
    range(
        "render.gain",
        One(|s| s.render.gain),
        OpenClosed(0.0, 10.0),
        "must be in (0, 10]",
    ),
    range(
        "render.offset",
        One(|s| s.render.offset),
        Closed(-255.0, 255.0),
        "must be in [-255, 255]",
    ),
    range(
        "render.vignetting",
        One(|s| s.render.vignetting),
        Closed(0.0, 0.9),
        "must be in [0, 0.9]",
    ),
    range(
        "render.uneven_light",
        One(|s| s.render.uneven_light),
        Closed(0.0, 0.9),
        "must be in [0, 0.9]",
    ),
    range(
        "controller.rotation_gains",
        Each(|s| &s.controller.rotation_gains),
        ADAPTIVE_GAIN,
        ADAPTIVE_GAIN_MESSAGE,
    ),
    range(
        "controller.eta_update_gains",
        Each(|s| &s.controller.eta_update_gains),
        ADAPTIVE_GAIN,
        ADAPTIVE_GAIN_MESSAGE,
    ),
    range(
        "controller.translation_gains",
        Each(|s| &s.controller.translation_gains),
        ADAPTIVE_GAIN,
        ADAPTIVE_GAIN_MESSAGE,
    ),
    Check::Count {
        key: "controller.phi1_update_gains",
        entries: |s| Some(s.controller.phi1_update_gains.as_slice()),
        n: Y1_TERMS.len(),
        scalar: true,
    },
    range(
        "controller.phi1_update_gains",
        Each(|s| s.controller.phi1_update_gains.as_slice()),
        ADAPTIVE_GAIN,
        ADAPTIVE_GAIN_MESSAGE,
    ),
    Check::Count {
        key: "controller.phi2_update_gains",
        entries: |s| Some(s.controller.phi2_update_gains.as_slice()),
        n: Y2_TERMS.len(),
        scalar: true,
    },
    range(
        "controller.phi2_update_gains",
        Each(|s| s.controller.phi2_update_gains.as_slice()),
        ADAPTIVE_GAIN,
        ADAPTIVE_GAIN_MESSAGE,
    ),
    Check::Count {
        key: "controller.phi3_update_gains",
        entries: |s| Some(s.controller.phi3_update_gains.as_slice()),
        n: Y3_TERMS.len(),
        scalar: true,
    },
    range(
        "controller.phi3_update_gains",
        Each(|s| s.controller.phi3_update_gains.as_slice()),
        ADAPTIVE_GAIN,
        ADAPTIVE_GAIN_MESSAGE,
    ),
    Check::Count {
        key: "controller.phi1_initial",
        entries: |s| s.controller.phi1_initial.as_deref(),
        n: Y1_TERMS.len(),
        scalar: false,
    },
    range(
        "controller.phi1_initial",
        Each(|s| s.controller.phi1_initial.as_deref().unwrap_or_default()),
        PHI_INITIAL,
        PHI_INITIAL_MESSAGE,
    ),
    Check::Count {
        key: "controller.phi2_initial",
        entries: |s| s.controller.phi2_initial.as_deref(),
        n: Y2_TERMS.len(),
        scalar: false,
    },
    range(
        "controller.phi2_initial",
        Each(|s| s.controller.phi2_initial.as_deref().unwrap_or_default()),
        PHI_INITIAL,
        PHI_INITIAL_MESSAGE,
    ),
    Check::Count {
        key: "controller.phi3_initial",
        entries: |s| s.controller.phi3_initial.as_deref(),
        n: Y3_TERMS.len(),
        scalar: false,
    },
    range(
        "controller.phi3_initial",
        Each(|s| s.controller.phi3_initial.as_deref().unwrap_or_default()),
        PHI_INITIAL,
        PHI_INITIAL_MESSAGE,
    ),
    range(
        "controller.eta_initial",
        Each(|s| &s.controller.eta_initial),
        Closed(-1e3, 1e3),
        "must be in [-1e3, 1e3]",
    ),
    range(
        "controller.max_speed_m_s",
        One(|s| s.controller.max_speed_m_s),
        OpenClosed(0.0, 10.0),
        "must be in (0, 10]",
    ),
    range(
        "controller.max_rate_deg_s",
        One(|s| s.controller.max_rate_deg_s),
        OpenClosed(0.0, 1000.0),
        "must be in (0, 1000]",
    ),
    range(
        "controller.schedule_at_goal",
        One(|s| s.controller.schedule_at_goal),
        Closed(1.0, 10.0),
        "must be in [1, 10] (1: no schedule)",
    ),
    range(
        "controller.schedule_half_error",
        One(|s| s.controller.schedule_half_error),
        OpenClosed(0.0, 10.0),
        "must be in (0, 10]",
    ),
    range(
        "controller.view_slow_margin",
        One(|s| s.controller.view_slow_margin),
        Closed(0.0, 0.5),
        "must be in [0, 0.5] (0: no view guard)",
    ),
    range(
        "controller.view_least_factor",
        One(|s| s.controller.view_least_factor),
        OpenClosed(0.0, 1.0),
        "must be in (0, 1]",
    ),
    Check::Rule(view_stop_margin),
    range(
        "baseline.a_hat[0]",
        Optional(|s| s.baseline.a_hat.map(|a| a[0])),
        FOCAL,
        FOCAL_MESSAGE,
    ),
    range(
        "baseline.a_hat[1]",
        Optional(|s| s.baseline.a_hat.map(|a| a[1])),
        OFFSET_PX,
        "must be finite and within 1e5 pixels",
    ),
    range(
        "baseline.a_hat[2]",
        Optional(|s| s.baseline.a_hat.map(|a| a[2])),
        FOCAL,
        FOCAL_MESSAGE,
    ),
    range(
        "baseline.a_hat[3]",
        Optional(|s| s.baseline.a_hat.map(|a| a[3])),
        OFFSET_PX,
        "must be finite and within 1e5 pixels",
    ),
    range(
        "baseline.a_hat[4]",
        Optional(|s| s.baseline.a_hat.map(|a| a[4])),
        OFFSET_PX,
        "must be finite and within 1e5 pixels",
    ),
    range(
        "baseline.desired_depth_m",
        Optional(|s| s.baseline.desired_depth_m),
        OpenClosed(0.01, 100.0),
        "must be in (0.01, 100] metres",
    ),
    range(
        "baseline.gain",
        One(|s| s.baseline.gain),
        OpenClosed(0.0, 1e3),
        "must be in (0, 1e3]",
    ),
    Check::Rule(faults),
    Check::Rule(target_in_front),
];

/// Run every check of [`CHECKS`] on `scenario` (`origin` names it in messages).
pub(super) fn validate(scenario: &Scenario, origin: &str) -> Result<(), ScenarioError> {
    CHECKS.iter().try_for_each(|check| check.run(scenario, origin))
}

/// `key = value` is out of range: `expected` says what is allowed.
fn out_of_range(origin: &str, key: &str, value: String, expected: &str) -> ScenarioError {
    ScenarioError::Range {
        origin: origin.to_string(),
        key: key.to_string(),
        value,
        expected: expected.to_string(),
    }
}

/// `Ok` if `value` is finite and `ok`, else the range error of `key`.
fn require(origin: &str, key: &str, value: f64, ok: bool, expected: &str) -> Result<(), ScenarioError> {
    if ok && value.is_finite() {
        Ok(())
    } else {
        Err(out_of_range(origin, key, value.to_string(), expected))
    }
}

impl Check {
    fn run(&self, s: &Scenario, origin: &str) -> Result<(), ScenarioError> {
        match *self {
            Check::Range {
                key,
                values,
                allowed,
                expected,
            } => {
                let one = |v: f64| require(origin, key, v, allowed.contains(v), expected);
                match values {
                    One(value) => one(value(s)),
                    Optional(value) => value(s).map_or(Ok(()), one),
                    Each(entries) => entries(s).iter().enumerate().try_for_each(|(i, &v)| {
                        require(origin, &format!("{key}[{i}]"), v, allowed.contains(v), expected)
                    }),
                }
            }
            Check::Count {
                key,
                entries,
                n,
                scalar,
            } => match entries(s) {
                Some(v) if !(v.len() == n || scalar && v.len() == 1) => {
                    let expected = if scalar {
                        format!("one number or {n} numbers")
                    } else {
                        format!("{n} numbers")
                    };
                    Err(out_of_range(origin, key, format!("{} entries", v.len()), &expected))
                }
                _ => Ok(()),
            },
            Check::Rule(rule) => rule(s, origin),
        }
    }
}

/// `camera.a[1]`: the skew is at most half the focal length `a1`.
fn skew(s: &Scenario, origin: &str) -> Result<(), ScenarioError> {
    let a = &s.camera.a;
    require(
        origin,
        "camera.a[1]",
        a[1],
        a[1].abs() <= MAX_SKEW_OVER_FOCAL * a[0].abs(),
        "skew must satisfy |a2| <= a1 / 2",
    )
}

/// `controller.view_stop_margin` in `[0, view_slow_margin)` (any, without a guard).
fn view_stop_margin(s: &Scenario, origin: &str) -> Result<(), ScenarioError> {
    let c = &s.controller;
    require(
        origin,
        "controller.view_stop_margin",
        c.view_stop_margin,
        c.view_slow_margin == 0.0 || (0.0..c.view_slow_margin).contains(&c.view_stop_margin),
        "must be in [0, controller.view_slow_margin)",
    )
}

/// `[[faults]]`: every entry's own check ([`crate::faults::Fault::check`]).
fn faults(s: &Scenario, origin: &str) -> Result<(), ScenarioError> {
    for (i, f) in s.faults.iter().enumerate() {
        f.check(i)
            .map_err(|e| out_of_range(origin, &e.key, e.value, &e.expected))?;
    }
    Ok(())
}

/// The target is in front of the camera at the initial pose: every point `O_i` at a
/// depth of more than [`MIN_INITIAL_DEPTH_M`].
fn target_in_front(s: &Scenario, origin: &str) -> Result<(), ScenarioError> {
    let d = &s.desired;
    let camera_from_desired = s.initial_desired_from_camera().inverse();
    let world_from_desired = Pose::from_rotation_vector(
        Vec3::from(d.rotation_deg).map(f64::to_radians),
        Vec3::new(0.0, 0.0, -d.distance_m),
    );
    let camera_from_world = camera_from_desired * world_from_desired.inverse();
    let points = s.target.points_m().map_err(|source| ScenarioError::Design {
        origin: origin.to_string(),
        source,
    })?;
    for (i, (x, y)) in points.iter().enumerate() {
        let depth = camera_from_world.transform_point(&Vec3::new(*x, *y, 0.0))[2];
        require(
            origin,
            "initial.position_m",
            depth,
            depth > MIN_INITIAL_DEPTH_M,
            &format!(
                "target point O_{} is behind the camera at the initial pose (depth {depth:.3} m)",
                i + 1
            ),
        )?;
    }
    Ok(())
}
