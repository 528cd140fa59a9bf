//! What a campaign reports: the fault kinds it injects, the per-kind and per-link tables,
//! a broken invariant ([`Violation`]), the report itself (markdown and JSON) and the errors
//! that stop a campaign before it runs.

use std::collections::BTreeMap;

use serde::Serialize;

use hexd_rig::rig::RigError;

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
