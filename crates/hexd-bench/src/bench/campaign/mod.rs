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
//!
//! Where things are: this module holds the campaign's state and its runner ([`run`]);
//! `report` the report and its tables, `invariants` the clock and the every-cycle checks, `links`
//! the commands over both links and the random operator, `episodes` the fault injection and the
//! recovery, and `flood`, `recording` and `bad_input` the episodes that take more than a few lines.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tokio::sync::oneshot;

use hexd_control::control::api::CommandOutcome;
use hexd_control::control::supervisor::TEMP_CRITICAL_MARGIN_K;
use hexd_core::behavior::BehaviorKind;
use hexd_core::config::RecordConfig;
use hexd_core::config::{Config, LEG_COUNT, PlantKind};
use hexd_drive::drive::loopback::LoopbackPort;
use hexd_links::mavlink::stations::{GcsIdentity, Stations};
use hexd_record::record::{Overflow, Recorder};
use hexd_rig::rig::LockstepRig;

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

mod bad_input;
mod episodes;
mod flood;
mod invariants;
mod links;
mod recording;
mod report;

pub use report::{
    CampaignError, CampaignReport, FaultKind, FaultRow, LinkCounts, TipOver, Violation,
};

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
    pub(super) fn new(cfg: &Config, seed: u64) -> Result<Campaign, CampaignError> {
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

    pub(super) fn run_until(&mut self, end_s: f64) -> Check {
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
}

#[cfg(test)]
mod tests {
    use std::f64::consts::TAU;

    use super::invariants::{standing_step, wrap_to_turn};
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
        // Held still, it fixes no turn: its first step does. Seed 2 on the dynamic plant at
        // 23 493 s: a limp leg's target held 0.74 rad past −376π while the leg was pushed
        // across the half turn, then followed it toward −374π at the rate limit.
        let mut h = None;
        assert!(standing_step(&mut h, -1180.4991, -1180.4991, lim).is_ok());
        assert_eq!(h, None);
        assert!(standing_step(&mut h, -1180.4991, -1180.4174, lim).is_ok());
        assert_eq!(h, Some(-187.0 * TAU));
        assert!(standing_step(&mut h, -1180.4174, -1180.4500, lim).is_err());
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
