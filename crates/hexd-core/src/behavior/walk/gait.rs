//! The walk's bookkeeping behind [`Behavior::step`]: the gait phases and drive gains, the
//! clock's command and acceleration bound, each leg's phase, sweep and extension, and the
//! smooth start and stop (the walk's module doc, "Smooth start and stop").

use super::*;

impl Walk {
    /// Per-leg phases for the gains: a leg not on a running clock stands (stance gains); a leg
    /// in the last `walk.landing_fraction` of its flight lands.
    pub(super) fn gain_phases(&self) -> [GaitPhase; LEG_COUNT] {
        match self.mode {
            Mode::Running | Mode::Stopping(_) => std::array::from_fn(|k| {
                let (p, d, _) = self.leg_clock(k, self.clock);
                let f = p - p.floor();
                // Flight progress 0 → 1 in the leg's own direction of motion along its clock.
                let g = (f - d) / (1.0 - d);
                let g = if self.dir * self.backoff_sign() * self.leg_dir(k) < 0.0 {
                    1.0 - g
                } else {
                    g
                };
                if f < d {
                    GaitPhase::Stance
                } else if g >= 1.0 - self.cfg.landing_fraction {
                    GaitPhase::Landing
                } else {
                    GaitPhase::Flight
                }
            }),
            _ => [GaitPhase::Stance; LEG_COUNT],
        }
    }

    /// Compliant tracking: bound a stalled leg's demand (after the clock targets are set).
    pub(super) fn shape(&mut self, obs: &Observation, dt_s: f64) {
        let phases = self.gain_phases();
        let gains: [f64; LEG_COUNT] =
            std::array::from_fn(|k| compliance::walk_gains(&self.root, phases[k]).pos_gain);
        let motion_sign = self.motion_signs();
        if let Some(g) = &mut self.guard {
            let in_stance = phases.map(|p| p == GaitPhase::Stance);
            g.apply(obs, &mut self.last, &gains, &motion_sign, &in_stance, dt_s);
            for (w, s) in self.wrap_rad.iter_mut().zip(g.take_skips_rad()) {
                *w += s;
            }
        }
    }

    /// The legs' motion along their clocks: θ decreases while the clock runs forward (and
    /// increases while the back-off runs it backward).
    fn motion_signs(&self) -> [f64; LEG_COUNT] {
        let clock_sign = if self.nu_hz != 0.0 {
            -self.nu_hz.signum()
        } else {
            -self.dir
        };
        let b = self.backoff_sign();
        std::array::from_fn(|k| clock_sign * b * self.leg_dir(k))
    }

    /// −1 while the back-off runs the clock backward, else 1.
    fn backoff_sign(&self) -> f64 {
        if self.backoff.factor() < 0.0 {
            -1.0
        } else {
            1.0
        }
    }

    /// The back-off's clock factor for this cycle (`running`: the clock runs in the commanded
    /// gait; else it walks forward and forgets). Where the factor changes sign the legs' motion
    /// along their clocks turns round, and the stall guard moves the clock copies of the legs
    /// that wait ([`StallGuard::turn_round`]). The stiff walk has no back-off.
    pub(super) fn set_backoff(&mut self, running: bool, dt_s: f64) {
        let old_sign = self.motion_signs();
        let before = self.backoff_sign();
        let Some(g) = &mut self.guard else {
            return;
        };
        if running {
            let rate_hz = self.nu_hz * g.clock_factor() * self.tilt_factor;
            let yielding = g.yielding();
            self.backoff.update(&self.cfg, &yielding, rate_hz, dt_s);
        } else {
            self.backoff.reset();
        }
        if (self.backoff.factor() < 0.0) != (before < 0.0) {
            let shifts = g.turn_round(&old_sign);
            for (w, s) in self.wrap_rad.iter_mut().zip(shifts) {
                *w += s;
            }
        }
    }

    /// Clock-rate factor of a stalled leg (1 without compliant tracking).
    pub(super) fn stall_factor(&self) -> f64 {
        self.guard.as_ref().map_or(1.0, StallGuard::clock_factor)
    }

    /// Clock acceleration bound, cycles/s².
    pub(super) fn accel(&self) -> f64 {
        (1.0 / self.cfg.period_s) / self.cfg.ramp_s
    }

    /// The gait the command asks for: `Some(false)` walk, `Some(true)` turn in place, `None`
    /// stand still.
    pub(super) fn wanted_gait(&self) -> Option<bool> {
        if self.cmd_speed != 0.0 {
            Some(false)
        } else if self.cmd_turn != 0.0 {
            Some(true)
        } else {
            None
        }
    }

    /// The command that sets the clock's rate in the running gait: speed, or turn in place.
    pub(super) fn clock_command(&self) -> f64 {
        if self.spin {
            self.cmd_turn
        } else {
            self.cmd_speed
        }
    }

    /// Leg k's clock runs backward (the left legs while turning in place).
    fn mirrored(&self, leg: usize) -> bool {
        self.spin && is_left(leg)
    }

    /// Sign of leg k's phase rate relative to the clock's.
    fn leg_dir(&self, leg: usize) -> f64 {
        if self.mirrored(leg) { -1.0 } else { 1.0 }
    }

    /// Leg k's phase at clock phase `clock`, cycles.
    fn leg_phase(&self, leg: usize, clock: f64) -> f64 {
        if self.mirrored(leg) {
            self.cfg.duty - clock + tripod_phase(leg)
        } else {
            clock + tripod_phase(leg)
        }
    }

    /// Leg k's stance extension, cycles: the reactive walk's `share` law lengthens a leg's
    /// stance by this (half before, half after the nominal stance); 0 while turning in place
    /// and for the plain walk.
    pub(super) fn extension_of(&self, leg: usize) -> f64 {
        if self.spin {
            return 0.0;
        }
        self.adapter.as_ref().map_or(0.0, |a| a.extensions()[leg])
    }

    /// Leg k's clock at clock phase `clock`: its phase, duty and sweep with its stance
    /// extension e (duty d + e, the phase shifted by e/2 so the stance stays centred on φ_0, the
    /// sweep widened by (d + e)/d so the stance speed φ_s/d, and with it the angle at every
    /// point of the nominal stance, is unchanged).
    fn leg_clock(&self, leg: usize, clock: f64) -> (f64, f64, f64) {
        extended_clock(
            self.leg_phase(leg, clock),
            self.cfg.duty,
            self.sweep_of(leg),
            self.extension_of(leg),
        )
    }

    pub(super) fn sweep_of(&self, leg: usize) -> f64 {
        if self.spin {
            return self
                .cfg
                .turn_in_place_sweep_rad
                .clamp(0.0, std::f64::consts::PI);
        }
        let g = self.cfg.turn_gain * self.turn;
        let s = if is_left(leg) { 1.0 - g } else { 1.0 + g };
        (self.cfg.sweep_rad * s).clamp(0.0, std::f64::consts::PI)
    }

    pub(super) fn offsets(&self) -> [f64; LEG_COUNT] {
        self.adapter
            .as_ref()
            .map(|a| a.offsets())
            .unwrap_or_default()
    }

    /// Leg angles on the clock at phase `clock` (with the current sweep/offsets) and their
    /// velocities for clock rate `nu_hz`.
    pub(super) fn clock_targets(
        &self,
        clock: f64,
        nu_hz: f64,
        offset_rate: &[f64; LEG_COUNT],
    ) -> LegTargets {
        let offs = self.offsets();
        let turn_rate = if self.spin {
            0.0
        } else {
            self.cfg.sweep_rad * self.cfg.turn_gain * self.turn_rate
        };
        let mut out = LegTargets::hold([0.0; LEG_COUNT]);
        for k in 0..LEG_COUNT {
            let (p, duty, sweep) = self.leg_clock(k, clock);
            let (a, d_dp, d_ds) = clock_angle_smooth(
                p,
                duty,
                sweep,
                self.cfg.offset_rad + offs[k],
                self.cfg.corner_fraction,
            );
            out.angle_rad[k] = a + self.wrap_rad[k];
            let side = if is_left(k) { -1.0 } else { 1.0 };
            out.velocity_rad_s[k] =
                d_dp * nu_hz * self.leg_dir(k) + d_ds * side * turn_rate + offset_rate[k];
        }
        out
    }

    /// The clock phase at which the walk starts: tripod {0,2,4} in mid-stance.
    fn start_phase(&self) -> f64 {
        self.cfg.duty / 2.0
    }

    pub(super) fn begin_start(&mut self, dir: f64) {
        self.dir = dir;
        self.clock = self.start_phase();
        self.nu_hz = 0.0;
        self.wrap_rad = [0.0; LEG_COUNT];
        let raw = self.clock_targets(self.clock, 0.0, &[0.0; LEG_COUNT]);
        // Pick each leg's copy of its clock angle in the recirculation direction (a leg already
        // there moves at most a margin backward, never a full turn).
        let margin = 0.5;
        let mut end = [0.0; LEG_COUNT];
        for k in 0..LEG_COUNT {
            let from = self.pose_rad[k];
            let a = raw.angle_rad[k];
            let m = if dir * self.leg_dir(k) > 0.0 {
                // a + 2πm ∈ (from − 2π + margin, from + margin]
                ((from + margin - a) / TAU).floor()
            } else {
                // a + 2πm ∈ [from − margin, from + 2π − margin)
                ((from - margin - a) / TAU).ceil()
            };
            self.wrap_rad[k] = TAU * m;
            end[k] = a + TAU * m;
        }
        self.mode = Mode::Starting(Ramp6::new(self.pose_rad, end, self.cfg.ramp_s));
    }

    /// Next phase ≥ `from` (dir > 0) or ≤ `from` (dir < 0) where one tripod is in mid-stance.
    pub(super) fn stop_point(&self, from: f64, dir: f64) -> f64 {
        let base = self.cfg.duty / 2.0;
        let x = (from - base) / 0.5;
        let n = if dir >= 0.0 {
            (x - 1e-9).ceil()
        } else {
            (x + 1e-9).floor()
        };
        base + 0.5 * n
    }

    pub(super) fn begin_finish(&mut self) {
        let dir = self.dir;
        self.nu_hz = 0.0;
        let now = self.clock_targets(self.clock, 0.0, &[0.0; LEG_COUNT]);
        let offs = self.offsets();
        let mut end = now.angle_rad;
        for (k, e) in end.iter_mut().enumerate() {
            let (pk, duty, sweep) = self.leg_clock(k, self.clock);
            if !in_stance(pk, duty) {
                // Continue along the clock to this leg's next mid-stance.
                let target_p = pk + 0.5 * dir * self.leg_dir(k);
                let (a, _, _) = clock_angle_smooth(
                    target_p,
                    duty,
                    sweep,
                    self.cfg.offset_rad + offs[k],
                    self.cfg.corner_fraction,
                );
                *e = a + self.wrap_rad[k];
            }
        }
        self.mode = Mode::Finishing(Ramp6::new(now.angle_rad, end, self.cfg.ramp_s));
    }

    /// Per-leg stance flags for the current clock (false when not running).
    pub(super) fn stance_flags(&self) -> [bool; LEG_COUNT] {
        match self.mode {
            Mode::Running | Mode::Stopping(_) => std::array::from_fn(|k| {
                let (p, duty, _) = self.leg_clock(k, self.clock);
                in_stance(p, duty)
            }),
            _ => [false; LEG_COUNT],
        }
    }

    /// The turn ramps towards the command, scaled by the tilt guard's factor: a body the guard
    /// slows for its pitch or roll is not also steered (a differential stride on a block's
    /// edge loads one side's legs and rolls the body off them).
    pub(super) fn ramp_turn(&mut self, dt_s: f64) {
        let step = dt_s / self.cfg.ramp_s;
        let want = self.cmd_turn * self.tilt_factor.clamp(0.0, 1.0);
        let d = (want - self.turn).clamp(-step, step);
        self.turn += d;
        self.turn_rate = if dt_s > 0.0 { d / dt_s } else { 0.0 };
    }
}
