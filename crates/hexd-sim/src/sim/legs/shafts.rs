//! The massless legs' shafts against boulders (module doc, "Shaft"): penalty contacts along the
//! boulder's normal with a Coulomb bristle across it, their energy and stiffness, and where a
//! toe swung into a boulder meets it.

use super::contacts::MAX_SWEEP_M;
use super::*;

/// [`swept_touchdown`] with the boulders' shapes: where the path `from` → `to` entered the
/// ground solid (bisection on parry's `contains_point`), projected onto its surface (the face
/// it came through, with that face's normal); `None` when there is no such path (no `from`,
/// `from` inside, or a teleport longer than [`MAX_SWEEP_M`]), where the caller takes the
/// surface point nearest to `to`.
pub(super) fn boulder_entry(
    b: &Boulders,
    from: Option<&Vector3<f64>>,
    to: &Vector3<f64>,
) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let from = from.filter(|f| (to - *f).norm() <= MAX_SWEEP_M && !b.contains(f))?;
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        if b.contains(&(from + (to - from) * mid)) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Some(b.nearest_surface(&(from + (to - from) * hi)))
}

impl MasslessLegs {
    /// The shafts' contacts with the boulders at the start-of-step motion `body` (see the
    /// module doc, "Shaft"): a penalty spring-damper along the boulder's normal and a Coulomb
    /// bristle across it, per boulder the shaft penetrates.
    pub(super) fn update_shafts(&mut self, b: &Boulders, body: &BodyMotion, dt_s: f64) {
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
