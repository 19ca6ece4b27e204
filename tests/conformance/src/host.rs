//! The suite against a host it starts ([`client::HostProcess`]): [`check_host`] runs the
//! checks, then stops it, with work under way when asked.

use std::path::Path;

use anyhow::Result;

use client::HostProcess;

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
    let (stopped, how) = match traits.exits_when_idle {
        Some(seconds) => (
            exit_when_idle(process, &host, seconds),
            format!(" by itself, {seconds} s after its last session closed with work under way"),
        ),
        None if busy => (
            stop_while_busy(process, &host),
            " on SIGTERM with a stream and a frame under way".into(),
        ),
        None => (Ok(process.stop()?), " on SIGTERM".into()),
    };
    match stopped {
        Ok(()) => println!("PASS  {} stopped cleanly{how}", command[0]),
        Err(error) => {
            println!("FAIL  {}: {error:#}", command[0]);
            return Ok(false);
        }
    }
    Ok(passed)
}

/// Leaves the host with no session, the last one closed while a full-resolution stream and a
/// 2048² frame were under way: the host must exit by itself within its idle time (and a
/// margin for the plugin's wait), with status 0 — its exit handler waited for the plugin's work.
fn exit_when_idle(process: HostProcess, host: &crate::Target, seconds: u64) -> Result<()> {
    busy_session(host)?.close();
    Ok(process.wait_for_exit(std::time::Duration::from_secs(seconds + 15))?)
}

/// A session with a full-resolution stream (its first brick arrived) and a 2048² frame under
/// way: the most work one session keeps a host busy with.
fn busy_session(host: &crate::Target) -> Result<client::Client> {
    let mut client = host.connect()?;
    client.expect("FileList")?;
    client.select(crate::RADIO)?;
    client.send(&client::requests::full_resolution_reversible(1))?;
    client.send(&crate::image_request(2048, 2048, "png", 90))?;
    client.expect("Volume")?;
    Ok(client)
}

/// Stops the host while a full-resolution stream and a 2048² frame are under way: the exit
/// path must wait for (or stop) the plugin's work, not run the libraries' exit handlers under
/// it (CARTA exits from its signal handler).
fn stop_while_busy(process: HostProcess, host: &crate::Target) -> Result<()> {
    let _busy = busy_session(host)?;
    Ok(process.stop()?)
}
