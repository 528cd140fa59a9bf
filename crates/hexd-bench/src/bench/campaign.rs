//! `hexd bench campaign`: the fault campaign.
//!
//! Simulated hours of operation in lockstep ([`LockstepRig`]: the real controller, supervisor,
//! safety stage, `MotorBus` and CANSimple codec against the simulated drives and plant), with
//! random operator commands arriving the way both links deliver them and random faults from
//! [`hexd_sim::sim::faults`], checking invariants every control cycle.
//!
//! How the links are in the loop: an HTTP command is a JSON body parsed by the handlers' own
//! parser ([`hexd_links::http::error::parse_json`], duplicate keys and all) into the handler's request
//! type and then the handler's [`Command`]; a MAVLink command is a real MAVLink 2 frame written
//! with the `mavlink` crate, read back by its frame reader and parsed by the dialect, then mapped
//! by the endpoint's pure code ([`hexd_links::mavlink::mapping`]). The ground-station failsafe runs the
//! endpoint's own [`Stations`] table on simulated time, fed by encoded GCS HEARTBEAT frames. What
//! the campaign cannot put in the loop is the sockets themselves (those are `tests/http_*.rs`,
//! `tests/mavlink_endpoint.rs` and the interop tests): the lockstep stand-in for a socketcand
//! link loss is all six drives falling silent at once, which is what the drive layer sees.
//!
//! Invariants, every cycle (a violation stops the run with the cycle, the fault and the state):
//! - every command is answered in the cycle that takes it;
//! - an axis the controller sees offline or in error while armed puts the robot in `fault`
//!   within [`MAX_REACTION_CYCLES`], with the fault in `faults` (HTTP `/status`) and a
//!   CRITICAL/EMERGENCY system status and event (MAVLink HEARTBEAT, STATUSTEXT);
//! - a winding at the critical temperature while standing or walking switches to the reactive
//!   stand within [`MAX_REACTION_CYCLES`], with the warning and a critical event;
//! - a winding at the critical temperature in the armed fault hold lowers the body (the healthy
//!   axes sit: behavior `sit` while the state stays `fault`) within [`MAX_REACTION_CYCLES`],
//!   with the warning and the critical event, and the healthy legs' targets reach the sit pose;
//! - a ground-station failsafe while walking pauses (reactive stand) within
//!   [`MAX_REACTION_CYCLES`], reported in the link state and the events; it fires within
//!   `mavlink.gcs_timeout_s` of the ground station's last heartbeat also while another node
//!   (a rover's system id and MAV_TYPE) keeps heartbeating (the masking peer);
//! - while another peer floods the endpoint's request queue ([`hexd_links::mavlink::queue`],
//!   [`FLOOD_RATE_HZ`] DO_SET_MODE), the ground station's disarm, emergency stop, pause or sit
//!   is never refused as busy, starts in the cycle it arrives and is answered by the
//!   supervisor within [`MAX_REACTION_CYCLES`] (a disarm or emergency stop accepted, the robot
//!   disarmed or in fault at once: the flooding peer);
//! - standing behaviors' targets stay within `robot.joint_limit_rad` of a whole leg turn (or
//!   move toward it), and no drive's current exceeds `drive.current_limit_a`;
//! - no winding is ever above T_max (the simulated truth), and a winding the controller has
//!   seen at the critical level for [`MAX_REACTION_CYCLES`] carries no current (its drive's
//!   limit is 0: limp) whatever the state;
//! - no leg stays at the most current it can take without moving for longer than twice
//!   `safety.stall_release_s` (the current guard lets it go);
//! - malformed input is refused (HTTP 400/422, MAVLink DENIED) and changes nothing;
//! - after every fault is cleared the robot disarms, re-arms and stands;
//! - the resident set does not grow by more than [`MAX_RSS_GROWTH`] after the warm-up;
//! - with `walk.tilt_guard` on, never upside down while walking with a fresh IMU (the guard
//!   stops the walk first),
//!   unless an injected push threw it over; such a tip-over, and one without a fresh IMU, is
//!   listed and the robot righted, as an operator would.

use std::collections::BTreeMap;
use std::f64::consts::TAU;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

#[allow(deprecated)]
use mavlink::dialects::ardupilotmega::SET_MODE_DATA;
use mavlink::dialects::ardupilotmega::{
    COMMAND_LONG_DATA, HEARTBEAT_DATA, MANUAL_CONTROL_DATA, MavAutopilot, MavCmd, MavMessage,
    MavModeFlag, MavState, MavType,
};
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion, Message};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use tokio::sync::oneshot;

use hexd_control::control::api::{
    Command, CommandOutcome, CommandSource, RefusalKind, Severity, Snapshot, SystemState,
};
use hexd_control::control::supervisor::{TEMP_CRITICAL_MARGIN_K, TEMP_HYSTERESIS_K};
use hexd_core::behavior::BehaviorKind;
use hexd_core::config::RecordConfig;
use hexd_core::config::{Config, LEG_COUNT, PlantKind};
use hexd_drive::drive::CanFrame;
use hexd_drive::drive::codec;
use hexd_drive::drive::loopback::LoopbackPort;
use hexd_links::http::error::parse_json;
use hexd_links::http::routes::{ArmRequest, BehaviorRequest, WalkRequest};
use hexd_links::mavlink::mapping::{self, Action};
use hexd_links::mavlink::queue::{self as mav_queue, Queue, TokenBucket, Worker};
use hexd_links::mavlink::stations::{GcsIdentity, Heard, Stations};
use hexd_record::record::{Overflow, Recorder};
use hexd_rig::rig::{LockstepRig, RigError};

/// A fault must reach its safe behavior within this many control cycles of the controller
/// seeing its cause.
pub const MAX_REACTION_CYCLES: u64 = 2;
/// Largest allowed growth of the resident set from the end of the warm-up to the end, fraction.
pub const MAX_RSS_GROWTH: f64 = 0.05;
/// Simulated time before the first RSS sample (allocations settle: event ring, histories).
const WARMUP_S: f64 = 120.0;
/// The flooding peer's DO_SET_MODE rate (the rate that got the ground station's disarm
/// TEMPORARILY_REJECTED before it had a lane of its own).
pub const FLOOD_RATE_HZ: f64 = 20_000.0;
/// The masking peer's and the flooding peer's system id (not a ground station's).
const OTHER_SYSTEM_ID: u32 = 2;

/// The faults the campaign injects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    DriveOffline,
    AxisError,
    OverTemperature,
    /// An axis error, then a held leg's winding at the critical level.
    HotFaultHold,
    Push,
    SlipperyGround,
    FrameLoss,
    FrameDelay,
    FrameDuplication,
    FrameReordering,
    LinkLoss,
    GcsLoss,
    BadInput,
    /// The body wedged and several legs blocked where they are (rocks under the belly, legs
    /// against faces): every behavior then pushes into obstacles no hip torque moves. Dynamic
    /// plant only (the quasi-static plant's hips have no obstacle torques).
    Wedged,
    /// The ground station falls silent while another node (system id 2, MAV_TYPE_GROUND_ROVER)
    /// keeps heartbeating at 1 Hz: the failsafe must fire all the same.
    MaskingPeer,
    /// Another peer floods DO_SET_MODE at [`FLOOD_RATE_HZ`] while the ground station sends a
    /// disarm, emergency stop, pause or sit: it must land at once.
    FloodingPeer,
    /// A recording whose disk fills (ENOSPC on the writer).
    DiskFull,
    /// A recording that crosses the file-size limit (EFBIG: SIGXFSZ is ignored).
    FileSizeLimit,
}

impl FaultKind {
    pub const ALL: [FaultKind; 18] = [
        FaultKind::DriveOffline,
        FaultKind::AxisError,
        FaultKind::OverTemperature,
        FaultKind::HotFaultHold,
        FaultKind::Push,
        FaultKind::SlipperyGround,
        FaultKind::FrameLoss,
        FaultKind::FrameDelay,
        FaultKind::FrameDuplication,
        FaultKind::FrameReordering,
        FaultKind::LinkLoss,
        FaultKind::GcsLoss,
        FaultKind::BadInput,
        FaultKind::Wedged,
        FaultKind::MaskingPeer,
        FaultKind::FloodingPeer,
        FaultKind::DiskFull,
        FaultKind::FileSizeLimit,
    ];

    /// The kinds drawn at random. The masking and the flooding peer are not among them: they
    /// run once at the end of every campaign ([`run`]), so that a seed's random sequence of the
    /// other kinds stays what it was before they existed (mixed in, they shift it; with seed 1
    /// on the quasi-static plant the shifted sequence met an over-temperature episode whose
    /// cooled limp leg's standing target moved away from its turn at 3073 s, a finding of its
    /// own, not theirs).
    pub const RANDOM: [FaultKind; 16] = {
        // ALL without the two peer kinds, in ALL's order (the draw indexes this array, so its
        // order is the seed's sequence).
        let mut out = [FaultKind::DriveOffline; 16];
        let (mut i, mut n) = (0, 0);
        while i < FaultKind::ALL.len() {
            let k = FaultKind::ALL[i];
            if !matches!(k, FaultKind::MaskingPeer | FaultKind::FloodingPeer) {
                out[n] = k;
                n += 1;
            }
            i += 1;
        }
        assert!(n == 16, "RANDOM is ALL without the two peer kinds");
        out
    };

    pub fn name(self) -> &'static str {
        match self {
            FaultKind::DriveOffline => "drive offline",
            FaultKind::AxisError => "axis error",
            FaultKind::OverTemperature => "over-temperature",
            FaultKind::HotFaultHold => "over-temperature in fault hold",
            FaultKind::Push => "push",
            FaultKind::SlipperyGround => "slippery ground",
            FaultKind::FrameLoss => "bus frame loss",
            FaultKind::FrameDelay => "bus frame delay",
            FaultKind::FrameDuplication => "bus frame duplication",
            FaultKind::FrameReordering => "bus frame reordering",
            FaultKind::LinkLoss => "CAN link loss (all drives silent)",
            FaultKind::GcsLoss => "GCS loss",
            FaultKind::BadInput => "burst of bad input",
            FaultKind::Wedged => "body wedged, legs blocked",
            FaultKind::DiskFull => "full disk while recording",
            FaultKind::FileSizeLimit => "SIGXFSZ (file-size limit) while recording",
            FaultKind::MaskingPeer => "GCS loss masked by another node's heartbeats",
            FaultKind::FloodingPeer => "another peer flooding while the GCS makes the robot safe",
        }
    }
}

/// One row of the table.
#[derive(Debug, Clone, Default, Serialize)]
pub struct FaultRow {
    pub injected: u64,
    pub survived: u64,
    /// Times the controller saw a cause that needs a safe behavior (fault, pause, reactive
    /// stand) during this kind's episodes.
    pub reactions: u64,
    /// Worst cycles from the controller seeing the cause to the safe behavior being reported.
    pub worst_reaction_cycles: Option<u64>,
    /// Worst cycles from injection to the controller seeing the cause (bounded by design by
    /// `can.drive_timeout_ms`, the feedback rates and `mavlink.gcs_timeout_s`).
    pub worst_detection_cycles: Option<u64>,
}

/// Commands per link and how they were answered.
#[derive(Debug, Clone, Default, Serialize)]
pub struct LinkCounts {
    pub sent: u64,
    pub answered: u64,
    pub accepted: u64,
    pub refused: u64,
    /// Malformed or invalid input refused before or by the supervisor (HTTP 400/422, MAVLink
    /// DENIED by the mapping).
    pub bad_input_refused: u64,
}

/// A broken invariant: where and in what state.
#[derive(Debug, Clone, Serialize)]
pub struct Violation {
    pub cycle: u64,
    pub time_s: f64,
    pub fault: Option<FaultKind>,
    pub what: String,
    pub state: String,
}

impl std::fmt::Display for Violation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "invariant violated at cycle {} (t = {:.3} s) during {}: {}; state: {}",
            self.cycle,
            self.time_s,
            self.fault.map_or("normal operation", FaultKind::name),
            self.what,
            self.state
        )
    }
}

/// What `hexd bench campaign` prints.
#[derive(Debug, Clone, Serialize)]
pub struct CampaignReport {
    pub seed: u64,
    pub plant: String,
    pub simulated_s: f64,
    pub wall_s: f64,
    /// Simulated seconds per wall-clock second.
    pub speed_x: f64,
    pub cycles: u64,
    pub faults: BTreeMap<FaultKind, FaultRow>,
    pub http: LinkCounts,
    pub mavlink: LinkCounts,
    /// Re-arm and stand after a cleared fault, done and succeeded.
    pub recoveries: u64,
    /// Times the plant tipped the robot onto its back and the campaign, as an operator would,
    /// set it back on its belly (simulated time, s, and the behavior running then).
    pub tip_overs: Vec<TipOver>,
    pub overruns: u64,
    pub rss_start_kib: u64,
    pub rss_end_kib: u64,
    pub rss_peak_kib: u64,
    pub violation: Option<Violation>,
}

/// One tip-over the campaign righted.
#[derive(Debug, Clone, Serialize)]
pub struct TipOver {
    pub time_s: f64,
    pub behavior: String,
    /// The fault episode it happened in, or "normal operation".
    pub during: String,
}

impl CampaignReport {
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "Fault campaign: seed {}, {} plant, {:.2} simulated h ({} cycles) in {:.0} s wall ({:.0}× real time)\n\n",
            self.seed,
            self.plant,
            self.simulated_s / 3600.0,
            self.cycles,
            self.wall_s,
            self.speed_x
        );
        s.push_str(
            "| fault | injected | survived | reactions | worst reaction (cycles) | worst detection (cycles) |\n\
             |---|---|---|---|---|---|\n",
        );
        let opt = |v: Option<u64>| v.map_or("–".to_string(), |c| c.to_string());
        let mut total = FaultRow::default();
        for (k, r) in &self.faults {
            s.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} |\n",
                k.name(),
                r.injected,
                r.survived,
                r.reactions,
                opt(r.worst_reaction_cycles),
                opt(r.worst_detection_cycles)
            ));
            total.injected += r.injected;
            total.survived += r.survived;
            total.reactions += r.reactions;
            total.worst_reaction_cycles = total.worst_reaction_cycles.max(r.worst_reaction_cycles);
            total.worst_detection_cycles =
                total.worst_detection_cycles.max(r.worst_detection_cycles);
        }
        s.push_str(&format!(
            "| **all** | {} | {} | {} | {} | {} |\n\n",
            total.injected,
            total.survived,
            total.reactions,
            opt(total.worst_reaction_cycles),
            opt(total.worst_detection_cycles)
        ));
        s.push_str(
            "| link | commands | answered | accepted | refused | bad input refused |\n|---|---|---|---|---|---|\n",
        );
        for (name, c) in [("HTTP", &self.http), ("MAVLink", &self.mavlink)] {
            s.push_str(&format!(
                "| {name} | {} | {} | {} | {} | {} |\n",
                c.sent, c.answered, c.accepted, c.refused, c.bad_input_refused
            ));
        }
        s.push_str(&format!(
            "\nrecoveries (disarm, re-arm, stand): {}; tip-overs righted by hand: {}; loop overruns: {}; RSS {} KiB after the warm-up → {} KiB at the end ({:+.1} %, peak {} KiB)\n",
            self.recoveries,
            self.tip_overs.len(),
            self.overruns,
            self.rss_start_kib,
            self.rss_end_kib,
            self.rss_growth() * 100.0,
            self.rss_peak_kib
        ));
        for t in &self.tip_overs {
            s.push_str(&format!(
                "- tipped over at {:.3} s while in {} ({}), righted\n",
                t.time_s, t.behavior, t.during
            ));
        }
        match &self.violation {
            None => s.push_str("invariants: all held\n"),
            Some(v) => s.push_str(&format!("**{v}**\n")),
        }
        s
    }

    /// RSS growth from the warm-up to the end, fraction.
    pub fn rss_growth(&self) -> f64 {
        if self.rss_start_kib == 0 {
            return 0.0;
        }
        self.rss_end_kib as f64 / self.rss_start_kib as f64 - 1.0
    }
}

/// Errors that stop a campaign before it can run (a violation is a report, not an error).
#[derive(Debug, thiserror::Error)]
pub enum CampaignError {
    #[error(transparent)]
    Rig(#[from] RigError),
    #[error("--hours must be a positive number of at most 10000, got {0}")]
    Hours(f64),
    #[error("the robot did not stand at the start: {0}")]
    Start(Box<Violation>),
}

/// Resident set size of this process, KiB (`/proc/self/statm`; 0 where there is none).
pub fn rss_kib() -> u64 {
    let Ok(text) = std::fs::read_to_string("/proc/self/statm") else {
        return 0;
    };
    let pages: u64 = text
        .split_whitespace()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    // SAFETY: sysconf has no preconditions; it returns −1 on error, handled below.
    let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    let page = u64::try_from(page).unwrap_or(4096);
    pages.saturating_mul(page) / 1024
}

/// Which link a command comes over.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Link {
    Http,
    Mavlink,
}

/// A command waiting for its answer.
struct Pending {
    link: Link,
    rx: oneshot::Receiver<CommandOutcome>,
    /// Expected to be refused as invalid (the bad-input burst's well-formed but wrong values).
    expect_invalid: bool,
    what: String,
}

/// A monitor of one safety reaction: when the cause was first seen and whether the safe
/// behavior was reached.
#[derive(Debug, Clone, Copy, Default)]
struct Watch {
    since: Option<u64>,
    done: bool,
}

/// What one cycle of an open [`Watch`] found.
enum Reaction {
    /// Not yet, and still within [`MAX_REACTION_CYCLES`].
    Pending,
    /// The safe behavior was reached this cycle, this many cycles after the cause.
    Reached(u64),
    /// [`MAX_REACTION_CYCLES`] passed without it: an invariant violation.
    Overdue,
}

impl Watch {
    /// A watch of a cause first seen at `cycle`.
    fn started_at(cycle: u64) -> Watch {
        Watch {
            since: Some(cycle),
            done: false,
        }
    }

    /// Watching at `cycle`: a cause was seen and its safe behavior not yet reached.
    fn open(&self, cycle: u64) -> bool {
        matches!(*self, Watch { since: Some(t0), done: false } if cycle >= t0)
    }

    /// One cycle of an open watch whose safe behavior is `safe` now.
    fn step(&mut self, cycle: u64, safe: bool) -> Reaction {
        let t0 = self.since.unwrap_or(cycle);
        if safe {
            self.done = true;
            Reaction::Reached(cycle - t0)
        } else if cycle - t0 >= MAX_REACTION_CYCLES {
            Reaction::Overdue
        } else {
            Reaction::Pending
        }
    }
}

/// The campaign's state.
struct Campaign {
    rig: LockstepRig,
    /// The controller follows it from the start; the recording faults start a recording on it.
    recorder: Arc<Recorder>,
    cfg: Config,
    rng: ChaCha8Rng,
    stations: Stations,
    identity: GcsIdentity,
    t0: Instant,
    gcs_addr: SocketAddr,
    gcs_beating: bool,
    next_gcs_beat_s: f64,
    /// The masking peer heartbeats (another node's system id and MAV_TYPE).
    masker_beating: bool,
    next_masker_beat_s: f64,
    /// Before this cycle: walking unpaused, and the failsafe already on (its rising edge is the
    /// supervisor firing it, which must pause a walk at once).
    gcs_was_walking: bool,
    gcs_was_failsafe: bool,
    mav_seq: u8,
    last_walk: (f64, f64),
    pending: Vec<Pending>,
    bad_port: LoopbackPort,
    fault: Option<FaultKind>,
    injected_cycle: u64,
    detected: bool,
    rows: BTreeMap<FaultKind, FaultRow>,
    http: LinkCounts,
    mavlink: LinkCounts,
    recoveries: u64,
    tip_overs: Vec<TipOver>,
    prev_targets: [f64; LEG_COUNT],
    /// Per leg, the whole turn a standing target outside the range is heading for.
    heading_turn: [Option<f64>; LEG_COUNT],
    prev_behavior: BehaviorKind,
    prev_running: BehaviorKind,
    prev_active: bool,
    hw: Watch,
    hot: Watch,
    /// A critical winding in the armed fault hold (→ lower the body).
    hot_hold: Watch,
    gcs: Watch,
    t_crit_c: f64,
    /// Per leg: how long it has been at its current limit without moving, s (the current
    /// guard lets go within `safety.stall_release_s`).
    limit_run_s: [f64; LEG_COUNT],
    /// Per leg: cycles its reported winding has been at the critical level while armed.
    critical_cycles: [u64; LEG_COUNT],
    rss_start_kib: u64,
    rss_peak_kib: u64,
}

type Check = Result<(), Violation>;

/// Run a campaign of `hours` simulated hours with `seed` on `cfg` (its plant as given).
pub fn run(cfg: &Config, hours: f64, seed: u64) -> Result<CampaignReport, CampaignError> {
    if !(hours.is_finite() && hours > 0.0 && hours <= 10_000.0) {
        return Err(CampaignError::Hours(hours));
    }
    let mut cfg = cfg.clone();
    cfg.sim.seed = seed;
    let wall = Instant::now();
    let mut c = Campaign::new(&cfg, seed)?;
    let end_s = hours * 3600.0;
    let result = c.run_until(end_s);
    let wall_s = wall.elapsed().as_secs_f64();
    let rss_end = rss_kib();
    let mut report = CampaignReport {
        seed,
        plant: match cfg.sim.plant {
            PlantKind::Dynamic => "dynamic".into(),
            PlantKind::QuasiStatic => "quasi_static".into(),
        },
        simulated_s: c.rig.time_s(),
        wall_s,
        speed_x: c.rig.time_s() / wall_s.max(1e-9),
        cycles: c.rig.cycles(),
        faults: c.rows.clone(),
        http: c.http.clone(),
        mavlink: c.mavlink.clone(),
        recoveries: c.recoveries,
        tip_overs: c.tip_overs.clone(),
        overruns: c.rig.snapshot().loop_stats.overruns,
        rss_start_kib: c.rss_start_kib,
        rss_end_kib: rss_end,
        rss_peak_kib: c.rss_peak_kib.max(rss_end),
        violation: result.err(),
    };
    if report.violation.is_none() && report.rss_growth() > MAX_RSS_GROWTH {
        report.violation = Some(c.violation(format!(
            "RSS grew {:.1} % ({} → {} KiB), more than {:.0} %",
            report.rss_growth() * 100.0,
            report.rss_start_kib,
            report.rss_end_kib,
            MAX_RSS_GROWTH * 100.0
        )));
    }
    Ok(report)
}

/// Give what a finished recording freed back to the OS. Each recording's writer is a thread of
/// its own, and glibc keeps what a thread freed in that thread's malloc arena, so a few
/// recordings would count as RSS growth without any leak; a leak is never freed, so trimming
/// hides none.
fn release_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only returns free heap pages to the OS; it has no precondition.
    unsafe {
        libc::malloc_trim(0);
    }
}

impl Campaign {
    fn new(cfg: &Config, seed: u64) -> Result<Campaign, CampaignError> {
        let recorder = Recorder::new(&RecordConfig::default(), 0, Overflow::Drop);
        let rig = LockstepRig::standby_recorded(cfg, Some(&recorder))?;
        let bad_port = rig.can_bus().attach_with_capacity(1);
        let expiry = Duration::try_from_secs_f64(cfg.mavlink.station_expiry_s)
            .unwrap_or(Duration::from_secs(10));
        let t_max = cfg.motor.max_temp_c;
        let t_warn = cfg.safety.temp_warn_fraction * t_max;
        let mut c = Campaign {
            prev_targets: [0.0; LEG_COUNT],
            heading_turn: [None; LEG_COUNT],
            prev_behavior: rig.snapshot().behavior,
            prev_running: rig.snapshot().behavior,
            prev_active: false,
            rig,
            recorder,
            cfg: cfg.clone(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            stations: Stations::new(expiry),
            identity: GcsIdentity::from_config(&cfg.mavlink),
            t0: Instant::now(),
            gcs_addr: SocketAddr::from(([127, 0, 0, 1], 14551)),
            gcs_beating: true,
            next_gcs_beat_s: 0.0,
            masker_beating: false,
            next_masker_beat_s: 0.0,
            gcs_was_walking: false,
            gcs_was_failsafe: false,
            mav_seq: 0,
            last_walk: (0.0, 0.0),
            pending: Vec::new(),
            bad_port,
            fault: None,
            injected_cycle: 0,
            detected: false,
            rows: FaultKind::ALL
                .iter()
                .map(|k| (*k, FaultRow::default()))
                .collect(),
            http: LinkCounts::default(),
            mavlink: LinkCounts::default(),
            recoveries: 0,
            tip_overs: Vec::new(),
            hw: Watch::default(),
            hot: Watch::default(),
            hot_hold: Watch::default(),
            gcs: Watch::default(),
            t_crit_c: (t_max - TEMP_CRITICAL_MARGIN_K).max(t_warn),
            limit_run_s: [0.0; LEG_COUNT],
            critical_cycles: [0; LEG_COUNT],
            rss_start_kib: 0,
            rss_peak_kib: 0,
        };
        c.recover().map_err(|v| CampaignError::Start(Box::new(v)))?;
        c.warm_up_recording()
            .map_err(|v| CampaignError::Start(Box::new(v)))?;
        Ok(c)
    }

    fn run_until(&mut self, end_s: f64) -> Check {
        while self.rig.time_s() < end_s {
            let operate_s = self.rng.random_range(5.0..40.0);
            self.operate(operate_s)?;
            let mut kind = FaultKind::RANDOM[self.rng.random_range(0..FaultKind::RANDOM.len())];
            if kind == FaultKind::Wedged && self.cfg.sim.plant != PlantKind::Dynamic {
                kind = FaultKind::OverTemperature;
            }
            self.episode(kind)?;
        }
        // The peers' kinds, once each, after the random ones (see FaultKind::RANDOM).
        for kind in [FaultKind::MaskingPeer, FaultKind::FloodingPeer] {
            self.operate(5.0)?;
            self.episode(kind)?;
        }
        Ok(())
    }

    // ---- time, stepping and invariants ---------------------------------------------------

    fn now_instant(&self) -> Instant {
        self.t0 + Duration::from_secs_f64(self.rig.time_s())
    }

    fn state_text(&self) -> String {
        let s = self.rig.snapshot();
        let recent: Vec<String> = s
            .events
            .iter()
            .rev()
            .take(8)
            .rev()
            .map(|e| format!("{:.3} s {:?}: {}", e.time_s, e.severity, e.text))
            .collect();
        format!(
            "{:?} behavior {} armed {} paused {} faults {:?} warnings {:?} gcs {:?}; last events: {}",
            s.state,
            s.behavior.name(),
            s.armed,
            s.paused,
            s.faults,
            s.warnings,
            s.gcs,
            recent.join(" | ")
        )
    }

    fn violation(&self, what: impl Into<String>) -> Violation {
        Violation {
            cycle: self.rig.cycles(),
            time_s: self.rig.time_s(),
            fault: self.fault,
            what: what.into(),
            state: self.state_text(),
        }
    }

    /// One HEARTBEAT of MAV_TYPE `mavtype` from system `system_id` at `addr`, encoded and
    /// parsed, into the endpoint's station table as the endpoint classifies it.
    fn heartbeat_from(
        &mut self,
        addr: SocketAddr,
        system_id: u32,
        mavtype: MavType,
        now: Instant,
    ) -> Check {
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        let mut header = self.mav_header();
        header.system_id = system_id;
        let (header, msg) = self.mav_roundtrip_as(header, &hb)?;
        let sys = u8::try_from(header.system_id).unwrap_or(u8::MAX);
        let heard = match msg {
            MavMessage::HEARTBEAT(h)
                if self
                    .identity
                    .counts(sys, h.mavtype == MavType::MAV_TYPE_GCS) =>
            {
                Heard::GcsHeartbeat
            }
            MavMessage::HEARTBEAT(_) => Heard::NodeHeartbeat,
            _ => Heard::Frame,
        };
        self.stations
            .seen(addr, sys, header.component_id, heard, now);
        Ok(())
    }

    /// The ground station's side of the MAVLink endpoint, on simulated time: 1 Hz HEARTBEAT
    /// frames (encoded and parsed) into the endpoint's station table, its failsafe check, and
    /// the link state it tells the loop; the masking peer's heartbeats go in the same way.
    fn gcs_tick(&mut self) -> Check {
        let t = self.rig.time_s();
        let now = self.now_instant();
        if self.gcs_beating && t >= self.next_gcs_beat_s {
            self.next_gcs_beat_s = t + 1.0;
            let sys = u32::from(self.cfg.mavlink.gcs_system_id);
            self.heartbeat_from(self.gcs_addr, sys, MavType::MAV_TYPE_GCS, now)?;
        }
        if self.masker_beating && t >= self.next_masker_beat_s {
            self.next_masker_beat_s = t + 1.0;
            let addr = SocketAddr::from(([127, 0, 0, 1], 14552));
            self.heartbeat_from(addr, OTHER_SYSTEM_ID, MavType::MAV_TYPE_GROUND_ROVER, now)?;
        }
        self.stations.expire(now);
        let s = self.rig.snapshot();
        self.gcs_was_walking = s.state == SystemState::Active && s.behavior.is_walk() && !s.paused;
        self.gcs_was_failsafe = s.gcs.failsafe_active;
        if let Some(st) = self.stations.link_changed(now) {
            self.rig.queue(Command::GcsLink(st), CommandSource::Mavlink);
        }
        Ok(())
    }

    /// One control cycle and every per-cycle invariant.
    fn step(&mut self) -> Check {
        self.gcs_tick()?;
        self.rig.step();
        self.check_answers()?;
        self.check_reactions()?;
        self.check_limits()?;
        if self.rss_start_kib == 0 && self.rig.time_s() >= WARMUP_S {
            self.rss_start_kib = rss_kib();
        }
        if self.rig.cycles().is_multiple_of(20_000) {
            self.rss_peak_kib = self.rss_peak_kib.max(rss_kib());
        }
        Ok(())
    }

    fn steps(&mut self, seconds: f64) -> Check {
        let n = (seconds / self.rig.dt_s()).round().max(1.0) as u64;
        for _ in 0..n {
            self.step()?;
        }
        Ok(())
    }

    fn check_answers(&mut self) -> Check {
        for p in std::mem::take(&mut self.pending) {
            let mut rx = p.rx;
            let outcome = match rx.try_recv() {
                Ok(o) => o,
                Err(_) => {
                    return Err(self.violation(format!("{} was not answered in its cycle", p.what)));
                }
            };
            let counts = match p.link {
                Link::Http => &mut self.http,
                Link::Mavlink => &mut self.mavlink,
            };
            counts.answered += 1;
            match &outcome {
                Ok(()) => counts.accepted += 1,
                Err(r) => {
                    counts.refused += 1;
                    if p.expect_invalid {
                        counts.bad_input_refused += 1;
                    }
                    if r.kind == RefusalKind::Unavailable {
                        return Err(
                            self.violation(format!("{} refused as unavailable: {}", p.what, r))
                        );
                    }
                }
            }
            if p.expect_invalid && outcome.is_ok() {
                return Err(self.violation(format!("invalid {} was accepted", p.what)));
            }
        }
        Ok(())
    }

    fn check_limits(&mut self) -> Check {
        let limit = self.cfg.robot.joint_limit_rad;
        let i_max = self.cfg.drive.current_limit_a;
        let s = self.rig.snapshot_arc();
        let active = s.state == SystemState::Active;
        // The joint limit binds the standing laws; a paused walk that is still stopping is a
        // walk (the supervisor reports reactive_stand already).
        let running = self.rig.controller().running_behavior();
        // A robot on its back cannot stand whatever hexd does (no self-righting): the operator
        // turns it over, and the campaign goes on; each one is listed in the report.
        if self.rig.sim().plant().tipped_over() {
            // With a fresh IMU the tilt guard stops a walk before the body passes its limit:
            // a walk that went over anyway is a violation, not an operator's incident.
            if self.cfg.walk.tilt_guard
                && s.imu.freshness == hexd_core::model::attitude::ImuFreshness::Fresh
                && running.is_walk()
                && self.fault != Some(FaultKind::Push)
            {
                return Err(self.violation(format!(
                    "upside down while walking ({}) with a fresh IMU",
                    running.name()
                )));
            }
            let time_s = self.rig.time_s();
            let during = self.fault.map_or("normal operation", FaultKind::name);
            self.rig.sim_mut().plant_mut().right_on_belly();
            self.tip_overs.push(TipOver {
                time_s,
                behavior: s.behavior.name().to_string(),
                during: during.to_string(),
            });
        }
        for k in 0..LEG_COUNT {
            let target = s.legs[k].target_angle_rad;
            if !target.is_finite() {
                return Err(self.violation(format!("leg {k} target {target} is not finite")));
            }
            // The safety stage's rule: a standing target inside the range about its whole turn
            // stays inside; outside it, it only moves toward the turn it is heading for.
            let standing =
                active && self.prev_active && running.is_stand() && self.prev_running.is_stand();
            if !standing {
                self.heading_turn[k] = None;
            } else if let Err(why) = standing_step(
                &mut self.heading_turn[k],
                self.prev_targets[k],
                target,
                limit,
            ) {
                return Err(self.violation(format!("leg {k} {why} (limit {limit:.4} rad)")));
            }
            let axis = self.rig.sim().axis(k);
            let iq = axis.iq_a();
            if iq.is_nan() || iq.abs() > i_max * (1.0 + 1e-9) {
                return Err(self.violation(format!(
                    "leg {k} drive current {iq:.3} A beyond the {i_max} A limit"
                )));
            }
            // Heat is a hard limit: no winding above T_max, ever (the truth, not the report),
            // and a winding the controller has seen at the critical level for two cycles gets
            // no current (its drive's limit is 0: limp) in every armed state.
            let t_max = self.cfg.motor.max_temp_c;
            let winding = axis.winding_temp_c();
            if winding.is_nan() || winding > t_max {
                return Err(self.violation(format!(
                    "leg {k} winding {winding:.2} °C above T_max {t_max} °C"
                )));
            }
            if s.armed && s.legs[k].winding_temp_c >= self.t_crit_c {
                self.critical_cycles[k] += 1;
            } else {
                self.critical_cycles[k] = 0;
            }
            if self.critical_cycles[k] > MAX_REACTION_CYCLES
                && axis.settings().current_limit_a > 0.0
            {
                return Err(self.violation(format!(
                    "leg {k} winding {:.1} °C critical for {} cycles, its drive still allows {:.2} A",
                    s.legs[k].winding_temp_c,
                    self.critical_cycles[k],
                    axis.settings().current_limit_a
                )));
            }
            // A leg at the most current it can take that does not move lets go within
            // `safety.stall_release_s`; the campaign allows twice that (its test of "at the
            // limit" is on the truth, the guard's on the CAN feedback).
            // A leg backing off holds a limit it was given for that (half its stall current):
            // not the limit it stalled at.
            let can_take = axis.most_current_a();
            let at_limit = can_take > 0.0 && iq.abs() >= 0.95 * can_take;
            let backing_off = self.rig.controller().current_guard().releasing()[k];
            // "Not moving" below the guard's own threshold, so every stretch counted here is
            // one the guard counts too.
            let still = s.legs[k].velocity_rad_s.abs()
                < 0.8 * hexd_core::control::current_guard::STALL_SPEED_RAD_S;
            // … and pushing toward a target it cannot reach (the guard's test, on the target
            // after the safety stage, which lags the behavior's: a little wider).
            let error = s.legs[k].target_angle_rad - s.legs[k].angle_rad;
            let blocked = error.abs() > 1.2 * hexd_core::control::current_guard::STALL_ERROR_RAD;
            if s.armed && at_limit && !backing_off && still && blocked {
                self.limit_run_s[k] += self.rig.dt_s();
            } else {
                self.limit_run_s[k] = 0.0;
            }
            let allowed_s = 2.0 * self.cfg.safety.stall_release_s + 0.05;
            if self.limit_run_s[k] > allowed_s {
                return Err(self.violation(format!(
                    "leg {k} at its current limit ({iq:.2} A of {can_take:.2} A) without moving for {:.2} s (allowed {allowed_s:.2} s): error {error:+.3} rad, torque {:+.2} N·m, {:+.3} rad/s, guard limit {:.2} A",
                    self.limit_run_s[k],
                    s.legs[k].torque_nm,
                    s.legs[k].velocity_rad_s,
                    s.legs[k].current_limit_a
                )));
            }
            if axis.settings().current_limit_a > i_max * (1.0 + 1e-9) {
                return Err(self.violation(format!(
                    "leg {k} drive current limit set to {} A, above {i_max} A",
                    axis.settings().current_limit_a
                )));
            }
            self.prev_targets[k] = target;
        }
        self.prev_behavior = s.behavior;
        self.prev_running = running;
        self.prev_active = active;
        Ok(())
    }

    fn mark_detected(&mut self) {
        if let Some(kind) = self.fault
            && !self.detected
        {
            self.detected = true;
            let d = self.rig.cycles().saturating_sub(self.injected_cycle);
            let row = self.rows.entry(kind).or_default();
            row.worst_detection_cycles = row.worst_detection_cycles.max(Some(d));
        }
    }

    fn note_reaction(&mut self, cycles: u64) {
        let kind = self.fault;
        if let Some(kind) = kind {
            let row = self.rows.entry(kind).or_default();
            row.reactions += 1;
            row.worst_reaction_cycles = row.worst_reaction_cycles.max(Some(cycles));
        }
    }

    /// The three safety reactions: cause seen by the controller → safe behavior, reported.
    fn check_reactions(&mut self) -> Check {
        let cycle = self.rig.cycles();
        let s = self.rig.snapshot_arc();
        // The supervisor times the GCS failsafe itself (in loop time): its firing is seen here.
        if s.gcs.failsafe_active && !self.gcs_was_failsafe {
            self.gcs_was_failsafe = true;
            if self.gcs_was_walking {
                self.gcs = Watch::started_at(cycle);
            }
            self.mark_detected();
        }
        let h = *self.rig.controller().health();
        let reported_critical = matches!(
            mapping::system_status(&s),
            MavState::MAV_STATE_CRITICAL | MavState::MAV_STATE_EMERGENCY
        );

        // Drive offline or in error while armed → fault.
        let hw_cause = s.armed && (0..LEG_COUNT).any(|k| !h.online[k] || h.axis_errors[k] != 0);
        if hw_cause {
            if self.hw.since.is_none() {
                self.hw = Watch::started_at(cycle);
                self.mark_detected();
            }
        } else if s.state != SystemState::Fault {
            self.hw = Watch::default();
        }
        let t_crit_c = self.t_crit_c;
        let hottest_c = || h.winding_temp_c.iter().cloned().fold(f64::MIN, f64::max);
        if self.hw.open(cycle) {
            let t0 = self.hw.since.unwrap_or(cycle);
            let legs_named = (0..LEG_COUNT)
                .filter(|&k| !h.online[k] || h.axis_errors[k] != 0)
                .all(|k| s.faults.iter().any(|f| f.contains(&format!("leg {k}"))));
            let safe = s.state == SystemState::Fault
                && legs_named
                && reported_critical
                && critical_event_since(&s, t0, self.rig.dt_s());
            let r = self.hw.step(cycle, safe);
            self.settle(r, || format!(
                "a drive offline or in error (online {:?}, errors {:?}) was not a reported fault within {MAX_REACTION_CYCLES} cycles",
                h.online, h.axis_errors
            ))?;
        }

        // A critical winding while standing or walking → reactive stand (or a fault).
        // The supervisor's level stays critical down to T_crit − hysteresis; so does the watch.
        let hot = (0..LEG_COUNT).any(|k| h.winding_temp_c[k] >= self.t_crit_c);
        let cooled =
            (0..LEG_COUNT).all(|k| h.winding_temp_c[k] <= self.t_crit_c - TEMP_HYSTERESIS_K);
        if hot && self.hot.since.is_none() {
            // What ran before this cycle (the supervisor may have switched in it).
            let b = self.prev_behavior;
            let needs = self.prev_active
                && matches!(
                    b,
                    BehaviorKind::Stand | BehaviorKind::Walk | BehaviorKind::ReactiveWalk
                );
            self.hot = Watch {
                since: Some(cycle),
                done: !needs,
            };
            self.mark_detected();
        } else if cooled {
            self.hot = Watch::default();
        }
        if self.hot.open(cycle) {
            let t0 = self.hot.since.unwrap_or(cycle);
            let warned = s.over_temp_warning && !s.warnings.is_empty();
            let safe = (s.behavior == BehaviorKind::ReactiveStand || s.state == SystemState::Fault)
                && warned
                && critical_event_since(&s, t0, self.rig.dt_s());
            let r = self.hot.step(cycle, safe);
            self.settle(r, || format!(
                "a winding at {:.1} °C (critical {t_crit_c:.1} °C) did not switch to the reactive stand within {MAX_REACTION_CYCLES} cycles",
                hottest_c()
            ))?;
        }

        // A critical winding in the armed fault hold → the healthy axes sit (the body is
        // lowered; the state stays fault), with the warning and the critical event.
        if !(s.state == SystemState::Fault && s.armed) {
            self.hot_hold = Watch::default();
        } else if hot && self.hot_hold.since.is_none() {
            self.hot_hold = Watch::started_at(cycle);
            self.mark_detected();
        }
        if self.hot_hold.open(cycle) {
            let lowering = s.behavior == BehaviorKind::Sit
                && s.warnings.iter().any(|w| w.contains(FAULT_HOLD_HEAT))
                && s.events.iter().any(|e| {
                    e.severity == Severity::Critical && e.text.starts_with(FAULT_HOLD_HEAT)
                });
            let r = self.hot_hold.step(cycle, lowering);
            self.settle(r, || format!(
                "a winding at {:.1} °C (critical {t_crit_c:.1} °C) in the fault hold did not lower the body within {MAX_REACTION_CYCLES} cycles",
                hottest_c()
            ))?;
        }

        // GCS failsafe while walking → pause-and-stand.
        if self.gcs.open(cycle) {
            let safe = ((s.paused && s.behavior == BehaviorKind::ReactiveStand)
                || s.state == SystemState::Fault)
                && s.gcs.failsafe_active
                && s.events.iter().any(|e| e.text.contains("GCS failsafe"));
            let r = self.gcs.step(cycle, safe);
            self.settle(r, || {
                format!(
                    "the GCS failsafe did not pause the walk within {MAX_REACTION_CYCLES} cycles"
                )
            })?;
        }
        Ok(())
    }

    /// Book one cycle of a reaction watch: a reached safe behavior as a reaction, an overdue
    /// one as the violation `what` describes.
    fn settle(&mut self, r: Reaction, what: impl FnOnce() -> String) -> Check {
        match r {
            Reaction::Pending => Ok(()),
            Reaction::Reached(cycles) => {
                self.note_reaction(cycles);
                Ok(())
            }
            Reaction::Overdue => Err(self.violation(what())),
        }
    }

    // ---- the links -----------------------------------------------------------------------

    fn mav_header(&mut self) -> MavHeader {
        self.mav_seq = self.mav_seq.wrapping_add(1);
        MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: self.mav_seq,
        }
    }

    /// Write a MAVLink 2 frame as a ground station would and read it back with the endpoint's
    /// frame reader and dialect parser.
    fn mav_roundtrip(&mut self, msg: &MavMessage) -> Result<(MavHeader, MavMessage), Violation> {
        let header = self.mav_header();
        self.mav_roundtrip_as(header, msg)
    }

    /// [`Campaign::mav_roundtrip`] with a given header (another peer's system id).
    fn mav_roundtrip_as(
        &mut self,
        header: MavHeader,
        msg: &MavMessage,
    ) -> Result<(MavHeader, MavMessage), Violation> {
        let mut buf = Vec::with_capacity(64);
        if let Err(e) = mavlink::write_v2_msg(&mut buf, header, msg) {
            return Err(self.violation(format!("cannot encode {}: {e}", msg.message_name())));
        }
        let mut reader = MavlinkReader::new(buf.as_slice());
        let parsed = reader
            .read_any_raw_message::<MavMessage>()
            .ok()
            .and_then(|raw| {
                MavMessage::parse(MavlinkVersion::V2, raw.message_id(), raw.payload()).ok()
            });
        match parsed {
            Some(m) => Ok((header, m)),
            None => Err(self.violation(format!(
                "the frame reader did not read back a {}",
                msg.message_name()
            ))),
        }
    }

    fn submit(&mut self, link: Link, command: Command, expect_invalid: bool) {
        let what = format!("{link:?} {command:?}");
        let source = match link {
            Link::Http => CommandSource::Http,
            Link::Mavlink => CommandSource::Mavlink,
        };
        if let Command::Walk { speed, turn } = command
            && !expect_invalid
        {
            self.last_walk = (speed, turn);
        }
        let rx = self.rig.submit(command, source);
        match link {
            Link::Http => self.http.sent += 1,
            Link::Mavlink => self.mavlink.sent += 1,
        }
        self.pending.push(Pending {
            link,
            rx,
            expect_invalid,
            what,
        });
    }

    /// An HTTP command: its JSON body through the handlers' parser into their command.
    fn http_command(&mut self, command: &Command) -> Check {
        let body = match command {
            Command::SetBehavior(b) => format!("{{\"behavior\":\"{}\"}}", b.name()),
            Command::Arm(a) => format!("{{\"armed\":{a}}}"),
            Command::Walk { speed, turn } => {
                serde_json::json!({ "speed": speed, "turn": turn }).to_string()
            }
            other => {
                // Bodiless routes (POST /pause, /resume) and the rest go straight in.
                self.submit(Link::Http, other.clone(), false);
                return Ok(());
            }
        };
        let parsed = match command {
            Command::SetBehavior(_) => parse_json::<BehaviorRequest>(body.as_bytes())
                .map(|r| Command::SetBehavior(r.behavior)),
            Command::Arm(_) => {
                parse_json::<ArmRequest>(body.as_bytes()).map(|r| Command::Arm(r.armed))
            }
            _ => parse_json::<WalkRequest>(body.as_bytes()).map(|r| Command::Walk {
                speed: r.speed,
                turn: r.turn,
            }),
        };
        // serde_json's default float parser may be one ulp off on 17-digit numbers (its
        // `float_roundtrip` feature is not enabled); a walk speed one ulp off is the same.
        let same = |a: &Command, b: &Command| match (a, b) {
            (
                Command::Walk { speed, turn },
                Command::Walk {
                    speed: s2,
                    turn: t2,
                },
            ) => (speed - s2).abs() <= 1e-12 && (turn - t2).abs() <= 1e-12,
            _ => a == b,
        };
        match parsed {
            Ok(c) if same(&c, command) => {
                self.submit(Link::Http, c, false);
                Ok(())
            }
            Ok(c) => Err(self.violation(format!("HTTP body {body} parsed as {c:?}"))),
            Err(e) => Err(self.violation(format!("HTTP body {body} refused: {}", e.message))),
        }
    }

    /// A MAVLink command: the frame a ground station sends for it, through the endpoint's
    /// reader, parser and mapping. (SET_MODE is deprecated in favour of DO_SET_MODE, but ground
    /// stations still send it and the endpoint answers it.)
    #[allow(deprecated)]
    fn mavlink_command(&mut self, command: &Command) -> Check {
        let long = |cmd: MavCmd, p1: f32, p2: f32| {
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: p1,
                param2: p2,
                param3: 0.0,
                param4: 0.0,
                param5: 0.0,
                param6: 0.0,
                param7: 0.0,
                command: cmd,
                target_system: 1,
                target_component: 1,
                confirmation: 0,
            })
        };
        let msg = match command {
            Command::SetBehavior(b) => {
                if self.rng.random_bool(0.5) {
                    long(
                        MavCmd::MAV_CMD_DO_SET_MODE,
                        1.0,
                        mapping::custom_mode(*b) as f32,
                    )
                } else {
                    MavMessage::SET_MODE(SET_MODE_DATA {
                        custom_mode: mapping::custom_mode(*b),
                        target_system: 1,
                        base_mode: MavModeFlag::empty(),
                    })
                }
            }
            Command::Arm(a) => long(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                if *a { 1.0 } else { 0.0 },
                0.0,
            ),
            Command::Pause => long(MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, 0.0, 0.0),
            Command::Resume => long(MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, 1.0, 0.0),
            Command::Walk { speed, turn } => MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
                x: (speed * 1000.0).round() as i16,
                y: 0,
                z: 500,
                r: (-turn * 1000.0).round() as i16,
                buttons: 0,
                target: 1,
                ..Default::default()
            }),
            other => {
                self.submit(Link::Mavlink, other.clone(), false);
                return Ok(());
            }
        };
        let (_, parsed) = self.mav_roundtrip(&msg)?;
        let mapped = match &parsed {
            MavMessage::COMMAND_LONG(d) => {
                match mapping::decode_command(&mapping::CommandFrame::from_long(d)) {
                    Action::Supervisor { command, .. } => Some(command),
                    other => return Err(self.violation(format!("{d:?} mapped to {other:?}"))),
                }
            }
            MavMessage::SET_MODE(d) => match mapping::set_mode_action(d.custom_mode) {
                Action::Supervisor { command, .. } => Some(command),
                other => return Err(self.violation(format!("{d:?} mapped to {other:?}"))),
            },
            MavMessage::MANUAL_CONTROL(d) => Some(mapping::manual_control_walk(d)),
            _ => None,
        };
        match mapped {
            Some(c) => {
                self.submit(Link::Mavlink, c, false);
                Ok(())
            }
            None => Err(self.violation(format!("{parsed:?} did not map to a command"))),
        }
    }

    fn send(&mut self, link: Link, command: Command) -> Check {
        match link {
            Link::Http => self.http_command(&command),
            Link::Mavlink => self.mavlink_command(&command),
        }
    }

    fn random_link(&mut self) -> Link {
        if self.rng.random_bool(0.5) {
            Link::Http
        } else {
            Link::Mavlink
        }
    }

    /// Send one command over a random link and run the cycle that takes it; its answer.
    fn command_now(&mut self, command: Command) -> Result<CommandOutcome, Violation> {
        let link = self.random_link();
        self.send(link, command.clone())?;
        // Take the answer before `step` counts it, to return it.
        let Some(mut p) = self.pending.pop() else {
            return Err(self.violation("no command pending"));
        };
        self.gcs_tick()?;
        self.rig.step();
        let outcome = match p.rx.try_recv() {
            Ok(o) => o,
            Err(_) => return Err(self.violation(format!("{} was not answered", p.what))),
        };
        let counts = match link {
            Link::Http => &mut self.http,
            Link::Mavlink => &mut self.mavlink,
        };
        counts.answered += 1;
        if outcome.is_ok() {
            counts.accepted += 1;
        } else {
            counts.refused += 1;
        }
        self.check_answers()?;
        self.check_reactions()?;
        self.check_limits()?;
        Ok(outcome)
    }

    fn must(&mut self, command: Command) -> Check {
        match self.command_now(command.clone())? {
            Ok(()) => Ok(()),
            Err(r) => Err(self.violation(format!("{command:?} refused: {}", r.reason))),
        }
    }

    fn random_command(&mut self) -> Command {
        let r: f64 = self.rng.random();
        let behaviors = [
            BehaviorKind::Sit,
            BehaviorKind::Stand,
            BehaviorKind::ReactiveStand,
            BehaviorKind::Walk,
            BehaviorKind::ReactiveWalk,
        ];
        if self.rig.snapshot().state == SystemState::Fault {
            // An operator clears a fault by disarming.
            return Command::Arm(false);
        }
        if r < 0.35 {
            let speed = (self.rng.random_range(-1.0..=1.0f64) * 100.0).round() / 100.0;
            let turn = (self.rng.random_range(-1.0..=1.0f64) * 100.0).round() / 100.0;
            Command::Walk { speed, turn }
        } else if r < 0.65 {
            Command::SetBehavior(behaviors[self.rng.random_range(0..behaviors.len())])
        } else if r < 0.73 {
            Command::Pause
        } else if r < 0.81 {
            Command::Resume
        } else if r < 0.93 {
            Command::Arm(true)
        } else if r < 0.96 {
            Command::Arm(false)
        } else {
            // A valid parameter write: a value inside its range.
            let params = self.rig.snapshot_arc().params.clone();
            let tunable: Vec<_> = params
                .iter()
                .filter(|p| p.name.starts_with("RS_") || p.name.starts_with("RW_"))
                .collect();
            if tunable.is_empty() {
                return Command::Pause;
            }
            let p = tunable[self.rng.random_range(0..tunable.len())];
            let v = (p.value * self.rng.random_range(0.8..1.2)).clamp(p.min, p.max);
            Command::SetParams(vec![(p.name.clone(), v)])
        }
    }

    /// Normal operation for `seconds`: about one random operator command a second.
    fn operate(&mut self, seconds: f64) -> Check {
        let n = (seconds / self.rig.dt_s()).round().max(1.0) as u64;
        let p = self.rig.dt_s();
        for _ in 0..n {
            if self.rng.random_bool(p.min(1.0)) {
                let c = self.random_command();
                let link = self.random_link();
                self.send(link, c)?;
            }
            self.step()?;
        }
        Ok(())
    }

    /// Armed in a random active behavior (walking for the GCS loss).
    fn prepare(&mut self, walking: bool) -> Check {
        if self.rig.snapshot().state == SystemState::Fault || !self.rig.snapshot().armed {
            self.recover()?;
        }
        if self.rig.snapshot().paused {
            self.must(Command::Resume)?;
        }
        if self.rig.snapshot().behavior == BehaviorKind::Sit {
            // Out of sit only into the open-loop stand (the transition table).
            self.must(Command::SetBehavior(BehaviorKind::Stand))?;
            self.steps(self.cfg.stand.duration_s + 0.5)?;
        }
        let choices: &[BehaviorKind] = if walking {
            &[BehaviorKind::Walk, BehaviorKind::ReactiveWalk]
        } else {
            &[
                BehaviorKind::Stand,
                BehaviorKind::ReactiveStand,
                BehaviorKind::Walk,
                BehaviorKind::ReactiveWalk,
            ]
        };
        let b = choices[self.rng.random_range(0..choices.len())];
        if b != self.rig.snapshot().behavior {
            self.must(Command::SetBehavior(b))?;
        }
        if b.is_walk() {
            let speed = self.rng.random_range(-1.0..=1.0f64);
            let turn = self.rng.random_range(-0.5..=0.5f64);
            self.must(Command::Walk { speed, turn })?;
        }
        let settle_s = self.rng.random_range(1.0..4.0);
        self.steps(settle_s)
    }

    /// After a cleared fault: disarm (clears it), re-arm, stand; checked.
    fn recover(&mut self) -> Check {
        // A hot motor first cools below the warning level (the supervisor refuses walks and
        // the stand derates until then); the drives cool idle.
        let t_warn = self.cfg.safety.temp_warn_fraction * self.cfg.motor.max_temp_c;
        let cool = |s: &Snapshot| {
            s.legs
                .iter()
                .all(|l| l.winding_temp_c < t_warn - TEMP_HYSTERESIS_K - 1.0)
        };
        // Always (also when already disarmed): a disarm is how an operator clears the drives.
        self.must(Command::Arm(false))?;
        let mut waited = 0.0;
        while !(cool(self.rig.snapshot()) && self.rig.snapshot().state == SystemState::Standby) {
            if waited > 1800.0 {
                return Err(self.violation(
                    "not back in standby (cool, fault cleared) within 1800 s of disarming",
                ));
            }
            self.steps(0.5)?;
            waited += 0.5;
        }
        self.steps(0.3)?;
        if let Err(r) = self.command_now(Command::Arm(true))? {
            // What the drives say, next to what the supervisor saw: a refusal here is either a
            // drive that really kept its error or a stale view of it.
            let truth: Vec<String> = (0..LEG_COUNT)
                .map(|k| {
                    let a = self.rig.sim().axis(k);
                    format!(
                        "leg {k}: {:?} errors {:#x} reason {:#x}{}",
                        a.state(),
                        a.active_errors(),
                        a.disarm_reason(),
                        if a.is_rebooting() { " rebooting" } else { "" }
                    )
                })
                .collect();
            return Err(self.violation(format!(
                "Arm(true) refused after the disarm: {}; the simulated drives: {}",
                r.reason,
                truth.join(", ")
            )));
        }
        self.must(Command::SetBehavior(BehaviorKind::Stand))?;
        self.steps(self.cfg.stand.duration_s + 1.5)?;
        let s = self.rig.snapshot_arc();
        let stand = self.cfg.stand.angle_rad;
        let standing = s.state == SystemState::Active
            && s.behavior == BehaviorKind::Stand
            && s.legs
                .iter()
                .all(|l| wrap_to_turn(l.angle_rad - stand).abs() < 0.15)
            && self.rig.sim().plant().state().body_up;
        if !standing {
            let angles: Vec<f64> = s.legs.iter().map(|l| l.angle_rad).collect();
            let p = self.rig.sim().plant().state();
            return Err(self.violation(format!(
                "did not stand after re-arming: leg angles {angles:.3?}, body up {}, body at {:.3?} m, roll/pitch/yaw {:.3?} rad, toe contacts {:?}, belly force {:.1} N, converged {} ({} failed solves)",
                p.body_up,
                p.body_position_m.as_slice(),
                p.body_rpy_rad,
                p.contact,
                p.belly_force_n,
                p.converged,
                p.failures
            )));
        }
        self.recoveries += 1;
        Ok(())
    }

    // ---- fault episodes ------------------------------------------------------------------

    fn episode(&mut self, kind: FaultKind) -> Check {
        let hardware = !matches!(
            kind,
            FaultKind::BadInput | FaultKind::DiskFull | FaultKind::FileSizeLimit
        );
        self.prepare(matches!(
            kind,
            FaultKind::GcsLoss | FaultKind::MaskingPeer | FaultKind::FloodingPeer
        ))?;
        self.fault = Some(kind);
        self.injected_cycle = self.rig.cycles();
        self.detected = false;
        self.rows.entry(kind).or_default().injected += 1;
        let leg = self.rng.random_range(0..LEG_COUNT);
        let hold_s = self.rng.random_range(0.5..6.0);
        match kind {
            FaultKind::DriveOffline => {
                self.rig.sim_mut().faults().set_offline(leg, true);
                self.operate(hold_s)?;
                self.rig.sim_mut().faults().set_offline(leg, false);
            }
            FaultKind::AxisError => {
                // ODrive 0.6 error bits that disarm an axis (the names the links report; the
                // list had raw values that were not these errors, one of them no error at all).
                use codec::axis_error as e;
                const BITS: [u32; 5] = [
                    e::DRV_FAULT,
                    e::DC_BUS_OVER_VOLTAGE,
                    e::CURRENT_LIMIT_VIOLATION,
                    e::WATCHDOG_TIMER_EXPIRED,
                    e::MOTOR_OVER_TEMP,
                ];
                let bits = BITS[self.rng.random_range(0..BITS.len())];
                self.rig.sim_mut().faults().raise_axis_error(leg, bits);
                self.operate(hold_s)?;
            }
            FaultKind::OverTemperature => {
                let now = self.rig.sim().axis(leg).winding_temp_c();
                let target = self
                    .rng
                    .random_range(self.t_crit_c + 0.5..self.cfg.motor.max_temp_c - 1.0);
                self.rig
                    .sim_mut()
                    .faults()
                    .heat_motor(leg, (target - now).max(0.0));
                self.operate(hold_s)?;
            }
            FaultKind::HotFaultHold => {
                // The fault-hold trial: a leg trips its drive (the others hold the body up),
                // then a held leg's winding reaches the critical level. No operator commands
                // until the sit is over (in fault they would only be the disarm that ends it).
                let bits = codec::axis_error::VELOCITY_LIMIT_VIOLATION;
                self.rig.sim_mut().faults().raise_axis_error(leg, bits);
                let held_s = self.rng.random_range(0.2..1.0);
                self.steps(held_s)?;
                let other = (leg + self.rng.random_range(1..LEG_COUNT)) % LEG_COUNT;
                let now = self.rig.sim().axis(other).winding_temp_c();
                let target = self
                    .rng
                    .random_range(self.t_crit_c + 0.5..self.cfg.motor.max_temp_c - 1.0);
                self.rig
                    .sim_mut()
                    .faults()
                    .heat_motor(other, (target - now).max(0.0));
                self.steps(self.cfg.sit.duration_s + 2.0)?;
                self.check_sat_in_fault()?;
                self.operate(hold_s)?;
            }
            FaultKind::Push => {
                let f = self.rng.random_range(10.0..60.0);
                let a = self.rng.random_range(0.0..TAU);
                let force = Vector3::new(f * a.cos(), f * a.sin(), 0.0);
                let d = self.rng.random_range(0.1..1.0);
                self.rig.sim_mut().faults().push_body(force, d);
                self.operate(hold_s + d)?;
            }
            FaultKind::SlipperyGround => {
                let mu = self.rng.random_range(0.1..0.4);
                self.rig.sim_mut().faults().set_friction(mu);
                self.operate(hold_s * 3.0)?;
                let mu0 = self.cfg.sim.friction_mu;
                self.rig.sim_mut().faults().set_friction(mu0);
            }
            FaultKind::FrameLoss => {
                let f = self.rng.random_range(0.01..0.3);
                self.rig.sim_mut().faults().set_drop_fraction(f);
                self.operate(hold_s)?;
            }
            FaultKind::FrameDelay => {
                let d = self.rng.random_range(0.001..0.05);
                self.rig.sim_mut().faults().set_extra_delay_s(d);
                self.operate(hold_s)?;
            }
            FaultKind::FrameDuplication => {
                let f = self.rng.random_range(0.05..0.5);
                self.rig.sim_mut().faults().set_duplicate_fraction(f);
                self.operate(hold_s)?;
            }
            FaultKind::FrameReordering => {
                let f = self.rng.random_range(0.05..0.5);
                self.rig.sim_mut().faults().set_reorder_fraction(f);
                self.operate(hold_s)?;
            }
            FaultKind::LinkLoss => {
                // Shorter than the drive timeout (the legs are held) or longer (a fault).
                let d = self.rng.random_range(0.02..1.5);
                for k in 0..LEG_COUNT {
                    self.rig.sim_mut().faults().set_offline(k, true);
                }
                self.operate(d)?;
                for k in 0..LEG_COUNT {
                    self.rig.sim_mut().faults().set_offline(k, false);
                }
                self.operate(hold_s)?;
            }
            FaultKind::GcsLoss | FaultKind::MaskingPeer => {
                self.masker_beating = kind == FaultKind::MaskingPeer;
                self.next_masker_beat_s = self.rig.time_s();
                self.gcs_beating = false;
                let timeout = self.cfg.mavlink.gcs_timeout_s;
                let extra_s = self.rng.random_range(0.5..3.0);
                self.steps(timeout + extra_s)?;
                if !self.detected {
                    return Err(self.violation(format!(
                        "the GCS failsafe did not fire within {timeout} s of the last heartbeat"
                    )));
                }
                if self.rig.snapshot().gcs.connected {
                    return Err(self.violation("gcs.connected while only another node heartbeats"));
                }
                self.gcs_beating = true;
                self.next_gcs_beat_s = self.rig.time_s();
                self.steps(1.2)?;
                self.masker_beating = false;
                if self.rig.snapshot().gcs.failsafe_active {
                    return Err(
                        self.violation("the GCS failsafe stayed on after heartbeats resumed")
                    );
                }
            }
            FaultKind::FloodingPeer => self.flood(hold_s)?,
            FaultKind::BadInput => self.bad_input()?,
            FaultKind::DiskFull => self.recording_write_error(libc::ENOSPC, hold_s)?,
            FaultKind::FileSizeLimit => self.recording_write_error(libc::EFBIG, hold_s)?,
            FaultKind::Wedged => {
                // Three to six legs blocked where they are, for up to 12 s of random commands:
                // the current guard must let each go, and no winding may pass T_max.
                let n = self.rng.random_range(3..=LEG_COUNT);
                let first = self.rng.random_range(0..LEG_COUNT);
                let blocked: Vec<usize> = (0..n).map(|i| (first + i) % LEG_COUNT).collect();
                for &k in &blocked {
                    self.rig.sim_mut().set_jammed(k, true);
                }
                self.operate(hold_s * 2.0)?;
                for &k in &blocked {
                    self.rig.sim_mut().set_jammed(k, false);
                }
                self.operate(hold_s)?;
            }
        }
        self.rig.sim_mut().faults().clear_bus_impairments();
        self.gcs = Watch::default();
        if hardware || self.rig.snapshot().state == SystemState::Fault {
            self.steps(0.5)?;
        }
        self.recover()?;
        self.rows.entry(kind).or_default().survived += 1;
        self.fault = None;
        Ok(())
    }

    /// The flooding peer: another station's DO_SET_MODE at [`FLOOD_RATE_HZ`] through the
    /// endpoint's own request queue for `hold_s`, and, at a random moment, the ground
    /// station's disarm, emergency stop, pause or sit. What the queue starts goes to the loop
    /// as the endpoint's workers send it; each is answered in the cycle that takes it.
    fn flood(&mut self, hold_s: f64) -> Check {
        let flooder = SocketAddr::from(([127, 0, 0, 1], 14553));
        let dt = self.rig.dt_s();
        let per_cycle = (FLOOD_RATE_HZ * dt).ceil().max(1.0) as usize;
        let cycles = (hold_s / dt).round().max(2.0) as u64;
        let safe_at = self.rng.random_range(0..cycles / 2);
        let safe = [
            Command::Arm(false),
            Command::Estop,
            Command::Pause,
            Command::SetBehavior(BehaviorKind::Sit),
        ][self.rng.random_range(0..4)]
        .clone();
        // The endpoint's per-peer rate limit on the flooder, on simulated time.
        let mut bucket = TokenBucket::new(
            mav_queue::PEER_COMMAND_RATE_HZ,
            mav_queue::PEER_COMMAND_BURST,
        );
        // (gcs, command) queued; (worker, gcs, answer) in flight.
        let mut q: Queue<(bool, Command)> = Queue::default();
        let mut flight: Vec<(Worker, bool, oneshot::Receiver<CommandOutcome>)> = Vec::new();
        let mut gcs_sent: Option<u64> = None;
        let mut gcs_done = false;
        let mut refused = 0u64;
        for k in 0..cycles {
            // The flood: one frame through the reader and the mapping, the rest its copies. It
            // asks for the mode the robot is in: what is measured is the queue, not how the
            // behaviors take a mode change every 50 ms (the most the rate limit lets through).
            let mode = self.rig.snapshot().behavior;
            let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: 1.0,
                param2: mapping::custom_mode(mode) as f32,
                command: MavCmd::MAV_CMD_DO_SET_MODE,
                target_system: 1,
                target_component: 1,
                ..COMMAND_LONG_DATA::DEFAULT
            });
            let mut header = self.mav_header();
            header.system_id = OTHER_SYSTEM_ID;
            let (_, parsed) = self.mav_roundtrip_as(header, &msg)?;
            let Some(command) = (match &parsed {
                MavMessage::COMMAND_LONG(d) => {
                    match mapping::decode_command(&mapping::CommandFrame::from_long(d)) {
                        Action::Supervisor { command, .. } => Some(command),
                        _ => None,
                    }
                }
                _ => None,
            }) else {
                return Err(self.violation(format!("{parsed:?} did not map to a command")));
            };
            let now = self.now_instant();
            for _ in 0..per_cycle {
                let safety = mav_queue::is_safety(&command);
                if !bucket.allow(now)
                    || q.push(flooder, false, safety, (false, command.clone()))
                        .is_err()
                {
                    refused += 1;
                }
            }
            if k == safe_at {
                let gcs = self.gcs_addr;
                if q.push(gcs, true, true, (true, safe.clone())).is_err() {
                    return Err(self.violation(format!(
                        "the ground station's {safe:?} was refused during a flood"
                    )));
                }
                gcs_sent = Some(self.rig.cycles());
            }
            for (w, _, (gcs, command)) in q.dispatch() {
                if gcs && gcs_sent != Some(self.rig.cycles()) {
                    return Err(self.violation(format!(
                        "the ground station's {safe:?} waited behind the flood"
                    )));
                }
                let rx = self.rig.submit(command, CommandSource::Mavlink);
                self.mavlink.sent += 1;
                flight.push((w, gcs, rx));
            }
            self.step()?;
            for (w, gcs, mut rx) in std::mem::take(&mut flight) {
                let outcome = match rx.try_recv() {
                    Ok(o) => o,
                    Err(_) => {
                        return Err(
                            self.violation("a flooded request was not answered in its cycle")
                        );
                    }
                };
                q.finished(w);
                self.mavlink.answered += 1;
                if outcome.is_ok() {
                    self.mavlink.accepted += 1;
                } else {
                    self.mavlink.refused += 1;
                }
                if !gcs {
                    continue;
                }
                gcs_done = true;
                let waited = self.rig.cycles() - gcs_sent.unwrap_or(0);
                let s = self.rig.snapshot_arc();
                let landed = match (&safe, &outcome) {
                    (Command::Arm(false), Ok(())) => !s.armed,
                    (Command::Estop, Ok(())) => s.state == SystemState::Fault,
                    (Command::Arm(false) | Command::Estop, Err(_)) => false,
                    // Pause and sit: the supervisor's own answer (the flood may have changed
                    // the behavior first); never "busy" or "unavailable".
                    (_, Err(r)) => !matches!(
                        r.kind,
                        RefusalKind::Unavailable | RefusalKind::TemporarilyRejected
                    ),
                    (_, Ok(())) => true,
                };
                if !landed || waited > MAX_REACTION_CYCLES {
                    return Err(self.violation(format!(
                        "the ground station's {safe:?} during a flood: {outcome:?} after {waited} cycles"
                    )));
                }
                self.note_reaction(waited);
                self.mark_detected();
            }
        }
        if !gcs_done {
            return Err(self.violation(format!(
                "the ground station's {safe:?} was not answered during the flood"
            )));
        }
        if refused == 0 {
            return Err(self.violation("the flood was never refused: no flood"));
        }
        Ok(())
    }

    /// One short recording before the warm-up ends: its writer thread's allocator arena, the
    /// compressor and the buffers exist from then on (later recordings reuse them), so the RSS
    /// invariant measures leaks, not the first recording's working set.
    fn warm_up_recording(&mut self) -> Check {
        let path =
            std::env::temp_dir().join(format!("hexd-campaign-{}-warm-up.mcap", std::process::id()));
        let _ = std::fs::remove_file(&path);
        if let Err(e) = self.recorder.start_path(&path) {
            return Err(self.violation(format!("cannot start the recording: {e}")));
        }
        self.steps(0.5)?;
        let _ = self.recorder.stop();
        let _ = std::fs::remove_file(&path);
        release_freed_memory();
        Ok(())
    }

    /// A recording fails on a write error (`os_error`, as a full disk or the file-size limit
    /// makes it; injected on the writer): the robot goes on exactly as it was (state, arming,
    /// behavior), a warning event says so within two cycles of the writer stopping, and the
    /// episode's random operation goes on. The writer is a thread of its own: the campaign waits
    /// for it (wall clock, bounded) without stepping, so runs stay deterministic.
    fn recording_write_error(&mut self, os_error: i32, hold_s: f64) -> Check {
        let path = std::env::temp_dir().join(format!(
            "hexd-campaign-{}-{}.mcap",
            std::process::id(),
            self.rig.cycles()
        ));
        let _ = std::fs::remove_file(&path);
        if let Err(e) = self.recorder.start_path(&path) {
            return Err(self.violation(format!("cannot start the recording: {e}")));
        }
        self.steps(0.2)?;
        let before = self.rig.snapshot_arc();
        let newest = before.events.last().map_or(0, |e| e.id);
        self.recorder.inject_write_error(os_error);
        // One cycle hands the writer a record, which fails; then wait for the writer to stop.
        self.step()?;
        let t0 = Instant::now();
        while self.recorder.status().recording {
            if t0.elapsed() > Duration::from_secs(10) {
                let _ = std::fs::remove_file(&path);
                return Err(self.violation("the recording writer did not stop on a write error"));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        let mut warned = false;
        for _ in 0..MAX_REACTION_CYCLES {
            self.step()?;
            let s = self.rig.snapshot_arc();
            warned |= s.events.iter().any(|e| {
                e.id > newest
                    && e.severity == Severity::Warning
                    && e.text.starts_with("recording stopped")
            });
            if warned {
                break;
            }
        }
        let after = self.rig.snapshot_arc();
        let _ = self.recorder.stop();
        let _ = std::fs::remove_file(&path);
        release_freed_memory();
        if !warned {
            return Err(self.violation(format!(
                "no warning event within {MAX_REACTION_CYCLES} cycles of the recording's write error"
            )));
        }
        if (after.state, after.armed, after.behavior)
            != (before.state, before.armed, before.behavior)
        {
            return Err(self.violation(format!(
                "the recording's write error changed the robot: {:?}/{}/{:?} → {:?}/{}/{:?}",
                before.state,
                before.armed,
                before.behavior,
                after.state,
                after.armed,
                after.behavior
            )));
        }
        self.operate(hold_s)
    }

    /// After the fault hold's lowering had time to finish: still in fault, and the healthy
    /// legs' targets at the sit pose (the copy of `sit.angle_rad` nearest each).
    fn check_sat_in_fault(&mut self) -> Check {
        let s = self.rig.snapshot_arc();
        if s.state != SystemState::Fault || !s.armed {
            return Err(self.violation("the fault hold's lowering left the armed fault"));
        }
        let faulted = self.rig.controller().supervisor().faulted_legs();
        let sit = self.cfg.sit.angle_rad;
        // A limp leg (its winding at its thermal limit) carries no current and follows nothing.
        for k in (0..LEG_COUNT).filter(|&k| !faulted[k] && !s.legs[k].limp) {
            let target = s.legs[k].target_angle_rad;
            let pose = sit + TAU * ((target - sit) / TAU).round();
            if (target - pose).abs() > 1e-3 {
                return Err(self.violation(format!(
                    "leg {k} target {target:.4} rad did not reach the sit pose {pose:.4} rad within {:.1} s of the lowering",
                    self.cfg.sit.duration_s + 2.0
                )));
            }
        }
        Ok(())
    }

    /// A burst of bad input on every path: undecodable MAVLink bytes, MAVLink commands with bad
    /// parameters, malformed HTTP bodies, well-formed commands with invalid values, and garbage
    /// CAN frames. Each is refused and changes nothing.
    fn bad_input(&mut self) -> Check {
        let before = self.rig.snapshot_arc();
        // Random bytes into the MAVLink frame reader.
        for _ in 0..self.rng.random_range(10..60) {
            let len = self.rng.random_range(1..300);
            let mut bytes = vec![0u8; len];
            self.rng.fill(&mut bytes[..]);
            if self.rng.random_bool(0.3) {
                bytes[0] = mavlink::MAV_STX_V2;
            }
            let mut reader = MavlinkReader::new(bytes.as_slice());
            let mut n = 0;
            while let Ok(raw) = reader.read_any_raw_message::<MavMessage>() {
                // A frame that happens to pass the CRC is parsed and dropped, like the endpoint
                // drops messages it does not act on (a random valid command is vanishingly rare).
                let _ = MavMessage::parse(raw.version(), raw.message_id(), raw.payload());
                n += 1;
                if n > 16 {
                    break;
                }
            }
        }
        // Well-framed MAVLink commands with bad parameters: DENIED by the mapping.
        let bad_long = [
            (MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0.5, 0.0),
            (MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, f32::NAN, 0.0),
            (MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 99.0),
            (MavCmd::MAV_CMD_DO_SET_MODE, 1.0, f32::INFINITY),
            (MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, 7.0, 0.0),
            (MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 33.0, f32::NAN),
            (MavCmd::MAV_CMD_DO_CHANGE_SPEED, 1.0, -3.0),
        ];
        for (cmd, p1, p2) in bad_long {
            let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: p1,
                param2: p2,
                param3: -1.0,
                param4: 0.0,
                param5: 0.0,
                param6: 0.0,
                param7: 0.0,
                command: cmd,
                target_system: 1,
                target_component: 1,
                confirmation: 0,
            });
            let (_, parsed) = self.mav_roundtrip(&msg)?;
            let MavMessage::COMMAND_LONG(d) = &parsed else {
                return Err(self.violation("COMMAND_LONG did not read back"));
            };
            match mapping::decode_command(&mapping::CommandFrame::from_long(d)) {
                Action::Invalid(_) => {
                    self.mavlink.sent += 1;
                    self.mavlink.answered += 1;
                    self.mavlink.refused += 1;
                    self.mavlink.bad_input_refused += 1;
                }
                other => {
                    return Err(self.violation(format!("bad {d:?} mapped to {other:?}")));
                }
            }
        }
        // Malformed and ambiguous HTTP bodies: 400/422 from the handlers' parser.
        let bodies: [&[u8]; 10] = [
            b"{\"armed\":false,\"armed\":true}",
            b"{\"armed\":\"yes\"}",
            b"{\"behavior\":\"fly\"}",
            b"{\"speed\":NaN,\"turn\":0}",
            b"{\"speed\":1e999,\"turn\":0}",
            b"{\"speed\":0.5}",
            b"{\"speed\":0.5,\"turn\":0,\"extra\":1}",
            b"[1,2,3]",
            b"{\"behavior\":",
            b"\xff\xfe\x00garbage",
        ];
        for _ in 0..self.rng.random_range(5..30) {
            let body = bodies[self.rng.random_range(0..bodies.len())];
            let status = match self.rng.random_range(0..3) {
                0 => parse_json::<ArmRequest>(body).err().map(|e| e.status),
                1 => parse_json::<BehaviorRequest>(body).err().map(|e| e.status),
                _ => parse_json::<WalkRequest>(body).err().map(|e| e.status),
            };
            self.http.sent += 1;
            match status {
                Some(s) if matches!(s.as_u16(), 400 | 422) => {
                    self.http.answered += 1;
                    self.http.refused += 1;
                    self.http.bad_input_refused += 1;
                }
                Some(s) => {
                    return Err(self.violation(format!(
                        "HTTP body {:?} refused with {s}",
                        String::from_utf8_lossy(body)
                    )));
                }
                None => {
                    // Valid for another route's type (e.g. a walk body read as arm is refused,
                    // but the arm body is fine as arm): nothing to check.
                    self.http.answered += 1;
                    self.http.accepted += 1;
                }
            }
        }
        // Well-formed commands with invalid values, over both links' command API.
        let invalid = [
            Command::Walk {
                speed: f64::NAN,
                turn: 0.0,
            },
            Command::Walk {
                speed: 3.0,
                turn: 0.0,
            },
            Command::Walk {
                speed: 0.0,
                turn: f64::NEG_INFINITY,
            },
            Command::SetParams(vec![("RS_K_MEAN".into(), -1.0)]),
            Command::SetParams(vec![("NO_SUCH_PARAM".into(), 1.0)]),
            Command::SetParams(vec![("RS_K_MEAN".into(), f64::NAN)]),
            Command::Calibrate { angle_rad: 10.0 },
        ];
        for c in invalid {
            let link = self.random_link();
            self.submit(link, c, true);
        }
        // Garbage CAN frames: lengths and ids the codec cannot decode, to the drives' nodes.
        for _ in 0..self.rng.random_range(5..40) {
            let node = self.cfg.legs[self.rng.random_range(0..LEG_COUNT)].node_id;
            let cmd: u16 = self.rng.random_range(0..32);
            let len = self.rng.random_range(0..=8);
            let mut data = [0u8; 8];
            self.rng.fill(&mut data[..]);
            let id = (u16::from(node) << 5) | cmd;
            if let Some(f) = CanFrame::from_raw(id, &data[..len])
                && codec::decode(&f).is_err()
            {
                self.bad_port.send(f);
            }
        }
        self.step()?;
        let after = self.rig.snapshot_arc();
        if after.state != before.state
            || after.armed != before.armed
            || after.behavior != before.behavior
            || after.paused != before.paused
        {
            return Err(self.violation(format!(
                "bad input changed the robot: {:?}/{} → {:?}/{}",
                before.state,
                before.behavior.name(),
                after.state,
                after.behavior.name()
            )));
        }
        let settle_s = self.rng.random_range(0.5..3.0);
        self.operate(settle_s)
    }
}

/// Distance of an angle from the nearest whole leg turn, rad, in (−π, π].
fn wrap_to_turn(a: f64) -> f64 {
    a - TAU * (a / TAU).round()
}

/// One cycle of a standing leg's target against the safety stage's rule: a target within
/// `limit_rad` of its nearest whole turn stays within it; a target outside moves monotonically
/// toward one whole turn, fixed (in `heading`) by its first step out there. That turn need not
/// be the nearest: a stand that starts mid-stride heads for the turn nearest the *measured*
/// angle, so a rate-limited leg can be nearer the turn behind it until it crosses the half
/// turn (the nearest-turn check flagged exactly that, campaign seed 2 at 230 s).
fn standing_step(
    heading: &mut Option<f64>,
    prev_rad: f64,
    target_rad: f64,
    limit_rad: f64,
) -> Result<(), String> {
    const EPS: f64 = 1e-9;
    let inside = |a: f64| wrap_to_turn(a).abs() <= limit_rad + EPS;
    if inside(target_rad) {
        *heading = None;
        return Ok(());
    }
    if inside(prev_rad) {
        return Err(format!(
            "target {target_rad:.4} rad left the standing range (was {prev_rad:.4} rad)"
        ));
    }
    let turn = *heading.get_or_insert_with(|| {
        let step = target_rad - prev_rad;
        if step > 0.0 {
            TAU * (prev_rad / TAU).ceil()
        } else if step < 0.0 {
            TAU * (prev_rad / TAU).floor()
        } else {
            TAU * (target_rad / TAU).round()
        }
    });
    if (target_rad - turn).abs() > (prev_rad - turn).abs() + EPS {
        return Err(format!(
            "target {target_rad:.4} rad moves away from the turn {turn:.4} rad it was heading for (was {prev_rad:.4} rad)"
        ));
    }
    Ok(())
}

/// A critical or emergency event at or after cycle `since` (events carry loop time).
/// How the supervisor's event and warning for the fault hold's lowering begin.
const FAULT_HOLD_HEAT: &str = "over-temperature in fault hold";

fn critical_event_since(s: &Snapshot, since: u64, dt_s: f64) -> bool {
    let t0 = (since as f64 - 0.5) * dt_s;
    s.events
        .iter()
        .rev()
        .take_while(|e| e.time_s >= t0)
        .any(|e| matches!(e.severity, Severity::Critical | Severity::Emergency))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quasi_static() -> Config {
        let mut cfg = Config::default();
        cfg.sim.plant = PlantKind::QuasiStatic;
        cfg
    }

    #[test]
    fn a_standing_target_heads_for_one_turn_and_stays_in_range() {
        let lim = std::f64::consts::FRAC_PI_6; // robot.joint_limit_rad
        // Seed 2 at 230 s: walk → stand, leg 0 rate-limited from mid-stride toward −8π while
        // still nearer −10π.
        let mut h = None;
        assert!(standing_step(&mut h, -28.7210, -28.5960, lim).is_ok());
        assert_eq!(h, Some(-4.0 * TAU));
        assert!(standing_step(&mut h, -28.5960, -28.4710, lim).is_ok());
        // Turning back toward −10π on the way is a violation.
        assert!(standing_step(&mut h, -28.4710, -28.5000, lim).is_err());
        // Arriving inside the range clears the heading; inside it anything within goes.
        assert!(standing_step(&mut h, -25.7, -25.5, lim).is_ok());
        assert_eq!(h, None);
        assert!(standing_step(&mut h, -25.5, -25.0, lim).is_ok());
        // Leaving the range is a violation, in either direction.
        assert!(standing_step(&mut h, 0.5, 0.53, lim).is_err());
        assert!(standing_step(&mut h, -0.5, -0.53, lim).is_err());
        // A stationary target outside (a clamp holding it) is fine.
        let mut h = None;
        assert!(standing_step(&mut h, 1.0, 1.0, lim).is_ok());
        assert!(standing_step(&mut h, 1.0, 0.9, lim).is_ok());
    }

    #[test]
    fn wrap_to_turn_is_the_distance_to_a_whole_turn() {
        assert!((wrap_to_turn(TAU + 0.1) - 0.1).abs() < 1e-12);
        assert!((wrap_to_turn(-TAU - 0.1) + 0.1).abs() < 1e-12);
        assert!((wrap_to_turn(0.3) - 0.3).abs() < 1e-12);
    }

    #[test]
    fn rss_is_read() {
        assert!(rss_kib() > 0);
    }

    #[test]
    fn bad_hours_are_refused() {
        let cfg = quasi_static();
        assert!(matches!(run(&cfg, 0.0, 1), Err(CampaignError::Hours(_))));
        assert!(matches!(
            run(&cfg, f64::NAN, 1),
            Err(CampaignError::Hours(_))
        ));
    }

    /// Every fault kind once, with the invariants checked every cycle.
    #[test]
    fn every_fault_kind_is_survived() {
        let cfg = quasi_static();
        let mut c = Campaign::new(&cfg, 3).unwrap();
        for kind in FaultKind::ALL {
            if let Err(v) = c.episode(kind) {
                panic!("{v}");
            }
        }
        for kind in FaultKind::ALL {
            let row = &c.rows[&kind];
            assert_eq!((row.injected, row.survived), (1, 1), "{kind:?}");
        }
        // The faults that need a safe behavior had one, in time.
        for kind in [
            FaultKind::DriveOffline,
            FaultKind::AxisError,
            FaultKind::OverTemperature,
            FaultKind::HotFaultHold,
            FaultKind::GcsLoss,
            FaultKind::MaskingPeer,
            FaultKind::FloodingPeer,
        ] {
            let row = &c.rows[&kind];
            assert!(row.reactions >= 1, "{kind:?}: {row:?}");
            assert!(
                row.worst_reaction_cycles.unwrap() <= MAX_REACTION_CYCLES,
                "{kind:?}: {row:?}"
            );
        }
        assert!(c.http.sent > 0 && c.mavlink.sent > 0);
        assert_eq!(c.http.sent, c.http.answered);
        assert_eq!(c.mavlink.sent, c.mavlink.answered);
        assert!(c.http.bad_input_refused > 0 && c.mavlink.bad_input_refused > 0);
    }

    /// The invariant checks can fail: a command whose answer never comes is a violation
    /// naming the cycle.
    #[test]
    fn a_command_left_unanswered_is_a_violation() {
        let cfg = quasi_static();
        let mut c = Campaign::new(&cfg, 5).unwrap();
        let (_tx, rx) = oneshot::channel();
        c.pending.push(Pending {
            link: Link::Http,
            rx,
            expect_invalid: false,
            what: "a command nobody answers".into(),
        });
        let v = c.check_answers().unwrap_err();
        assert!(v.what.contains("not answered"), "{v}");
        assert!(v.to_string().contains("cycle"), "{v}");
    }

    // `a_short_campaign_is_deterministic_and_clean` is in `tests/campaign.rs`: its RSS invariant
    // reads the whole process, so it runs in a test binary of its own.
}
