//! Stepping the dynamic plant: one physics step under the motors' torques (and a push),
//! settling at rest, and the hip lock (a stiff position servo for tests and settling).

use super::report::body_motion;
use super::*;

impl DynamicPlant {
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

    /// Run `seconds` of physics at `dt_s` with zero motor torque (hips as locked or free as
    /// they are); then distance counts from here.
    pub(super) fn settle(&mut self, seconds: f64, dt_s: f64) {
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

    pub(super) fn hip_damping(&self) -> f64 {
        self.params.hip_viscous_nm_s_per_rad
    }
}
