//! Exact-area anti-aliasing of a block of pixels that sees one surface: each pixel's mean
//! albedo is the area each piece of the texture covers in it, not a count of samples.
//!
//! A block is pinned to surface `S` ([`super::raster`]): every ray through it meets `S`
//! first. So the pixel rectangle `[u0, u1] x [v0, v1]` shows exactly `S`'s texture
//! over the footprint, and the footprint's bounding box in `S`'s local coordinates holds
//! every piece that matters ([`Surface::outlines`]). Each piece is carried into the camera
//! frame (an affine map of the plane, `X = c + s1 e1 + s2 e2`), cut to the block's frustum
//! (the four planes through the camera centre and the rectangle's sides, and the near
//! plane), projected (`u = (A X)_1 / X_3`, straight lines stay straight) and rasterized
//! with exact area coverage (signed-area accumulation, `ab_glyph_rasterizer`).
//!
//! Ellipses are polygons of `N` vertices at the radius that keeps the area
//! (`rho = sqrt(2 pi / (N sin(2 pi / N)))` of the unit circle): their vertices lie outside
//! the true outline by about `R pi^2 / (3 N^2)` and their edges' midpoints inside it by
//! about `R pi^2 / (6 N^2)`, for an image radius of `R` pixels, and `N` is chosen so that the
//! larger is at most [`CHORD_TOLERANCE_PX`]. Only the
//! arc the box can see is built: from the ellipse's centre the box spans less than half a
//! turn, and the pie `[centre, arc]` over that angle cut to the block is the polygon cut
//! to the block.

use crate::world::outline::{Outlines, Shape};
use crate::world::Surface;
use ab_glyph_rasterizer::{point, Rasterizer};
use avs_core::geometry::Vec3;
use std::f64::consts::{PI, TAU};

/// Largest distance, pixels, between a flattened ellipse's outline and the true one.
pub(super) const CHORD_TOLERANCE_PX: f64 = 0.005;
/// Fewest vertices of a flattened ellipse.
const MIN_VERTICES: usize = 8;
/// Most vertices of a flattened ellipse's part in one block (else the block is sampled).
const MAX_ARC_VERTICES: usize = 512;
/// How much the image scale may grow across a block from the corner where it is taken
/// ([`Block::px_per_m`]): perspective within eight pixels stays below this unless the block
/// lies within about 16 pixels of a plane's horizon, where the outline error may reach
/// about twice [`CHORD_TOLERANCE_PX`].
const SCALE_MARGIN: f64 = 1.5;
/// Empty columns each side of the block in the raster: it drops a row's part of a line
/// that reaches left of its first column (which rounding can make happen at the block's
/// left side), and a line at the right side spills its cover into the next column.
const GUARD: usize = 1;
/// A polygon covering at least this fraction of the block covers all of it (rounding).
const FULL_FRACTION: f64 = 1.0 - 1e-9;

/// A surface's plane in the camera frame: `X = origin + s1 axes[0] + s2 axes[1]`.
#[derive(Debug, Clone, Copy)]
pub(super) struct PlaneInCamera {
    pub(super) origin: Vec3,
    pub(super) axes: [Vec3; 2],
}

impl PlaneInCamera {
    fn at(&self, s: [f64; 2]) -> Vec3 {
        self.origin + self.axes[0] * s[0] + self.axes[1] * s[1]
    }

    /// The plane as `n . X = d` with `d > 0`, `n` of unit length (`None`: the camera is
    /// on it).
    pub(super) fn facing(&self) -> Option<(Vec3, f64)> {
        let n = self.axes[0].cross(&self.axes[1]).normalize();
        let d = n.dot(&self.origin);
        match d {
            d if d > 0.0 => Some((n, d)),
            d if d < 0.0 => Some((-n, -d)),
            _ => None,
        }
    }
}

/// One block, as [`Coverage::mean_albedo`] needs it.
pub(super) struct Block {
    /// The half-spaces `h . X >= c` of its frustum.
    pub(super) frustum: [(Vec3, f64); 5],
    /// Its pixel rectangle's top-left corner `(u0, v0)` and its size in pixels.
    pub(super) corner: (f64, f64),
    pub(super) size: (usize, usize),
    /// The bounding box of its footprint in the surface's local coordinates.
    pub(super) lo: [f64; 2],
    pub(super) hi: [f64; 2],
    /// Most pixels per metre on the surface in it.
    pub(super) px_per_m: f64,
}

/// The scratch space of exact-area shading (one per band of rows, reused block to block).
pub(super) struct Coverage {
    raster: Rasterizer,
    outlines: Outlines,
    /// Every piece as a convex polygon of local points, one after the other, and each
    /// one's end in `local`, layer and sign.
    local: Vec<[f64; 2]>,
    polygons: Vec<Flat>,
    /// A polygon being cut: local points, then camera points.
    cut: [Vec<[f64; 2]>; 2],
    camera: [Vec<Vec3>; 2],
    /// The cut polygon in the block's pixel coordinates.
    pixels: Vec<[f64; 2]>,
}

/// A piece flattened to a convex polygon ([`Coverage::local`]).
#[derive(Debug, Clone, Copy)]
struct Flat {
    end: usize,
    layer: usize,
    hole: bool,
}

impl Default for Coverage {
    fn default() -> Self {
        Coverage {
            raster: Rasterizer::new(1, 1),
            outlines: Outlines::default(),
            local: Vec::new(),
            polygons: Vec::new(),
            cut: [Vec::new(), Vec::new()],
            camera: [Vec::new(), Vec::new()],
            pixels: Vec::new(),
        }
    }
}

impl Coverage {
    /// The mean albedo of each pixel of `block` (row-major, `size.0` wide) on `surface`,
    /// whose plane in the camera frame is `plane`; `false` (and `out` unspecified) when its
    /// outlines are too many to be worth it, and the block must be sampled.
    ///
    /// With `b` the albedo, `P_i` the pieces of the pattern's layer (disjoint) and `B_k`
    /// the distractors' (disjoint, each of albedo `g_k`, over the pattern), the mean over a
    /// pixel is
    ///
    /// ```text
    /// base + (b - base) (sum_i |P_i| - sum_ik |P_i n B_k|) + sum_k (g_k - base) |B_k|
    /// ```
    ///
    /// with `|.|` the fraction of the pixel covered (a ring's hole counts negative in its
    /// `B_k`): a sum of convex polygons' areas, each rasterized exactly.
    pub(super) fn mean_albedo(
        &mut self,
        surface: &Surface,
        plane: &PlaneInCamera,
        image_from_camera: &nalgebra::Matrix3<f64>,
        block: &Block,
        out: &mut [f32],
    ) -> bool {
        if !surface.outlines(block.lo, block.hi, &mut self.outlines) || !self.flatten_all(block) {
            return false;
        }
        let (bw, bh) = block.size;
        let base = self.outlines.base;
        out[..bw * bh].fill(base);
        if self.raster.dimensions() != (bw + 2 * GUARD, bh) {
            self.raster.reset(bw + 2 * GUARD, bh);
        }
        let pattern = self.outlines.pattern_layers;
        let sign = |flat: &Flat| if flat.hole { -1.0 } else { 1.0 };
        let mut start = 0;
        for i in 0..self.polygons.len() {
            let flat = self.polygons[i];
            let weight = sign(&flat) * (self.outlines.layers[flat.layer].0 - base);
            self.cut[0].clear();
            self.cut[0].extend_from_slice(&self.local[start..flat.end]);
            self.add(weight, plane, image_from_camera, block, out);
            // The pattern's pieces under each distractor do not show.
            if flat.layer < pattern {
                let mut other_start = 0;
                for k in 0..self.polygons.len() {
                    let other = self.polygons[k];
                    if other.layer >= pattern {
                        self.cut[0].clear();
                        self.cut[0].extend_from_slice(&self.local[start..flat.end]);
                        if intersect(&mut self.cut, &self.local[other_start..other.end]) {
                            self.add(-sign(&other) * weight, plane, image_from_camera, block, out);
                        }
                    }
                    other_start = other.end;
                }
            }
            start = flat.end;
        }
        true
    }

    /// Every piece of the outlines as a convex polygon of local points; `false` if an
    /// ellipse's arc in the block has too many vertices.
    fn flatten_all(&mut self, block: &Block) -> bool {
        self.local.clear();
        self.polygons.clear();
        let (outlines, local) = (&self.outlines, &mut self.local);
        for (layer, (_, pieces)) in outlines.layers().enumerate() {
            for piece in pieces {
                let fits = match piece.shape {
                    Shape::Polygon { vertices, len } => {
                        local.extend_from_slice(&vertices[..len]);
                        true
                    }
                    Shape::Ellipse { center, axes, sin_cos } => {
                        flatten(center, axes, sin_cos, block, |s| local.push(s))
                    }
                };
                if !fits {
                    return false;
                }
                self.polygons.push(Flat {
                    end: local.len(),
                    layer,
                    hole: piece.hole,
                });
            }
        }
        true
    }

    /// Add `weight` times the coverage of each pixel by the local polygon in `cut[0]`,
    /// cut to the block's frustum, to `out`.
    fn add(&mut self, weight: f32, plane: &PlaneInCamera, a: &nalgebra::Matrix3<f64>, block: &Block, out: &mut [f32]) {
        let [polygon, clipped] = &mut self.camera;
        polygon.clear();
        polygon.extend(self.cut[0].iter().map(|&s| plane.at(s)));
        for (h, c) in &block.frustum {
            clip(polygon, h, *c, clipped);
            std::mem::swap(polygon, clipped);
            if polygon.len() < 3 {
                return;
            }
        }
        let (bw, bh) = block.size;
        let (u0, v0) = block.corner;
        let pixel = |x: &Vec3| {
            let p = a * x;
            let (u, v) = (p[0] / p[2] - u0, p[1] / p[2] - v0);
            [u.clamp(0.0, bw as f64), v.clamp(0.0, bh as f64)]
        };
        self.pixels.clear();
        self.pixels.extend(polygon.iter().map(pixel));
        // Twice the signed area (shoelace): a polygon filling the block needs no raster.
        let edges = || self.pixels.iter().zip(self.pixels.iter().cycle().skip(1));
        let area = edges().map(|(p, q)| p[0] * q[1] - q[0] * p[1]).sum::<f64>().abs() / 2.0;
        if area >= FULL_FRACTION * (bw * bh) as f64 {
            out[..bw * bh].iter_mut().for_each(|v| *v += weight);
            return;
        }
        self.raster.clear();
        let at = |p: &[f64; 2]| point((p[0] + GUARD as f64) as f32, p[1] as f32);
        for (p, q) in edges() {
            self.raster.draw_line(at(p), at(q));
        }
        let width = bw + 2 * GUARD;
        self.raster.for_each_pixel(|i, alpha| {
            let (column, row) = (i % width, i / width);
            if (GUARD..GUARD + bw).contains(&column) {
                out[row * bw + column - GUARD] += weight * alpha.min(1.0);
            }
        });
    }
}

/// `cut[0]` cut to the convex polygon `by` (either orientation): the intersection of two
/// convex polygons, left in `cut[0]`; `false` if it is empty.
fn intersect(cut: &mut [Vec<[f64; 2]>; 2], by: &[[f64; 2]]) -> bool {
    let twice_area: f64 = by
        .iter()
        .zip(by.iter().cycle().skip(1))
        .map(|(p, q)| p[0] * q[1] - q[0] * p[1])
        .sum();
    let orientation = twice_area.signum();
    for (p, q) in by.iter().zip(by.iter().cycle().skip(1)) {
        // Inside is left of `p -> q` for a counter-clockwise `by`.
        let n = [-(q[1] - p[1]) * orientation, (q[0] - p[0]) * orientation];
        let [polygon, out] = cut;
        out.clear();
        let side = |x: &[f64; 2]| n[0] * (x[0] - p[0]) + n[1] * (x[1] - p[1]);
        for (i, x) in polygon.iter().enumerate() {
            let y = &polygon[(i + 1) % polygon.len()];
            let (dx, dy) = (side(x), side(y));
            if dx >= 0.0 {
                out.push(*x);
            }
            if (dx >= 0.0) != (dy >= 0.0) {
                let t = dx / (dx - dy);
                out.push([x[0] + t * (y[0] - x[0]), x[1] + t * (y[1] - x[1])]);
            }
        }
        cut.swap(0, 1);
        if cut[0].len() < 3 {
            return false;
        }
    }
    true
}

/// The part of the ellipse `center + x e1 + y e2`, `(x / axes[0])^2 + (y / axes[1])^2 <= 1`
/// that `block` can see, as a convex polygon of local points given to `vertex` in order:
/// the whole flattened ellipse if its centre lies in the block's box, else the pie of the
/// arc the box spans. `false` if that arc would need more than [`MAX_ARC_VERTICES`].
fn flatten(
    center: [f64; 2],
    axes: [f64; 2],
    (sin, cos): (f64, f64),
    block: &Block,
    mut vertex: impl FnMut([f64; 2]),
) -> bool {
    let radius_px = axes[0].max(axes[1]) * block.px_per_m * SCALE_MARGIN;
    // Outline error of the equal-area N-gon: at most about R pi^2 / (3 N^2), at its vertices.
    let n_wanted = PI * (radius_px / (3.0 * CHORD_TOLERANCE_PX)).sqrt();
    if !(n_wanted <= (MAX_ARC_VERTICES * MAX_ARC_VERTICES) as f64) {
        return false;
    }
    let n = (n_wanted.ceil() as usize).max(MIN_VERTICES);
    let step = TAU / n as f64;
    let rho = (TAU / (n as f64 * step.sin())).sqrt();
    // Local point of the unit-circle point `(c, s)`.
    let at = |(c, s): (f64, f64)| {
        let (x, y) = (rho * axes[0] * c, rho * axes[1] * s);
        [center[0] + x * cos - y * sin, center[1] + x * sin + y * cos]
    };
    // Vertices `k0..=k1` in turn, by rotating the first by `step` (one sine and cosine
    // for the arc; the drift over 512 steps is about 1e-13 of the radius).
    let (step_sin, step_cos) = step.sin_cos();
    let arc = |k0: i64, k1: i64, vertex: &mut dyn FnMut([f64; 2])| {
        let (mut s, mut c) = (k0 as f64 * step).sin_cos();
        for _ in k0..=k1 {
            vertex(at((c, s)));
            (c, s) = (c * step_cos - s * step_sin, s * step_cos + c * step_sin);
        }
    };
    let (lo, hi) = (block.lo, block.hi);
    let inside = (lo[0]..=hi[0]).contains(&center[0]) && (lo[1]..=hi[1]).contains(&center[1]);
    // The box's corners in the unit circle's frame, and the angle they span from its centre.
    let angle = |p: [f64; 2]| {
        let (dx, dy) = (p[0] - center[0], p[1] - center[1]);
        ((-sin * dx + cos * dy) / axes[1]).atan2((cos * dx + sin * dy) / axes[0])
    };
    let mid = angle([(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0]);
    let (mut from, mut to) = (0.0f64, 0.0f64);
    for p in [lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]] {
        let d = (angle(p) - mid + PI).rem_euclid(TAU) - PI;
        from = from.min(d);
        to = to.max(d);
    }
    let (k0, k1) = (((mid + from) / step).floor() as i64, ((mid + to) / step).ceil() as i64);
    let span = (k1 - k0) as usize;
    if inside || span as f64 * step >= PI {
        if n > MAX_ARC_VERTICES {
            return false;
        }
        arc(0, n as i64 - 1, &mut vertex);
        return true;
    }
    if span + 1 > MAX_ARC_VERTICES {
        return false;
    }
    vertex(center);
    arc(k0, k1, &mut vertex);
    true
}

/// `polygon` cut to the half-space `h . X >= c` into `out` (Sutherland-Hodgman).
fn clip(polygon: &[Vec3], h: &Vec3, c: f64, out: &mut Vec<Vec3>) {
    out.clear();
    for (i, p) in polygon.iter().enumerate() {
        let q = &polygon[(i + 1) % polygon.len()];
        let (dp, dq) = (h.dot(p) - c, h.dot(q) - c);
        if dp >= 0.0 {
            out.push(*p);
        }
        if (dp >= 0.0) != (dq >= 0.0) {
            out.push(p + (q - p) * (dp / (dp - dq)));
        }
    }
}
