//! Incoming MAVLink 2 signature checks (pure; hexd's clock is passed in).
//!
//! `mavlink`'s `SigningData` verifies and signs with one shared state whose timestamp is the
//! largest it ever accepted: one correctly signed frame dated a year ahead moved it a year
//! ahead, after which every new stream with a correct clock was "more than a minute older than
//! the last one" and refused, and hexd's own outgoing timestamps ran a year ahead. Here the
//! check has its own state and only hexd's clock is the reference:
//! - a frame dated more than [`FUTURE_TOLERANCE_S`] after hexd's clock is refused (any stream,
//!   new or known), so no stream can take a timestamp that locks out its own correct frames;
//! - a new stream (link id, system, component) must be dated within [`NEW_STREAM_PAST_S`]
//!   before hexd's clock (the MAVLink signing guide's one minute);
//! - a known stream's timestamps must grow (replay protection);
//! - what the checker learns never reaches the signer: outgoing frames are stamped from hexd's
//!   clock only (the endpoint signs with a `SigningData` that never verifies).
//!
//! hexd's clock must therefore be within [`FUTURE_TOLERANCE_S`] of the ground station's
//! (NTP or an RTC); `docs/mavlink-operators.md` says so.

use ::mavlink::MAVLinkV2MessageRaw;
use std::collections::HashMap;

/// Signing timestamps count 10 µs since 2015-01-01 00:00 UTC.
pub const TICKS_PER_S: u64 = 100_000;
/// How far ahead of hexd's clock a signed frame may be dated, s.
pub const FUTURE_TOLERANCE_S: u64 = 60;
/// How far behind hexd's clock a new stream's first frame may be dated, s.
pub const NEW_STREAM_PAST_S: u64 = 60;
/// Streams remembered at once; beyond, the one with the oldest timestamp is forgotten.
pub const MAX_STREAMS: usize = 256;

/// Why a frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reject {
    Unsigned,
    BadSignature,
    /// Not newer than the stream's last frame.
    Replay,
    /// A new stream dated more than [`NEW_STREAM_PAST_S`] before hexd's clock.
    TooOld,
    /// Dated more than [`FUTURE_TOLERANCE_S`] after hexd's clock.
    FromTheFuture,
}

pub struct Verifier {
    key: [u8; 32],
    streams: HashMap<(u8, u32, u8), u64>,
}

impl std::fmt::Debug for Verifier {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Verifier")
            .field("streams", &self.streams.len())
            .finish_non_exhaustive()
    }
}

impl Verifier {
    pub fn new(key: [u8; 32]) -> Verifier {
        Verifier {
            key,
            streams: HashMap::new(),
        }
    }

    /// Check `m` against the key and `now` (hexd's clock in signing ticks, [`timestamp_now`]).
    pub fn verify(&mut self, m: &MAVLinkV2MessageRaw, now: u64) -> Result<(), Reject> {
        if m.incompatibility_flags() & 1 == 0 {
            return Err(Reject::Unsigned);
        }
        let mut sig = [0u8; 6];
        m.calculate_signature(&self.key, &mut sig);
        if sig != m.signature_value() {
            return Err(Reject::BadSignature);
        }
        let ts = m.signature_timestamp();
        if ts > now.saturating_add(FUTURE_TOLERANCE_S * TICKS_PER_S) {
            return Err(Reject::FromTheFuture);
        }
        let key = (m.signature_link_id(), m.system_id(), m.component_id());
        match self.streams.get(&key) {
            Some(&last) if ts <= last => return Err(Reject::Replay),
            Some(_) => {}
            None => {
                if ts.saturating_add(NEW_STREAM_PAST_S * TICKS_PER_S) < now {
                    return Err(Reject::TooOld);
                }
                if self.streams.len() >= MAX_STREAMS
                    && let Some(oldest) = self
                        .streams
                        .iter()
                        .min_by_key(|(_, t)| **t)
                        .map(|(k, _)| *k)
                {
                    self.streams.remove(&oldest);
                }
            }
        }
        self.streams.insert(key, ts);
        Ok(())
    }
}

/// hexd's clock in signing ticks (10 µs since 2015-01-01 UTC; 0 before that).
pub fn timestamp_now() -> u64 {
    let us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros())
        .unwrap_or(0);
    u64::try_from(us.saturating_sub(1_420_070_400u128 * 1_000_000) / 10).unwrap_or(u64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ::mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, MavMessage};
    use ::mavlink::{MAVLinkMessageRaw, MavHeader, MavlinkReader, MavlinkVersion};
    use ::mavlink::{SigningConfig, SigningData};

    const KEY: [u8; 32] = [7; 32];

    /// A frame from `sys` signed with `key`, dated `ts` (the signer's clock forced there).
    fn frame(key: [u8; 32], sys: u8, ts: u64) -> MAVLinkV2MessageRaw {
        frame_from(key, sys, 190, ts)
    }

    fn frame_from(key: [u8; 32], sys: u8, comp: u8, ts: u64) -> MAVLinkV2MessageRaw {
        let signer = SigningData::from_config(SigningConfig::new(key, 0, true, false));
        let mut bytes = Vec::new();
        ::mavlink::write_versioned_msg_signed(
            &mut bytes,
            MavlinkVersion::V2,
            MavHeader {
                system_id: sys.into(),
                component_id: comp,
                sequence: 0,
            },
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::DEFAULT),
            Some(&signer),
        )
        .unwrap();
        // Re-date and re-sign (the signature covers the timestamp).
        let mut r = MavlinkReader::new(&bytes[..]);
        let MAVLinkMessageRaw::V2(mut m) = r.read_any_raw_message::<MavMessage>().unwrap() else {
            panic!("v2");
        };
        m.signature_timestamp_bytes_mut()
            .copy_from_slice(&ts.to_le_bytes()[..6]);
        let mut sig = [0u8; 6];
        m.calculate_signature(&key, &mut sig);
        m.signature_value_mut().copy_from_slice(&sig);
        m
    }

    /// Robustness finding: one correctly signed frame dated a year ahead was accepted and then
    /// every new stream with a correct clock was refused. Here it is refused, and a correct new
    /// stream right after it is accepted.
    #[test]
    fn a_future_dated_frame_is_refused_and_locks_nobody_out() {
        let now = 10_000_000 * TICKS_PER_S;
        let year = 365 * 24 * 3600 * TICKS_PER_S;
        let mut v = Verifier::new(KEY);
        assert_eq!(
            v.verify(&frame(KEY, 255, now + year), now),
            Err(Reject::FromTheFuture)
        );
        assert_eq!(v.verify(&frame(KEY, 254, now), now), Ok(()));
        assert_eq!(v.verify(&frame(KEY, 255, now + 1), now), Ok(()));
        // Within the tolerance is fine (clocks differ a little); beyond it is not.
        let tol = FUTURE_TOLERANCE_S * TICKS_PER_S;
        assert_eq!(v.verify(&frame(KEY, 253, now + tol), now), Ok(()));
        assert_eq!(
            v.verify(&frame(KEY, 252, now + tol + 1), now),
            Err(Reject::FromTheFuture)
        );
        // Replays, stale new streams, wrong keys and unsigned frames.
        assert_eq!(
            v.verify(&frame(KEY, 255, now + 1), now),
            Err(Reject::Replay)
        );
        let old = now - NEW_STREAM_PAST_S * TICKS_PER_S - 1;
        assert_eq!(v.verify(&frame(KEY, 9, old), now), Err(Reject::TooOld));
        assert_eq!(
            v.verify(&frame([8; 32], 10, now), now),
            Err(Reject::BadSignature)
        );
    }

    #[test]
    fn the_stream_table_is_bounded() {
        let now = 10_000_000 * TICKS_PER_S;
        let mut v = Verifier::new(KEY);
        for sys in 1..=255u8 {
            for comp in 1..=3u8 {
                let ts = now + u64::from(sys) * 3 + u64::from(comp);
                assert_eq!(v.verify(&frame_from(KEY, sys, comp, ts), now), Ok(()));
                assert!(v.streams.len() <= MAX_STREAMS);
            }
        }
        assert_eq!(v.streams.len(), MAX_STREAMS);
        assert!(timestamp_now() > 0);
    }
}
