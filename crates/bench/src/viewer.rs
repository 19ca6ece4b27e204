//! `cvol-bench viewer`: the hybrid viewer in headless Chromium against `cvol serve` on
//! loopback, as a user drives it — the page loaded, the cube opened, then drags (orbit) each
//! followed by a pause for the still. Per session: navigation to the first proxy frame, proxy
//! frame times while dragging, each still's request to its being on screen beside the server's
//! time for it, and the bytes moved per minute of the session; and selection to the finest
//! proxy level the page streams, with each codec kind (`--codecs`, the page's `?codec=`) on a
//! link the bench can throttle (`--throttle-mbit`: a loopback proxy paces what the host sends).
//! A fresh browser per session, so
//! nothing is compiled or cached from the one before. Here Chromium draws with SwiftShader (the
//! CPU); a real GPU changes the frame times, not the policy.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context, Result};
use client::browser::Browser;
use client::HostProcess;
use serde_json::Value;

use crate::median;

#[derive(clap::Args)]
pub struct Options {
    /// FITS or HDF5 cubes to view besides the demo cube.
    pub files: Vec<PathBuf>,
    /// Where the demo cube is made once and kept.
    #[arg(long, default_value = "target/bench-viewer")]
    pub work_dir: PathBuf,
    /// Where the CSV and chart go.
    #[arg(long, default_value = "docs/bench")]
    pub out_dir: PathBuf,
    /// Sessions per cube (medians over them).
    #[arg(long, default_value_t = 3)]
    pub sessions: usize,
    /// Drags per session, each followed by a pause for the still.
    #[arg(long, default_value_t = 6)]
    pub drags: usize,
    /// The proxy's codec kinds, each a set of sessions in the same run (`?codec=` of the page).
    #[arg(long, value_delimiter = ',', default_value = "zfp,sz3")]
    pub codecs: Vec<String>,
    /// `cvol` binaries to serve the page, each a set of sessions in the same run (a before and
    /// an after compared on one machine at one time); default the one built beside this bench.
    #[arg(long = "cvol")]
    pub binaries: Vec<PathBuf>,
    /// Pace what the host sends to this many megabits per second (a loopback proxy shared by
    /// the session's connections), as a remote user's link would.
    #[arg(long)]
    pub throttle_mbit: Option<f64>,
}

/// One session's figures (ms, bytes).
struct Session {
    first_proxy_from_load: f64,
    first_proxy_from_selection: f64,
    finest_proxy_from_selection: f64,
    /// Payload bytes of the streams up to the finest level.
    proxy_bytes: f64,
    /// The finest level shown (`xy×xy×z`).
    finest_level: String,
    drag_frames: Vec<f64>,
    request_to_still: Vec<f64>,
    still_server: Vec<f64>,
    bytes_per_minute: f64,
}

fn float(value: &Value, what: &str) -> Result<f64> {
    value.as_f64().ok_or_else(|| anyhow!("{what}: not a number ({value})"))
}

fn finite(values: Vec<f64>) -> Vec<f64> {
    values.into_iter().filter(|v| v.is_finite()).collect()
}

fn floats(value: &Value) -> Vec<f64> {
    value.as_array().map(|a| a.iter().filter_map(Value::as_f64).collect()).unwrap_or_default()
}

/// The viewer's state: `VolumeView`'s since it became a component, the page's global before
/// (so that one run can compare the binaries of either side).
const STATE: &str = "(window.cvolView ? window.cvolView.state : window.cvolViewer)";

fn session(http: &str, file: &str, codec: &str, drags: usize) -> Result<Session> {
    let mut browser = Browser::launch()?;
    let started = Instant::now();
    browser.navigate(&format!("{http}/viewer.html?file={file}&codec={codec}"))?;
    browser.wait_for(
        &format!("(() => {{ const v = {STATE}; return !!v && (v.errors.length > 0 || (v.ready && v.stillsShown >= 1 && v.timings.finestProxy !== null)); }})()"),
        Duration::from_secs(300),
    )?;
    let errors = browser.evaluate(&format!("{STATE}.errors"))?;
    if errors.as_array().is_some_and(|e| !e.is_empty()) {
        return Err(anyhow!("the viewer reported errors: {errors}"));
    }
    let timings = browser.evaluate(&format!("{STATE}.timings"))?;
    // No proxy frame at all when the still is on screen before the first level (nothing is
    // drawn beneath a still): NaN, left out of the medians.
    let first_proxy_from_load = timings["firstProxyFromLoad"].as_f64().unwrap_or(f64::NAN);
    let first_proxy_from_selection = timings["firstProxy"].as_f64().unwrap_or(f64::NAN);
    let finest_proxy_from_selection = float(&timings["finestProxy"], "finestProxy")?;
    // The page asks for SZ3 only where the host lists it: check it got what the run is about.
    let kinds = browser.evaluate(&format!("{STATE}.streams.map((s) => s.kind)"))?;
    if kinds.as_array().is_some_and(|k| k.iter().any(|k| k != codec)) {
        return Err(anyhow!("asked for {codec}, the streams were {kinds}"));
    }
    let finest_level =
        browser.evaluate(&format!("{STATE}.level"))?.as_str().unwrap_or_default().to_string();
    let proxy_bytes = float(
        &browser.evaluate(&format!("{STATE}.streams.reduce((sum, s) => sum + s.bytes, 0)"))?,
        "the streams' bytes",
    )?;
    let centre = browser.evaluate(
        "(() => { const r = (document.querySelector('.cvol-proxy') ?? document.getElementById('proxy')).getBoundingClientRect(); return [r.x + r.width / 2, r.y + r.height / 2]; })()",
    )?;
    let (x, y) = (float(&centre[0], "x")?, float(&centre[1], "y")?);
    let mut drag_frames = Vec::new();
    for drag in 0..drags {
        let frames_before = browser.evaluate(&format!("{STATE}.timings.frames.length"))?;
        let shown = browser.evaluate(&format!("{STATE}.stillsShown"))?;
        let direction = if drag % 2 == 0 { 1.0 } else { -1.0 };
        browser.mouse("mousePressed", x, y)?;
        // A second of dragging: a move every 16 ms, as a pointer at 60 Hz.
        let moving = Instant::now();
        let mut step = 0;
        while moving.elapsed() < Duration::from_secs(1) {
            step += 1;
            browser.mouse(
                "mouseMoved",
                x + direction * 2.0 * step as f64,
                y + step as f64 * 0.5,
            )?;
            std::thread::sleep(Duration::from_millis(16));
        }
        browser.mouse("mouseReleased", x + direction * 2.0 * step as f64, y + step as f64 * 0.5)?;
        let frames = browser.evaluate(&format!(
            "{STATE}.timings.frames.slice({})",
            frames_before.as_u64().unwrap_or(0)
        ))?;
        drag_frames.extend(floats(&frames));
        browser.wait_for(&format!("{STATE}.stillsShown > {shown}"), Duration::from_secs(60))?;
    }
    let timings = browser.evaluate(&format!("{STATE}.timings"))?;
    let bytes = float(&browser.evaluate(&format!("{STATE}.bytesReceived"))?, "bytesReceived")?;
    let minutes = started.elapsed().as_secs_f64() / 60.0;
    Ok(Session {
        first_proxy_from_load,
        first_proxy_from_selection,
        finest_proxy_from_selection,
        proxy_bytes,
        finest_level,
        drag_frames,
        // The first still after load is the page's; the drags' are what a user waits for.
        request_to_still: floats(&timings["requestToStill"]).into_iter().skip(1).collect(),
        still_server: floats(&timings["stillServer"]).into_iter().skip(1).collect(),
        bytes_per_minute: bytes / minutes,
    })
}

#[derive(serde::Serialize)]
struct Row {
    #[serde(rename = "cube")]
    name: String,
    host: String,
    codec: String,
    #[serde(rename = "link_mbit")]
    link: String,
    #[serde(rename = "first_proxy_from_load_ms", serialize_with = "crate::table::fixed::<0, _>")]
    first_proxy_from_load: f64,
    #[serde(
        rename = "first_proxy_from_selection_ms",
        serialize_with = "crate::table::fixed::<0, _>"
    )]
    first_proxy_from_selection: f64,
    #[serde(
        rename = "finest_proxy_from_selection_ms",
        serialize_with = "crate::table::fixed::<0, _>"
    )]
    finest_proxy_from_selection: f64,
    #[serde(rename = "proxy_mib", serialize_with = "crate::table::fixed::<2, _>")]
    proxy_mib: f64,
    finest_level: String,
    #[serde(rename = "drag_frame_median_ms", serialize_with = "crate::table::fixed::<0, _>")]
    drag_frame: f64,
    #[serde(rename = "drag_frame_p90_ms", serialize_with = "crate::table::fixed::<0, _>")]
    drag_frame_p90: f64,
    #[serde(rename = "request_to_still_ms", serialize_with = "crate::table::fixed::<0, _>")]
    request_to_still: f64,
    #[serde(rename = "still_server_ms", serialize_with = "crate::table::fixed::<0, _>")]
    still_server: f64,
    #[serde(rename = "still_overhead_ms", serialize_with = "crate::table::fixed::<0, _>")]
    still_overhead: f64,
    #[serde(rename = "mib_per_session_minute", serialize_with = "crate::table::fixed::<2, _>")]
    mib_per_minute: f64,
}

pub fn run(options: Options) -> Result<()> {
    let demo = options.work_dir.join("demo");
    if !demo.join("demo-galaxy.hdf5").exists() {
        crate::write_demo(&demo)?;
    }
    let mut cubes = vec![("demo galaxy (synthetic)".to_string(), demo, "demo-galaxy.hdf5".into())];
    for file in &options.files {
        let canonical = file.canonicalize().with_context(|| file.display().to_string())?;
        let folder = canonical.parent().map(Path::to_path_buf).unwrap_or_default();
        let name = canonical.file_name().unwrap_or_default().to_string_lossy().into_owned();
        cubes.push((name.clone(), folder, name));
    }
    let binaries =
        if options.binaries.is_empty() { vec![crate::cvol()?] } else { options.binaries.clone() };
    let mut rows = Vec::new();
    let link = options.throttle_mbit.map_or("loopback".to_string(), |m| format!("{m}"));
    let binaries = &binaries;
    let runs = cubes.iter().flat_map(|c| {
        options.codecs.iter().flat_map(move |k| binaries.iter().map(move |b| (c, k, b)))
    });
    for ((name, folder, file), codec, binary) in runs {
        let exe = binary.to_string_lossy().into_owned();
        let host_name = binary.file_name().unwrap_or_default().to_string_lossy().into_owned();
        let host = HostProcess::start(&[exe.clone(), "serve".into()], folder)?;
        let mut http = host.url.replace("ws://", "http://");
        let throttle = match options.throttle_mbit {
            Some(megabits) => {
                let target = http.trim_start_matches("http://").trim_end_matches('/').to_string();
                let throttle = crate::throttle::Throttle::start(&target, megabits)?;
                http = format!("http://{}", throttle.address);
                Some(throttle)
            }
            None => None,
        };
        let sessions: Vec<Session> = (0..options.sessions)
            .map(|_| session(&http, file, codec, options.drags))
            .collect::<Result<_>>()?;
        drop(throttle);
        host.stop()?;
        let all = |f: &dyn Fn(&Session) -> Vec<f64>| -> Vec<f64> {
            sessions.iter().flat_map(f).collect()
        };
        let mut frames = all(&|s| s.drag_frames.clone());
        frames.sort_by(f64::total_cmp);
        let p90 = frames.get(frames.len() * 9 / 10).copied().unwrap_or(f64::NAN);
        // Overhead: on screen after the request, less the server's time, per still.
        let mut overhead: Vec<f64> = sessions
            .iter()
            .flat_map(|s| s.request_to_still.iter().zip(&s.still_server).map(|(a, b)| a - b))
            .collect();
        let row = Row {
            name: name.clone(),
            host: host_name.clone(),
            codec: codec.clone(),
            link: link.clone(),
            finest_proxy_from_selection: median(&mut all(&|s| vec![s.finest_proxy_from_selection])),
            proxy_mib: median(&mut all(&|s| vec![s.proxy_bytes])) / 1048576.0,
            finest_level: sessions.last().map(|s| s.finest_level.clone()).unwrap_or_default(),
            first_proxy_from_load: median(&mut finite(all(&|s| vec![s.first_proxy_from_load]))),
            first_proxy_from_selection: median(&mut finite(all(&|s| {
                vec![s.first_proxy_from_selection]
            }))),
            drag_frame: median(&mut frames),
            drag_frame_p90: p90,
            request_to_still: median(&mut all(&|s| s.request_to_still.clone())),
            still_server: median(&mut all(&|s| s.still_server.clone())),
            still_overhead: median(&mut overhead),
            mib_per_minute: median(&mut all(&|s| vec![s.bytes_per_minute])) / 1048576.0,
        };
        println!(
            "{name} ({codec}, {host_name}, link {link} Mbit/s): finest proxy level {} {:.0} ms after selection \
             ({:.2} MiB of proxy); ",
            row.finest_level, row.finest_proxy_from_selection, row.proxy_mib
        );
        println!(
            "  first proxy frame {:.0} ms after navigation ({:.0} ms after selection); \
             frames while dragging median {:.0} ms, p90 {:.0} ms ({} frames); still on screen \
             {:.0} ms after its request, server {:.0} ms, so +{:.0} ms (median over {} stills); \
             {:.1} MiB per session minute",
            row.first_proxy_from_load,
            row.first_proxy_from_selection,
            row.drag_frame,
            row.drag_frame_p90,
            frames.len(),
            row.request_to_still,
            row.still_server,
            row.still_overhead,
            overhead.len(),
            row.mib_per_minute
        );
        rows.push(row);
    }
    crate::table::write(&options.out_dir.join("viewer.csv"), &rows)?;
    chart(&options.out_dir.join("viewer.svg"), &rows)?;
    println!("wrote viewer.csv and viewer.svg to {}", options.out_dir.display());
    Ok(())
}

fn chart(path: &Path, rows: &[Row]) -> Result<()> {
    crate::chart::grouped_bars(
        path,
        "the viewer in headless Chromium (SwiftShader), medians, ms",
        "ms",
        rows,
        |r| format!("{} ({}, {}, {})", r.name, r.codec, r.host, r.link),
        &[
            ("selection to finest proxy level", |r| r.finest_proxy_from_selection),
            ("navigation to first proxy frame", |r| r.first_proxy_from_load),
            ("proxy frame while dragging", |r| r.drag_frame),
            ("still: server time", |r| r.still_server),
            ("still: request to on screen", |r| r.request_to_still),
            ("still: beyond the server's time", |r| r.still_overhead.max(0.0)),
        ],
    )
}
