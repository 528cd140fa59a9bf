//! The massless legs' toe contacts (module doc, "Toe"): touch-down where the rest point's path
//! meets the ground, lift-off, and Coulomb slip by return mapping, on the height field and on
//! boulders.

use super::shafts::boulder_entry;
use super::*;

impl MasslessLegs {
    /// Ground force on the toe of pinned leg k (world), the load torque and the spring's terms,
    /// at the body motion `body`: spring + dampers, inside the friction cone.
    /// `clamp = false` skips the cone (the slip decision needs the force the anchor would get).
    pub(super) fn pinned_force(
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
    pub(super) fn update_contacts(&mut self, terrain: &Terrain, body: &BodyMotion, dt_s: f64) {
        for k in 0..LEG_COUNT {
            self.slipping[k] = false;
            self.update_contact(terrain, body, dt_s, k);
        }
    }

    /// [`Self::update_contacts`] for leg k: a free toe touches down, a pinned one lets go, or
    /// slides when the ground would have to hold it beyond μ.
    fn update_contact(&mut self, terrain: &Terrain, body: &BodyMotion, dt_s: f64, k: usize) {
        let l = self.params.spring.length_m;
        let kappa = self.params.spring.kappa_nm_per_rad;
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
        let entry = || match terrain.boulders() {
            Some(b) => boulder_entry(b, prev_rest.as_ref(), &rest),
            None => prev_rest.and_then(|p| swept_touchdown(terrain, &p, &rest)),
        };
        let meet = || {
            entry().unwrap_or_else(|| match terrain.boulders() {
                Some(b) => b.nearest_surface(&rest),
                None => ground_along_normal(terrain, &rest, h_rest, &n_rest()),
            })
        };
        let Some(anchor) = self.toes[k] else {
            if !sunk {
                return;
            }
            if dir_w.dot(&n_rest()) < 0.0 {
                // A free toe meets the ground where its path entered it (see
                // [`swept_touchdown`]); one with no such path (just placed, or it let go
                // with its rest point in the ground, which can still load the spring by that
                // depth at once) along the normal.
                let (point, normal) = meet();
                self.toes[k] = Some(Anchor { point, normal });
            } else if let Some((point, normal)) = entry() {
                // A toe that came down through the surface this update meets it there even
                // with the leg pointing out of the ground (a toe swept down onto the far flank
                // of a rock the shaft reaches over). Left free, its rest point would sink on
                // into the rock unseen, and once the leg turned into the ground the toe would
                // be pinned on the surface with the spring compressed by that whole depth at
                // once: centimetres, hundreds of newtons out of nothing, a leg flung past the
                // drive's overspeed limit.
                self.toes[k] = Some(Anchor { point, normal });
            }
            return;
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
                    return;
                }
                self.slipping[k] = (point - anchor.point).norm() > SLIP_SPEED_M_S * dt_s;
                self.toes[k] = Some(Anchor { point, normal });
            } else {
                self.toes[k] = None;
            }
            return;
        }
        if rotated_away {
            self.toes[k] = None;
            return;
        }
        let Some(delta) = self.slip_displacement(body, k, &anchor, &r_b, t.rho_m) else {
            return;
        };
        self.slide_anchor(terrain, dt_s, k, &anchor, delta, sunk_strictly);
    }

    /// Coulomb on the full force (spring + dampers) pinned leg k's toe would get: when it lies
    /// outside the friction cone, the anchor's slide (world frame, m) that brings it back.
    fn slip_displacement(
        &self,
        body: &BodyMotion,
        k: usize,
        anchor: &Anchor,
        r_b: &Vector3<f64>,
        rho_m: f64,
    ) -> Option<Vector3<f64>> {
        let (f, _, _) = self.pinned_force(body, k, anchor, false);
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
            let kb = self.params.spring.stiffness_matrix(r_b, rho_m.max(1e-9));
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
            Some(delta)
        } else {
            None
        }
    }

    /// Moves leg k's anchor by the slide `delta` (from [`Self::slip_displacement`]) onto the
    /// ground or a boulder, unless that crosses a face (the toe is held) or an edge (it lets go).
    fn slide_anchor(
        &mut self,
        terrain: &Terrain,
        dt_s: f64,
        k: usize,
        anchor: &Anchor,
        delta: Vector3<f64>,
        sunk_strictly: bool,
    ) {
        let dist = delta.norm();
        let a = anchor.point - delta;
        if let Some(b) = terrain.boulders() {
            // The same on boulders, with the shapes: the slid anchor goes to the
            // nearest surface point unless that turns more than 45° from the surface
            // it left or lies farther than the slide (a face or an edge crossed): then
            // into a solid the toe is held, into the air it lets go (or, the leg
            // still pressing, follows the edge).
            let (q, normal) = b.nearest_surface(&a);
            if normal.dot(&anchor.normal) < std::f64::consts::FRAC_1_SQRT_2 || (q - a).norm() > dist
            {
                if b.contains(&a) {
                    return;
                }
                if !sunk_strictly {
                    self.toes[k] = None;
                    return;
                }
                // Off an edge with the leg's rest point still in the rock: the toe,
                // pressed on, follows the edge round (letting go there would put the
                // free leg inside the rock).
            }
            self.toes[k] = Some(Anchor { point: q, normal });
            self.slipping[k] = dist > SLIP_SPEED_M_S * dt_s;
            return;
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
            return;
        }
        self.toes[k] = Some(Anchor {
            point: Vector3::new(a.x, a.y, h),
            normal,
        });
        self.slipping[k] = dist > SLIP_SPEED_M_S * dt_s;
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

/// Longest rest-point path, m, that [`swept_touchdown`] sweeps: one contact update moves a
/// toe a few millimetres; a longer "path" is a teleport (the body placed or righted), for which
/// the path means nothing.
pub(super) const MAX_SWEEP_M: f64 = 0.05;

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
pub(super) fn swept_touchdown(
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
