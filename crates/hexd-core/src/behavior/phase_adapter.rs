//! The reactive walk's adaptation (the laws, their derivation and their signs are explained in
//! [`super::reactive_walk`]): eq. 35's phase offsets, and for the `share` law the heat term and
//! the per-leg stance extension. Its own module so that the walk and the reactive walk both use
//! it without importing each other.

use super::Observation;
use super::filter::LowPass6;
use crate::config::{LEG_COUNT, ReactiveWalkConfig, ReactiveWalkLaw};
use crate::model::{TRIPODS, is_left};

/// The reactive walk's adaptation, used by [`super::walk::Walk`] when it is the reactive walk.
#[derive(Debug, Clone)]
pub struct PhaseAdapter {
    cfg: ReactiveWalkConfig,
    filter: LowPass6,
    offsets_rad: [f64; LEG_COUNT],
    /// `share`: the low-pass of τ_k², N²·m² (the copper-loss estimate; I ∝ τ).
    heat: LowPass6,
    /// `share`: each leg's stance extension, cycles (negative: shortened; 0 under `paper`).
    extension: [f64; LEG_COUNT],
}

/// Leg k's tripod (0 or 1).
fn tripod_of(leg: usize) -> usize {
    usize::from(!TRIPODS[0].contains(&leg))
}

/// The heat excess h_k of each leg: its copper-loss estimate q_k over the legs' mean, minus one,
/// plus its winding's temperature over the mean winding in units of `temp_scale_k`. Zero mean
/// over the legs with a finite temperature; 0 for every leg while the legs carry no load (q̄ ≈ 0).
pub fn heat_excess(
    q: &[f64; LEG_COUNT],
    winding_temp_c: &[f64; LEG_COUNT],
    temp_scale_k: f64,
) -> [f64; LEG_COUNT] {
    let q_mean = q.iter().sum::<f64>() / LEG_COUNT as f64;
    let finite: Vec<f64> = winding_temp_c
        .iter()
        .copied()
        .filter(|t| t.is_finite())
        .collect();
    let t_mean = if finite.is_empty() {
        0.0
    } else {
        finite.iter().sum::<f64>() / finite.len() as f64
    };
    std::array::from_fn(|k| {
        let copper = if q_mean > 1e-9 && q[k].is_finite() {
            q[k] / q_mean - 1.0
        } else {
            0.0
        };
        let t = winding_temp_c[k];
        let thermal = if t.is_finite() && temp_scale_k > 0.0 {
            (t - t_mean) / temp_scale_k
        } else {
            0.0
        };
        copper + thermal
    })
}

impl PhaseAdapter {
    pub fn new(cfg: &ReactiveWalkConfig, offsets_rad: [f64; LEG_COUNT]) -> PhaseAdapter {
        let m = cfg.max_offset_rad;
        PhaseAdapter {
            cfg: cfg.clone(),
            filter: LowPass6::new(cfg.filter_tau_s),
            offsets_rad: offsets_rad.map(|o| if o.is_finite() { o.clamp(-m, m) } else { 0.0 }),
            heat: LowPass6::new(cfg.heat_tau_s),
            extension: Self::prior_extension(cfg),
        }
    }

    /// Leg k is alone on its side of its tripod (the middle legs of the alternating tripod).
    pub fn is_lone(leg: usize) -> bool {
        TRIPODS[tripod_of(leg)]
            .iter()
            .filter(|j| is_left(**j) == is_left(leg))
            .count()
            == 1
    }

    /// The extensions the `share` law starts from (`extension_prior`): the static load
    /// split's equilibrium, scaled. A lone leg carries its side's half of the weight alone, so
    /// it is the hottest on its side: it starts shortened, and the other tripod's legs on its
    /// side start extended into its stance.
    pub fn prior_extension(cfg: &ReactiveWalkConfig) -> [f64; LEG_COUNT] {
        if cfg.law != ReactiveWalkLaw::Share {
            return [0.0; LEG_COUNT];
        }
        let f = cfg.extension_prior.clamp(0.0, 1.0);
        std::array::from_fn(|k| {
            let beside_a_lone_leg = (0..LEG_COUNT).any(|i| {
                Self::is_lone(i) && tripod_of(i) != tripod_of(k) && is_left(i) == is_left(k)
            });
            if Self::is_lone(k) {
                -f * cfg.max_duty_shortening
            } else if beside_a_lone_leg {
                f * cfg.max_duty_extension
            } else {
                0.0
            }
        })
    }

    pub fn offsets(&self) -> [f64; LEG_COUNT] {
        self.offsets_rad
    }

    /// Each leg's stance extension, cycles (zeros under the `paper` law).
    pub fn extensions(&self) -> [f64; LEG_COUNT] {
        match self.cfg.law {
            ReactiveWalkLaw::Paper => [0.0; LEG_COUNT],
            ReactiveWalkLaw::Share => self.extension,
        }
    }

    pub fn set_config(&mut self, cfg: &ReactiveWalkConfig) {
        self.cfg = cfg.clone();
        self.filter.set_tau(cfg.filter_tau_s);
        self.heat.set_tau(cfg.heat_tau_s);
        let m = cfg.max_offset_rad;
        for o in &mut self.offsets_rad {
            *o = o.clamp(-m, m);
        }
        let (lo, hi) = (-cfg.max_duty_shortening, cfg.max_duty_extension);
        for e in &mut self.extension {
            *e = e.clamp(lo, hi);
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

    /// The `share` law (on top of [`Self::law`]): the heat term of each stance leg's offset rate,
    /// rad/s, and every leg's stance-extension rate, cycles of extension per stride, from the
    /// heat excesses `h`.
    ///
    /// Offset: +κ_h·h_k for a leg in contact (a hotter leg relaxes forward, as eq. 35 relaxes a
    /// leg pushing more than its share). Extension: κ_s·min(h̄_k − h_k, −h_k), with h̄_k the
    /// mean heat excess of the *other* tripod's legs on k's side: a leg cooler than the legs it
    /// would share a side with, and than the mean leg, lengthens its stance into theirs.
    pub fn share_law(
        cfg: &ReactiveWalkConfig,
        h: &[f64; LEG_COUNT],
        contact: &[bool; LEG_COUNT],
    ) -> ([f64; LEG_COUNT], [f64; LEG_COUNT]) {
        let offset = std::array::from_fn(|k| if contact[k] { cfg.k_heat * h[k] } else { 0.0 });
        let extension = std::array::from_fn(|k| {
            let mates: Vec<f64> = (0..LEG_COUNT)
                .filter(|i| is_left(*i) == is_left(k) && tripod_of(*i) != tripod_of(k))
                .map(|i| h[i])
                .collect();
            if mates.is_empty() {
                return 0.0;
            }
            let other = mates.iter().sum::<f64>() / mates.len() as f64;
            // Only a leg with heat to spare takes load: it extends while it is cooler than the
            // legs it would relieve *and* than the mean leg, and gives the extension back as
            // soon as it is warmer than either.
            cfg.k_duty * (other - h[k]).min(-h[k])
        });
        (offset, extension)
    }

    /// One cycle: filter the torques, decide contact, integrate the offsets (and, for `share`,
    /// the heat estimate and the stance extensions); returns the offsets' rates (after the
    /// bound), rad/s.
    ///
    /// `stride_rate_hz` is the clock's rate, cycles/s: the extensions move per stride (an
    /// extension acts once a stride, so its loop's dead time is half a stride at any speed).
    pub fn update(
        &mut self,
        obs: &Observation,
        stance: &[bool; LEG_COUNT],
        stride_rate_hz: f64,
        dt_s: f64,
    ) -> [f64; LEG_COUNT] {
        let tau = self.filter.update(&obs.torque_nm, dt_s);
        let contact: [bool; LEG_COUNT] = std::array::from_fn(|k| {
            stance[k] && obs.online[k] && tau[k].abs() > self.cfg.contact_torque_nm
        });
        let mut rate = Self::law(&self.cfg, &tau, &contact);
        if self.cfg.law == ReactiveWalkLaw::Share {
            let sq = obs
                .torque_nm
                .map(|t| if t.is_finite() { t * t } else { 0.0 });
            let q = self.heat.update(&sq, dt_s);
            let h = heat_excess(&q, &obs.winding_temp_c, self.cfg.heat_temp_scale_k);
            let (heat_rate, ext_rate) = Self::share_law(&self.cfg, &h, &contact);
            let (lo, hi) = (-self.cfg.max_duty_shortening, self.cfg.max_duty_extension);
            for k in 0..LEG_COUNT {
                rate[k] += heat_rate[k];
                let strides = stride_rate_hz.abs() * dt_s;
                self.extension[k] = (self.extension[k] + ext_rate[k] * strides).clamp(lo, hi);
            }
        }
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
