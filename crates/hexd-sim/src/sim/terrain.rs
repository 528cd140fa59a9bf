//! Terrain for the simulated plant: a height field z = h(x, y) with its unit normal.
//!
//! Conventions (world frame: x forward at the start pose, y left, z up; the robot starts with its
//! body centre above the origin, facing +x):
//! - `slope:PITCH:ROLL` is the plane h = x·tan(pitch) + y·tan(roll): pitch > 0 means the ground
//!   rises toward +x (the robot facing +x is nose-up), roll > 0 means it rises toward +y (left
//!   side up).
//! - `rocks:SEED`: smooth dome-shaped rocks (C¹ bumps h·(1 − (r/R)²)², radius 3–8 cm, height up to
//!   `sim.rock_height_m`; where rocks overlap the higher one wins, so nothing exceeds that height).
//!   Two rocks are placed near every leg's standing toe print (under the hip, and ~one leg length
//!   ahead where the toes land when the robot stands up from sitting) so the toes of a standing
//!   robot rest at different heights; more rocks are scattered over x ∈ [−1, 6] m, y ∈ [−1, 1] m.
//! - `step:HEIGHT`: a block of that height under the left legs only (y > 0), from x = 0.60 m to
//!   1.00 m (≈ 0.23 m ahead of the standing front toes, 0.4 m long like a cinder block), its edges
//!   smoothed over 1 cm so the height field stays continuous.
//! - `steps:HEIGHT`: that block repeated along the walk, one every [`STEPS_PERIOD_M`] (1.3 m,
//!   Table IV's trial length) from x = 0.60 m on: a long walk meets the block as often per metre
//!   as the Table IV trials do, for the thermal run "over the step".
//! - `rubble:SEED`: the rocks of `rocks:SEED` on a seeded plane of up to ±5° pitch and roll.
//! - Beyond the area where they are placed, the rocks of `rocks:` and `rubble:` repeat: the
//!   field is a tile x ∈ [−1.1, 6.1) m, y ∈ [−1.1, 1.1) m (every rock's disc lies inside it, so
//!   the height stays continuous across the seams) repeated over the plane, so a long walk (the
//!   bench's 10-minute thermal run) stays on rocks wherever it drifts. Inside the tile nothing
//!   changes.
//! - `boulders:SEED`: sharp rocks on flat ground, tilted boxes and partly buried balls with
//!   faces up to vertical (and a tilted box's overhang), tops up to `sim.rock_height_m`, placed
//!   as the rocks are and repeating with the same tile (`src/sim/boulders.rs` has the details).
//!   They are shapes, not a height field: the dynamic plant collides with them (the belly, the
//!   toes, the legs' shafts). The height and normal here are the top surface seen from above
//!   (the highest boulder surface over (x, y), else the ground), discontinuous at the faces,
//!   for code that needs a height (placing the robot, the quasi-static plant);
//!   [`Terrain::ground_height_m`] is the plane under them.
//!
//! Everything random is drawn once at construction from a ChaCha8 stream seeded with the terrain
//! seed, so a terrain is identical for identical specs (bit for bit).

use super::boulders::Boulders;
use hexd_core::config::{SimConfig, TerrainSpec};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Standing toe prints of the default leg layout (hip x, hip y) — used only to place rocks.
pub(super) const TOE_PRINTS: [(f64, f64); 6] = [
    (0.20, 0.22),
    (0.0, 0.22),
    (-0.20, 0.22),
    (0.20, -0.22),
    (0.0, -0.22),
    (-0.20, -0.22),
];

/// Spatial hash cell size for rock look-up, m (larger than the largest rock diameter is not
/// required: a rock is registered in every cell its disc overlaps).
const CELL_M: f64 = 0.1;
const GRID_X0_M: f64 = -1.5;
const GRID_Y0_M: f64 = -1.5;
const GRID_NX: usize = 80; // x ∈ [−1.5, 6.5)
/// The repeating rock tile (see the module doc): origin and size, m.
pub(super) const TILE_X0_M: f64 = -1.1;
pub(super) const TILE_X_M: f64 = 7.2;
pub(super) const TILE_Y0_M: f64 = -1.1;
pub(super) const TILE_Y_M: f64 = 2.2;
const GRID_NY: usize = 30; // y ∈ [−1.5, 1.5)

#[derive(Debug, Clone, Copy)]
struct Rock {
    x_m: f64,
    y_m: f64,
    radius_m: f64,
    height_m: f64,
}

#[derive(Debug, Clone, Copy)]
struct Block {
    x0_m: f64,
    x1_m: f64,
    y0_m: f64,
    height_m: f64,
    edge_m: f64,
    /// The block repeats every this many metres along +x (0: one block).
    period_m: f64,
}

/// Spacing of the blocks of `steps:`, m: Table IV's 1.3 m trial meets its block once, so a walk
/// over `steps:` meets one per 1.3 m.
pub const STEPS_PERIOD_M: f64 = 1.3;

impl Block {
    /// `x_m` folded into the first block's period. The fold is centred on the block's gap, so
    /// the height is continuous across it (the block is well inside its period).
    fn local_x(&self, x_m: f64) -> f64 {
        if self.period_m <= 0.0 {
            return x_m;
        }
        let gap = self.period_m - (self.x1_m - self.x0_m);
        let start = self.x0_m - gap / 2.0;
        let n = ((x_m - start) / self.period_m).floor().max(0.0);
        x_m - n * self.period_m
    }
}

/// The ground under the simulated robot.
#[derive(Debug, Clone)]
pub struct Terrain {
    /// Plane gradient: h_plane = gx·x + gy·y.
    gx: f64,
    gy: f64,
    rocks: Vec<Rock>,
    /// For each grid cell, the range into `cell_rocks` of the rocks overlapping it.
    cell_start: Vec<u32>,
    cell_rocks: Vec<u16>,
    block: Option<Block>,
    /// `boulders:` (on flat ground: no plane, rocks or block with them).
    boulders: Option<Box<Boulders>>,
}

impl Terrain {
    /// Build the terrain for a spec; deterministic for a given seed.
    pub fn new(spec: &TerrainSpec, sim: &SimConfig) -> Terrain {
        let mut t = Terrain {
            gx: 0.0,
            gy: 0.0,
            rocks: Vec::new(),
            cell_start: Vec::new(),
            cell_rocks: Vec::new(),
            block: None,
            boulders: None,
        };
        match *spec {
            TerrainSpec::Flat => {}
            TerrainSpec::Slope {
                pitch_deg,
                roll_deg,
            } => {
                t.gx = pitch_deg.to_radians().tan();
                t.gy = roll_deg.to_radians().tan();
            }
            TerrainSpec::Rocks { seed } => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                t.place_rocks(&mut rng, sim.rock_height_m);
            }
            TerrainSpec::Rubble { seed } => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                t.place_rocks(&mut rng, sim.rock_height_m);
                let pitch: f64 = rng.random_range(-5.0..=5.0);
                let roll: f64 = rng.random_range(-5.0..=5.0);
                t.gx = pitch.to_radians().tan();
                t.gy = roll.to_radians().tan();
            }
            TerrainSpec::Step { height_m } | TerrainSpec::Steps { height_m } => {
                let repeats = matches!(spec, TerrainSpec::Steps { .. });
                t.block = Some(Block {
                    x0_m: 0.60,
                    x1_m: 1.00,
                    y0_m: 0.0,
                    height_m,
                    edge_m: 0.01,
                    period_m: if repeats { STEPS_PERIOD_M } else { 0.0 },
                });
            }
            TerrainSpec::Boulders { seed } => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                t.boulders = Some(Box::new(Boulders::random(&mut rng, sim.rock_height_m)));
            }
        }
        t
    }

    /// Flat ground with these boulders (tile coordinates; tests place known shapes).
    #[cfg(test)]
    pub(crate) fn with_boulders(boulders: Vec<super::boulders::Boulder>) -> Terrain {
        let mut t = Terrain::new(&TerrainSpec::Flat, &SimConfig::default());
        t.boulders = Some(Box::new(Boulders::new(boulders)));
        t
    }

    /// The boulders of `boulders:` (shapes the contacts use), if any.
    pub fn boulders(&self) -> Option<&Boulders> {
        self.boulders.as_deref()
    }

    /// World z of the ground under the boulders at (x, y): the height field without them (the
    /// same as [`Terrain::height_m`] on every other terrain).
    pub fn ground_height_m(&self, x_m: f64, y_m: f64) -> f64 {
        if self.boulders.is_some() {
            return 0.0;
        }
        self.height_m(x_m, y_m)
    }

    /// A plane (`flat`, `slope:`): no rocks and no step, so any grid samples it exactly.
    pub fn is_planar(&self) -> bool {
        self.rocks.is_empty() && self.block.is_none()
    }

    /// Parse `sim.terrain` and build it.
    pub fn from_sim_config(sim: &SimConfig) -> Result<Terrain, String> {
        Ok(Terrain::new(&TerrainSpec::parse(&sim.terrain)?, sim))
    }

    fn place_rocks(&mut self, rng: &mut ChaCha8Rng, max_h: f64) {
        for &(x, y) in TOE_PRINTS.iter() {
            for ahead in [0.0, 0.16] {
                self.rocks.push(Rock {
                    x_m: x + ahead + rng.random_range(-0.03..=0.03),
                    y_m: y + rng.random_range(-0.03..=0.03),
                    radius_m: rng.random_range(0.05..=0.09),
                    height_m: max_h * rng.random_range(0.15..=1.0),
                });
            }
        }
        for _ in 0..120 {
            self.rocks.push(Rock {
                x_m: rng.random_range(-1.0..=6.0),
                y_m: rng.random_range(-1.0..=1.0),
                radius_m: rng.random_range(0.03..=0.08),
                height_m: max_h * rng.random_range(0.0..=1.0),
            });
        }
        // Spatial hash: register each rock in every cell its disc overlaps.
        let mut lists: Vec<Vec<u16>> = vec![Vec::new(); GRID_NX * GRID_NY];
        for (i, r) in self.rocks.iter().enumerate() {
            let (ix0, iy0) = cell_of(r.x_m - r.radius_m, r.y_m - r.radius_m);
            let (ix1, iy1) = cell_of(r.x_m + r.radius_m, r.y_m + r.radius_m);
            for ix in ix0..=ix1 {
                for iy in iy0..=iy1 {
                    lists[iy * GRID_NX + ix].push(i as u16);
                }
            }
        }
        self.cell_start.clear();
        self.cell_rocks.clear();
        for l in &lists {
            self.cell_start.push(self.cell_rocks.len() as u32);
            self.cell_rocks.extend_from_slice(l);
        }
        self.cell_start.push(self.cell_rocks.len() as u32);
    }

    /// Height and gradient (∂h/∂x, ∂h/∂y) at (x, y). On boulders the top surface's (a face
    /// steeper than 89.9° reads as 89.9°).
    pub fn height_and_gradient(&self, x_m: f64, y_m: f64) -> (f64, f64, f64) {
        if let Some(b) = &self.boulders {
            return match b.top(x_m, y_m) {
                Some((h, n)) => {
                    let nz = n.z.max(1e-3);
                    (h, -n.x / nz, -n.y / nz)
                }
                None => (0.0, 0.0, 0.0),
            };
        }
        let mut h = self.gx * x_m + self.gy * y_m;
        let mut hx = self.gx;
        let mut hy = self.gy;
        // The rock tile repeats (identity inside it).
        let (rx_m, ry_m) = (
            TILE_X0_M + (x_m - TILE_X0_M).rem_euclid(TILE_X_M),
            TILE_Y0_M + (y_m - TILE_Y0_M).rem_euclid(TILE_Y_M),
        );
        if !self.rocks.is_empty() && in_grid(rx_m, ry_m) {
            let (ix, iy) = cell_of(rx_m, ry_m);
            let c = iy * GRID_NX + ix;
            let (a, b) = (self.cell_start[c] as usize, self.cell_start[c + 1] as usize);
            let (mut best, mut bx, mut by) = (0.0f64, 0.0, 0.0);
            for &ri in &self.cell_rocks[a..b] {
                let r = &self.rocks[ri as usize];
                let dx = rx_m - r.x_m;
                let dy = ry_m - r.y_m;
                let inv_r2 = 1.0 / (r.radius_m * r.radius_m);
                let s = 1.0 - (dx * dx + dy * dy) * inv_r2;
                if s > 0.0 {
                    let v = r.height_m * s * s;
                    if v > best {
                        best = v;
                        // d/dx of H·s² = 2H·s·(−2dx/R²)
                        let k = -4.0 * r.height_m * s * inv_r2;
                        bx = k * dx;
                        by = k * dy;
                    }
                }
            }
            h += best;
            hx += bx;
            hy += by;
        }
        if let Some(b) = &self.block {
            let x_m = b.local_x(x_m);
            let fx = edge(x_m - b.x0_m, b.edge_m) * edge(b.x1_m - x_m, b.edge_m);
            let fy = edge(y_m - b.y0_m, b.edge_m);
            let dfx = d_edge(x_m - b.x0_m, b.edge_m) * edge(b.x1_m - x_m, b.edge_m)
                - edge(x_m - b.x0_m, b.edge_m) * d_edge(b.x1_m - x_m, b.edge_m);
            let dfy = d_edge(y_m - b.y0_m, b.edge_m);
            h += b.height_m * fx * fy;
            hx += b.height_m * dfx * fy;
            hy += b.height_m * fx * dfy;
        }
        (h, hx, hy)
    }

    /// World z of the ground at (x, y).
    pub fn height_m(&self, x_m: f64, y_m: f64) -> f64 {
        self.height_and_gradient(x_m, y_m).0
    }

    /// Unit ground normal at (x, y), pointing up (z > 0).
    pub fn normal(&self, x_m: f64, y_m: f64) -> Vector3<f64> {
        if self.boulders.is_some() {
            return self.height_and_normal(x_m, y_m).1;
        }
        let (_, hx, hy) = self.height_and_gradient(x_m, y_m);
        normal_from_gradient(hx, hy)
    }

    /// Height and unit normal in one query (what the plant's contact code uses).
    pub fn height_and_normal(&self, x_m: f64, y_m: f64) -> (f64, Vector3<f64>) {
        if let Some(b) = &self.boulders {
            return b.top(x_m, y_m).unwrap_or((0.0, Vector3::z()));
        }
        let (h, hx, hy) = self.height_and_gradient(x_m, y_m);
        (h, normal_from_gradient(hx, hy))
    }
}

fn normal_from_gradient(hx: f64, hy: f64) -> Vector3<f64> {
    let inv = 1.0 / (1.0 + hx * hx + hy * hy).sqrt();
    Vector3::new(-hx * inv, -hy * inv, inv)
}

fn in_grid(x: f64, y: f64) -> bool {
    let gx = (x - GRID_X0_M) / CELL_M;
    let gy = (y - GRID_Y0_M) / CELL_M;
    gx >= 0.0 && gy >= 0.0 && gx < GRID_NX as f64 && gy < GRID_NY as f64
}

fn cell_of(x: f64, y: f64) -> (usize, usize) {
    let gx = ((x - GRID_X0_M) / CELL_M)
        .floor()
        .clamp(0.0, (GRID_NX - 1) as f64);
    let gy = ((y - GRID_Y0_M) / CELL_M)
        .floor()
        .clamp(0.0, (GRID_NY - 1) as f64);
    (gx as usize, gy as usize)
}

/// Smoothstep from 0 (u ≤ 0) to 1 (u ≥ w): the block's rounded edge.
fn edge(u: f64, w: f64) -> f64 {
    let s = (u / w).clamp(0.0, 1.0);
    s * s * (3.0 - 2.0 * s)
}

fn d_edge(u: f64, w: f64) -> f64 {
    let s = u / w;
    if (0.0..=1.0).contains(&s) {
        6.0 * s * (1.0 - s) / w
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn terrain(s: &str) -> Terrain {
        let sim = SimConfig::default();
        Terrain::new(&TerrainSpec::parse(s).unwrap(), &sim)
    }

    #[test]
    fn flat_is_zero_with_vertical_normal() {
        let t = terrain("flat");
        assert_eq!(t.height_m(1.3, -0.7), 0.0);
        assert_eq!(t.normal(1.3, -0.7), Vector3::z());
    }

    #[test]
    fn slope_signs_follow_the_documented_convention() {
        let t = terrain("slope:19:0");
        let h = t.height_m(1.0, 0.0);
        assert!((h - 19f64.to_radians().tan()).abs() < 1e-12);
        let n = t.normal(0.0, 0.0);
        // Ground rising toward +x: the normal leans back toward −x, by 19°.
        assert!(n.x < 0.0);
        assert!((n.z - 19f64.to_radians().cos()).abs() < 1e-12);
        let r = terrain("slope:0:10");
        assert!(r.height_m(0.0, 1.0) > 0.17 && r.height_m(0.0, -1.0) < -0.17);
    }

    #[test]
    fn rocks_are_deterministic_bounded_and_under_the_toes() {
        let a = terrain("rocks:7");
        let b = terrain("rocks:7");
        let c = terrain("rocks:8");
        let max_h = SimConfig::default().rock_height_m;
        let mut differ = false;
        let mut heights = Vec::new();
        for &(x, y) in TOE_PRINTS.iter() {
            let h = a.height_m(x, y);
            assert_eq!(h.to_bits(), b.height_m(x, y).to_bits());
            differ |= h != c.height_m(x, y);
            assert!((0.0..=max_h + 1e-12).contains(&h));
            heights.push(h);
        }
        assert!(differ, "different seeds give different rocks");
        let lo = heights.iter().cloned().fold(f64::MAX, f64::min);
        let hi = heights.iter().cloned().fold(f64::MIN, f64::max);
        assert!(
            hi - lo > 0.005,
            "toe prints at different heights: {heights:?}"
        );
        // Gradient matches a finite difference of the height.
        for &(x, y) in TOE_PRINTS.iter() {
            let (_, hx, hy) = a.height_and_gradient(x + 0.011, y - 0.007);
            let e = 1e-6;
            let fx = (a.height_m(x + 0.011 + e, y - 0.007) - a.height_m(x + 0.011 - e, y - 0.007))
                / (2.0 * e);
            let fy = (a.height_m(x + 0.011, y - 0.007 + e) - a.height_m(x + 0.011, y - 0.007 - e))
                / (2.0 * e);
            assert!((hx - fx).abs() < 1e-4 && (hy - fy).abs() < 1e-4);
        }
    }

    #[test]
    fn the_rock_field_repeats_beyond_its_tile_and_stays_continuous_across_the_seams() {
        let t = terrain("rocks:3");
        let mut rocky = 0;
        for i in 0..2000 {
            let (x, y) = (
                -1.0 + 7.0 * (i as f64 / 2000.0),
                -1.0 + 2.0 * ((i * 7919) % 2000) as f64 / 2000.0,
            );
            let h = t.height_m(x, y);
            // Whole tiles away, the same ground (up to the round-off of the shifted x, y).
            assert!(
                (h - t.height_m(x + 3.0 * TILE_X_M, y)).abs() < 1e-9,
                "{x} {y}"
            );
            assert!(
                (h - t.height_m(x - 2.0 * TILE_X_M, y + 5.0 * TILE_Y_M)).abs() < 1e-9,
                "{x} {y}"
            );
            rocky += usize::from(h > 1e-4);
        }
        assert!(rocky > 100, "rocks far from the start too: {rocky}");
        // Every rock lies inside the tile: nothing at its seams, so no step in the height.
        for i in 0..400 {
            let a = -1.1 + 2.2 * i as f64 / 400.0;
            assert_eq!(t.height_m(TILE_X0_M, a), 0.0);
            assert_eq!(t.height_m(TILE_X0_M + TILE_X_M - 1e-9, a), 0.0);
            let b = -1.1 + 7.2 * i as f64 / 400.0;
            assert_eq!(t.height_m(b, TILE_Y0_M), 0.0);
        }
    }

    #[test]
    fn step_is_under_the_left_legs_only() {
        let t = terrain("step:0.092");
        assert_eq!(t.height_m(0.0, 0.22), 0.0);
        assert!((t.height_m(0.8, 0.22) - 0.092).abs() < 1e-12);
        assert_eq!(t.height_m(0.8, -0.22), 0.0);
        assert_eq!(t.height_m(1.2, 0.22), 0.0);
        // Continuous across the front edge.
        assert!((t.height_m(0.605, 0.22) - 0.046).abs() < 1e-9);
    }

    #[test]
    fn steps_repeat_the_block_every_period_and_only_ahead() {
        let one = terrain("step:0.092");
        let t = terrain("steps:0.092");
        // The first period is Table IV's block exactly, and behind the start there is none.
        for i in 0..=300 {
            let x = -1.0 + 2.45 * i as f64 / 300.0;
            assert_eq!(t.height_m(x, 0.22), one.height_m(x, 0.22), "x = {x}");
        }
        for n in 1..=100 {
            let dx = n as f64 * STEPS_PERIOD_M;
            assert!(
                (t.height_m(0.8 + dx, 0.22) - 0.092).abs() < 1e-9,
                "block {n}"
            );
            assert!(t.height_m(1.2 + dx, 0.22).abs() < 1e-12, "gap {n}");
            assert_eq!(t.height_m(0.8 + dx, -0.22), 0.0, "right side {n}");
            // The fold sits mid-gap: the ground is continuous (flat) across it.
            let seam = 0.6 - 0.45 + dx;
            assert!(t.height_m(seam - 1e-9, 0.22).abs() < 1e-12);
            assert!(t.height_m(seam + 1e-9, 0.22).abs() < 1e-12);
            let g = t.normal(0.605 + dx, 0.22);
            let g1 = one.normal(0.605, 0.22);
            assert!((g - g1).norm() < 1e-6, "edge normal {n}: {g} vs {g1}");
        }
    }

    #[test]
    fn boulders_are_deterministic_bounded_near_the_toe_prints_and_steep() {
        for max_h in [0.04, 0.09] {
            let sim = SimConfig {
                rock_height_m: max_h,
                ..SimConfig::default()
            };
            let make = |s: &str| Terrain::new(&TerrainSpec::parse(s).unwrap(), &sim);
            let (a, b, c) = (make("boulders:7"), make("boulders:7"), make("boulders:8"));
            let mut differ = false;
            let mut covered = 0;
            for i in 0..4000 {
                let (x, y) = (
                    -1.0 + 7.0 * (i as f64 / 4000.0),
                    -1.0 + 2.0 * ((i * 7919) % 4000) as f64 / 4000.0,
                );
                let (h, n) = a.height_and_normal(x, y);
                let (h2, n2) = b.height_and_normal(x, y);
                assert_eq!(h.to_bits(), h2.to_bits());
                assert!(n == n2);
                differ |= h != c.height_m(x, y);
                assert!((0.0..=max_h + 1e-12).contains(&h), "{x} {y}: {h}");
                assert!(n.z > 0.0 && (n.norm() - 1.0).abs() < 1e-9);
                assert_eq!(a.ground_height_m(x, y), 0.0);
                covered += usize::from(h > 0.0);
                // Whole tiles away, the same boulders.
                let far = a.height_m(x + 2.0 * TILE_X_M, y - 3.0 * TILE_Y_M);
                assert!((far - h).abs() < 1e-9, "{x} {y}: {far} vs {h}");
            }
            assert!(differ, "different seeds give different boulders");
            assert!(covered > 200, "boulders over the walk: {covered} of 4000");
            // Near every standing toe print, and one leg length ahead, a boulder.
            let near = |x0: f64, y0: f64| {
                (0..=20).any(|i| {
                    (0..=20).any(|j| {
                        let (x, y) = (x0 - 0.05 + 0.005 * i as f64, y0 - 0.05 + 0.005 * j as f64);
                        a.height_m(x, y) > 0.0
                    })
                })
            };
            for &(x, y) in TOE_PRINTS.iter() {
                assert!(near(x, y), "none at the toe print {x} {y}");
                assert!(near(x + 0.16, y), "none ahead of {x} {y}");
            }
            // Steep: some box face above the ground within 10° of vertical (its normal within
            // 10° of horizontal), and the contact queries see it.
            let bs = a.boulders().unwrap_or_else(|| panic!("no boulders"));
            let mut steep = 0;
            for bd in bs.items() {
                let super::super::boulders::BoulderShape::Box(cub) = &bd.shape else {
                    continue;
                };
                let m = bd.pose.rotation;
                for i in 0..3 {
                    for sign in [-1.0, 1.0] {
                        // The face's highest point, 2 mm in from its edges.
                        let mut pl = rapier3d_f64::math::Vector::ZERO;
                        pl[i] = sign * cub.half_extents[i];
                        for j in (0..3).filter(|&j| j != i) {
                            let mut ej = rapier3d_f64::math::Vector::ZERO;
                            ej[j] = 1.0;
                            pl[j] = (m * ej).z.signum() * (cub.half_extents[j] - 0.002);
                        }
                        let mut nl = rapier3d_f64::math::Vector::ZERO;
                        nl[i] = sign;
                        let n = m * nl;
                        let c = bd.pose.transform_point(pl);
                        if n.z.abs() < 10f64.to_radians().sin() && c.z > 0.003 {
                            // Just inside it: the nearest surface is that face.
                            let p =
                                Vector3::new(c.x - n.x * 1e-3, c.y - n.y * 1e-3, c.z - n.z * 1e-3);
                            if bs.contains(&p) {
                                let (q, qn) = bs.nearest_surface(&p);
                                if (q - Vector3::new(c.x, c.y, c.z)).norm() < 1e-6 {
                                    assert!((qn - Vector3::new(n.x, n.y, n.z)).norm() < 1e-6);
                                    steep += 1;
                                }
                            }
                        }
                    }
                }
            }
            assert!(steep > 5, "steep faces: {steep}");
        }
    }

    #[test]
    fn rubble_is_rocks_on_a_small_slope() {
        let t = terrain("rubble:3");
        let far = t.height_m(6.4, 1.4); // outside the rock field: the plane only
        assert!(far.abs() <= 6.4 * 5f64.to_radians().tan() + 1.4 * 5f64.to_radians().tan());
        let u = terrain("rubble:3");
        assert_eq!(
            t.height_m(0.2, 0.22).to_bits(),
            u.height_m(0.2, 0.22).to_bits()
        );
    }
}
