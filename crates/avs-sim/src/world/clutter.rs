//! Distractor blobs on a surface: disks, ellipses, rotated rectangles and rings, at most one
//! per cell of a square grid, placed by hashing the cell's index.
//!
//! A blob's parameters are drawn once per cell when the surface is built (a table the size
//! of the surface's grid), so a sample costs a division per axis, a table look-up and the
//! shape's own test: the renderer asks for the albedo of every ray it casts.

use super::outline::{disk, rotated_rectangle, Outlines, Shape as OutlineShape};
use super::{fast_floor, Albedo};
use crate::hash::{splitmix64, GOLDEN_GAMMA};
use std::sync::Arc;

/// Mixes a clutter cell's second index into its hash (the first uses [`GOLDEN_GAMMA`]).
const CELL_J_MULTIPLIER: u64 = 0xC2B2_AE3D_27D4_EB4F;
/// A blob's size (its radius or half length) as a fraction of the cell: from this...
const BLOB_SIZE_MIN: f64 = 0.12;
/// ... to this much more.
const BLOB_SIZE_RANGE: f64 = 0.22;
/// Room kept free around a blob inside its cell, in blob sizes.
const BLOB_MARGIN_SIZES: f64 = 1.5;
/// Aspect ratio of ellipses and rectangles: from this...
const BLOB_ASPECT_MIN: f64 = 0.4;
/// ... to this much more (up to 1).
const BLOB_ASPECT_RANGE: f64 = 0.6;
/// Gray of a blob: from this...
const BLOB_GRAY_MIN: f64 = 0.05;
/// ... to this much more.
const BLOB_GRAY_RANGE: f64 = 0.9;
/// Inner radius of a ring, in blob sizes.
const RING_INNER: f64 = 0.55;

/// What the world builder asks for on a surface: the grid and the placement's seed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ClutterSpec {
    /// Grid cell side in metres.
    pub(crate) cell: f64,
    /// Probability that a cell holds a blob, `0..=1`.
    pub(crate) density: f64,
    /// Seed of the placement.
    pub(crate) seed: u64,
}

/// The blobs of one surface, tabulated over its cells.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Clutter {
    spec: ClutterSpec,
    /// `1 / spec.cell` (a product is cheaper than a quotient per sample).
    per_cell: f64,
    /// Cell indices of the table's first column and row.
    first: [i64; 2],
    /// Columns and rows of the table.
    cells: [usize; 2],
    /// Row-major, `cells[0] * cells[1]`: the blob of each cell, if it has one.
    blobs: Arc<[Option<Blob>]>,
}

/// The shapes a blob takes.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Shape {
    Disk,
    Ellipse,
    Rectangle,
    Ring,
}

/// One blob, with the quantities its inside test needs.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Blob {
    shape: Shape,
    /// Centre in the surface's local coordinates.
    center: [f64; 2],
    /// `2 size^2`: every shape lies within `sqrt(2) size` of its centre.
    reach2: f64,
    /// `size^2`, `size`, `size aspect`, `(RING_INNER size)^2`.
    size2: f64,
    size: f64,
    minor: f64,
    inner2: f64,
    /// `sin` and `cos` of the blob's angle.
    sin_cos: (f64, f64),
    gray: Albedo,
}

/// A uniform number in `[0, 1)` from the top 53 bits of a hash.
fn unit_from_hash(h: u64) -> f64 {
    (h >> 11) as f64 / (1u64 << 53) as f64
}

impl ClutterSpec {
    /// The blob of cell `(ci, cj)`, if it has one: the cell's hash drawn in a fixed order
    /// (density, shape, size, centre, angle, aspect, gray).
    fn blob(&self, ci: f64, cj: f64) -> Option<Blob> {
        let mut h = splitmix64(
            self.seed
                ^ (ci as i64 as u64).wrapping_mul(GOLDEN_GAMMA)
                ^ (cj as i64 as u64).wrapping_mul(CELL_J_MULTIPLIER),
        );
        let mut next = || {
            h = splitmix64(h);
            unit_from_hash(h)
        };
        if next() >= self.density {
            return None;
        }
        let shape = [Shape::Disk, Shape::Ellipse, Shape::Rectangle, Shape::Ring][(next() * 4.0) as usize];
        let size = self.cell * (BLOB_SIZE_MIN + BLOB_SIZE_RANGE * next());
        let margin = size * BLOB_MARGIN_SIZES;
        let cx = (ci * self.cell) + margin + (self.cell - 2.0 * margin).max(0.0) * next();
        let cy = (cj * self.cell) + margin + (self.cell - 2.0 * margin).max(0.0) * next();
        let angle = std::f64::consts::PI * next();
        let aspect = BLOB_ASPECT_MIN + BLOB_ASPECT_RANGE * next();
        let gray = (BLOB_GRAY_MIN + BLOB_GRAY_RANGE * next()) as Albedo;
        Some(Blob {
            shape,
            center: [cx, cy],
            reach2: 2.0 * size * size,
            size2: size * size,
            size,
            minor: size * aspect,
            inner2: (RING_INNER * size).powi(2),
            sin_cos: angle.sin_cos(),
            gray,
        })
    }

    /// The blobs of a surface of half extents `half`, tabulated over its cells.
    pub(crate) fn tabulate(self, half: [f64; 2]) -> Clutter {
        let range = |h: f64| {
            let (lo, hi) = (fast_floor(-h / self.cell) as i64, fast_floor(h / self.cell) as i64);
            (lo, (hi - lo + 1) as usize)
        };
        let ((i0, ni), (j0, nj)) = (range(half[0]), range(half[1]));
        let blobs = (0..nj)
            .flat_map(|j| (0..ni).map(move |i| (i0 + i as i64, j0 + j as i64)))
            .map(|(ci, cj)| self.blob(ci as f64, cj as f64))
            .collect();
        Clutter {
            spec: self,
            per_cell: 1.0 / self.cell,
            first: [i0, j0],
            cells: [ni, nj],
            blobs,
        }
    }
}

impl Blob {
    /// Whether the blob covers local point `(s1, s2)`.
    #[inline]
    fn covers(&self, s1: f64, s2: f64) -> bool {
        let (dx, dy) = (s1 - self.center[0], s2 - self.center[1]);
        if dx * dx + dy * dy > self.reach2 {
            return false;
        }
        let (s, c) = self.sin_cos;
        let (x, y) = (c * dx + s * dy, -s * dx + c * dy);
        match self.shape {
            Shape::Disk => x * x + y * y <= self.size2,
            Shape::Ellipse => (x / self.size).powi(2) + (y / self.minor).powi(2) <= 1.0,
            Shape::Rectangle => x.abs() <= self.size && y.abs() <= self.minor,
            Shape::Ring => {
                let r2 = x * x + y * y;
                r2 <= self.size2 && r2 >= self.inner2
            }
        }
    }
}

impl Clutter {
    /// Cell `(ci, cj)`'s entry in the table: `None` off the surface (an oracle's probe).
    #[inline]
    fn tabulated(&self, ci: f64, cj: f64) -> Option<&Option<Blob>> {
        let (i, j) = (ci as i64 - self.first[0], cj as i64 - self.first[1]);
        let in_table = (0..self.cells[0] as i64).contains(&i) && (0..self.cells[1] as i64).contains(&j);
        in_table.then(|| &self.blobs[j as usize * self.cells[0] + i as usize])
    }

    /// The blob covering local point `(s1, s2)`, if any: its gray.
    #[inline]
    pub(crate) fn blob_at(&self, s1: f64, s2: f64) -> Option<Albedo> {
        let (ci, cj) = (fast_floor(s1 * self.per_cell), fast_floor(s2 * self.per_cell));
        let covered = |b: &Blob| b.covers(s1, s2).then_some(b.gray);
        match self.tabulated(ci, cj) {
            Some(blob) => blob.as_ref().and_then(covered),
            // Off the surface: drawn on the spot, as the table would.
            None => self.spec.blob(ci, cj).as_ref().and_then(covered),
        }
    }
}

/// Most cells a box may span for [`Clutter::clear_of`] and [`Clutter::outlines`] to look
/// at them.
const MAX_CELLS_SPANNED: i64 = 16;

impl Blob {
    /// The blob's outline, one layer of its gray ([`super::outline`]); `false` if the
    /// outlines grew too many.
    fn push_outline(&self, out: &mut Outlines) -> bool {
        let fits = match self.shape {
            Shape::Disk => out.push(disk(self.center, self.size), false),
            Shape::Ellipse => out.push(
                OutlineShape::Ellipse {
                    center: self.center,
                    axes: [self.size, self.minor],
                    sin_cos: self.sin_cos,
                },
                false,
            ),
            Shape::Rectangle => out.push(
                rotated_rectangle(self.center, [self.size, self.minor], self.sin_cos),
                false,
            ),
            Shape::Ring => {
                out.push(disk(self.center, self.size), false)
                    && out.push(disk(self.center, RING_INNER * self.size), true)
            }
        };
        out.close_layer(self.gray);
        fits
    }
}

impl Clutter {
    /// The table's entry of every cell the box `lo..=hi` spans (or `None` if the box spans
    /// more than [`MAX_CELLS_SPANNED`] cells).
    fn spanned(&self, lo: [f64; 2], hi: [f64; 2]) -> Option<impl Iterator<Item = Option<Blob>> + '_> {
        let cell = self.spec.cell;
        let (i0, i1) = (fast_floor(lo[0] / cell) as i64, fast_floor(hi[0] / cell) as i64);
        let (j0, j1) = (fast_floor(lo[1] / cell) as i64, fast_floor(hi[1] / cell) as i64);
        if (i1 - i0 + 1) * (j1 - j0 + 1) > MAX_CELLS_SPANNED {
            return None;
        }
        Some((j0..=j1).flat_map(move |cj| {
            (i0..=i1).map(move |ci| {
                let (ci, cj) = (ci as f64, cj as f64);
                self.tabulated(ci, cj)
                    .copied()
                    .unwrap_or_else(|| self.spec.blob(ci, cj))
            })
        }))
    }

    /// Each blob that reaches into the closed box `lo..=hi` of local coordinates, as a layer
    /// of `out` over what is there; `false` when the box spans more than
    /// [`MAX_CELLS_SPANNED`] cells or the outlines grow too many.
    pub(crate) fn outlines(&self, lo: [f64; 2], hi: [f64; 2], out: &mut Outlines) -> bool {
        let Some(mut blobs) = self.spanned(lo, hi) else {
            return false;
        };
        blobs.all(|blob| {
            blob.is_none_or(|b| !super::circle_meets_box(b.center, b.reach2, lo, hi) || b.push_outline(out))
        })
    }

    /// Whether no blob reaches into the closed box `lo..=hi` of local coordinates (a point
    /// shows only its own cell's blob, and a blob lies within `sqrt(reach2)` of its
    /// centre). `false` also when the box spans more than [`MAX_CELLS_SPANNED`] cells.
    pub(crate) fn clear_of(&self, lo: [f64; 2], hi: [f64; 2]) -> bool {
        self.spanned(lo, hi).is_some_and(|mut blobs| {
            blobs.all(|blob| blob.is_none_or(|b| !super::circle_meets_box(b.center, b.reach2, lo, hi)))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The table holds exactly the blobs drawn cell by cell, and a point is covered by the
    /// table's blob exactly when it is by the one drawn on the spot.
    #[test]
    fn the_table_is_the_cell_by_cell_draw() {
        let spec = ClutterSpec {
            cell: 0.07,
            density: 0.4,
            seed: 17,
        };
        let half = [0.5, 0.3];
        let clutter = spec.tabulate(half);
        let mut blobs = 0;
        let steps = 400;
        for a in 0..=steps {
            for b in 0..=steps {
                let s1 = -half[0] + 2.0 * half[0] * a as f64 / steps as f64;
                let s2 = -half[1] + 2.0 * half[1] * b as f64 / steps as f64;
                let (ci, cj) = (fast_floor(s1 / spec.cell), fast_floor(s2 / spec.cell));
                let direct = spec.blob(ci, cj).filter(|bl| bl.covers(s1, s2)).map(|bl| bl.gray);
                assert_eq!(clutter.blob_at(s1, s2), direct, "at ({s1}, {s2})");
                blobs += direct.is_some() as usize;
            }
        }
        // About density x mean blob area / cell area of the points fall on a blob.
        assert!(
            blobs > 1000,
            "{blobs} of {} points on a blob",
            (steps + 1) * (steps + 1)
        );
    }
}
