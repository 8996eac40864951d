//! The world builder: the target plate and the lines `x`, `y` every layout shares, then
//! one builder per [`Layout`] for the scene around it.
//!
//! The dimensions, periods and grays of a layout are [`Varied`] constants: a nominal value
//! that the seed moves by up to `variation * spread` of itself. The draws happen in the
//! order of the builders' calls, always the same, so a seed always gives the same world.

use super::{Albedo, ClutterSpec, Layout, LineFamily, Pattern, Polarity, Surface, TargetSpec, World, WorldSpec};
use crate::hash::splitmix64;
use avs_core::geometry::{so3, Pose, Vec3};
use rand::{Rng, SeedableRng};
use std::f64::consts::FRAC_PI_2;

/// Mixed into the seed of the variation's generator.
const VARIATION_SALT: u64 = 0x0005_eed0_fa11;
/// Gray of rays that hit nothing.
const SKY: Albedo = 0.5;
/// How far a backdrop (the wall the plate hangs on) is behind the plate, metres.
const BACKDROP_BEHIND_PLATE_M: f64 = 0.003;

/// A quantity that varies with the seed: `nominal (1 + variation spread U(-1, 1))`, in the
/// unit of `nominal`.
#[derive(Debug, Clone, Copy)]
struct Varied {
    nominal: f64,
    /// Largest relative change at `variation = 1`.
    spread: f64,
}

const fn varied(nominal: f64, spread: f64) -> Varied {
    Varied { nominal, spread }
}

/// Plate and ink grays of a dark target on a light plate (contrast varies too: printed
/// targets are never pure black and white).
const DARK_TARGET: (Varied, Varied) = (varied(0.9, 0.08), varied(0.08, 0.6));
/// Plate and ink grays of a light target on a dark plate.
const LIGHT_TARGET: (Varied, Varied) = (varied(0.1, 0.6), varied(0.92, 0.06));

/// The seeded draws of one world.
struct Draws {
    rng: rand_pcg::Pcg64,
    variation: f64,
}

impl Draws {
    /// `x (1 + variation spread U(-1, 1))`: one draw.
    fn jitter(&mut self, x: f64, spread: f64) -> f64 {
        x * (1.0 + self.variation * spread * self.rng.gen_range(-1.0..1.0))
    }

    /// A value of `v`: one draw.
    fn value(&mut self, v: Varied) -> f64 {
        self.jitter(v.nominal, v.spread)
    }

    /// `base` plus a clearance of `v`, varied as a whole: one draw.
    fn beyond(&mut self, base: f64, v: Varied) -> f64 {
        self.jitter(base + v.nominal, v.spread)
    }

    /// A gray of `v`: one draw.
    fn gray(&mut self, v: Varied) -> Albedo {
        gray(self.value(v))
    }
}

/// A gray level from an `f64` constant.
fn gray(x: f64) -> Albedo {
    x as Albedo
}

/// How far the plate reaches from the origin, metres: to either side (the layouts are
/// symmetric), down and up.
#[derive(Debug, Clone, Copy)]
struct Reach {
    side: f64,
    down: f64,
    up: f64,
}

/// A world under construction.
struct Builder {
    draws: Draws,
    reach: Reach,
    /// Distractor density `0..=1` (`0`: no clutter) and the scenario's seed.
    clutter: (f64, u64),
    surfaces: Vec<Surface>,
    families: Vec<LineFamily>,
}

impl Builder {
    /// Distractors of cell side `cell` metres; `salt` tells the surfaces' placements apart.
    fn clutter(&self, salt: u64, cell: f64) -> Option<ClutterSpec> {
        let (density, seed) = self.clutter;
        (density > 0.0).then_some(ClutterSpec {
            cell,
            density,
            seed: splitmix64(seed ^ salt),
        })
    }

    fn family(&mut self, name: &str, direction_in_world: Vec3) {
        self.families.push(LineFamily {
            name: name.into(),
            direction_in_world,
        });
    }
}

impl World {
    /// Build the world of a scenario.
    pub fn build(spec: &WorldSpec, target: TargetSpec, polarity: Polarity) -> World {
        // World from desired: the desired camera sits on the target's normal at
        // `(0, 0, -d)` looking along `+z`, then turns about its own axes.
        let world_from_desired = Pose::new(
            so3::exp(&spec.desired_rotation),
            Vec3::new(0.0, 0.0, -spec.desired_distance),
        );
        let mut draws = Draws {
            rng: rand_pcg::Pcg64::seed_from_u64(spec.seed ^ VARIATION_SALT),
            variation: spec.variation,
        };
        let (plate_gray, ink_gray) = match polarity {
            Polarity::Dark => DARK_TARGET,
            Polarity::Light => LIGHT_TARGET,
        };
        let (plate, ink) = (draws.gray(plate_gray), draws.gray(ink_gray));
        let plate_rect = target.plate();
        let ((cx, cy), (hx, hy)) = (plate_rect.center, plate_rect.half);
        let mut b = Builder {
            draws,
            reach: Reach {
                side: cx.abs() + hx,
                down: cy + hy,
                up: hy - cy,
            },
            clutter: (spec.clutter, spec.seed),
            surfaces: vec![Surface {
                name: "target",
                center: Vec3::new(cx, cy, 0.0),
                axes: [Vec3::x(), Vec3::y()],
                half: [hx, hy],
                pattern: Pattern::Target {
                    spec: target.clone(),
                    plate,
                    ink,
                },
                clutter: None,
            }],
            families: Vec::new(),
        };
        b.family("x", Vec3::x());
        b.family("y", Vec3::y());
        match spec.layout {
            Layout::Plate => {}
            Layout::Wall => wall::build(&mut b),
            Layout::Floor => floor::build(&mut b),
            Layout::Alcove => alcove::build(&mut b),
        }
        World {
            desired_from_world: world_from_desired.inverse(),
            target_points_in_world: [0, 1, 2, 3].map(|i| target.point(i)),
            target,
            surfaces: b.surfaces,
            families: b.families,
            sky: SKY,
        }
    }
}

/// Axis-aligned rectangle helper: `x`/`y`/`z` ranges, one of them degenerate (the plane).
fn rect(name: &'static str, lo: Vec3, hi: Vec3, pattern: Pattern, clutter: Option<ClutterSpec>) -> Surface {
    let center = (lo + hi) / 2.0;
    let ext = hi - lo;
    // The two non-degenerate axes, in x, y, z order.
    let dims: Vec<usize> = (0..3).filter(|&k| ext[k].abs() > 1e-12).collect();
    let axis = |k: usize| {
        let mut e = Vec3::zeros();
        e[k] = 1.0;
        e
    };
    let half = [ext[dims[0]].abs() / 2.0, ext[dims[1]].abs() / 2.0];
    Surface {
        name,
        center,
        axes: [axis(dims[0]), axis(dims[1])],
        half,
        pattern,
        clutter: clutter.map(|c| c.tabulate(half)),
    }
}

/// [`Layout::Wall`]: one large wall of stripes at a seeded angle, with blobs the size of
/// the target's features.
mod wall {
    use super::*;

    /// Half side of the wall, metres.
    const HALF_M: f64 = 2.5;
    /// Angle of the stripes' edges, radians (any angle at `variation = 1`).
    const STRIPE_ANGLE: Varied = varied(0.6, 1.0);
    /// Grays of the two bands.
    const GRAYS: (Varied, Varied) = (varied(0.62, 0.2), varied(0.42, 0.3));
    /// Stripe period, metres.
    const PERIOD: Varied = varied(0.09, 0.3);
    /// Distractor cell, metres.
    const CLUTTER_CELL_M: f64 = 0.07;

    pub(super) fn build(b: &mut Builder) {
        let angle = b.draws.value(STRIPE_ANGLE);
        let (a, g) = (b.draws.gray(GRAYS.0), b.draws.gray(GRAYS.1));
        let period = b.draws.value(PERIOD);
        let z = BACKDROP_BEHIND_PLATE_M;
        let surface = rect(
            "wall",
            Vec3::new(-HALF_M, -HALF_M, z),
            Vec3::new(HALF_M, HALF_M, z),
            Pattern::stripes(period, angle, a, g),
            b.clutter(8, CLUTTER_CELL_M),
        );
        b.surfaces.push(surface);
    }
}

/// [`Layout::Floor`]: a wall of vertical stripes (in-plane edges, families `x` and `y`)
/// standing on a floor tiled at an angle to it: both tile edge directions leave the
/// target's plane, two off-plane families (`floor-a`, `floor-b`) from one floor.
mod floor {
    use super::*;

    /// Gray of the wall.
    const WALL_GRAY: Varied = varied(0.6, 0.2);
    /// Gray of the wall's darker stripes relative to the wall.
    const WALL_STRIPE_SHADE: Albedo = 0.8;
    /// Half side of the wall, metres (it ends at the floor).
    const WALL_HALF_M: f64 = 3.0;
    /// Wall stripe period, metres.
    const WALL_PERIOD: Varied = varied(0.12, 0.2);
    /// Distractor cell on the wall, metres.
    const WALL_CLUTTER_CELL_M: f64 = 0.12;
    /// Gap between the plate's lower edge and the floor, metres.
    const FLOOR_CLEARANCE: Varied = varied(0.015, 0.1);
    /// Angle of the tiles to the wall, radians.
    const TILE_ANGLE: Varied = varied(30f64.to_radians(), 0.3);
    /// Where the floor's centre is along `z`, metres: in front of the wall (the part behind
    /// it is hidden by the wall).
    const FLOOR_CENTER_Z_M: f64 = -2.0;
    /// Half side of the floor, metres.
    const FLOOR_HALF_M: f64 = 4.0;
    /// Tile side, metres.
    const TILE: Varied = varied(0.1, 0.2);
    /// Grays of the two tile colours.
    const TILE_GRAYS: (Varied, Varied) = (varied(0.75, 0.1), varied(0.3, 0.2));

    pub(super) fn build(b: &mut Builder) {
        let wall = b.draws.gray(WALL_GRAY);
        let floor_y = b.draws.beyond(b.reach.down, FLOOR_CLEARANCE);
        let tiles = b.draws.value(TILE_ANGLE);
        let period = b.draws.value(WALL_PERIOD);
        let z = BACKDROP_BEHIND_PLATE_M;
        let surface = rect(
            "floor-wall",
            Vec3::new(-WALL_HALF_M, -WALL_HALF_M, z),
            Vec3::new(WALL_HALF_M, floor_y, z),
            Pattern::stripes(period, FRAC_PI_2, wall, wall * WALL_STRIPE_SHADE),
            b.clutter(8, WALL_CLUTTER_CELL_M),
        );
        b.surfaces.push(surface);
        let (e1, e2) = (
            Vec3::new(tiles.cos(), 0.0, tiles.sin()),
            Vec3::new(-tiles.sin(), 0.0, tiles.cos()),
        );
        let pattern = Pattern::checker(
            b.draws.value(TILE),
            b.draws.gray(TILE_GRAYS.0),
            b.draws.gray(TILE_GRAYS.1),
        );
        b.surfaces.push(Surface {
            name: "floor",
            center: Vec3::new(0.0, floor_y, FLOOR_CENTER_Z_M),
            axes: [e1, e2],
            half: [FLOOR_HALF_M, FLOOR_HALF_M],
            pattern,
            clutter: None,
        });
        b.family("floor-a", e1);
        b.family("floor-b", e2);
    }
}

/// [`Layout::Alcove`]: the plate hangs on the back wall of an alcove (tiled floor, striped
/// side walls, a sloped roof with diagonal battens) set in the front wall of a room. The
/// alcove adds the families `z` (its side walls and floor) and `roof-diagonal`.
mod alcove {
    use super::*;

    /// Gap between the plate and each side wall, metres.
    const SIDE_CLEARANCE: Varied = varied(0.045, 0.15);
    /// Gap between the plate's lower edge and the alcove's floor, metres.
    const FLOOR_CLEARANCE: Varied = varied(0.035, 0.15);
    /// Gap between the plate's upper edge and the roof's back edge, metres.
    const CEILING_CLEARANCE: Varied = varied(0.035, 0.15);
    /// Depth of the alcove (back wall to front wall), metres.
    const DEPTH: Varied = varied(0.25, 0.2);
    /// How much higher the roof's front edge is than its back edge, metres.
    const ROOF_RISE: Varied = varied(0.06, 0.3);
    /// Gray of the back wall.
    const BACK_GRAY: Varied = varied(0.6, 0.2);
    /// Gray of the back wall's darker stripes relative to the wall.
    const BACK_STRIPE_SHADE: Albedo = 0.82;
    /// Back wall stripe period, metres.
    const BACK_PERIOD: Varied = varied(0.16, 0.2);
    /// Distractor cell on the back wall, metres.
    const BACK_CLUTTER_CELL_M: f64 = 0.07;
    /// Floor tile side, metres.
    const TILE: Varied = varied(0.075, 0.2);
    /// Grays of the two tile colours.
    const TILE_GRAYS: (Varied, Varied) = (varied(0.75, 0.1), varied(0.3, 0.2));
    /// Stripe periods of the left and right walls (edges along `z`), metres; spread
    /// [`SIDE_PERIOD_SPREAD`].
    const SIDE_PERIODS_M: (f64, f64) = (0.06, 0.08);
    /// See [`SIDE_PERIODS_M`].
    const SIDE_PERIOD_SPREAD: f64 = 0.2;
    /// Grays of the side walls' two bands.
    const SIDE_GRAYS: (Varied, Varied) = (varied(0.7, 0.1), varied(0.4, 0.2));
    /// Angle of the roof's battens to `x`, radians.
    const ROOF_DIAGONAL: Varied = varied(std::f64::consts::FRAC_PI_4, 0.25);
    /// Roof stripe period, metres.
    const ROOF_PERIOD: Varied = varied(0.07, 0.2);
    /// Grays of the roof's two bands.
    const ROOF_GRAYS: (Varied, Varied) = (varied(0.8, 0.1), varied(0.35, 0.2));

    /// Half width of the room, metres.
    const ROOM_HALF_WIDTH_M: f64 = 3.0;
    /// Heights `y` of the room's ceiling and floor, metres.
    const ROOM_Y_M: (f64, f64) = (-2.0, 1.2);
    /// Where the room's back wall is along `z`, metres.
    const ROOM_BACK_Z_M: f64 = -5.0;
    /// Stripe periods of the front wall's vertical and horizontal panels, metres.
    const PANEL_PERIODS: (Varied, Varied) = (varied(0.12, 0.2), varied(0.1, 0.2));
    /// Grays of the panels' two bands.
    const PANEL_GRAYS: (f64, f64) = (0.55, 0.68);
    /// Distractor cell on the front wall, metres.
    const FRONT_CLUTTER_CELL_M: f64 = 0.1;
    /// Room floor tile side, metres, and the tiles' grays.
    const ROOM_TILES: (f64, f64, f64) = (0.3, 0.7, 0.35);
    /// Grays of the room's ceiling, side walls and back wall.
    const ROOM_GRAYS: (f64, f64, f64) = (0.85, 0.5, 0.45);
    /// Distractor cell on the room's walls, metres.
    const ROOM_CLUTTER_CELL_M: f64 = 0.25;

    /// The alcove's opening in the front wall, metres: its half width, the heights `y` of
    /// its floor and of the roof's front edge, and the front wall's plane `z`.
    struct Opening {
        half_width: f64,
        floor: f64,
        top: f64,
        front: f64,
    }

    pub(super) fn build(b: &mut Builder) {
        let opening = niche(b);
        room(b, &opening);
    }

    /// The alcove itself: back wall, floor, side walls and roof.
    fn niche(b: &mut Builder) -> Opening {
        let w = b.draws.beyond(b.reach.side, SIDE_CLEARANCE);
        let floor = b.draws.beyond(b.reach.down, FLOOR_CLEARANCE);
        let ceil = b.draws.beyond(b.reach.up, CEILING_CLEARANCE);
        let depth = b.draws.value(DEPTH);
        let rise = b.draws.value(ROOF_RISE);
        let back = BACKDROP_BEHIND_PLATE_M;
        let front = -depth;
        let top_front = -(ceil + rise);
        let wall_gray = b.draws.gray(BACK_GRAY);
        let period = b.draws.value(BACK_PERIOD);
        let surface = rect(
            "alcove-back",
            Vec3::new(-w, -ceil, back),
            Vec3::new(w, floor, back),
            Pattern::stripes(period, FRAC_PI_2, wall_gray, wall_gray * BACK_STRIPE_SHADE),
            b.clutter(1, BACK_CLUTTER_CELL_M),
        );
        b.surfaces.push(surface);
        let tiles = Pattern::checker(
            b.draws.value(TILE),
            b.draws.gray(TILE_GRAYS.0),
            b.draws.gray(TILE_GRAYS.1),
        );
        b.surfaces.push(rect(
            "alcove-floor",
            Vec3::new(-w, floor, front),
            Vec3::new(w, floor, back),
            tiles,
            None,
        ));
        for (name, x, period) in [
            ("alcove-left", -w, SIDE_PERIODS_M.0),
            ("alcove-right", w, SIDE_PERIODS_M.1),
        ] {
            // Local axes are (y, z): edges along z.
            let stripes = Pattern::stripes(
                b.draws.jitter(period, SIDE_PERIOD_SPREAD),
                FRAC_PI_2,
                b.draws.gray(SIDE_GRAYS.0),
                b.draws.gray(SIDE_GRAYS.1),
            );
            b.surfaces.push(rect(
                name,
                Vec3::new(x, top_front, front),
                Vec3::new(x, floor, back),
                stripes,
                None,
            ));
        }
        // Sloped roof from (y = -ceil, z = back) down to (y = -ceil - rise, z = front).
        let slope = Vec3::new(0.0, -rise, front - back);
        let len = slope.norm();
        let e2 = slope / len;
        let diag_angle = b.draws.value(ROOF_DIAGONAL);
        let battens = Pattern::stripes(
            b.draws.value(ROOF_PERIOD),
            diag_angle,
            b.draws.gray(ROOF_GRAYS.0),
            b.draws.gray(ROOF_GRAYS.1),
        );
        b.surfaces.push(Surface {
            name: "alcove-roof",
            center: Vec3::new(0.0, -ceil - rise / 2.0, (front + back) / 2.0),
            axes: [Vec3::x(), e2],
            half: [w, len / 2.0],
            pattern: battens,
            clutter: None,
        });
        b.family("z", Vec3::z());
        b.family(
            "roof-diagonal",
            (Vec3::x() * diag_angle.cos() + e2 * diag_angle.sin()).normalize(),
        );
        Opening {
            half_width: w,
            floor,
            top: top_front,
            front,
        }
    }

    /// The front wall around the opening (panels of stripes), and the room in front of it.
    fn room(b: &mut Builder, opening: &Opening) {
        let Opening {
            half_width: w,
            floor,
            top: top_front,
            front,
        } = *opening;
        let (rx, ry, rz0, rz1) = (ROOM_HALF_WIDTH_M, ROOM_Y_M, ROOM_BACK_Z_M, front);
        let mut panel = |period: Varied, edge_angle: f64| {
            Pattern::stripes(
                b.draws.value(period),
                edge_angle,
                gray(PANEL_GRAYS.0),
                gray(PANEL_GRAYS.1),
            )
        };
        let vertical = panel(PANEL_PERIODS.0, FRAC_PI_2);
        let horizontal = panel(PANEL_PERIODS.1, 0.0);
        let cell = FRONT_CLUTTER_CELL_M;
        let front_wall = [
            (
                "front-top",
                Vec3::new(-rx, ry.0, front),
                Vec3::new(rx, top_front, front),
                horizontal.clone(),
                b.clutter(2, cell),
            ),
            (
                "front-bottom",
                Vec3::new(-rx, floor, front),
                Vec3::new(rx, ry.1, front),
                horizontal,
                b.clutter(3, cell),
            ),
            (
                "front-left",
                Vec3::new(-rx, top_front, front),
                Vec3::new(-w, floor, front),
                vertical.clone(),
                b.clutter(4, cell),
            ),
            (
                "front-right",
                Vec3::new(w, top_front, front),
                Vec3::new(rx, floor, front),
                vertical,
                b.clutter(5, cell),
            ),
        ];
        for (name, lo, hi, pattern, clutter) in front_wall {
            b.surfaces.push(rect(name, lo, hi, pattern, clutter));
        }
        let (tile, tile_a, tile_b) = ROOM_TILES;
        let (ceiling_gray, side_gray, back_gray) = ROOM_GRAYS;
        b.surfaces.push(rect(
            "room-floor",
            Vec3::new(-rx, ry.1, rz0),
            Vec3::new(rx, ry.1, rz1),
            Pattern::checker(tile, gray(tile_a), gray(tile_b)),
            None,
        ));
        b.surfaces.push(rect(
            "room-ceiling",
            Vec3::new(-rx, ry.0, rz0),
            Vec3::new(rx, ry.0, rz1),
            Pattern::Uniform(gray(ceiling_gray)),
            None,
        ));
        for (name, x) in [("room-left", -rx), ("room-right", rx)] {
            let clutter = b.clutter(6, ROOM_CLUTTER_CELL_M);
            b.surfaces.push(rect(
                name,
                Vec3::new(x, ry.0, rz0),
                Vec3::new(x, ry.1, rz1),
                Pattern::Uniform(gray(side_gray)),
                clutter,
            ));
        }
        let clutter = b.clutter(7, ROOM_CLUTTER_CELL_M);
        b.surfaces.push(rect(
            "room-back",
            Vec3::new(-rx, ry.0, rz0),
            Vec3::new(rx, ry.1, rz0),
            Pattern::Uniform(gray(back_gray)),
            clutter,
        ));
    }
}
