//! `cvol-bench host-images`: an image read through the host (CARTA's OPEN_FILE, casacore in the
//! CARTA-shaped host, registered with the plugin by file id) against the same cube read by the
//! plugin's own reader (FileSelect by path), in one host process per repetition. Per cube and
//! source: FileSelect (with OPEN_FILE for the host's), the coarsest level streamed, the full
//! resolution streamed, and a 512² noise-threshold still; medians, and each host source's ratio
//! to the plugin's. Sources: the FITS file by path (the baseline), the same FITS file read by
//! casacore, and a CASA image of it read by casacore. Their order rotates between repetitions,
//! and every file is read once before, so the page cache favours none. Then, in this process,
//! the interface alone: every full-resolution brick and the coarsest level read from a cube on
//! the FITS file, and from a cube on a `HostImage` whose reads are the same reader's — what the
//! host interface itself adds, without casacore.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use client::{carta, requests, Client, HostProcess};
use serde_json::{json, Value};

#[derive(clap::Args)]
pub struct Options {
    /// FITS cubes to add to the synthetic one (copied into the work folder).
    pub files: Vec<PathBuf>,
    /// The CARTA-shaped host (`cmake --build build` makes it), with its arguments.
    #[arg(long = "host-command", default_value = "build/cpp/carta-shaped-host --threads 2")]
    pub host: String,
    /// Repetitions (a fresh host each); medians are reported.
    #[arg(long, default_value_t = 5)]
    pub repeat: usize,
    /// Shape of the synthetic radio cube, `XxYxZ`.
    #[arg(long, default_value = "256x256x128")]
    pub shape: String,
    /// Where the cubes and their CASA images are written once and kept.
    #[arg(long, default_value = "target/bench-host-images")]
    pub work_dir: PathBuf,
    /// Where the CSV and chart go.
    #[arg(long, default_value = "docs/bench")]
    pub out_dir: PathBuf,
}

/// A host image whose reads are the plugin's own FITS reader: the interface without casacore.
struct ReaderImage(cube::Cube);

impl cube::HostImage for ReaderImage {
    fn info(&self) -> cube::HostImageInfo {
        let shape = self.0.shape();
        cube::HostImageInfo {
            name: format!("{} (host)", self.0.path().display()),
            shape: [shape.x, shape.y, shape.z],
            header: Vec::new(),
        }
    }

    fn read(&self, region: &cube::Region, out: &mut [f32]) -> std::result::Result<(), String> {
        let values = self.0.read_region(cube::Level::FULL, region).map_err(|e| e.to_string())?;
        out.copy_from_slice(values.as_slice().ok_or("not contiguous")?);
        Ok(())
    }
}

/// Milliseconds to read every full-resolution brick of `cube` (no cache), and its coarsest
/// level whole.
fn read_times(cube: &cube::Cube) -> Result<[f64; 2]> {
    let started = Instant::now();
    let grid = cube.grid(cube::Level::FULL)?;
    for id in 0..grid.brick_count() {
        cube.read_brick(cube::Level::FULL, cube::BrickId(id as u32))?;
    }
    let bricks_ms = started.elapsed().as_secs_f64() * 1e3;
    let started = Instant::now();
    let coarsest = cube.ladder().coarsest();
    cube.read_region(coarsest, &coarsest.shape(cube.shape()).full_region())?;
    Ok([bricks_ms, started.elapsed().as_secs_f64() * 1e3])
}

/// The interface alone, in this process: the plugin's reader directly and through a host image.
fn interface_only(fits: &Path, repeat: usize) -> Result<[[f64; 2]; 2]> {
    let mut times = [[Vec::new(), Vec::new()], [Vec::new(), Vec::new()]];
    for repetition in 0..repeat {
        for turn in 0..2 {
            let through_host = (turn + repetition) % 2 == 1;
            let cube = if through_host {
                let image = std::sync::Arc::new(ReaderImage(cube::Cube::open(fits)?));
                cube::Cube::from_host(image)?.0
            } else {
                cube::Cube::open(fits)?
            };
            let measured = read_times(&cube)?;
            for (step, ms) in measured.into_iter().enumerate() {
                times[usize::from(through_host)][step].push(ms);
            }
        }
    }
    let mut medians = [[0.0; 2]; 2];
    for source in 0..2 {
        for step in 0..2 {
            medians[source][step] = median(&mut times[source][step]);
        }
    }
    Ok(medians)
}

const SOURCES: [&str; 3] =
    ["plugin reads the FITS file", "host reads the FITS file", "host reads a CASA image"];
const STEPS: [&str; 4] = ["FileSelect", "coarsest level", "full resolution", "still 512²"];

/// A row of `host_images.csv`.
#[derive(serde::Serialize)]
struct HostImagesCsv {
    cube: String,
    step: &'static str,
    source: &'static str,
    #[serde(serialize_with = "crate::table::fixed::<1, _>")]
    median_ms: f64,
    #[serde(serialize_with = "crate::table::fixed::<2, _>")]
    ratio_to_plugin: f64,
}

/// One source's timings in one repetition, per step.
fn measure(
    client: &mut Client,
    source: usize,
    fits: &str,
    casa: &str,
    id: i32,
) -> Result<[f64; 4]> {
    let started = Instant::now();
    let select = match source {
        0 => requests::file_select(fits, 1),
        _ => {
            let file = if source == 1 { fits } else { casa };
            client.send_binary(carta::open_file(2, "", file, id))?;
            let ack = carta::receive_open_file_ack(client)?;
            if !ack.success {
                bail!("OPEN_FILE of {file}: {}", ack.message);
            }
            json!({"type": "FileSelect", "file_id": id, "request_id": 1})
        }
    };
    client.send(&select)?;
    let description = client.expect("BigFileDimensions")?.json;
    let select_ms = started.elapsed().as_secs_f64() * 1e3;
    let with_id = |mut request: Value| {
        if source > 0 {
            request["file_id"] = json!(id);
        }
        request
    };
    let mut stream = |level: &Value| -> Result<f64> {
        let started = Instant::now();
        client.send(&with_id(requests::volume_of_level(3, level, true)))?;
        client.expect("VolumeDone")?;
        Ok(started.elapsed().as_secs_f64() * 1e3)
    };
    let coarsest_ms = stream(&description["coarsest"])?;
    let full_ms = stream(&json!({"xy": 1, "z": 1}))?;
    let started = Instant::now();
    client.send(&with_id(requests::three_quarter_view(4, (512, 512), &description, 30.0, 3.0)))?;
    client.expect("Image")?;
    let still_ms = started.elapsed().as_secs_f64() * 1e3;
    Ok([select_ms, coarsest_ms, full_ms, still_ms])
}

fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// The folder of one cube: `NAME.fits` and its CASA image `NAME.image`.
fn prepare(work: &Path, name: &str, source: Option<&Path>, shape: cube::Shape3) -> Result<PathBuf> {
    let folder = work.join(name);
    let fits = folder.join(format!("{name}.fits"));
    if !fits.exists() {
        std::fs::create_dir_all(&folder)?;
        let partial = folder.join(format!("{name}.fits.partial"));
        match source {
            Some(path) => {
                std::fs::copy(path, &partial)
                    .with_context(|| format!("copying {}", path.display()))?;
            }
            None => cube::synthetic::CubeSpec::radio(shape, 23)
                .write_fits(&partial, cube::fits_writer::FitsSpec::float32(vec![]))?,
        }
        std::fs::rename(&partial, &fits)?;
    }
    carta::write_casa_image(&folder, &format!("{name}.fits"), &format!("{name}.image"))?;
    Ok(folder)
}

pub fn run(options: Options) -> Result<()> {
    let shape = crate::parse_shape(&options.shape)?;
    std::fs::create_dir_all(&options.work_dir)?;
    let work = options.work_dir.canonicalize()?;
    let command: Vec<String> = options.host.split_whitespace().map(String::from).collect();
    if command.is_empty() || !Path::new(&command[0]).exists() {
        bail!(
            "{}: no such host (cmake --build build makes build/cpp/carta-shaped-host)",
            options.host
        );
    }
    let mut cubes = vec![(format!("radio-{}x{}x{}", shape.x, shape.y, shape.z), None)];
    for file in &options.files {
        let stem = file.file_stem().context("a file name")?.to_string_lossy().replace('.', "_");
        cubes.push((stem, Some(file.clone())));
    }
    let mut rows = Vec::new();
    let mut table: Vec<(String, &'static str, [f64; 3])> = Vec::new();
    for (name, source) in &cubes {
        let folder = prepare(&work, name, source.as_deref(), shape)?;
        let (fits, casa) = (format!("{name}.fits"), format!("{name}.image"));
        // Each file read once so the page cache holds all of them.
        for entry in std::fs::read_dir(&folder)?.flatten() {
            if entry.path().is_file() {
                std::fs::read(entry.path())?;
            }
        }
        let mut times = vec![vec![Vec::new(); STEPS.len()]; SOURCES.len()];
        for repetition in 0..options.repeat {
            let host = HostProcess::start(&command, &folder)?;
            let mut client = Client::connect(&host.url)?;
            client.pass_over_host_frames();
            for turn in 0..SOURCES.len() {
                let source = (turn + repetition) % SOURCES.len();
                let measured = measure(&mut client, source, &fits, &casa, source as i32 + 10)
                    .with_context(|| format!("{name}, {}", SOURCES[source]))?;
                for (step, ms) in measured.into_iter().enumerate() {
                    times[source][step].push(ms);
                }
            }
            drop(client);
            host.stop()?;
        }
        let interface = interface_only(&folder.join(&fits), options.repeat)?;
        for (step, step_name) in
            ["bricks read (in process)", "coarsest read (in process)"].into_iter().enumerate()
        {
            let [direct, through] = [interface[0][step], interface[1][step]];
            println!(
                "{name:<28} {step_name:<27} the plugin's reader {direct:>8.1} ms · the same reader through HostImage {through:>8.1} ms ({:.2}×)",
                through / direct
            );
            for (source, ms) in [
                ("plugin reads the FITS file", direct),
                ("HostImage over the plugin's reader", through),
            ] {
                rows.push(HostImagesCsv {
                    cube: name.clone(),
                    step: step_name,
                    source,
                    median_ms: ms,
                    ratio_to_plugin: ms / direct,
                });
            }
        }
        for (step, step_name) in STEPS.iter().enumerate() {
            let medians: Vec<f64> =
                (0..SOURCES.len()).map(|s| median(&mut times[s][step])).collect();
            for (source, source_name) in SOURCES.iter().enumerate() {
                rows.push(HostImagesCsv {
                    cube: name.clone(),
                    step: step_name,
                    source: source_name,
                    median_ms: medians[source],
                    ratio_to_plugin: medians[source] / medians[0],
                });
            }
            println!(
                "{name:<28} {step_name:<16} plugin {:>8.1} ms · host, FITS {:>8.1} ms ({:.2}×) · host, CASA image {:>8.1} ms ({:.2}×)",
                medians[0],
                medians[1],
                medians[1] / medians[0],
                medians[2],
                medians[2] / medians[0]
            );
            table.push((name.clone(), step_name, [medians[0], medians[1], medians[2]]));
        }
    }
    crate::table::write(&options.out_dir.join("host_images.csv"), rows)?;
    crate::chart::grouped_bars(
        &options.out_dir.join("host_images.svg"),
        "read through the host (casacore) against the plugin's reader, ratio of medians",
        "× the plugin's time",
        &table,
        |(cube, step, _)| format!("{cube}: {step}"),
        &[
            ("host reads the FITS file", |(_, _, m)| m[1] / m[0]),
            ("host reads a CASA image", |(_, _, m)| m[2] / m[0]),
        ],
    )?;
    println!("wrote host_images.csv and host_images.svg to {}", options.out_dir.display());
    Ok(())
}
