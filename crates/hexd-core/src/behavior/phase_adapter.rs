//! The eq. 35 offset adaptation of the reactive walk (the law and its sign are explained in
//! [`super::reactive_walk`]); its own module so that the walk and the reactive walk both use it
//! without importing each other.

use super::Observation;
use super::filter::LowPass6;
use crate::config::{LEG_COUNT, ReactiveWalkConfig};
use crate::model::is_left;

/// The eq. 35 offset adaptation, used by [`super::walk::Walk`] when it is the reactive walk.
#[derive(Debug, Clone)]
pub struct PhaseAdapter {
    cfg: ReactiveWalkConfig,
    filter: LowPass6,
    offsets_rad: [f64; LEG_COUNT],
}

impl PhaseAdapter {
    pub fn new(cfg: &ReactiveWalkConfig, offsets_rad: [f64; LEG_COUNT]) -> PhaseAdapter {
        let m = cfg.max_offset_rad;
        PhaseAdapter {
            cfg: cfg.clone(),
            filter: LowPass6::new(cfg.filter_tau_s),
            offsets_rad: offsets_rad.map(|o| if o.is_finite() { o.clamp(-m, m) } else { 0.0 }),
        }
    }

    pub fn offsets(&self) -> [f64; LEG_COUNT] {
        self.offsets_rad
    }

    pub fn set_config(&mut self, cfg: &ReactiveWalkConfig) {
        self.cfg = cfg.clone();
        self.filter.set_tau(cfg.filter_tau_s);
        let m = cfg.max_offset_rad;
        for o in &mut self.offsets_rad {
            *o = o.clamp(-m, m);
        }
    }

    /// Eq. 35 on filtered torques: the offset rate of each leg (0 for legs not in contact).
    pub fn law(
        cfg: &ReactiveWalkConfig,
        tau_nm: &[f64; LEG_COUNT],
        contact: &[bool; LEG_COUNT],
    ) -> [f64; LEG_COUNT] {
        let sum: f64 = (0..LEG_COUNT)
            .filter(|k| contact[*k])
            .map(|k| tau_nm[k])
            .sum();
        std::array::from_fn(|k| {
            if !contact[k] {
                return 0.0;
            }
            let n_s = (0..LEG_COUNT)
                .filter(|j| contact[*j] && is_left(*j) == is_left(k))
                .count()
                .max(1);
            -cfg.k_phase * (tau_nm[k] - sum / (2.0 * n_s as f64))
        })
    }

    /// One cycle: filter the torques, decide contact, integrate the offsets; returns their rates
    /// (after the bound), rad/s.
    pub fn update(
        &mut self,
        obs: &Observation,
        stance: &[bool; LEG_COUNT],
        dt_s: f64,
    ) -> [f64; LEG_COUNT] {
        let tau = self.filter.update(&obs.torque_nm, dt_s);
        let contact: [bool; LEG_COUNT] = std::array::from_fn(|k| {
            stance[k] && obs.online[k] && tau[k].abs() > self.cfg.contact_torque_nm
        });
        let rate = Self::law(&self.cfg, &tau, &contact);
        let m = self.cfg.max_offset_rad;
        let mut out = [0.0; LEG_COUNT];
        for k in 0..LEG_COUNT {
            let before = self.offsets_rad[k];
            self.offsets_rad[k] = (before + rate[k] * dt_s).clamp(-m, m);
            out[k] = if dt_s > 0.0 {
                (self.offsets_rad[k] - before) / dt_s
            } else {
                0.0
            };
        }
        out
    }
}
