//! `avs-sim`: the simulator side of avs: the true camera, the world, the ground-truth
//! oracle, the renderer, faults, trajectories and scenario files. **Only this crate (and
//! tests) may know the true intrinsics.** The estimator and the controllers (`avs-core`,
//! `avs-vision`) do not depend on it: the rule is a dependency that does not exist.

pub mod camera;
pub mod faults;
pub mod hash;
pub mod ideal;
pub mod lyapunov;
pub mod oracle;
pub mod render;
pub mod scenario;
pub mod trajectory;
pub mod world;

pub use camera::TrueCamera;
pub use oracle::{ControllerTruth, Truth};
pub use render::{render, render_motion_blurred, render_still, AntiAliasing, RenderParams};
pub use world::World;
