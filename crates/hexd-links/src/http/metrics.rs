//! `GET /metrics`: Prometheus text exposition (format 0.0.4) of the latest snapshot plus the
//! API's own request counters.
//!
//! Rendered by hand from the snapshot rather than through a metrics registry: every value
//! already exists in the [`Snapshot`] the loop publishes, so a registry would only be a second
//! copy to keep in sync.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::sync::Mutex;

use axum::extract::{MatchedPath, Request, State};
use axum::middleware::Next;
use axum::response::Response;

use super::HttpState;
use hexd_control::control::api::{Snapshot, SystemState};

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

    fn single(&mut self, name: &str, kind: &str, help: &str, value: f64) {
        self.header(name, kind, help);
        self.sample(name, &[], value);
    }
}

/// Render the exposition text.
pub fn render(snap: &Snapshot, http: &HttpMetrics) -> String {
    let mut w = Writer {
        out: String::with_capacity(8 * 1024),
    };
    let b = |v: bool| if v { 1.0 } else { 0.0 };

    // Supervisor.
    w.header(
        "hexd_state",
        "gauge",
        "Supervisor state (1 for the current one).",
    );
    for (s, name) in [
        (SystemState::Starting, "starting"),
        (SystemState::Standby, "standby"),
        (SystemState::Active, "active"),
        (SystemState::Fault, "fault"),
    ] {
        w.sample("hexd_state", &[("state", name)], b(snap.state == s));
    }
    w.header(
        "hexd_behavior",
        "gauge",
        "Current behavior (1 for the current one).",
    );
    for kind in hexd_control::control::api::BehaviorKind::ALL {
        w.sample(
            "hexd_behavior",
            &[("behavior", kind.name())],
            b(snap.behavior == kind),
        );
    }
    w.single("hexd_armed", "gauge", "1 when armed.", b(snap.armed));
    w.single(
        "hexd_paused",
        "gauge",
        "1 when a walk is paused.",
        b(snap.paused),
    );
    w.single(
        "hexd_faults",
        "gauge",
        "Number of active faults.",
        snap.faults.len() as f64,
    );
    w.single(
        "hexd_time_seconds",
        "gauge",
        "Control-loop time, s.",
        snap.time_s,
    );

    // The walks' compliant tracking.
    let wk = &snap.walking;
    w.single(
        "hexd_walk_stalls",
        "gauge",
        "Stalls detected since the walk started (a leg near its current limit, behind its clock).",
        f64::from(wk.stalls),
    );
    w.single(
        "hexd_walk_yielding_legs",
        "gauge",
        "Legs yielding now (bounded demand until they rejoin their clock).",
        wk.yielding_legs.len() as f64,
    );
    w.single(
        "hexd_walk_heat_speed_factor",
        "gauge",
        "Speed factor the hottest winding imposes on the walk (1 = none).",
        wk.heat_speed_factor,
    );
    w.single(
        "hexd_walk_stall_clock_factor",
        "gauge",
        "Clock-rate factor a yielding leg imposes on the walk (1 = none).",
        wk.stall_clock_factor,
    );

    // Loop timing.
    let l = &snap.loop_stats;
    w.single(
        "hexd_loop_rate_hz",
        "gauge",
        "Configured control-loop rate, Hz.",
        l.rate_hz,
    );
    w.single(
        "hexd_loop_cycles_total",
        "counter",
        "Control cycles run.",
        l.cycles as f64,
    );
    w.single(
        "hexd_loop_overruns_total",
        "counter",
        "Control cycles that missed their deadline.",
        l.overruns as f64,
    );
    w.header(
        "hexd_loop_cycle_time_us",
        "gauge",
        "Control-cycle compute time, microseconds (last, p50, p99 over the recent window).",
    );
    w.sample(
        "hexd_loop_cycle_time_us",
        &[("stat", "last")],
        l.cycle_time_us,
    );
    w.sample(
        "hexd_loop_cycle_time_us",
        &[("stat", "p50")],
        l.cycle_time_us_p50,
    );
    w.sample(
        "hexd_loop_cycle_time_us",
        &[("stat", "p99")],
        l.cycle_time_us_p99,
    );

    // Power.
    let p = &snap.power;
    w.single(
        "hexd_copper_loss_watts",
        "gauge",
        "Sum of Iq^2*R over the motors, W.",
        p.copper_loss_w,
    );
    w.single(
        "hexd_copper_loss_avg_watts",
        "gauge",
        "Copper loss averaged over the last second, W.",
        p.copper_loss_w_avg,
    );
    w.single(
        "hexd_electrical_watts",
        "gauge",
        "Electrical power from bus readings, W.",
        p.electrical_w,
    );
    w.single(
        "hexd_bus_voltage_volts",
        "gauge",
        "Mean drive bus voltage, V.",
        p.bus_voltage_v,
    );
    w.single(
        "hexd_bus_current_amperes",
        "gauge",
        "Total drive bus current, A.",
        p.bus_current_a,
    );
    w.single(
        "hexd_energy_joules_total",
        "counter",
        "Electrical energy since start, J.",
        p.energy_j,
    );
    w.single(
        "hexd_copper_energy_joules_total",
        "counter",
        "Copper-loss energy since start, J.",
        p.copper_energy_j,
    );

    // Legs.
    type LegField = fn(&hexd_control::control::api::LegSnapshot) -> f64;
    let leg_metrics: [(&str, &str, &str, LegField); 7] = [
        (
            "hexd_leg_winding_temp_celsius",
            "gauge",
            "Motor winding temperature, degC.",
            |l| l.winding_temp_c,
        ),
        (
            "hexd_leg_current_amperes",
            "gauge",
            "Measured Iq, A.",
            |l| l.current_a,
        ),
        ("hexd_leg_torque_nm", "gauge", "Leg torque, N*m.", |l| {
            l.torque_nm
        }),
        (
            "hexd_leg_angle_rad",
            "gauge",
            "Measured leg angle, rad.",
            |l| l.angle_rad,
        ),
        (
            "hexd_leg_copper_loss_watts",
            "gauge",
            "Motor copper loss, W.",
            |l| l.copper_loss_w,
        ),
        (
            "hexd_leg_copper_energy_joules_total",
            "counter",
            "Motor copper-loss energy, J.",
            |l| l.copper_energy_j,
        ),
        (
            "hexd_leg_online",
            "gauge",
            "1 when the drive is online.",
            |l| if l.online { 1.0 } else { 0.0 },
        ),
    ];
    for (name, kind, help, f) in leg_metrics {
        w.header(name, kind, help);
        for leg in &snap.legs {
            let index = leg.index.to_string();
            w.sample(name, &[("leg", &leg.name), ("index", &index)], f(leg));
        }
    }

    // CAN.
    let c = &snap.can;
    let iface = [("interface", c.interface.as_str())];
    let can_counters: [(&str, &str, u64); 7] = [
        (
            "hexd_can_frames_sent_total",
            "CAN frames sent.",
            c.frames_sent,
        ),
        (
            "hexd_can_frames_received_total",
            "CAN frames received.",
            c.frames_received,
        ),
        (
            "hexd_can_malformed_total",
            "Malformed CAN frames dropped.",
            c.malformed,
        ),
        (
            "hexd_can_unknown_ids_total",
            "CAN frames with unknown ids dropped.",
            c.unknown_ids,
        ),
        (
            "hexd_can_timeouts_total",
            "Drive feedback timeouts.",
            c.timeouts,
        ),
        (
            "hexd_can_send_errors_total",
            "CAN send errors.",
            c.send_errors,
        ),
        (
            "hexd_can_error_frames_total",
            "CAN controller error frames (SocketCAN).",
            c.error_frames,
        ),
    ];
    for (name, help, v) in can_counters {
        w.header(name, "counter", help);
        w.sample(name, &iface, v as f64);
    }
    w.header(
        "hexd_can_bus_load_ratio",
        "gauge",
        "Worst-case CAN bus load, fraction.",
    );
    w.sample("hexd_can_bus_load_ratio", &iface, c.bus_load);
    w.header(
        "hexd_can_connected",
        "gauge",
        "1 when the CAN transport is connected.",
    );
    w.sample("hexd_can_connected", &iface, b(c.connected));
    // Each bus (`legs[k].bus`).
    w.header(
        "hexd_can_bus_up",
        "gauge",
        "1 when this CAN bus's transport is connected.",
    );
    for bus in &c.buses {
        let labels = [
            ("bus", bus.bus.as_str()),
            ("interface", bus.interface.as_str()),
        ];
        w.sample("hexd_can_bus_up", &labels, b(bus.connected));
    }
    w.header(
        "hexd_can_bus_worst_case_load_ratio",
        "gauge",
        "Worst-case load of this CAN bus's configured traffic, fraction of the bitrate.",
    );
    for bus in &c.buses {
        w.sample(
            "hexd_can_bus_worst_case_load_ratio",
            &[("bus", bus.bus.as_str())],
            bus.bus_load,
        );
    }
    w.header(
        "hexd_can_bus_frames_received_total",
        "counter",
        "CAN frames received on this bus.",
    );
    for bus in &c.buses {
        w.sample(
            "hexd_can_bus_frames_received_total",
            &[("bus", bus.bus.as_str())],
            bus.frames_received as f64,
        );
    }

    // GCS link.
    w.single(
        "hexd_gcs_connected",
        "gauge",
        "1 when a ground station is heard.",
        b(snap.gcs.connected),
    );
    w.single(
        "hexd_gcs_stations",
        "gauge",
        "Ground stations in the table.",
        snap.gcs.stations as f64,
    );

    // HTTP.
    w.header(
        "hexd_http_requests_total",
        "counter",
        "HTTP requests by route, method and status.",
    );
    for ((route, method, status), count) in http.requests() {
        let status = status.to_string();
        w.sample(
            "hexd_http_requests_total",
            &[("route", &route), ("method", &method), ("status", &status)],
            count as f64,
        );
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

    #[test]
    fn escapes_labels() {
        assert_eq!(label("a\"b\\c\nd"), "a\\\"b\\\\c\\nd");
        assert_eq!(num(f64::INFINITY), "+Inf");
    }
}
