//! Whether a small box of a surface is one albedo: the renderer's proof that a block of
//! pixels needs no ray per pixel corner.
//!
//! Every test is conservative: `Some` only when no edge of the texture, of a target
//! feature or of a distractor can reach into the box, with a margin of [`MARGIN_M`] so that
//! rounding in the per-sample arithmetic ([`Surface::albedo`]) cannot put a point of the
//! box on the other side of an edge.

use super::{fast_floor, Albedo, Pattern, Surface, TargetKind, TargetSpec};

/// Margin around the box, metres: far above the rounding of local coordinates (about
/// 1e-16 m at the scale of a room), far below a pixel's footprint.
const MARGIN_M: f64 = 1e-9;

/// Whether the circle about `c` of squared radius `r2` meets the closed box `lo..=hi`.
pub(crate) fn circle_meets_box(c: [f64; 2], r2: f64, lo: [f64; 2], hi: [f64; 2]) -> bool {
    let dx = (lo[0] - c[0]).max(0.0).max(c[0] - hi[0]);
    let dy = (lo[1] - c[1]).max(0.0).max(c[1] - hi[1]);
    dx * dx + dy * dy <= r2
}

/// What a surface shows over a box of its local coordinates ([`Surface::over`]), and so
/// what its albedo there must look at ([`Surface::albedo_as`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Over {
    /// One albedo.
    One(Albedo),
    /// Its pattern alone: no distractor reaches into the box.
    Pattern,
    /// Its pattern and its distractors.
    All,
}

impl Surface {
    /// The one albedo of the closed box `lo..=hi` of local coordinates, if it provably has
    /// one; `None` if an edge may cross it (or the box is too large to tell cheaply).
    pub(crate) fn uniform_over(&self, lo: [f64; 2], hi: [f64; 2]) -> Option<Albedo> {
        match self.over(lo, hi) {
            Over::One(albedo) => Some(albedo),
            Over::Pattern | Over::All => None,
        }
    }

    /// What the closed box `lo..=hi` of local coordinates shows: one albedo, the pattern
    /// alone (no distractor reaches into it), or both (or too large a box to tell cheaply).
    pub(crate) fn over(&self, lo: [f64; 2], hi: [f64; 2]) -> Over {
        let lo = [lo[0] - MARGIN_M, lo[1] - MARGIN_M];
        let hi = [hi[0] + MARGIN_M, hi[1] + MARGIN_M];
        if self.clutter.as_ref().is_some_and(|c| !c.clear_of(lo, hi)) {
            return Over::All;
        }
        let one = match &self.pattern {
            Pattern::Uniform(_) => true,
            Pattern::Checker { per_m, .. } => {
                fast_floor(lo[0] * per_m) == fast_floor(hi[0] * per_m)
                    && fast_floor(lo[1] * per_m) == fast_floor(hi[1] * per_m)
            }
            Pattern::Stripes {
                bands_per_m,
                edge_normal,
                ..
            } => {
                // `across` is linear: its extremes over the box are at the box's corners.
                let across = |s1: f64, s2: f64| edge_normal[0] * s1 + edge_normal[1] * s2;
                let values = [
                    across(lo[0], lo[1]),
                    across(hi[0], lo[1]),
                    across(lo[0], hi[1]),
                    across(hi[0], hi[1]),
                ];
                let (min, max) = values
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
                let band = |a: f64| fast_floor(a * bands_per_m);
                band(min - MARGIN_M) == band(max + MARGIN_M)
            }
            Pattern::Target { spec, .. } => {
                let (x, y) = (self.center[0], self.center[1]);
                spec.uniform_over([x + lo[0], y + lo[1]], [x + hi[0], y + hi[1]])
            }
        };
        if one {
            Over::One(self.albedo((lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0))
        } else {
            Over::Pattern
        }
    }

    /// The albedo at local coordinates in a box that shows `over` ([`Surface::over`]): the
    /// same as [`Surface::albedo`] there, with only what the box shows looked at.
    #[inline]
    pub(crate) fn albedo_as(&self, over: Over, s1: f64, s2: f64) -> Albedo {
        match over {
            Over::One(albedo) => albedo,
            Over::Pattern => self.pattern_albedo(s1, s2),
            Over::All => self.albedo(s1, s2),
        }
    }
}

impl TargetSpec {
    /// Whether the closed box `lo..=hi` of plate coordinates is one albedo: it meets no
    /// disk, or it lies in one cell of the marker or off the marker.
    fn uniform_over(&self, lo: [f64; 2], hi: [f64; 2]) -> bool {
        match &self.kind {
            TargetKind::Disks { .. } => self
                .disks()
                .iter()
                .all(|&(x, y, r)| !circle_meets_box([x, y], r * r, lo, hi)),
            TargetKind::Marker { bits } => {
                let ((x0, y0), (x1, y1)) = self.bounds();
                if hi[0] < x0 || lo[0] > x1 || hi[1] < y0 || lo[1] > y1 {
                    return true;
                }
                if lo[0] < x0 || hi[0] > x1 || lo[1] < y0 || hi[1] > y1 {
                    return false;
                }
                self.marker_cell(bits.cells, lo[0], lo[1]) == self.marker_cell(bits.cells, hi[0], hi[1])
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{Layout, MarkerBits, Polarity, World, WorldSpec};
    use avs_core::geometry::Vec3;
    use rand::{Rng, SeedableRng};

    fn worlds() -> Vec<World> {
        let disks = TargetSpec::square(
            0.2,
            TargetKind::Disks {
                radius: 0.02,
                polarity: Polarity::Dark,
                mark: true,
                center_disk: true,
            },
        );
        let bits = MarkerBits {
            cells: 6,
            black: (0..36).map(|k| (k * 7 + k / 6) % 3 != 0).collect(),
        };
        let marker = TargetSpec::square(0.15, TargetKind::Marker { bits });
        let spec = |layout, seed| WorldSpec {
            layout,
            clutter: 0.6,
            variation: 0.5,
            seed,
            desired_distance: 1.0,
            desired_rotation: Vec3::new(0.1, -0.2, 0.0),
        };
        vec![
            World::build(&spec(Layout::Alcove, 3), disks.clone(), Polarity::Dark),
            World::build(&spec(Layout::Floor, 4), disks, Polarity::Light),
            World::build(&spec(Layout::Wall, 5), marker, Polarity::Dark),
        ]
    }

    /// Random boxes, 1 mm to 10 cm wide, on every surface of three worlds (dense clutter,
    /// disks with the mark and the centre disk, a marker): a box said to be one albedo
    /// shows that albedo at each of 64 random points and its corners, and both verdicts
    /// are common (so the check ran on both).
    #[test]
    fn a_box_said_to_be_uniform_is_uniform() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
        let (mut uniform, mut edged) = (0, 0);
        for world in worlds() {
            for surface in &world.surfaces {
                for _ in 0..400 {
                    let size = 10f64.powf(rng.gen_range(-3.0..-1.0));
                    let lo: [f64; 2] = std::array::from_fn(|k| rng.gen_range(-surface.half[k]..surface.half[k] - size));
                    let hi = [
                        lo[0] + size * rng.gen_range(0.2..1.0),
                        lo[1] + size * rng.gen_range(0.2..1.0),
                    ];
                    let Some(albedo) = surface.uniform_over(lo, hi) else {
                        edged += 1;
                        continue;
                    };
                    uniform += 1;
                    let corners = [(lo[0], lo[1]), (hi[0], lo[1]), (lo[0], hi[1]), (hi[0], hi[1])];
                    let random = (0..64).map(|_| (rng.gen_range(lo[0]..=hi[0]), rng.gen_range(lo[1]..=hi[1])));
                    for (s1, s2) in corners.into_iter().chain(random.collect::<Vec<_>>()) {
                        assert_eq!(
                            surface.albedo(s1, s2),
                            albedo,
                            "{}: box {lo:?}..{hi:?} at ({s1}, {s2})",
                            surface.name
                        );
                    }
                }
            }
        }
        assert!(
            uniform > 1000 && edged > 1000,
            "{uniform} uniform, {edged} with an edge"
        );
    }
}
