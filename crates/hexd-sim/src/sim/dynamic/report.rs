//! The dynamic plant's read-out: contact forces from the solver's impulses, the reported
//! [`PlantState`], the shafts' forces, the mechanical energy and the body's kinematics for the
//! massless legs.

use super::*;

impl DynamicPlant {
    pub(super) fn fill_state(&mut self) {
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

    /// Ground and boulders → collider `c` force over the last step, world frame, N, and whether
    /// any contact point carried load: [`Self::contact_force`] summed over every contact pair
    /// of `c` (on `boulders:` a toe, the belly or a shaft may touch several).
    pub(super) fn contact_force_all(&self, c: ColliderHandle) -> (Vector3<f64>, bool) {
        let mut f = Vector3::zeros();
        let mut loaded = false;
        for pair in self.world.narrow_phase.contact_pairs_with(c) {
            let (fp, lp) = self.pair_force(pair, c);
            f += fp;
            loaded |= lp;
        }
        (f, loaded)
    }

    /// Ground → collider `c` force over the last step, world frame, N, and whether any contact
    /// point carried load.
    pub(super) fn contact_force(&self, c: ColliderHandle) -> (Vector3<f64>, bool) {
        let Some(pair) = self.world.narrow_phase.contact_pair(c, self.ground) else {
            return (Vector3::zeros(), false);
        };
        self.pair_force(pair, c)
    }

    /// The force of contact pair `pair` on its collider `c` over the last step, world frame,
    /// N, and whether any contact point carried load.
    pub(super) fn pair_force(&self, pair: &ContactPair, c: ColliderHandle) -> (Vector3<f64>, bool) {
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

    /// The body's kinematics for the massless legs.
    pub(super) fn body_motion(&self) -> BodyMotion {
        body_motion(&self.world, self.body)
    }
}

/// Body kinematics (world frame) of rigid body `h` of `world`, at rest if it is missing.
pub(super) fn body_motion(world: &PhysicsWorld, h: RigidBodyHandle) -> BodyMotion {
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
