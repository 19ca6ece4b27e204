//! `cvol-bench convert`: FITS → HDF5 conversion throughput and peak memory of `cvol convert`
//! (a child process, measured with `wait4`), against a plain copy of the same file — the I/O
//! floor — in the same run.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde::Serialize;

use crate::{median, parse_shape};

/// One run, as `--csv` appends it.
#[derive(Serialize)]
struct ConvertRun {
    x: usize,
    y: usize,
    z: usize,
    #[serde(serialize_with = "crate::table::fixed::<4, _>")]
    convert_seconds: f64,
    #[serde(serialize_with = "crate::table::fixed::<1, _>")]
    convert_peak_rss_mib: f64,
    #[serde(serialize_with = "crate::table::fixed::<4, _>")]
    copy_seconds: f64,
    output_bytes: u64,
}

struct ChildRun {
    seconds: f64,
    max_rss_kib: i64,
}

/// Runs a command to completion and reads its wall time and peak resident memory.
fn run_measured(command: &mut Command) -> Result<ChildRun> {
    let started = Instant::now();
    let child = command.spawn().context("starting the measured command")?;
    let pid = child.id() as libc::pid_t;
    let mut status = 0;
    // SAFETY: plain syscall on our own child; rusage is a POD out-parameter.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: waits for our own child, with out-pointers to locals.
    let waited = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
    let seconds = started.elapsed().as_secs_f64();
    std::mem::forget(child);
    if waited != pid {
        bail!("wait4 failed: {}", std::io::Error::last_os_error());
    }
    if !libc::WIFEXITED(status) || libc::WEXITSTATUS(status) != 0 {
        bail!("the measured command failed (status {status})");
    }
    Ok(ChildRun { seconds, max_rss_kib: usage.ru_maxrss })
}

fn copy_file(from: &Path, to: &Path) -> Result<()> {
    let mut input = std::fs::File::open(from)?;
    let mut output = std::fs::File::create(to)?;
    let mut buffer = vec![0u8; 1 << 20];
    loop {
        let read = input.read(&mut buffer)?;
        if read == 0 {
            break;
        }
        output.write_all(&buffer[..read])?;
    }
    output.sync_data().ok();
    Ok(())
}

/// `cvol-bench convert`.
pub(crate) fn run(
    shape: &str,
    repeat: usize,
    work_dir: Option<PathBuf>,
    csv: Option<PathBuf>,
    input: Option<PathBuf>,
) -> Result<()> {
    let shape = parse_shape(shape)?;
    let temporary = tempfile::Builder::new()
        .prefix("cvol-bench-")
        .tempdir_in(work_dir.clone().unwrap_or_else(std::env::temp_dir))?;
    let dir = temporary.path();
    let input = input.unwrap_or_else(|| dir.join("bench.fits"));
    if !input.exists() {
        eprintln!("writing a synthetic {shape} radio cube to {}", input.display());
        cube::synthetic::CubeSpec::radio(shape, 7)
            .write_fits(&input, cube::fits_writer::FitsSpec::float32(vec![]))?;
    }
    let shape = cube::Cube::open(&input)?.shape();
    let input_bytes = std::fs::metadata(&input)?.len() as f64;
    let exe = crate::cvol()?;

    let mut convert_seconds = Vec::new();
    let mut convert_rss = Vec::new();
    let mut copy_seconds = Vec::new();
    let mut rows = Vec::new();
    for run in 0..repeat.max(1) {
        let copy_target = dir.join("copy.fits");
        let started = Instant::now();
        copy_file(&input, &copy_target)?;
        let copy = started.elapsed().as_secs_f64();
        std::fs::remove_file(&copy_target)?;
        copy_seconds.push(copy);

        let output = dir.join("bench.hdf5");
        let _ = std::fs::remove_file(&output);
        let measured = run_measured(
            Command::new(&exe)
                .arg("convert")
                .arg(&input)
                .arg(&output)
                .stdout(std::process::Stdio::null()),
        )?;
        let output_bytes = std::fs::metadata(&output)?.len();
        std::fs::remove_file(&output)?;
        convert_seconds.push(measured.seconds);
        convert_rss.push(measured.max_rss_kib as f64 / 1024.0);
        eprintln!(
            "run {}: convert {:.2} s ({:.0} MB/s, peak RSS {:.0} MiB, output {:.0} MB); copy {:.2} s",
            run + 1,
            measured.seconds,
            input_bytes / 1e6 / measured.seconds,
            measured.max_rss_kib as f64 / 1024.0,
            output_bytes as f64 / 1e6,
            copy
        );
        rows.push(ConvertRun {
            x: shape.x,
            y: shape.y,
            z: shape.z,
            convert_seconds: measured.seconds,
            convert_peak_rss_mib: measured.max_rss_kib as f64 / 1024.0,
            copy_seconds: copy,
            output_bytes,
        });
    }
    let convert_median = median(&mut convert_seconds);
    let copy_median = median(&mut copy_seconds);
    let rss_median = median(&mut convert_rss);
    println!(
        "conversion of a {shape} float32 cube ({:.0} MB), median of {} runs",
        input_bytes / 1e6,
        repeat.max(1)
    );
    println!("| measurement | seconds | input MB/s | peak RSS MiB |");
    println!("|---|---|---|---|");
    println!(
        "| cvol convert | {convert_median:.2} | {:.0} | {rss_median:.0} |",
        input_bytes / 1e6 / convert_median
    );
    println!(
        "| baseline: copy of the FITS file | {copy_median:.2} | {:.0} | - |",
        input_bytes / 1e6 / copy_median
    );
    println!("convert / copy time ratio: {:.2}", convert_median / copy_median);
    if let Some(csv) = csv {
        crate::table::append(&csv, rows)?;
    }
    Ok(())
}
