//! The hybrid viewer (`viewer.html`) in headless Chromium against `cvol serve` with the demo
//! cube: the proxy is drawn without a console error; the local proxy frame and the server's
//! still of the same level, view and size agree (SSIM ≥ 0.95, composite, MIP and isosurfaces,
//! the demo's NaN blanks in view); a drag followed by stillness sends exactly one Image request, for the
//! view the drag ended on, and its still is shown; a still for a view already left is never
//! shown. Frames are kept in `target/tmp/viewer/` (both frames and their difference on failure).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use base64::Engine;
use client::browser::Browser;
use client::HostProcess;
use serde_json::Value;

fn artifact(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("viewer");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Mean SSIM of the luminance of two RGBA frames (render's, as every comparison here).
fn ssim(a: &[u8], b: &[u8], width: usize, height: usize) -> f64 {
    render::ssim(a, 4, b, 4, width, height)
}

fn save_rgba(path: &Path, rgba: &[u8], width: u32, height: u32) {
    image::save_buffer(path, rgba, width, height, image::ExtendedColorType::Rgba8).unwrap();
}

const COMPARE: &str = r#"(async (mode, finest, stretch, crop) => {
  const v = window.cvolView;
  const cvol = await import("/cvol/index.js");
  const { placeBrick } = await import("/cvol/proxy.js");
  const client = await cvol.CvolClient.connect(`ws://${location.host}/`, { pingIntervalMs: 0 });
  const cube = await client.selectFile("demo-galaxy.hdf5");
  const level = finest ? cube.levels[0] : cube.levels[cube.levels.length - 1];
  const values = new Float32Array(level.dimensions[0] * level.dimensions[1] * level.dimensions[2]);
  const proxy = { xy: level.xy, z: level.z, dimensions: level.dimensions, values };
  for await (const brick of client.streamVolume({ level: { xy: level.xy, z: level.z } })) placeBrick(proxy, brick);
  v.proxy.setLevel(proxy);
  // The server at that level: the finest when any voxel spans less than a pixel, else the coarsest.
  // The galaxy filling the frame from above its plane, a ramp from 1.5σ: noise, the disk, the
  // NaN blanks around it, all in view.
  const [X, Y, Z] = cube.dimensions;
  const sigma = cube.statistics.noise_sigma, top = cube.statistics.max;
  crop = crop ?? [0, X, 0, Y, 0, Z];
  const zc = ((crop[4] + crop[5] - 1) / 2) * stretch;
  const camera = { position: [X * 0.5 + 160, Y * 0.5 - 190, zc + 170], focal_point: [(X - 1) / 2, (Y - 1) / 2, zc], view_up: [0, 0, 1], view_angle: 30 };
  const transfer_function = { colors: [[1.5 * sigma, 0.15, 0.3, 0.9], [0.3 * top, 0.95, 0.6, 0.2], [top, 1, 1, 1]],
                              opacity: [[1.5 * sigma, 0], [0.3 * top, 0.6], [top, 0.9]], unit_distance: 5 };
  const view = { width: 256, height: 192, mode, camera, transfer_function, step: 0.5, jitter_seed: 0,
                 lod_factor: finest ? 1e-9 : 1e9, spacing: [1, 1, stretch], crop };
  // Isosurfaces: a translucent one at 1σ (the coarse level averages the noise away), an
  // opaque one inside the disk.
  if (mode === "iso") view.iso = { levels: [[1 * sigma, 0.35, 0.6, 1, 0.35], [0.1 * top, 1, 0.75, 0.3, 1]] };
  const canvas = document.querySelector(".cvol-proxy");
  canvas.width = view.width; canvas.height = view.height;
  const started = performance.now();
  v.proxy.render(view, cube.dimensions);
  const pixels = v.proxy.pixels();
  const proxyMs = performance.now() - started;
  const image = await client.requestImage({ ...view, format: "png" });
  client.close();
  const b64 = (bytes) => { let s = ""; for (let i = 0; i < bytes.length; i += 32768) s += String.fromCharCode(...bytes.subarray(i, i + 32768)); return btoa(s); };
  return JSON.stringify({ proxy: b64(pixels), still: b64(image.data), level: image.level,
                          proxyLevel: `${level.xy}×${level.xy}×${level.z}`, proxyMs });
})"#;

#[test]
fn the_viewer_draws_the_proxy_and_hands_over_to_stills() {
    let dir = demo_folder();
    let host = HostProcess::start(&serve_command(), dir.path()).unwrap();
    let http = host.url.replace("ws://", "http://");
    let mut browser = Browser::launch().unwrap();
    open_viewer(&mut browser, &format!("{http}/viewer.html?file=demo-galaxy.hdf5"));
    // The first still after load (the view settles 200 ms after the last level arrives).
    browser.wait_for("window.cvolView.state.stillsShown >= 1", Duration::from_secs(60)).unwrap();
    browser.screenshot(&artifact("viewer.png")).unwrap();

    // Proxy against still, same level, view and size.
    // The finest level first, so that the coarsest is the proxy left for the drags below
    // (SwiftShader draws a full-resolution proxy at seconds per frame).
    // Then the spectral axis stretched 2× and cropped to channels 30–90 (a box edge through
    // the disk); last, one channel alone, which both draw as a plane (render/src/plane.rs).
    let cases = [
        ("composite", true, "1, null"),
        ("composite", false, "1, null"),
        ("mip", false, "1, null"),
        ("composite", false, "2, [0, 250, 0, 230, 30, 90]"),
        ("composite", false, "1, [0, 250, 0, 230, 60, 61]"),
        ("mip", false, "1, [0, 250, 0, 230, 60, 61]"),
        ("iso", false, "1, null"),
    ];
    for (index, (mode, finest, geometry)) in cases.into_iter().enumerate() {
        let text = browser.evaluate(&format!("{COMPARE}({mode:?}, {finest}, {geometry})")).unwrap();
        let out: Value = serde_json::from_str(text.as_str().unwrap()).unwrap();
        let engine = base64::engine::general_purpose::STANDARD;
        let proxy = engine.decode(out["proxy"].as_str().unwrap()).unwrap();
        let still_png = engine.decode(out["still"].as_str().unwrap()).unwrap();
        let still = image::load_from_memory(&still_png).unwrap().to_rgba8();
        let (width, height) = (256usize, 192usize);
        assert_eq!((still.width() as usize, still.height() as usize), (width, height));
        let level = &out["level"];
        let name = format!("{}×{}×{}", level["xy"], level["xy"], level["z"]);
        assert_eq!(name, out["proxyLevel"].as_str().unwrap(), "the still is of the proxy's level");
        let score = ssim(&proxy, still.as_raw(), width, height);
        // A scene with something in it: an empty frame would agree trivially. (One channel of
        // the rotating disk above 1.5σ is a thin band: 1/200 of the frame, where a plane drawn
        // as the background alone lights none.)
        let lit = still
            .as_raw()
            .chunks_exact(4)
            .filter(|p| p[0] as u32 + p[1] as u32 + p[2] as u32 > 30)
            .count();
        let plane = geometry.ends_with("60, 61]");
        let least = if plane { width * height / 200 } else { width * height / 20 };
        assert!(lit > least, "{mode} {geometry}: only {lit} pixels lit");
        println!(
            "{mode}: level {name}, SSIM {score:.4}, proxy frame {:.0} ms",
            out["proxyMs"].as_f64().unwrap()
        );
        let mode = format!("{index}-{mode}-{}", if finest { "finest" } else { "coarsest" });
        save_rgba(&artifact(&format!("{mode}-proxy.png")), &proxy, width as u32, height as u32);
        save_rgba(
            &artifact(&format!("{mode}-still.png")),
            still.as_raw(),
            width as u32,
            height as u32,
        );
        if score < 0.95 {
            let difference: Vec<u8> = proxy
                .iter()
                .zip(still.as_raw())
                .enumerate()
                .map(|(i, (a, b))| if i % 4 == 3 { 255 } else { a.abs_diff(*b).saturating_mul(4) })
                .collect();
            save_rgba(
                &artifact(&format!("{mode}-difference.png")),
                &difference,
                width as u32,
                height as u32,
            );
        }
        assert!(score >= 0.95, "{mode}: SSIM {score:.4} < 0.95 (frames in target/tmp/viewer/)");
    }
    browser.evaluate("document.querySelector('.cvol-proxy').style.width = ''").unwrap();
    browser.evaluate("window.cvolView.redraw()").unwrap();

    // A drag, then stillness: exactly one Image request, for the view the drag ended on.
    browser
        .wait_for("new Promise((r) => setTimeout(() => r(true), 400))", Duration::from_secs(5))
        .unwrap();
    let before = browser
        .evaluate("[window.cvolView.state.imageRequests, window.cvolView.state.stillsShown]")
        .unwrap();
    let centre = browser
        .evaluate("(() => { const r = document.querySelector('.cvol-proxy').getBoundingClientRect(); return [r.x + r.width / 2, r.y + r.height / 2]; })()")
        .unwrap();
    let (x, y) = (centre[0].as_f64().unwrap() - 40.0, centre[1].as_f64().unwrap() - 15.0);
    browser.mouse("mousePressed", x, y).unwrap();
    for step in 1..=10 {
        browser.mouse("mouseMoved", x + 8.0 * step as f64, y + 3.0 * step as f64).unwrap();
    }
    browser.mouse("mouseReleased", x + 80.0, y + 30.0).unwrap();
    let view_at_release = browser.evaluate("JSON.stringify(window.cvolView.camera)").unwrap();
    browser
        .wait_for(
            &format!("window.cvolView.state.stillsShown > {}", before[1]),
            Duration::from_secs(60),
        )
        .unwrap();
    let after = browser
        .evaluate("[window.cvolView.state.imageRequests, window.cvolView.state.stillsShown]")
        .unwrap();
    assert_eq!(
        after[0].as_u64().unwrap(),
        before[0].as_u64().unwrap() + 1,
        "one Image request per pause"
    );
    let asked =
        browser.evaluate("JSON.stringify(window.cvolView.state.lastRequest.camera)").unwrap();
    assert_eq!(asked, view_at_release, "the still asked for is the view the drag ended on");

    // Moving again before the still arrives: that still is never shown. (The request and the
    // next input in one task, so that no reply can come between them, whatever the timing.)
    let shown = browser.evaluate("window.cvolView.state.stillsShown").unwrap().as_u64().unwrap();
    browser.evaluate("window.cvolView.requestStill(); window.cvolView.refresh(); 0").unwrap();
    browser.wait_for("window.cvolView.state.stillsDropped >= 1", Duration::from_secs(60)).unwrap();
    // The input's own still then follows, and is shown.
    browser
        .wait_for(&format!("window.cvolView.state.stillsShown > {shown}"), Duration::from_secs(60))
        .unwrap();

    // Two fingers moving apart zoom in, and lifting them sends one Image request.
    browser
        .call(
            "Emulation.setTouchEmulationEnabled",
            serde_json::json!({"enabled": true, "maxTouchPoints": 2}),
        )
        .unwrap();
    let distance =
        browser.evaluate("window.cvolView.state.orbit.distance").unwrap().as_f64().unwrap();
    let requests =
        browser.evaluate("window.cvolView.state.imageRequests").unwrap().as_u64().unwrap();
    browser.touch("touchStart", &[(x - 30.0, y), (x + 30.0, y)]).unwrap();
    for step in 1..=5 {
        let d = 30.0 + 10.0 * step as f64;
        browser.touch("touchMove", &[(x - d, y), (x + d, y)]).unwrap();
    }
    browser.touch("touchEnd", &[]).unwrap();
    let zoomed =
        browser.evaluate("window.cvolView.state.orbit.distance").unwrap().as_f64().unwrap();
    assert!(
        (zoomed - distance * 60.0 / 160.0).abs() < 1e-6 * distance,
        "pinch: {distance} → {zoomed}"
    );
    browser
        .wait_for(
            &format!("window.cvolView.state.imageRequests > {requests}"),
            Duration::from_secs(10),
        )
        .unwrap();
    browser
        .wait_for("new Promise((r) => setTimeout(() => r(true), 500))", Duration::from_secs(5))
        .unwrap();
    let after = browser.evaluate("window.cvolView.state.imageRequests").unwrap().as_u64().unwrap();
    assert_eq!(after, requests + 1, "one Image request per gesture");

    // The transfer function's threshold changes the local frame and the next still.
    // Both frames on the same pixel grid (the viewer's own follows its frame times).
    let frame = "(() => { window.cvolView.redraw(16); const p = window.cvolView.proxy.pixels(); let h = 0; for (let i = 0; i < p.length; i++) h = (h * 31 + p[i]) >>> 0; return h; })()";
    let shown = browser.evaluate("window.cvolView.state.stillsShown").unwrap().as_u64().unwrap();
    let before = browser.evaluate(frame).unwrap();
    browser
        .evaluate("(() => { const t = document.getElementById('threshold'); t.value = '6'; t.dispatchEvent(new Event('input')); return 0; })()")
        .unwrap();
    browser
        .wait_for(&format!("window.cvolView.state.stillsShown > {shown}"), Duration::from_secs(60))
        .unwrap();
    let after = browser.evaluate(frame).unwrap();
    assert_ne!(before, after, "the proxy frame changed with the threshold");
    let sigma = browser
        .evaluate("window.cvolView.state.lastRequest.transfer_function.opacity[0][0] / 6")
        .unwrap();
    let noise = browser.evaluate("window.cvolView.state.noiseSigma").unwrap();
    assert!((sigma.as_f64().unwrap() - noise.as_f64().unwrap()).abs() < 1e-9, "{sigma} vs {noise}");
    assert!(browser.errors.is_empty(), "console errors: {:?}", browser.errors);
    // Figures of this run, for the record (SwiftShader here: correctness, not frame rates;
    // `cvol-bench viewer` measures them).
    let timings = browser.evaluate("window.cvolView.state.timings").unwrap();
    assert!(timings["firstProxy"].as_f64().is_some(), "{timings}");
    println!("viewer timings (ms): {timings}");
    drop(browser);
    host.stop().unwrap();
}

/// `cvol demo` into a fresh folder, with a copy of the cube in a subfolder.
/// Markers behind the emission are dimmed, over the still (its depth image) and over the proxy
/// (the proxy level's own march of the same pixel's ray) alike, and in a saved figure. Sources
/// are put on the rays of pixels where the still shows emission: halfway between the box's
/// face and the depth where the still's opacity reaches one half (in front), and halfway
/// between that depth and the box's back face (behind).
fn check_hidden_markers(browser: &mut Browser, folder: &Path) {
    // Closer to the galaxy and more opaque (full opacity from 6σ): a still with its depth (asked
    // for since a catalogue is loaded) that shows emission on enough pixels.
    let shown = number(browser, "window.cvolView.state.stillsShown");
    set_control(browser, "top", "6", "input");
    browser
        .evaluate("(() => { const v = window.cvolView; v.setOrbit({ pan: [0, 0], distance: v.state.orbit.distance * 0.4 }); return 0; })()")
        .unwrap();
    let view = next_still(browser, shown);
    browser
        .wait_for("window.cvolView.stillDepthAt(0, 0) !== null", Duration::from_secs(30))
        .unwrap();
    assert_eq!(view["depth"], true, "with markers the still asks for its depth: {view}");
    let camera = ViewCamera::of(&view);
    let (eye, spacing, forward) = (camera.eye, camera.spacing, camera.forward);
    let (width, height) = (camera.width, camera.height);
    let crop: Vec<f64> =
        view["crop"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let (low, high) = (
        [0, 1, 2].map(|k| crop[2 * k] * spacing[k]),
        [0, 1, 2].map(|k| (crop[2 * k + 1] - 1.0) * spacing[k]),
    );
    let mut voxels = Vec::new();
    let mut expected_hidden = Vec::new();
    // Pixels 24 apart whose neighbours 3 px away show emission too (inside the emission, not
    // at its rim, where a coarser proxy level may not reach one half).
    let inside = browser
        .evaluate(&format!(
            "(() => {{ const at = (c, r) => window.cvolView.stillDepthAt(c, r), out = [];
               const shown = (c, r) => {{ const d = at(c, r); return d !== null && isFinite(d); }};
               for (let r = 12; r < {height} - 12; r += 24) for (let c = 12; c < {width} - 12; c += 24)
                 if ([[0, 0], [3, 0], [-3, 0], [0, 3], [0, -3]].every(([dc, dr]) => shown(c + dc, r + dr)))
                   out.push([c, r, at(c, r)]);
               return out; }})()"
        ))
        .unwrap();
    for pixel in inside.as_array().unwrap().iter().take(12) {
        let (column, row, shown_at) =
            (pixel[0].as_f64().unwrap(), pixel[1].as_f64().unwrap(), pixel[2].as_f64().unwrap());
        let direction = camera.ray(column, row);
        let (mut enter, mut leave) = (0f64, f64::INFINITY);
        for k in 0..3 {
            let (a, b) = ((low[k] - eye[k]) / direction[k], (high[k] - eye[k]) / direction[k]);
            enter = enter.max(a.min(b));
            leave = leave.min(a.max(b));
        }
        let cos = dot(direction, forward);
        let depth_of = |t: f64| t * cos;
        let behind = voxels.len() % 2 == 1;
        let depth = if behind {
            (shown_at + depth_of(leave)) / 2.0
        } else {
            (depth_of(enter) + shown_at) / 2.0
        };
        let point = [0, 1, 2].map(|k| (eye[k] + depth / cos * direction[k]) / spacing[k]);
        voxels.push(point);
        expected_hidden.push(behind);
    }
    let hidden_count = expected_hidden.iter().filter(|h| **h).count();
    assert!(
        hidden_count >= 2 && voxels.len() - hidden_count >= 2,
        "the still shows emission at too few of the chosen pixels: {voxels:?}"
    );
    let csv = catalogue_at(browser, &voxels, "depth");
    std::fs::write(folder.join("depths.csv"), csv).unwrap();
    let shown = number(browser, "window.cvolView.state.stillsShown");
    set_control(browser, "catalogue", "depths.csv", "input");
    browser.evaluate("document.getElementById('load-catalogue').click(); 0").unwrap();
    next_still(browser, shown);
    browser
        .wait_for(
            &format!(
                "window.cvolView.state.markersOver === 'still' && window.cvolView.state.markers.length === {}",
                voxels.len()
            ),
            Duration::from_secs(30),
        )
        .unwrap();
    let hidden_flags = |markers: &Value| -> Vec<bool> {
        markers.as_array().unwrap().iter().map(|m| m["hidden"].as_bool().unwrap()).collect()
    };
    let over_still = browser.evaluate("window.cvolView.state.markers").unwrap();
    assert_eq!(hidden_flags(&over_still), expected_hidden, "over the still: {over_still}");
    // Dimmed on the page: the ring's pixels (its rightmost point, where its dash starts) in the
    // marker's colour, opaque for a source in front, faint for one behind.
    // One readback of the whole overlay (several would each stall the canvas).
    let alphas = browser
        .evaluate(
            "(() => { const canvas = document.querySelector('.cvol-axes'), ratio = window.devicePixelRatio || 1;
               const d = canvas.getContext('2d').getImageData(0, 0, canvas.width, canvas.height).data;
               return window.cvolView.state.markers.map((m) => {
                 const [x, y] = [Math.round(m.x + 6 * ratio), Math.round(m.y)]; let most = 0;
                 for (let dy = -2; dy <= 2; dy++) for (let dx = -2; dx <= 2; dx++) {
                   const i = 4 * ((y + dy) * canvas.width + x + dx);
                   const close = Math.abs(d[i] - 0x5c) + Math.abs(d[i + 1] - 0xe1) + Math.abs(d[i + 2] - 0xe6) < 60;
                   if (close) most = Math.max(most, d[i + 3]);
                 }
                 return most; }); })()",
        )
        .unwrap();
    for (marker, alpha) in over_still.as_array().unwrap().iter().zip(alphas.as_array().unwrap()) {
        let alpha = alpha.as_f64().unwrap();
        if marker["hidden"] == true {
            assert!((20.0..=140.0).contains(&alpha), "a hidden marker is dimmed: {alpha} {marker}");
        } else {
            assert!(alpha >= 200.0, "a marker in front is drawn fully: {alpha} {marker}");
        }
    }
    browser.screenshot(&artifact("hidden-markers.png")).unwrap();
    // Over the proxy (the view changed, the still hidden): the same sources hidden.
    let over_proxy = browser
        .evaluate("(() => { window.cvolView.refresh(); return [window.cvolView.state.markersOver, window.cvolView.state.markers]; })()")
        .unwrap();
    assert_eq!(over_proxy[0], "proxy");
    assert_eq!(hidden_flags(&over_proxy[1]), expected_hidden, "over the proxy: {}", over_proxy[1]);
    // A saved figure: markers too, hidden by the figure's own depth image.
    let figure = save_figure(browser, 1600, 1200);
    assert_eq!(figure["request"]["depth"], true);
    assert_eq!(hidden_flags(&figure["markers"]), expected_hidden, "in the figure: {figure}");
    let png = base64::engine::general_purpose::STANDARD
        .decode(figure["dataUrl"].as_str().unwrap().trim_start_matches("data:image/png;base64,"))
        .unwrap();
    let saved =
        image::load_from_memory_with_format(&png, image::ImageFormat::Png).unwrap().to_rgb8();
    let scale = figure["request"]["height"].as_f64().unwrap() / height;
    for marker in figure["markers"].as_array().unwrap().iter().filter(|m| m["hidden"] == false) {
        let (x, y) = (marker["x"].as_f64().unwrap() + 6.0 * scale, marker["y"].as_f64().unwrap());
        let mut nearest = u32::MAX;
        for dy in -2i64..=2 {
            for dx in -2i64..=2 {
                let p = saved.get_pixel((x as i64 + dx) as u32, (y as i64 + dy) as u32).0;
                let distance = (i64::from(p[0]) - 0x5c).unsigned_abs()
                    + (i64::from(p[1]) - 0xe1).unsigned_abs()
                    + (i64::from(p[2]) - 0xe6).unsigned_abs();
                nearest = nearest.min(distance as u32);
            }
        }
        assert!(nearest < 40, "a marker in front is in the figure at ({x}, {y}): {nearest}");
    }
    std::fs::write(artifact("figure-markers.png"), &png).unwrap();
    assert!(browser.errors.is_empty(), "console errors: {:?}", browser.errors);
}

/// A CSV catalogue of one source at each of `voxels` (named `{prefix} {i}`), its positions the
/// server's world coordinates of those voxels (wcslib through the page's Coordinates request).
fn catalogue_at(browser: &mut Browser, voxels: &[[f64; 3]], prefix: &str) -> String {
    let world = browser
        .evaluate(&format!(
            "window.cvolView.client.coordinates({{ pixels: {} }})",
            serde_json::json!(voxels)
        ))
        .unwrap();
    let mut csv = String::from("name,ra,dec,freq [Hz]\n");
    for (i, point) in world["world"].as_array().unwrap().iter().enumerate() {
        let p: Vec<f64> = point.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        csv += &format!("{prefix} {i},{:.12},{:.12},{:.6}\n", p[0], p[1], p[2]);
    }
    csv
}

fn demo_folder() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    assert!(Command::new(env!("CARGO_BIN_EXE_cvol"))
        .args(["demo", "--out"])
        .arg(dir.path())
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap()
        .success());
    std::fs::create_dir(dir.path().join("sub")).unwrap();
    std::fs::copy(dir.path().join("demo-galaxy.hdf5"), dir.path().join("sub/copy.hdf5")).unwrap();
    dir
}

fn serve_command() -> Vec<String> {
    [env!("CARGO_BIN_EXE_cvol"), "serve", "--threads", "2"].map(String::from).to_vec()
}

fn wait_ms(browser: &mut Browser, ms: u64) {
    browser
        .wait_for(
            &format!("new Promise((r) => setTimeout(() => r(true), {ms}))"),
            Duration::from_secs(ms / 1000 + 5),
        )
        .unwrap();
}

/// The colour bar beside the view shows `request`'s transfer function: a tick at each colour
/// point with its value (and in σ), the bar's bottom and top rows in the colours of the first and
/// last points (`map`'s ends), and the cube's unit.
fn check_colour_bar(browser: &mut Browser, request: &Value, sigma: f64, map: &str) {
    let bar = browser.evaluate("window.cvolView.state.colourBar").unwrap();
    let colors = request["transfer_function"]["colors"].as_array().unwrap();
    let ticks = bar["ticks"].as_array().unwrap();
    assert_eq!(ticks.len(), colors.len(), "{bar}");
    for (tick, point) in ticks.iter().zip(colors) {
        let value = point[0].as_f64().unwrap();
        assert_eq!(tick["value"].as_f64().unwrap(), value, "{bar}");
        assert!((tick["sigma"].as_f64().unwrap() - value / sigma).abs() < 1e-9, "{bar}");
    }
    assert_eq!(bar["unit"], "Jy/beam", "the demo cube's BUNIT: {bar}");
    // Rows just inside the ends, in the middle of the bar's width.
    let rows = browser
        .evaluate(
            "(() => { const c = document.querySelector('.cvol-colour-bar'); const g = c.getContext('2d');              const b = window.cvolView.state.colourBar; const x = Math.floor(b.barWidth / 2);              return [Array.from(g.getImageData(x, b.bottom, 1, 1).data), Array.from(g.getImageData(x, b.top, 1, 1).data)]; })()",
        )
        .unwrap();
    for (row, point) in rows.as_array().unwrap().iter().zip([&colors[0], colors.last().unwrap()]) {
        for k in 0..3 {
            let expected = (point[k + 1].as_f64().unwrap() * 255.0).round();
            let got = row[k].as_f64().unwrap();
            assert!((got - expected).abs() <= 3.0, "{map}: bar pixel {row} vs colour {point}");
        }
    }
}

/// A view's perspective camera as the renderers make it (VTK's orthonormal frame), computed
/// here independently of the page: what the tests project voxels and cast pixels' rays with.
struct ViewCamera {
    eye: [f64; 3],
    forward: [f64; 3],
    up: [f64; 3],
    right: [f64; 3],
    half_tan: f64,
    width: f64,
    height: f64,
    spacing: [f64; 3],
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn unit(a: [f64; 3]) -> [f64; 3] {
    let n = dot(a, a).sqrt();
    a.map(|v| v / n)
}

impl ViewCamera {
    fn of(view: &Value) -> ViewCamera {
        let camera = &view["camera"];
        let vector = |v: &Value| -> [f64; 3] { [0, 1, 2].map(|k| v[k].as_f64().unwrap()) };
        let (eye, focal, view_up) = (
            vector(&camera["position"]),
            vector(&camera["focal_point"]),
            vector(&camera["view_up"]),
        );
        let forward = unit([0, 1, 2].map(|k| focal[k] - eye[k]));
        let along = dot(view_up, forward);
        let up = unit([0, 1, 2].map(|k| view_up[k] - along * forward[k]));
        let right = [
            forward[1] * up[2] - forward[2] * up[1],
            forward[2] * up[0] - forward[0] * up[2],
            forward[0] * up[1] - forward[1] * up[0],
        ];
        ViewCamera {
            eye,
            forward,
            up,
            right,
            half_tan: (camera["view_angle"].as_f64().unwrap_or(30.0).to_radians() / 2.0).tan(),
            width: view["width"].as_f64().unwrap(),
            height: view["height"].as_f64().unwrap(),
            spacing: vector(&view["spacing"]),
        }
    }

    /// The unit direction of the ray through pixel (`column`, `row`)'s centre.
    fn ray(&self, column: f64, row: f64) -> [f64; 3] {
        let (ndc_x, ndc_y) =
            (2.0 * (column + 0.5) / self.width - 1.0, 1.0 - 2.0 * (row + 0.5) / self.height);
        let aspect = self.width / self.height;
        unit([0, 1, 2].map(|k| {
            self.forward[k] + self.half_tan * (ndc_y * self.up[k] + ndc_x * aspect * self.right[k])
        }))
    }
}

/// Where voxel `voxel` is in the frame of `view` (an Image request), in its pixels: the
/// projection the renderers' rays invert, computed here independently of the page.
fn project(view: &Value, voxel: [f64; 3]) -> (f64, f64) {
    let c = ViewCamera::of(view);
    let d = [0, 1, 2].map(|k| voxel[k] * c.spacing[k] - c.eye[k]);
    let depth = dot(d, c.forward);
    let x = (dot(d, c.right) / (depth * c.half_tan * c.width / c.height) + 1.0) / 2.0 * c.width;
    let y = (1.0 - dot(d, c.up) / (depth * c.half_tan)) / 2.0 * c.height;
    (x, y)
}

/// The world axes the page drew over `view`: at least two ticks on each of three edges; each
/// tick's value is the server's world coordinate (wcslib, through Coordinates) at its voxel —
/// RA and Dec in degrees, the spectral axis as radio velocity from HI's rest frequency — and its
/// place is that voxel projected with the view's camera (computed here), within a pixel; RA
/// labels in hours, Dec in degrees; north and east arrows drawn.
fn check_world_axes(browser: &mut Browser, view: &Value) {
    let axes = browser.evaluate("window.cvolView.state.axes").unwrap();
    let ticks = axes["ticks"].as_array().unwrap().clone();
    for axis in ["x", "y", "z"] {
        assert!(ticks.iter().filter(|t| t["axis"] == axis).count() >= 2, "{axis}: {axes}");
    }
    let voxels: Vec<Value> = ticks.iter().map(|t| t["voxel"].clone()).collect();
    let reply = browser
        .evaluate(&format!(
            "window.cvolView.client.coordinates({{ pixels: {} }})",
            Value::Array(voxels)
        ))
        .unwrap();
    for (index, tick) in ticks.iter().enumerate() {
        let world = reply["world"][index].as_array().unwrap_or_else(|| panic!("{tick}: {reply}"));
        let axis = tick["worldAxis"].as_u64().unwrap() as usize;
        let value = tick["value"].as_f64().unwrap();
        let theirs = world[axis].as_f64().unwrap();
        let (expected, tolerance) = match tick["axis"].as_str().unwrap() {
            // Degrees; RA may be unwrapped past 360 along an edge. A thousandth of an arcsecond.
            "x" | "y" => (theirs + 360.0 * ((value - theirs) / 360.0).round(), 3e-7),
            // Radio velocity in km/s from the frequency: a metre per second.
            _ => (299_792.458 * (1.0 - theirs / 1.420405752e9), 1e-3),
        };
        assert!((value - expected).abs() < tolerance, "tick {tick}: the server says {expected}");
        let voxel = [0, 1, 2].map(|k| tick["voxel"][k].as_f64().unwrap());
        let (x, y) = project(view, voxel);
        let (px, py) = (tick["x"].as_f64().unwrap(), tick["y"].as_f64().unwrap());
        assert!(
            (px - x).abs() < 1.0 && (py - y).abs() < 1.0,
            "tick {tick} drawn at ({px}, {py}), projects to ({x}, {y})"
        );
    }
    let label = |axis: &str| {
        ticks.iter().find(|t| t["axis"] == axis).unwrap()["label"].as_str().unwrap().to_string()
    };
    assert!(label("x").contains('h') && label("x").contains('m'), "RA in hours: {}", label("x"));
    assert!(label("y").contains('°'), "Dec in degrees: {}", label("y"));
    // North points the way Dec's ticks grow on screen, east the way RA's do (this header's
    // axes are not rotated, so the sky's directions run along the box's edges).
    for (arrow, axis) in [("N", "y"), ("E", "x")] {
        let drawn = &axes["orientation"][arrow];
        let direction =
            [0, 1].map(|k| drawn["to"][k].as_f64().unwrap() - drawn["from"][k].as_f64().unwrap());
        let along: Vec<&Value> = ticks.iter().filter(|t| t["axis"] == axis).collect();
        let (first, last) = (along[0], along[along.len() - 1]);
        let sign = (last["value"].as_f64().unwrap() - first["value"].as_f64().unwrap()).signum();
        let growth =
            ["x", "y"].map(|k| sign * (last[k].as_f64().unwrap() - first[k].as_f64().unwrap()));
        let cosine = (direction[0] * growth[0] + direction[1] * growth[1])
            / (direction[0].hypot(direction[1]) * growth[0].hypot(growth[1]));
        assert!(
            cosine > 0.9,
            "{arrow} points {direction:?}, {axis}'s values grow along {growth:?}"
        );
    }
}

fn number(browser: &mut Browser, expression: &str) -> f64 {
    let value = browser.evaluate(expression).unwrap();
    value.as_f64().unwrap_or_else(|| panic!("{expression}: {value}"))
}

/// Sets a control's value and sends the event the viewer listens for.
fn set_control(browser: &mut Browser, id: &str, value: &str, event: &str) {
    browser
        .evaluate(&format!(
            "(() => {{ const e = document.getElementById({id:?}); e.value = {value:?}; \
             e.dispatchEvent(new Event({event:?})); return 0; }})()"
        ))
        .unwrap();
}

/// Waits for the still of the view now on screen; returns the request it answered.
fn next_still(browser: &mut Browser, shown_before: f64) -> Value {
    browser
        .wait_for(
            &format!("window.cvolView.state.stillsShown > {shown_before}"),
            Duration::from_secs(60),
        )
        .unwrap();
    browser.evaluate("window.cvolView.state.lastRequest").unwrap()
}

/// `VolumeView.saveFigure` at `width` × `height`: the view's record of it, with the PNG as a
/// data URL.
fn save_figure(browser: &mut Browser, width: u32, height: u32) -> Value {
    let saved = browser
        .evaluate(&format!(
            r#"(async () => {{
  const blob = await window.cvolView.saveFigure({{ width: {width}, height: {height} }});
  const dataUrl = await new Promise((resolve) => {{ const reader = new FileReader(); reader.onload = () => resolve(reader.result); reader.readAsDataURL(blob); }});
  return JSON.stringify({{ ...window.cvolView.state.figure, type: blob.type, dataUrl }});
}})()"#
        ))
        .unwrap();
    let figure: Value = serde_json::from_str(saved.as_str().unwrap()).unwrap();
    assert_eq!(figure["type"], "image/png");
    figure
}

fn open_viewer(browser: &mut Browser, url: &str) {
    browser.navigate(url).unwrap();
    browser
        .wait_for(
            "window.cvolPage && (window.cvolPage.ready || window.cvolPage.errors.length > 0 || (window.cvolView && window.cvolView.state.errors.length > 0))",
            Duration::from_secs(120),
        )
        .unwrap();
    let errors =
        browser.evaluate("[...window.cvolView.state.errors, ...window.cvolPage.errors]").unwrap();
    assert_eq!(errors, serde_json::json!([]), "{errors}");
}

#[test]
fn the_viewers_controls_reach_the_proxy_and_the_still() {
    let dir = demo_folder();
    let host = HostProcess::start(&serve_command(), dir.path()).unwrap();
    let http = host.url.replace("ws://", "http://");
    let mut browser = Browser::launch().unwrap();
    // At most 2·10⁶ voxels per texture: the demo's finest level (6.9·10⁶) is not streamed whole,
    // so that a crop's part of it can be.
    open_viewer(&mut browser, &format!("{http}/viewer.html?maxVoxels=2000000"));

    // Folders: the subfolder listed, entered, its cube opened from there.
    let click = |browser: &mut Browser, label: &str| {
        let clicked = browser
            .evaluate(&format!(
                "(() => {{ const b = [...document.querySelectorAll('#entries button')].find((b) => b.textContent === {label:?}); \
                 if (!b) return false; b.click(); return true; }})()"
            ))
            .unwrap();
        assert_eq!(clicked, Value::Bool(true), "no entry {label}");
    };
    click(&mut browser, "sub/");
    browser
        .wait_for("document.getElementById('path').textContent === '/sub'", Duration::from_secs(10))
        .unwrap();
    click(&mut browser, "copy.hdf5");
    browser
        .wait_for(
            "window.cvolView.state.ready && window.cvolView.state.stillsShown >= 1",
            Duration::from_secs(120),
        )
        .unwrap();
    let file = browser.evaluate("window.cvolView.state.lastRequest && document.querySelector('#entries button.selected').dataset.file").unwrap();
    assert_eq!(file, "sub/copy.hdf5");
    let sigma = number(&mut browser, "window.cvolView.state.noiseSigma");

    // A preset sets both ends of the ramp, in σ; the still asked for next carries them.
    let shown = number(&mut browser, "window.cvolView.state.stillsShown");
    set_control(&mut browser, "preset", "2,20", "change");
    let request = next_still(&mut browser, shown);
    let opacity = &request["transfer_function"]["opacity"];
    assert!((opacity[0][0].as_f64().unwrap() - 2.0 * sigma).abs() < 1e-9 * sigma, "{opacity}");
    assert!((opacity[2][0].as_f64().unwrap() - 20.0 * sigma).abs() < 1e-9 * sigma, "{opacity}");
    check_colour_bar(&mut browser, &request, sigma, "fire");
    // Another colour map: the bar follows at once (no still needed).
    set_control(&mut browser, "colours", "ice", "change");
    let view = browser.evaluate("window.cvolView.request()").unwrap();
    check_colour_bar(&mut browser, &view, sigma, "ice");

    // Dragging the histogram's left marker moves the threshold: the local frame and the still.
    let frame = "(() => { window.cvolView.redraw(16); const p = window.cvolView.proxy.pixels(); let h = 0; for (let i = 0; i < p.length; i++) h = (h * 31 + p[i]) >>> 0; return h; })()";
    let before = browser.evaluate(frame).unwrap();
    let marker = browser
        .evaluate("(() => { const c = document.querySelector('.cvol-histogram'); const r = c.getBoundingClientRect(); return [r.x, r.y + r.height / 2, r.width]; })()")
        .unwrap();
    let (x0, y0) = (marker[0].as_f64().unwrap(), marker[1].as_f64().unwrap());
    // Where 2σ is on the histogram, then a press there and a drag to the right.
    let threshold_x = number(&mut browser, "window.cvolView.histogramX(2)");
    let shown = number(&mut browser, "window.cvolView.state.stillsShown");
    browser.mouse("mousePressed", x0 + threshold_x, y0).unwrap();
    for step in 1..=5 {
        browser.mouse("mouseMoved", x0 + threshold_x + 12.0 * step as f64, y0).unwrap();
    }
    browser.mouse("mouseReleased", x0 + threshold_x + 60.0, y0).unwrap();
    let threshold = number(&mut browser, "window.cvolView.state.ramp.threshold");
    assert!(threshold > 2.0, "the marker moved the threshold: {threshold}σ");
    // A still asked for before the press may still arrive first (its view was current when it
    // was asked for): the one after it carries the ramp the drag set.
    let mut request = next_still(&mut browser, shown);
    for _ in 0..3 {
        let low = request["transfer_function"]["opacity"][0][0].as_f64().unwrap();
        if (low - threshold * sigma).abs() < 1e-9 * sigma {
            break;
        }
        let shown = number(&mut browser, "window.cvolView.state.stillsShown");
        request = next_still(&mut browser, shown);
    }
    let low = request["transfer_function"]["opacity"][0][0].as_f64().unwrap();
    assert!((low - threshold * sigma).abs() < 1e-9 * sigma, "the still's ramp starts at {low}");
    let after = browser.evaluate(frame).unwrap();
    assert_ne!(before, after, "the local frame changed with the marker");

    // Shift-drag pans: the focal point moves with the screen, the orbit stays.
    let centre = browser
        .evaluate("(() => { const r = document.querySelector('.cvol-proxy').getBoundingClientRect(); return [r.x + r.width / 2, r.y + r.height / 2]; })()")
        .unwrap();
    let (x, y) = (centre[0].as_f64().unwrap(), centre[1].as_f64().unwrap());
    let azimuth = number(&mut browser, "window.cvolView.state.orbit.azimuth");
    let requests = number(&mut browser, "window.cvolView.state.imageRequests");
    let shift = |browser: &mut Browser, kind: &str, x: f64, y: f64| {
        let buttons = if kind == "mouseReleased" { 0 } else { 1 };
        browser
            .call(
                "Input.dispatchMouseEvent",
                serde_json::json!({"type": kind, "x": x, "y": y, "button": "left",
                                   "buttons": buttons, "clickCount": 1, "modifiers": 8}),
            )
            .unwrap();
    };
    shift(&mut browser, "mousePressed", x, y);
    for step in 1..=4 {
        shift(&mut browser, "mouseMoved", x + 10.0 * step as f64, y);
    }
    shift(&mut browser, "mouseReleased", x + 40.0, y);
    let pan = browser.evaluate("window.cvolView.state.orbit.pan").unwrap();
    assert!(pan[0].as_f64().unwrap() < 0.0, "dragged right, the focal point moved left: {pan}");
    assert_eq!(number(&mut browser, "window.cvolView.state.orbit.azimuth"), azimuth);
    wait_ms(&mut browser, 600);
    assert_eq!(number(&mut browser, "window.cvolView.state.imageRequests"), requests + 1.0);

    // A small crop box: after the pause the viewer streams a finer level of just the crop, and
    // that partial texture draws what the server draws at that level.
    let streams = number(&mut browser, "window.cvolView.state.streams.length");
    for (id, value) in
        [("x0", "90"), ("x1", "170"), ("y0", "80"), ("y1", "150"), ("z0", "40"), ("z1", "80")]
    {
        set_control(&mut browser, id, value, "input");
    }
    browser
        .wait_for(
            &format!("window.cvolView.state.streams.length > {streams} && window.cvolView.state.streams.at(-1).crop !== null"),
            Duration::from_secs(60),
        )
        .unwrap();
    let stream = browser.evaluate("window.cvolView.state.streams.at(-1)").unwrap();
    assert_eq!(stream["level"], "1×1×1", "the finest level fits for this crop: {stream}");
    let compare = browser
        .evaluate(
            r#"(async () => {
  const v = window.cvolView;
  const level = v.proxy.level;
  const view = { ...v.request(), width: 256, height: 192, step: 0.5, jitter_seed: 0, lod_factor: 1e-9 };
  const canvas = document.querySelector(".cvol-proxy");
  canvas.width = view.width; canvas.height = view.height;
  v.proxy.render(view, v.state.cubeDimensions);
  const pixels = v.proxy.pixels();
  const cvol = await import("/cvol/index.js");
  const client = await cvol.CvolClient.connect(`ws://${location.host}/`, { pingIntervalMs: 0 });
  await client.selectFile("sub/copy.hdf5");
  const image = await client.requestImage({ ...view, format: "png" });
  client.close();
  const b64 = (bytes) => { let s = ""; for (let i = 0; i < bytes.length; i += 32768) s += String.fromCharCode(...bytes.subarray(i, i + 32768)); return btoa(s); };
  return JSON.stringify({ proxy: b64(pixels), still: b64(image.data), origin: level.origin, level: image.level });
})()"#,
        )
        .unwrap();
    let out: Value = serde_json::from_str(compare.as_str().unwrap()).unwrap();
    assert!(out["origin"].is_array(), "a part of the level: {}", out["origin"]);
    assert_eq!(out["level"]["xy"], 1);
    let engine = base64::engine::general_purpose::STANDARD;
    let proxy = engine.decode(out["proxy"].as_str().unwrap()).unwrap();
    let still = image::load_from_memory(&engine.decode(out["still"].as_str().unwrap()).unwrap())
        .unwrap()
        .to_rgba8();
    save_rgba(&artifact("crop-proxy.png"), &proxy, 256, 192);
    save_rgba(&artifact("crop-still.png"), still.as_raw(), 256, 192);
    let score = ssim(&proxy, still.as_raw(), 256, 192);
    println!("cropped, finest level of the crop: SSIM {score:.4}");
    assert!(score >= 0.95, "crop: SSIM {score:.4} < 0.95 (frames in target/tmp/viewer/)");
    // Back to the whole cube: the whole level is drawn again.
    browser.evaluate("document.getElementById('reset-crop').click(); 0").unwrap();
    browser
        .wait_for("window.cvolView.proxy.level.origin === undefined", Duration::from_secs(30))
        .unwrap();
    assert!(browser.errors.is_empty(), "console errors: {:?}", browser.errors);
    browser.screenshot(&artifact("controls.png")).unwrap();

    // Frames too slow even at the largest cost factor: moving frames draw the coarsest level.
    browser.evaluate("window.cvolView.fallBackWhileMoving(); 0").unwrap();
    browser
        .wait_for(
            "document.getElementById('status').textContent.includes('while moving')",
            Duration::from_secs(30),
        )
        .unwrap();
    assert!(browser.errors.is_empty(), "console errors: {:?}", browser.errors);

    // World axes over the view, in the still's camera.
    set_control(&mut browser, "mode", "composite", "change");
    browser.evaluate("window.cvolView.refresh(); 0").unwrap();
    let view = browser.evaluate("window.cvolView.request()").unwrap();
    browser
        .wait_for("window.cvolView.state.axes.ticks.length >= 6", Duration::from_secs(30))
        .unwrap();
    check_world_axes(&mut browser, &view);
    browser.screenshot(&artifact("axes.png")).unwrap();
    // "Save image": the still at the size asked for, with the axes and the colour bar, as PNG.
    let figure = save_figure(&mut browser, 800, 600);
    assert_eq!(
        (figure["request"]["width"].as_u64(), figure["request"]["height"].as_u64()),
        (Some(800), Some(600))
    );
    assert_eq!(figure["request"]["format"], "png");
    assert_eq!(figure["request"]["trace_all"], true, "a figure has every pixel traced");
    assert_eq!(figure["request"]["camera"], view["camera"], "the figure is the view on screen");
    let png = base64::engine::general_purpose::STANDARD
        .decode(figure["dataUrl"].as_str().unwrap().trim_start_matches("data:image/png;base64,"))
        .unwrap();
    let saved =
        image::load_from_memory_with_format(&png, image::ImageFormat::Png).unwrap().to_rgb8();
    // The still's 800 × 600 and the colour bar beside it, 120 px scaled as the figure is (1.25×).
    assert_eq!(saved.dimensions(), (950, 600));
    std::fs::write(artifact("figure.png"), &png).unwrap();
    let bright = |x: f64, y: f64| {
        let mut most = 0u8;
        for dy in -2i64..=2 {
            for dx in -2i64..=2 {
                let (px, py) = (x as i64 + dx, y as i64 + dy);
                if (0..800).contains(&px) && (0..600).contains(&py) {
                    most = most.max(*saved.get_pixel(px as u32, py as u32).0.iter().max().unwrap());
                }
            }
        }
        most
    };
    // The box's edges in front, where the page drew them over the view (640 × 480 → 800 × 600).
    let edges =
        browser.evaluate("window.cvolView.state.axes.edges.filter((e) => !e.behind)").unwrap();
    let mut seen = 0;
    for edge in edges.as_array().unwrap() {
        let (x, y) = (
            (edge["from"]["x"].as_f64().unwrap() + edge["to"]["x"].as_f64().unwrap()) / 2.0 * 1.25,
            (edge["from"]["y"].as_f64().unwrap() + edge["to"]["y"].as_f64().unwrap()) / 2.0 * 1.25,
        );
        if (3.0..797.0).contains(&x) && (3.0..597.0).contains(&y) {
            assert!(bright(x, y) > 120, "the edge through ({x}, {y}) is not in the figure");
            seen += 1;
        }
    }
    assert!(seen >= 3, "{edges}");
    // The colour bar's bottom row in the transfer function's first colour.
    let first = &view["transfer_function"]["colors"][0];
    let pixel = saved.get_pixel(800 + 11, 600 - 15 - 1);
    for k in 0..3 {
        let expected = (first[k + 1].as_f64().unwrap() * 255.0).round();
        assert!((f64::from(pixel.0[k]) - expected).abs() <= 3.0, "bar pixel {pixel:?} vs {first}");
    }
    // A catalogue of three sources, written from the server's world coordinates of three
    // voxels (wcslib; checked against astropy in the protocol's tests) and a row outside:
    // markers at the projections of those voxels, hover shows the row, the list centres one.
    let targets = [[60.0, 50.0, 30.0], [125.0, 110.0, 60.0], [200.0, 170.0, 100.0]];
    let mut csv = catalogue_at(&mut browser, &targets, "source");
    csv += "far away,10.0,10.0,1.4e9\n";
    std::fs::write(dir.path().join("sources.csv"), csv).unwrap();
    set_control(&mut browser, "catalogue", "sources.csv", "input");
    browser.evaluate("document.getElementById('load-catalogue').click(); 0").unwrap();
    browser
        .wait_for(
            "window.cvolView.state.catalogue !== null && window.cvolView.state.markers.length === 3",
            Duration::from_secs(30),
        )
        .unwrap();
    let catalogue = browser.evaluate("window.cvolView.state.catalogue").unwrap();
    assert_eq!(catalogue["rejected"][0]["line"], 5, "{catalogue}");
    let view = browser.evaluate("window.cvolView.request()").unwrap();
    let markers = browser.evaluate("window.cvolView.state.markers").unwrap();
    for (marker, target) in markers.as_array().unwrap().iter().zip(&targets) {
        let (x, y) = project(&view, *target);
        let (mx, my) = (marker["x"].as_f64().unwrap(), marker["y"].as_f64().unwrap());
        assert!((mx - x).abs() < 1.0 && (my - y).abs() < 1.0, "marker {marker} vs ({x}, {y})");
    }
    // Hover over the second: its row; click its list entry: it moves to the frame's centre.
    let rect = browser
        .evaluate("(() => { const r = document.querySelector('.cvol-proxy').getBoundingClientRect(); return [r.x, r.y, window.devicePixelRatio || 1]; })()")
        .unwrap();
    let (left, top, ratio) =
        (rect[0].as_f64().unwrap(), rect[1].as_f64().unwrap(), rect[2].as_f64().unwrap());
    let second = &markers[1];
    browser
        .hover(
            left + second["x"].as_f64().unwrap() / ratio,
            top + second["y"].as_f64().unwrap() / ratio,
        )
        .unwrap();
    browser.wait_for("window.cvolView.state.hovered === 3", Duration::from_secs(10)).unwrap();
    let info = browser.evaluate("document.getElementById('marker-info').textContent").unwrap();
    assert!(info.as_str().unwrap().contains("name = source 1"), "{info}");
    browser.evaluate("document.querySelectorAll('#sources button')[1].click(); 0").unwrap();
    let view = browser.evaluate("window.cvolView.request()").unwrap();
    let (x, y) = project(&view, targets[1]);
    let (width, height) = (view["width"].as_f64().unwrap(), view["height"].as_f64().unwrap());
    assert!((x - width / 2.0).abs() < 1.0 && (y - height / 2.0).abs() < 1.0, "centred: ({x}, {y})");
    browser.screenshot(&artifact("catalogue.png")).unwrap();
    assert!(browser.errors.is_empty(), "console errors: {:?}", browser.errors);

    check_hidden_markers(&mut browser, dir.path());

    // Frequency instead of velocity: the spectral ticks change unit, the sky's stay.
    set_control(&mut browser, "spectral", "frequency", "change");
    let labels = browser
        .evaluate(
            "window.cvolView.state.axes.ticks.filter((t) => t.axis === 'z').map((t) => t.label)",
        )
        .unwrap();
    let frequencies: Vec<f64> =
        labels.as_array().unwrap().iter().map(|l| l.as_str().unwrap().parse().unwrap()).collect();
    assert!(frequencies.iter().all(|f| (1.39..1.43).contains(f)), "GHz near HI's line: {labels}");
    set_control(&mut browser, "spectral", "radio", "change");
    // A rest frequency of zero: velocity cannot be shown; the page says why, the axis reads in
    // frequency (not GHz labelled km/s), and the view goes on.
    let rest = browser.evaluate("document.getElementById('rest-frequency').value").unwrap();
    set_control(&mut browser, "rest-frequency", "0", "input");
    let said = browser.evaluate("document.getElementById('message').textContent").unwrap();
    assert!(
        said.as_str().unwrap().contains("a velocity needs a positive rest frequency"),
        "{said}"
    );
    assert_eq!(browser.evaluate("window.cvolView.state.axes.spectral").unwrap(), "frequency");
    let labels = browser
        .evaluate("window.cvolView.state.axes.ticks.filter((t) => t.axis === 'z').map((t) => Number(t.label))")
        .unwrap();
    assert!(
        labels.as_array().unwrap().iter().all(|f| (1.39..1.43).contains(&f.as_f64().unwrap())),
        "GHz: {labels}"
    );
    set_control(&mut browser, "rest-frequency", rest.as_str().unwrap(), "input");
    assert_eq!(browser.evaluate("window.cvolView.state.axes.spectral").unwrap(), "radio");

    // The view in the address: a link opened in a fresh page asks for the same still.
    let shown = number(&mut browser, "window.cvolView.state.stillsShown");
    set_control(&mut browser, "x0", "17", "input");
    set_control(&mut browser, "mode", "mip", "change");
    set_control(&mut browser, "stretch", "0.75", "input");
    let asked = next_still(&mut browser, shown);
    let link = browser.evaluate("location.href").unwrap();
    let link = link.as_str().unwrap().to_string();
    assert!(link.contains("file=sub%2Fcopy.hdf5") && link.contains("#view="), "{link}");
    open_viewer(&mut browser, &link);
    let reopened = next_still(&mut browser, 0.0);
    for field in ["camera", "transfer_function", "crop", "mode", "spacing", "width", "height"] {
        assert_eq!(reopened[field], asked[field], "{field} from the link {link}");
    }
    assert_eq!(asked["crop"][0], 17);
    assert!(browser.errors.is_empty(), "console errors: {:?}", browser.errors);

    // A device whose 3-D textures are smaller than the finer levels: a coarser level, said so.
    open_viewer(&mut browser, &format!("{http}/viewer.html?file=demo-galaxy.hdf5&maxTexture=100"));
    let messages = browser.evaluate("window.cvolView.state.messages").unwrap();
    assert!(
        messages
            .as_array()
            .unwrap()
            .iter()
            .any(|m| m.as_str().unwrap().contains("exceeds this device's 3-D texture limit (100)")),
        "{messages}"
    );
    let shown = browser.evaluate("window.cvolView.proxy.level.dimensions").unwrap();
    assert!(shown.as_array().unwrap().iter().all(|d| d.as_u64().unwrap() <= 100), "{shown}");
    assert!(
        browser
            .evaluate("document.getElementById('message').textContent")
            .unwrap()
            .as_str()
            .unwrap()
            .contains("texture limit"),
        "said on screen"
    );
    drop(browser);
    host.stop().unwrap();
}

#[test]
fn the_viewer_reconnects_when_the_host_restarts() {
    let dir = demo_folder();
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let host = HostProcess::start_on_port(&serve_command(), dir.path(), port).unwrap();
    let http = host.url.replace("ws://", "http://");
    let mut browser = Browser::launch().unwrap();
    open_viewer(&mut browser, &format!("{http}/viewer.html?file=demo-galaxy.hdf5"));
    browser.wait_for("window.cvolView.state.stillsShown >= 1", Duration::from_secs(60)).unwrap();
    set_control(&mut browser, "threshold", "4", "input");
    host.stop().unwrap();
    browser.wait_for("!window.cvolView.state.connected", Duration::from_secs(10)).unwrap();
    let said = browser.evaluate("document.getElementById('connection').textContent").unwrap();
    assert!(said.as_str().unwrap().contains("reconnecting"), "{said}");
    let host = HostProcess::start_on_port(&serve_command(), dir.path(), port).unwrap();
    browser
        .wait_for(
            "window.cvolView.state.reconnects >= 1 && window.cvolView.state.ready",
            Duration::from_secs(60),
        )
        .unwrap();
    // The cube reopened with the view kept: the next still still has the 4σ threshold.
    let shown = number(&mut browser, "window.cvolView.state.stillsShown");
    browser.evaluate("window.cvolView.refresh(); 0").unwrap();
    let request = next_still(&mut browser, shown);
    let sigma = number(&mut browser, "window.cvolView.state.noiseSigma");
    let low = request["transfer_function"]["opacity"][0][0].as_f64().unwrap();
    assert!((low - 4.0 * sigma).abs() < 1e-9 * sigma, "{low}");
    let errors =
        browser.evaluate("[...window.cvolView.state.errors, ...window.cvolPage.errors]").unwrap();
    assert_eq!(errors, serde_json::json!([]), "{errors}");
    drop(browser);
    host.stop().unwrap();
}

/// A real cube from `../shared/data` (required where the test command says so).
#[test]
fn the_viewer_shows_a_real_cube() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    if !data.join("l1448_13co.fits").exists() {
        assert!(
            std::env::var_os("CVOL_REQUIRE_DATA").is_none(),
            "CVOL_REQUIRE_DATA is set but {} has no l1448_13co.fits",
            data.display()
        );
        eprintln!("no shared/data beside this checkout; the real cube is not viewed");
        return;
    }
    let host = HostProcess::start(&serve_command(), &data).unwrap();
    let http = host.url.replace("ws://", "http://");
    let mut browser = Browser::launch().unwrap();
    open_viewer(&mut browser, &format!("{http}/viewer.html?file=l1448_13co.fits"));
    browser.wait_for("window.cvolView.state.stillsShown >= 1", Duration::from_secs(60)).unwrap();
    let png = browser.screenshot(&artifact("l1448.png")).unwrap();
    let shot = image::load_from_memory(&png).unwrap().to_rgba8();
    // The stage's pixels: something drawn there, not a blank canvas.
    let stage = browser
        .evaluate("(() => { const r = document.getElementById('stage').getBoundingClientRect(); return [r.x, r.y, r.width, r.height]; })()")
        .unwrap();
    let [sx, sy, sw, sh] = [0, 1, 2, 3].map(|i| stage[i].as_f64().unwrap() as u32);
    let lit = (sy..sy + sh)
        .flat_map(|y| (sx..sx + sw).map(move |x| (x, y)))
        .filter(|&(x, y)| x < shot.width() && y < shot.height())
        .filter(|&(x, y)| {
            let p = shot.get_pixel(x, y);
            p[0] as u32 + p[1] as u32 + p[2] as u32 > 60
        })
        .count();
    assert!(lit * 50 > (sw * sh) as usize, "only {lit} pixels lit on the stage");
    assert!(browser.errors.is_empty(), "console errors: {:?}", browser.errors);
    drop(browser);
    host.stop().unwrap();
}

/// A cube whose header has no world coordinates: the box is drawn in voxels (ticks on every
/// axis, valued at the voxel they are drawn at) and the page says why, with no error.
#[test]
fn the_viewer_draws_pixel_axes_for_a_cube_without_world_coordinates() {
    let dir = tempfile::tempdir().unwrap();
    let spec = cube::synthetic::CubeSpec::radio(cube::Shape3::new(48, 40, 32), 7);
    let header = cube::fits_writer::FitsSpec {
        cards: vec![("BUNIT".into(), cube::HeaderValue::String("Jy/beam".into()))],
        ..cube::fits_writer::FitsSpec::float32(Vec::new())
    };
    spec.write_fits(&dir.path().join("nowcs.fits"), header).unwrap();
    let host = HostProcess::start(&serve_command(), dir.path()).unwrap();
    let http = host.url.replace("ws://", "http://");
    let mut browser = Browser::launch().unwrap();
    open_viewer(&mut browser, &format!("{http}/viewer.html?file=nowcs.fits"));
    browser.wait_for("window.cvolView.state.stillsShown >= 1", Duration::from_secs(60)).unwrap();
    browser
        .wait_for(
            "window.cvolView.state.messages.some((m) => m.includes('axes in pixels'))",
            Duration::from_secs(30),
        )
        .unwrap();
    let messages = browser.evaluate("window.cvolView.state.messages").unwrap();
    assert!(messages.to_string().contains("no world coordinates"), "{messages}");
    let ticks = browser.evaluate("window.cvolView.state.axes.ticks").unwrap();
    for axis in ["x", "y", "z"] {
        let on_axis: Vec<&Value> =
            ticks.as_array().unwrap().iter().filter(|t| t["axis"] == axis).collect();
        assert!(on_axis.len() >= 2, "{axis}: {ticks}");
        let k = "xyz".find(axis).unwrap();
        for tick in on_axis {
            assert_eq!(tick["worldAxis"], -1, "{tick}");
            let value = tick["value"].as_f64().unwrap();
            assert!((value - tick["voxel"][k].as_f64().unwrap()).abs() < 1e-6, "{tick}");
        }
    }
    // The default view shows the whole box: every edge's ends inside the frame.
    let edges = browser.evaluate("window.cvolView.state.axes.edges").unwrap();
    let view = browser.evaluate("window.cvolView.request()").unwrap();
    let (width, height) = (view["width"].as_f64().unwrap(), view["height"].as_f64().unwrap());
    for edge in edges.as_array().unwrap() {
        for end in [&edge["from"], &edge["to"]] {
            let (x, y) = (end["x"].as_f64().unwrap(), end["y"].as_f64().unwrap());
            assert!((0.0..=width).contains(&x) && (0.0..=height).contains(&y), "{edge}");
        }
    }
    browser.screenshot(&artifact("pixel-axes.png")).unwrap();
    assert!(browser.errors.is_empty(), "console errors: {:?}", browser.errors);
    drop(browser);
    host.stop().unwrap();
}

#[test]
fn the_viewer_shows_a_big_cubes_estimates_then_its_exact_numbers() {
    let dir = demo_folder();
    // Every FITS file counts as big on this host: estimated statistics, an approximate
    // coarsest level until the exact pass is done.
    let mut command = serve_command();
    command.extend(["--estimate-above-mib", "0", "--cache-dir", "none"].map(String::from));
    let host = HostProcess::start(&command, dir.path()).unwrap();
    let http = host.url.replace("ws://", "http://");
    let mut browser = Browser::launch().unwrap();
    open_viewer(&mut browser, &format!("{http}/viewer.html?file=demo-galaxy.fits"));
    browser
        .wait_for(
            "window.cvolView.state.messages.includes('exact statistics') && window.cvolView.state.stillsShown >= 1",
            Duration::from_secs(120),
        )
        .unwrap();
    // The exact level replaces the approximate one after the message says so: wait for it.
    let shown_exact = browser.wait_for(
        "window.cvolView.state.level !== null && !window.cvolView.state.level.includes('approximate')",
        Duration::from_secs(60),
    );
    let streams = browser.evaluate("window.cvolView.state.streams").unwrap();
    assert!(shown_exact.is_ok(), "still approximate: {streams}");
    let messages = browser.evaluate("window.cvolView.state.messages").unwrap();
    assert!(
        messages
            .as_array()
            .unwrap()
            .iter()
            .any(|m| m.as_str().unwrap().starts_with("statistics estimated from")),
        "{messages}"
    );
    assert_eq!(browser.evaluate("window.cvolView.state.estimated").unwrap(), Value::Bool(false));
    // An approximate coarsest level shown first is streamed again, exact, once the host says
    // so, before any finer level (those wait for the exact pass).
    eprintln!("levels streamed: {streams}");
    let streams = streams.as_array().unwrap();
    if streams[0]["approximate"] == true {
        assert_eq!(streams[1]["level"], streams[0]["level"], "{streams:?}");
        assert_eq!(streams[1]["approximate"], false, "{streams:?}");
    }
    // The σ the viewer now uses is the exact one.
    let exact = browser
        .evaluate(
            r#"(async () => {
  const cvol = await import("/cvol/index.js");
  const client = await cvol.CvolClient.connect(`ws://${location.host}/`, { pingIntervalMs: 0 });
  await client.selectFile("demo-galaxy.fits");
  let status = await client.fileStatus();
  while (!status.exact) { await new Promise((r) => setTimeout(r, 100)); status = await client.fileStatus(); }
  client.close();
  return status.statistics.noise_sigma;
})()"#,
        )
        .unwrap();
    let used = browser.evaluate("window.cvolView.state.noiseSigma").unwrap();
    assert_eq!(used, exact, "the viewer's σ after the exact pass");
    assert!(browser.errors.is_empty(), "console errors: {:?}", browser.errors);
    drop(browser);
    host.stop().unwrap();
}

/// The slice panel beside the 3-D view: the plane asked for (the server's Slice, its values the
/// panel's, each pixel in the view's colour map), its axis labels from the reply's world
/// coordinates, the slider and the arrow keys stepping it, and a click on it plotting the
/// clicked spaxel's spectrum, the server's Spectrum for that spaxel.
#[test]
fn the_slice_panel_shows_the_plane_and_a_clicked_spaxels_spectrum() {
    let dir = demo_folder();
    let host = HostProcess::start(&serve_command(), dir.path()).unwrap();
    let http = host.url.replace("ws://", "http://");
    let mut browser = Browser::launch().unwrap();
    open_viewer(&mut browser, &format!("{http}/viewer.html?file=demo-galaxy.hdf5"));
    browser.wait_for("window.cvolView.slices.state.drawn >= 1", Duration::from_secs(60)).unwrap();
    browser.evaluate("document.getElementById('slice-xz').click(); 0").unwrap();
    browser
        .wait_for("window.cvolView.slices.state.orientation === 'XZ' && window.cvolView.slices.state.drawn >= 2", Duration::from_secs(60))
        .unwrap();
    // One step with the arrow key, to y = 115.
    browser.evaluate("document.getElementById('slice').focus(); 0").unwrap();
    browser.key("ArrowUp").unwrap();
    browser.wait_for("window.cvolView.slices.state.position === 115 && window.cvolView.slices.state.drawn >= 3", Duration::from_secs(60)).unwrap();
    let checked = browser
        .evaluate(
            r#"(async () => {
  const v = window.cvolView, p = v.slices;
  const cvol = await import("/cvol/index.js");
  const client = await cvol.CvolClient.connect(`ws://${location.host}/`, { pingIntervalMs: 0 });
  const plane = cvol.planeOf(p.state.orientation, p.state.position, v.state.cubeDimensions);
  const reply = await client.slice({ ...plane, file: "demo-galaxy.hdf5" });
  client.close();
  const same = reply.values.length === p.state.values.length && reply.values.every((x, i) => Object.is(x, p.state.values[i]));
  const g = p.imageCanvas.getContext("2d");
  const colors = v.request().transfer_function.colors;
  const { width, height } = reply.header;
  let checked = 0, wrong = 0, finite = 0;
  for (let i = 0; i < reply.values.length; i += 37) {
    const value = reply.values[i];
    const pixel = g.getImageData(i % width, height - 1 - Math.floor(i / width), 1, 1).data;
    const want = Number.isFinite(value) ? cvol.colourOf(colors, value).map((c) => Math.round(Math.min(1, Math.max(0, c)) * 255)) : [16, 19, 26];
    checked++;
    if (Number.isFinite(value)) finite++;
    if ([0, 1, 2].some((k) => Math.abs(pixel[k] - want[k]) > 1)) wrong++;
  }
  // Every tick drawn sits at a pixel of an edge the reply converted, labelled with its value.
  const world = reply.header.world;
  const misplaced = p.state.axisTicks.filter((t) => {
    const where = t.edge === "u" ? world.along_u_pixels : world.along_v_pixels;
    const points = t.edge === "u" ? world.along_u : world.along_v;
    const k = where.indexOf(t.pixel);
    return k < 0 || points[k][t.axis] !== t.value;
  });
  const edges = [...new Set(p.state.axisTicks.map((t) => t.edge))].sort();
  return JSON.stringify({ same, checked, wrong, finite, ticks: p.state.ticks, width, height, axes: world.axes.map((a) => a.name),
                          misplaced: misplaced.length, edges, texts: p.state.axisTicks.map((t) => t.text) });
})()"#,
        )
        .unwrap();
    let out: Value = serde_json::from_str(checked.as_str().unwrap()).unwrap();
    assert_eq!(out["same"], true, "the panel's values are not the Slice reply's: {out}");
    assert_eq!(out["wrong"], 0, "pixels not in the view's colours: {out}");
    assert!(out["finite"].as_u64().unwrap() > 10, "{out}");
    assert_eq!(
        (out["width"].as_u64(), out["height"].as_u64()),
        (Some(250), Some(120)),
        "an XZ plane of the 250×230×120 cube"
    );
    assert_eq!(out["misplaced"], 0, "ticks off the reply's world coordinates: {out}");
    assert_eq!(out["edges"], serde_json::json!(["u", "v"]), "{out}");
    let ticks: Vec<String> =
        out["ticks"].as_array().unwrap().iter().map(|t| t.as_str().unwrap().to_string()).collect();
    let axes: Vec<String> =
        out["axes"].as_array().unwrap().iter().map(|a| a.as_str().unwrap().to_string()).collect();
    assert_eq!(ticks.len(), 2, "{ticks:?}");
    assert!(
        ticks[0].starts_with(&axes[0]) && ticks[1].starts_with(&axes[2]),
        "labels {ticks:?} for axes {axes:?}"
    );

    // Sky axes in sexagesimal, the spectral axis as the view's axes show it.
    assert!(ticks[0].contains(':') || ticks[0].contains('h'), "RA not sexagesimal: {ticks:?}");
    // (in the spectral axis the view's axes show: radio velocity, the page's default here)
    assert!(ticks[1].ends_with("km/s"), "the spectral axis: {ticks:?}");

    // A click on the slice: the spectrum of the spaxel under the pointer.
    let rect = browser
        .evaluate("(() => { const r = document.getElementById('slice').getBoundingClientRect(); return [r.x, r.y, r.width, r.height]; })()")
        .unwrap();
    let [x, y, w, h] = [0, 1, 2, 3].map(|i| rect[i].as_f64().unwrap());
    let (fx, fy) = (0.48, 0.5);
    browser.mouse("mousePressed", x + fx * w, y + fy * h).unwrap();
    browser.mouse("mouseReleased", x + fx * w, y + fy * h).unwrap();
    browser
        .wait_for("window.cvolView.slices.state.spectrum !== null", Duration::from_secs(60))
        .unwrap();
    let spectrum = browser
        .evaluate(
            r#"(async () => {
  const p = window.cvolView.slices;
  const cvol = await import("/cvol/index.js");
  const client = await cvol.CvolClient.connect(`ws://${location.host}/`, { pingIntervalMs: 0 });
  const { x, y } = p.state.spectrum;
  const reply = await client.spectrum({ x, y, file: "demo-galaxy.hdf5" });
  client.close();
  return JSON.stringify({ x, y, same: JSON.stringify(reply.values) === JSON.stringify(p.state.spectrum.values), channels: reply.values.length });
})()"#,
        )
        .unwrap();
    let out: Value = serde_json::from_str(spectrum.as_str().unwrap()).unwrap();
    // The slice fills the canvas's plot area: 84 px of margin on the left of a 400 px canvas,
    // 308 px for the plane's 250 columns.
    let expected_x = ((fx * 400.0 - 84.0) / 308.0 * 250.0).floor() as u64;
    assert_eq!((out["x"].as_u64(), out["y"].as_u64()), (Some(expected_x), Some(115)), "{out}");
    assert_eq!((out["same"].as_bool(), out["channels"].as_u64()), (Some(true), Some(120)), "{out}");

    // A position–velocity cut at 30° on the sky, its angle typed: the server's plane for it.
    browser.evaluate("document.getElementById('slice-pv').click(); const a = document.getElementById('slice-angle'); a.value = '30'; a.dispatchEvent(new Event('input')); 0").unwrap();
    browser
        .wait_for("window.cvolView.slices.state.orientation === 'PV' && window.cvolView.slices.state.angle === 30 && window.cvolView.slices.state.header.u[1] > 0.49", Duration::from_secs(60))
        .unwrap();
    let pv = browser
        .evaluate(
            r#"(async () => {
  const v = window.cvolView, p = v.slices;
  const cvol = await import("/cvol/index.js");
  const client = await cvol.CvolClient.connect(`ws://${location.host}/`, { pingIntervalMs: 0 });
  const plane = cvol.planeOf("PV", 0, v.state.cubeDimensions, 30);
  const reply = await client.slice({ ...plane, file: "demo-galaxy.hdf5" });
  client.close();
  return JSON.stringify({ same: reply.values.every((x, i) => Object.is(x, p.state.values[i])), u: plane.u, finite: reply.header.finite, height: reply.header.height });
})()"#,
        )
        .unwrap();
    let pv: Value = serde_json::from_str(pv.as_str().unwrap()).unwrap();
    assert_eq!((pv["same"].as_bool(), pv["height"].as_u64()), (Some(true), Some(120)), "{pv}");
    assert!(pv["finite"].as_u64().unwrap() > 1000, "{pv}");
    // Back to the XZ plane at y = 115 for what follows.
    browser.evaluate("document.getElementById('slice-xz').click(); 0").unwrap();
    browser.wait_for("window.cvolView.slices.state.orientation === 'XZ' && window.cvolView.slices.state.header.v[2] === 1 && window.cvolView.slices.state.header.u[0] === 1", Duration::from_secs(60)).unwrap();
    browser.evaluate("const s = document.getElementById('slice-position'); s.value = '115'; s.dispatchEvent(new Event('input')); 0").unwrap();
    browser.wait_for("window.cvolView.slices.state.position === 115 && window.cvolView.slices.state.header.origin[1] === 115", Duration::from_secs(60)).unwrap();

    // Hovering: the value and the world coordinates under the pointer, Coordinates' for it.
    browser.hover(x + 0.25 * w, y + 0.3 * h).unwrap();
    browser
        .wait_for("window.cvolView.slices.state.hoveredWorld !== null", Duration::from_secs(30))
        .unwrap();
    let hovered = browser
        .evaluate(
            r#"(async () => {
  const p = window.cvolView.slices;
  const reply = await window.cvolView.client.coordinates({ pixels: [p.state.hovered.voxel] });
  return JSON.stringify({ same: JSON.stringify(reply.world[0]) === JSON.stringify(p.state.hoveredWorld), text: document.getElementById("slice-readout").textContent });
})()"#,
        )
        .unwrap();
    let hovered: Value = serde_json::from_str(hovered.as_str().unwrap()).unwrap();
    assert_eq!(hovered["same"], true, "{hovered}");

    // A box dragged on the XZ slice: the mean spectrum of its spaxels over its channels.
    browser.mouse("mousePressed", x + 0.3 * w, y + 0.3 * h).unwrap();
    browser.mouse("mouseMoved", x + 0.5 * w, y + 0.6 * h).unwrap();
    browser.mouse("mouseReleased", x + 0.5 * w, y + 0.6 * h).unwrap();
    browser.wait_for("window.cvolView.slices.state.box !== null", Duration::from_secs(30)).unwrap();
    let boxed = browser
        .evaluate(
            r#"(async () => {
  const p = window.cvolView.slices;
  const [x0, x1, y0, y1, z0, z1] = p.state.box;
  const cvol = await import("/cvol/index.js");
  const client = await cvol.CvolClient.connect(`ws://${location.host}/`, { pingIntervalMs: 0 });
  const reply = await client.spectrum({ region: { box: [x0, x1, y0, y1] }, channels: [z0, z1], statistic: "mean", file: "demo-galaxy.hdf5" });
  client.close();
  await new Promise((r) => setTimeout(r, 200));
  return JSON.stringify({ box: p.state.box, same: JSON.stringify(reply.values) === JSON.stringify(p.state.spectrum.values) });
})()"#,
        )
        .unwrap();
    let boxed: Value = serde_json::from_str(boxed.as_str().unwrap()).unwrap();
    let b: Vec<u64> =
        boxed["box"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
    assert_eq!((b[2], b[3]), (115, 116), "an XZ box is one row of spaxels: {boxed}");
    assert!(b[1] > b[0] + 10 && b[5] > b[4] + 10, "{boxed}");
    assert_eq!(boxed["same"], true, "{boxed}");

    // The plane outlined over the 3-D view, where the view's projection puts its corners; a
    // click on the emission picks the point the still shows there and plots its spaxel's
    // spectrum.
    browser.wait_for("window.cvolView.state.stillsShown >= 1", Duration::from_secs(60)).unwrap();
    let outline = browser
        .evaluate(
            r#"(async () => {
  const v = window.cvolView, p = v.slices, h = p.state.header;
  const cvol = await import("/cvol/index.js");
  v.redraw();
  const view = v.request(), project = cvol.projector(view), s = view.spacing ?? [1, 1, 1];
  const at = (i, j) => project([0, 1, 2].map((k) => (h.origin[k] + i * h.u[k] + j * h.v[k]) * s[k]));
  const want = [at(0, 0), at(h.width - 1, 0), at(h.width - 1, h.height - 1), at(0, h.height - 1)];
  return JSON.stringify({ drawn: p.state.outline, want, view: { w: view.width, h: view.height, s: view.spacing }, off: Math.max(...want.map((q, k) => Math.hypot(q.x - p.state.outline[k].x, q.y - p.state.outline[k].y))) });
})()"#,
        )
        .unwrap();
    let outline: Value = serde_json::from_str(outline.as_str().unwrap()).unwrap();
    assert_eq!(outline["drawn"].as_array().map(Vec::len), Some(4), "{outline}");
    assert!(outline["off"].as_f64().unwrap() < 0.01, "{outline}");
    // (Focusing the slice scrolled the page: the stage back into view first.)
    let stage = browser
        .evaluate("(() => { const p = document.querySelector('.cvol-proxy'); p.scrollIntoView(); const r = p.getBoundingClientRect(); return [r.x, r.y, r.width, r.height]; })()")
        .unwrap();
    let [sx, sy, sw, sh] = [0, 1, 2, 3].map(|i| stage[i].as_f64().unwrap());
    let before = browser.evaluate("JSON.stringify(window.cvolView.slices.state.spectrum)").unwrap();
    browser.mouse("mousePressed", sx + 0.5 * sw, sy + 0.5 * sh).unwrap();
    browser.mouse("mouseReleased", sx + 0.5 * sw, sy + 0.5 * sh).unwrap();
    browser
        .wait_for(
            &format!("window.cvolView.slices.state.picked !== null && JSON.stringify(window.cvolView.slices.state.spectrum) !== {before}"),
            Duration::from_secs(30),
        )
        .unwrap();
    let picked = browser
        .evaluate(
            r#"(async () => {
  const v = window.cvolView, p = v.slices;
  const cvol = await import("/cvol/index.js");
  const view = v.request(), s = view.spacing ?? [1, 1, 1];
  const at = cvol.projector(view)(p.state.picked.map((c, k) => c * s[k]));
  return JSON.stringify({ x: at.x, y: at.y, width: view.width, height: view.height, picked: p.state.picked, spectrum: [p.state.spectrum.x, p.state.spectrum.y] });
})()"#,
        )
        .unwrap();
    let picked: Value = serde_json::from_str(picked.as_str().unwrap()).unwrap();
    let (px, py) = (picked["x"].as_f64().unwrap(), picked["y"].as_f64().unwrap());
    let (vw, vh) = (picked["width"].as_f64().unwrap(), picked["height"].as_f64().unwrap());
    // The picked point projects back onto the pixel clicked (the stage's centre).
    assert!(
        (px - (vw / 2.0).floor() - 0.5).abs() <= 1.0
            && (py - (vh / 2.0).floor() - 0.5).abs() <= 1.0,
        "{picked}"
    );
    let voxel: Vec<f64> =
        picked["picked"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let spaxel: Vec<f64> =
        picked["spectrum"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(spaxel, vec![voxel[0].round(), voxel[1].round()], "{picked}");
    // Alt-dragging in the 3-D view turns the plane: a position–velocity cut, 30° more for 30 px,
    // the camera where it was.
    let camera = browser.evaluate("JSON.stringify(window.cvolView.request().camera)").unwrap();
    let angle = browser.evaluate("window.cvolView.slices.state.angle").unwrap().as_f64().unwrap();
    let (cx, cy) = (sx + 0.5 * sw, sy + 0.5 * sh);
    browser.mouse_with("mousePressed", cx, cy, 1).unwrap();
    for step in 1..=3 {
        browser.mouse_with("mouseMoved", cx + 10.0 * step as f64, cy, 1).unwrap();
    }
    browser.mouse_with("mouseReleased", cx + 30.0, cy, 1).unwrap();
    let turned = (angle + 30.0) % 360.0;
    browser
        .wait_for(
            &format!("window.cvolView.slices.state.orientation === 'PV' && window.cvolView.slices.state.angle === {turned} && window.cvolView.slices.state.header.u[0] < 0.99"),
            Duration::from_secs(60),
        )
        .unwrap();
    let after = browser.evaluate("JSON.stringify(window.cvolView.request().camera)").unwrap();
    assert_eq!(camera, after, "an alt-drag turned the view, not only the plane");
    browser.evaluate("document.getElementById('slice').scrollIntoView(); 0").unwrap();
    browser.screenshot(&artifact("slice-panel.png")).unwrap();
    assert!(browser.errors.is_empty(), "console errors: {:?}", browser.errors);
    drop(browser);
    host.stop().unwrap();
}

/// `VolumeView` from outside, as a frontend embeds it: its bad input (an unknown file id, a
/// container of no size, no WebGL2, the socket closing mid-stream, `dispose()` during a stream
/// and during a figure) each a rejected promise or an `"error"` event, nothing thrown into the
/// page; and after `dispose()` no request sent, no listener called, its methods refused.
#[test]
fn the_volume_view_refuses_bad_input_and_ends_everything_at_dispose() {
    let dir = demo_folder();
    let host = HostProcess::start(&serve_command(), dir.path()).unwrap();
    let http = host.url.replace("ws://", "http://");
    let mut browser = Browser::launch().unwrap();
    browser.navigate(&format!("{http}/stream.html")).unwrap();
    browser.wait_for("document.readyState === 'complete'", Duration::from_secs(30)).unwrap();
    let facts = browser
        .evaluate(
            r#"(async () => {
  const cvol = await import("/cvol/index.js");
  const facts = {};
  const box = (width, height) => { const d = document.createElement("div"); d.style.cssText = `width: ${width}px; height: ${height}px`; document.body.append(d); return d; };
  const connect = async () => {
    const client = await cvol.CvolClient.connect(`ws://${location.host}/`, { pingIntervalMs: 0 });
    const send = client.transport.send;
    client.sent = [];
    client.transport.send = (text) => { client.sent.push(JSON.parse(text).type); send(text); };
    return client;
  };
  const settle = (ms) => new Promise((resolve) => setTimeout(resolve, ms));
  const outcome = (promise) => promise.then(() => "resolved", (error) => `${error.name}: ${error.message}`);

  // An unknown file id: the promise rejects with the server's reason; the view goes on.
  let client = await connect();
  let view = new cvol.VolumeView(box(320, 240), { client });
  const errors = [];
  view.on("error", (error) => errors.push(error.message));
  facts.unknownFileId = await outcome(view.open({ fileId: 991 }));
  facts.badSource = await outcome(view.open({}));
  facts.badCrop = await outcome((async () => view.setCrop([0, 1]))());
  facts.opened = await outcome(view.open({ file: "demo-galaxy.hdf5" }));
  await settle(1500);
  facts.stillsShown = view.state.stillsShown;
  // Closed (CARTA closed its frame): nothing open, and the next open shows again.
  view.close();
  facts.closed = { file: view.state.file, ready: view.state.ready, level: view.state.level };
  facts.reopened = await outcome(view.open({ file: "demo-galaxy.hdf5" }));

  // dispose() during a stream and a figure: both end; then nothing is sent and nothing heard.
  const heard = [];
  for (const name of ["state", "proxy", "still", "error", "message"]) view.on(name, () => heard.push(name));
  view.setOrbit({ azimuth: 1 });
  const figure = outcome(view.saveFigure({ width: 640, height: 480 }));
  const reopening = outcome(view.open({ file: "demo-galaxy.hdf5" }));
  await settle(30);
  view.dispose();
  const heardAtDispose = heard.length;
  const sentAtDispose = client.sent.length;
  facts.figureAtDispose = await figure;
  facts.openAtDispose = await reopening;
  await settle(1500);
  facts.sentAfterDispose = client.sent.slice(sentAtDispose).filter((type) => type !== "CancelVolume" && type !== "Cancel");
  facts.heardAfterDispose = heard.length - heardAtDispose;
  facts.methodAfterDispose = await outcome((async () => view.setMode("mip"))());
  facts.elementsLeft = document.querySelectorAll(".cvol-proxy").length;
  facts.errorsBeforeDispose = errors;

  // A container of no size: said once as an error, no still asked for.
  const zero = new cvol.VolumeView(box(0, 0), { client });
  const zeroErrors = [];
  zero.on("error", (error) => zeroErrors.push(error.message));
  facts.zeroOpened = await outcome(zero.open({ file: "demo-galaxy.hdf5" }));
  await settle(800);
  facts.zeroErrors = zeroErrors;
  facts.zeroImageRequests = zero.state.imageRequests;
  zero.dispose();

  // No WebGL2: an error event, and the server's stills alone.
  const getContext = HTMLCanvasElement.prototype.getContext;
  HTMLCanvasElement.prototype.getContext = function (kind, ...rest) { return kind === "webgl2" ? null : getContext.call(this, kind, ...rest); };
  const still = new cvol.VolumeView(box(320, 240), { client });
  HTMLCanvasElement.prototype.getContext = getContext;
  const stillErrors = [];
  still.on("error", (error) => stillErrors.push(error.message));
  await settle(0);
  facts.noWebgl = { opened: await outcome(still.open({ file: "demo-galaxy.hdf5" })), errors: stillErrors };
  await settle(1500);
  facts.noWebgl.stillsShown = still.state.stillsShown;
  facts.noWebgl.proxy = still.proxy;
  still.dispose();

  // The socket closes mid-stream: an error event or a rejected open, nothing thrown.
  client = await connect();
  const cut = new cvol.VolumeView(box(320, 240), { client });
  const cutErrors = [];
  cut.on("error", (error) => cutErrors.push(error.message));
  const cutOpen = outcome(cut.open({ file: "demo-galaxy.hdf5" }));
  await settle(40);
  client.transport.close(4000, "the test cut the socket");
  await settle(300);
  facts.cut = { open: await cutOpen, errors: cutErrors, connected: cut.state.connected };
  cut.dispose();
  return JSON.stringify(facts);
})()"#,
        )
        .unwrap();
    let facts: Value = serde_json::from_str(facts.as_str().unwrap()).unwrap();
    println!("{facts:#}");
    let text = |key: &str| facts[key].as_str().unwrap_or_default().to_string();
    assert!(text("unknownFileId").starts_with("CvolError"), "{facts}");
    assert!(text("badSource").contains("give one of file or fileId"), "{facts}");
    assert!(text("badCrop").contains("six finite numbers"), "{facts}");
    assert_eq!(facts["opened"], "resolved", "{facts}");
    assert!(facts["stillsShown"].as_u64() >= Some(1), "{facts}");
    assert_eq!(facts["closed"], serde_json::json!({"file": null, "ready": false, "level": null}));
    assert_eq!(facts["reopened"], "resolved", "{facts}");
    assert!(text("figureAtDispose").starts_with("Disposed"), "{facts}");
    assert!(
        ["resolved".to_string()].contains(&text("openAtDispose"))
            || text("openAtDispose").starts_with("Disposed"),
        "{facts}"
    );
    assert_eq!(facts["sentAfterDispose"], serde_json::json!([]), "{facts}");
    assert_eq!(facts["heardAfterDispose"], 0, "{facts}");
    assert!(text("methodAfterDispose").starts_with("Disposed"), "{facts}");
    assert_eq!(facts["elementsLeft"], 0, "the disposed view's canvases left: {facts}");
    assert_eq!(facts["zeroOpened"], "resolved", "{facts}");
    assert_eq!(facts["zeroImageRequests"], 0, "{facts}");
    let zero = facts["zeroErrors"].as_array().unwrap();
    assert!(zero.len() == 1 && zero[0].as_str().unwrap().contains("0×0"), "{facts}");
    assert_eq!(facts["noWebgl"]["opened"], "resolved", "{facts}");
    assert!(facts["noWebgl"]["stillsShown"].as_u64() >= Some(1), "{facts}");
    assert!(
        facts["noWebgl"]["errors"][0].as_str().unwrap_or_default().contains("stills only"),
        "{facts}"
    );
    let cut = &facts["cut"];
    assert!(
        cut["open"] != "resolved" || !cut["errors"].as_array().unwrap().is_empty(),
        "a socket closed mid-stream said nothing: {facts}"
    );
    assert_eq!(cut["connected"], false, "{facts}");
    assert!(browser.errors.is_empty(), "console errors: {:?}", browser.errors);
    drop(browser);
    host.stop().unwrap();
}
