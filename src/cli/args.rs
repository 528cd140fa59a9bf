//! The command line's arguments (clap): every subcommand and its options. The help texts are
//! the doc comments here.

use clap::{Parser, Subcommand};
use std::path::PathBuf;

/// Behavior server for a RHex-class hexapod: drives six hip motors over CAN (ODrive CANSimple),
/// runs sit / stand / reactive stand / walk / reactive walk, and speaks MAVLink and HTTP/JSON.
#[derive(Parser, Debug)]
#[command(name = "hexd", version, about, long_about = None)]
pub(crate) struct Cli {
    #[command(subcommand)]
    pub(crate) command: Cmd,
}

#[derive(Subcommand, Debug)]
pub(crate) enum Cmd {
    /// Run the behavior server: control loop, MAVLink endpoint and HTTP API.
    ///
    /// The motor drives are reached through `can.interface` (socketcan, socketcand or the
    /// built-in simulator). Stops cleanly on SIGINT/SIGTERM: legs to a safe pose, axes idle.
    Serve(ServeArgs),
    /// Serve the simulated drives and robot over the socketcand protocol (TCP).
    ///
    /// A second hexd (`can.interface = "socketcand://HOST:PORT/can0"`), python-can or any
    /// socketcand client can then reach the simulated robot as if it were a real CAN bus.
    SimDrive {
        /// Configuration file (TOML) [default: config/xrhex.toml if it exists, else the copy of
        /// it built into the binary].
        #[arg(long, short)]
        config: Option<PathBuf>,
        /// TCP address to listen on.
        #[arg(long, default_value = "127.0.0.1:29536")]
        listen: String,
        /// Terrain, overriding `sim.terrain` (flat, slope:P:R, rocks:SEED, step:H, rubble:SEED, boulders:SEED).
        #[arg(long)]
        terrain: Option<String>,
    },
    /// Lockstep simulated experiments reproducing the paper's tables, and timing benchmarks.
    ///
    /// Deterministic: the same config gives the same numbers. Prints markdown tables.
    Bench(BenchArgs),
    /// Print the OpenAPI 3.1 spec of the HTTP API (YAML), as committed in `api/openapi.yaml`.
    Openapi,
    /// Recordings (MCAP files).
    Record {
        #[command(subcommand)]
        action: RecordCmd,
    },
    /// Validate a configuration file: print the resolved config, or every error (exit 2).
    ///
    /// Unknown keys, wrong types, out-of-range values and inconsistencies (e.g. duplicate node
    /// ids) are all reported with their key path, such as `legs[3].node_id: duplicate of legs[1]`.
    CheckConfig {
        /// Configuration file (TOML).
        file: PathBuf,
    },
    /// Print what the config key declarations generate: the default configuration or the key
    /// table of docs/configuration.md.
    #[command(group(clap::ArgGroup::new("what").required(true)))]
    Config {
        /// Print the default configuration with every key's doc, unit and range: the committed
        /// `config/xrhex.toml`, byte for byte.
        #[arg(long, group = "what")]
        print_default: bool,
        /// Print the key table of docs/configuration.md (markdown, its markers included).
        #[arg(long, group = "what")]
        print_table: bool,
    },
}

// `serve`'s options (the help text is the `Serve` variant's doc comment).
#[derive(clap::Args, Debug)]
pub(crate) struct ServeArgs {
    /// Configuration file (TOML) [default: config/xrhex.toml if it exists, else the copy of
    /// it built into the binary].
    #[arg(long, short)]
    pub(crate) config: Option<PathBuf>,
    /// Use the built-in simulator regardless of `can.interface`.
    #[arg(long)]
    pub(crate) sim: bool,
    /// Override `can.interface`: `sim`, `socketcan:can0` or `socketcand://HOST:PORT/can0`
    /// (e.g. a `hexd sim-drive` or a CAN gateway on the network).
    #[arg(long, value_name = "IFACE", conflicts_with = "sim")]
    pub(crate) can_interface: Option<String>,
    /// Override `http.listen` (IP:PORT).
    #[arg(long, value_name = "ADDR")]
    pub(crate) http_listen: Option<String>,
    /// Override `mavlink.listen` (IP:PORT, UDP).
    #[arg(long, value_name = "ADDR")]
    pub(crate) mavlink_listen: Option<String>,
    /// Record everything into this MCAP file from the start (open it in Foxglove); stopped
    /// and finished at shutdown or by `POST /api/v1/recording`. Never overwrites a file.
    #[arg(long, value_name = "FILE.mcap")]
    pub(crate) record: Option<PathBuf>,
    /// With --sim: also send the simulator's IMU as a MAVLink stream (ATTITUDE_QUATERNION
    /// and ATTITUDE at `imu.stream_rate_hz`) to this UDP address, `udp:HOST:PORT`: what an
    /// IMU board sends, for `imu.source = "mavlink:udp:…"`.
    #[arg(long, value_name = "udp:HOST:PORT")]
    pub(crate) imu_stream: Option<String>,
    /// Override `imu.source` (`none`, `sim`, `mavlink:udp:HOST:PORT`,
    /// `mavlink:serial:PORT:BAUD`).
    #[arg(long, value_name = "SOURCE")]
    pub(crate) imu_source: Option<String>,
}

// `bench`'s options (the help text is the `Bench` variant's doc comment).
#[derive(clap::Args, Debug)]
pub(crate) struct BenchArgs {
    /// Which experiment.
    #[arg(value_enum)]
    pub(crate) which: BenchKind,
    /// Configuration file (TOML) [default: config/xrhex.toml if it exists, else the copy of
    /// it built into the binary].
    #[arg(long, short)]
    pub(crate) config: Option<PathBuf>,
    /// Also write the numbers as JSON to this file.
    #[arg(long)]
    pub(crate) json: Option<PathBuf>,
    /// `stand`, `pause`, `walk`, `turn`, `thermal`, `robust-walk`: run on this terrain
    /// instead of the default (repeat for several rows; `walk`, `turn`, `thermal` and
    /// `robust-walk` take one; on `rocks:S`/`rubble:S`/`boulders:S` walk trial k walks field
    /// S+k−1, and robust-walk plant i field S+i). Same syntax as `sim.terrain`: flat,
    /// slope:P:R, rocks:SEED, step:H, rubble:SEED, boulders:SEED.
    #[arg(long)]
    pub(crate) terrain: Vec<String>,
    /// `walk`: number of seeds per method (seeds 1..=N; default 10, as the paper's Table IV).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub(crate) seeds: Option<u64>,
    /// `robust`: number of randomised plants (default 50).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=10000))]
    pub(crate) plants: Option<u64>,
    /// `robust`: run only trial N (0-based, as numbered in the table; repeat for several):
    /// the same plant as in the full run of the same --seed.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(0..10000))]
    pub(crate) trial: Vec<u64>,
    /// `robust`: seed of the plant draws (default 1); the same seed draws the same plants.
    /// `campaign`: seed of the commands, faults and simulator (default 1).
    /// `thermal`: `sim.seed` (the simulator's noise and homing errors, the IMU's draws).
    #[arg(long)]
    pub(crate) seed: Option<u64>,
    /// `campaign`: simulated hours of operation (default 1).
    #[arg(long)]
    pub(crate) hours: Option<f64>,
    /// `campaign`: the simulator's plant, `quasi_static` (default: fast) or `dynamic`.
    #[arg(long, value_enum)]
    pub(crate) plant: Option<CampaignPlant>,
    /// `stand`, `pause`, `walk`: also write SVG plots into this folder, one per terrain
    /// (`walk`: seed 1): copper loss and leg angles over time, open loop vs. reactive.
    #[arg(long, value_name = "DIR")]
    pub(crate) plot: Option<PathBuf>,
    /// `stand`, `pause`, `walk`, `turn`, `loop`: record every lockstep run as MCAP (the
    /// first run to FILE, run n to FILE-n.mcap; each file's metadata names its run). Never
    /// overwrites. `loop` measures once without and once with the recording.
    #[arg(long, value_name = "FILE.mcap")]
    pub(crate) record: Option<PathBuf>,
    /// `thermal`: simulated minutes of walking per method (default 10; 0.05..=120).
    #[arg(long)]
    pub(crate) minutes: Option<f64>,
    /// Override `imu.source` for the run: `sim` (the plant's attitude with the configured
    /// noise: gravity's upside-down check, and the walks' tilt guard where `walk.tilt_guard`
    /// is on) or `none` (no IMU: neither; the shipped config has none).
    #[arg(long, value_name = "SOURCE")]
    pub(crate) imu_source: Option<String>,
    /// `thermal`, `walk`: the commanded walking speed, a fraction of full speed (default 1;
    /// 0.1..=1).
    #[arg(long)]
    pub(crate) speed: Option<f64>,
    /// `report`: do not write; run the benches and fail if `docs/results.md` differs.
    #[arg(long)]
    pub(crate) check: bool,
    /// `thermal`: run only this walk (repeat for several; default: every walk, in the table's
    /// order).
    #[arg(long, value_enum)]
    pub(crate) method: Vec<ThermalMethodArg>,
}

/// `bench thermal --method`.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub(crate) enum ThermalMethodArg {
    /// The stiff walk (the stand's gains, no stall handling, no heat constraint).
    Stiff,
    /// The default compliant walk.
    Walk,
    /// The compliant reactive walk.
    Reactive,
    /// The compliant walk without its heat constraint.
    WalkNoHeat,
    /// The compliant reactive walk without its heat constraint.
    ReactiveNoHeat,
}

#[derive(Subcommand, Debug)]
pub(crate) enum RecordCmd {
    /// Copy what a recording that did not finish (crash, SIGKILL, power cut, full disk) holds
    /// into a new, finished MCAP file that every MCAP reader opens. Never overwrites OUT.
    ///
    /// A recording closes and syncs a chunk every second, so at most about the last second is
    /// lost; a finished file is copied whole.
    Recover {
        /// The unfinished recording.
        input: PathBuf,
        /// The new file.
        output: PathBuf,
    },
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub(crate) enum BenchKind {
    /// The paper's planar grasp analysis: γ₁/γ₂ bounds and decomposition errors over U².
    Analysis,
    /// Table II: open-loop stand vs. reactive stand on six terrains.
    Stand,
    /// Table III: walk, then open-loop stand vs. pause-and-stand on three terrains.
    Pause,
    /// Table IV: normal vs. reactive walk over a 9.2 cm step, 10 seeds each.
    Walk,
    /// Control-loop cycle time (median, p99) at `control.rate_hz` and the CAN bus load.
    Loop,
    /// Lockstep simulator speed: simulated seconds per wall-clock second.
    Sim,
    /// The reactive stand with the default gains on randomised plants and terrains.
    Robust,
    /// The walk and the reactive walk with the default gains on randomised plants, over Table
    /// IV's step (the plants of `robust`; --plants, --trial, --seed as there; default 5 plants).
    RobustWalk,
    /// Turning: yaw rate and forward speed at turn ±1, speed 0 and 1.
    Turn,
    /// Fault campaign: simulated hours of random operator commands on both links and random
    /// faults, invariants checked every cycle; exits non-zero on a violation.
    Campaign,
    /// Minutes of full-speed walking (stiff walk, walk, reactive walk): the windings' heat.
    Thermal,
    /// Write `docs/results.md` and its figures from the quick deterministic benches (run from
    /// the checkout); with --check, fail if the committed page differs.
    Report,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub(crate) enum CampaignPlant {
    QuasiStatic,
    Dynamic,
}
