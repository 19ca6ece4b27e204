//! `cvol bench …`: benchmarks that print figures and write CSV and charts. Each figure is a
//! median of repeated runs, next to a baseline measured in the same run. One module per
//! benchmark (`codec_rates`, `decoding`, `frames`, `hosts`, `memory`, `opening`, `sharing`, `viewer`;
//! conversion is here); what they share — the median, CSV quoting, the charts' palette, a
//! grouped bar chart — is here once.

pub(crate) mod codec_rates;
pub(crate) mod decoding;
pub(crate) mod frames;
pub(crate) mod hosts;
mod memory;
pub(crate) mod opening;
pub(crate) mod sharing;
pub(crate) mod viewer;

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Subcommand;

#[derive(Subcommand)]
pub enum BenchCommand {
    /// The brick codec: bits per voxel, error and speed of every mode on synthetic bricks and
    /// on the bricks of any cubes given, against libzfp alone; writes CSV and SVG charts.
    Codec {
        /// FITS or HDF5 cubes whose full-resolution bricks to add (up to 64 each).
        files: Vec<PathBuf>,
        /// Where the CSV and charts go.
        #[arg(long, default_value = "docs/bench")]
        out_dir: PathBuf,
        /// Runs of each timing; medians are reported.
        #[arg(long, default_value_t = 5)]
        repeat: usize,
        /// Synthetic 64³ bricks per kind.
        #[arg(long, default_value_t = 8)]
        bricks: usize,
    },
    /// The GPU ray caster: frame time (upload, render, readback, JPEG) against PSNR to the CPU
    /// reference over steps, levels and frame sizes, for a synthetic radio cube and any cubes
    /// given, with VTK's GPU ray-cast mapper on the same scenes as the baseline; writes CSV, an
    /// SVG chart and one JPEG per data set.
    Render {
        /// FITS or HDF5 cubes to add (read whole at full resolution).
        files: Vec<PathBuf>,
        /// Where the CSV, chart and frames go.
        #[arg(long, default_value = "docs/bench")]
        out_dir: PathBuf,
        /// Timed frames per point (after one warm-up); medians are reported.
        #[arg(long, default_value_t = 5)]
        repeat: usize,
        /// Shape of the synthetic radio cube, `XxYxZ`.
        #[arg(long, default_value = "256x256x256")]
        shape: String,
        /// The CPU reference's step, in voxels.
        #[arg(long, default_value_t = 0.25)]
        reference_step: f64,
        /// Leave VTK out.
        #[arg(long)]
        no_vtk: bool,
        /// The ray casters to measure: `cpu` (the native one), `gpu` (wgpu on whatever
        /// adapter there is), comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "cpu,gpu")]
        renderers: Vec<render::RendererChoice>,
        /// Only the 5σ, 2σ, 3σ and MIP scenes at step 1: no reference (so no PSNR), no VTK,
        /// no files — to look quickly while changing a ray caster, not a figure to record.
        #[arg(long)]
        quick: bool,
        /// Only these scenes (names as printed, e.g. `MIP,threshold 2σ`; default all).
        #[arg(long, value_delimiter = ',')]
        scenes: Vec<String>,
    },
    /// A host over loopback, as a client sees it: Volume latency to the last brick decoded
    /// (host caches cold and warm), Image reply against the frame's own time, small-message
    /// round trips, and a soak of concurrent sessions with the host's memory sampled; writes
    /// CSV, a run log and a memory chart.
    Serve(crate::bench::hosts::Options),
    /// Whether a small still waits for other sessions' large ones: its reply time with 0, 1
    /// and 4 large stills drawing in other sessions, and a large frame cancelled by the next
    /// request; writes CSV and a chart.
    Sharing(crate::bench::sharing::Options),
    /// The browser client's brick decoding: the WebAssembly decoder in Node and in headless
    /// Chromium (main thread, and pools of 1 and 2 workers) against native libzfp on one
    /// thread, on the payloads `cvol serve` sends for the demo cube and the cubes given; writes
    /// CSV and a chart.
    Client(crate::bench::decoding::Options),
    /// The hybrid viewer in headless Chromium against `cvol serve`, driven as a user would
    /// (open, drag, pause, repeat): navigation to the first proxy frame, proxy frame times
    /// while dragging, each still's request to on screen against the server's time, bytes per
    /// session minute; writes CSV and a chart.
    Viewer(crate::bench::viewer::Options),
    /// Big FITS cubes opened through `cvol serve` with a cold page cache: FileSelect
    /// (estimated statistics), the first (approximate) proxy, the time to exact, and
    /// FileSelect after a restart (from the cache), against the cube's size; CSV and a chart.
    Open(crate::bench::opening::Options),
    /// A host inside a memory cgroup whose limit is below the cube it serves: a synthetic FITS
    /// cube of `--shape`, every level streamed, stills at several levels; the host's peak
    /// memory, the cgroup's OOM kills and whether every request was answered. Needs root.
    Memory {
        /// Host command (as for `serve`); default this program's `serve`.
        #[arg(long = "host-command")]
        host: Option<String>,
        /// Where the cube is written once and kept.
        #[arg(long, default_value = "target/bench-memory")]
        work_dir: PathBuf,
        /// Shape of the synthetic radio cube, `XxYxZ` (the default is 6.4 GB of float32).
        #[arg(long, default_value = "1200x1200x1100")]
        shape: String,
        /// The cgroup's memory limit, MiB.
        #[arg(long, default_value_t = 1024)]
        limit_mib: u64,
        /// Stream the coarsest level, a middle one and a full-resolution crop instead of every
        /// level (the test suite's size).
        #[arg(long)]
        quick: bool,
    },
    /// FITS → HDF5 conversion: input MB/s and peak RSS of `cvol convert`, against a plain copy
    /// of the same file (read + write, the I/O floor).
    Convert {
        /// Cube shape `XxYxZ` (the default is 512³ float32, 512 MiB).
        #[arg(long, default_value = "512x512x512")]
        shape: String,
        /// Runs of each measurement; medians are reported.
        #[arg(long, default_value_t = 3)]
        repeat: usize,
        /// Where the synthetic input and outputs go (a temporary folder by default).
        #[arg(long)]
        work_dir: Option<PathBuf>,
        /// Append one CSV row per run here.
        #[arg(long)]
        csv: Option<PathBuf>,
        /// Convert this FITS file instead of a fresh synthetic one; when it does not exist, the
        /// synthetic cube is written there and kept for later runs.
        #[arg(long)]
        input: Option<PathBuf>,
    },
}

pub fn run(command: BenchCommand) -> Result<()> {
    match command {
        BenchCommand::Codec { files, out_dir, repeat, bricks } => {
            crate::bench::codec_rates::run(&files, &out_dir, repeat, bricks)
        }
        BenchCommand::Render {
            files,
            out_dir,
            repeat,
            shape,
            reference_step,
            no_vtk,
            renderers,
            quick,
            scenes,
        } => crate::bench::frames::run(crate::bench::frames::Options {
            files,
            out_dir,
            repeat,
            shape,
            reference_step,
            vtk: !no_vtk,
            renderers,
            quick,
            scenes,
        }),
        BenchCommand::Serve(options) => crate::bench::hosts::run(options),
        BenchCommand::Sharing(options) => crate::bench::sharing::run(options),
        BenchCommand::Client(options) => crate::bench::decoding::run(options),
        BenchCommand::Viewer(options) => crate::bench::viewer::run(options),
        BenchCommand::Open(options) => crate::bench::opening::run(options),
        BenchCommand::Memory { host, work_dir, shape, limit_mib, quick } => {
            bench_memory(host, &work_dir, &shape, limit_mib, !quick)
        }
        BenchCommand::Convert { shape, repeat, work_dir, csv, input } => {
            bench_convert(&shape, repeat, work_dir, csv, input)
        }
    }
}

fn bench_memory(
    host: Option<String>,
    work_dir: &Path,
    shape: &str,
    limit_mib: u64,
    every_level: bool,
) -> Result<()> {
    let shape = parse_shape(shape)?;
    std::fs::create_dir_all(work_dir)?;
    let name = format!("radio-{}x{}x{}.fits", shape.x, shape.y, shape.z);
    let path = work_dir.join(&name);
    if !path.exists() {
        println!("writing {} ({} MB) …", path.display(), shape.voxel_count() * 4 / 1_000_000);
        let partial = work_dir.join(format!("{name}.partial"));
        cube::synthetic::CubeSpec::radio(shape, 61)
            .write_fits(&partial, cube::fits_writer::FitsSpec::float32(vec![]))?;
        std::fs::rename(&partial, &path)?;
    }
    let size = std::fs::metadata(&path)?.len();
    let command: Vec<String> = match host {
        Some(command) => command.split_whitespace().map(String::from).collect(),
        None => vec![std::env::current_exe()?.to_string_lossy().into_owned(), "serve".into()],
    };
    println!(
        "serving {name} ({:.2} GiB) under a {limit_mib} MiB cgroup limit: {}, stills …",
        size as f64 / (1u64 << 30) as f64,
        if every_level { "every level" } else { "the coarsest, a middle level, a crop" }
    );
    let report = crate::bench::memory::serve_within(
        &command,
        work_dir,
        &name,
        limit_mib << 20,
        every_level,
    )?;
    println!(
        "{} requests answered, {} bricks, stills drawn at levels {:?}\nhost peak RSS {} MiB \
         (limit {limit_mib} MiB), cgroup peak charge {} MiB (page cache included), OOM kills {}, \
         {:.0} s",
        report.requests,
        report.bricks,
        report.stills,
        report.peak_rss >> 20,
        report.cgroup_peak.map_or("?".into(), |b| (b >> 20).to_string()),
        report.oom_kills,
        report.seconds
    );
    if report.oom_kills > 0 || report.peak_rss >= limit_mib << 20 {
        bail!("the host did not stay within the limit");
    }
    Ok(())
}

pub(crate) fn parse_shape(text: &str) -> Result<cube::Shape3> {
    let parts: Vec<usize> = text
        .split(['x', '×'])
        .map(|p| p.trim().parse::<usize>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("shape {text:?} is not XxYxZ"))?;
    match parts[..] {
        [x, y, z] if x > 0 && y > 0 && z > 0 => Ok(cube::Shape3::new(x, y, z)),
        _ => bail!("shape {text:?} is not XxYxZ with positive sizes"),
    }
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

/// The charts' colours, for every benchmark's chart.
pub(crate) const PALETTE: [plotters::style::RGBColor; 6] = [
    plotters::style::RGBColor(31, 119, 180),
    plotters::style::RGBColor(255, 127, 14),
    plotters::style::RGBColor(44, 160, 44),
    plotters::style::RGBColor(214, 39, 40),
    plotters::style::RGBColor(148, 103, 189),
    plotters::style::RGBColor(140, 86, 75),
];

/// Bars grouped by row (one group per row, labelled with its name), one bar per series.
pub(crate) fn grouped_bars<R>(
    path: &Path,
    caption: &str,
    unit: &str,
    rows: &[R],
    name: fn(&R) -> String,
    series: &[(&str, fn(&R) -> f64)],
) -> Result<()> {
    use plotters::prelude::*;
    let error = |e: &dyn std::fmt::Display| anyhow::anyhow!("{e}");
    let root = SVGBackend::new(path, (760, 400)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| error(&e))?;
    let top =
        rows.iter().flat_map(|r| series.iter().map(move |(_, f)| f(r))).fold(0.0, f64::max) * 1.3;
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, ("sans-serif", 15))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(0f64..rows.len() as f64, 0f64..top)
        .map_err(|e| error(&e))?;
    let names: Vec<String> = rows.iter().map(name).collect();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(rows.len() * 2 + 1)
        .x_label_formatter(&|x| {
            let index = x.floor() as usize;
            if (x - index as f64 - 0.5).abs() < 0.01 {
                names.get(index).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_desc(unit)
        .draw()
        .map_err(|e| error(&e))?;
    let width = 0.8 / series.len() as f64;
    for (s, (label, value)) in series.iter().enumerate() {
        let colour = PALETTE[s % PALETTE.len()];
        chart
            .draw_series(rows.iter().enumerate().map(|(i, r)| {
                let x0 = i as f64 + 0.1 + s as f64 * width;
                Rectangle::new([(x0, 0.0), (x0 + width * 0.9, value(r))], colour.filled())
            }))
            .map_err(|e| error(&e))?
            .label(*label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], colour.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| error(&e))?;
    root.present().map_err(|e| error(&e))?;
    Ok(())
}

/// A CSV field as RFC 4180 writes it: quoted when it holds a comma, a quote or a line break
/// (renderer names such as "llvmpipe (LLVM 15.0.6, 256 bits) (Gl, Cpu)" do).
pub(crate) fn csv_field(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_string()
    }
}

/// Writes a benchmark's CSV: `header` (its column names, comma-separated), then one line per
/// row, into `path`'s folder (made when missing).
pub(crate) fn write_csv_lines(
    path: &Path,
    header: &str,
    lines: impl IntoIterator<Item = String>,
) -> Result<()> {
    let mut text = format!("{header}\n");
    for line in lines {
        text.push_str(&line);
        text.push('\n');
    }
    if let Some(folder) = path.parent() {
        std::fs::create_dir_all(folder)
            .with_context(|| format!("creating {}", folder.display()))?;
    }
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// The median (the mean of the middle two for an even count; NaN for none), the one every
/// benchmark quotes.
pub(crate) fn median(values: &mut [f64]) -> f64 {
    values.sort_by(|a, b| a.total_cmp(b));
    let n = values.len();
    match n {
        0 => f64::NAN,
        _ if n % 2 == 1 => values[n / 2],
        _ => 0.5 * (values[n / 2 - 1] + values[n / 2]),
    }
}

fn bench_convert(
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
    let exe = std::env::current_exe()?;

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
        rows.push(format!(
            "{},{},{},{:.4},{:.1},{:.4},{}",
            shape.x,
            shape.y,
            shape.z,
            measured.seconds,
            measured.max_rss_kib as f64 / 1024.0,
            copy,
            output_bytes
        ));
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
        let new = !csv.exists();
        let mut file = std::fs::OpenOptions::new().create(true).append(true).open(&csv)?;
        if new {
            writeln!(file, "x,y,z,convert_seconds,convert_peak_rss_mib,copy_seconds,output_bytes")?;
        }
        for row in rows {
            writeln!(file, "{row}")?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn median_of_odd_even_and_empty_counts() {
        assert_eq!(super::median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(super::median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
        assert!(super::median(&mut []).is_nan());
    }

    #[test]
    fn csv_fields_with_commas_or_quotes_are_quoted() {
        assert_eq!(super::csv_field("plain"), "plain");
        assert_eq!(super::csv_field("llvmpipe (Gl, Cpu)"), "\"llvmpipe (Gl, Cpu)\"");
        assert_eq!(super::csv_field("a \"b\""), "\"a \"\"b\"\"\"");
    }

    #[test]
    fn a_csv_is_its_header_then_a_line_per_row_in_a_folder_made_for_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("new/run.csv");
        super::write_csv_lines(&path, "a,b", ["1,2".to_string(), "3,4".to_string()]).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "a,b\n1,2\n3,4\n");
    }
}
