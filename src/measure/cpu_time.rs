//! CPU time, of the calling thread and of the whole process. Wall time also counts the
//! time the OS, or a virtual machine's host, kept a runnable thread off every CPU; the
//! difference between the two tells threads that waited for a CPU from threads that
//! worked, and on a shared machine CPU time measures the work where wall time also
//! measures the queue.

/// CPU time the calling thread has run so far, nanoseconds; `None` where the OS does not
/// tell it.
pub fn thread_ns() -> Option<u64> {
    #[cfg(unix)]
    {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a timespec the call may write; the clock is a constant.
        let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
        (rc == 0).then(|| ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64)
    }
    #[cfg(not(unix))]
    None
}

/// CPU time of all the process's threads so far, nanoseconds (Linux; `None` elsewhere).
pub fn process_ns() -> Option<u64> {
    let mut total = 0u64;
    for task in std::fs::read_dir("/proc/self/task").ok()? {
        let path = task.ok()?.path().join("schedstat");
        let text = std::fs::read_to_string(path).ok()?;
        total += text.split_whitespace().next()?.parse::<u64>().ok()?;
    }
    Some(total)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The clock advances while the thread computes, by no more than the wall time, and
    /// not while it sleeps.
    #[cfg(unix)]
    #[test]
    fn the_thread_clock_counts_work_and_not_sleep() {
        let (c0, w0) = (thread_ns().unwrap(), std::time::Instant::now());
        let mut x = 1u64;
        while w0.elapsed().as_millis() < 20 {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
        }
        let (c1, w1) = (thread_ns().unwrap(), w0.elapsed().as_nanos() as u64);
        assert!(c1 > c0, "{c0} -> {c1}");
        assert!(
            c1 - c0 <= w1 + 1_000_000,
            "cpu {} ns in {w1} ns of wall",
            c1 - c0
        );
        std::thread::sleep(std::time::Duration::from_millis(30));
        let c2 = thread_ns().unwrap();
        assert!(
            c2 - c1 < 10_000_000,
            "{} ns of CPU in a 30 ms sleep",
            c2 - c1
        );
    }
}
