//! A short fault campaign, in a test binary of its own: the campaign's RSS invariant reads the
//! whole process's resident set (`/proc/self/statm`), which the other benches' tests, running
//! in parallel threads of one unit-test binary, would grow.

use hexd_bench::bench::campaign::run;
use hexd_core::config::{Config, PlantKind};

fn quasi_static() -> Config {
    let mut cfg = Config::default();
    cfg.sim.plant = PlantKind::QuasiStatic;
    cfg
}

#[test]
fn a_short_campaign_is_deterministic_and_clean() {
    let cfg = quasi_static();
    let a = run(&cfg, 0.05, 11).unwrap();
    assert!(a.violation.is_none(), "{}", a.markdown());
    let b = run(&cfg, 0.05, 11).unwrap();
    assert_eq!(a.cycles, b.cycles);
    assert_eq!(a.http.sent, b.http.sent);
    assert_eq!(a.mavlink.accepted, b.mavlink.accepted);
    let injected: u64 = a.faults.values().map(|r| r.injected).sum();
    assert!(injected > 0);
    assert!(a.markdown().contains("| **all** |"));
}
