//! Errors of the drive layer (transports, axis manager, bus budget).

/// Everything that can go wrong between hexd and its motor drives.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DriveError {
    /// `can.interface` is `sim` but no simulator bus was handed to [`super::open()`].
    #[error("can.interface = \"sim\" needs the built-in simulator's bus (use `serve --sim`)")]
    NoSimBus,
    /// A SocketCAN interface could not be opened or configured.
    #[error("SocketCAN interface {iface}: {reason}")]
    SocketCan { iface: String, reason: String },
    /// The socketcand server could not be reached or the handshake failed.
    #[error("socketcand {addr}: {reason}")]
    Socketcand { addr: String, reason: String },
    /// The socketcand server answered `< error … >`.
    #[error("socketcand {addr} reported an error: {message}")]
    ServerError { addr: String, message: String },
    /// The transport is (momentarily) not connected; the frame was not sent.
    #[error("CAN transport {name} is disconnected")]
    Disconnected { name: String },
    /// The transport's send queue is full (the link is slower than the traffic).
    #[error("CAN transport {name}: send queue full")]
    QueueFull { name: String },
    /// The kernel refused a frame (bus-off, buffer full, interface down…).
    #[error("CAN transport {name}: send failed: {reason}")]
    Send { name: String, reason: String },
    /// The kernel/peer failed on receive.
    #[error("CAN transport {name}: receive failed: {reason}")]
    Recv { name: String, reason: String },
    /// The configured traffic does not fit the bus.
    #[error(
        "CAN bus {bus} ({axes} axes) load {load_pct:.1} % of {bitrate} bit/s exceeds the {limit_pct:.0} % limit \
         (control {control_rate_hz} Hz, cyclic feedback {feedback_rate_hz} Hz, slow feedback \
         {slow_rate_hz} Hz; highest control rate that fits: {max_control_rate_hz:.0} Hz)"
    )]
    BusOverload {
        bus: String,
        axes: usize,
        load_pct: f64,
        limit_pct: f64,
        bitrate: u32,
        control_rate_hz: f64,
        feedback_rate_hz: f64,
        slow_rate_hz: f64,
        max_control_rate_hz: f64,
    },
    /// The configuration cannot drive six axes (validate() should have caught it).
    #[error("drive configuration: {0}")]
    Config(String),
    /// A leg index outside 0..6.
    #[error("no leg {0} (legs are 0..6)")]
    NoSuchLeg(usize),
    /// A non-finite target (or a negative gain) was refused rather than sent to a motor.
    #[error("leg {leg}: refusing non-finite or negative {what}")]
    NonFinite { leg: usize, what: &'static str },
    /// The simulator behind `hexd sim-drive` failed.
    #[error("simulator: {0}")]
    Sim(String),
    /// Socket I/O of a server (sim-drive).
    #[error("I/O: {0}")]
    Io(String),
}
