//! `GET /metrics`: Prometheus text exposition (format 0.0.4) of the latest snapshot plus the
//! API's own request counters.
//!
//! The families are one table ([`METRICS`]: name, type, help, where the samples come from),
//! rendered by hand from the snapshot rather than through a metrics registry: every value
//! already exists in the [`Snapshot`] the loop publishes, so a registry would only be a second
//! copy to fill on every scrape. Measured against `prometheus-client` 0.24 (the official Rust
//! client; a registry of the same shape, 45 families, 6 legs, set from the snapshot and encoded
//! per scrape, on the loaded 2-core machine, 20 000 scrapes a run, six runs): 70–340 µs a scrape
//! against 41–190 µs for the same text written directly, 1.7–1.9 times as long in every run;
//! this table renders the real 8.3 KB page in
//! 89–100 µs (the hand-written function before it: 92–138 µs). The crate would also change the
//! exposition: it writes OpenMetrics (`# EOF`, counter families named without `_total`, a period
//! appended to each help), which the metric names' users and the tests do not expect.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::sync::Mutex;

use axum::extract::{MatchedPath, Request, State};
use axum::middleware::Next;
use axum::response::Response;

use super::HttpState;
use hexd_control::control::api::{BehaviorKind, CanStats, LegSnapshot, Snapshot, SystemState};

/// The Prometheus text content type.
pub const CONTENT_TYPE: &str = "text/plain; version=0.0.4; charset=utf-8";

/// HTTP request counters by (route template, method, status).
#[derive(Debug, Default)]
pub struct HttpMetrics {
    requests: Mutex<BTreeMap<(String, String, u16), u64>>,
}

impl HttpMetrics {
    pub fn record(&self, route: &str, method: &str, status: u16) {
        // A poisoned lock only means another request panicked mid-increment; the counts are
        // still usable.
        let mut map = self.requests.lock().unwrap_or_else(|e| e.into_inner());
        *map.entry((route.to_string(), method.to_string(), status))
            .or_insert(0) += 1;
    }

    /// Snapshot of the counters: ((route, method, status), count).
    pub fn requests(&self) -> Vec<((String, String, u16), u64)> {
        let map = self.requests.lock().unwrap_or_else(|e| e.into_inner());
        map.iter().map(|(k, v)| (k.clone(), *v)).collect()
    }
}

/// Middleware: count every request by its route template (`/api/v1/status`, not the raw path,
/// so label cardinality stays bounded; unmatched paths share `unmatched`).
pub async fn count_requests(State(state): State<HttpState>, req: Request, next: Next) -> Response {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map(|p| p.as_str().to_string())
        .unwrap_or_else(|| "unmatched".to_string());
    let method = req.method().as_str().to_string();
    let resp = next.run(req).await;
    state
        .metrics()
        .record(&route, &method, resp.status().as_u16());
    resp
}

/// Escape a label value (backslash, quote, newline) per the exposition format.
fn label(value: &str) -> String {
    value
        .replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

/// Prometheus float formatting (NaN / ±Inf spelled as the format wants).
fn num(v: f64) -> String {
    if v.is_nan() {
        "NaN".into()
    } else if v.is_infinite() {
        if v > 0.0 {
            "+Inf".into()
        } else {
            "-Inf".into()
        }
    } else {
        format!("{v}")
    }
}

struct Writer {
    out: String,
}

impl Writer {
    fn header(&mut self, name: &str, kind: &str, help: &str) {
        let _ = writeln!(self.out, "# HELP {name} {help}");
        let _ = writeln!(self.out, "# TYPE {name} {kind}");
    }

    fn sample(&mut self, name: &str, labels: &[(&str, &str)], value: f64) {
        self.out.push_str(name);
        if !labels.is_empty() {
            self.out.push('{');
            for (i, (k, v)) in labels.iter().enumerate() {
                if i > 0 {
                    self.out.push(',');
                }
                let _ = write!(self.out, "{k}=\"{}\"", label(v));
            }
            self.out.push('}');
        }
        let _ = writeln!(self.out, " {}", num(value));
    }
}

/// What one scrape reads.
struct Scrape<'a> {
    snap: &'a Snapshot,
    http: &'a HttpMetrics,
}

/// Where a metric family's samples come from.
enum Source {
    /// One unlabelled sample.
    Value(fn(&Snapshot) -> f64),
    /// One sample per leg, labelled `leg` (its name) and `index`.
    Leg(fn(&LegSnapshot) -> f64),
    /// One sample labelled with the CAN `interface`.
    Interface(fn(&CanStats) -> f64),
    /// Samples with labels of their own (one per state, behavior, statistic, bus or route).
    Labelled(fn(&Scrape<'_>, &mut Writer, &str)),
}

/// One metric family of `/metrics`: name, Prometheus type, help and its samples.
struct Metric {
    name: &'static str,
    kind: &'static str,
    help: &'static str,
    source: Source,
}

const fn gauge(name: &'static str, help: &'static str, source: Source) -> Metric {
    Metric {
        name,
        kind: "gauge",
        help,
        source,
    }
}

const fn counter(name: &'static str, help: &'static str, source: Source) -> Metric {
    Metric {
        name,
        kind: "counter",
        help,
        source,
    }
}

fn b(v: bool) -> f64 {
    if v { 1.0 } else { 0.0 }
}

use Source::{Interface, Labelled, Leg, Value};

/// Every family, in the order of the exposition (docs/http.md lists them).
const METRICS: &[Metric] = &[
    // Supervisor.
    gauge(
        "hexd_state",
        "Supervisor state (1 for the current one).",
        Labelled(states),
    ),
    gauge(
        "hexd_behavior",
        "Current behavior (1 for the current one).",
        Labelled(behaviors),
    ),
    gauge("hexd_armed", "1 when armed.", Value(|s| b(s.armed))),
    gauge(
        "hexd_paused",
        "1 when a walk is paused.",
        Value(|s| b(s.paused)),
    ),
    gauge(
        "hexd_faults",
        "Number of active faults.",
        Value(|s| s.faults.len() as f64),
    ),
    gauge(
        "hexd_time_seconds",
        "Control-loop time, s.",
        Value(|s| s.time_s),
    ),
    // The walks' compliant tracking.
    gauge(
        "hexd_walk_stalls",
        "Stalls detected since the walk started (a leg near its current limit, behind its clock).",
        Value(|s| f64::from(s.walking.stalls)),
    ),
    gauge(
        "hexd_walk_yielding_legs",
        "Legs yielding now (bounded demand until they rejoin their clock).",
        Value(|s| s.walking.yielding_legs.len() as f64),
    ),
    gauge(
        "hexd_walk_heat_speed_factor",
        "Speed factor the hottest winding imposes on the walk (1 = none).",
        Value(|s| s.walking.heat_speed_factor),
    ),
    gauge(
        "hexd_walk_stall_clock_factor",
        "Clock-rate factor a yielding leg imposes on the walk (1 = none).",
        Value(|s| s.walking.stall_clock_factor),
    ),
    // Loop timing.
    gauge(
        "hexd_loop_rate_hz",
        "Configured control-loop rate, Hz.",
        Value(|s| s.loop_stats.rate_hz),
    ),
    counter(
        "hexd_loop_cycles_total",
        "Control cycles run.",
        Value(|s| s.loop_stats.cycles as f64),
    ),
    counter(
        "hexd_loop_overruns_total",
        "Control cycles that missed their deadline.",
        Value(|s| s.loop_stats.overruns as f64),
    ),
    gauge(
        "hexd_loop_cycle_time_us",
        "Control-cycle compute time, microseconds (last, p50, p99 over the recent window).",
        Labelled(cycle_times),
    ),
    // Power.
    gauge(
        "hexd_copper_loss_watts",
        "Sum of Iq^2*R over the motors, W.",
        Value(|s| s.power.copper_loss_w),
    ),
    gauge(
        "hexd_copper_loss_avg_watts",
        "Copper loss averaged over the last second, W.",
        Value(|s| s.power.copper_loss_w_avg),
    ),
    gauge(
        "hexd_electrical_watts",
        "Electrical power from bus readings, W.",
        Value(|s| s.power.electrical_w),
    ),
    gauge(
        "hexd_bus_voltage_volts",
        "Mean drive bus voltage, V.",
        Value(|s| s.power.bus_voltage_v),
    ),
    gauge(
        "hexd_bus_current_amperes",
        "Total drive bus current, A.",
        Value(|s| s.power.bus_current_a),
    ),
    counter(
        "hexd_energy_joules_total",
        "Electrical energy since start, J.",
        Value(|s| s.power.energy_j),
    ),
    counter(
        "hexd_copper_energy_joules_total",
        "Copper-loss energy since start, J.",
        Value(|s| s.power.copper_energy_j),
    ),
    // Legs.
    gauge(
        "hexd_leg_winding_temp_celsius",
        "Motor winding temperature, degC.",
        Leg(|l| l.winding_temp_c),
    ),
    gauge(
        "hexd_leg_current_amperes",
        "Measured Iq, A.",
        Leg(|l| l.current_a),
    ),
    gauge(
        "hexd_leg_torque_nm",
        "Leg torque, N*m.",
        Leg(|l| l.torque_nm),
    ),
    gauge(
        "hexd_leg_angle_rad",
        "Measured leg angle, rad.",
        Leg(|l| l.angle_rad),
    ),
    gauge(
        "hexd_leg_copper_loss_watts",
        "Motor copper loss, W.",
        Leg(|l| l.copper_loss_w),
    ),
    counter(
        "hexd_leg_copper_energy_joules_total",
        "Motor copper-loss energy, J.",
        Leg(|l| l.copper_energy_j),
    ),
    gauge(
        "hexd_leg_online",
        "1 when the drive is online.",
        Leg(|l| b(l.online)),
    ),
    // CAN.
    counter(
        "hexd_can_frames_sent_total",
        "CAN frames sent.",
        Interface(|c| c.frames_sent as f64),
    ),
    counter(
        "hexd_can_frames_received_total",
        "CAN frames received.",
        Interface(|c| c.frames_received as f64),
    ),
    counter(
        "hexd_can_malformed_total",
        "Malformed CAN frames dropped.",
        Interface(|c| c.malformed as f64),
    ),
    counter(
        "hexd_can_unknown_ids_total",
        "CAN frames with unknown ids dropped.",
        Interface(|c| c.unknown_ids as f64),
    ),
    counter(
        "hexd_can_timeouts_total",
        "Drive feedback timeouts.",
        Interface(|c| c.timeouts as f64),
    ),
    counter(
        "hexd_can_send_errors_total",
        "CAN send errors.",
        Interface(|c| c.send_errors as f64),
    ),
    counter(
        "hexd_can_error_frames_total",
        "CAN controller error frames (SocketCAN).",
        Interface(|c| c.error_frames as f64),
    ),
    gauge(
        "hexd_can_bus_load_ratio",
        "Worst-case CAN bus load, fraction.",
        Interface(|c| c.bus_load),
    ),
    gauge(
        "hexd_can_connected",
        "1 when the CAN transport is connected.",
        Interface(|c| b(c.connected)),
    ),
    // Each bus (`legs[k].bus`).
    gauge(
        "hexd_can_bus_up",
        "1 when this CAN bus's transport is connected.",
        Labelled(buses_up),
    ),
    gauge(
        "hexd_can_bus_worst_case_load_ratio",
        "Worst-case load of this CAN bus's configured traffic, fraction of the bitrate.",
        Labelled(bus_loads),
    ),
    counter(
        "hexd_can_bus_frames_received_total",
        "CAN frames received on this bus.",
        Labelled(bus_frames),
    ),
    // GCS link.
    gauge(
        "hexd_gcs_connected",
        "1 when a ground station is heard.",
        Value(|s| b(s.gcs.connected)),
    ),
    gauge(
        "hexd_gcs_stations",
        "Ground stations in the table.",
        Value(|s| s.gcs.stations as f64),
    ),
    // HTTP.
    counter(
        "hexd_http_requests_total",
        "HTTP requests by route, method and status.",
        Labelled(http_requests),
    ),
];

fn states(x: &Scrape<'_>, w: &mut Writer, name: &str) {
    for (s, label) in [
        (SystemState::Starting, "starting"),
        (SystemState::Standby, "standby"),
        (SystemState::Active, "active"),
        (SystemState::Fault, "fault"),
    ] {
        w.sample(name, &[("state", label)], b(x.snap.state == s));
    }
}

fn behaviors(x: &Scrape<'_>, w: &mut Writer, name: &str) {
    for kind in BehaviorKind::ALL {
        w.sample(
            name,
            &[("behavior", kind.name())],
            b(x.snap.behavior == kind),
        );
    }
}

fn cycle_times(x: &Scrape<'_>, w: &mut Writer, name: &str) {
    let l = &x.snap.loop_stats;
    for (stat, v) in [
        ("last", l.cycle_time_us),
        ("p50", l.cycle_time_us_p50),
        ("p99", l.cycle_time_us_p99),
    ] {
        w.sample(name, &[("stat", stat)], v);
    }
}

fn buses_up(x: &Scrape<'_>, w: &mut Writer, name: &str) {
    for bus in &x.snap.can.buses {
        let labels = [
            ("bus", bus.bus.as_str()),
            ("interface", bus.interface.as_str()),
        ];
        w.sample(name, &labels, b(bus.connected));
    }
}

fn bus_loads(x: &Scrape<'_>, w: &mut Writer, name: &str) {
    for bus in &x.snap.can.buses {
        w.sample(name, &[("bus", bus.bus.as_str())], bus.bus_load);
    }
}

fn bus_frames(x: &Scrape<'_>, w: &mut Writer, name: &str) {
    for bus in &x.snap.can.buses {
        w.sample(
            name,
            &[("bus", bus.bus.as_str())],
            bus.frames_received as f64,
        );
    }
}

fn http_requests(x: &Scrape<'_>, w: &mut Writer, name: &str) {
    for ((route, method, status), count) in x.http.requests() {
        let status = status.to_string();
        w.sample(
            name,
            &[("route", &route), ("method", &method), ("status", &status)],
            count as f64,
        );
    }
}

/// Render the exposition text: every family of [`METRICS`], in its order.
pub fn render(snap: &Snapshot, http: &HttpMetrics) -> String {
    let mut w = Writer {
        out: String::with_capacity(8 * 1024),
    };
    let x = Scrape { snap, http };
    for m in METRICS {
        w.header(m.name, m.kind, m.help);
        match m.source {
            Value(f) => w.sample(m.name, &[], f(snap)),
            Leg(f) => {
                for leg in &snap.legs {
                    let index = leg.index.to_string();
                    w.sample(m.name, &[("leg", &leg.name), ("index", &index)], f(leg));
                }
            }
            Interface(f) => w.sample(
                m.name,
                &[("interface", snap.can.interface.as_str())],
                f(&snap.can),
            ),
            Labelled(f) => f(&x, &mut w, m.name),
        }
    }
    w.out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_labelled_samples() {
        let cfg = hexd_core::config::Config::default();
        let snap = Snapshot::initial(&cfg);
        let http = HttpMetrics::default();
        http.record("/api/v1/status", "GET", 200);
        http.record("/api/v1/status", "GET", 200);
        let text = render(&snap, &http);
        assert!(
            text.contains(
                "hexd_http_requests_total{route=\"/api/v1/status\",method=\"GET\",status=\"200\"} 2"
            ),
            "{text}"
        );
        let first = &cfg.legs[0].name;
        assert!(text.contains(&format!("hexd_leg_online{{leg=\"{first}\",index=\"0\"}} 0")));
        assert!(text.contains("hexd_state{state=\"starting\"} 1"));
        assert!(text.contains("hexd_walk_stalls 0\n"), "{text}");
        assert!(text.contains("hexd_walk_heat_speed_factor 1\n"), "{text}");
        // Every sample line is `name{labels} value` or `name value`.
        for line in text.lines().filter(|l| !l.starts_with('#')) {
            let value = line.rsplit(' ').next().unwrap_or("");
            assert!(
                value.parse::<f64>().is_ok() || value == "NaN",
                "bad line {line}"
            );
        }
    }

    /// The table is the exposition: one HELP and one TYPE per family, in table order, names
    /// unique, counters named `_total`, every sample line under its own family.
    #[test]
    fn every_family_once_in_table_order() {
        let cfg = hexd_core::config::Config::default();
        let http = HttpMetrics::default();
        http.record("/healthz", "GET", 200);
        let text = render(&Snapshot::initial(&cfg), &http);
        let types: Vec<&str> = text
            .lines()
            .filter_map(|l| l.strip_prefix("# TYPE "))
            .collect();
        let expect: Vec<String> = METRICS
            .iter()
            .map(|m| format!("{} {}", m.name, m.kind))
            .collect();
        assert_eq!(types, expect);
        let names: std::collections::HashSet<_> = METRICS.iter().map(|m| m.name).collect();
        assert_eq!(names.len(), METRICS.len());
        for m in METRICS {
            assert_eq!(
                m.kind == "counter",
                m.name.ends_with("_total"),
                "{}",
                m.name
            );
            assert!(m.name.starts_with("hexd_") && !m.help.is_empty());
        }
        let mut family = "";
        for line in text.lines() {
            if let Some(t) = line.strip_prefix("# TYPE ") {
                family = t.split(' ').next().unwrap_or("");
            } else if !line.starts_with('#') {
                let name = line.split(['{', ' ']).next().unwrap_or("");
                assert_eq!(name, family, "{line}");
            }
        }
    }

    #[test]
    fn escapes_labels() {
        assert_eq!(label("a\"b\\c\nd"), "a\\\"b\\\\c\\nd");
        assert_eq!(num(f64::INFINITY), "+Inf");
    }
}
