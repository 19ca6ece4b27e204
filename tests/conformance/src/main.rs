//! `cvol-conformance [TRAITS…] [--only SLUG,…] COMMAND`:
//! - `host PROGRAM [ARGS…]`: writes the fixture folder, starts `PROGRAM ARGS… DIR --port 0`,
//!   checks it, stops it with SIGTERM while it works (CTest runs each check this way against
//!   every host);
//! - `prepare DIR`: writes the fixture folder;
//! - `--url URL DIR` (or `run URL DIR`): checks the host already running at URL, which serves
//!   the folder `prepare DIR` wrote (every check but the stop);
//! - `list`: the checks' names, one per line, for `--only`.
//!
//! TRAITS describe a host embedded as CARTA embeds the plugin:
//! - `--silent-on-connect`: the host sends nothing until asked (`list_on_connect` off);
//! - `--host-owns-binary`: binary frames are the host's own and never reach the plugin;
//! - `--token TOKEN`: the host requires `token=TOKEN` in the URL (and must refuse without);
//! - `--query QUERY`: more URL query for every connection;
//! - `--quick-open`: the host counts every FITS file as big (adds the quick-open check);
//! - `--exits-when-idle SECONDS`: the host exits by itself, status 0, once no session has been
//!   open for SECONDS (CARTA's exit timeout); the suite ends it so instead of with SIGTERM;
//! - `--opens-files`: the host opens images with CARTA's OPEN_FILE/CLOSE_FILE and registers
//!   them with the plugin by file id (adds the open-file check);
//! - `--idle-timeout SECONDS`: the host closes a connection when a PING arrives SECONDS after its
//!   client's last other message, as CARTA's `--idle_timeout` does (adds the idle-timeout check).
//!
//! Exit status 0 when every check passed.

use anyhow::{bail, Context, Result};

const USAGE: &str = "usage: cvol-conformance [--silent-on-connect] [--host-owns-binary] \
    [--token TOKEN] [--query QUERY] [--quick-open] [--exits-when-idle SECONDS] [--opens-files] [--idle-timeout SECONDS] [--only SLUG,…] \
    (host PROGRAM [ARGS…] | --url URL DIR | run URL DIR | prepare DIR | list)";

fn main() -> Result<()> {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let mut traits = conformance::HostTraits::default();
    let mut only: Vec<String> = Vec::new();
    loop {
        let value = || args.get(1).cloned().context(USAGE);
        match args.first().map(String::as_str) {
            Some("--silent-on-connect") => traits.silent_on_connect = true,
            Some("--host-owns-binary") => traits.owns_binary_frames = true,
            Some("--quick-open") => traits.quick_open = true,
            Some("--opens-files") => traits.opens_files = true,
            Some("--idle-timeout") => {
                traits.idle_timeout = Some(value()?.parse().context(USAGE)?);
                args.remove(0);
            }
            Some("--token") => {
                traits.token = Some(value()?);
                args.remove(0);
            }
            Some("--exits-when-idle") => {
                traits.exits_when_idle = Some(value()?.parse().context(USAGE)?);
                args.remove(0);
            }
            Some("--query") => {
                traits.query = Some(value()?);
                args.remove(0);
            }
            Some("--only") => {
                only.extend(value()?.split(',').map(String::from));
                args.remove(0);
            }
            _ => break,
        }
        args.remove(0);
    }
    let passed = match args.iter().map(String::as_str).collect::<Vec<_>>().as_slice() {
        ["host", _, ..] => {
            let work = tempfile::Builder::new().prefix("cvol-conformance-").tempdir()?;
            conformance::check_host(&args[1..], work.path(), &traits, &only)?
        }
        ["prepare", dir] => {
            conformance::prepare(std::path::Path::new(dir))?;
            true
        }
        ["run" | "--url", url, dir] => {
            let host = conformance::Target { url: url.to_string(), traits };
            let outcomes = conformance::run(&host, std::path::Path::new(dir), None, &only)?;
            conformance::report(&outcomes)
        }
        ["list"] => {
            for check in conformance::checks(&traits) {
                println!("{}", check.slug);
            }
            true
        }
        _ => bail!(USAGE),
    };
    if !passed {
        std::process::exit(1);
    }
    Ok(())
}
