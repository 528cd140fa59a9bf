//! The terrain's colliders around the body: the ground heightfield window (rebuilt under the
//! body when it nears the window's edge) and the boulders' tile copies within reach.

use super::*;

/// Heightfield cell for planar terrains (exact at any size), m.
const PLANE_CELL_M: f64 = 1.0;
/// Half-size of the planar heightfield, m.
const PLANE_HALF_M: f64 = 30.0;
/// Heightfield cell for rocks, rubble and the step, m.
const ROUGH_CELL_M: f64 = 0.02;
/// Extent of the rough heightfield, m: x ∈ [x0, x1], y ∈ [−half_y, half_y].
const ROUGH_X0_M: f64 = -3.0;
const ROUGH_X1_M: f64 = 9.0;
const ROUGH_HALF_Y_M: f64 = 3.0;
/// Boulder colliders are kept for the tile copies within this distance of the body, m.
const BOULDER_REACH_M: f64 = 1.0;
/// How close the body may come to the ground window's edge before it moves, m.
const GROUND_MARGIN_M: f64 = 1.5;

impl DynamicPlant {
    /// The ground heightfield is a finite window (see the module doc); a long walk would leave
    /// it. When the body comes within [`GROUND_MARGIN_M`] of the window's edge, the window is
    /// rebuilt centred on the body, shifted by whole cells so its samples are the same points of
    /// the same height function: the surface under the robot does not change, only its extent.
    /// Contacts restart on the new collider (one step without warm-started impulses).
    pub(super) fn follow_with_ground(&mut self) {
        let (x0, x1, half_y, cell) = ground_window(&self.terrain);
        let p = self.state.body_position_m;
        let (ox, oy) = self.ground_offset_m;
        let near_x = p.x < x0 + ox + GROUND_MARGIN_M || p.x > x1 + ox - GROUND_MARGIN_M;
        let near_y = (p.y - oy).abs() > half_y - GROUND_MARGIN_M;
        if !(near_x || near_y) || !p.x.is_finite() || !p.y.is_finite() {
            return;
        }
        // The body where it stood in the start-up window (x = y = 0), relative to the new one.
        let new_off = ((p.x / cell).round() * cell, (p.y / cell).round() * cell);
        let friction = self
            .world
            .colliders
            .get(self.ground)
            .map_or(0.0, |c| c.friction());
        let groups = self
            .world
            .colliders
            .get(self.ground)
            .map(|c| c.collision_groups());
        self.world.remove_collider(self.ground);
        let mut builder = ground_collider(&self.terrain, new_off).friction(friction);
        if let Some(g) = groups {
            builder = builder.collision_groups(g);
        }
        self.ground = self.world.colliders.insert_with_parent(
            builder,
            self.ground_body,
            &mut self.world.bodies,
        );
        self.ground_offset_m = new_off;
    }

    /// `boulders:` keeps the boulders' colliders of the tile copies within [`BOULDER_REACH_M`]
    /// of the body in the world (the field repeats, see `src/sim/boulders.rs`): a copy that
    /// comes within reach is added, one out of reach removed; the others keep their colliders
    /// (and their contacts' warm start).
    pub(super) fn follow_with_boulders(&mut self) {
        let Some(b) = self.terrain.boulders() else {
            return;
        };
        let (p, _) = self.body_pose();
        if !p.x.is_finite() || !p.y.is_finite() {
            return;
        }
        let r = BOULDER_REACH_M;
        let range = Boulders::tile_range(p.x - r, p.x + r, p.y - r, p.y + r);
        if range == self.boulder_range {
            return;
        }
        self.boulder_range = range;
        let want: Vec<(i32, i32)> = Boulders::tiles_in(range).collect();
        let friction = self
            .world
            .colliders
            .get(self.ground)
            .map_or(0.0, |c| c.friction());
        let groups = InteractionGroups::new(
            GROUND_GROUP | BOULDER_GROUP,
            ROBOT_GROUP,
            InteractionTestMode::And,
        );
        let (keep, gone): (Vec<_>, Vec<_>) = std::mem::take(&mut self.boulder_tiles)
            .into_iter()
            .partition(|(t, _)| want.contains(t));
        for (_, handles) in gone {
            for h in handles {
                self.world.remove_collider(h);
            }
        }
        self.boulder_tiles = keep;
        for tile in want {
            if self.boulder_tiles.iter().any(|(t, _)| *t == tile) {
                continue;
            }
            let shift = Boulders::tile_shift(tile);
            let mut handles = Vec::with_capacity(b.items().len());
            for bd in b.items() {
                let builder = match &bd.shape {
                    crate::sim::boulders::BoulderShape::Box(c) => ColliderBuilder::cuboid(
                        c.half_extents.x,
                        c.half_extents.y,
                        c.half_extents.z,
                    ),
                    crate::sim::boulders::BoulderShape::Ball(ball) => {
                        ColliderBuilder::ball(ball.radius)
                    }
                };
                handles.push(
                    self.world.colliders.insert_with_parent(
                        builder
                            .position(bd.pose_at(shift))
                            .friction(friction)
                            .collision_groups(groups),
                        self.ground_body,
                        &mut self.world.bodies,
                    ),
                );
            }
            self.boulder_tiles.push((tile, handles));
        }
    }
}

/// The ground window of a terrain at start-up: x ∈ [x0, x1], y ∈ [−half_y, half_y], and its cell, m.
pub(super) fn ground_window(terrain: &Terrain) -> (f64, f64, f64, f64) {
    if terrain.is_planar() {
        (-PLANE_HALF_M, PLANE_HALF_M, PLANE_HALF_M, PLANE_CELL_M)
    } else {
        (ROUGH_X0_M, ROUGH_X1_M, ROUGH_HALF_Y_M, ROUGH_CELL_M)
    }
}

/// The ground collider for a terrain: a heightfield of [`Terrain::height_m`] (see the module doc
/// for the grids) over the start-up window shifted by `offset_m` (whole cells), rotated so the
/// heightfield's up axis (+y) is world +z.
pub(super) fn ground_collider(terrain: &Terrain, offset_m: (f64, f64)) -> ColliderBuilder {
    let (x0, x1, half_y, cell) = ground_window(terrain);
    let ncols = ((x1 - x0) / cell).round() as usize + 1;
    let nrows = (2.0 * half_y / cell).round() as usize + 1;
    let (sx, sy) = ((ncols - 1) as f64 * cell, (nrows - 1) as f64 * cell);
    let (cx, cy) = (x0 + sx / 2.0 + offset_m.0, offset_m.1);
    // Local (x, y_up, z) → world (x, −z, y) under a +90° rotation about x, so row i (local
    // z = −sy/2 + i·cell) is world y = cy + sy/2 − i·cell; column j is world x = cx − sx/2 + j·cell.
    let mut data = Vec::with_capacity(nrows * ncols);
    for j in 0..ncols {
        let x = cx - sx / 2.0 + j as f64 * cell;
        for i in 0..nrows {
            let y = cy + sy / 2.0 - i as f64 * cell;
            data.push(terrain.ground_height_m(x, y));
        }
    }
    let heights = Array2::new(nrows, ncols, data);
    ColliderBuilder::heightfield(heights, Vector::new(sx, 1.0, sy)).position(Pose::from_parts(
        Vector::new(cx, cy, 0.0),
        Rotation::from_axis_angle(Vector::X, std::f64::consts::FRAC_PI_2),
    ))
}
