//! A test that must be alone in its process (it measures the process, or ends its workers for
//! good) runs its body in a child: the test binary started again on that one test. Under
//! cargo-nextest every test has a process already; under `cargo test` this keeps the rest of
//! the binary's tests out of it.

/// Runs `body` in a process of its own; `name` is the test's path in its binary, as
/// `--exact` takes it (`exit::from_a_signal_handler…`).
pub fn in_own_process(name: &str, body: impl FnOnce()) {
    const CHILD: &str = "CVOL_TEST_OWN_PROCESS";
    if std::env::var(CHILD).is_ok_and(|running| running == name) {
        body();
        return;
    }
    let status = std::process::Command::new(std::env::current_exe().expect("the test binary"))
        .args([name, "--exact", "--nocapture", "--test-threads=1"])
        .env(CHILD, name)
        .status()
        .expect("the test binary starts again");
    assert!(status.success(), "{name} in its own process: {status}");
}
