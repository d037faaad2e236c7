//! Independent simulations on worker threads, results in the order of the jobs: the output is
//! the same as a serial run's whatever the number of threads (each job is deterministic and
//! shares nothing).

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// `f` of every job on `threads` workers (at least 1, at most one per job); results in job
/// order.
pub fn map_in_order<J, R, F>(jobs: &[J], threads: usize, f: F) -> Vec<R>
where
    J: Sync,
    R: Send,
    F: Fn(&J) -> R + Sync,
{
    let next = AtomicUsize::new(0);
    let slots: Mutex<Vec<Option<R>>> = Mutex::new((0..jobs.len()).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..threads.clamp(1, jobs.len().max(1)) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(job) = jobs.get(i) else { break };
                let r = f(job);
                slots.lock().expect("no worker panics holding the lock")[i] = Some(r);
            });
        }
    });
    slots
        .into_inner()
        .expect("workers done")
        .into_iter()
        .map(|r| r.expect("every job ran"))
        .collect()
}

/// Worker threads when none are asked for: the cores there are.
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(2, std::num::NonZeroUsize::get)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_come_in_job_order_for_any_thread_count() {
        let jobs: Vec<u64> = (0..37).collect();
        let serial: Vec<u64> = jobs.iter().map(|j| j * j + 1).collect();
        for threads in [0, 1, 3, 64] {
            assert_eq!(map_in_order(&jobs, threads, |j| j * j + 1), serial);
        }
        assert!(map_in_order(&[] as &[u64], 4, |j| *j).is_empty());
    }
}
