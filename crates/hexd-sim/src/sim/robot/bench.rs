//! The simulator's speed bench ([`bench_sim`]): the lockstep speed of the whole robot (six
//! axes, the plant and a trivial in-process host that stands it up) against wall and CPU time.

use super::*;

/// Lockstep speed of the whole robot as a multiple of real time: the robot starts sitting, a
/// trivial in-process host configures the six axes as `drive` says (limits, gains), arms them and
/// sends Set_Input_Pos at 200 Hz, ramping the legs to `stand.angle_rad` over `stand.duration_s`
/// and then holding (reading and discarding the feedback), for `sim_seconds` of simulated time.
/// Returns simulated seconds per wall-clock second and per CPU second of the calling thread (the
/// second is what the machine could do unshared: on a loaded machine the wall clock also counts
/// the time other processes had the core), or zeros if the robot cannot be built.
pub fn bench_sim(cfg: &Config, sim_seconds: f64) -> SimSpeed {
    let Ok(cfg) = ValidConfig::new(cfg.clone()) else {
        return SimSpeed::default();
    };
    let cfg = &cfg;
    let bus = LoopbackBus::new();
    let Ok(mut robot) = SimRobot::new(cfg, &bus) else {
        return SimSpeed::default();
    };
    let host = bus.attach();
    let d = &cfg.drive;
    for l in &cfg.legs {
        for m in [
            Message::SetLimits {
                velocity_limit_turns_s: d.vel_limit_turns_s as f32,
                current_limit_a: d.current_limit_a as f32,
            },
            Message::SetPosGain {
                pos_gain: d.pos_gain as f32,
            },
            Message::SetVelGains {
                vel_gain: d.vel_gain as f32,
                vel_integrator_gain: d.vel_integrator_gain as f32,
            },
            Message::SetAxisState { requested_state: 8 },
        ] {
            host.send(codec::encode(l.node_id, &m));
        }
    }
    let host_dt = 1.0 / 200.0;
    let cycles = (sim_seconds / host_dt).ceil() as u64;
    let mut feedback = Vec::with_capacity(256);
    let started = Instant::now();
    let cpu_started = thread_cpu_s();
    for k in 0..cycles {
        let t = k as f64 * host_dt;
        let s = if cfg.stand.duration_s > 0.0 {
            (t / cfg.stand.duration_s).min(1.0)
        } else {
            1.0
        };
        let angle = cfg.sit.angle_rad + s * (cfg.stand.angle_rad - cfg.sit.angle_rad);
        let vel = if s < 1.0 {
            (cfg.stand.angle_rad - cfg.sit.angle_rad) / cfg.stand.duration_s
        } else {
            0.0
        };
        for l in &cfg.legs {
            let m = Message::SetInputPos {
                input_pos_turns: leg_rad_to_motor_turns(angle, l.direction, cfg.motor.gear_ratio)
                    as f32,
                vel_ff_turns_s: leg_rad_to_motor_turns(vel, l.direction, cfg.motor.gear_ratio)
                    as f32,
                torque_ff_nm: 0.0,
            };
            host.send(codec::encode(l.node_id, &m));
        }
        robot.step(host_dt);
        feedback.clear();
        host.drain_into(&mut feedback);
        std::hint::black_box(&feedback);
    }
    let wall = started.elapsed().as_secs_f64();
    let cpu = thread_cpu_s() - cpu_started;
    let per = |s: f64| {
        if s > 0.0 {
            robot.time_s() / s
        } else {
            f64::INFINITY
        }
    };
    SimSpeed {
        wall: per(wall),
        cpu: per(cpu),
    }
}

/// What [`bench_sim`] measured: simulated seconds per second of wall clock and of thread CPU time.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SimSpeed {
    pub wall: f64,
    pub cpu: f64,
}

/// CPU time the calling thread has used, s (`CLOCK_THREAD_CPUTIME_ID`; 0 if unavailable).
fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer to a local.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc == 0 {
        ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
    } else {
        0.0
    }
}
