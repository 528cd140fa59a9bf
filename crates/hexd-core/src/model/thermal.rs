//! The motors' two-node thermal model, shared by the simulator and the telemetry estimate.

use crate::config::MotorConfig;

/// Steps of the budget's look-ahead ([`ThermalModel::power_budget_w`]).
const BUDGET_STEPS: usize = 20;

/// Two-node (winding, housing) thermal model of a motor, as Maxon datasheets give it:
///
/// C_w dT_w/dt = P − (T_w − T_h)/R_wh,
/// C_h dT_h/dt = (T_w − T_h)/R_wh − (T_h − T_amb)/R_ha,
///
/// with C = τ/R from the datasheet time constants (τ_w = R_wh·C_w, τ_h = R_ha·C_h). Integrated
/// with Heun's method (second order), so a 1 ms plant step is accurate to ~1e-9 relative against
/// time constants of tens of seconds; a step longer than a tenth of the faster time constant is
/// split into sub-steps, so any dt is stable.
///
/// One model for the simulated motor (the truth the simulated drive reports) and the
/// telemetry's estimate of a winding without a temperature sensor: different inputs, one
/// integrator.
#[derive(Debug, Clone, PartialEq)]
pub struct ThermalModel {
    pub r_wh_k_per_w: f64,
    pub r_ha_k_per_w: f64,
    pub c_w_j_per_k: f64,
    pub c_h_j_per_k: f64,
    pub ambient_c: f64,
    pub winding_c: f64,
    pub housing_c: f64,
    /// The longest Heun step taken: a tenth of the faster time constant (fixed by the
    /// parameters, so computed once here rather than on every step).
    max_step_s: f64,
}

impl ThermalModel {
    /// Start at ambient temperature.
    pub fn new(motor: &MotorConfig) -> ThermalModel {
        ThermalModel {
            r_wh_k_per_w: motor.winding_to_housing_k_per_w,
            r_ha_k_per_w: motor.housing_to_ambient_k_per_w,
            c_w_j_per_k: motor.winding_time_constant_s / motor.winding_to_housing_k_per_w,
            c_h_j_per_k: motor.housing_time_constant_s / motor.housing_to_ambient_k_per_w,
            ambient_c: motor.ambient_temp_c,
            winding_c: motor.ambient_temp_c,
            housing_c: motor.ambient_temp_c,
            max_step_s: 0.1
                * motor
                    .winding_time_constant_s
                    .min(motor.housing_time_constant_s),
        }
    }

    fn derivative(&self, tw: f64, th: f64, power_w: f64) -> (f64, f64) {
        let q_wh = (tw - th) / self.r_wh_k_per_w;
        let q_ha = (th - self.ambient_c) / self.r_ha_k_per_w;
        (
            (power_w - q_wh) / self.c_w_j_per_k,
            (q_wh - q_ha) / self.c_h_j_per_k,
        )
    }

    /// Advance by `dt_s` with winding heat input `power_w` (the copper loss) held constant.
    pub fn step(&mut self, power_w: f64, dt_s: f64) {
        if dt_s.is_nan() || dt_s <= 0.0 || !power_w.is_finite() {
            return;
        }
        let n = (dt_s / self.max_step_s).ceil().clamp(1.0, 10_000.0) as usize;
        let h = dt_s / n as f64;
        for _ in 0..n {
            let (tw, th) = (self.winding_c, self.housing_c);
            let (a1, b1) = self.derivative(tw, th, power_w);
            let (a2, b2) = self.derivative(tw + h * a1, th + h * b1, power_w);
            self.winding_c = tw + 0.5 * h * (a1 + a2);
            self.housing_c = th + 0.5 * h * (b1 + b2);
        }
    }

    /// Steady-state winding temperature for a constant loss, °C: T_amb + P·(R_wh + R_ha).
    pub fn steady_winding_c(&self, power_w: f64) -> f64 {
        self.ambient_c + power_w * (self.r_wh_k_per_w + self.r_ha_k_per_w)
    }

    /// The largest constant copper loss that keeps the winding at or below `limit_c` at the end
    /// of the next `horizon_s`, starting from this state, W (0 when even no loss gets it there:
    /// a winding above the limit that cannot cool to it in time).
    ///
    /// The model is linear with a constant input, and so is its Heun integrator: the winding
    /// at the horizon is T_w(H; P) = T_w(H; 0) + P·S, with S the rise per watt. Two runs of
    /// [`ThermalModel::step`] give both terms, and P* = (limit − T_w(H; 0))/S exactly (for the
    /// integrator that also tracks the estimate, not an approximation of it). Over a horizon
    /// shorter than the housing's time constant the winding under constant P rises or falls
    /// monotonically toward its quasi-steady value, so the end of the horizon is its extreme:
    /// holding P* for the whole horizon never passes the limit on the way.
    pub fn power_budget_w(&self, limit_c: f64, horizon_s: f64) -> f64 {
        if !limit_c.is_finite() || horizon_s.is_nan() || horizon_s <= 0.0 {
            return 0.0;
        }
        // Twenty steps over the horizon: the continuous winding, not the estimate's coarse
        // steps (which are a tenth of τ_w, 1.7 s here, and land 0.05 K off over 2 s).
        let (mut idle, mut one_watt) = (self.clone(), self.clone());
        for _ in 0..BUDGET_STEPS {
            idle.step(0.0, horizon_s / BUDGET_STEPS as f64);
            one_watt.step(1.0, horizon_s / BUDGET_STEPS as f64);
        }
        let rise_per_w = one_watt.winding_c - idle.winding_c;
        if rise_per_w.is_nan() || rise_per_w <= 0.0 {
            return 0.0;
        }
        ((limit_c - idle.winding_c) / rise_per_w).max(0.0)
    }

    /// This model started from a measured winding temperature: the winding at `winding_c` (the
    /// hotter of the reading and the estimate, so a sensor that reads low never loosens a
    /// budget), the housing as estimated but never above the winding.
    pub fn with_winding_c(&self, winding_c: f64) -> ThermalModel {
        let mut m = self.clone();
        if winding_c.is_finite() && winding_c > m.winding_c {
            m.winding_c = winding_c;
        }
        m.housing_c = m.housing_c.min(m.winding_c);
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_power_budget_lands_the_winding_exactly_on_the_limit() {
        let motor = crate::config::Config::default().motor;
        for (tw, th) in [(25.0, 25.0), (60.0, 35.0), (95.0, 60.0)] {
            let mut m = ThermalModel::new(&motor);
            m.winding_c = tw;
            m.housing_c = th;
            let p = m.power_budget_w(100.0, 2.0);
            assert!(p > 0.0, "{tw} °C: {p} W");
            // Held for the horizon, the budget ends on the limit, and never passes it before.
            let mut run = m.clone();
            let mut peak = run.winding_c;
            for _ in 0..200 {
                run.step(p, 0.01);
                peak = peak.max(run.winding_c);
            }
            assert!(
                (run.winding_c - 100.0).abs() < 2e-3,
                "{tw}: {}",
                run.winding_c
            );
            assert!(peak <= 100.0 + 2e-3, "{tw}: peak {peak}");
            // 10 % more passes it.
            let mut over = m.clone();
            over.step(1.1 * p, 2.0);
            assert!(over.winding_c > 100.0);
        }
    }

    #[test]
    fn the_power_budget_is_zero_above_the_limit_and_grows_with_cooling() {
        let motor = crate::config::Config::default().motor;
        let mut m = ThermalModel::new(&motor);
        m.winding_c = 120.0;
        m.housing_c = 90.0;
        assert_eq!(
            m.power_budget_w(100.0, 0.5),
            0.0,
            "cannot cool 20 K in 0.5 s"
        );
        assert_eq!(m.power_budget_w(f64::NAN, 2.0), 0.0);
        assert_eq!(m.power_budget_w(100.0, 0.0), 0.0);
        let cold = ThermalModel::new(&motor).power_budget_w(100.0, 2.0);
        let warm = m.with_winding_c(80.0);
        assert!(warm.housing_c <= warm.winding_c);
        assert!(
            cold > ThermalModel::new(&motor)
                .with_winding_c(80.0)
                .power_budget_w(100.0, 2.0)
        );
        // A reading below the estimate does not loosen it.
        let est = ThermalModel::new(&motor).with_winding_c(70.0);
        assert_eq!(est.with_winding_c(40.0).winding_c, 70.0);
    }

    /// Analytic step response of the two-node model from ambient, by eigen-decomposition of the
    /// 2×2 system x' = A x + b P (x = temperatures above ambient).
    fn analytic(m: &ThermalModel, p: f64, t: f64) -> (f64, f64) {
        let a11 = -1.0 / (m.r_wh_k_per_w * m.c_w_j_per_k);
        let a12 = 1.0 / (m.r_wh_k_per_w * m.c_w_j_per_k);
        let a21 = 1.0 / (m.r_wh_k_per_w * m.c_h_j_per_k);
        let a22 = -(1.0 / m.r_wh_k_per_w + 1.0 / m.r_ha_k_per_w) / m.c_h_j_per_k;
        let tr = a11 + a22;
        let det = a11 * a22 - a12 * a21;
        let disc = (tr * tr - 4.0 * det).sqrt();
        let (l1, l2) = ((tr + disc) / 2.0, (tr - disc) / 2.0);
        // Eigenvectors v_i = [a12, λ_i − a11].
        let (v1, v2) = ([a12, l1 - a11], [a12, l2 - a11]);
        // Steady state.
        let xs = [p * (m.r_wh_k_per_w + m.r_ha_k_per_w), p * m.r_ha_k_per_w];
        // x(0) − xs = c1 v1 + c2 v2 with x(0) = 0.
        let d = [-xs[0], -xs[1]];
        let den = v1[0] * v2[1] - v2[0] * v1[1];
        let c1 = (d[0] * v2[1] - v2[0] * d[1]) / den;
        let c2 = (v1[0] * d[1] - d[0] * v1[1]) / den;
        let e1 = (l1 * t).exp();
        let e2 = (l2 * t).exp();
        (
            xs[0] + c1 * v1[0] * e1 + c2 * v2[0] * e2,
            xs[1] + c1 * v1[1] * e1 + c2 * v2[1] * e2,
        )
    }

    #[test]
    fn thermal_matches_analytic_step_response() {
        let cfg = MotorConfig::default();
        let mut m = ThermalModel::new(&cfg);
        let p = 12.0;
        let dt = 1e-3;
        let mut t = 0.0;
        let mut worst: f64 = 0.0;
        for k in 1..=600_000 {
            m.step(p, dt);
            t = k as f64 * dt;
            if k % 5000 == 0 {
                let (aw, ah) = analytic(&m, p, t);
                let rw = ((m.winding_c - cfg.ambient_temp_c) - aw).abs() / aw;
                let rh = ((m.housing_c - cfg.ambient_temp_c) - ah).abs() / ah;
                worst = worst.max(rw).max(rh);
            }
        }
        assert!(worst < 1e-3, "worst relative error {worst}");
        // After 600 s (~3 housing time constants) the winding is well on its way to steady state.
        let ss = m.steady_winding_c(p);
        assert!((ss - (25.0 + 12.0 * 8.75)).abs() < 1e-9);
        let (aw, _) = analytic(&m, p, t);
        assert!(aw > 0.8 * (ss - 25.0) && aw < ss - 25.0, "{aw}");
    }

    #[test]
    fn thermal_model_reaches_steady_state() {
        // Steady state: T_w = T_a + P·(R_wh + R_ha) = 25 + 10·8.75 = 112.5 °C.
        let cfg = MotorConfig::default();
        let mut m = ThermalModel::new(&cfg);
        // After one winding time constant with the housing still cold the winding has risen by
        // about (1 − e^−1)·P·R_wh ≈ 28 K (a little more: the housing warms too).
        m.step(10.0, 16.6);
        let rise = m.winding_c - 25.0;
        assert!(rise > 27.0 && rise < 34.0, "{rise}");
        for _ in 0..100 {
            m.step(10.0, 60.0);
        }
        assert!((m.winding_c - 112.5).abs() < 0.1, "{}", m.winding_c);
        assert!((m.housing_c - 67.5).abs() < 0.1, "{}", m.housing_c);
    }

    /// A control-period step and one long step (a stalled loop) land where fine steps do.
    #[test]
    fn any_step_length_is_stable() {
        let cfg = MotorConfig::default();
        let (mut fine, mut coarse) = (ThermalModel::new(&cfg), ThermalModel::new(&cfg));
        for _ in 0..60_000 {
            fine.step(20.0, 1e-3);
        }
        coarse.step(20.0, 60.0);
        assert!(
            (fine.winding_c - coarse.winding_c).abs() < 0.05,
            "{fine:?} {coarse:?}"
        );
        let before = coarse.clone();
        coarse.step(f64::NAN, 1.0);
        coarse.step(10.0, -1.0);
        assert_eq!(coarse, before);
    }
}
