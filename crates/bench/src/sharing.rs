//! `cvol-bench sharing`: whether a small still waits for other sessions' large ones. One host
//! (`cvol serve` by default) serves a synthetic cube; while 0, 1 and 4 other sessions each
//! keep a large still being drawn, one session asks for small stills and times each reply; then
//! the same session's large frame is replaced by a small request, which times the cancellation;
//! last, progressive stills of new views: when the preview and the final frame arrive.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, ensure, Result};
use client::{Client, HostProcess};
use serde_json::{json, Value};

use crate::median;

/// What `cvol-bench sharing` measures, and where it writes.
#[derive(clap::Args)]
pub struct Options {
    /// Host command (program and leading arguments; the folder and `--port 0` are appended);
    /// default `cvol serve`.
    #[arg(long = "host-command")]
    pub host: Option<String>,
    /// Where the benchmark cube is made once and kept.
    #[arg(long, default_value = "target/bench-sharing")]
    pub work_dir: PathBuf,
    /// Where the CSV and chart go.
    #[arg(long, default_value = "docs/bench")]
    pub out_dir: PathBuf,
    /// Shape of the synthetic radio cube, `XxYxZ`.
    #[arg(long, default_value = "256x256x256")]
    pub shape: String,
    /// Small stills timed per point.
    #[arg(long, default_value_t = 9)]
    pub repeat: usize,
}

const SMALL: (u32, u32) = (256, 256);
/// A still of several seconds on a 2-core CPU: 2048² at a fine step.
const LARGE: (u32, u32) = (2048, 2048);
const LARGE_STEP: f64 = 0.1;
const OTHERS: [usize; 3] = [0, 1, 4];
/// The progressive still: the scene (1024², 3σ, step 1).
const PROGRESSIVE: (u32, u32) = (1024, 1024);

/// A three-quarter view, opacity ramp from 3σ (a noise-threshold scene).
fn request(id: u64, size: (u32, u32), step: f64, description: &Value) -> Value {
    let dims: Vec<f64> =
        (0..3).map(|axis| description["dimensions"][axis].as_f64().unwrap_or(1.0)).collect();
    let sigma = description["statistics"]["noise_sigma"].as_f64().unwrap_or(1.0);
    let centre = [dims[0] / 2.0, dims[1] / 2.0, dims[2] / 2.0];
    let radius = 2.2 * dims.iter().copied().fold(0.0, f64::max);
    json!({
        "type": "Image", "request_id": id, "width": size.0, "height": size.1,
        "format": "jpeg", "quality": 90, "binary": true, "step": step,
        "camera": {"position": [centre[0] + 0.6 * radius, centre[1] - 0.7 * radius, centre[2] + 0.6 * radius],
                   "focal_point": centre, "view_up": [0, 0, 1], "view_angle": 30},
        "transfer_function": {
            "colors": [[3.0 * sigma, 0.1, 0.2, 0.8], [12.0 * sigma, 0.9, 0.6, 0.2], [30.0 * sigma, 1, 1, 1]],
            "opacity": [[3.0 * sigma, 0.0], [30.0 * sigma, 0.8]]
        }
    })
}

fn session(url: &str, file: &str) -> Result<(Client, Value)> {
    let mut client = Client::connect(url)?;
    client.expect("FileList")?;
    let description = client.select(file)?;
    Ok((client, description))
}

/// Milliseconds from sending `request` to its Image.
fn timed(client: &mut Client, request: &Value) -> Result<f64> {
    Ok(timed_with_render(client, request)?.0)
}

/// [`timed`], and the reply's own render time.
fn timed_with_render(client: &mut Client, request: &Value) -> Result<(f64, f64)> {
    let started = Instant::now();
    client.send(request)?;
    let frame = client.expect("Image")?;
    ensure!(frame.json["request_id"] == request["request_id"], "an Image of another request");
    let render = frame.json["timings"]["render_ms"].as_f64().unwrap_or(f64::NAN);
    Ok((started.elapsed().as_secs_f64() * 1e3, render))
}

/// A session that keeps a large still being drawn until `stop`; returns its frame times.
fn keep_busy(url: String, file: String, stop: Arc<AtomicBool>) -> Result<Vec<f64>> {
    let (mut client, description) = session(&url, &file)?;
    let mut times = Vec::new();
    let mut id = 1000;
    while !stop.load(Ordering::SeqCst) {
        id += 1;
        times.push(timed(&mut client, &request(id, LARGE, LARGE_STEP, &description))?);
    }
    client.close();
    Ok(times)
}

pub fn run(options: Options) -> Result<()> {
    let shape = crate::parse_shape(&options.shape)?;
    let file = crate::hosts::prepare_cube(&options.work_dir, shape)?;
    let dir = std::fs::canonicalize(&options.work_dir)?;
    let command: Vec<String> = match &options.host {
        Some(command) => command.split_whitespace().map(String::from).collect(),
        None => vec![crate::cvol()?.display().to_string(), "serve".into()],
    };
    let host = HostProcess::start(&command, &dir)?;
    let (mut probe, description) = session(&host.url, &file)?;
    // Warm: the level prepared, the large frame's own time known.
    timed(&mut probe, &request(1, SMALL, 0.5, &description))?;
    let large_alone = timed(&mut probe, &request(2, LARGE, LARGE_STEP, &description))?;
    println!(
        "{} on {file} ({shape}): small still {}×{} at step 0.5, large still {}×{} at step {LARGE_STEP} ({:.0} ms alone)",
        command.join(" "),
        SMALL.0,
        SMALL.1,
        LARGE.0,
        LARGE.1,
        large_alone
    );
    let mut rows = Vec::new();
    let mut id = 10;
    for others in OTHERS {
        let stop = Arc::new(AtomicBool::new(false));
        let busy: Vec<_> = (0..others)
            .map(|_| {
                let (url, file, stop) = (host.url.clone(), file.clone(), Arc::clone(&stop));
                std::thread::spawn(move || keep_busy(url, file, stop))
            })
            .collect();
        // The other sessions' frames under way before the first small still.
        std::thread::sleep(Duration::from_millis(if others > 0 { 800 } else { 0 }));
        let (mut times, mut renders) = (Vec::new(), Vec::new());
        for _ in 0..options.repeat {
            id += 1;
            let (reply, render) =
                timed_with_render(&mut probe, &request(id, SMALL, 0.5, &description))?;
            times.push(reply);
            renders.push(render);
        }
        stop.store(true, Ordering::SeqCst);
        for thread in busy {
            thread.join().map_err(|_| anyhow!("a busy session panicked"))??;
        }
        let small_ms = median(&mut times);
        println!(
            "  {others} large stills drawing in other sessions: small still {small_ms:.0} ms (median of {}; its render {:.0} ms)",
            options.repeat,
            median(&mut renders)
        );
        rows.push((others, small_ms));
    }
    // Cancellation: a large frame of this session replaced by a small request mid-frame.
    let mut replaced = Vec::new();
    for _ in 0..options.repeat.min(5) {
        id += 1;
        probe.send(&request(id, LARGE, LARGE_STEP, &description))?;
        std::thread::sleep(Duration::from_millis(500));
        id += 1;
        replaced.push(timed(&mut probe, &request(id, SMALL, 0.5, &description))?);
    }
    let replaced_ms = median(&mut replaced);
    // Progressive stills of new views: the preview's and the final frame's reply times.
    let (mut previews, mut finals, mut plain) = (Vec::new(), Vec::new(), Vec::new());
    for turn in 0..options.repeat.min(5) {
        id += 1;
        let mut still = request(id, PROGRESSIVE, 1.0, &description);
        // A new view each time: the camera moved a little (the level stays prepared).
        still["camera"]["view_angle"] = json!(30.0 + turn as f64 * 0.1);
        plain.push(timed(&mut probe, &still)?);
        id += 1;
        still["request_id"] = json!(id);
        still["progressive"] = json!(true);
        let started = Instant::now();
        probe.send(&still)?;
        let preview = probe.expect("Image")?;
        ensure!(preview.json["stage"] == "preview", "no preview first: {}", preview.json);
        previews.push(started.elapsed().as_secs_f64() * 1e3);
        let full = probe.expect("Image")?;
        ensure!(full.json["stage"] == "final", "no final frame: {}", full.json);
        finals.push(started.elapsed().as_secs_f64() * 1e3);
    }
    let (preview_ms, final_ms, plain_ms) =
        (median(&mut previews), median(&mut finals), median(&mut plain));
    println!(
        "  progressive {}×{} still, 3σ ramp, step 1: preview ({}×{}) after {preview_ms:.0} ms, final after {final_ms:.0} ms (the same still not progressive: {plain_ms:.0} ms)",
        PROGRESSIVE.0,
        PROGRESSIVE.1,
        PROGRESSIVE.0.div_ceil(2),
        PROGRESSIVE.1.div_ceil(2)
    );
    let alone_ms = rows[0].1;
    println!(
        "  a large frame replaced mid-frame by a small request: reply in {replaced_ms:.0} ms, \
         {:.0} ms more than the small still alone (the cancellation and the level already held)",
        replaced_ms - alone_ms
    );
    probe.close();
    host.stop()?;

    let ratio = |ms: f64| Some(ms / alone_ms);
    let mut csv: Vec<SharingCsv> = rows
        .iter()
        .map(|&(others, ms)| SharingCsv {
            other_large_stills: others.to_string(),
            small_still_ms: ms,
            ratio_to_alone: ratio(ms),
        })
        .collect();
    for (case, ms, ratio) in [
        ("replaced_mid_frame", replaced_ms, ratio(replaced_ms)),
        ("progressive_preview_1024", preview_ms, None),
        ("progressive_final_1024", final_ms, None),
        ("plain_1024", plain_ms, None),
    ] {
        csv.push(SharingCsv {
            other_large_stills: case.into(),
            small_still_ms: ms,
            ratio_to_alone: ratio,
        });
    }
    crate::table::write(&options.out_dir.join("sharing.csv"), csv)?;
    chart(&options.out_dir.join("sharing.svg"), &rows, large_alone)?;
    println!("wrote sharing.csv and sharing.svg to {}", options.out_dir.display());
    Ok(())
}

/// A row of `sharing.csv`: a count of large stills drawing beside, or one of the other cases.
#[derive(serde::Serialize)]
struct SharingCsv {
    other_large_stills: String,
    #[serde(serialize_with = "crate::table::fixed::<1, _>")]
    small_still_ms: f64,
    #[serde(serialize_with = "crate::table::fixed_or_empty::<2, _>")]
    ratio_to_alone: Option<f64>,
}

fn chart(path: &std::path::Path, rows: &[(usize, f64)], large_alone: f64) -> Result<()> {
    use plotters::prelude::*;

    use crate::chart::Drawn;
    let root = crate::chart::page(path, (560, 380))?;
    let top = rows.iter().map(|r| r.1).fold(0.0, f64::max) * 1.3;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("small still latency beside large ones ({large_alone:.0} ms each alone)"),
            ("sans-serif", 15),
        )
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(-0.5f64..4.5, 0f64..top)
        .drawn()?;
    chart
        .configure_mesh()
        .x_desc("large stills drawing in other sessions")
        .y_desc("small still reply, ms (median)")
        .draw()
        .drawn()?;
    let colour = crate::chart::PALETTE[0];
    chart
        .draw_series(LineSeries::new(
            rows.iter().map(|r| (r.0 as f64, r.1)),
            colour.stroke_width(2),
        ))
        .drawn()?;
    chart
        .draw_series(rows.iter().map(|r| Circle::new((r.0 as f64, r.1), 4, colour.filled())))
        .drawn()?;
    root.present().drawn()?;
    Ok(())
}
