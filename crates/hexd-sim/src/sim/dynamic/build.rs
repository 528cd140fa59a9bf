//! Building the dynamic plant's rapier world (`bare`: parameters, ground, body, legs) and
//! putting the robot into it at rest (`place`, the rest heights of the belly and the toes).

use super::ground::ground_collider;
use super::*;

impl DynamicPlant {
    /// Body height at which the belly box, centred over (x, y) with attitude `rot`, rests on
    /// the ground (its lowest bottom corner or centre touches), m.
    pub(super) fn belly_rest_height_m(&self, x: f64, y: f64, rot: &UnitQuaternion<f64>) -> f64 {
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

    /// Body height at which the lowest toe of legs at `angle_rad`, the body centred over (x, y)
    /// with attitude `rot`, just reaches the ground, m.
    pub(super) fn toe_rest_height_m(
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
    pub(super) fn bare(
        cfg: &Config,
        terrain: Terrain,
        angle_rad: &[f64; LEG_COUNT],
    ) -> DynamicPlant {
        let r = &cfg.robot;
        let m = &cfg.motor;
        let l = r.leg_length_m;
        let mut world = physics_world(cfg);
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

        let massless = cfg.sim.leg_model == LegModel::Massless;
        let masses = Masses::of(cfg, massless);
        let (body, belly) = insert_body(&mut world, cfg, masses.body_kg, mu, robot_groups);

        let kappa = r.leg_bending_stiffness_n_per_m * l * l;
        let armature = m.rotor_inertia_kg_m2 * m.gear_ratio * m.gear_ratio;
        let defaults = default_legs();
        let hips_b: [Vector; LEG_COUNT] = std::array::from_fn(|k| {
            let lc = cfg.legs.get(k).unwrap_or(&defaults[k]);
            Vector::new(lc.hip_x_m, lc.hip_y_m, 0.0)
        });
        let params = DynamicParams {
            body_mass_kg: masses.body_kg,
            armature_kg_m2: armature,
            leg_link_mass_kg: masses.rod_kg,
            toe_mass_kg: masses.toe_kg,
            toe_centre_m: masses.toe_centre_m,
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
            let (rod_mass, toe_mass) = (masses.rod_kg, masses.toe_kg);
            let leg_com =
                (rod_mass * l / 2.0 + toe_mass * masses.toe_centre_m) / (rod_mass + toe_mass);
            Legs::Massless(Box::new(MasslessLegs::new(
                cfg,
                std::array::from_fn(|k| nv(hips_b[k])),
                (armature, rod_mass + toe_mass, leg_com),
            )))
        } else {
            let colliders = LegColliders {
                mu,
                toe_groups: robot_groups,
                shaft_groups: has_boulders.then_some(shaft_groups),
            };
            let legs = insert_multibody_legs(
                &mut world,
                body,
                &hips_b,
                l,
                &masses,
                &colliders,
                &mut shaft_colliders,
            );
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
        plant.tune_multibody_dofs(cfg, armature, kappa);
        plant.set_hip_coords(angle_rad);
        plant
    }

    /// Multibody legs: the DOF indices (links are stored in insertion order; each contributes
    /// its ndofs), the rotor armature, damping and the leg springs. Nothing for massless legs.
    fn tune_multibody_dofs(&mut self, cfg: &Config, armature: f64, kappa: f64) {
        let (r, m) = (&cfg.robot, &cfg.motor);
        let (b_hip, c_r) = (m.viscous_damping_nm_s_per_rad, r.leg_damping_n_s_per_m);
        for k in 0..LEG_COUNT {
            let Legs::Multibody(legs) = &self.legs else {
                break;
            };
            let dofs = self.dof_starts(legs[k].mb);
            let Legs::Multibody(legs) = &mut self.legs else {
                break;
            };
            let leg = &mut legs[k];
            leg.hip_dof = dofs[leg.hip_link];
            if let Some(mbody) = self.world.multibody_joints.get_multibody_mut(leg.mb) {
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
    }

    /// First generalized-coordinate index of every link.
    pub(super) fn dof_starts(&self, mb: MultibodyIndex) -> Vec<usize> {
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
    pub(super) fn set_hip_coords(&mut self, angle_rad: &[f64; LEG_COUNT]) {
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
    pub(super) fn place(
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
}

/// An empty rapier world with the plant's gravity, step and solver settings.
fn physics_world(cfg: &Config) -> PhysicsWorld {
    let r = &cfg.robot;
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
    world
}

/// How the robot's mass splits between the body and the legs' rods and toes.
struct Masses {
    /// One toe, kg.
    toe_kg: f64,
    /// Hip → toe centre of an unloaded leg, m (a point toe at L on massless legs, the ball's
    /// centre one radius short of it on multibody ones).
    toe_centre_m: f64,
    /// One leg's rod, kg.
    rod_kg: f64,
    /// The body less the legs, kg.
    body_kg: f64,
}

impl Masses {
    /// The toe and the rod share the leg's inertia about the hip. The massless legs keep the
    /// same rod and toe for their weight (a point toe at L); the mount and hip link are the
    /// body's.
    fn of(cfg: &Config, massless: bool) -> Masses {
        let r = &cfg.robot;
        let l = r.leg_length_m;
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
        Masses {
            toe_kg: toe_mass,
            toe_centre_m: toe_centre,
            rod_kg: rod_mass,
            body_kg: body_mass,
        }
    }
}

/// The body (a uniform box's inertia) and its belly collider (the rounded box): their handles.
fn insert_body(
    world: &mut PhysicsWorld,
    cfg: &Config,
    body_mass: f64,
    mu: f64,
    robot_groups: InteractionGroups,
) -> (RigidBodyHandle, ColliderHandle) {
    let r = &cfg.robot;
    let (bl, bw, bh) = (r.body_length_m, r.body_width_m, r.body_height_m);
    let body_inertia = Vector::new(
        body_mass / 12.0 * (bw * bw + bh * bh),
        body_mass / 12.0 * (bl * bl + bh * bh),
        body_mass / 12.0 * (bl * bl + bw * bw),
    );
    let body = world.insert_body(
        RigidBodyBuilder::dynamic()
            .additional_mass_properties(MassProperties::new(Vector::ZERO, body_mass, body_inertia))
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
    (body, belly)
}

/// Friction and collision groups of a multibody leg's colliders.
struct LegColliders {
    mu: f64,
    /// The toe ball's groups (against the ground).
    toe_groups: InteractionGroups,
    /// `boulders:` only: the shaft capsule's groups (against the boulders).
    shaft_groups: Option<InteractionGroups>,
}

/// The six multibody legs, each a chain mount → hip → leg → toe welded to `body` at its hip
/// (`hips_b`, body frame); the shafts' colliders (`boulders:`) go to `shaft_colliders`. The
/// legs' hip DOF indices are set later ([`DynamicPlant::tune_multibody_dofs`]).
fn insert_multibody_legs(
    world: &mut PhysicsWorld,
    body: RigidBodyHandle,
    hips_b: &[Vector; LEG_COUNT],
    l: f64,
    masses: &Masses,
    colliders: &LegColliders,
    shaft_colliders: &mut Vec<ColliderHandle>,
) -> [Leg; LEG_COUNT] {
    let mut legs = Vec::with_capacity(LEG_COUNT);
    for &hip_b in hips_b {
        legs.push(insert_multibody_leg(
            world,
            body,
            hip_b,
            l,
            masses,
            colliders,
            shaft_colliders,
        ));
    }
    let link_of = |world: &PhysicsWorld, h: RigidBodyHandle| {
        world
            .multibody_joints
            .rigid_body_link(h)
            .copied()
            .unwrap_or_default()
    };
    std::array::from_fn(|k| {
        let (mount, hip, leg, toe, toe_collider) = legs[k];
        Leg {
            mb: link_of(world, mount).multibody,
            mount,
            hip,
            leg,
            toe,
            toe_collider,
            hip_link: link_of(world, hip).id,
            leg_link: link_of(world, leg).id,
            toe_link: link_of(world, toe).id,
            hip_dof: 0,
        }
    })
}

/// The rigid bodies, the joints and the colliders of one multibody leg (module doc, "Model"):
/// its mount, hip, leg and toe bodies and the toe's collider.
fn insert_multibody_leg(
    world: &mut PhysicsWorld,
    body: RigidBodyHandle,
    hip_b: Vector,
    l: f64,
    masses: &Masses,
    colliders: &LegColliders,
    shaft_colliders: &mut Vec<ColliderHandle>,
) -> (
    RigidBodyHandle,
    RigidBodyHandle,
    RigidBodyHandle,
    RigidBodyHandle,
    ColliderHandle,
) {
    let (toe_mass, toe_centre, rod_mass) = (masses.toe_kg, masses.toe_centre_m, masses.rod_kg);
    let rod_ic = rod_mass * l * l / 12.0;
    let tiny = 1e-7;
    let mu = colliders.mu;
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
            .collision_groups(colliders.toe_groups),
        toe,
        &mut world.bodies,
    );
    if let Some(shaft_groups) = colliders.shaft_groups {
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
    (mount, hip, leg, toe, toe_collider)
}
