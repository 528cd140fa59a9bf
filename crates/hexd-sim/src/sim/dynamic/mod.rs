//! The dynamic plant: the hexapod's body as a rapier3d-f64 rigid body on a heightfield of the
//! [`Terrain`], with one of two leg models (`sim.leg_model`). Pure (no I/O, no clocks; `bench`
//! code alone reads a clock, elsewhere).
//!
//! # Leg models
//! - **`massless`** (default; `src/sim/legs/`, whose module doc has the equations): the body is
//!   the only rapier body (mass `robot.mass_kg` less the six legs' rod and toe, the belly below);
//!   each leg is a 1-DOF hip rotor (J = J_rotor·N² + `leg_inertia_kg_m2`, viscous friction, the
//!   leg's gravity moment) integrated semi-implicitly by the plant, on the quasi-static plant's
//!   massless compliant leg (radial spring + damper, bending torsion spring, stiff out-of-plane
//!   spring) whose toe is a stick/slip Coulomb anchor on the terrain's height and normal. The
//!   legs' forces act on the body at their toes, less the bending moment the rotor takes; the
//!   motor, friction and lock torques react on the body. No toe colliders, no joints: a physics
//!   step is one rigid body against the heightfield (≈ 10× faster than `multibody`).
//! - **`multibody`** (the original model, below): per leg a reduced-coordinate rapier multibody.
//!
//! # Model (`multibody`)
//! Per leg one reduced-coordinate multibody (Featherstone, rapier's `MultibodyJointSet`) rooted at
//! a mount welded to the body, so the joints are exact and the 9 kg body and 10 g toes do not
//! fight in an iterative joint solver:
//! - **Body** (root, free-floating): mass `robot.mass_kg` minus the six legs, a uniform box's
//!   inertia from `body_length/width/height_m`, a belly box collider the size of the body, its
//!   edges rounded by [`BELLY_ROUNDING_M`], with Coulomb friction μ. (A sharp box also collides
//!   with the height field's internal triangle edges through its vertical sides: tens of newtons
//!   of side force at rest, and a belly that can wedge between kilonewton side contacts that no
//!   hip torque overcomes; no terrain here has a wall. parry's `FIX_INTERNAL_EDGES` flag removes
//!   them too, but makes the sitting belly chatter on `step:` and `rubble:`.) Hips at
//!   (hip_x, hip_y, 0) in the body frame, as in the quasi-static plant.
//! - Per leg, a chain of three one-DOF joints, all in the body's x–z plane:
//!   1. **hip** (revolute about body −y, so the coordinate is θ: 0 = straight down, + swings the
//!      toe forward, the quasi-static plant's convention). Continuous, no limits (legs
//!      recirculate). The DOF carries the rotor's reflected inertia J_rotor·N² as *armature*
//!      (rapier's per-DOF added inertia, as MuJoCo's) and the viscous friction
//!      `motor.viscous_damping_nm_s_per_rad` as implicit joint damping. The hip link itself is a
//!      10 g point on the hip axis (no gravity moment). The motor torque is an equal and opposite
//!      torque pair on the hip link and the body.
//!   2. **bending** (revolute about the same axis, hip link → leg link): an implicit joint
//!      spring κ = k_b·L² (the bending stiffness `leg_bending_stiffness_n_per_m` at the toe as a
//!      torsion spring about the hip, as the quasi-static plant's). The leg link is a uniform rod
//!      hip → toe carrying the leg's inertia `leg_inertia_kg_m2` (less the toe's share).
//!   3. **radial** (prismatic along the leg, leg link → toe): an implicit spring
//!      `leg_stiffness_n_per_m` with damping `leg_damping_n_s_per_m` (bilateral, like the
//!      quasi-static rod). The toe is a 10 g ball of radius [`TOE_RADIUS_M`], centred one radius
//!      short of L so the unloaded straight leg reaches exactly L below the hip.
//!
//!   The leg's out-of-plane direction is rigid (the quasi-static plant's lateral spring is
//!   "stiff", 10·k_b; a rigid joint is the limit).
//! - **Ground**: a heightfield sampled from [`Terrain::height_m`] (rotated so its up axis is world
//!   +z): 1 m cells for the planes (`flat`, `slope:`; exact), 2 cm cells for `rocks:`, `rubble:`
//!   and `step:` (the smooth rocks to < 1 mm; the step's 1 cm edge becomes a 2 cm ramp) over
//!   x ∈ [−3, 9] m, y ∈ [−3, 3] m. Coulomb friction μ (`sim.friction_mu`, changeable at run time)
//!   on toes and belly; rapier's multibody contacts always use its Coulomb model.
//! - **Boulders** (`boulders:`): the heightfield is the flat ground under them (1 m cells), and
//!   every boulder is a fixed rapier collider (cuboid or ball) on the ground's body, in the
//!   ground group (the belly and the toes collide with them: a body can be wedged on
//!   boulders) and in a boulder group. The field repeats (see `src/sim/boulders.rs`); the plant
//!   keeps the colliders of the tile copies within 1 m of the body, adding and removing whole
//!   copies as the body moves. Each multibody leg link carries a capsule of radius
//!   `LEG_RADIUS_M` from the hip to `SHAFT_TOE_GAP_M` short of the toe, colliding with the
//!   boulder group only (not the flat ground, nor the robot; the toe ball stays), so a leg
//!   swung into a face stops there and a shaft on an edge carries load; its contact moment
//!   about the hip reaches the hip link through the bending spring, so the reported load
//!   torque includes it. The massless legs' shafts are penalty contacts (`src/sim/legs/`,
//!   "Boulders"). Reported toe force and contact count the shaft's too on both models; the
//!   belly's force counts the boulders'.
//! - Gravity −z world, `robot.gravity_m_s2`.
//!
//! # Reported state
//! With `massless` legs: the bending spring's torque κ·(φ − θ) on the rotor, the legs' force
//! elements' ground forces on the toes, `slipping` when an anchor slid faster than
//! [`SLIP_SPEED_M_S`] this step; the belly's force as below. With `multibody` legs:
//! - Hip load torque: the bending spring's torque on the hip link, κ·(φ − θ) with φ the leg
//!   link's angle — the quasi-static plant's τ_k; the motor holds the leg with −this at rest.
//!   Its stiffness is reported as −κ while the toe is in contact, 0 when free (informational: the
//!   axes of the dynamic plant do not integrate their own mechanics).
//! - Toe and belly forces: the contact impulses of the last step over the step (normal and
//!   friction, in rapier's deterministic tangent basis of the contact normal).
//! - `slipping`: a toe in contact whose velocity along the ground exceeds [`SLIP_SPEED_M_S`].
//! - `converged` is always true, `iterations` and `residual` 0: there is no equilibrium solve.
//!
//! Pure and deterministic: the same inputs give bit-identical states (rapier is deterministic on
//! one thread, and nothing here reads a clock or a random source).
//!
//! # Files
//! This file holds the plant's types, its constructors and its read-out; the rest is split by
//! responsibility: `build.rs` builds the rapier world (body, belly, legs) and places the robot in
//! it, `ground.rs` keeps the terrain's colliders (the heightfield window, the boulders' tile
//! copies) around the body, `step.rs` steps the physics (motor torques, pushes, the hip lock),
//! and `report.rs` turns contact impulses and joint coordinates into the [`PlantState`].

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rapier3d_f64::dynamics::{
    FixedJointBuilder, MultibodyIndex, PrismaticJointBuilder, RevoluteJointBuilder,
    RigidBodyBuilder, RigidBodyHandle, SpringCoefficients,
};
use rapier3d_f64::geometry::{
    Array2, ColliderBuilder, ColliderHandle, ContactPair, Group, InteractionGroups,
    InteractionTestMode,
};
use rapier3d_f64::math::{Pose, Rotation, Vector};
use rapier3d_f64::parry::mass_properties::MassProperties;
use rapier3d_f64::pipeline::PhysicsWorld;
use rapier3d_f64::utils::OrthonormalBasis;

use super::boulders::{Boulders, LEG_RADIUS_M, SHAFT_TOE_GAP_M};
use super::legs::{BodyMotion, MasslessLegs, SLIP_SPEED_M_S};
use super::plant::PlantState;
use super::terrain::Terrain;
use hexd_core::config::{Config, LEG_COUNT, LegModel, TerrainSpec, default_legs};

/// Toe ball radius, m. Small: the leg model (as the quasi-static one) has a point toe at L, and a
/// ball rolls, moving the ground force off the leg axis by r·sin θ (a 1 cm ball shortens the lever
/// of a leg at 0.2 rad by 6 %).
pub const TOE_RADIUS_M: f64 = 0.002;
/// Radius of the belly box's rounded edges and corners, m (its outer size stays the body's). A
/// sharp box resting a fraction of a millimetre into the 2 cm height field also collides with
/// the triangles' internal edges through its vertical side faces; rounded, the ground only
/// meets its bottom and the rounded rim (test
/// `the_belly_does_not_catch_on_the_height_fields_internal_edges`).
pub const BELLY_ROUNDING_M: f64 = 0.005;
/// Toe mass, kg (a rubber foot; part of the leg's inertia about the hip).
pub const TOE_MASS_KG: f64 = 0.01;
/// Hip link mass, kg (a point on the hip axis: the gearbox output; it only needs to be non-zero).
pub const HIP_LINK_MASS_KG: f64 = 0.01;
/// Mass of each leg's mount (the motor housing, fixed to the body), kg: the root of the leg's
/// multibody, welded to the body by a fixed joint.
pub const MOUNT_MASS_KG: f64 = 0.1;
/// Stiffness of the hip lock ([`DynamicPlant::lock_hips`]), N·m/rad: a stiff position servo
/// (≈ 200× the bending stiffness, so a locked hip moves < 1 mrad under any stance load).
pub const HIP_LOCK_STIFFNESS_NM_PER_RAD: f64 = 2.0e4;
/// Damping of the hip lock, N·m·s/rad.
pub const HIP_LOCK_DAMPING_NM_S_PER_RAD: f64 = 20.0;
/// Contact penetration rapier leaves uncorrected, m.
pub const ALLOWED_PENETRATION_M: f64 = 1e-4;
/// Rapier solver substeps per physics step (each rebuilds the multibody mass matrix).
pub const SOLVER_SUBSTEPS: usize = 1;
/// PGS iterations of the contact/joint constraints within each substep.
pub const PGS_ITERATIONS: usize = 4;
/// Natural frequency of rapier's soft contacts, Hz, and their damping ratio (see `bare`).
pub const CONTACT_HZ: f64 = 300.0;
pub const CONTACT_DAMPING_RATIO: f64 = 1.0;
/// Generalized coordinate index of a revolute joint's angle (its free AngX) and of a prismatic
/// joint's displacement (its free LinX) in rapier's 6-DoF joint layout.
const REVOLUTE_COORD: usize = 3;
const PRISMATIC_COORD: usize = 0;

const GROUND_GROUP: Group = Group::GROUP_1;
const ROBOT_GROUP: Group = Group::GROUP_2;
/// Boulders are ground (they collide with the belly and the toes) and also this group, the
/// only one the multibody legs' shafts collide with.
const BOULDER_GROUP: Group = Group::GROUP_3;

mod build;
mod ground;
mod report;
mod step;
#[cfg(test)]
mod tests;

/// Rigid-body handles and DOF indices of one leg.
#[derive(Debug, Clone, Copy)]
struct Leg {
    /// The leg's multibody (rooted at its mount).
    mb: MultibodyIndex,
    mount: RigidBodyHandle,
    hip: RigidBodyHandle,
    leg: RigidBodyHandle,
    toe: RigidBodyHandle,
    toe_collider: ColliderHandle,
    /// Link ids in the multibody.
    hip_link: usize,
    leg_link: usize,
    toe_link: usize,
    /// Index of the hip DOF in the multibody's generalized coordinates.
    hip_dof: usize,
}

/// The legs of the plant (`sim.leg_model`).
enum Legs {
    /// Rapier multibody legs (handles and DOF indices per leg).
    Multibody(Box<[Leg; LEG_COUNT]>),
    /// Massless force-element legs on 1-DOF hip rotors (`src/sim/legs/`).
    Massless(Box<MasslessLegs>),
}

/// Physical parameters the plant was built with (for tests and energy bookkeeping).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DynamicParams {
    /// Body mass (robot less legs), kg.
    pub body_mass_kg: f64,
    /// Reflected rotor inertia on each hip DOF (armature), kg·m².
    pub armature_kg_m2: f64,
    /// Leg link (rod) mass, kg.
    pub leg_link_mass_kg: f64,
    /// Toe mass, kg.
    pub toe_mass_kg: f64,
    /// Distance hip → toe ball centre of an unloaded leg, m.
    pub toe_centre_m: f64,
    /// Bending torsion stiffness κ, N·m/rad.
    pub kappa_nm_per_rad: f64,
    /// Radial stiffness, N/m.
    pub radial_n_per_m: f64,
    /// Gravity, m/s².
    pub gravity_m_s2: f64,
    /// Viscous friction on each hip DOF, N·m·s/rad.
    pub hip_viscous_nm_s_per_rad: f64,
    /// Half the belly box's length, width and height, m (body frame x, y, z).
    pub belly_half_m: [f64; 3],
    /// Leg length hip → toe, m.
    pub leg_length_m: f64,
}

/// The dynamic plant. See the module doc.
pub struct DynamicPlant {
    world: PhysicsWorld,
    body: RigidBodyHandle,
    belly: ColliderHandle,
    ground: ColliderHandle,
    /// The fixed body the ground heightfield hangs on, and the heightfield's offset from its
    /// start-up window, m (a multiple of its cell: see [`DynamicPlant::follow_with_ground`]).
    ground_body: RigidBodyHandle,
    ground_offset_m: (f64, f64),
    legs: Legs,
    /// Hip positions, body frame, m.
    hips_b: [Vector; LEG_COUNT],
    params: DynamicParams,
    terrain: Terrain,
    push_force_n: Vector3<f64>,
    push_left_s: f64,
    locked: Option<[f64; LEG_COUNT]>,
    start_x_m: f64,
    state: PlantState,
    /// `boulders:` only: the boulders' colliders, per tile copy in the world now (see
    /// [`DynamicPlant::follow_with_boulders`]), and the multibody legs' shaft colliders.
    boulder_tiles: Vec<((i32, i32), Vec<ColliderHandle>)>,
    boulder_range: [i32; 4],
    shaft_colliders: Vec<ColliderHandle>,
}

fn v(x: &Vector3<f64>) -> Vector {
    Vector::new(x.x, x.y, x.z)
}

fn nv(x: Vector) -> Vector3<f64> {
    Vector3::new(x.x, x.y, x.z)
}

fn nq(q: &Rotation) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z))
}

impl DynamicPlant {
    /// A plant that starts SITTING: legs at `cfg.sit.angle_rad`, belly resting on the ground,
    /// settled (0.5 s with the hips locked at the sit angle), then the hips released — from here on
    /// only the motor torques given to [`Self::step`] hold them.
    pub fn new(cfg: &Config, terrain: Terrain) -> DynamicPlant {
        let sit = [cfg.sit.angle_rad; LEG_COUNT];
        let mut p = DynamicPlant::bare(cfg, terrain, &sit);
        let (_, n) = p.terrain.height_and_normal(0.0, 0.0);
        let rot = UnitQuaternion::rotation_between(&Vector3::z(), &n)
            .unwrap_or_else(UnitQuaternion::identity);
        let z = p.belly_rest_height_m(0.0, 0.0, &rot);
        p.place(&Vector3::new(0.0, 0.0, z + 1e-4), &rot, &sit);
        p.lock_hips(Some(&sit));
        p.settle(0.5, 1e-3);
        p.lock_hips(None);
        p
    }

    /// A plant constructed STANDING with its hips LOCKED at `angle_rad` (a stiff position servo,
    /// [`Self::lock_hips`]; for tests and experiments): body aligned with the ground under the
    /// origin at the height where the lowest toe just reaches it, dropped and settled for 1 s.
    pub fn new_standing(
        cfg: &Config,
        terrain: Terrain,
        angle_rad: &[f64; LEG_COUNT],
    ) -> DynamicPlant {
        let mut p = DynamicPlant::bare(cfg, terrain, angle_rad);
        let (_, n) = p.terrain.height_and_normal(0.0, 0.0);
        let rot = UnitQuaternion::rotation_between(&Vector3::z(), &n)
            .unwrap_or_else(UnitQuaternion::identity);
        let pos = Vector3::new(
            0.0,
            0.0,
            p.toe_rest_height_m(0.0, 0.0, &rot, angle_rad) + 1e-4,
        );
        p.place(&pos, &rot, angle_rad);
        p.lock_hips(Some(angle_rad));
        p.settle(1.0, 1e-3);
        p
    }

    /// What an operator does with a robot on its back: pick it up and set it down where it
    /// lies, facing the way it faced, belly down and aligned with the ground there, the legs
    /// where they are (hips keep their angles; a leg pointing below the belly then carries the
    /// body on its toe instead), at rest. The quasi-static plant's `right_on_belly` on this
    /// plant; the campaign uses it to go on after a tip-over.
    pub fn right_on_belly(&mut self) {
        let (pos, rot) = self.body_pose();
        let fwd = rot * Vector3::x();
        // On its back the Euler yaw is off by π; the body's x axis in the ground plane is not.
        let heading = if fwd.x.hypot(fwd.y) > 1e-6 {
            fwd.y.atan2(fwd.x)
        } else {
            rot.euler_angles().2
        };
        let (_, n) = self.terrain.height_and_normal(pos.x, pos.y);
        let tilt = UnitQuaternion::rotation_between(&Vector3::z(), &n)
            .unwrap_or_else(UnitQuaternion::identity);
        let up = tilt * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), heading);
        let angles = self.hip_angles_rad();
        let z = self
            .belly_rest_height_m(pos.x, pos.y, &up)
            .max(self.toe_rest_height_m(pos.x, pos.y, &up, &angles));
        let start_x_m = self.start_x_m;
        let travelled_m = self.state.distance_travelled_m;
        self.place(&Vector3::new(pos.x, pos.y, z + 1e-4), &up, &angles);
        // The odometry counts on from where it was (placing restarts it).
        self.start_x_m = start_x_m;
        self.state.distance_travelled_m = travelled_m;
    }

    /// The terrain the plant stands on.
    pub fn terrain(&self) -> &Terrain {
        &self.terrain
    }

    /// The last reported state.
    pub fn state(&self) -> &PlantState {
        &self.state
    }

    /// The physical parameters the plant was built with.
    pub fn params(&self) -> &DynamicParams {
        &self.params
    }

    /// Fault injection: an external force on the body centre for `duration_s` of simulated time.
    pub fn push_body(&mut self, force_world_n: Vector3<f64>, duration_s: f64) {
        self.push_force_n = force_world_n;
        self.push_left_s = duration_s.max(0.0);
    }

    /// Change the toe/ground and belly/ground friction coefficient (all colliders carry μ and
    /// rapier averages the pair, so the pair's coefficient is exactly μ).
    pub fn set_friction(&mut self, mu: f64) {
        let mu = mu.max(0.0);
        let mut handles = vec![self.ground, self.belly];
        handles.extend(self.shaft_colliders.iter().copied());
        for (_, tile) in &self.boulder_tiles {
            handles.extend(tile.iter().copied());
        }
        match &mut self.legs {
            Legs::Multibody(legs) => handles.extend(legs.iter().map(|l| l.toe_collider)),
            Legs::Massless(legs) => legs.set_friction(mu),
        }
        for h in handles {
            if let Some(c) = self.world.colliders.get_mut(h) {
                c.set_friction(mu);
            }
        }
    }

    /// True hip angles θ (continuous, unwrapped), rad.
    pub fn hip_angles_rad(&self) -> [f64; LEG_COUNT] {
        match &self.legs {
            Legs::Multibody(legs) => {
                std::array::from_fn(|k| self.joint_state(k, legs[k].hip_link, REVOLUTE_COORD).0)
            }
            Legs::Massless(legs) => legs.angles_rad(),
        }
    }

    /// True hip velocities θ̇ (relative to the body), rad/s.
    pub fn hip_velocities_rad_s(&self) -> [f64; LEG_COUNT] {
        match &self.legs {
            Legs::Multibody(legs) => {
                std::array::from_fn(|k| self.joint_state(k, legs[k].hip_link, REVOLUTE_COORD).1)
            }
            Legs::Massless(legs) => legs.velocities_rad_s(),
        }
    }

    /// Coordinate of joint `coord` of link `link` and its velocity (the link's first DOF).
    fn joint_state(&self, k: usize, link: usize, coord: usize) -> (f64, f64) {
        let Legs::Multibody(legs) = &self.legs else {
            return (0.0, 0.0);
        };
        let Some(mbody) = self.world.multibody_joints.get_multibody(legs[k].mb) else {
            return (0.0, 0.0);
        };
        let Some(l) = mbody.link(link) else {
            return (0.0, 0.0);
        };
        let q = l.joint.coords()[coord];
        let qd = mbody.joint_velocity(l).get(0).copied().unwrap_or(0.0);
        (q, qd)
    }

    /// Body centre (world) and orientation (body → world).
    pub fn body_pose(&self) -> (Vector3<f64>, UnitQuaternion<f64>) {
        match self.world.bodies.get(self.body) {
            Some(b) => (nv(b.translation()), nq(b.rotation())),
            None => (Vector3::zeros(), UnitQuaternion::identity()),
        }
    }
}

/// Build the dynamic plant for `cfg.sim.terrain` sitting (a convenience for tests and benches).
pub fn sitting_plant(cfg: &Config) -> Result<DynamicPlant, String> {
    let spec = TerrainSpec::parse(&cfg.sim.terrain)?;
    Ok(DynamicPlant::new(cfg, Terrain::new(&spec, &cfg.sim)))
}
