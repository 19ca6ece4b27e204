//! `cvol-bench client`: brick decoding where the browser client runs it — the WebAssembly
//! decoder in Node and in headless Chromium, on the main thread and in a pool of 1 and 2
//! workers — against native libzfp (the Rust decoder, one thread) on the same payloads, in the
//! same run. The payloads are what `cvol serve` sends for full-resolution bricks of the demo
//! cube and of the cubes given (real ones: `../shared/data`): ZFP precision 12 (the default) and
//! SZ3 at 1 σ (`--codecs`), each decoded the same three ways. And the first page's load time to
//! the demo cube's coarsest level on screen.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use client::browser::Browser;
use client::{Client, HostProcess};
use serde_json::{json, Value};

use crate::median;

/// What `cvol-bench client` measures, and where it writes.
#[derive(clap::Args)]
pub struct Options {
    /// FITS or HDF5 cubes whose full-resolution bricks to add.
    pub files: Vec<PathBuf>,
    /// Where the demo cube is made once and kept.
    #[arg(long, default_value = "target/bench-client")]
    pub work_dir: PathBuf,
    /// Where the CSV and chart go.
    #[arg(long, default_value = "docs/bench")]
    pub out_dir: PathBuf,
    /// Timed rounds over the bricks per figure (after warm-up); medians are reported.
    #[arg(long, default_value_t = 7)]
    pub repeat: usize,
    /// Full-resolution bricks per cube (spread over the cube, its edge bricks included).
    #[arg(long, default_value_t = 48)]
    pub bricks: usize,
    /// The codecs whose payloads are decoded: `zfp` (precision 12), `sz3` (accuracy 1 σ).
    #[arg(long, value_delimiter = ',', default_value = "zfp,sz3")]
    pub codecs: Vec<String>,
}

/// The Volume request's codec for a `--codecs` name, and the bench page's parameters for it.
fn codec_of(name: &str) -> Result<(Value, &'static str)> {
    match name {
        "zfp" => Ok((json!({"mode": "precision", "value": 12}), "precision=12")),
        "sz3" => {
            Ok((json!({"kind": "sz3", "mode": "accuracy_sigma", "value": 1}), "codec=sz3&sigma=1"))
        }
        other => bail!("codec {other:?}: zfp or sz3"),
    }
}

/// One cube's figures, MB/s of decoded float32.
struct Row {
    name: String,
    bricks: usize,
    voxels: u64,
    payload_bytes: usize,
    native: f64,
    node: f64,
    node_pool: [f64; 2],
    chromium: f64,
    chromium_pool: [f64; 2],
}

/// A row of `client.csv`.
#[derive(serde::Serialize)]
struct ClientCsv<'a> {
    cube: &'a str,
    bricks: usize,
    voxels: u64,
    payload_bytes: usize,
    #[serde(serialize_with = "crate::table::fixed::<1, _>")]
    native_mb_s: f64,
    #[serde(serialize_with = "crate::table::fixed::<1, _>")]
    node_mb_s: f64,
    #[serde(serialize_with = "crate::table::fixed::<1, _>")]
    node_pool1_mb_s: f64,
    #[serde(serialize_with = "crate::table::fixed::<1, _>")]
    node_pool2_mb_s: f64,
    #[serde(serialize_with = "crate::table::fixed::<1, _>")]
    chromium_mb_s: f64,
    #[serde(serialize_with = "crate::table::fixed::<1, _>")]
    chromium_pool1_mb_s: f64,
    #[serde(serialize_with = "crate::table::fixed::<1, _>")]
    chromium_pool2_mb_s: f64,
}

const NODE_SCRIPT: &str = include_str!("node_decode.mjs");

/// The payloads the host sends for `ids` of the finest level.
fn fetch(url: &str, file: &str, count: usize, codec: &Value) -> Result<(Vec<u64>, Vec<Vec<u8>>)> {
    let mut client = Client::connect(url)?;
    client.expect("FileList")?;
    client.send(&json!({"type": "FileSelect", "file": file}))?;
    let description = client.expect("BigFileDimensions")?.json;
    let bricks = &description["levels"][0]["bricks"];
    let total: u64 = (0..3).map(|axis| bricks[axis].as_u64().unwrap_or(1)).product();
    let wanted = (count as u64).min(total);
    // Evenly spread ids, the last brick (a corner: edge-sized on every axis) included.
    let ids: Vec<u64> = (0..wanted).map(|i| (i * (total - 1)) / (wanted - 1).max(1)).collect();
    client.send(
        &json!({"type": "Volume", "level": {"xy": 1, "z": 1}, "bricks": ids, "binary": true, "codec": codec}),
    )?;
    let mut payloads = Vec::new();
    loop {
        let frame = client.receive()?;
        match frame.json["type"].as_str() {
            Some("Volume") => payloads.push(frame.payload),
            Some("VolumeDone") => break,
            _ => bail!("{file}: {}", frame.json),
        }
    }
    client.close();
    Ok((ids, payloads))
}

/// Decodes per timed round: a set of few bricks is decoded several times over, so that a round
/// is long enough to time and to share between two workers.
const DECODES_PER_ROUND: usize = 192;

fn passes(payloads: &[Vec<u8>]) -> usize {
    DECODES_PER_ROUND.div_ceil(payloads.len().max(1))
}

fn native_rate(payloads: &[Vec<u8>], voxels: u64, repeat: usize) -> Result<f64> {
    let mut decoder = codec::Decoder::new();
    let passes = passes(payloads);
    let megabytes = (passes as u64 * voxels) as f64 * 4.0 / 1e6;
    let mut rates = Vec::new();
    for round in 0..repeat + 1 {
        let started = Instant::now();
        for payload in std::iter::repeat_n(payloads, passes).flatten() {
            std::hint::black_box(decoder.decode(payload)?);
        }
        if round > 0 {
            rates.push(megabytes / started.elapsed().as_secs_f64());
        }
    }
    Ok(median(&mut rates))
}

fn voxels_of(payloads: &[Vec<u8>]) -> u64 {
    payloads
        .iter()
        .map(|p| {
            (16..28)
                .step_by(4)
                .map(|at| u32::from_le_bytes(p[at..at + 4].try_into().unwrap()) as u64)
                .product::<u64>()
        })
        .sum()
}

fn node_rates(payloads: &[Vec<u8>], repeat: usize) -> Result<Value> {
    let dir = tempfile::tempdir()?;
    web::write_to(&dir.path().join("assets"))?;
    let payload_dir = dir.path().join("payloads");
    std::fs::create_dir_all(&payload_dir)?;
    for (index, payload) in payloads.iter().enumerate() {
        std::fs::write(payload_dir.join(format!("{index:05}.payload")), payload)?;
    }
    let script = dir.path().join("bench.mjs");
    std::fs::write(&script, NODE_SCRIPT)?;
    let output = Command::new("node")
        .arg(&script)
        .env("CVOL_WEB_ASSETS", dir.path().join("assets"))
        .env("CVOL_BENCH_PAYLOADS", &payload_dir)
        .env("CVOL_BENCH_ROUNDS", repeat.to_string())
        .env("CVOL_BENCH_PASSES", passes(payloads).to_string())
        .output()
        .context("running node (scripts/install-deps installs it)")?;
    if !output.status.success() {
        bail!("node: {}", String::from_utf8_lossy(&output.stderr));
    }
    serde_json::from_slice(&output.stdout).context("node's report")
}

fn chromium_rates(
    url: &str,
    file: &str,
    codec: &str,
    ids: &[u64],
    passes: usize,
    repeat: usize,
) -> Result<Value> {
    let mut browser = Browser::launch()?;
    let http = url.replace("ws://", "http://");
    let ids: Vec<String> = ids.iter().map(u64::to_string).collect();
    browser.navigate(&format!(
        "{http}/bench.html?file={file}&{codec}&xy=1&z=1&rounds={repeat}&passes={passes}&bricks={}",
        ids.join(",")
    ))?;
    browser.wait_for("window.benchReport && window.benchReport.done", Duration::from_secs(600))?;
    let report: Value = serde_json::from_str(
        browser.evaluate("JSON.stringify(window.benchReport)")?.as_str().unwrap_or("{}"),
    )?;
    if !report["error"].is_null() {
        bail!("the benchmark page: {}", report["error"]);
    }
    Ok(report)
}

/// Milliseconds from navigation to the coarsest level drawn, for the first page with `file`
/// (a fresh browser each time: nothing compiled or cached from the run before).
fn page_load(url: &str, file: &str, repeat: usize) -> Result<Vec<f64>> {
    let http = url.replace("ws://", "http://");
    (0..repeat)
        .map(|_| {
            let mut browser = Browser::launch()?;
            browser.navigate(&format!("{http}/stream.html?file={file}"))?;
            let value = browser.wait_for(
                "window.cvolReport && window.cvolReport.coarsestOnScreenMs",
                Duration::from_secs(60),
            )?;
            rate(&value)
        })
        .collect()
}

fn rate(value: &Value) -> Result<f64> {
    value.as_f64().ok_or_else(|| anyhow!("a missing figure: {value}"))
}

pub fn run(options: Options) -> Result<()> {
    let demo = options.work_dir.join("demo");
    if !demo.join("demo-galaxy.hdf5").exists() {
        crate::write_demo(&demo)?;
    }
    let mut cubes =
        vec![("demo galaxy (synthetic)".to_string(), demo.clone(), "demo-galaxy.hdf5".to_string())];
    for file in &options.files {
        let canonical = file.canonicalize().with_context(|| file.display().to_string())?;
        let folder = canonical.parent().map(Path::to_path_buf).unwrap_or_default();
        let name = canonical.file_name().unwrap_or_default().to_string_lossy().into_owned();
        cubes.push((name.clone(), folder, name));
    }
    let exe = crate::cvol()?.to_string_lossy().into_owned();
    let mut rows = Vec::new();
    for ((cube_name, folder, file), codec) in
        cubes.iter().flat_map(|c| options.codecs.iter().map(move |k| (c, k)))
    {
        let name = &format!("{cube_name} ({codec})");
        let (request_codec, page_codec) = codec_of(codec)?;
        let host = HostProcess::start(&[exe.clone(), "serve".into()], folder)?;
        let (ids, payloads) = fetch(&host.url, file, options.bricks, &request_codec)?;
        let voxels = voxels_of(&payloads);
        let native = native_rate(&payloads, voxels, options.repeat)?;
        let node = node_rates(&payloads, options.repeat)?;
        let chromium =
            chromium_rates(&host.url, file, page_codec, &ids, passes(&payloads), options.repeat)?;
        if rows.is_empty() {
            let mut loads = page_load(&host.url, file, options.repeat)?;
            println!(
                "{name}: page load to the coarsest level on screen, median {:.0} ms (runs {:?})",
                median(&mut loads),
                loads.iter().map(|ms| ms.round()).collect::<Vec<_>>()
            );
        }
        host.stop()?;
        let row = Row {
            name: name.clone(),
            bricks: payloads.len(),
            voxels,
            payload_bytes: payloads.iter().map(Vec::len).sum(),
            native,
            node: rate(&node["mainThreadMBps"])?,
            node_pool: [rate(&node["pool"]["1"])?, rate(&node["pool"]["2"])?],
            chromium: rate(&chromium["mainThreadMBps"])?,
            chromium_pool: [rate(&chromium["pool"]["1"])?, rate(&chromium["pool"]["2"])?],
        };
        println!(
            "{name}: {} bricks ({:.1} bits/voxel): native {:.0} MB/s; Node {:.0} ({:.2}×), \
             pool 1→2 workers {:.0}→{:.0} ({:.2}×); Chromium {:.0} ({:.2}×), pool {:.0}→{:.0} ({:.2}×)",
            row.bricks,
            8.0 * row.payload_bytes as f64 / row.voxels as f64,
            row.native,
            row.node,
            row.node / row.native,
            row.node_pool[0],
            row.node_pool[1],
            row.node_pool[1] / row.node_pool[0],
            row.chromium,
            row.chromium / row.native,
            row.chromium_pool[0],
            row.chromium_pool[1],
            row.chromium_pool[1] / row.chromium_pool[0],
        );
        rows.push(row);
    }
    crate::table::write(
        &options.out_dir.join("client.csv"),
        rows.iter().map(|r| ClientCsv {
            cube: &r.name,
            bricks: r.bricks,
            voxels: r.voxels,
            payload_bytes: r.payload_bytes,
            native_mb_s: r.native,
            node_mb_s: r.node,
            node_pool1_mb_s: r.node_pool[0],
            node_pool2_mb_s: r.node_pool[1],
            chromium_mb_s: r.chromium,
            chromium_pool1_mb_s: r.chromium_pool[0],
            chromium_pool2_mb_s: r.chromium_pool[1],
        }),
    )?;
    chart(&options.out_dir.join("client.svg"), &rows)?;
    println!("wrote client.csv and client.svg to {}", options.out_dir.display());
    Ok(())
}

fn chart(path: &Path, rows: &[Row]) -> Result<()> {
    crate::chart::grouped_bars(
        path,
        "brick decoding, ZFP precision 12 and SZ3 at 1σ (MB/s of float32 decoded, median)",
        "MB/s",
        rows,
        |r| r.name.clone(),
        &[
            ("native (libzfp, our SZ3 decoder), 1 thread", |r| r.native),
            ("WebAssembly, Node", |r| r.node),
            ("WebAssembly, Chromium", |r| r.chromium),
            ("Chromium, 1 worker", |r| r.chromium_pool[0]),
            ("Chromium, 2 workers", |r| r.chromium_pool[1]),
        ],
    )
}
