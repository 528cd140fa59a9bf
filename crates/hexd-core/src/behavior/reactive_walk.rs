//! Reactive walk (paper §IV-B, eq. 35): the Buehler-clock walk with each leg's offset φ_0,k
//! adapted during stance so the legs share the load:
//!
//! ```text
//! φ̇_0,k = −κ_d · (τ_k − Σ_j τ_j / (2 n_s))      while leg k is in stance and in contact
//! |φ_0,k| ≤ reactive_walk.max_offset_rad
//! ```
//!
//! n_s is the number of legs in contact on leg k's side; the sum runs over the legs in contact
//! (a leg counts as in contact when its clock is in stance and its filtered |τ| exceeds
//! `contact_torque_nm`). The paper sums "over all legs"; the torque of a recirculating leg is the
//! torque that swings it through the air, not a share of the load, so it is left out here. The
//! equilibrium of the law is each side carrying half the total torque, split evenly within the
//! side — "balance the torques within and between the sides".
//!
//! # Sign, from the physics
//! τ is the motor torque on the leg in the +θ direction. In stance the clock moves the target
//! backward (θ decreasing) and the servo drags the leg after it: a leg pushing harder than its
//! share has τ_k below the share (more negative), its target running ahead (more negative) of where
//! the leg really is. −κ_d·(τ_k − share) > 0 then moves that leg's offset forward (+θ), toward the
//! leg — it relaxes, exactly like the difference term of the reactive stand (eq. 33). A leg doing
//! less than its share is advanced (offset backward) so it takes more. A flipped sign would make
//! the overloaded leg push harder still, and the offsets would run to their bounds.
//!
//! # Tuning (simulator, `hexd bench walk`)
//! See the `ReactiveWalkConfig` defaults in `crate::config`.

use super::Observation;
use super::phase_adapter::PhaseAdapter;
use super::walk::{Walk, WalkResume};
use crate::config::Config;

/// Build the reactive walk (a [`Walk`] whose offsets adapt), optionally resuming a paused one.
pub fn reactive_walk(cfg: &Config, start: &Observation, resume: Option<&WalkResume>) -> Walk {
    let offsets = resume.map(|r| r.phase_offsets_rad).unwrap_or_default();
    Walk::build(
        cfg,
        start,
        resume,
        Some(PhaseAdapter::new(&cfg.reactive_walk, offsets)),
    )
}

/// Reactive walk is a [`Walk`]; this alias names it.
pub type ReactiveWalk = Walk;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::behavior::stand::tests::obs_at;
    use crate::behavior::{BehaviorKind, make};
    use crate::config::ReactiveWalkConfig;

    fn rw() -> ReactiveWalkConfig {
        ReactiveWalkConfig {
            k_phase: 1.0,
            max_offset_rad: 0.3,
            contact_torque_nm: 0.2,
            filter_tau_s: 0.05,
        }
    }

    #[test]
    fn the_overloaded_leg_relaxes_forward() {
        // Tripod {0,2,4} in stance: left side legs 0 and 2 (n_s = 2), right side leg 4 (n_s = 1).
        let contact = [true, false, true, false, true, false];
        let tau = [-1.0, 0.7, -0.3, 0.9, -0.6, 0.4];
        let r = PhaseAdapter::law(&rw(), &tau, &contact);
        let sum = -1.9;
        assert!((r[0] - -(-1.0 - sum / 4.0)).abs() < 1e-12);
        assert!(
            r[0] > 0.0,
            "leg 0 pushes more than its share: its offset moves forward"
        );
        assert!(r[2] < 0.0 && r[4] < 0.0, "{r:?}");
        assert!((r[4] - -(-0.6 - sum / 2.0)).abs() < 1e-12);
        // Flight legs do not adapt and are not in the sum.
        assert_eq!((r[1], r[3], r[5]), (0.0, 0.0, 0.0));
        // Equilibrium: each side carries half, split evenly within the side.
        let tau = [-0.25, 0.0, -0.25, 0.0, -0.5, 0.0];
        let r = PhaseAdapter::law(&rw(), &tau, &contact);
        assert!(r.iter().all(|x| x.abs() < 1e-12), "{r:?}");
    }

    #[test]
    fn offsets_are_bounded_and_only_move_in_stance_contact() {
        let mut a = PhaseAdapter::new(&rw(), [0.0; 6]);
        let mut obs = obs_at([0.0; 6]);
        obs.torque_nm = [-2.0, -0.1, -0.3, -0.1, -0.6, -0.1];
        let stance = [true, false, true, false, true, false];
        for _ in 0..2000 {
            a.update(&obs, &stance, 0.005);
        }
        let o = a.offsets();
        assert!((o[0] - 0.3).abs() < 1e-12, "{o:?}");
        for x in o {
            assert!(x.abs() <= 0.3 + 1e-12);
        }
        assert_eq!((o[1], o[3], o[5]), (0.0, 0.0, 0.0));
        // Light legs (below the contact threshold) do not adapt even in stance.
        let mut a = PhaseAdapter::new(&rw(), [0.0; 6]);
        obs.torque_nm = [-0.1; 6];
        for _ in 0..200 {
            a.update(&obs, &[true; 6], 0.005);
        }
        assert_eq!(a.offsets(), [0.0; 6]);
        // A resumed offset outside a tightened bound is clamped.
        let a = PhaseAdapter::new(&rw(), [0.9, -0.9, 0.0, 0.0, 0.0, f64::NAN]);
        assert_eq!(a.offsets(), [0.3, -0.3, 0.0, 0.0, 0.0, 0.0]);
    }

    #[test]
    fn reactive_walk_adapts_while_walking_and_resumes_its_offsets() {
        let mut cfg = Config::default();
        cfg.reactive_walk.k_phase = 0.5;
        cfg.reactive_walk.max_offset_rad = 0.3;
        let mut obs = obs_at([0.0; 6]);
        let mut w = make(BehaviorKind::ReactiveWalk, &cfg, &obs, None);
        assert_eq!(w.kind(), BehaviorKind::ReactiveWalk);
        for _ in 0..300 {
            w.step(&obs, 0.005);
        }
        w.set_walk_command(1.0, 0.0);
        // Leg 0 carries much more than the others whenever it is on the ground.
        obs.torque_nm = [-2.0, -0.5, -0.5, -0.5, -0.5, -0.5];
        for _ in 0..2000 {
            w.step(&obs, 0.005);
        }
        let r = w.walk_resume().unwrap_or_else(|| panic!("walk resume"));
        assert_eq!(r.kind, BehaviorKind::ReactiveWalk);
        assert!(r.phase_offsets_rad[0] > 0.05, "{:?}", r.phase_offsets_rad);
        let w2 = reactive_walk(&cfg, &obs, Some(&r));
        assert_eq!(w2.phase_offsets_rad(), r.phase_offsets_rad);
        // The plain walk ignores torques.
        let mut plain = make(BehaviorKind::Walk, &cfg, &obs, None);
        plain.set_walk_command(1.0, 0.0);
        for _ in 0..1000 {
            plain.step(&obs, 0.005);
        }
        let pr = plain.walk_resume().unwrap_or_else(|| panic!("walk resume"));
        assert_eq!(pr.phase_offsets_rad, [0.0; 6]);
    }
}
