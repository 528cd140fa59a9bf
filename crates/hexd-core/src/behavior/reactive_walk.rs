//! Reactive walk: the Buehler-clock walk adapted so the legs share the load. Two laws
//! (`reactive_walk.law`): `paper`, eq. 35 exactly as the paper writes it (§IV-B), and `share`,
//! eq. 35 plus two terms that move load between the tripods and toward the coolest motor.
//!
//! # `paper`: eq. 35
//! Each leg's offset φ_0,k is adapted during stance:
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
//! # Why eq. 35 cannot unload a lone leg
//! In the alternating tripod {LF, LR, RM} / {LM, RF, RR} each middle leg is alone on its side of
//! its tripod. Statically, with the centre of mass between the sides, each side carries half
//! the weight, so the lone leg carries W/2 and its two tripod-mates W/4 each: its torque is about
//! twice theirs and its copper loss (∝ τ²) four times. Eq. 35's target for it is
//! Σ τ/(2 n_s) with n_s = 1, i.e. half the tripod's torque — where it already is. Eq. 35
//! balances the sides against each other and the legs within a side; a phase offset moves *when*
//! a leg is in stance, not which legs share a side, so no offset of a tripod's own legs takes
//! the lone leg's half of the weight off it. Only a leg of the *other* tripod on the same side,
//! on the ground at the same time, can.
//!
//! # `share`: between the tripods and within them
//! Three terms, all functions of the observation (the torques, the winding temperatures and the
//! leg's clock; [`PhaseAdapter::law`], [`PhaseAdapter::share_law`], [`super::phase_adapter::heat_excess`]):
//!
//! ```text
//! q_k   = low-pass(τ_k², heat_tau_s)                          (copper-loss estimate, I ∝ τ)
//! h_k   = q_k / q̄ − 1 + (T_k − T̄) / heat_temp_scale_k           (heat excess, zero mean)
//! φ̇_0,k = eq. 35 + κ_h · h_k             (stance legs in contact; |φ_0,k| ≤ max_offset_rad)
//! de_k/dP = κ_s · min(h̄_k − h_k, −h_k)   (per stride P; every leg;
//!                                          −max_duty_shortening ≤ e_k ≤ max_duty_extension)
//! e_k(0) = extension_prior · (−max_duty_shortening for a lone leg,
//!                             +max_duty_extension for the other tripod's legs on its side)
//! ```
//!
//! h̄_k is the mean heat excess of the other tripod's legs on k's side (for LF and LR: LM; for
//! LM: LF and LR). e_k is leg k's **stance extension**: its duty becomes d + e_k, half of the
//! extension before the nominal stance and half after, and its sweep φ_s·(d + e_k)/d, so the
//! stance speed φ_s/d — and the angle at every point of the nominal stance — is unchanged
//! (`Walk::leg_clock`); the leg lands e_k/2 of a stride earlier, lifts off e_k/2 later and
//! recirculates faster. A front or rear leg cooler than the other tripod's middle leg on its
//! side lengthens its stance into the middle leg's, so for e_k of every stride two or three legs
//! share that side. The middle legs, hotter than their side-mates, keep e = 0. The min(…, −h_k)
//! lets only a leg with heat to spare take load: a leg warmer than the mean gives its extension
//! back even beside a hotter one (measured: without it, a warm rear leg extended toward the
//! middle leg beside it without relieving it, and became the hottest leg on flat ground).
//!
//! **Shortening.** A negative e_k shortens the stance the same way (e_k/2 at each end, the
//! sweep narrowed with it, the stance speed unchanged): the hot lone leg lands later and
//! lifts off earlier. The ends of a stance are its costliest part — the toe is furthest from
//! under the hip, so a vertical load F costs a torque F·L·sin θ — and they are exactly the
//! stride's double support, when the other tripod's legs on that side are on the ground: the
//! shortened lone leg hands those ends to its two side-mates, whose shares cost
//! 2·(W/4)² = W²/8 where the lone leg alone cost (W/2)² = W²/4. The bound,
//! `max_duty_shortening` ≤ 2d − 1 (validated), keeps every side with a leg on the ground:
//! the lone leg lifts off no earlier than its side-mates land.
//!
//! **The prior.** The static split above says which legs are hot before any torque is measured:
//! the lone legs. The heat loop's equilibrium on the nominal plant is therefore the bounds —
//! lone legs shortened, their side-mates extended — and an integrator at κ_s, inside its
//! margin, needs several strides to get there (at 0.25 per stride and h ≈ 0.5, about six). A
//! walk of a few strides would spend most of its heat before the law acts, so the extensions
//! start at `extension_prior` of that equilibrium and the loop moves them from there: on a
//! plant where a front or rear leg is the hot one, the same law gives the extension back (a
//! leg warmer than the mean always shortens or stops extending). The prior is a constant of the
//! law, not a state read from anywhere: the law stays a function of the observation.
//!
//! **Equilibrium.** de_k/dP = 0 inside the bound means h_k = min(h̄_k, 0): a side-mate extends
//! until it is as warm as the leg it relieves or as the mean leg (or the bound stops it). The heat term's equilibrium is h_k = 0
//! for every stance leg, which the bounded offsets can only approach; it acts on the leg's own
//! phase, so it relieves a hot leg within its tripod (where eq. 35 looks at torques, this looks
//! at what the torques have cost, and at the windings: a motor that is already hot is relieved
//! even when the torques are balanced).
//!
//! **What an overlap buys** (the static split above, used for `k_duty`'s margin in
//! `model::stability`): with both side-mates down the side's half of the weight splits three
//! ways, so the lone leg's load falls from W/2 to about W/6 and its loss rate by 8/9 while the
//! overlap lasts. With single support 0.45 of the stride and the lone leg at ~1.5× the mean
//! loss, each cycle of extension lowers h_lone by ≈ 2.9 and raises the side-mates' by ≈ 0.4:
//! |∂(h̄ − h)/∂e| ≈ 3.3 per cycle.
//!
//! **Signs.** Heat term: a forward offset relaxes a stance leg (above), so +κ_h·h_k relieves the
//! hotter; a flipped sign would load it further and run the offsets to their bounds.
//! Extension: a longer stance puts the leg on the ground beside the hotter leg, taking load from
//! it; de/dP ∝ +(h̄ − h) drives the difference to zero (with the sensitivity's sign, −3.3, the loop
//! gain is negative: stable), a flipped sign would extend the hottest legs.
//!
//! **Stability** (`hexd bench analysis`, `model::stability::walk_stability_report`): κ_d and κ_h
//! close the loop offset → stance servo → pinned toe → torque → filter → offset (κ_h through the
//! heat filter, linearised: δh_k ≈ (5/3)·δ|τ_k|/τ_ref); κ_s closes an integrator through the
//! heat filter and half a stride of dead time (a new extension acts at the next overlap; a
//! shortening removes at most the lone leg's stance loss at its ends, (1 + h)/d ≈ 2.7 per
//! cycle, inside the same sensitivity bound); per
//! stride, so the dead time is half a stride at any speed and the heat filter's lag, counted in
//! strides, is longest at full speed, which sets the limit. The
//! defaults sit at most at half of each nominal limit and below every corner of the robust box.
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
    use crate::behavior::Behavior;
    use crate::behavior::phase_adapter::heat_excess;
    use crate::behavior::stand::tests::obs_at;
    use crate::behavior::{BehaviorKind, make};
    use crate::config::{ReactiveWalkConfig, ReactiveWalkLaw};

    fn rw() -> ReactiveWalkConfig {
        ReactiveWalkConfig {
            k_phase: 1.0,
            max_offset_rad: 0.3,
            contact_torque_nm: 0.2,
            filter_tau_s: 0.05,
            law: ReactiveWalkLaw::Paper,
            ..ReactiveWalkConfig::default()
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
            a.update(&obs, &stance, 1.0, 0.005);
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
            a.update(&obs, &[true; 6], 1.0, 0.005);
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

    fn share() -> ReactiveWalkConfig {
        ReactiveWalkConfig {
            law: ReactiveWalkLaw::Share,
            k_heat: 0.2,
            k_duty: 0.5,
            max_duty_extension: 0.1,
            max_duty_shortening: 0.0,
            extension_prior: 0.0,
            heat_temp_scale_k: 10.0,
            ..rw()
        }
    }

    #[test]
    fn the_heat_excess_is_the_share_over_the_mean_plus_the_winding_excess() {
        // Right middle at 2× the mean leg's loss, the others equal.
        let q = [0.8, 0.8, 0.8, 0.8, 1.6, 0.8];
        let t = [40.0; 6];
        let h = heat_excess(&q, &t, 10.0);
        let mean = 5.6 / 6.0;
        assert!((h[4] - (1.6 / mean - 1.0)).abs() < 1e-12, "{h:?}");
        assert!(h.iter().sum::<f64>().abs() < 1e-12, "zero mean: {h:?}");
        // A winding 10 K above the mean counts one mean leg's loss; a missing one is left out.
        let t = [40.0, 40.0, 40.0, f64::NAN, 50.0, 40.0];
        let h2 = heat_excess(&[1.0; 6], &t, 10.0);
        assert!((h2[4] - 0.8).abs() < 1e-12, "{h2:?}");
        assert_eq!(h2[3], 0.0);
        // No load, no excess (and no division by zero).
        assert_eq!(heat_excess(&[0.0; 6], &[30.0; 6], 10.0), [0.0; 6]);
    }

    #[test]
    fn a_hot_lone_leg_makes_its_side_mates_of_the_other_tripod_extend() {
        // Right middle (tripod {0, 2, 4}, alone on the right) hot; left middle a little warm.
        let h = [-0.2, 0.1, -0.2, -0.3, 0.9, -0.3];
        let contact = [true, false, true, false, true, false];
        let (offset, ext) = PhaseAdapter::share_law(&share(), &h, &contact);
        // Right front and right rear share the right side with it: they extend.
        // (Cooler than the right middle by 1.2, than the mean by 0.3: the smaller counts.)
        assert!((ext[3] - 0.5 * 0.3).abs() < 1e-12, "{ext:?}");
        assert!((ext[5] - ext[3]).abs() < 1e-12);
        // The right middle's own side-mates in the other tripod are cooler: it shortens (to 0).
        assert!((ext[4] - 0.5 * (-0.3 - 0.9)).abs() < 1e-12);
        // A leg warmer than the mean never takes load, however hot the leg beside it.
        let warm = [0.1, -0.1, -0.1, 0.2, 0.9, -1.0];
        let (_, e) = PhaseAdapter::share_law(&share(), &warm, &contact);
        assert!(e[3] < 0.0, "{e:?}");
        assert!(e[5] > 0.0, "{e:?}");
        // Left front and rear extend toward the warmer left middle.
        assert!(ext[0] > 0.0 && ext[2] > 0.0 && ext[1] < 0.0, "{ext:?}");
        // The heat term: stance legs in contact only, the hotter relaxes forward (+).
        assert!((offset[4] - 0.2 * 0.9).abs() < 1e-12);
        assert!(offset[0] < 0.0);
        assert_eq!((offset[1], offset[3], offset[5]), (0.0, 0.0, 0.0));
        // Balanced heat: nothing moves.
        let (o, e) = PhaseAdapter::share_law(&share(), &[0.0; 6], &[true; 6]);
        assert_eq!((o, e), ([0.0; 6], [0.0; 6]));
    }

    /// Walk forward with the right middle leg loaded more than the others in stance.
    fn walk_with_a_heavy_right_middle(cfg: &Config) -> Walk {
        let mut obs = obs_at([0.0; 6]);
        let mut w = reactive_walk(cfg, &obs, None);
        for _ in 0..300 {
            w.step(&obs, 0.005);
        }
        w.set_walk_command(1.0, 0.0);
        for _ in 0..3000 {
            let t = w.step(&obs, 0.005);
            obs.angle_rad = t.angle_rad;
            let st = w.stance();
            obs.torque_nm = std::array::from_fn(|k| match (st[k], k) {
                (true, 4) => -2.0,
                (true, _) => -0.8,
                (false, _) => -0.1,
            });
        }
        w
    }

    #[test]
    fn the_share_law_extends_the_stance_beside_the_hot_leg_and_paper_never_does() {
        let mut cfg = Config {
            reactive_walk: share(),
            ..Config::default()
        };
        let w = walk_with_a_heavy_right_middle(&cfg);
        let e = w.stance_extensions();
        assert!(
            (e[3] - 0.1).abs() < 1e-12 && (e[5] - 0.1).abs() < 1e-12,
            "{e:?}"
        );
        assert_eq!(e[4], 0.0, "{e:?}");
        for x in e {
            assert!((0.0..=0.1 + 1e-12).contains(&x));
        }
        cfg.reactive_walk.law = ReactiveWalkLaw::Paper;
        let w = walk_with_a_heavy_right_middle(&cfg);
        assert_eq!(w.stance_extensions(), [0.0; 6]);
    }

    #[test]
    fn an_extended_stance_overlaps_the_other_tripod() {
        let cfg = Config {
            reactive_walk: share(),
            ..Config::default()
        };
        let mut w = walk_with_a_heavy_right_middle(&cfg);
        let d = cfg.walk.duty;
        // Over one stride: the fraction of time the right front (extended) is in stance, and
        // the time it shares the right side with the right middle.
        let obs = obs_at([0.0; 6]);
        let (mut n, mut rf, mut both) = (0usize, 0usize, 0usize);
        for _ in 0..((cfg.walk.period_s / 0.005).round() as usize) {
            w.step(&obs, 0.005);
            let st = w.stance();
            n += 1;
            rf += usize::from(st[3]);
            both += usize::from(st[3] && st[4]);
        }
        let duty = rf as f64 / n as f64;
        assert!((duty - (d + 0.1)).abs() < 0.02, "{duty}");
        // Without the extension the two overlap 2·(d − ½) of the stride; now 0.1 more.
        let overlap = both as f64 / n as f64;
        assert!(
            (overlap - (2.0 * (d - 0.5) + 0.1)).abs() < 0.02,
            "{overlap}"
        );
    }

    #[test]
    fn the_prior_starts_the_lone_legs_short_and_their_side_mates_long() {
        let rw = ReactiveWalkConfig {
            max_duty_shortening: 0.1,
            max_duty_extension: 0.12,
            extension_prior: 0.5,
            ..share()
        };
        // The middle legs (1, 4) are alone on their sides of their tripods.
        let lone: Vec<usize> = (0..6).filter(|k| PhaseAdapter::is_lone(*k)).collect();
        assert_eq!(lone, vec![1, 4]);
        let e = PhaseAdapter::prior_extension(&rw);
        for k in [1, 4] {
            assert!((e[k] + 0.05).abs() < 1e-12, "{e:?}");
        }
        for k in [0, 2, 3, 5] {
            assert!((e[k] - 0.06).abs() < 1e-12, "{e:?}");
        }
        let a = PhaseAdapter::new(&rw, [0.0; 6]);
        assert_eq!(a.extensions(), e);
        // No prior, or the paper law: the nominal duty.
        let none = ReactiveWalkConfig {
            extension_prior: 0.0,
            ..rw.clone()
        };
        assert_eq!(PhaseAdapter::prior_extension(&none), [0.0; 6]);
        let paper = ReactiveWalkConfig {
            law: ReactiveWalkLaw::Paper,
            ..rw
        };
        assert_eq!(PhaseAdapter::prior_extension(&paper), [0.0; 6]);
        assert_eq!(PhaseAdapter::new(&paper, [0.0; 6]).extensions(), [0.0; 6]);
    }

    #[test]
    fn a_hot_lone_leg_shortens_its_stance_down_to_the_bound() {
        let mut cfg = Config {
            reactive_walk: ReactiveWalkConfig {
                max_duty_shortening: 0.1,
                ..share()
            },
            ..Config::default()
        };
        let w = walk_with_a_heavy_right_middle(&cfg);
        let e = w.stance_extensions();
        assert!((e[4] + 0.1).abs() < 1e-12, "{e:?}");
        assert!(
            (e[3] - 0.1).abs() < 1e-12 && (e[5] - 0.1).abs() < 1e-12,
            "{e:?}"
        );
        for x in e {
            assert!((-0.1 - 1e-12..=0.1 + 1e-12).contains(&x), "{e:?}");
        }
        // Over a stride the right middle is in stance d − 0.1 of it, and the right side always
        // has a leg on the ground.
        let mut w = w;
        let obs = obs_at([0.0; 6]);
        let (mut n, mut rm, mut gap) = (0usize, 0usize, 0usize);
        for _ in 0..((cfg.walk.period_s / 0.005).round() as usize) {
            w.step(&obs, 0.005);
            let st = w.stance();
            n += 1;
            rm += usize::from(st[4]);
            gap += usize::from(!(st[3] || st[4] || st[5]));
        }
        let duty = rm as f64 / n as f64;
        assert!((duty - (cfg.walk.duty - 0.1)).abs() < 0.02, "{duty}");
        assert_eq!(gap, 0);
        // Tightening the bound live pulls the extensions in.
        cfg.reactive_walk.max_duty_shortening = 0.05;
        cfg.reactive_walk.max_duty_extension = 0.05;
        w.set_config(&cfg);
        for x in w.stance_extensions() {
            assert!(x.abs() <= 0.05 + 1e-12);
        }
    }
}
