//! Runs the suite against a host program: writes the fixture folder, starts the host on it on a
//! free loopback port, runs every check, then stops the host with SIGTERM, which must end it
//! with exit status 0. Whatever happens, the host does not outlive the run.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};

/// Kills the host if the run ends early.
struct Running(Child);

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `command` is the program and its leading arguments; the folder and `--port 0` are appended,
/// and the host must print a line with its `ws://` URL. True when every check passed and the
/// host stopped cleanly.
pub fn check_host(command: &[String], work: &Path) -> Result<bool> {
    let (program, arguments) = command.split_first().context("no host command given")?;
    let data = crate::fixture_dir(work);
    crate::prepare(&data)?;
    let mut host = Running(
        Command::new(program)
            .args(arguments)
            .arg(&data)
            .args(["--port", "0"])
            .stdout(Stdio::piped())
            .stdin(Stdio::null())
            .spawn()
            .with_context(|| format!("starting {program}"))?,
    );
    let stdout = host.0.stdout.take().context("the host's stdout")?;
    let mut lines = BufReader::new(stdout).lines();
    let url = loop {
        let line = lines
            .next()
            .context("the host ended before printing its URL")?
            .context("reading the host's output")?;
        if let Some(url) = line.split_whitespace().find(|word| word.starts_with("ws://")) {
            break url.to_string();
        }
    };
    // Keep reading so that the host never blocks on a full pipe.
    std::thread::spawn(move || for _ in lines {});
    println!("host {program} on {url}");

    let outcomes = crate::run(&url, &data);
    let passed = crate::report(&outcomes);

    // SAFETY: a signal to our own child process.
    unsafe { libc::kill(host.0.id() as libc::pid_t, libc::SIGTERM) };
    let deadline = Instant::now() + Duration::from_secs(15);
    let status = loop {
        if let Some(status) = host.0.try_wait()? {
            break status;
        }
        if Instant::now() > deadline {
            bail!("{program} did not stop within 15 s of SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    if !status.success() {
        println!("FAIL  {program} did not stop cleanly on SIGTERM: {status}");
        return Ok(false);
    }
    println!("PASS  {program} stopped cleanly on SIGTERM");
    Ok(passed)
}
