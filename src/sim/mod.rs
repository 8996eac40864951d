//! The simulator side: the true camera, the world, the ground-truth oracle and the
//! renderer. **Only this module (and tests) may know the true intrinsics.** The
//! per-frame pipeline (`target`, `vanishing`, `signals`, `control`) never imports it.

pub mod camera;
pub mod faults;
pub mod ideal;
pub mod lyapunov;
pub mod oracle;
pub mod render;
pub mod trajectory;
pub mod world;

pub use camera::TrueCamera;
pub use oracle::{ControllerTruth, Truth};
pub use render::{render, render_motion_blurred, RenderParams};
pub use world::World;
