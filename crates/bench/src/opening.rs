//! `cvol-bench open`: opening big FITS cubes through `cvol serve`, against their size. Per cube,
//! with the page cache dropped for the file first (root writes `/proc/sys/vm/drop_caches`;
//! otherwise `posix_fadvise(DONTNEED)` asks the kernel to forget the file's clean pages): a
//! fresh host and an empty cache folder, then FileSelect (estimated statistics), the coarsest
//! level streamed (approximate), the time until `FileStatus` says exact, the exact coarsest
//! level; then the host restarted over the same cache, the page cache dropped again, and
//! FileSelect once more (from the cache).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use client::{Client, HostProcess};
use serde_json::json;

#[derive(clap::Args)]
pub struct Options {
    /// Cube sizes to write and open, GiB (synthetic radio cubes, float32).
    #[arg(long, value_delimiter = ',', default_value = "0.5,2,6")]
    pub sizes: Vec<f64>,
    /// Where the cubes are written once and kept (and the cache folder made).
    #[arg(long, default_value = "target/bench-open")]
    pub work_dir: PathBuf,
    /// Where the CSV and chart go.
    #[arg(long, default_value = "docs/bench")]
    pub out_dir: PathBuf,
}

/// A cube of about `gib` GiB: 1024² planes (512² below 1 GiB), as many as it takes.
fn shape_for(gib: f64) -> cube::Shape3 {
    let side = if gib < 1.0 { 512 } else { 1024 };
    let planes = ((gib * (1u64 << 30) as f64) / (side * side * 4) as f64).round().max(1.0);
    cube::Shape3::new(side, side, planes as usize)
}

/// Forgets the file's pages: all of the page cache when allowed (root), else the file's.
fn drop_page_cache(path: &Path) -> &'static str {
    // SAFETY: sync has no preconditions.
    unsafe { libc::sync() };
    if std::fs::write("/proc/sys/vm/drop_caches", "1\n").is_ok() {
        return "dropped (drop_caches)";
    }
    use std::os::fd::AsRawFd;
    match std::fs::File::open(path) {
        // SAFETY: advice on our own descriptor.
        Ok(file) => unsafe {
            libc::posix_fadvise(file.as_raw_fd(), 0, 0, libc::POSIX_FADV_DONTNEED);
            "the file's pages released (fadvise)"
        },
        Err(_) => "not dropped",
    }
}

struct Row {
    gib: f64,
    shape: cube::Shape3,
    select_cold_ms: f64,
    first_proxy_ms: f64,
    exact_after_ms: f64,
    exact_proxy_ms: f64,
    select_cached_ms: f64,
    sigma_estimated: f64,
    sigma_exact: f64,
    stated_error: f64,
}

/// A row of `open.csv`.
#[derive(serde::Serialize)]
struct OpenCsv {
    #[serde(serialize_with = "crate::table::shown")]
    gib: f64,
    x: usize,
    y: usize,
    z: usize,
    #[serde(serialize_with = "crate::table::fixed::<0, _>")]
    file_select_cold_ms: f64,
    #[serde(serialize_with = "crate::table::fixed::<0, _>")]
    first_proxy_ms: f64,
    #[serde(serialize_with = "crate::table::fixed::<0, _>")]
    exact_after_ms: f64,
    #[serde(serialize_with = "crate::table::fixed::<0, _>")]
    exact_coarsest_ms: f64,
    #[serde(serialize_with = "crate::table::fixed::<1, _>")]
    file_select_cached_ms: f64,
    #[serde(serialize_with = "crate::table::fixed::<5, _>")]
    noise_sigma_estimated: f64,
    #[serde(serialize_with = "crate::table::fixed::<5, _>")]
    noise_sigma_exact: f64,
    #[serde(serialize_with = "crate::table::fixed::<4, _>")]
    stated_relative_error: f64,
}

fn select(client: &mut Client, file: &str) -> Result<(f64, serde_json::Value)> {
    let started = Instant::now();
    client.send(&json!({"type": "FileSelect", "file": file}))?;
    let reply = client.expect("BigFileDimensions")?.json;
    Ok((started.elapsed().as_secs_f64() * 1e3, reply))
}

/// Streams the coarsest level; returns its milliseconds and whether it was approximate.
fn coarsest(client: &mut Client, description: &serde_json::Value) -> Result<(f64, bool)> {
    let started = Instant::now();
    client.send(&json!({"type": "Volume", "level": description["coarsest"], "binary": true}))?;
    let done = client.expect("VolumeDone")?.json;
    Ok((started.elapsed().as_secs_f64() * 1e3, done["approximate"] == true))
}

pub fn run(options: Options) -> Result<()> {
    let exe = crate::cvol()?.to_string_lossy().into_owned();
    std::fs::create_dir_all(&options.work_dir)?;
    let work = options.work_dir.canonicalize()?;
    let mut rows = Vec::new();
    for &gib in &options.sizes {
        let shape = shape_for(gib);
        let folder = work.join(format!("{gib}gib"));
        let name = format!("radio-{}x{}x{}.fits", shape.x, shape.y, shape.z);
        let path = folder.join(&name);
        if !path.exists() {
            std::fs::create_dir_all(&folder)?;
            let started = Instant::now();
            let temporary = folder.join(format!("{name}.partial"));
            cube::synthetic::CubeSpec::radio(shape, 17)
                .write_fits(&temporary, cube::fits_writer::FitsSpec::float32(vec![]))
                .with_context(|| format!("writing {}", temporary.display()))?;
            std::fs::rename(&temporary, &path)?;
            println!("wrote {} in {:.0} s", path.display(), started.elapsed().as_secs_f64());
        }
        let cache = work.join("cache");
        let _ = std::fs::remove_dir_all(&cache);
        let command =
            [exe.clone(), "serve".into(), "--cache-dir".into(), cache.display().to_string()];
        let dropped = drop_page_cache(&path);
        let host = HostProcess::start(&command, &folder)?;
        let mut client = Client::connect(&host.url)?;
        client.expect("FileList")?;
        let (select_cold_ms, description) = select(&mut client, &name)?;
        let estimated = &description["statistics"]["estimated"];
        if estimated.is_null() {
            bail!("{name}: FileSelect did not estimate (is it below --estimate-above-mib?)");
        }
        let (first_proxy_ms, approximate) = coarsest(&mut client, &description)?;
        let selected = Instant::now();
        let status = loop {
            client.send(&json!({"type": "FileStatus"}))?;
            let status = client.expect("FileStatus")?.json;
            if status["exact"] == true {
                break status;
            }
            if !status["error"].is_null() {
                bail!("{name}: the exact pass failed: {}", status["error"]);
            }
            if selected.elapsed() > Duration::from_secs(1800) {
                bail!("{name}: not exact after 30 minutes");
            }
            std::thread::sleep(Duration::from_millis(100));
        };
        let exact_after_ms = selected.elapsed().as_secs_f64() * 1e3 + first_proxy_ms;
        let (exact_proxy_ms, still_approximate) = coarsest(&mut client, &description)?;
        if still_approximate {
            bail!("{name}: the coarsest level is approximate after FileStatus said exact");
        }
        drop(client);
        host.stop()?;
        drop_page_cache(&path);
        let host = HostProcess::start(&command, &folder)?;
        let mut client = Client::connect(&host.url)?;
        client.expect("FileList")?;
        let (select_cached_ms, cached) = select(&mut client, &name)?;
        if !cached["statistics"]["estimated"].is_null() {
            bail!("{name}: the restarted host estimated again instead of using the cache");
        }
        drop(client);
        host.stop()?;
        let row = Row {
            gib,
            shape,
            select_cold_ms,
            first_proxy_ms,
            exact_after_ms,
            exact_proxy_ms,
            select_cached_ms,
            sigma_estimated: description["statistics"]["noise_sigma"].as_f64().unwrap_or(f64::NAN),
            sigma_exact: status["statistics"]["noise_sigma"].as_f64().unwrap_or(f64::NAN),
            stated_error: estimated["noise_sigma_relative_error"].as_f64().unwrap_or(f64::NAN),
        };
        println!(
            "{gib} GiB ({}×{}×{}; page cache {dropped}): FileSelect {:.0} ms (estimated from {} of {} \
             planes: σ {:.4} ± {:.1} %, exact {:.4}); first proxy {:.0} ms after it ({}); exact \
             after {:.1} s; exact coarsest level {:.0} ms; FileSelect after a restart {:.0} ms (cached)",
            shape.x,
            shape.y,
            shape.z,
            row.select_cold_ms,
            estimated["planes"],
            estimated["of_planes"],
            row.sigma_estimated,
            100.0 * row.stated_error,
            row.sigma_exact,
            row.first_proxy_ms,
            if approximate { "approximate" } else { "already exact" },
            row.exact_after_ms / 1e3,
            row.exact_proxy_ms,
            row.select_cached_ms,
        );
        rows.push(row);
    }
    crate::table::write(
        &options.out_dir.join("open.csv"),
        rows.iter().map(|r| OpenCsv {
            gib: r.gib,
            x: r.shape.x,
            y: r.shape.y,
            z: r.shape.z,
            file_select_cold_ms: r.select_cold_ms,
            first_proxy_ms: r.first_proxy_ms,
            exact_after_ms: r.exact_after_ms,
            exact_coarsest_ms: r.exact_proxy_ms,
            file_select_cached_ms: r.select_cached_ms,
            noise_sigma_estimated: r.sigma_estimated,
            noise_sigma_exact: r.sigma_exact,
            stated_relative_error: r.stated_error,
        }),
    )?;
    crate::chart::grouped_bars(
        &options.out_dir.join("open.svg"),
        "opening big FITS cubes, cold page cache (ms)",
        "ms",
        &rows,
        |r| format!("{} GiB", r.gib),
        &[
            ("FileSelect (estimated)", |r| r.select_cold_ms),
            ("first proxy (approximate)", |r| r.first_proxy_ms),
            ("FileSelect after restart (cached)", |r| r.select_cached_ms),
        ],
    )?;
    println!("wrote open.csv and open.svg to {}", options.out_dir.display());
    Ok(())
}
