//! `avs`: adaptive visual servoing with unknown intrinsics, on real pixels.
//!
//! The per-frame data flow, one module per stage:
//!
//! ```text
//!  frame (gray pixels)
//!    -> target      detection and tracking of O_1..O_4       (pixel points)
//!    -> vanishing   line families, vanishing points, R_bar   (rotation surrogate)
//!    -> signals     G_n, g33, alpha_i, e_v, theta_bar u_bar  (what the controller needs)
//!    -> control     adaptive law (37)-(40), baselines        (camera twist)
//! ```
//!
//! [`pipeline`] chains the first three for one frame (taught once from the desired image);
//! [`closed_loop`] runs a scenario (measure, command, move, log); [`study`] runs a seeded
//! Monte-Carlo study of the closed loop (`avs bench`); [`overlay`] describes an
//! annotated frame; [`inspect`] says what the chain sees in one image (`avs inspect`).
//! On the side: [`geometry`] (shared math), [`edge`] (sub-pixel straight edges), [`sim`]
//! (true camera, world, oracle, renderer: the only place that knows the true intrinsics),
//! [`design`] (a target's design, shared by the scenario files, the renderer, the printer
//! and the command line), [`scenario`] (TOML files), [`camera`] (reading a camera that may
//! fail: retries, reopening, giving up) and [`bridge`] (OpenCV, kept at the edge: line and
//! blob detection, image and video I/O, drawing).

// `!(x > limit)` is written on purpose throughout: a NaN must fail every check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod bridge;
pub mod camera;
pub mod closed_loop;
pub mod control;
pub mod design;
pub mod edge;
pub mod geometry;
pub mod inspect;
pub mod overlay;
pub mod pipeline;
pub mod scenario;
pub mod signals;
pub mod sim;
pub mod study;
pub mod target;
pub mod vanishing;
