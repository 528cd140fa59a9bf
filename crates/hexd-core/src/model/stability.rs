//! Linearised stability of the reactive stand (paper eqs. 32–34) on a plant with dynamics: how
//! large may κ_m and κ_d be before the loop law → position servo → leg → torque → filter → law
//! goes unstable? Pure; printed by `hexd bench analysis`, and the defaults are chosen at no more
//! than half of the limit it finds.
//!
//! # Model (one modal coordinate θ per mode, leg units)
//! * **Leg and rotor**: J·θ̈ = τ_m − b·θ̇ + k_load·(θ − θ₀), with J = J_rotor·N² + J_leg (+ the
//!   body's share m·L²/6 for the mean mode, where the legs carry the body with them).
//! * **Load slope k_load** (dτ_load/dθ, the ground's torque on the leg):
//!   - *difference mode* (eq. 33; legs squeezing each other through a body that does not move):
//!     the toes are pinned, so the leg's bending spring resists: k_load = −κ_b·L² (restoring,
//!     ≈ −116 N·m/rad on X-RHex). This is the stiff mode, and the one that limits κ_d.
//!   - *mean mode* (eq. 32; all legs together, the body rides up and down on them): near the
//!     upright stance the weight share F = m·g/6 on each toe tips the leg further,
//!     k_load = +F·L (≈ +2.5 N·m/rad, destabilising; the servo holds it).
//! * **The drive** (ODrive cascade, leg units): ω* = K_p·(θ* − θ), τ_m = K_v·(ω* − θ̇) + I,
//!   İ = K_i·(ω* − θ̇), integrated at the firmware rate (`sim.plant_rate_hz` ×
//!   `sim.drive_substeps`).
//! * **Measurement and law** at the control rate T: the measured motor torque (from Iq) reaches
//!   the law D cycles late (CAN feedback and command latency: one to two cycles), through the
//!   first-order filter of `reactive_stand.filter_tau_s`; the law integrates
//!   θ*[n+1] = θ*[n] + T·g·κ·τ̄[n], with the modal factor g = +1 (mean) or −n/(n−1) (difference:
//!   τ_k − mean of the other legs, for a zero-mean pattern).
//!
//! The closed loop over one control period is a linear map x[n+1] = M·x[n]; it is stable when
//! every eigenvalue of M lies inside the unit circle. The limit is the largest κ with spectral
//! radius < 1, found by bisection. The rate limit κ_σ is left out: it bounds an unstable loop's
//! swing (a limit cycle) but does not stabilise it.

use nalgebra::{DMatrix, DVector};

use crate::config::{Config, LEG_COUNT};

/// Which modal coordinate of the law.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Eq. 32: all legs together.
    Mean,
    /// Eq. 33: one leg against the others.
    Difference,
    /// The reactive walk's phase offset of a stance leg (eq. 35, and the `share` law's heat
    /// term, which closes the same loop through a slower filter): the toes pinned as in the
    /// difference mode, the modal factor −1 (eq. 35's rate on leg k is −κ·(τ_k − Σ_j τ_j/(2n_s));
    /// for a zero-sum pattern within the tripod it is −κ·τ_k).
    WalkPhase,
}

/// The plant and drive numbers the analysis uses (leg units, SI).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LoopPlant {
    /// Reflected rotor inertia plus the leg's own, kg·m².
    pub inertia_kg_m2: f64,
    /// Body mass share per leg times L², added to the mean mode's inertia, kg·m².
    pub body_share_kg_m2: f64,
    /// Viscous friction at the leg, N·m·s/rad.
    pub damping_nm_s_per_rad: f64,
    /// Bending stiffness about the hip, κ_b·L², N·m/rad.
    pub bending_nm_per_rad: f64,
    /// Weight share per leg times L (the mean mode's destabilising slope), N·m/rad.
    pub weight_slope_nm_per_rad: f64,
    /// Drive position gain, 1/s (turn/s per turn).
    pub kp_per_s: f64,
    /// Drive velocity gain at the leg, N·m·s/rad.
    pub kv_nm_s_per_rad: f64,
    /// Drive velocity-integrator gain at the leg, N·m/rad.
    pub ki_nm_per_rad: f64,
    /// Control period, s.
    pub period_s: f64,
    /// Firmware sub-steps per control period.
    pub substeps: usize,
    /// Torque filter time constant, s.
    pub filter_tau_s: f64,
    /// Whether the law's rate in each mode ([mean, difference]) goes to the drive as velocity
    /// feed-forward with the target (Set_Input_Pos's vel_ff). It feeds the filtered torque to
    /// the drive's velocity loop directly: K_v·g·κ·τ̄ appears in the motor torque at once,
    /// before the leg moves — positive feedback in the mean mode, damping in the difference
    /// mode. The reactive stand sends only the difference part (`from_config` says so).
    pub velocity_feedforward: [bool; 2],
}

impl LoopPlant {
    /// The numbers of `cfg`'s robot, motor and drive (motor-side gains reflected through N:
    /// a velocity gain of K N·m/(turn/s) at the motor is K·N²/(2π) N·m·s/rad at the leg).
    pub fn from_config(cfg: &Config) -> LoopPlant {
        let m = &cfg.motor;
        let r = &cfg.robot;
        let n = m.gear_ratio;
        let l = r.leg_length_m;
        let per_leg_weight_n = r.mass_kg * r.gravity_m_s2 / LEG_COUNT as f64;
        // The drives' cascade rate in the simulator: once per physics step on the dynamic plant,
        // `drive_substeps` times per step on the quasi-static one.
        let firmware_hz = match cfg.sim.plant {
            crate::config::PlantKind::Dynamic => cfg.sim.plant_rate_hz,
            crate::config::PlantKind::QuasiStatic => {
                cfg.sim.plant_rate_hz * cfg.sim.drive_substeps as f64
            }
        };
        let period_s = 1.0 / cfg.control.rate_hz;
        LoopPlant {
            inertia_kg_m2: m.rotor_inertia_kg_m2 * n * n + r.leg_inertia_kg_m2,
            body_share_kg_m2: r.mass_kg / LEG_COUNT as f64 * l * l,
            damping_nm_s_per_rad: m.viscous_damping_nm_s_per_rad,
            bending_nm_per_rad: r.leg_bending_stiffness_n_per_m * l * l,
            weight_slope_nm_per_rad: per_leg_weight_n * l,
            kp_per_s: cfg.drive.pos_gain,
            kv_nm_s_per_rad: cfg.drive.vel_gain * n * n / std::f64::consts::TAU,
            ki_nm_per_rad: cfg.drive.vel_integrator_gain * n * n / std::f64::consts::TAU,
            period_s,
            substeps: ((firmware_hz * period_s).round() as usize).clamp(1, 1000),
            filter_tau_s: cfg.reactive_stand.filter_tau_s,
            velocity_feedforward: [false, true],
        }
    }

    /// Spectral radius of the closed loop of `mode` at law gain `gain` with `delay_cycles`.
    pub fn spectral_radius(&self, mode: Mode, gain: f64, delay_cycles: usize) -> f64 {
        let m = self.closed_loop(mode, gain, delay_cycles);
        m.complex_eigenvalues()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max)
    }

    /// The largest stable gain of `mode` with `delay_cycles` (bisection on the spectral radius
    /// to 0.1 %); `f64::INFINITY` if even 10⁴ is stable.
    pub fn gain_limit(&self, mode: Mode, delay_cycles: usize) -> f64 {
        let stable = |g: f64| self.spectral_radius(mode, g, delay_cycles) < 1.0;
        let (mut lo, mut hi) = (0.0, 1e-3);
        while stable(hi) {
            lo = hi;
            hi *= 2.0;
            if hi > 1e4 {
                return f64::INFINITY;
            }
        }
        while hi - lo > 1e-3 * hi {
            let mid = 0.5 * (lo + hi);
            if stable(mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }

    /// One control period of the loop as a matrix. State: [θ, θ̇, I] of the leg and drive, the
    /// D delayed torque samples (newest first), the filter output, the target θ* and the
    /// velocity feed-forward sent with it.
    fn closed_loop(&self, mode: Mode, gain: f64, delay_cycles: usize) -> DMatrix<f64> {
        let (j, k_load, g) = match mode {
            Mode::Mean => (
                self.inertia_kg_m2 + self.body_share_kg_m2,
                self.weight_slope_nm_per_rad,
                1.0,
            ),
            Mode::Difference => (
                self.inertia_kg_m2,
                -self.bending_nm_per_rad,
                -(LEG_COUNT as f64) / (LEG_COUNT as f64 - 1.0),
            ),
            Mode::WalkPhase => (self.inertia_kg_m2, -self.bending_nm_per_rad, -1.0),
        };
        let d = delay_cycles;
        let n = 6 + d;
        let i_filter = 3 + d;
        let i_target = 4 + d;
        let i_ff = 5 + d;
        let fed = match mode {
            Mode::Mean => self.velocity_feedforward[0],
            Mode::Difference | Mode::WalkPhase => self.velocity_feedforward[1],
        };
        let ff_on = if fed { 1.0 } else { 0.0 };
        // Inner dynamics over one firmware sub-step (semi-implicit Euler, as the simulator's
        // firmware loop), with the set-points held: z' = S z, z = [θ, θ̇, I, θ*, ω_ff].
        let h = self.period_s / self.substeps as f64;
        let (kp, kv, ki, b) = (
            self.kp_per_s,
            self.kv_nm_s_per_rad,
            self.ki_nm_per_rad,
            self.damping_nm_s_per_rad,
        );
        // τ_m = kv·(kp·(θ* − θ) + ω_ff − θ̇) + I
        let tau_row = [-kv * kp, -kv, 1.0, kv * kp, kv * ff_on]; // on θ, θ̇, I, θ*, ω_ff
        let mut step = DMatrix::<f64>::identity(5, 5);
        // I += h·ki·(kp·(θ* − θ) + ω_ff − θ̇)
        let mut s_i = DMatrix::<f64>::identity(5, 5);
        s_i[(2, 0)] = -h * ki * kp;
        s_i[(2, 1)] = -h * ki;
        s_i[(2, 3)] = h * ki * kp;
        s_i[(2, 4)] = h * ki * ff_on;
        // θ̇ += h/J·(τ_m − b θ̇ + k_load θ)
        let mut s_v = DMatrix::<f64>::identity(5, 5);
        for (c, t) in tau_row.iter().enumerate() {
            s_v[(1, c)] += h / j * t;
        }
        s_v[(1, 1)] -= h / j * b;
        s_v[(1, 0)] += h / j * k_load;
        // θ += h·θ̇ (the new velocity)
        let mut s_p = DMatrix::<f64>::identity(5, 5);
        s_p[(0, 1)] = h;
        let sub = &s_p * &s_v * &s_i;
        for _ in 0..self.substeps {
            step = &sub * &step;
        }
        // Assemble the full map on X[n] = [θ, θ̇, I at n; τ(n−1) … τ(n−D); τ̄ of n−1; θ* and
        // ω_ff of n−1]: at cycle n the controller sees τ(n−D), filters it, integrates the target
        // θ*_n, sends ω_ff,n = g·κ·τ̄_n with it, and the leg runs one period under both.
        let unit = |i: usize| {
            let mut r = DVector::<f64>::zeros(n);
            r[i] = 1.0;
            r
        };
        // The motor torque at n, from the state and the set-points acting then (those of n−1).
        let mut tau_now = DVector::<f64>::zeros(n);
        tau_now[0] = tau_row[0];
        tau_now[1] = tau_row[1];
        tau_now[2] = tau_row[2];
        tau_now[i_target] = tau_row[3];
        tau_now[i_ff] = tau_row[4];
        let seen = if d == 0 {
            tau_now.clone()
        } else {
            unit(3 + d - 1)
        };
        let alpha = if self.filter_tau_s > 0.0 {
            1.0 - (-self.period_s / self.filter_tau_s).exp()
        } else {
            1.0
        };
        let filt = unit(i_filter) * (1.0 - alpha) + seen * alpha;
        let target = unit(i_target) + &filt * (self.period_s * g * gain);
        let ff = &filt * (g * gain * ff_on);
        let mut m = DMatrix::<f64>::zeros(n, n);
        for r in 0..3 {
            let mut row = DVector::<f64>::zeros(n);
            for c in 0..3 {
                row[c] = step[(r, c)];
            }
            row += &target * step[(r, 3)];
            row += &ff * step[(r, 4)];
            m.set_row(r, &row.transpose());
        }
        if d > 0 {
            m.set_row(3, &tau_now.transpose());
            for k in 1..d {
                m[(3 + k, 3 + k - 1)] = 1.0;
            }
        }
        m.set_row(i_filter, &filt.transpose());
        m.set_row(i_target, &target.transpose());
        m.set_row(i_ff, &ff.transpose());
        if ki == 0.0 {
            // Without an integrator its state is a constant bias that nothing feeds: an
            // eigenvalue of exactly 1 that says nothing about the loop. Linearise about I = 0.
            m = m.remove_row(2).remove_column(2);
        }
        m
    }

    /// The reactive walk's stance leg: the walk's stance drive gains (`walk.stance_pos_gain`,
    /// `drive.vel_gain`, `walk.vel_integrator_gain`) and the walk's torque filter; the offset
    /// rate goes to the drive as velocity feed-forward with the target (as the walk sends it).
    pub fn walk_from_config(cfg: &Config) -> LoopPlant {
        let n = cfg.motor.gear_ratio;
        let mut p = LoopPlant::from_config(cfg);
        p.kp_per_s = cfg.walk.stance_pos_gain;
        p.kv_nm_s_per_rad = cfg.drive.vel_gain * n * n / std::f64::consts::TAU;
        p.ki_nm_per_rad = cfg.walk.vel_integrator_gain * n * n / std::f64::consts::TAU;
        p.filter_tau_s = cfg.reactive_walk.filter_tau_s;
        p.velocity_feedforward = [false, true];
        p
    }
}

/// The stability limits of both modes at one and two cycles of delay, and the margins of the
/// configured gains.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StabilityReport {
    pub plant: LoopPlant,
    /// κ_m limit at 1, 2 and 3 cycles of delay, (rad/s)/(N·m).
    pub k_mean_limit: [f64; 3],
    /// κ_d limit at 1, 2 and 3 cycles of delay, (rad/s)/(N·m).
    pub k_diff_limit: [f64; 3],
    pub k_mean: f64,
    pub k_diff: f64,
    /// Configured gain / the 2-cycle limit (≤ 0.5 is the project's rule).
    pub k_mean_ratio: f64,
    pub k_diff_ratio: f64,
    /// The lowest limit over the corners of the randomised-plant box ([`plant_corners`]) at
    /// [`WORST_DELAY_CYCLES`]: a gain below it is stable on every such plant.
    pub k_mean_worst: f64,
    pub k_diff_worst: f64,
}

impl StabilityReport {
    /// The report as a markdown section (`hexd bench analysis`).
    pub fn to_markdown(&self) -> String {
        let p = &self.plant;
        let row = |name: &str, k: f64, lim: [f64; 3], ratio: f64, worst: f64, fed: bool| {
            format!(
                "| {name} | {} | {k:.3} | {:.3} | {:.3} | {:.3} | {:.2} | {} | {worst:.3} | {:.2} |\n",
                if fed { "yes" } else { "no" },
                lim[0],
                lim[1],
                lim[2],
                ratio,
                if ratio <= 0.5 { "yes" } else { "**no**" },
                k / worst
            )
        };
        let mut s = String::new();
        s.push_str("## Reactive-stand loop stability (linearised, eqs. 32–34)\n\n");
        s.push_str(&format!(
            "Leg + reflected rotor inertia {:.4} kg·m² (mean mode + body share {:.4}), bending \
             stiffness {:.1} N·m/rad, weight slope {:.2} N·m/rad; drive K_p {:.1} 1/s, K_v {:.2} \
             N·m·s/rad, K_i {:.2} N·m/rad at the leg; control period {:.1} ms, {} firmware \
             sub-steps; torque filter {:.0} ms.\n\n",
            p.inertia_kg_m2,
            p.body_share_kg_m2,
            p.bending_nm_per_rad,
            p.weight_slope_nm_per_rad,
            p.kp_per_s,
            p.kv_nm_s_per_rad,
            p.ki_nm_per_rad,
            p.period_s * 1e3,
            p.substeps,
            p.filter_tau_s * 1e3,
        ));
        s.push_str(
            "| gain | rate fed forward | configured | limit, 1 cycle delay | 2 cycles | 3 cycles | configured / limit (2) | ≤ ½ | worst corner of the robust box (3 cycles) | configured / worst |\n|---|---|---|---|---|---|---|---|---|---|\n",
        );
        s.push_str(&row(
            "κ_m (mean)",
            self.k_mean,
            self.k_mean_limit,
            self.k_mean_ratio,
            self.k_mean_worst,
            p.velocity_feedforward[0],
        ));
        s.push_str(&row(
            "κ_d (difference)",
            self.k_diff,
            self.k_diff_limit,
            self.k_diff_ratio,
            self.k_diff_worst,
            p.velocity_feedforward[1],
        ));
        s
    }
}

/// Feedback delay at which the randomised-plant corners are judged, control cycles: the bench's
/// injected 0–2 cycles on top of the loop's own.
pub const WORST_DELAY_CYCLES: usize = 3;

/// The corners of the randomised-plant box of `hexd bench robust` that matter to the loop:
/// leg stiffness, rotor inertia and drive gains each ×0.5 or ×2.
pub fn plant_corners(base: &LoopPlant) -> Vec<LoopPlant> {
    let mut out = Vec::with_capacity(8);
    for &ks in &[0.5, 2.0] {
        for &ji in &[0.5, 2.0] {
            for &dg in &[0.5, 2.0] {
                let mut p = base.clone();
                p.bending_nm_per_rad *= ks;
                p.inertia_kg_m2 = base.inertia_kg_m2 * ji;
                p.kp_per_s *= dg;
                p.kv_nm_s_per_rad *= dg;
                p.ki_nm_per_rad *= dg;
                out.push(p);
            }
        }
    }
    out
}

/// Analyse `cfg`'s reactive-stand gains on its plant.
pub fn stability_report(cfg: &Config) -> StabilityReport {
    let plant = LoopPlant::from_config(cfg);
    let corners = plant_corners(&plant);
    let worst = |mode: Mode| {
        corners
            .iter()
            .map(|p| p.gain_limit(mode, WORST_DELAY_CYCLES))
            .fold(f64::INFINITY, f64::min)
    };
    let k_mean_worst = worst(Mode::Mean);
    let k_diff_worst = worst(Mode::Difference);
    let k_mean_limit = [1, 2, 3].map(|d| plant.gain_limit(Mode::Mean, d));
    let k_diff_limit = [1, 2, 3].map(|d| plant.gain_limit(Mode::Difference, d));
    let rs = &cfg.reactive_stand;
    StabilityReport {
        k_mean_worst,
        k_diff_worst,
        k_mean_ratio: rs.k_mean / k_mean_limit[1],
        k_diff_ratio: rs.k_diff / k_diff_limit[1],
        k_mean: rs.k_mean,
        k_diff: rs.k_diff,
        plant,
        k_mean_limit,
        k_diff_limit,
    }
}

/// The sensitivity of the stance-extension loop, |∂(h̄_k − h_k)/∂e|, per cycle of extension,
/// from the static load split of the alternating tripod (derived in
/// `behavior::reactive_walk`): a lone leg carries half the weight alone on its side and a
/// sixth once both side-mates of the other tripod are down, so each cycle of overlap takes
/// 8/36 of its single-support loss rate off it; with single support 0.45 of the stride and the
/// lone leg at 1.5× the mean loss that is 2.9, plus 0.4 for the side-mates it loads. A cycle of
/// shortening removes at most the lone leg's own stance loss over it, (1 + h)/d ≈ 2.7. Rounded up.
pub const DUTY_SENSITIVITY_PER_CYCLE: f64 = 4.0;

/// The largest stable gain K of the loop K·e^{−sT}/(s·(1 + sτ)) (an integrator acting through a
/// first-order lag τ and a dead time T): the gain at the frequency where its phase reaches −π,
/// ω·√(1 + (ωτ)²) with atan(ωτ) + ωT = π/2. Infinite with neither lag nor delay.
pub fn integrator_lag_delay_limit(lag_s: f64, delay_s: f64) -> f64 {
    let lag_s = lag_s.max(0.0);
    let delay_s = delay_s.max(0.0);
    if lag_s == 0.0 && delay_s == 0.0 {
        return f64::INFINITY;
    }
    let phase = |w: f64| (w * lag_s).atan() + w * delay_s - std::f64::consts::FRAC_PI_2;
    // The phase rises monotonically from −π/2 at ω = 0; bracket its zero and bisect.
    let (mut lo, mut hi) = (0.0, 1.0);
    while phase(hi) < 0.0 {
        lo = hi;
        hi *= 2.0;
        if hi > 1e9 {
            return f64::INFINITY;
        }
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if phase(mid) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let w = 0.5 * (lo + hi);
    w * (1.0 + (w * lag_s).powi(2)).sqrt()
}

/// One gain's margin in the walk report.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct GainMargin {
    pub name: String,
    pub configured: f64,
    /// The limit at 1, 2 and 3 cycles of delay (the extension loop: one value, its dead time
    /// being half a stride).
    pub limit: [f64; 3],
    /// Configured / the nominal limit (2 cycles; the extension: full speed).
    pub ratio: f64,
    /// The lowest limit over the robust box (3 cycles; the extension: twice the sensitivity).
    pub worst: f64,
}

/// The reactive walk's gains against their stability limits (`hexd bench analysis`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct WalkStabilityReport {
    pub plant: LoopPlant,
    /// The torque scale of the heat excess linearisation, N·m: δh_k ≈ (5/3)·δ|τ_k|/τ_ref.
    pub heat_torque_scale_nm: f64,
    pub gains: Vec<GainMargin>,
}

/// Analyse `cfg`'s reactive-walk gains.
///
/// * κ_d (`k_phase`): [`Mode::WalkPhase`] on the walk's stance servo, torque filter
///   `filter_tau_s`.
/// * κ_h (`k_heat`): the same loop through the heat filter (`heat_tau_s`): h_k = q_k/q̄ − 1 with
///   q = τ², so δh_k = 2·τ_k·δτ_k·(1 − 1/6)/q̄ ≈ (5/3)·δ|τ_k|/τ_ref, τ_ref = m·g·L/12 (the
///   weight share per leg times the leg, halved for the stride's flight, where the leg carries
///   nothing); the limit on κ_h is the loop's limit times τ_ref·3/5.
/// * κ_s (`k_duty`, per stride): [`integrator_lag_delay_limit`] in strides, with the heat
///   filter as lag (`heat_tau_s` over the full-speed stride, where it is longest) and half a
///   stride as dead time, divided by [`DUTY_SENSITIVITY_PER_CYCLE`] (the box: twice that).
pub fn walk_stability_report(cfg: &Config) -> WalkStabilityReport {
    let rw = &cfg.reactive_walk;
    let plant = LoopPlant::walk_from_config(cfg);
    let limits = |p: &LoopPlant| [1, 2, 3].map(|d| p.gain_limit(Mode::WalkPhase, d));
    let worst = |p: &LoopPlant| {
        plant_corners(p)
            .iter()
            .map(|c| c.gain_limit(Mode::WalkPhase, WORST_DELAY_CYCLES))
            .fold(f64::INFINITY, f64::min)
    };
    let phase_lim = limits(&plant);
    let mut heat_plant = plant.clone();
    heat_plant.filter_tau_s = rw.heat_tau_s;
    let tau_ref = cfg.robot.mass_kg * cfg.robot.gravity_m_s2 * cfg.robot.leg_length_m / 12.0;
    let heat_scale = tau_ref * 3.0 / 5.0;
    let heat_lim = limits(&heat_plant).map(|l| l * heat_scale);
    // Per stride: the heat filter's lag in strides is longest at full speed.
    let lag_strides = rw.heat_tau_s / cfg.walk.period_s;
    let duty_nominal = integrator_lag_delay_limit(lag_strides, 0.5) / DUTY_SENSITIVITY_PER_CYCLE;
    let duty_worst =
        integrator_lag_delay_limit(lag_strides, 0.5) / (2.0 * DUTY_SENSITIVITY_PER_CYCLE);
    let gains = vec![
        GainMargin {
            name: "κ_d (k_phase)".into(),
            configured: rw.k_phase,
            limit: phase_lim,
            ratio: rw.k_phase / phase_lim[1],
            worst: worst(&plant),
        },
        GainMargin {
            name: "κ_h (k_heat)".into(),
            configured: rw.k_heat,
            limit: heat_lim,
            ratio: rw.k_heat / heat_lim[1],
            worst: worst(&heat_plant) * heat_scale,
        },
        GainMargin {
            name: "κ_s (k_duty)".into(),
            configured: rw.k_duty,
            limit: [duty_nominal; 3],
            ratio: rw.k_duty / duty_nominal,
            worst: duty_worst,
        },
    ];
    WalkStabilityReport {
        plant,
        heat_torque_scale_nm: tau_ref,
        gains,
    }
}

impl WalkStabilityReport {
    /// The report as a markdown section (`hexd bench analysis`).
    pub fn to_markdown(&self) -> String {
        let p = &self.plant;
        let mut s = String::from("## Reactive-walk loop stability (linearised)\n\n");
        s.push_str(&format!(
            "Stance servo K_p {:.1} 1/s, K_v {:.2} N·m·s/rad, K_i {:.2} N·m/rad at the leg; \
             bending stiffness {:.1} N·m/rad; torque filter {:.0} ms; heat torque scale {:.2} \
             N·m. κ_d and κ_h: spectral radius of one control period (1–3 cycles of delay; worst \
             corner of the robust box at 3). κ_s (per stride): integrator through the heat filter \
             and half a stride of dead time at full speed, sensitivity \
             {DUTY_SENSITIVITY_PER_CYCLE} per cycle (worst: twice the sensitivity).\n\n",
            p.kp_per_s,
            p.kv_nm_s_per_rad,
            p.ki_nm_per_rad,
            p.bending_nm_per_rad,
            p.filter_tau_s * 1e3,
            self.heat_torque_scale_nm,
        ));
        s.push_str(
            "| gain | configured | limit, 1 cycle delay | 2 cycles | 3 cycles | configured / limit | ≤ ½ | worst corner | configured / worst |\n|---|---|---|---|---|---|---|---|---|\n",
        );
        for g in &self.gains {
            s.push_str(&format!(
                "| {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.2} | {} | {:.3} | {:.2} |\n",
                g.name,
                g.configured,
                g.limit[0],
                g.limit[1],
                g.limit[2],
                g.ratio,
                if g.ratio <= 0.5 { "yes" } else { "**no**" },
                g.worst,
                g.configured / g.worst
            ));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reflected_inertia_and_gains() {
        let p = LoopPlant::from_config(&Config::default());
        // J_rotor·N² = 1.81e-5 · 784 ≈ 0.0142, plus the leg.
        assert!((p.inertia_kg_m2 - (1.81e-5 * 784.0 + 5e-4)).abs() < 1e-6);
        // κ_b·L² = 4000 · 0.17²
        assert!((p.bending_nm_per_rad - 115.6).abs() < 1e-9);
        assert!(p.substeps >= 1);
    }

    #[test]
    fn a_stiff_first_order_loop_has_the_textbook_limit() {
        // No dynamics to speak of (a servo far faster than the law), no filter, one cycle of
        // delay: θ*_n = θ*_{n−1} − T·κ·g·s·θ*_{n−2}, i.e. z² − z + a = 0 with a = T·κ·g·s,
        // is stable for a < 1.
        let mut p = LoopPlant::from_config(&Config::default());
        p.filter_tau_s = 0.0;
        p.kp_per_s = 2000.0;
        p.kv_nm_s_per_rad = 2.0;
        // A small integrator: with none its state is a pure, undamped constant (eigenvalue 1).
        p.ki_nm_per_rad = 1.0;
        p.inertia_kg_m2 = 1e-4;
        p.substeps = 200;
        let s = p.bending_nm_per_rad;
        let g = 6.0 / 5.0;
        let expected = 1.0 / (p.period_s * g * s);
        let limit = p.gain_limit(Mode::Difference, 1);
        assert!(
            (limit - expected).abs() < 0.1 * expected,
            "{limit} vs {expected}"
        );
    }

    #[test]
    fn more_delay_and_a_slower_filter_lower_the_limit() {
        // Through the position target alone (no feed-forward: with it, the filtered torque also
        // reaches the drive's velocity loop directly, and in the difference mode that path
        // damps, so a slower filter there does not simply cost margin).
        let mut p = LoopPlant::from_config(&Config::default());
        p.velocity_feedforward = [false, false];
        let l1 = p.gain_limit(Mode::Difference, 1);
        let l2 = p.gain_limit(Mode::Difference, 2);
        assert!(l2 < l1, "{l1} {l2}");
        let mut slow = p.clone();
        slow.filter_tau_s *= 4.0;
        assert!(slow.gain_limit(Mode::Difference, 2) < l2);
        // The mean mode has a finite limit too (the servo's error torque K_v·K_p·(θ* − θ) is fed
        // back positively by the +κ_m law until the leg catches up).
        let lm = p.gain_limit(Mode::Mean, 2);
        assert!(lm.is_finite() && lm > 0.0, "{lm}");
    }

    #[test]
    fn feeding_the_rate_forward_hurts_the_mean_mode_and_helps_the_difference_mode() {
        // The mean law is +κ_m: K_v·ω_ff puts +K_v·κ_m·τ̄ into the motor torque before the leg
        // moves (positive feedback); the difference law is −κ_d, so there it damps.
        let sent = LoopPlant::from_config(&Config::default());
        assert_eq!(
            sent.velocity_feedforward,
            [false, true],
            "as the reactive stand sends it"
        );
        let mut all = sent.clone();
        all.velocity_feedforward = [true, true];
        let mut none = sent.clone();
        none.velocity_feedforward = [false, false];
        let mean_fed = all.gain_limit(Mode::Mean, 2);
        let mean_not = sent.gain_limit(Mode::Mean, 2);
        assert!(mean_fed < 0.8 * mean_not, "{mean_fed} vs {mean_not}");
        let diff_fed = sent.gain_limit(Mode::Difference, 2);
        let diff_not = none.gain_limit(Mode::Difference, 2);
        assert!(diff_fed > 1.5 * diff_not, "{diff_fed} vs {diff_not}");
        // With the mean rate fed forward the default κ_m would break the half-limit rule.
        assert!(Config::default().reactive_stand.k_mean > 0.5 * mean_fed);
    }

    #[test]
    fn the_default_gains_keep_half_the_limit() {
        let r = stability_report(&Config::default());
        assert!(r.k_diff_ratio <= 0.5, "{r:?}");
        assert!(r.k_mean_ratio <= 0.5, "{r:?}");
        // … and stay stable on every corner of the randomised-plant box.
        assert!(
            r.k_diff < r.k_diff_worst && r.k_mean < r.k_mean_worst,
            "{r:?}"
        );
    }

    #[test]
    fn the_integrator_lag_delay_limit_has_its_textbook_ends() {
        // A pure delay: ω = π/(2T), K = π/(2T).
        let k = integrator_lag_delay_limit(0.0, 0.5);
        assert!((k - std::f64::consts::PI).abs() < 1e-6, "{k}");
        // No lag and no delay: unconditionally stable.
        assert!(integrator_lag_delay_limit(0.0, 0.0).is_infinite());
        // More lag or more delay lowers the limit.
        let base = integrator_lag_delay_limit(1.0, 0.35);
        assert!(integrator_lag_delay_limit(2.0, 0.35) < base);
        assert!(integrator_lag_delay_limit(1.0, 0.7) < base);
        // At the limit the loop's phase is −π and its gain 1.
        let (tau, t): (f64, f64) = (1.0, 0.35);
        let w = {
            let mut lo: f64 = 0.0;
            let mut hi: f64 = 100.0;
            for _ in 0..200 {
                let m = 0.5 * (lo + hi);
                if (m * tau).atan() + m * t < std::f64::consts::FRAC_PI_2 {
                    lo = m;
                } else {
                    hi = m;
                }
            }
            lo
        };
        let gain = base / (w * (1.0 + (w * tau).powi(2)).sqrt());
        assert!((gain - 1.0).abs() < 1e-6, "{gain}");
    }

    #[test]
    fn the_walk_plant_without_an_integrator_has_a_finite_phase_limit() {
        let cfg = Config::default();
        assert_eq!(cfg.walk.vel_integrator_gain, 0.0);
        let p = LoopPlant::walk_from_config(&cfg);
        let l = p.gain_limit(Mode::WalkPhase, 2);
        assert!(l.is_finite() && l > 0.0, "{l}");
        // A slower filter (the heat term's) leaves a different, still finite limit.
        let mut slow = p.clone();
        slow.filter_tau_s = 1.0;
        assert!(slow.gain_limit(Mode::WalkPhase, 2).is_finite());
    }

    #[test]
    fn the_default_walk_gains_keep_half_the_limit() {
        let r = walk_stability_report(&Config::default());
        assert_eq!(r.gains.len(), 3);
        for g in &r.gains {
            assert!(g.ratio <= 0.5, "{g:?}");
            assert!(g.configured < g.worst, "{g:?}");
        }
    }
}
