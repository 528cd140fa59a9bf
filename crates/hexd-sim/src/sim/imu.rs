//! The simulator's IMU (`imu.source = "sim"`): the plant's true attitude as a board on the body
//! would report it, with white noise and a bias on roll and pitch and a fixed latency, seeded
//! by `sim.seed` (its own stream: the axes' and the faults' draws do not change).
//!
//! Both plants give the body's roll, pitch and yaw; the rates are the change between two truth
//! samples (the quasi-static plant has no velocities of its own), so the quasi-static and the
//! dynamic plant are served alike.

use std::collections::VecDeque;

use hexd_core::config::Config;
use hexd_core::model::attitude::ImuSample;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The RNG stream of the IMU's noise, mixed into `sim.seed` (apart from the axes' and faults').
const IMU_STREAM: u64 = 0x494d_5531;

/// Truth samples kept for the latency, at most (a 1 s latency at 1 kHz).
const MAX_QUEUE: usize = 2048;

/// Convert the plant's roll/pitch/yaw (z up, pitch > 0 nose down, yaw counter-clockwise) to the
/// aviation attitude every attitude in hexd uses (pitch > 0 nose up, roll > 0 right side down,
/// yaw clockwise).
pub fn aviation_rpy(plant_rpy_rad: [f64; 3]) -> [f64; 3] {
    [plant_rpy_rad[0], -plant_rpy_rad[1], -plant_rpy_rad[2]]
}

/// Wrap an angle difference into −π..π.
fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// The simulated board.
#[derive(Debug, Clone)]
pub struct SimImu {
    noise_rad: f64,
    bias_rad: f64,
    latency_s: f64,
    rng: ChaCha8Rng,
    /// Truth samples (time, aviation roll/pitch/yaw), oldest first.
    queue: VecDeque<(f64, [f64; 3])>,
    /// The last truth sample, for the rates.
    last: Option<(f64, [f64; 3])>,
    /// Rates of the last truth sample, rad/s.
    rates: VecDeque<[f64; 3]>,
}

impl SimImu {
    pub fn new(cfg: &Config) -> SimImu {
        SimImu {
            noise_rad: cfg.imu.noise_rad.max(0.0),
            bias_rad: cfg.imu.bias_rad,
            latency_s: cfg.imu.latency_s.max(0.0),
            rng: ChaCha8Rng::seed_from_u64(cfg.sim.seed ^ IMU_STREAM),
            queue: VecDeque::new(),
            last: None,
            rates: VecDeque::new(),
        }
    }

    /// The plant's true attitude at `t_s` (plant convention, as both plants report it).
    pub fn observe(&mut self, t_s: f64, plant_rpy_rad: [f64; 3]) {
        if !t_s.is_finite() || plant_rpy_rad.iter().any(|a| !a.is_finite()) {
            return;
        }
        let rpy = aviation_rpy(plant_rpy_rad);
        let rate = match self.last {
            Some((t0, r0)) if t_s > t0 => {
                let dt = t_s - t0;
                [
                    wrap(rpy[0] - r0[0]) / dt,
                    wrap(rpy[1] - r0[1]) / dt,
                    wrap(rpy[2] - r0[2]) / dt,
                ]
            }
            Some((t0, _)) if t_s <= t0 => return,
            _ => [0.0; 3],
        };
        self.last = Some((t_s, rpy));
        self.queue.push_back((t_s, rpy));
        self.rates.push_back(rate);
        while self.queue.len() > MAX_QUEUE {
            self.queue.pop_front();
            self.rates.pop_front();
        }
    }

    /// One normal draw (Box–Muller), standard deviation 1.
    fn gauss(&mut self) -> f64 {
        let u1: f64 = self.rng.random::<f64>().max(f64::MIN_POSITIVE);
        let u2: f64 = self.rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// What the board reports at `now_s`: the newest truth at least `imu.latency_s` old, with
    /// noise and bias, and the time it was measured. `None` until one is that old.
    pub fn read(&mut self, now_s: f64) -> Option<(f64, ImuSample)> {
        let due = now_s - self.latency_s;
        let mut pick = None;
        while let Some(&(t, rpy)) = self.queue.front() {
            if t > due + 1e-12 {
                break;
            }
            self.queue.pop_front();
            let rate = self.rates.pop_front().unwrap_or([0.0; 3]);
            pick = Some((t, rpy, rate));
        }
        let (t, rpy, rate) = pick?;
        let n = self.noise_rad;
        let roll = rpy[0] + self.bias_rad + n * self.gauss();
        let pitch = rpy[1] + self.bias_rad + n * self.gauss();
        Some((t, ImuSample::from_euler([roll, pitch, rpy[2]], rate)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truth_with_latency_bias_and_seeded_noise() {
        let mut cfg = Config::default();
        cfg.imu.noise_rad = 0.0;
        cfg.imu.bias_rad = 0.01;
        cfg.imu.latency_s = 0.02;
        let mut imu = SimImu::new(&cfg);
        // The plant pitches nose down at 0.5 rad/s (plant pitch > 0): aviation pitch falls.
        for i in 0..=100 {
            let t = i as f64 * 0.001;
            imu.observe(t, [0.0, 0.5 * t, 0.0]);
        }
        assert!(imu.read(0.015).is_none(), "nothing is 20 ms old yet");
        let (t, s) = imu.read(0.1).expect("a sample 20 ms old");
        assert!((t - 0.08).abs() < 1e-9, "{t}");
        assert!((s.pitch_rad - (-0.5 * 0.08 + 0.01)).abs() < 1e-9, "{s:?}");
        assert!((s.roll_rad - 0.01).abs() < 1e-9);
        assert!((s.pitch_rate_rad_s + 0.5).abs() < 1e-6, "{s:?}");
        // Nothing new until more truth arrives.
        assert!(imu.read(0.1).is_none());

        // Noise: seeded (the same seed, the same draws), of about the configured size.
        cfg.imu.noise_rad = 0.01;
        cfg.imu.latency_s = 0.0;
        let draws = |cfg: &Config| {
            let mut imu = SimImu::new(cfg);
            (0..2000)
                .map(|i| {
                    imu.observe(i as f64 * 0.001, [0.0; 3]);
                    imu.read(i as f64 * 0.001).unwrap().1.roll_rad - 0.01
                })
                .collect::<Vec<_>>()
        };
        let a = draws(&cfg);
        assert_eq!(a, draws(&cfg));
        let sd = (a.iter().map(|x| x * x).sum::<f64>() / a.len() as f64).sqrt();
        assert!((0.008..0.012).contains(&sd), "{sd}");
        cfg.sim.seed = 2;
        assert_ne!(a, draws(&cfg));
    }

    #[test]
    fn latency_holds_samples_back_until_due() {
        let mut cfg = Config::default();
        cfg.imu.latency_s = 0.05;
        let mut imu = SimImu::new(&cfg);
        imu.observe(0.0, [0.1, 0.0, 0.0]);
        assert!(imu.read(0.04).is_none());
        assert!(imu.read(0.05).is_some());
        // Not a number: ignored.
        imu.observe(0.06, [f64::NAN, 0.0, 0.0]);
        assert!(imu.read(1.0).is_none());
    }
}
