//! The test build's deadlock watch (docs/concurrency.md) fires: in a process of its own, with a
//! service running, two threads take two locks in opposite orders; the watch reports the cycle
//! and ends the process, where without it the test would hang until CI's limit.

use std::os::unix::process::ExitStatusExt;
use std::sync::{Arc, Barrier};
use std::time::Duration;

use parking_lot::Mutex;

const CHILD: &str = "CVOL_TEST_DEADLOCK_CHILD";
/// How long the child waits for the watch before it says it was not seen.
const NOT_SEEN_AFTER: Duration = Duration::from_secs(30);

#[test]
fn a_cycle_of_locks_is_reported_and_ends_the_process() {
    if std::env::var_os(CHILD).is_some() {
        deadlock_with_a_service_running();
    }
    let output = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["deadlock::a_cycle_of_locks_is_reported_and_ends_the_process", "--exact"])
        .args(["--nocapture", "--test-threads=1"])
        .env(CHILD, "1")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.signal(), Some(libc::SIGABRT), "{}\n{stderr}", output.status);
    assert!(stderr.contains("deadlock(s) among parking_lot locks"), "{stderr}");
    assert!(stderr.contains("deadlock 0, thread"), "each thread of the cycle: {stderr}");
}

fn deadlock_with_a_service_running() -> ! {
    let root = tempfile::tempdir().unwrap();
    let _service = protocol::Service::new(protocol::Config::new(root.path())).unwrap();
    std::thread::spawn(|| {
        std::thread::sleep(NOT_SEEN_AFTER);
        eprintln!("the deadlock watch did not fire");
        std::process::exit(3);
    });
    let (first, second) = (Arc::new(Mutex::new(())), Arc::new(Mutex::new(())));
    let both_hold_one = Arc::new(Barrier::new(2));
    let other = {
        let (first, second, both_hold_one) =
            (Arc::clone(&first), Arc::clone(&second), Arc::clone(&both_hold_one));
        std::thread::spawn(move || {
            let _first = first.lock();
            both_hold_one.wait();
            let _second = second.lock();
        })
    };
    let _second = second.lock();
    both_hold_one.wait();
    let _first = first.lock();
    other.join().unwrap();
    unreachable!("two threads each hold the lock the other waits for");
}
