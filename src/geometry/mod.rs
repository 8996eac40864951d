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

pub mod circles;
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
    svd3(m, false, false, 1e-15, 200).map(|s| s.singular_values)
}

/// The iteration cap of the eigen and singular value decompositions here: far above what a
/// finite, well-scaled matrix needs (a handful of QR sweeps per eigenvalue), low enough to
/// turn a non-converging input into a prompt `None`.
pub const MAX_ITERATIONS: usize = 500;

/// Eigen-decomposition of a symmetric matrix (lower triangle read), as nalgebra's
/// `symmetric_eigen()` computes it (tolerance `f64::EPSILON`), but `None` if an entry is
/// not finite or the implicit QR iteration does not converge in [`MAX_ITERATIONS`] steps:
/// the plain call has no cap and can loop forever on such input.
pub fn symmetric_eigen<D>(m: nalgebra::OMatrix<f64, D, D>) -> Option<nalgebra::linalg::SymmetricEigen<f64, D>>
where
    D: nalgebra::DimSub<nalgebra::U1>,
    nalgebra::DefaultAllocator: nalgebra::allocator::Allocator<D, D>
        + nalgebra::allocator::Allocator<nalgebra::DimDiff<D, nalgebra::U1>>
        + nalgebra::allocator::Allocator<D>,
{
    if !m.iter().all(|x| x.is_finite()) {
        return None;
    }
    m.try_symmetric_eigen(f64::EPSILON, MAX_ITERATIONS)
}

/// SVD `M = U diag(s) V^T` of a 3x3 matrix, singular values in descending order; `None` if
/// an entry is not finite, a singular value overflows, or the eigen-decomposition below
/// does not converge in `max_iterations` steps.
///
/// This is nalgebra's own 3x3 algorithm (`svd3::svd_ordered3`, what `Matrix3::svd` runs,
/// so the results are the same bits): `M^T M = V diag(s^2) V^T`, the columns of `B = M V`
/// sorted by decreasing norm (the moved columns negated, keeping `det V`), then `B = Q R`
/// gives `U = Q` and `s = |diag R|`. Called directly because `Matrix3::try_svd` does not
/// report a failed iteration: nalgebra 0.33.3 transmutes its `Option<SVD>` into an `SVD`
/// and returns `Some` of garbage when the cap is hit.
///
/// One change: `M^T M` overflows for entries beyond about `1e154` (and underflows below
/// `1e-154`), so `M` is first divided by the power of two `2^k` nearest below its largest
/// entry and the singular values multiplied back. Scaling by a power of two is exact, so
/// on every other input the bits are still nalgebra's.
pub fn svd3(
    m: &Mat3,
    compute_u: bool,
    compute_v: bool,
    eps: f64,
    max_iterations: usize,
) -> Option<nalgebra::linalg::SVD<f64, nalgebra::U3, nalgebra::U3>> {
    if !m.iter().all(|x| x.is_finite()) || max_iterations == 0 {
        return None;
    }
    let amax = m.amax();
    let k = if amax > 0.0 {
        (amax.log2().floor() as i32).clamp(-1000, 1000)
    } else {
        0
    };
    let scaled = m * 2f64.powi(-k);
    let m = &scaled;
    let mut v = m.tr_mul(m).try_symmetric_eigen(eps, max_iterations)?.eigenvectors;
    let mut b = m * v;
    let mut rho = [
        b.column(0).norm_squared(),
        b.column(1).norm_squared(),
        b.column(2).norm_squared(),
    ];
    for (i, j) in [(0, 1), (0, 2), (1, 2)] {
        if rho[i] < rho[j] {
            b.swap_columns(i, j);
            b.column_mut(j).neg_mut();
            v.swap_columns(i, j);
            v.column_mut(j).neg_mut();
            rho.swap(i, j);
        }
    }
    let qr = b.qr();
    let singular_values = qr.r().diagonal() * 2f64.powi(k);
    // Entries near f64::MAX can have a largest singular value beyond it.
    if !singular_values.iter().all(|s| s.is_finite()) {
        return None;
    }
    Some(nalgebra::linalg::SVD {
        u: compute_u.then(|| qr.q()),
        singular_values,
        v_t: compute_v.then(|| v.transpose()),
    })
}
