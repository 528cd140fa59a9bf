//! The quasi-static plant: a rigid hexapod body on six compliant, recirculating legs and a belly,
//! on a [`Terrain`]. Pure (no I/O, no clocks).
//!
//! # Model
//! - Body: rigid, mass m, belly box L×W×H; the hips lie in the body's x–y plane at
//!   (hip_x, hip_y, 0), which is also the centre of mass and the box centre. Gravity is −z world.
//! - Pose: position p of the body centre and orientation R (body → world). Reported as
//!   `body_rpy_rad` = (roll, pitch, yaw) with R = Rz(yaw)·Ry(pitch)·Rx(roll) (nalgebra's
//!   `euler_angles`); right-hand rule about +y, so **pitch > 0 is nose DOWN** (a robot standing
//!   on `slope:19:0`, ground rising toward +x, reports pitch ≈ −19°).
//! - Leg k (massless): rotates in the body x–z plane about the hip; commanded toe direction
//!   d(θ) = (sin θ, 0, −cos θ) in the body frame, so θ = 0 is straight down and θ > 0 swings the
//!   toe forward (+x) — a rotation about −y (behavior/mod.rs conventions). A free toe sits at its
//!   rest position hip + L·d(θ). When that point is at or below the ground (and the leg points
//!   into it, d·n < 0) the toe is PINNED at the nearest ground point: the rest point moved out
//!   along the terrain normal n (not straight up). Along n the leg only gets shorter (radial change
//!   pen·(d·n) < 0); lifting the point vertically instead changes the length by pen·(d·ẑ)/n_z, which
//!   is a STRETCH when the slope is steeper than the leg's angle to the normal — on a 15°+ slope a
//!   near-horizontal leg touching down was pinned in tension and let go at once. A pinned leg stores
//!   `E = ½·k_r·(L − ρ)²  +  ½·κ·(φ − θ)²  +  ½·k_y·r_y²`
//!   where r = toe − hip in the body frame, ρ = |(r_x, r_z)| (in-plane length; the radial spring
//!   is bilateral — the leg is a rod and resists stretching as well as compression; whether the
//!   toe stays on the ground is decided by the contact force, below), φ = atan2(r_x, −r_z)
//!   (actual in-plane leg angle), κ = k_b·L² (the bending
//!   stiffness k_b at the toe, as a torsion spring about the hip) and k_y a stiff out-of-plane spring.
//!   The ground force on the toe is F = ∂E/∂r (the leg pushes the toe with −∂E/∂r). Because the
//!   leg is massless the body feels F applied at the toe, and the load torque on leg k about its
//!   hip in the +θ direction is τ_k = −∂E/∂θ = κ·(φ − θ) (the motor must supply −τ_k), with
//!   d τ_k/dθ_k = −κ at a fixed body pose.
//! - Belly: five points on the bottom face (four corners, centre) with stiff unilateral normal
//!   springs against the terrain (always active, so the body can never fall through) and, once in
//!   contact, tangential springs to an anchor (friction).
//! - Contact and friction (outer loop, up to `MAX_PASSES` passes per step, each followed by a fresh
//!   equilibrium solve): a pinned toe lifts off when the ground would have to pull on it (normal
//!   force F·n ≤ 0: a leg pulled up in tension, or the bending spring lifting the toe as the leg
//!   rotates away in swing), or when the leg has rotated absurdly far from its toe
//!   (`MAX_BEND_RAD`); a free toe whose rest position reaches the ground touches down. Leg tension
//!   alone is NOT a lift-off: a near-horizontal leg (on a slope, or touching down while the robot
//!   sits) whose radial spring goes slack is still pressed into the ground by its bending spring
//!   (tens of N), and tension along such a leg is nearly tangential to the ground, i.e. friction's
//!   business (Signorini: contact persists while the normal force is compressive). Releasing such
//!   toes on ρ > L dropped their load every pass, rocked the body between front and rear belly
//!   edges (fresh, friction-less belly anchors each time) and let it slide down a 15°–19° slope
//!   although μ = 0.8 > tan 19°; and a compression-only leg kept pinned would let the hip move
//!   away from its toe without limit. Coulomb
//!   friction with the terrain normal: if |F_t| > μ·F_n the toe slips — the pin is moved against
//!   F_t by the distance that brings |F_t| back to μ·F_n at the leg's directional stiffness (body
//!   held), re-projected onto the ground, and `slipping[k]` is set. Belly anchors slip likewise.
//! - Equilibrium: the body pose minimising the total potential energy (gravity + springs − push·p),
//!   found by Newton on the 6-vector (δp, δω) (δω a world-frame rotation about the body centre),
//!   with a finite-difference Jacobian of the analytic wrench (cached and reused while the contact
//!   set is unchanged and the chord iteration converges fast), Levenberg regularisation, step
//!   clamping and a backtracking line search; warm-started from the previous pose. The residual is
//!   the wrench norm √(|F|² + (|M|/L)²) in N; `converged = residual ≤ 1e-4·m·g` (≈ 9 mN: hip torque error ≲ 2 mN·m, below
//!   the Iq measurement noise). A solve that does
//!   not converge is reported in `PlantState` and counted in `failures`.
//! - Leg damping (`leg_damping_n_s_per_m`) is deliberately not used: the solve is quasi-static, and
//!   the Newton solve does not need it for stability.
//!
//! # Files
//! This file holds the plant's state, the leg spring, the plant's constructors and its step;
//! `solve.rs` the equilibrium (the wrench of a pose and its Newton solve), `contacts.rs` the
//! contact and friction passes and the reported [`PlantState`].

use super::terrain::Terrain;
use hexd_core::config::{Config, LEG_COUNT, default_legs};
use nalgebra::{Matrix3, Matrix6, UnitQuaternion, Vector3, Vector6};
use std::f64::consts::{PI, TAU};

mod contacts;
mod solve;
#[cfg(test)]
mod tests;

const BELLY_POINTS: usize = 5;
/// A slipping contact is re-pinned where its tangential force is this fraction of μ·F_n (at the
/// leg's stiffness with the body held). The body then gives a little, so the force after the
/// re-solve lands between this and the limit, and one slip pass per step normally suffices.
const SLIP_TARGET: f64 = 0.99;
/// Width of the smoothed onset of the unilateral contact springs, m.
const SMOOTH_M: f64 = 5e-4;
/// A pinned leg whose commanded angle is this far from its actual toe angle has rotated away.
const MAX_BEND_RAD: f64 = 1.0;
/// Contact/slip passes per step (each ends in an equilibrium solve).
const MAX_PASSES: usize = 6;
/// Newton iterations per solve.
const MAX_ITERS: u32 = 60;
/// Finite-difference step for the Jacobian (m and rad).
const FD_EPS: f64 = 1e-7;
/// Largest Newton step (m, rad): keeps a body that lost support from jumping through the ground.
const MAX_STEP_M: f64 = 0.01;
const MAX_STEP_RAD: f64 = 0.05;
/// Out-of-plane (lateral) toe stiffness as a multiple of the bending stiffness: "stiff".
const LATERAL_FACTOR: f64 = 10.0;
/// Belly contact stiffness per point (normal and tangential), N/m.
const BELLY_STIFFNESS_N_PER_M: f64 = 2.0e4;

/// What the plant reports after each step.
#[derive(Debug, Clone)]
pub struct PlantState {
    /// Torque the GROUND puts on leg k about its hip, in the +θ direction, N·m. At static
    /// equilibrium the motor must supply −this.
    pub hip_load_torque_nm: [f64; LEG_COUNT],
    /// d(load torque)/dθ_k holding the body fixed, N·m/rad (−κ for a pinned leg, 0 when free).
    pub hip_load_stiffness_nm_per_rad: [f64; LEG_COUNT],
    /// Body centre, world frame, m.
    pub body_position_m: Vector3<f64>,
    /// Roll, pitch, yaw, rad (R = Rz·Ry·Rx; pitch > 0 = nose down).
    pub body_rpy_rad: [f64; 3],
    /// Toe pinned on the ground.
    pub contact: [bool; LEG_COUNT],
    /// Toe slipped during this step.
    pub slipping: [bool; LEG_COUNT],
    /// Force of the ground on each toe, world frame, N (zero when free).
    pub toe_force_world_n: [Vector3<f64>; LEG_COUNT],
    /// Vertical force the ground puts on the belly, N.
    pub belly_force_n: f64,
    /// The last equilibrium solve of this step reached the tolerance (every solve of the step did).
    pub converged: bool,
    /// Newton iterations of this step (all passes).
    pub iterations: u32,
    /// Final residual wrench norm, N (moments divided by the leg length).
    pub residual: f64,
    /// Cumulative number of steps whose equilibrium did not converge.
    pub failures: u64,
    /// No belly point touches the ground.
    pub body_up: bool,
    /// Body x displacement since the plant was created (after settling), m.
    pub distance_travelled_m: f64,
}

impl PlantState {
    /// A state with nothing in contact and the body at the origin.
    pub(crate) fn empty() -> PlantState {
        PlantState {
            hip_load_torque_nm: [0.0; LEG_COUNT],
            hip_load_stiffness_nm_per_rad: [0.0; LEG_COUNT],
            body_position_m: Vector3::zeros(),
            body_rpy_rad: [0.0; 3],
            contact: [false; LEG_COUNT],
            slipping: [false; LEG_COUNT],
            toe_force_world_n: [Vector3::zeros(); LEG_COUNT],
            belly_force_n: 0.0,
            converged: true,
            iterations: 0,
            residual: 0.0,
            failures: 0,
            body_up: false,
            distance_travelled_m: 0.0,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Contact {
    active: bool,
    anchor: Vector3<f64>,
    normal: Vector3<f64>,
}

impl Contact {
    const FREE: Contact = Contact {
        active: false,
        anchor: Vector3::new(0.0, 0.0, 0.0),
        normal: Vector3::new(0.0, 0.0, 1.0),
    };
}

/// Energy, ground force (body frame) and load torque of one pinned leg.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LegTerms {
    pub(crate) energy: f64,
    /// ∂E/∂r in the body frame = ground force on the toe, body frame.
    pub(crate) grad_b: Vector3<f64>,
    pub(crate) tau_nm: f64,
    pub(crate) rho_m: f64,
}

/// The compliant massless leg both plants share (the module doc's E): radial spring k_r about
/// the rest length L, bending torsion spring κ = k_b·L² about the hip and a stiff out-of-plane
/// spring k_y = [`LATERAL_FACTOR`]·k_b. One definition, so the dynamic plant's massless legs
/// (`sim.leg_model = "massless"`) are the quasi-static plant's legs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct LegSpring {
    pub(crate) length_m: f64,
    pub(crate) k_radial_n_per_m: f64,
    pub(crate) kappa_nm_per_rad: f64,
    pub(crate) k_lateral_n_per_m: f64,
}

impl LegSpring {
    pub(crate) fn from_config(cfg: &Config) -> LegSpring {
        let r = &cfg.robot;
        LegSpring {
            length_m: r.leg_length_m,
            k_radial_n_per_m: r.leg_stiffness_n_per_m,
            kappa_nm_per_rad: r.leg_bending_stiffness_n_per_m * r.leg_length_m * r.leg_length_m,
            k_lateral_n_per_m: LATERAL_FACTOR * r.leg_bending_stiffness_n_per_m,
        }
    }

    /// Energy, ground force on the toe (body frame) and hip load torque of a pinned leg whose
    /// toe is at `r_b` from its hip (body frame) with the hip at `theta`.
    pub(crate) fn terms(&self, r_b: &Vector3<f64>, theta: f64) -> LegTerms {
        let (rx, ry, rz) = (r_b.x, r_b.y, r_b.z);
        let rho2 = (rx * rx + rz * rz).max(1e-12);
        let rho = rho2.sqrt();
        let phi = rx.atan2(-rz);
        let dphi = wrap(phi - theta);
        // Radial spring, bilateral (the leg is a rod: it resists stretching as well as
        // compression); lift-off is decided by the toe's normal force, not by tension.
        let c = self.length_m - rho;
        let (e_r, f_r) = (
            0.5 * self.k_radial_n_per_m * c * c,
            self.k_radial_n_per_m * c,
        );
        let tau = self.kappa_nm_per_rad * dphi;
        // ∂E/∂r: radial −f_r·∂ρ/∂r + κΔ·∂φ/∂r + lateral.
        let fr = -f_r / rho;
        let fb = tau / rho2;
        let grad_b = Vector3::new(
            fr * rx - fb * rz,
            self.k_lateral_n_per_m * ry,
            fr * rz + fb * rx,
        );
        LegTerms {
            energy: e_r + 0.5 * tau * dphi + 0.5 * self.k_lateral_n_per_m * ry * ry,
            grad_b,
            tau_nm: tau,
            rho_m: rho,
        }
    }

    /// Stiffness matrix of a pinned leg (∂F/∂r, body frame) at `r_b`, |in-plane r| = `rho`:
    /// radial, bending and out-of-plane springs (the quadratic form of
    /// [`Self::directional_stiffness`]).
    pub(crate) fn stiffness_matrix(&self, r_b: &Vector3<f64>, rho: f64) -> Matrix3<f64> {
        let er = Vector3::new(r_b.x / rho, 0.0, r_b.z / rho);
        let ep = Vector3::new(-r_b.z / rho, 0.0, r_b.x / rho);
        let ey = Vector3::y();
        er * er.transpose() * self.k_radial_n_per_m
            + ep * ep.transpose() * (self.kappa_nm_per_rad / (rho * rho))
            + ey * ey.transpose() * self.k_lateral_n_per_m
    }

    /// Stiffness of a pinned leg against a toe displacement along unit `t_b` (body frame).
    pub(crate) fn directional_stiffness(
        &self,
        t_b: &Vector3<f64>,
        r_b: &Vector3<f64>,
        rho: f64,
    ) -> f64 {
        let er = Vector3::new(r_b.x / rho, 0.0, r_b.z / rho);
        let ep = Vector3::new(-r_b.z / rho, 0.0, r_b.x / rho);
        let kr = self.k_radial_n_per_m;
        let a = t_b.dot(&er);
        let b = t_b.dot(&ep);
        (kr * a * a
            + self.kappa_nm_per_rad / (rho * rho) * b * b
            + self.k_lateral_n_per_m * t_b.y * t_b.y)
            .max(1.0)
    }
}

/// The ground point nearest to `p` (a point at or below the ground, terrain height `h` and
/// normal `n` under it): `p` moved out along the normal by its normal penetration, then onto
/// the surface (exact on a plane), and the normal there. A toe whose rest point has sunk into
/// the ground is pinned here, not straight above it: for a leg pointing into the ground
/// (d·n < 0) this only shortens the leg (radial change pen·(d·n) < 0), whereas the vertical lift
/// has the radial component pen·(d·ẑ)/n_z, which on a slope steeper than the leg's angle to the
/// normal is positive — the freshly pinned leg would be in tension and lift off at once.
pub(crate) fn ground_along_normal(
    terrain: &Terrain,
    p: &Vector3<f64>,
    h: f64,
    n: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let a = p + n * ((h - p.z) * n.z);
    let (h2, n2) = terrain.height_and_normal(a.x, a.y);
    (Vector3::new(a.x, a.y, h2), n2)
}

/// The simulated robot body on its legs and belly.
#[derive(Debug, Clone)]
pub struct Plant {
    mass_kg: f64,
    gravity_m_s2: f64,
    leg_length_m: f64,
    k_radial: f64,
    kappa: f64,
    spring: LegSpring,
    k_belly: f64,
    mu: f64,
    hips_b: [Vector3<f64>; LEG_COUNT],
    belly_b: [Vector3<f64>; BELLY_POINTS],
    terrain: Terrain,
    tol_n: f64,

    pos: Vector3<f64>,
    rot: UnitQuaternion<f64>,
    theta: [f64; LEG_COUNT],
    toes: [Contact; LEG_COUNT],
    belly: [Contact; BELLY_POINTS],
    push_force_n: Vector3<f64>,
    push_left_s: f64,
    jac: Matrix6<f64>,
    jac_valid: bool,
    /// Legs lifted off during the current step: no re-pinning and no touch-down spring until the
    /// next step (prevents pin/release chatter within a step).
    released: [bool; LEG_COUNT],
    /// Work counters for the benchmark: wrench evaluations and Jacobian refreshes.
    evals: u64,
    jacobians: u64,
    passes: u64,
    /// Contact events: touch-down, lift-off, toe slip, zero-load slide, belly change.
    events: [u64; 5],
    start_x_m: f64,
    state: PlantState,
}

impl Plant {
    /// A plant that starts SITTING: legs at `cfg.sit.angle_rad`, belly resting on the ground,
    /// at equilibrium, body centre above the world origin facing +x.
    pub fn new(cfg: &Config, terrain: Terrain) -> Plant {
        let mut p = Plant::bare(cfg, terrain);
        let sit = [cfg.sit.angle_rad; LEG_COUNT];
        p.theta = sit;
        p.place_on_belly(0.0, 0.0, 0.0);
        p.settle(&sit);
        p
    }

    /// A plant constructed STANDING (for tests and experiments): body aligned with the ground
    /// under the origin at the height where the toes at `angle_rad` just reach it, every toe that
    /// reaches it pinned at its rest position, then brought to equilibrium.
    pub fn new_standing(cfg: &Config, terrain: Terrain, angle_rad: &[f64; LEG_COUNT]) -> Plant {
        let mut p = Plant::bare(cfg, terrain);
        p.theta = *angle_rad;
        let (_, n) = p.terrain.height_and_normal(0.0, 0.0);
        p.rot = UnitQuaternion::rotation_between(&Vector3::z(), &n)
            .unwrap_or_else(UnitQuaternion::identity);
        let r = p.rot.to_rotation_matrix().into_inner();
        let mut z = f64::MIN;
        let mut rest = [Vector3::zeros(); LEG_COUNT];
        for k in 0..LEG_COUNT {
            rest[k] = r * (p.hips_b[k] + p.leg_length_m * leg_dir_b(angle_rad[k]));
            z = z.max(p.terrain.height_m(rest[k].x, rest[k].y) - rest[k].z);
        }
        p.pos = Vector3::new(0.0, 0.0, z);
        for (k, toe) in p.toes.iter_mut().enumerate() {
            let w = p.pos + rest[k];
            let (h, n) = p.terrain.height_and_normal(w.x, w.y);
            if w.z <= h + 1e-9 {
                *toe = Contact {
                    active: true,
                    anchor: Vector3::new(w.x, w.y, h),
                    normal: n,
                };
            }
        }
        p.settle(angle_rad);
        p
    }

    fn bare(cfg: &Config, terrain: Terrain) -> Plant {
        let r = &cfg.robot;
        let defaults = default_legs();
        let hips_b = std::array::from_fn(|k| {
            let leg = cfg.legs.get(k).unwrap_or(&defaults[k]);
            Vector3::new(leg.hip_x_m, leg.hip_y_m, 0.0)
        });
        let (hl, hw, hh) = (
            r.body_length_m / 2.0,
            r.body_width_m / 2.0,
            r.body_height_m / 2.0,
        );
        let belly_b = [
            Vector3::new(hl, hw, -hh),
            Vector3::new(hl, -hw, -hh),
            Vector3::new(-hl, hw, -hh),
            Vector3::new(-hl, -hw, -hh),
            Vector3::new(0.0, 0.0, -hh),
        ];
        let kappa = r.leg_bending_stiffness_n_per_m * r.leg_length_m * r.leg_length_m;
        Plant {
            mass_kg: r.mass_kg,
            gravity_m_s2: r.gravity_m_s2,
            leg_length_m: r.leg_length_m,
            k_radial: r.leg_stiffness_n_per_m,
            kappa,
            spring: LegSpring::from_config(cfg),
            k_belly: BELLY_STIFFNESS_N_PER_M,
            mu: cfg.sim.friction_mu,
            hips_b,
            belly_b,
            terrain,
            tol_n: 1e-4 * r.mass_kg * r.gravity_m_s2,
            pos: Vector3::zeros(),
            rot: UnitQuaternion::identity(),
            theta: [0.0; LEG_COUNT],
            toes: [Contact::FREE; LEG_COUNT],
            belly: [Contact::FREE; BELLY_POINTS],
            push_force_n: Vector3::zeros(),
            push_left_s: 0.0,
            jac: Matrix6::zeros(),
            jac_valid: false,
            released: [false; LEG_COUNT],
            evals: 0,
            jacobians: 0,
            passes: 0,
            events: [0; 5],
            start_x_m: 0.0,
            state: PlantState::empty(),
        }
    }

    /// A few steps at fixed angles so contacts and anchors settle; then distance counts from here.
    fn settle(&mut self, angle_rad: &[f64; LEG_COUNT]) {
        for _ in 0..5 {
            self.step(angle_rad, 0.0);
        }
        self.start_x_m = self.pos.x;
        self.state.distance_travelled_m = 0.0;
    }

    /// Body aligned with the ground under (x, y) at heading `yaw_rad`, lowest belly point 1 mm
    /// into the ground, every belly point that touches anchored (with friction) from the start —
    /// otherwise the first solve would let the body slide down a slope on frictionless fresh
    /// contacts — and no toe pinned.
    fn place_on_belly(&mut self, x_m: f64, y_m: f64, yaw_rad: f64) {
        let (_, n) = self.terrain.height_and_normal(x_m, y_m);
        self.rot = UnitQuaternion::rotation_between(&Vector3::z(), &n)
            .unwrap_or_else(UnitQuaternion::identity)
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad);
        let r = self.rot.to_rotation_matrix().into_inner();
        let mut z = f64::MIN;
        for b in &self.belly_b {
            let w = r * b;
            z = z.max(self.terrain.height_m(x_m + w.x, y_m + w.y) - w.z);
        }
        self.pos = Vector3::new(x_m, y_m, z - 1e-3);
        self.toes = [Contact::FREE; LEG_COUNT];
        self.released = [false; LEG_COUNT];
        self.push_left_s = 0.0;
        for j in 0..BELLY_POINTS {
            let w = self.pos + r * self.belly_b[j];
            let (h, n) = self.terrain.height_and_normal(w.x, w.y);
            self.belly[j] = if (h - w.z) * n.z > 0.0 {
                Contact {
                    active: true,
                    anchor: w,
                    normal: n,
                }
            } else {
                Contact::FREE
            };
        }
        self.jac_valid = false;
    }

    /// What an operator does with a robot on its back: pick it up and set it down on its belly
    /// where it lies, facing the way it faced, the legs where they are. The next step solves
    /// the new equilibrium.
    pub fn right_on_belly(&mut self) {
        let (_, _, yaw) = self.rot.euler_angles();
        let fwd = self.rot * Vector3::x();
        // On its back the Euler yaw is off by π; the body's x axis in the ground plane is not.
        let heading = if fwd.x.hypot(fwd.y) > 1e-6 {
            fwd.y.atan2(fwd.x)
        } else {
            yaw
        };
        self.place_on_belly(self.pos.x, self.pos.y, heading);
        let theta = self.theta;
        self.step(&theta, 0.0);
    }

    /// The terrain the plant stands on.
    pub fn terrain(&self) -> &Terrain {
        &self.terrain
    }

    /// The last reported state.
    pub fn state(&self) -> &PlantState {
        &self.state
    }

    /// Fault injection: an external force on the body centre for `duration_s` of simulated time
    /// (steps advance it by their `dt_s`). Large pushes make toes slip.
    pub fn push_body(&mut self, force_world_n: Vector3<f64>, duration_s: f64) {
        self.push_force_n = force_world_n;
        self.push_left_s = duration_s.max(0.0);
    }

    /// Change the toe/ground and belly/ground friction coefficient.
    pub fn set_friction(&mut self, mu: f64) {
        self.mu = mu.max(0.0);
    }

    /// Quasi-static step: the new equilibrium for these (true) leg angles.
    pub fn step(&mut self, true_leg_angle_rad: &[f64; LEG_COUNT], dt_s: f64) -> &PlantState {
        self.theta = *true_leg_angle_rad;
        let pushing = self.push_left_s > 0.0;
        let mut converged = true;
        let mut iterations = 0;
        let mut residual = 0.0;
        let mut slipping = [false; LEG_COUNT];
        self.released = [false; LEG_COUNT];
        for pass in 0..MAX_PASSES {
            let (ok, it, res) = self.solve(pushing);
            self.passes += 1;
            converged &= ok;
            iterations += it;
            residual = res;
            if pass + 1 == MAX_PASSES || !self.update_contacts(&mut slipping) {
                break;
            }
        }
        if pushing {
            self.push_left_s -= dt_s;
        }
        if !converged {
            self.state.failures += 1;
        }
        self.fill_state(converged, iterations, residual, slipping);
        &self.state
    }
}

/// Compression-only spring of stiffness k at compression c, with its onset smoothed over
/// `SMOOTH_M` so the energy is C² and Newton does not chatter across the contact kink:
/// force k·c²/(2δ) for 0 ≤ c ≤ δ, k·(c − δ/2) beyond (the same as a linear spring whose rest
/// length is δ/2 = 0.25 mm shorter). Returns (energy, force).
fn unilateral(k: f64, c: f64) -> (f64, f64) {
    if c <= 0.0 {
        (0.0, 0.0)
    } else if c < SMOOTH_M {
        (
            k * c * c * c / (6.0 * SMOOTH_M),
            k * c * c / (2.0 * SMOOTH_M),
        )
    } else {
        let e0 = k * SMOOTH_M * SMOOTH_M / 6.0;
        let d = c - SMOOTH_M;
        (
            e0 + k * SMOOTH_M / 2.0 * d + 0.5 * k * d * d,
            k * (c - SMOOTH_M / 2.0),
        )
    }
}

/// Commanded toe direction of a leg at angle θ, body frame.
pub(crate) fn leg_dir_b(theta: f64) -> Vector3<f64> {
    let (s, c) = theta.sin_cos();
    Vector3::new(s, 0.0, -c)
}

/// Angle wrapped to (−π, π].
pub(crate) fn wrap(a: f64) -> f64 {
    if (-PI..=PI).contains(&a) {
        a
    } else {
        (a + PI).rem_euclid(TAU) - PI
    }
}

/// Angles of a simple alternating-tripod Buehler clock (duty 0.5), unwrapped: the stance sweeps
/// from +sweep/2 to −sweep/2, the swing recirculates the leg forward over the top. Used by the
/// walking test.
pub fn tripod_clock_angles(t_s: f64, period_s: f64, sweep_rad: f64) -> [f64; LEG_COUNT] {
    std::array::from_fn(|k| {
        let shift = if hexd_core::model::TRIPODS[0].contains(&k) {
            0.0
        } else {
            0.5
        };
        let ph = t_s / period_s + shift;
        let cycles = ph.floor();
        let p = ph - cycles;
        let a = if p < 0.5 {
            sweep_rad / 2.0 - sweep_rad * (p / 0.5)
        } else {
            -sweep_rad / 2.0 - (TAU - sweep_rad) * ((p - 0.5) / 0.5)
        };
        a - TAU * cycles
    })
}
