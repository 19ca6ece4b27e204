//! The browser client in a real browser: Debian's headless Chromium against `cvol serve` on
//! loopback with the demo cube. The page must load without a console error, stream the
//! coarsest level and a finer one, and decode every brick to exactly the Rust decoder's voxels
//! (a checksum per brick, compared with the Rust client's for the same request); the library's
//! API (typed errors, cancellation, keep-alive, JSON bricks, images) is driven from the page.
//! A screenshot is kept in the target folder (`target/tmp/browser/`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use client::browser::Browser;
use client::{Client, HostProcess};
use serde_json::{json, Value};

/// FNV-1a over the voxels' 32-bit words, as app.js computes it.
fn checksum(values: &[f32]) -> String {
    let mut hash: u32 = 0x811c_9dc5;
    for value in values {
        hash = (hash ^ value.to_bits()).wrapping_mul(0x0100_0193);
    }
    format!("{hash:08x}")
}

fn demo_folder() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let status = Command::new(env!("CARGO_BIN_EXE_cvol"))
        .args(["demo", "--out"])
        .arg(dir.path())
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    dir
}

fn serve(dir: &Path) -> HostProcess {
    serve_with(dir, &[])
}

fn serve_with(dir: &Path, extra: &[&str]) -> HostProcess {
    let mut command: Vec<String> =
        [env!("CARGO_BIN_EXE_cvol"), "serve", "--threads", "2"].map(String::from).to_vec();
    command.extend(extra.iter().map(|a| a.to_string()));
    HostProcess::start(&command, dir).unwrap()
}

fn artifact(name: &str) -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join("browser").join(name)
}

/// Per brick id, the checksum of what the Rust decoder makes of the host's bricks for `level`.
fn rust_checksums(url: &str, file: &str, level: &Value) -> HashMap<String, String> {
    let mut client = Client::connect(url).unwrap();
    client.expect("FileList").unwrap();
    client.send(&json!({"type": "FileSelect", "file": file})).unwrap();
    client.expect("BigFileDimensions").unwrap();
    client.send(&json!({"type": "Volume", "level": level, "binary": true})).unwrap();
    let mut decoder = codec::Decoder::new();
    let mut sums = HashMap::new();
    loop {
        let frame = client.receive().unwrap();
        match frame.json["type"].as_str() {
            Some("Volume") => {
                let brick = decoder.decode(&frame.payload).unwrap();
                sums.insert(frame.json["brick"].to_string(), checksum(&brick.values));
            }
            Some("VolumeDone") => break,
            other => panic!("unexpected {other:?}: {}", frame.json),
        }
    }
    client.close();
    sums
}

/// The first page's `window.cvolReport` once it has finished (or failed).
fn finished_report(browser: &mut Browser) -> Value {
    browser
        .wait_for(
            "window.cvolReport && (window.cvolReport.ready || window.cvolReport.errors.length > 0)",
            Duration::from_secs(120),
        )
        .unwrap();
    let text = browser.evaluate("JSON.stringify(window.cvolReport)").unwrap();
    serde_json::from_str(text.as_str().unwrap()).unwrap()
}

#[test]
fn the_first_page_streams_the_demo_cube_bit_for_bit() {
    let dir = demo_folder();
    let host = serve(dir.path());
    let http = host.url.replace("ws://", "http://");
    let mut browser = Browser::launch().unwrap();
    browser.navigate(&format!("{http}/stream.html?file=demo-galaxy.hdf5&verify")).unwrap();
    let report = finished_report(&mut browser);
    browser.screenshot(&artifact("first-page.png")).unwrap();
    assert_eq!(report["errors"], json!([]), "{report}");
    assert!(browser.errors.is_empty(), "console errors: {:?}", browser.errors);
    let streams = report["streams"].as_array().unwrap();
    assert_eq!(streams.len(), 2, "the coarsest level, then a finer one: {report}");
    for stream in streams {
        assert_eq!(stream["done"], true);
        let name = stream["level"].as_str().unwrap();
        let factors: Vec<u64> = name.split('×').map(|f| f.parse().unwrap()).collect();
        let level = json!({"xy": factors[0], "z": factors[2]});
        let expected = rust_checksums(&host.url, "demo-galaxy.hdf5", &level);
        let hashes = stream["hashes"].as_object().unwrap();
        assert_eq!(hashes.len(), expected.len(), "level {name}: every brick once");
        assert_eq!(stream["count"].as_u64().unwrap() as usize, expected.len());
        for (brick, sum) in hashes {
            assert_eq!(
                Some(sum.as_str().unwrap()),
                expected.get(brick).map(String::as_str),
                "level {name}, brick {brick}"
            );
        }
        println!(
            "level {name}: {} bricks, {} bytes, {:.0} ms",
            expected.len(),
            stream["bytes"],
            stream["elapsedMs"].as_f64().unwrap()
        );
    }
    println!(
        "coarsest level on screen {:.0} ms after navigation",
        report["coarsestOnScreenMs"].as_f64().unwrap()
    );
    // The projection shows structure: many distinct colours on the canvas, not one.
    let colours = browser
        .evaluate(
            "(() => { const c = document.getElementById('projection'); \
             const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data; \
             const s = new Set(); for (let i = 0; i < d.length; i += 4) s.add(d[i] << 16 | d[i+1] << 8 | d[i+2]); \
             return s.size; })()",
        )
        .unwrap();
    assert!(colours.as_u64().unwrap() > 100, "{colours} colours on the canvas");
    let png = std::fs::read(artifact("first-page.png")).unwrap();
    assert!(png.len() > 10_000, "a {}-byte screenshot", png.len());
    drop(browser);
    host.stop().unwrap();
}

#[test]
fn the_page_works_when_a_token_is_required() {
    let dir = demo_folder();
    let host = serve_with(dir.path(), &["--require-token"]);
    let (url, token) = host.url.split_once("/?token=").unwrap();
    let http = url.replace("ws://", "http://");
    let mut browser = Browser::launch().unwrap();
    // The token in the page's URL: its scripts, decoder and workers then come with the cookie
    // the host sets, its WebSocket with the token in its URL.
    browser.navigate(&format!("{http}/stream.html?token={token}&file=demo-galaxy.hdf5")).unwrap();
    let report = finished_report(&mut browser);
    assert_eq!(report["errors"], json!([]), "{report}");
    assert!(browser.errors.is_empty(), "console errors: {:?}", browser.errors);
    assert!(report["streams"].as_array().unwrap().iter().all(|s| s["done"] == true), "{report}");
    // Without the token the same page is refused.
    let mut stranger = Browser::launch().unwrap();
    stranger.navigate(&format!("{http}/stream.html?file=demo-galaxy.hdf5")).unwrap();
    let body = stranger.evaluate("document.body.innerText").unwrap();
    assert!(body.as_str().unwrap().contains("requires a token"), "{body}");
    drop((browser, stranger));
    host.stop().unwrap();
}

const LIBRARY_CHECKS: &str = r#"(async () => {
  const cvol = await import("/cvol/index.js");
  const out = {};
  const pool = await cvol.DecoderPool.create({ size: 2 });
  const client = await cvol.CvolClient.connect(`ws://${location.host}/`, { decoder: pool, pingIntervalMs: 0 });
  out.list = (await client.listFiles()).entries.map((e) => e.name);
  try { await client.selectFile("no-such.fits"); out.missing = "accepted"; }
  catch (e) { out.missing = { cls: e instanceof cvol.CvolError, code: e.code, type: e.requestType, message: e.message }; }
  try { await client.listFiles("../.."); out.outside = "accepted"; }
  catch (e) { out.outside = e.code; }
  const dims = await client.selectFile("demo-galaxy.hdf5");
  out.dimensions = dims.dimensions;
  const sum = (values) => { const w = new Uint32Array(values.buffer, values.byteOffset, values.length); let h = 0x811c9dc5;
    for (let i = 0; i < w.length; i++) h = Math.imul(h ^ w[i], 0x01000193); return (h >>> 0).toString(16).padStart(8, "0"); };
  const collect = async (binary) => { const sums = {}; let progress = [];
    const stream = client.streamVolume({ level: dims.coarsest, binary });
    for await (const b of stream) { sums[b.brick] = sum(b.values); progress.push([b.index, b.count, b.bytes > 0]); }
    return { sums, progress, done: await stream.done }; };
  const binary = await collect(true);
  const text = await collect(false);
  out.jsonEqualsBinary = JSON.stringify(binary.sums) === JSON.stringify(text.sums) && Object.keys(binary.sums).length > 0;
  out.progress = binary.progress;
  out.done = binary.done;
  // Cancel the finest level after its first brick: the iterator ends, done rejects, the
  // connection keeps answering.
  const finest = dims.levels[0];
  const stream = client.streamVolume({ level: { xy: finest.xy, z: finest.z } });
  let seen = 0;
  for await (const _ of stream) { seen++; stream.cancel(); }
  out.cancelled = { seen, done: await stream.done.then(() => "resolved", (e) => e.name) };
  out.afterCancel = (await client.listFiles()).entries.length;
  client.ping();
  const t0 = performance.now();
  while (client.lastPong === null && performance.now() - t0 < 5000) await new Promise((r) => setTimeout(r, 10));
  out.pong = client.lastPong !== null;
  const view = { width: 64, height: 48, camera: { position: [125, -400, 60], focal_point: [125, 115, 60], view_up: [0, 0, 1] },
    transfer_function: { colors: [[0, 0, 0, 0], [1, 1, 1, 1]], opacity: [[0, 0], [1, 1]] } };
  const image = await client.requestImage(view);
  out.image = { format: image.format, magic: [image.data[0], image.data[1]], width: image.width };
  let previews = 0;
  const progressive = await client.requestImage({ ...view, progressive: true, format: "png" }, { onPreview: () => previews++ });
  out.progressive = { previews, stage: progressive.stage, png: image.data.length > 0 && progressive.data[1] === 0x50 };
  const first = client.requestImage({ ...view, jitter_seed: 1 });
  const second = client.requestImage({ ...view, jitter_seed: 2 });
  out.superseded = await Promise.allSettled([first, second]).then((r) => r.map((x) => x.status === "fulfilled" ? "image" : x.reason.name));
  try { await client.requestImage({ ...view, width: 0 }); out.badImage = "accepted"; } catch (e) { out.badImage = e.code; }
  const closed = new Promise((r) => client.addEventListener("close", r, { once: true }));
  client.close();
  await closed;
  out.afterClose = await client.streamVolume({ level: dims.coarsest }).done.then(() => "resolved", (e) => e.name);
  pool.close();
  return JSON.stringify(out);
})()"#;

#[test]
fn the_client_library_works_in_chromium() {
    let dir = demo_folder();
    let host = serve(dir.path());
    let http = host.url.replace("ws://", "http://");
    let mut browser = Browser::launch().unwrap();
    // Any page of the host's origin will do; the checks import the library themselves.
    browser.navigate(&format!("{http}/bench.html?none")).unwrap();
    let text = browser.evaluate(LIBRARY_CHECKS).unwrap();
    let out: Value = serde_json::from_str(text.as_str().expect("a JSON string")).unwrap();
    println!("{out:#}");
    assert_eq!(out["list"], json!(["demo-galaxy.fits", "demo-galaxy.hdf5"]));
    assert_eq!(out["missing"]["cls"], true);
    assert_eq!(out["missing"]["code"], "unknown_file");
    assert_eq!(out["missing"]["type"], "FileSelect");
    assert_eq!(out["outside"], "unknown_file");
    assert_eq!(out["dimensions"], json!([250, 230, 120]));
    assert_eq!(out["jsonEqualsBinary"], true);
    let progress = out["progress"].as_array().unwrap();
    for (i, step) in progress.iter().enumerate() {
        assert_eq!(step, &json!([i + 1, progress.len(), true]));
    }
    assert_eq!(out["done"]["bricks"].as_u64().unwrap() as usize, progress.len());
    assert_eq!(out["cancelled"], json!({"seen": 1, "done": "Superseded"}));
    assert_eq!(out["afterCancel"], 2);
    assert_eq!(out["pong"], true);
    assert_eq!(out["image"], json!({"format": "jpeg", "magic": [0xff, 0xd8], "width": 64}));
    assert_eq!(out["progressive"], json!({"previews": 1, "stage": "final", "png": true}));
    let superseded = out["superseded"].as_array().unwrap();
    assert_eq!(superseded[1], "image", "the newest Image is always answered");
    assert!(superseded[0] == "image" || superseded[0] == "Superseded");
    assert_eq!(out["badImage"], "bad_field");
    assert_eq!(out["afterClose"], "Superseded", "a stream on a closed connection fails at once");
    assert!(browser.errors.is_empty(), "console errors: {:?}", browser.errors);
    drop(browser);
    host.stop().unwrap();
}

/// One plain HTTP GET on loopback: the status line and the Content-Type.
fn get(url: &str, path: &str) -> (String, String, usize) {
    use std::io::{Read, Write};
    let address = url.trim_start_matches("ws://").trim_end_matches('/');
    let mut stream = std::net::TcpStream::connect(address).unwrap();
    // One write: uWebSockets answers 505 to a request line that arrives in pieces.
    let request = format!("GET {path} HTTP/1.1\r\nHost: {address}\r\nConnection: close\r\n\r\n");
    stream.write_all(request.as_bytes()).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let mut response = Vec::new();
    let _ = stream.read_to_end(&mut response);
    let text = String::from_utf8_lossy(&response);
    let (head, body) = text.split_once("\r\n\r\n").unwrap();
    let status = head.lines().next().unwrap().to_string();
    let mime = head
        .lines()
        .find_map(|l| l.strip_prefix("Content-Type: ").map(str::to_string))
        .unwrap_or_default();
    (status, mime, body.len())
}

#[test]
fn cvol_serve_answers_page_requests_with_their_types() {
    let dir = tempfile::tempdir().unwrap();
    let host = serve(dir.path());
    let (status, mime, length) = get(&host.url, "/");
    assert_eq!((status.as_str(), mime.as_str()), ("HTTP/1.1 200 OK", "text/html; charset=utf-8"));
    // The front page is the viewer; the streaming page has its own name.
    assert_eq!(length, web::asset("/viewer.html").unwrap().bytes.len());
    let (_, _, length) = get(&host.url, "/stream.html");
    assert_eq!(length, web::asset("/stream.html").unwrap().bytes.len());
    let (status, mime, _) = get(&host.url, "/cvol/cvol-decode.wasm");
    assert_eq!((status.as_str(), mime.as_str()), ("HTTP/1.1 200 OK", "application/wasm"));
    let (_, mime, _) = get(&host.url, "/cvol/client.js?v=1");
    assert_eq!(mime, "text/javascript; charset=utf-8", "the query is not part of the path");
    for path in ["/nothing.html", "/../Cargo.toml", "/cvol/../../etc/passwd", "/%2e%2e/"] {
        let (status, _, _) = get(&host.url, path);
        assert_eq!(status, "HTTP/1.1 404 Not Found", "{path}");
    }
    // The WebSocket on the same port is unaffected.
    let mut client = Client::connect(&host.url).unwrap();
    client.expect("FileList").unwrap();
    client.close();
    host.stop().unwrap();
}
