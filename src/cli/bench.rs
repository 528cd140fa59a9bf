//! `hexd bench`: the options checked against the experiment before anything runs, the
//! fault campaign, `bench report` (docs/results.md) and every other bench's markdown and JSON.

use anyhow::Context;
use hexd::config::Config;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use super::args::{BenchArgs, BenchKind, CampaignPlant, ThermalMethodArg};
use super::config::{BUILTIN_CONFIG, DEFAULT_CONFIG_PATH, load_with};
use super::report;

/// `hexd bench WHICH …`: the config with the command line's overrides, the options checked for
/// `which`, then the bench.
pub(crate) fn bench_command(args: BenchArgs) -> ExitCode {
    let BenchArgs {
        which,
        config,
        json,
        terrain,
        seeds,
        plants,
        trial,
        seed,
        hours,
        plant,
        plot,
        record,
        minutes,
        speed,
        check,
        imu_source,
        method,
    } = args;
    // `thermal --seed S`: the simulator's seed (noise, homing errors, the IMU's draws).
    let thermal_seed = seed.filter(|_| matches!(which, BenchKind::Thermal));
    let seed = if thermal_seed.is_some() { None } else { seed };
    let cfg = match load_with(config.as_deref(), |cfg| {
        if let Some(s) = imu_source {
            cfg.imu.source = s;
        }
        if let Some(s) = thermal_seed {
            cfg.sim.seed = s;
        }
    }) {
        Ok(c) => c,
        Err(code) => return code,
    };
    if matches!(which, BenchKind::Report) {
        if !terrain.is_empty()
            || seeds.is_some()
            || plants.is_some()
            || !trial.is_empty()
            || seed.is_some()
            || hours.is_some()
            || plant.is_some()
            || plot.is_some()
            || record.is_some()
            || minutes.is_some()
            || speed.is_some()
            || json.is_some()
            || !method.is_empty()
        {
            eprintln!("hexd bench: `report` takes --config and --check only");
            return ExitCode::from(2);
        }
        return report(bench_report(&cfg, config.as_deref(), check));
    }
    if check {
        eprintln!("hexd bench: --check applies to `bench report` only");
        return ExitCode::from(2);
    }
    if matches!(which, BenchKind::Campaign) {
        if !terrain.is_empty()
            || seeds.is_some()
            || plants.is_some()
            || !trial.is_empty()
            || plot.is_some()
            || !method.is_empty()
        {
            eprintln!("hexd bench: `campaign` takes --hours, --seed, --plant and --json only");
            return ExitCode::from(2);
        }
        return report(campaign(&cfg, hours, seed, plant, json));
    }
    if hours.is_some() || plant.is_some() {
        eprintln!("hexd bench: --hours and --plant apply to `bench campaign` only");
        return ExitCode::from(2);
    }
    let choice = match BenchChoice::new(
        which, terrain, seeds, plants, trial, seed, plot, record, minutes, speed, method,
    ) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("hexd bench: {e}");
            return ExitCode::from(2);
        }
    };
    report(bench(which, &cfg, &choice, json))
}

/// The experiment's terrains and seeds, checked before anything runs.
pub(crate) struct BenchChoice {
    terrains: Vec<String>,
    seeds: u64,
    plants: usize,
    /// `robust --trial`: only these trials (empty: 0..plants).
    trials: Vec<usize>,
    plant_seed: u64,
    plot: Option<PathBuf>,
    record: Option<PathBuf>,
    minutes: f64,
    speed: f64,
    /// `thermal --method`: these rows only (empty: all).
    methods: Vec<hexd::bench::thermal::ThermalMethod>,
}

impl BenchChoice {
    // One argument per CLI option it checks: a struct of the same options would only move them.
    #[allow(clippy::too_many_arguments)]
    fn new(
        which: BenchKind,
        terrains: Vec<String>,
        seeds: Option<u64>,
        plants: Option<u64>,
        trials: Vec<u64>,
        plant_seed: Option<u64>,
        plot: Option<PathBuf>,
        record: Option<PathBuf>,
        minutes: Option<f64>,
        speed: Option<f64>,
        methods: Vec<ThermalMethodArg>,
    ) -> Result<Self, String> {
        if !methods.is_empty() && !matches!(which, BenchKind::Thermal) {
            return Err("--method applies to `bench thermal` only".into());
        }
        if record.is_some()
            && !matches!(
                which,
                BenchKind::Stand
                    | BenchKind::Pause
                    | BenchKind::Walk
                    | BenchKind::Turn
                    | BenchKind::Loop
            )
        {
            return Err(
                "--record applies to `bench stand`, `pause`, `walk`, `turn` and `loop` only".into(),
            );
        }
        if (plants.is_some() || plant_seed.is_some() || !trials.is_empty())
            && !matches!(which, BenchKind::Robust | BenchKind::RobustWalk)
        {
            return Err(
                "--plants, --trial and --seed apply to `bench robust` (and --seed to `campaign`) only"
                    .into(),
            );
        }
        if plants.is_some() && !trials.is_empty() {
            return Err("--trial picks its trials: give it or --plants, not both".into());
        }
        if plot.is_some() && !matches!(which, BenchKind::Stand | BenchKind::Pause | BenchKind::Walk)
        {
            return Err("--plot applies to `bench stand`, `pause` and `walk` only".into());
        }
        let takes_terrain = matches!(
            which,
            BenchKind::Stand
                | BenchKind::Pause
                | BenchKind::Walk
                | BenchKind::Turn
                | BenchKind::Thermal
                | BenchKind::RobustWalk
        );
        if !terrains.is_empty() && !takes_terrain {
            return Err(
                "--terrain applies to `bench stand`, `pause`, `walk`, `turn`, `thermal` and `robust-walk` only"
                    .into(),
            );
        }
        if matches!(
            which,
            BenchKind::Walk | BenchKind::Turn | BenchKind::Thermal | BenchKind::RobustWalk
        ) && terrains.len() > 1
        {
            return Err(
                "`bench walk`, `turn`, `thermal` and `robust-walk` take one --terrain".into(),
            );
        }
        if minutes.is_some() && !matches!(which, BenchKind::Thermal) {
            return Err("--minutes applies to `bench thermal` only".into());
        }
        if let Some(m) = minutes
            && !(0.05..=120.0).contains(&m)
        {
            return Err(format!("--minutes {m}: must be in 0.05..=120"));
        }
        if speed.is_some() && !matches!(which, BenchKind::Thermal | BenchKind::Walk) {
            return Err("--speed applies to `bench thermal` and `walk` only".into());
        }
        if let Some(v) = speed
            && !(0.1..=1.0).contains(&v)
        {
            return Err(format!("--speed {v}: must be in 0.1..=1"));
        }
        if seeds.is_some() && !matches!(which, BenchKind::Walk) {
            return Err("--seeds applies to `bench walk` only".into());
        }
        for t in &terrains {
            hexd::config::TerrainSpec::parse(t).map_err(|e| format!("--terrain {t:?}: {e}"))?;
        }
        Ok(BenchChoice {
            terrains,
            seeds: seeds.unwrap_or(hexd::bench::paper::WALK_SEEDS),
            plants: plants.map(|p| p as usize).unwrap_or(match which {
                BenchKind::RobustWalk => hexd::bench::robust::DEFAULT_WALK_PLANTS,
                _ => hexd::bench::robust::DEFAULT_PLANTS,
            }),
            trials: {
                let mut t: Vec<usize> = trials.into_iter().map(|t| t as usize).collect();
                t.sort_unstable();
                t.dedup();
                t
            },
            plant_seed: plant_seed.unwrap_or(1),
            plot,
            record,
            minutes: minutes.unwrap_or(hexd::bench::thermal::DEFAULT_MINUTES),
            speed: speed.unwrap_or(1.0),
            methods: {
                use hexd::bench::thermal::ThermalMethod as M;
                let mut m: Vec<M> = Vec::new();
                for a in methods {
                    let v = match a {
                        ThermalMethodArg::Stiff => M::Stiff,
                        ThermalMethodArg::Walk => M::Walk,
                        ThermalMethodArg::Reactive => M::Reactive,
                        ThermalMethodArg::WalkNoHeat => M::WalkNoHeat,
                        ThermalMethodArg::ReactiveNoHeat => M::ReactiveNoHeat,
                    };
                    if !m.contains(&v) {
                        m.push(v);
                    }
                }
                m
            },
        })
    }

    /// The chosen terrains, or the paper's when none were given.
    fn terrains_or(&self, paper: &[&str]) -> Vec<String> {
        if self.terrains.is_empty() {
            paper.iter().map(|t| t.to_string()).collect()
        } else {
            self.terrains.clone()
        }
    }
}

/// `hexd bench campaign`: the table (and JSON); a violated invariant is a non-zero exit naming
/// the cycle, the fault and the state.
fn campaign(
    cfg: &Config,
    hours: Option<f64>,
    seed: Option<u64>,
    plant: Option<CampaignPlant>,
    json: Option<PathBuf>,
) -> anyhow::Result<()> {
    let mut cfg = cfg.clone();
    cfg.sim.plant = match plant.unwrap_or(CampaignPlant::QuasiStatic) {
        CampaignPlant::QuasiStatic => hexd::config::PlantKind::QuasiStatic,
        CampaignPlant::Dynamic => hexd::config::PlantKind::Dynamic,
    };
    let r = hexd::bench::campaign::run(&cfg, hours.unwrap_or(1.0), seed.unwrap_or(1))?;
    println!("{}", r.markdown());
    if let Some(path) = json {
        std::fs::write(&path, serde_json::to_string_pretty(&r)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    match &r.violation {
        Some(v) => Err(anyhow::anyhow!("campaign failed: {v}")),
        None => Ok(()),
    }
}

/// `hexd bench report [--check]`: `docs/results.md` and `docs/img/` of the current directory.
fn bench_report(cfg: &Config, config: Option<&Path>, check: bool) -> anyhow::Result<()> {
    use hexd::bench::report;
    let docs = Path::new("docs");
    anyhow::ensure!(
        docs.is_dir(),
        "no docs/ here: run `hexd bench report` from the root of the checkout"
    );
    let default = Path::new(DEFAULT_CONFIG_PATH);
    let text = match config {
        Some(p) => {
            std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?
        }
        None if default.exists() => std::fs::read_to_string(default)
            .with_context(|| format!("cannot read {}", default.display()))?,
        None => BUILTIN_CONFIG.to_string(),
    };
    // The commit the numbers are of; a tree with changes says so.
    let commit = std::process::Command::new("git")
        .args(["describe", "--always", "--dirty"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map_or_else(|| "unknown".to_string(), |s| s.trim().to_string());
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get());
    let started = std::time::Instant::now();
    let r = report::generate(cfg, &text, &commit, workers)?;
    let page = docs.join("results.md");
    if check {
        let committed = std::fs::read_to_string(&page)
            .with_context(|| format!("cannot read {}", page.display()))?;
        if let Some((line, was, now)) = report::first_difference(&r.markdown, &committed) {
            anyhow::bail!(
                "{} is stale from line {line}:\n  committed: {was}\n  now:       {now}\nrun `cargo run --release -- bench report` and commit the result",
                page.display()
            );
        }
        eprintln!(
            "{} matches the benches ({:.0} s)",
            page.display(),
            started.elapsed().as_secs_f64()
        );
        return Ok(());
    }
    std::fs::write(&page, &r.markdown)
        .with_context(|| format!("cannot write {}", page.display()))?;
    for path in hexd::bench::plot::write_all(&docs.join("img"), &r.figures)? {
        eprintln!("wrote {}", path.display());
    }
    eprintln!(
        "wrote {} ({:.0} s)",
        page.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// The same numbers twice: markdown for people, JSON for scripts.
fn both<T: serde::Serialize>(t: &T, md: String) -> anyhow::Result<(String, serde_json::Value)> {
    Ok((md, serde_json::to_value(t)?))
}

fn bench(
    which: BenchKind,
    cfg: &Config,
    choice: &BenchChoice,
    json: Option<PathBuf>,
) -> anyhow::Result<()> {
    use hexd::bench::{loop_bench, paper};
    let plot = choice.plot.is_some();
    if !matches!(which, BenchKind::Loop) {
        hexd::bench::record_runs(choice.record.clone());
    }
    let mut figures = Vec::new();
    let (markdown, value) = match which {
        BenchKind::Analysis => {
            let r = hexd::model::grasp::analysis_report(cfg, 121)?;
            let st = hexd::model::stability::stability_report(cfg);
            let ws = hexd::model::stability::walk_stability_report(cfg);
            let md = format!(
                "{}\n{}\n{}",
                r.to_markdown(),
                st.to_markdown(),
                ws.to_markdown()
            );
            both(
                &serde_json::json!({ "grasp": r, "stability": st, "walk_stability": ws }),
                md,
            )?
        }
        BenchKind::Stand => {
            let (t, c) =
                paper::bench_stand_traced(cfg, &choice.terrains_or(&paper::STAND_TERRAINS), plot)?;
            figures = c;
            both(&t, t.markdown())?
        }
        BenchKind::Pause => {
            let (t, c) =
                paper::bench_pause_traced(cfg, &choice.terrains_or(&paper::PAUSE_TERRAINS), plot)?;
            figures = c;
            both(&t, t.markdown())?
        }
        BenchKind::Walk => {
            let terrains = choice.terrains_or(&[paper::WALK_TERRAIN]);
            let (t, c) =
                paper::bench_walk_traced(cfg, &terrains[0], choice.seeds, choice.speed, plot)?;
            figures.extend(c);
            both(&t, t.markdown())?
        }
        BenchKind::Loop => {
            let r = loop_bench::run(cfg, choice.record.as_deref())?;
            both(&r, r.to_markdown())?
        }
        BenchKind::Sim => hexd::bench::sim_speed::run(cfg),
        BenchKind::Campaign => anyhow::bail!("`bench campaign` runs through `campaign`"),
        BenchKind::Report => anyhow::bail!("`bench report` runs through `bench_report`"),
        BenchKind::Thermal => {
            let terrains = choice.terrains_or(&["rocks:1"]);
            let t = hexd::bench::thermal::bench_thermal(
                cfg,
                &terrains[0],
                choice.minutes,
                choice.speed,
                &choice.methods,
            )?;
            both(&t, t.markdown())?
        }
        BenchKind::Turn => {
            let terrains = choice.terrains_or(&["flat"]);
            let t = paper::bench_turn_on(cfg, &terrains[0])?;
            both(&t, t.markdown())?
        }
        BenchKind::Robust | BenchKind::RobustWalk => robust(which, cfg, choice)?,
    };
    println!("{markdown}");
    for path in hexd::bench::recorded_files() {
        eprintln!("recorded {}", path.display());
    }
    if let Some(dir) = &choice.plot {
        for path in hexd::bench::plot::write_all(dir, &figures)? {
            eprintln!("wrote {}", path.display());
        }
    }
    if let Some(path) = json {
        std::fs::write(&path, serde_json::to_string_pretty(&value)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

/// `hexd bench robust` and `robust-walk`: the trials on every worker, with a progress bar on
/// stderr.
fn robust(
    which: BenchKind,
    cfg: &Config,
    choice: &BenchChoice,
) -> anyhow::Result<(String, serde_json::Value)> {
    use std::io::IsTerminal;
    let tty = std::io::stderr().is_terminal();
    let started = std::time::Instant::now();
    let progress = |done: usize, total: usize| {
        let width = 30;
        let filled = done * width / total.max(1);
        let bar = format!(
            "[{}{}] {done}/{total} plants, {:.0} s",
            "#".repeat(filled),
            " ".repeat(width - filled),
            started.elapsed().as_secs_f64()
        );
        if tty {
            eprint!("\r{bar}");
            if done == total {
                eprintln!();
            }
        } else {
            eprintln!("{bar}");
        }
    };
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get());
    let all: Vec<usize> = (0..choice.plants).collect();
    let only = if choice.trials.is_empty() {
        &all
    } else {
        &choice.trials
    };
    if matches!(which, BenchKind::RobustWalk) {
        let t = hexd::bench::robust::walk_trials(
            cfg,
            choice.terrains.first().map(String::as_str),
            only,
            choice.plant_seed,
            workers,
            &progress,
        )?;
        both(&t, t.markdown())
    } else {
        let t = hexd::bench::robust::run_trials(cfg, only, choice.plant_seed, workers, &progress)?;
        both(&t, t.markdown())
    }
}
