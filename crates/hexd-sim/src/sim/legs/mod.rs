//! Massless compliant legs as force elements on a rigid body (`sim.leg_model = "massless"`, the
//! dynamic plant's cheap leg model; see `src/sim/dynamic/` for where it sits). Pure (no I/O,
//! no clocks), deterministic.
//!
//! # Model
//! Per leg k, hip at `hips_b[k]` in the body frame, hip axis a = body −y:
//! - **Hip rotor** (the only leg DOF): the hip angle θ relative to the body, with the inertia
//!   J = J_rotor·N² + `leg_inertia_kg_m2` (the rotor's reflected inertia as armature, plus the
//!   leg's own inertia about the hip) and viscous friction b:
//!   `J·θ̈ = τ_motor + τ_load + τ_gravity − b·θ̇`, integrated semi-implicitly (new velocity first,
//!   then the angle with it; the damping and the test hip lock implicitly). Every torque on the
//!   rotor except τ_load and τ_gravity is internal: its reaction −τ·a acts on the body.
//!   The rotor's coupling to the body's own rotation about a is neglected (the rotor spins at N
//!   times the leg rate, so its absolute angular momentum is J_rotor·N²·θ̇ to within 1/N; the
//!   legs' 0.5 g·m² is 0.2 % of the body's pitch inertia).
//! - **Leg** (massless beyond the hip): the quasi-static plant's compliant leg
//!   ([`LegSpring`]: radial spring k_r about L, bending torsion spring κ = k_b·L², stiff
//!   out-of-plane spring k_y), plus the radial damper c_r = `leg_damping_n_s_per_m` on the
//!   radial rate ρ̇ and an out-of-plane damper of the same damping ratio,
//!   c_y = c_r·√(k_y/k_r) (the multibody leg is rigid out of plane; the undamped stiff spring
//!   alone would ring). The leg's weight (a rod and a toe, the multibody leg's masses) acts at
//!   its centre of mass along d(θ): its moment about a on the rotor, the rest on the body.
//! - **Toe contact** with the [`Terrain`] (height and normal, no collider): a free toe sits at
//!   its rest point hip + L·d(θ); when that point reaches the ground with the leg pointing into
//!   it (d·n < 0) the toe is pinned at the nearest ground point
//!   ([`ground_along_normal`], as the quasi-static plant), and when its path came down through
//!   the surface in the last update it is pinned where it entered, whichever way the leg points
//!   (a toe on the far flank of a rock the shaft reaches over). A pinned toe is a stick/slip Coulomb
//!   anchor: the ground force on it is F = ∂E/∂r + damping (r = anchor − hip); it lifts off when
//!   the spring's normal force F·n ≤ 0 (or the leg has rotated > [`MAX_BEND_RAD`] from its toe);
//!   when |F_t| > μ·F_n the anchor slides so that F_t returns along itself to 0.99·μ·F_n at
//!   the leg's tangential stiffness (a return mapping), re-projected onto the ground; and the force applied is always
//!   inside the friction cone (tangential part clamped to μ·F_n, the dampers never make the
//!   ground pull). The bending and out-of-plane springs are the tangential compliance.
//! - **Body wrench**: the leg is massless, so the body feels the ground force F at the toe,
//!   less the moment about a that the bending spring passes to the rotor (τ_load·a with
//!   τ_load = κ·(φ − θ) = ((toe − hip) × F)·a, the quasi-static plant's load torque).
//!
//! A step evaluates the contacts and forces at the state at the start of the step, updates the
//! rotors, and returns the wrench for the rigid-body step (semi-implicit Euler overall; every
//! mode is resolved at 1 kHz: rotor on the bending spring ≈ 90 rad/s, body on six legs' lateral
//! springs ≈ 160 rad/s, the test hip lock is implicit).
//!
//! # Boulders (`boulders:`, `src/sim/boulders.rs`)
//! - **Toe**: the same anchor, on the boulders' shapes instead of a height: a rest point is in
//!   the ground when it is in the ground solid (below the plane or inside a boulder, parry's
//!   `contains_point`); a toe that comes in is pinned where its path entered the solid
//!   (bisection), projected onto the surface there (parry's `project_point`: the face it came
//!   through, that face's outward normal), else at the surface point nearest its rest point. A
//!   slipping anchor slides in its tangent plane and is re-projected onto the nearest surface;
//!   where that turns more than 45° from the surface it left (or lies farther than the slide),
//!   it crossed a face or an edge: into the rock the face holds the toe, into the air past an
//!   edge it lets go, unless the leg's rest point is still in the rock (the leg presses on),
//!   when the toe follows the edge round (letting go there would leave the free leg inside the
//!   rock). An unloaded toe whose rest point is in the rock slides to its nearest surface
//!   point unless a face turned > 45° stands in the way.
//! - **Shaft**: the leg from the hip to [`SHAFT_TOE_GAP_M`] short of the toe (the anchor when
//!   pinned, the rest point when free) is a capsule of radius [`LEG_RADIUS_M`], tested against
//!   the boulders near it (the boulders' spatial hash and bounding boxes, then parry's
//!   `query::contact`; only on `boulders:`, so every other terrain is untouched). Per boulder it
//!   penetrates by δ along the boulder's outward normal n, at the point p midway between the
//!   two deepest points, with v the shaft's velocity there (the body's motion plus the rotor's
//!   θ̇ about the hip axis a):
//!   - normal: F_n = max(0, k_s·(δ − s) − c_s·(v·n)), with the slack s = 0 for a contact that
//!     grew from nothing; one that appears deeper than [`SHAFT_NEW_DEPTH_M`] (a leg placed in a
//!     rock) keeps the excess as slack, let go at [`SHAFT_PUSH_OUT_M_S`], so it is pushed out
//!     over a few tens of milliseconds instead of with k_s·δ at once;
//!   - friction: an elastic-plastic bristle z in the tangent plane (carried from step to step
//!     while the same boulder is touched, z ← z + v_t·h), F_t = −k_s·z − c_s·v_t, the bristle
//!     shortened to |k_s·z| ≤ μ·F_n and F_t clamped to the cone |F_t| ≤ μ·F_n: the shaft sticks
//!     on an edge, and slides along a face at Coulomb's force.
//!
//!   The shaft is rigid on the rotor: F acts on the body at p, its moment about the hip axis
//!   τ = ((p − hip) × F)·a on the rotor as load torque (reported with the toe's), the rest of
//!   its moment on the body. So a leg swung into a face stops there, a shaft on an edge carries
//!   its share of the body, and the drives see that load.
//! - **Stiffness**: k_s = [`SHAFT_STIFFNESS_N_PER_M`] = 5·10⁴ N/m, c_s =
//!   [`SHAFT_DAMPING_N_S_PER_M`] = 100 N·s/m: about the multibody toe's contact (10 g at
//!   300 Hz ≈ 3.5·10⁴ N/m) and 12× the leg's bending stiffness, so the motor's stall torque
//!   (13.3 N·m) at 0.1 m sinks the shaft 2.7 mm, well inside its 1 cm radius. Explicit at the
//!   step start (like the toe's forces), it is stable at the plant's steps: at the shaft's far
//!   end (0.15 m) it is a torsion spring k_s·s² = 1125 N·m/rad on the rotor's
//!   J = J_rotor·N² + J_leg = 0.0147 kg·m², ω = 277 rad/s, h·ω = 0.28 at 1 kHz and 0.55 at
//!   500 Hz (semi-implicit Euler is stable below 2), damping ratio 0.28 and h·c_s·s²/J = 0.15;
//!   the 9 kg body on six shafts ≈ 190 rad/s.
//!
//! # Files
//! This file holds the legs' types, their rotors' step, their report and energy; `contacts.rs`
//! the toes' touch-down, lift-off and Coulomb slip (the anchors), `shafts.rs` the shafts'
//! penalty contacts with boulders.

use nalgebra::{Matrix2, UnitQuaternion, Vector2, Vector3};

use super::boulders::{Boulders, LEG_RADIUS_M, SHAFT_TOE_GAP_M};
use super::plant::{LegSpring, ground_along_normal, leg_dir_b};
use super::terrain::Terrain;
use hexd_core::config::{Config, LEG_COUNT};

mod contacts;
mod shafts;

/// A pinned leg whose hip angle is this far from its toe's angle has rotated away (lift-off),
/// rad (the quasi-static plant's bound).
pub const MAX_BEND_RAD: f64 = 1.0;
/// A slipping anchor is re-pinned where its tangential force is this fraction of μ·F_n.
const SLIP_TARGET: f64 = 0.99;

/// The rigid body's kinematics the legs need (world frame; centre of mass = body origin).
#[derive(Debug, Clone, Copy)]
pub struct BodyMotion {
    pub position_m: Vector3<f64>,
    pub rotation: UnitQuaternion<f64>,
    pub linvel_m_s: Vector3<f64>,
    pub angvel_rad_s: Vector3<f64>,
}

/// Force and moment about the body centre the legs put on the body, world frame.
#[derive(Debug, Clone, Copy)]
pub struct BodyWrench {
    pub force_n: Vector3<f64>,
    pub torque_nm: Vector3<f64>,
}

/// What one leg reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegReport {
    /// Ground force on the toe, world frame, N (zero when free).
    pub toe_force_world_n: Vector3<f64>,
    /// Bending spring's torque on the rotor, +θ direction, N·m.
    pub load_torque_nm: f64,
    pub contact: bool,
    /// Toe position, world frame, m.
    pub toe_world_m: Vector3<f64>,
    /// The boulders' force on the leg's shaft over the last step, world frame, N, its moment
    /// about the hip axis on the rotor (+θ, N·m), and whether the shaft touches a boulder.
    pub shaft_force_world_n: Vector3<f64>,
    pub shaft_torque_nm: f64,
    pub shaft_contact: bool,
}

/// Normal stiffness of a shaft's contact with a boulder, N/m (and of its tangential bristle).
pub const SHAFT_STIFFNESS_N_PER_M: f64 = 5.0e4;
/// Damping of a shaft's contact, normal and tangential, N·s/m.
pub const SHAFT_DAMPING_N_S_PER_M: f64 = 100.0;

/// A shaft's contact with one boulder, carried from step to step: the boulder and the
/// tangential bristle (the stick displacement of the friction spring), world frame, m.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ShaftContact {
    key: (i32, i32, u16),
    bristle_m: Vector3<f64>,
    /// Penetration the spring does not see yet, m: a contact that appears already deep (a
    /// leg placed in a rock) is pushed out at [`SHAFT_PUSH_OUT_M_S`], not at once.
    slack_m: f64,
}

/// A shaft contact's first step sees at most this penetration, m (more than one step of a fast
/// swing, 2 m/s × 1 ms); the rest is slack.
pub const SHAFT_NEW_DEPTH_M: f64 = 0.002;
/// The slack goes at this rate, m/s.
pub const SHAFT_PUSH_OUT_M_S: f64 = 0.05;

/// What a leg's shaft contacts put on it over a step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct ShaftLoad {
    /// Σ force, world, N; its moment about the body centre, N·m; its moment about the hip
    /// axis (the rotor's share), N·m; stiffness of that moment against θ, N·m/rad.
    force_n: Vector3<f64>,
    moment_nm: Vector3<f64>,
    tau_nm: f64,
    stiffness_nm_per_rad: f64,
    active: bool,
}

/// A pinned toe: the anchor on the ground and the ground normal there.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Anchor {
    point: Vector3<f64>,
    normal: Vector3<f64>,
}

/// Physical parameters of the massless legs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegParams {
    pub(crate) spring: LegSpring,
    pub radial_damping_n_s_per_m: f64,
    pub lateral_damping_n_s_per_m: f64,
    /// Hip rotor inertia J = armature + leg inertia, kg·m².
    pub rotor_inertia_kg_m2: f64,
    pub viscous_nm_s_per_rad: f64,
    /// Leg mass (rod + toe) and its centre of mass from the hip, kg and m.
    pub leg_mass_kg: f64,
    pub leg_com_m: f64,
    pub gravity_m_s2: f64,
}

/// The six massless legs and their hip rotors.
#[derive(Debug, Clone)]
pub struct MasslessLegs {
    params: LegParams,
    mu: f64,
    hips_b: [Vector3<f64>; LEG_COUNT],
    theta_rad: [f64; LEG_COUNT],
    omega_rad_s: [f64; LEG_COUNT],
    toes: [Option<Anchor>; LEG_COUNT],
    /// Each toe's rest point (where the unloaded leg puts it) at the previous contact update,
    /// world frame: the start of the path a toe meeting the ground is swept along
    /// ([`swept_touchdown`]).
    prev_rest: [Option<Vector3<f64>>; LEG_COUNT],
    slipping: [bool; LEG_COUNT],
    /// Test hip lock: stiffness, damping and the angles (implicit in the rotor update).
    lock: Option<(f64, f64, [f64; LEG_COUNT])>,
    /// Boulders only: each shaft's contacts of the last step, and what they put on the leg.
    shafts: [Vec<ShaftContact>; LEG_COUNT],
    shaft_load: [ShaftLoad; LEG_COUNT],
}

impl MasslessLegs {
    pub fn new(
        cfg: &Config,
        hips_b: [Vector3<f64>; LEG_COUNT],
        params_from: (f64, f64, f64),
    ) -> MasslessLegs {
        let r = &cfg.robot;
        let m = &cfg.motor;
        let spring = LegSpring::from_config(cfg);
        let (armature, leg_mass, leg_com) = params_from;
        let c_r = r.leg_damping_n_s_per_m;
        let c_y = c_r * (spring.k_lateral_n_per_m / spring.k_radial_n_per_m.max(1e-9)).sqrt();
        MasslessLegs {
            params: LegParams {
                spring,
                radial_damping_n_s_per_m: c_r,
                lateral_damping_n_s_per_m: c_y,
                rotor_inertia_kg_m2: (armature + r.leg_inertia_kg_m2).max(1e-9),
                viscous_nm_s_per_rad: m.viscous_damping_nm_s_per_rad,
                leg_mass_kg: leg_mass,
                leg_com_m: leg_com,
                gravity_m_s2: r.gravity_m_s2,
            },
            mu: cfg.sim.friction_mu.max(0.0),
            hips_b,
            theta_rad: [0.0; LEG_COUNT],
            omega_rad_s: [0.0; LEG_COUNT],
            toes: [None; LEG_COUNT],
            prev_rest: [None; LEG_COUNT],
            slipping: [false; LEG_COUNT],
            lock: None,
            shafts: Default::default(),
            shaft_load: [ShaftLoad::default(); LEG_COUNT],
        }
    }

    pub fn params(&self) -> &LegParams {
        &self.params
    }

    pub fn set_friction(&mut self, mu: f64) {
        self.mu = mu.max(0.0);
    }

    pub fn angles_rad(&self) -> [f64; LEG_COUNT] {
        self.theta_rad
    }

    pub fn velocities_rad_s(&self) -> [f64; LEG_COUNT] {
        self.omega_rad_s
    }

    pub fn slipping(&self) -> [bool; LEG_COUNT] {
        self.slipping
    }

    /// Hips at `angle_rad`, at rest, every toe free (placing the body moves it off its anchors).
    pub fn place(&mut self, angle_rad: &[f64; LEG_COUNT]) {
        self.theta_rad = *angle_rad;
        self.omega_rad_s = [0.0; LEG_COUNT];
        self.toes = [None; LEG_COUNT];
        self.prev_rest = [None; LEG_COUNT];
        self.slipping = [false; LEG_COUNT];
        self.shafts = Default::default();
        self.shaft_load = [ShaftLoad::default(); LEG_COUNT];
    }

    /// Lock the hips with an implicit spring-damper (stiffness, damping, angles), or release.
    pub fn lock(&mut self, lock: Option<(f64, f64, [f64; LEG_COUNT])>) {
        self.lock = lock;
    }

    /// Hip position and hip axis a = body −y, world frame.
    fn hip_and_axis(&self, body: &BodyMotion, k: usize) -> (Vector3<f64>, Vector3<f64>) {
        (
            body.position_m + body.rotation * self.hips_b[k],
            body.rotation * -Vector3::y(),
        )
    }

    /// One step of `dt_s`: contacts at the start-of-step motion, the rotors advanced under
    /// `motor_torque_nm` (+θ, at the leg), and the wrench the legs put on the body over the step.
    pub fn step(
        &mut self,
        terrain: &Terrain,
        body: &BodyMotion,
        motor_torque_nm: &[f64; LEG_COUNT],
        dt_s: f64,
    ) -> BodyWrench {
        self.update_contacts(terrain, body, dt_s);
        let boulders = terrain.boulders();
        if let Some(b) = boulders {
            self.update_shafts(b, body, dt_s);
        }
        let p = self.params;
        let g_w = Vector3::new(0.0, 0.0, -p.gravity_m_s2);
        let mut force = Vector3::zeros();
        let mut torque = Vector3::zeros();
        for (k, &tau_m) in motor_torque_nm.iter().enumerate() {
            let (hip_w, axis) = self.hip_and_axis(body, k);
            let mut tau_load = 0.0;
            if let Some(anchor) = self.toes[k] {
                let (f, tau, _) = self.pinned_force(body, k, &anchor, true);
                force += f;
                torque += (anchor.point - body.position_m).cross(&f) - axis * tau;
                tau_load = tau;
            }
            let shaft = self.shaft_load[k];
            if shaft.active {
                // The shaft is the rotor's: the moment about the hip axis on the rotor, the
                // force and the rest of its moment on the body.
                force += shaft.force_n;
                torque += shaft.moment_nm - axis * shaft.tau_nm;
                tau_load += shaft.tau_nm;
            }
            // The leg's weight: its moment about the hip axis on the rotor, the rest on the body.
            let com_w = hip_w + body.rotation * leg_dir_b(self.theta_rad[k]) * p.leg_com_m;
            let weight = g_w * p.leg_mass_kg;
            let tau_g = (com_w - hip_w).cross(&weight).dot(&axis);
            force += weight;
            torque += (com_w - body.position_m).cross(&weight) - axis * tau_g;
            // Rotor: J·(ω' − ω)/h = τ_m + τ_load + τ_g − b·ω' − k_l·(θ + h·ω' − θ_l) − c_l·ω'.
            let tau_m = if tau_m.is_finite() { tau_m } else { 0.0 };
            let (kl, cl, th_l) = match &self.lock {
                Some((kl, cl, a)) => (*kl, *cl, a[k]),
                None => (0.0, 0.0, 0.0),
            };
            let (j, h) = (p.rotor_inertia_kg_m2, dt_s);
            let (th, w) = (self.theta_rad[k], self.omega_rad_s[k]);
            let c = p.viscous_nm_s_per_rad + cl;
            let w_new = (j * w + h * (tau_m + tau_load + tau_g - kl * (th - th_l)))
                / (j + h * c + h * h * kl);
            let th_new = th + h * w_new;
            // Internal torques (motor, friction, lock) react on the body.
            let tau_int = tau_m - c * w_new - kl * (th_new - th_l);
            torque -= axis * tau_int;
            self.theta_rad[k] = th_new;
            self.omega_rad_s[k] = w_new;
        }
        BodyWrench {
            force_n: force,
            torque_nm: torque,
        }
    }

    /// Per-leg report at the body motion `body` (no contact changes).
    pub fn report(&self, body: &BodyMotion) -> [LegReport; LEG_COUNT] {
        std::array::from_fn(|k| {
            let (hip_w, _) = self.hip_and_axis(body, k);
            let shaft = &self.shaft_load[k];
            match self.toes[k] {
                Some(anchor) => {
                    let (f, tau, _) = self.pinned_force(body, k, &anchor, true);
                    LegReport {
                        toe_force_world_n: f,
                        load_torque_nm: tau,
                        contact: true,
                        toe_world_m: anchor.point,
                        shaft_force_world_n: shaft.force_n,
                        shaft_torque_nm: shaft.tau_nm,
                        shaft_contact: shaft.active,
                    }
                }
                None => LegReport {
                    toe_force_world_n: Vector3::zeros(),
                    load_torque_nm: 0.0,
                    contact: false,
                    toe_world_m: hip_w
                        + body.rotation
                            * leg_dir_b(self.theta_rad[k])
                            * self.params.spring.length_m,
                    shaft_force_world_n: shaft.force_n,
                    shaft_torque_nm: shaft.tau_nm,
                    shaft_contact: shaft.active,
                },
            }
        })
    }

    /// Mechanical energy of the legs, J: rotor kinetic energy, the legs' gravity (relative to
    /// z = 0), the pinned legs' springs and the hip lock.
    pub fn energy_j(&self, body: &BodyMotion) -> f64 {
        let p = &self.params;
        let mut e = 0.0;
        for k in 0..LEG_COUNT {
            let (hip_w, _) = self.hip_and_axis(body, k);
            let w = self.omega_rad_s[k];
            e += 0.5 * p.rotor_inertia_kg_m2 * w * w;
            let com_w = hip_w + body.rotation * leg_dir_b(self.theta_rad[k]) * p.leg_com_m;
            e += p.leg_mass_kg * p.gravity_m_s2 * com_w.z;
            if let Some(anchor) = self.toes[k] {
                let r_b = body
                    .rotation
                    .inverse_transform_vector(&(anchor.point - hip_w));
                e += p.spring.terms(&r_b, self.theta_rad[k]).energy;
            }
            if let Some((kl, _, a)) = &self.lock {
                e += 0.5 * kl * (self.theta_rad[k] - a[k]).powi(2);
            }
        }
        e
    }
}

/// A toe in contact sliding faster than this along the ground is slipping, m/s (the same bound
/// for the dynamic plant's multibody toe).
pub const SLIP_SPEED_M_S: f64 = 0.01;

#[cfg(test)]
mod tests {
    use super::contacts::swept_touchdown;
    use super::*;
    use hexd_core::config::TerrainSpec;

    fn step_terrain() -> Terrain {
        Terrain::new(
            &TerrainSpec::Step { height_m: 0.092 },
            &Config::default().sim,
        )
    }

    /// A toe that comes down onto ground sloping away along the leg (the far flank of a rock the
    /// shaft reaches over: the leg points out of the ground there, d·n > 0) is on the ground from
    /// the update its rest point crossed the surface, and its force builds up with the leg's own
    /// motion. It used to be left free while its rest point sank into the rock, then pinned on
    /// the surface with the spring compressed by that whole depth at once once the leg turned
    /// into the ground: hundreds of newtons in one update, a leg flung past the drive's
    /// overspeed limit (`bench robust`, a stiff plant on `rocks:`).
    #[test]
    fn a_toe_on_ground_sloping_away_is_pinned_where_it_enters_and_loads_gradually() {
        let cfg = Config::default();
        let t = Terrain::new(
            &TerrainSpec::Slope {
                pitch_deg: 60.0,
                roll_deg: 0.0,
            },
            &cfg.sim,
        );
        let n = t.normal(0.0, 0.0);
        let theta0 = [-1.4, 1.4]
            .into_iter()
            .find(|th| leg_dir_b(*th).dot(&n) > 0.3)
            .unwrap_or_else(|| panic!("no leg angle pointing out of the slope"));
        let mut legs = MasslessLegs::new(&cfg, [Vector3::zeros(); LEG_COUNT], (0.014, 0.05, 0.08));
        let l = legs.params().spring.length_m;
        legs.place(&[theta0; LEG_COUNT]);
        let rest0 = leg_dir_b(theta0) * l;
        // The body (hip) so that the toe's rest point starts 0.5 mm above the slope.
        let z0 = t.height_m(rest0.x, rest0.y) + 0.0005 - rest0.z;
        let body_at = |z: f64| BodyMotion {
            position_m: Vector3::new(0.0, 0.0, z),
            rotation: UnitQuaternion::identity(),
            linvel_m_s: Vector3::zeros(),
            angvel_rad_s: Vector3::zeros(),
        };
        let (dt, steps) = (0.001, 400u32);
        let mut last_force = 0.0;
        let mut travel = 0.0;
        let mut max_jump: f64 = 0.0;
        for i in 0..steps {
            // The body comes down 2 cm over the first 200 updates, then the leg turns 1 rad
            // into the ground over the next 200 (held by a stiff hip lock).
            let z = z0 - 0.0001 * f64::from(i.min(200));
            let th = theta0 - theta0.signum() * 0.005 * f64::from(i.saturating_sub(200));
            legs.lock(Some((1.0e4, 10.0, [th; LEG_COUNT])));
            let body = body_at(z);
            legs.step(&t, &body, &[0.0; LEG_COUNT], dt);
            let rep = legs.report(&body)[0];
            let rest = body.position_m + leg_dir_b(legs.angles_rad()[0]) * l;
            if rest.z < t.height_m(rest.x, rest.y) - 1e-4 {
                assert!(
                    rep.contact,
                    "update {i}: the rest point is in the ground, the toe free"
                );
            }
            if i > 0 {
                travel += 0.0001 + 0.005 * l;
            }
            // The anchor is never farther from the rest point than the rest point has moved
            // since the toe met the ground (and the spring never loads from nothing).
            if rep.contact {
                assert!(
                    (rep.toe_world_m - rest).norm() <= travel + 1e-3,
                    "update {i}: anchor {} from the rest point after {travel} m of travel",
                    (rep.toe_world_m - rest).norm()
                );
            }
            let f = rep.toe_force_world_n.norm();
            max_jump = max_jump.max((f - last_force).abs());
            last_force = f;
        }
        assert!(
            last_force > 10.0,
            "the leg turned into the slope carries load: {last_force} N"
        );
        assert!(
            max_jump < 20.0,
            "the toe force jumps by {max_jump} N in one update"
        );
    }

    #[test]
    fn a_toe_swung_into_a_face_meets_the_face_not_the_top() {
        let t = step_terrain();
        // Swinging back (−x) at 5 cm into the block's far face (x = 1.00, its edge over 1 cm).
        let from = Vector3::new(0.996, 0.22, 0.05);
        let to = Vector3::new(0.985, 0.22, 0.05);
        assert!(from.z > t.height_m(from.x, from.y) && to.z < t.height_m(to.x, to.y));
        let (p, n) = swept_touchdown(&t, &from, &to).unwrap_or_else(|| panic!("no touchdown"));
        assert!(
            (p.z - 0.05).abs() < 1e-3,
            "on the face at the toe's height: {p}"
        );
        assert!(p.x > to.x && p.x < from.x, "{p}");
        assert!(n.x > 0.5, "the face's normal points back along +x: {n}");
        // What projecting the end along the normal there would have done: most of the way to
        // the top, the spring compressed by centimetres at once.
        let (h, nr) = t.height_and_normal(to.x, to.y);
        let (q, _) = ground_along_normal(&t, &to, h, &nr);
        assert!((q - to).norm() > 0.04, "{q}");
        // Coming down onto flat ground it is where the toe crossed the surface.
        let (p, n) = swept_touchdown(
            &t,
            &Vector3::new(0.3, -0.2, 0.002),
            &Vector3::new(0.301, -0.2, -0.002),
        )
        .unwrap_or_else(|| panic!("no touchdown"));
        assert!(p.z.abs() < 1e-9 && (p.x - 0.3005).abs() < 1e-6, "{p}");
        assert!((n - Vector3::z()).norm() < 1e-12);
        // No path: from inside the ground, or a jump longer than one update could move a toe.
        assert!(swept_touchdown(&t, &to, &Vector3::new(0.98, 0.22, 0.04)).is_none());
        assert!(
            swept_touchdown(
                &t,
                &Vector3::new(0.3, -0.2, 0.2),
                &Vector3::new(0.3, -0.2, -0.01)
            )
            .is_none()
        );
    }
}
