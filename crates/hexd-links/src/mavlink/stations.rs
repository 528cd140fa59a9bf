//! Ground-station table (pure; time is passed in).
//!
//! A station is any peer that sent us a valid frame from another system id. It receives
//! telemetry while it was heard within `mavlink.station_expiry_s`. Every ground-station
//! HEARTBEAT is reported to the control loop ([`Stations::link_changed`]); the GCS failsafe
//! itself is timed there, in loop time, by the supervisor.

use hexd_control::control::api::GcsLinkState;
use std::net::SocketAddr;
use std::time::{Duration, Instant};

/// Most stations kept at once (telemetry is sent to each).
pub const MAX_STATIONS: usize = 16;

#[derive(Debug, Clone, PartialEq)]
pub struct Station {
    pub addr: SocketAddr,
    pub system_id: u8,
    pub component_id: u8,
    pub last_seen: Instant,
    pub last_heartbeat: Option<Instant>,
}

#[derive(Debug)]
pub struct Stations {
    stations: Vec<Station>,
    expiry: Duration,
    last_heartbeat: Option<Instant>,
    /// Last (connected, stations, last heartbeat) reported to the loop.
    reported: Option<(bool, u32, Option<Instant>)>,
}

impl Stations {
    pub fn new(expiry: Duration) -> Stations {
        Stations {
            stations: Vec::new(),
            expiry,
            last_heartbeat: None,
            reported: None,
        }
    }

    /// Record a valid frame from a station; a HEARTBEAT is also the newest heartbeat.
    pub fn seen(
        &mut self,
        addr: SocketAddr,
        system_id: u8,
        component_id: u8,
        heartbeat: bool,
        now: Instant,
    ) {
        let hb = heartbeat.then_some(now);
        match self.stations.iter_mut().find(|s| s.addr == addr) {
            Some(s) => {
                s.system_id = system_id;
                s.component_id = component_id;
                s.last_seen = now;
                if hb.is_some() {
                    s.last_heartbeat = hb;
                }
            }
            None => {
                // Bounded: a flood from many source addresses evicts the longest-silent one.
                if self.stations.len() >= MAX_STATIONS
                    && let Some(oldest) = self
                        .stations
                        .iter()
                        .enumerate()
                        .min_by_key(|(_, s)| s.last_seen)
                        .map(|(i, _)| i)
                {
                    self.stations.swap_remove(oldest);
                }
                self.stations.push(Station {
                    addr,
                    system_id,
                    component_id,
                    last_seen: now,
                    last_heartbeat: hb,
                })
            }
        }
        if heartbeat {
            self.last_heartbeat = Some(now);
        }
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

    pub fn link_state(&self, now: Instant) -> GcsLinkState {
        let stations = self.live(now).count() as u32;
        GcsLinkState {
            connected: stations > 0,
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

        st.seen(addr(1), 255, 190, false, s(0.0));
        st.seen(addr(1), 255, 190, true, s(1.0));
        st.seen(addr(2), 254, 0, false, s(1.0));
        assert_eq!(st.live(s(1.0)).count(), 2);
        let l = st.link_changed(s(1.0)).unwrap();
        assert!(l.connected && l.stations == 2 && !l.failsafe_active);
        assert!(st.link_changed(s(7.0)).is_none(), "no change, no report");
        // A new heartbeat is a change (the supervisor's failsafe timer restarts from it).
        st.seen(addr(1), 255, 190, true, s(8.0));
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
            st.seen(addr(p), 255, 0, false, t0 + Duration::from_millis(p as u64));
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
}
