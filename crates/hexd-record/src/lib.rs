//! hexd's MCAP recordings (`ARCHITECTURE.md` §1): topics and JSON schemas, the bounded tap the
//! loop hands records to, the writer thread. Uses hexd-core only (config).

pub mod record;
