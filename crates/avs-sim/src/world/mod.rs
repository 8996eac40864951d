//! The simulated world: the target plate and a scene of textured planar surfaces whose
//! edges form families of parallel lines in several 3D directions.
//!
//! World frame `W` = target frame: origin at the target's centre (the centroid of its four
//! points), `x` right, `y` down, `z` into the plate (away from the desired camera). The
//! target plane is `z = 0`. Target points `O_1..O_4` are the design's (`design`), clockwise
//! as seen from the desired camera; for the square of side `s`, `O_1 = (-s/2, -s/2)`
//! (top-left), `O_2 = (s/2, -s/2)`, `O_3 = (s/2, s/2)`, `O_4 = (-s/2, s/2)`, so that
//! `O_1O_2 || O_4O_3` and `O_1O_4 || O_2O_3` (docs/design.md §2.2(b)).
//!
//! Layouts ([`Layout`]; one builder each in `build`):
//! * `alcove` (default): the plate hangs on the back wall of an alcove (floor with
//!   tiles, striped side walls, a sloped roof with diagonal battens) set in the front wall
//!   of a room. From the desired view this shows four line families, no three of them
//!   coplanar: `x`, `y`, `z` and the roof diagonal.
//! * `plate`: the plate alone in an empty sky (for tests of the renderer and the target stage).
//! * `wall`: the plate on a large wall of stripes and distractor blobs.
//! * `floor`: the plate on a large wall standing on a floor tiled at an angle to it.

use avs_core::design::{CENTER_DISK_RADIUS_RATIO, MARK_FRACTION, MARK_RADIUS_RATIO};
use avs_core::geometry::{Pose, Vec3};

mod build;
mod clutter;
pub(crate) mod outline;
mod uniform;
pub(crate) use uniform::Over;

pub(crate) use clutter::{Clutter, ClutterSpec};
use uniform::circle_meets_box;

pub use avs_core::design::{MarkerBits, Polarity};

/// What the four target points are.
#[derive(Debug, Clone, PartialEq)]
pub enum TargetKind {
    /// Four disks; their centres are `O_1..O_4`.
    Disks {
        /// Disk radius in metres.
        radius: f64,
        /// Disk/plate contrast.
        polarity: Polarity,
        /// A small extra dot on the side `O_1 -> O_2`, [`MARK_FRACTION`] of the way from
        /// `O_1`, of radius [`MARK_RADIUS_RATIO`]` r`, so that the labels survive any
        /// in-plane rotation.
        mark: bool,
        /// A larger disk (radius [`CENTER_DISK_RADIUS_RATIO`]` r`) at the centroid of
        /// `O_1..O_4`: clutter on the plate.
        center_disk: bool,
    },
    /// A square fiducial marker; its outer black corners are `O_1..O_4` (the points are
    /// then a square centred on the origin, sides along the axes: [`TargetSpec::square`]).
    Marker {
        /// The marker's cells.
        bits: MarkerBits,
    },
}

/// The target: where its four points are, and what they are.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetSpec {
    /// `O_1..O_4` on the plate, metres: `x` right, `y` down, clockwise as seen from the
    /// front, centred on their centroid (a convex quadrilateral).
    pub points: [(f64, f64); 4],
    /// Disks or marker.
    pub kind: TargetKind,
}

/// The rectangle of the plate carrying the target, sides along the plate's axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlateRect {
    /// Centre, plate coordinates, metres.
    pub center: (f64, f64),
    /// Half extents along `x` and `y`, metres.
    pub half: (f64, f64),
}

impl PlateRect {
    /// The four corners, clockwise from the top-left (as seen from the front).
    pub fn corners(&self) -> [(f64, f64); 4] {
        let ((cx, cy), (hx, hy)) = (self.center, self.half);
        [
            (cx - hx, cy - hy),
            (cx + hx, cy - hy),
            (cx + hx, cy + hy),
            (cx - hx, cy + hy),
        ]
    }
}

/// Gray levels in `[0, 1]` (albedo, before lighting and sensor).
pub type Albedo = f32;

/// A texture on a surface, in the surface's local coordinates `(s1, s2)` in metres.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Pattern {
    /// One gray level.
    Uniform(Albedo),
    /// A checkerboard of squares of side `size` aligned with the local axes.
    Checker {
        /// Square side in metres.
        size: f64,
        /// `1 / size` (a product is cheaper than a quotient per sample).
        per_m: f64,
        /// Gray of the even squares.
        a: Albedo,
        /// Gray of the odd squares.
        b: Albedo,
    },
    /// Parallel bands; their edges run along `(edge_normal[1], -edge_normal[0])` in local axes.
    Stripes {
        /// Width of two bands in metres.
        period: f64,
        /// Bands per metre, `2 / period`.
        bands_per_m: f64,
        /// Unit normal of the edges in local axes: `(-sin a, cos a)` for edges at angle `a`
        /// (see [`Pattern::stripes`]).
        edge_normal: [f64; 2],
        /// Gray of the even bands.
        a: Albedo,
        /// Gray of the odd bands.
        b: Albedo,
    },
    /// The target plate.
    Target {
        /// The target.
        spec: TargetSpec,
        /// Plate gray.
        plate: Albedo,
        /// Feature gray (disks or black marker cells).
        ink: Albedo,
    },
}

impl Pattern {
    /// Stripes whose edges run at `edge_angle` in local axes.
    pub(crate) fn stripes(period: f64, edge_angle: f64, a: Albedo, b: Albedo) -> Pattern {
        Pattern::Stripes {
            period,
            bands_per_m: 2.0 / period,
            edge_normal: [-edge_angle.sin(), edge_angle.cos()],
            a,
            b,
        }
    }

    /// A checkerboard of squares of side `size`.
    pub(crate) fn checker(size: f64, a: Albedo, b: Albedo) -> Pattern {
        Pattern::Checker {
            size,
            per_m: 1.0 / size,
            a,
            b,
        }
    }
}

/// A textured planar rectangle: `center + s1 axes[0] + s2 axes[1]`, `|s_k| <= half[k]`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Surface {
    /// Name for diagnostics.
    pub(crate) name: &'static str,
    /// Centre in world coordinates.
    pub(crate) center: Vec3,
    /// Orthonormal in-plane axes.
    pub(crate) axes: [Vec3; 2],
    /// Half extents along the axes.
    pub(crate) half: [f64; 2],
    /// Texture.
    pub(crate) pattern: Pattern,
    /// Distractors over the texture.
    pub(crate) clutter: Option<Clutter>,
}

/// A family of parallel 3D edges, by its direction in the world frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LineFamily {
    /// Name (`x`, `y`, `z`, `roof-diagonal`, ...).
    pub name: String,
    /// Unit direction in world coordinates.
    pub direction_in_world: Vec3,
}

/// Which scene surrounds the target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Layout {
    /// Target in an alcove of a room (four line families).
    Alcove,
    /// Target alone in an empty sky.
    Plate,
    /// Target on a large flat wall of stripes and distractor blobs (steep views, clutter).
    Wall,
    /// Target on a large wall standing on a floor tiled at an angle to the wall, nothing
    /// else (an open room corner): two off-plane families, the tile edges; nothing hides the
    /// target from above or from the sides.
    Floor,
}

/// What the world builder needs.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldSpec {
    /// Scene layout.
    pub layout: Layout,
    /// Distractor density `0..=1`.
    pub clutter: f64,
    /// How much dimensions, periods and grays vary with the seed, `0..=1`.
    pub variation: f64,
    /// Seed for clutter placement and variation.
    pub seed: u64,
    /// Desired distance from the target plane, metres.
    pub desired_distance: f64,
    /// Rotation of the desired camera about its own axes (rotation vector, radians).
    pub desired_rotation: Vec3,
}

/// The world: where the desired camera is, the target, the surfaces and the line families.
#[derive(Debug, Clone)]
pub struct World {
    /// The desired camera frame `F*` relative to the world.
    pub desired_from_world: Pose,
    /// The target.
    pub target: TargetSpec,
    /// `O_1..O_4` in world coordinates.
    pub target_points_in_world: [Vec3; 4],
    /// Everything that can be seen: the target's plate first.
    pub(crate) surfaces: Vec<Surface>,
    /// The line families present in the scene.
    pub families: Vec<LineFamily>,
    /// Gray of rays that hit nothing.
    pub sky: Albedo,
}

/// The plate's margin around the dots: this many dot radii, or this fraction of the dots'
/// smaller extent, whichever is larger.
const PLATE_MARGIN_RADII: f64 = 2.5;
/// See [`PLATE_MARGIN_RADII`].
const PLATE_MARGIN_OF_EXTENT: f64 = 0.15;

impl TargetSpec {
    /// The points of the square of side `side`, centred: `O_1` top-left.
    pub fn square(side: f64, kind: TargetKind) -> TargetSpec {
        let h = side / 2.0;
        TargetSpec {
            points: [(-h, -h), (h, -h), (h, h), (-h, h)],
            kind,
        }
    }

    /// The bounding box of the four points: `(x_min, y_min), (x_max, y_max)`.
    fn bounds(&self) -> ((f64, f64), (f64, f64)) {
        let p = &self.points;
        let fold = |f: fn(f64, f64) -> f64, start: f64, k: fn(&(f64, f64)) -> f64| p.iter().map(k).fold(start, f);
        (
            (
                fold(f64::min, f64::INFINITY, |q| q.0),
                fold(f64::min, f64::INFINITY, |q| q.1),
            ),
            (
                fold(f64::max, f64::NEG_INFINITY, |q| q.0),
                fold(f64::max, f64::NEG_INFINITY, |q| q.1),
            ),
        )
    }

    /// The plate carrying the target: the points' bounding box plus a margin (dots: the
    /// larger of 2.5 radii and 15% of the box's smaller extent; marker: one cell).
    pub fn plate(&self) -> PlateRect {
        let ((x0, y0), (x1, y1)) = self.bounds();
        let center = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let (hx, hy) = ((x1 - x0) / 2.0, (y1 - y0) / 2.0);
        let half = match &self.kind {
            TargetKind::Disks { radius, .. } => {
                let margin = (PLATE_MARGIN_RADII * radius).max(PLATE_MARGIN_OF_EXTENT * (x1 - x0).min(y1 - y0));
                (hx + margin, hy + margin)
            }
            TargetKind::Marker { bits } => {
                let grow = 1.0 + 2.0 / bits.cells as f64;
                (hx * grow, hy * grow)
            }
        };
        PlateRect { center, half }
    }

    /// The point `O_i` (`i` in `0..4`) in world coordinates.
    pub fn point(&self, i: usize) -> Vec3 {
        let (x, y) = self.points[i];
        Vec3::new(x, y, 0.0)
    }

    /// The shortest side of `O_1..O_4`, metres (a marker's side).
    pub fn shortest_side(&self) -> f64 {
        (0..4)
            .map(|k| {
                let (a, b) = (self.points[k], self.points[(k + 1) % 4]);
                (b.0 - a.0).hypot(b.1 - a.1)
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// The features as circles `(x, y, radius)`: the dots, then the mark and the centre
    /// disk when present. Empty for a marker.
    pub fn disks(&self) -> Vec<(f64, f64, f64)> {
        let mut out = Vec::new();
        self.for_each_disk(|x, y, r| {
            out.push((x, y, r));
            true
        });
        out
    }

    /// Whether plate point `(x, y)` is a feature (a disk, or a black cell of the marker).
    pub fn is_feature(&self, x: f64, y: f64) -> bool {
        match &self.kind {
            TargetKind::Disks {
                radius,
                mark,
                center_disk,
                ..
            } => {
                let r2 = radius * radius;
                if self
                    .points
                    .iter()
                    .any(|&(px, py)| (x - px).powi(2) + (y - py).powi(2) <= r2)
                {
                    return true;
                }
                if *mark {
                    let (a, b) = (self.points[0], self.points[1]);
                    let (mx, my) = (a.0 + MARK_FRACTION * (b.0 - a.0), a.1 + MARK_FRACTION * (b.1 - a.1));
                    let mr = MARK_RADIUS_RATIO * radius;
                    if (x - mx).powi(2) + (y - my).powi(2) <= mr * mr {
                        return true;
                    }
                }
                *center_disk && x * x + y * y <= (CENTER_DISK_RADIUS_RATIO * radius).powi(2)
            }
            TargetKind::Marker { bits } => {
                let ((x0, y0), (x1, y1)) = self.bounds();
                if x < x0 || x > x1 || y < y0 || y > y1 {
                    return false;
                }
                let (c, r) = self.marker_cell(bits.cells, x, y);
                bits.black[r * bits.cells + c]
            }
        }
    }

    /// The marker cell `(column, row)` of plate point `(x, y)` on a grid of `n x n` cells
    /// over the points' bounding box (clamped to it).
    fn marker_cell(&self, n: usize, x: f64, y: f64) -> (usize, usize) {
        let ((x0, y0), (x1, y1)) = self.bounds();
        let (cw, ch) = ((x1 - x0) / n as f64, (y1 - y0) / n as f64);
        (
            (((x - x0) / cw) as usize).min(n - 1),
            (((y - y0) / ch) as usize).min(n - 1),
        )
    }

    /// Albedo of the plate at plate coordinates `(x, y)` (world `x`, `y`).
    fn albedo(&self, x: f64, y: f64, plate: Albedo, ink: Albedo) -> Albedo {
        if self.is_feature(x, y) {
            ink
        } else {
            plate
        }
    }
}

/// `floor` without a libm call (the baseline x86-64 target has no rounding instruction).
#[inline]
pub(crate) fn fast_floor(x: f64) -> f64 {
    let t = x as i64 as f64;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

impl Surface {
    /// Albedo at local coordinates.
    #[inline]
    pub(crate) fn albedo(&self, s1: f64, s2: f64) -> Albedo {
        if let Some(blob) = self.clutter.as_ref().and_then(|c| c.blob_at(s1, s2)) {
            return blob;
        }
        self.pattern_albedo(s1, s2)
    }

    /// Albedo of the pattern alone (no distractor) at local coordinates.
    #[inline]
    pub(crate) fn pattern_albedo(&self, s1: f64, s2: f64) -> Albedo {
        match &self.pattern {
            Pattern::Uniform(g) => *g,
            Pattern::Checker { per_m, a, b, .. } => {
                let k = fast_floor(s1 * per_m) as i64 + fast_floor(s2 * per_m) as i64;
                if k & 1 == 0 {
                    *a
                } else {
                    *b
                }
            }
            Pattern::Stripes {
                bands_per_m,
                edge_normal,
                a,
                b,
                ..
            } => {
                // Distance across the bands, along the edge normal.
                let across = edge_normal[0] * s1 + edge_normal[1] * s2;
                if (fast_floor(across * bands_per_m) as i64) & 1 == 0 {
                    *a
                } else {
                    *b
                }
            }
            // The plate's axes are the world's `x` and `y`; its centre may be off the origin.
            Pattern::Target { spec, plate, ink } => spec.albedo(self.center[0] + s1, self.center[1] + s2, *plate, *ink),
        }
    }

    /// The unit normal.
    pub(crate) fn normal(&self) -> Vec3 {
        self.axes[0].cross(&self.axes[1])
    }

    /// World coordinates of local `(s1, s2)`.
    pub(crate) fn point(&self, s1: f64, s2: f64) -> Vec3 {
        self.center + self.axes[0] * s1 + self.axes[1] * s2
    }

    /// The straight edges this surface shows (its border and its texture's edges), as
    /// world-coordinate segments with their unit direction. Clutter is left out.
    pub(crate) fn edges(&self) -> Vec<(Vec3, Vec3)> {
        let [h1, h2] = self.half;
        let mut out = vec![
            (self.point(-h1, -h2), self.point(h1, -h2)),
            (self.point(h1, -h2), self.point(h1, h2)),
            (self.point(h1, h2), self.point(-h1, h2)),
            (self.point(-h1, h2), self.point(-h1, -h2)),
        ];
        match &self.pattern {
            Pattern::Checker { size, .. } => {
                for k in (-(h1 / size).floor() as i64)..=((h1 / size).floor() as i64) {
                    let s1 = k as f64 * size;
                    out.push((self.point(s1, -h2), self.point(s1, h2)));
                }
                for k in (-(h2 / size).floor() as i64)..=((h2 / size).floor() as i64) {
                    let s2 = k as f64 * size;
                    out.push((self.point(-h1, s2), self.point(h1, s2)));
                }
            }
            Pattern::Stripes {
                period, edge_normal, ..
            } => {
                // Lines n . s = k period / 2, clipped to the rectangle.
                let (n, t) = (*edge_normal, [edge_normal[1], -edge_normal[0]]);
                let reach = h1 * n[0].abs() + h2 * n[1].abs();
                let half_period = period / 2.0;
                for k in (-(reach / half_period).floor() as i64)..=((reach / half_period).floor() as i64) {
                    let c = k as f64 * half_period;
                    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
                    for (axis, h) in [(0, h1), (1, h2)] {
                        let base = c * n[axis];
                        if t[axis].abs() < 1e-12 {
                            if base.abs() > h {
                                lo = f64::INFINITY;
                            }
                        } else {
                            let (a, b) = ((-h - base) / t[axis], (h - base) / t[axis]);
                            lo = lo.max(a.min(b));
                            hi = hi.min(a.max(b));
                        }
                    }
                    if lo < hi {
                        let at = |tau: f64| self.point(c * n[0] + tau * t[0], c * n[1] + tau * t[1]);
                        out.push((at(lo), at(hi)));
                    }
                }
            }
            _ => {}
        }
        out
    }

    /// The four corners in world coordinates.
    pub(crate) fn corners(&self) -> [Vec3; 4] {
        let [h1, h2] = self.half;
        [
            self.point(-h1, -h2),
            self.point(h1, -h2),
            self.point(h1, h2),
            self.point(-h1, h2),
        ]
    }
}

impl World {
    /// Hang an opaque square occluder (side `2 half`, gray `albedo`) parallel to the target,
    /// `standoff` metres in front of it, centred on world point `(x, y)`. It hides whatever
    /// lies behind it from a camera in front of the target (fault injection, tracking tests).
    pub fn add_occluder(&mut self, x: f64, y: f64, half: f64, standoff: f64, albedo: Albedo) {
        self.surfaces.push(Surface {
            name: "occluder",
            center: Vec3::new(x, y, -standoff),
            axes: [Vec3::x(), Vec3::y()],
            half: [half, half],
            pattern: Pattern::Uniform(albedo),
            clutter: None,
        });
    }

    /// Remove every occluder.
    pub fn clear_occluders(&mut self) {
        self.surfaces.retain(|s| s.name != "occluder");
    }

    /// Paint over every texture whose edges run along the family `name` (a stripe pattern
    /// along it, or a checkerboard one of whose axes is along it) with the texture's mean
    /// gray: the family's lines vanish but for surface borders (fault injection). Returns the
    /// number of surfaces changed; `None` if the world has no such family.
    pub(crate) fn hide_family(&mut self, name: &str) -> Option<usize> {
        let direction = self.families.iter().find(|f| f.name == name)?.direction_in_world;
        let along = |d: Vec3| d.normalize().dot(&direction).abs() > 0.999;
        let mut changed = 0;
        for s in &mut self.surfaces {
            let flat = match &s.pattern {
                Pattern::Stripes { edge_normal, a, b, .. } => {
                    let edge = s.axes[0] * edge_normal[1] - s.axes[1] * edge_normal[0];
                    along(edge).then_some(0.5 * (a + b))
                }
                Pattern::Checker { a, b, .. } => (along(s.axes[0]) || along(s.axes[1])).then_some(0.5 * (a + b)),
                _ => None,
            };
            if let Some(gray) = flat {
                s.pattern = Pattern::Uniform(gray);
                changed += 1;
            }
        }
        Some(changed)
    }

    /// The names of the line families.
    pub(crate) fn family_names(&self) -> Vec<&str> {
        self.families.iter().map(|f| f.name.as_str()).collect()
    }

    /// The target plane's unit normal `n*` and distance `d*` in the desired frame (3).
    pub fn target_plane_in_desired(&self) -> (Vec3, f64) {
        let n = self.desired_from_world.transform_direction(&Vec3::z());
        let d = n.dot(&self.desired_from_world.transform_point(&Vec3::zeros()));
        (n, d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn spec(layout: Layout) -> WorldSpec {
        WorldSpec {
            layout,
            clutter: 0.3,
            variation: 0.5,
            seed: 7,
            desired_distance: 1.0,
            desired_rotation: Vec3::new(0.1, -0.2, 0.3),
        }
    }

    fn disks() -> TargetSpec {
        TargetSpec::square(
            0.2,
            TargetKind::Disks {
                radius: 0.02,
                polarity: Polarity::Dark,
                mark: true,
                center_disk: false,
            },
        )
    }

    #[test]
    fn desired_plane_distance_is_the_desired_distance() {
        let world = World::build(&spec(Layout::Alcove), disks(), Polarity::Dark);
        let (n, d) = world.target_plane_in_desired();
        assert_relative_eq!(d, 1.0, epsilon = 1e-12);
        for p in &world.target_points_in_world {
            let m = world.desired_from_world.transform_point(p);
            assert_relative_eq!(n.dot(&m), d, epsilon = 1e-12);
        }
    }

    #[test]
    fn alcove_has_four_families_no_three_coplanar() {
        let world = World::build(&spec(Layout::Alcove), disks(), Polarity::Dark);
        let dirs: Vec<Vec3> = world.families.iter().map(|f| f.direction_in_world).collect();
        assert_eq!(dirs.len(), 4);
        for i in 0..4 {
            for j in i + 1..4 {
                for k in j + 1..4 {
                    let det = nalgebra::Matrix3::from_columns(&[dirs[i], dirs[j], dirs[k]]).determinant();
                    assert!(det.abs() > 0.05, "families {i} {j} {k} nearly coplanar: {det}");
                }
            }
        }
    }

    #[test]
    fn disk_texture_has_disks_at_the_target_points() {
        let t = disks();
        for i in 0..4 {
            let p = t.point(i);
            assert_eq!(t.albedo(p[0], p[1], 0.9, 0.1), 0.1);
            assert_eq!(t.albedo(p[0] + 0.021, p[1], 0.9, 0.1), 0.9);
        }
    }
}
