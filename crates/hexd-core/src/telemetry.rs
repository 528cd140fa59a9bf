//! Telemetry, pure: per-leg torque, current, copper loss and energy, winding temperature, and the
//! whole-robot power and energy totals.
//!
//! Copper loss is the paper's static cost `Iq²·R` per motor (no three-phase factor): it is what
//! a standing robot pays to hold still, so it is the number the reactive stand must drive down.
//! Winding temperature comes from the drive's motor thermistor when it reports one; otherwise a
//! two-node (winding → housing → ambient) thermal model integrates the copper loss, so an
//! operator still sees a credible temperature on hardware without thermistors.

use crate::config::{Config, LEG_COUNT};
use crate::model;
use crate::model::filter::LowPass6;
use crate::model::thermal::ThermalModel;

/// What telemetry needs from one drive this cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LegInput {
    /// Measured Iq, A.
    pub iq_a: f64,
    /// Motor (winding) temperature reported by the drive, °C, if it has a thermistor.
    pub motor_temp_c: Option<f64>,
    /// The drive's bus voltage reading, V.
    pub bus_voltage_v: Option<f64>,
    /// The drive's bus current reading, A.
    pub bus_current_a: Option<f64>,
    /// Axis has fresh feedback.
    pub online: bool,
}

/// Where a winding temperature came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TempSource {
    Drive,
    Model,
}

impl TempSource {
    pub fn name(self) -> &'static str {
        match self {
            TempSource::Drive => "drive",
            TempSource::Model => "model",
        }
    }
}

/// One leg's telemetry after an update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegTelemetry {
    /// Low-pass filtered motor torque on the leg, +θ direction, N·m.
    pub torque_nm: f64,
    pub current_a: f64,
    pub copper_loss_w: f64,
    pub copper_energy_j: f64,
    pub winding_temp_c: f64,
    pub temp_source: TempSource,
    /// The thermal model's own estimate (kept running even when the drive reports a reading).
    pub model_winding_temp_c: f64,
    pub online: bool,
}

/// Whole-robot totals after an update.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PowerTotals {
    pub copper_loss_w: f64,
    /// Copper loss averaged over the last 1 s (fewer samples until 1 s has passed).
    pub copper_loss_w_avg: f64,
    pub electrical_w: f64,
    pub bus_voltage_v: f64,
    pub bus_current_a: f64,
    pub energy_j: f64,
    pub copper_energy_j: f64,
    pub charge_c: f64,
}

/// Running telemetry state (energies, thermal models, the 1 s average window).
#[derive(Debug, Clone)]
pub struct Telemetry {
    resistance_ohm: f64,
    kt_nm_per_a: f64,
    gear_ratio: f64,
    directions: [i8; LEG_COUNT],
    filter: LowPass6,
    thermal: [ThermalModel; LEG_COUNT],
    legs: [LegTelemetry; LEG_COUNT],
    totals: PowerTotals,
    /// Ring buffer of per-cycle copper loss × dt over the last second, with its running sum.
    window: Vec<(f64, f64)>,
    window_pos: usize,
    window_len: usize,
    window_energy_j: f64,
    window_time_s: f64,
}

impl Telemetry {
    pub fn new(cfg: &Config) -> Telemetry {
        let mut directions = [1i8; LEG_COUNT];
        for (d, leg) in directions.iter_mut().zip(&cfg.legs) {
            *d = leg.direction;
        }
        let ambient = cfg.motor.ambient_temp_c;
        let window_cap = (cfg.control.rate_hz.max(1.0).ceil() as usize).max(1);
        Telemetry {
            resistance_ohm: cfg.motor.phase_resistance_ohm,
            kt_nm_per_a: cfg.motor.torque_constant_nm_per_a,
            gear_ratio: cfg.motor.gear_ratio,
            directions,
            filter: LowPass6::new(cfg.reactive_stand.filter_tau_s),
            thermal: std::array::from_fn(|_| ThermalModel::new(&cfg.motor)),
            legs: [LegTelemetry {
                torque_nm: 0.0,
                current_a: 0.0,
                copper_loss_w: 0.0,
                copper_energy_j: 0.0,
                winding_temp_c: ambient,
                temp_source: TempSource::Model,
                model_winding_temp_c: ambient,
                online: false,
            }; LEG_COUNT],
            totals: PowerTotals::default(),
            window: vec![(0.0, 0.0); window_cap],
            window_pos: 0,
            window_len: 0,
            window_energy_j: 0.0,
            window_time_s: 0.0,
        }
    }

    /// Take a live parameter change: the torque filter's time constant follows RS_FILT_TAU
    /// (before, retuning it reached the behaviors but never the reported torque).
    pub fn set_config(&mut self, cfg: &Config) {
        self.filter.set_tau(cfg.reactive_stand.filter_tau_s);
    }

    /// Advance one control cycle of length `dt_s`.
    pub fn update(&mut self, inputs: &[LegInput; LEG_COUNT], dt_s: f64) {
        let dt = if dt_s.is_finite() && dt_s > 0.0 {
            dt_s
        } else {
            0.0
        };
        let mut copper_total = 0.0;
        let mut electrical = 0.0;
        let mut v_sum = 0.0;
        let mut v_n = 0usize;
        let mut i_sum = 0.0;
        let mut taus = [0.0; LEG_COUNT];
        for (k, inp) in inputs.iter().enumerate() {
            // An offline axis is unpowered (or at least unknown): count no current for it.
            let iq = if inp.online && inp.iq_a.is_finite() {
                inp.iq_a
            } else {
                0.0
            };
            let loss = iq * iq * self.resistance_ohm;
            let tau = model::iq_to_leg_torque_nm(
                iq,
                self.directions[k],
                self.kt_nm_per_a,
                self.gear_ratio,
            );
            taus[k] = tau;
            let leg = &mut self.legs[k];
            leg.current_a = iq;
            leg.copper_loss_w = loss;
            leg.copper_energy_j += loss * dt;
            leg.online = inp.online;
            self.thermal[k].step(loss, dt);
            leg.model_winding_temp_c = self.thermal[k].winding_c;
            match inp.motor_temp_c.filter(|t| t.is_finite() && inp.online) {
                Some(t) => {
                    leg.winding_temp_c = t;
                    leg.temp_source = TempSource::Drive;
                }
                None => {
                    leg.winding_temp_c = self.thermal[k].winding_c;
                    leg.temp_source = TempSource::Model;
                }
            }
            copper_total += loss;
            if inp.online
                && let (Some(v), Some(i)) = (inp.bus_voltage_v, inp.bus_current_a)
                && v.is_finite()
                && i.is_finite()
            {
                electrical += v * i;
                v_sum += v;
                v_n += 1;
                i_sum += i;
            }
        }
        // The reported torque: the behaviors' low-pass filter at RS_FILT_TAU.
        let filtered = self.filter.update(&taus, dt);
        for (leg, tau) in self.legs.iter_mut().zip(filtered) {
            leg.torque_nm = tau;
        }
        // 1 s moving average of copper loss, time-weighted.
        let cap = self.window.len();
        if self.window_len == cap {
            let (old_e, old_t) = self.window[self.window_pos];
            self.window_energy_j -= old_e;
            self.window_time_s -= old_t;
        } else {
            self.window_len += 1;
        }
        self.window[self.window_pos] = (copper_total * dt, dt);
        self.window_pos = (self.window_pos + 1) % cap;
        self.window_energy_j += copper_total * dt;
        self.window_time_s += dt;

        let t = &mut self.totals;
        t.copper_loss_w = copper_total;
        t.copper_loss_w_avg = if self.window_time_s > 1e-12 {
            (self.window_energy_j / self.window_time_s).max(0.0)
        } else {
            copper_total
        };
        t.electrical_w = electrical;
        t.bus_voltage_v = if v_n > 0 { v_sum / v_n as f64 } else { 0.0 };
        t.bus_current_a = i_sum;
        t.energy_j += electrical * dt;
        t.copper_energy_j += copper_total * dt;
        t.charge_c += i_sum * dt;
    }

    pub fn legs(&self) -> &[LegTelemetry; LEG_COUNT] {
        &self.legs
    }

    pub fn totals(&self) -> &PowerTotals {
        &self.totals
    }

    /// The thermal estimate of each winding (the current guard's budget starts from it).
    pub fn thermal_models(&self) -> &[ThermalModel; LEG_COUNT] {
        &self.thermal
    }

    /// Hottest winding now, °C (what the over-temperature failsafe looks at).
    pub fn max_winding_temp_c(&self) -> f64 {
        self.legs
            .iter()
            .map(|l| l.winding_temp_c)
            .fold(f64::NEG_INFINITY, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn online(iq: f64) -> LegInput {
        LegInput {
            iq_a: iq,
            motor_temp_c: None,
            bus_voltage_v: Some(24.0),
            bus_current_a: Some(0.5),
            online: true,
        }
    }

    #[test]
    fn copper_loss_and_energy_numbers() {
        let cfg = Config::default(); // R = 3.38 Ω, 200 Hz
        let mut t = Telemetry::new(&cfg);
        let mut inputs = [online(0.0); LEG_COUNT];
        inputs[0].iq_a = 2.0; // 4 A² · 3.38 Ω = 13.52 W
        inputs[3].iq_a = -1.0; // 3.38 W
        for _ in 0..200 {
            t.update(&inputs, 0.005);
        }
        let legs = t.legs();
        assert!((legs[0].copper_loss_w - 13.52).abs() < 1e-9);
        assert!((legs[3].copper_loss_w - 3.38).abs() < 1e-9);
        assert!(
            (legs[0].copper_energy_j - 13.52).abs() < 1e-6,
            "1 s at 13.52 W"
        );
        let tot = t.totals();
        assert!((tot.copper_loss_w - 16.9).abs() < 1e-9);
        assert!((tot.copper_loss_w_avg - 16.9).abs() < 1e-9);
        assert!((tot.copper_energy_j - 16.9).abs() < 1e-6);
        // Six drives at 24 V · 0.5 A = 72 W; 72 J in 1 s; 3 C of charge.
        assert!((tot.electrical_w - 72.0).abs() < 1e-9);
        assert!((tot.bus_voltage_v - 24.0).abs() < 1e-9);
        assert!((tot.energy_j - 72.0).abs() < 1e-6);
        assert!((tot.charge_c - 3.0).abs() < 1e-6);
    }

    #[test]
    fn torque_is_filtered_and_signed_by_direction() {
        let cfg = Config::default();
        let mut t = Telemetry::new(&cfg);
        let mut inputs = [online(0.0); LEG_COUNT];
        // The first sample starts the filter (the behaviors' filter: no transient from zero).
        t.update(&inputs, 0.005);
        assert_eq!(t.legs()[0].torque_nm, 0.0);
        inputs[0].iq_a = 1.0;
        inputs[3].iq_a = 1.0; // right side: direction −1
        t.update(&inputs, 0.005);
        let full = 0.0475 * 28.0;
        let first = t.legs()[0].torque_nm;
        assert!(first > 0.0 && first < full, "filtered, {first}");
        for _ in 0..400 {
            t.update(&inputs, 0.005);
        }
        assert!((t.legs()[0].torque_nm - full).abs() < 1e-6);
        assert!((t.legs()[3].torque_nm + full).abs() < 1e-6);
    }

    #[test]
    fn moving_average_forgets_after_one_second() {
        let cfg = Config::default();
        let mut t = Telemetry::new(&cfg);
        let mut inputs = [online(0.0); LEG_COUNT];
        inputs[1].iq_a = 1.0;
        for _ in 0..200 {
            t.update(&inputs, 0.005);
        }
        inputs[1].iq_a = 0.0;
        for _ in 0..100 {
            t.update(&inputs, 0.005);
        }
        // Half of the last second at 3.38 W.
        assert!((t.totals().copper_loss_w_avg - 1.69).abs() < 1e-9);
        assert_eq!(t.totals().copper_loss_w, 0.0);
        for _ in 0..100 {
            t.update(&inputs, 0.005);
        }
        assert!(t.totals().copper_loss_w_avg.abs() < 1e-9);
    }

    #[test]
    fn drive_temperature_preferred_else_model() {
        let cfg = Config::default();
        let mut t = Telemetry::new(&cfg);
        let mut inputs = [online(3.0); LEG_COUNT];
        inputs[2].motor_temp_c = Some(61.5);
        t.update(&inputs, 0.005);
        assert_eq!(t.legs()[2].temp_source, TempSource::Drive);
        assert_eq!(t.legs()[2].winding_temp_c, 61.5);
        assert_eq!(t.legs()[0].temp_source, TempSource::Model);
        assert_eq!(t.max_winding_temp_c(), 61.5);
    }

    /// RS_FILT_TAU reaches the reported torque's filter: a step in current settles faster
    /// after the time constant is cut.
    #[test]
    fn a_retuned_filter_time_constant_reaches_the_reported_torque() {
        let mut cfg = Config::default();
        let response = |cfg: &Config| {
            let mut t = Telemetry::new(&Config::default());
            t.set_config(cfg);
            t.update(&[online(0.0); LEG_COUNT], 0.005);
            t.update(&[online(1.0); LEG_COUNT], 0.005);
            t.legs()[0].torque_nm.abs()
        };
        let slow = response(&cfg);
        cfg.reactive_stand.filter_tau_s = 0.001;
        let fast = response(&cfg);
        assert!(slow > 0.0 && fast > 5.0 * slow, "{slow} {fast}");
    }

    #[test]
    fn offline_axis_counts_no_current_or_bus_power() {
        let cfg = Config::default();
        let mut t = Telemetry::new(&cfg);
        let mut inputs = [online(1.0); LEG_COUNT];
        inputs[4].online = false;
        t.update(&inputs, 0.005);
        assert_eq!(t.legs()[4].copper_loss_w, 0.0);
        assert!((t.totals().electrical_w - 60.0).abs() < 1e-9);
        assert!(!t.legs()[4].online);
    }
}
