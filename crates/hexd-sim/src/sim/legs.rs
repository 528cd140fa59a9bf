//! Massless compliant legs as force elements on a rigid body (`sim.leg_model = "massless"`, the
//! dynamic plant's cheap leg model; see `src/sim/dynamic.rs` for where it sits). Pure (no I/O,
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
//!   ([`ground_along_normal`], as the quasi-static plant). A pinned toe is a stick/slip Coulomb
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

use nalgebra::{Matrix2, UnitQuaternion, Vector2, Vector3};

use super::boulders::{Boulders, LEG_RADIUS_M, SHAFT_TOE_GAP_M};
use super::plant::{LegSpring, ground_along_normal, leg_dir_b};
use super::terrain::Terrain;
use hexd_core::config::{Config, LEG_COUNT};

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

    /// Ground force on the toe of pinned leg k (world), the load torque and the spring's terms,
    /// at the body motion `body`: spring + dampers, inside the friction cone.
    /// `clamp = false` skips the cone (the slip decision needs the force the anchor would get).
    fn pinned_force(
        &self,
        body: &BodyMotion,
        k: usize,
        anchor: &Anchor,
        clamp: bool,
    ) -> (Vector3<f64>, f64, Vector3<f64>) {
        let p = &self.params;
        let (hip_w, _) = self.hip_and_axis(body, k);
        let rot = &body.rotation;
        let r_b = rot.inverse_transform_vector(&(anchor.point - hip_w));
        let t = p.spring.terms(&r_b, self.theta_rad[k]);
        // Rate of r in the body frame: the anchor is fixed, the hip moves, the frame turns.
        let v_hip = body.linvel_m_s + body.angvel_rad_s.cross(&(hip_w - body.position_m));
        let w_b = rot.inverse_transform_vector(&body.angvel_rad_s);
        let rdot_b = rot.inverse_transform_vector(&-v_hip) - w_b.cross(&r_b);
        let rho = t.rho_m.max(1e-9);
        let er_b = Vector3::new(r_b.x / rho, 0.0, r_b.z / rho);
        let rho_dot = er_b.dot(&rdot_b);
        let damp_b = er_b * (p.radial_damping_n_s_per_m * rho_dot)
            + Vector3::new(0.0, p.lateral_damping_n_s_per_m * rdot_b.y, 0.0);
        let n = anchor.normal;
        let f_spring = rot * t.grad_b;
        let mut f = rot * (t.grad_b + damp_b);
        if f.dot(&n) < 0.0 {
            // The dampers may slow a leg's unloading, never make the ground pull.
            f = f_spring;
        }
        let fn_ = f.dot(&n).max(0.0);
        let ft = f - n * f.dot(&n);
        let ftn = ft.norm();
        let limit = self.mu * fn_;
        if clamp && ftn > limit {
            f = n * fn_ + ft * (limit / ftn);
        }
        // The bending spring's moment about the hip axis: what the rotor gets (the leg is
        // massless, so (toe − hip) × F about a equals κ·(φ − θ) up to the clamping above).
        (f, t.tau_nm, r_b)
    }

    /// Touch-down, lift-off and slip at the body motion `body` (one pass, start of a step).
    fn update_contacts(&mut self, terrain: &Terrain, body: &BodyMotion, dt_s: f64) {
        let l = self.params.spring.length_m;
        let kappa = self.params.spring.kappa_nm_per_rad;
        for k in 0..LEG_COUNT {
            self.slipping[k] = false;
            let (hip_w, _) = self.hip_and_axis(body, k);
            let dir_w = body.rotation * leg_dir_b(self.theta_rad[k]);
            let rest = hip_w + dir_w * l;
            // Whether the rest point is in the ground (on boulders: in the ground solid).
            let (h_rest, n_under, sunk, sunk_strictly) = probe(terrain, &rest);
            // The normal there, computed only where it is needed (on boulders a projection).
            let n_rest = || match terrain.boulders() {
                Some(b) if sunk => b.nearest_surface(&rest).1,
                _ => n_under,
            };
            let prev_rest = self.prev_rest[k].replace(rest);
            // Where a toe that has just come into the ground meets it: along its path when
            // that path started above the ground (a toe swinging into a block's face meets the
            // face, not the top above where it ended up), else along the normal.
            let meet = || {
                if let Some(b) = terrain.boulders() {
                    return boulder_touchdown(b, prev_rest.as_ref(), &rest);
                }
                prev_rest
                    .and_then(|p| swept_touchdown(terrain, &p, &rest))
                    .unwrap_or_else(|| ground_along_normal(terrain, &rest, h_rest, &n_rest()))
            };
            let Some(anchor) = self.toes[k] else {
                if sunk && dir_w.dot(&n_rest()) < 0.0 {
                    // A free toe meets the ground where its path entered it (see
                    // [`swept_touchdown`]); one with no such path (just placed, or it let go
                    // with its rest point in the ground, which can still load the spring by that
                    // depth at once: a known gap, see docs/results.md) along the normal.
                    let (point, normal) = meet();
                    self.toes[k] = Some(Anchor { point, normal });
                }
                continue;
            };
            let r_b = body
                .rotation
                .inverse_transform_vector(&(anchor.point - hip_w));
            let t = self.params.spring.terms(&r_b, self.theta_rad[k]);
            let f_spring = body.rotation * t.grad_b;
            let fn_spring = f_spring.dot(&anchor.normal);
            let rotated_away = (t.tau_nm / kappa).abs() > MAX_BEND_RAD;
            if fn_spring <= 0.0 {
                if !rotated_away && t.rho_m <= l && sunk_strictly && dir_w.dot(&n_rest()) < 0.0 {
                    // The bending spring lifts the toe but its rest point is still in the
                    // ground: the unloaded toe slides to where the leg puts it — unless that
                    // crosses a face (steeper than 45°, see the slip below): into one, the
                    // face holds the toe where it is; off an edge, the toe lets go.
                    let (point, normal) = meet();
                    let (crosses, rise_m) = crosses_a_face(terrain, &anchor, &point, &normal);
                    if crosses {
                        if rise_m < 0.0 {
                            self.toes[k] = None;
                        }
                        continue;
                    }
                    self.slipping[k] = (point - anchor.point).norm() > SLIP_SPEED_M_S * dt_s;
                    self.toes[k] = Some(Anchor { point, normal });
                } else {
                    self.toes[k] = None;
                }
                continue;
            }
            if rotated_away {
                self.toes[k] = None;
                continue;
            }
            // Coulomb on the full force (spring + dampers) the toe would get.
            let (f, _, _) = self.pinned_force(body, k, &anchor, false);
            let n = anchor.normal;
            let fn_ = f.dot(&n).max(0.0);
            let ft = f - n * f.dot(&n);
            let ftn = ft.norm();
            let limit = self.mu * fn_;
            if ftn > limit * (1.0 + 1e-9) + 1e-9 {
                // Return mapping: the tangential force goes back along itself to
                // 0.99·μ·F_n, and the anchor moves by the displacement that does that at the
                // leg's tangential stiffness (2×2 in the ground's tangent plane; the legs are
                // 9× stiffer out of plane than in bending, so moving the anchor along −F_t
                // instead would overshoot sideways and turn the friction off the slip).
                let n_b = body.rotation.inverse_transform_vector(&n);
                let t1 = n_b
                    .cross(&Vector3::x())
                    .try_normalize(1e-9)
                    .unwrap_or_else(|| n_b.cross(&Vector3::y()).normalize());
                let t2 = n_b.cross(&t1);
                let kb = self.params.spring.stiffness_matrix(&r_b, t.rho_m.max(1e-9));
                let kt = Matrix2::new(
                    t1.dot(&(kb * t1)),
                    t1.dot(&(kb * t2)),
                    t2.dot(&(kb * t1)),
                    t2.dot(&(kb * t2)),
                );
                let excess_b =
                    body.rotation.inverse_transform_vector(&ft) * (1.0 - SLIP_TARGET * limit / ftn);
                let rhs = Vector2::new(t1.dot(&excess_b), t2.dot(&excess_b));
                let d = kt.lu().solve(&rhs).unwrap_or(rhs / kt.trace().max(1.0));
                let delta = body.rotation * (t1 * d.x + t2 * d.y);
                let dist = delta.norm();
                let a = anchor.point - delta;
                if let Some(b) = terrain.boulders() {
                    // The same on boulders, with the shapes: the slid anchor goes to the
                    // nearest surface point unless that turns more than 45° from the surface
                    // it left or lies farther than the slide (a face or an edge crossed): then
                    // into a solid the toe is held, into the air it lets go (or, the leg
                    // still pressing, follows the edge).
                    let (q, normal) = b.nearest_surface(&a);
                    if normal.dot(&anchor.normal) < std::f64::consts::FRAC_1_SQRT_2
                        || (q - a).norm() > dist
                    {
                        if b.contains(&a) {
                            continue;
                        }
                        if !sunk_strictly {
                            self.toes[k] = None;
                            continue;
                        }
                        // Off an edge with the leg's rest point still in the rock: the toe,
                        // pressed on, follows the edge round (letting go there would put the
                        // free leg inside the rock).
                    }
                    self.toes[k] = Some(Anchor { point: q, normal });
                    self.slipping[k] = dist > SLIP_SPEED_M_S * dt_s;
                    continue;
                }
                let (h, normal) = terrain.height_and_normal(a.x, a.y);
                // The slide is along the tangent plane at the anchor, so on ground that curves
                // gently the surface stays within a fraction of the slide of its end. More
                // than the slide itself means it crossed something steeper than 45° to that
                // plane (a block's face): sliding into a face stops at it (the face holds the
                // toe: the anchor stays), sliding off an edge drops the toe (it lets go).
                // Re-projecting either onto the height field would move the anchor by up to
                // the block's height in one update, with the spring's force to match.
                let off_m = h - a.z;
                if off_m.abs() > dist {
                    if off_m < 0.0 {
                        self.toes[k] = None;
                    }
                    continue;
                }
                self.toes[k] = Some(Anchor {
                    point: Vector3::new(a.x, a.y, h),
                    normal,
                });
                self.slipping[k] = dist > SLIP_SPEED_M_S * dt_s;
            }
        }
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

/// Whether an unloaded toe moving from `anchor` to `point` (normal `normal`) crosses a face, and
/// how far the new point rises out of the old surface (> 0: a face in the way, < 0: off an
/// edge). Off boulders: a rise steeper than 45° over the move; on boulders: a face in the way
/// only, where the surface turns by more than 45° and the rise along the old surface's normal
/// is positive.
fn crosses_a_face(
    terrain: &Terrain,
    anchor: &Anchor,
    point: &Vector3<f64>,
    normal: &Vector3<f64>,
) -> (bool, f64) {
    if terrain.boulders().is_some() {
        // Only a face in the way holds the toe: off an edge (the rest point is in the rock
        // here) it follows the rock round rather than let go inside it.
        let rise_m = (point - anchor.point).dot(&anchor.normal);
        return (
            rise_m > 0.0 && normal.dot(&anchor.normal) < std::f64::consts::FRAC_1_SQRT_2,
            rise_m,
        );
    }
    let moved_m = (point - anchor.point).xy().norm();
    let rise_m = point.z - anchor.point.z;
    (rise_m.abs() > moved_m.max(1e-6), rise_m)
}

/// The ground at a toe's rest point `p`: height and normal under it, and whether it is in the
/// ground (`≤` and `<` the height). On boulders: in the ground solid (both), no height (0) and
/// no normal (z; the caller projects onto the nearest surface where it needs one).
fn probe(terrain: &Terrain, p: &Vector3<f64>) -> (f64, Vector3<f64>, bool, bool) {
    if let Some(b) = terrain.boulders() {
        let inside = b.contains(p);
        return (0.0, Vector3::z(), inside, inside);
    }
    let (h, n) = terrain.height_and_normal(p.x, p.y);
    (h, n, p.z <= h, p.z < h)
}

/// [`swept_touchdown`] with the boulders' shapes: where the path `from` → `to` entered the
/// ground solid (bisection on parry's `contains_point`), projected onto its surface (the face
/// it came through, with that face's normal); with no path (from inside, or a teleport), the
/// surface point nearest to `to`.
fn boulder_touchdown(
    b: &Boulders,
    from: Option<&Vector3<f64>>,
    to: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let Some(from) = from.filter(|f| (to - *f).norm() <= MAX_SWEEP_M && !b.contains(f)) else {
        return b.nearest_surface(to);
    };
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        if b.contains(&(from + (to - from) * mid)) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    b.nearest_surface(&(from + (to - from) * hi))
}

impl MasslessLegs {
    /// The shafts' contacts with the boulders at the start-of-step motion `body` (see the
    /// module doc, "Shaft"): a penalty spring-damper along the boulder's normal and a Coulomb
    /// bristle across it, per boulder the shaft penetrates.
    fn update_shafts(&mut self, b: &Boulders, body: &BodyMotion, dt_s: f64) {
        let (k_s, c_s) = (SHAFT_STIFFNESS_N_PER_M, SHAFT_DAMPING_N_S_PER_M);
        let l = self.params.spring.length_m;
        let mu = self.mu;
        for k in 0..LEG_COUNT {
            let (hip_w, axis) = self.hip_and_axis(body, k);
            let toe = match self.toes[k] {
                Some(a) => a.point,
                None => hip_w + body.rotation * leg_dir_b(self.theta_rad[k]) * l,
            };
            let r = toe - hip_w;
            let len = r.norm();
            let old = std::mem::take(&mut self.shafts[k]);
            let mut new = Vec::new();
            let mut load = ShaftLoad::default();
            if len > SHAFT_TOE_GAP_M {
                let end = hip_w + r * ((len - SHAFT_TOE_GAP_M) / len);
                let v_hip = body.linvel_m_s + body.angvel_rad_s.cross(&(hip_w - body.position_m));
                let w_leg = body.angvel_rad_s + axis * self.omega_rad_s[k];
                b.capsule_contacts(&hip_w, &end, LEG_RADIUS_M, |c| {
                    let arm = c.point_m - hip_w;
                    let v = v_hip + w_leg.cross(&arm);
                    let n = c.normal;
                    let vn = v.dot(&n);
                    let prev = old.iter().find(|o| o.key == c.key);
                    let slack = match prev {
                        Some(o) => o.slack_m.min(c.depth_m),
                        None => (c.depth_m - SHAFT_NEW_DEPTH_M).max(0.0),
                    };
                    let fn_ = (k_s * (c.depth_m - slack) - c_s * vn).max(0.0);
                    let vt = v - n * vn;
                    let limit = mu * fn_;
                    let mut z = prev.map_or(Vector3::zeros(), |o| o.bristle_m);
                    z -= n * z.dot(&n);
                    if k_s * z.norm() > limit {
                        // Sliding: the bristle gives way to the cone.
                        z *= limit / (k_s * z.norm());
                    }
                    let mut ft = z * -k_s - vt * c_s;
                    if ft.norm() > limit {
                        ft *= limit / ft.norm();
                    }
                    let f = n * fn_ + ft;
                    load.force_n += f;
                    load.moment_nm += (c.point_m - body.position_m).cross(&f);
                    load.tau_nm += arm.cross(&f).dot(&axis);
                    // d(τ)/dθ of the normal spring: −k_s·((a × arm)·n)².
                    load.stiffness_nm_per_rad -= k_s * axis.cross(&arm).dot(&n).powi(2);
                    load.active = true;
                    new.push(ShaftContact {
                        key: c.key,
                        bristle_m: z + vt * dt_s,
                        slack_m: (slack - SHAFT_PUSH_OUT_M_S * dt_s).max(0.0),
                    });
                });
            }
            self.shafts[k] = new;
            self.shaft_load[k] = load;
        }
    }

    /// Energy stored in the shafts' contact springs at the body motion `body`, J: the normal
    /// springs at the penetrations there, the bristles as they are.
    pub fn shaft_energy_j(&self, terrain: &Terrain, body: &BodyMotion) -> f64 {
        let Some(b) = terrain.boulders() else {
            return 0.0;
        };
        let k_s = SHAFT_STIFFNESS_N_PER_M;
        let l = self.params.spring.length_m;
        let mut e = 0.0;
        for k in 0..LEG_COUNT {
            let (hip_w, _) = self.hip_and_axis(body, k);
            let toe = match self.toes[k] {
                Some(a) => a.point,
                None => hip_w + body.rotation * leg_dir_b(self.theta_rad[k]) * l,
            };
            let r = toe - hip_w;
            let len = r.norm();
            if len > SHAFT_TOE_GAP_M {
                let end = hip_w + r * ((len - SHAFT_TOE_GAP_M) / len);
                b.capsule_contacts(&hip_w, &end, LEG_RADIUS_M, |c| {
                    let slack = self.shafts[k]
                        .iter()
                        .find(|o| o.key == c.key)
                        .map_or(0.0, |o| o.slack_m.min(c.depth_m));
                    e += 0.5 * k_s * (c.depth_m - slack).powi(2);
                });
            }
            for c in &self.shafts[k] {
                e += 0.5 * k_s * c.bristle_m.norm_squared();
            }
        }
        e
    }

    /// Stiffness of each leg's shaft contacts' moment against its hip angle, N·m/rad (≤ 0;
    /// 0 without a shaft contact).
    pub fn shaft_stiffness_nm_per_rad(&self) -> [f64; LEG_COUNT] {
        std::array::from_fn(|k| self.shaft_load[k].stiffness_nm_per_rad)
    }
}

/// A toe in contact sliding faster than this along the ground is slipping, m/s (the same bound
/// for the dynamic plant's multibody toe).
pub const SLIP_SPEED_M_S: f64 = 0.01;

/// Longest rest-point path, m, that [`swept_touchdown`] sweeps: one contact update moves a
/// toe a few millimetres; a longer "path" is a teleport (the body placed or righted), for which
/// the path means nothing.
const MAX_SWEEP_M: f64 = 0.05;

/// Where the straight path from `from` (above the ground) to `to` (in it) first meets the
/// ground, with the normal there; `None` when `from` is not above the ground or the path is
/// longer than [`MAX_SWEEP_M`].
///
/// Why: projecting a toe's rest point onto the ground along the normal is right when it came
/// down onto the surface, but a toe swinging sideways into a steep face (the block's 1 cm edge,
/// 83° steep) ends its update inside the block, up to the block's height below its top. The
/// projection then puts the anchor on the top, the leg spring compressed by centimetres at
/// once: a 485 N toe force out of nothing, which flung a leg back at 44 rad/s (the drive's
/// overspeed trip) with 20× the kinetic energy it came in with. Along the path the anchor is
/// where the toe really met the face, the spring barely loaded, and the impact builds up
/// through the spring and its dampers over the next updates.
fn swept_touchdown(
    terrain: &Terrain,
    from: &Vector3<f64>,
    to: &Vector3<f64>,
) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let gap = |p: &Vector3<f64>| p.z - terrain.height_m(p.x, p.y);
    if (to - from).norm() > MAX_SWEEP_M || gap(from) <= 0.0 {
        return None;
    }
    // Bisection on the gap along the path: above at s = lo, not above at s = hi.
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        if gap(&(from + (to - from) * mid)) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let p = from + (to - from) * hi;
    let (h, n) = terrain.height_and_normal(p.x, p.y);
    Some((Vector3::new(p.x, p.y, h), n))
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexd_core::config::TerrainSpec;

    fn step_terrain() -> Terrain {
        Terrain::new(
            &TerrainSpec::Step { height_m: 0.092 },
            &Config::default().sim,
        )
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
