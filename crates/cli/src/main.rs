//! `cvol`: the carta-volume command line — convert, info, demo, render and serve (the standalone
//! host, `crates/server`): what users run. It links no test code and no benchmark; those are
//! `cvol-bench` (`crates/bench`), which drives this program as its host.

mod info;
mod render_command;

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "cvol",
    version,
    about = "carta-volume: serve, convert and inspect spectral-line cubes"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Convert a FITS cube to IDIA HDF5 (what CARTA opens) with the 3-D pyramid.
    Convert {
        /// Input FITS file (.fits, .fits.gz; data in the primary HDU or the first image extension).
        input: PathBuf,
        /// Output HDF5 file; written under a temporary name and renamed when complete.
        output: PathBuf,
        /// Input held in memory per step, in MiB.
        #[arg(long, default_value_t = 16)]
        budget_mib: usize,
        /// Replace the output if it exists.
        #[arg(long)]
        force: bool,
        /// Where `cvol serve` keeps what it computes from FITS files (as its --cache-dir): the
        /// input's statistics and coarsest level are left there too, so that serving the FITS
        /// file itself opens at once. `none` leaves nothing.
        #[arg(long)]
        cache_dir: Option<PathBuf>,
    },
    /// Print a cube's shape, axes, statistics and levels.
    Info {
        /// A FITS or HDF5 file.
        file: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Write the browser client (`VolumeView`, `CvolClient`, the WebAssembly decoder) as an npm
    /// package folder, for a frontend to pack and install (docs/integrating-with-carta-frontend.md).
    ClientPackage {
        /// The folder to write (`package.json`, `cvol/`, README).
        out: PathBuf,
    },
    /// Write the demo cube (a synthetic rotating disk galaxy with noise and NaN blanking) as
    /// FITS, convert it, and describe the result.
    Demo {
        /// Folder to write `demo-galaxy.fits` and `demo-galaxy.hdf5` into.
        #[arg(long, default_value = "demo")]
        out: PathBuf,
    },
    /// Render one frame of a cube on the GPU, as an Image request (JSON) describes it.
    Render {
        /// A FITS or HDF5 cube.
        file: PathBuf,
        /// The Image request (the JSON object the protocol carries); without it, a
        /// three-quarter view with a transfer function from the cube's statistics.
        #[arg(long)]
        request: Option<PathBuf>,
        /// Output image, `.png` or `.jpg`.
        #[arg(long)]
        out: PathBuf,
        /// Frame size without `--request`, `WIDTHxHEIGHT`.
        #[arg(long, default_value = "800x600")]
        size: String,
    },
    /// A movie of a cube: the Image request's view turned about its up axis (`--orbit`) or
    /// along key cameras (`--path`), every frame drawn as a still, as H.264 in MP4.
    Movie {
        /// A FITS or HDF5 cube.
        file: PathBuf,
        /// The first frame's view: an Image request (JSON), its size even on both sides.
        #[arg(long)]
        request: PathBuf,
        /// Degrees the camera turns over the movie, about the view-up axis through the focal point.
        #[arg(long, conflicts_with = "path")]
        orbit: Option<f64>,
        /// A JSON list of key cameras (at least two, as the Image request's `camera`), passed
        /// through at even pace.
        #[arg(long)]
        path: Option<PathBuf>,
        /// Frames (1 to 3600).
        #[arg(long)]
        frames: u32,
        /// Frames per second of the file.
        #[arg(long, default_value_t = 30)]
        fps: u32,
        /// A source finder's mask beside the cube, for a request with `mask`.
        #[arg(long)]
        mask: Option<PathBuf>,
        /// The movie, `.mp4`.
        #[arg(long)]
        out: PathBuf,
    },
    /// Serve a folder of cubes over WebSocket (the standalone host); with no folder, a demo
    /// cube (a rotating disk galaxy with noise and NaN blanking) generated at start-up.
    Serve {
        /// Folder to serve (its subfolders are browsable; nothing outside it is reachable).
        dir: Option<PathBuf>,
        /// Address to bind.
        #[arg(long, default_value = "127.0.0.1")]
        host: std::net::IpAddr,
        /// Port (0: any free port).
        #[arg(long, default_value_t = 9000)]
        port: u16,
        /// Worker threads (0: one per core, at least 8).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Memory the host may use, MiB; the brick cache and the renderer's textures are sized
        /// from it. Default: the memory limit of the host's cgroup, if it has one.
        #[arg(long)]
        memory_mb: Option<u64>,
        /// What draws stills: `auto` (wgpu on a hardware GPU, else the CPU ray caster), `cpu`
        /// or `gpu` (wgpu on any adapter, Mesa's software ones included).
        #[arg(long, default_value = "auto")]
        renderer: render::RendererChoice,
        /// Most samples one Image may take (pixels × samples along the longest ray); a frame
        /// estimated above it is refused with limit_exceeded.
        #[arg(long, default_value_t = protocol::Limits::default().max_frame_samples)]
        max_frame_samples: u64,
        /// Browser pages of this origin may connect too (e.g. `http://localhost:3000`, a
        /// frontend's dev server); repeatable. The host's own page always may.
        #[arg(long = "allow-origin", value_name = "ORIGIN")]
        allow_origins: Vec<String>,
        /// The token clients must present (`?token=` or `Authorization: Bearer`); implies
        /// --require-token. Default: a random one when a token is required.
        #[arg(long)]
        token: Option<String>,
        /// Require a token on loopback too (beyond loopback it always is).
        #[arg(long)]
        require_token: bool,
        /// Where exact statistics and coarsest levels computed from FITS files are kept
        /// between runs. Default: `$XDG_CACHE_HOME/carta-volume` (or `~/.cache/carta-volume`);
        /// `none` keeps nothing.
        #[arg(long)]
        cache_dir: Option<PathBuf>,
        /// FITS files at least this many MiB open at once with estimated statistics and an
        /// approximate coarsest level, the exact ones following from a background pass.
        #[arg(long, default_value_t = protocol::Config::new("").estimate_above_bytes >> 20)]
        estimate_above_mib: u64,
    },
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
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("cvol: {error:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Convert { input, output, budget_mib, force, cache_dir } => {
            let cache = match cache_dir {
                Some(dir) if dir.as_os_str() == "none" => None,
                Some(dir) => Some(dir),
                None => default_cache_dir(),
            };
            let before = cube::DerivedCache::snapshot(&input);
            convert(input.clone(), output.clone(), budget_mib, force)?;
            if let (Some(dir), Some(before)) = (cache, before) {
                // Not fatal: the conversion is done; only a later open of the FITS file waits.
                if let Err(error) = keep_for_serving(&input, &before, &output, &dir) {
                    eprintln!("note: nothing kept in {}: {error:#}", dir.display());
                }
            }
            Ok(())
        }
        Command::Info { file, json } => info::print(&file, json),
        Command::ClientPackage { out } => web::write_package(&out)
            .with_context(|| format!("writing the client package to {}", out.display())),
        Command::Demo { out } => demo(&out),
        Command::Render { file, request, out, size } => {
            let (width, height) = size
                .split_once(['x', '×'])
                .and_then(|(w, h)| Some((w.parse().ok()?, h.parse().ok()?)))
                .with_context(|| format!("--size {size:?} is not WIDTHxHEIGHT"))?;
            render_command::run(&file, request.as_deref(), &out, (width, height))
        }
        Command::Movie { file, request, orbit, path, frames, fps, mask, out } => {
            let camera_path = path.as_deref();
            movie(&file, &request, (orbit, camera_path), frames, fps, mask.as_deref(), &out)
        }
        Command::Serve {
            dir,
            host,
            port,
            threads,
            memory_mb,
            renderer,
            max_frame_samples,
            allow_origins,
            token,
            require_token,
            cache_dir,
            estimate_above_mib,
        } => {
            let mut config = protocol::Config::new("");
            config.worker_threads = threads;
            config.estimate_above_bytes = estimate_above_mib << 20;
            config.derived_cache_dir = match cache_dir {
                Some(dir) if dir.as_os_str() == "none" => None,
                Some(dir) => Some(dir),
                None => default_cache_dir(),
            };
            config.renderer = renderer;
            config.limits.max_frame_samples = max_frame_samples;
            let token = match token {
                Some(token) if token.trim().is_empty() => anyhow::bail!("--token is empty"),
                Some(token) => Some(token),
                None if server::access::token_required(host, require_token) => {
                    Some(server::access::random_token().context("generating a token")?)
                }
                None => None,
            };
            let access = server::Access::new(host, token, &allow_origins);
            serve(
                dir,
                host,
                port,
                config,
                memory_mb.map(|mib| mib << 20).or_else(cgroup_memory_limit),
                access,
            )
        }
    }
}

/// Leaves the statistics and coarsest level a conversion wrote into `output` in the cache
/// folder `dir`, filed for `input` as it was before (`before`): what `cvol serve`'s exact pass
/// would compute from the FITS file, which then opens at once.
fn keep_for_serving(
    input: &Path,
    before: &cube::Identity,
    output: &Path,
    dir: &Path,
) -> Result<()> {
    let converted = cube::Cube::open(output)?;
    let statistics = converted.statistics()?.clone();
    let level = converted.ladder().coarsest();
    let values = converted.read_region(level, &level.shape(converted.shape()).full_region())?;
    let cache = cube::DerivedCache::new(dir, protocol::Config::new("").derived_cache_bytes);
    cache.store(input, before, &cube::Derived { statistics, level, values })?;
    Ok(())
}

/// `$XDG_CACHE_HOME/carta-volume`, else `~/.cache/carta-volume` (the XDG default).
/// `cvol movie`: the Movie request the options make, written by the protocol's movie handler.
fn movie(
    file: &Path,
    request: &Path,
    (orbit, path): (Option<f64>, Option<&Path>),
    frames: u32,
    fps: u32,
    mask: Option<&Path>,
    out: &Path,
) -> Result<()> {
    if out.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref()
        != Some("mp4")
    {
        bail!("{}: the movie's file must end in .mp4", out.display());
    }
    let read = |path: &Path| -> Result<serde_json::Value> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))
    };
    let mut movie = serde_json::json!({"type": "Movie", "request": read(request)?, "frames": frames, "fps": fps});
    if let Some(degrees) = orbit {
        movie["orbit"] = degrees.into();
    }
    if let Some(path) = path {
        movie["path"] = read(path)?;
    }
    let protocol::Request::Movie(movie) = protocol::messages::parse(&movie.to_string())
        .map_err(|failure| anyhow::anyhow!("{}", failure.error.message))?
    else {
        unreachable!("a Movie request parses as one");
    };
    let folder = file.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let mut config = protocol::Config::new(folder);
    config.derived_cache_dir = default_cache_dir();
    let service = protocol::Service::new(config)?;
    let started = std::time::Instant::now();
    let terminal = std::io::stderr().is_terminal();
    let mut progress = |frame: u32, frames: u32| {
        if terminal {
            eprint!("\rframe {frame} of {frames}");
        }
    };
    let header = protocol::movie_file(&service, file, mask, &movie, out, &mut progress)
        .map_err(|error| anyhow::anyhow!("{}", error.message))?;
    if terminal {
        eprintln!();
    }
    println!(
        "{}: {} frames of {}×{} at {} per second, {:.1} MB ({:.2} Mbit/s of video); {:.0} ms per frame drawn, {:.0} ms encoded; {:.1} s",
        out.display(),
        header.frames,
        header.width,
        header.height,
        header.fps,
        header.bytes as f64 / 1e6,
        header.bytes as f64 * 8.0 / 1e6 / (header.frames as f64 / header.fps as f64),
        header.frame_ms,
        header.encode_ms,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

fn default_cache_dir() -> Option<PathBuf> {
    let base = std::env::var_os("XDG_CACHE_HOME")
        .filter(|dir| !dir.is_empty())
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|home| PathBuf::from(home).join(".cache")))?;
    Some(base.join("carta-volume"))
}

fn convert(input: PathBuf, output: PathBuf, budget_mib: usize, force: bool) -> Result<()> {
    keep_freed_memory_for_reuse();
    if output.exists() && !force {
        anyhow::bail!("{}: already exists (use --force to replace it)", output.display());
    }
    let bar = std::io::stderr().is_terminal().then(|| {
        let bar = indicatif::ProgressBar::new(1000);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{msg:>9} [{bar:40}] {percent:>3}% {elapsed}")
                .expect("a valid template")
                .progress_chars("=> "),
        );
        bar
    });
    let progress_bar = bar.clone();
    let options = cube::ConvertOptions {
        budget_bytes: budget_mib.max(1) << 20,
        progress: Some(Box::new(move |fraction, phase| {
            if let Some(bar) = &progress_bar {
                bar.set_message(phase.to_string());
                bar.set_position((fraction * 1000.0) as u64);
            }
        })),
    };
    let report = cube::convert(&input, &output, &options)
        .with_context(|| format!("converting {}", input.display()))?;
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    for note in &report.notes {
        eprintln!("note: {note}");
    }
    let seconds = report.elapsed.as_secs_f64();
    println!(
        "{} -> {}: {} cube, {} pyramid levels, XY mipmaps {:?}, {:.1} MB in {:.2} s ({:.0} MB/s)",
        input.display(),
        output.display(),
        report.shape,
        report.levels.len(),
        report.mipmaps,
        report.input_bytes as f64 / 1e6,
        seconds,
        report.input_bytes as f64 / 1e6 / seconds.max(1e-9),
    );
    Ok(())
}

/// The demo cube's shape: not a multiple of 4 or 64 on any axis, as real cubes are not.
pub const DEMO_SHAPE: cube::Shape3 = cube::Shape3::new(250, 230, 120);

pub(crate) fn demo(out: &std::path::Path) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let fits = out.join("demo-galaxy.fits");
    let hdf5 = out.join("demo-galaxy.hdf5");
    cube::synthetic::CubeSpec::disk_galaxy(DEMO_SHAPE, 2021)
        .write_fits(&fits, cube::fits_writer::FitsSpec::float32(vec![]))
        .with_context(|| format!("writing {}", fits.display()))?;
    let _ = std::fs::remove_file(&hdf5);
    convert(fits, hdf5.clone(), 16, true)?;
    info::print(&hdf5, false)
}

/// The memory limit of this process's cgroup (v2 `memory.max`, or v1 `memory.limit_in_bytes`),
/// when one is set.
fn cgroup_memory_limit() -> Option<u64> {
    let membership = std::fs::read_to_string("/proc/self/cgroup").ok()?;
    for line in membership.lines() {
        let mut fields = line.splitn(3, ':');
        let (_, controllers, path) = (fields.next()?, fields.next()?, fields.next()?);
        let file = match controllers {
            "" => format!("/sys/fs/cgroup{path}/memory.max"),
            list if list.split(',').any(|c| c == "memory") => {
                format!("/sys/fs/cgroup/memory{path}/memory.limit_in_bytes")
            }
            _ => continue,
        };
        // "max", or v1's "no limit" (a page-rounded i64::MAX), mean none.
        match std::fs::read_to_string(file).ok()?.trim().parse::<u64>() {
            Ok(bytes) if bytes < 1 << 60 => return Some(bytes),
            _ => continue,
        }
    }
    None
}

fn serve(
    dir: Option<PathBuf>,
    host: std::net::IpAddr,
    port: u16,
    mut config: protocol::Config,
    memory_bytes: Option<u64>,
    access: server::Access,
) -> Result<()> {
    // Before any thread exists, so that every thread leaves SIGINT/SIGTERM to the server's.
    server::block_stop_signals();
    let demo_dir;
    let demo = dir.is_none();
    let root = match dir {
        Some(dir) => server::served_folder(&dir)?,
        None => {
            demo_dir = tempfile::Builder::new().prefix("cvol-demo-").tempdir()?;
            let fits = demo_dir.path().join("demo-galaxy.fits");
            eprintln!("no folder given: generating the demo cube ({DEMO_SHAPE}) …");
            cube::synthetic::CubeSpec::disk_galaxy(DEMO_SHAPE, 2021)
                .write_fits(&fits, cube::fits_writer::FitsSpec::float32(vec![]))
                .with_context(|| format!("writing {}", fits.display()))?;
            convert(fits, demo_dir.path().join("demo-galaxy.hdf5"), 16, true)?;
            demo_dir.path().to_path_buf()
        }
    };
    config.root = root.clone();
    if let Some(bytes) = memory_bytes {
        config.fit_memory(bytes);
        eprintln!(
            "memory: {} MiB; brick cache {} MiB, volume textures {} MiB",
            bytes >> 20,
            config.brick_cache_bytes >> 20,
            config.gpu_texture_bytes >> 20
        );
    }
    let token = access.token().map(str::to_string);
    let options = server::ServeOptions { config, host, port, pages: Some(page), access };
    server::serve(options, |bound| {
        use std::io::Write;
        let address = match host {
            std::net::IpAddr::V6(v6) => format!("[{v6}]"),
            v4 => v4.to_string(),
        };
        // Where a token is required, the URLs printed carry it (so that they work as they are).
        let token_query = token.as_ref().map(|t| format!("/?token={t}")).unwrap_or_default();
        println!("serving {} on ws://{address}:{bound}{token_query}", root.display());
        // The demo folder holds the cube twice (FITS and its HDF5 conversion): the page opens one.
        let mut query: Vec<String> = token.iter().map(|t| format!("token={t}")).collect();
        if demo {
            query.push("file=demo-galaxy.hdf5".into());
        }
        let query = if query.is_empty() { String::new() } else { format!("?{}", query.join("&")) };
        // 0.0.0.0 is no address to type into a browser: the machine's name is.
        let page_host =
            if host.is_unspecified() { machine_name().unwrap_or(address) } else { address };
        println!("the viewer: http://{page_host}:{bound}/{query}");
        if !host.is_loopback() {
            println!("listening beyond loopback: only clients with the token above get in");
        }
        let _ = std::io::stdout().flush();
    })?;
    Ok(())
}

fn machine_name() -> Option<String> {
    let mut buffer = [0u8; 256];
    // SAFETY: the buffer is writable for its length; gethostname NUL-terminates within it.
    let status = unsafe { libc::gethostname(buffer.as_mut_ptr().cast(), buffer.len()) };
    let name = std::ffi::CStr::from_bytes_until_nul(&buffer).ok()?.to_str().ok()?;
    (status == 0 && !name.is_empty()).then(|| name.to_string())
}

/// The browser client's files (crates/web), served by `cvol serve` beside the WebSocket.
fn page(path: &str) -> Option<server::Page> {
    web::asset(path).map(|asset| server::Page { bytes: asset.bytes, mime: asset.mime })
}

/// The converter allocates and frees buffers of tens of MiB per step. glibc hands blocks that
/// large straight back to the kernel, so every step pays page faults to get them again; keeping
/// them in the heap instead costs nothing in peak memory (the next step reuses them).
fn keep_freed_memory_for_reuse() {
    // SAFETY: mallopt only changes allocator thresholds; called before the converter's threads.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
    }
}
