//! carta-volume's benchmarks, what `cvol-bench …` runs: each prints its figures — medians of
//! repeated runs, next to a baseline measured in the same run — and writes CSV and charts
//! (`docs/benchmarks.md` records them with the commands that made them). One module per
//! benchmark: `codec_rates` (the brick codec), `codec_families` (ZFP against other error-bounded
//! codecs), `fits_lock` (the cfitsio lock), `proxy_quality` (what a codec's error looks like in
//! a frame), `convert` (FITS → HDF5), `decoding` (the browser client's decoder),
//! `ray_casters` (the ray casters against VTK), `movies` (a movie's frames and H.264 encoders), `hosts` (a host over loopback), `memory` (a host
//! in a memory cgroup), `opening` (big FITS cubes), `sharing` (stills of several sessions),
//! `slices` (Slice and Spectrum through FITS, IDIA HDF5 and a host's image),
//! `viewer` (the hybrid viewer in Chromium, on a link `throttle.rs` can slow). What they share is here once: the median and
//! shapes (this file), CSV rows (`table.rs`), charts (`chart.rs`);
//! the requests they send are the client crate's, shared with the conformance suite.
//!
//! The benchmarks drive hosts as separate processes (`cvol serve` by default: the `cvol` built
//! beside `cvol-bench`, see [`cvol`]); this crate links no host.

mod chart;
mod codec_families;
mod codec_rates;
mod convert;
mod decoding;
mod fits_lock;
mod host_images;
mod hosts;
mod memory;
mod movies;
mod opening;
mod proxy_quality;
mod ray_casters;
mod sharing;
mod slices;
mod table;
mod throttle;
mod viewer;

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Subcommand;

/// The benchmarks, as `cvol-bench` names them.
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
    /// The proxy as the user sees it: SSIM of frames drawn from cubes through ZFP and SZ3 at
    /// many bounds against the exact cube's, by payload bits per voxel.
    ProxyQuality {
        /// FITS or HDF5 cubes (a synthetic radio cube is always measured).
        files: Vec<PathBuf>,
        /// Where the CSV and chart go.
        #[arg(long, default_value = "docs/bench")]
        out_dir: PathBuf,
    },
    /// Error-bounded codec families at the same absolute bound τ = a·σ, brick by brick: ZFP's
    /// fixed accuracy (as given, and tuned to the bound) against SZ3, quantisation + zstd and a
    /// Lorenzo predictor + quantisation + zstd, on synthetic kinds and the cubes given (every
    /// brick); bits per voxel, worst and RMS error, speed; writes CSV and a chart.
    CodecFamilies {
        /// FITS or HDF5 cubes whose full-resolution bricks to add (all of them).
        files: Vec<PathBuf>,
        /// Where the CSV and chart go.
        #[arg(long, default_value = "docs/bench")]
        out_dir: PathBuf,
        /// Runs of each timing; medians are reported.
        #[arg(long, default_value_t = 3)]
        repeat: usize,
        /// Synthetic 64³ bricks per kind.
        #[arg(long, default_value_t = 8)]
        bricks: usize,
        /// The bounds, in units of the data's robust noise σ.
        #[arg(long, value_delimiter = ',', default_value = "1,0.25")]
        sigmas: Vec<f64>,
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
        /// Frame size of the scenes (not of the size sweep), `WIDTHxHEIGHT`.
        #[arg(long, default_value = "1024x1024")]
        frame: String,
        /// `VARIABLE=VALUE`: every timed frame is drawn again with this environment variable
        /// set (a renderer's knob, e.g. `CVOL_CPU_SPANS=off`) and both medians are printed, so
        /// that a lever's gain is measured frame for frame in one process.
        #[arg(long)]
        alternate: Option<String>,
    },
    /// A host over loopback, as a client sees it: Volume latency to the last brick decoded
    /// (host caches cold and warm), Image reply against the frame's own time, small-message
    /// round trips, and a soak of concurrent sessions with the host's memory sampled; writes
    /// CSV, a run log and a memory chart.
    Serve(hosts::Options),
    /// An image read through the host (CARTA's OPEN_FILE; casacore in the CARTA-shaped host)
    /// against the same cube read by the plugin itself: FileSelect, the coarsest level, the
    /// full resolution and a still, medians and ratios; writes CSV and a chart.
    HostImages(host_images::Options),
    /// Whether a small still waits for other sessions' large ones: its reply time with 0, 1
    /// and 4 large stills drawing in other sessions, and a large frame cancelled by the next
    /// request; writes CSV and a chart.
    Sharing(sharing::Options),
    /// The browser client's brick decoding: the WebAssembly decoder in Node and in headless
    /// Chromium (main thread, and pools of 1 and 2 workers) against native libzfp on one
    /// thread, on the payloads `cvol serve` sends for the demo cube and the cubes given; writes
    /// CSV and a chart.
    Client(decoding::Options),
    /// The hybrid viewer in headless Chromium against `cvol serve`, driven as a user would
    /// (open, drag, pause, repeat): navigation to the first proxy frame, proxy frame times
    /// while dragging, each still's request to on screen against the server's time, bytes per
    /// session minute; writes CSV and a chart.
    Viewer(viewer::Options),
    /// Big FITS cubes opened through `cvol serve` with a cold page cache: FileSelect
    /// (estimated statistics), the first (approximate) proxy, the time to exact, and
    /// FileSelect after a restart (from the cache), against the cube's size; CSV and a chart.
    Open(opening::Options),
    /// A host inside a memory cgroup whose limit is below the cube it serves: a synthetic FITS
    /// cube of `--shape`, every level streamed, stills at several levels; the host's peak
    /// memory, the cgroup's OOM kills and whether every request was answered. Needs root.
    Memory {
        /// Host command (as for `serve`); default `cvol serve`.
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
    /// The process-wide cfitsio lock: two FITS files read brick by brick at once with every
    /// cfitsio call under one lock and with each file's own lock, against one file alone;
    /// medians and ratios; writes CSV.
    FitsLock {
        /// Shape of each synthetic radio cube, `XxYxZ`.
        #[arg(long, default_value = "384x384x256")]
        shape: String,
        /// Rounds of each mode (interleaved); medians are reported.
        #[arg(long, default_value_t = 7)]
        repeat: usize,
        /// Where the CSV goes.
        #[arg(long, default_value = "docs/bench")]
        out_dir: PathBuf,
    },
    /// Slice and Spectrum: slices (XY, XZ, YZ, an oblique cut; 512² and 1024²) through FITS,
    /// IDIA HDF5 and a host's image, cold and warm, against a plain read of the bricks they
    /// need; spectra (a column, a 50 × 50 box) through a big cube as FITS and IDIA HDF5 with
    /// and without SwizzledData; medians; writes CSV.
    Slices {
        /// Shape of the slices' radio cube, `XxYxZ`.
        #[arg(long, default_value = "512x512x256")]
        shape: String,
        /// Shape of the spectra's big cube (the default is 2 GiB of float32).
        #[arg(long, default_value = "1024x1024x512")]
        big_shape: String,
        /// Runs of each case; medians are reported.
        #[arg(long, default_value_t = 5)]
        repeat: usize,
        /// Where the cubes are written (kept for the next run); default a temporary folder.
        #[arg(long)]
        work_dir: Option<PathBuf>,
        /// Where the CSV goes.
        #[arg(long, default_value = "docs/bench")]
        out_dir: PathBuf,
    },
    /// Movies: the frames of an orbit drawn as stills, encoded by the linked OpenH264 and by
    /// libx264 through ffmpeg: ms per frame against the draw, Mbit/s, SSIM of every frame.
    Movie {
        /// A cube (default: the demo galaxy, 250×230×120).
        file: Option<PathBuf>,
        /// Frames of the orbit.
        #[arg(long, default_value_t = 60)]
        frames: u32,
        /// Frame size, `WIDTHxHEIGHT` (even sides).
        #[arg(long, default_value = "1024x768")]
        size: String,
        /// Where the CSV goes.
        #[arg(long, default_value = "docs/bench")]
        out_dir: PathBuf,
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

/// Runs one benchmark.
pub fn run(command: BenchCommand) -> Result<()> {
    match command {
        BenchCommand::Codec { files, out_dir, repeat, bricks } => {
            crate::codec_rates::run(&files, &out_dir, repeat, bricks)
        }
        BenchCommand::ProxyQuality { files, out_dir } => {
            crate::proxy_quality::run(&files, &out_dir)
        }
        BenchCommand::CodecFamilies { files, out_dir, repeat, bricks, sigmas } => {
            crate::codec_families::run(&files, &out_dir, repeat, bricks, &sigmas)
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
            frame,
            alternate,
        } => crate::ray_casters::run(crate::ray_casters::Options {
            files,
            out_dir,
            repeat,
            shape,
            reference_step,
            vtk: !no_vtk,
            renderers,
            quick,
            scenes,
            frame: crate::parse_size(&frame)?,
            alternate: alternate
                .map(|pair| match pair.split_once('=') {
                    Some((variable, value)) if !variable.is_empty() => {
                        Ok((variable.to_owned(), value.to_owned()))
                    }
                    _ => anyhow::bail!("--alternate wants VARIABLE=VALUE, not {pair:?}"),
                })
                .transpose()?,
        }),
        BenchCommand::Movie { file, frames, size, out_dir } => {
            let (width, height) = parse_size(&size)?;
            crate::movies::run(crate::movies::Options {
                file,
                frames,
                size: (width, height),
                out_dir,
            })
        }
        BenchCommand::Serve(options) => crate::hosts::run(options),
        BenchCommand::Sharing(options) => crate::sharing::run(options),
        BenchCommand::HostImages(options) => crate::host_images::run(options),
        BenchCommand::Client(options) => crate::decoding::run(options),
        BenchCommand::Viewer(options) => crate::viewer::run(options),
        BenchCommand::Open(options) => crate::opening::run(options),
        BenchCommand::Memory { host, work_dir, shape, limit_mib, quick } => {
            memory::run(host, &work_dir, &shape, limit_mib, !quick)
        }
        BenchCommand::FitsLock { shape, repeat, out_dir } => {
            fits_lock::run(&shape, repeat, &out_dir)
        }
        BenchCommand::Slices { shape, big_shape, repeat, work_dir, out_dir } => {
            slices::run(&shape, &big_shape, repeat, work_dir, &out_dir)
        }
        BenchCommand::Convert { shape, repeat, work_dir, csv, input } => {
            convert::run(&shape, repeat, work_dir, csv, input)
        }
    }
}

/// The `cvol` the benchmarks drive and start as their host: `$CVOL` when set, else the one
/// built beside this program (`cargo build --release -p carta-volume-cli -p carta-volume-bench`
/// puts both in `target/release`).
pub(crate) fn cvol() -> Result<PathBuf> {
    if let Some(path) = std::env::var_os("CVOL") {
        return Ok(PathBuf::from(path));
    }
    let here = std::env::current_exe().context("this program's path")?;
    let beside = here.with_file_name("cvol");
    if !beside.is_file() {
        bail!(
            "no cvol beside {} (cargo build --release -p carta-volume-cli), nor CVOL set",
            here.display()
        );
    }
    Ok(beside)
}

/// Writes the demo cube into `dir` with `cvol demo` (what `cvol demo --out DIR`
/// writes), so that a benchmark serves the cube users see first.
pub(crate) fn write_demo(dir: &std::path::Path) -> Result<()> {
    let status = std::process::Command::new(crate::cvol()?)
        .arg("demo")
        .arg("--out")
        .arg(dir)
        .stdout(std::process::Stdio::null())
        .status()
        .context("starting `cvol demo`")?;
    if !status.success() {
        bail!("`cvol demo --out {}` failed ({status})", dir.display());
    }
    Ok(())
}

/// A frame size, `WIDTHxHEIGHT`.
pub(crate) fn parse_size(text: &str) -> Result<(u32, u32)> {
    text.split_once('x')
        .and_then(|(w, h)| Some((w.parse().ok()?, h.parse().ok()?)))
        .filter(|&(w, h): &(u32, u32)| w > 0 && h > 0)
        .with_context(|| format!("size {text:?} is not WIDTHxHEIGHT"))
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

#[cfg(test)]
mod tests {
    #[test]
    fn median_of_odd_even_and_empty_counts() {
        assert_eq!(super::median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(super::median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
        assert!(super::median(&mut []).is_nan());
    }
}
