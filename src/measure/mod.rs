//! Measuring: heap bytes (a counting global allocator), wall-clock phases, a thread's CPU
//! time, image metrics against a reference, and the one median every table and benchmark
//! reports.

pub mod alloc;
pub mod cpu_time;
pub mod metrics;
pub mod record;

/// The median of `v` (mean of the middle two for an even count); `None` when empty.
pub fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}
