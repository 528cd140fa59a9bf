//! The quasi-static plant's contact passes (touch-down, lift-off, Coulomb slip of the toes and
//! the belly anchors; module doc, "Contact and friction") and the reported [`PlantState`].

use super::*;

impl Plant {
    /// Lift-off, touch-down and slip at the current pose. Returns whether anything changed.
    pub(super) fn update_contacts(&mut self, slipping: &mut [bool; LEG_COUNT]) -> bool {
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
    pub(super) fn ground_along_normal(
        &self,
        p: &Vector3<f64>,
        h: f64,
        n: &Vector3<f64>,
    ) -> (Vector3<f64>, Vector3<f64>) {
        ground_along_normal(&self.terrain, p, h, n)
    }

    /// Stiffness of a pinned leg against a toe displacement along unit `t_b` (body frame).
    pub(super) fn leg_directional_stiffness(
        &self,
        t_b: &Vector3<f64>,
        r_b: &Vector3<f64>,
        rho: f64,
    ) -> f64 {
        self.spring.directional_stiffness(t_b, r_b, rho)
    }

    pub(super) fn fill_state(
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
