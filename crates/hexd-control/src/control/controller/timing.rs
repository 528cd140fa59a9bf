//! How long the control cycle's computation takes: a window of recent cycle times and their
//! median and 99th percentile, as `/status`, `/metrics` and `hexd bench loop` report them.

/// Compute-time statistics of the control cycle.
#[derive(Debug, Clone)]
pub struct CycleTimer {
    samples_us: Vec<f64>,
    pos: usize,
    len: usize,
    scratch: Vec<f64>,
    since_stats: usize,
    pub last_us: f64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub cycles: u64,
    pub overruns: u64,
}

impl CycleTimer {
    pub fn new(window: usize) -> CycleTimer {
        let window = window.max(1);
        CycleTimer {
            samples_us: vec![0.0; window],
            pos: 0,
            len: 0,
            scratch: Vec::with_capacity(window),
            since_stats: 0,
            last_us: 0.0,
            p50_us: 0.0,
            p99_us: 0.0,
            cycles: 0,
            overruns: 0,
        }
    }

    pub fn record(&mut self, us: f64) {
        self.last_us = us;
        self.cycles += 1;
        let n = self.samples_us.len();
        self.samples_us[self.pos] = us;
        self.pos = (self.pos + 1) % n;
        self.len = (self.len + 1).min(n);
        self.since_stats += 1;
        // Percentiles every 10 cycles (and on the first ones): O(window) with select_nth.
        if self.since_stats >= 10 || self.cycles <= 10 {
            self.since_stats = 0;
            self.refresh();
        }
    }

    /// Recompute the percentiles now.
    pub fn refresh(&mut self) {
        if self.len == 0 {
            return;
        }
        self.scratch.clear();
        self.scratch.extend_from_slice(&self.samples_us[..self.len]);
        self.p50_us = percentile(&mut self.scratch, 0.50);
        self.p99_us = percentile(&mut self.scratch, 0.99);
    }
}

/// The q-quantile (nearest rank) of `v`, reordering it.
pub fn percentile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let idx = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
    let (_, x, _) = v.select_nth_unstable_by(idx, |a, b| a.total_cmp(b));
    *x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_nearest_rank() {
        let mut v: Vec<f64> = (1..=100).map(|x| x as f64).collect();
        assert_eq!(percentile(&mut v, 0.5), 50.0);
        assert_eq!(percentile(&mut v, 0.99), 99.0);
        assert_eq!(percentile(&mut [7.0], 0.99), 7.0);
        assert_eq!(percentile(&mut [], 0.5), 0.0);
    }

    #[test]
    fn cycle_timer_window() {
        let mut t = CycleTimer::new(100);
        for i in 0..1000 {
            t.record(if i % 100 == 0 { 1000.0 } else { 10.0 });
        }
        t.refresh();
        assert_eq!(t.cycles, 1000);
        assert_eq!(t.p50_us, 10.0);
        // One slow cycle per 100 in the window: p99 is the 99th smallest, still 10.
        assert_eq!(t.p99_us, 10.0);
        // Two in the window: now the 99th smallest is slow.
        t.record(1000.0);
        t.record(1000.0);
        t.refresh();
        assert_eq!(t.p99_us, 1000.0);
    }
}
