//! The conformance suite against `cvol serve`: a real server process on loopback, on the
//! fixture folder, stopped with SIGTERM at the end (which must end it cleanly). CTest runs the
//! same suite against the C++ host.

#[test]
fn cvol_serve_passes_the_conformance_suite() {
    let work = tempfile::tempdir().unwrap();
    let command: Vec<String> =
        [env!("CARGO_BIN_EXE_cvol"), "serve", "--threads", "2"].map(String::from).to_vec();
    let passed = conformance::check_host(&command, work.path(), &Default::default()).unwrap();
    assert!(passed, "conformance checks failed (see above)");
}
