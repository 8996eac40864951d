//! The scene's light: a smooth illumination field over the world (uneven light).
//!
//! Under uneven light it is evaluated at every pixel corner of the blocks it cannot be
//! interpolated over ([`LightField::patch`]: nine evaluations for a block of one surface),
//! so it is cut to a dot product per wave and a cosine from a table ([`cos`]: within a few
//! ulp of libm's, which the `f32` illumination cannot tell apart).

use super::RenderParams;
use avs_core::geometry::Vec3;

/// Mixed into the render seed for the light field's waves.
const LIGHT_SALT: u64 = 0x11647;
/// Wavelengths of the light field's waves, metres: drawn in this range.
const LIGHT_WAVELENGTH_M: std::ops::Range<f64> = 0.8..1.6;
/// Phases of the waves, radians: drawn in `[0, this)` (about `2 pi`).
const LIGHT_PHASE_MAX: f64 = 6.3;
/// Weights of the two waves.
const LIGHT_WAVE_WEIGHTS: [f64; 2] = [0.6, 0.4];
/// The dimmest the light field makes a point (relative illumination).
const MIN_ILLUMINATION: f64 = 0.05;

/// A smooth illumination field over the world: `1 + a (0.6 cos(k1.x + p1) + 0.4 cos(k2.x + p2))`,
/// wavelengths of about a metre; the sky is unlit by it.
///
/// For one frame the point seen at depth `t` through pixel `(u, v)` is
/// `x = o + t M [u, v, 1]`, so each wave's phase is `k.o + p + t (M^T k).[u, v, 1]`: two
/// numbers per wave and frame, and a dot product per corner.
pub(super) struct LightField {
    /// Amplitude of the waves (`0`: even light).
    pub(super) amplitude: f64,
    /// Per wave: `k.o + p`, `M^T k` and the weight.
    waves: [(f64, Vec3, f64); 2],
}

impl LightField {
    /// The field of a render's seed, seen from a camera whose rays are `o + t M [u, v, 1]`.
    pub(super) fn new(params: &RenderParams, m: &nalgebra::Matrix3<f64>, origin: &Vec3) -> Self {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(params.seed ^ LIGHT_SALT);
        let mut wave = |weight: f64| {
            let dir = Vec3::new(
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
            );
            let k = dir.normalize() * (2.0 * std::f64::consts::PI / rng.gen_range(LIGHT_WAVELENGTH_M));
            let phase = rng.gen_range(0.0..LIGHT_PHASE_MAX);
            (k.dot(origin) + phase, m.transpose() * k, weight)
        };
        Self {
            amplitude: params.uneven_light,
            waves: [wave(LIGHT_WAVE_WEIGHTS[0]), wave(LIGHT_WAVE_WEIGHTS[1])],
        }
    }

    /// Illumination at the world point seen at depth `depth` through pixel `(u, v)`.
    #[inline]
    pub(super) fn at(&self, u: f64, v: f64, depth: f64) -> f32 {
        if self.amplitude == 0.0 || !depth.is_finite() {
            return 1.0;
        }
        clamp(self.field(u, v, depth))
    }

    /// The smooth field `1 + a f` before the floor at [`MIN_ILLUMINATION`], at a finite
    /// depth.
    #[inline]
    fn field(&self, u: f64, v: f64, depth: f64) -> f64 {
        self.field_of(self.phases(u, v, depth))
    }

    /// Each wave's phase at the point seen at depth `depth` through `(u, v)`.
    #[inline]
    fn phases(&self, u: f64, v: f64, depth: f64) -> [f64; 2] {
        let q = Vec3::new(u, v, 1.0);
        self.waves.map(|(a, b, _)| a + depth * b.dot(&q))
    }

    /// The field from its waves' phases.
    #[inline]
    fn field_of(&self, phases: [f64; 2]) -> f64 {
        let [(_, _, w1), (_, _, w2)] = self.waves;
        1.0 + self.amplitude * (w1 * cos(phases[0]) + w2 * cos(phases[1]))
    }

    /// The illumination over the pixel rectangle `[u0, u1] x [v0, v1]` of one plane, whose
    /// depth through `(u, v)` is `depth(u, v)`, as a biquadratic patch through the field's
    /// values at the rectangle's corners, edge midpoints and centre (nine evaluations
    /// instead of one per pixel corner), when that is shown to be within
    /// [`PATCH_TOLERANCE`] of the field (`None`: it is not).
    ///
    /// In coordinates `x, y in [0, 1]` across the rectangle, interpolation at `0, 1/2, 1`
    /// misses a function of one variable by at most `max |f'''| / 6 max |x (x - 1/2) (x - 1)|`,
    /// under `0.0081 max |f'''|`; the tensor product misses by at most the error along `x`
    /// plus 1.25 (the Lebesgue constant of the three nodes) times the error along `y`. The
    /// field is `1 + a sum w_k cos(phi_k)` with weights summing to one, so if no wave's
    /// phase changes by more than `Phi` across the rectangle and depth is nearly constant
    /// over it (the phase then nearly affine in `x, y`), `|f'''| <= a Phi^3`: the patch is
    /// kept when `2.25 * 0.0081 a Phi^3` is within the tolerance and depth changes by at
    /// most [`MAX_PATCH_DEPTH_RATIO`]. The test
    /// `patches_light_every_pixel_as_its_corners_would_within_tolerance` measures it.
    pub(super) fn patch(
        &self,
        (u0, u1, v0, v1): (f64, f64, f64, f64),
        depth: impl Fn(f64, f64) -> f64,
    ) -> Option<Patch> {
        let (um, vm) = ((u0 + u1) * 0.5, (v0 + v1) * 0.5);
        let (us, vs) = ([u0, um, u1], [v0, vm, v1]);
        let mut phases = [[[0.0; 2]; 3]; 3];
        let (mut near, mut far) = (f64::INFINITY, 0f64);
        for (row, &v) in phases.iter_mut().zip(&vs) {
            for (p, &u) in row.iter_mut().zip(&us) {
                let t = depth(u, v);
                (near, far) = (near.min(t), far.max(t));
                *p = self.phases(u, v, t);
            }
        }
        let mut span = 0f64;
        for wave in 0..2 {
            let (lo, hi) = phases
                .iter()
                .flatten()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                    (lo.min(p[wave]), hi.max(p[wave]))
                });
            span = span.max(hi - lo);
        }
        let bound = (1.0 + LEBESGUE) * QUADRATIC_ERROR * self.amplitude * span.powi(3);
        if !(bound <= PATCH_TOLERANCE && far <= near * MAX_PATCH_DEPTH_RATIO) {
            return None;
        }
        Some(Patch {
            origin: (u0, v0),
            scale: (1.0 / (u1 - u0), 1.0 / (v1 - v0)),
            values: phases.map(|row| row.map(|p| self.field_of(p))),
        })
    }
}

/// `max |x (x - 1/2) (x - 1)| / 6` over `[0, 1]` (0.00802), rounded up: the factor of
/// `max |f'''|` in the error of quadratic interpolation at `0, 1/2, 1`.
const QUADRATIC_ERROR: f64 = 0.0081;
/// The Lebesgue constant of quadratic interpolation at `0, 1/2, 1`: `max sum |l_k(x)|`.
const LEBESGUE: f64 = 1.25;
/// Most a patch's far corner may be deeper than its near one (a ratio): the phases are
/// then affine in the patch's coordinates to a few per cent.
const MAX_PATCH_DEPTH_RATIO: f64 = 1.05;

/// How far a [`Patch`] may be from the light field (relative illumination: `1e-4` is under
/// 0.03 gray levels at full scale).
pub(super) const PATCH_TOLERANCE: f64 = 1e-4;

/// The light field over a pixel rectangle of one plane, biquadratic
/// ([`LightField::patch`]).
#[derive(Debug, Clone, Copy)]
pub(super) struct Patch {
    origin: (f64, f64),
    /// Reciprocal sides of the rectangle.
    scale: (f64, f64),
    /// The field at `x, y in {0, 1/2, 1}`, row by row (`values[y][x]`).
    values: [[f64; 3]; 3],
}

impl Patch {
    /// The patch along the row of the rectangle at `v`: the biquadratic
    /// `sum_y l_y(y) sum_x values[y][x] l_x(x)` with its sum over `y` taken once, so that
    /// each corner of the row costs one quadratic in `x`.
    #[inline]
    pub(super) fn row(&self, v: f64) -> PatchRow {
        let by = lagrange(self.y(v));
        let mut weights = [0.0; 3];
        for (row, wy) in self.values.iter().zip(by) {
            for (w, value) in weights.iter_mut().zip(row) {
                *w += wy * value;
            }
        }
        PatchRow {
            origin: self.origin.0,
            scale: self.scale.0,
            weights,
        }
    }

    /// For the column of pixels between the corners `u_left` and `u_right`: the patch
    /// summed over those two corners along `x`, a quarter of it, per node along `y`
    /// (`sum_x values[y][x] (l_x(x_left) + l_x(x_right)) / 4`). With [`Patch::rows`] it
    /// gives each pixel's mean over its four corners ([`pixel_mean`]).
    #[inline]
    pub(super) fn column(&self, (u_left, u_right): (f64, f64)) -> [f64; 3] {
        let (left, right) = (lagrange(self.x(u_left)), lagrange(self.x(u_right)));
        self.values.map(|row| {
            0.25 * (row[0] * (left[0] + right[0]) + row[1] * (left[1] + right[1]) + row[2] * (left[2] + right[2]))
        })
    }

    /// For the row of pixels between the corners `v_top` and `v_bottom`: the basis along
    /// `y` summed over those two corners (`l_y(y_top) + l_y(y_bottom)`).
    #[inline]
    pub(super) fn rows(&self, (v_top, v_bottom): (f64, f64)) -> [f64; 3] {
        let (top, bottom) = (lagrange(self.y(v_top)), lagrange(self.y(v_bottom)));
        [top[0] + bottom[0], top[1] + bottom[1], top[2] + bottom[2]]
    }

    /// The patch's coordinate `x in [0, 1]` across the rectangle at `u`.
    #[inline]
    fn x(&self, u: f64) -> f64 {
        (u - self.origin.0) * self.scale.0
    }

    /// Its coordinate `y in [0, 1]` down the rectangle at `v`.
    #[inline]
    fn y(&self, v: f64) -> f64 {
        (v - self.origin.1) * self.scale.1
    }
}

/// A pixel's illumination from a [`Patch`]: its mean over the pixel's four corners, from
/// the pixel's column ([`Patch::column`]) and row ([`Patch::rows`]); the biquadratic is
/// linear in its values, so this is the mean of the patch at the four corners (to
/// rounding, and unless the floor at [`MIN_ILLUMINATION`] cuts a corner).
#[inline]
pub(super) fn pixel_mean(column: &[f64; 3], rows: &[f64; 3]) -> f32 {
    clamp(column[0] * rows[0] + column[1] * rows[1] + column[2] * rows[2])
}

/// A [`Patch`] along one row ([`Patch::row`]).
#[derive(Debug, Clone, Copy)]
pub(super) struct PatchRow {
    origin: f64,
    scale: f64,
    /// The field's weights of the Lagrange basis along `x` on this row.
    weights: [f64; 3],
}

impl PatchRow {
    /// Illumination at `u` on the row.
    #[inline]
    pub(super) fn at(&self, u: f64) -> f32 {
        let bx = lagrange((u - self.origin) * self.scale);
        clamp(self.weights[0] * bx[0] + self.weights[1] * bx[1] + self.weights[2] * bx[2])
    }
}

/// The Lagrange basis at nodes `0, 1/2, 1`, at `x`.
#[inline]
fn lagrange(x: f64) -> [f64; 3] {
    [2.0 * (x - 0.5) * (x - 1.0), -4.0 * x * (x - 1.0), 2.0 * x * (x - 0.5)]
}

/// Relative illumination from the field: floored at [`MIN_ILLUMINATION`].
#[inline]
fn clamp(field: f64) -> f32 {
    field.max(MIN_ILLUMINATION) as f32
}

/// Entries of the table of `cos` and `sin` over a turn: a power of two.
const TABLE_SIZE: usize = 256;
/// `2 pi / TABLE_SIZE` in three parts (Cody and Waite; fdlibm's `pi/2` split over 64): the
/// first has 20 trailing zero bits, so `k STEP_1` is exact for the `k` of room-scale
/// arguments.
const STEP_1: f64 = 1.570_796_326_734_125_6 / 64.0;
const STEP_2: f64 = 6.077_100_506_303_966e-11 / 64.0;
const STEP_3: f64 = 2.022_266_248_795_950_6e-21 / 64.0;
/// Most table steps an argument may be from zero for the reduction to be exact; beyond
/// it, libm's `cos`.
const MAX_STEPS: f64 = (1u64 << 20) as f64;

/// `cos` and `sin` of `j 2 pi / TABLE_SIZE`, `j < TABLE_SIZE`, from libm.
fn table() -> &'static [(f64, f64); TABLE_SIZE] {
    static TABLE: std::sync::OnceLock<[(f64, f64); TABLE_SIZE]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        std::array::from_fn(|j| {
            let a = j as f64 * (2.0 * std::f64::consts::PI / TABLE_SIZE as f64);
            (a.cos(), a.sin())
        })
    })
}

/// `cos x` without a libm call: `x = j 2 pi / N + r` with `|r| <= pi / N`, then
/// `cos x = cos(a_j) cos r - sin(a_j) sin r`, the table's values times short series of
/// `r` (its first dropped terms below `1e-17`). Within a few ulp of libm's.
#[inline]
pub(crate) fn cos(x: f64) -> f64 {
    let steps = x * (TABLE_SIZE as f64 / (2.0 * std::f64::consts::PI));
    if !(steps.abs() < MAX_STEPS) {
        return x.cos();
    }
    // Round half away from zero without libm.
    let k = (steps + 0.5f64.copysign(steps)) as i64;
    let kf = k as f64;
    let r = ((x - kf * STEP_1) - kf * STEP_2) - kf * STEP_3;
    let z = r * r;
    let cos_r = 1.0 - z * (0.5 - z * (1.0 / 24.0 - z * (1.0 / 720.0)));
    let sin_r = r * (1.0 - z * (1.0 / 6.0 - z * (1.0 / 120.0)));
    let (c, s) = table()[(k & (TABLE_SIZE as i64 - 1)) as usize];
    c * cos_r - s * sin_r
}

#[cfg(test)]
mod tests {
    use super::*;

    /// How far from libm's `cos` ours may be.
    const COS_TOLERANCE: f64 = 1e-15;

    /// Over the arguments the light field makes (a few hundred radians at most) and far
    /// beyond, within 1e-15 of libm's cosine (a few ulp; the illumination is an `f32`,
    /// whose ulp is 6e-8).
    #[test]
    fn cos_is_libm_s_to_a_few_ulp() {
        let mut worst: f64 = 0.0;
        for i in 0..2_000_000 {
            let x = -1000.0 + 2000.0 * (i as f64 + 0.37) / 2e6;
            worst = worst.max((cos(x) - x.cos()).abs());
        }
        for x in [
            0.0,
            1e-300,
            std::f64::consts::FRAC_PI_4,
            1e7,
            -3e9,
            f64::INFINITY,
            f64::NAN,
        ] {
            let (ours, libm) = (cos(x), x.cos());
            assert!(
                ours == libm || (ours - libm).abs() <= COS_TOLERANCE || (ours.is_nan() && libm.is_nan()),
                "{x}"
            );
        }
        assert!(worst <= COS_TOLERANCE, "worst error {worst:e}");
    }
}
