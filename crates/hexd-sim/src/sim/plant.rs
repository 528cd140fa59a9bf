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

use super::terrain::Terrain;
use hexd_core::config::{Config, LEG_COUNT, default_legs};
use nalgebra::{Matrix3, Matrix6, UnitQuaternion, Vector3, Vector6};
use std::f64::consts::{PI, TAU};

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

    // ---- model ---------------------------------------------------------------------------------

    fn leg_terms(&self, r_b: &Vector3<f64>, theta: f64) -> LegTerms {
        self.spring.terms(r_b, theta)
    }

    /// Wrench on the body (force, moment about the body centre; world frame) and total energy.
    fn eval(&self, pos: &Vector3<f64>, r: &Matrix3<f64>, pushing: bool) -> (Vector6<f64>, f64) {
        let mg = self.mass_kg * self.gravity_m_s2;
        let mut f = Vector3::new(0.0, 0.0, -mg);
        let mut m = Vector3::zeros();
        let mut e = mg * pos.z;
        if pushing {
            f += self.push_force_n;
            e -= self.push_force_n.dot(pos);
        }
        for k in 0..LEG_COUNT {
            let c = &self.toes[k];
            if !c.active {
                continue;
            }
            let rel = c.anchor - pos;
            let r_b = r.tr_mul(&rel) - self.hips_b[k];
            let t = self.leg_terms(&r_b, self.theta[k]);
            let fw = r * t.grad_b;
            f += fw;
            m += rel.cross(&fw);
            e += t.energy;
        }
        for k in 0..LEG_COUNT {
            if let Some((arm, fw, et)) = self.free_toe_contact(k, pos, r, self.theta[k]) {
                f += fw;
                m += arm.cross(&fw);
                e += et;
            }
        }
        for (j, b) in self.belly_b.iter().enumerate() {
            let arm = r * b;
            let w = pos + arm;
            let (h, n) = self.terrain.height_and_normal(w.x, w.y);
            let pen = (h - w.z) * n.z;
            let mut fb = Vector3::zeros();
            if pen > 0.0 {
                let (eb, f) = unilateral(self.k_belly, pen);
                fb += n * f;
                e += eb;
            }
            let c = &self.belly[j];
            if c.active {
                let u = w - c.anchor;
                let ut = u - c.normal * u.dot(&c.normal);
                fb -= ut * self.k_belly;
                e += 0.5 * self.k_belly * ut.norm_squared();
            }
            f += fb;
            m += arm.cross(&fb);
        }
        (Vector6::new(f.x, f.y, f.z, m.x, m.y, m.z), e)
    }

    /// A free toe whose rest point is in the ground (it is touching down during this solve, or
    /// dragging out after lift-off): frictionless normal spring at the radial stiffness, until the
    /// outer loop pins it. Returns (arm from the body centre, force on the body, energy).
    fn free_toe_contact(
        &self,
        k: usize,
        pos: &Vector3<f64>,
        r: &Matrix3<f64>,
        theta: f64,
    ) -> Option<(Vector3<f64>, Vector3<f64>, f64)> {
        if self.toes[k].active || self.released[k] {
            return None;
        }
        let dir = r * leg_dir_b(theta);
        let arm = r * self.hips_b[k] + dir * self.leg_length_m;
        let w = pos + arm;
        let (h, n) = self.terrain.height_and_normal(w.x, w.y);
        let pen = (h - w.z) * n.z;
        // Only a leg pointing into the ground touches it (RHex legs recirculate over the top).
        if pen <= 0.0 || dir.dot(&n) >= 0.0 {
            return None;
        }
        let (et, ft) = unilateral(self.k_radial, pen);
        Some((arm, n * ft, et))
    }

    /// Load torque (+θ direction) of a free toe's touch-down spring, N·m.
    fn free_toe_torque(&self, k: usize, r: &Matrix3<f64>, theta: f64) -> Option<f64> {
        let (arm, fw, _) = self.free_toe_contact(k, &self.pos, r, theta)?;
        let lever = arm - r * self.hips_b[k];
        let axis = -(r * Vector3::y());
        Some(lever.cross(&fw).dot(&axis))
    }

    fn residual(&self, w: &Vector6<f64>) -> f64 {
        let l = self.leg_length_m;
        (w[0] * w[0]
            + w[1] * w[1]
            + w[2] * w[2]
            + (w[3] * w[3] + w[4] * w[4] + w[5] * w[5]) / (l * l))
            .sqrt()
    }

    fn jacobian(
        &self,
        pos: &Vector3<f64>,
        rot: &UnitQuaternion<f64>,
        w0: &Vector6<f64>,
        pushing: bool,
    ) -> Matrix6<f64> {
        let mut j = Matrix6::zeros();
        let r0 = rot.to_rotation_matrix().into_inner();
        for i in 0..3 {
            let mut p = *pos;
            p[i] += FD_EPS;
            let (w, _) = self.eval(&p, &r0, pushing);
            j.set_column(i, &((w - w0) / FD_EPS));
        }
        for i in 0..3 {
            let mut om = Vector3::zeros();
            om[i] = FD_EPS;
            let r = (UnitQuaternion::new(om) * rot)
                .to_rotation_matrix()
                .into_inner();
            let (w, _) = self.eval(pos, &r, pushing);
            j.set_column(3 + i, &((w - w0) / FD_EPS));
        }
        j
    }

    /// Newton solve of the body equilibrium from the current pose. Returns (converged, iterations,
    /// residual).
    fn solve(&mut self, pushing: bool) -> (bool, u32, f64) {
        let mut r = self.rot.to_rotation_matrix().into_inner();
        let (mut w, mut e) = self.eval(&self.pos, &r, pushing);
        self.evals += 1;
        let mut res = self.residual(&w);
        let mut iters = 0;
        // Trust radius (fraction of the step clamp): shrinks when successive steps reverse, which
        // is Newton bouncing between the two sides of a contact switch or over a ridge.
        let mut trust = 1.0;
        let mut d_prev = Vector6::<f64>::zeros();
        while res > self.tol_n {
            if iters >= MAX_ITERS {
                return (false, iters, res);
            }
            iters += 1;
            let fresh = !self.jac_valid;
            if fresh {
                self.jac = self.jacobian(&self.pos, &self.rot, &w, pushing);
                self.jac_valid = true;
                self.jacobians += 1;
                self.evals += 6;
            }
            // Stiffness H ≈ −J (symmetrised), Levenberg-regularised until positive definite.
            let h = (self.jac + self.jac.transpose()) * -0.5;
            let lambda = 1e-9 * h.trace().abs() + 1e-6;
            let mut hh = h;
            for i in 0..6 {
                hh[(i, i)] += lambda;
            }
            let mut d = match hh.cholesky() {
                Some(ch) => ch.solve(&w),
                None => {
                    // Indefinite (e.g. the body tipping over an edge): Newton on |H| — each
                    // eigen-direction scaled by the magnitude of its curvature, so negative
                    // curvature is followed downhill instead of uphill.
                    let eig = h.symmetric_eigen();
                    let big = eig.eigenvalues.amax();
                    let floor = 1e-3 * big + 1.0;
                    let mut x = eig.eigenvectors.tr_mul(&w);
                    for i in 0..6 {
                        x[i] /= eig.eigenvalues[i].abs().max(floor);
                    }
                    eig.eigenvectors * x
                }
            };
            let tn = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let rn = (d[3] * d[3] + d[4] * d[4] + d[5] * d[5]).sqrt();
            let scale = (trust * MAX_STEP_M / tn.max(1e-300))
                .min(trust * MAX_STEP_RAD / rn.max(1e-300))
                .min(1.0);
            d *= scale;
            if d.dot(&d_prev) < -0.5 * d.norm() * d_prev.norm() {
                trust *= 0.3;
                d *= 0.3;
            }
            d_prev = d;
            let slope = w.dot(&d); // −dE/ds at s = 0 (> 0 for a descent direction)
            let mut s = 1.0;
            let mut accepted = false;
            for _ in 0..12 {
                let p2 = self.pos + Vector3::new(d[0], d[1], d[2]) * s;
                let q2 = UnitQuaternion::new(Vector3::new(d[3], d[4], d[5]) * s) * self.rot;
                let r2 = q2.to_rotation_matrix().into_inner();
                let (w2, e2) = self.eval(&p2, &r2, pushing);
                self.evals += 1;
                let res2 = self.residual(&w2);
                if e2 <= e - 1e-4 * s * slope || res2 < 0.5 * res {
                    let slow = res2 > 0.3 * res;
                    self.pos = p2;
                    self.rot = q2;
                    r = r2;
                    w = w2;
                    e = e2;
                    res = res2;
                    accepted = true;
                    if slow && !fresh {
                        // The cached Jacobian is stale: refresh it next iteration.
                        self.jac_valid = false;
                    }
                    break;
                }
                s *= 0.5;
            }
            if !accepted {
                if fresh {
                    return (false, iters, res);
                }
                self.jac_valid = false;
            }
        }
        let _ = r;
        (true, iters, res)
    }

    /// Lift-off, touch-down and slip at the current pose. Returns whether anything changed.
    fn update_contacts(&mut self, slipping: &mut [bool; LEG_COUNT]) -> bool {
        let r = self.rot.to_rotation_matrix().into_inner();
        let mut changed = false;
        for k in 0..LEG_COUNT {
            let hip_w = self.pos + r * self.hips_b[k];
            let dir_w = r * leg_dir_b(self.theta[k]);
            let rest = hip_w + dir_w * self.leg_length_m;
            let (h_rest, n_rest) = self.terrain.height_and_normal(rest.x, rest.y);
            let c = self.toes[k];
            if c.active {
                let r_b = r.tr_mul(&(c.anchor - hip_w));
                let t = self.leg_terms(&r_b, self.theta[k]);
                let f = r * t.grad_b;
                let fn_ = f.dot(&c.normal);
                // Lift-off: the leg would be in tension, the ground would have to pull (the
                // bending spring lifts the toe as the leg rotates away in swing), or the leg has
                // rotated absurdly far from its toe.
                let rotated_away = (t.tau_nm / self.kappa).abs() > MAX_BEND_RAD;
                if fn_ <= 0.0
                    && !rotated_away
                    && t.rho_m <= self.leg_length_m
                    && dir_w.dot(&n_rest) < 0.0
                    && rest.z < h_rest
                {
                    // The bending spring lifts the toe but its rest point is still in the ground:
                    // the unloaded toe slides to where the leg puts it (slip at zero normal force).
                    let (anchor, normal) = self.ground_along_normal(&rest, h_rest, &n_rest);
                    self.toes[k].anchor = anchor;
                    self.toes[k].normal = normal;
                    slipping[k] = true;
                    changed = true;
                    self.events[3] += 1;
                    continue;
                }
                if rotated_away || fn_ <= 0.0 {
                    self.toes[k].active = false;
                    self.released[k] = true;
                    self.events[1] += 1;
                    self.jac_valid = false;
                    changed = true;
                    continue;
                }
                let ft = f - c.normal * fn_;
                let ftn = ft.norm();
                let limit = self.mu * fn_;
                if ftn > limit * (1.0 + 1e-9) + 1e-9 {
                    let tdir = ft / ftn;
                    let k_eff = self.leg_directional_stiffness(&r.tr_mul(&tdir), &r_b, t.rho_m);
                    let dist = (ftn - SLIP_TARGET * limit) / k_eff;
                    let a = c.anchor - tdir * dist;
                    let (h, n) = self.terrain.height_and_normal(a.x, a.y);
                    self.toes[k].anchor = Vector3::new(a.x, a.y, h);
                    self.toes[k].normal = n;
                    slipping[k] = true;
                    changed = true;
                    self.events[2] += 1;
                }
            } else if !self.released[k] && dir_w.dot(&n_rest) < 0.0 && rest.z <= h_rest {
                let (anchor, normal) = self.ground_along_normal(&rest, h_rest, &n_rest);
                self.toes[k] = Contact {
                    active: true,
                    anchor,
                    normal,
                };
                self.jac_valid = false;
                changed = true;
                self.events[0] += 1;
            }
        }
        for j in 0..BELLY_POINTS {
            let w = self.pos + r * self.belly_b[j];
            let (h, n) = self.terrain.height_and_normal(w.x, w.y);
            let pen = (h - w.z) * n.z;
            let c = self.belly[j];
            if c.active {
                if pen <= 0.0 {
                    self.belly[j].active = false;
                    self.jac_valid = false;
                    changed = true;
                    continue;
                }
                let u = w - c.anchor;
                let ut = u - c.normal * u.dot(&c.normal);
                let ftn = self.k_belly * ut.norm();
                let limit = self.mu * unilateral(self.k_belly, pen).1;
                if ftn > limit * (1.0 + 1e-9) + 1e-9 {
                    // Slide the anchor toward the point until |F_t| = μ·F_n (a hair below).
                    self.belly[j].anchor += ut * (1.0 - SLIP_TARGET * limit / ftn);
                    changed = true;
                }
            } else if pen > 0.0 {
                self.belly[j] = Contact {
                    active: true,
                    anchor: w,
                    normal: n,
                };
                self.jac_valid = false;
                changed = true;
                self.events[4] += 1;
            }
        }
        changed
    }

    /// [`ground_along_normal`] on this plant's terrain.
    fn ground_along_normal(
        &self,
        p: &Vector3<f64>,
        h: f64,
        n: &Vector3<f64>,
    ) -> (Vector3<f64>, Vector3<f64>) {
        ground_along_normal(&self.terrain, p, h, n)
    }

    /// Stiffness of a pinned leg against a toe displacement along unit `t_b` (body frame).
    fn leg_directional_stiffness(&self, t_b: &Vector3<f64>, r_b: &Vector3<f64>, rho: f64) -> f64 {
        self.spring.directional_stiffness(t_b, r_b, rho)
    }

    fn fill_state(
        &mut self,
        converged: bool,
        iterations: u32,
        residual: f64,
        slipping: [bool; LEG_COUNT],
    ) {
        let r = self.rot.to_rotation_matrix().into_inner();
        for k in 0..LEG_COUNT {
            let c = self.toes[k];
            let (force, tau, stiff) = if c.active {
                let hip_w = self.pos + r * self.hips_b[k];
                let t = self.leg_terms(&r.tr_mul(&(c.anchor - hip_w)), self.theta[k]);
                (r * t.grad_b, t.tau_nm, -self.kappa)
            } else if let Some(tau) = self.free_toe_torque(k, &r, self.theta[k]) {
                // Touch-down/drag spring of a free toe: its force and torque are real loads.
                let (_, fw, _) = self
                    .free_toe_contact(k, &self.pos, &r, self.theta[k])
                    .unwrap_or((Vector3::zeros(), Vector3::zeros(), 0.0));
                let e = 1e-6;
                let tp = self
                    .free_toe_torque(k, &r, self.theta[k] + e)
                    .unwrap_or(tau);
                let tm = self
                    .free_toe_torque(k, &r, self.theta[k] - e)
                    .unwrap_or(tau);
                (fw, tau, (tp - tm) / (2.0 * e))
            } else {
                (Vector3::zeros(), 0.0, 0.0)
            };
            let s = &mut self.state;
            s.toe_force_world_n[k] = force;
            s.hip_load_torque_nm[k] = tau;
            s.hip_load_stiffness_nm_per_rad[k] = stiff;
            s.contact[k] = c.active;
        }
        let mut belly_fz = 0.0;
        let mut touching = false;
        for b in &self.belly_b {
            let w = self.pos + r * b;
            let (h, n) = self.terrain.height_and_normal(w.x, w.y);
            let pen = (h - w.z) * n.z;
            if pen > 0.0 {
                touching = true;
                belly_fz += unilateral(self.k_belly, pen).1 * n.z;
            }
        }
        for (j, c) in self.belly.iter().enumerate() {
            if c.active {
                let w = self.pos + r * self.belly_b[j];
                let u = w - c.anchor;
                let ut = u - c.normal * u.dot(&c.normal);
                belly_fz -= self.k_belly * ut.z;
            }
        }
        let (roll, pitch, yaw) = self.rot.euler_angles();
        let s = &mut self.state;
        s.body_position_m = self.pos;
        s.body_rpy_rad = [roll, pitch, yaw];
        s.slipping = slipping;
        s.belly_force_n = belly_fz;
        s.converged = converged;
        s.iterations = iterations;
        s.residual = residual;
        s.body_up = !touching;
        s.distance_travelled_m = self.pos.x - self.start_x_m;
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

#[cfg(test)]
mod tests {
    use super::*;
    use hexd_core::config::TerrainSpec;

    /// Sit → stand (1.5 s) → hold (0.5 s) → ease into the tripod start (0.5 s) → walk (1 s
    /// period).
    fn stand_then_walk_angles(t: f64, sit: f64) -> [f64; LEG_COUNT] {
        if t < 1.5 {
            [sit * (1.0 - t / 1.5); LEG_COUNT]
        } else if t < 2.0 {
            [0.0; LEG_COUNT]
        } else if t < 2.5 {
            let a = tripod_clock_angles(0.0, 1.0, 0.7);
            let f = (t - 2.0) / 0.5;
            a.map(|x| x * f)
        } else {
            tripod_clock_angles(t - 2.5, 1.0, 0.7)
        }
    }

    fn cfg_for(terrain: &str) -> Config {
        let mut cfg = Config::default();
        cfg.sim.terrain = terrain.into();
        cfg
    }

    fn plant(terrain: &str) -> Plant {
        let cfg = cfg_for(terrain);
        let t = Terrain::new(&TerrainSpec::parse(terrain).unwrap(), &cfg.sim);
        Plant::new(&cfg, t)
    }

    fn mg() -> f64 {
        let c = Config::default();
        c.robot.mass_kg * c.robot.gravity_m_s2
    }

    /// Ramp all legs from sitting to `target` over 1.5 s at 1 kHz, then hold 0.5 s.
    fn stand_up(p: &mut Plant, target: f64) {
        let sit = Config::default().sit.angle_rad;
        for i in 0..1500 {
            let a = sit + (target - sit) * (i as f64 + 1.0) / 1500.0;
            p.step(&[a; LEG_COUNT], 1e-3);
        }
        for _ in 0..500 {
            p.step(&[target; LEG_COUNT], 1e-3);
        }
    }

    #[test]
    fn sitting_belly_carries_the_weight() {
        let p = plant("flat");
        let s = p.state();
        assert!(s.converged, "{s:?}");
        assert!(s.contact.iter().all(|c| !c), "no toe contact when sitting");
        assert!(
            (s.belly_force_n - mg()).abs() < 1e-3 * mg(),
            "{}",
            s.belly_force_n
        );
        assert!(!s.body_up);
        assert_eq!(s.failures, 0);
    }

    /// A robot on its back (found by the fault campaign: the quasi-static plant can tip a
    /// pitched-up walking robot over) is set down on its belly where it lay, facing the way it
    /// faced, and stands up from there.
    #[test]
    fn a_robot_on_its_back_is_righted_where_it_lies_and_stands() {
        let mut p = plant("flat");
        let yaw = 0.7;
        p.pos = Vector3::new(1.5, -2.0, 0.05);
        p.rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let theta = p.theta;
        p.step(&theta, 0.005);
        let [roll, pitch, _] = p.state().body_rpy_rad;
        assert!(
            roll.cos() * pitch.cos() < 0.0,
            "on its back: {roll} {pitch}"
        );
        let fwd = p.rot * Vector3::x();
        let yaw = fwd.y.atan2(fwd.x);
        let (x, y) = (p.pos.x, p.pos.y);
        p.right_on_belly();
        let s = p.state().clone();
        let [roll, pitch, yaw2] = s.body_rpy_rad;
        assert!(roll.abs() < 1e-6 && pitch.abs() < 1e-6, "{roll} {pitch}");
        assert!((yaw2 - yaw).abs() < 1e-6, "heading kept: {yaw2}");
        assert!((s.body_position_m.x - x).abs() < 1e-3 && (s.body_position_m.y - y).abs() < 1e-3);
        assert!(
            (s.belly_force_n - mg()).abs() < 1e-2 * mg(),
            "on its belly: {s:?}"
        );
        // Stand up from there: legs from sit to straight down.
        let sit = theta[0];
        for i in 1..=400 {
            let a = sit * (1.0 - (i as f64 / 300.0).min(1.0));
            p.step(&[a; LEG_COUNT], 0.005);
        }
        let s = p.state();
        assert!(
            s.converged && s.body_up && s.contact.iter().all(|&c| c),
            "{s:?}"
        );
    }

    #[test]
    fn standing_on_flat_toes_carry_the_weight_with_near_zero_torques() {
        let cfg = cfg_for("flat");
        let t = Terrain::new(&TerrainSpec::Flat, &cfg.sim);
        let p = Plant::new_standing(&cfg, t, &[0.0; LEG_COUNT]);
        let s = p.state();
        assert!(
            s.converged && s.body_up && s.contact.iter().all(|&c| c),
            "{s:?}"
        );
        let fz: f64 = s.toe_force_world_n.iter().map(|f| f.z).sum();
        assert!(
            (fz - mg()).abs() < 0.01 * mg(),
            "Σ Fz = {fz}, m g = {}",
            mg()
        );
        for (k, t) in s.hip_load_torque_nm.iter().enumerate() {
            assert!(t.abs() < 1e-3, "leg {k}: τ = {t} N·m");
        }
        // Hip height = L − compression under m g / 6 per leg (linear radial spring).
        let r = &cfg.robot;
        let h = r.leg_length_m - mg() / 6.0 / r.leg_stiffness_n_per_m;
        assert!(
            (s.body_position_m.z - h).abs() < 1e-5,
            "{} vs {h}",
            s.body_position_m.z
        );
        assert_eq!(s.failures, 0);
    }

    /// Standing up from sitting: the weight moves from the belly to the toes. The toes touch
    /// down one leg length ahead and the body rolls forward over them; the front legs first lift
    /// off again as the nose pitches up about the rear belly edge, so they re-land elsewhere and
    /// the final stance keeps internal forces, bounded by friction (|F_t| ≤ μ·F_n at every toe).
    #[test]
    fn standing_up_from_sitting_moves_the_weight_to_the_toes() {
        let mut p = plant("flat");
        stand_up(&mut p, 0.0);
        let s = p.state().clone();
        assert!(s.converged && s.body_up, "{s:?}");
        assert!(s.contact.iter().all(|&c| c));
        assert_eq!(s.belly_force_n, 0.0);
        let fz: f64 = s.toe_force_world_n.iter().map(|f| f.z).sum();
        assert!(
            (fz - mg()).abs() < 0.01 * mg(),
            "Σ Fz = {fz}, m g = {}",
            mg()
        );
        let mu = Config::default().sim.friction_mu;
        for k in 0..LEG_COUNT {
            let f = s.toe_force_world_n[k];
            let ft = (f.x * f.x + f.y * f.y).sqrt();
            assert!(ft <= mu * f.z * (1.0 + 1e-6), "leg {k}: |Ft| {ft} > μ Fn");
            // Left/right mirror symmetry of the whole history.
            let d = s.hip_load_torque_nm[k] - s.hip_load_torque_nm[(k + 3) % 6];
            assert!(d.abs() < 1e-6, "leg {k}: {:?}", s.hip_load_torque_nm);
        }
        assert!(
            s.distance_travelled_m > 0.1,
            "standing up rolls the body forward"
        );
        assert_eq!(s.failures, 0);
    }

    /// Standing up from sitting on a slope that friction holds (tan 19° = 0.34 < μ = 0.8): the
    /// robot stays where it sat — it rolls forward over its toes as on flat ground, but does not
    /// slide down-slope or yaw.
    #[test]
    fn standing_up_on_a_steep_slope_stays_where_it_sat() {
        for terrain in ["slope:15:0", "slope:19:0"] {
            let mut p = plant(terrain);
            let p0 = p.state().body_position_m;
            let yaw0 = p.state().body_rpy_rad[2];
            stand_up(&mut p, 0.0);
            let s = p.state();
            let d = s.body_position_m - p0;
            let yaw = (s.body_rpy_rad[2] - yaw0).to_degrees();
            assert!(s.converged && s.body_up, "{terrain}: {s:?}");
            assert!(yaw.abs() < 2.0, "{terrain}: yaw {yaw}°");
            assert!(d.y.abs() < 0.02, "{terrain}: Δy {}", d.y);
            assert!(d.x.abs() < 0.25, "{terrain}: Δx {}", d.x);
            assert_eq!(s.failures, 0, "{terrain}");
        }
    }

    #[test]
    fn hip_load_stiffness_matches_a_finite_difference() {
        let cfg = cfg_for("flat");
        let t = Terrain::new(&TerrainSpec::Flat, &cfg.sim);
        let p = Plant::new_standing(&cfg, t, &[0.1; LEG_COUNT]);
        let r = p.rot.to_rotation_matrix().into_inner();
        let k = 2;
        let hip = p.pos + r * p.hips_b[k];
        let r_b = r.tr_mul(&(p.toes[k].anchor - hip));
        let e = 1e-6;
        let d = (p.leg_terms(&r_b, 0.1 + e).tau_nm - p.leg_terms(&r_b, 0.1 - e).tau_nm) / (2.0 * e);
        assert!((d - p.state().hip_load_stiffness_nm_per_rad[k]).abs() < 1e-6 * d.abs());
        // And the force is the gradient of the energy.
        let g = p.leg_terms(&r_b, 0.1).grad_b;
        for i in 0..3 {
            let mut a = r_b;
            let mut b = r_b;
            a[i] += e;
            b[i] -= e;
            let fd = (p.leg_terms(&a, 0.1).energy - p.leg_terms(&b, 0.1).energy) / (2.0 * e);
            assert!((fd - g[i]).abs() < 1e-4, "component {i}: {fd} vs {}", g[i]);
        }
    }

    /// Slope α = 19°, all θ = 0, stance constructed with the body parallel to the slope and every
    /// toe pinned straight below its hip (along the slope normal).
    ///
    /// Hand derivation (slope frame: s up-slope, n along the normal, small angles). Let u be the
    /// body's slide along s and β its extra nose-up pitch relative to the slope. The toe of leg k
    /// sits r_s = −u ahead of its hip (same for all legs to first order), hip height
    /// h_k = h̄ + x_k·β. The massless leg's load torque is the moment of its toe force about the
    /// hip: τ_k = r_s·F_n,k + h_k·F_s,k (exact for a force at the toe; the y axis is shared by
    /// body and slope). Summing and using Σ F_s = m g sin α, Σ F_n = m g cos α, Σ x_k = 0:
    ///   M ≡ Σ τ_k = m g (h̄ sin α + r_s cos α)                                  (1)
    /// Bending: τ_k = κ (ψ_k − β) with the toe angle from the normal ψ_k = r_s/h̄, so on average
    ///   r_s = h̄ (M/(6κ) + β).                                                    (2)
    /// Pitch (moment about the centre): the toe forces at depth h̄ below the centre and the toe
    /// offsets r_s give −h̄ m g sin α − r_s m g cos α − Σ x_k F_n,k = 0 with
    /// F_n,k = k_r (L − h_k) ⇒ Σ x_k F_n,k = −k_r β Σ x_k², so
    ///   β = M / (k_r Σ x_k²).                                                     (3)
    /// (1)–(3): M = m g h̄ sin α / (1 − m g cos α · h̄ · (1/(6κ) + 1/(k_r Σx²))), with
    /// h̄ = L − m g cos α /(6 k_r) (mean radial compression). The naive h̄·m g sin α is ~8 % low
    /// for X-RHex: the load shifting to the downhill legs pitches the body nose-up, tilting the
    /// legs and adding the r_s·m g cos α lever.
    #[test]
    fn slope_19_hip_torques_match_the_hand_derived_moment_balance() {
        let cfg = cfg_for("slope:19:0");
        let t = Terrain::new(&TerrainSpec::parse("slope:19:0").unwrap(), &cfg.sim);
        let p = Plant::new_standing(&cfg, t, &[0.0; LEG_COUNT]);
        let s = p.state();
        assert!(s.converged && s.contact.iter().all(|&c| c), "{s:?}");
        assert!(s.slipping.iter().all(|&x| !x));
        let r = &cfg.robot;
        let a = 19f64.to_radians();
        let w = mg();
        let kappa = r.leg_bending_stiffness_n_per_m * r.leg_length_m.powi(2);
        let sx2: f64 = cfg.legs.iter().map(|l| l.hip_x_m * l.hip_x_m).sum();
        let hbar = r.leg_length_m - w * a.cos() / (6.0 * r.leg_stiffness_n_per_m);
        let c = 1.0 / (6.0 * kappa) + 1.0 / (r.leg_stiffness_n_per_m * sx2);
        let m_pred = w * hbar * a.sin() / (1.0 - w * a.cos() * hbar * c);
        let m_sim: f64 = s.hip_load_torque_nm.iter().sum();
        println!(
            "slope 19: Σ τ sim {m_sim:.4} hand {m_pred:.4} N·m, rpy {:?}",
            s.body_rpy_rad
        );
        assert!(
            (m_sim - m_pred).abs() < 0.05 * m_pred,
            "Σ τ sim {m_sim:.4} vs hand {m_pred:.4} N·m (naive {:.4})",
            w * hbar * a.sin()
        );
        // Every leg pushes the same way (ground holds the toes up-slope): τ_k > 0, and the motors
        // must supply −τ_k.
        assert!(s.hip_load_torque_nm.iter().all(|&t| t > 0.0));
        // Body pitched nose-up (pitch < 0 in our convention) by about the slope plus β.
        let beta = m_pred / (r.leg_stiffness_n_per_m * sx2);
        assert!(
            (s.body_rpy_rad[1] + a + beta).abs() < 0.2 * beta,
            "{:?}",
            s.body_rpy_rad
        );
    }

    #[test]
    fn rocks_stand_shows_internal_forces() {
        for seed in [1u64, 2, 3] {
            let name = format!("rocks:{seed}");
            let mut p = plant(&name);
            stand_up(&mut p, 0.0);
            let s = p.state();
            assert!(s.converged, "{name}: {s:?}");
            let n_contact = s.contact.iter().filter(|&&c| c).count();
            assert!(n_contact >= 3, "{name}: {:?}", s.contact);
            let max = s
                .hip_load_torque_nm
                .iter()
                .cloned()
                .fold(f64::MIN, f64::max);
            let min = s
                .hip_load_torque_nm
                .iter()
                .cloned()
                .fold(f64::MAX, f64::min);
            assert!(
                max > 0.05 && min < -0.05,
                "{name}: legs fight: τ = {:?}",
                s.hip_load_torque_nm
            );
            let fz: f64 = s.toe_force_world_n.iter().map(|f| f.z).sum::<f64>() + s.belly_force_n;
            assert!((fz - mg()).abs() < 0.01 * mg(), "{name}: {fz}");
        }
    }

    #[test]
    fn slip_with_low_friction_not_with_high() {
        let mut slipped = [false; 2];
        for (i, mu) in [0.2, 1.0].into_iter().enumerate() {
            let mut cfg = cfg_for("slope:19:0");
            cfg.sim.friction_mu = mu;
            let t = Terrain::new(&TerrainSpec::parse("slope:19:0").unwrap(), &cfg.sim);
            let mut p = Plant::new_standing(&cfg, t, &[0.0; LEG_COUNT]);
            let x0 = p.state().body_position_m.x;
            for _ in 0..200 {
                slipped[i] |= p.step(&[0.0; LEG_COUNT], 1e-3).slipping.iter().any(|&s| s);
            }
            let dx = p.state().body_position_m.x - x0;
            if mu < 0.3 {
                assert!(slipped[i], "μ = {mu} must slip");
                assert!(dx < -0.01, "μ = {mu}: body slides downhill, dx = {dx}");
            } else {
                assert!(!slipped[i], "μ = {mu} must hold");
                assert!(dx.abs() < 1e-6, "dx = {dx}");
            }
        }
    }

    #[test]
    fn push_makes_toes_slip() {
        let mut p = plant("flat");
        stand_up(&mut p, 0.0);
        let y0 = p.state().body_position_m.y;
        p.push_body(Vector3::new(0.0, 1.2 * 0.8 * mg(), 0.0), 0.05);
        let mut slipped = false;
        for _ in 0..50 {
            slipped |= p.step(&[0.0; LEG_COUNT], 1e-3).slipping.iter().any(|&s| s);
        }
        assert!(slipped);
        assert!(p.state().body_position_m.y - y0 > 0.005);
        // Push over: the robot stays where it slid.
        let y1 = p.step(&[0.0; LEG_COUNT], 1e-3).body_position_m.y;
        assert!(p.step(&[0.0; LEG_COUNT], 1e-3).slipping.iter().all(|&s| !s));
        assert!(y1 - y0 > 0.005);
    }

    #[test]
    fn raised_leg_lifts_off_and_the_others_carry_the_weight() {
        let mut p = plant("flat");
        stand_up(&mut p, 0.0);
        let mut a = [0.0; LEG_COUNT];
        for i in 0..300 {
            a[0] = 1.5 * (i as f64 + 1.0) / 300.0;
            p.step(&a, 1e-3);
        }
        let s = p.state();
        assert!(s.converged && s.body_up, "{s:?}");
        assert!(!s.contact[0]);
        assert!(s.contact[1..].iter().all(|&c| c));
        assert_eq!(s.hip_load_torque_nm[0], 0.0);
        let fz: f64 = s.toe_force_world_n.iter().map(|f| f.z).sum();
        assert!((fz - mg()).abs() < 0.01 * mg());
    }

    #[test]
    fn identical_inputs_give_bit_identical_states() {
        let run = || {
            let mut p = plant("rubble:5");
            let mut trace = Vec::new();
            for i in 0..3000 {
                let a = stand_then_walk_angles(i as f64 * 1e-3, Config::default().sit.angle_rad);
                let s = p.step(&a, 1e-3);
                trace.push(format!("{s:?}"));
            }
            trace
        };
        assert_eq!(run(), run());
    }

    #[test]
    fn walking_tripods_move_the_body_forward() {
        let mut p = plant("flat");
        let sit = Config::default().sit.angle_rad;
        for i in 0..6500 {
            p.step(&stand_then_walk_angles(i as f64 * 1e-3, sit), 1e-3);
        }
        let s = p.state();
        // 4 s of walking at 1 s per stride: each stance sweeps 0.7 rad, ≈ 2·L·sin(0.35) ≈ 0.12 m
        // of hip travel per half stride.
        let d_walk = s.distance_travelled_m;
        assert!(d_walk > 0.5, "distance {d_walk}");
        assert!(s.body_up, "{s:?}");
        assert_eq!(s.failures, 0, "{s:?}");
    }
}
