//! Monte Carlo and parameter sweeps: many independent runs spread over all cores, with their results
//! in input order, and the statistics the docs report (mean, worst, 95th percentile).

use std::sync::atomic::{AtomicUsize, Ordering};

/// Runs `f` over `items` on all available cores and returns the results in the order of `items`.
/// Work is handed out one item at a time, so slow and fast items balance across the threads.
///
/// ```
/// let squares = sensorless_sim::sweep::parallel_map(&[1, 2, 3, 4], |&x| x * x);
/// assert_eq!(squares, vec![1, 4, 9, 16]);
/// ```
pub fn parallel_map<I: Sync, O: Send>(items: &[I], f: impl Fn(&I) -> O + Sync) -> Vec<O> {
    parallel_map_on(std::thread::available_parallelism().map_or(2, |n| n.get()), items, f)
}

/// [`parallel_map`] on `threads` threads (at least one, at most one per item).
///
/// ```
/// let squares = sensorless_sim::sweep::parallel_map_on(3, &[1, 2, 3, 4], |&x| x * x);
/// assert_eq!(squares, vec![1, 4, 9, 16]);
/// ```
pub fn parallel_map_on<I: Sync, O: Send>(threads: usize, items: &[I], f: impl Fn(&I) -> O + Sync) -> Vec<O> {
    let threads = threads.clamp(1, items.len().max(1));
    let next = AtomicUsize::new(0);
    let mut out: Vec<(usize, O)> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                s.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let k = next.fetch_add(1, Ordering::Relaxed);
                        let Some(item) = items.get(k) else { break done };
                        done.push((k, f(item)));
                    }
                })
            })
            .collect();
        workers.into_iter().flat_map(|w| w.join().expect("a sweep worker panicked")).collect()
    });
    out.sort_by_key(|(k, _)| *k);
    out.into_iter().map(|(_, o)| o).collect()
}

/// Mean, spread and extremes of a sample of figures (one per seed, say).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Statistics {
    /// Number of values.
    pub count: usize,
    /// Mean.
    pub mean: f64,
    /// Standard deviation (population).
    pub std: f64,
    /// Largest absolute value.
    pub worst: f64,
    /// 95th percentile of the absolute values (nearest rank).
    pub p95: f64,
}

impl Statistics {
    /// The statistics of `values`; `None` for an empty sample or one with a non-finite value.
    ///
    /// ```
    /// let s = sensorless_sim::sweep::Statistics::of(&[1.0, -3.0, 2.0]).unwrap();
    /// assert_eq!((s.count, s.mean, s.worst), (3, 0.0, 3.0));
    /// ```
    pub fn of(values: &[f64]) -> Option<Self> {
        if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let std = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        let mut abs: Vec<f64> = values.iter().map(|v| v.abs()).collect();
        abs.sort_by(f64::total_cmp);
        let rank = ((0.95 * n).ceil() as usize).clamp(1, abs.len());
        Some(Self { count: values.len(), mean, std, worst: abs[abs.len() - 1], p95: abs[rank - 1] })
    }
}
