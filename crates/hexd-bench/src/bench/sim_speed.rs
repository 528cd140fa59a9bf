//! `hexd bench sim`: lockstep speed of the simulated robot ([`hexd_sim::sim::robot::bench_sim`]) on
//! both plants, five runs of 10 simulated seconds each; the median is reported because the
//! machine is shared and noisy. Speed is simulated time over wall-clock time (what a user waits)
//! and over the thread's CPU time (what the machine can do unshared: under load from other
//! processes the wall clock also counts the time they had the core, the CPU time does not).

use hexd_core::config::{Config, PlantKind};
use hexd_sim::sim::robot::bench_sim;

/// Simulated seconds per run.
pub const SIM_S: f64 = 10.0;
/// Runs per plant.
pub const RUNS: usize = 5;

/// Run the bench for the dynamic and the quasi-static plant at `cfg`'s rates; returns the
/// markdown table and the JSON record.
pub fn run(cfg: &Config) -> (String, serde_json::Value) {
    let mut md = String::from(
        "| plant | plant rate | drive substeps | runs | median speed (× real time) | min | max | \
         median per CPU time | min | max |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut rows = Vec::new();
    for plant in [PlantKind::Dynamic, PlantKind::QuasiStatic] {
        let mut c = cfg.clone();
        c.sim.plant = plant;
        let speeds: Vec<_> = (0..RUNS).map(|_| bench_sim(&c, SIM_S)).collect();
        let mut runs: Vec<f64> = speeds.iter().map(|s| s.wall).collect();
        let mut cpu: Vec<f64> = speeds.iter().map(|s| s.cpu).collect();
        runs.sort_by(f64::total_cmp);
        cpu.sort_by(f64::total_cmp);
        let median = runs[runs.len() / 2];
        let cpu_median = cpu[cpu.len() / 2];
        // The dynamic plant runs the cascade once per physics step (see `SimRobot`).
        let substeps = match plant {
            PlantKind::Dynamic => 1,
            PlantKind::QuasiStatic => c.sim.drive_substeps,
        };
        let name = match plant {
            PlantKind::Dynamic => "dynamic",
            PlantKind::QuasiStatic => "quasi_static",
        };
        md.push_str(&format!(
            "| {name} | {} Hz | {substeps} | {} | {median:.0}× | {:.0}× | {:.0}× | \
             {cpu_median:.0}× | {:.0}× | {:.0}× |\n",
            c.sim.plant_rate_hz,
            runs.len(),
            runs[0],
            runs[runs.len() - 1],
            cpu[0],
            cpu[cpu.len() - 1]
        ));
        rows.push(serde_json::json!({
            "plant": name,
            "plant_rate_hz": c.sim.plant_rate_hz,
            "drive_substeps": substeps,
            "sim_seconds_per_run": SIM_S,
            "speed_runs": runs,
            "speed_median": median,
            "cpu_speed_runs": cpu,
            "cpu_speed_median": cpu_median,
        }));
    }
    (md, serde_json::Value::Array(rows))
}
