//! Robot geometry and leg kinematics (pure, nalgebra).
//!
//! Frames (ARCHITECTURE.md §3):
//! - **Body frame**: origin at the body centre, x forward, y left, z up. All hips lie in the
//!   body-frame plane z = 0 (the hips sit at the box centre height).
//! - **Hip frame** of leg k: the body frame translated to the hip (same axes). The leg rotates
//!   about the hip's y axis.
//! - **Leg frame** of leg k: the hip frame rotated by the leg angle; the toe is at (0, 0, −L) in it.
//! - **World frame**: z up against gravity; a [`BodyPose`] places the body frame in it.
//!
//! Leg angle θ (shared sign convention, `crate::behavior`): θ = 0 is straight down in the body
//! frame, θ > 0 swings the toe forward, so `toe = hip + L·(sin θ, 0, −cos θ)`.
//!
//! The virtual leg is a rigid stick of length `robot.leg_length_m` here; the simulator adds the
//! radial compliance on top of this nominal geometry.

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::config::{Config, LEG_COUNT};

/// Errors of the model layer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// The configuration does not describe exactly six legs.
    #[error("expected {LEG_COUNT} legs, found {0}")]
    LegCount(usize),
    /// A length, limit or other geometric quantity is not a positive finite number.
    #[error("{what} must be a positive finite number, found {value}")]
    NotPositive { what: &'static str, value: f64 },
    /// The augmented statics system of the grasp analysis (paper eq. 15) is singular here.
    #[error("singular augmented grasp system at θ = ({theta1_rad}, {theta2_rad}) rad")]
    SingularGrasp { theta1_rad: f64, theta2_rad: f64 },
}

/// The joint range U = [−limit, +limit] the standing analysis and behaviors work in
/// (paper: U = [−30°, 30°]; legs "under" the robot).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct JointRange {
    /// Half-width of the range, rad (> 0).
    pub limit_rad: f64,
}

impl JointRange {
    /// U = [−limit, +limit]. `limit_rad` must be positive and finite.
    pub fn new(limit_rad: f64) -> Result<JointRange, ModelError> {
        if limit_rad.is_finite() && limit_rad > 0.0 {
            Ok(JointRange { limit_rad })
        } else {
            Err(ModelError::NotPositive {
                what: "joint limit",
                value: limit_rad,
            })
        }
    }

    /// The paper's range, [−30°, 30°].
    pub fn paper() -> JointRange {
        JointRange {
            limit_rad: 30f64.to_radians(),
        }
    }

    /// Lower end, rad.
    pub fn min_rad(&self) -> f64 {
        -self.limit_rad
    }

    /// Upper end, rad.
    pub fn max_rad(&self) -> f64 {
        self.limit_rad
    }

    /// True if θ ∈ U (closed interval). NaN is not in U.
    pub fn contains(&self, angle_rad: f64) -> bool {
        (-self.limit_rad..=self.limit_rad).contains(&angle_rad)
    }

    /// The nearest angle in U. NaN maps to 0 (the nominal stance) so a bad number can never
    /// command a leg outside the range.
    pub fn clamp(&self, angle_rad: f64) -> f64 {
        if angle_rad.is_nan() {
            0.0
        } else {
            angle_rad.clamp(-self.limit_rad, self.limit_rad)
        }
    }

    /// `n` evenly spaced angles from −limit to +limit inclusive (n ≥ 2; n = 1 gives [0]).
    pub fn grid(&self, n: usize) -> Vec<f64> {
        match n {
            0 => Vec::new(),
            1 => vec![0.0],
            _ => (0..n)
                .map(|i| -self.limit_rad + 2.0 * self.limit_rad * i as f64 / (n - 1) as f64)
                .collect(),
        }
    }
}

/// Where the body is in the world: position of the body-frame origin and attitude.
///
/// Attitude angles follow the aviation sense of `control::api::Attitude` for roll and pitch:
/// `roll_rad` > 0 = right side down (left side up), `pitch_rad` > 0 = nose up (also the paper's
/// φ > 0 "hip 1 higher than hip 2" and `sim.terrain` slope pitch). `yaw_rad` is a rotation
/// about world +z (up), i.e. counter-clockwise seen from above — the opposite sense of an
/// aviation/MAVLink heading (which is clockwise, z down): MAVLink yaw = −`yaw_rad`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyPose {
    /// Body-frame origin in world coordinates, m.
    pub position_m: Vector3<f64>,
    pub roll_rad: f64,
    pub pitch_rad: f64,
    pub yaw_rad: f64,
}

impl Default for BodyPose {
    fn default() -> Self {
        BodyPose::level(0.0)
    }
}

impl BodyPose {
    /// Level body with its origin at height `height_m` above the world origin.
    pub fn level(height_m: f64) -> BodyPose {
        BodyPose {
            position_m: Vector3::new(0.0, 0.0, height_m),
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: 0.0,
        }
    }

    /// Body → world rotation: R = Rz(yaw) · Ry(−pitch) · Rx(roll). The minus on pitch is because
    /// with y pointing left a positive rotation about +y lowers the nose, and pitch is nose-up.
    pub fn rotation(&self) -> Rotation3<f64> {
        Rotation3::from_euler_angles(self.roll_rad, -self.pitch_rad, self.yaw_rad)
    }

    /// Body → world rigid transform.
    pub fn isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(self.position_m),
            UnitQuaternion::from_rotation_matrix(&self.rotation()),
        )
    }

    /// World "up" (against gravity) expressed in body coordinates: what an accelerometer at rest
    /// reads, normalised.
    pub fn up_in_body(&self) -> Vector3<f64> {
        self.rotation().inverse() * Vector3::z()
    }
}

/// Toe position relative to the hip, in hip-frame (= body-aligned) coordinates, m:
/// L·(sin θ, 0, −cos θ).
pub fn toe_offset_m(angle_rad: f64, leg_length_m: f64) -> Vector3<f64> {
    Vector3::new(
        leg_length_m * angle_rad.sin(),
        0.0,
        -leg_length_m * angle_rad.cos(),
    )
}

/// ∂toe/∂θ in body coordinates, m/rad: L·(cos θ, 0, sin θ). Its dot product with a force on the
/// toe is the torque that force exerts about the hip in the +θ direction.
pub fn toe_jacobian_m(angle_rad: f64, leg_length_m: f64) -> Vector3<f64> {
    Vector3::new(
        leg_length_m * angle_rad.cos(),
        0.0,
        leg_length_m * angle_rad.sin(),
    )
}

/// Torque (+θ direction, N·m) that a force on the toe (body coordinates, N) exerts about the
/// hip: τ = Jᵀ·F. The motor must supply the negative of this to hold the leg still.
pub fn hip_torque_from_toe_force_nm(
    angle_rad: f64,
    leg_length_m: f64,
    force_body_n: &Vector3<f64>,
) -> f64 {
    toe_jacobian_m(angle_rad, leg_length_m).dot(force_body_n)
}

/// Leg angle that points the leg at `point` (hip-frame coordinates, only x and z matter):
/// θ = atan2(x, −z). Used to find where a compressed leg is pointing.
pub fn angle_to_point_rad(point_in_hip_m: &Vector3<f64>) -> f64 {
    point_in_hip_m.x.atan2(-point_in_hip_m.z)
}

/// Robot geometry resolved from the configuration, shared by the model, the simulator plant and
/// the analyses.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotGeometry {
    /// Hip positions in the body frame, m (z = 0), in leg order (ARCHITECTURE.md §3).
    pub hips_m: [Point3<f64>; LEG_COUNT],
    /// Hip-to-toe length of the unloaded virtual leg, m.
    pub leg_length_m: f64,
    /// Standing joint range U.
    pub joint_range: JointRange,
    /// Body box extents along x, y, z, m.
    pub body_size_m: Vector3<f64>,
    /// Total mass, kg.
    pub mass_kg: f64,
    /// Gravitational acceleration, m/s².
    pub gravity_m_s2: f64,
}

impl RobotGeometry {
    /// Resolve the geometry. Checks only what the kinematics needs (six legs, positive leg
    /// length and joint limit); `Config::validate` does the full check.
    pub fn from_config(cfg: &Config) -> Result<RobotGeometry, ModelError> {
        if cfg.legs.len() != LEG_COUNT {
            return Err(ModelError::LegCount(cfg.legs.len()));
        }
        let r = &cfg.robot;
        for (what, value) in [
            ("robot.leg_length_m", r.leg_length_m),
            ("robot.mass_kg", r.mass_kg),
            ("robot.gravity_m_s2", r.gravity_m_s2),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ModelError::NotPositive { what, value });
            }
        }
        let joint_range = JointRange::new(r.joint_limit_rad)?;
        let hips_m =
            std::array::from_fn(|i| Point3::new(cfg.legs[i].hip_x_m, cfg.legs[i].hip_y_m, 0.0));
        Ok(RobotGeometry {
            hips_m,
            leg_length_m: r.leg_length_m,
            joint_range,
            body_size_m: Vector3::new(r.body_length_m, r.body_width_m, r.body_height_m),
            mass_kg: r.mass_kg,
            gravity_m_s2: r.gravity_m_s2,
        })
    }

    /// Body → hip-frame transform of `leg` (pure translation; hip axes are body-aligned).
    pub fn hip_frame(&self, leg: usize) -> Isometry3<f64> {
        Isometry3::translation(self.hips_m[leg].x, self.hips_m[leg].y, self.hips_m[leg].z)
    }

    /// Body → leg-frame transform of `leg` at angle θ: the toe is at (0, 0, −L) in the leg frame.
    /// +θ moves the toe toward +x, which is a rotation by −θ about +y.
    pub fn leg_frame(&self, leg: usize, angle_rad: f64) -> Isometry3<f64> {
        self.hip_frame(leg) * Isometry3::rotation(Vector3::y() * -angle_rad)
    }

    /// Toe position in the body frame, m.
    pub fn toe_body_m(&self, leg: usize, angle_rad: f64) -> Point3<f64> {
        self.hips_m[leg] + toe_offset_m(angle_rad, self.leg_length_m)
    }

    /// Toe position in the world frame for a body pose, m.
    pub fn toe_world_m(&self, leg: usize, angle_rad: f64, pose: &BodyPose) -> Point3<f64> {
        pose.isometry() * self.toe_body_m(leg, angle_rad)
    }

    /// All six toes in the world frame, m.
    pub fn toes_world_m(
        &self,
        angles_rad: &[f64; LEG_COUNT],
        pose: &BodyPose,
    ) -> [Point3<f64>; LEG_COUNT] {
        let iso = pose.isometry();
        std::array::from_fn(|i| iso * self.toe_body_m(i, angles_rad[i]))
    }

    /// Hip position in the world frame, m.
    pub fn hip_world_m(&self, leg: usize, pose: &BodyPose) -> Point3<f64> {
        pose.isometry() * self.hips_m[leg]
    }

    /// Distance along body x from the body centre to the front hips (ℓ₁ of the paper's planar
    /// model) and to the rear hips (ℓ₂), m, from the left side's front and rear legs.
    pub fn sagittal_hip_distances_m(&self) -> (f64, f64) {
        (self.hips_m[0].x, -self.hips_m[2].x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn geom() -> RobotGeometry {
        RobotGeometry::from_config(&Config::default()).unwrap()
    }

    fn close(a: &Vector3<f64>, b: &Vector3<f64>) -> bool {
        (a - b).norm() < 1e-12
    }

    #[test]
    fn hips_follow_the_leg_order() {
        let g = geom();
        // Left side y > 0, right side y < 0, front/middle/rear x decreasing, all at z = 0.
        for i in 0..LEG_COUNT {
            assert_eq!(g.hips_m[i].z, 0.0);
            assert_eq!(g.hips_m[i].y > 0.0, crate::model::is_left(i), "leg {i}");
        }
        for side in [0, 3] {
            assert!(g.hips_m[side].x > g.hips_m[side + 1].x);
            assert!(g.hips_m[side + 1].x > g.hips_m[side + 2].x);
        }
        assert_eq!(g.sagittal_hip_distances_m(), (0.20, 0.20));
        // The hip frame moves the origin onto the hip.
        let h = g.hip_frame(4) * Point3::origin();
        assert!(close(&h.coords, &g.hips_m[4].coords));
    }

    #[test]
    fn toe_positions_follow_the_sign_convention() {
        let g = geom();
        let l = g.leg_length_m;
        // θ = 0: straight down.
        let t = g.toe_body_m(0, 0.0);
        assert!(close(&(t - g.hips_m[0]), &Vector3::new(0.0, 0.0, -l)));
        // θ = +90°: toe straight forward; θ = −90°: straight back.
        let t = g.toe_body_m(0, FRAC_PI_2);
        assert!(close(&(t - g.hips_m[0]), &Vector3::new(l, 0.0, 0.0)));
        let t = g.toe_body_m(3, -FRAC_PI_2);
        assert!(close(&(t - g.hips_m[3]), &Vector3::new(-l, 0.0, 0.0)));
        // Small +θ moves the toe forward and slightly up.
        let d = g.toe_body_m(1, 0.1) - g.toe_body_m(1, 0.0);
        assert!(d.x > 0.0 && d.z > 0.0 && d.y == 0.0);
    }

    #[test]
    fn leg_frame_agrees_with_toe_formula() {
        let g = geom();
        for leg in 0..LEG_COUNT {
            for th in [-1.0, -0.3, 0.0, 0.4, 2.0] {
                let via_frame = g.leg_frame(leg, th) * Point3::new(0.0, 0.0, -g.leg_length_m);
                assert!(close(&via_frame.coords, &g.toe_body_m(leg, th).coords));
                // And the inverse: the angle pointing at that toe is θ.
                let rel = g.toe_body_m(leg, th) - g.hips_m[leg];
                assert!((angle_to_point_rad(&rel) - th).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn jacobian_matches_finite_difference_and_torque_sign() {
        let l = 0.17;
        for th in [-0.5, 0.0, 0.3] {
            let h = 1e-6;
            let fd = (toe_offset_m(th + h, l) - toe_offset_m(th - h, l)) / (2.0 * h);
            assert!((fd - toe_jacobian_m(th, l)).norm() < 1e-8);
        }
        // A ground reaction pushing a vertical leg's toe backward tends to swing it back (−θ).
        let tau = hip_torque_from_toe_force_nm(0.0, l, &Vector3::new(-10.0, 0.0, 0.0));
        assert!((tau + 1.7).abs() < 1e-12);
        // An upward force on a forward-raked toe (θ > 0) pushes it further forward (+θ).
        let tau = hip_torque_from_toe_force_nm(0.3, l, &Vector3::new(0.0, 0.0, 10.0));
        assert!((tau - 10.0 * l * 0.3f64.sin()).abs() < 1e-12);
    }

    #[test]
    fn world_pose_conventions() {
        let g = geom();
        // Pure translation: toe moves with the body.
        let pose = BodyPose::level(0.17);
        let t = g.toe_world_m(0, 0.0, &pose);
        assert!(close(&t.coords, &Vector3::new(0.20, 0.22, 0.0)));
        // Nose up: front hips higher than rear hips.
        let pose = BodyPose {
            pitch_rad: 0.2,
            ..BodyPose::level(0.0)
        };
        assert!(g.hip_world_m(0, &pose).z > 0.0 && g.hip_world_m(2, &pose).z < 0.0);
        assert!((g.hip_world_m(0, &pose).z - 0.20 * 0.2f64.sin()).abs() < 1e-12);
        // Roll positive: right side down, left side up (aviation sense).
        let pose = BodyPose {
            roll_rad: 0.1,
            ..BodyPose::level(0.0)
        };
        assert!(g.hip_world_m(1, &pose).z > 0.0 && g.hip_world_m(4, &pose).z < 0.0);
        // Yaw positive: counter-clockwise from above, the nose swings toward +y.
        let pose = BodyPose {
            yaw_rad: 0.3,
            ..BodyPose::level(0.0)
        };
        assert!(g.hip_world_m(1, &pose).x < 0.0); // left-middle hip (0, 0.22) swings to −x
        // up_in_body of a nose-up body points partly forward (+x) — the paper's F_g direction.
        let pose = BodyPose {
            pitch_rad: 0.25,
            ..BodyPose::level(0.0)
        };
        let up = pose.up_in_body();
        assert!(close(&up, &Vector3::new(0.25f64.sin(), 0.0, 0.25f64.cos())));
        // Distances are preserved by any pose.
        let pose = BodyPose {
            position_m: Vector3::new(1.0, -2.0, 0.3),
            roll_rad: 0.2,
            pitch_rad: -0.3,
            yaw_rad: 1.1,
        };
        let d_body = (g.toe_body_m(0, 0.2) - g.toe_body_m(5, -0.4)).norm();
        let d_world = (g.toe_world_m(0, 0.2, &pose) - g.toe_world_m(5, -0.4, &pose)).norm();
        assert!((d_body - d_world).abs() < 1e-12);
        let all = g.toes_world_m(&[0.2, 0.0, 0.0, 0.0, 0.0, -0.4], &pose);
        assert!(close(&all[0].coords, &g.toe_world_m(0, 0.2, &pose).coords));
    }

    #[test]
    fn joint_range_clamp_and_grid() {
        let u = JointRange::new(Config::default().robot.joint_limit_rad).unwrap();
        assert_eq!(u, JointRange::paper());
        let lim = 30f64.to_radians();
        assert_eq!(u.clamp(1.0), lim);
        assert_eq!(u.clamp(-1.0), -lim);
        assert_eq!(u.clamp(0.1), 0.1);
        assert_eq!(u.clamp(f64::NAN), 0.0);
        assert!(u.contains(lim) && u.contains(-lim) && !u.contains(lim + 1e-9));
        assert!(!u.contains(f64::NAN));
        let grid = u.grid(5);
        assert_eq!(grid.len(), 5);
        assert_eq!(grid[0], -lim);
        assert!((grid[4] - lim).abs() < 1e-15 && grid[2].abs() < 1e-15);
        assert!(grid.iter().all(|&a| u.contains(u.clamp(a))));
        assert!(JointRange::new(0.0).is_err() && JointRange::new(f64::NAN).is_err());
    }

    #[test]
    fn from_config_rejects_bad_geometry() {
        let mut cfg = Config::default();
        cfg.legs.pop();
        assert_eq!(
            RobotGeometry::from_config(&cfg),
            Err(ModelError::LegCount(5))
        );
        let mut cfg = Config::default();
        cfg.robot.leg_length_m = -0.1;
        assert!(matches!(
            RobotGeometry::from_config(&cfg),
            Err(ModelError::NotPositive {
                what: "robot.leg_length_m",
                ..
            })
        ));
    }
}
