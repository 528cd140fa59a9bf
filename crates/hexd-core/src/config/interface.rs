//! The CAN interfaces and buses (`can.interface`, `legs[k].bus`) and the terrains
//! (`sim.terrain`), parsed.

use super::Config;
use std::fmt;

/// The bus of the built-in simulator when `can.interface = "sim"` (and of `hexd sim-drive`'s
/// first channel): the name a socketcand client opens, `< open can0 >`.
pub const SIM_DEFAULT_BUS: &str = "can0";

/// A bus name (`legs[k].bus`) is a CAN channel name: what SocketCAN calls the interface
/// (at most 15 characters, Linux's IFNAMSIZ − 1) and socketcand's `< open NAME >` carries.
pub fn check_bus_name(name: &str) -> Result<(), String> {
    if name.is_empty() || name.len() > 15 {
        return Err(format!("{name:?} must be 1 to 15 characters"));
    }
    if !name
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.')
    {
        return Err(format!(
            "{name:?} must be a CAN channel name (letters, digits, '_', '-', '.'), e.g. \"can1\""
        ));
    }
    Ok(())
}

/// One CAN bus the robot uses: a name, the interface it is reached on and the legs on it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BusSpec {
    /// The bus (channel) name, e.g. `can1`.
    pub name: String,
    /// `can.interface` with its channel replaced by `name`.
    pub interface: CanInterface,
    /// Indices of the legs on this bus, ascending.
    pub legs: Vec<usize>,
}

impl Config {
    /// The name of the bus `can.interface` names: its channel (`sim` → [`SIM_DEFAULT_BUS`]).
    pub fn default_bus_name(&self) -> String {
        CanInterface::parse(&self.can.interface)
            .map(|i| i.channel().to_string())
            .unwrap_or_else(|_| SIM_DEFAULT_BUS.to_string())
    }

    /// The bus name of leg `k` (`legs[k].bus`, else [`Config::default_bus_name`]).
    pub fn leg_bus_name(&self, k: usize) -> String {
        self.legs
            .get(k)
            .and_then(|l| l.bus.clone())
            .unwrap_or_else(|| self.default_bus_name())
    }

    /// Every bus some leg is on, in the order of their first leg. All buses share the kind
    /// and host of `can.interface` (`socketcan:can0` + `can1` → `socketcan:can1`,
    /// `socketcand://H:P/can0` + `can1` → `socketcand://H:P/can1`, `sim` → one simulated bus
    /// per name); every bus gets the same `can.bitrate` and its own budget.
    pub fn buses(&self) -> Vec<BusSpec> {
        let base = CanInterface::parse(&self.can.interface).unwrap_or(CanInterface::Sim);
        let mut out: Vec<BusSpec> = Vec::new();
        for k in 0..self.legs.len() {
            let name = self.leg_bus_name(k);
            match out.iter_mut().find(|b| b.name == name) {
                Some(b) => b.legs.push(k),
                None => out.push(BusSpec {
                    interface: base.with_channel(&name),
                    name,
                    legs: vec![k],
                }),
            }
        }
        out
    }
}

/// `can.interface`, parsed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CanInterface {
    /// The built-in simulator's in-process bus.
    Sim,
    /// A Linux SocketCAN interface, e.g. `can0`.
    SocketCan(String),
    /// A socketcand server: host, port and channel.
    Socketcand {
        host: String,
        port: u16,
        channel: String,
    },
}

impl CanInterface {
    /// Parse `sim`, `socketcan:IFACE` or `socketcand://HOST:PORT/CHANNEL`.
    pub fn parse(s: &str) -> Result<CanInterface, String> {
        if s == "sim" {
            return Ok(CanInterface::Sim);
        }
        if let Some(iface) = s.strip_prefix("socketcan:") {
            if iface.is_empty() || iface.len() > 15 || iface.contains('/') {
                return Err(format!("bad SocketCAN interface name {iface:?}"));
            }
            return Ok(CanInterface::SocketCan(iface.into()));
        }
        if let Some(rest) = s.strip_prefix("socketcand://") {
            let (hostport, channel) = rest
                .split_once('/')
                .ok_or("socketcand:// needs HOST:PORT/CHANNEL")?;
            let (host, port) = hostport
                .rsplit_once(':')
                .ok_or("socketcand:// needs HOST:PORT/CHANNEL")?;
            let port: u16 = port
                .parse()
                .map_err(|_| format!("bad socketcand port {port:?}"))?;
            if host.is_empty() || channel.is_empty() {
                return Err("socketcand:// needs HOST:PORT/CHANNEL".into());
            }
            return Ok(CanInterface::Socketcand {
                host: host.into(),
                port,
                channel: channel.into(),
            });
        }
        Err(format!(
            "{s:?} is not \"sim\", \"socketcan:IFACE\" or \"socketcand://HOST:PORT/CHANNEL\""
        ))
    }

    /// The channel (bus name) this interface reaches; `sim` → [`SIM_DEFAULT_BUS`].
    pub fn channel(&self) -> &str {
        match self {
            CanInterface::Sim => SIM_DEFAULT_BUS,
            CanInterface::SocketCan(iface) => iface,
            CanInterface::Socketcand { channel, .. } => channel,
        }
    }

    /// The same kind of interface (and host) on another channel. `sim` stays `sim`: the
    /// simulator keeps one in-process bus per name itself.
    pub fn with_channel(&self, channel: &str) -> CanInterface {
        match self {
            CanInterface::Sim => CanInterface::Sim,
            CanInterface::SocketCan(_) => CanInterface::SocketCan(channel.to_string()),
            CanInterface::Socketcand { host, port, .. } => CanInterface::Socketcand {
                host: host.clone(),
                port: *port,
                channel: channel.to_string(),
            },
        }
    }
}

impl fmt::Display for CanInterface {
    /// The `can.interface` spelling (`parse` reads it back).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CanInterface::Sim => write!(f, "sim"),
            CanInterface::SocketCan(iface) => write!(f, "socketcan:{iface}"),
            CanInterface::Socketcand {
                host,
                port,
                channel,
            } => write!(f, "socketcand://{host}:{port}/{channel}"),
        }
    }
}

/// `sim.terrain`, parsed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TerrainSpec {
    Flat,
    /// A plane; pitch positive = nose up when the robot faces +x, roll positive = left side up.
    Slope {
        pitch_deg: f64,
        roll_deg: f64,
    },
    /// Random rocks a few cm high where the toes land.
    Rocks {
        seed: u64,
    },
    /// A block of this height under the left legs' path (the paper's 9.2 cm cinder block).
    Step {
        height_m: f64,
    },
    /// Table IV's block repeated along the walk, one per `hexd_sim::sim::terrain::STEPS_PERIOD_M` (the long thermal
    /// run "over the step": every 1.3 m of it meets the block once, like every Table IV trial).
    Steps {
        height_m: f64,
    },
    /// Rocks plus a slope.
    Rubble {
        seed: u64,
    },
    /// Sharp rocks (tilted boxes, partly buried balls) on flat ground, colliding with the
    /// belly, the toes and the legs' shafts.
    Boulders {
        seed: u64,
    },
}

impl TerrainSpec {
    pub fn parse(s: &str) -> Result<TerrainSpec, String> {
        let parts: Vec<&str> = s.split(':').collect();
        let num = |p: &str, what: &str| -> Result<f64, String> {
            p.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| format!("bad {what} {p:?} in terrain {s:?}"))
        };
        let seed = |p: &str| -> Result<u64, String> {
            p.parse::<u64>()
                .map_err(|_| format!("bad seed {p:?} in terrain {s:?}"))
        };
        match parts.as_slice() {
            ["flat"] => Ok(TerrainSpec::Flat),
            ["slope", p, r] => {
                let pitch_deg = num(p, "pitch")?;
                let roll_deg = num(r, "roll")?;
                if pitch_deg.abs() > 35.0 || roll_deg.abs() > 35.0 {
                    return Err(format!("slope {s:?}: pitch and roll must be within ±35°"));
                }
                Ok(TerrainSpec::Slope {
                    pitch_deg,
                    roll_deg,
                })
            }
            ["rocks", n] => Ok(TerrainSpec::Rocks { seed: seed(n)? }),
            ["rubble", n] => Ok(TerrainSpec::Rubble { seed: seed(n)? }),
            ["boulders", n] => Ok(TerrainSpec::Boulders { seed: seed(n)? }),
            ["step", h] => {
                let height_m = num(h, "height")?;
                if !(0.0..=0.15).contains(&height_m) {
                    return Err(format!("step {s:?}: height must be in [0, 0.15] m"));
                }
                Ok(TerrainSpec::Step { height_m })
            }
            ["steps", h] => {
                let height_m = num(h, "height")?;
                if !(0.0..=0.15).contains(&height_m) {
                    return Err(format!("steps {s:?}: height must be in [0, 0.15] m"));
                }
                Ok(TerrainSpec::Steps { height_m })
            }
            _ => Err(format!(
                "unknown terrain {s:?}: use flat, slope:PITCH_DEG:ROLL_DEG, rocks:SEED, step:HEIGHT_M, steps:HEIGHT_M, rubble:SEED or boulders:SEED"
            )),
        }
    }
}
