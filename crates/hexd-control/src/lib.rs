//! hexd's control loop (`ARCHITECTURE.md` §1-2): the fixed-rate cycle (read → supervise →
//! behave → limit → write → publish), its runner thread, the clock, the channels to the operator
//! links and what the loop records. Uses hexd-core (behaviors, telemetry, the supervisor and the
//! safety stage, re-exported here as `control::supervisor` and `control::safety`),
//! hexd-drive (the `Hardware` it drives) and hexd-record; never the simulator or the links.

pub mod control;
