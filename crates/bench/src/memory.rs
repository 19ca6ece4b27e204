//! `cvol-bench memory`: a host serving a cube larger than the memory it may use, started
//! inside a memory cgroup (the v1 controller on this machine; v2 where the hierarchy is
//! unified) with a hard limit below the cube's size, asked to stream levels and draw stills at
//! several levels. Passes when every request is answered, the kernel killed nothing for memory,
//! and the host's resident memory stayed under the limit. Needs root (to make the cgroup).

use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, ensure, Context, Result};
use client::{Client, HostProcess, MemoryCgroup};
use serde_json::json;

use crate::parse_shape;

/// What the run measured.
pub(crate) struct MemoryReport {
    /// Requests sent and answered.
    pub(crate) requests: usize,
    /// Bricks received.
    pub(crate) bricks: u64,
    /// Stills received, with the level each was drawn at.
    pub(crate) stills: Vec<(u64, u64)>,
    /// Largest resident memory of the host seen, bytes.
    pub(crate) peak_rss: u64,
    /// The cgroup's peak charge (page cache included).
    pub(crate) cgroup_peak: Option<u64>,
    /// OOM kills in the cgroup.
    pub(crate) oom_kills: u64,
    /// Seconds the whole run took.
    pub(crate) seconds: f64,
}

/// Serves `cube` (a file in `dir`) with `host` inside a cgroup of `limit_bytes`; streams the
/// coarsest level, a mid level in full, a full-resolution crop (or, with `every_level`, every
/// level of the ladder in full) and draws stills at several levels of detail.
pub(crate) fn serve_within(
    host: &[String],
    dir: &Path,
    cube_name: &str,
    limit_bytes: u64,
    every_level: bool,
) -> Result<MemoryReport> {
    let started = Instant::now();
    let group = MemoryCgroup::new(&format!("cvol-memory-{}", std::process::id()), limit_bytes)?;
    let process = HostProcess::start(&group.wrap(host), dir)?;
    let pid = process.pid();
    let peak = Arc::new(AtomicU64::new(0));
    let sampling = Arc::new(AtomicBool::new(true));
    let sampler = std::thread::spawn({
        let (peak, sampling) = (Arc::clone(&peak), Arc::clone(&sampling));
        move || {
            while sampling.load(Ordering::Relaxed) {
                if let Ok(rss) = client::resident_bytes(pid) {
                    peak.fetch_max(rss, Ordering::Relaxed);
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    });
    let outcome = drive(&process.url, cube_name, every_level);
    sampling.store(false, Ordering::Relaxed);
    let _ = sampler.join();
    let oom_kills = group.oom_kills()?;
    let cgroup_peak = group.peak_bytes();
    process.stop().context("the host after the run")?;
    let (requests, bricks, stills) = outcome?;
    Ok(MemoryReport {
        requests,
        bricks,
        stills,
        peak_rss: peak.load(Ordering::Relaxed),
        cgroup_peak,
        oom_kills,
        seconds: started.elapsed().as_secs_f64(),
    })
}

type Driven = (usize, u64, Vec<(u64, u64)>);

fn drive(url: &str, cube_name: &str, every_level: bool) -> Result<Driven> {
    // A FileSelect of a FITS cube of several GiB computes its statistics in two passes first.
    let mut client = Client::connect_waiting(url, Duration::from_secs(1200))?;
    client.expect("FileList")?;
    let description = client.select(cube_name)?;
    let mut requests = 1;
    let mut bricks = 0;
    let levels: Vec<serde_json::Value> =
        description["levels"].as_array().context("levels")?.clone();
    let dims: Vec<u64> = serde_json::from_value(description["dimensions"].clone())?;
    let mut streams: Vec<serde_json::Value> = Vec::new();
    if every_level {
        // Every brick of every level, in requests within the per-request brick limit.
        for level in &levels {
            let counts: Vec<u64> = serde_json::from_value(level["bricks"].clone())?;
            let total: u64 = counts.iter().product();
            let ids: Vec<u64> = (0..total).collect();
            for chunk in ids.chunks(2048) {
                streams.push(json!({"type": "Volume", "level": {"xy": level["xy"], "z": level["z"]}, "bricks": chunk, "binary": true}));
            }
        }
    } else {
        streams.push(json!({"type": "Volume", "level": description["coarsest"], "binary": true}));
        let middle = &levels[levels.len() / 2];
        streams.push(json!({"type": "Volume", "level": {"xy": middle["xy"], "z": middle["z"]}, "binary": true}));
        streams.push(json!({"type": "Volume", "level": {"xy": 1, "z": 1}, "crop": [0, 128, 0, 128, 0, 128], "binary": true}));
    }
    for (index, stream) in streams.iter_mut().enumerate() {
        stream["request_id"] = (index as u64 + 10).into();
        client.send(stream)?;
        loop {
            let frame = client.receive()?;
            match frame.json["type"].as_str() {
                Some("Volume") => bricks += 1,
                Some("VolumeDone") => break,
                _ => bail!("{stream} got {}", frame.json),
            }
        }
        requests += 1;
    }
    let centre = [dims[0] as f64 / 2.0, dims[1] as f64 / 2.0, dims[2] as f64 / 2.0];
    let far = dims.iter().copied().max().unwrap_or(1) as f64 * 2.5;
    let mut stills = Vec::new();
    // From the whole cube at full detail (more than the renderer may hold: it coarsens) to a
    // zoomed crop at full resolution.
    let views = [
        (json!(null), 1.0),
        (json!(null), 4.0),
        (json!(null), 16.0),
        (json!([0, 128.min(dims[0]), 0, 128.min(dims[1]), 0, 128.min(dims[2])]), 1.0),
    ];
    for (index, (crop, lod)) in views.iter().enumerate() {
        let id = 100 + index as u64;
        let (centre, far) = if crop.is_null() { (centre, far) } else { ([64.0; 3], 320.0) };
        let mut request = json!({
            "type": "Image", "request_id": id, "width": 512, "height": 512, "binary": true,
            "lod_factor": lod,
            "camera": {"position": [centre[0] + far, centre[1] - far, centre[2] + far], "focal_point": centre, "view_up": [0, 0, 1], "view_angle": 30},
            "transfer_function": {"colors": [[0, 0, 0, 1], [20, 1, 1, 1]], "opacity": [[1, 0], [20, 0.8]]}
        });
        if !crop.is_null() {
            request["crop"] = crop.clone();
        }
        client.send(&request)?;
        let frame = client.expect("Image")?;
        ensure!(frame.json["request_id"] == id, "{}", frame.json);
        let level = &frame.json["level"];
        stills.push((level["xy"].as_u64().unwrap_or(0), level["z"].as_u64().unwrap_or(0)));
        requests += 1;
    }
    client.close();
    Ok((requests, bricks, stills))
}

/// `cvol-bench memory`.
pub(crate) fn run(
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
        None => vec![crate::cvol()?.to_string_lossy().into_owned(), "serve".into()],
    };
    println!(
        "serving {name} ({:.2} GiB) under a {limit_mib} MiB cgroup limit: {}, stills …",
        size as f64 / (1u64 << 30) as f64,
        if every_level { "every level" } else { "the coarsest, a middle level, a crop" }
    );
    let report = serve_within(&command, work_dir, &name, limit_mib << 20, every_level)?;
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
