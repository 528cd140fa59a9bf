//! The shared test double of the operator-link suites (`tests/http_api.rs`,
//! `tests/mavlink_endpoint.rs`): the real control loop behind the same [`LinkHandle`] the app
//! hands to HTTP and MAVLink.
//!
//! [`SimLoop`] is a tokio task that owns a [`LockstepRig`] — the real controller, supervisor,
//! drive layer and CANSimple codec against the simulated drives and the quasi-static plant —
//! and serves the link's channels as `hexd::control::runner` does: each command request goes
//! into the rig with its reply channel and is answered by the supervisor in the cycle that
//! takes it, then that cycle's snapshot is published on the `watch`. Between commands the rig
//! advances one control period per tick (real time by default), so the liveness probes and
//! streams see a cycling loop. Tests that need robot time to pass call [`SimLoop::advance`],
//! which runs the rig in lockstep (seconds of robot time in milliseconds), and reach the
//! simulator (fault injection, ground truth) through [`SimLoop::with`]. Every wait is bounded.
//!
//! The few link conditions a cycling, answering loop cannot show are modes of the same double:
//! [`Answers::Never`] (takes commands, never answers), [`SimLoop::stall`] (channels open, no
//! cycle completes) and [`SimLoop::stop`] (the loop has ended: channels closed).
//!
//! [`LinkState`] builds each supervisor state of the transition table on a rig, and
//! [`LinkOp`] names the commands both links carry, for the cross-link table test.

#![allow(dead_code)]

use std::sync::{Arc, Mutex};
use std::time::Duration;

use hexd::config::{Config, PlantKind};
use hexd::control::api::{
    BehaviorKind, Command, CommandRequest, CommandSender, CommandSource, LinkHandle, Snapshot,
    SystemState,
};
use hexd::rig::LockstepRig;
use hexd::sim::faults::FaultRequest;
use tokio::sync::{mpsc, oneshot, watch};
use tokio::task::JoinHandle;

/// The default robot on the quasi-static plant (fast; the links do not care about dynamics).
pub fn sim_config() -> Config {
    let mut cfg = Config::default();
    cfg.sim.plant = PlantKind::QuasiStatic;
    // The simulator's IMU, as `serve --sim` has it.
    cfg.imu.source = "sim".into();
    cfg
}

/// Bound on waiting for the loop task to run a job (it runs in microseconds to milliseconds).
const JOB_WAIT: Duration = Duration::from_secs(10);

/// Whether the loop answers the commands it takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answers {
    /// Every command goes through the supervisor and is answered (the real loop).
    Supervisor,
    /// Commands are taken off the channel and never answered (a loop stuck on them); the rig
    /// still cycles and publishes.
    Never,
}

/// How the double runs.
#[derive(Debug, Clone, Copy)]
pub struct Options {
    /// Real time between two free-running cycles (one control period of robot time each).
    pub tick: Duration,
    /// The links' bounded wait for an answer (`CommandSender`).
    pub command_timeout: Duration,
    pub answers: Answers,
}

impl Default for Options {
    fn default() -> Options {
        Options {
            // The control period of the default 200 Hz loop: robot time ≈ real time.
            tick: Duration::from_millis(5),
            command_timeout: Duration::from_secs(2),
            answers: Answers::Supervisor,
        }
    }
}

type Job = Box<dyn FnOnce(&mut LockstepRig) + Send>;

enum Ctl {
    Run(Job),
    Stall,
    Stop,
}

/// The real control loop, in lockstep, behind a [`LinkHandle`].
pub struct SimLoop {
    link: LinkHandle,
    ctl: mpsc::UnboundedSender<Ctl>,
    received: Arc<Mutex<Vec<Command>>>,
    task: Option<JoinHandle<()>>,
}

impl SimLoop {
    /// The default simulated robot, drives up: standby (disarmed, sitting).
    pub fn standby() -> SimLoop {
        SimLoop::standby_with(&sim_config(), Options::default())
    }

    /// [`SimLoop::standby`] for `cfg`, with `options`.
    pub fn standby_with(cfg: &Config, options: Options) -> SimLoop {
        let rig = LockstepRig::standby(cfg).expect("the simulated robot reaches standby");
        SimLoop::from_rig(rig, options)
    }

    /// A loop still starting: every drive is silent, so the controller keeps configuring them
    /// (`starting` until its start-up timeout of 3 s of robot time; the slow tick keeps that
    /// well beyond any test that uses it, ≈ 12 s of real time).
    pub fn starting() -> SimLoop {
        let mut rig = LockstepRig::new(&sim_config()).expect("rig");
        for leg in 0..6 {
            rig.sim_mut()
                .apply_fault(FaultRequest::Offline { leg, offline: true });
        }
        let options = Options {
            tick: Duration::from_millis(20),
            ..Options::default()
        };
        SimLoop::from_rig(rig, options)
    }

    /// Serve `rig` (in whatever state it is) to the links.
    pub fn from_rig(rig: LockstepRig, options: Options) -> SimLoop {
        let (cmd_tx, cmd_rx) = mpsc::channel::<CommandRequest>(64);
        let (snap_tx, snapshots) = watch::channel(rig.snapshot_arc());
        let (ctl, ctl_rx) = mpsc::unbounded_channel();
        let received = Arc::new(Mutex::new(Vec::new()));
        let task = tokio::spawn(serve(
            rig,
            cmd_rx,
            ctl_rx,
            snap_tx,
            Arc::clone(&received),
            options,
        ));
        SimLoop {
            link: LinkHandle {
                commands: CommandSender::new(cmd_tx, options.command_timeout),
                snapshots,
            },
            ctl,
            received,
            task: Some(task),
        }
    }

    /// The handle to give to a link (HTTP state, MAVLink endpoint).
    pub fn link(&self) -> LinkHandle {
        self.link.clone()
    }

    /// The latest published snapshot.
    pub fn snapshot(&self) -> Arc<Snapshot> {
        self.link.snapshots.borrow().clone()
    }

    /// Every command the loop took off its channel, in order (answered or not).
    pub fn received(&self) -> Vec<Command> {
        self.received.lock().expect("received").clone()
    }

    /// Run `f` on the rig inside the loop task (between two cycles), publish the rig's latest
    /// snapshot, and return what `f` returned.
    pub async fn with<R: Send + 'static>(
        &self,
        f: impl FnOnce(&mut LockstepRig) -> R + Send + 'static,
    ) -> R {
        let (tx, rx) = oneshot::channel();
        let job: Job = Box::new(move |rig| {
            let _ = tx.send(f(rig));
        });
        assert!(self.ctl.send(Ctl::Run(job)).is_ok(), "the loop task ended");
        tokio::time::timeout(JOB_WAIT, rx)
            .await
            .expect("the loop ran the job in time")
            .expect("the loop task ended")
    }

    /// Advance `seconds` of robot time in lockstep (commands wait meanwhile); the snapshot then.
    pub async fn advance(&self, seconds: f64) -> Arc<Snapshot> {
        self.with(move |rig| rig.run_for(seconds)).await
    }

    /// Step until `pred` holds on the snapshot or `max_s` of robot time passed; true if it held.
    pub async fn advance_until(
        &self,
        max_s: f64,
        pred: impl Fn(&Snapshot) -> bool + Send + 'static,
    ) -> bool {
        self.with(move |rig| rig.run_until(|r| pred(r.snapshot()), max_s))
            .await
    }

    /// From now on no cycle completes and nothing is published (a loop stuck inside a cycle);
    /// the channels stay open.
    pub fn stall(&self) {
        assert!(self.ctl.send(Ctl::Stall).is_ok(), "the loop task ended");
    }

    /// End the loop: its command receiver and snapshot sender are dropped (a stopped loop).
    pub async fn stop(&mut self) {
        let _ = self.ctl.send(Ctl::Stop);
        if let Some(task) = self.task.take() {
            tokio::time::timeout(JOB_WAIT, task)
                .await
                .expect("the loop task ended in time")
                .expect("the loop task did not panic");
        }
    }
}

impl Drop for SimLoop {
    fn drop(&mut self) {
        if let Some(task) = self.task.take() {
            task.abort();
        }
    }
}

async fn serve(
    mut rig: LockstepRig,
    mut commands: mpsc::Receiver<CommandRequest>,
    mut ctl: mpsc::UnboundedReceiver<Ctl>,
    snapshots: watch::Sender<Arc<Snapshot>>,
    received: Arc<Mutex<Vec<Command>>>,
    options: Options,
) {
    let mut tick = tokio::time::interval(options.tick);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    // Requests a never-answering loop holds on to (dropping them would answer "dropped").
    let mut parked = Vec::new();
    let mut stalled = false;
    loop {
        tokio::select! {
            biased;
            c = ctl.recv() => match c {
                Some(Ctl::Run(job)) => {
                    job(&mut rig);
                    if !stalled {
                        snapshots.send_replace(rig.snapshot_arc());
                    }
                }
                Some(Ctl::Stall) => stalled = true,
                Some(Ctl::Stop) | None => break,
            },
            req = commands.recv(), if !stalled => {
                let Some(req) = req else { break };
                received.lock().expect("received").push(req.command.clone());
                match options.answers {
                    Answers::Never => parked.push(req),
                    Answers::Supervisor => {
                        // As the runner: taken in the next cycle, answered inside it, and
                        // that cycle's snapshot published after the answer.
                        rig.request(req);
                        snapshots.send_replace(rig.step());
                    }
                }
            }
            _ = tick.tick(), if !stalled => {
                snapshots.send_replace(rig.step());
            }
        }
    }
    drop(parked);
}

// ---------------------------------------------------------------------------------------------
// The supervisor's states and the commands both links carry
// ---------------------------------------------------------------------------------------------

/// A supervisor state a command can meet, built on a rig through the real controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkState {
    /// Drives not yet configured.
    Starting,
    /// Disarmed, sitting.
    Standby,
    /// Armed, in this behavior.
    Active(BehaviorKind),
    /// Armed, a walk paused: reactive stand in place, the walk to resume remembered.
    Paused,
    /// Armed and standing, a winding at its critical temperature: the supervisor has switched
    /// to reactive stand and allows only sit and reactive stand until it cools.
    Hot,
    /// Armed, then an axis error: fault (the axes that answer hold).
    Fault,
}

impl LinkState {
    /// Every state, in the table's order.
    pub const ALL: [LinkState; 10] = [
        LinkState::Starting,
        LinkState::Standby,
        LinkState::Active(BehaviorKind::Sit),
        LinkState::Active(BehaviorKind::Stand),
        LinkState::Active(BehaviorKind::ReactiveStand),
        LinkState::Active(BehaviorKind::Walk),
        LinkState::Active(BehaviorKind::ReactiveWalk),
        LinkState::Paused,
        LinkState::Hot,
        LinkState::Fault,
    ];

    pub fn name(self) -> String {
        match self {
            LinkState::Starting => "starting".into(),
            LinkState::Standby => "standby".into(),
            LinkState::Active(b) => format!("active/{}", b.name()),
            LinkState::Paused => "active/paused walk".into(),
            LinkState::Hot => "active/hot".into(),
            LinkState::Fault => "fault".into(),
        }
    }

    /// A rig in this state, reached through the real controller (commands from `Internal`,
    /// faults through the simulator). Deterministic: two calls give the same rig.
    pub fn rig(self) -> LockstepRig {
        let cfg = sim_config();
        if self == LinkState::Starting {
            let mut rig = LockstepRig::new(&cfg).expect("rig");
            for leg in 0..6 {
                rig.sim_mut()
                    .apply_fault(FaultRequest::Offline { leg, offline: true });
            }
            rig.step();
            assert_eq!(rig.snapshot().state, SystemState::Starting);
            return rig;
        }
        let mut rig = LockstepRig::standby(&cfg).expect("standby");
        let ok = |rig: &mut LockstepRig, c: Command| {
            rig.command(c.clone())
                .unwrap_or_else(|r| panic!("{c:?} while building {self:?}: {r:?}"));
        };
        let path: &[BehaviorKind] = match self {
            LinkState::Starting | LinkState::Standby => &[],
            LinkState::Active(b) => match b {
                BehaviorKind::Sit => &[],
                BehaviorKind::Stand => &[BehaviorKind::Stand],
                BehaviorKind::ReactiveStand => &[BehaviorKind::Stand, BehaviorKind::ReactiveStand],
                BehaviorKind::Walk => &[BehaviorKind::Stand, BehaviorKind::Walk],
                BehaviorKind::ReactiveWalk => &[BehaviorKind::Stand, BehaviorKind::ReactiveWalk],
            },
            LinkState::Paused => &[BehaviorKind::Stand, BehaviorKind::Walk],
            LinkState::Hot => &[BehaviorKind::Stand],
            LinkState::Fault => &[],
        };
        if self != LinkState::Standby {
            ok(&mut rig, Command::Arm(true));
            for &b in path {
                rig.run_for(0.2);
                ok(&mut rig, Command::SetBehavior(b));
            }
        }
        match self {
            LinkState::Paused => {
                rig.run_for(0.2);
                ok(&mut rig, Command::Pause);
            }
            LinkState::Hot => {
                rig.run_for(0.2);
                // Into the critical band (T_max − 5 K … T_max = 120 … 125 °C), below the
                // drive's own trip at T_max.
                let t = rig.snapshot().legs[0].winding_temp_c;
                rig.sim_mut().faults().heat_motor(0, 122.0 - t);
                let hot = rig.run_until(
                    |r| r.snapshot().behavior == BehaviorKind::ReactiveStand,
                    2.0,
                );
                assert!(
                    hot,
                    "the hot winding switched to reactive stand: {:?}",
                    rig.snapshot().warnings
                );
            }
            LinkState::Fault => {
                rig.run_for(0.2);
                rig.sim_mut().apply_fault(FaultRequest::AxisError {
                    leg: 0,
                    bits: hexd::drive::codec::axis_error::DRV_FAULT,
                });
                let fault = rig.run_until(|r| r.snapshot().state == SystemState::Fault, 1.0);
                assert!(fault, "the axis error faulted");
            }
            _ => {
                rig.run_for(0.2);
            }
        }
        let s = rig.snapshot();
        let want = match self {
            LinkState::Starting => unreachable!(),
            LinkState::Standby => (SystemState::Standby, BehaviorKind::Sit, false),
            LinkState::Active(b) => (SystemState::Active, b, false),
            LinkState::Paused | LinkState::Hot => (
                SystemState::Active,
                BehaviorKind::ReactiveStand,
                self == LinkState::Paused,
            ),
            LinkState::Fault => (SystemState::Fault, BehaviorKind::Sit, false),
        };
        assert_eq!(
            (s.state, s.behavior, s.paused),
            want,
            "{self:?}: {:?}",
            s.faults
        );
        rig
    }
}

/// A command both links carry: HTTP route ↔ MAVLink command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkOp {
    /// `PUT /behavior` ↔ `DO_SET_MODE` (custom mode).
    Behavior(BehaviorKind),
    /// `PUT /arm {"armed": true}` ↔ `COMPONENT_ARM_DISARM` 1.
    Arm,
    /// `PUT /arm {"armed": false}` ↔ `COMPONENT_ARM_DISARM` 0.
    Disarm,
    /// `POST /pause` ↔ `DO_PAUSE_CONTINUE` 0.
    Pause,
    /// `POST /resume` ↔ `DO_PAUSE_CONTINUE` 1.
    Resume,
    /// `PUT /walk {"speed": 0.5, "turn": 0}` ↔ `DO_CHANGE_SPEED` throttle 50 %.
    Walk,
}

impl LinkOp {
    pub const ALL: [LinkOp; 10] = [
        LinkOp::Behavior(BehaviorKind::Sit),
        LinkOp::Behavior(BehaviorKind::Stand),
        LinkOp::Behavior(BehaviorKind::ReactiveStand),
        LinkOp::Behavior(BehaviorKind::Walk),
        LinkOp::Behavior(BehaviorKind::ReactiveWalk),
        LinkOp::Arm,
        LinkOp::Disarm,
        LinkOp::Pause,
        LinkOp::Resume,
        LinkOp::Walk,
    ];

    /// The supervisor command both links send for it.
    pub fn command(self) -> Command {
        match self {
            LinkOp::Behavior(b) => Command::SetBehavior(b),
            LinkOp::Arm => Command::Arm(true),
            LinkOp::Disarm => Command::Arm(false),
            LinkOp::Pause => Command::Pause,
            LinkOp::Resume => Command::Resume,
            LinkOp::Walk => Command::Walk {
                speed: 0.5,
                turn: 0.0,
            },
        }
    }

    pub fn name(self) -> String {
        match self {
            LinkOp::Behavior(b) => b.name().to_string(),
            LinkOp::Arm => "arm".into(),
            LinkOp::Disarm => "disarm".into(),
            LinkOp::Pause => "pause".into(),
            LinkOp::Resume => "resume".into(),
            LinkOp::Walk => "walk command".into(),
        }
    }
}

/// What the supervisor answers `op` in `state`, asked directly (no link) on a fresh rig.
pub fn supervisor_answer(state: LinkState, op: LinkOp) -> hexd::control::api::CommandOutcome {
    let mut rig = state.rig();
    rig.command_from(op.command(), CommandSource::Http)
}
