//! `cvol-bench serve`: what a client sees of a host over loopback. Volume latency from the
//! request to the last brick received and decoded, the Image reply's overhead beyond the frame's
//! own time, the round trip of a small message, and a soak of concurrent sessions with the
//! host's resident memory sampled throughout.
//!
//! The host runs as a separate process: `cvol serve` by default, or any command that takes the
//! served folder and `--port 0` and prints its `ws://` URL on stdout (the C++ host does), so the
//! same run measures every host given and compares them.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, ensure, Context, Result};
use client::{requests, Client, HostProcess};
use serde_json::{json, Value};

use crate::median;

/// What `cvol-bench serve` measures, and where it writes.
#[derive(clap::Args)]
pub struct Options {
    /// Host command to measure (program and leading arguments; the folder and `--port 0`
    /// are appended, and it must print its ws:// URL). Repeat to compare hosts in one run;
    /// the default is `cvol serve`.
    #[arg(long = "host-command")]
    pub hosts: Vec<String>,
    /// Where the benchmark cube is made once and kept.
    #[arg(long, default_value = "target/bench-serve")]
    pub work_dir: PathBuf,
    /// Where the CSV, run log and chart go.
    #[arg(long, default_value = "docs/bench")]
    pub out_dir: PathBuf,
    /// Shape of the synthetic radio cube, `XxYxZ`, converted with its pyramid stored.
    #[arg(long, default_value = "512x512x512")]
    pub shape: String,
    /// Runs of each measurement (cold runs start a fresh host each); medians are reported.
    #[arg(long, default_value_t = 5)]
    pub repeat: usize,
    /// Concurrent sessions in the soak (0: no soak).
    #[arg(long, default_value_t = 50)]
    pub sessions: usize,
    /// Length of the soak.
    #[arg(long, default_value_t = 60.0)]
    pub soak_seconds: f64,
    /// Fraction of the soak's requests that are malformed or out of range (each must be
    /// answered by its Error, and the session must go on).
    #[arg(long, default_value_t = 0.1)]
    pub bad_fraction: f64,
}

/// The proxies a client asks for first: level and the bricks it has (issue #5's targets).
const PROXIES: [((u32, u32), f64); 2] = [((4, 4), 150.0), ((2, 2), 600.0)];
/// Frame size of the Image overhead measurement.
const IMAGE_SIZE: (u32, u32) = (1024, 1024);
/// Frame size in the soak: small, so that fifty sessions share two cores.
const SOAK_IMAGE_SIZE: (u32, u32) = (256, 256);
/// The Image target: the reply within the frame's own time plus this.
const IMAGE_OVERHEAD_TARGET_MS: f64 = 30.0;

/// One measured figure of one host.
#[derive(serde::Serialize)]
struct Row {
    host: String,
    measurement: String,
    runs: usize,
    #[serde(serialize_with = "crate::table::fixed::<3, _>")]
    median_ms: f64,
    #[serde(serialize_with = "crate::table::fixed::<3, _>")]
    min_ms: f64,
    #[serde(serialize_with = "crate::table::fixed::<3, _>")]
    max_ms: f64,
    /// What the figure is compared with, if it has a target.
    #[serde(serialize_with = "crate::table::shown_or_empty")]
    target_ms: Option<f64>,
    detail: String,
}

impl Row {
    fn new(host: &str, measurement: String, mut times: Vec<f64>, detail: String) -> Row {
        let min_ms = times.iter().copied().fold(f64::INFINITY, f64::min);
        let max_ms = times.iter().copied().fold(0.0, f64::max);
        Row {
            host: host.to_string(),
            measurement,
            runs: times.len(),
            median_ms: median(&mut times),
            min_ms,
            max_ms,
            target_ms: None,
            detail,
        }
    }
}

/// The benchmark cube, converted with its pyramid stored; made once and kept in `work_dir`.
pub(crate) fn prepare_cube(work_dir: &Path, shape: cube::Shape3) -> Result<String> {
    let name = format!("radio-{}x{}x{}.hdf5", shape.x, shape.y, shape.z);
    let path = work_dir.join(&name);
    if path.exists() {
        return Ok(name);
    }
    std::fs::create_dir_all(work_dir)
        .with_context(|| format!("creating {}", work_dir.display()))?;
    let fits = work_dir.join("source.fits.tmp");
    println!("writing and converting the {shape} benchmark cube into {} …", work_dir.display());
    cube::synthetic::CubeSpec::radio(shape, 512)
        .write_fits(&fits, cube::fits_writer::FitsSpec::float32(vec![]))
        .with_context(|| format!("writing {}", fits.display()))?;
    cube::convert(&fits, &path, &cube::ConvertOptions::default())?;
    std::fs::remove_file(&fits)?;
    Ok(name)
}

fn select(client: &mut Client, file: &str) -> Result<Value> {
    client.expect("FileList")?;
    Ok(client.select(file)?)
}

/// What one Volume request delivered.
struct Delivered {
    bricks: usize,
    payload_bytes: usize,
    milliseconds: f64,
}

/// Sends a Volume request and receives its stream, decoding every brick as it arrives (as a
/// client must before it can draw it); the time ends at VolumeDone with every brick decoded.
fn volume(client: &mut Client, request: Value, decoder: &mut codec::Decoder) -> Result<Delivered> {
    let started = Instant::now();
    let binary = request["binary"] == true;
    let id = request["request_id"].clone();
    client.send(&request)?;
    let (mut bricks, mut payload_bytes) = (0, 0);
    loop {
        let frame = client.receive()?;
        match frame.json["type"].as_str() {
            Some("Volume") => {
                let decoded = if binary {
                    payload_bytes += frame.payload.len();
                    decoder.decode(&frame.payload)?
                } else {
                    let payload: codec::JsonPayload =
                        serde_json::from_value(frame.json["payload"].clone())?;
                    let payload = codec::Payload::from_json(&payload)?;
                    payload_bytes += payload.to_binary().len();
                    decoder.decode_payload(&payload)?
                };
                let dims = &frame.json["dimensions"];
                let expected: u64 = (0..3).map(|axis| dims[axis].as_u64().unwrap_or(0)).product();
                ensure!(
                    decoded.values.len() as u64 == expected,
                    "brick {} decoded to {} voxels, its header says {expected}",
                    frame.json["brick"],
                    decoded.values.len()
                );
                bricks += 1;
            }
            Some("VolumeDone") => {
                ensure!(frame.json["request_id"] == id, "VolumeDone of another request");
                ensure!(
                    frame.json["bricks"].as_u64() == Some(bricks as u64),
                    "VolumeDone says {} bricks, {bricks} arrived",
                    frame.json["bricks"]
                );
                let milliseconds = started.elapsed().as_secs_f64() * 1e3;
                return Ok(Delivered { bricks, payload_bytes, milliseconds });
            }
            _ => bail!("unexpected frame in a Volume stream: {:.300}", frame.json),
        }
    }
}

fn volume_request(id: u64, level: (u32, u32), binary: bool) -> Value {
    requests::volume_of_level(id, &json!({"xy": level.0, "z": level.1}), binary)
}

/// A three-quarter view of the whole cube with a threshold transfer function at 5 σ, the
/// camera turned by `azimuth` degrees about the spectral axis.
fn image_request(id: u64, size: (u32, u32), description: &Value, azimuth: f64) -> Value {
    requests::three_quarter_view(id, size, description, azimuth, 5.0)
}

/// The Image reply's header and JPEG, checked to be a frame of the requested size.
fn image(client: &mut Client, request: &Value) -> Result<(Value, f64)> {
    let started = Instant::now();
    client.send(request)?;
    let frame = client.expect("Image")?;
    let milliseconds = started.elapsed().as_secs_f64() * 1e3;
    ensure!(frame.json["request_id"] == request["request_id"], "an Image of another request");
    ensure!(frame.payload.starts_with(&[0xFF, 0xD8]), "the Image payload is not a JPEG");
    Ok((frame.json, milliseconds))
}

fn frame_milliseconds(header: &Value) -> f64 {
    ["read_ms", "upload_ms", "render_ms", "readback_ms", "encode_ms"]
        .iter()
        .map(|key| header["timings"][key].as_f64().unwrap_or(0.0))
        .sum()
}

/// Volume latency with the host's caches empty: a fresh host per run (the operating system's
/// page cache stays warm, as it would on a server in use).
fn cold_volumes(
    host: &str,
    command: &[String],
    dir: &Path,
    file: &str,
    repeat: usize,
) -> Result<Vec<Row>> {
    let mut times = vec![Vec::new(); PROXIES.len()];
    let mut details = vec![String::new(); PROXIES.len()];
    for run in 0..repeat {
        let process = HostProcess::start(command, dir)?;
        let mut client = Client::connect(&process.url)?;
        select(&mut client, file)?;
        let mut decoder = codec::Decoder::new();
        for (index, (level, _)) in PROXIES.iter().enumerate() {
            let delivered =
                volume(&mut client, volume_request(10 + index as u64, *level, true), &mut decoder)?;
            times[index].push(delivered.milliseconds);
            details[index] = format!(
                "{} bricks, {:.1} MB",
                delivered.bricks,
                delivered.payload_bytes as f64 / 1e6
            );
            println!(
                "  {host}: cold run {run}: level ({}, {}) {:.0} ms ({})",
                level.0, level.1, delivered.milliseconds, details[index]
            );
        }
        client.close();
        process.stop()?;
    }
    Ok(PROXIES
        .iter()
        .zip(times.into_iter().zip(details))
        .map(|((level, target), (times, detail))| {
            let mut row = Row::new(
                host,
                format!("Volume ({}, {}) binary, cold", level.0, level.1),
                times,
                detail,
            );
            row.target_ms = Some(*target);
            row
        })
        .collect())
}

/// Volume latency with the host's brick cache warm, binary and base64 frames, and the Image
/// reply against the frame's own time.
fn warm_figures(host: &str, url: &str, file: &str, repeat: usize) -> Result<Vec<Row>> {
    let mut rows = Vec::new();
    let mut client = Client::connect(url)?;
    let description = select(&mut client, file)?;
    let mut decoder = codec::Decoder::new();
    let mut id = 100;
    for binary in [true, false] {
        for (level, _) in PROXIES {
            let mut times = Vec::new();
            let mut detail = String::new();
            for _ in 0..=repeat {
                id += 1;
                let delivered =
                    volume(&mut client, volume_request(id, level, binary), &mut decoder)?;
                times.push(delivered.milliseconds);
                detail = format!(
                    "{} bricks, {:.1} MB",
                    delivered.bricks,
                    delivered.payload_bytes as f64 / 1e6
                );
            }
            // The first fills the brick cache.
            times.remove(0);
            let framing = if binary { "binary" } else { "base64 JSON" };
            rows.push(Row::new(
                host,
                format!("Volume ({}, {}) {framing}, warm", level.0, level.1),
                times,
                detail,
            ));
        }
    }

    id += 1;
    let (first, first_ms) = image(&mut client, &image_request(id, IMAGE_SIZE, &description, 0.0))?;
    println!(
        "  {host}: first Image {}×{} at level {}: {first_ms:.0} ms (read {:.0} ms, upload {:.0} ms)",
        IMAGE_SIZE.0, IMAGE_SIZE.1, first["level"], first["timings"]["read_ms"], first["timings"]["upload_ms"]
    );
    let (mut round_trips, mut frames, mut overheads) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..repeat {
        id += 1;
        let request = image_request(id, IMAGE_SIZE, &description, 0.0);
        let (header, milliseconds) = image(&mut client, &request)?;
        let frame = frame_milliseconds(&header);
        round_trips.push(milliseconds);
        frames.push(frame);
        overheads.push(milliseconds - frame);
    }
    let level = first["level"].to_string();
    rows.push(Row::new(
        host,
        format!("Image {}×{} JPEG, reply", IMAGE_SIZE.0, IMAGE_SIZE.1),
        round_trips,
        format!("level {level}"),
    ));
    rows.push(Row::new(
        host,
        format!("Image {}×{} JPEG, frame (render+readback+encode)", IMAGE_SIZE.0, IMAGE_SIZE.1),
        frames,
        format!("level {level}"),
    ));
    let mut overhead = Row::new(
        host,
        format!("Image {}×{} JPEG, reply − frame", IMAGE_SIZE.0, IMAGE_SIZE.1),
        overheads,
        String::new(),
    );
    overhead.target_ms = Some(IMAGE_OVERHEAD_TARGET_MS);
    rows.push(overhead);
    client.close();
    Ok(rows)
}

/// The round trip of a small message on every host: PING (answered without a worker) and
/// FileList (answered by a worker). The hosts run at once and take turns in blocks of 20, so
/// that drifts of this machine's speed fall on all of them alike.
fn round_trips(hosts: &[(String, String)], file: &str, repeat: usize) -> Result<Vec<Row>> {
    let mut clients = Vec::new();
    for (_, url) in hosts {
        let mut client = Client::connect(url)?;
        select(&mut client, file)?;
        clients.push(client);
    }
    let mut pings = vec![Vec::new(); hosts.len()];
    let mut lists = vec![Vec::new(); hosts.len()];
    let mut id = 1000;
    for _ in 0..repeat * 10 {
        for (index, client) in clients.iter_mut().enumerate() {
            for _ in 0..20 {
                let started = Instant::now();
                client.send_text("PING")?;
                let reply = client.receive_text()?;
                ensure!(reply == "PONG", "PING answered with {reply:.100}");
                pings[index].push(started.elapsed().as_secs_f64() * 1e3);
                id += 1;
                let started = Instant::now();
                client.send(&json!({"type": "FileList", "request_id": id}))?;
                client.expect("FileList")?;
                lists[index].push(started.elapsed().as_secs_f64() * 1e3);
            }
        }
    }
    for client in clients {
        client.close();
    }
    let mut rows = Vec::new();
    for (index, (host, _)) in hosts.iter().enumerate() {
        let count = pings[index].len();
        rows.push(Row::new(
            host,
            "PING → PONG".into(),
            std::mem::take(&mut pings[index]),
            format!("{count} interleaved"),
        ));
        rows.push(Row::new(
            host,
            "FileList round trip".into(),
            std::mem::take(&mut lists[index]),
            format!("{count} interleaved"),
        ));
    }
    Ok(rows)
}

/// What one soak session did.
#[derive(Default)]
struct SessionCount {
    volumes: u64,
    bricks: u64,
    images: u64,
    /// Malformed or out-of-range requests, each answered by its Error.
    bad: u64,
}

/// One soak session: Volume (the (4, 4) proxy, then an octant at (2, 2)) and Image requests in
/// turn until `stop`, each reply checked.
fn soak_session(
    url: &str,
    file: &str,
    index: usize,
    stop: &AtomicBool,
    bad_fraction: f64,
) -> Result<SessionCount> {
    let mut client = Client::connect(url)?;
    let description = select(&mut client, file)?;
    let dims: Vec<u64> =
        (0..3).map(|axis| description["dimensions"][axis].as_u64().unwrap_or(1)).collect();
    let mut decoder = codec::Decoder::new();
    let mut count = SessionCount::default();
    let mut id = 10;
    while !stop.load(Ordering::Relaxed) {
        id += 1;
        let request = if id % 2 == 0 {
            volume_request(id, (4, 4), true)
        } else {
            let octant = (index as u64 + id) % 8;
            let half = |axis: usize| {
                let (size, upper) = (dims[axis], octant >> axis & 1 == 1);
                if upper {
                    [size / 2, size]
                } else {
                    [0, size / 2]
                }
            };
            let (x, y, z) = (half(0), half(1), half(2));
            let mut request = volume_request(id, (2, 2), true);
            request["crop"] = json!([x[0], x[1], y[0], y[1], z[0], z[1]]);
            request
        };
        let delivered = volume(&mut client, request, &mut decoder)
            .with_context(|| format!("session {index}, Volume {id}"))?;
        count.volumes += 1;
        count.bricks += delivered.bricks as u64;
        id += 1;
        let request =
            image_request(id, SOAK_IMAGE_SIZE, &description, (index * 7 + id as usize) as f64);
        image(&mut client, &request).with_context(|| format!("session {index}, Image {id}"))?;
        count.images += 1;
        // Malformed and out-of-range requests mixed in until they are `bad_fraction` of all.
        while (count.bad as f64) < bad_fraction * (count.volumes + count.images + count.bad) as f64
        {
            id += 1;
            let (request, code) = client::malformed_request(count.bad, id);
            client.send(&request)?;
            let reply =
                client.receive().with_context(|| format!("session {index}, bad request {id}"))?;
            anyhow::ensure!(
                reply.json["type"] == "Error"
                    && reply.json["code"] == code
                    && reply.json["request_id"] == id,
                "session {index}: {request} got {}",
                reply.json
            );
            count.bad += 1;
        }
    }
    client.close();
    Ok(count)
}

/// The soak's outcome: counts, failures and the host's memory over time.
struct Soak {
    host: String,
    sessions: usize,
    seconds: f64,
    count: SessionCount,
    failures: Vec<String>,
    /// (seconds since the start, resident MiB).
    memory: Vec<(f64, f64)>,
}

impl Soak {
    /// Mean resident memory over a fraction of the run, e.g. `(0.25, 0.5)`.
    fn mean_memory(&self, from: f64, to: f64) -> f64 {
        let window: Vec<f64> = self
            .memory
            .iter()
            .filter(|(t, _)| *t >= from * self.seconds && *t <= to * self.seconds)
            .map(|(_, mib)| *mib)
            .collect();
        window.iter().sum::<f64>() / window.len().max(1) as f64
    }
}

fn soak(
    host: &str,
    process: &HostProcess,
    file: &str,
    sessions: usize,
    seconds: f64,
    bad_fraction: f64,
) -> Soak {
    let stop = Arc::new(AtomicBool::new(false));
    let started = Instant::now();
    let workers: Vec<_> = (0..sessions)
        .map(|index| {
            let (url, file, stop) = (process.url.clone(), file.to_string(), stop.clone());
            std::thread::spawn(move || soak_session(&url, &file, index, &stop, bad_fraction))
        })
        .collect();
    let mut memory = Vec::new();
    while started.elapsed().as_secs_f64() < seconds {
        if let Ok(kib) = client::resident_bytes(process.pid()).map(|b| b >> 10) {
            memory.push((started.elapsed().as_secs_f64(), kib as f64 / 1024.0));
        }
        std::thread::sleep(Duration::from_millis(250));
    }
    stop.store(true, Ordering::Relaxed);
    let mut count = SessionCount::default();
    let mut failures = Vec::new();
    for worker in workers {
        match worker.join() {
            Ok(Ok(one)) => {
                count.volumes += one.volumes;
                count.bricks += one.bricks;
                count.images += one.images;
                count.bad += one.bad;
            }
            Ok(Err(error)) => failures.push(format!("{error:#}")),
            Err(_) => failures.push("a session thread panicked".into()),
        }
    }
    let seconds = started.elapsed().as_secs_f64();
    Soak { host: host.to_string(), sessions, seconds, count, failures, memory }
}

fn host_name(command: &[String]) -> String {
    let program = command.first().map_or("host", String::as_str);
    let base = Path::new(program).file_name().and_then(|n| n.to_str()).unwrap_or(program);
    match command.get(1) {
        Some(first) if !first.starts_with('-') => format!("{base} {first}"),
        _ => base.to_string(),
    }
}

pub fn run(options: Options) -> Result<()> {
    let shape = crate::parse_shape(&options.shape)?;
    let file = prepare_cube(&options.work_dir, shape)?;
    let dir = std::fs::canonicalize(&options.work_dir)?;
    let hosts: Vec<Vec<String>> = if options.hosts.is_empty() {
        vec![vec![crate::cvol()?.display().to_string(), "serve".into()]]
    } else {
        options.hosts.iter().map(|c| c.split_whitespace().map(String::from).collect()).collect()
    };
    let mut rows = Vec::new();
    let mut soaks = Vec::new();
    for command in &hosts {
        let host = host_name(command);
        println!("{host}: {}", command.join(" "));
        rows.extend(cold_volumes(&host, command, &dir, &file, options.repeat)?);
        let process = HostProcess::start(command, &dir)?;
        rows.extend(warm_figures(&host, &process.url, &file, options.repeat)?);
        if options.sessions > 0 && options.soak_seconds > 0.0 {
            println!(
                "  {host}: soak, {} sessions for {:.0} s …",
                options.sessions, options.soak_seconds
            );
            soaks.push(soak(
                &host,
                &process,
                &file,
                options.sessions,
                options.soak_seconds,
                options.bad_fraction,
            ));
        }
        process.stop().with_context(|| format!("stopping {host}"))?;
    }
    let processes = hosts
        .iter()
        .map(|command| HostProcess::start(command, &dir))
        .collect::<Result<Vec<_>, _>>()?;
    let urls: Vec<(String, String)> = hosts
        .iter()
        .zip(&processes)
        .map(|(command, process)| (host_name(command), process.url.clone()))
        .collect();
    println!("round trips, {} hosts interleaved …", urls.len());
    rows.extend(round_trips(&urls, &file, options.repeat)?);
    for process in processes {
        process.stop()?;
    }

    let mut report = String::new();
    let baseline =
        |measurement: &str| rows.iter().find(|r| r.measurement == measurement).map(|r| r.median_ms);
    report.push_str(&format!(
        "cube {file} ({shape}); medians of {} runs; client and host on this machine's loopback\n\n",
        options.repeat
    ));
    report.push_str("| host | measurement | median ms | min–max ms | vs first host | target | |\n");
    report.push_str("|---|---|---|---|---|---|---|\n");
    for row in &rows {
        let ratio = baseline(&row.measurement)
            .map(|base| format!("{:.2}×", row.median_ms / base.max(1e-9)))
            .unwrap_or_default();
        let target = row
            .target_ms
            .map(|t| {
                let met = if row.median_ms <= t { "met" } else { "NOT met" };
                format!("≤ {t:.0} ms: {met}")
            })
            .unwrap_or_default();
        report.push_str(&format!(
            "| {} | {} | {:.2} | {:.2}–{:.2} | {ratio} | {target} | {} |\n",
            row.host, row.measurement, row.median_ms, row.min_ms, row.max_ms, row.detail
        ));
    }
    for soak in &soaks {
        let warm = soak.mean_memory(0.25, 0.5);
        let late = soak.mean_memory(0.75, 1.0);
        let peak = soak.memory.iter().map(|(_, m)| *m).fold(0.0, f64::max);
        report.push_str(&format!(
            "\nsoak, {}: {} sessions × {:.0} s: {} Volume requests ({} bricks), {} Images, {} \
             malformed or out-of-range requests (each answered by its Error), {} failures; resident memory {:.0} MiB mean over the second quarter, {:.0} MiB over the \
             last, peak {:.0} MiB ({:+.1} % after warm-up)\n",
            soak.host,
            soak.sessions,
            soak.seconds,
            soak.count.volumes,
            soak.count.bricks,
            soak.count.images,
            soak.count.bad,
            soak.failures.len(),
            warm,
            late,
            peak,
            (late / warm.max(1e-9) - 1.0) * 100.0
        ));
        for failure in soak.failures.iter().take(10) {
            report.push_str(&format!("  failure: {failure}\n"));
        }
    }
    println!("\n{report}");

    std::fs::create_dir_all(&options.out_dir)?;
    let run_path = options.out_dir.join("serve-run.txt");
    std::fs::write(&run_path, &report)
        .with_context(|| format!("writing {}", run_path.display()))?;
    crate::table::write(&options.out_dir.join("serve.csv"), &rows)?;
    if !soaks.is_empty() {
        memory_chart(&options.out_dir.join("serve-soak-memory.svg"), &soaks)?;
    }
    println!(
        "wrote serve-run.txt, serve.csv and serve-soak-memory.svg to {}",
        options.out_dir.display()
    );
    let failures: usize = soaks.iter().map(|s| s.failures.len()).sum();
    ensure!(failures == 0, "{failures} soak sessions failed (see above)");
    Ok(())
}

/// The host's resident memory during the soak, one line per host.
fn memory_chart(path: &Path, soaks: &[Soak]) -> Result<()> {
    use plotters::prelude::*;

    use crate::chart::{Drawn, PALETTE};
    let root = crate::chart::page(path, (720, 420))?;
    let seconds = soaks.iter().map(|s| s.seconds).fold(1.0, f64::max);
    let peak = soaks.iter().flat_map(|s| s.memory.iter().map(|(_, m)| *m)).fold(1.0, f64::max);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("host resident memory, {} concurrent sessions", soaks[0].sessions),
            ("sans-serif", 16),
        )
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..seconds, 0.0..peak * 1.15)
        .drawn()?;
    chart.configure_mesh().x_desc("seconds").y_desc("resident MiB").draw().drawn()?;
    for (index, soak) in soaks.iter().enumerate() {
        let colour = PALETTE[index % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(soak.memory.clone(), colour.stroke_width(2)))
            .drawn()?
            .label(soak.host.clone())
            .legend(crate::chart::line_key(colour));
    }
    crate::chart::legend(&mut chart, SeriesLabelPosition::LowerRight)?;
    root.present().drawn()?;
    Ok(())
}
