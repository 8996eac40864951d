//! Geometry shared by every stage: coordinate newtypes, SO(3)/SE(3), intrinsics.
//!
//! No OpenCV in this layer. Conventions (see `../shared/design/servo-math.md` §1):
//!
//! * **Pixels**: `(u, v)` = (column, row). The *centre* of the top-left pixel is
//!   `(0, 0)`, as in OpenCV; pixel `(c, r)` covers `[c - 0.5, c + 0.5] x [r - 0.5, r + 0.5]`.
//!   Every stage and the renderer hold to this.
//! * **Normalized coordinates**: `m = A^-1 p`, with the unknown intrinsics `A`.
//! * **Poses** are named `b_from_a`: `point_in_b = b_from_a * point_in_a`.
//!   The paper's `(R, x_f)` of (2), `m_bar = R m_bar* + x_f`, is `camera_from_desired`.

pub mod conditioning;
pub mod conic;
pub mod decompose;
pub mod homography;
pub mod intrinsics;
pub mod points;
pub mod se3;
pub mod so3;

pub use conditioning::Conditioning;
pub use intrinsics::Intrinsics;
pub use points::{HomogeneousPixel, NormalizedPoint, PixelPoint};
pub use se3::{Pose, Twist};
pub use so3::AngleAxis;

/// 3-vector of `f64`.
pub type Vec3 = nalgebra::Vector3<f64>;
/// 3x3 matrix of `f64`.
pub type Mat3 = nalgebra::Matrix3<f64>;

/// Eigenvalues of a 3x3 matrix, or `None` if it is not finite or the Schur iteration does
/// not converge in 200 steps (nalgebra's unbounded `complex_eigenvalues` could spin).
pub fn eigenvalues3(m: &Mat3) -> Option<nalgebra::Vector3<nalgebra::Complex<f64>>> {
    if !m.iter().all(|x| x.is_finite()) {
        return None;
    }
    nalgebra::linalg::Schur::try_new(*m, 1e-15, 200).map(|s| s.complex_eigenvalues())
}

/// Singular values of a 3x3 matrix, or `None` if it is not finite or the SVD does not
/// converge in 200 steps.
pub fn singular_values3(m: &Mat3) -> Option<Vec3> {
    if !m.iter().all(|x| x.is_finite()) {
        return None;
    }
    m.try_svd(false, false, 1e-15, 200).map(|s| s.singular_values)
}
