//! The dynamic plant: the hexapod's body as a rapier3d-f64 rigid body on a heightfield of the
//! [`Terrain`], with one of two leg models (`sim.leg_model`). Pure (no I/O, no clocks; `bench`
//! code alone reads a clock, elsewhere).
//!
//! # Leg models
//! - **`massless`** (default; `src/sim/legs.rs`, whose module doc has the equations): the body is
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
//!   torque includes it. The massless legs' shafts are penalty contacts (`src/sim/legs.rs`,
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
/// Generalized coordinate index of a revolute joint's angle (its free AngX) and of a prismatic
/// joint's displacement (its free LinX) in rapier's 6-DoF joint layout.
const REVOLUTE_COORD: usize = 3;
const PRISMATIC_COORD: usize = 0;

const GROUND_GROUP: Group = Group::GROUP_1;
const ROBOT_GROUP: Group = Group::GROUP_2;
/// Boulders are ground (they collide with the belly and the toes) and also this group, the
/// only one the multibody legs' shafts collide with.
const BOULDER_GROUP: Group = Group::GROUP_3;
/// Boulder colliders are kept for the tile copies within this distance of the body, m.
const BOULDER_REACH_M: f64 = 1.0;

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
    /// Massless force-element legs on 1-DOF hip rotors (`src/sim/legs.rs`).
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

    /// Body height at which the belly box, centred over (x, y) with attitude `rot`, rests on
    /// the ground (its lowest bottom corner or centre touches), m.
    fn belly_rest_height_m(&self, x: f64, y: f64, rot: &UnitQuaternion<f64>) -> f64 {
        let r = rot.to_rotation_matrix().into_inner();
        let [hl, hw, hh] = self.params.belly_half_m;
        let mut z = f64::MIN;
        for (sx, sy) in [
            (1.0, 1.0),
            (1.0, -1.0),
            (-1.0, 1.0),
            (-1.0, -1.0),
            (0.0, 0.0),
        ] {
            let w = r * Vector3::new(sx * hl, sy * hw, -hh);
            z = z.max(self.terrain.height_m(x + w.x, y + w.y) - w.z);
        }
        if self.terrain.boulders().is_some() {
            // Boulders are not smooth: the highest under the whole bottom, on a 1 cm grid.
            let (nx, ny) = (
                (2.0 * hl / 0.01).ceil() as i32,
                (2.0 * hw / 0.01).ceil() as i32,
            );
            for i in 0..=nx {
                for j in 0..=ny {
                    let (u, v) = (i as f64 / nx as f64, j as f64 / ny as f64);
                    let w = r * Vector3::new((2.0 * u - 1.0) * hl, (2.0 * v - 1.0) * hw, -hh);
                    z = z.max(self.terrain.height_m(x + w.x, y + w.y) - w.z);
                }
            }
        }
        z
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

    /// Body height at which the lowest toe of legs at `angle_rad`, the body centred over (x, y)
    /// with attitude `rot`, just reaches the ground, m.
    fn toe_rest_height_m(
        &self,
        x: f64,
        y: f64,
        rot: &UnitQuaternion<f64>,
        angle_rad: &[f64; LEG_COUNT],
    ) -> f64 {
        let r = rot.to_rotation_matrix().into_inner();
        let l = self.params.leg_length_m;
        let mut z = f64::MIN;
        for (k, &th) in angle_rad.iter().enumerate() {
            let toe = r * (nv(self.hips_b[k]) + l * Vector3::new(th.sin(), 0.0, -th.cos()));
            z = z.max(self.terrain.height_m(x + toe.x, y + toe.y) - toe.z);
        }
        z
    }

    /// Build the world: ground, body, legs (joint coordinates at `angle_rad`, body at the origin).
    fn bare(cfg: &Config, terrain: Terrain, angle_rad: &[f64; LEG_COUNT]) -> DynamicPlant {
        let r = &cfg.robot;
        let m = &cfg.motor;
        let l = r.leg_length_m;
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -r.gravity_m_s2);
        world.integration_parameters.dt = 1.0 / cfg.sim.plant_rate_hz;
        // Rapier lets contacts sink this far (× length_unit = 1 m) before correcting them; its
        // default (5 mm) is half the toe ball and a third of a leg's compression under load.
        world.integration_parameters.normalized_allowed_linear_error = ALLOWED_PENETRATION_M;
        // One TGS substep per step: rapier rebuilds the multibody's dense mass matrix every
        // substep (≈ all of the step's cost); the contacts get PGS passes instead.
        world.integration_parameters.num_solver_iterations = SOLVER_SUBSTEPS;
        world.integration_parameters.num_internal_pgs_iterations = PGS_ITERATIONS;
        // Rapier's contacts are soft: a spring of about m_eff·(2π·f)² with m_eff the contact's
        // effective mass. For a 10 g toe on its radial spring the default 30 Hz is ≈ 2 kN/m, as
        // soft as the leg itself; CONTACT_HZ makes the ground rigid next to the leg.
        world.integration_parameters.contact_softness =
            SpringCoefficients::new(CONTACT_HZ, CONTACT_DAMPING_RATIO);
        world.integration_parameters.static_contact_softness =
            SpringCoefficients::new(CONTACT_HZ, CONTACT_DAMPING_RATIO);
        let mu = cfg.sim.friction_mu;
        let robot_groups =
            InteractionGroups::new(ROBOT_GROUP, GROUND_GROUP, InteractionTestMode::And);
        let ground_groups =
            InteractionGroups::new(GROUND_GROUP, ROBOT_GROUP, InteractionTestMode::And);
        let shaft_groups =
            InteractionGroups::new(ROBOT_GROUP, BOULDER_GROUP, InteractionTestMode::And);
        let has_boulders = terrain.boulders().is_some();
        let mut shaft_colliders = Vec::new();

        // Ground.
        let ground_body = world.insert_body(RigidBodyBuilder::fixed());
        let ground = world.colliders.insert_with_parent(
            ground_collider(&terrain, (0.0, 0.0))
                .friction(mu)
                .collision_groups(ground_groups),
            ground_body,
            &mut world.bodies,
        );

        // Masses: the toe and the rod share the leg's inertia about the hip. The massless legs
        // keep the same rod and toe for their weight (a point toe at L); the mount and hip link
        // are the body's.
        let massless = cfg.sim.leg_model == LegModel::Massless;
        let toe_mass = TOE_MASS_KG.min(0.5 * r.leg_inertia_kg_m2 / (l * l));
        let toe_centre = if massless { l } else { l - TOE_RADIUS_M };
        let rod_mass =
            (3.0 * (r.leg_inertia_kg_m2 - toe_mass * toe_centre * toe_centre) / (l * l)).max(1e-4);
        let leg_mass = if massless {
            rod_mass + toe_mass
        } else {
            MOUNT_MASS_KG + HIP_LINK_MASS_KG + rod_mass + toe_mass
        };
        let body_mass = (r.mass_kg - LEG_COUNT as f64 * leg_mass).max(0.1 * r.mass_kg);
        let (bl, bw, bh) = (r.body_length_m, r.body_width_m, r.body_height_m);
        let body_inertia = Vector::new(
            body_mass / 12.0 * (bw * bw + bh * bh),
            body_mass / 12.0 * (bl * bl + bh * bh),
            body_mass / 12.0 * (bl * bl + bw * bw),
        );
        let body = world.insert_body(
            RigidBodyBuilder::dynamic()
                .additional_mass_properties(MassProperties::new(
                    Vector::ZERO,
                    body_mass,
                    body_inertia,
                ))
                .can_sleep(false),
        );
        let belly = world.colliders.insert_with_parent(
            ColliderBuilder::round_cuboid(
                bl / 2.0 - BELLY_ROUNDING_M,
                bw / 2.0 - BELLY_ROUNDING_M,
                bh / 2.0 - BELLY_ROUNDING_M,
                BELLY_ROUNDING_M,
            )
            .density(0.0)
            .friction(mu)
            .collision_groups(robot_groups),
            body,
            &mut world.bodies,
        );

        let kappa = r.leg_bending_stiffness_n_per_m * l * l;
        let armature = m.rotor_inertia_kg_m2 * m.gear_ratio * m.gear_ratio;
        let rod_ic = rod_mass * l * l / 12.0;
        let tiny = 1e-7;
        let defaults = default_legs();
        let hips_b: [Vector; LEG_COUNT] = std::array::from_fn(|k| {
            let lc = cfg.legs.get(k).unwrap_or(&defaults[k]);
            Vector::new(lc.hip_x_m, lc.hip_y_m, 0.0)
        });
        let params = DynamicParams {
            body_mass_kg: body_mass,
            armature_kg_m2: armature,
            leg_link_mass_kg: rod_mass,
            toe_mass_kg: toe_mass,
            toe_centre_m: toe_centre,
            kappa_nm_per_rad: kappa,
            radial_n_per_m: r.leg_stiffness_n_per_m,
            gravity_m_s2: r.gravity_m_s2,
            hip_viscous_nm_s_per_rad: m.viscous_damping_nm_s_per_rad,
            belly_half_m: [
                cfg.robot.body_length_m / 2.0,
                cfg.robot.body_width_m / 2.0,
                cfg.robot.body_height_m / 2.0,
            ],
            leg_length_m: cfg.robot.leg_length_m,
        };
        let legs = if massless {
            let leg_com = (rod_mass * l / 2.0 + toe_mass * toe_centre) / (rod_mass + toe_mass);
            Legs::Massless(Box::new(MasslessLegs::new(
                cfg,
                std::array::from_fn(|k| nv(hips_b[k])),
                (armature, rod_mass + toe_mass, leg_com),
            )))
        } else {
            let mut legs = Vec::with_capacity(LEG_COUNT);

            for k in 0..LEG_COUNT {
                let lc = cfg.legs.get(k).unwrap_or(&defaults[k]);
                let hip_b = Vector::new(lc.hip_x_m, lc.hip_y_m, 0.0);
                let mount = world.insert_body(
                    RigidBodyBuilder::dynamic()
                        .translation(hip_b)
                        .additional_mass_properties(MassProperties::new(
                            Vector::ZERO,
                            MOUNT_MASS_KG,
                            Vector::splat(1e-5),
                        ))
                        .can_sleep(false),
                );
                world.impulse_joints.insert(
                    body,
                    mount,
                    FixedJointBuilder::new()
                        .local_anchor1(hip_b)
                        .local_anchor2(Vector::ZERO)
                        .contacts_enabled(false),
                    true,
                );
                let hip = world.insert_body(
                    RigidBodyBuilder::dynamic()
                        .additional_mass_properties(MassProperties::new(
                            Vector::ZERO,
                            HIP_LINK_MASS_KG,
                            Vector::splat(tiny),
                        ))
                        .can_sleep(false),
                );
                let leg = world.insert_body(
                    RigidBodyBuilder::dynamic()
                        .additional_mass_properties(MassProperties::new(
                            Vector::new(0.0, 0.0, -l / 2.0),
                            rod_mass,
                            Vector::new(rod_ic, rod_ic, tiny),
                        ))
                        .can_sleep(false),
                );
                let toe = world.insert_body(
                    RigidBodyBuilder::dynamic()
                        .additional_mass_properties(MassProperties::new(
                            Vector::ZERO,
                            toe_mass,
                            Vector::splat(0.4 * toe_mass * TOE_RADIUS_M * TOE_RADIUS_M),
                        ))
                        .can_sleep(false),
                );
                let toe_collider = world.colliders.insert_with_parent(
                    ColliderBuilder::ball(TOE_RADIUS_M)
                        .density(0.0)
                        .friction(mu)
                        .collision_groups(robot_groups),
                    toe,
                    &mut world.bodies,
                );
                if has_boulders {
                    // The shaft: a capsule from the hip to SHAFT_TOE_GAP_M short of the toe,
                    // against the boulders only (as the massless legs' shafts).
                    shaft_colliders.push(
                        world.colliders.insert_with_parent(
                            ColliderBuilder::capsule_from_endpoints(
                                Vector::ZERO,
                                Vector::new(0.0, 0.0, -(l - SHAFT_TOE_GAP_M)),
                                LEG_RADIUS_M,
                            )
                            .density(0.0)
                            .friction(mu)
                            .collision_groups(shaft_groups),
                            leg,
                            &mut world.bodies,
                        ),
                    );
                }
                let hip_joint = RevoluteJointBuilder::new(-Vector::Y)
                    .local_anchor1(Vector::ZERO)
                    .local_anchor2(Vector::ZERO)
                    .contacts_enabled(false);
                let bend_joint = RevoluteJointBuilder::new(-Vector::Y)
                    .local_anchor1(Vector::ZERO)
                    .local_anchor2(Vector::ZERO)
                    .contacts_enabled(false);
                let radial_joint = PrismaticJointBuilder::new(-Vector::Z)
                    .local_anchor1(Vector::new(0.0, 0.0, -toe_centre))
                    .local_anchor2(Vector::ZERO)
                    .contacts_enabled(false);
                let mbj = &mut world.multibody_joints;
                // Inserting a joint into an existing multibody cannot fail (no cycle, fresh child).
                let ok = mbj.insert(mount, hip, hip_joint, true).is_some()
                    && mbj.insert(hip, leg, bend_joint, true).is_some()
                    && mbj.insert(leg, toe, radial_joint, true).is_some();
                debug_assert!(ok, "multibody leg chain");
                legs.push((mount, hip, leg, toe, toe_collider));
            }

            let link_of = |world: &PhysicsWorld, h: RigidBodyHandle| {
                world
                    .multibody_joints
                    .rigid_body_link(h)
                    .copied()
                    .unwrap_or_default()
            };
            let legs: [Leg; LEG_COUNT] = std::array::from_fn(|k| {
                let (mount, hip, leg, toe, toe_collider) = legs[k];
                Leg {
                    mb: link_of(&world, mount).multibody,
                    mount,
                    hip,
                    leg,
                    toe,
                    toe_collider,
                    hip_link: link_of(&world, hip).id,
                    leg_link: link_of(&world, leg).id,
                    toe_link: link_of(&world, toe).id,
                    hip_dof: 0,
                }
            });
            Legs::Multibody(Box::new(legs))
        };
        let mut plant = DynamicPlant {
            world,
            body,
            belly,
            ground,
            ground_body,
            ground_offset_m: (0.0, 0.0),
            legs,
            hips_b,
            params,
            terrain,
            push_force_n: Vector3::zeros(),
            push_left_s: 0.0,
            locked: None,
            start_x_m: 0.0,
            state: PlantState::empty(),
            boulder_tiles: Vec::new(),
            boulder_range: [0, -1, 0, -1],
            shaft_colliders,
        };
        plant.follow_with_boulders();
        // Multibody legs: the DOF indices (links are stored in insertion order; each contributes
        // its ndofs), the rotor armature, damping and the leg springs.
        let (b_hip, c_r) = (m.viscous_damping_nm_s_per_rad, r.leg_damping_n_s_per_m);
        for k in 0..LEG_COUNT {
            let Legs::Multibody(legs) = &plant.legs else {
                break;
            };
            let dofs = plant.dof_starts(legs[k].mb);
            let Legs::Multibody(legs) = &mut plant.legs else {
                break;
            };
            let leg = &mut legs[k];
            leg.hip_dof = dofs[leg.hip_link];
            if let Some(mbody) = plant.world.multibody_joints.get_multibody_mut(leg.mb) {
                let bend_dof = dofs[leg.leg_link];
                let radial_dof = dofs[leg.toe_link];
                mbody.armature_mut()[leg.hip_dof] = armature;
                mbody.damping_mut()[leg.hip_dof] = b_hip;
                mbody.damping_mut()[bend_dof] = 0.0;
                mbody.damping_mut()[radial_dof] = c_r;
                if let Some(link) = mbody.link_mut(leg.leg_link) {
                    link.joint.set_spring(REVOLUTE_COORD, kappa, 0.0);
                }
                if let Some(link) = mbody.link_mut(leg.toe_link) {
                    link.joint
                        .set_spring(PRISMATIC_COORD, r.leg_stiffness_n_per_m, 0.0);
                }
            }
        }
        plant.set_hip_coords(angle_rad);
        plant
    }

    /// First generalized-coordinate index of every link.
    fn dof_starts(&self, mb: MultibodyIndex) -> Vec<usize> {
        let Some(mbody) = self.world.multibody_joints.get_multibody(mb) else {
            return vec![0; 4];
        };
        let mut out = Vec::with_capacity(mbody.num_links());
        let mut acc = 0;
        for i in 0..mbody.num_links() {
            out.push(acc);
            acc += mbody.link(i).map_or(0, |l| l.joint.ndofs());
        }
        out
    }

    /// Set the hip joint coordinates (relative to zero) and zero the other joints' offsets.
    fn set_hip_coords(&mut self, angle_rad: &[f64; LEG_COUNT]) {
        let legs = match &mut self.legs {
            Legs::Multibody(legs) => legs,
            Legs::Massless(legs) => {
                legs.place(angle_rad);
                return;
            }
        };
        for (leg, &a) in legs.iter().zip(angle_rad) {
            if let Some(mbody) = self.world.multibody_joints.get_multibody_mut(leg.mb)
                && let Some(link) = mbody.link_mut(leg.hip_link)
            {
                let now = link.joint.coords()[REVOLUTE_COORD];
                link.joint.apply_displacement(&[a - now]);
            }
        }
    }

    /// Put the body at `pos`/`rot` at rest with the hips at `angle_rad` and every leg unloaded.
    fn place(
        &mut self,
        pos: &Vector3<f64>,
        rot: &UnitQuaternion<f64>,
        angle_rad: &[f64; LEG_COUNT],
    ) {
        let q = rot.quaternion();
        let pose = Pose::from_parts(v(pos), Rotation::from_xyzw(q.i, q.j, q.k, q.w));
        if let Some(b) = self.world.bodies.get_mut(self.body) {
            b.set_position(pose, true);
            b.set_linvel(Vector::ZERO, true);
            b.set_angvel(Vector::ZERO, true);
        }
        self.set_hip_coords(angle_rad);
        let legs: &[Leg] = match &self.legs {
            Legs::Multibody(legs) => &legs[..],
            Legs::Massless(_) => &[],
        };
        for (k, leg) in legs.iter().enumerate() {
            let hip_w = pose.translation + pose.rotation * self.hips_b[k];
            if let Some(m) = self.world.bodies.get_mut(leg.mount) {
                m.set_position(Pose::from_parts(hip_w, pose.rotation), true);
                m.set_linvel(Vector::ZERO, true);
                m.set_angvel(Vector::ZERO, true);
            }
            if let Some(mbody) = self.world.multibody_joints.get_multibody_mut(leg.mb) {
                mbody.generalized_velocity_mut().fill(0.0);
                mbody.forward_kinematics(&self.world.bodies, true);
                mbody.update_rigid_bodies(&mut self.world.bodies, true);
            }
        }
        self.start_x_m = pos.x;
        self.fill_state();
    }

    /// Run `seconds` of physics at `dt_s` with zero motor torque (hips as locked or free as
    /// they are); then distance counts from here.
    fn settle(&mut self, seconds: f64, dt_s: f64) {
        let n = (seconds / dt_s).round() as usize;
        for _ in 0..n {
            self.step(&[0.0; LEG_COUNT], dt_s);
        }
        self.start_x_m = self.body_pose().0.x;
        self.state.distance_travelled_m = 0.0;
    }

    /// Lock the hips at `angle_rad` with stiff implicit springs (a stiff position servo), or
    /// release them (`None`): then only the motor torques hold the legs.
    pub fn lock_hips(&mut self, angle_rad: Option<&[f64; LEG_COUNT]>) {
        self.locked = angle_rad.copied();
        let b_hip = self.hip_damping();
        let legs = match &mut self.legs {
            Legs::Multibody(legs) => legs,
            Legs::Massless(legs) => {
                legs.lock(angle_rad.map(|a| {
                    (
                        HIP_LOCK_STIFFNESS_NM_PER_RAD,
                        HIP_LOCK_DAMPING_NM_S_PER_RAD,
                        *a,
                    )
                }));
                return;
            }
        };
        for (k, leg) in legs.iter().enumerate() {
            if let Some(mbody) = self.world.multibody_joints.get_multibody_mut(leg.mb) {
                let (kk, rest, c) = match angle_rad {
                    Some(a) => (
                        HIP_LOCK_STIFFNESS_NM_PER_RAD,
                        a[k],
                        HIP_LOCK_DAMPING_NM_S_PER_RAD,
                    ),
                    None => (0.0, 0.0, b_hip),
                };
                mbody.damping_mut()[leg.hip_dof] = c;
                if let Some(link) = mbody.link_mut(leg.hip_link) {
                    link.joint.set_spring(REVOLUTE_COORD, kk, rest);
                }
            }
        }
    }

    fn hip_damping(&self) -> f64 {
        self.params.hip_viscous_nm_s_per_rad
    }

    // ---- run time ------------------------------------------------------------------------------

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

    /// Total mechanical energy, J: kinetic (links and the rotors' armature) + gravity (relative to
    /// z = 0) + the bending, radial and (when locked) hip-lock springs.
    pub fn mechanical_energy_j(&self) -> f64 {
        let g = self.params.gravity_m_s2;
        let mut e = 0.0;
        let mut handles = vec![self.body];
        let legs = match &self.legs {
            Legs::Multibody(legs) => legs,
            Legs::Massless(legs) => {
                if let Some(b) = self.world.bodies.get(self.body) {
                    e += b.kinetic_energy() + b.mass() * g * b.center_of_mass().z;
                }
                let motion = self.body_motion();
                return e + legs.energy_j(&motion) + legs.shaft_energy_j(&self.terrain, &motion);
            }
        };
        for l in legs.iter() {
            handles.extend([l.mount, l.hip, l.leg, l.toe]);
        }
        for h in handles {
            if let Some(b) = self.world.bodies.get(h) {
                e += b.kinetic_energy() + b.mass() * g * b.center_of_mass().z;
            }
        }
        let qd = self.hip_velocities_rad_s();
        let q = self.hip_angles_rad();
        for (k, leg) in legs.iter().enumerate() {
            e += 0.5 * self.params.armature_kg_m2 * qd[k] * qd[k];
            let (qb, _) = self.joint_state(k, leg.leg_link, REVOLUTE_COORD);
            let (qr, _) = self.joint_state(k, leg.toe_link, PRISMATIC_COORD);
            e += 0.5 * self.params.kappa_nm_per_rad * qb * qb;
            e += 0.5 * self.params.radial_n_per_m * qr * qr;
            if let Some(a) = &self.locked {
                e += 0.5 * HIP_LOCK_STIFFNESS_NM_PER_RAD * (q[k] - a[k]).powi(2);
            }
        }
        e
    }

    /// One physics step of `dt_s` with the motors' torques on the legs `hip_torque_nm` (+θ
    /// direction, N·m at the leg), held constant over the step. The reaction acts on the body.
    pub fn step(&mut self, hip_torque_nm: &[f64; LEG_COUNT], dt_s: f64) -> &PlantState {
        if !(dt_s > 0.0 && dt_s.is_finite()) {
            return &self.state;
        }
        if (self.world.integration_parameters.dt - dt_s).abs() > 1e-15 {
            self.world.integration_parameters.dt = dt_s;
        }
        self.follow_with_boulders();
        let pushing = self.push_left_s > 0.0;
        let (_, rot) = self.body_pose();
        let legs = match &mut self.legs {
            Legs::Multibody(legs) => legs,
            Legs::Massless(legs) => {
                // The legs' wrench for this step from the start-of-step motion, then the body.
                let motion = body_motion(&self.world, self.body);
                let w = legs.step(&self.terrain, &motion, hip_torque_nm, dt_s);
                let mut f = w.force_n;
                if pushing {
                    f += self.push_force_n;
                }
                if let Some(b) = self.world.bodies.get_mut(self.body) {
                    b.reset_forces(false);
                    b.reset_torques(false);
                    b.add_force(v(&f), false);
                    b.add_torque(v(&w.torque_nm), false);
                }
                self.world.step();
                if pushing {
                    self.push_left_s -= dt_s;
                }
                self.fill_state();
                self.follow_with_ground();
                return &self.state;
            }
        };
        // Hip axis −y of the body, in the world.
        let axis = v(&(rot * -Vector3::y()));
        // The pair acts on the hip link and its mount (welded to the body), so it stays inside
        // the leg's multibody: exactly a generalized force on the hip DOF.
        for (leg, &tau) in legs.iter().zip(hip_torque_nm) {
            let tau = if tau.is_finite() { tau } else { 0.0 };
            if let Some(h) = self.world.bodies.get_mut(leg.hip) {
                h.reset_torques(false);
                h.add_torque(axis * tau, false);
            }
            if let Some(m) = self.world.bodies.get_mut(leg.mount) {
                m.reset_torques(false);
                m.add_torque(-axis * tau, false);
            }
        }
        if let Some(b) = self.world.bodies.get_mut(self.body) {
            b.reset_forces(false);
            if pushing {
                b.add_force(v(&self.push_force_n), false);
            }
        }
        self.world.step();
        if pushing {
            self.push_left_s -= dt_s;
        }
        self.fill_state();
        self.follow_with_ground();
        &self.state
    }

    /// The ground heightfield is a finite window (see the module doc); a long walk would leave
    /// it. When the body comes within [`GROUND_MARGIN_M`] of the window's edge, the window is
    /// rebuilt centred on the body, shifted by whole cells so its samples are the same points of
    /// the same height function: the surface under the robot does not change, only its extent.
    /// Contacts restart on the new collider (one step without warm-started impulses).
    fn follow_with_ground(&mut self) {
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
    fn follow_with_boulders(&mut self) {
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
                    super::boulders::BoulderShape::Box(c) => ColliderBuilder::cuboid(
                        c.half_extents.x,
                        c.half_extents.y,
                        c.half_extents.z,
                    ),
                    super::boulders::BoulderShape::Ball(ball) => ColliderBuilder::ball(ball.radius),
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

    /// Ground and boulders → collider `c` force over the last step, world frame, N, and whether
    /// any contact point carried load: [`Self::contact_force`] summed over every contact pair
    /// of `c` (on `boulders:` a toe, the belly or a shaft may touch several).
    fn contact_force_all(&self, c: ColliderHandle) -> (Vector3<f64>, bool) {
        let mut f = Vector3::zeros();
        let mut loaded = false;
        for pair in self.world.narrow_phase.contact_pairs_with(c) {
            let (fp, lp) = self.pair_force(pair, c);
            f += fp;
            loaded |= lp;
        }
        (f, loaded)
    }

    /// The boulders' force on each leg's shaft over the last step, world frame, N (zero off
    /// `boulders:`).
    pub fn shaft_forces_n(&self) -> [Vector3<f64>; LEG_COUNT] {
        match &self.legs {
            Legs::Massless(legs) => {
                let report = legs.report(&self.body_motion());
                std::array::from_fn(|k| report[k].shaft_force_world_n)
            }
            Legs::Multibody(_) => std::array::from_fn(|k| {
                self.shaft_colliders
                    .get(k)
                    .map_or(Vector3::zeros(), |&c| self.contact_force_all(c).0)
            }),
        }
    }

    /// Ground → collider `c` force over the last step, world frame, N, and whether any contact
    /// point carried load.
    fn contact_force(&self, c: ColliderHandle) -> (Vector3<f64>, bool) {
        let Some(pair) = self.world.narrow_phase.contact_pair(c, self.ground) else {
            return (Vector3::zeros(), false);
        };
        self.pair_force(pair, c)
    }

    /// The force of contact pair `pair` on its collider `c` over the last step, world frame,
    /// N, and whether any contact point carried load.
    fn pair_force(&self, pair: &ContactPair, c: ColliderHandle) -> (Vector3<f64>, bool) {
        let dt = self.world.integration_parameters.dt;
        let Some(rigid) = pair.rigid() else {
            return (Vector3::zeros(), false);
        };
        // Impulses are those applied to collider1's body along force_dir1 = −normal and rapier's
        // tangent basis of force_dir1 (`compute_tangent_contact_directions`).
        let sign = if pair.collider1 == c { 1.0 } else { -1.0 };
        let mut f = Vector::ZERO;
        let mut loaded = false;
        for m in rigid.solver_manifolds() {
            let d1 = -m.data.normal;
            let t1 = d1.orthonormal_vector();
            let t2 = d1.cross(t1);
            for p in &m.points {
                let imp = p.data.impulse;
                if imp > 0.0 {
                    loaded = true;
                }
                f += d1 * imp + t1 * p.data.tangent_impulse.x + t2 * p.data.tangent_impulse.y;
            }
        }
        (nv(f * (sign / dt)), loaded)
    }

    /// The body's kinematics for the massless legs.
    fn body_motion(&self) -> BodyMotion {
        body_motion(&self.world, self.body)
    }

    fn fill_state(&mut self) {
        let (pos, rot) = self.body_pose();
        let kappa = self.params.kappa_nm_per_rad;
        if let Legs::Massless(legs) = &self.legs {
            let report = legs.report(&body_motion(&self.world, self.body));
            let slipping = legs.slipping();
            let s = &mut self.state;
            for (k, r) in report.iter().enumerate() {
                s.hip_load_torque_nm[k] = r.load_torque_nm;
                s.hip_load_stiffness_nm_per_rad[k] = if r.contact { -kappa } else { 0.0 };
                s.contact[k] = r.contact;
                s.slipping[k] = slipping[k] && r.contact;
                s.toe_force_world_n[k] = r.toe_force_world_n;
                if r.shaft_contact {
                    // A shaft on a boulder: its load is the leg's too.
                    s.hip_load_torque_nm[k] += r.shaft_torque_nm;
                    s.hip_load_stiffness_nm_per_rad[k] += legs.shaft_stiffness_nm_per_rad()[k];
                    s.toe_force_world_n[k] += r.shaft_force_world_n;
                    s.contact[k] = true;
                }
            }
        }
        let mb_legs: &[Leg] = match &self.legs {
            Legs::Multibody(legs) => &legs[..],
            Legs::Massless(_) => &[],
        };
        let boulders = self.terrain.boulders().is_some();
        for (k, &leg) in mb_legs.iter().enumerate() {
            let (qb, _) = self.joint_state(k, leg.leg_link, REVOLUTE_COORD);
            let (f, loaded) = if boulders {
                // The toe on the ground or a boulder, and the shaft on boulders (its moment
                // about the hip is already in the bending spring's).
                let (ft, lt) = self.contact_force_all(leg.toe_collider);
                let (fs, ls) = self
                    .shaft_colliders
                    .get(k)
                    .map_or((Vector3::zeros(), false), |&c| self.contact_force_all(c));
                (ft + fs, lt || ls)
            } else {
                self.contact_force(leg.toe_collider)
            };
            let slip = loaded
                && self.world.bodies.get(leg.toe).is_some_and(|t| {
                    let vt = nv(t.linvel());
                    let p = nv(t.translation());
                    let n = self.terrain.normal(p.x, p.y);
                    (vt - n * vt.dot(&n)).norm() > SLIP_SPEED_M_S
                });
            let s = &mut self.state;
            s.hip_load_torque_nm[k] = kappa * qb;
            s.hip_load_stiffness_nm_per_rad[k] = if loaded { -kappa } else { 0.0 };
            s.contact[k] = loaded;
            s.slipping[k] = slip;
            s.toe_force_world_n[k] = if loaded { f } else { Vector3::zeros() };
        }
        let (fb, belly_loaded) = if self.terrain.boulders().is_some() {
            self.contact_force_all(self.belly)
        } else {
            self.contact_force(self.belly)
        };
        let (roll, pitch, yaw) = rot.euler_angles();
        let s = &mut self.state;
        s.body_position_m = pos;
        s.body_rpy_rad = [roll, pitch, yaw];
        s.belly_force_n = if belly_loaded { fb.z } else { 0.0 };
        s.converged = true;
        s.iterations = 0;
        s.residual = 0.0;
        s.body_up = !belly_loaded;
        s.distance_travelled_m = pos.x - self.start_x_m;
    }
}

/// Body kinematics (world frame) of rigid body `h` of `world`, at rest if it is missing.
fn body_motion(world: &PhysicsWorld, h: RigidBodyHandle) -> BodyMotion {
    match world.bodies.get(h) {
        Some(b) => BodyMotion {
            position_m: nv(b.translation()),
            rotation: nq(b.rotation()),
            linvel_m_s: nv(b.linvel()),
            angvel_rad_s: nv(b.angvel()),
        },
        None => BodyMotion {
            position_m: Vector3::zeros(),
            rotation: UnitQuaternion::identity(),
            linvel_m_s: Vector3::zeros(),
            angvel_rad_s: Vector3::zeros(),
        },
    }
}

/// How close the body may come to the ground window's edge before it moves, m.
const GROUND_MARGIN_M: f64 = 1.5;

/// The ground window of a terrain at start-up: x ∈ [x0, x1], y ∈ [−half_y, half_y], and its cell, m.
fn ground_window(terrain: &Terrain) -> (f64, f64, f64, f64) {
    if terrain.is_planar() {
        (-PLANE_HALF_M, PLANE_HALF_M, PLANE_HALF_M, PLANE_CELL_M)
    } else {
        (ROUGH_X0_M, ROUGH_X1_M, ROUGH_HALF_Y_M, ROUGH_CELL_M)
    }
}

/// The ground collider for a terrain: a heightfield of [`Terrain::height_m`] (see the module doc
/// for the grids) over the start-up window shifted by `offset_m` (whole cells), rotated so the
/// heightfield's up axis (+y) is world +z.
fn ground_collider(terrain: &Terrain, offset_m: (f64, f64)) -> ColliderBuilder {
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

/// Build the dynamic plant for `cfg.sim.terrain` sitting (a convenience for tests and benches).
pub fn sitting_plant(cfg: &Config) -> Result<DynamicPlant, String> {
    let spec = TerrainSpec::parse(&cfg.sim.terrain)?;
    Ok(DynamicPlant::new(cfg, Terrain::new(&spec, &cfg.sim)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::plant::Plant;

    /// The physics steps the pendulum, drop and slope tests check: 1 kHz and 500 Hz, s (the
    /// stance test settles at 1 kHz only; see it for 500 Hz).
    const VALIDATED_STEPS_S: [f64; 2] = [1e-3, 2e-3];

    /// Every validation test runs on both leg models (`both_leg_models!`).
    macro_rules! both_leg_models {
        ($name:ident) => {
            mod $name {
                #[test]
                fn massless() {
                    super::$name(super::LegModel::Massless)
                }
                #[test]
                fn multibody() {
                    super::$name(super::LegModel::Multibody)
                }
            }
        };
    }

    fn cfg_for(terrain: &str, model: LegModel) -> Config {
        let mut cfg = Config::default();
        cfg.sim.terrain = terrain.into();
        cfg.sim.leg_model = model;
        cfg
    }

    fn terrain(cfg: &Config) -> Terrain {
        Terrain::new(&TerrainSpec::parse(&cfg.sim.terrain).unwrap(), &cfg.sim)
    }

    fn mg(cfg: &Config) -> f64 {
        cfg.robot.mass_kg * cfg.robot.gravity_m_s2
    }

    /// Per-leg agreement of the dynamic stance's hip torques with the quasi-static plant's, as a
    /// fraction of the largest quasi-static |τ|, and the relative error of their sum.
    fn stance_vs_quasi_static(
        terrain_spec: &str,
        angle: f64,
        model: LegModel,
    ) -> (f64, f64, [f64; 6], [f64; 6]) {
        let cfg = cfg_for(terrain_spec, model);
        let p = DynamicPlant::new_standing(&cfg, terrain(&cfg), &[angle; LEG_COUNT]);
        let q = Plant::new_standing(&cfg, terrain(&cfg), &[angle; LEG_COUNT]);
        let (d, e) = (p.state().hip_load_torque_nm, q.state().hip_load_torque_nm);
        let scale = e.iter().fold(0.0f64, |m, t| m.max(t.abs()));
        let worst = (0..LEG_COUNT).fold(0.0f64, |m, k| m.max((d[k] - e[k]).abs() / scale));
        let (sd, se): (f64, f64) = (d.iter().sum(), e.iter().sum());
        assert!(p.state().contact.iter().all(|&c| c), "{:?}", p.state());
        let fz: f64 = p.state().toe_force_world_n.iter().map(|f| f.z).sum();
        assert!((fz - mg(&cfg)).abs() < 0.01 * mg(&cfg), "Σ Fz {fz}");
        (worst, (sd - se).abs() / se.abs(), d, e)
    }

    /// Dropped onto its legs (hips locked: a stiff position servo), the body settles where the
    /// quasi-static plant's equilibrium is: the sum of the hip torques within 5 %, and each leg's
    /// within 5 % of the stance's largest torque on the slope. On flat ground with tilted legs
    /// the split between front and rear legs is statically indeterminate (internal fore–aft toe
    /// forces, set by the touchdown history and rapier's velocity-level friction, which creeps),
    /// and agrees to 8 % at one solver substep (4.4 % at two): bounded at 10 % there. Settled at
    /// 1 kHz only: one more second at a 2 ms step moves the flat split to 12 % (sum 2.7 %), so
    /// the 500 Hz plant fails this bound (docs/results.md, simulator speed).
    fn settled_stance_hip_torques_match_the_quasi_static_plant(model: LegModel) {
        for (t, a, per_leg) in [("flat", 0.2, 0.10), ("slope:10:0", 0.0, 0.05)] {
            let (worst, sum, d, e) = stance_vs_quasi_static(t, a, model);
            println!(
                "{t} θ={a}: worst per-leg {worst:.4}, sum {sum:.4}\n dyn {d:.4?}\n qs  {e:.4?}"
            );
            assert!(worst < per_leg, "{t}: per leg {worst}: {d:?} vs {e:?}");
            assert!(sum < 0.05, "{t}: Σ τ {sum}: {d:?} vs {e:?}");
        }
        // Straight legs on flat ground: both carry the weight with (near) zero torque.
        let cfg = cfg_for("flat", model);
        let p = DynamicPlant::new_standing(&cfg, terrain(&cfg), &[0.0; LEG_COUNT]);
        let s = p.state();
        assert!(s.body_up && s.contact.iter().all(|&c| c));
        assert!(s.hip_load_torque_nm.iter().all(|t| t.abs() < 1e-3), "{s:?}");
        // Hip height = L − m g/(6 k_r), as the quasi-static plant's (less the contact's 0.1 mm).
        let r = &cfg.robot;
        let h = r.leg_length_m - mg(&cfg) / 6.0 / r.leg_stiffness_n_per_m;
        assert!(
            (s.body_position_m.z - h).abs() < 3e-4,
            "{} vs {h}",
            s.body_position_m.z
        );
    }

    /// One leg as a pendulum: body fixed in the air, no damping, no motor torque. The small-
    /// amplitude period is 2π·sqrt(J/(m g l)) with J = J_rotor·N² + the leg's inertia about the
    /// hip and m g l the leg's gravity moment (rod + toe).
    fn free_leg_swings_with_the_pendulum_period(model: LegModel) {
        for dt in VALIDATED_STEPS_S {
            pendulum_period_at(dt, model);
        }
    }

    fn pendulum_period_at(dt: f64, model: LegModel) {
        let mut cfg = cfg_for("flat", model);
        cfg.motor.viscous_damping_nm_s_per_rad = 0.0;
        let mut p = DynamicPlant::new_standing(&cfg, terrain(&cfg), &[0.0; LEG_COUNT]);
        let (pos, rot) = p.body_pose();
        let a0 = [0.05, 0.0, 0.0, 0.0, 0.0, 0.0];
        p.place(&(pos + Vector3::new(0.0, 0.0, 1.0)), &rot, &a0);
        if let Some(b) = p.world.bodies.get_mut(p.body) {
            b.set_body_type(rapier3d_f64::dynamics::RigidBodyType::Fixed, true);
        }
        p.lock_hips(None);
        let dp = *p.params();
        let j = dp.armature_kg_m2 + cfg.robot.leg_inertia_kg_m2;
        let l = cfg.robot.leg_length_m;
        let mgl =
            dp.gravity_m_s2 * (dp.leg_link_mass_kg * l / 2.0 + dp.toe_mass_kg * dp.toe_centre_m);
        let expect = std::f64::consts::TAU * (j / mgl).sqrt();
        let mut prev = p.hip_angles_rad()[0];
        let mut crossings = Vec::new();
        for i in 1..=(12.0 / dt).round() as usize {
            p.step(&[0.0; LEG_COUNT], dt);
            let a = p.hip_angles_rad()[0];
            if prev < 0.0 && a >= 0.0 {
                crossings.push((i as f64 - a / (a - prev)) * dt);
            }
            prev = a;
        }
        assert!(crossings.len() >= 3, "{crossings:?}");
        let periods: Vec<f64> = crossings.windows(2).map(|w| w[1] - w[0]).collect();
        let mean = periods.iter().sum::<f64>() / periods.len() as f64;
        println!("dt {dt}: pendulum: period {mean:.4} s, expected {expect:.4} s ({periods:?})");
        assert!((mean - expect).abs() < 0.02 * expect, "{mean} vs {expect}");
        // The other legs hang still.
        assert!(p.hip_angles_rad()[1..].iter().all(|a| a.abs() < 1e-3));
    }

    /// Dropped from 3 cm with the hips free (only their viscous friction), the total mechanical
    /// energy (kinetic + gravity + leg springs) never rises above where it started.
    fn a_free_drop_creates_no_energy(model: LegModel) {
        for dt in VALIDATED_STEPS_S {
            free_drop_at(dt, model);
        }
    }

    fn free_drop_at(dt: f64, model: LegModel) {
        let cfg = cfg_for("flat", model);
        let mut p = DynamicPlant::new_standing(&cfg, terrain(&cfg), &[0.3; LEG_COUNT]);
        let (pos, rot) = p.body_pose();
        p.place(
            &(pos + Vector3::new(0.0, 0.0, 0.03)),
            &rot,
            &[0.3; LEG_COUNT],
        );
        p.lock_hips(None);
        let e0 = p.mechanical_energy_j();
        let mut worst = f64::MIN;
        let mut last = e0;
        for _ in 0..(1.5 / dt).round() as usize {
            p.step(&[0.0; LEG_COUNT], dt);
            last = p.mechanical_energy_j();
            worst = worst.max(last - e0);
        }
        println!("dt {dt}: drop: E0 {e0:.4} J, max rise {worst:.6} J, end {last:.4} J");
        // Tolerance: 1 % of the drop's potential energy m·g·3 cm (≈ 0.03 J).
        assert!(worst < 0.01 * mg(&cfg) * 0.03, "energy rose by {worst} J");
        assert!(last < e0, "the drop dissipates");
    }

    /// With the legs locked, the robot stands on a slope shallower than atan μ and slides down
    /// one steeper than it (μ = 0.3: atan μ = 16.7°).
    fn slides_on_a_slope_steeper_than_atan_mu_only(model: LegModel) {
        for (dt, (deg, slides)) in VALIDATED_STEPS_S
            .into_iter()
            .flat_map(|dt| [(dt, (12.0, false)), (dt, (22.0, true))])
        {
            let mut cfg = cfg_for(&format!("slope:{deg}:0"), model);
            cfg.sim.friction_mu = 0.3;
            let mut p = DynamicPlant::new_standing(&cfg, terrain(&cfg), &[0.0; LEG_COUNT]);
            let x0 = p.state().body_position_m.x;
            let mut slipped = false;
            for _ in 0..(1.0 / dt).round() as usize {
                slipped |= p.step(&[0.0; LEG_COUNT], dt).slipping.iter().any(|&s| s);
            }
            let dx = p.state().body_position_m.x - x0;
            println!("dt {dt}: slope {deg}°, μ 0.3: dx {dx:.5} m in 1 s, slipped {slipped}");
            if slides {
                assert!(dx < -0.05 && slipped, "{deg}°: dx {dx}");
            } else {
                assert!(dx.abs() < 2e-3 && !slipped, "{deg}°: dx {dx}");
            }
        }
    }

    fn sitting_belly_carries_the_weight(model: LegModel) {
        let cfg = cfg_for("flat", model);
        let p = DynamicPlant::new(&cfg, terrain(&cfg));
        let s = p.state();
        assert!(!s.body_up && s.contact.iter().all(|&c| !c), "{s:?}");
        assert!(
            (s.belly_force_n - mg(&cfg)).abs() < 0.01 * mg(&cfg),
            "{}",
            s.belly_force_n
        );
        let a = p.hip_angles_rad();
        assert!(
            a.iter().all(|x| (x - cfg.sit.angle_rad).abs() < 1e-3),
            "{a:?}"
        );
    }

    fn push_moves_the_body_and_friction_changes_take_effect(model: LegModel) {
        let cfg = cfg_for("flat", model);
        let mut p = DynamicPlant::new_standing(&cfg, terrain(&cfg), &[0.0; LEG_COUNT]);
        let y0 = p.state().body_position_m.y;
        // Below μ m g: it holds.
        p.push_body(Vector3::new(0.0, 0.5 * 0.8 * mg(&cfg), 0.0), 0.2);
        for _ in 0..300 {
            p.step(&[0.0; LEG_COUNT], 1e-3);
        }
        assert!((p.state().body_position_m.y - y0).abs() < 2e-3);
        // On nearly frictionless ground the same push slides it.
        p.set_friction(0.05);
        p.push_body(Vector3::new(0.0, 0.5 * 0.8 * mg(&cfg), 0.0), 0.2);
        for _ in 0..300 {
            p.step(&[0.0; LEG_COUNT], 1e-3);
        }
        assert!(
            p.state().body_position_m.y - y0 > 0.02,
            "{}",
            p.state().body_position_m.y
        );
    }

    fn identical_inputs_give_bit_identical_states(model: LegModel) {
        let run = || {
            let cfg = cfg_for("rubble:5", model);
            let mut p = DynamicPlant::new(&cfg, terrain(&cfg));
            let mut trace = Vec::new();
            for i in 0..500 {
                let tau = [0.5 * (i as f64 * 0.01).sin(); LEG_COUNT];
                trace.push(format!("{:?}", p.step(&tau, 1e-3)));
            }
            trace
        };
        assert_eq!(run(), run());
    }

    fn every_terrain_builds_and_holds_the_sitting_robot(model: LegModel) {
        let boulders = (1..=3).flat_map(|s| {
            [
                (format!("boulders:{s}"), 0.04),
                (format!("boulders:{s}"), 0.09),
            ]
        });
        for (t, rock_h) in ["flat", "slope:10:5", "rocks:1", "step:0.05", "rubble:2"]
            .into_iter()
            .map(|t| (t.to_string(), 0.04))
            .chain(boulders)
        {
            let t = t.as_str();
            let mut cfg = cfg_for(t, model);
            cfg.sim.rock_height_m = rock_h;
            let mut p = DynamicPlant::new(&cfg, terrain(&cfg));
            for _ in 0..200 {
                p.step(&[0.0; LEG_COUNT], 1e-3);
            }
            let s = p.state();
            let z = p
                .terrain()
                .height_m(s.body_position_m.x, s.body_position_m.y);
            assert!(
                s.body_position_m.z > z,
                "{t} ({rock_h} m): fell through: {s:?}"
            );
            assert!(s.belly_force_n > 0.5 * mg(&cfg), "{t} ({rock_h} m): {s:?}");
        }
    }

    /// Σ of the belly's contact forces whose normal is more than 45° off the ground's: the
    /// belly box is flat, so on a height field these are the triangles' internal edges hitting
    /// its side faces (no terrain here has a wall), N.
    fn belly_side_force_n(p: &DynamicPlant) -> f64 {
        let dt = p.world.integration_parameters.dt;
        let Some(rigid) = p
            .world
            .narrow_phase
            .contact_pair(p.belly, p.ground)
            .and_then(|pair| pair.rigid())
        else {
            return 0.0;
        };
        let (pos, _) = p.body_pose();
        let up = v(&p.terrain.normal(pos.x, pos.y));
        rigid
            .solver_manifolds()
            .iter()
            .filter(|m| m.data.normal.dot(up).abs() < std::f64::consts::FRAC_1_SQRT_2)
            .flat_map(|m| m.points.iter().map(|pt| pt.data.impulse.max(0.0)))
            .sum::<f64>()
            / dt
    }

    /// A robot standing up from sitting, its hips on a stiff PD servo along the stand's
    /// minimum-jerk ramp (sit → 0 in 1.5 s, 13.3 N·m limit). Returns the largest side force on
    /// the belly (`belly_side_force_n`), N, and whether the body ended up off the ground.
    fn stand_up(cfg: &Config) -> (f64, bool) {
        let mut p = DynamicPlant::new(cfg, terrain(cfg));
        let th0 = p.hip_angles_rad();
        let (kp, kd) = (80.0, 4.0);
        let mut side: f64 = belly_side_force_n(&p);
        for i in 0..2500 {
            let u = (i as f64 * 1e-3 / 1.5).min(1.0);
            let s = u * u * u * (10.0 - 15.0 * u + 6.0 * u * u);
            let (th, w) = (p.hip_angles_rad(), p.hip_velocities_rad_s());
            let tau: [f64; LEG_COUNT] = std::array::from_fn(|k| {
                (-kp * (th[k] - th0[k] * (1.0 - s)) - kd * w[k]).clamp(-13.3, 13.3)
            });
            p.step(&tau, 1e-3);
            side = side.max(belly_side_force_n(&p));
        }
        (side, p.state().body_up)
    }

    fn the_belly_does_not_catch_on_the_height_fields_internal_edges(model: LegModel) {
        // Plant 36 of `hexd bench robust` (seed 1): with a sharp belly box (no rounding) its
        // belly rested against the height field's internal edges with 40–65 N of side force
        // and, in the bench, wedged between side contacts of 1.9–3.8 kN from three directions
        // when the toes landed; the drives then pushed 13.3 N·m per leg for 0.7 s and the body
        // never moved.
        let mut plant36 = Config::default();
        plant36.sim.leg_model = model;
        plant36.sim.terrain = "step:0.088".into();
        let v = &mut plant36.sim.plant_variation;
        (v.mass_factor, v.com_offset_m) = (0.74, [-0.014, 0.015]);
        (v.stiffness_factor, v.rotor_inertia_factor) = (0.60, 1.87);
        plant36.sim.friction_mu = 0.63;
        let plant36 = plant36.sim.plant_variation.plant_config(&plant36);
        for (name, cfg) in [
            ("plant 36", plant36),
            ("rocks:1663", cfg_for("rocks:1663", model)),
            ("rubble:2", cfg_for("rubble:2", model)),
            ("step:0.05", cfg_for("step:0.05", model)),
        ] {
            let (side, up) = stand_up(&cfg);
            println!("{name}: largest belly side force {side:.1} N, body up {up}");
            assert!(
                side < 0.01 * mg(&cfg),
                "{name}: {side:.1} N on the belly's sides"
            );
            assert!(up, "{name}: did not stand up");
        }
    }

    both_leg_models!(settled_stance_hip_torques_match_the_quasi_static_plant);
    both_leg_models!(free_leg_swings_with_the_pendulum_period);
    both_leg_models!(a_free_drop_creates_no_energy);
    both_leg_models!(slides_on_a_slope_steeper_than_atan_mu_only);
    both_leg_models!(sitting_belly_carries_the_weight);

    /// On its back, the operator sets it down belly first where it lies, facing the same way,
    /// and it rests there; after that it stands up as from sitting.
    fn a_robot_on_its_back_is_righted_where_it_lies(model: LegModel) {
        for spec in ["flat", "rocks:1"] {
            let cfg = cfg_for(spec, model);
            let mut p = DynamicPlant::new(&cfg, terrain(&cfg));
            let sit = [cfg.sit.angle_rad; LEG_COUNT];
            // Roll it onto its back, yawed 30°, 20 cm up, half a metre away; let it land.
            let on_back = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.5)
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
            p.place(&Vector3::new(0.5, 0.2, 0.2), &on_back, &sit);
            for _ in 0..1000 {
                p.step(&[0.0; LEG_COUNT], 1e-3);
            }
            let [roll, pitch, _] = p.state().body_rpy_rad;
            assert!(roll.cos() * pitch.cos() < 0.0, "{spec}: not on its back");
            let (before, rot_before) = p.body_pose();
            p.right_on_belly();
            for _ in 0..1000 {
                p.step(&[0.0; LEG_COUNT], 1e-3);
            }
            let (after, rot_after) = p.body_pose();
            let up = rot_after * Vector3::z();
            assert!(up.z > 0.95, "{spec}: belly not down: up {up:?}");
            let moved = (after - before).xy().norm();
            assert!(moved < 0.05, "{spec}: moved {moved} m");
            let fwd = |r: &UnitQuaternion<f64>| {
                let f = r * Vector3::x();
                f.y.atan2(f.x)
            };
            let turn = (fwd(&rot_after) - fwd(&rot_before)).sin().abs();
            assert!(turn < 0.05, "{spec}: heading changed by {turn}");
            // At rest on its belly (on the rocks the reported belly force also counts the
            // rocks' opposing side pushes, so only on flat ground is it exactly the weight).
            let s = p.state();
            let belly_ok = if spec == "flat" {
                (s.belly_force_n - mg(&cfg)).abs() < 0.05 * mg(&cfg)
            } else {
                s.belly_force_n > 0.5 * mg(&cfg)
            };
            assert!(belly_ok, "{spec}: belly carries {} N", s.belly_force_n);
            let (later, _) = {
                for _ in 0..100 {
                    p.step(&[0.0; LEG_COUNT], 1e-3);
                }
                p.body_pose()
            };
            assert!((later - after).norm() < 1e-3, "{spec}: still moving");
        }
    }
    both_leg_models!(a_robot_on_its_back_is_righted_where_it_lies);
    both_leg_models!(push_moves_the_body_and_friction_changes_take_effect);
    both_leg_models!(identical_inputs_give_bit_identical_states);
    both_leg_models!(every_terrain_builds_and_holds_the_sitting_robot);
    both_leg_models!(the_belly_does_not_catch_on_the_height_fields_internal_edges);

    // ---- boulders ------------------------------------------------------------------------------

    /// A plant on `terrain` with its body held fixed at `pos` (no rotation), hips free at 0.
    fn held_in_the_air(model: LegModel, terrain: Terrain, pos: Vector3<f64>) -> DynamicPlant {
        let cfg = cfg_for("flat", model);
        let mut p = DynamicPlant::bare(&cfg, terrain, &[0.0; LEG_COUNT]);
        p.place(&pos, &UnitQuaternion::identity(), &[0.0; LEG_COUNT]);
        if let Some(b) = p.world.bodies.get_mut(p.body) {
            b.set_body_type(rapier3d_f64::dynamics::RigidBodyType::Fixed, true);
        }
        p
    }

    /// The body held 21 cm up, leg 0 driven forward by a constant 1.5 N·m (free, it would spin
    /// round and round), into (a) the near face of a 12 cm box on the ground, which its toe
    /// meets, and (b) the bottom edge of a bar hanging above the ground, which its shaft meets
    /// while the toe passes under it. Either way the leg stops there, the load torque
    /// opposing the motor, and the other legs hang still.
    fn a_leg_swung_into_a_box_face_stops_at_it(model: LegModel) {
        let cfg = cfg_for("flat", model);
        let hip = Vector3::new(cfg.legs[0].hip_x_m, cfg.legs[0].hip_y_m, 0.21);
        let l = cfg.robot.leg_length_m;
        let tau = 1.5;
        // (face's x from the hip, box's z range, the leg angle at which the leg meets it)
        let toe_case = (0.08, (0.0, 0.12), (0.08 / l).asin());
        let edge = Vector3::new(0.06f64, 0.0, -0.10);
        let shaft_case = (
            edge.x,
            (hip.z - 0.10, hip.z - 0.05),
            edge.x.atan2(-edge.z) - (LEG_RADIUS_M / edge.norm()).asin(),
        );
        for (name, (face_x, (z0, z1), meet_rad)) in [("toe", toe_case), ("shaft", shaft_case)] {
            let centre = Vector3::new(hip.x + face_x + 0.05, hip.y, 0.5 * (z0 + z1));
            let terrain = Terrain::with_boulders(vec![super::super::boulders::Boulder::cuboid(
                centre,
                Vector3::new(0.05, 0.03, 0.5 * (z1 - z0)),
                UnitQuaternion::identity(),
            )]);
            let mut p = held_in_the_air(model, terrain, Vector3::new(0.0, 0.0, hip.z));
            let mut torque = [0.0; LEG_COUNT];
            torque[0] = tau;
            // The leg's angle: the hip's plus the bending spring's give, φ = θ + τ_load/κ (the
            // rotor itself overshoots the leg on the bending spring when the leg stops).
            let kappa = p.params().kappa_nm_per_rad;
            let mut worst = f64::MIN;
            for _ in 0..1500 {
                p.step(&torque, 1e-3);
                worst = worst.max(p.hip_angles_rad()[0] + p.state().hip_load_torque_nm[0] / kappa);
            }
            let s = p.state().clone();
            let a = p.hip_angles_rad();
            println!(
                "{name}: meets at {meet_rad:.4} rad, largest angle {worst:.4}, now {:.4}, load {:.3} N·m, shaft {:?}",
                a[0],
                s.hip_load_torque_nm[0],
                p.shaft_forces_n()[0]
            );
            // The leg behind the face (but for the contact's give and the shaft's share of the
            // bend, τ/κ), the hip at most the bend further.
            assert!(
                worst < meet_rad + tau / kappa + 0.02,
                "{name}: swung through to {worst} (meets at {meet_rad})"
            );
            assert!(
                a[0] < meet_rad + 2.0 * tau / kappa + 0.02,
                "{name}: the hip at {}",
                a[0]
            );
            assert!(a[0] > meet_rad - 0.05, "{name}: stopped short at {}", a[0]);
            assert!(
                (s.hip_load_torque_nm[0] + tau).abs() < 0.2 * tau,
                "{name}: load {} against the motor's {tau}",
                s.hip_load_torque_nm[0]
            );
            assert!(s.contact[0], "{name}: {s:?}");
            assert!(a[1..].iter().all(|x| x.abs() < 1e-3), "{name}: {a:?}");
            if name == "shaft" {
                let f = p.shaft_forces_n()[0];
                assert!(f.x < -0.5 * tau / l, "{name}: shaft force {f}");
            }
        }
    }

    /// Hips locked at 1 rad (toes forward and 3 cm above the ground), each leg's shaft resting
    /// on the front top edge of a 6 cm box under it: the shafts carry the whole robot, each a
    /// share, the toes and the belly nothing.
    fn a_shaft_on_an_edge_carries_the_body(model: LegModel) {
        let cfg = cfg_for("flat", model);
        let th = 1.0f64;
        let (s_edge, z_edge) = (0.10, 0.06);
        let hip_z = z_edge + s_edge * th.cos() + LEG_RADIUS_M / th.sin() + 2e-4;
        let boxes = cfg
            .legs
            .iter()
            .map(|lc| {
                let x_edge = lc.hip_x_m + s_edge * th.sin();
                super::super::boulders::Boulder::cuboid(
                    Vector3::new(x_edge - 0.03, lc.hip_y_m, z_edge / 2.0),
                    Vector3::new(0.03, 0.02, z_edge / 2.0),
                    UnitQuaternion::identity(),
                )
            })
            .collect();
        let mut p = DynamicPlant::bare(&cfg, Terrain::with_boulders(boxes), &[th; LEG_COUNT]);
        p.place(
            &Vector3::new(0.0, 0.0, hip_z),
            &UnitQuaternion::identity(),
            &[th; LEG_COUNT],
        );
        p.lock_hips(Some(&[th; LEG_COUNT]));
        for _ in 0..1500 {
            p.step(&[0.0; LEG_COUNT], 1e-3);
        }
        let s = p.state().clone();
        let shafts = p.shaft_forces_n();
        let fz: f64 = shafts.iter().map(|f| f.z).sum();
        let w = mg(&cfg);
        println!(
            "shafts Fz {:?}, Σ {fz:.2} N of {w:.2}; body z {:.4} (placed {hip_z:.4}); load {:?}",
            shafts.map(|f| (f.z * 100.0).round() / 100.0),
            s.body_position_m.z,
            s.hip_load_torque_nm
        );
        assert!(s.body_up, "the belly touches: {s:?}");
        assert!((fz - w).abs() < 0.03 * w, "Σ shaft Fz {fz} vs weight {w}");
        for k in 0..LEG_COUNT {
            assert!(shafts[k].z > 0.05 * w, "leg {k}: shaft {}", shafts[k]);
            // What the leg reports is the shaft's (the toe is in the air).
            assert!(
                (s.toe_force_world_n[k] - shafts[k]).norm() < 0.01 * w,
                "leg {k}: {} vs {}",
                s.toe_force_world_n[k],
                shafts[k]
            );
            // The shaft's load on the forward-leaning leg turns it up, +θ, against the lock.
            assert!(s.hip_load_torque_nm[k] > 0.1, "leg {k}: {s:?}");
        }
        assert!((s.body_position_m.z - hip_z).abs() < 0.01, "{s:?}");
    }

    /// Dropped from 3 cm onto boulders with the hips free, the mechanical energy (including
    /// the shafts' contact springs) never rises above where it started.
    fn a_free_drop_onto_boulders_creates_no_energy(model: LegModel) {
        for dt in VALIDATED_STEPS_S {
            for (t, h) in [("boulders:1", 0.04), ("boulders:2", 0.09)] {
                let mut cfg = cfg_for(t, model);
                cfg.sim.rock_height_m = h;
                let mut p = DynamicPlant::new_standing(&cfg, terrain(&cfg), &[0.3; LEG_COUNT]);
                let (pos, rot) = p.body_pose();
                p.place(
                    &(pos + Vector3::new(0.0, 0.0, 0.03)),
                    &rot,
                    &[0.3; LEG_COUNT],
                );
                p.lock_hips(None);
                let e0 = p.mechanical_energy_j();
                let mut worst = f64::MIN;
                let mut last = e0;
                for _ in 0..(1.5 / dt).round() as usize {
                    p.step(&[0.0; LEG_COUNT], dt);
                    last = p.mechanical_energy_j();
                    worst = worst.max(last - e0);
                }
                println!(
                    "dt {dt} {t} ({h} m): E0 {e0:.4} J, max rise {worst:.6} J, end {last:.4} J"
                );
                assert!(
                    worst < 0.01 * mg(&cfg) * 0.03,
                    "{t}: energy rose by {worst} J"
                );
                assert!(last < e0, "{t}: the drop dissipates");
            }
        }
    }

    /// `boulders:1`, sitting, the legs driven round by a swinging torque through the boulders:
    /// two runs give bit-identical states.
    fn boulders_give_bit_identical_states(model: LegModel) {
        let run = || {
            let cfg = cfg_for("boulders:1", model);
            let mut p = DynamicPlant::new(&cfg, terrain(&cfg));
            let mut trace = Vec::new();
            for i in 0..1500 {
                let tau = [3.0 * (i as f64 * 0.004).sin(); LEG_COUNT];
                let st = format!("{:?}", p.step(&tau, 1e-3));
                trace.push(format!("{st} {:?}", p.shaft_forces_n()));
            }
            trace
        };
        assert_eq!(run(), run());
    }

    both_leg_models!(a_leg_swung_into_a_box_face_stops_at_it);
    both_leg_models!(a_shaft_on_an_edge_carries_the_body);
    both_leg_models!(a_free_drop_onto_boulders_creates_no_energy);
    both_leg_models!(boulders_give_bit_identical_states);
}
