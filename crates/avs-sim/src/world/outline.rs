//! What a surface shows over a box of its local coordinates, as exact outlines: the
//! renderer's exact-area anti-aliasing of a block of pixels that sees one surface.
//!
//! Every texture is piecewise constant, and each piece is a convex polygon (stripe bands,
//! checker squares, marker cells and rectangles, each cut to the box) or an ellipse
//! (disks, ellipses, and a ring as its disk less its hole). So the mean albedo over any
//! region is a sum of areas: `base` the albedo under everything, then the pattern's layer
//! (its pieces disjoint), then one layer per distractor over it (disjoint too: a blob stays
//! in its cell). The renderer ([`crate::render`]'s exact areas) sums them, the parts of the
//! pattern's pieces under each distractor taken away.

use super::uniform::circle_meets_box;
use super::{fast_floor, Albedo, Pattern, Surface, TargetKind, TargetSpec};

/// Most vertices of a polygon outline: a box cut by two lines has at most six.
pub(crate) const MAX_POLYGON: usize = 8;
/// Most pieces the outlines of one box may have; a box that would need more is left to
/// the sampled path (a far, grazing view of a fine pattern).
const MAX_PIECES: usize = 32;

/// One piece's shape in local coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Shape {
    /// A convex polygon, its vertices in order.
    Polygon {
        vertices: [[f64; 2]; MAX_POLYGON],
        len: usize,
    },
    /// The ellipse `center + x e1 + y e2`, `(x / axes[0])^2 + (y / axes[1])^2 <= 1`, with
    /// `e1 = (cos, sin)`, `e2 = (-sin, cos)` and `sin_cos` of its angle.
    Ellipse {
        center: [f64; 2],
        axes: [f64; 2],
        sin_cos: (f64, f64),
    },
}

/// A piece of a layer: a shape that adds its area (`hole = false`) or takes it away (a
/// ring's hole, inside the ring's disk).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Piece {
    pub(crate) shape: Shape,
    pub(crate) hole: bool,
}

/// The outlines a box shows: the albedo under everything, and the layers over it.
#[derive(Debug, Clone, Default)]
pub(crate) struct Outlines {
    /// The albedo where no piece lies.
    pub(crate) base: Albedo,
    /// Each layer's albedo and the end of its pieces in `pieces` (the layers in order).
    pub(crate) layers: Vec<(Albedo, usize)>,
    /// Every layer's pieces, one layer after the other.
    pub(crate) pieces: Vec<Piece>,
    /// How many of the layers are the pattern's (the first; the others are distractors
    /// over it).
    pub(crate) pattern_layers: usize,
}

impl Outlines {
    fn clear(&mut self, base: Albedo) {
        self.base = base;
        self.layers.clear();
        self.pieces.clear();
        self.pattern_layers = 0;
    }

    /// Add a piece to the current layer; `false` once there are too many.
    pub(super) fn push(&mut self, shape: Shape, hole: bool) -> bool {
        self.pieces.push(Piece { shape, hole });
        self.pieces.len() <= MAX_PIECES
    }

    /// Close the current layer, of albedo `albedo` (nothing if it has no piece).
    pub(super) fn close_layer(&mut self, albedo: Albedo) {
        let start = self.layers.last().map_or(0, |l| l.1);
        if self.pieces.len() > start {
            self.layers.push((albedo, self.pieces.len()));
        }
    }

    /// The layers in order: each one's albedo and its pieces.
    pub(crate) fn layers(&self) -> impl Iterator<Item = (Albedo, &[Piece])> {
        let mut start = 0;
        self.layers.iter().map(move |&(albedo, end)| {
            let pieces = &self.pieces[start..end];
            start = end;
            (albedo, pieces)
        })
    }
}

/// A disk of radius `r` about `c`.
pub(crate) fn disk(c: [f64; 2], r: f64) -> Shape {
    Shape::Ellipse {
        center: c,
        axes: [r, r],
        sin_cos: (0.0, 1.0),
    }
}

/// The axis-aligned box `lo..=hi` as a polygon.
fn rectangle(lo: [f64; 2], hi: [f64; 2]) -> Shape {
    let mut vertices = [[0.0; 2]; MAX_POLYGON];
    vertices[..4].copy_from_slice(&[lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]]);
    Shape::Polygon { vertices, len: 4 }
}

/// The polygon `vertices` cut to the half-plane `n . s >= c` (Sutherland-Hodgman).
fn cut(vertices: &[[f64; 2]], n: [f64; 2], c: f64) -> ([[f64; 2]; MAX_POLYGON], usize) {
    let mut out = [[0.0; 2]; MAX_POLYGON];
    let mut len = 0;
    let side = |p: &[f64; 2]| n[0] * p[0] + n[1] * p[1] - c;
    for (i, a) in vertices.iter().enumerate() {
        let b = &vertices[(i + 1) % vertices.len()];
        let (da, db) = (side(a), side(b));
        if da >= 0.0 && len < MAX_POLYGON {
            out[len] = *a;
            len += 1;
        }
        if (da >= 0.0) != (db >= 0.0) && len < MAX_POLYGON {
            let t = da / (da - db);
            out[len] = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
            len += 1;
        }
    }
    (out, len)
}

/// The band `c0 <= n . s <= c1` of the box `lo..=hi` (`None`: they do not meet).
fn band(lo: [f64; 2], hi: [f64; 2], n: [f64; 2], (c0, c1): (f64, f64)) -> Option<Shape> {
    let corners = [lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]];
    let (lower, len) = cut(&corners, n, c0);
    let (vertices, len) = cut(&lower[..len], [-n[0], -n[1]], -c1);
    (len >= 3).then_some(Shape::Polygon { vertices, len })
}

/// The cells `k` of a grid of pitch `1 / per` that the interval `lo..=hi` meets.
fn cells(lo: f64, hi: f64, per: f64) -> std::ops::RangeInclusive<i64> {
    fast_floor(lo * per) as i64..=fast_floor(hi * per) as i64
}

impl Surface {
    /// The outlines of what the closed box `lo..=hi` of local coordinates shows, into
    /// `out`; `false` if that would take more than [`MAX_PIECES`] pieces.
    pub(crate) fn outlines(&self, lo: [f64; 2], hi: [f64; 2], out: &mut Outlines) -> bool {
        let fits = match &self.pattern {
            Pattern::Uniform(g) => {
                out.clear(*g);
                true
            }
            Pattern::Checker { per_m, a, b, .. } => {
                out.clear(*a);
                let (ci, cj) = (cells(lo[0], hi[0], *per_m), cells(lo[1], hi[1], *per_m));
                let size = 1.0 / per_m;
                let fits = cj.clone().all(|j| {
                    ci.clone().filter(|i| (i + j) & 1 != 0).all(|i| {
                        let cell_lo = [(i as f64 * size).max(lo[0]), (j as f64 * size).max(lo[1])];
                        let cell_hi = [((i + 1) as f64 * size).min(hi[0]), ((j + 1) as f64 * size).min(hi[1])];
                        out.push(rectangle(cell_lo, cell_hi), false)
                    })
                });
                out.close_layer(*b);
                fits
            }
            Pattern::Stripes {
                bands_per_m,
                edge_normal: n,
                a,
                b,
                ..
            } => {
                out.clear(*a);
                let across = [lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]].map(|p| n[0] * p[0] + n[1] * p[1]);
                let (min, max) = across
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(x, y), &v| (x.min(v), y.max(v)));
                let width = 1.0 / bands_per_m;
                let fits = cells(min, max, *bands_per_m).filter(|k| k & 1 != 0).all(|k| {
                    band(lo, hi, *n, (k as f64 * width, (k + 1) as f64 * width))
                        .is_none_or(|shape| out.push(shape, false))
                });
                out.close_layer(*b);
                fits
            }
            Pattern::Target { spec, plate, ink } => {
                out.clear(*plate);
                // Plate coordinates are local ones shifted by the surface's centre.
                let shift = [self.center[0], self.center[1]];
                let fits = spec.feature_outlines(
                    [lo[0] + shift[0], lo[1] + shift[1]],
                    [hi[0] + shift[0], hi[1] + shift[1]],
                    shift,
                    out,
                );
                out.close_layer(*ink);
                fits
            }
        };
        out.pattern_layers = out.layers.len();
        fits && self.clutter.as_ref().is_none_or(|c| c.outlines(lo, hi, out))
    }
}

impl TargetSpec {
    /// Each feature disk `(x, y, radius)` in plate coordinates: the dots, then the mark and
    /// the centre disk when present ([`TargetSpec::disks`], without allocating).
    pub(crate) fn for_each_disk(&self, mut f: impl FnMut(f64, f64, f64) -> bool) -> bool {
        let TargetKind::Disks {
            radius,
            mark,
            center_disk,
            ..
        } = &self.kind
        else {
            return true;
        };
        if !self.points.iter().all(|&(x, y)| f(x, y, *radius)) {
            return false;
        }
        if *mark {
            let (a, b) = (self.points[0], self.points[1]);
            let (x, y) = (
                a.0 + super::MARK_FRACTION * (b.0 - a.0),
                a.1 + super::MARK_FRACTION * (b.1 - a.1),
            );
            if !f(x, y, super::MARK_RADIUS_RATIO * radius) {
                return false;
            }
        }
        !*center_disk || f(0.0, 0.0, super::CENTER_DISK_RADIUS_RATIO * radius)
    }

    /// The ink's pieces over the plate box `lo..=hi`, shifted by `-shift` into local
    /// coordinates; `false` if there are too many.
    fn feature_outlines(&self, lo: [f64; 2], hi: [f64; 2], shift: [f64; 2], out: &mut Outlines) -> bool {
        match &self.kind {
            TargetKind::Disks { .. } => self.for_each_disk(|x, y, r| {
                !circle_meets_box([x, y], r * r, lo, hi) || out.push(disk([x - shift[0], y - shift[1]], r), false)
            }),
            TargetKind::Marker { bits } => {
                let ((x0, y0), (x1, y1)) = self.bounds();
                let n = bits.cells;
                let (cw, ch) = ((x1 - x0) / n as f64, (y1 - y0) / n as f64);
                let span = |lo: f64, hi: f64, start: f64, pitch: f64| {
                    let first = (fast_floor((lo - start) / pitch) as i64).max(0);
                    let last = (fast_floor((hi - start) / pitch) as i64).min(n as i64 - 1);
                    first..=last
                };
                span(lo[1], hi[1], y0, ch).all(|r| {
                    span(lo[0], hi[0], x0, cw)
                        .filter(|&c| bits.black[r as usize * n + c as usize])
                        .all(|c| {
                            let cell_lo = [
                                (x0 + c as f64 * cw).max(lo[0]) - shift[0],
                                (y0 + r as f64 * ch).max(lo[1]) - shift[1],
                            ];
                            let cell_hi = [
                                (x0 + (c + 1) as f64 * cw).min(hi[0]) - shift[0],
                                (y0 + (r + 1) as f64 * ch).min(hi[1]) - shift[1],
                            ];
                            cell_lo[0] >= cell_hi[0]
                                || cell_lo[1] >= cell_hi[1]
                                || out.push(rectangle(cell_lo, cell_hi), false)
                        })
                })
            }
        }
    }
}

/// The rotated rectangle `center + x e1 + y e2`, `|x| <= half[0]`, `|y| <= half[1]`.
pub(crate) fn rotated_rectangle(center: [f64; 2], half: [f64; 2], (s, c): (f64, f64)) -> Shape {
    let (e1, e2) = ([c, s], [-s, c]);
    let at = |x: f64, y: f64| [center[0] + x * e1[0] + y * e2[0], center[1] + x * e1[1] + y * e2[1]];
    let mut vertices = [[0.0; 2]; MAX_POLYGON];
    vertices[..4].copy_from_slice(&[
        at(-half[0], -half[1]),
        at(half[0], -half[1]),
        at(half[0], half[1]),
        at(-half[0], half[1]),
    ]);
    Shape::Polygon { vertices, len: 4 }
}
