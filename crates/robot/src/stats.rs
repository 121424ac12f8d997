//! Sample statistics (quantiles) and process CPU time, for the figures the binaries print.

/// A growable set of samples (preallocated; quantiles by sorting a copy).
#[derive(Debug, Clone, Default)]
pub struct Samples {
    v: Vec<f64>,
}

impl Samples {
    /// Empty, with room for `n` samples.
    pub fn with_capacity(n: usize) -> Self {
        Self {
            v: Vec::with_capacity(n),
        }
    }

    /// Adds a sample (non-finite ones are ignored).
    pub fn push(&mut self, x: f64) {
        if x.is_finite() {
            self.v.push(x);
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.v.len()
    }

    /// No samples.
    pub fn is_empty(&self) -> bool {
        self.v.is_empty()
    }

    /// The last sample.
    pub fn last(&self) -> Option<f64> {
        self.v.last().copied()
    }

    /// The samples.
    pub fn values(&self) -> &[f64] {
        &self.v
    }

    /// The q-quantile (nearest rank, q in [0, 1]); 0 when empty.
    pub fn quantile(&self, q: f64) -> f64 {
        quantile(&self.v, q)
    }

    /// Mean and population standard deviation; (0, 0) when empty.
    pub fn mean_std(&self) -> (f64, f64) {
        mean_std(&self.v)
    }
}

/// The q-quantile of `v` (nearest rank); 0 when empty.
pub fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let rank = (q.clamp(0.0, 1.0) * s.len() as f64).ceil() as usize;
    s.get(rank.clamp(1, s.len()) - 1).copied().unwrap_or(0.0)
}

/// Mean and population standard deviation; (0, 0) when empty.
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (0.0, 0.0);
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64;
    (m, var.sqrt())
}

/// User + system CPU time of this process, s (from `/proc/self/stat`, clock ticks of 1/100 s;
/// 0 where that file does not exist).
pub fn process_cpu_s() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // Fields after the parenthesised command name: state is field 3; utime 14, stime 15.
    let Some(rest) = stat.rfind(')').map(|i| &stat[i + 1..]) else {
        return 0.0;
    };
    let f: Vec<&str> = rest.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|s| s.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) / 100.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_by_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.5), 50.0);
        assert_eq!(quantile(&v, 0.99), 99.0);
        assert_eq!(quantile(&v, 1.0), 100.0);
        assert_eq!(quantile(&[], 0.5), 0.0);
        let (m, s) = mean_std(&[1.0, 3.0]);
        assert_eq!((m, s), (2.0, 1.0));
    }
}
