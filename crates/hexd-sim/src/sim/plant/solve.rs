//! The quasi-static plant's equilibrium: the wrench on the body at a pose (legs, belly, gravity,
//! push), its residual and finite-difference Jacobian, and the damped Newton solve (module doc,
//! "Equilibrium").

use super::*;

impl Plant {
    pub(super) fn leg_terms(&self, r_b: &Vector3<f64>, theta: f64) -> LegTerms {
        self.spring.terms(r_b, theta)
    }

    /// Wrench on the body (force, moment about the body centre; world frame) and total energy.
    pub(super) fn eval(
        &self,
        pos: &Vector3<f64>,
        r: &Matrix3<f64>,
        pushing: bool,
    ) -> (Vector6<f64>, f64) {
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
    pub(super) fn free_toe_contact(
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
    pub(super) fn free_toe_torque(&self, k: usize, r: &Matrix3<f64>, theta: f64) -> Option<f64> {
        let (arm, fw, _) = self.free_toe_contact(k, &self.pos, r, theta)?;
        let lever = arm - r * self.hips_b[k];
        let axis = -(r * Vector3::y());
        Some(lever.cross(&fw).dot(&axis))
    }

    pub(super) fn residual(&self, w: &Vector6<f64>) -> f64 {
        let l = self.leg_length_m;
        (w[0] * w[0]
            + w[1] * w[1]
            + w[2] * w[2]
            + (w[3] * w[3] + w[4] * w[4] + w[5] * w[5]) / (l * l))
            .sqrt()
    }

    pub(super) fn jacobian(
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
    pub(super) fn solve(&mut self, pushing: bool) -> (bool, u32, f64) {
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
}
