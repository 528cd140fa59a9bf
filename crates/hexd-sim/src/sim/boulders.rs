//! Boulders: the sharp rocks of the `boulders:SEED` terrain, as parry shapes (tilted boxes and
//! partly buried balls) on flat ground, and the geometric queries the plant's contacts use.
//! Pure, deterministic.
//!
//! # The terrain
//! - **Boxes**: sides 4–15 cm, a random yaw, then tilted by up to 30° about a random horizontal
//!   axis, and sunk so that their highest corner is at a random height up to
//!   `sim.rock_height_m`. An untilted box has vertical faces; a tilted one has a face leaning
//!   over its foot (an overhang up to 30° past vertical) and edges and corners on top.
//! - **Balls**: radius 3–10 cm, the centre at or below the ground so the cap above it is at most
//!   `sim.rock_height_m` (and at most the radius). Where a cap meets the ground its flank is
//!   steep: at an angle acos((r − h)/r) for a cap of height h, vertical when the centre is at
//!   ground level.
//! - Placement as `rocks:` (`src/sim/terrain.rs`): one boulder near each leg's standing toe
//!   print and one ~one leg length ahead of it (where the toes land when the robot stands up from
//!   sitting), 120 more over x ∈ [−1, 6] m, y ∈ [−1, 1] m; half boxes, half balls. All drawn
//!   once from the terrain's ChaCha8 stream, so a seed gives the same boulders bit for bit.
//! - Every boulder's bounding box lies [`TILE_INSET_M`] inside the rocks' tile
//!   x ∈ [−1.1, 6.1) m, y ∈ [−1.1, 1.1) m, which repeats over the plane as the rocks' does; a
//!   query near one copy's seam never misses a boulder of the next copy.
//!
//! # Queries
//! All in world coordinates; each folds its point (or box) into the tile and looks the boulders
//! up in a spatial hash (0.1 m cells, a boulder registered in every cell its bounding box
//! overlaps):
//! - [`Boulders::top`]: the highest boulder surface straight above the ground at (x, y) and its
//!   normal (a parry ray cast down through each boulder of the cell): the terrain's height seen
//!   from above, for code that needs a height (the quasi-static plant, placing the robot).
//! - [`Boulders::contains`]: a point in the ground solid (below the ground plane or inside a
//!   boulder, parry's `contains_point`).
//! - [`Boulders::nearest_surface`]: the nearest point of the solid's surface (the ground plane
//!   where no boulder covers it, the boulders' surfaces above the ground, parry's
//!   `project_point`) and the outward normal there.
//! - [`Boulders::capsule_contacts`]: the penetrating contacts of a capsule (a leg's shaft)
//!   with the boulders near it (an AABB prefilter, then parry's `query::contact`).

use nalgebra::{UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rapier3d_f64::math::{Pose, Rotation, Vector};
use rapier3d_f64::parry::query::{self, Ray};
use rapier3d_f64::parry::shape::{Ball, Capsule, Cuboid, Shape};

use super::terrain::{TILE_X_M, TILE_X0_M, TILE_Y_M, TILE_Y0_M};

/// Radius of a leg's shaft (the capsule from the hip to [`SHAFT_TOE_GAP_M`] short of the toe)
/// for its contacts with boulders, m. The robot config has no leg radius; RHex-class legs are
/// 1–2 cm thick.
pub const LEG_RADIUS_M: f64 = 0.01;
/// The shaft ends this far short of the toe, m: the last 2 cm of the leg are the toe's (its
/// anchor or ball handles contact there); a shaft reaching the toe would touch a surface the toe
/// stands on whenever the leg leans more than 60° from the surface's normal.
pub const SHAFT_TOE_GAP_M: f64 = 0.02;
/// Every boulder's bounding box lies this far inside the tile, m (≥ the point queries' search
/// margin, so a query near a seam needs only its own tile copy).
pub const TILE_INSET_M: f64 = 0.035;
/// Search margin of [`Boulders::nearest_surface`] around its point, m.
const NEAREST_MARGIN_M: f64 = 0.03;
/// Largest tilt of a box, rad.
const MAX_TILT_RAD: f64 = 30.0 * std::f64::consts::PI / 180.0;
/// Spatial hash over the tile.
const CELL_M: f64 = 0.1;
const GRID_NX: usize = 72; // x ∈ [−1.1, 6.1)
const GRID_NY: usize = 22; // y ∈ [−1.1, 1.1)
/// Rays for [`Boulders::top`] start this high, m (above any boulder: rock heights are ≤ 0.15 m).
const RAY_TOP_M: f64 = 1.0;
/// At most this many distinct boulders per query (far more than a 0.2 m box can meet).
const MAX_CANDIDATES: usize = 64;

fn gv(x: &Vector3<f64>) -> Vector {
    Vector::new(x.x, x.y, x.z)
}

fn nv(x: Vector) -> Vector3<f64> {
    Vector3::new(x.x, x.y, x.z)
}

/// A boulder's shape.
#[derive(Debug, Clone, Copy)]
pub enum BoulderShape {
    Box(Cuboid),
    Ball(Ball),
}

/// One boulder: a shape at a pose in the tile, and its bounding box there.
#[derive(Debug, Clone, Copy)]
pub struct Boulder {
    pub shape: BoulderShape,
    pub pose: Pose,
    mins: Vector,
    maxs: Vector,
}

impl Boulder {
    /// A box of half extents `half_m` centred at `centre_m`, rotated by `rotation` (world).
    pub fn cuboid(
        centre_m: Vector3<f64>,
        half_m: Vector3<f64>,
        rotation: UnitQuaternion<f64>,
    ) -> Boulder {
        let q = rotation.quaternion();
        let pose = Pose::from_parts(gv(&centre_m), Rotation::from_xyzw(q.i, q.j, q.k, q.w));
        Boulder::with(BoulderShape::Box(Cuboid::new(gv(&half_m))), pose)
    }

    /// A ball of `radius_m` centred at `centre_m`.
    pub fn ball(centre_m: Vector3<f64>, radius_m: f64) -> Boulder {
        Boulder::with(
            BoulderShape::Ball(Ball::new(radius_m)),
            Pose::from_translation(gv(&centre_m)),
        )
    }

    fn with(shape: BoulderShape, pose: Pose) -> Boulder {
        let mut b = Boulder {
            shape,
            pose,
            mins: Vector::ZERO,
            maxs: Vector::ZERO,
        };
        let aabb = b.shape().compute_aabb(&pose);
        (b.mins, b.maxs) = (aabb.mins, aabb.maxs);
        b
    }

    /// The parry shape.
    pub fn shape(&self) -> &dyn Shape {
        match &self.shape {
            BoulderShape::Box(c) => c,
            BoulderShape::Ball(b) => b,
        }
    }

    /// The pose shifted by whole tiles (`shift_m`, x and y).
    pub fn pose_at(&self, shift_m: (f64, f64)) -> Pose {
        let mut p = self.pose;
        p.translation += Vector::new(shift_m.0, shift_m.1, 0.0);
        p
    }

    /// Highest point, m.
    pub fn top_m(&self) -> f64 {
        self.maxs.z
    }

    /// Outward unit normal at surface point `q`, the projection of `p` (`inside`: p was inside).
    fn normal_at(&self, pose: &Pose, p: Vector, q: Vector, inside: bool) -> Vector {
        match &self.shape {
            BoulderShape::Ball(_) => (q - pose.translation).normalize_or(Vector::Z),
            BoulderShape::Box(c) => {
                let d = p - q;
                if !inside && d.length() > 1e-9 {
                    return d / d.length();
                }
                // On a face: the axis where the projection lies on the box's boundary.
                let ql = pose.inverse_transform_point(q);
                let h = c.half_extents;
                let r = [ql.x.abs() / h.x, ql.y.abs() / h.y, ql.z.abs() / h.z];
                let i = if r[0] >= r[1] && r[0] >= r[2] {
                    0
                } else if r[1] >= r[2] {
                    1
                } else {
                    2
                };
                let mut nl = Vector::ZERO;
                nl[i] = if ql[i] >= 0.0 { 1.0 } else { -1.0 };
                pose.rotation * nl
            }
        }
    }
}

/// A shaft's penetrating contact with one boulder.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CapsuleContact {
    /// Which boulder (its tile copy and index), to follow a contact from step to step.
    pub key: (i32, i32, u16),
    /// Midway between the deepest points of the shaft and the boulder, world, m.
    pub point_m: Vector3<f64>,
    /// The boulder's outward normal (pushes the shaft out), world.
    pub normal: Vector3<f64>,
    /// Penetration depth, m (> 0).
    pub depth_m: f64,
}

/// The boulders of a terrain, with their spatial hash.
#[derive(Debug, Clone)]
pub struct Boulders {
    items: Vec<Boulder>,
    /// Each boulder's bounding sphere (centre, radius), tile frame.
    spheres: Vec<(Vector, f64)>,
    max_top_m: f64,
    cell_start: Vec<u32>,
    cell_items: Vec<u16>,
}

/// Small de-duplicated list of boulder indices.
struct Candidates {
    n: usize,
    ids: [u16; MAX_CANDIDATES],
}

impl Candidates {
    fn new() -> Candidates {
        Candidates {
            n: 0,
            ids: [0; MAX_CANDIDATES],
        }
    }

    fn push(&mut self, id: u16) {
        if self.n < MAX_CANDIDATES && !self.ids[..self.n].contains(&id) {
            self.ids[self.n] = id;
            self.n += 1;
        }
    }

    fn as_slice(&self) -> &[u16] {
        &self.ids[..self.n]
    }
}

/// `x` folded into the tile, and the shift back (whole tiles), along one axis.
fn fold(x: f64, x0: f64, size: f64) -> (f64, f64) {
    let l = x0 + (x - x0).rem_euclid(size);
    (l, x - l)
}

fn cell_range(lo: f64, hi: f64, x0: f64, n: usize) -> Option<(usize, usize)> {
    let a = ((lo - x0) / CELL_M).floor();
    let b = ((hi - x0) / CELL_M).floor();
    if b < 0.0 || a >= n as f64 {
        return None;
    }
    Some((a.max(0.0) as usize, b.min((n - 1) as f64) as usize))
}

impl Boulders {
    /// `boulders:` with this stream and rock height (see the module doc).
    pub fn random(rng: &mut ChaCha8Rng, max_h: f64) -> Boulders {
        let mut items = Vec::new();
        for &(x, y) in super::terrain::TOE_PRINTS.iter() {
            for ahead in [0.0, 0.16] {
                let (bx, by) = (
                    x + ahead + rng.random_range(-0.03..=0.03),
                    y + rng.random_range(-0.03..=0.03),
                );
                let h = max_h * rng.random_range(0.15..=1.0);
                items.push(random_boulder(rng, bx, by, h));
            }
        }
        for _ in 0..120 {
            let (bx, by) = (rng.random_range(-1.0..=6.0), rng.random_range(-1.0..=1.0));
            let h = max_h * rng.random_range(0.1..=1.0);
            items.push(random_boulder(rng, bx, by, h));
        }
        Boulders::new(items)
    }

    /// These boulders (tile coordinates), each moved inside the tile where it reaches past it.
    pub fn new(items: Vec<Boulder>) -> Boulders {
        let items: Vec<Boulder> = items
            .into_iter()
            .map(|b| {
                let (lo_x, hi_x) = (
                    TILE_X0_M + TILE_INSET_M,
                    TILE_X0_M + TILE_X_M - TILE_INSET_M,
                );
                let (lo_y, hi_y) = (
                    TILE_Y0_M + TILE_INSET_M,
                    TILE_Y0_M + TILE_Y_M - TILE_INSET_M,
                );
                let dx = (lo_x - b.mins.x).max(0.0) - (b.maxs.x - hi_x).max(0.0);
                let dy = (lo_y - b.mins.y).max(0.0) - (b.maxs.y - hi_y).max(0.0);
                if dx == 0.0 && dy == 0.0 {
                    b
                } else {
                    Boulder::with(b.shape, b.pose_at((dx, dy)))
                }
            })
            .collect();
        let mut lists: Vec<Vec<u16>> = vec![Vec::new(); GRID_NX * GRID_NY];
        for (i, b) in items.iter().enumerate() {
            let (Some((ix0, ix1)), Some((iy0, iy1))) = (
                cell_range(b.mins.x, b.maxs.x, TILE_X0_M, GRID_NX),
                cell_range(b.mins.y, b.maxs.y, TILE_Y0_M, GRID_NY),
            ) else {
                continue;
            };
            for ix in ix0..=ix1 {
                for iy in iy0..=iy1 {
                    lists[iy * GRID_NX + ix].push(i as u16);
                }
            }
        }
        let mut cell_start = Vec::with_capacity(lists.len() + 1);
        let mut cell_items = Vec::new();
        for l in &lists {
            cell_start.push(cell_items.len() as u32);
            cell_items.extend_from_slice(l);
        }
        cell_start.push(cell_items.len() as u32);
        let spheres = items
            .iter()
            .map(|b| match &b.shape {
                BoulderShape::Box(c) => (b.pose.translation, c.half_extents.length()),
                BoulderShape::Ball(ball) => (b.pose.translation, ball.radius),
            })
            .collect();
        let max_top_m = items.iter().fold(0.0f64, |m, b| m.max(b.maxs.z));
        Boulders {
            items,
            spheres,
            max_top_m,
            cell_start,
            cell_items,
        }
    }

    /// The boulders, tile coordinates.
    pub fn items(&self) -> &[Boulder] {
        &self.items
    }

    /// The range of tile copies (i0..=i1, j0..=j1) whose area meets the world rectangle
    /// [x0, x1] × [y0, y1].
    pub fn tile_range(x0: f64, x1: f64, y0: f64, y1: f64) -> [i32; 4] {
        [
            ((x0 - TILE_X0_M) / TILE_X_M).floor() as i32,
            ((x1 - TILE_X0_M) / TILE_X_M).floor() as i32,
            ((y0 - TILE_Y0_M) / TILE_Y_M).floor() as i32,
            ((y1 - TILE_Y0_M) / TILE_Y_M).floor() as i32,
        ]
    }

    /// The tile copies (i, j) of a [`Boulders::tile_range`].
    pub fn tiles_in(range: [i32; 4]) -> impl Iterator<Item = (i32, i32)> {
        (range[0]..=range[1]).flat_map(move |i| (range[2]..=range[3]).map(move |j| (i, j)))
    }

    /// World shift of tile copy (i, j), m.
    pub fn tile_shift(tile: (i32, i32)) -> (f64, f64) {
        (tile.0 as f64 * TILE_X_M, tile.1 as f64 * TILE_Y_M)
    }

    /// Boulders whose bounding box meets the tile-frame rectangle [x0, x1] × [y0, y1].
    fn gather(&self, x0: f64, x1: f64, y0: f64, y1: f64, out: &mut Candidates) {
        let (Some((ix0, ix1)), Some((iy0, iy1))) = (
            cell_range(x0, x1, TILE_X0_M, GRID_NX),
            cell_range(y0, y1, TILE_Y0_M, GRID_NY),
        ) else {
            return;
        };
        for iy in iy0..=iy1 {
            for ix in ix0..=ix1 {
                let c = iy * GRID_NX + ix;
                let (a, b) = (self.cell_start[c] as usize, self.cell_start[c + 1] as usize);
                for &i in &self.cell_items[a..b] {
                    let bb = &self.items[i as usize];
                    if bb.mins.x <= x1 && bb.maxs.x >= x0 && bb.mins.y <= y1 && bb.maxs.y >= y0 {
                        out.push(i);
                    }
                }
            }
        }
    }

    /// The point folded into the tile, the shift back, and the boulders within `margin_m`.
    fn near_point(&self, p: &Vector3<f64>, margin_m: f64) -> (Vector, (f64, f64), Candidates) {
        let (x, sx) = fold(p.x, TILE_X0_M, TILE_X_M);
        let (y, sy) = fold(p.y, TILE_Y0_M, TILE_Y_M);
        let mut c = Candidates::new();
        self.gather(
            x - margin_m,
            x + margin_m,
            y - margin_m,
            y + margin_m,
            &mut c,
        );
        (Vector::new(x, y, p.z), (sx, sy), c)
    }

    /// The highest boulder surface above the ground at (x, y) seen from above (a ray cast down
    /// through each boulder there), its height and outward normal; `None` where only the ground
    /// is.
    pub fn top(&self, x_m: f64, y_m: f64) -> Option<(f64, Vector3<f64>)> {
        let (p, _, cands) = self.near_point(&Vector3::new(x_m, y_m, RAY_TOP_M), 0.0);
        let ray = Ray::new(p, -Vector::Z);
        let mut best: Option<(f64, Vector)> = None;
        for &i in cands.as_slice() {
            let b = &self.items[i as usize];
            if b.maxs.z <= 0.0 {
                continue;
            }
            if let Some(hit) =
                b.shape()
                    .cast_ray_and_get_normal(&b.pose, &ray, 2.0 * RAY_TOP_M, true)
            {
                let z = RAY_TOP_M - hit.time_of_impact;
                if z > 0.0 && best.is_none_or(|(bz, _)| z > bz) {
                    best = Some((z, hit.normal));
                }
            }
        }
        best.map(|(z, n)| (z, nv(n)))
    }

    /// `p` is in the ground solid: on or below the ground plane, or inside a boulder.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        if p.z <= 0.0 {
            return true;
        }
        if p.z > self.max_top_m {
            return false;
        }
        let (pl, _, cands) = self.near_point(p, 0.0);
        cands.as_slice().iter().any(|&i| {
            let b = &self.items[i as usize];
            b.shape().contains_point(&b.pose, pl)
        })
    }

    /// The nearest point of the ground solid's surface to `p` (the ground plane where no boulder
    /// covers it, or a boulder's surface above the ground) and the outward normal there, world.
    /// Where no such point lies within the search margin (a point deep inside overlapping
    /// boulders), the top surface straight above or below `p`.
    pub fn nearest_surface(&self, p: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let (pl, (sx, sy), cands) = self.near_point(p, NEAREST_MARGIN_M);
        let ids = cands.as_slice();
        let inside_other = |q: Vector, skip: Option<u16>| {
            ids.iter().any(|&j| {
                let b = &self.items[j as usize];
                Some(j) != skip && {
                    let pr = b.shape().project_point(&b.pose, q, true);
                    pr.is_inside && (pr.point - q).length() > 1e-9
                }
            })
        };
        let mut best: Option<(f64, Vector, Vector)> = None;
        let mut offer = |d: f64, q: Vector, n: Vector| {
            if best.is_none_or(|(bd, _, _)| d < bd) {
                best = Some((d, q, n));
            }
        };
        let g = Vector::new(pl.x, pl.y, 0.0);
        if !inside_other(g, None) {
            offer(pl.z.abs(), g, Vector::Z);
        }
        for &i in ids {
            let b = &self.items[i as usize];
            let pr = b.shape().project_point(&b.pose, pl, false);
            if pr.point.z < -1e-9 || inside_other(pr.point, Some(i)) {
                continue;
            }
            let n = b.normal_at(&b.pose, pl, pr.point, pr.is_inside);
            offer((pr.point - pl).length(), pr.point, n);
        }
        let (q, n) = match best {
            Some((_, q, n)) => (nv(q), nv(n)),
            None => match self.top(p.x, p.y) {
                Some((h, n)) => return (Vector3::new(p.x, p.y, h), n),
                None => return (Vector3::new(p.x, p.y, 0.0), Vector3::z()),
            },
        };
        (q + Vector3::new(sx, sy, 0.0), n)
    }

    /// Penetrating contacts of the capsule `a`–`b` (world, radius `radius_m`) with the
    /// boulders, handed to `f` (each boulder at most once).
    pub fn capsule_contacts(
        &self,
        a: &Vector3<f64>,
        b: &Vector3<f64>,
        radius_m: f64,
        mut f: impl FnMut(CapsuleContact),
    ) {
        let lo = a.inf(b).add_scalar(-radius_m);
        let hi = a.sup(b).add_scalar(radius_m);
        if lo.z > self.max_top_m {
            return;
        }
        let capsule = Capsule::new(gv(a), gv(b), radius_m);
        let (ga, gb) = (gv(a), gv(b));
        let ab = gb - ga;
        let ab2 = ab.length_squared().max(1e-18);
        for tile in Boulders::tiles_in(Boulders::tile_range(lo.x, hi.x, lo.y, hi.y)) {
            let (sx, sy) = Boulders::tile_shift(tile);
            let mut cands = Candidates::new();
            self.gather(lo.x - sx, hi.x - sx, lo.y - sy, hi.y - sy, &mut cands);
            for &i in cands.as_slice() {
                let bd = &self.items[i as usize];
                if bd.mins.z > hi.z || bd.maxs.z < lo.z {
                    continue;
                }
                // Bounding sphere against the segment before the exact query.
                let (c, r) = self.spheres[i as usize];
                let c = c + Vector::new(sx, sy, 0.0);
                let u = ((c - ga).dot(ab) / ab2).clamp(0.0, 1.0);
                if (ga + ab * u - c).length_squared() > (r + radius_m) * (r + radius_m) {
                    continue;
                }
                let pose = bd.pose_at((sx, sy));
                if let Ok(Some(c)) =
                    query::contact(&Pose::IDENTITY, &capsule, &pose, bd.shape(), 0.0)
                    && c.dist < 0.0
                {
                    f(CapsuleContact {
                        key: (tile.0, tile.1, i),
                        point_m: nv((c.point1 + c.point2) * 0.5),
                        normal: nv(c.normal2),
                        depth_m: -c.dist,
                    });
                }
            }
        }
    }

    /// Highest boulder top, m.
    pub fn max_top_m(&self) -> f64 {
        self.max_top_m
    }
}

/// One random boulder near (x, y) whose top is at `top_m`.
fn random_boulder(rng: &mut ChaCha8Rng, x: f64, y: f64, top_m: f64) -> Boulder {
    if rng.random_bool(0.5) {
        let half = Vector3::new(
            rng.random_range(0.02..=0.075),
            rng.random_range(0.02..=0.075),
            rng.random_range(0.02..=0.075),
        );
        let yaw: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let tilt_dir: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let tilt: f64 = rng.random_range(0.0..=MAX_TILT_RAD);
        let axis = nalgebra::Unit::new_normalize(Vector3::new(tilt_dir.cos(), tilt_dir.sin(), 0.0));
        let rot = UnitQuaternion::from_axis_angle(&axis, tilt)
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
        // The highest corner above the centre: Σ |R_zi|·h_i.
        let m = rot.to_rotation_matrix().into_inner();
        let up = (0..3).map(|i| m[(2, i)].abs() * half[i]).sum::<f64>();
        Boulder::cuboid(Vector3::new(x, y, top_m - up), half, rot)
    } else {
        let r: f64 = rng.random_range(0.03..=0.10);
        let cap = top_m.min(r);
        Boulder::ball(Vector3::new(x, y, cap - r), r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn field(seed: u64, h: f64) -> Boulders {
        Boulders::random(&mut ChaCha8Rng::seed_from_u64(seed), h)
    }

    #[test]
    fn the_queries_agree_on_a_single_box() {
        // A 10 cm cube standing on the ground at x = 1.
        let b = Boulders::new(vec![Boulder::cuboid(
            Vector3::new(1.0, 0.0, 0.05),
            Vector3::new(0.05, 0.05, 0.05),
            UnitQuaternion::identity(),
        )]);
        let (h, n) = b.top(1.01, 0.02).unwrap_or_else(|| panic!("no top"));
        assert!((h - 0.1).abs() < 1e-12 && (n - Vector3::z()).norm() < 1e-12);
        assert!(b.top(1.2, 0.0).is_none());
        assert!(b.contains(&Vector3::new(0.97, 0.0, 0.03)));
        assert!(!b.contains(&Vector3::new(0.94, 0.0, 0.03)));
        assert!(b.contains(&Vector3::new(0.5, 0.0, -0.001)));
        // Just inside the near face: the face, its normal −x.
        let (q, n) = b.nearest_surface(&Vector3::new(0.953, 0.0, 0.04));
        assert!((q - Vector3::new(0.95, 0.0, 0.04)).norm() < 1e-12, "{q}");
        assert!((n + Vector3::x()).norm() < 1e-12, "{n}");
        // On the ground beside it: the ground.
        let (q, n) = b.nearest_surface(&Vector3::new(0.9, 0.0, -0.002));
        assert!((q - Vector3::new(0.9, 0.0, 0.0)).norm() < 1e-12 && n == Vector3::z());
        // The same a whole tile over.
        let (q, _) = b.nearest_surface(&Vector3::new(0.953 + 2.0 * TILE_X_M, -TILE_Y_M, 0.04));
        assert!((q - Vector3::new(0.95 + 2.0 * TILE_X_M, -TILE_Y_M, 0.04)).norm() < 1e-9);
        // A capsule through the face.
        let mut hits = Vec::new();
        b.capsule_contacts(
            &Vector3::new(0.9, 0.0, 0.05),
            &Vector3::new(0.955, 0.0, 0.05),
            0.01,
            |c| hits.push(c),
        );
        assert_eq!(hits.len(), 1);
        assert!((hits[0].depth_m - 0.015).abs() < 1e-9, "{:?}", hits[0]);
        assert!((hits[0].normal + Vector3::x()).norm() < 1e-9);
    }

    #[test]
    fn random_boulders_stay_in_the_tile_and_under_the_rock_height() {
        for (seed, h) in [(1, 0.04), (2, 0.09), (3, 0.15)] {
            let b = field(seed, h);
            assert_eq!(b.items().len(), 132);
            for x in b.items() {
                assert!(x.top_m() <= h + 1e-12 && x.top_m() > 0.0);
                assert!(x.mins.x >= TILE_X0_M + TILE_INSET_M - 1e-12);
                assert!(x.maxs.x <= TILE_X0_M + TILE_X_M - TILE_INSET_M + 1e-12);
                assert!(x.mins.y >= TILE_Y0_M + TILE_INSET_M - 1e-12);
                assert!(x.maxs.y <= TILE_Y0_M + TILE_Y_M - TILE_INSET_M + 1e-12);
            }
        }
    }
}
