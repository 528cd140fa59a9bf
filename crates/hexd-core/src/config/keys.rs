//! Every config key, declared once: its doc, type, default and, where it has them, its unit,
//! range and live parameter (see [`super::declare`] for the form). Everything else about a key
//! comes from here: the section structs and their `Default`, the range table
//! ([`NUMERIC_KEYS`]), the MAVLink/HTTP parameters ([`LIVE_KEYS`], [`crate::params`]),
//! `config/xrhex.toml` and the key table of docs/configuration.md ([`super::generate`]).
//!
//! The sections are in the order of the shipped file. Adding a key is one declaration here
//! (and its use); what a range cannot say (relations between keys) is in [`super::validate`].

// The bounds are decimals as the config file documents them (3.1415, 0.5236), not π or π/6.
#![allow(clippy::approx_constant)]

use super::declare::{KeyDoc, LiveKey, NumericKey, SectionDoc, ShowNumber};
use super::{Config, LEG_COUNT};
use serde::{Deserialize, Serialize};

config_keys! {

    /// Rigid-body and leg geometry (X-RHex-like defaults).
    table [robot] RobotConfig {
        /// Display name.
        name: String = "X-RHex".into();
        /// Total mass, kg.
        mass_kg: f64 = 9.0, unit "kg", range [0.5, 100.0];
        /// Body box length along x, m.
        body_length_m: f64 = 0.57, unit "m", range [0.05, 3.0];
        /// Body box width along y, m.
        body_width_m: f64 = 0.39, unit "m", range [0.05, 3.0];
        /// Body box height along z, m. Hips sit at the box centre; the belly is half of this below.
        body_height_m: f64 = 0.075, unit "m", range [0.01, 1.0];
        /// Hip-to-toe length of the unloaded (virtual) leg, m.
        leg_length_m: f64 = 0.17, unit "m", range [0.02, 1.0];
        /// Radial spring stiffness of one leg, N/m.
        leg_stiffness_n_per_m: f64 = 1400.0, unit "N/m", range [10.0, 1e6];
        /// Radial damping of one leg, N·s/m.
        leg_damping_n_s_per_m: f64 = 30.0, unit "N·s/m", range [0.0, 1e4];
        /// Bending (tangential) stiffness of one leg at the toe, N/m: compliant legs bend a little.
        leg_bending_stiffness_n_per_m: f64 = 4000.0, unit "N/m", range [10.0, 1e6];
        /// Leg mass moment of inertia about the hip, kg·m² (adds to the reflected rotor inertia).
        leg_inertia_kg_m2: f64 = 0.0005, unit "kg·m²", range [0.0, 1.0];
        /// Standing joint range U = [−limit, +limit], rad (paper: 30°). At most 30°.
        joint_limit_rad: f64 = 30f64.to_radians(), unit "rad", range [1e-3, 0.52359878];
        /// Gravitational acceleration, m/s².
        gravity_m_s2: f64 = 9.81, unit "m/s²", range [1.0, 30.0];
    }

    /// One leg: where its hip is, which CAN node drives it and which way the motor turns.
    /// Exactly six, in the leg order used everywhere: 0 left-front, 1 left-middle, 2 left-rear,
    /// 3 right-front, 4 right-middle, 5 right-rear. Body frame: x forward, y left, z up; hips at
    /// z = 0 (X-RHex-like: x = +0.20 / 0 / −0.20 m, y = ±0.22 m). A leg may name its CAN bus
    /// (one bus per side for faster loops); every bus has its own transport, reconnect and load
    /// budget at `can.bitrate`, and node ids stay unique across buses.
    array [legs] LegConfig {
        /// Name used in telemetry, e.g. `left_front`.
        name: String;
        /// Hip position along body x (forward), m.
        hip_x_m: f64, unit "m";
        /// Hip position along body y (left), m.
        hip_y_m: f64, unit "m";
        /// ODrive CANSimple node id, 0..=62, unique.
        node_id: u8;
        /// +1 if positive motor turns swing the toe forward, −1 if backward (mirror-mounted motors).
        direction: i8;
        /// Name of the CAN bus this leg's drive is on (a channel such as `can1`: the bus is
        /// `can.interface` with its channel replaced, see `Config::buses`); unset: the bus of
        /// `can.interface` itself. Robots with more motors or faster loops split their legs across
        /// buses (one per side is common), each with its own transport, reconnect and budget.
        bus: Option<String>, example r#""can1""#;
    }

    /// Hip motor and gearbox, like a Maxon EC-45 flat with a 28:1 gearbox.
    table [motor] MotorConfig {
        /// Motor torque constant Kt, N·m/A (at the motor shaft).
        torque_constant_nm_per_a: f64 = 0.0475, unit "N·m/A", range [0.001, 10.0];
        /// Phase resistance R, Ω. Static cost: copper_loss_w = Iq²·R.
        phase_resistance_ohm: f64 = 3.38, unit "Ω", range [0.001, 100.0];
        /// Gear ratio N (motor turns per leg turn).
        gear_ratio: f64 = 28.0, range [1.0, 1000.0];
        /// Rotor inertia at the motor shaft, kg·m² (reflected to the leg by N²).
        rotor_inertia_kg_m2: f64 = 1.81e-5, unit "kg·m²", range [1e-9, 0.01];
        /// Viscous friction at the leg (output side), N·m·s/rad.
        viscous_damping_nm_s_per_rad: f64 = 0.02, unit "N·m·s/rad", range [0.0, 10.0];
        /// Thermal resistance winding → housing, K/W.
        winding_to_housing_k_per_w: f64 = 4.5, unit "K/W", range [0.01, 100.0];
        /// Thermal time constant of the winding, s.
        winding_time_constant_s: f64 = 16.6, unit "s", range [0.1, 1e4];
        /// Thermal resistance housing → ambient, K/W.
        housing_to_ambient_k_per_w: f64 = 4.25, unit "K/W", range [0.01, 100.0];
        /// Thermal time constant of the housing, s.
        housing_time_constant_s: f64 = 212.0, unit "s", range [1.0, 1e5];
        /// Maximum permissible winding temperature, °C.
        max_temp_c: f64 = 125.0, unit "°C", range [40.0, 200.0];
        /// Ambient temperature, °C (thermal-model start and sink).
        ambient_temp_c: f64 = 25.0, unit "°C", range [-60.0, 80.0];
        /// Nominal battery bus voltage, V.
        bus_voltage_v: f64 = 24.0, unit "V", range [1.0, 100.0];
    }

    /// The CAN bus to the drives.
    table [can] CanConfig {
        /// `"sim"`, `"socketcan:can0"` or `"socketcand://HOST:PORT/can0"`: the bus of every leg
        /// that names none (`legs[k].bus`), and the kind and host of the buses the others name.
        interface: String = "sim".into();
        /// Bus bitrate, bit/s (for the bus-load budget; the interface itself is set up by the OS).
        bitrate: u32 = 1_000_000, unit "bit/s", range [10_000, 1_000_000];
        /// An axis whose heartbeat is older than this is offline, ms.
        drive_timeout_ms: u64 = 250, unit "ms", range [1, 60_000];
        /// Rate of the drives' cyclic Get_Encoder_Estimates and Get_Iq messages (what the loop
        /// reads every cycle), Hz; 0 = the control rate.
        feedback_rate_hz: f64 = 0.0, unit "Hz", range [0.0, 2000.0];
        /// Rate of the drives' Heartbeat, Get_Temperature, Get_Bus_Voltage_Current and Get_Torques
        /// messages, Hz (`drive::budget` says which message feeds what).
        slow_feedback_rate_hz: f64 = 10.0, unit "Hz", range [0.5, 100.0];
        /// socketcand: first reconnect delay, ms (doubles up to `reconnect_max_ms`).
        reconnect_min_ms: u64 = 100, unit "ms", range [1, 60_000];
        /// socketcand: longest reconnect delay, ms.
        reconnect_max_ms: u64 = 2000, unit "ms", range [1, 600_000];
    }

    /// Drive (ODrive axis) settings that hexd writes at set-up, as on a real robot.
    table [drive] DriveConfig {
        /// Position gain, (turn/s)/turn.
        pos_gain: f64 = 20.0, unit "(turn/s)/turn", range [0.01, 1000.0];
        /// Velocity gain, N·m/(turn/s) at the motor.
        vel_gain: f64 = 0.02, unit "N·m/(turn/s)", range [1e-5, 10.0];
        /// Velocity integrator gain, N·m/turn at the motor.
        vel_integrator_gain: f64 = 0.1, unit "N·m/turn", range [0.0, 100.0];
        /// Velocity limit, motor turns/s. The firmware default (2 turns/s) is far too slow to stand.
        vel_limit_turns_s: f64 = 120.0, unit "turns/s", range [0.1, 1000.0];
        /// Current limit, A.
        current_limit_a: f64 = 10.0, unit "A", range [0.1, 60.0];
    }

    /// The control loop.
    table [control] ControlConfig {
        /// Loop rate, Hz.
        rate_hz: f64 = 200.0, unit "Hz", range [1.0, 2000.0];
        /// Capacity of the operator command queue.
        command_queue: usize = 64, unit "commands", range [1, 4096];
        /// SCHED_FIFO priority of the control thread (1–99), or 0 for the normal scheduler. On the
        /// robot a real-time priority keeps other processes from delaying a cycle; it needs
        /// CAP_SYS_NICE or an `rtprio` limit, and without them hexd warns and runs normally.
        realtime_priority: u8 = 0, range [0, 99];
    }

    /// Sit: body on the ground, legs folded.
    table [sit] SitConfig {
        /// Folded leg angle, rad (toes up off the ground, belly down).
        angle_rad: f64 = 1.6, unit "rad", range [-3.1415, 3.1415];
        /// Time to fold the legs from wherever they are, s.
        duration_s: f64 = 1.5, unit "s", range [0.05, 60.0];
    }

    /// Open-loop stand (the paper's "normal" baseline).
    table [stand] StandConfig {
        /// The open-loop stand's target leg angle, for every leg.
        angle_rad: f64 = 0.0, unit "rad", range [-0.5236, 0.5236], live [13, "STAND_ANGLE"];
        /// The open-loop stand's time to reach it from the current pose.
        duration_s: f64 = 1.5, unit "s", range [0.05, 60.0], live [14, "STAND_TIME"];
        /// The ramp slows while a leg lags its target by more than this and stops at twice it, rad
        /// (0: never wait). A leg short of torque (a steep slope, a low battery) then lifts its
        /// corner with the others instead of leaving it behind while they tip the body over it.
        wait_lag_rad: f64 = 0.15, unit "rad", range [0.0, 1.0];
    }

    /// Reactive stand (paper eqs. 32–34).
    table [reactive_stand] ReactiveStandConfig {
        /// κ_m: the reactive stand's mean-torque gain.
        k_mean: f64 = 0.5, unit "(rad/s)/(N·m)", range [0.0, 10.0], live [0, "RS_K_MEAN"];
        /// κ_d: the reactive stand's difference-torque gain. The defaults of κ_m and κ_d sit at no more
        /// than half of the linearised stability limit with two cycles of delay and below the
        /// worst corner of the randomised-plant box at three cycles (`hexd bench analysis`,
        /// `crate::model::stability`): the difference mode pushes against the stiff bending of a
        /// pinned leg and limits κ_d; the mean mode is limited by the servo's error torque.
        k_diff: f64 = 0.25, unit "(rad/s)/(N·m)", range [0.0, 10.0], live [1, "RS_K_DIFF"];
        /// κ_σ: the reactive stand's per-leg rate limit.
        rate_max_rad_s: f64 = 0.35, unit "rad/s", range [0.001, 10.0], live [2, "RS_RATE_MAX"];
        /// Time constant of the reactive stand's low-pass filter on the measured torques.
        filter_tau_s: f64 = 0.05, unit "s", range [0.001, 10.0], live [3, "RS_FILT_TAU"];
        /// Convergence threshold: the reactive stand has converged when every filtered |τ_k| (at the
        /// leg) is below this …
        converge_torque_nm: f64 = 0.05, unit "N·m", range [0.001, 10.0], live [4, "RS_CONV_TQ"];
        /// … for this long, s.
        converge_hold_s: f64 = 0.5, unit "s", range [0.0, 60.0];
        /// Re-engagement threshold: after convergence, the reactive stand re-engages when any
        /// filtered |τ_k| exceeds this.
        reengage_torque_nm: f64 = 0.2, unit "N·m", range [0.002, 20.0], live [5, "RS_REENG_TQ"];
        /// Dead band on the commanded rate: below this the legs hold still, rad/s (prevents dither).
        deadband_rad_s: f64 = 0.0, unit "rad/s", range [0.0, 1.0];
        /// The guard: the reactive stand never ends above where it began. It keeps the lowest-cost
        /// pose it has seen; when the filtered static cost Σ τ² rises above its value at
        /// engagement, or climbs back more than half of what the stand has won since, or a leg's
        /// torque oscillates with growing amplitude, it returns to that pose, halves its gains for
        /// the rest of the engagement and raises "reactive stand backed off: …" on both links;
        /// once back there it judges from the cost of that pose.
        ///
        /// Guard: time constant of the low-pass filter on the static cost Σ τ_k², s (slower than the
        /// torque filter, so one noisy cycle cannot trip it).
        guard_filter_tau_s: f64 = 1.0, unit "s", range [0.001, 10.0];
        /// Guard: back off when the filtered cost exceeds its value at engagement by this fraction …
        guard_rise_fraction: f64 = 0.1, range [0.0, 10.0];
        /// … (plus the noise floor n·`converge_torque_nm`²) for this long, s.
        guard_hold_s: f64 = 0.25, unit "s", range [0.0, 10.0];
    }

    /// Buehler-clock walk.
    table [walk] WalkConfig {
        /// t_c: the Buehler clock's stride period at full speed.
        period_s: f64 = 0.7, unit "s", range [0.1, 10.0], live [8, "WALK_PERIOD"];
        /// d: the fraction of the period a leg is in stance.
        duty: f64 = 0.55, range [0.05, 0.95], live [9, "WALK_DUTY"];
        // 1.1 rad, not 0.7: under tripod load the hips ride ~0.146 m up on 0.17 m legs, so
        // every toe meets flat ground within ±0.55 rad of vertical. With a 0.7 rad sweep the
        // last 0.2 rad of each fast recirculation ran into the ground at the current limit
        // (on the dynamic plant 40–60 % of the peak leg's copper energy over the step, in
        // the touch-down sector); 1.1 rad matches the contact arc (`hexd bench walk`, docs/results.md).
        /// φ_s: the stance sweep angle.
        sweep_rad: f64 = 1.1, unit "rad", range [0.0, 3.1415], live [10, "WALK_SWEEP"];
        /// φ_0: the stance centre (offset).
        offset_rad: f64 = 0.0, unit "rad", range [-0.5236, 0.5236], live [11, "WALK_OFFSET"];
        /// Longest period used at low speed, s (speed scales the clock between this and `period_s`).
        max_period_s: f64 = 3.0, unit "s", range [0.1, 60.0];
        /// Sweep change per unit turn command, as a fraction of φ_s (left/right differential).
        turn_gain: f64 = 0.5, range [0.0, 1.0], live [12, "WALK_TURN_GAIN"];
        /// Stance sweep while turning in place (speed 0, turn ≠ 0), rad. Narrower than the walk's:
        /// with the walk's 1.1 rad the two sides pushing opposite ways set the belly down.
        turn_in_place_sweep_rad: f64 = 0.7, unit "rad", range [0.0, 3.1415];
        /// Ramp time of speed and turn (smooth start and stop), s.
        ramp_s: f64 = 1.0, unit "s", range [0.01, 60.0];
        /// Fraction of the period over which the leg speed blends linearly between the stance and
        /// flight rates at each lift-off and touch-down (0 = the original piecewise-linear clock,
        /// whose speed steps make the servo saturate its current at every corner). Clamped at run
        /// time to min(duty, 1 − duty).
        corner_fraction: f64 = 0.1, range [0.0, 0.5];
        /// How a walking leg tracks its clock: `"compliant"` (default: walking gains of its own,
        /// stall detection and yielding, heat slows the walk) or `"stiff"` (the stand's drive gains,
        /// no stall handling: the walk as it was before, kept for comparison).
        tracking: WalkTracking = WalkTracking::Compliant;
        /// Drive position gain of a walking leg in stance, (turn/s)/turn (compliant tracking; sent
        /// with Set_Pos_Gain at each lift-off and touch-down).
        stance_pos_gain: f64 = 20.0, unit "(turn/s)/turn", range [0.01, 1000.0];
        /// Drive position gain of a walking leg in flight, (turn/s)/turn (compliant tracking).
        flight_pos_gain: f64 = 20.0, unit "(turn/s)/turn", range [0.01, 1000.0];
        /// The last `landing_fraction` of each flight is the landing (0 = none): the leg gets
        /// `landing_pos_gain` and `landing_vel_gain_fraction` × `drive.vel_gain`, so a toe that meets
        /// the ground before the clock's touch-down is not driven into it at the current limit.
        landing_fraction: f64 = 0.0, range [0.0, 0.9];
        /// Drive position gain of a landing leg, (turn/s)/turn.
        landing_pos_gain: f64 = 20.0, unit "(turn/s)/turn", range [0.01, 1000.0];
        /// Drive velocity gain of a landing leg, as a fraction of `drive.vel_gain`.
        landing_vel_gain_fraction: f64 = 1.0, range [0.01, 1.0];
        /// Drive velocity-integrator gain while walking, N·m/turn at the motor (compliant tracking).
        /// 0 by default: the clock never holds still, so the integrator only winds up against an
        /// obstacle and turns a blocked leg into one at its current limit.
        vel_integrator_gain: f64 = 0.0, unit "N·m/turn", range [0.0, 100.0];
        /// A walking leg whose current stays ≥ `stall_current_fraction` of its limit while it lags
        /// its clock by more than `stall_error_rad` for `stall_s` is stalled.
        stall_s: f64 = 0.05, unit "s", range [0.005, 2.0];
        /// The stall's current threshold: this fraction of the most current a stalled motor takes
        /// (the current limit, or V_max/R at this bus voltage).
        stall_current_fraction: f64 = 0.9, range [0.3, 1.0];
        /// The stall's lag threshold: a stalled leg lags its clock by more than this, rad.
        stall_error_rad: f64 = 0.1, unit "rad", range [0.01, 1.0];
        /// A stalled leg yields: its demand is bounded to this fraction of the current limit until it
        /// is back within `stall_error_rad / 2` of its clock.
        yield_current_fraction: f64 = 0.5, range [0.05, 0.95];
        /// The clock runs at this fraction of its rate while a stalled leg chases it through its
        /// recirculation (its tripod waits); not while the leg's clock is in stance.
        stall_clock_fraction: f64 = 0.25, range [0.1, 1.0];
        /// A wedged walk backs off (compliant tracking): once one leg has yielded for this long,
        /// counted over stalls that follow each other within a stride, the clock runs backward
        /// `backoff_cycles` and then forward again (0 = never back off, the default: over
        /// randomised plants it wins as many trials as it loses, and on Table IV's step it turns
        /// a hard climb into repeated retreats; 1.5 s is the setting measured).
        backoff_after_s: f64 = 0.0, unit "s", range [0.0, 60.0];
        /// How far a wedged walk backs off, clock cycles (1 = a whole stride).
        backoff_cycles: f64 = 0.5, range [0.05, 2.0];
        /// Heat as a walking constraint: from this fraction of `motor.max_temp_c` the walk slows,
        /// linearly down to `heat_min_speed` of the commanded speed at the warning level
        /// (`safety.temp_warn_fraction`), so the derating and the failsafe need not step in.
        heat_slow_fraction: f64 = 0.6, range [0.1, 0.99];
        /// The walk's speed at the warning level, a fraction of the commanded speed (it slows
        /// linearly from `heat_slow_fraction` down to this).
        heat_min_speed: f64 = 0.3, range [0.05, 1.0];
        /// The tilt guard (needs a fresh IMU, `imu.source`): body pitch and roll, each extrapolated
        /// `tilt_horizon_s` ahead with its rate, are compared with these limits, rad. From
        /// `tilt_slow_fraction` of a limit the walk's clock and its turn slow, linearly down to
        /// `tilt_min_clock` at the limit (0: the clock holds, both tripods keep their angles);
        /// the body itself at a limit stops the walk into the reactive stand (a pause: resume
        /// walks on). Over repeated 9.2 cm blocks, slowing from 70 %, it kept the stiff walk from
        /// tipping over in five two-minute runs (one of five tipped over without it); Table IV
        /// and the flat walks are unchanged with it, and the flat stiff walk's minute moves by
        /// under 1 % (docs/behaviors.md). Without an IMU (`imu.source = "none"`) it does nothing.
        tilt_guard: bool = true;
        /// Tilt guard: the body pitch limit, rad.
        tilt_pitch_limit_rad: f64 = 1.2, unit "rad", range [0.05, 1.5];
        /// Tilt guard: the body roll limit, rad.
        tilt_roll_limit_rad: f64 = 0.9, unit "rad", range [0.05, 1.5];
        /// Tilt guard: the clock slows from this fraction of a limit …
        tilt_slow_fraction: f64 = 0.7, range [0.1, 1.0];
        /// Tilt guard: how far ahead pitch and roll are extrapolated with their rates, s.
        tilt_horizon_s: f64 = 0.15, unit "s", range [0.0, 2.0];
        /// Tilt guard: … linearly down to this fraction of its rate at the limit.
        tilt_min_clock: f64 = 0.0, range [0.0, 1.0];
    }

    /// Reactive walk (paper eq. 35).
    ///
    /// On the dynamic plant (`hexd bench walk`, 1.3 m over `step:0.092`, 10 seeds, with the 1.1 rad
    /// sweep): κ_d = 0.4 with the 0.05 rad bound cut the peak leg's copper energy by 16 % against
    /// the open-loop walk; a 0.2 rad bound by 19 %, but in the ten-minute thermal run over the step
    /// the reactive walk with it hung on the block (486 stalls, 117 °C), so the bound stays 0.05. κ_d = 1.6 made it 8 % *worse* than the open-loop walk (total
    /// copper +14 %: the offsets chase each stride's torque transients), so 1.6 is taken as the
    /// measured limit and κ_d = 0.4 is a quarter of it. A simple estimate agrees: stance stiffness
    /// K ≈ pos_gain·vel_gain ≈ 50 N·m/rad at the leg, the 0.05 s torque filter and ~10 ms of loop
    /// delay lose their phase margin at κ_d·K ≈ 100 rad/s, κ_d ≈ 2. With the old 0.7 rad sweep
    /// (the quasi-static tuning, 0.05 rad bound) eq. 35 did not help here at all: most of the peak
    /// leg's copper was spent landing, before its stance, where eq. 35 does not act. With the
    /// narrow sweep a 0.2 rad bound was much worse (on the quasi-static plant, and on the dynamic
    /// one with wide corners: +92 %): the shifted footfalls meet the block in flight.
    ///
    /// The `share` law (same bench, 10 seeds, an earlier plant): κ_s = 0.25 per stride with the
    /// 0.12 cycle extension bound (no shortening) cut the peak leg 11.3 % against eq. 35's 14.5 %
    /// over the step. Extending the front and rear legs into the lone legs' stance raised the
    /// total and moved the peak to the rear legs (3 seeds: −12.8 % with the extension starting at
    /// its bound, −1.6 % with the lone legs also shortened); shortening the lone legs instead,
    /// from the static split's prior (`extension_prior` 1, `max_duty_shortening` 0.1, no
    /// extension), measured −17.2 % over 10 seeds (eq. 35 −14.5 %) with 9.3 % less energy than
    /// open loop, −8.2 % on multibody legs (eq. 35 −8.0 %), and on `robust-walk --plants 20` a
    /// median −15.9 % with 4 of 20 plants worse than open loop (eq. 35: +0.1 %, 10 of 20). Flat
    /// ground's yaw drift is worse (1.52 against eq. 35's 1.11 °/m), so `paper` stays the
    /// default. The heat term κ_h = 0.1 made one low-friction plant stall
    /// against its current limit and not arrive: 0 by default. κ_s is below half its limit
    /// (0.53 per stride, `hexd bench analysis`) and below the box's worst corner (0.26); κ_h
    /// measured worse at 0.1 and is 0 by default (its limit is two orders of magnitude higher).
    table [reactive_walk] ReactiveWalkConfig {
        /// κ_d of eq. 35: the reactive walk's phase-offset adaptation gain.
        k_phase: f64 = 0.4, unit "(rad/s)/(N·m)", range [0.0, 10.0], live [6, "RW_K_PHASE"];
        /// Bound on each leg's phase-offset adaptation.
        max_offset_rad: f64 = 0.05, unit "rad", range [0.0, 1.0], live [7, "RW_MAX_OFS"];
        /// A stance leg counts as in contact when its |τ| exceeds this, N·m.
        contact_torque_nm: f64 = 0.2, unit "N·m", range [0.0, 10.0];
        /// Time constant of the torque low-pass filter, s.
        filter_tau_s: f64 = 0.05, unit "s", range [0.001, 10.0];
        /// Which law adapts the walk: `paper` (eq. 35 alone, exactly as the paper writes it) or
        /// `share` (eq. 35 plus the heat-balancing phase term and the per-leg stance extension that
        /// lets a side-mate of the other tripod share a lone leg's side; see
        /// `behavior::reactive_walk`).
        law: ReactiveWalkLaw = ReactiveWalkLaw::Paper;
        /// `share`: κ_h, the phase-offset rate per unit of a stance leg's heat excess h_k (its
        /// share of the legs' recent copper loss over the mean, plus its winding's excess over the
        /// mean winding in `heat_temp_scale_k`), rad/s.
        k_heat: f64 = 0.0, unit "rad/s", range [0.0, 10.0];
        /// `share`: κ_s, the stance-extension rate per unit of heat difference between the other
        /// tripod's legs on a leg's side and the leg, cycles of extension per stride.
        k_duty: f64 = 0.25, unit "cycles/stride", range [0.0, 10.0];
        /// `share`: bound on each leg's stance extension (added to `walk.duty`, half at each end of
        /// the stance, the sweep widened with it so the stance speed is unchanged), cycles.
        max_duty_extension: f64 = 0.0, unit "cycles", range [0.0, 0.3];
        /// `share`: bound on each leg's stance shortening (a leg hotter than the other tripod's
        /// legs on its side and than the mean leg lands later and lifts off earlier, half at each
        /// end, its sweep narrowed with it), cycles; at most 2·`walk.duty` − 1, the stride's
        /// double support, so a leg alone on its side of its tripod never leaves the side without
        /// a leg on the ground.
        max_duty_shortening: f64 = 0.1, unit "cycles", range [0.0, 0.3];
        /// `share`: where the stance extensions start, as a fraction of their bounds: the static
        /// load split's equilibrium (a leg alone on its side of its tripod carries that side's
        /// half of the weight alone, so it is the hot one: it starts shortened by this fraction
        /// of `max_duty_shortening`, the other tripod's legs on its side extended by this fraction
        /// of `max_duty_extension`); the heat loop moves them from there. 0: every leg starts at
        /// the nominal duty.
        extension_prior: f64 = 1.0, range [0.0, 1.0];
        /// `share`: time constant of the low-pass of τ_k² (the copper-loss estimate the heat excess
        /// is computed from), s.
        heat_tau_s: f64 = 1.0, unit "s", range [0.05, 600.0];
        /// `share`: the winding-temperature excess over the mean winding that counts as much as a
        /// copper-loss share one mean leg above the mean, K.
        heat_temp_scale_k: f64 = 10.0, unit "K", range [0.1, 200.0];
    }

    /// Safety stage and failsafes.
    table [safety] SafetyConfig {
        /// Warn (and start derating) at this fraction of `motor.max_temp_c`.
        temp_warn_fraction: f64 = 0.8, range [0.1, 0.99], live [16, "TEMP_WARN_FRAC"];
        /// Fastest commanded leg motion (the safety stage's rate limit on targets).
        max_leg_rate_rad_s: f64 = 25.0, unit "rad/s", range [0.1, 100.0], live [17, "LEG_RATE_MAX"];
        /// Encoder feedback older than this many control cycles makes an axis stale.
        stale_cycles: u32 = 3, unit "cycles", range [1, 1000];
        /// Current limit multiplier at T_max when derating (linear from 1 at the warning level).
        derate_min_fraction: f64 = 0.3, range [0.0, 1.0];
        /// The thermal current budget's horizon, s: each axis may carry the current that, held
        /// this long, keeps its winding at or below the warning level (`control::current_guard`).
        thermal_horizon_s: f64 = 1.0, unit "s", range [0.1, 60.0];
        /// A leg at its current limit that does not move for this long lets go, s.
        stall_release_s: f64 = 0.15, unit "s", range [0.01, 2.0];
        /// … for this long, s, before it tries again.
        stall_backoff_s: f64 = 0.25, unit "s", range [0.01, 5.0];
        /// … its target this far back from where it stalled, against its push, rad.
        stall_backoff_rad: f64 = 0.05, unit "rad", range [0.0, 1.0];
    }

    /// HTTP/JSON API.
    table [http] HttpConfig {
        /// Listen address; loopback by default.
        listen: String = "127.0.0.1:8080".into();
        /// Optional bearer token; when set every route but `/healthz` requires it.
        token: Option<String> = None, example r#""change-me-please""#;
        /// Largest accepted request body, bytes.
        max_body_bytes: usize = 16 * 1024, unit "bytes", range [64, 1_048_576];
        /// Request timeout, ms (not applied to the SSE stream).
        request_timeout_ms: u64 = 5000, unit "ms", range [100, 600_000];
        /// Most connections open at once; at the limit a new connection closes an idle one (one that
        /// has not sent a request yet first, then the longest-idle keep-alive connection, anonymous
        /// before authorised), or is answered 503 and closed when every one is busy. With a token,
        /// a few places beyond this are kept for requests that present it.
        max_connections: usize = 64, unit "connections", range [1, 65_536];
        /// Most connections open at once from one IP address; at the cap a new one from it closes
        /// one of its own idle connections, or is answered 503: one client cannot take every place.
        max_connections_per_client: usize = 32, unit "connections", range [1, 65_536];
        /// Time a client has to send a complete request head (request line and headers), from
        /// connecting or from the end of the previous response on a kept-alive connection, ms.
        header_read_timeout_ms: u64 = 5000, unit "ms", range [100, 600_000];
        /// A connection on which no byte moved either way for this long is closed, ms (longer
        /// than `request_timeout_ms`; an open telemetry stream writes at least once a second).
        idle_timeout_ms: u64 = 60_000, unit "ms", range [1_000, 3_600_000];
    }

    /// MAVLink endpoint.
    table [mavlink] MavlinkConfig {
        /// UDP listen address.
        listen: String = "0.0.0.0:14550".into();
        /// Static UDP outputs that always receive telemetry, `HOST:PORT`.
        peers: Vec<String> = Vec::new();
        /// Own MAVLink system id, 1..=255.
        system_id: u8 = 1, range [1, 255];
        /// Own component id.
        component_id: u8 = 1, range [1, 255];
        /// HEARTBEAT `type` (MAV_TYPE name), e.g. `GROUND_ROVER`.
        vehicle_type: String = "GROUND_ROVER".into();
        /// Optional signing key, 64 hex characters (32 bytes).
        signing_key: Option<String> = None, example r#""<64 hex characters>""#;
        /// FS_GCS_TIMEOUT: ground-station heartbeat loss while walking → pause-and-stand.
        gcs_timeout_s: f64 = 5.0, unit "s", range [0.5, 600.0], live [15, "FS_GCS_TIMEOUT"];
        /// System id of the ground station (ArduPilot's SYSID_MYGCS): only its MAV_TYPE_GCS
        /// HEARTBEATs keep the ground-station failsafe from firing, and its disarm, emergency stop,
        /// pause and sit go ahead of every other peer's commands. Other nodes are listed, nothing
        /// more.
        gcs_system_id: u8 = 255, range [1, 255];
        /// Further ground stations with the same rights as `gcs_system_id` (a second operator's
        /// station, a backup laptop), each a system id 1..=255 other than `system_id`.
        extra_gcs_system_ids: Vec<u8> = Vec::new();
        /// A station not heard from for this long no longer receives telemetry, s.
        station_expiry_s: f64 = 10.0, unit "s", range [0.5, 3600.0];
    }

    /// MCAP recordings (`serve --record`, `POST /api/v1/recording`).
    table [record] RecordConfig {
        /// Folder for recordings started over the HTTP API (a peer names only a file in it). Empty:
        /// the API cannot start a recording (it may not choose where hexd writes), `serve --record
        /// FILE` still can.
        dir: String = String::new();
        /// Records queued between the control thread and the writer; when the writer is this far
        /// behind, further records are dropped (and counted) rather than the loop waiting.
        queue: usize = 4096, unit "records", range [16, 1_048_576];
        /// Also record every raw CAN frame (most of a recording's size).
        can_frames: bool = true;
    }

    /// The attitude source (`imu.source`) and how its freshness is judged.
    table [imu] ImuConfig {
        /// `"none"` (no attitude sensor: the tilt guard is off and upside down comes from the legs'
        /// load), `"sim"` (the simulator's plant truth with the noise, bias and latency below; needs
        /// `can.interface = "sim"`), or a MAVLink stream from an IMU or autopilot board:
        /// `"mavlink:udp:HOST:PORT"` (listen there) or `"mavlink:serial:/dev/ttyACM0:921600"`,
        /// with ATTITUDE_QUATERNION, ATTITUDE or HIGHRES_IMU.
        source: String = "none".into();
        /// A sample older than this is stale (shown, not acted on), s.
        stale_s: f64 = 0.1, unit "s", range [0.001, 10.0];
        /// A sample older than this (or none) is lost: a warning on both links, and the walks slow
        /// to `lost_speed`, s.
        lost_s: f64 = 0.3, unit "s", range [0.002, 10.0];
        /// The most a walk is commanded while the IMU is lost (a configured source that stopped
        /// answering), a fraction of full speed: slow enough that the legs' load check catches a
        /// flip before it repeats.
        lost_speed: f64 = 0.3, range [0.0, 1.0];
        /// `sim` only: white noise on roll and pitch (standard deviation), rad. Seeded by
        /// `sim.seed`.
        noise_rad: f64 = 0.002, unit "rad", range [0.0, 0.5];
        /// `sim` only: a constant bias added to roll and pitch, rad.
        bias_rad: f64 = 0.0, unit "rad", range [-0.5, 0.5];
        /// `sim` only: the age of each sample, s.
        latency_s: f64 = 0.01, unit "s", range [0.0, 1.0];
        /// The rate the simulator's IMU stream (`serve --sim --imu-stream ADDR`) sends
        /// ATTITUDE_QUATERNION and ATTITUDE at, Hz.
        stream_rate_hz: f64 = 50.0, unit "Hz", range [1.0, 1000.0];
    }

    /// Built-in simulator.
    table [sim] SimConfig {
        /// Body plant: `"dynamic"` (default) or `"quasi_static"`.
        plant: PlantKind = PlantKind::Dynamic;
        /// The dynamic plant's legs: `"massless"` (default) or `"multibody"`.
        leg_model: LegModel = LegModel::default();
        /// `"flat"`, `"slope:PITCH_DEG:ROLL_DEG"` (pitch + = nose up facing +x, roll + = left side
        /// up), `"rocks:SEED"`, `"step:HEIGHT_M"` (Table IV's block under the left legs),
        /// `"steps:HEIGHT_M"` (that block every 1.3 m), `"rubble:SEED"` or `"boulders:SEED"` (sharp
        /// boxes and balls up to `rock_height_m`).
        terrain: String = "flat".into();
        /// Seed of every random draw in the simulator (noise, homing errors).
        seed: u64 = 1;
        /// Plant rate, Hz: the quasi-static equilibrium rate, or the dynamic plant's physics and
        /// drive-cascade rate.
        plant_rate_hz: f64 = 1000.0, unit "Hz", range [1.0, 20_000.0];
        /// Drive cascade sub-steps per plant step (quasi-static plant only: the dynamic plant runs
        /// the cascade once per physics step).
        drive_substeps: u32 = 4, range [1, 64];
        /// Coulomb friction coefficient toe/ground.
        friction_mu: f64 = 0.8, range [0.01, 5.0];
        /// Standard deviation of the per-leg encoder zero (homing) error hidden from hexd, degrees.
        homing_error_deg: f64 = 1.5, unit "°", range [0.0, 10.0];
        /// Standard deviation of the Iq measurement noise, A.
        iq_noise_a: f64 = 0.01, unit "A", range [0.0, 1.0];
        /// Standard deviation of the encoder position noise, motor turns.
        encoder_noise_turns: f64 = 0.0005, unit "turns", range [0.0, 0.1];
        /// Drive watchdog: an armed axis without new input for this long goes IDLE, s (0 = off).
        watchdog_timeout_s: f64 = 0.5, unit "s", range [0.0, 60.0];
        /// Height of rocks for `rocks:`/`rubble:`/`boulders:` terrains, m (each rock 0..this).
        rock_height_m: f64 = 0.04, unit "m", range [0.0, 0.15];
        /// How the simulated robot differs from the one hexd's config describes (robustness
        /// studies, `hexd bench robust`); the defaults make them the same. `[sim.plant_variation]`.
        plant_variation: PlantVariation = PlantVariation::default();
    }

    /// A simulated robot that is not quite the configured one: the controller keeps believing the
    /// config, the plant and the drives do not. Every factor multiplies the configured value.
    table [sim.plant_variation] PlantVariation {
        /// × `robot.mass_kg`.
        mass_factor: f64 = 1.0, range [0.25, 4.0];
        /// Centre of mass offset from the hips' centre, body x and y, m (the hips are moved by the
        /// opposite amount).
        com_offset_m: [f64; 2] = [0.0, 0.0], unit "m";
        /// × the legs' radial and bending stiffness.
        stiffness_factor: f64 = 1.0, range [0.1, 10.0];
        /// × `motor.rotor_inertia_kg_m2`.
        rotor_inertia_factor: f64 = 1.0, range [0.1, 10.0];
        /// × the gains the simulated drives apply, whatever hexd configured (a torque constant or
        /// encoder scale off its data sheet).
        drive_gain_factor: f64 = 1.0, range [0.1, 10.0];
        /// Extra latency of the drives' feedback frames, control cycles (0–2).
        feedback_delay_cycles: u32 = 0, unit "cycles", range [0, 10];
        /// × `motor.bus_voltage_v`: the battery the robot really has (a charged pack is above
        /// nominal, a nearly flat one well below). The bus voltage bounds the motors' speed and
        /// their current at stall.
        bus_voltage_factor: f64 = 1.0, range [0.5, 1.5];
    }
}

/// The X-RHex leg layout: hips at x = +0.20/0/−0.20 m, y = ±0.22 m, node ids 0..5 in leg order;
/// right-side motors are mirror-mounted, hence direction −1.
pub fn default_legs() -> Vec<LegConfig> {
    const NAMES: [&str; LEG_COUNT] = [
        "left_front",
        "left_middle",
        "left_rear",
        "right_front",
        "right_middle",
        "right_rear",
    ];
    const XS: [f64; 3] = [0.20, 0.0, -0.20];
    (0..LEG_COUNT)
        .map(|i| LegConfig {
            name: NAMES[i].into(),
            hip_x_m: XS[i % 3],
            hip_y_m: if i < 3 { 0.22 } else { -0.22 },
            node_id: i as u8,
            direction: if i < 3 { 1 } else { -1 },
            bus: None,
        })
        .collect()
}

impl CanConfig {
    /// The cyclic feedback rate actually used (0 means "the control rate").
    pub fn effective_feedback_rate_hz(&self, control_rate_hz: f64) -> f64 {
        if self.feedback_rate_hz > 0.0 {
            self.feedback_rate_hz
        } else {
            control_rate_hz
        }
    }
}

/// How a walking leg tracks its clock (`walk.tracking`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WalkTracking {
    /// Walking gains, stall detection and yielding, heat slows the walk.
    #[default]
    Compliant,
    /// The stand's stiff gains, no stall handling.
    Stiff,
}

/// The law of the reactive walk (`reactive_walk.law`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReactiveWalkLaw {
    /// Eq. 35: per-leg phase offsets balancing the torques within and between the sides.
    #[default]
    Paper,
    /// Eq. 35, plus heat balancing and per-leg stance extension (load shared between the
    /// tripods as well as within them).
    Share,
}

/// Which body plant the built-in simulator runs (`sim.plant`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlantKind {
    /// Rigid-body dynamics (rapier3d multibody): the legs' angles are the physics engine's and
    /// the drives' torques move them.
    #[default]
    Dynamic,
    /// The body's static equilibrium each step, the hips' mechanics in the drives (the original
    /// plant: cheap, and every quasi-static number in the tests and papers is from it).
    QuasiStatic,
}

/// How the dynamic plant models the legs (`sim.leg_model`; the quasi-static plant's legs are
/// always massless force elements).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LegModel {
    /// Per leg a rapier multibody (mount welded to the body, hip, bending and radial joints,
    /// a 10 g toe ball colliding with the ground): the original dynamic plant, ≈ 5–10× real time.
    Multibody,
    /// Massless compliant legs whose springs and toe contacts are force elements on the rapier
    /// body, and a 1-DOF hip rotor each, integrated by the plant (`hexd_sim::sim::dynamic`).
    #[default]
    Massless,
}

impl PlantVariation {
    /// The config of the robot the simulator really simulates.
    pub fn plant_config(&self, cfg: &Config) -> Config {
        let mut c = cfg.clone();
        c.robot.mass_kg *= self.mass_factor;
        c.robot.leg_stiffness_n_per_m *= self.stiffness_factor;
        c.robot.leg_bending_stiffness_n_per_m *= self.stiffness_factor;
        c.motor.rotor_inertia_kg_m2 *= self.rotor_inertia_factor;
        c.motor.bus_voltage_v *= self.bus_voltage_factor;
        for leg in &mut c.legs {
            leg.hip_x_m -= self.com_offset_m[0];
            leg.hip_y_m -= self.com_offset_m[1];
        }
        c
    }
}

impl ImuConfig {
    /// The parsed source (validation has checked it).
    pub fn spec(&self) -> crate::model::attitude::ImuSourceSpec {
        crate::model::attitude::ImuSourceSpec::parse(&self.source)
            .unwrap_or(crate::model::attitude::ImuSourceSpec::None)
    }
}
