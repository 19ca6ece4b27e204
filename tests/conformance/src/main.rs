//! `cvol-conformance`:
//! - `host PROGRAM [ARGS…]`: writes the fixture folder, starts `PROGRAM ARGS… DIR --port 0`,
//!   checks it, stops it with SIGTERM (CTest runs this against both hosts);
//! - `prepare DIR`: writes the fixture folder;
//! - `run URL DIR`: checks the host at URL, which serves DIR.
//!
//! Exit status 0 when every check passed.

use anyhow::{bail, Result};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let passed = match args.iter().map(String::as_str).collect::<Vec<_>>().as_slice() {
        ["host", _, ..] => {
            let work = tempfile::Builder::new().prefix("cvol-conformance-").tempdir()?;
            conformance::check_host(&args[1..], work.path())?
        }
        ["prepare", dir] => {
            conformance::prepare(std::path::Path::new(dir))?;
            true
        }
        ["run", url, dir] => {
            let mut outcomes = conformance::run(url, std::path::Path::new(dir));
            outcomes.extend(conformance::faults::run(url, std::path::Path::new(dir), None));
            conformance::report(&outcomes)
        }
        _ => bail!("usage: cvol-conformance host PROGRAM [ARGS…] | prepare DIR | run URL DIR"),
    };
    if !passed {
        std::process::exit(1);
    }
    Ok(())
}
