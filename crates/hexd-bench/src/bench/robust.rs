//! `hexd bench robust --plants N`: the reactive stand with the DEFAULT gains on N randomised
//! plants and terrains. A gain that only one simulator has seen is tuned to that simulator's
//! flaws; this bench is the check that the defaults hold on robots that differ from the model.
//!
//! Each trial draws, from one seeded stream (trial i of seed s is the same on every machine):
//! mass ×0.7–1.3, centre of mass ±3 cm in x and y, leg stiffness (radial and bending)
//! ×0.5–2, rotor inertia ×0.5–2, drive gains ×0.5–2 (the drive really applies a different gain
//! from the one hexd configured), toe friction 0.4–1.2, homing errors up to 3° rms, feedback
//! delay 0–2 control cycles, current noise ×1–3, a battery at ×0.85–1.05 of the nominal bus
//! voltage (drawn last, so the other draws are those of the runs before it existed); and a terrain: a slope up to 20° pitch with up
//! to 10° roll, rocks, rubble or a step (3–9 cm under the left legs). Multiplicative factors
//! are drawn log-uniformly (×0.5 as likely as ×2). Then the Table II trial: sit → stand
//! (open loop, held) → reactive stand for 15 s, judged by the same targets.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::BenchError;
use super::paper::{StandRow, WALK_TERRAIN, WalkTrial, stand_row, trial_terrain, walk_trial};
use hexd_core::config::Config;

/// Default number of plants.
pub const DEFAULT_PLANTS: usize = 50;

/// Default number of plants of `bench robust-walk` (two Table IV trials each).
pub const DEFAULT_WALK_PLANTS: usize = 5;

/// What one trial changed about the plant.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PlantDraw {
    pub mass_factor: f64,
    pub com_offset_m: [f64; 2],
    pub stiffness_factor: f64,
    pub rotor_inertia_factor: f64,
    pub drive_gain_factor: f64,
    pub friction_mu: f64,
    pub homing_error_deg: f64,
    pub feedback_delay_cycles: u32,
    pub current_noise_factor: f64,
    pub terrain: String,
    pub seed: u64,
    /// × the nominal bus voltage (a charged 6S pack is ×1.05 of 24 V, a nearly flat one ×0.85).
    pub bus_voltage_factor: f64,
}

/// One trial: the draw and the Table II row it produced.
#[derive(Debug, Clone, Serialize)]
pub struct RobustTrial {
    pub index: usize,
    pub draw: PlantDraw,
    pub row: StandRow,
}

/// The whole run.
#[derive(Debug, Clone, Serialize)]
pub struct RobustTable {
    pub seed: u64,
    pub trials: Vec<RobustTrial>,
    /// Fraction of trials meeting every stand target.
    pub pass_fraction: f64,
    /// Trials whose reactive stand ended above its open-loop start.
    pub above_start: usize,
    /// Index of the worst trial (highest reactive / stand ratio).
    pub worst: Option<usize>,
}

fn log_uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    (rng.random_range(lo.ln()..=hi.ln())).exp()
}

/// Trial `index` of run `seed`: its own stream, so trials are independent of each other and of
/// how many run.
pub fn draw(seed: u64, index: usize) -> PlantDraw {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index as u64 + 1);
    let terrain = match rng.random_range(0..4u32) {
        0 => format!(
            "slope:{:.1}:{:.1}",
            rng.random_range(-20.0..=20.0),
            rng.random_range(-10.0..=10.0)
        ),
        1 => format!("rocks:{}", rng.random_range(1..10_000u32)),
        2 => format!("rubble:{}", rng.random_range(1..10_000u32)),
        _ => format!("step:{:.3}", rng.random_range(0.03..=0.092)),
    };
    PlantDraw {
        mass_factor: rng.random_range(0.7..=1.3),
        com_offset_m: [
            rng.random_range(-0.03..=0.03),
            rng.random_range(-0.03..=0.03),
        ],
        stiffness_factor: log_uniform(&mut rng, 0.5, 2.0),
        rotor_inertia_factor: log_uniform(&mut rng, 0.5, 2.0),
        drive_gain_factor: log_uniform(&mut rng, 0.5, 2.0),
        friction_mu: rng.random_range(0.4..=1.2),
        homing_error_deg: rng.random_range(0.0..=3.0),
        feedback_delay_cycles: rng.random_range(0..=2u32),
        current_noise_factor: rng.random_range(1.0..=3.0),
        terrain,
        seed: rng.random_range(1..u32::MAX as u64),
        // Last: a field added later must not change the draws before it.
        bus_voltage_factor: rng.random_range(0.85..=1.05),
    }
}

/// `cfg` with the draw applied to the simulated robot (the controller's own settings — gains,
/// the robot model it believes in — stay the defaults: only the plant changes).
pub fn apply(cfg: &Config, d: &PlantDraw) -> Config {
    let mut c = cfg.clone();
    let r = &mut c.sim.plant_variation;
    r.mass_factor = d.mass_factor;
    r.com_offset_m = d.com_offset_m;
    r.stiffness_factor = d.stiffness_factor;
    r.rotor_inertia_factor = d.rotor_inertia_factor;
    r.drive_gain_factor = d.drive_gain_factor;
    r.feedback_delay_cycles = d.feedback_delay_cycles;
    r.bus_voltage_factor = d.bus_voltage_factor;
    c.sim.friction_mu = d.friction_mu;
    c.sim.homing_error_deg = d.homing_error_deg;
    c.sim.iq_noise_a *= d.current_noise_factor;
    c.sim.terrain = d.terrain.clone();
    c.sim.seed = d.seed;
    c
}

/// Run `plants` trials of run `seed`, on `workers` threads; `progress(done, total)` after each.
pub fn run(
    cfg: &Config,
    plants: usize,
    seed: u64,
    workers: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<RobustTable, BenchError> {
    let all: Vec<usize> = (0..plants).collect();
    run_trials(cfg, &all, seed, workers, progress)
}

/// Run `trial(i, draw(seed, i))` for every i of `indices` on `workers` threads (each takes the
/// next index as it finishes one), calling `progress(done, total)` after each; the results in
/// the order of the trial indices, or the first error.
fn on_plants<T: Send>(
    indices: &[usize],
    seed: u64,
    workers: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
    trial: impl Fn(usize, PlantDraw) -> Result<T, BenchError> + Sync,
) -> Result<Vec<T>, BenchError> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let plants = indices.len();
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::with_capacity(plants));
    let workers = workers.clamp(1, plants.max(1));
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    if k >= plants {
                        break;
                    }
                    let i = indices[k];
                    let r = trial(i, draw(seed, i)).map(|t| (i, t));
                    results.lock().unwrap_or_else(|p| p.into_inner()).push(r);
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1, plants);
                }
            });
        }
    });
    let mut out = results
        .into_inner()
        .unwrap_or_else(|p| p.into_inner())
        .into_iter()
        .collect::<Result<Vec<_>, _>>()?;
    out.sort_by_key(|(i, _)| *i);
    Ok(out.into_iter().map(|(_, t)| t).collect())
}

/// Run only the trials `indices` of run `seed` (trial i is the same plant as in a full run of
/// any size), on `workers` threads; `progress(done, total)` after each.
pub fn run_trials(
    cfg: &Config,
    indices: &[usize],
    seed: u64,
    workers: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<RobustTable, BenchError> {
    let trials = on_plants(indices, seed, workers, progress, |i, d| {
        stand_row(&apply(cfg, &d), &d.terrain).map(|row| RobustTrial {
            index: i,
            draw: d,
            row,
        })
    })?;
    let pass = trials.iter().filter(|t| t.row.meets_targets).count();
    let ratio = |t: &RobustTrial| t.row.reactive_w / t.row.stand_w.max(1e-9);
    let worst = trials
        .iter()
        .max_by(|a, b| ratio(a).total_cmp(&ratio(b)))
        .map(|t| t.index);
    Ok(RobustTable {
        seed,
        pass_fraction: if trials.is_empty() {
            0.0
        } else {
            pass as f64 / trials.len() as f64
        },
        above_start: trials.iter().filter(|t| t.row.ended_above_start).count(),
        worst,
        trials,
    })
}

/// One plant of `hexd bench robust-walk`: the draw, and the Table IV trial of each walk on it.
#[derive(Debug, Clone, Serialize)]
pub struct RobustWalkTrial {
    pub index: usize,
    pub draw: PlantDraw,
    pub walk: WalkTrial,
    pub reactive: WalkTrial,
}

/// `hexd bench robust-walk`: both walks with the DEFAULT gains on randomised plants.
#[derive(Debug, Clone, Serialize)]
pub struct RobustWalkTable {
    pub seed: u64,
    pub terrain: String,
    pub trials: Vec<RobustWalkTrial>,
}

/// The walk and the reactive walk on the plants `indices` of run `seed` (the same plants as
/// `bench robust`), each over `terrain` (the draw's terrain is not used: the question is
/// whether the walks' gains hold on robots that differ from the model), on `workers` threads.
/// Table IV's step by default; a seeded field (`boulders:S`, `rocks:S`, `rubble:S`) is a
/// different field for each plant (plant i walks field S+i), so the plants and the ground are
/// drawn together.
pub fn walk_trials(
    cfg: &Config,
    terrain: Option<&str>,
    indices: &[usize],
    seed: u64,
    workers: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<RobustWalkTable, BenchError> {
    let terrain = terrain.unwrap_or(WALK_TERRAIN);
    let trials = on_plants(indices, seed, workers, progress, |i, d| {
        let c = apply(cfg, &d);
        let field = trial_terrain(terrain, i as u64 + 1);
        walk_trial(&c, &field, 1, false).and_then(|walk| {
            walk_trial(&c, &field, 1, true).map(|reactive| RobustWalkTrial {
                index: i,
                draw: d,
                walk,
                reactive,
            })
        })
    })?;
    Ok(RobustWalkTable {
        seed,
        terrain: terrain.into(),
        trials,
    })
}

impl RobustWalkTable {
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "### Walk and reactive walk over `{}` on {} randomised plants (seed {}), default gains\n\n",
            self.terrain,
            self.trials.len(),
            self.seed
        );
        s.push_str("| # | mass × | stiffness × | rotor J × | drive gains × | bus × | μ | delay cycles | walk s | reactive s | walk peak leg J | reactive peak leg J | change | walk copper J | reactive copper J | change | reactive hottest °C |\n");
        s.push_str(
            "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
        );
        let time = |t: &WalkTrial| {
            if t.reached {
                format!("{:.2}", t.time_s)
            } else {
                "**not reached**".into()
            }
        };
        let pct = |a: f64, b: f64| 100.0 * (b - a) / a.max(f64::MIN_POSITIVE);
        let (mut peak_changes, mut copper_changes) = (Vec::new(), Vec::new());
        for t in &self.trials {
            let (w, r, d) = (&t.walk, &t.reactive, &t.draw);
            let (pc, cc) = (
                pct(w.peak_leg_copper_j, r.peak_leg_copper_j),
                pct(w.copper_j, r.copper_j),
            );
            peak_changes.push(pc);
            copper_changes.push(cc);
            s.push_str(&format!(
                "| {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {} | {} | {} | {:.2} | {:.2} | {:+.1} % | {:.1} | {:.1} | {:+.1} % | {:.1} |\n",
                t.index,
                d.mass_factor,
                d.stiffness_factor,
                d.rotor_inertia_factor,
                d.drive_gain_factor,
                d.bus_voltage_factor,
                d.friction_mu,
                d.feedback_delay_cycles,
                time(w),
                time(r),
                w.peak_leg_copper_j,
                r.peak_leg_copper_j,
                pc,
                w.copper_j,
                r.copper_j,
                cc,
                r.hottest_winding_c,
            ));
        }
        let n = self.trials.len().max(1) as f64;
        let reached =
            |f: &dyn Fn(&RobustWalkTrial) -> bool| self.trials.iter().filter(|t| f(t)).count();
        s.push_str(&format!(
            "\nReached: walk {}/{}, reactive walk {}/{}. Mean change, reactive vs walk: peak leg {:+.1} %, copper {:+.1} %.\n",
            reached(&|t| t.walk.reached),
            self.trials.len(),
            reached(&|t| t.reactive.reached),
            self.trials.len(),
            peak_changes.iter().sum::<f64>() / n,
            copper_changes.iter().sum::<f64>() / n,
        ));
        let worst = |f: &dyn Fn(&WalkTrial) -> f64| {
            self.trials
                .iter()
                .flat_map(|t| [f(&t.walk), f(&t.reactive)])
                .filter(|x| x.is_finite())
                .fold(f64::NAN, f64::max)
        };
        // Whose is the longest run at the limit, and when: what a trace (`--trial N`,
        // `HEXD_TRACE=1`) needs to find it.
        let longest = self
            .trials
            .iter()
            .flat_map(|t| [(t, "walk", &t.walk), (t, "reactive walk", &t.reactive)])
            .filter(|(_, _, w)| w.longest_limit_run_s.is_finite())
            .max_by(|a, b| a.2.longest_limit_run_s.total_cmp(&b.2.longest_limit_run_s))
            .map(|(t, which, w)| {
                format!(
                    " (trial {}, {which}, leg {}, ending {:.2} s after the walk command)",
                    t.index, w.longest_limit_leg, w.longest_limit_end_s
                )
            })
            .unwrap_or_default();
        s.push_str(&format!(
            "Over every trial of both walks: hottest winding {:.1} °C, longest run at the current limit {:.3} s{longest}, {} stalls.\n",
            worst(&|w| w.hottest_winding_c),
            worst(&|w| w.longest_limit_run_s),
            self.trials
                .iter()
                .map(|t| t.walk.stalls + t.reactive.stalls)
                .sum::<u32>(),
        ));
        s
    }
}

impl RobustTable {
    /// A table of every trial, a summary and the worst row again at the end.
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "### Reactive stand on {} randomised plants (seed {}), default gains\n\n",
            self.trials.len(),
            self.seed
        );
        s.push_str("| # | terrain | mass × | CoM cm | stiffness × | rotor J × | drive gains × | bus × | μ | homing ° | delay cycles | noise × | stand W | reactive W | change | t90 s | max \\|θ\\| ° | body up | limit cycle | back-offs | targets met |\n");
        s.push_str("|---:|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|---:|---|\n");
        let line = |t: &RobustTrial| {
            let d = &t.draw;
            let r = &t.row;
            format!(
                "| {} | {} | {:.2} | {:+.1}, {:+.1} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.1} | {} | {:.1} | {:.3} | {:.3} | {:+.1} % | {:.2} | {:.1} | {} | {} | {} | {} |\n",
                t.index,
                d.terrain,
                d.mass_factor,
                d.com_offset_m[0] * 100.0,
                d.com_offset_m[1] * 100.0,
                d.stiffness_factor,
                d.rotor_inertia_factor,
                d.drive_gain_factor,
                d.bus_voltage_factor,
                d.friction_mu,
                d.homing_error_deg,
                d.feedback_delay_cycles,
                d.current_noise_factor,
                r.stand_w,
                r.reactive_w,
                r.change_pct,
                r.t90_s,
                r.max_angle_deg,
                if r.body_up { "yes" } else { "**no**" },
                if r.limit_cycle { "**yes**" } else { "no" },
                r.backoffs,
                super::paper::met(r),
            )
        };
        for t in &self.trials {
            s.push_str(&line(t));
        }
        s.push_str(&format!(
            "\n{:.0} % of trials meet every target; {} ended above their open-loop start.\n",
            100.0 * self.pass_fraction,
            self.above_start
        ));
        if let Some(w) = self
            .worst
            .and_then(|i| self.trials.iter().find(|t| t.index == i))
        {
            s.push_str("\nWorst trial (highest reactive / stand):\n\n");
            s.push_str("| # | terrain | mass × | CoM cm | stiffness × | rotor J × | drive gains × | bus × | μ | homing ° | delay cycles | noise × | stand W | reactive W | change | t90 s | max \\|θ\\| ° | body up | limit cycle | back-offs | targets met |\n");
            s.push_str("|---:|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|---:|---|\n");
            s.push_str(&line(w));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_are_seeded_in_range_and_independent_of_the_count() {
        let a = draw(7, 3);
        assert_eq!(a, draw(7, 3));
        assert_ne!(a, draw(7, 4));
        assert_ne!(a, draw(8, 3));
        for i in 0..200 {
            let d = draw(1, i);
            assert!((0.7..=1.3).contains(&d.mass_factor));
            assert!((0.5..=2.0).contains(&d.stiffness_factor));
            assert!((0.5..=2.0).contains(&d.drive_gain_factor));
            assert!((0.85..=1.05).contains(&d.bus_voltage_factor));
            assert!((0.4..=1.2).contains(&d.friction_mu));
            assert!(d.feedback_delay_cycles <= 2);
            assert!(d.com_offset_m.iter().all(|c| c.abs() <= 0.03));
            let c = apply(&Config::default(), &d);
            assert!(c.validate().is_ok(), "{d:?}: {:?}", c.validate());
        }
    }
}
