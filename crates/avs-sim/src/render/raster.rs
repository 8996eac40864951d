//! Ray casting with adaptive supersampling: the scene's radiance before the sensor.
//!
//! ```text
//!  frame  --> Scene: every surface as affine functions of the pixel (u, v)
//!  tile   --> the surfaces its frustum meets, nearest first (clipped polygons, after a
//!             test of each surface's image rectangle)
//!  block  --> what it sees (Scene::pin): the sky, one surface and one albedo (its corners
//!             filled without rays), one surface (rays cast at it alone; each 4x4 square
//!             of one albedo filled without look-ups, the others looking at the pattern
//!             alone where no distractor reaches; with exact areas, each pixel's mean
//!             albedo from its texture's pieces, super::coverage), or more (rays cast at
//!             the surfaces that meet the block)
//!  pixel  --> four corners agree: uniform; else n-rooks samples (Rooks)
//! ```

use super::coverage::{Block, Coverage, PlaneInCamera};
use super::light::{pixel_mean, LightField, Patch};
use super::{AntiAliasing, RenderParams};
use crate::hash::{splitmix64, GOLDEN_GAMMA};
use crate::world::{Albedo, Over, Surface, World};
use crate::TrueCamera;
use avs_core::geometry::{Pose, Vec3};
use rayon::prelude::*;

/// Rays closer than this (metres along the optical axis, roughly) see nothing.
const NEAR: f64 = 1e-3;
/// Half side of the pixel rectangle whose candidates a single ray ([`Scene::sample`]) is
/// cast against, pixels.
const PROBE_HALF_PX: f64 = 0.01;
/// How far a surface's image rectangle is widened, pixels: far above the rounding of its
/// projection, so that the rectangle test never drops a surface the clipping would keep.
const BOX_MARGIN_PX: f64 = 1.0;

/// A surface prepared for one frame: every quantity the per-sample test needs is an
/// affine function of `(u, v)`, so a sample costs three dot products and one division.
struct Prepared<'a> {
    surface: &'a Surface,
    /// `n . (c - o)`: numerator of the ray parameter `t`.
    num: f64,
    /// `n^T M`: `t = num / (den . [u, v, 1])`.
    den: Vec3,
    /// `e_k . (o - c)` and `e_k^T M`: local coordinates `s_k = off_k + t (dir_k . [u, v, 1])`.
    off: [f64; 2],
    dir: [Vec3; 2],
    /// Corners in camera coordinates, for per-tile clipping.
    corners_in_camera: [Vec3; 4],
    /// Its plane in camera coordinates, for exact-area shading.
    plane: PlaneInCamera,
    /// The same plane as `n . X = d` with `d > 0` (`None`: the camera is on it): a point
    /// `X` with `n . X > d` lies beyond the plane along its ray.
    facing: Option<(Vec3, f64)>,
    /// The pixel rectangle `[u0, u1] x [v0, v1]` its part beyond the near plane projects
    /// into, widened by [`BOX_MARGIN_PX`] (`None`: wholly behind it): a tile outside it
    /// cannot see the surface.
    image_box: Option<[f64; 4]>,
}

/// A surface that may be seen in a tile, with the smallest depth of its part inside the
/// tile's frustum: once a nearer hit is found, this and every later candidate are skipped.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    index: usize,
    min_depth: f64,
}

/// A frame's scene, ready for sampling.
pub struct Scene<'a> {
    prepared: Vec<Prepared<'a>>,
    /// Rays in world coordinates: `d = M [u, v, 1]`.
    pub(super) m: nalgebra::Matrix3<f64>,
    /// The true `A`, to clip surfaces against tile frusta.
    a: nalgebra::Matrix3<f64>,
    pub(super) origin: Vec3,
    sky: Albedo,
}

/// One sample: albedo and the depth of the hit (infinite for sky).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Albedo at the hit.
    pub albedo: Albedo,
    /// Depth of the hit along the optical axis; `f64::INFINITY` for sky.
    pub depth: f64,
}

/// How far beyond a plane, relative to its distance from the camera, a polygon must lie
/// to be known hidden by it (far above the rounding of a clipped vertex).
const BEYOND_MARGIN: f64 = 1e-9;
/// Most vertices a quad can have after clipping by five planes (each adds at most one).
const MAX_CLIPPED: usize = 9;

/// A convex polygon on the stack: clipping runs per tile, so it must not allocate.
#[derive(Clone, Copy)]
struct Polygon {
    vertices: [Vec3; MAX_CLIPPED],
    len: usize,
}

impl Polygon {
    fn from_quad(quad: &[Vec3; 4]) -> Self {
        let mut vertices = [Vec3::zeros(); MAX_CLIPPED];
        vertices[..4].copy_from_slice(quad);
        Polygon { vertices, len: 4 }
    }

    /// The smallest depth (`z`) of its vertices.
    fn min_depth(&self) -> f64 {
        self.vertices[..self.len]
            .iter()
            .map(|x| x[2])
            .fold(f64::INFINITY, f64::min)
    }

    /// Whether every vertex lies beyond the plane `n . X = d` (`d > 0`) along its ray, by
    /// a relative [`BEYOND_MARGIN`] (a polygon touching the plane is not beyond it).
    fn beyond(&self, (n, d): &(Vec3, f64)) -> bool {
        self.vertices[..self.len]
            .iter()
            .all(|x| n.dot(x) > d * (1.0 + BEYOND_MARGIN))
    }

    /// Sutherland-Hodgman against the half-space `h . X >= c`.
    fn clip(&self, h: &Vec3, c: f64) -> Polygon {
        let mut out = Polygon {
            vertices: [Vec3::zeros(); MAX_CLIPPED],
            len: 0,
        };
        let poly = &self.vertices[..self.len];
        for i in 0..poly.len() {
            let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
            let (da, db) = (h.dot(&a) - c, h.dot(&b) - c);
            if da >= 0.0 && out.len < MAX_CLIPPED {
                out.vertices[out.len] = a;
                out.len += 1;
            }
            if (da >= 0.0) != (db >= 0.0) && out.len < MAX_CLIPPED {
                out.vertices[out.len] = a + (b - a) * (da / (da - db));
                out.len += 1;
            }
        }
        out
    }
}

/// The pixel rectangle a quad's part beyond the near plane projects into, widened by
/// [`BOX_MARGIN_PX`] (`None`: wholly behind it). The part is a convex polygon in front of
/// the camera, so its image is the convex hull of its vertices' images.
fn image_box(a: &nalgebra::Matrix3<f64>, corners_in_camera: &[Vec3; 4]) -> Option<[f64; 4]> {
    let front = Polygon::from_quad(corners_in_camera).clip(&Vec3::z(), NEAR);
    if front.len == 0 {
        return None;
    }
    let mut b = [f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY];
    for x in &front.vertices[..front.len] {
        let p = a * x;
        let (u, v) = (p[0] / p[2], p[1] / p[2]);
        b = [b[0].min(u), b[1].max(u), b[2].min(v), b[3].max(v)];
    }
    Some([
        b[0] - BOX_MARGIN_PX,
        b[1] + BOX_MARGIN_PX,
        b[2] - BOX_MARGIN_PX,
        b[3] + BOX_MARGIN_PX,
    ])
}

impl<'a> Scene<'a> {
    /// Prepare the world for one camera pose.
    pub fn new(world: &'a World, camera: &TrueCamera, camera_from_world: &Pose) -> Self {
        let world_from_camera = camera_from_world.inverse();
        let m = world_from_camera.rotation * camera.true_intrinsics().inverse_matrix();
        let origin = world_from_camera.translation;
        let a = camera.true_intrinsics().matrix();
        let prepared = world
            .surfaces
            .iter()
            .map(|s| {
                let n = s.normal();
                let corners_in_camera = s.corners().map(|c| camera_from_world.transform_point(&c));
                let plane = PlaneInCamera {
                    origin: camera_from_world.transform_point(&s.center),
                    axes: s.axes.map(|e| camera_from_world.rotation * e),
                };
                Prepared {
                    surface: s,
                    num: n.dot(&(s.center - origin)),
                    den: m.transpose() * n,
                    off: [s.axes[0].dot(&(origin - s.center)), s.axes[1].dot(&(origin - s.center))],
                    dir: [m.transpose() * s.axes[0], m.transpose() * s.axes[1]],
                    image_box: image_box(&a, &corners_in_camera),
                    corners_in_camera,
                    facing: plane.facing(),
                    plane,
                }
            })
            .collect();
        Scene {
            prepared,
            m,
            a,
            origin,
            sky: world.sky,
        }
    }

    /// The surfaces that can be seen through the pixel rectangle `[u0, u1] x [v0, v1]`,
    /// nearest first: each surface is clipped against the rectangle's frustum and the near
    /// plane.
    fn candidates(&self, u0: f64, u1: f64, v0: f64, v1: f64, out: &mut Vec<Candidate>) {
        out.clear();
        let planes = self.frustum(u0, u1, v0, v1);
        for (index, p) in self.prepared.iter().enumerate() {
            let Some([bu0, bu1, bv0, bv1]) = p.image_box else {
                continue;
            };
            if bu1 < u0 || bu0 > u1 || bv1 < v0 || bv0 > v1 {
                continue;
            }
            if let Some(min_depth) = self.min_depth_in(index, &planes) {
                out.push(Candidate { index, min_depth });
            }
        }
        out.sort_by(|x, y| x.min_depth.total_cmp(&y.min_depth));
    }

    /// The half-spaces `h . X >= c` of the frustum through the pixel rectangle
    /// `[u0, u1] x [v0, v1]`, beyond the near plane (`u >= u0` is `(A X)_1 - u0 X_3 >= 0`,
    /// linear in the camera point `X`).
    fn frustum(&self, u0: f64, u1: f64, v0: f64, v1: f64) -> [(Vec3, f64); 5] {
        let (r0, r1, r2) = (
            self.a.row(0).transpose(),
            self.a.row(1).transpose(),
            self.a.row(2).transpose(),
        );
        [
            (Vec3::z(), NEAR),
            (r0 - r2 * u0, 0.0),
            (r2 * u1 - r0, 0.0),
            (r1 - r2 * v0, 0.0),
            (r2 * v1 - r1, 0.0),
        ]
    }

    /// The part of surface `index` inside a frustum (`None`: none of it).
    fn clipped(&self, index: usize, planes: &[(Vec3, f64); 5]) -> Option<Polygon> {
        let mut poly = Polygon::from_quad(&self.prepared[index].corners_in_camera);
        for (h, c) in planes {
            poly = poly.clip(h, *c);
            if poly.len == 0 {
                return None;
            }
        }
        Some(poly)
    }

    /// The smallest depth of surface `index` inside a frustum (`None`: not in it).
    fn min_depth_in(&self, index: usize, planes: &[(Vec3, f64); 5]) -> Option<f64> {
        self.clipped(index, planes).map(|poly| poly.min_depth())
    }

    /// The candidates among `candidates` whose surface meets the frustum through the pixel
    /// rectangle `[u0, u1] x [v0, v1]`, in their order: no ray through the rectangle can
    /// meet any other, so [`Scene::hit_among`] finds the same among these.
    fn meeting(&self, (u0, u1, v0, v1): (f64, f64, f64, f64), candidates: &[Candidate], out: &mut Vec<Candidate>) {
        let planes = self.frustum(u0, u1, v0, v1);
        out.clear();
        out.extend(
            candidates
                .iter()
                .filter(|c| self.min_depth_in(c.index, &planes).is_some()),
        );
    }

    /// The sample seen through pixel coordinates `(u, v)` (one ray; for oracles, not speed).
    pub fn sample(&self, u: f64, v: f64) -> Sample {
        let mut candidates = Vec::new();
        self.candidates(
            u - PROBE_HALF_PX,
            u + PROBE_HALF_PX,
            v - PROBE_HALF_PX,
            v + PROBE_HALF_PX,
            &mut candidates,
        );
        self.sample_among(u, v, &candidates)
    }

    /// Cast the ray through pixel coordinates `(u, v)` against the given candidates.
    #[inline]
    fn sample_among(&self, u: f64, v: f64, candidates: &[Candidate]) -> Sample {
        match self.hit_among(u, v, candidates) {
            Some(hit) => Sample {
                albedo: self.prepared[hit.index].surface.albedo(hit.local[0], hit.local[1]),
                depth: hit.depth,
            },
            None => Sample {
                albedo: self.sky,
                depth: f64::INFINITY,
            },
        }
    }

    /// The nearest surface the ray through `(u, v)` meets among `candidates`: which one,
    /// where on it and at what depth (`None`: the sky).
    #[inline]
    fn hit_among(&self, u: f64, v: f64, candidates: &[Candidate]) -> Option<Hit> {
        let q = Vec3::new(u, v, 1.0);
        let mut best_t = f64::INFINITY;
        let mut best: Option<(usize, f64, f64)> = None;
        for c in candidates {
            if c.min_depth >= best_t {
                break;
            }
            let p = &self.prepared[c.index];
            // `t = num / den` is the depth along the optical axis (d = M [u, v, 1] has z = 1).
            let den = p.den.dot(&q);
            if den == 0.0 {
                continue;
            }
            let t = p.num / den;
            if !(NEAR..best_t).contains(&t) {
                continue;
            }
            let s1 = p.off[0] + t * p.dir[0].dot(&q);
            let s2 = p.off[1] + t * p.dir[1].dot(&q);
            if s1.abs() <= p.surface.half[0] && s2.abs() <= p.surface.half[1] {
                best_t = t;
                best = Some((c.index, s1, s2));
            }
        }
        best.map(|(index, s1, s2)| Hit {
            index,
            local: [s1, s2],
            depth: best_t,
        })
    }

    /// The depth of surface `s`'s plane along the ray through `(u, v)` (the arithmetic of
    /// [`Scene::hit_among`], so the same bits).
    #[inline]
    fn depth_on(&self, s: usize, u: f64, v: f64) -> f64 {
        let p = &self.prepared[s];
        p.num / p.den.dot(&Vec3::new(u, v, 1.0))
    }

    /// The local coordinates of the point of surface `s`'s plane seen through `(u, v)`
    /// (the arithmetic of [`Scene::hit_among`], so the same bits).
    #[inline]
    fn local_on(&self, s: usize, u: f64, v: f64) -> [f64; 2] {
        let p = &self.prepared[s];
        let q = Vec3::new(u, v, 1.0);
        let t = p.num / p.den.dot(&q);
        [p.off[0] + t * p.dir[0].dot(&q), p.off[1] + t * p.dir[1].dot(&q)]
    }

    /// The albedo at the point of surface `s` seen through `(u, v)`, for a ray known to
    /// meet `s` first (the arithmetic of [`Scene::hit_among`], so the same bits), in a
    /// rectangle that shows `over` of `s` ([`Scene::over_on`]).
    #[inline]
    fn albedo_on(&self, s: usize, over: Over, u: f64, v: f64) -> Albedo {
        let [s1, s2] = self.local_on(s, u, v);
        self.prepared[s].surface.albedo_as(over, s1, s2)
    }

    /// [`Scene::albedo_on`] at each of the positions `us`, `vs` (at most
    /// [`SAMPLE_BATCH`]; the same bits): the local coordinates in one pass, the look-ups in
    /// another, so that the divisions of independent rays overlap.
    #[inline]
    fn albedos_on(&self, s: usize, over: Over, us: &[f64], vs: &[f64], out: &mut [Albedo]) {
        let mut local = [[0.0; 2]; SAMPLE_BATCH];
        for ((l, &u), &v) in local.iter_mut().zip(us).zip(vs) {
            *l = self.local_on(s, u, v);
        }
        let surface = self.prepared[s].surface;
        for (a, l) in out.iter_mut().zip(&local) {
            *a = surface.albedo_as(over, l[0], l[1]);
        }
    }

    /// What surface `s` shows through the pixel rectangle `[u0, u1] x [v0, v1]`, for a
    /// rectangle inside a block pinned to `s` ([`Scene::pin`]): its footprint is the convex
    /// quadrilateral of its corners' points on `s`, and [`Surface::over`] tells what the
    /// quadrilateral's bounding box shows.
    fn over_on(&self, s: usize, (u0, u1, v0, v1): (f64, f64, f64, f64)) -> Over {
        let corners = [(u0, v0), (u1, v0), (u0, v1), (u1, v1)].map(|(u, v)| self.local_on(s, u, v));
        let (lo, hi) = bounding_box(&corners);
        self.prepared[s].surface.over(lo, hi)
    }

    /// The block of surface `s` seen through the pixel rectangle `[u0, u1] x [v0, v1]`
    /// (`size` pixels), for a rectangle pinned to `s` ([`Scene::pin`]): its frustum, the
    /// bounding box of its footprint, and its largest scale, `1 / sigma_min(J)` for `J` the
    /// metres per pixel along `u` and `v` at its corner `(u0, v0)`.
    fn block_on(&self, s: usize, (u0, u1, v0, v1): (f64, f64, f64, f64), size: (usize, usize)) -> Block {
        let corners = [(u0, v0), (u1, v0), (u0, v1), (u1, v1)].map(|(u, v)| self.local_on(s, u, v));
        let (lo, hi) = bounding_box(&corners);
        let du = [0, 1].map(|k| (corners[1][k] - corners[0][k]) / size.0 as f64);
        let dv = [0, 1].map(|k| (corners[2][k] - corners[0][k]) / size.1 as f64);
        // sigma_min^2 = (t - sqrt(t^2 - 4 d^2)) / 2, with t = |J|_F^2 and d = det J.
        let t = du[0] * du[0] + du[1] * du[1] + dv[0] * dv[0] + dv[1] * dv[1];
        let d = du[0] * dv[1] - du[1] * dv[0];
        let sigma_min2 = 2.0 * d * d / (t + (t * t - 4.0 * d * d).max(0.0).sqrt());
        Block {
            frustum: self.frustum(u0, u1, v0, v1),
            corner: (u0, v0),
            size,
            lo,
            hi,
            px_per_m: 1.0 / sigma_min2.sqrt(),
        }
    }

    /// What is seen through the whole pixel rectangle `[u0, u1] x [v0, v1]`, as far as
    /// it can be shown cheaply.
    ///
    /// One surface `S` is seen through the whole rectangle when the rays through its four
    /// corners all meet `S` (inside its border by [`PINNED_MARGIN_M`]) and every other
    /// candidate's part inside the rectangle's frustum lies deeper than the deepest of
    /// those hits or wholly beyond `S`'s plane: the footprint on `S`'s plane is the convex
    /// quadrilateral of the four hits, inside `S`'s convex rectangle, so every ray of the
    /// frustum meets `S` before anything beyond its plane, and depth is affine on a plane,
    /// so extreme at the footprint's vertices. Every ray of the rectangle then sees what
    /// [`Scene::hit_among`] finds: `S`, at the same depth. `S` shows one albedo there if no edge reaches into the footprint's
    /// bounding box ([`Surface::uniform_over`]).
    fn pin(&self, (u0, u1, v0, v1): (f64, f64, f64, f64), candidates: &[Candidate]) -> Pin {
        if candidates.is_empty() {
            return Pin::Sky;
        }
        let corners = [(u0, v0), (u1, v0), (u0, v1), (u1, v1)];
        let mut hits = [None; 4];
        for (hit, &(u, v)) in hits.iter_mut().zip(&corners) {
            *hit = self.hit_among(u, v, candidates);
        }
        let [Some(a), Some(b), Some(c), Some(d)] = hits else {
            return Pin::Mixed;
        };
        let s = a.index;
        if [b, c, d].iter().any(|h| h.index != s) {
            return Pin::Mixed;
        }
        let surface = self.prepared[s].surface;
        let inside = |h: &Hit| (0..2).all(|k| h.local[k].abs() <= surface.half[k] - PINNED_MARGIN_M);
        if ![a, b, c, d].iter().all(inside) {
            return Pin::Mixed;
        }
        let deepest = a.depth.max(b.depth).max(c.depth).max(d.depth);
        let planes = self.frustum(u0, u1, v0, v1);
        let facing = self.prepared[s].facing;
        // A surface whose part in the frustum lies wholly beyond `S`'s plane is hidden by
        // `S`, which fills the frustum.
        let in_front = |k: &Candidate| {
            k.index != s
                && k.min_depth <= deepest
                && self
                    .clipped(k.index, &planes)
                    .is_some_and(|poly| poly.min_depth() <= deepest && !facing.is_some_and(|plane| poly.beyond(&plane)))
        };
        if candidates.iter().any(in_front) {
            return Pin::Mixed;
        }
        let (lo, hi) = bounding_box(&[a, b, c, d].map(|h| h.local));
        match surface.uniform_over(lo, hi) {
            Some(albedo) => Pin::Uniform(s, albedo),
            None => Pin::On(s),
        }
    }
}

/// The smallest box `lo..=hi` of local coordinates that holds `points`.
fn bounding_box(points: &[[f64; 2]]) -> ([f64; 2], [f64; 2]) {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in points {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}

/// What a block of pixels is shown to see ([`Scene::pin`]).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Pin {
    /// Nothing: no surface's frustum meets it.
    Sky,
    /// One surface, one albedo.
    Uniform(usize, Albedo),
    /// One surface, with edges of its texture or distractors.
    On(usize),
    /// Not shown to be one surface.
    Mixed,
}

/// How the pixels of a block are lit ([`Band::shade_block`]).
#[derive(Debug, Clone, Copy)]
enum PixelLight {
    /// By the mean of their corners' illumination in the lattice.
    Corners,
    /// Evenly (`1`): the sky, or no uneven light.
    Even,
    /// By the block's patch: its mean over each pixel's corners ([`super::light::pixel_mean`]),
    /// without the inner corners.
    Patch(Patch),
}

/// Where a ray meets the scene.
#[derive(Debug, Clone, Copy)]
struct Hit {
    /// The surface (index into the scene's surfaces).
    index: usize,
    /// Local coordinates on it.
    local: [f64; 2],
    /// Depth along the optical axis.
    depth: f64,
}

/// How far inside its surface's border a pinned block's corner hits must be, metres (so
/// that rounding cannot put a ray of the block just outside the surface).
const PINNED_MARGIN_M: f64 = 1e-9;
/// Block size in pixels: what a block sees is proven once for all its pixels
/// ([`Scene::pin`]).
const BLOCK: usize = 8;
/// Side of the squares, in pixels, a block of one surface with edges on it is split into:
/// each that shows one albedo ([`Scene::uniform_on`]) has its corners filled without
/// looking the albedo up.
const SUB_BLOCK: usize = 4;
/// Squares along a block's side.
const SUBS: usize = BLOCK.div_ceil(SUB_BLOCK);
/// What each square of a block shows ([`Scene::over_on`]), row by row.
type Squares = [[Over; SUBS]; SUBS];
/// A block of pixels: columns `x0..x1`, band rows `y0..y1`.
type Rect = (usize, usize, usize, usize);

/// Tile size in pixels: each tile gets its own candidate list.
const TILE: usize = 16;
/// Where the n-rooks lattice's stride starts, as a fraction of `n^2` (near the golden
/// section, so the rows are well scrambled).
const ROOKS_STRIDE_FRACTION: f64 = 0.618;
/// Mixed into the hash of a pixel that jitters its samples.
const PIXEL_SALT: u64 = 0x05ee_d0fa_11a5;

/// Scene radiance before the sensor: per pixel, mean albedo over the pixel times the
/// illumination, in `[0, 1]`-ish units (row-major, `width * height`).
pub fn radiance(world: &World, camera: &TrueCamera, camera_from_world: &Pose, params: &RenderParams) -> Vec<f32> {
    let mut out = Vec::new();
    radiance_into(world, camera, camera_from_world, params, &mut out);
    out
}

/// [`radiance`] into `out`, whatever it held (a buffer reused frame after frame spares
/// the page faults of a fresh one).
pub fn radiance_into(
    world: &World,
    camera: &TrueCamera,
    camera_from_world: &Pose,
    params: &RenderParams,
    out: &mut Vec<f32>,
) {
    radiance_with(
        world,
        camera,
        camera_from_world,
        params,
        (Corners::ProveBlocks, LightAt::Patches),
        out,
    );
}

/// How the corner lattice is filled.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Corners {
    /// Blocks proven to show one albedo are filled without rays, and rays of blocks
    /// proven to show one surface are cast at it alone ([`Scene::pin`]).
    ProveBlocks,
    /// One ray per corner (the reference the proofs must reproduce bit for bit).
    #[cfg_attr(not(test), allow(dead_code))]
    RayEach,
}

/// How the illumination of the corner lattice is found.
#[derive(Debug, Clone, Copy, PartialEq)]
enum LightAt {
    /// A biquadratic patch over a block of one surface where it is shown to be within
    /// tolerance of the field ([`LightField::patch`]), else each corner's own.
    Patches,
    /// Each corner's own (the reference for the patches).
    #[cfg_attr(not(test), allow(dead_code))]
    EachCorner,
}

/// How many blocks of a frame were filled without their corners' rays, how many were lit
/// by a patch, and how many were shaded by exact areas.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Filled {
    proven: usize,
    patched: usize,
    exact: usize,
}

impl std::ops::Add for Filled {
    type Output = Filled;
    fn add(self, other: Filled) -> Filled {
        Filled {
            proven: self.proven + other.proven,
            patched: self.patched + other.patched,
            exact: self.exact + other.exact,
        }
    }
}

/// [`radiance`], with how the corners and their light are found, and how many blocks
/// were filled without rays or lit by a patch.
fn radiance_with(
    world: &World,
    camera: &TrueCamera,
    camera_from_world: &Pose,
    params: &RenderParams,
    (corners, light_mode): (Corners, LightAt),
    out: &mut Vec<f32>,
) -> Filled {
    let scene = Scene::new(world, camera, camera_from_world);
    let light = LightField::new(params, &scene.m, &scene.origin);
    let rooks = Rooks::new(params.samples_per_pixel);
    let (w, h) = (camera.width as usize, camera.height as usize);
    // Every pixel is written below.
    out.resize(w * h, 0.0);
    out.par_chunks_mut(w * TILE)
        .enumerate()
        .map(|(band, rows)| {
            let mut band = Band::new(
                &scene,
                (&light, light_mode),
                &rooks,
                (band * TILE, rows.len() / w),
                w,
                (corners, params.anti_aliasing),
            );
            for c0 in (0..w).step_by(TILE) {
                band.tile(c0, rows);
            }
            band.filled
        })
        .reduce(Filled::default, |a, b| a + b)
}

/// The anti-aliasing pattern of an edge pixel: `N = n^2` samples, one in each of `N`
/// columns and `N` rows of the pixel (n-rooks, the rows a scrambled lattice), jittered
/// within their cell by a hash of the pixel: an unbiased box filter whose error is noise,
/// not a quantization of edge positions to `1/n` px (which a regular `n x n` grid makes
/// for near-axis-aligned edges).
struct Rooks {
    /// `n = ceil(sqrt(samples_per_pixel))`; `1`: one sample at the pixel centre.
    n: usize,
    /// A lattice stride coprime with `n^2` near its golden section, for the rows.
    stride: usize,
}

impl Rooks {
    fn new(samples_per_pixel: u32) -> Self {
        let n = (samples_per_pixel.max(1) as f64).sqrt().ceil() as usize;
        let nn = n * n;
        let mut stride = ((nn as f64 * ROOKS_STRIDE_FRACTION) as usize).max(1);
        while gcd(stride, nn) != 1 {
            stride += 1;
        }
        // Rows are taken modulo `nn`: a stride below it steps them with one comparison.
        Rooks { n, stride: stride % nn }
    }

    /// The mean over pixel `(c, r)` of the albedo, from `N` samples: `albedo` fills the
    /// albedo at each of a batch of sample positions (at most [`SAMPLE_BATCH`]), and the
    /// batches are summed in sample order.
    #[inline]
    fn mean_albedo(&self, c: usize, r: usize, albedo: impl Fn(&[f64], &[f64], &mut [Albedo])) -> Albedo {
        let nn = self.n * self.n;
        let hash = splitmix64(((r as u64) << 32) ^ c as u64 ^ PIXEL_SALT);
        // Row `k` is `(k stride + offset) mod nn`, stepped.
        let mut row = (hash % nn as u64) as usize;
        // `x / nn` is `x (1 / nn)` exactly when `nn` is a power of two (16 by default).
        let (nnf, exact_inverse) = (nn as f64, nn.is_power_of_two());
        let fraction = |x: f64| if exact_inverse { x * (1.0 / nnf) } else { x / nnf };
        let (mut us, mut vs, mut albedos) = ([0.0; SAMPLE_BATCH], [0.0; SAMPLE_BATCH], [0.0; SAMPLE_BATCH]);
        let mut sum = 0.0f32;
        for first in (0..nn).step_by(SAMPLE_BATCH) {
            let batch = SAMPLE_BATCH.min(nn - first);
            for (b, k) in (first..first + batch).enumerate() {
                // Two 16-bit uniform jitters in [0, 1) from one hash.
                let h = splitmix64(hash ^ (k as u64).wrapping_mul(GOLDEN_GAMMA));
                let (jx, jy) = ((h & 0xffff) as f64 / 65536.0, ((h >> 16) & 0xffff) as f64 / 65536.0);
                us[b] = c as f64 - 0.5 + fraction(k as f64 + jx);
                vs[b] = r as f64 - 0.5 + fraction(row as f64 + jy);
                row += self.stride;
                if row >= nn {
                    row -= nn;
                }
            }
            albedo(&us[..batch], &vs[..batch], &mut albedos[..batch]);
            for a in &albedos[..batch] {
                sum += a;
            }
        }
        sum / nn as f32
    }
}

/// Most anti-aliasing samples whose positions are drawn before their albedo is looked up
/// ([`Rooks::mean_albedo`]): independent look-ups in a row overlap in the processor.
const SAMPLE_BATCH: usize = 16;

/// One band of `TILE` rows (fewer at the bottom), rendered tile by tile.
///
/// Pixel `(c, r)` covers `[c - 0.5, c + 0.5] x [r - 0.5, r + 0.5]`; corner `(i, j)` is at
/// `(i - 0.5, j - 0.5)`. Albedo and light are sampled at every corner; a pixel whose four
/// corners agree is uniform, any other gets the [`Rooks`] samples.
struct Band<'a> {
    scene: &'a Scene<'a>,
    light: &'a LightField,
    rooks: &'a Rooks,
    /// First row.
    r0: usize,
    /// Rows (`th`) and columns (`w`).
    th: usize,
    w: usize,
    /// The current tile's candidates.
    candidates: Vec<Candidate>,
    /// Those of the current block, if it is not shown to see one surface
    /// ([`Scene::meeting`]).
    in_block: Vec<Candidate>,
    /// The band's corner lattice, `(th + 1) x (w + 1)`: albedo and illumination. A corner
    /// on a tile boundary lies in both tiles' (closed) frusta, so either tile's candidate
    /// list is right for it.
    corners: Vec<(Albedo, f32)>,
    /// How the corner lattice is filled.
    corner_mode: Corners,
    /// How the pixels of blocks of one surface with edges are shaded.
    edge_pixels: AntiAliasing,
    /// How its illumination is found.
    light_mode: LightAt,
    /// Exact-area shading's scratch space, and the current block's mean albedos if it
    /// was shaded so (row-major, the block's width).
    coverage: Coverage,
    exact: bool,
    exact_albedo: [Albedo; BLOCK * BLOCK],
    /// How many blocks were proven to show one albedo (or the sky), lit by a patch, or
    /// shaded by exact areas.
    filled: Filled,
}

impl<'a> Band<'a> {
    /// The band of rows `r0..r0 + th` of an image `w` wide.
    fn new(
        scene: &'a Scene<'a>,
        (light, light_mode): (&'a LightField, LightAt),
        rooks: &'a Rooks,
        (r0, th): (usize, usize),
        w: usize,
        (corner_mode, edge_pixels): (Corners, AntiAliasing),
    ) -> Self {
        Band {
            scene,
            light,
            rooks,
            r0,
            th,
            w,
            candidates: Vec::with_capacity(scene.prepared.len()),
            in_block: Vec::with_capacity(scene.prepared.len()),
            corners: vec![(0.0, 1.0); (th + 1) * (w + 1)],
            corner_mode,
            edge_pixels,
            light_mode,
            coverage: Coverage::default(),
            exact: false,
            exact_albedo: [0.0; BLOCK * BLOCK],
            filled: Filled::default(),
        }
    }

    /// Render the tile of columns from `c0` into the band's `rows`.
    fn tile(&mut self, c0: usize, rows: &mut [f32]) {
        let (r0, th) = (self.r0, self.th);
        let tw = TILE.min(self.w - c0);
        self.scene.candidates(
            c0 as f64 - 0.5,
            (c0 + tw) as f64 - 0.5,
            r0 as f64 - 0.5,
            (r0 + th) as f64 - 0.5,
            &mut self.candidates,
        );
        for y0 in (0..th).step_by(BLOCK) {
            for x0 in (c0..c0 + tw).step_by(BLOCK) {
                let (x1, y1) = ((x0 + BLOCK).min(c0 + tw), (y0 + BLOCK).min(th));
                let rect = (x0, x1, y0, y1);
                let pin = self.pin(rect);
                let (squares, light) = self.block_corners(rect, pin);
                self.shade_block(rect, (pin, &squares, &light), rows);
            }
        }
    }

    /// What the block of columns `x0..x1` and band rows `y0..y1` sees ([`Scene::pin`];
    /// [`Pin::Mixed`] when the corners are cast one ray each).
    fn pin(&self, rect: Rect) -> Pin {
        if self.corner_mode != Corners::ProveBlocks {
            return Pin::Mixed;
        }
        self.scene.pin(self.pixel_rectangle(rect), &self.candidates)
    }

    /// The pixel rectangle `[u0, u1] x [v0, v1]` of the block of columns `x0..x1` and band
    /// rows `y0..y1`, between its outer corners.
    fn pixel_rectangle(&self, (x0, x1, y0, y1): Rect) -> (f64, f64, f64, f64) {
        let corner = |i: usize, j: usize| (i as f64 - 0.5, (self.r0 + j) as f64 - 0.5);
        let ((u0, v0), (u1, v1)) = (corner(x0, y0), corner(x1, y1));
        (u0, u1, v0, v1)
    }

    /// Shade the pixels of the block of columns `x0..x1` and band rows `y0..y1` from the
    /// corner lattice: a pixel whose four corners agree is uniform, any other gets the
    /// [`Rooks`] samples, cast at the block's one surface when it has one (looking up only
    /// what its square of the block shows). Each pixel is lit by the mean of its corners'
    /// illumination, taken from the lattice or, for a block lit as a whole, from its
    /// patch or the even light ([`PixelLight`]).
    fn shade_block(
        &self,
        (x0, x1, y0, y1): Rect,
        (pin, squares, light): (Pin, &Squares, &PixelLight),
        rows: &mut [f32],
    ) {
        let stride = self.w + 1;
        let corners = &self.corners;
        // Each column's share of a patch ([`Patch::column`]).
        let mut columns = [[0.0; 3]; BLOCK];
        if let PixelLight::Patch(patch) = light {
            for (column, c) in columns.iter_mut().zip(x0..x1) {
                *column = patch.column((c as f64 - 0.5, c as f64 + 0.5));
            }
        }
        for j in y0..y1 {
            let r = self.r0 + j;
            let patch_rows = match light {
                PixelLight::Patch(patch) => patch.rows((r as f64 - 0.5, r as f64 + 0.5)),
                _ => [0.0; 3],
            };
            for c in x0..x1 {
                let k = j * stride + c;
                // The pixel's four corners, read only where they are needed.
                let four = || (corners[k], corners[k + 1], corners[k + stride], corners[k + stride + 1]);
                let agree = || {
                    let (a, b, cc, d) = four();
                    a.0 == b.0 && a.0 == cc.0 && a.0 == d.0
                };
                let illum = match light {
                    PixelLight::Corners => {
                        let (a, b, cc, d) = four();
                        (a.1 + b.1 + cc.1 + d.1) * 0.25
                    }
                    PixelLight::Even => 1.0,
                    PixelLight::Patch(_) => pixel_mean(&columns[c - x0], &patch_rows),
                };
                let albedo = match pin {
                    _ if self.exact => self.exact_albedo[(j - y0) * (x1 - x0) + c - x0],
                    Pin::Sky => self.scene.sky,
                    Pin::Uniform(_, albedo) => albedo,
                    _ if self.rooks.n <= 1 => self.scene.sample_among(c as f64, r as f64, &self.candidates).albedo,
                    _ if agree() => corners[k].0,
                    Pin::On(s) => {
                        let over = squares[(j - y0) / SUB_BLOCK][(c - x0) / SUB_BLOCK];
                        self.rooks
                            .mean_albedo(c, r, |us, vs, out| self.scene.albedos_on(s, over, us, vs, out))
                    }
                    Pin::Mixed => self.rooks.mean_albedo(c, r, |us, vs, out| {
                        for ((a, &u), &v) in out.iter_mut().zip(us).zip(vs) {
                            *a = self.scene.sample_among(u, v, &self.in_block).albedo;
                        }
                    }),
                };
                rows[j * self.w + c] = albedo * illum;
            }
        }
    }

    /// The mean albedo of each pixel of the block of the pixel rectangle `rect` (`size`
    /// pixels) pinned to surface `s`, by exact areas ([`super::coverage`]), into
    /// `exact_albedo` (row-major); `false` if its outlines are too many or its scale is
    /// degenerate.
    fn exact_albedos(&mut self, s: usize, rect: (f64, f64, f64, f64), size: (usize, usize)) -> bool {
        let block = self.scene.block_on(s, rect, size);
        let prepared = &self.scene.prepared[s];
        block.px_per_m.is_finite()
            && self.coverage.mean_albedo(
                prepared.surface,
                &prepared.plane,
                &self.scene.a,
                &block,
                &mut self.exact_albedo,
            )
    }

    /// What each square of the block of columns `x0..x1` and band rows `y0..y1` shows, if
    /// the block is pinned to one surface ([`Scene::over_on`]; else `Over::All`): a square
    /// of one albedo needs no look-up at its corners, one clear of distractors looks at the
    /// pattern alone.
    fn squares(&self, (x0, x1, y0, y1): Rect, pin: Pin) -> Squares {
        let mut squares = [[Over::All; SUBS]; SUBS];
        let Pin::On(s) = pin else {
            return squares;
        };
        let corner = |i: usize, j: usize| (i as f64 - 0.5, (self.r0 + j) as f64 - 0.5);
        for (b, row) in squares.iter_mut().enumerate() {
            for (a, square) in row.iter_mut().enumerate() {
                let (i0, j0) = (x0 + a * SUB_BLOCK, y0 + b * SUB_BLOCK);
                if i0 < x1 && j0 < y1 {
                    let (i1, j1) = ((i0 + SUB_BLOCK).min(x1), (j0 + SUB_BLOCK).min(y1));
                    let ((u0, v0), (u1, v1)) = (corner(i0, j0), corner(i1, j1));
                    *square = self.scene.over_on(s, (u0, u1, v0, v1));
                }
            }
        }
        squares
    }

    /// Fill the corners of the block of columns `x0..x1` and band rows `y0..y1` (corners
    /// `x0..=x1`, `y0..=y1`, less those its left and upper neighbours filled), for a block
    /// that sees `pin` ([`Scene::pin`]), and say what each of its squares shows and how its
    /// pixels are lit: a uniform block's corners are its one albedo at its
    /// surface's depth, a pinned one's are cast at its surface alone, any other's are one
    /// ray each among the tile's candidates that meet the block ([`Scene::meeting`]).
    /// Either way each corner holds what its own ray gives, except the inner corners of a
    /// block whose pixels read neither albedo nor light from them (its own pixels are the
    /// only ones that would): one albedo or exact areas, and the even light or a patch
    /// ([`PixelLight`]). Of those only the corners its right and lower neighbours share are
    /// filled (and the inner corners of a block shaded by exact areas hold albedo 0).
    fn block_corners(&mut self, (x0, x1, y0, y1): Rect, pin: Pin) -> (Squares, PixelLight) {
        let stride = self.w + 1;
        let first_i = if x0 == 0 { 0 } else { x0 + 1 };
        let first_j = if y0 == 0 { 0 } else { y0 + 1 };
        let r0 = self.r0;
        let corner = move |i: usize, j: usize| (i as f64 - 0.5, (r0 + j) as f64 - 0.5);
        let (u0, u1, v0, v1) = self.pixel_rectangle((x0, x1, y0, y1));
        if pin == Pin::Mixed {
            if self.corner_mode == Corners::ProveBlocks {
                self.scene
                    .meeting((u0, u1, v0, v1), &self.candidates, &mut self.in_block);
            } else {
                self.in_block.clone_from(&self.candidates);
            }
        }
        self.filled.proven += matches!(pin, Pin::Sky | Pin::Uniform(..)) as usize;
        self.exact = match pin {
            Pin::On(s) if self.edge_pixels == AntiAliasing::ExactArea && self.rooks.n > 1 => {
                self.exact_albedos(s, (u0, u1, v0, v1), (x1 - x0, y1 - y0))
            }
            _ => false,
        };
        self.filled.exact += self.exact as usize;
        // Without uneven light the illumination does not depend on depth.
        let lit = self.light.amplitude != 0.0;
        let patch = match pin {
            Pin::Uniform(s, _) | Pin::On(s) if lit && self.light_mode == LightAt::Patches => {
                self.light.patch((u0, u1, v0, v1), |u, v| self.scene.depth_on(s, u, v))
            }
            _ => None,
        };
        self.filled.patched += patch.is_some() as usize;
        let squares = if self.exact {
            [[Over::All; SUBS]; SUBS]
        } else {
            self.squares((x0, x1, y0, y1), pin)
        };
        // The square a corner lies in (on a shared side, the later one: its closed
        // footprint holds the corner too).
        let square_of =
            |i: usize, j: usize| squares[((j - y0) / SUB_BLOCK).min(SUBS - 1)][((i - x0) / SUB_BLOCK).min(SUBS - 1)];
        let pixel_light = match (pin, &patch) {
            _ if !lit => PixelLight::Even,
            (Pin::Sky, _) => PixelLight::Even,
            (_, Some(patch)) => PixelLight::Patch(*patch),
            _ => PixelLight::Corners,
        };
        // A block whose pixels read neither albedo nor light from its corners fills only
        // those its right and lower neighbours share.
        let albedo_from_corners = !self.exact && matches!(pin, Pin::On(_) | Pin::Mixed);
        let inner = albedo_from_corners || matches!(pixel_light, PixelLight::Corners);
        for j in first_j..=y1 {
            let patch_row = patch.as_ref().map(|p| p.row(corner(x0, j).1));
            let columns = if inner || j == y1 { first_i..=x1 } else { x1..=x1 };
            for i in columns {
                let (u, v) = corner(i, j);
                // The depth is read only by the light: infinite (unlit by the field) where
                // it is not needed, without uneven light or with a patch.
                let (albedo, depth) = match pin {
                    Pin::Sky => (self.scene.sky, f64::INFINITY),
                    Pin::Uniform(_, albedo) if !lit || patch.is_some() => (albedo, f64::INFINITY),
                    Pin::Uniform(s, albedo) => (albedo, self.scene.depth_on(s, u, v)),
                    Pin::On(s) => {
                        // Shaded by exact areas, only the corners its right and lower
                        // neighbours share need an albedo (they may be sampled).
                        let albedo = if self.exact && i != x1 && j != y1 {
                            0.0
                        } else {
                            self.scene.albedo_on(s, square_of(i, j), u, v)
                        };
                        let depth = if !lit || patch.is_some() {
                            f64::INFINITY
                        } else {
                            self.scene.depth_on(s, u, v)
                        };
                        (albedo, depth)
                    }
                    Pin::Mixed => {
                        let sample = self.scene.sample_among(u, v, &self.in_block);
                        (sample.albedo, sample.depth)
                    }
                };
                let illumination = match &patch_row {
                    Some(row) => row.at(u),
                    None => self.light.at(u, v, depth),
                };
                self.corners[j * stride + i] = (albedo, illumination);
            }
        }
        (squares, pixel_light)
    }
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use crate::world::Layout;

    /// Frames to compare two ways of filling the corners on: three layouts (dense clutter,
    /// uneven light), the four built-in target designs' scenarios, the desired and the
    /// initial view, at half size. Each comes with its number of blocks.
    fn frames(mut compare: impl FnMut(&str, &World, &TrueCamera, &Pose, &RenderParams, usize)) {
        for name in ["default", "marker", "zoom", "rot180-z"] {
            for layout in [Layout::Alcove, Layout::Floor, Layout::Wall] {
                let mut scenario = Scenario::load(name).expect("built-in");
                scenario.world.layout = layout;
                scenario.render.uneven_light = 0.3;
                scenario.render.clutter = 0.5;
                // Half the size: half the focal lengths and the principal point.
                scenario.camera.width /= 2;
                scenario.camera.height /= 2;
                scenario.camera.a = scenario.camera.a.map(|x| x / 2.0);
                let world = scenario.world().expect("world");
                let camera = scenario.true_camera();
                let params = scenario.render_params();
                let blocks = (camera.width as usize).div_ceil(BLOCK) * (camera.height as usize).div_ceil(BLOCK);
                let start = scenario.initial_desired_from_camera().inverse() * world.desired_from_world;
                for pose in [world.desired_from_world, start] {
                    compare(&format!("{name} {layout:?}"), &world, &camera, &pose, &params, blocks);
                }
            }
        }
    }

    /// [`radiance_with`] into a fresh buffer, with the anti-aliasing given.
    fn radiance_by(
        world: &World,
        camera: &TrueCamera,
        pose: &Pose,
        params: &RenderParams,
        (corners, anti_aliasing, light): (Corners, AntiAliasing, LightAt),
    ) -> (Vec<f32>, Filled) {
        let params = RenderParams {
            anti_aliasing,
            ..*params
        };
        let mut out = Vec::new();
        let filled = radiance_with(world, camera, pose, &params, (corners, light), &mut out);
        (out, filled)
    }

    /// The block proofs change no bit of the radiance: every frame equals the one cast
    /// with a ray per pixel corner ([`frames`]), and the proofs did fill a third of the
    /// blocks (so the comparison covers them).
    #[test]
    fn proven_blocks_give_the_ray_per_corner_image_bit_for_bit() {
        let (mut proven, mut blocks) = (0, 0);
        frames(|name, world, camera, pose, params, n| {
            let by = |corners| {
                radiance_by(
                    world,
                    camera,
                    pose,
                    params,
                    (corners, AntiAliasing::Samples, LightAt::EachCorner),
                )
            };
            let ((fast, filled), (reference, none)) = (by(Corners::ProveBlocks), by(Corners::RayEach));
            assert_eq!(none, Filled::default());
            let differ = fast
                .iter()
                .zip(&reference)
                .filter(|(a, b)| a.to_bits() != b.to_bits())
                .count();
            assert_eq!(differ, 0, "{name}: {differ} pixels differ");
            proven += filled.proven;
            blocks += n;
        });
        assert!(proven * 3 > blocks, "{proven} of {blocks} blocks proven uniform");
    }

    /// The mean albedo over pixel `(c, r)` from a jittered `n x n` grid of rays, each cast
    /// against every candidate of the pixel (no corner shortcut): the reference for exact
    /// areas.
    fn dense_mean(scene: &Scene, (c, r): (usize, usize), n: usize) -> f64 {
        let (u0, v0) = (c as f64 - 0.5, r as f64 - 0.5);
        let mut candidates = Vec::new();
        scene.candidates(u0, u0 + 1.0, v0, v0 + 1.0, &mut candidates);
        let mut sum = 0.0;
        for i in 0..n {
            for k in 0..n {
                let h = splitmix64(((c * 7919 + r) * n * n + i * n + k) as u64);
                let (jx, jy) = ((h & 0xffff) as f64 / 65536.0, ((h >> 16) & 0xffff) as f64 / 65536.0);
                let (u, v) = (u0 + (i as f64 + jx) / n as f64, v0 + (k as f64 + jy) / n as f64);
                sum += scene.sample_among(u, v, &candidates).albedo as f64;
            }
        }
        sum / (n * n) as f64
    }

    /// Blocks shaded by exact areas give each pixel its mean albedo: on the [`frames`] without
    /// uneven light (so radiance is albedo), every third of the pixels the exact areas
    /// change by more than rounding is within 0.01 of a 32 x 32 jittered grid of rays cast
    /// against every surface (whose own noise on an edge pixel is about 0.002 of the
    /// contrast), and closer to it than the 16 samples are.
    #[test]
    fn exact_areas_are_the_mean_albedo_of_each_pixel() {
        let (mut exact_blocks, mut blocks, mut checked) = (0, 0, 0);
        let (mut worst_exact, mut sum_exact, mut sum_samples) = (0f64, 0f64, 0f64);
        frames(|name, world, camera, pose, params, n| {
            let params = RenderParams {
                uneven_light: 0.0,
                ..*params
            };
            let mode = |edge| (Corners::ProveBlocks, edge, LightAt::EachCorner);
            let (exact, filled) = radiance_by(world, camera, pose, &params, mode(AntiAliasing::ExactArea));
            let (sampled, _) = radiance_by(world, camera, pose, &params, mode(AntiAliasing::Samples));
            let scene = Scene::new(world, camera, pose);
            let w = camera.width as usize;
            for (i, (a, b)) in exact
                .iter()
                .zip(&sampled)
                .enumerate()
                // Changed by more than rounding (a pixel inside one piece is
                // `base + (g - base)`, which need not be `g` to the last bit).
                .filter(|(_, (a, b))| (**a - **b).abs() > 1e-6)
                .step_by(3)
            {
                let reference = dense_mean(&scene, (i % w, i / w), 32);
                let off = (*a as f64 - reference).abs();
                assert!(
                    off <= 0.01,
                    "{name}: pixel ({}, {}) {a} against {reference}",
                    i % w,
                    i / w
                );
                worst_exact = worst_exact.max(off);
                sum_exact += off;
                sum_samples += (*b as f64 - reference).abs();
                checked += 1;
            }
            exact_blocks += filled.exact;
            blocks += n;
        });
        eprintln!(
            "{checked} pixels: exact areas within {worst_exact:.2e} (mean {:.2e}), 16 samples mean {:.2e}; {exact_blocks} of {blocks} blocks exact",
            sum_exact / checked as f64,
            sum_samples / checked as f64
        );
        assert!(
            exact_blocks * 4 > blocks,
            "{exact_blocks} of {blocks} blocks shaded by exact areas"
        );
        assert!(sum_exact < sum_samples, "exact areas no closer than the samples");
    }

    /// Lit by patches, every pixel's radiance (albedo, at most 1, times illumination) is
    /// within the patch tolerance of the one lit corner by corner ([`frames`]), and most
    /// blocks were lit by a patch.
    #[test]
    fn patches_light_every_pixel_as_its_corners_would_within_tolerance() {
        // The patch tolerance, and the f32 rounding of the two illuminations.
        const TOLERANCE: f64 = super::super::light::PATCH_TOLERANCE + 1e-6;
        let (mut patched, mut blocks, mut worst) = (0, 0, 0f64);
        frames(|name, world, camera, pose, params, n| {
            // Both anti-aliasings: exact areas leave the inner corners without albedo.
            for anti_aliasing in [AntiAliasing::Samples, AntiAliasing::ExactArea] {
                let by = |light| {
                    radiance_by(
                        world,
                        camera,
                        pose,
                        params,
                        (Corners::ProveBlocks, anti_aliasing, light),
                    )
                };
                let ((fast, filled), (reference, _)) = (by(LightAt::Patches), by(LightAt::EachCorner));
                for (a, b) in fast.iter().zip(&reference) {
                    let off = (*a as f64 - *b as f64).abs();
                    assert!(off <= TOLERANCE, "{name} {anti_aliasing:?}: {a} against {b}");
                    worst = worst.max(off);
                }
                if anti_aliasing == AntiAliasing::Samples {
                    patched += filled.patched;
                }
            }
            blocks += n;
        });
        assert!(patched * 2 > blocks, "{patched} of {blocks} blocks lit by a patch");
        assert!(worst > 0.0, "the patches changed nothing");
        eprintln!("worst {worst:e}, {patched} of {blocks} blocks patched");
    }
}
