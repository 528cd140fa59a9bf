//! The axis manager: six ODrive axes on one or more CAN buses.
//!
//! `MotorBus` owns one transport per bus (`legs[k].bus`, [`Config::buses`]; one bus unless the
//! legs are split) and speaks CANSimple through the codec. Each bus has its own counters, link
//! status and budget; a frame is accepted only from a node on the bus it arrived on. A bus whose
//! link is down (socketcand connection lost, SocketCAN bus-off) makes its own legs stale at once
//! and lost after `can.drive_timeout_ms`, like drives going silent; the other buses' legs carry
//! on. It configures the
//! axes as on a real robot (the firmware's defaults, e.g. a 2 turns/s velocity limit, cannot
//! stand the robot), arms and disarms them, sends position targets, and keeps the latest
//! feedback of every axis with the time it arrived, so the control loop can tell fresh data
//! from stale.
//!
//! Bus input is never trusted: undecodable frames are counted and dropped, frames from nodes
//! that are not in the config are counted and ignored, and commands from other hosts on the
//! same bus are ignored. Nothing here panics on a frame.
//!
//! Where things are: this module holds the types, the constructors and the sending helpers;
//! `commands` what hexd sends the axes (configuration, arming, targets, limits), `feedback`
//! what comes back (polling, decoding, freshness) and the counters and link status.

use super::budget;
use super::codec::{self, AxisState, Message, axis_error};
use super::error::DriveError;
use super::frame::CanFrame;
use super::transport::{CanTransport, NamedTransport};
use hexd_core::config::{DriveConfig, LEG_COUNT, ValidConfig};

mod commands;
mod feedback;

/// The latest feedback of one axis. Times are the caller's clock (`poll(now_s)`), `None`
/// until the first such message arrived. Values are motor-side, as the drive reports them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AxisFeedback {
    pub node_id: u8,
    // Get_Encoder_Estimates
    pub pos_turns: f64,
    pub vel_turns_s: f64,
    pub encoder_time_s: Option<f64>,
    // Get_Iq
    pub iq_setpoint_a: f64,
    pub iq_measured_a: f64,
    pub iq_time_s: Option<f64>,
    // Get_Torques
    pub torque_target_nm: f64,
    pub torque_estimate_nm: f64,
    pub torque_time_s: Option<f64>,
    // Get_Temperature
    pub motor_temp_c: f64,
    pub fet_temp_c: f64,
    pub temperature_time_s: Option<f64>,
    // Get_Bus_Voltage_Current
    pub bus_voltage_v: f64,
    pub bus_current_a: f64,
    pub bus_time_s: Option<f64>,
    // Heartbeat
    /// The axis state; `None` before the first heartbeat or for a value outside the DBC.
    pub axis_state: Option<AxisState>,
    /// The raw state byte as received.
    pub axis_state_raw: u8,
    /// Heartbeat `Axis_Error` (active errors | disarm reason).
    pub axis_error: u32,
    pub procedure_result: u8,
    pub trajectory_done: bool,
    pub heartbeat_time_s: Option<f64>,
    // Get_Error
    pub active_errors: u32,
    pub disarm_reason: u32,
    pub error_time_s: Option<f64>,
}

impl AxisFeedback {
    /// Names of every error bit the axis reports (heartbeat and Get_Error), DBC spelling.
    pub fn error_names(&self) -> Vec<String> {
        axis_error::names(self.axis_error | self.active_errors)
    }

    /// Names of the bits of the last disarm reason.
    pub fn disarm_reason_names(&self) -> Vec<String> {
        axis_error::names(self.disarm_reason)
    }

    /// Whether the last heartbeat said CLOSED_LOOP_CONTROL.
    pub fn is_armed(&self) -> bool {
        self.axis_state == Some(AxisState::ClosedLoopControl)
    }
}

/// Counters of the drive layer (the numbers of `control::api::CanStats`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DriveCounters {
    pub interface: String,
    pub frames_sent: u64,
    pub frames_received: u64,
    /// Frames that did not decode (unknown command, wrong length), plus what the transport
    /// itself could not parse.
    pub malformed: u64,
    /// Frames from node ids that are not in the config (ignored).
    pub unknown_ids: u64,
    /// Host commands from another host on the bus (ignored).
    pub foreign_commands: u64,
    /// Online → offline transitions of any axis.
    pub timeouts: u64,
    pub send_errors: u64,
    /// Worst-case bus load of the configured traffic, fraction of the bitrate.
    pub bus_load: f64,
    pub connected: bool,
    pub reconnects: u64,
    pub outages: u64,
    /// Error frames reported by the CAN controller (SocketCAN).
    pub error_frames: u64,
    pub last_error: Option<String>,
}

/// How current an axis's feedback is: the one definition the supervisor, the snapshot and the
/// logs all use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Freshness {
    /// Heartbeat and encoder feedback within their limits: the leg can be servoed.
    Fresh,
    /// The axis still answers (heartbeat and encoder younger than `can.drive_timeout_ms`) but the
    /// encoder stream has a gap of more than `safety.stale_cycles` cycles: hold the leg.
    Stale,
    /// Nothing (or nothing recent enough) from the axis: it is off the bus; a fault.
    #[default]
    Lost,
}

impl Freshness {
    /// Still on the bus (fresh or stale).
    pub fn online(self) -> bool {
        self != Freshness::Lost
    }
}

/// Going off the bus and coming back are logged at most this often per axis, s (a flapping
/// cable must not flood the log).
const FRESHNESS_LOG_GAP_S: f64 = 1.0;

/// Most frames handled in one `poll`: a flooding bus cannot stall the control loop.
pub const MAX_FRAMES_PER_POLL: usize = 4096;

/// Which way a frame went, as a [`FrameTap`] sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameDirection {
    /// Received from the bus.
    Rx,
    /// Sent to the bus (the transport took it).
    Tx,
}

/// A hook that sees every raw frame the bus sends or receives (recordings). It runs on the
/// control thread inside `poll` and the sends, so it must only copy the frame somewhere.
pub type FrameTap = Box<dyn FnMut(FrameDirection, &CanFrame) + Send>;

/// One bus: its transport, the legs on it and its counters.
struct BusLink {
    /// Bus name (`legs[k].bus`), e.g. `can1`.
    name: String,
    transport: Box<dyn CanTransport>,
    legs: Vec<usize>,
    /// Frames can flow (the transport's flag at the last poll).
    connected: bool,
    counters: DriveCounters,
}

/// What one bus did, for status (`/status` → `can.buses[]`) and the benches.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BusCounters {
    /// Bus name (`legs[k].bus`).
    pub bus: String,
    /// Leg indices on this bus.
    pub legs: Vec<usize>,
    /// Everything else as for the whole robot, for this bus alone.
    pub counters: DriveCounters,
}

/// Six ODrive axes on one or more transports.
pub struct MotorBus {
    links: Vec<BusLink>,
    /// Leg → index into `links`.
    link_of_leg: [usize; LEG_COUNT],
    nodes: [u8; LEG_COUNT],
    /// node id → leg index.
    leg_of_node: [Option<usize>; 64],
    feedback: [AxisFeedback; LEG_COUNT],
    freshness: [Freshness; LEG_COUNT],
    /// Per axis: the on-the-bus state last logged and when (rate limit of the log lines).
    logged: [(bool, Option<f64>); LEG_COUNT],
    drive: DriveConfig,
    drive_timeout_s: f64,
    stale_s: f64,
    /// Axes whose heartbeat came (back) after silence longer than the drive timeout, not yet
    /// taken by [`MotorBus::take_returned`].
    returned: [Returned; LEG_COUNT],
    /// Sees every frame sent and received, when set ([`MotorBus::set_frame_tap`]).
    tap: Option<FrameTap>,
}

/// How an axis came onto the bus (see [`MotorBus::take_returned`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Returned {
    #[default]
    No,
    /// Its first heartbeat.
    First,
    /// A heartbeat after an outage longer than `can.drive_timeout_ms` (a reboot, a brown-out,
    /// a cable): the drive may have lost the configuration hexd sent it.
    AfterOutage,
}

impl MotorBus {
    /// An axis manager for the six legs of `cfg` on one transport (leg `i` is node
    /// `cfg.legs[i].node_id`). A config that splits its legs across buses needs
    /// [`MotorBus::on_buses`].
    pub fn new(
        cfg: &ValidConfig,
        transport: Box<dyn CanTransport>,
    ) -> Result<MotorBus, DriveError> {
        let buses = cfg.buses();
        if buses.len() > 1 {
            return Err(DriveError::Config(format!(
                "the legs are on {} buses ({}): one transport each is needed",
                buses.len(),
                buses
                    .iter()
                    .map(|b| b.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        MotorBus::on_buses(cfg, vec![(cfg.default_bus_name(), transport)])
    }

    /// An axis manager for the six legs of `cfg` with one transport per bus of
    /// [`Config::buses`], each given with its bus name.
    pub fn on_buses(
        cfg: &ValidConfig,
        mut transports: Vec<NamedTransport>,
    ) -> Result<MotorBus, DriveError> {
        // Six legs with distinct node ids ≤ 62: valid by type.
        let mut nodes = [0u8; LEG_COUNT];
        let mut leg_of_node = [None; 64];
        for (i, leg) in cfg.legs.iter().enumerate() {
            nodes[i] = leg.node_id;
            if let Some(slot) = leg_of_node.get_mut(leg.node_id as usize) {
                *slot = Some(i);
            }
        }
        let budgets = budget::bus_budgets(cfg);
        let mut links = Vec::new();
        let mut link_of_leg = [0usize; LEG_COUNT];
        for spec in cfg.buses() {
            let Some(pos) = transports.iter().position(|(n, _)| *n == spec.name) else {
                return Err(DriveError::Config(format!(
                    "no transport for CAN bus {} (legs {:?})",
                    spec.name, spec.legs
                )));
            };
            let (_, transport) = transports.swap_remove(pos);
            for &k in &spec.legs {
                link_of_leg[k] = links.len();
            }
            let counters = DriveCounters {
                interface: transport.name(),
                bus_load: budgets
                    .iter()
                    .find(|b| b.bus == spec.name)
                    .map_or(0.0, |b| b.load),
                connected: transport.is_connected(),
                ..DriveCounters::default()
            };
            links.push(BusLink {
                name: spec.name,
                connected: transport.is_connected(),
                transport,
                legs: spec.legs,
                counters,
            });
        }
        if let Some((extra, _)) = transports.first() {
            return Err(DriveError::Config(format!(
                "a transport for CAN bus {extra}, which no leg is on"
            )));
        }
        let mut feedback: [AxisFeedback; LEG_COUNT] = Default::default();
        for (f, n) in feedback.iter_mut().zip(nodes) {
            f.node_id = n;
        }
        let control_period_s = 1.0 / cfg.control.rate_hz.max(1e-9);
        let feedback_period_s = 1.0
            / cfg
                .can
                .effective_feedback_rate_hz(cfg.control.rate_hz)
                .max(1e-9);
        Ok(MotorBus {
            links,
            link_of_leg,
            nodes,
            leg_of_node,
            feedback,
            freshness: [Freshness::Lost; LEG_COUNT],
            logged: [(false, None); LEG_COUNT],
            drive: cfg.drive.clone(),
            drive_timeout_s: cfg.can.drive_timeout_ms as f64 / 1000.0,
            // "Three control cycles" — but never shorter than three feedback periods, or a
            // slower configured feedback rate would make every axis permanently stale.
            stale_s: cfg.safety.stale_cycles.max(1) as f64
                * control_period_s.max(feedback_period_s),
            returned: [Returned::No; LEG_COUNT],
            tap: None,
        })
    }

    fn send_to(&mut self, leg: usize, msg: &Message) -> Result<(), DriveError> {
        let node = *self.nodes.get(leg).ok_or(DriveError::NoSuchLeg(leg))?;
        let frame = codec::encode(node, msg);
        self.send_on(self.link_of_leg[leg], &frame)
    }

    fn send_on(&mut self, link: usize, frame: &CanFrame) -> Result<(), DriveError> {
        let Some(l) = self.links.get_mut(link) else {
            return Err(DriveError::Config(format!("no CAN bus #{link}")));
        };
        match l.transport.send(frame) {
            Ok(()) => {
                l.counters.frames_sent += 1;
                if let Some(tap) = &mut self.tap {
                    tap(FrameDirection::Tx, frame);
                }
                Ok(())
            }
            Err(e) => {
                l.counters.send_errors += 1;
                Err(e)
            }
        }
    }

    /// Send `msg` to every axis; every axis is tried, the first error is returned.
    fn send_all(&mut self, msg: &Message) -> Result<(), DriveError> {
        let mut first = Ok(());
        for leg in 0..LEG_COUNT {
            let r = self.send_to(leg, msg);
            if first.is_ok() {
                first = r;
            }
        }
        first
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive::loopback::{LoopbackBus, LoopbackPort};
    use crate::drive::transport::SimTransport;
    use hexd_core::config::Config;

    fn rig() -> (MotorBus, LoopbackPort) {
        let bus = LoopbackBus::new();
        let drives = bus.attach();
        let mb = MotorBus::new(
            &ValidConfig::default(),
            Box::new(SimTransport::new(bus.attach())),
        )
        .unwrap();
        (mb, drives)
    }

    fn drain(p: &LoopbackPort) -> Vec<(u8, Message)> {
        let mut v = Vec::new();
        p.drain_into(&mut v);
        v.iter().map(|f| codec::decode(f).unwrap()).collect()
    }

    #[test]
    fn setup_sends_the_configuration_to_every_axis() {
        let (mut mb, drives) = rig();
        mb.setup().unwrap();
        let got = drain(&drives);
        assert_eq!(got.len(), 6 * 5);
        let d = DriveConfig::default();
        for node in 0..6u8 {
            let mine: Vec<Message> = got
                .iter()
                .filter(|(n, _)| *n == node)
                .map(|(_, m)| *m)
                .collect();
            assert_eq!(
                mine,
                vec![
                    Message::ClearErrors { identify: 0 },
                    Message::SetControllerMode {
                        control_mode: 3,
                        input_mode: 1
                    },
                    Message::SetPosGain {
                        pos_gain: d.pos_gain as f32
                    },
                    Message::SetVelGains {
                        vel_gain: d.vel_gain as f32,
                        vel_integrator_gain: d.vel_integrator_gain as f32
                    },
                    Message::SetLimits {
                        velocity_limit_turns_s: d.vel_limit_turns_s as f32,
                        current_limit_a: d.current_limit_a as f32
                    },
                ]
            );
        }
        assert_eq!(mb.counters().frames_sent, 30);
    }

    #[test]
    fn an_axis_is_reported_once_when_it_appears_and_when_it_returns_after_an_outage() {
        let (mut mb, drives) = rig();
        let beat = || {
            codec::encode(
                1,
                &Message::Heartbeat {
                    axis_error: 0,
                    axis_state: 1,
                    procedure_result: 0,
                    trajectory_done: false,
                },
            )
        };
        let first = |r: [Returned; LEG_COUNT]| r[1];
        drives.send(beat());
        mb.poll(1.0);
        assert_eq!(first(mb.take_returned()), Returned::First);
        assert_eq!(
            mb.take_returned(),
            [Returned::No; LEG_COUNT],
            "reported once"
        );
        // Regular 10 Hz heartbeats: nothing to report.
        for i in 1..=5 {
            drives.send(beat());
            mb.poll(1.0 + 0.1 * i as f64);
        }
        assert_eq!(mb.take_returned(), [Returned::No; LEG_COUNT]);
        // Silent for longer than the drive timeout (250 ms), then back.
        let t = 1.5 + mb.drive_timeout_s() + 0.05;
        drives.send(beat());
        mb.poll(t);
        assert_eq!(first(mb.take_returned()), Returned::AfterOutage);
        // configure_axis sends mode, gains and limits to that axis only, no Clear_Errors;
        // setup_axis clears its errors first.
        mb.configure_axis(1).unwrap();
        let sent = drain(&drives);
        assert_eq!(sent.len(), 4);
        assert!(sent.iter().all(|(node, _)| *node == 1), "{sent:?}");
        assert!(
            !sent
                .iter()
                .any(|(_, m)| matches!(m, Message::ClearErrors { .. }))
        );
        mb.setup_axis(1).unwrap();
        let sent = drain(&drives);
        assert_eq!(sent.len(), 5);
        assert!(matches!(sent[0].1, Message::ClearErrors { .. }), "{sent:?}");
        assert!(matches!(mb.setup_axis(6), Err(DriveError::NoSuchLeg(6))));
    }

    /// A heartbeat newer than the last Get_Error bounds its bits (Axis_Error = active_errors |
    /// disarm_reason): when the Get_Error that said "cleared" is lost, the next heartbeat
    /// clears the stale bits instead of blocking every arm.
    #[test]
    fn a_newer_heartbeat_clears_error_bits_a_lost_get_error_left() {
        let (mut mb, drives) = rig();
        let beat = |err| Message::Heartbeat {
            axis_error: err,
            axis_state: 1,
            procedure_result: 0,
            trajectory_done: false,
        };
        let wd = axis_error::WATCHDOG_TIMER_EXPIRED;
        drives.send(codec::encode(2, &beat(wd)));
        drives.send(codec::encode(
            2,
            &Message::GetError {
                active_errors: wd,
                disarm_reason: wd,
            },
        ));
        mb.poll(1.0);
        // A heartbeat still carrying the error keeps it.
        drives.send(codec::encode(2, &beat(wd)));
        mb.poll(1.1);
        assert_eq!(mb.feedback(2).error_names(), vec!["WATCHDOG_TIMER_EXPIRED"]);
        // Clear_Errors on the drive; its Get_Error is lost; the heartbeat says 0.
        drives.send(codec::encode(2, &beat(0)));
        mb.poll(1.2);
        let fb = mb.feedback(2);
        assert!(fb.error_names().is_empty(), "{:?}", fb.error_names());
        assert!(fb.disarm_reason_names().is_empty());
    }

    #[test]
    fn feedback_is_decoded_with_its_time_and_errors_named() {
        let (mut mb, drives) = rig();
        drives.send(codec::encode(
            4,
            &Message::Heartbeat {
                axis_error: axis_error::MOTOR_OVER_TEMP,
                axis_state: 8,
                procedure_result: 0,
                trajectory_done: false,
            },
        ));
        drives.send(codec::encode(
            4,
            &Message::EncoderEstimates {
                pos_turns: 1.5,
                vel_turns_s: -2.0,
            },
        ));
        drives.send(codec::encode(
            4,
            &Message::GetError {
                active_errors: axis_error::DRV_FAULT,
                disarm_reason: axis_error::WATCHDOG_TIMER_EXPIRED,
            },
        ));
        mb.poll(10.0);
        let fb = mb.feedback(4);
        assert_eq!(fb.axis_state, Some(AxisState::ClosedLoopControl));
        assert!(fb.is_armed());
        assert_eq!(fb.pos_turns, 1.5);
        assert_eq!(fb.vel_turns_s, -2.0);
        assert_eq!(fb.heartbeat_time_s, Some(10.0));
        assert_eq!(
            fb.error_names(),
            vec!["DRV_FAULT".to_string(), "MOTOR_OVER_TEMP".to_string()]
        );
        assert_eq!(fb.disarm_reason_names(), vec!["WATCHDOG_TIMER_EXPIRED"]);
        assert_eq!(mb.freshness_at(4, 10.0), Freshness::Fresh);
        assert_eq!(mb.freshness_at(3, 10.0), Freshness::Lost);
        assert_eq!(mb.encoder_age_s(4, 10.5), Some(0.5));
        assert_eq!(mb.heartbeat_age_s(3, 10.5), None);
        assert_eq!(mb.drive_timeout_s(), 0.25);
        // Encoder stale after 3 control cycles (15 ms), lost (with the heartbeat) after 250 ms.
        assert_eq!(mb.freshness_at(4, 10.014), Freshness::Fresh);
        assert_eq!(mb.freshness_at(4, 10.016), Freshness::Stale);
        assert_eq!(mb.freshness_at(4, 10.25), Freshness::Stale);
        assert_eq!(mb.freshness_at(4, 10.26), Freshness::Lost);
        mb.poll(10.0);
        mb.poll(10.1);
        assert_eq!(mb.counters().timeouts, 0, "stale is not lost");
        assert_eq!(mb.freshness()[4], Freshness::Stale);
        mb.poll(10.3);
        assert_eq!(mb.counters().timeouts, 1);
        assert_eq!(mb.freshness()[4], Freshness::Lost);
    }

    #[test]
    fn bad_unknown_and_foreign_frames_are_counted_and_dropped() {
        let (mut mb, drives) = rig();
        // Node 9 is not a leg.
        drives.send(codec::encode(
            9,
            &Message::EncoderEstimates {
                pos_turns: 1.0,
                vel_turns_s: 0.0,
            },
        ));
        // Wrong length and unknown command from a known node.
        drives.send(CanFrame::from_raw(codec::can_id(1, codec::cmd::HEARTBEAT), &[1, 2]).unwrap());
        drives.send(CanFrame::from_raw(codec::can_id(1, 0x1F), &[]).unwrap());
        // Another host commanding node 2.
        drives.send(codec::encode(
            2,
            &Message::SetAxisState { requested_state: 8 },
        ));
        mb.poll(1.0);
        let c = mb.counters();
        assert_eq!(c.frames_received, 4);
        assert_eq!(c.unknown_ids, 1);
        assert_eq!(c.malformed, 2);
        assert_eq!(c.foreign_commands, 1);
        assert_eq!(mb.feedback(1).heartbeat_time_s, None);
        assert_eq!(mb.feedback(2).axis_state, None);
    }

    #[test]
    fn arm_holds_the_measured_position_and_refuses_nan() {
        let (mut mb, drives) = rig();
        drives.send(codec::encode(
            0,
            &Message::EncoderEstimates {
                pos_turns: 3.25,
                vel_turns_s: 0.0,
            },
        ));
        mb.poll(0.0);
        mb.arm().unwrap();
        let got = drain(&drives);
        assert_eq!(
            got[0],
            (
                0,
                Message::SetInputPos {
                    input_pos_turns: 3.25,
                    vel_ff_turns_s: 0.0,
                    torque_ff_nm: 0.0
                }
            )
        );
        assert_eq!(got[1], (0, Message::SetAxisState { requested_state: 8 }));
        assert_eq!(got.len(), 1 + 6);
        assert!(matches!(
            mb.set_position(2, f64::NAN, 0.0),
            Err(DriveError::NonFinite { leg: 2, .. })
        ));
        assert!(matches!(
            mb.set_position(6, 0.0, 0.0),
            Err(DriveError::NoSuchLeg(6))
        ));
        assert!(drain(&drives).is_empty());
    }

    /// Legs 3..6 on `can1`: each transport carries only its legs' frames, a frame from a node on
    /// the other bus is ignored, and a bus that goes down makes its legs stale at once and lost
    /// after the drive timeout while the other bus's legs stay fresh.
    #[test]
    fn two_buses_keep_their_legs_apart_and_a_bus_down_touches_only_its_own() {
        let mut cfg = Config::default();
        for leg in &mut cfg.legs[3..] {
            leg.bus = Some("can1".into());
        }
        let cfg = ValidConfig::new(cfg).unwrap();
        let (b0, b1) = (LoopbackBus::new(), LoopbackBus::new());
        let (d0, d1) = (b0.attach(), b1.attach());
        assert!(
            MotorBus::new(&cfg, Box::new(SimTransport::new(b0.attach()))).is_err(),
            "two buses need two transports"
        );
        let mut mb = MotorBus::on_buses(
            &cfg,
            vec![
                (
                    "can1".into(),
                    Box::new(SimTransport::named(b1.attach(), "sim:can1")) as Box<dyn CanTransport>,
                ),
                (
                    "can0".into(),
                    Box::new(SimTransport::named(b0.attach(), "sim:can0")),
                ),
            ],
        )
        .unwrap();
        assert_eq!(mb.bus_count(), 2);
        assert_eq!(mb.bus_of_leg(1), "can0");
        assert_eq!(mb.bus_of_leg(5), "can1");
        mb.send_positions(&[0.0; LEG_COUNT], &[0.0; LEG_COUNT])
            .unwrap();
        let nodes = |p: &LoopbackPort| drain(p).iter().map(|(n, _)| *n).collect::<Vec<_>>();
        assert_eq!(nodes(&d0), vec![0, 1, 2]);
        assert_eq!(nodes(&d1), vec![3, 4, 5]);
        let beat = Message::Heartbeat {
            axis_error: 0,
            axis_state: 1,
            procedure_result: 0,
            trajectory_done: false,
        };
        let enc = Message::EncoderEstimates {
            pos_turns: 0.5,
            vel_turns_s: 0.0,
        };
        let feed = |t: f64, mb: &mut MotorBus| {
            for n in 0..6u8 {
                let port = if n < 3 { &d0 } else { &d1 };
                port.send(codec::encode(n, &beat));
                port.send(codec::encode(n, &enc));
            }
            mb.poll(t);
        };
        feed(1.0, &mut mb);
        assert_eq!(mb.freshness(), [Freshness::Fresh; LEG_COUNT]);
        // Node 4 talking on can0 is not leg 4.
        d0.send(codec::encode(4, &beat));
        mb.poll(1.001);
        let per_bus = mb.bus_counters();
        assert_eq!(per_bus[0].bus, "can0");
        assert_eq!(per_bus[0].legs, vec![0, 1, 2]);
        assert_eq!(per_bus[0].counters.unknown_ids, 1);
        assert_eq!(per_bus[0].counters.frames_received, 7);
        assert_eq!(per_bus[1].counters.frames_received, 6);
        assert_eq!(per_bus[1].counters.interface, "sim:can1");
        assert_eq!(mb.feedback(4).heartbeat_time_s, Some(1.0));
        assert_eq!(mb.counters().frames_received, 13);
        assert_eq!(mb.counters().interface, "sim:can0, sim:can1");

        b1.set_down(true);
        feed(1.002, &mut mb);
        assert_eq!(mb.link_down(), [false, false, false, true, true, true]);
        assert_eq!(&mb.freshness()[..3], &[Freshness::Fresh; 3]);
        assert_eq!(&mb.freshness()[3..], &[Freshness::Stale; 3]);
        assert!(!mb.bus_connected(1) && mb.bus_connected(0));
        assert!(!mb.counters().connected);
        assert!(
            mb.set_position(3, 0.0, 0.0).is_err(),
            "a down bus sends nothing"
        );
        assert!(mb.set_position(0, 0.0, 0.0).is_ok());
        let status = mb.bus_link_status(1).unwrap();
        assert_eq!(
            status.last_error.as_deref(),
            Some(super::super::transport::SIM_BUS_DOWN)
        );
        feed(1.3, &mut mb);
        assert_eq!(&mb.freshness()[..3], &[Freshness::Fresh; 3]);
        assert_eq!(&mb.freshness()[3..], &[Freshness::Lost; 3]);
        assert_eq!(mb.bus_counters()[1].counters.timeouts, 3);
        assert_eq!(mb.bus_counters()[0].counters.timeouts, 0);
        b1.set_down(false);
        feed(1.4, &mut mb);
        assert_eq!(mb.freshness(), [Freshness::Fresh; LEG_COUNT]);
        assert_eq!(mb.bus_link_status(1).unwrap().outages, 1);
    }

    /// Duplicate or out-of-range node ids and a missing leg never reach the drive layer: they
    /// are not a [`ValidConfig`].
    #[test]
    fn configs_the_drive_layer_cannot_address_are_not_valid() {
        let mut cfg = Config::default();
        cfg.legs[1].node_id = 0;
        assert!(ValidConfig::new(cfg.clone()).is_err());
        cfg.legs[1].node_id = 63;
        assert!(ValidConfig::new(cfg.clone()).is_err());
        cfg.legs.pop();
        assert!(ValidConfig::new(cfg).is_err());
    }
}
