//! The conformance suite against `cvol serve`: a real server process on loopback, on the
//! fixture folder, stopped with SIGTERM at the end (which must end it cleanly).

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

struct Server(std::process::Child);

impl Drop for Server {
    fn drop(&mut self) {
        // Whatever happened, the test stops what it started.
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn cvol_serve_passes_the_conformance_suite() {
    let dir = tempfile::tempdir().unwrap();
    let data = conformance::fixture_dir(dir.path());
    conformance::prepare(&data).unwrap();
    let mut server = Server(
        Command::new(env!("CARGO_BIN_EXE_cvol"))
            .args(["serve", data.to_str().unwrap(), "--port", "0", "--threads", "2"])
            .stdout(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let stdout = server.0.stdout.take().unwrap();
    let mut line = String::new();
    BufReader::new(stdout).read_line(&mut line).unwrap();
    let url = line.split_whitespace().last().expect("the server prints its URL").to_string();
    assert!(url.starts_with("ws://127.0.0.1:"), "{line}");

    let outcomes = conformance::run(&url, &data);
    let passed = conformance::report(&outcomes);

    // SIGTERM: a clean shutdown with exit status 0.
    unsafe { libc::kill(server.0.id() as i32, libc::SIGTERM) };
    let status = server.0.wait().unwrap();
    assert!(passed, "conformance checks failed (see above)");
    assert!(status.success(), "cvol serve did not stop cleanly on SIGTERM: {status}");
}
