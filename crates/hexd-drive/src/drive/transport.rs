//! CAN transports behind one non-blocking trait, chosen by `can.interface` alone:
//! `sim` (the simulator's in-process bus), `socketcan:IFACE` (Linux SocketCAN) and
//! `socketcand://HOST:PORT/CHANNEL` (TCP, see [`super::socketcand`]). [`super::open()`] opens
//! the one a config names.
//!
//! Every call returns at once: the control loop polls `recv` until it yields `None` and never
//! waits on a socket.

use super::error::DriveError;
use super::frame::CanFrame;
use crate::drive::loopback::LoopbackPort;

/// Health of a transport's link, for status and the outage tests.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LinkStatus {
    pub connected: bool,
    /// Successful re-connections after a lost link.
    pub reconnects: u64,
    /// Established links that were lost.
    pub outages: u64,
    /// Received frames dropped because the receive queue was full.
    pub rx_dropped: u64,
    /// Received data the transport could not turn into a frame (counted, dropped).
    pub malformed: u64,
    /// Error frames the CAN controller reported (SocketCAN): bus errors, error-passive,
    /// bus-off, controller restarts.
    pub error_frames: u64,
    /// The most recent problem, in words (kept after recovery, for the log and status).
    pub last_error: Option<String>,
}

/// A CAN link. All methods are non-blocking.
pub trait CanTransport: Send {
    /// Queue a frame for the bus. An error means it was not sent (the caller counts it).
    fn send(&mut self, f: &CanFrame) -> Result<(), DriveError>;
    /// The next received frame, `Ok(None)` when nothing is waiting.
    fn recv(&mut self) -> Result<Option<CanFrame>, DriveError>;
    /// Whether frames can currently flow.
    fn is_connected(&self) -> bool;
    /// A name for logs and status, e.g. `socketcan:can0`.
    fn name(&self) -> String;
    /// Link health; transports without reconnects report just the connected flag.
    fn link_status(&self) -> LinkStatus {
        LinkStatus {
            connected: self.is_connected(),
            ..LinkStatus::default()
        }
    }
}

/// A transport with the name of the bus it reaches (`legs[k].bus`).
pub type NamedTransport = (String, Box<dyn CanTransport>);

// ───────────────────────────── sim ─────────────────────────────

/// The simulator's in-process bus. A bus taken down
/// ([`LoopbackBus::set_down`](crate::drive::loopback::LoopbackBus::set_down)) looks like a
/// SocketCAN controller gone bus-off: sends fail, nothing arrives, the link reports down.
pub struct SimTransport {
    port: LoopbackPort,
    name: String,
    /// Bus down → up transitions seen, and whether it was down at the last look.
    outages: std::cell::Cell<(u64, bool)>,
}

/// What a simulated bus that is down reports as its reason.
pub const SIM_BUS_DOWN: &str = "simulated bus down (fault injection)";

impl SimTransport {
    /// The default simulated bus, named `sim`.
    pub fn new(port: LoopbackPort) -> SimTransport {
        SimTransport::named(port, "sim")
    }

    /// A simulated bus with its own name (`sim:can1`) when there are several.
    pub fn named(port: LoopbackPort, name: &str) -> SimTransport {
        SimTransport {
            port,
            name: name.to_string(),
            outages: std::cell::Cell::new((0, false)),
        }
    }

    fn down(&self) -> bool {
        let down = self.port.bus_down();
        let (n, was) = self.outages.get();
        if down && !was {
            self.outages.set((n + 1, true));
        } else if !down && was {
            self.outages.set((n, false));
        }
        down
    }
}

impl CanTransport for SimTransport {
    fn send(&mut self, f: &CanFrame) -> Result<(), DriveError> {
        if self.down() {
            return Err(DriveError::Disconnected {
                name: self.name.clone(),
            });
        }
        self.port.send(*f);
        Ok(())
    }

    fn recv(&mut self) -> Result<Option<CanFrame>, DriveError> {
        if self.down() {
            // A bus that is down delivers nothing, not even what was queued before.
            while self.port.try_recv().is_some() {}
            return Ok(None);
        }
        Ok(self.port.try_recv())
    }

    fn is_connected(&self) -> bool {
        !self.down()
    }

    fn name(&self) -> String {
        self.name.clone()
    }

    fn link_status(&self) -> LinkStatus {
        let down = self.down();
        let (outages, _) = self.outages.get();
        LinkStatus {
            connected: !down,
            outages,
            reconnects: if down {
                outages.saturating_sub(1)
            } else {
                outages
            },
            rx_dropped: self.port.overflow_drops(),
            last_error: (outages > 0).then(|| SIM_BUS_DOWN.to_string()),
            ..LinkStatus::default()
        }
    }
}

// ───────────────────────────── socketcan ─────────────────────────────

pub use socketcan_transport::{
    BusState, SocketCanTransport, error_frame_report, from_socketcan, to_socketcan,
};

mod socketcan_transport {
    use super::*;
    use socketcan::{CanErrorFrame, CanSocket, EmbeddedFrame, ErrorCause, Socket, SocketOptions};
    use std::io::ErrorKind;

    /// What an error frame says about the bus, beyond its text.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum BusState {
        /// The controller left the bus (too many errors): nothing goes out or comes in until
        /// it restarts (`ip link set can0 type can restart-ms …`).
        Off,
        /// The controller was restarted and is on the bus again.
        Restarted,
        /// An error that does not change whether frames can flow (a bus error, error
        /// counters, arbitration lost, a missing ACK …).
        Unchanged,
    }

    /// The words and the bus state of a SocketCAN error frame (decoded by the socketcan crate).
    pub fn error_frame_report(f: CanErrorFrame) -> (String, BusState) {
        let err = f.into_error();
        let state = if err.causes().any(|c| *c == ErrorCause::BusOff) {
            BusState::Off
        } else if err.causes().any(|c| *c == ErrorCause::Restarted) {
            BusState::Restarted
        } else {
            BusState::Unchanged
        };
        (format!("CAN error frame: {err}"), state)
    }

    /// Our frame → the socketcan crate's standard-id data frame (`None` cannot happen for a
    /// valid `CanFrame`: 11-bit id, ≤ 8 bytes).
    pub fn to_socketcan(f: &CanFrame) -> Option<socketcan::CanFrame> {
        let id = socketcan::StandardId::new(f.raw_id())?;
        socketcan::CanFrame::new(id, f.payload())
    }

    /// The socketcan crate's frame → ours. Remote, error and extended-id frames are not
    /// CANSimple traffic: `None` (the caller counts and drops them).
    pub fn from_socketcan(f: &socketcan::CanFrame) -> Option<CanFrame> {
        match f {
            socketcan::CanFrame::Data(d) => match d.id() {
                socketcan::Id::Standard(s) => CanFrame::from_raw(s.as_raw(), d.data()),
                socketcan::Id::Extended(_) => None,
            },
            socketcan::CanFrame::Remote(_) | socketcan::CanFrame::Error(_) => None,
        }
    }

    /// A Linux SocketCAN raw socket in non-blocking mode. The bitrate is set by the OS
    /// (`ip link set can0 type can bitrate 1000000`), not here.
    pub struct SocketCanTransport {
        iface: String,
        socket: CanSocket,
        malformed: u64,
        error_frames: u64,
        bus_off: bool,
        last_error: Option<String>,
    }

    impl SocketCanTransport {
        pub fn open(iface: &str) -> Result<SocketCanTransport, DriveError> {
            let err = |e: std::io::Error| DriveError::SocketCan {
                iface: iface.to_string(),
                reason: e.to_string(),
            };
            let socket = CanSocket::open(iface).map_err(err)?;
            socket.set_nonblocking(true).map_err(err)?;
            // Error frames are not delivered unless asked for: without them a bus-off looks
            // like six drives going silent at once.
            if let Err(e) = socket.set_error_filter_accept_all() {
                tracing::warn!(
                    "SocketCAN {iface}: no error frames ({e}); bus-off will show only as silent drives"
                );
            }
            Ok(SocketCanTransport {
                iface: iface.to_string(),
                socket,
                malformed: 0,
                error_frames: 0,
                bus_off: false,
                last_error: None,
            })
        }
    }

    impl CanTransport for SocketCanTransport {
        fn send(&mut self, f: &CanFrame) -> Result<(), DriveError> {
            let Some(frame) = to_socketcan(f) else {
                return Err(DriveError::Send {
                    name: self.name(),
                    reason: format!("cannot convert {f:?}"),
                });
            };
            self.socket.write_frame(&frame).map_err(|e| {
                self.last_error = Some(e.to_string());
                DriveError::Send {
                    name: self.name(),
                    reason: e.to_string(),
                }
            })
        }

        fn recv(&mut self) -> Result<Option<CanFrame>, DriveError> {
            // Skip (and count) frames that are not CANSimple data frames.
            for _ in 0..1024 {
                match self.socket.read_frame() {
                    Ok(socketcan::CanFrame::Error(e)) => {
                        self.error_frames += 1;
                        let (text, state) = error_frame_report(e);
                        match state {
                            BusState::Off => self.bus_off = true,
                            BusState::Restarted => self.bus_off = false,
                            BusState::Unchanged => {}
                        }
                        tracing::warn!("SocketCAN {}: {text}", self.iface);
                        self.last_error = Some(text);
                    }
                    Ok(f) => match from_socketcan(&f) {
                        Some(ours) => {
                            // Frames arrive again: the controller is back on the bus.
                            self.bus_off = false;
                            return Ok(Some(ours));
                        }
                        None => self.malformed += 1,
                    },
                    Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(None),
                    Err(e) if e.kind() == ErrorKind::Interrupted => {}
                    Err(e) => {
                        self.last_error = Some(e.to_string());
                        return Err(DriveError::Recv {
                            name: self.name(),
                            reason: e.to_string(),
                        });
                    }
                }
            }
            Ok(None)
        }

        fn is_connected(&self) -> bool {
            !self.bus_off
        }

        fn name(&self) -> String {
            format!("socketcan:{}", self.iface)
        }

        fn link_status(&self) -> LinkStatus {
            LinkStatus {
                connected: !self.bus_off,
                malformed: self.malformed,
                error_frames: self.error_frames,
                last_error: self.last_error.clone(),
                ..LinkStatus::default()
            }
        }
    }

    #[cfg(test)]
    mod tests {
        use super::*;
        use socketcan::{CanDataFrame, CanRemoteFrame, ExtendedId, Frame as _, StandardId};

        #[test]
        fn data_frames_convert_both_ways() {
            for (id, data) in [
                (0u16, &[][..]),
                (0x7FF, &[1, 2, 3, 4, 5, 6, 7, 8][..]),
                (0x2C, &[0xDE, 0xAD][..]),
            ] {
                let ours = CanFrame::from_raw(id, data).unwrap();
                let theirs = to_socketcan(&ours).unwrap();
                assert!(matches!(theirs, socketcan::CanFrame::Data(_)));
                assert_eq!(theirs.raw_id(), id as u32);
                assert_eq!(theirs.data(), data);
                assert!(!theirs.is_extended());
                assert_eq!(from_socketcan(&theirs), Some(ours));
            }
        }

        #[test]
        fn non_cansimple_frames_are_refused() {
            let ext = CanDataFrame::new(ExtendedId::new(0x123).unwrap(), &[1]).unwrap();
            assert_eq!(from_socketcan(&socketcan::CanFrame::Data(ext)), None);
            let rtr = CanRemoteFrame::new_remote(StandardId::new(0x21).unwrap(), 8).unwrap();
            assert_eq!(from_socketcan(&socketcan::CanFrame::Remote(rtr)), None);
        }

        #[test]
        fn error_frames_are_described_and_bus_off_and_restart_recognised() {
            use socketcan::errors::{CAN_ERR_BUSERROR, CAN_ERR_BUSOFF, CAN_ERR_RESTARTED};
            let frame = |bits: u32| CanErrorFrame::new_error(bits, &[]).unwrap();
            let (text, state) = error_frame_report(frame(CAN_ERR_BUSOFF));
            assert_eq!(state, BusState::Off);
            assert!(text.contains("bus off"), "{text}");
            assert_eq!(
                error_frame_report(frame(CAN_ERR_RESTARTED)).1,
                BusState::Restarted
            );
            let (text, state) = error_frame_report(frame(CAN_ERR_BUSERROR));
            assert_eq!(state, BusState::Unchanged);
            assert!(text.starts_with("CAN error frame: "), "{text}");
            // An error frame is never taken for CANSimple traffic.
            let e = socketcan::CanFrame::Error(frame(CAN_ERR_BUSOFF));
            assert_eq!(from_socketcan(&e), None);
        }

        #[test]
        fn opening_a_missing_interface_is_an_error_not_a_panic() {
            match SocketCanTransport::open("nocan7") {
                Err(DriveError::SocketCan { iface, .. }) => assert_eq!(iface, "nocan7"),
                Err(e) => panic!("unexpected error {e}"),
                Ok(_) => panic!("nocan7 exists?"),
            }
        }
    }
}
