//! Opening the transport a config names (`can.interface`, `legs[k].bus`): the one place that
//! knows every transport, so that none of them needs to know the others.

use super::error::DriveError;
use super::socketcand::{SocketcandConfig, SocketcandTransport};
use super::transport::{CanTransport, NamedTransport, SimTransport, SocketCanTransport};
use crate::drive::loopback::{LoopbackBus, LoopbackBuses};
use hexd_core::config::{CanConfig, CanInterface, Config};
use std::time::Duration;

/// How long [`open`] waits for a socketcand server's handshake before giving up.
pub const SOCKETCAND_OPEN_TIMEOUT: Duration = Duration::from_secs(3);

/// Open the transport `iface` names. `sim` needs the simulator's bus.
///
/// A socketcand server must answer the first handshake within [`SOCKETCAND_OPEN_TIMEOUT`]
/// (a clear start-up error beats a robot that silently never arms); after that, outages are
/// survived by reconnecting.
pub fn open(
    iface: &CanInterface,
    cfg: &CanConfig,
    sim_bus: Option<&LoopbackBus>,
) -> Result<Box<dyn CanTransport>, DriveError> {
    match iface {
        CanInterface::Sim => {
            let bus = sim_bus.ok_or(DriveError::NoSimBus)?;
            Ok(Box::new(SimTransport::new(bus.attach())))
        }
        CanInterface::SocketCan(name) => Ok(Box::new(SocketCanTransport::open(name)?)),
        CanInterface::Socketcand {
            host,
            port,
            channel,
        } => {
            let t = SocketcandTransport::start(SocketcandConfig::new(host, *port, channel, cfg))?;
            t.wait_connected(SOCKETCAND_OPEN_TIMEOUT)?;
            Ok(Box::new(t))
        }
    }
}

/// Open one transport per bus of `cfg` ([`Config::buses`]), each with its bus name, for
/// [`super::motor_bus::MotorBus::on_buses`]. `sim` buses come from `sim_buses` by name (named
/// `sim` when there is one bus, `sim:NAME` when there are several); the others are opened as
/// [`open`] does, the first failure being the error.
pub fn open_buses(
    cfg: &Config,
    sim_buses: Option<&LoopbackBuses>,
) -> Result<Vec<NamedTransport>, DriveError> {
    let specs = cfg.buses();
    let several = specs.len() > 1;
    let mut out = Vec::with_capacity(specs.len());
    for spec in specs {
        let t: Box<dyn CanTransport> = match &spec.interface {
            CanInterface::Sim => {
                let bus = sim_buses
                    .and_then(|b| b.get(&spec.name))
                    .ok_or(DriveError::NoSimBus)?;
                let name = if several {
                    format!("sim:{}", spec.name)
                } else {
                    "sim".to_string()
                };
                Box::new(SimTransport::named(bus.attach(), &name))
            }
            other => open(other, &cfg.can, None)?,
        };
        out.push((spec.name, t));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive::frame::CanFrame;

    #[test]
    fn sim_transport_moves_frames_between_ports() {
        let bus = LoopbackBus::new();
        let mut a = open(&CanInterface::Sim, &CanConfig::default(), Some(&bus)).unwrap();
        let other = bus.attach();
        let f = CanFrame::from_raw(0x21, &[1, 2]).unwrap();
        a.send(&f).unwrap();
        assert_eq!(other.try_recv(), Some(f));
        assert_eq!(a.recv().unwrap(), None, "a port does not hear itself");
        other.send(f);
        assert_eq!(a.recv().unwrap(), Some(f));
        assert!(a.is_connected());
        assert_eq!(a.name(), "sim");
    }

    #[test]
    fn sim_without_a_bus_is_a_clear_error() {
        assert!(matches!(
            open(&CanInterface::Sim, &CanConfig::default(), None),
            Err(DriveError::NoSimBus)
        ));
    }
}
