//! Ground-station table (pure; time is passed in).
//!
//! A station is any peer that sent us a valid frame from another system id. It receives
//! telemetry while it was heard within `mavlink.station_expiry_s`. Only some stations are the
//! ground station ([`GcsIdentity`]): a MAV_TYPE_GCS HEARTBEAT from `mavlink.gcs_system_id` (or
//! one of `mavlink.extra_gcs_system_ids`), or from any system id when the link is signed. Only
//! their heartbeats are reported to the control loop ([`Stations::link_changed`]) as the
//! ground station's, so another node's heartbeats (a companion computer, a rover, a spoofer)
//! never hold the failsafe off; the failsafe itself is timed there, in loop time, by the
//! supervisor. The table is bounded, and a flood of newcomers never evicts a ground station
//! that is still heartbeating.

use hexd_control::control::api::GcsLinkState;
use std::net::SocketAddr;
use std::time::{Duration, Instant};

/// Most stations kept at once (telemetry is sent to each).
pub const MAX_STATIONS: usize = 16;

/// A ground station that heartbeated within this long keeps its place in a full table whatever
/// newcomers send (ground stations beat at 1 Hz; this allows two lost beats).
pub const GCS_HOLD: Duration = Duration::from_millis(2_500);

/// Who the ground station is (from the config).
#[derive(Debug, Clone, PartialEq)]
pub struct GcsIdentity {
    /// `mavlink.gcs_system_id` and `mavlink.extra_gcs_system_ids`.
    pub system_ids: Vec<u8>,
    /// The link is signed: a frame that verified comes from a holder of the key, so a
    /// MAV_TYPE_GCS heartbeat from any system id is a ground station's.
    pub signed: bool,
}

impl GcsIdentity {
    pub fn from_config(cfg: &hexd_core::config::MavlinkConfig) -> GcsIdentity {
        let mut system_ids = vec![cfg.gcs_system_id];
        for id in &cfg.extra_gcs_system_ids {
            if !system_ids.contains(id) {
                system_ids.push(*id);
            }
        }
        GcsIdentity {
            system_ids,
            signed: cfg.signing_key.is_some(),
        }
    }

    /// A configured ground-station system id (its commands have the priority path).
    pub fn is_gcs_id(&self, system_id: u8) -> bool {
        self.system_ids.contains(&system_id)
    }

    /// Whether a HEARTBEAT of MAV_TYPE `mav_type` from `system_id` is a ground station's.
    pub fn counts(&self, system_id: u8, is_gcs_type: bool) -> bool {
        is_gcs_type && (self.signed || self.is_gcs_id(system_id))
    }
}

/// What a frame tells the table about its sender.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Heard {
    /// Any frame but a HEARTBEAT.
    Frame,
    /// A HEARTBEAT that is not a ground station's (another MAV_TYPE or system id).
    NodeHeartbeat,
    /// A ground station's HEARTBEAT ([`GcsIdentity::counts`]).
    GcsHeartbeat,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Station {
    pub addr: SocketAddr,
    pub system_id: u8,
    pub component_id: u8,
    pub last_seen: Instant,
    /// The last HEARTBEAT of any kind.
    pub last_heartbeat: Option<Instant>,
    /// The last ground-station HEARTBEAT (`None`: never one; the station is another node).
    pub last_gcs_heartbeat: Option<Instant>,
}

impl Station {
    /// A ground station (it sent a ground-station HEARTBEAT).
    pub fn is_gcs(&self) -> bool {
        self.last_gcs_heartbeat.is_some()
    }

    /// A ground station still heartbeating: never evicted by newcomers.
    fn held(&self, now: Instant) -> bool {
        self.last_gcs_heartbeat
            .is_some_and(|t| now.saturating_duration_since(t) <= GCS_HOLD)
    }
}

#[derive(Debug)]
pub struct Stations {
    stations: Vec<Station>,
    expiry: Duration,
    /// The newest ground-station heartbeat.
    last_heartbeat: Option<Instant>,
    /// Last (connected, stations, last heartbeat) reported to the loop.
    reported: Option<(bool, u32, Option<Instant>)>,
    /// Newcomers not listed because the table was full of ground stations still heartbeating.
    pub refused: u64,
}

impl Stations {
    pub fn new(expiry: Duration) -> Stations {
        Stations {
            stations: Vec::new(),
            expiry,
            last_heartbeat: None,
            reported: None,
            refused: 0,
        }
    }

    /// Record a valid frame from a station. Returns false if the station is not in the table
    /// (it was full of ground stations still heartbeating and this is a newcomer).
    pub fn seen(
        &mut self,
        addr: SocketAddr,
        system_id: u8,
        component_id: u8,
        heard: Heard,
        now: Instant,
    ) -> bool {
        let hb = (heard != Heard::Frame).then_some(now);
        let gcs_hb = (heard == Heard::GcsHeartbeat).then_some(now);
        match self.stations.iter_mut().find(|s| s.addr == addr) {
            Some(s) => {
                if s.system_id != system_id {
                    // Another system on this address now: its ground-station status is its own.
                    s.last_gcs_heartbeat = None;
                }
                s.system_id = system_id;
                s.component_id = component_id;
                s.last_seen = now;
                if hb.is_some() {
                    s.last_heartbeat = hb;
                }
                if gcs_hb.is_some() {
                    s.last_gcs_heartbeat = gcs_hb;
                }
            }
            None => {
                if self.stations.len() >= MAX_STATIONS {
                    // Bounded. The longest-silent other node goes first; a ground station only
                    // if it stopped heartbeating (GCS_HOLD), and only for a ground station.
                    let victim = self
                        .stations
                        .iter()
                        .enumerate()
                        .filter(|(_, s)| !s.is_gcs())
                        .min_by_key(|(_, s)| s.last_seen)
                        .or_else(|| {
                            self.stations
                                .iter()
                                .enumerate()
                                .filter(|(_, s)| heard == Heard::GcsHeartbeat && !s.held(now))
                                .min_by_key(|(_, s)| s.last_seen)
                        })
                        .map(|(i, _)| i);
                    match victim {
                        Some(i) => {
                            self.stations.swap_remove(i);
                        }
                        None => {
                            self.refused += 1;
                            return false;
                        }
                    }
                }
                self.stations.push(Station {
                    addr,
                    system_id,
                    component_id,
                    last_seen: now,
                    last_heartbeat: hb,
                    last_gcs_heartbeat: gcs_hb,
                })
            }
        }
        if gcs_hb.is_some() {
            self.last_heartbeat = gcs_hb;
        }
        true
    }

    /// The station at `addr`, if listed.
    pub fn get(&self, addr: SocketAddr) -> Option<&Station> {
        self.stations.iter().find(|s| s.addr == addr)
    }

    /// Drop stations not heard within the expiry.
    pub fn expire(&mut self, now: Instant) {
        let expiry = self.expiry;
        self.stations
            .retain(|s| now.saturating_duration_since(s.last_seen) <= expiry);
    }

    /// Stations that currently receive telemetry.
    pub fn live(&self, now: Instant) -> impl Iterator<Item = &Station> {
        self.stations
            .iter()
            .filter(move |s| now.saturating_duration_since(s.last_seen) <= self.expiry)
    }

    /// Forget the last report (the loop's queue was full), so the next check reports again.
    pub fn forget_reported(&mut self) {
        self.reported = None;
    }

    /// `connected` is a ground station in the table; `stations` counts every node listed;
    /// the heartbeat age is the newest ground-station heartbeat's.
    pub fn link_state(&self, now: Instant) -> GcsLinkState {
        let stations = self.live(now).count() as u32;
        GcsLinkState {
            connected: self.live(now).any(Station::is_gcs),
            stations,
            last_heartbeat_age_s: self
                .last_heartbeat
                .map(|t| now.saturating_duration_since(t).as_secs_f64()),
            // The supervisor's to say: it times the failsafe.
            failsafe_active: false,
        }
    }

    /// The link state when it changed in a way worth telling the loop (connected, station count,
    /// failsafe, a new ground-station heartbeat: about 1 Hz). The age itself grows constantly;
    /// the loop ages the last report's value between reports, so it is not sent every tick.
    pub fn link_changed(&mut self, now: Instant) -> Option<GcsLinkState> {
        let st = self.link_state(now);
        let key = (st.connected, st.stations, self.last_heartbeat);
        (self.reported != Some(key)).then(|| {
            self.reported = Some(key);
            st
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn addr(port: u16) -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], port))
    }

    #[test]
    fn table_expires_and_every_heartbeat_is_reported() {
        let t0 = Instant::now();
        let s = |x: f64| t0 + Duration::from_secs_f64(x);
        let mut st = Stations::new(Duration::from_secs(10));
        let first = st.link_changed(s(0.0)).unwrap();
        assert!(!first.connected);
        assert_eq!(first.last_heartbeat_age_s, None);
        assert!(st.link_changed(s(0.0)).is_none());

        st.seen(addr(1), 255, 190, Heard::Frame, s(0.0));
        st.seen(addr(1), 255, 190, Heard::GcsHeartbeat, s(1.0));
        st.seen(addr(2), 254, 0, Heard::Frame, s(1.0));
        assert_eq!(st.live(s(1.0)).count(), 2);
        let l = st.link_changed(s(1.0)).unwrap();
        assert!(l.connected && l.stations == 2 && !l.failsafe_active);
        assert!(st.link_changed(s(7.0)).is_none(), "no change, no report");
        // A new heartbeat is a change (the supervisor's failsafe timer restarts from it).
        st.seen(addr(1), 255, 190, Heard::GcsHeartbeat, s(8.0));
        let l = st.link_changed(s(8.0)).unwrap();
        assert_eq!(l.last_heartbeat_age_s, Some(0.0));
        // Expiry removes silent stations from telemetry.
        st.expire(s(11.5));
        assert_eq!(st.live(s(11.5)).count(), 1);
        assert_eq!(st.link_state(s(11.5)).last_heartbeat_age_s, Some(3.5));
        st.expire(s(30.0));
        assert_eq!(st.live(s(30.0)).count(), 0);
        assert!(!st.link_changed(s(30.0)).unwrap().connected);
    }

    #[test]
    fn table_is_bounded() {
        let t0 = Instant::now();
        let mut st = Stations::new(Duration::from_secs(10));
        for p in 0..100u16 {
            st.seen(
                addr(p),
                2,
                0,
                Heard::Frame,
                t0 + Duration::from_millis(p as u64),
            );
        }
        assert_eq!(st.live(t0 + Duration::from_secs(1)).count(), MAX_STATIONS);
        assert!(
            st.live(t0 + Duration::from_secs(1))
                .any(|s| s.addr == addr(99))
        );
        assert!(
            !st.live(t0 + Duration::from_secs(1))
                .any(|s| s.addr == addr(0))
        );
    }

    /// Robustness finding: another node (sysid 2, a rover) heartbeating while the ground
    /// station is silent kept `connected` true and the heartbeat age young, so the failsafe
    /// never fired. Only the configured identity's MAV_TYPE_GCS heartbeats count.
    #[test]
    fn only_the_configured_ground_station_holds_the_failsafe_off() {
        let id = GcsIdentity {
            system_ids: vec![255, 245],
            signed: false,
        };
        assert!(id.counts(255, true) && id.counts(245, true));
        assert!(
            !id.counts(255, false),
            "a rover's heartbeat from the GCS id"
        );
        assert!(!id.counts(2, true), "a GCS heartbeat from another id");
        let signed = GcsIdentity {
            system_ids: vec![255],
            signed: true,
        };
        assert!(signed.counts(7, true) && !signed.counts(7, false));

        let t0 = Instant::now();
        let s = |x: f64| t0 + Duration::from_secs_f64(x);
        let mut st = Stations::new(Duration::from_secs(10));
        st.seen(addr(1), 255, 190, Heard::GcsHeartbeat, s(0.0));
        for k in 0..12 {
            st.seen(addr(2), 2, 1, Heard::NodeHeartbeat, s(1.0 + k as f64));
        }
        let l = st.link_state(s(12.0));
        assert_eq!(
            l.last_heartbeat_age_s,
            Some(12.0),
            "the GCS's, not the rover's"
        );
        assert_eq!(l.stations, 1, "the GCS expired; the rover is listed");
        assert!(!l.connected, "a rover is no ground station");
    }

    /// Robustness finding: heartbeats from 200 rotating source ports evicted the real ground
    /// station from the table (it got no telemetry). A ground station still heartbeating keeps
    /// its place whatever newcomers send, ground-station-typed or not.
    #[test]
    fn a_flood_of_newcomers_never_evicts_a_heartbeating_ground_station() {
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let mut st = Stations::new(Duration::from_secs(10));
        let gcs = SocketAddr::from(([127, 0, 0, 2], 14550));
        let mut ms = 0;
        for round in 0..30u64 {
            st.seen(gcs, 255, 190, Heard::GcsHeartbeat, at(round * 1000));
            for p in 0..200u16 {
                ms = round * 1000 + u64::from(p) * 5;
                let heard = if p % 2 == 0 {
                    Heard::GcsHeartbeat
                } else {
                    Heard::NodeHeartbeat
                };
                st.seen(addr(1000 + p), 255, 190, heard, at(ms));
                assert!(st.get(gcs).is_some(), "round {round} port {p}");
            }
        }
        assert_eq!(st.live(at(ms)).count(), MAX_STATIONS);
        assert!(st.refused > 0);
        // Once it stops heartbeating for longer than GCS_HOLD, a ground station may be replaced
        // by another ground station.
        let late = ms + 3_000;
        st.seen(addr(9), 255, 190, Heard::GcsHeartbeat, at(late));
        assert!(st.get(addr(9)).is_some());
    }
}
