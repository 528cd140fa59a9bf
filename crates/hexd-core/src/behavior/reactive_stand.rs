//! Reactive stand (paper §III-D, eqs. 32–34): servo the leg targets on the measured hip torques so
//! the robot "leans up" against the mean load and relaxes the legs that fight each other, until
//! the static cost Σ Iq²·R is (nearly) gone. No terrain model: the torques are the sensor.
//!
//! # The law
//! With τ_k the low-pass-filtered motor torque on leg k (see signs below), n the number of online
//! legs:
//!
//! ```text
//! ω_m   =  κ_m · (1/n) Σ_j τ_j                        (eq. 32, "fight the mean")
//! ω_d,k = −κ_d · (τ_k − (1/(n−1)) Σ_{j≠k} τ_j)        (eq. 33, "cancel the difference")
//! ω_k   =  σ(ω_m + ω_d,k),  |σ(·)| ≤ κ_σ              (eq. 34 with the saturation of eq. 28)
//! θ*_k  ←  θ*_k + ω_k·dt,   |θ*_k| ≤ robot.joint_limit_rad
//! ```
//!
//! # Signs, from the physics (ARCHITECTURE.md §3 conventions)
//! θ > 0 swings the toe forward; τ is the torque the *motor* puts on the leg in the +θ direction
//! (τ = direction·Kt·N·Iq), which at quasi-static equilibrium balances the load the ground puts on
//! the leg.
//!
//! * **Mean term, +κ_m.** Toe at r = L(sin θ, −cos θ) below the hip, vertical ground reaction
//!   F_z > 0: the load torque on the leg is F_z·L·sin θ (the weight pushes a forward-splayed toe
//!   further forward), so the motor holds τ = −F_z·L·sin θ. Static cost ∝ τ² is least where the
//!   legs are plumb under the centre of mass (θ → 0 on flat ground), i.e. θ must move *with* the
//!   sign of τ: θ̇ = +κ_m·τ. On a nose-up slope the downhill pull on the body makes the toes
//!   splay forward relative to the hips, the motors push the toes back (τ < 0) and the law swings
//!   them back/downhill until the legs are plumb with gravity — the body rises ("leans up",
//!   climbs toward the local maximum of the height function, paper eq. 31). A negative κ_m would
//!   lower the body step by step until a joint limit: the lockstep test
//!   `reactive_stand_on_a_steep_slope_cuts_copper_loss` (`tests/control_lockstep.rs`) and the
//!   bench check this sign on a 19° slope.
//! * **Difference term, −κ_d.** In the "locked" difference direction (eq. 27) the leg cannot move,
//!   so the servo torque is its stiffness times (θ*_k − θ_k): a leg with more +θ torque than the
//!   others has its target ahead (+θ) of where the leg actually is. Moving the target by −κ_d·τ_d
//!   moves it toward the real leg and relaxes the internal squeeze (paper eq. 29: δ = τ_d² decays).
//!   A positive gain here would wind the squeeze up without bound.
//! * **The paper's sign.** The paper writes τ = J_hᵀ f_c with f_c the forces the toes ("fingers")
//!   exert on the body ("object") — the grasp convention — i.e. the torque the joints apply, the
//!   same quantity as our motor torque, and its gradient argument (eqs. 27, 29–31: commanding
//!   +ξ_d raises τ_d, θ̇_m = κ_m τ_m raises η) is written for that quantity. So eqs. 32–33 apply
//!   with their printed signs to our τ. Had τ been taken as the *load* torque the ground applies
//!   (the reaction, −J_hᵀ f_c, what a force sensor in the leg would read), both signs would flip.
//!
//! # Beyond the paper
//! The paper runs for a fixed time; hexd runs until told otherwise and reports:
//! * `converged` once every filtered |τ_k| < `converge_torque_nm` (or every leg has stopped moving,
//!   e.g. stalled on its joint limit) **and the drives have settled on their targets** for
//!   `converge_hold_s`, with the time it took since the last (re-)engagement. While converged the
//!   targets are held still (no dither from noise). "Settled": every filtered tracking error
//!   θ*_k − θ_k, times the bending stiffness κ_b·L², is below `converge_torque_nm` — the torque a
//!   pinned leg's drive would still add as its velocity integrator winds the error out. A soft
//!   drive (the randomised plants' ×0.6 gains) shows only ≈ 16 % of a target change as torque at
//!   once and the rest over ≈ 1 s; without this the stand declared convergence on the early
//!   torque and then crept, targets frozen, to ±0.1–0.2 N·m (`bench robust` trials 30 and 46).
//! * automatic re-engagement when a filtered |τ_k| rises above `reengage_torque_nm` (above its
//!   torque at convergence, for a leg that converged stalled) — a slip, a push, a payload — and a
//!   count of re-engagements.
//!
//! # Legs the law cannot move, and legs that climb
//! The paper's derivation assumes every leg stands on the ground and can follow its target.
//! On ground as rough as the body's clearance neither holds, and the stand adds three rules:
//! * **Pinned legs are left out.** A leg whose target sits on an end of the joint range with
//!   the law pushing it further out holds still whatever the law says, so it is left out of
//!   eqs. 32–33 like an offline leg (its torque sets neither the mean nor the "others").
//! * **Legs out of the grasp are left out.** A leg in the air carries nothing, and its zero
//!   torque is not a "difference" (eq. 33 compares legs that push on one body). Averaged in
//!   as zeros, such legs cancel eq. 32 with eq. 33 on the legs that carry the body: with the
//!   default gains ω_k = 0.8·mean − 0.3·τ_k over six legs, so two loaded legs of six move at
//!   −0.03·τ_k, and on a 9 cm boulder field (multibody legs, `boulders:3`) two legs held
//!   1.2 N·m for 12 s (5.6 W). A zero torque alone does not tell a leg in the air from a
//!   leg plumb under its load, so the stand asks the leg: one whose |τ̄| stays below
//!   `converge_torque_nm` over `UPHILL_STEP_RAD` of one-way motion of its own target carries
//!   nothing (a loaded leg's torque moves by the weight slope, about 2.5 N·m/rad, 0.25 N·m
//!   over that step), and it holds still, out of eqs. 32–33, until its |τ̄| reaches
//!   `converge_torque_nm` again (the body has come down on it). Leaving out every leg below
//!   0.05 N·m instead, plumb loaded legs with them, made `boulders:2` and `slope:-14:11`
//!   worse. When the set of legs in the law changes, each leg's learnt reversal (below) is
//!   dropped: it was learnt under another law.
//! * **A leg that climbs is turned round.** Eq. 33's sign rests on the difference direction
//!   being locked (eq. 27): moving a target toward the leg relaxes the squeeze. A leg whose
//!   toe or shaft rests on a rock face is not locked: its target moves it, and its load can
//!   grow as it goes (the paper's gradient argument, eqs. 29–31, then runs uphill). So each
//!   leg's own filtered |τ_k| is compared over every `UPHILL_STEP_RAD` of one-way motion of
//!   its target: if it grew by more than `reengage_torque_nm − converge_torque_nm`, the law's
//!   rate for that leg is reversed for the rest of the engagement (a second such climb
//!   reverses it back). The check judges only once the descent has won at least half the
//!   cost (`GIVE_BACK`): before that every torque moves with the body's settling, and
//!   judging then reversed legs that were descending (`bench stand` on `slope:-14:11`).
//!
//! # The guard: never end above where it began
//! A gain that is stable on one plant can be unstable on another (more inertia, a slower drive,
//! a longer feedback delay): the legs then keep moving, the torques reverse, and the stand can
//! end above the open-loop stand it replaced. So the stand watches its own static cost
//! c = Σ τ̄_k² (∝ Σ Iq²R, the copper loss) through a slower filter, keeps the pose with the
//! lowest cost it has seen in this engagement (the targets through the same filter, so that pose
//! and cost are of the same moment: the raw targets at the filtered cost's minimum are a filter
//! lag past it), and **backs off** when
//! * the filtered cost stays above its value at engagement by more than `guard_rise_fraction`
//!   (plus a noise floor n·`converge_torque_nm`²) for `guard_hold_s`, or
//! * the filtered cost climbs back more than `GIVE_BACK` (half) of what the descent has won
//!   since engagement (engagement cost − best cost) for `guard_hold_s`: a cost that climbs
//!   back is no longer being descended, and waiting for it to pass its start let a leg yield
//!   to its load for seconds, or
//! * a leg's filtered torque oscillates without dying out — growing, or a limit cycle held at
//!   constant size by the rate limit (three successive half-wave peaks each ≥ 0.8× the one
//!   before, the last above `reengage_torque_nm`, none longer than `OSC_HALF_WAVE_MAX_S`).
//!
//! Backing off returns the targets to the best pose at the rate limit, halves the gains for the
//! rest of the engagement, and reports it in [`BehaviorStatus::backoff`]; the supervisor raises
//! `reactive stand backed off: <reason>` on both links. Once back, the guard re-engages from
//! there: its engagement and best cost become the cost measured at that pose. Judged against
//! the old best cost, a pose that is no longer cheap (the body has shifted on its rocks since)
//! backed off again every `guard_hold_s`, 28 times in 15 s at 50–80 W (multibody legs,
//! `boulders:2` at 9 cm). A re-engagement starts at full gains.
//!
//! # Tuning (simulator, `hexd bench stand`)
//! See the `ReactiveStandConfig` defaults in `crate::config` for the values and how they were
//! picked.

use super::filter::{LowPass6, nearest_equivalent};
use super::{Behavior, BehaviorKind, BehaviorStatus, LegTargets, Observation, WalkResume};
use crate::config::{Config, LEG_COUNT, ReactiveStandConfig};

/// A leg whose commanded rate is below this counts as "not moving" for convergence, rad/s.
const STALL_RATE_RAD_S: f64 = 0.005;
/// Ratio between successive half-wave torque peaks at or above which an oscillation is not
/// dying out: a stable stand's overshoots shrink faster than this; an unstable one's grow, and a
/// saturated one (the rate limit caps its swing) settles into a limit cycle of constant size.
const OSC_GROWTH: f64 = 0.8;
/// Longest half-wave that counts toward an oscillation, s. The loops this detector guards
/// against ring at a few hertz (the filter, the drive and one to three cycles of delay: half-waves
/// of 0.1–0.3 s); a torque that keeps its sign for longer than the cost guard's own time
/// constant is a slow drift, which that guard judges. Without this bound a torque resting near
/// zero (a leg barely loaded) that dips across it twice, then rises for two seconds while the
/// body settles on a boulder, read as three "growing half-waves" and backed a converging stand
/// off (`bench stand --terrain boulders:2` at 9 cm: the loss had fallen from 9 W to 0.1 W).
const OSC_HALF_WAVE_MAX_S: f64 = 1.0;
/// Share of the cost the stand has won since engagement (engagement cost − best cost) that it
/// may give back before the guard backs off. The law descends the static cost; a cost that
/// climbs back more than half-way from its best is no longer being descended: a leg is
/// yielding to its load (its target chases the leg, the torque stays) or has met a rock face.
/// Judged only against the engagement cost, the guard waited until the cost was back above
/// its start: on a 9 cm boulder field (multibody legs, `boulders:2`) the cost fell from 8.5 to
/// 0.2 N·m², then a loaded leg followed its target forward and another back to the ends of
/// the range for four seconds, and the body had slid off its rocks before the guard spoke.
const GIVE_BACK: f64 = 0.5;
/// How far a leg's target must move one way before the stand judges whether that motion lowers
/// the leg's own torque, rad (≈ 6°: well above the dither of a converging stand, well below
/// the range).
const UPHILL_STEP_RAD: f64 = 0.1;
/// Smallest gain scale after repeated back-offs (1/64 of the configured gains).
const MIN_GAIN_SCALE: f64 = 1.0 / 64.0;
/// Back at the best pose when every target is within this of it, rad.
const RETURNED_RAD: f64 = 1e-4;

/// Why the guard backed off, and what it did (see the module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct Backoff {
    /// Back-offs so far in this behavior's life.
    pub count: u32,
    /// The last one's reason, in words (the event text after `reactive stand backed off: `).
    pub reason: std::sync::Arc<str>,
}

/// Growing-oscillation detector of one leg's torque: the peaks of |τ| between sign changes.
#[derive(Debug, Clone, Copy, Default)]
struct PeakTracker {
    sign: f64,
    peak: f64,
    /// How long the current half-wave has lasted, s.
    len_s: f64,
    /// The last three completed half-wave peaks, oldest first.
    peaks: [f64; 3],
    /// Their durations, s.
    lens_s: [f64; 3],
    completed: usize,
}

impl PeakTracker {
    /// Feed one sample `dt_s` after the last; true when the last three completed half-waves
    /// grow by `OSC_GROWTH` each, the newest exceeds `floor`, and none lasted longer than
    /// `OSC_HALF_WAVE_MAX_S`.
    fn update(&mut self, tau: f64, floor: f64, dt_s: f64) -> bool {
        let sign = if tau > 0.0 {
            1.0
        } else if tau < 0.0 {
            -1.0
        } else {
            self.sign
        };
        if sign != self.sign && self.sign != 0.0 {
            self.peaks = [self.peaks[1], self.peaks[2], self.peak];
            self.lens_s = [self.lens_s[1], self.lens_s[2], self.len_s];
            self.completed += 1;
            self.peak = 0.0;
            self.len_s = 0.0;
        }
        self.sign = sign;
        self.peak = self.peak.max(tau.abs());
        self.len_s += dt_s;
        let [a, b, c] = self.peaks;
        let brief = self.lens_s.iter().all(|l| *l <= OSC_HALF_WAVE_MAX_S);
        self.completed >= 3
            && brief
            && a > 0.0
            && b >= OSC_GROWTH * a
            && c >= OSC_GROWTH * b
            && c > floor
    }
}

/// One leg's check that the law's motion descends its own torque (see "A leg that climbs" in
/// the module doc).
#[derive(Debug, Clone, Copy, Default)]
struct Excursion {
    /// Target where the current one-way motion began, rad.
    from_rad: f64,
    /// |τ̄| there, N·m.
    from_tau_nm: f64,
    /// The target at the last update, rad.
    last_rad: f64,
    /// Sign of the current motion (0 before the first move).
    dir: f64,
    /// The law's rate for this leg is reversed: moving it the law's way raised its torque.
    flipped: bool,
    /// Largest |τ̄| over the current one-way motion, N·m.
    peak_tau_nm: f64,
    /// The leg carries nothing: its target moved `UPHILL_STEP_RAD` one way and its |τ̄| never
    /// reached the convergence threshold on the way (see "Legs out of the grasp").
    unloaded: bool,
}

impl Excursion {
    /// Start watching from `target_rad` (no motion yet), keeping the learnt direction.
    fn restart(&mut self, target_rad: f64) {
        self.from_rad = target_rad;
        self.last_rad = target_rad;
        self.dir = 0.0;
        self.peak_tau_nm = 0.0;
    }

    /// Feed this cycle's filtered torque for the load check: a leg whose |τ̄| reaches `floor`
    /// carries load again and rejoins the law at once.
    fn note_load(&mut self, tau_nm: f64, floor: f64) {
        self.peak_tau_nm = self.peak_tau_nm.max(tau_nm.abs());
        if tau_nm.abs() >= floor {
            self.unloaded = false;
        }
    }

    /// Feed the leg's target after this cycle's step and its filtered torque. After each
    /// [`UPHILL_STEP_RAD`] of one-way motion: if |τ̄| grew by more than `margin` on the way,
    /// the law's direction for this leg is reversed (a second such climb reverses it back).
    ///
    /// Over the same motion it runs the load check: a leg whose |τ̄| stayed below `floor` the
    /// whole way is marked unloaded (see "Legs out of the grasp" in the module doc).
    fn update(&mut self, target_rad: f64, tau_nm: f64, margin: f64, floor: f64, judge: bool) {
        self.note_load(tau_nm, floor);
        let step = target_rad - self.last_rad;
        self.last_rad = target_rad;
        if step == 0.0 {
            return;
        }
        let dir = step.signum();
        if dir != self.dir {
            // First motion, or the leg turned round: a new one-way motion starts here.
            self.dir = dir;
            self.from_rad = target_rad - step;
            self.from_tau_nm = tau_nm.abs();
            self.peak_tau_nm = tau_nm.abs();
            return;
        }
        if (target_rad - self.from_rad).abs() >= UPHILL_STEP_RAD {
            if judge && tau_nm.abs() > self.from_tau_nm + margin {
                self.flipped = !self.flipped;
            }
            if self.peak_tau_nm < floor {
                self.unloaded = true;
            }
            self.from_rad = target_rad;
            self.from_tau_nm = tau_nm.abs();
            self.peak_tau_nm = tau_nm.abs();
        }
    }
}

/// The guard's state for one engagement.
#[derive(Debug, Clone)]
struct Guard {
    cost: f64,
    cost_at_engage: f64,
    best_cost: f64,
    best_rad: [f64; LEG_COUNT],
    /// The targets through the cost's own filter: the pose the filtered cost belongs to. The
    /// filtered cost lags the pose by about its time constant, so the raw targets at the
    /// cost's minimum are up to a second of motion past the pose that had it; averaged with the
    /// same kernel, pose and cost are of the same moment.
    pose_rad: [f64; LEG_COUNT],
    above_s: f64,
    gain_scale: f64,
    /// Targets are being brought back to `best_rad`; the law waits.
    returning: bool,
    peaks: [PeakTracker; LEG_COUNT],
    /// Each leg's check that the law's motion lowers its torque.
    climb: [Excursion; LEG_COUNT],
    /// The legs the law ran on last cycle (online, not unloaded).
    grasp: Option<[bool; LEG_COUNT]>,
}

impl Guard {
    fn new(cost: f64, pose: [f64; LEG_COUNT]) -> Guard {
        Guard {
            cost,
            cost_at_engage: cost,
            best_cost: cost,
            best_rad: pose,
            pose_rad: pose,
            above_s: 0.0,
            gain_scale: 1.0,
            returning: false,
            peaks: [PeakTracker::default(); LEG_COUNT],
            climb: std::array::from_fn(|k| {
                let mut e = Excursion::default();
                e.restart(pose[k]);
                e
            }),
            grasp: None,
        }
    }
}

/// Σ τ_k² over the online legs (the static cost up to the factor R/(Kt·N)²).
fn static_cost(tau: &[f64; LEG_COUNT], online: &[bool; LEG_COUNT]) -> f64 {
    (0..LEG_COUNT)
        .filter(|k| online[*k])
        .map(|k| tau[k] * tau[k])
        .sum()
}

/// The velocity feed-forward sent with the targets: the rates' zero-mean (difference) part only,
/// over the online legs.
///
/// The drive's velocity loop turns a feed-forward ω_ff into K_v·ω_ff of motor torque at once,
/// before the leg moves. In the difference mode (eq. 33, −κ_d) that torque opposes the torque
/// the law acts on, so feeding it forward damps the stiff squeeze loop (its linearised limit
/// doubles, `hexd bench analysis`). In the mean mode (eq. 32, +κ_m) it is positive feedback of
/// gain K_v·κ_m (> 1 with the defaults) until the heavy mean mode catches up: with it the mean
/// loop's limit falls from 1.27 to 0.79 (rad/s)/(N·m), and plants with a slow drive or three
/// cycles of delay held a 3 Hz oscillation of ±0.07 N·m that never converged (`bench robust`
/// trials 10 and 45). The mean part therefore reaches the drive through the position target
/// alone.
fn feedforward_rad_s(
    rate_rad_s: &[f64; LEG_COUNT],
    online: &[bool; LEG_COUNT],
) -> [f64; LEG_COUNT] {
    let n = online.iter().filter(|o| **o).count();
    if n == 0 {
        return [0.0; LEG_COUNT];
    }
    let mean = (0..LEG_COUNT)
        .filter(|k| online[*k])
        .map(|k| rate_rad_s[k])
        .sum::<f64>()
        / n as f64;
    std::array::from_fn(|k| if online[k] { rate_rad_s[k] - mean } else { 0.0 })
}

/// The bending stiffness about the hip from the config, κ_b·L², N·m/rad.
fn pinned_stiffness_nm_per_rad(cfg: &Config) -> f64 {
    cfg.robot.leg_bending_stiffness_n_per_m * cfg.robot.leg_length_m * cfg.robot.leg_length_m
}

/// The reactive stand behavior.
#[derive(Debug, Clone)]
pub struct ReactiveStand {
    cfg: ReactiveStandConfig,
    joint_limit_rad: f64,
    /// Centre of each leg's allowed range: the copy of 0 rad (mod 2π) nearest to where the leg
    /// started, so a pause after walking (unwrapped angles) keeps counting turns correctly.
    centre_rad: [f64; LEG_COUNT],
    target_rad: [f64; LEG_COUNT],
    rate_rad_s: [f64; LEG_COUNT],
    filter: LowPass6,
    /// Low-pass of the tracking errors θ*_k − θ_k (same time constant as the torques).
    error_filter: LowPass6,
    /// Bending stiffness about the hip from the config, κ_b·L², N·m/rad: the torque a pinned
    /// leg's drive will still add, per radian of tracking error, once its integrator settles.
    pinned_stiffness_nm_per_rad: f64,
    elapsed_s: f64,
    engaged_at_s: f64,
    quiet_s: f64,
    converged: bool,
    converge_time_s: Option<f64>,
    reengagements: u32,
    torque_at_converge_nm: [f64; LEG_COUNT],
    guard: Guard,
    backoff: Option<Backoff>,
    /// The per-leg checks that read a torque's answer to the leg's own motion (the climb
    /// check and the load check) are on. The guard's own tests switch them off to see the
    /// guard alone: their scripted torques do not answer the legs, so every motion would read
    /// as a climb, and every leg whose scripted torque is small as one in the air.
    climb_check: bool,
    /// The body's attitude (fresh IMU) at the start and now.
    body_start: Option<crate::model::attitude::ImuSample>,
    body_now: Option<crate::model::attitude::ImuSample>,
}

impl ReactiveStand {
    /// Start from the measured angles (nothing jumps: the targets begin where the legs are).
    pub fn new(cfg: &Config, start: &Observation) -> ReactiveStand {
        let centre_rad = std::array::from_fn(|k| nearest_equivalent(0.0, start.angle_rad[k]));
        let mut filter = LowPass6::new(cfg.reactive_stand.filter_tau_s);
        // Seed the filter with the first torque reading: no start-up transient from zero.
        filter.update(&start.torque_nm, 0.0);
        let guard = Guard::new(
            static_cost(&start.torque_nm, &start.online),
            start.angle_rad,
        );
        ReactiveStand {
            cfg: cfg.reactive_stand.clone(),
            joint_limit_rad: cfg.robot.joint_limit_rad,
            centre_rad,
            target_rad: start.angle_rad,
            rate_rad_s: [0.0; LEG_COUNT],
            filter,
            error_filter: LowPass6::new(cfg.reactive_stand.filter_tau_s),
            pinned_stiffness_nm_per_rad: pinned_stiffness_nm_per_rad(cfg),
            elapsed_s: 0.0,
            engaged_at_s: 0.0,
            quiet_s: 0.0,
            converged: false,
            converge_time_s: None,
            reengagements: 0,
            torque_at_converge_nm: [0.0; LEG_COUNT],
            guard,
            backoff: None,
            climb_check: true,
            body_start: start.body,
            body_now: start.body,
        }
    }

    /// Gains in use (the configured ones times the guard's scale).
    pub fn gain_scale(&self) -> f64 {
        self.guard.gain_scale
    }

    /// Run the guard on this cycle's torques (`raw` for the cost, `tau` filtered for the
    /// oscillation peaks); true while the targets are being brought back to the best pose (the
    /// law is suspended meanwhile).
    ///
    /// The cost is the low-passed Σ τ_raw², not Σ τ̄²: copper loss is the mean of the *square*,
    /// and an unstable loop that oscillates faster than the torque filter shows a small τ̄ while
    /// the motors burn (seen on the dynamic plant with 4× gains: τ̄ small, 12 → 14 W).
    fn guard_step(
        &mut self,
        raw: &[f64; LEG_COUNT],
        tau: &[f64; LEG_COUNT],
        online: &[bool; LEG_COUNT],
        dt_s: f64,
    ) -> bool {
        let g = &mut self.guard;
        let c = static_cost(raw, online);
        let a = if self.cfg.guard_filter_tau_s > 0.0 {
            (dt_s / (self.cfg.guard_filter_tau_s + dt_s)).clamp(0.0, 1.0)
        } else {
            1.0
        };
        g.cost += a * (c - g.cost);
        for k in 0..LEG_COUNT {
            g.pose_rad[k] += a * (self.target_rad[k] - g.pose_rad[k]);
        }
        if g.returning {
            let back = (0..LEG_COUNT)
                .all(|k| !online[k] || (self.target_rad[k] - g.best_rad[k]).abs() <= RETURNED_RAD);
            if back {
                g.returning = false;
                g.above_s = 0.0;
                g.peaks = [PeakTracker::default(); LEG_COUNT];
                // Re-engage from here, as after a disturbance: the cost the guard now judges
                // against is the one measured at this pose (from the fast-filtered torques;
                // the slow filter restarts there), not the best pose's of seconds ago.
                g.cost = static_cost(tau, online);
                g.cost_at_engage = g.cost;
                g.best_cost = g.cost;
                g.best_rad = self.target_rad;
                g.pose_rad = self.target_rad;
                for (e, t) in g.climb.iter_mut().zip(self.target_rad) {
                    e.restart(t);
                }
            }
            return g.returning;
        }
        if g.cost < g.best_cost {
            g.best_cost = g.cost;
            g.best_rad = g.pose_rad;
        }
        let n = online.iter().filter(|o| **o).count() as f64;
        let floor = n * self.cfg.converge_torque_nm * self.cfg.converge_torque_nm;
        // Never above where it began; and, once the descent has won something, never giving
        // more than `GIVE_BACK` of the win back (at the start the two limits are one).
        let limit = g.cost_at_engage * (1.0 + self.cfg.guard_rise_fraction) + floor
            - (1.0 - GIVE_BACK) * (g.cost_at_engage - g.best_cost).max(0.0);
        g.above_s = if g.cost > limit {
            g.above_s + dt_s
        } else {
            0.0
        };
        let mut reason = None;
        if g.above_s >= self.cfg.guard_hold_s && g.above_s > 0.0 {
            reason = Some(format!(
                "static cost rose to {:.2}× its value at engagement",
                g.cost / g.cost_at_engage.max(f64::MIN_POSITIVE)
            ));
        }
        for k in 0..LEG_COUNT {
            if online[k]
                && g.peaks[k].update(tau[k], self.cfg.reengage_torque_nm, dt_s)
                && reason.is_none()
            {
                reason = Some(format!(
                    "leg {k} torque oscillates without dying out ({:.2} N·m peak)",
                    g.peaks[k].peaks[2]
                ));
            }
        }
        let Some(why) = reason else { return false };
        g.gain_scale = (g.gain_scale * 0.5).max(MIN_GAIN_SCALE);
        g.returning = true;
        let count = self.backoff.as_ref().map_or(0, |b| b.count) + 1;
        self.backoff = Some(Backoff {
            count,
            reason: format!(
                "{why}; back to the best pose, gains halved to {:.3}× for this engagement",
                g.gain_scale
            )
            .into(),
        });
        true
    }

    /// Move the targets toward the guard's best pose at the rate limit.
    fn return_to_best(&mut self, online: &[bool; LEG_COUNT], dt_s: f64) {
        let step = self.cfg.rate_max_rad_s * dt_s;
        for k in 0..LEG_COUNT {
            let before = self.target_rad[k];
            if online[k] {
                let d = (self.guard.best_rad[k] - before).clamp(-step, step);
                self.target_rad[k] = before + d;
            }
            self.rate_rad_s[k] = if dt_s > 0.0 {
                (self.target_rad[k] - before) / dt_s
            } else {
                0.0
            };
        }
    }

    /// Current position targets, rad.
    pub fn targets(&self) -> [f64; LEG_COUNT] {
        self.target_rad
    }

    /// Filtered torques the law acts on, N·m.
    pub fn filtered_torque_nm(&self) -> [f64; LEG_COUNT] {
        self.filter.value()
    }

    /// Commanded rates of the last cycle (after saturation and the joint limit), rad/s.
    pub fn rates_rad_s(&self) -> [f64; LEG_COUNT] {
        self.rate_rad_s
    }

    /// Eqs. 32–34 on filtered torques: the saturated rate of each leg (0 for offline legs).
    ///
    /// Pure function of its inputs so the sign logic is testable on synthetic torques.
    pub fn law(
        cfg: &ReactiveStandConfig,
        tau_nm: &[f64; LEG_COUNT],
        online: &[bool; LEG_COUNT],
    ) -> [f64; LEG_COUNT] {
        let n = online.iter().filter(|o| **o).count();
        let mut out = [0.0; LEG_COUNT];
        if n == 0 {
            return out;
        }
        let sum: f64 = (0..LEG_COUNT)
            .filter(|k| online[*k])
            .map(|k| tau_nm[k])
            .sum();
        let omega_m = cfg.k_mean * sum / n as f64;
        for k in 0..LEG_COUNT {
            if !online[k] {
                continue;
            }
            let omega_d = if n > 1 {
                let others = (sum - tau_nm[k]) / (n - 1) as f64;
                -cfg.k_diff * (tau_nm[k] - others)
            } else {
                0.0
            };
            let w = (omega_m + omega_d).clamp(-cfg.rate_max_rad_s, cfg.rate_max_rad_s);
            out[k] = if w.abs() < cfg.deadband_rad_s { 0.0 } else { w };
        }
        out
    }

    /// The online legs that can follow the law's rates `omega`: not those whose target sits on
    /// an end of the joint range with the law pushing it further out.
    ///
    /// A pinned leg holds still whatever the law says, so it is left out of the law like an
    /// offline leg: its torque no longer sets the mean the others move by, nor the "others"
    /// each of them is compared with. Where the legs that reach the limit are the ones in the
    /// air (torque ≈ 0) the robot stands on the rest, and averaging in the idle legs' zeros
    /// turned the difference term against the loaded legs: on a 9 cm boulder field (multibody
    /// legs, `boulders:2`) three legs at +30° in the air held the mean down while a loaded leg,
    /// its torque above that mean, was driven back 38° with its load rising until the body
    /// slid off its rocks.
    fn free_legs(&self, omega: &[f64; LEG_COUNT], online: &[bool; LEG_COUNT]) -> [bool; LEG_COUNT] {
        std::array::from_fn(|k| {
            let off = self.target_rad[k] - self.centre_rad[k];
            let at_hi = off >= self.joint_limit_rad - 1e-9 && omega[k] > 0.0;
            let at_lo = off <= -self.joint_limit_rad + 1e-9 && omega[k] < 0.0;
            online[k] && !at_hi && !at_lo
        })
    }

    /// The online legs in the grasp: not those the load check found carrying nothing (see
    /// "Legs out of the grasp" in the module doc).
    fn grasp_legs(&self, online: &[bool; LEG_COUNT]) -> [bool; LEG_COUNT] {
        std::array::from_fn(|k| online[k] && !(self.climb_check && self.guard.climb[k].unloaded))
    }

    /// The law's rates with the direction reversed for each leg whose own torque grew as the
    /// law moved it (see "A leg that climbs" in the module doc).
    fn downhill(&self, mut omega: [f64; LEG_COUNT]) -> [f64; LEG_COUNT] {
        for (w, e) in omega.iter_mut().zip(&self.guard.climb) {
            if e.flipped && self.climb_check {
                *w = -*w;
            }
        }
        omega
    }

    fn integrate(&mut self, omega: &[f64; LEG_COUNT], online: &[bool; LEG_COUNT], dt_s: f64) {
        for k in 0..LEG_COUNT {
            let before = self.target_rad[k];
            if online[k] {
                let lo = self.centre_rad[k] - self.joint_limit_rad;
                let hi = self.centre_rad[k] + self.joint_limit_rad;
                let mut t = before + omega[k] * dt_s;
                // A leg that starts outside the range is brought in at the rate limit, never
                // snapped (the limit is a constraint on where we steer, not a jump).
                let step = self.cfg.rate_max_rad_s * dt_s;
                if t > hi {
                    t = if before > hi {
                        (before - step).max(hi)
                    } else {
                        hi
                    };
                } else if t < lo {
                    t = if before < lo {
                        (before + step).min(lo)
                    } else {
                        lo
                    };
                }
                self.target_rad[k] = t;
            }
            self.rate_rad_s[k] = if dt_s > 0.0 {
                (self.target_rad[k] - before) / dt_s
            } else {
                0.0
            };
        }
    }
}

impl Behavior for ReactiveStand {
    fn kind(&self) -> BehaviorKind {
        BehaviorKind::ReactiveStand
    }

    fn step(&mut self, obs: &Observation, dt_s: f64) -> LegTargets {
        let dt_s = dt_s.max(0.0);
        self.elapsed_s += dt_s;
        if let Some(b) = obs.body {
            self.body_start.get_or_insert(b);
            self.body_now = Some(b);
        }
        let tau = self.filter.update(&obs.torque_nm, dt_s);
        let online = obs.online;
        let error: [f64; LEG_COUNT] =
            std::array::from_fn(|k| self.target_rad[k] - obs.angle_rad[k]);
        let error = self.error_filter.update(&error, dt_s);

        if self.converged {
            // Hold still; watch for a disturbance.
            self.rate_rad_s = [0.0; LEG_COUNT];
            let extra = self.cfg.reengage_torque_nm - self.cfg.converge_torque_nm;
            let disturbed = (0..LEG_COUNT).any(|k| {
                online[k]
                    && tau[k].abs()
                        > self
                            .cfg
                            .reengage_torque_nm
                            .max(self.torque_at_converge_nm[k].abs() + extra)
            });
            if disturbed {
                self.converged = false;
                self.reengagements += 1;
                self.engaged_at_s = self.elapsed_s;
                self.quiet_s = 0.0;
                // The filtered torques stand in for the cost at re-engagement (one raw sample
                // would be noise); the cost filter then follows the raw squares.
                self.guard = Guard::new(static_cost(&tau, &online), self.target_rad);
            }
        }

        if !self.converged && self.guard_step(&obs.torque_nm, &tau, &online, dt_s) {
            self.return_to_best(&online, dt_s);
            self.quiet_s = 0.0;
        } else if !self.converged {
            let mut gains = self.cfg.clone();
            gains.k_mean *= self.guard.gain_scale;
            gains.k_diff *= self.guard.gain_scale;
            let grasp = self.grasp_legs(&online);
            if self.guard.grasp.is_some_and(|g| g != grasp) {
                // Another law: which way it moves each leg, and so each learnt reversal, was
                // the old one's (see "Legs out of the grasp" in the module doc).
                for (e, t) in self.guard.climb.iter_mut().zip(self.target_rad) {
                    e.flipped = false;
                    e.restart(t);
                }
            }
            self.guard.grasp = Some(grasp);
            let omega = self.downhill(Self::law(&gains, &tau, &grasp));
            let free = self.free_legs(&omega, &grasp);
            let omega = if free == grasp {
                omega
            } else {
                self.downhill(Self::law(&gains, &tau, &free))
            };
            self.integrate(&omega, &online, dt_s);
            let margin = self.cfg.reengage_torque_nm - self.cfg.converge_torque_nm;
            let floor = self.cfg.converge_torque_nm;
            let g = &mut self.guard;
            // Judged once the descent has won at least half the cost (see the module doc).
            let judge = g.best_cost <= GIVE_BACK * g.cost_at_engage;
            for k in (0..LEG_COUNT).filter(|k| online[*k]) {
                g.climb[k].update(self.target_rad[k], tau[k], margin.max(0.0), floor, judge);
            }
            let low_torque = (0..LEG_COUNT)
                .filter(|k| online[*k])
                .all(|k| tau[k].abs() < self.cfg.converge_torque_nm);
            let stalled = self.rate_rad_s.iter().all(|w| w.abs() < STALL_RATE_RAD_S);
            let settled = (0..LEG_COUNT).filter(|k| online[*k]).all(|k| {
                (self.pinned_stiffness_nm_per_rad * error[k]).abs() < self.cfg.converge_torque_nm
            });
            let inside = (0..LEG_COUNT).all(|k| {
                (self.target_rad[k] - self.centre_rad[k]).abs() <= self.joint_limit_rad + 1e-9
            });
            if inside && settled && (low_torque || stalled) {
                self.quiet_s += dt_s;
            } else {
                self.quiet_s = 0.0;
            }
            if self.quiet_s >= self.cfg.converge_hold_s && self.elapsed_s > 0.0 {
                self.converged = true;
                self.converge_time_s = Some(self.elapsed_s - self.engaged_at_s);
                self.torque_at_converge_nm = tau;
                self.rate_rad_s = [0.0; LEG_COUNT];
            }
        }

        LegTargets {
            angle_rad: self.target_rad,
            velocity_rad_s: feedforward_rad_s(&self.rate_rad_s, &self.grasp_legs(&online)),
        }
    }

    fn status(&self) -> BehaviorStatus {
        BehaviorStatus {
            converged: self.converged,
            converge_time_s: self.converge_time_s,
            reengagements: self.reengagements,
            backoff: self.backoff.clone(),
            walk: None,
            body_tilt: match (self.body_start, self.body_now) {
                (Some(a), Some(b)) => Some(super::BodyTilt {
                    start_roll_rad: a.roll_rad,
                    start_pitch_rad: a.pitch_rad,
                    roll_rad: b.roll_rad,
                    pitch_rad: b.pitch_rad,
                }),
                _ => None,
            },
        }
    }

    fn set_config(&mut self, cfg: &Config) {
        self.cfg = cfg.reactive_stand.clone();
        self.joint_limit_rad = cfg.robot.joint_limit_rad;
        self.filter.set_tau(cfg.reactive_stand.filter_tau_s);
        self.error_filter.set_tau(cfg.reactive_stand.filter_tau_s);
        self.pinned_stiffness_nm_per_rad = pinned_stiffness_nm_per_rad(cfg);
    }
}

/// Pause-and-stand (see [`crate::behavior::pause`]): first let the paused walk finish its stop
/// sequence (legs in stance, standing), then run the reactive stand from that pose.
///
/// Why not start the reactive stand mid-stride: one tripod would be in the air, half a turn away
/// from the ground; the stand's rate limit would take seconds to bring it down and the robot would
/// stand on three legs meanwhile. The walk's own stop is smooth and takes about two `walk.ramp_s`.
pub struct PauseStand {
    walk: Option<Box<dyn Behavior>>,
    stand: Option<ReactiveStand>,
    resume: Option<WalkResume>,
    cfg: Config,
}

impl PauseStand {
    pub fn new(mut walk: Box<dyn Behavior>, cfg: &Config, obs: &Observation) -> PauseStand {
        let resume = walk.walk_resume();
        if resume.is_some() && !walk.is_settled() {
            walk.set_walk_command(0.0, 0.0);
            PauseStand {
                walk: Some(walk),
                stand: None,
                resume,
                cfg: cfg.clone(),
            }
        } else {
            PauseStand {
                walk: None,
                stand: Some(ReactiveStand::new(cfg, obs)),
                resume,
                cfg: cfg.clone(),
            }
        }
    }

    /// The reactive stand has started (the walk has stopped).
    pub fn standing(&self) -> bool {
        self.stand.is_some()
    }
}

impl Behavior for PauseStand {
    /// While the walk is still stopping this reports the walk's kind, so the safety stage treats
    /// the recirculating legs as walking (rate limits only, no standing joint range) and the
    /// telemetry shows the walk ramping down; afterwards `ReactiveStand`.
    fn kind(&self) -> BehaviorKind {
        match &self.walk {
            Some(w) => w.kind(),
            None => BehaviorKind::ReactiveStand,
        }
    }

    fn walk_state(&self) -> (f64, f64) {
        match &self.walk {
            Some(w) => w.walk_state(),
            None => (0.0, 0.0),
        }
    }

    fn step(&mut self, obs: &Observation, dt_s: f64) -> LegTargets {
        if let Some(w) = &mut self.walk {
            let t = w.step(obs, dt_s);
            if w.is_settled() {
                // Start the stand from the walk's final targets, not the measured angles, so the
                // targets continue without a step.
                let mut start = obs.clone();
                start.angle_rad = t.angle_rad;
                self.stand = Some(ReactiveStand::new(&self.cfg, &start));
                self.walk = None;
            }
            return t;
        }
        match &mut self.stand {
            Some(s) => s.step(obs, dt_s),
            None => LegTargets::hold(obs.angle_rad),
        }
    }

    fn status(&self) -> BehaviorStatus {
        self.stand.as_ref().map(|s| s.status()).unwrap_or_default()
    }

    fn set_config(&mut self, cfg: &Config) {
        self.cfg = cfg.clone();
        if let Some(w) = &mut self.walk {
            w.set_config(cfg);
        }
        if let Some(s) = &mut self.stand {
            s.set_config(cfg);
        }
    }

    fn walk_resume(&self) -> Option<WalkResume> {
        self.resume.clone()
    }

    fn is_settled(&self) -> bool {
        self.stand.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::behavior::stand::tests::obs_at;

    fn cfg() -> Config {
        let mut c = Config::default();
        c.reactive_stand.k_mean = 1.0;
        c.reactive_stand.k_diff = 1.0;
        c.reactive_stand.rate_max_rad_s = 0.35;
        c.reactive_stand.deadband_rad_s = 0.0;
        c
    }

    /// Run the stand on a torque signal of time (the plant replaced by a script) for `secs`.
    fn run_script(
        c: &Config,
        secs: f64,
        mut tau: impl FnMut(f64) -> [f64; LEG_COUNT],
    ) -> (ReactiveStand, Vec<[f64; LEG_COUNT]>) {
        run_script_until(c, secs, &mut tau, |_| false)
    }

    fn run_script_until(
        c: &Config,
        secs: f64,
        tau: &mut impl FnMut(f64) -> [f64; LEG_COUNT],
        stop: impl Fn(&ReactiveStand) -> bool,
    ) -> (ReactiveStand, Vec<[f64; LEG_COUNT]>) {
        let dt = 0.005;
        let mut obs = obs_at([0.2; LEG_COUNT]);
        obs.torque_nm = tau(0.0);
        let mut rs = ReactiveStand::new(c, &obs);
        // A scripted torque does not answer the legs' motion: the climb check would read
        // every load change as a climb. These runs see the guard alone.
        rs.climb_check = false;
        let mut targets = Vec::new();
        let mut t = 0.0;
        while t < secs {
            t += dt;
            obs.time_s = t;
            obs.torque_nm = tau(t);
            let out = rs.step(&obs, dt).angle_rad;
            // A perfect servo, one cycle late: the drives are always settled.
            obs.angle_rad = out;
            targets.push(out);
            if stop(&rs) {
                break;
            }
        }
        (rs, targets)
    }

    #[test]
    fn guard_backs_off_when_the_cost_rises_above_its_start() {
        let c = cfg();
        // The legs move (the law at work) but the torques only grow: a plant the gains destabilise.
        let (rs, targets) = run_script(&c, 2.0, |t| [0.3 + 0.4 * t.min(1.0); LEG_COUNT]);
        let b = rs.status().backoff.expect("backed off");
        assert!(b.reason.starts_with("static cost rose"), "{}", b.reason);
        assert!(rs.gain_scale() < 1.0);
        // On its way it had left the best pose, the start (the cost never fell below its
        // value there), and it came back to it; from there the halved gains move it again.
        let far = targets
            .iter()
            .position(|p| (p[0] - 0.2).abs() > 0.05)
            .expect("left the start");
        assert!(
            targets[far..]
                .iter()
                .any(|p| p.iter().all(|x| (x - 0.2).abs() < 0.01)),
            "never back at the start"
        );
    }

    #[test]
    fn guard_returns_to_the_pose_that_had_the_lowest_cost_not_one_a_filter_lag_later() {
        let c = cfg();
        // Which way a positive torque moves the legs.
        let (_, probe) = run_script(&c, 0.1, |_| [0.3; LEG_COUNT]);
        let dir = (probe.last().unwrap()[0] - 0.2).signum();
        // A plant whose torque keeps its sign (the law keeps moving the legs the same way)
        // and is smallest at θ_m, 0.1 rad along the way: the cost falls, passes its minimum
        // and rises past its value at engagement (before the joint limit), and the guard
        // backs off.
        let theta_m = 0.2 + dir * 0.1;
        let angle = std::cell::Cell::new(0.2f64);
        let dt = 0.005;
        let mut obs = obs_at([0.2; LEG_COUNT]);
        let tau = |th: f64| 0.05 + 20.0 * (th - theta_m).powi(2);
        obs.torque_nm = [tau(0.2); LEG_COUNT];
        let mut rs = ReactiveStand::new(&c, &obs);
        // The guard alone: with the climb check the legs turn round at the minimum and the
        // cost never rises (see the climb test).
        rs.climb_check = false;
        let mut t = 0.0;
        while t < 6.0 && rs.status().backoff.is_none() {
            t += dt;
            obs.time_s = t;
            obs.torque_nm = [tau(angle.get()); LEG_COUNT];
            let out = rs.step(&obs, dt).angle_rad;
            obs.angle_rad = out;
            angle.set(out[0]);
        }
        assert!(
            rs.status().backoff.is_some(),
            "the cost rose past its start: θ {} at {t:.2} s, dir {dir}",
            angle.get()
        );
        assert!(
            (angle.get() - theta_m) * dir > 0.05,
            "the legs went well past the minimum: {}",
            angle.get()
        );
        let best = rs.guard.best_rad[0];
        assert!(
            (best - theta_m).abs() < 0.04,
            "best pose {best:.3} rad, the cost's minimum at {theta_m:.3}"
        );
    }

    #[test]
    fn guard_backs_off_on_a_growing_oscillation() {
        let c = cfg();
        // A large load at engagement (so the cost rule stays silent), then leg 0 alone swings
        // with an amplitude growing 1.5× per half-wave (period 0.4 s).
        let first = |rs: &ReactiveStand| rs.status().backoff.is_some();
        let (rs, _) = run_script_until(
            &c,
            3.0,
            &mut |t| {
                if t < 0.01 {
                    return [1.0; LEG_COUNT];
                }
                let mut tau = [0.0; LEG_COUNT];
                tau[0] = 0.3 * 1.5f64.powf(t / 0.2) * (std::f64::consts::TAU * t / 0.4).sin();
                tau
            },
            first,
        );
        let b = rs.status().backoff.expect("backed off");
        assert!(
            b.reason.starts_with("leg 0 torque oscillates"),
            "{}",
            b.reason
        );
    }

    #[test]
    fn guard_stays_quiet_while_the_cost_falls() {
        let c = cfg();
        // A decaying, sign-changing response: what a stable stand does.
        let (rs, _) = run_script(&c, 5.0, |t| {
            let mut tau = [0.0; LEG_COUNT];
            for (k, x) in tau.iter_mut().enumerate() {
                *x = (0.5 + 0.1 * k as f64) * (-t / 0.5).exp() * (std::f64::consts::TAU * t).cos();
            }
            tau
        });
        assert_eq!(rs.status().backoff, None);
        assert_eq!(rs.gain_scale(), 1.0);
    }

    #[test]
    fn a_leg_whose_torque_grows_as_the_law_moves_it_is_turned_round() {
        let c = cfg();
        // The other legs' loads go away at 0.1 s (the descent wins most of the cost); leg 1
        // carries a load that grows as its target moves +θ, while the law (its torque below
        // the others') drives it +θ: followed blindly, the law runs it to the joint limit with
        // its load rising. Its torque is zero at θ = 0.14 rad.
        let zero_at = 0.14;
        let tau1 = |th: f64| -2.0 * (th - zero_at);
        let dt = 0.005;
        let mut obs = obs_at([0.2; LEG_COUNT]);
        obs.torque_nm = [1.0; LEG_COUNT];
        obs.torque_nm[1] = tau1(0.2);
        let mut rs = ReactiveStand::new(&c, &obs);
        let mut highest: f64 = 0.0;
        for i in 0..2000 {
            obs.time_s = i as f64 * dt;
            obs.torque_nm = [if obs.time_s < 0.1 { 1.0 } else { 0.0 }; LEG_COUNT];
            obs.torque_nm[1] = tau1(obs.angle_rad[1]);
            obs.angle_rad = rs.step(&obs, dt).angle_rad;
            highest = highest.max(obs.angle_rad[1]);
        }
        let th = rs.targets()[1];
        assert!(
            (th - zero_at).abs() < 0.02,
            "leg 1 ends at {th:.3} rad, its load vanishes at {zero_at}: {:?}",
            rs.status()
        );
        // Turned round before the end of the range.
        assert!(
            highest < c.robot.joint_limit_rad - 0.01,
            "leg 1 went up to {highest:.3} rad"
        );
        assert!(rs.status().converged, "{:?}", rs.status());
    }

    #[test]
    fn legs_in_the_air_are_left_out_so_the_loaded_legs_are_not_held_by_their_zeros() {
        // The body stands on legs 0–2 (the toy plant of `toy_torque` among them: their mean
        // climbs against the weight, their differences are locked); legs 3–5 hang in the air
        // and read zero whatever they do. Averaged in, their zeros nearly cancel eq. 32 with
        // eq. 33 on the loaded legs (with the default gains ω_k = 0.8·mean − 0.3·τ_k, and
        // mean = τ/2 here: 0.1·τ) and the stand crawls; left out, the three descend at the
        // mean mode's own rate.
        let c = Config::default();
        let (g, kd, eq) = (3.0, 40.0, 0.3);
        let loads = |th: &[f64; LEG_COUNT]| -> [f64; LEG_COUNT] {
            let mean = (th[0] + th[1] + th[2]) / 3.0;
            std::array::from_fn(|k| {
                if k < 3 {
                    g * (eq - mean) + kd * (th[k] - mean)
                } else {
                    0.0
                }
            })
        };
        let dt = 0.005;
        let mut obs = obs_at([0.2; LEG_COUNT]);
        obs.torque_nm = loads(&obs.angle_rad);
        let mut rs = ReactiveStand::new(&c, &obs);
        for i in 0..(4.0 / dt) as usize {
            obs.time_s = i as f64 * dt;
            obs.torque_nm = loads(&obs.angle_rad);
            obs.angle_rad = rs.step(&obs, dt).angle_rad;
        }
        let tau = loads(&obs.angle_rad);
        assert!(
            tau.iter()
                .all(|t| t.abs() < c.reactive_stand.converge_torque_nm),
            "torques {tau:?}, targets {:?}, {:?}",
            rs.targets(),
            rs.status()
        );
        assert!(rs.status().converged, "{:?}", rs.status());
        let unloaded: Vec<bool> = rs.guard.climb.iter().map(|e| e.unloaded).collect();
        assert_eq!(unloaded, [false, false, false, true, true, true]);
    }

    #[test]
    fn after_a_back_off_the_guard_judges_from_the_pose_it_returned_to() {
        let c = cfg();
        // The cost falls from its start, then the load jumps (the body shifted on the ground)
        // and stays, whatever the legs do: the best pose is no longer cheap. One back-off is
        // right; backing off again and again toward that stale pose is not.
        let (rs, _) = run_script(&c, 6.0, |t| {
            if t < 0.5 {
                [1.0; LEG_COUNT]
            } else if t < 2.0 {
                // Low, but above the convergence threshold: the engagement goes on.
                [0.15; LEG_COUNT]
            } else {
                [0.9; LEG_COUNT]
            }
        });
        let b = rs.status().backoff.expect("the jump backs off once");
        assert!(b.count <= 2, "{} back-offs: {}", b.count, b.reason);
    }

    #[test]
    fn mean_term_moves_with_the_motor_torque() {
        let c = cfg();
        // All legs push −θ equally (nose-up slope: motors push the toes back/downhill).
        let w = ReactiveStand::law(&c.reactive_stand, &[-0.2; 6], &[true; 6]);
        for x in w {
            assert!((x - (-0.2)).abs() < 1e-12, "{w:?}");
        }
        let w = ReactiveStand::law(&c.reactive_stand, &[0.1; 6], &[true; 6]);
        assert!(w.iter().all(|x| (x - 0.1).abs() < 1e-12));
    }

    #[test]
    fn difference_term_relaxes_the_leg_that_fights() {
        let c = cfg();
        // Zero mean; leg 2 pushes +θ harder than the rest, leg 5 pushes −θ.
        let tau = [0.0, 0.0, 0.3, 0.0, 0.0, -0.3];
        let w = ReactiveStand::law(&c.reactive_stand, &tau, &[true; 6]);
        // τ_2 − mean(others) = 0.3 − (−0.3/5) = 0.36 → ω = −0.36 → saturated −0.35.
        assert!((w[2] - (-0.35)).abs() < 1e-12, "{w:?}");
        assert!((w[5] - 0.35).abs() < 1e-12, "{w:?}");
        // Others: τ_k − mean(others) = 0 − 0/5 = 0.
        for k in [0, 1, 3, 4] {
            assert!(w[k].abs() < 1e-12, "{w:?}");
        }
        // Unsaturated value: κ_d·(τ_k − mean of the other five).
        let tau = [0.1, 0.0, 0.0, 0.0, 0.0, 0.0];
        let w = ReactiveStand::law(&c.reactive_stand, &tau, &[true; 6]);
        let expect0 = 1.0 * 0.1 / 6.0 - 1.0 * 0.1;
        let expect1 = 1.0 * 0.1 / 6.0 + 1.0 * 0.1 / 5.0;
        assert!((w[0] - expect0).abs() < 1e-12 && (w[1] - expect1).abs() < 1e-12);
    }

    #[test]
    fn saturation_and_offline_legs() {
        let c = cfg();
        let w = ReactiveStand::law(&c.reactive_stand, &[5.0; 6], &[true; 6]);
        assert!(w.iter().all(|x| (*x - 0.35).abs() < 1e-12));
        let w = ReactiveStand::law(&c.reactive_stand, &[-5.0; 6], &[true; 6]);
        assert!(w.iter().all(|x| (*x + 0.35).abs() < 1e-12));
        // An offline leg neither moves nor counts in the means.
        let mut online = [true; 6];
        online[3] = false;
        let tau = [0.1, 0.1, 0.1, 9.0, 0.1, 0.1];
        let w = ReactiveStand::law(&c.reactive_stand, &tau, &online);
        assert_eq!(w[3], 0.0);
        for k in [0, 1, 2, 4, 5] {
            assert!((w[k] - 0.1).abs() < 1e-12, "{w:?}");
        }
    }

    #[test]
    fn deadband_holds_small_rates() {
        let mut c = cfg();
        c.reactive_stand.deadband_rad_s = 0.05;
        let w = ReactiveStand::law(&c.reactive_stand, &[0.02; 6], &[true; 6]);
        assert_eq!(w, [0.0; 6]);
    }

    /// A toy quasi-static plant with the paper's structure: the mean of the targets moves freely
    /// against a gravity-like load (torque G·(eq − mean), which the mean term must climb), the
    /// differences are locked (a leg commanded ahead of the others pushes harder:
    /// K_d·(θ*_k − mean), eq. 27). The law must bring every torque to 0, monotonically.
    fn toy_torque(t: &[f64; 6], eq: f64) -> [f64; 6] {
        let (g, kd) = (3.0, 40.0);
        let mean = t.iter().sum::<f64>() / 6.0;
        std::array::from_fn(|k| g * (eq - mean) + kd * (t[k] - mean))
    }

    fn toy_run(c: &Config, start: [f64; 6], eq: f64, secs: f64) -> (ReactiveStand, Vec<f64>) {
        let mut obs = obs_at(start);
        obs.torque_nm = toy_torque(&start, eq);
        let mut b = ReactiveStand::new(c, &obs);
        let dt = 0.005;
        let mut cost = Vec::new();
        for i in 0..(secs / dt) as usize {
            obs.time_s = i as f64 * dt;
            obs.torque_nm = toy_torque(&b.targets(), eq);
            obs.angle_rad = b.targets();
            b.step(&obs, dt);
            cost.push(obs.torque_nm.iter().map(|t| t * t).sum());
        }
        (b, cost)
    }

    #[test]
    fn converges_on_a_toy_plant_and_reports_it() {
        let c = cfg();
        let start = [0.0, 0.02, -0.03, 0.01, 0.0, 0.04];
        let (b, cost) = toy_run(&c, start, 0.3, 6.0);
        let t = b.targets();
        for k in 0..6 {
            assert!((t[k] - 0.3).abs() < 0.05, "{t:?}");
        }
        assert!(
            cost.last().copied().unwrap_or(1.0) < 0.01 * cost[0],
            "{:?}",
            cost.last()
        );
        let s = b.status();
        assert!(s.converged, "{s:?}");
        let ct = s.converge_time_s.unwrap_or(f64::INFINITY);
        assert!(ct > c.reactive_stand.converge_hold_s && ct < 5.0, "{ct}");
        assert_eq!(s.reengagements, 0);
        // Held still once converged.
        assert!(b.rates_rad_s().iter().all(|w| *w == 0.0));
    }

    #[test]
    fn does_not_converge_before_the_drives_have_settled_on_their_targets() {
        // Torques already below the threshold, but leg 2 still 2 mrad short of its target: a
        // soft drive whose integrator will add ≈ κ_b·L²·2 mrad ≈ 0.23 N·m as it winds that out.
        let c = cfg();
        let mut obs = obs_at([0.0; LEG_COUNT]);
        obs.torque_nm = [0.01; LEG_COUNT];
        let mut rs = ReactiveStand::new(&c, &obs);
        let dt = 0.005;
        let lag = [0.0, 0.0, 0.002, 0.0, 0.0, 0.0];
        for i in 0..400 {
            obs.time_s = i as f64 * dt;
            let t = rs.step(&obs, dt).angle_rad;
            obs.angle_rad = std::array::from_fn(|k| t[k] - lag[k]);
        }
        assert!(!rs.status().converged, "converged on the early torque");
        // Once the leg reaches its target, the stand converges after the hold.
        for i in 400..600 {
            obs.time_s = i as f64 * dt;
            obs.angle_rad = rs.step(&obs, dt).angle_rad;
        }
        assert!(rs.status().converged);
    }

    #[test]
    fn only_the_difference_part_of_the_rates_is_fed_forward() {
        let online = [true, true, true, true, false, true];
        let rates = [0.3, 0.1, 0.2, 0.2, 0.9, 0.2];
        let ff = feedforward_rad_s(&rates, &online);
        // Mean of the online rates is 0.2: removed; the offline leg gets none.
        let want = [0.1, -0.1, 0.0, 0.0, 0.0, 0.0];
        for k in 0..6 {
            assert!((ff[k] - want[k]).abs() < 1e-12, "{ff:?}");
        }
        // A pure mean motion (all legs together) is sent as positions only.
        assert!(
            feedforward_rad_s(&[0.3; 6], &[true; 6])
                .iter()
                .all(|v| v.abs() < 1e-12)
        );
        assert_eq!(feedforward_rad_s(&rates, &[false; 6]), [0.0; 6]);
    }

    #[test]
    fn wrong_signs_diverge_on_the_toy_plant() {
        // The toy plant is only a useful check if it rejects the flipped signs.
        let start = [0.0, 0.02, -0.03, 0.01, 0.0, 0.04];
        let mut c = cfg();
        c.reactive_stand.k_mean = -1.0;
        let (b, _) = toy_run(&c, start, 0.3, 6.0);
        assert!(b.targets().iter().sum::<f64>() / 6.0 < 0.0);
        let mut c = cfg();
        c.reactive_stand.k_diff = -1.0;
        let (_, cost) = toy_run(&c, start, 0.3, 6.0);
        assert!(cost.last().copied().unwrap_or(0.0) > 0.5 * cost[0]);
    }

    #[test]
    fn joint_limit_is_respected() {
        let c = cfg();
        let lim = c.robot.joint_limit_rad;
        for eq in [1.2, -1.2] {
            // Equilibrium beyond the range: legs stop at the limit, converged as stalled.
            let (b, _) = toy_run(&c, [0.0; 6], eq, 8.0);
            for t in b.targets() {
                assert!(t.abs() <= lim + 1e-12, "{t}");
                assert!((t - lim * eq.signum()).abs() < 1e-6, "{t}");
            }
            assert!(
                b.status().converged,
                "stalled at the limit counts as converged"
            );
        }
    }

    #[test]
    fn start_outside_the_range_is_brought_in_at_the_rate_limit() {
        let c = cfg();
        let mut obs = obs_at([0.9; 6]);
        obs.torque_nm = [0.0; 6];
        let mut b = ReactiveStand::new(&c, &obs);
        let out = b.step(&obs, 0.005);
        let step = c.reactive_stand.rate_max_rad_s * 0.005;
        for a in out.angle_rad {
            assert!((a - (0.9 - step)).abs() < 1e-12, "{out:?}");
        }
        for _ in 0..2000 {
            b.step(&obs, 0.005);
        }
        for a in b.targets() {
            assert!((a - c.robot.joint_limit_rad).abs() < 1e-9);
        }
    }

    #[test]
    fn range_is_centred_on_the_nearest_turn_after_walking() {
        let c = cfg();
        let tau = std::f64::consts::TAU;
        let mut obs = obs_at([-2.0 * tau + 0.1; 6]);
        obs.torque_nm = [-5.0; 6];
        let mut b = ReactiveStand::new(&c, &obs);
        for _ in 0..1000 {
            b.step(&obs, 0.005);
        }
        for a in b.targets() {
            assert!(
                (a - (-2.0 * tau - c.robot.joint_limit_rad)).abs() < 1e-9,
                "{a}"
            );
        }
    }

    #[test]
    fn reengages_after_a_disturbance() {
        let c = cfg();
        let dt = 0.005;
        let mut obs = obs_at([0.0; 6]);
        obs.torque_nm = [0.01; 6];
        let mut b = ReactiveStand::new(&c, &obs);
        for _ in 0..400 {
            obs.angle_rad = b.step(&obs, dt).angle_rad;
        }
        assert!(b.status().converged);
        let held = b.targets();
        // Small noise below the re-engage threshold: nothing moves.
        for i in 0..400 {
            obs.torque_nm = [if i % 2 == 0 { 0.1 } else { -0.1 }; 6];
            let out = b.step(&obs, dt);
            assert_eq!(out.angle_rad, held);
        }
        assert!(b.status().converged);
        // A push: leg 1 now carries 1 N·m.
        obs.torque_nm = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0];
        for _ in 0..40 {
            obs.angle_rad = b.step(&obs, dt).angle_rad;
        }
        let s = b.status();
        assert!(!s.converged && s.reengagements == 1, "{s:?}");
        assert!(b.targets()[1] != held[1]);
        // Disturbance gone (and the servo on its targets) → converges again.
        obs.torque_nm = [0.0; 6];
        for _ in 0..400 {
            obs.angle_rad = b.step(&obs, dt).angle_rad;
        }
        let s = b.status();
        assert!(s.converged && s.reengagements == 1, "{s:?}");
    }

    #[test]
    fn live_retune_takes_effect() {
        let mut c = cfg();
        let mut obs = obs_at([0.0; 6]);
        obs.torque_nm = [-0.1; 6];
        let mut b = ReactiveStand::new(&c, &obs);
        b.step(&obs, 0.005);
        let r1 = b.rates_rad_s()[0];
        c.reactive_stand.k_mean = 2.0;
        b.set_config(&c);
        b.step(&obs, 0.005);
        let r2 = b.rates_rad_s()[0];
        assert!(
            (r1 + 0.1).abs() < 1e-9 && (r2 + 0.2).abs() < 1e-9,
            "{r1} {r2}"
        );
    }
}
