//! `hexd bench turn`: yaw rate and forward speed at turning walk commands.

use crate::bench::BenchError;
use hexd_control::control::api::Command;
use hexd_core::behavior::BehaviorKind;
use hexd_core::config::Config;
use serde::Serialize;

use super::{open_loop_stand, rig_for, wrap_about_turn, yes};

/// One turning trial (`hexd bench turn`): yaw rate and forward speed at a walk command.
#[derive(Debug, Clone, Serialize)]
pub struct TurnRow {
    pub speed: f64,
    pub turn: f64,
    /// Mean yaw rate after the ramp, °/s (counter-clockwise positive, seen from above).
    pub yaw_rate_deg_s: f64,
    /// Mean forward speed along the body's heading, m/s.
    pub forward_m_s: f64,
    pub body_up: bool,
}

/// The turning table.
#[derive(Debug, Clone, Serialize)]
pub struct TurnTable {
    pub terrain: String,
    pub rows: Vec<TurnRow>,
}

/// Seconds of walking measured per turning trial (after the ramp).
pub const TURN_MEASURE_S: f64 = 8.0;

/// Walk with `speed`, `turn` on `terrain`; measure yaw rate and progress after the ramp.
pub fn turn_row(cfg: &Config, terrain: &str, speed: f64, turn: f64) -> Result<TurnRow, BenchError> {
    let mut rig = rig_for(cfg, terrain, None)?;
    open_loop_stand(&mut rig, cfg, 1.0)?;
    rig.must("walk", Command::SetBehavior(BehaviorKind::Walk))?;
    rig.must("walk command", Command::Walk { speed, turn })?;
    rig.run_for(3.0 * cfg.walk.ramp_s + cfg.walk.max_period_s, |_, _| {});
    // Heading and progress integrated in 0.1 s pieces: a fast turn goes past half a turn.
    let mut body_up = true;
    let mut yaw_prev = rig.plant().body_rpy_rad[2];
    let mut pos_prev = rig.plant().body_position_m;
    let (mut yaw_total, mut forward_m) = (0.0, 0.0);
    let pieces = (TURN_MEASURE_S / 0.1).round() as usize;
    for _ in 0..pieces {
        rig.run_for(0.1, |_, s| body_up &= s.body_up);
        let yaw = rig.plant().body_rpy_rad[2];
        let pos = rig.plant().body_position_m;
        let dyaw = wrap_about_turn(yaw - yaw_prev);
        let heading = yaw_prev + 0.5 * dyaw;
        let d = pos - pos_prev;
        forward_m += d.x * heading.cos() + d.y * heading.sin();
        yaw_total += dyaw;
        yaw_prev = yaw;
        pos_prev = pos;
    }
    Ok(TurnRow {
        speed,
        turn,
        yaw_rate_deg_s: yaw_total.to_degrees() / TURN_MEASURE_S,
        forward_m_s: forward_m / TURN_MEASURE_S,
        body_up,
    })
}

/// `hexd bench turn`: turn ±1 at speed 0 and 1, and the straight walk at speed 1 measured the
/// same way (after the ramp), the reference the turning rows' forward speed is read against.
/// (`bench walk`'s speed is over the whole trial from the walk command, start-up included, so
/// it is lower than this steady-state figure and not comparable with it.)
pub fn bench_turn_on(cfg: &Config, terrain: &str) -> Result<TurnTable, BenchError> {
    let mut rows = Vec::new();
    for (speed, turn) in [(0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (1.0, 1.0), (1.0, -1.0)] {
        rows.push(turn_row(cfg, terrain, speed, turn)?);
    }
    Ok(TurnTable {
        terrain: terrain.into(),
        rows,
    })
}

impl TurnTable {
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "### Turning on `{}` (`PUT /walk {{\"speed\": s, \"turn\": t}}`, {TURN_MEASURE_S} s after the ramp)\n\n",
            self.terrain
        );
        s.push_str(
            "| speed | turn | yaw rate °/s | forward m/s | body up |\n|---:|---:|---:|---:|---|\n",
        );
        for r in &self.rows {
            s.push_str(&format!(
                "| {:.0} | {:+.0} | {:+.1} | {:.3} | {} |\n",
                r.speed,
                r.turn,
                r.yaw_rate_deg_s,
                r.forward_m_s,
                yes(r.body_up)
            ));
        }
        s
    }
}
