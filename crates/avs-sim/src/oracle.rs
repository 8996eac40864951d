//! The ground-truth oracle (docs/design.md §4): every signal the pixel pipeline estimates,
//! computed from the true `A` and the true pose. Every later test compares against it.

use super::{TrueCamera, World};
use avs_core::geometry::{so3, HomogeneousPixel, Intrinsics, Mat3, PixelPoint, Pose, Vec3};
use avs_core::signals::ServoPoint;

/// Ground truth of one frame.
#[derive(Debug, Clone)]
pub struct Truth {
    /// `(R, x_f)` of (2): maps desired-frame coordinates to current-frame coordinates.
    pub camera_from_desired: Pose,
    /// Unit normal `n*` of the target plane in `F*` and its distance `d*` (3).
    pub normal_in_desired: Vec3,
    /// `d*`.
    pub distance_in_desired: f64,
    /// `x_h = x_f / d*` (5).
    pub x_h: Vec3,
    /// Euclidean homography `H = R + x_h n*^T` (8).
    pub h: Mat3,
    /// Pixel homography `G = A H A^-1` (12), scaled so that `p_i = alpha_i G p_i*`.
    pub g: Mat3,
    /// `g33`, the bottom-right entry of `G`.
    pub g33: f64,
    /// `G_n = G / g33`.
    pub g_n: Mat3,
    /// `R_bar = A R A^-1` (14).
    pub r_bar: Mat3,
    /// Rotation angle `theta` of `R` in `[0, pi]` (17).
    pub theta: f64,
    /// Unit rotation axis `u` of `R` (17); `e_z` when `theta = 0`.
    pub axis: Vec3,
    /// Current pixel points `p_1..p_4`.
    pub points: [PixelPoint; 4],
    /// Desired pixel points `p_1*..p_4*`.
    pub desired_points: [PixelPoint; 4],
    /// Depths `z_i` in `F` and `z_i*` in `F*`.
    pub depths: [f64; 4],
    /// `z_i*`.
    pub desired_depths: [f64; 4],
    /// Depth ratios `alpha_i = z_i* / z_i` (8).
    pub alpha: [f64; 4],
    /// `e_v = [u1 - u1*, v1 - v1*, ln z1 - ln z1*]` (24)-(25) of `O_1`.
    pub e_v: Vec3,
    /// The target's centre (the world origin) in the current image, its depth `z_c`.
    pub center: (PixelPoint, f64),
    /// The same in the desired image, `z_c*`.
    pub desired_center: (PixelPoint, f64),
    /// Vanishing points of the world's line families in the current image, in family order.
    pub vanishing_points: Vec<HomogeneousPixel>,
    /// The same in the desired image.
    pub desired_vanishing_points: Vec<HomogeneousPixel>,
}

impl Truth {
    /// Truth for the camera at `camera_from_desired`.
    pub fn new(camera: &TrueCamera, world: &World, camera_from_desired: &Pose) -> Truth {
        let k = camera.true_intrinsics();
        let a = k.matrix();
        let a_inv = k.inverse_matrix();
        let (n_star, d_star) = world.target_plane_in_desired();
        let r = camera_from_desired.rotation;
        let x_f = camera_from_desired.translation;
        let x_h = x_f / d_star;
        let h = r + x_h * n_star.transpose();
        let g = a * h * a_inv;
        let g33 = g[(2, 2)];
        let points_in_desired = world
            .target_points_in_world
            .map(|o| world.desired_from_world.transform_point(&o));
        let points_in_camera = points_in_desired.map(|m| camera_from_desired.transform_point(&m));
        let desired_depths = points_in_desired.map(|m| m[2]);
        let depths = points_in_camera.map(|m| m[2]);
        let points = points_in_camera.map(|m| k.project(&m));
        let desired_points = points_in_desired.map(|m| k.project(&m));
        let alpha = [0, 1, 2, 3].map(|i| desired_depths[i] / depths[i]);
        let center_in_desired = world.desired_from_world.transform_point(&Vec3::zeros());
        let center_in_camera = camera_from_desired.transform_point(&center_in_desired);
        let aa = so3::angle_axis(&r);
        let desired_from_world = world.desired_from_world;
        let camera_from_world = *camera_from_desired * desired_from_world;
        let vp = |pose: &Pose, d: &Vec3| {
            HomogeneousPixel::new(a * pose.transform_direction(d)).expect("A R d is non-zero for a unit d")
        };
        Truth {
            camera_from_desired: *camera_from_desired,
            normal_in_desired: n_star,
            distance_in_desired: d_star,
            x_h,
            h,
            g,
            g33,
            g_n: g / g33,
            r_bar: a * r * a_inv,
            theta: aa.theta,
            axis: aa.axis,
            points,
            desired_points,
            depths,
            desired_depths,
            alpha,
            e_v: Vec3::new(
                points[0].u - desired_points[0].u,
                points[0].v - desired_points[0].v,
                -alpha[0].ln(),
            ),
            center: (k.project(&center_in_camera), center_in_camera[2]),
            desired_center: (k.project(&center_in_desired), center_in_desired[2]),
            vanishing_points: world
                .families
                .iter()
                .map(|f| vp(&camera_from_world, &f.direction_in_world))
                .collect(),
            desired_vanishing_points: world
                .families
                .iter()
                .map(|f| vp(&desired_from_world, &f.direction_in_world))
                .collect(),
        }
    }
}

/// The truth of the servo point `O_1` of `e_v` (see [`ServoPoint`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoTruth {
    /// Current image.
    pub point: PixelPoint,
    /// Desired image.
    pub desired: PixelPoint,
    /// `alpha_1 = z_1* / z_1`.
    pub alpha: f64,
    /// `z_1*`.
    pub desired_depth: f64,
    /// `e_v = [u1 - u1*, v1 - v1*, ln z1 - ln z1*]`.
    pub e_v: Vec3,
}

impl Truth {
    /// The servo point's truth.
    pub fn servo(&self, kind: ServoPoint) -> ServoTruth {
        let (point, desired, z, z_star) = match kind {
            ServoPoint::First => (
                self.points[0],
                self.desired_points[0],
                self.depths[0],
                self.desired_depths[0],
            ),
            ServoPoint::Center => (
                self.center.0,
                self.desired_center.0,
                self.center.1,
                self.desired_center.1,
            ),
        };
        ServoTruth {
            point,
            desired,
            alpha: z_star / z,
            desired_depth: z_star,
            e_v: Vec3::new(point.u - desired.u, point.v - desired.v, (z / z_star).ln()),
        }
    }
}

/// What a ray to one probe point of the target plate meets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ProbeView {
    /// The plate itself, inside the image.
    Seen,
    /// The probe projects outside the image.
    OutOfImage,
    /// The probe is behind the camera, or a surface of the scene is in front of it.
    Blocked,
}

/// The probes of the plate: its corners (2 % in) and eight points on a circle of 1.3 radii
/// around each disk centre (or 5 % of the shortest side around each marker corner), each
/// with what its ray meets.
fn probe_views(world: &World, camera: &TrueCamera, camera_from_world: &Pose) -> Vec<ProbeView> {
    let scene = super::render::raster::Scene::new(world, camera, camera_from_world);
    let k = camera.true_intrinsics();
    let (w, h) = (camera.width as f64, camera.height as f64);
    let plate = world.target.plate();
    let ring = match &world.target.kind {
        super::world::TargetKind::Disks { radius, .. } => 1.3 * radius,
        super::world::TargetKind::Marker { .. } => 0.05 * world.target.shortest_side(),
    };
    let ((cx, cy), (hx, hy)) = (plate.center, plate.half);
    let mut probes: Vec<Vec3> = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
        .iter()
        .map(|&(sx, sy)| Vec3::new(cx + 0.98 * sx * hx, cy + 0.98 * sy * hy, 0.0))
        .collect();
    for o in &world.target_points_in_world {
        for j in 0..8 {
            let a = j as f64 * std::f64::consts::FRAC_PI_4;
            probes.push(o + Vec3::new(ring * a.cos(), ring * a.sin(), 0.0));
        }
    }
    probes
        .iter()
        .map(|x| {
            let xc = camera_from_world.transform_point(x);
            if !(xc[2] > 1e-3) {
                return ProbeView::Blocked;
            }
            let p = k.project(&xc);
            if !(p.u >= 0.0 && p.v >= 0.0 && p.u <= w - 1.0 && p.v <= h - 1.0) {
                ProbeView::OutOfImage
            } else if (scene.sample(p.u, p.v).depth - xc[2]).abs() < 1e-3 {
                ProbeView::Seen
            } else {
                ProbeView::Blocked
            }
        })
        .collect()
}

/// Whether nothing hides the target plate: rays through its corners (2 % in) and through
/// eight points on a circle of 1.3 radii around each disk centre (or marker corner) must
/// first hit the plate itself, within 1 mm of its depth, inside the image. The projection
/// of the plate can be in the image while a wall of the scene stands in front of it.
pub fn target_unoccluded(world: &World, camera: &TrueCamera, camera_from_world: &Pose) -> bool {
    probe_views(world, camera, camera_from_world)
        .iter()
        .all(|v| *v == ProbeView::Seen)
}

/// Whether the scene hides a part of the target plate that would be in the image: a ray to
/// one of [`target_unoccluded`]'s probes, inside the image, meets another surface first,
/// or a probe is behind the camera. A plate that only reaches out of the image is not
/// hidden.
pub fn target_occluded(world: &World, camera: &TrueCamera, camera_from_world: &Pose) -> bool {
    probe_views(world, camera, camera_from_world).contains(&ProbeView::Blocked)
}

/// How much of each line family the camera sees: per family of `world.families`, the
/// image length (px) of world edges along it that are inside the image (`margin` px from
/// the border) and can be resolved: the albedos seen 1.5 px to either side of the edge
/// differ by at least 0.05 and each side keeps its gray out to 3 px (bands too thin to
/// resolve do not count). Occlusion is accounted for, since every side is cast as a ray.
pub fn visible_family_lengths(world: &World, camera: &TrueCamera, camera_from_world: &Pose, margin: f64) -> Vec<f64> {
    let scene = super::render::raster::Scene::new(world, camera, camera_from_world);
    let k = camera.true_intrinsics();
    let (w, h) = (camera.width as f64, camera.height as f64);
    let mut lengths = vec![0.0; world.families.len()];
    for surface in &world.surfaces {
        for (a, b) in surface.edges() {
            let dir = (b - a).normalize();
            let Some(family) = world
                .families
                .iter()
                .position(|f| f.direction_in_world.cross(&dir).norm() < 1e-9)
            else {
                continue;
            };
            let steps = 200;
            let mut previous: Option<PixelPoint> = None;
            for i in 0..=steps {
                let x = a + (b - a) * (i as f64 / steps as f64);
                let xc = camera_from_world.transform_point(&x);
                if !(xc[2] > 1e-3) {
                    previous = None;
                    continue;
                }
                let p = k.project(&xc);
                let inside = p.u >= margin && p.v >= margin && p.u <= w - 1.0 - margin && p.v <= h - 1.0 - margin;
                if let (Some(q), true) = (previous, inside) {
                    let (du, dv) = (p.u - q.u, p.v - q.v);
                    let len = du.hypot(dv);
                    if len > 0.0 {
                        let (nu, nv) = (-dv / len, du / len);
                        let (mu, mv) = (0.5 * (p.u + q.u), 0.5 * (p.v + q.v));
                        let at = |t: f64| scene.sample(mu + t * nu, mv + t * nv).albedo;
                        let (l1, r1, l3, r3) = (at(1.5), at(-1.5), at(3.0), at(-3.0));
                        // A contrast, and the same gray out to 3 px on either side: an
                        // edge of bands too thin to resolve is not counted as seen.
                        if (l1 - r1).abs() >= 0.05 && (l1 - l3).abs() < 0.02 && (r1 - r3).abs() < 0.02 {
                            lengths[family] += len;
                        }
                    }
                }
                previous = inside.then_some(p);
            }
        }
    }
    lengths
}

/// The unknown constants of the adaptive controller, from `A` and `z1*` (paper (34), (33)).
///
/// With `m_1 = A^-1 p_1 = [b1 u + b2 v + b4, b3 v + b5, 1]` and `c = m_1 x w_c`, (31) gives
/// `[Y phi]_1 = a1 c1 + a2 c2 + (a4 - u) c3`, `[Y phi]_2 = a3 c2 + (a5 - v) c3`,
/// `[Y phi]_3 = c3`, and (33) expands into the monomials of the controller's regressors
/// [`avs_core::control::regressors`] (15, 13 and 5 terms). `phi_i` holds each monomial's
/// coefficient; `tests/control.rs` checks `Y_i . phi_i` against (33) computed directly.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerTruth {
    /// `eta_1 = b2/b3, eta_2 = b4, eta_3 = b5` (34).
    pub eta: [f64; 3],
    /// Coefficients of [`avs_core::control::regressors::Y1_TERMS`].
    pub phi1: [f64; 15],
    /// Coefficients of [`avs_core::control::regressors::Y2_TERMS`].
    pub phi2: [f64; 13],
    /// Coefficients of [`avs_core::control::regressors::Y3_TERMS`].
    pub phi3: [f64; 5],
}

impl ControllerTruth {
    /// The constants for intrinsics `k` (the true `A`, or `S A` in scaled pixels) and `z1*`.
    pub fn new(k: &Intrinsics, z1_star: f64) -> Self {
        let [a1, a2, _a3, a4, _a5] = k.a;
        let [b1, b2, b3, b4, b5] = k.b();
        let z = z1_star;
        let (p, q, r) = (a2 / a1, a4 / a1, b1);
        ControllerTruth {
            eta: [b2 / b3, b4, b5],
            phi1: [
                z * (p - q * b5),
                z * (q * b4 - 1.0),
                z * (b5 - p * b4),
                -z * p * b1,
                z * (b3 - p * b2),
                z * (q * b1 - r * b4),
                z * q * b2,
                -z * r * b1,
                -z * r * b2,
                z * r * b5,
                -z * q * b3,
                z * r * b3,
                -p,
                r,
                -q,
            ],
            phi2: [
                z * (1.0 + b5 * b5),
                -z * b1,
                -z * b2,
                -z * b4,
                -z * b1 * b5,
                -z * (b2 * b5 + b3 * b4),
                -z * b4 * b5,
                -z * b1 * b3,
                -z * b2 * b3,
                2.0 * z * b3 * b5,
                z * b3 * b3,
                b3,
                b5,
            ],
            phi3: [z * b1, z * b2, z * b4, -z * b3, -z * b5],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{Layout, Polarity, TargetKind, TargetSpec, WorldSpec};
    use approx::assert_relative_eq;

    fn world(rotation: Vec3) -> World {
        World::build(
            &WorldSpec {
                layout: Layout::Alcove,
                clutter: 0.0,
                variation: 0.0,
                seed: 1,
                desired_distance: 1.2,
                desired_rotation: rotation,
            },
            TargetSpec::square(
                0.2,
                TargetKind::Disks {
                    radius: 0.02,
                    polarity: Polarity::Dark,
                    mark: false,
                    center_disk: false,
                },
            ),
            Polarity::Dark,
        )
    }

    fn camera() -> TrueCamera {
        TrueCamera::new(640, 480, [820.0, 6.0, 790.0, 300.0, 260.0])
    }

    #[test]
    fn identity_pose_gives_identity_homography_and_unit_depth_ratios() {
        let t = Truth::new(&camera(), &world(Vec3::new(0.1, 0.2, 0.3)), &Pose::identity());
        assert_relative_eq!(t.g, Mat3::identity(), epsilon = 1e-12);
        assert_relative_eq!(t.g_n, Mat3::identity(), epsilon = 1e-12);
        assert_relative_eq!(t.r_bar, Mat3::identity(), epsilon = 1e-12);
        assert_eq!(t.theta, 0.0);
        for i in 0..4 {
            assert_relative_eq!(t.alpha[i], 1.0, epsilon = 1e-12);
            assert_relative_eq!(t.points[i].u, t.desired_points[i].u, epsilon = 1e-9);
        }
        assert_relative_eq!(t.e_v, Vec3::zeros(), epsilon = 1e-9);
    }

    #[test]
    fn hand_computed_pure_translation_along_the_axis() {
        // Desired camera frontal at d* = 1.2; move back by 0.3 m: x_f = (0, 0, 0.3).
        let w = world(Vec3::zeros());
        let pose = Pose::new(Mat3::identity(), Vec3::new(0.0, 0.0, 0.3));
        let t = Truth::new(&camera(), &w, &pose);
        // n* = e_z, H = I + x_h e_z^T; all z_i* = 1.2, z_i = 1.5: alpha = 0.8.
        for i in 0..4 {
            assert_relative_eq!(t.alpha[i], 1.2 / 1.5, epsilon = 1e-12);
        }
        assert_relative_eq!(
            t.h,
            Mat3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.25),
            epsilon = 1e-12
        );
        // G = A H A^-1 has g33 = 1.25; the points shrink towards the principal point by 0.8.
        assert_relative_eq!(t.g33, 1.25, epsilon = 1e-12);
        let a = camera().true_intrinsics().a;
        for i in 0..4 {
            let (du, dv) = (t.points[i].u - a[3], t.points[i].v - a[4]);
            let (du0, dv0) = (t.desired_points[i].u - a[3], t.desired_points[i].v - a[4]);
            assert_relative_eq!(du, 0.8 * du0, epsilon = 1e-9);
            assert_relative_eq!(dv, 0.8 * dv0, epsilon = 1e-9);
        }
        assert_relative_eq!(t.e_v[2], (1.5f64 / 1.2).ln(), epsilon = 1e-12);
    }

    #[test]
    fn homography_maps_desired_points_with_depth_ratios() {
        let w = world(Vec3::new(0.05, -0.1, 0.2));
        let pose = Pose::from_rotation_vector(Vec3::new(0.3, -0.4, 1.0), Vec3::new(0.1, -0.05, 0.2));
        let t = Truth::new(&camera(), &w, &pose);
        for i in 0..4 {
            // p_i = alpha_i G p_i* (12), and alpha_i = 1 / (g33 (G_n p_i*)_3) (docs/design.md §2.5).
            let p = t.g * t.desired_points[i].to_homogeneous() * t.alpha[i];
            assert_relative_eq!(p, t.points[i].to_homogeneous(), epsilon = 1e-9);
            let alpha = 1.0 / (t.g33 * (t.g_n * t.desired_points[i].to_homogeneous())[2]);
            assert_relative_eq!(alpha, t.alpha[i], epsilon = 1e-12);
        }
        // R_bar is similar to R: same trace, and R_bar u_bar = u_bar with u_bar = A u.
        assert_relative_eq!(t.r_bar.trace(), pose.rotation.trace(), epsilon = 1e-12);
        let u_bar = camera().true_intrinsics().matrix() * t.axis;
        assert_relative_eq!(t.r_bar * u_bar, u_bar, epsilon = 1e-9);
        // Vanishing points are moved by R_bar alone (the plane at infinity ignores translation).
        for (v, v_star) in t.vanishing_points.iter().zip(&t.desired_vanishing_points) {
            let mapped = HomogeneousPixel::new(t.r_bar * v_star.vector()).unwrap();
            assert!(mapped.angle_to(v) < 1e-12);
        }
    }

    #[test]
    fn eta_matches_paper_36() {
        let k = Intrinsics::new([800.0, 10.0, 700.0, 320.0, 240.0]);
        let ct = ControllerTruth::new(&k, 1.0);
        let [a1, a2, a3, a4, a5] = k.a;
        assert_relative_eq!(ct.eta[0], (-a2 / (a1 * a3)) / (1.0 / a3), epsilon = 1e-15);
        assert_relative_eq!(ct.eta[1], (a2 * a5 - a3 * a4) / (a1 * a3), epsilon = 1e-15);
        assert_relative_eq!(ct.eta[2], -a5 / a3, epsilon = 1e-15);
    }
}
