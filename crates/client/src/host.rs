//! A host as a process: started on a folder on a free loopback port, stopped with SIGTERM,
//! which must end it with exit status 0; whatever happens it does not outlive its owner. And
//! what tools measure of one: its resident memory, and a memory cgroup to run it in.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use crate::{io, ClientError, Result};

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
        Self::start_on_port(command, dir, 0)
    }

    /// As [`HostProcess::start`], on the given port (a host restarted where its clients knew
    /// it; 0 for a free one).
    pub fn start_on_port(command: &[String], dir: &Path, port: u16) -> Result<HostProcess> {
        let (program, arguments) = command
            .split_first()
            .ok_or_else(|| ClientError::Host("no host command given".into()))?;
        let mut child = Command::new(program)
            .args(arguments)
            .arg(dir)
            .args(["--port", &port.to_string()])
            .stdout(Stdio::piped())
            .stdin(Stdio::null())
            .spawn()
            .map_err(io(format!("starting {program}")))?;
        let stdout = child.stdout.take().expect("stdout is piped");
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
        host.url = receiver.recv_timeout(Duration::from_secs(60)).map_err(|_| {
            ClientError::Host(format!("{program} printed no ws:// URL within a minute"))
        })?;
        Ok(host)
    }

    /// The process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Waits for the host to exit by itself; fails unless it does, with status 0, `within`.
    pub fn wait_for_exit(mut self, within: Duration) -> Result<()> {
        let deadline = Instant::now() + within;
        loop {
            if let Some(status) = self.child.try_wait().map_err(io("waiting for the host"))? {
                if !status.success() {
                    return Err(ClientError::Host(format!("the host exited with {status}")));
                }
                return Ok(());
            }
            if Instant::now() > deadline {
                return Err(ClientError::Host(format!(
                    "the host did not exit by itself within {} s",
                    within.as_secs()
                )));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Stops the host with SIGTERM; fails unless it exits with status 0 within 15 s.
    pub fn stop(mut self) -> Result<()> {
        // SAFETY: a signal to our own child process.
        unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM) };
        let deadline = Instant::now() + Duration::from_secs(15);
        loop {
            if let Some(status) = self.child.try_wait().map_err(io("waiting for the host"))? {
                if !status.success() {
                    return Err(ClientError::Host(format!(
                        "the host exited with {status} on SIGTERM"
                    )));
                }
                return Ok(());
            }
            if Instant::now() > deadline {
                return Err(ClientError::Host(
                    "the host did not stop within 15 s of SIGTERM".into(),
                ));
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

/// A process's resident memory, bytes (`/proc/PID/status`).
pub fn resident_bytes(pid: u32) -> Result<u64> {
    let path = format!("/proc/{pid}/status");
    let status = std::fs::read_to_string(&path).map_err(io(format!("reading {path}")))?;
    status
        .lines()
        .find(|l| l.starts_with("VmRSS:"))
        .and_then(|line| line.split_whitespace().nth(1))
        .and_then(|kib| kib.parse::<u64>().ok())
        .map(|kib| kib << 10)
        .ok_or_else(|| ClientError::Host(format!("{path} has no VmRSS")))
}

/// A memory cgroup of our own (v1 memory controller, or v2 where the hierarchy is unified),
/// removed when dropped. Making one needs root.
pub struct MemoryCgroup {
    path: PathBuf,
    v2: bool,
}

impl MemoryCgroup {
    /// A new cgroup limited to `limit_bytes`.
    pub fn new(name: &str, limit_bytes: u64) -> Result<MemoryCgroup> {
        let v1 = Path::new("/sys/fs/cgroup/memory");
        let (path, v2) = if v1.join("memory.limit_in_bytes").exists() {
            (v1.join(name), false)
        } else if Path::new("/sys/fs/cgroup/cgroup.controllers").exists() {
            (Path::new("/sys/fs/cgroup").join(name), true)
        } else {
            return Err(ClientError::Host(
                "no cgroup memory controller on this machine (/sys/fs/cgroup/memory or v2)".into(),
            ));
        };
        std::fs::create_dir_all(&path)
            .map_err(io(format!("creating {} (needs root)", path.display())))?;
        let group = MemoryCgroup { path, v2 };
        let limit_file = if v2 { "memory.max" } else { "memory.limit_in_bytes" };
        std::fs::write(group.path.join(limit_file), limit_bytes.to_string())
            .map_err(io(format!("setting {limit_file}")))?;
        if v2 {
            let _ = std::fs::write(group.path.join("memory.swap.max"), "0");
        }
        Ok(group)
    }

    /// A shell prefix that moves itself into the cgroup and then runs the command after it.
    pub fn wrap(&self, command: &[String]) -> Vec<String> {
        let procs = self.path.join("cgroup.procs");
        let script = format!("echo $$ > {} && exec \"$@\"", procs.display());
        let mut wrapped = vec!["sh".to_string(), "-c".into(), script, "sh".into()];
        wrapped.extend(command.iter().cloned());
        wrapped
    }

    /// Times the kernel's OOM killer acted in this cgroup.
    pub fn oom_kills(&self) -> Result<u64> {
        let file = if self.v2 { "memory.events" } else { "memory.oom_control" };
        let text =
            std::fs::read_to_string(self.path.join(file)).map_err(io(format!("reading {file}")))?;
        // The word itself: v1's file begins with `oom_kill_disable`.
        text.lines()
            .map(|line| line.split_whitespace())
            .find_map(|mut words| {
                (words.next() == Some("oom_kill")).then(|| words.next()).flatten()
            })
            .and_then(|count| count.parse().ok())
            .ok_or_else(|| ClientError::Host(format!("{file} has no oom_kill count")))
    }

    /// The cgroup's peak charge (page cache included), when the kernel reports it.
    pub fn peak_bytes(&self) -> Option<u64> {
        let file = if self.v2 { "memory.peak" } else { "memory.max_usage_in_bytes" };
        std::fs::read_to_string(self.path.join(file)).ok()?.trim().parse().ok()
    }
}

impl Drop for MemoryCgroup {
    fn drop(&mut self) {
        // Removable once its processes are gone.
        for _ in 0..50 {
            if std::fs::remove_dir(&self.path).is_ok() {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}
