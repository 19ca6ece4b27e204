//! A host under test as a process: started on a folder on a free loopback port, stopped with
//! SIGTERM, which must end it with exit status 0. Whatever happens, it does not outlive its
//! owner. [`check_host`] runs the suite against one; `cvol bench serve` measures them.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{bail, ensure, Context, Result};

/// A running host (killed if dropped without [`HostProcess::stop`]).
pub struct HostProcess {
    child: Child,
    /// Its `ws://` URL, as it printed it.
    pub url: String,
}

impl HostProcess {
    /// Starts `command` (the program and its leading arguments) with the folder and `--port 0`
    /// appended; waits up to a minute for a line with its `ws://` URL.
    pub fn start(command: &[String], dir: &Path) -> Result<HostProcess> {
        let (program, arguments) = command.split_first().context("no host command given")?;
        let mut child = Command::new(program)
            .args(arguments)
            .arg(dir)
            .args(["--port", "0"])
            .stdout(Stdio::piped())
            .stdin(Stdio::null())
            .spawn()
            .with_context(|| format!("starting {program}"))?;
        let stdout = child.stdout.take().context("the host's stdout")?;
        let (sender, receiver) = mpsc::channel();
        // Keeps reading after the URL so that the host never blocks on a full pipe.
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(|line| line.ok()) {
                if let Some(url) = line.split_whitespace().find(|w| w.starts_with("ws://")) {
                    let _ = sender.send(url.to_string());
                }
            }
        });
        let mut host = HostProcess { child, url: String::new() };
        host.url = receiver
            .recv_timeout(Duration::from_secs(60))
            .with_context(|| format!("{program} printed no ws:// URL within a minute"))?;
        Ok(host)
    }

    /// The process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Stops the host with SIGTERM; fails unless it exits with status 0 within 15 s.
    pub fn stop(mut self) -> Result<()> {
        // SAFETY: a signal to our own child process.
        unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM) };
        let deadline = Instant::now() + Duration::from_secs(15);
        loop {
            if let Some(status) = self.child.try_wait()? {
                ensure!(status.success(), "the host exited with {status} on SIGTERM");
                return Ok(());
            }
            if Instant::now() > deadline {
                bail!("the host did not stop within 15 s of SIGTERM");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for HostProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The check that stops the host with work under way (it ends the host, so it runs last).
pub(crate) const STOP_WHILE_BUSY: &str = "stop-while-busy";

/// Writes the fixture folder under `work`, starts the host on it, runs the checks named in
/// `only` (every check when empty) and stops it: with a stream and a frame under way when that
/// check is among them, plainly otherwise (SIGTERM must end it with status 0 either way). True
/// when every check passed and the host stopped cleanly.
pub fn check_host(
    command: &[String],
    work: &Path,
    traits: &crate::HostTraits,
    only: &[String],
) -> Result<bool> {
    let data = crate::fixture_dir(work);
    crate::prepare(&data)?;
    let process = HostProcess::start(command, &data)?;
    let host = crate::Target { url: process.url.clone(), traits: traits.clone() };
    println!("host {} on {}", command[0], host.url);
    let outcomes = crate::run(&host, &data, Some(process.pid()), only)?;
    let passed = crate::report(&outcomes);
    let busy = only.is_empty() || only.iter().any(|slug| slug == STOP_WHILE_BUSY);
    let stopped = if busy { stop_while_busy(process, &host) } else { process.stop() };
    let how = if busy { " with a stream and a frame under way" } else { "" };
    match stopped {
        Ok(()) => println!("PASS  {} stopped cleanly on SIGTERM{how}", command[0]),
        Err(error) => {
            println!("FAIL  {}: {error:#}", command[0]);
            return Ok(false);
        }
    }
    Ok(passed)
}

/// Stops the host while a full-resolution stream and a 2048² frame are under way: the exit
/// path must wait for (or stop) the plugin's work, not run the libraries' exit handlers under
/// it (CARTA exits from its signal handler).
fn stop_while_busy(process: HostProcess, host: &crate::Target) -> Result<()> {
    let mut client = host.connect()?;
    client.expect("FileList")?;
    crate::select(&mut client, crate::RADIO)?;
    client.send(&serde_json::json!({"type": "Volume", "level": {"xy": 1, "z": 1}, "codec": {"mode": "reversible"}, "binary": true}))?;
    client.send(&crate::image_request(2048, 2048, "png", 90))?;
    client.expect("Volume")?;
    process.stop()
}
