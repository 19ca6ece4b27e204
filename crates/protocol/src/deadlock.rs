//! The test build's deadlock watch (`deadlock-detection`, docs/concurrency.md): a thread that
//! asks parking_lot every second for a cycle of threads waiting on each other's locks, and on
//! finding one prints each thread of it with its backtrace and aborts the process, so that the
//! test that ran into it fails with the cycle named instead of hanging until CI's limit.

use std::sync::Once;
use std::time::Duration;

/// Starts the watch, once per process.
pub(crate) fn watch() {
    static STARTED: Once = Once::new();
    STARTED.call_once(|| {
        let started = std::thread::Builder::new().name("cvol-deadlock-watch".into()).spawn(|| {
            crate::workers::block_stop_signals();
            loop {
                std::thread::sleep(Duration::from_secs(1));
                let cycles = parking_lot::deadlock::check_deadlock();
                if cycles.is_empty() {
                    continue;
                }
                eprintln!("cvol: {} deadlock(s) among parking_lot locks:", cycles.len());
                for (index, threads) in cycles.iter().enumerate() {
                    for thread in threads {
                        eprintln!(
                            "deadlock {index}, thread {:?}:\n{:?}",
                            thread.thread_id(),
                            thread.backtrace()
                        );
                    }
                }
                std::process::abort();
            }
        });
        if let Err(error) = started {
            tracing::warn!("the deadlock watch did not start: {error}");
        }
    });
}
