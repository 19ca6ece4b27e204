//! `cvol-bench`: carta-volume's benchmarks (`crates/bench`), apart from `cvol`, which is what
//! users run. Each benchmark prints its figures and writes CSV and charts; the hosts it drives
//! are `cvol serve` processes, the `cvol` built beside this program by default.

use std::io::IsTerminal;

use clap::Parser;

#[derive(Parser)]
#[command(
    name = "cvol-bench",
    version,
    about = "carta-volume's benchmarks: figures against a baseline measured in the same run"
)]
struct Cli {
    #[command(subcommand)]
    what: bench::BenchCommand,
}

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("CVOL_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    match bench::run(Cli::parse().what) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("cvol-bench: {error:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
