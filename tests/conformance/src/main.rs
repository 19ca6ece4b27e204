//! `cvol-conformance`: `prepare DIR` writes the fixture folder; `run URL DIR` checks the host at
//! URL, which serves DIR. Exit status 0 when every check passed.

use anyhow::{bail, Result};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.iter().map(String::as_str).collect::<Vec<_>>().as_slice() {
        ["prepare", dir] => conformance::prepare(std::path::Path::new(dir)),
        ["run", url, dir] => {
            let outcomes = conformance::run(url, std::path::Path::new(dir));
            if !conformance::report(&outcomes) {
                std::process::exit(1);
            }
            Ok(())
        }
        _ => bail!("usage: cvol-conformance prepare DIR | cvol-conformance run URL DIR"),
    }
}
