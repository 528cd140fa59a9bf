//! The paper's planar grasp analysis of a two-stick-legged standing robot (§II, Appendix eqs.
//! 2–23 and 36–40), with nalgebra.
//!
//! # Conventions (the paper's, followed exactly here)
//! - Palm frame P at the body centre: +x forward (toward hip 1), **+z down**, +y out of the page
//!   (= the robot's right). Hip 1 (front) is at x = +ℓ₁, hip 2 (rear) at x = −ℓ₂.
//! - Leg angles θ_k are measured **clockwise** from +z (down) with +y out of the page, so θ > 0
//!   swings the toe **backward**: (α₁, β₁) = (ℓ₁ − ρ₁ sin θ₁, ρ₁ cos θ₁),
//!   (α₂, β₂) = (−ℓ₂ − ρ₂ sin θ₂, ρ₂ cos θ₂).
//! - Pitch φ > 0 when hip 1 is higher than hip 2 (nose up).
//! - f_c ∈ R⁴ are the forces the toes apply to the "object" (the ground), τ = J_hᵀ f_c the motor
//!   torques in the +θ (paper) direction, G f_c = −F_g at equilibrium.
//!
//! hexd's shared convention (`crate::behavior`) has θ > 0 = toe forward and τ in that +θ
//! direction, so θ_hexd = −θ_paper and τ_hexd = −τ_paper; the pitch is the same (nose up).
//! [`PlanarPose::from_hexd`] and [`GraspAnalysis::joint_torques_hexd_nm`] do the mapping. The
//! paper's control law ω_m = κ_m τ_m is unchanged by flipping both signs.
//!
//! # What the numbers say about the printed equations
//! Eqs. 2–4, 6–8, 10, 12–18 and 23 check out exactly. Two printed relations do not:
//! - **Eq. 20–22 (virtual work) has the wrong sign.** With τ = J_hᵀf (eq. 3), J_hθ̇ = GᵀV_o
//!   (eq. 4) and G f = −F_g (eq. 13), power balance gives τᵀθ̇ = fᵀJ_hθ̇ = (G f)ᵀV_o = −F_gᵀV_o,
//!   so F_gᵀH_o = **−**2τ_m,p, not +2τ_m,p. (The gravity wrench acts *on the object*; the work
//!   the motors do is the work *against* it.) A finite-difference potential-energy test below
//!   confirms τ_m,p = ½·dU/dθ_m, U the robot's gravitational potential energy.
//! - **Eq. 19 is off by a factor −2.** The printed closed form equals F_gᵀH_o exactly (expand eq.
//!   10 against eq. 13), i.e. it is −2·τ_m,p; the correct closed form is
//!   τ_m,p = −m g ρ₁ρ₂ (ℓ₁ cos θ₁ sin(θ₂−φ) + ℓ₂ cos θ₂ sin(θ₁−φ)) / (γ₁+γ₂).
//!   Sanity check: parallel legs, φ = 0: each motor holds mg/2 at a lever arm ρ sin θ, and the
//!   upward ground reaction on a backward-raked toe pushes it further back (+θ), so the motor
//!   torque is −mgρ sin θ / 2 (what E·J_hᵀ·f_p gives); printed eq. 19 gives +mgρ sin θ.
//!   The paper's control law ω_m = κ_m τ_m (eq. 32) is right for the true τ_m = E J_hᵀ f
//!   (θ moves with the sign of τ, toward plumb legs); read against the printed eq. 19 it would
//!   seem to drive the legs away from vertical. The slip is in eqs. 19–22, not in the controller.
//!
//! Both are reported in [`Residuals`] as "printed" (large) and "corrected" (round-off) values.

use std::time::Instant;

use nalgebra::{
    Matrix2, Matrix3x4, Matrix4, Matrix4x2, Matrix5, Vector2, Vector3, Vector4, Vector5,
};
use serde::Serialize;

use super::kinematics::{JointRange, ModelError, RobotGeometry};
use crate::config::Config;

/// The paper's bound on γ₁/γ₂ over U (§II-C): 0.83 ≤ γ₁/γ₂ ≤ 1.19.
pub const PAPER_GAMMA_RATIO_BOUNDS: [f64; 2] = [0.83, 1.19];

/// Parameters of the planar two-leg model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlanarParams {
    /// ℓ₁: body centre → hip 1 (front), m.
    pub l1_m: f64,
    /// ℓ₂: body centre → hip 2 (rear), m.
    pub l2_m: f64,
    /// ρ₁: leg 1 length (hip → toe), m.
    pub rho1_m: f64,
    /// ρ₂: leg 2 length, m.
    pub rho2_m: f64,
    /// m: mass carried, kg.
    pub mass_kg: f64,
    /// g, m/s².
    pub gravity_m_s2: f64,
}

impl PlanarParams {
    /// The sagittal model of the configured robot: ℓ₁ / ℓ₂ are the front / rear hip distances
    /// from the body centre along x (legs 0 and 2), ρ the leg length, m the whole robot's mass.
    pub fn from_config(cfg: &Config) -> Result<PlanarParams, ModelError> {
        let geo = RobotGeometry::from_config(cfg)?;
        let (l1_m, l2_m) = geo.sagittal_hip_distances_m();
        for (what, value) in [
            ("ℓ₁ (legs[0].hip_x_m)", l1_m),
            ("ℓ₂ (−legs[2].hip_x_m)", l2_m),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ModelError::NotPositive { what, value });
            }
        }
        Ok(PlanarParams {
            l1_m,
            l2_m,
            rho1_m: geo.leg_length_m,
            rho2_m: geo.leg_length_m,
            mass_kg: geo.mass_kg,
            gravity_m_s2: geo.gravity_m_s2,
        })
    }

    /// Same robot with both hip distances set to `l_m` and both legs to `rho_m`.
    pub fn symmetric(&self, l_m: f64, rho_m: f64) -> PlanarParams {
        PlanarParams {
            l1_m: l_m,
            l2_m: l_m,
            rho1_m: rho_m,
            rho2_m: rho_m,
            ..*self
        }
    }

    /// γ₁ and γ₂ (eqs. 7–8), m².
    pub fn gammas(&self, theta1_rad: f64, theta2_rad: f64) -> [f64; 2] {
        let s21 = self.rho1_m * self.rho2_m * (theta2_rad - theta1_rad).sin();
        let l = self.l1_m + self.l2_m;
        [
            l * self.rho2_m * theta2_rad.cos() + s21,
            l * self.rho1_m * theta1_rad.cos() + s21,
        ]
    }

    /// Lower bounds on γ₁, γ₂ over U² (eq. 11 generalised to a limit u ≤ 45°):
    /// γ₁ ≥ (ℓ₁+ℓ₂)ρ₂ cos u − ρ₁ρ₂ sin 2u, γ₂ ≥ (ℓ₁+ℓ₂)ρ₁ cos u − ρ₁ρ₂ sin 2u.
    /// For u = 30° this is eq. 12, ρ₂(√3/2)(ℓ₁+ℓ₂−ρ₁) (and "similarly" for γ₂).
    pub fn gamma_bounds_eq12(&self, range: &JointRange) -> [f64; 2] {
        let u = range.limit_rad;
        let l = self.l1_m + self.l2_m;
        let cross = self.rho1_m * self.rho2_m * (2.0 * u).sin();
        [
            l * self.rho2_m * u.cos() - cross,
            l * self.rho1_m * u.cos() - cross,
        ]
    }
}

/// A configuration of the planar model in the paper's convention.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlanarPose {
    /// θ₁ (front leg), clockwise from body-down, + = toe backward, rad.
    pub theta1_rad: f64,
    /// θ₂ (rear leg), rad.
    pub theta2_rad: f64,
    /// φ, + = nose (hip 1) up, rad.
    pub pitch_rad: f64,
}

impl PlanarPose {
    /// From hexd's convention (θ > 0 = toe forward; pitch nose up): θ_paper = −θ_hexd.
    pub fn from_hexd(front_rad: f64, rear_rad: f64, pitch_nose_up_rad: f64) -> PlanarPose {
        PlanarPose {
            theta1_rad: -front_rad,
            theta2_rad: -rear_rad,
            pitch_rad: pitch_nose_up_rad,
        }
    }
}

/// E (eq. 17): [τ_m, τ_d] = E τ, E = ½[[1, 1], [1, −1]].
pub fn e_matrix() -> Matrix2<f64> {
    Matrix2::new(0.5, 0.5, 0.5, -0.5)
}

/// Everything the paper defines at one configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspAnalysis {
    pub params: PlanarParams,
    pub pose: PlanarPose,
    /// (α_k, β_k): toe k in the palm frame (x forward, z down), m.
    pub toes_m: [Vector2<f64>; 2],
    /// G (eq. 38), 3×4: paired toe forces → object wrench (fx, fz, moment about +y).
    pub grasp_map: Matrix3x4<f64>,
    /// J_h (eq. 40), 4×2: θ̇ → ẋ_c. Eq. 40 prints the 2×4 J_hᵀ and transposes it.
    pub hand_jacobian: Matrix4x2<f64>,
    /// f_N (eq. 14): spans ker G (internal "squeeze" forces).
    pub f_n: Vector4<f64>,
    /// F_g (eq. 13): gravity wrench on the object (the ground, attracted by the robot), N.
    pub f_g: Vector3<f64>,
    /// f_p (eq. 15): particular solution with zero torque difference, N.
    pub f_p: Vector4<f64>,
    /// γ₁, γ₂ (eqs. 7–8), m².
    pub gamma: [f64; 2],
    /// H_h (eq. 6): θ̇ per unit θ̇_m along the closed-chain motion.
    pub h_h: Vector2<f64>,
    /// H_o (eq. 10): object twist per unit θ̇_m.
    pub h_o: Vector3<f64>,
    /// J_hᵀ f_p: the motor torques of the particular solution, paper sign, N·m.
    pub tau_p_nm: Vector2<f64>,
    /// [τ_m, τ_d]_p = E·J_hᵀ·f_p (eq. 18), N·m.
    pub tau_md_p_nm: Vector2<f64>,
}

/// Solve the paper's analysis at one configuration.
pub fn analyze(params: &PlanarParams, pose: &PlanarPose) -> Result<GraspAnalysis, ModelError> {
    let p = params;
    let (t1, t2, phi) = (pose.theta1_rad, pose.theta2_rad, pose.pitch_rad);
    let (s1, c1, s2, c2) = (t1.sin(), t1.cos(), t2.sin(), t2.cos());
    // Appendix: toe positions in the palm frame (z down, θ clockwise).
    let (a1, b1) = (p.l1_m - p.rho1_m * s1, p.rho1_m * c1);
    let (a2, b2) = (-p.l2_m - p.rho2_m * s2, p.rho2_m * c2);
    // Eq. 38.
    #[rustfmt::skip]
    let g = Matrix3x4::new(
        1.0, 0.0, 1.0, 0.0,
        0.0, 1.0, 0.0, 1.0,
        b1, -a1, b2, -a2,
    );
    // Eq. 40: the printed 2×4 matrix transposed, i.e. column k = ∂(α_k, β_k)/∂θ_k.
    #[rustfmt::skip]
    let jh = Matrix4x2::new(
        -p.rho1_m * c1, 0.0,
        -p.rho1_m * s1, 0.0,
        0.0, -p.rho2_m * c2,
        0.0, -p.rho2_m * s2,
    );
    // Eq. 14.
    let f_n = Vector4::new(a2 - a1, b2 - b1, a1 - a2, b1 - b2);
    // Eq. 13.
    let mg = p.mass_kg * p.gravity_m_s2;
    let f_g = Vector3::new(mg * phi.sin(), -mg * phi.cos(), 0.0);
    // Eq. 15: [G; e_dᵀ J_hᵀ] f_p = −[F_g; 0].
    let e = e_matrix();
    let e_d = Vector2::new(0.5, -0.5);
    let row_d = jh * e_d; // (e_dᵀ J_hᵀ)ᵀ
    let mut aug = Matrix4::zeros();
    for j in 0..4 {
        for i in 0..3 {
            aug[(i, j)] = g[(i, j)];
        }
        aug[(3, j)] = row_d[j];
    }
    let rhs = -Vector4::new(f_g[0], f_g[1], f_g[2], 0.0);
    let f_p = aug
        .lu()
        .solve(&rhs)
        .filter(|f| f.iter().all(|x| x.is_finite()))
        .ok_or(ModelError::SingularGrasp {
            theta1_rad: t1,
            theta2_rad: t2,
        })?;
    // Eqs. 6–8, 10.
    let gamma = p.gammas(t1, t2);
    let sg = gamma[0] + gamma[1];
    let h_h = Vector2::new(gamma[0], gamma[1]) * (2.0 / sg);
    let k = -2.0 * p.rho1_m * p.rho2_m / sg;
    let h_o = Vector3::new(
        (p.l1_m + p.l2_m) * c1 * c2,
        p.l1_m * c1 * s2 + p.l2_m * c2 * s1,
        (t2 - t1).sin(),
    ) * k;
    let tau_p_nm = jh.transpose() * f_p;
    Ok(GraspAnalysis {
        params: *p,
        pose: *pose,
        toes_m: [Vector2::new(a1, b1), Vector2::new(a2, b2)],
        grasp_map: g,
        hand_jacobian: jh,
        f_n,
        f_g,
        f_p,
        gamma,
        h_h,
        h_o,
        tau_p_nm,
        tau_md_p_nm: e * tau_p_nm,
    })
}

impl GraspAnalysis {
    /// τ_m,p, N·m (paper sign).
    pub fn tau_m_p_nm(&self) -> f64 {
        self.tau_md_p_nm[0]
    }

    /// Eq. 19 exactly as printed: 2mgρ₁ρ₂(ℓ₁c₁ sin(θ₂−φ) + ℓ₂c₂ sin(θ₁−φ))/(γ₁+γ₂)·[1, 0].
    /// It equals F_gᵀH_o = −2τ_m,p (see the module docs), not τ_m,p.
    pub fn eq19_as_printed_nm(&self) -> Vector2<f64> {
        let p = &self.params;
        let (t1, t2, phi) = (
            self.pose.theta1_rad,
            self.pose.theta2_rad,
            self.pose.pitch_rad,
        );
        let num = p.l1_m * t1.cos() * (t2 - phi).sin() + p.l2_m * t2.cos() * (t1 - phi).sin();
        let v = 2.0 * p.mass_kg * p.gravity_m_s2 * p.rho1_m * p.rho2_m * num
            / (self.gamma[0] + self.gamma[1]);
        Vector2::new(v, 0.0)
    }

    /// The corrected closed form of eq. 19: −½ × the printed one.
    pub fn eq19_corrected_nm(&self) -> Vector2<f64> {
        self.eq19_as_printed_nm() * -0.5
    }

    /// Eq. 23's closed form: λ/2·[γ₂ − γ₁, γ₂ + γ₁], N·m per unit λ (λ in N/m).
    pub fn eq23_nm(&self, lambda: f64) -> Vector2<f64> {
        Vector2::new(self.gamma[1] - self.gamma[0], self.gamma[1] + self.gamma[0]) * (lambda / 2.0)
    }

    /// [τ_m, τ_d]_h = λ·E·J_hᵀ·f_N computed from the matrices, N·m.
    pub fn homogeneous_tau_md_nm(&self, lambda: f64) -> Vector2<f64> {
        e_matrix() * self.hand_jacobian.transpose() * self.f_n * lambda
    }

    /// F_gᵀ·H_o (eqs. 21–22), N·m per rad of θ_m.
    pub fn virtual_work_nm(&self) -> f64 {
        self.f_g.dot(&self.h_o)
    }

    /// Motor torques (front, rear) for toe forces f_p + λ f_N in hexd's sign convention
    /// (+ = toward toe-forward), N·m: τ_hexd = −J_hᵀ(f_p + λ f_N).
    pub fn joint_torques_hexd_nm(&self, lambda: f64) -> [f64; 2] {
        let tau = self.hand_jacobian.transpose() * (self.f_p + self.f_n * lambda);
        [-tau[0], -tau[1]]
    }

    /// The closed-chain motion found directly from eq. 4 without eqs. 6–10: the null vector of
    /// [J_h, −Gᵀ] (4×5) normalised to θ̇_m = 1, as (θ̇₁, θ̇₂, V_o). None if degenerate.
    pub fn constraint_null_vector(&self) -> Option<Vector5<f64>> {
        let mut m = Matrix5::zeros();
        let gt = self.grasp_map.transpose();
        for i in 0..4 {
            for j in 0..2 {
                m[(i, j)] = self.hand_jacobian[(i, j)];
            }
            for j in 0..3 {
                m[(i, 2 + j)] = -gt[(i, j)];
            }
        }
        m[(4, 0)] = 0.5;
        m[(4, 1)] = 0.5;
        let mut rhs = Vector5::zeros();
        rhs[4] = 1.0;
        m.lu().solve(&rhs)
    }

    /// Every identity residual at this configuration.
    pub fn residuals(&self) -> Residuals {
        let tau_m = self.tau_m_p_nm();
        let vw = self.virtual_work_nm();
        let null = self.constraint_null_vector();
        let stacked = Vector5::new(
            self.h_h[0],
            self.h_h[1],
            self.h_o[0],
            self.h_o[1],
            self.h_o[2],
        );
        Residuals {
            equilibrium: (self.grasp_map * self.f_p + self.f_g).norm(),
            tau_d_p_nm: self.tau_md_p_nm[1].abs(),
            eq19_as_printed_nm: (self.eq19_as_printed_nm() - self.tau_md_p_nm).norm(),
            eq19_corrected_nm: (self.eq19_corrected_nm() - self.tau_md_p_nm).norm(),
            virtual_work_as_printed_nm: (vw - 2.0 * tau_m).abs(),
            virtual_work_corrected_nm: (vw + 2.0 * tau_m).abs(),
            closed_loop_m: (self.hand_jacobian * self.h_h - self.grasp_map.transpose() * self.h_o)
                .norm(),
            null_vector: null.map_or(f64::INFINITY, |n| (n - stacked).norm()),
            kernel_n: (self.grasp_map * self.f_n).norm(),
            eq23_nm: (self.homogeneous_tau_md_nm(1.0) - self.eq23_nm(1.0)).norm(),
        }
    }
}

/// Residuals of the paper's identities (absolute; the scale is m·g ≈ 88 N and m·g·ρ ≈ 15 N·m).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Residuals {
    /// |G f_p + F_g| (eq. 13 for eq. 15's solution), N and N·m mixed.
    pub equilibrium: f64,
    /// |τ_d,p| (eq. 15's constraint, eq. 19's zero), N·m.
    pub tau_d_p_nm: f64,
    /// |eq. 19 as printed − E J_hᵀ f_p|, N·m — large: the printed form is −2× the truth.
    pub eq19_as_printed_nm: f64,
    /// |−½·eq. 19 − E J_hᵀ f_p|, N·m.
    pub eq19_corrected_nm: f64,
    /// |F_gᵀH_o − 2τ_m,p| (eqs. 20–22 as printed), N·m — large: sign error.
    pub virtual_work_as_printed_nm: f64,
    /// |F_gᵀH_o + 2τ_m,p|, N·m.
    pub virtual_work_corrected_nm: f64,
    /// |J_h H_h − Gᵀ H_o| (eq. 4 with eqs. 6, 10), m.
    pub closed_loop_m: f64,
    /// |[H_h; H_o] − null vector of [J_h, −Gᵀ] with θ̇_m = 1| (eqs. 6, 10 vs eq. 4 solved).
    pub null_vector: f64,
    /// |G f_N| (eq. 14), m.
    pub kernel_n: f64,
    /// |E J_hᵀ f_N − ½[γ₂−γ₁, γ₂+γ₁]| (eq. 23 per unit λ), m².
    pub eq23_nm: f64,
}

impl Residuals {
    /// Component-wise maximum (NaN counts as worst).
    pub fn max(self, o: Residuals) -> Residuals {
        let m = |a: f64, b: f64| {
            if a.is_nan() || b.is_nan() {
                f64::NAN
            } else {
                a.max(b)
            }
        };
        Residuals {
            equilibrium: m(self.equilibrium, o.equilibrium),
            tau_d_p_nm: m(self.tau_d_p_nm, o.tau_d_p_nm),
            eq19_as_printed_nm: m(self.eq19_as_printed_nm, o.eq19_as_printed_nm),
            eq19_corrected_nm: m(self.eq19_corrected_nm, o.eq19_corrected_nm),
            virtual_work_as_printed_nm: m(
                self.virtual_work_as_printed_nm,
                o.virtual_work_as_printed_nm,
            ),
            virtual_work_corrected_nm: m(
                self.virtual_work_corrected_nm,
                o.virtual_work_corrected_nm,
            ),
            closed_loop_m: m(self.closed_loop_m, o.closed_loop_m),
            null_vector: m(self.null_vector, o.null_vector),
            kernel_n: m(self.kernel_n, o.kernel_n),
            eq23_nm: m(self.eq23_nm, o.eq23_nm),
        }
    }
}

/// Extremes of γ₁/γ₂ over a grid of U².
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RatioBounds {
    pub min: f64,
    /// (θ₁, θ₂) of the minimum, degrees, paper convention.
    pub min_at_deg: [f64; 2],
    pub max: f64,
    pub max_at_deg: [f64; 2],
}

/// min/max of γ₁/γ₂ over an n×n grid of U² (corners included).
pub fn gamma_ratio_bounds(params: &PlanarParams, range: &JointRange, n: usize) -> RatioBounds {
    let grid = range.grid(n.max(2));
    let mut b = RatioBounds {
        min: f64::INFINITY,
        min_at_deg: [0.0; 2],
        max: f64::NEG_INFINITY,
        max_at_deg: [0.0; 2],
    };
    for &t1 in &grid {
        for &t2 in &grid {
            let [g1, g2] = params.gammas(t1, t2);
            let r = g1 / g2;
            let at = [t1.to_degrees(), t2.to_degrees()];
            if r < b.min {
                b.min = r;
                b.min_at_deg = at;
            }
            if r > b.max {
                b.max = r;
                b.max_at_deg = at;
            }
        }
    }
    b
}

/// γ₁/γ₂ bounds for one reading of the paper's ℓ and ρ.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Interpretation {
    pub label: String,
    pub l_m: f64,
    pub rho_m: f64,
    pub bounds: RatioBounds,
}

/// What `hexd bench analysis` prints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AnalysisReport {
    pub params: PlanarParams,
    pub joint_limit_deg: f64,
    /// Points per axis of the θ grid (θ₁ × θ₂).
    pub grid_n: usize,
    /// Points on the pitch axis of the residual grid (θ₁ × θ₂ × φ).
    pub pitch_grid_n: usize,
    /// γ₁/γ₂ over U² for the configured robot.
    pub gamma_ratio: RatioBounds,
    pub paper_gamma_ratio: [f64; 2],
    /// min over U² of γ₁ and γ₂, m², and where (θ₁, θ₂ in degrees).
    pub gamma_min_m2: [f64; 2],
    pub gamma_min_at_deg: [[f64; 2]; 2],
    /// Eq. 12's bounds, m².
    pub gamma_bound_eq12_m2: [f64; 2],
    /// min γ_k ≥ eq. 12 bound (to 1e-12 relative) and > 0.
    pub gamma_bound_holds: bool,
    /// Other readings of ℓ, ρ and their ratio bounds.
    pub interpretations: Vec<Interpretation>,
    /// Range of ℓ/ρ (equal legs) whose bounds, truncated to two decimals, are 0.83 and 1.19.
    pub paper_match_l_over_rho: Option<[f64; 2]>,
    /// Maximum of every residual over the θ₁ × θ₂ × φ grid.
    pub max_residuals: Residuals,
    /// Points of the residual grid, and how many had a singular eq. 15 system.
    pub points: usize,
    pub singular_points: usize,
    /// Wall time of the residual grid, ms, and per point, ns.
    pub grid_elapsed_ms: f64,
    pub ns_per_point: f64,
}

/// Run the analysis over a grid of U² (θ) × U (pitch) for the configured robot.
/// Cost: grid_n² × min(grid_n, 13) eq.-15 solves plus a fixed ℓ/ρ sweep (~50 ms in release).
pub fn analysis_report(cfg: &Config, grid_n: usize) -> Result<AnalysisReport, ModelError> {
    let params = PlanarParams::from_config(cfg)?;
    let range = JointRange::new(cfg.robot.joint_limit_rad)?;
    let n = grid_n.max(2);
    let grid = range.grid(n);
    let pitch_grid_n = n.min(13);
    let pitch_grid = range.grid(pitch_grid_n);

    let gamma_ratio = gamma_ratio_bounds(&params, &range, n);
    let mut gamma_min_m2 = [f64::INFINITY; 2];
    let mut gamma_min_at_deg = [[0.0; 2]; 2];
    for &t1 in &grid {
        for &t2 in &grid {
            let g = params.gammas(t1, t2);
            for k in 0..2 {
                if g[k] < gamma_min_m2[k] {
                    gamma_min_m2[k] = g[k];
                    gamma_min_at_deg[k] = [t1.to_degrees(), t2.to_degrees()];
                }
            }
        }
    }
    let gamma_bound_eq12_m2 = params.gamma_bounds_eq12(&range);
    let gamma_bound_holds = (0..2).all(|k| {
        gamma_min_m2[k] > 0.0
            && gamma_min_m2[k] >= gamma_bound_eq12_m2[k] - 1e-12 * gamma_bound_eq12_m2[k].abs()
    });

    let rho = params.rho1_m;
    let l = params.l1_m;
    let interpretations = vec![
        Interpretation {
            label: "ℓ = front/rear hip distance from the middle (configured)".into(),
            l_m: l,
            rho_m: rho,
            bounds: gamma_ratio,
        },
        Interpretation {
            label: "ℓ = front-to-rear hip spacing (2× configured)".into(),
            l_m: 2.0 * l,
            rho_m: rho,
            bounds: gamma_ratio_bounds(&params.symmetric(2.0 * l, rho), &range, n),
        },
        Interpretation {
            label: "ℓ₁ + ℓ₂ = configured distance (½× configured)".into(),
            l_m: 0.5 * l,
            rho_m: rho,
            bounds: gamma_ratio_bounds(&params.symmetric(0.5 * l, rho), &range, n),
        },
    ];
    let paper_match_l_over_rho = paper_match_sweep(&params, &range);

    let start = Instant::now();
    let mut max_residuals = Residuals::default();
    let mut points = 0usize;
    let mut singular_points = 0usize;
    for &t1 in &grid {
        for &t2 in &grid {
            for &phi in &pitch_grid {
                points += 1;
                let pose = PlanarPose {
                    theta1_rad: t1,
                    theta2_rad: t2,
                    pitch_rad: phi,
                };
                match analyze(&params, &pose) {
                    Ok(a) => max_residuals = max_residuals.max(a.residuals()),
                    Err(_) => singular_points += 1,
                }
            }
        }
    }
    let elapsed = start.elapsed().as_secs_f64();

    Ok(AnalysisReport {
        params,
        joint_limit_deg: range.limit_rad.to_degrees(),
        grid_n: n,
        pitch_grid_n,
        gamma_ratio,
        paper_gamma_ratio: PAPER_GAMMA_RATIO_BOUNDS,
        gamma_min_m2,
        gamma_min_at_deg,
        gamma_bound_eq12_m2,
        gamma_bound_holds,
        interpretations,
        paper_match_l_over_rho,
        max_residuals,
        points,
        singular_points,
        grid_elapsed_ms: elapsed * 1e3,
        ns_per_point: elapsed * 1e9 / points.max(1) as f64,
    })
}

/// Scan ℓ/ρ (equal legs) in steps of 0.01 for bounds that truncate to the paper's 0.83 / 1.19.
/// (Rounding cannot produce both: for equal legs min·max = 1 exactly, and 0.83·1.19 ≠ 1.)
fn paper_match_sweep(params: &PlanarParams, range: &JointRange) -> Option<[f64; 2]> {
    let trunc = |x: f64| (x * 100.0).floor() / 100.0;
    let mut found: Option<[f64; 2]> = None;
    for i in 50..=600 {
        let k = i as f64 / 100.0;
        let b = gamma_ratio_bounds(&params.symmetric(k, 1.0), range, 121);
        let ok = (trunc(b.min) - 0.83).abs() < 1e-9 && (trunc(b.max) - 1.19).abs() < 1e-9;
        if ok {
            found = Some(match found {
                None => [k, k],
                Some([lo, _]) => [lo, k],
            });
        }
    }
    found
}

impl AnalysisReport {
    pub fn to_markdown(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let p = &self.params;
        let _ = writeln!(s, "# Planar grasp analysis (paper §II, Appendix)\n");
        let _ = writeln!(
            s,
            "ℓ₁ = {} m, ℓ₂ = {} m, ρ₁ = {} m, ρ₂ = {} m, m = {} kg, g = {} m/s², U = ±{:.1}°; \
             θ grid {}×{}, pitch grid {}.\n",
            p.l1_m,
            p.l2_m,
            p.rho1_m,
            p.rho2_m,
            p.mass_kg,
            p.gravity_m_s2,
            self.joint_limit_deg,
            self.grid_n,
            self.grid_n,
            self.pitch_grid_n
        );
        self.write_gamma_ratios(&mut s);
        self.write_gamma_bounds(&mut s);
        self.write_residuals(&mut s);
        // The timing is the machine's, not the model's: a report that must reproduce byte for
        // byte (`hexd bench report`) clears it to NaN and the line says only the counts.
        if self.grid_elapsed_ms.is_finite() {
            let _ = writeln!(
                s,
                "\n{} points ({} singular) in {:.2} ms, {:.0} ns/point.",
                self.points, self.singular_points, self.grid_elapsed_ms, self.ns_per_point
            );
        } else {
            let _ = writeln!(
                s,
                "\n{} points ({} singular).",
                self.points, self.singular_points
            );
        }
        s
    }

    /// The γ₁/γ₂ section: its bounds per reading of the paper's geometry, against the paper's.
    fn write_gamma_ratios(&self, s: &mut String) {
        use std::fmt::Write;
        let p = &self.params;
        let _ = writeln!(s, "## γ₁/γ₂ over U²\n");
        let _ = writeln!(
            s,
            "| reading | ℓ (m) | ρ (m) | min (θ₁, θ₂ °) | max (θ₁, θ₂ °) |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|");
        for i in &self.interpretations {
            let b = &i.bounds;
            let _ = writeln!(
                s,
                "| {} | {:.3} | {:.3} | {:.4} ({:.1}, {:.1}) | {:.4} ({:.1}, {:.1}) |",
                i.label,
                i.l_m,
                i.rho_m,
                b.min,
                b.min_at_deg[0],
                b.min_at_deg[1],
                b.max,
                b.max_at_deg[0],
                b.max_at_deg[1]
            );
        }
        let _ = writeln!(
            s,
            "\nPaper: {} ≤ γ₁/γ₂ ≤ {}. For equal legs the bounds are reciprocal (swap θ₁ ↔ −θ₂), \
             so no geometry rounds to both printed values.",
            self.paper_gamma_ratio[0], self.paper_gamma_ratio[1]
        );
        match self.paper_match_l_over_rho {
            Some([lo, hi]) => {
                let _ = writeln!(
                    s,
                    "Truncated to two decimals they match for ℓ/ρ ∈ [{lo:.2}, {hi:.2}] (step 0.01): \
                     ℓ ∈ [{:.3}, {:.3}] m at ρ = {} m, or ρ ∈ [{:.3}, {:.3}] m at ℓ = {} m.",
                    lo * p.rho1_m,
                    hi * p.rho1_m,
                    p.rho1_m,
                    p.l1_m / hi,
                    p.l1_m / lo,
                    p.l1_m
                );
            }
            None => {
                let _ = writeln!(s, "No ℓ/ρ in [0.5, 6] reproduces them even by truncation.");
            }
        }
    }

    /// The γ_k section: each minimum against its eq. 12 bound.
    fn write_gamma_bounds(&self, s: &mut String) {
        use std::fmt::Write;
        let _ = writeln!(s, "\n## γ_k vs eq. 12\n");
        for k in 0..2 {
            let _ = writeln!(
                s,
                "- min γ{} = {:.6e} m² at (θ₁, θ₂) = ({:.1}°, {:.1}°); eq. 12 bound {:.6e} m²",
                k + 1,
                self.gamma_min_m2[k],
                self.gamma_min_at_deg[k][0],
                self.gamma_min_at_deg[k][1],
                self.gamma_bound_eq12_m2[k]
            );
        }
        let _ = writeln!(
            s,
            "- γ_k > 0 and ≥ bound over the grid: {}",
            self.gamma_bound_holds
        );
    }

    /// The residuals section: the largest residual of each identity over the grid.
    fn write_residuals(&self, s: &mut String) {
        use std::fmt::Write;
        let r = &self.max_residuals;
        let _ = writeln!(s, "\n## Max residuals over the grid\n");
        let _ = writeln!(s, "| identity | max residual |");
        let _ = writeln!(s, "|---|---|");
        for (name, v) in [
            ("\\|G f_p + F_g\\| (eq. 13/15)", r.equilibrium),
            ("\\|τ_d,p\\| (eq. 15/19)", r.tau_d_p_nm),
            (
                "\\|eq. 19 as printed − E J_hᵀ f_p\\| N·m",
                r.eq19_as_printed_nm,
            ),
            ("\\|−½·eq. 19 − E J_hᵀ f_p\\| N·m", r.eq19_corrected_nm),
            (
                "\\|F_gᵀH_o − 2τ_m,p\\| N·m (eq. 22 as printed)",
                r.virtual_work_as_printed_nm,
            ),
            (
                "\\|F_gᵀH_o + 2τ_m,p\\| N·m (corrected sign)",
                r.virtual_work_corrected_nm,
            ),
            ("\\|J_h H_h − Gᵀ H_o\\| m (eq. 4)", r.closed_loop_m),
            ("\\|[H_h; H_o] − null([J_h, −Gᵀ])\\|", r.null_vector),
            ("\\|G f_N\\| m (eq. 14)", r.kernel_n),
            ("\\|E J_hᵀ f_N − eq. 23\\| m²", r.eq23_nm),
        ] {
            let _ = writeln!(s, "| {name} | {v:.3e} |");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kinematics::BodyPose;
    use proptest::prelude::*;
    use proptest::test_runner::{Config as PtConfig, RngSeed};

    fn xrhex() -> PlanarParams {
        PlanarParams::from_config(&Config::default()).unwrap()
    }

    fn lim() -> f64 {
        30f64.to_radians()
    }

    fn pose(t1: f64, t2: f64, phi: f64) -> PlanarPose {
        PlanarPose {
            theta1_rad: t1,
            theta2_rad: t2,
            pitch_rad: phi,
        }
    }

    #[test]
    fn xrhex_params_come_from_the_config() {
        let p = xrhex();
        assert_eq!(
            (p.l1_m, p.l2_m, p.rho1_m, p.rho2_m),
            (0.20, 0.20, 0.17, 0.17)
        );
        assert_eq!(p.mass_kg, 9.0);
    }

    #[test]
    fn toes_match_the_body_kinematics() {
        // The Appendix toe formula (z down, θ clockwise) is the hexd leg kinematics (z up,
        // θ toe-forward) of legs 0 (front) and 2 (rear) seen in the palm frame.
        let cfg = Config::default();
        let geo = RobotGeometry::from_config(&cfg).unwrap();
        let p = xrhex();
        for (front, rear) in [(0.3, -0.2), (-0.5, 0.1), (0.0, 0.0)] {
            let a = analyze(&p, &PlanarPose::from_hexd(front, rear, 0.0)).unwrap();
            for (k, leg, th) in [(0, 0, front), (1, 2, rear)] {
                let t = geo.toe_body_m(leg, th);
                assert!((a.toes_m[k].x - t.x).abs() < 1e-12);
                assert!((a.toes_m[k].y + t.z).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn gravity_wrench_points_up_in_the_palm_frame() {
        // F_g/(mg) is world-up in palm coordinates (x fwd, z down) for the body pitched by φ;
        // checked against the 3-D pose convention, not against eq. 13.
        let p = xrhex();
        for phi in [-0.4, 0.0, 0.25] {
            let a = analyze(&p, &pose(0.1, -0.1, phi)).unwrap();
            let up = BodyPose {
                pitch_rad: phi,
                ..BodyPose::level(0.0)
            }
            .up_in_body();
            let mg = p.mass_kg * p.gravity_m_s2;
            assert!((a.f_g[0] / mg - up.x).abs() < 1e-12);
            assert!((a.f_g[1] / mg + up.z).abs() < 1e-12);
        }
    }

    #[test]
    fn hand_jacobian_is_the_toe_derivative() {
        // Eq. 40 (transposed as the paper writes it) = finite difference of the toe positions.
        let p = xrhex();
        let (t1, t2, h) = (0.2, -0.35, 1e-6);
        let toes = |a: f64, b: f64| analyze(&p, &pose(a, b, 0.0)).unwrap().toes_m;
        let a = analyze(&p, &pose(t1, t2, 0.0)).unwrap();
        let d1 = (toes(t1 + h, t2)[0] - toes(t1 - h, t2)[0]) / (2.0 * h);
        let d2 = (toes(t1, t2 + h)[1] - toes(t1, t2 - h)[1]) / (2.0 * h);
        let jh = a.hand_jacobian;
        assert!((jh[(0, 0)] - d1.x).abs() < 1e-8 && (jh[(1, 0)] - d1.y).abs() < 1e-8);
        assert!((jh[(2, 1)] - d2.x).abs() < 1e-8 && (jh[(3, 1)] - d2.y).abs() < 1e-8);
        // Leg 1's motion does not move toe 2 and vice versa.
        assert_eq!(
            (jh[(2, 0)], jh[(3, 0)], jh[(0, 1)], jh[(1, 1)]),
            (0.0, 0.0, 0.0, 0.0)
        );
    }

    #[test]
    fn parallel_legs_match_hand_statics() {
        // Hand calculation, φ = 0, θ₁ = θ₂ = θ: each toe carries mg/2 vertically at lever arm
        // ρ sin θ; with τ₁ = τ₂ the motor torque is −mgρ sin θ / 2 (paper sign).
        let p = xrhex();
        let th = 0.3;
        let a = analyze(&p, &pose(th, th, 0.0)).unwrap();
        let mg = p.mass_kg * p.gravity_m_s2;
        let expect = -mg * p.rho1_m * th.sin() / 2.0;
        assert!((a.tau_p_nm[0] - expect).abs() < 1e-10, "{:?}", a.tau_p_nm);
        assert!((a.tau_p_nm[1] - expect).abs() < 1e-10);
        assert!(
            (a.f_p[1] - mg / 2.0).abs() > 1.0,
            "front and rear loads differ when raked"
        );
        assert!((a.f_p[1] + a.f_p[3] - mg).abs() < 1e-10);
        // The printed eq. 19 gives +mgρ sin θ here: sign and factor 2 differ.
        assert!((a.eq19_as_printed_nm()[0] - mg * p.rho1_m * th.sin()).abs() < 1e-10);
        // hexd convention: the same legs are at θ_hexd = −0.3 (toes back) and the motors push
        // toward toe-forward (+).
        let t = a.joint_torques_hexd_nm(0.0);
        assert!(t[0] > 0.0 && (t[0] + expect).abs() < 1e-10);
    }

    /// Pose of the planar body in a world frame (x forward, z up): (x, z, nose-up pitch).
    /// The toes are pinned; returns the toe world positions for legs at paper angles (θ₁, θ₂).
    fn world_toes(p: &PlanarParams, t1: f64, t2: f64, body: [f64; 3]) -> [f64; 4] {
        let [x, z, phi] = body;
        // Body frame z up: toe = hip + ρ(sin θ_hexd, −cos θ_hexd), θ_hexd = −θ_paper.
        let b1 = (p.l1_m - p.rho1_m * t1.sin(), -p.rho1_m * t1.cos());
        let b2 = (-p.l2_m - p.rho2_m * t2.sin(), -p.rho2_m * t2.cos());
        let rot = |(bx, bz): (f64, f64)| {
            (
                x + bx * phi.cos() - bz * phi.sin(),
                z + bx * phi.sin() + bz * phi.cos(),
            )
        };
        let (w1, w2) = (rot(b1), rot(b2));
        [w1.0, w1.1, w2.0, w2.1]
    }

    /// With the toes pinned at `target`, find (θ_d, x, z, φ) for mean angle θ_m by Newton's
    /// method; θ₁ = θ_m + θ_d, θ₂ = θ_m − θ_d.
    fn closed_chain(p: &PlanarParams, theta_m: f64, guess: [f64; 4], target: [f64; 4]) -> [f64; 4] {
        let resid = |u: [f64; 4]| {
            let w = world_toes(p, theta_m + u[0], theta_m - u[0], [u[1], u[2], u[3]]);
            Vector4::new(
                w[0] - target[0],
                w[1] - target[1],
                w[2] - target[2],
                w[3] - target[3],
            )
        };
        let mut u = guess;
        for _ in 0..30 {
            let r = resid(u);
            if r.norm() < 1e-15 {
                break;
            }
            let mut jac = Matrix4::zeros();
            for j in 0..4 {
                let h = 1e-7;
                let mut up = u;
                let mut dn = u;
                up[j] += h;
                dn[j] -= h;
                let col = (resid(up) - resid(dn)) / (2.0 * h);
                for i in 0..4 {
                    jac[(i, j)] = col[i];
                }
            }
            let du = jac.lu().solve(&r).unwrap();
            for j in 0..4 {
                u[j] -= du[j];
            }
        }
        u
    }

    #[test]
    fn virtual_work_by_finite_difference_of_potential_energy() {
        // Independent of eqs. 6–22: pin the toes, move θ_m by ±h along the true closed chain and
        // difference the robot's potential energy U = m g z. Motor power τᵀθ̇ = dU/dt, so
        // 2τ_m,p = dU/dθ_m (τ_d,p = 0), and the ground's gravity wrench gives F_gᵀH_o = −dU/dθ_m.
        let p = xrhex();
        let mg = p.mass_kg * p.gravity_m_s2;
        for (t1, t2, phi) in [(0.3, 0.1, 0.05), (-0.4, 0.2, -0.3), (0.5, -0.5, 0.2)] {
            let a = analyze(&p, &pose(t1, t2, phi)).unwrap();
            let tm = 0.5 * (t1 + t2);
            let td = 0.5 * (t1 - t2);
            let target = world_toes(&p, t1, t2, [0.0, 0.0, phi]);
            let h = 1e-5;
            let up = closed_chain(&p, tm + h, [td, 0.0, 0.0, phi], target);
            let dn = closed_chain(&p, tm - h, [td, 0.0, 0.0, phi], target);
            let du_dtm = mg * (up[2] - dn[2]) / (2.0 * h);
            let scale = mg * p.rho1_m;
            assert!(
                (du_dtm - 2.0 * a.tau_m_p_nm()).abs() < 1e-6 * scale,
                "dU/dθm {du_dtm} vs 2τm,p {}",
                2.0 * a.tau_m_p_nm()
            );
            assert!((du_dtm + a.virtual_work_nm()).abs() < 1e-6 * scale);
            // The printed eq. 22 (F_gᵀH_o = +2τ_m,p) fails unless τ_m,p = 0.
            assert!((a.virtual_work_nm() - 2.0 * a.tau_m_p_nm()).abs() > 0.1);
            // The closed chain also confirms eq. 6: dθ_d/dθ_m = (γ₁−γ₂)/(γ₁+γ₂), and the rotation
            // part of eq. 10: the ground turns about palm +y (robot's right) at H_o[2], so the
            // body's nose-up rate is −H_o[2].
            let dtd = (up[0] - dn[0]) / (2.0 * h);
            let [g1, g2] = a.gamma;
            assert!((dtd - (g1 - g2) / (g1 + g2)).abs() < 1e-6);
            let dphi = (up[3] - dn[3]) / (2.0 * h);
            assert!((dphi + a.h_o[2]).abs() < 1e-6, "{dphi} vs {}", a.h_o[2]);
        }
    }

    #[test]
    fn gamma_ratio_bounds_for_xrhex() {
        let p = xrhex();
        let b = gamma_ratio_bounds(&p, &JointRange::paper(), 121);
        // Equal legs: (θ₁, θ₂) → (−θ₂, −θ₁) swaps γ₁ and γ₂, so the bounds are reciprocal.
        assert!((b.min * b.max - 1.0).abs() < 1e-12, "{b:?}");
        // Extremes lie on the edge θ₂ = ∓30° (the rear leg at a limit).
        assert!((b.min_at_deg[1] + 30.0).abs() < 1e-9 && (b.max_at_deg[0] - 30.0).abs() < 1e-9);
        // Near the paper's numbers but not equal (the paper's pair is not reciprocal).
        assert!(
            b.min > 0.80 && b.min < 0.85 && b.max > 1.17 && b.max < 1.23,
            "{b:?}"
        );
        // Parallel legs of equal length give equal gear ratios (§II-C claim).
        let g = p.gammas(0.2, 0.2);
        assert!((g[0] - g[1]).abs() < 1e-15);
    }

    #[test]
    fn gamma_bound_eq12_is_valid_and_tight() {
        let p = xrhex();
        let u = JointRange::paper();
        let bound = p.gamma_bounds_eq12(&u);
        // Eq. 12's closed form at 30°.
        let eq12 = p.rho2_m * 3f64.sqrt() / 2.0 * (p.l1_m + p.l2_m - p.rho1_m);
        assert!((bound[0] - eq12).abs() < 1e-15 && bound[0] > 0.0);
        let mut min = [f64::INFINITY; 2];
        for &t1 in &u.grid(61) {
            for &t2 in &u.grid(61) {
                let g = p.gammas(t1, t2);
                min = [min[0].min(g[0]), min[1].min(g[1])];
            }
        }
        // Valid and attained (at θ₁ = 30°, θ₂ = −30°).
        for k in 0..2 {
            assert!(min[k] >= bound[k] - 1e-15 && (min[k] - bound[k]).abs() < 1e-12);
        }
    }

    #[test]
    fn report_on_a_small_grid() {
        let r = analysis_report(&Config::default(), 13).unwrap();
        assert_eq!(r.points, 13 * 13 * 13);
        assert_eq!(r.singular_points, 0);
        assert!(r.gamma_bound_holds);
        let m = r.max_residuals;
        for (name, v) in [
            ("equilibrium", m.equilibrium),
            ("tau_d", m.tau_d_p_nm),
            ("eq19c", m.eq19_corrected_nm),
            ("vwc", m.virtual_work_corrected_nm),
            ("closed", m.closed_loop_m),
            ("null", m.null_vector),
            ("kernel", m.kernel_n),
            ("eq23", m.eq23_nm),
        ] {
            assert!(v < 1e-9, "{name} = {v}");
        }
        assert!(m.eq19_as_printed_nm > 1.0 && m.virtual_work_as_printed_nm > 1.0);
        let md = r.to_markdown();
        assert!(md.contains("γ₁/γ₂") && md.contains("eq. 4"));
        assert!(serde_json::to_string(&r).unwrap().contains("gamma_ratio"));
        assert_eq!(r.interpretations.len(), 3);
        assert!(r.interpretations[1].bounds.min > r.interpretations[0].bounds.min);
    }

    fn pt_config() -> PtConfig {
        PtConfig {
            cases: 256,
            rng_seed: RngSeed::Fixed(0x5e1f_3a41),
            failure_persistence: None,
            ..PtConfig::default()
        }
    }

    /// Random geometry with ℓ₁ + ℓ₂ > ρ_k (eq. 12's premise), unequal legs allowed.
    fn params_strategy() -> impl Strategy<Value = PlanarParams> {
        (
            0.15..0.5f64,
            0.15..0.5f64,
            0.08..0.28f64,
            0.08..0.28f64,
            1.0..20.0f64,
        )
            .prop_map(|(l1, l2, r1, r2, m)| PlanarParams {
                l1_m: l1,
                l2_m: l2,
                rho1_m: r1,
                rho2_m: r2,
                mass_kg: m,
                gravity_m_s2: 9.81,
            })
    }

    proptest! {
        #![proptest_config(pt_config())]

        #[test]
        fn kernel_of_g_is_span_f_n(
            t1 in -lim()..=lim(), t2 in -lim()..=lim(), phi in -lim()..=lim(),
            p in params_strategy(),
        ) {
            let a = analyze(&p, &pose(t1, t2, phi)).unwrap();
            prop_assert!((a.grasp_map * a.f_n).norm() < 1e-12);
            prop_assert!(a.f_n.norm() > 0.1);
            let sv = a.grasp_map.singular_values();
            prop_assert!(sv[2] > 1e-3, "rank G < 3: {sv:?}");
            prop_assert_eq!(a.grasp_map.rank(1e-9), 3);
        }

        #[test]
        fn particular_solution_balances_gravity_without_torque_difference(
            t1 in -lim()..=lim(), t2 in -lim()..=lim(), phi in -lim()..=lim(),
            p in params_strategy(),
        ) {
            let a = analyze(&p, &pose(t1, t2, phi)).unwrap();
            let scale = p.mass_kg * p.gravity_m_s2;
            prop_assert!((a.grasp_map * a.f_p + a.f_g).norm() < 1e-10 * scale);
            prop_assert!(a.tau_md_p_nm[1].abs() < 1e-10 * scale);
            prop_assert!((a.tau_p_nm[0] - a.tau_p_nm[1]).abs() < 1e-10 * scale);
            // Adding internal force λ f_N keeps equilibrium and changes only τ per eq. 23.
            let lambda = 37.0;
            let f = a.f_p + a.f_n * lambda;
            prop_assert!((a.grasp_map * f + a.f_g).norm() < 1e-9 * scale);
            let tau = e_matrix() * a.hand_jacobian.transpose() * f;
            prop_assert!((tau - a.tau_md_p_nm - a.eq23_nm(lambda)).norm() < 1e-9 * scale);
        }

        #[test]
        fn closed_form_eq19_corrected_and_eq23(
            t1 in -lim()..=lim(), t2 in -lim()..=lim(), phi in -lim()..=lim(),
            p in params_strategy(), lambda in -100.0..100.0f64,
        ) {
            let a = analyze(&p, &pose(t1, t2, phi)).unwrap();
            let scale = p.mass_kg * p.gravity_m_s2;
            // Printed eq. 19 = −2 E J_hᵀ f_p (see module docs).
            prop_assert!((a.eq19_as_printed_nm() + 2.0 * a.tau_md_p_nm).norm() < 1e-10 * scale);
            prop_assert!((a.eq19_corrected_nm() - a.tau_md_p_nm).norm() < 1e-10 * scale);
            // Eq. 23 exactly; J_hᵀ f_N = [γ₂, −γ₁] is orthogonal to H_h ∝ [γ₁, γ₂]: internal
            // forces do no work along the closed-chain motion.
            prop_assert!((a.homogeneous_tau_md_nm(lambda) - a.eq23_nm(lambda)).norm()
                < 1e-12 * (1.0 + lambda.abs()));
            let tau_n = a.hand_jacobian.transpose() * a.f_n;
            prop_assert!(tau_n.dot(&a.h_h).abs() < 1e-12);
        }

        #[test]
        fn virtual_work_holds_with_corrected_sign(
            t1 in -lim()..=lim(), t2 in -lim()..=lim(), phi in -lim()..=lim(),
            p in params_strategy(),
        ) {
            let a = analyze(&p, &pose(t1, t2, phi)).unwrap();
            let scale = p.mass_kg * p.gravity_m_s2;
            // Power: τ_pᵀ H_h = f_pᵀ J_h H_h = f_pᵀ Gᵀ H_o = −F_gᵀ H_o.
            prop_assert!((a.tau_p_nm.dot(&a.h_h) + a.virtual_work_nm()).abs() < 1e-10 * scale);
            prop_assert!((a.virtual_work_nm() + 2.0 * a.tau_m_p_nm()).abs() < 1e-10 * scale);
        }

        #[test]
        fn closed_loop_constraint_and_null_space(
            t1 in -lim()..=lim(), t2 in -lim()..=lim(), p in params_strategy(),
        ) {
            let a = analyze(&p, &pose(t1, t2, 0.0)).unwrap();
            prop_assert!((a.hand_jacobian * a.h_h - a.grasp_map.transpose() * a.h_o).norm() < 1e-12);
            // Eqs. 6 and 10 are the (one-dimensional) solution of eq. 4 with θ̇_m = 1.
            let n = a.constraint_null_vector().unwrap();
            let stacked = Vector5::new(a.h_h[0], a.h_h[1], a.h_o[0], a.h_o[1], a.h_o[2]);
            prop_assert!((n - stacked).norm() < 1e-10, "{n:?} vs {stacked:?}");
            prop_assert!((0.5 * (a.h_h[0] + a.h_h[1]) - 1.0).abs() < 1e-12);
            prop_assert!(a.h_o.norm() > 1e-3);
        }

        #[test]
        fn gammas_positive_and_above_eq12_bound(
            t1 in -lim()..=lim(), t2 in -lim()..=lim(), p in params_strategy(),
        ) {
            let g = p.gammas(t1, t2);
            let b = p.gamma_bounds_eq12(&JointRange::paper());
            prop_assert!(b[0] > 0.0 && b[1] > 0.0);
            prop_assert!(g[0] >= b[0] - 1e-15 && g[1] >= b[1] - 1e-15);
        }

        #[test]
        fn xrhex_ratio_within_grid_bounds(t1 in -lim()..=lim(), t2 in -lim()..=lim()) {
            // Random points never beat the grid extremes by more than the grid's resolution.
            let p = xrhex();
            let b = gamma_ratio_bounds(&p, &JointRange::paper(), 121);
            let [g1, g2] = p.gammas(t1, t2);
            prop_assert!(g1 / g2 >= b.min - 1e-4 && g1 / g2 <= b.max + 1e-4);
        }
    }
}
