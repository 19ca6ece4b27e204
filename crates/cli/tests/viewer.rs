//! The hybrid viewer (`viewer.html`) in headless Chromium against `cvol serve` with the demo
//! cube: the proxy is drawn without a console error; the local proxy frame and the server's
//! still of the same level, view and size agree (SSIM ≥ 0.95, composite and MIP, the demo's
//! NaN blanks in view); a drag followed by stillness sends exactly one Image request, for the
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

/// Mean SSIM over 8×8 windows (stride 4) of the luminance of two RGBA frames.
fn ssim(a: &[u8], b: &[u8], width: usize, height: usize) -> f64 {
    let luma = |p: &[u8], i: usize| {
        0.299 * p[4 * i] as f64 + 0.587 * p[4 * i + 1] as f64 + 0.114 * p[4 * i + 2] as f64
    };
    let (c1, c2) = ((0.01f64 * 255.0).powi(2), (0.03f64 * 255.0).powi(2));
    let mut total = 0.0;
    let mut windows = 0usize;
    for y0 in (0..height.saturating_sub(7)).step_by(4) {
        for x0 in (0..width.saturating_sub(7)).step_by(4) {
            let (mut sa, mut sb, mut saa, mut sbb, mut sab) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for y in y0..y0 + 8 {
                for x in x0..x0 + 8 {
                    let (va, vb) = (luma(a, y * width + x), luma(b, y * width + x));
                    sa += va;
                    sb += vb;
                    saa += va * va;
                    sbb += vb * vb;
                    sab += va * vb;
                }
            }
            let n = 64.0;
            let (ma, mb) = (sa / n, sb / n);
            let (va, vb, cov) = (saa / n - ma * ma, sbb / n - mb * mb, sab / n - ma * mb);
            total += ((2.0 * ma * mb + c1) * (2.0 * cov + c2))
                / ((ma * ma + mb * mb + c1) * (va + vb + c2));
            windows += 1;
        }
    }
    total / windows as f64
}

fn save_rgba(path: &Path, rgba: &[u8], width: u32, height: u32) {
    image::save_buffer(path, rgba, width, height, image::ExtendedColorType::Rgba8).unwrap();
}

const COMPARE: &str = r#"(async (mode, finest, stretch, crop) => {
  const v = window.cvolViewer;
  const cvol = await import("/cvol/index.js");
  const { placeBrick } = await import("/cvol/proxy.js");
  const client = await cvol.CvolClient.connect(`ws://${location.host}/`, { pingIntervalMs: 0 });
  const cube = await client.selectFile("demo-galaxy.hdf5");
  const level = finest ? cube.levels[0] : cube.levels[cube.levels.length - 1];
  const values = new Float32Array(level.dimensions[0] * level.dimensions[1] * level.dimensions[2]);
  const proxy = { xy: level.xy, z: level.z, dimensions: level.dimensions, values };
  for await (const brick of client.streamVolume({ level: { xy: level.xy, z: level.z } })) placeBrick(proxy, brick);
  v.renderer.setLevel(proxy);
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
  const canvas = document.getElementById("proxy");
  canvas.width = view.width; canvas.height = view.height;
  const started = performance.now();
  v.renderer.render(view, cube.dimensions);
  const pixels = v.renderer.pixels();
  const proxyMs = performance.now() - started;
  const image = await client.requestImage({ ...view, format: "png" });
  client.close();
  const b64 = (bytes) => { let s = ""; for (let i = 0; i < bytes.length; i += 32768) s += String.fromCharCode(...bytes.subarray(i, i + 32768)); return btoa(s); };
  return JSON.stringify({ proxy: b64(pixels), still: b64(image.data), level: image.level,
                          proxyLevel: `${level.xy}×${level.xy}×${level.z}`, proxyMs });
})"#;

#[test]
fn the_viewer_draws_the_proxy_and_hands_over_to_stills() {
    let dir = tempfile::tempdir().unwrap();
    assert!(Command::new(env!("CARGO_BIN_EXE_cvol"))
        .args(["demo", "--out"])
        .arg(dir.path())
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap()
        .success());
    let command = [env!("CARGO_BIN_EXE_cvol"), "serve", "--threads", "2"].map(String::from);
    let host = HostProcess::start(&command, dir.path()).unwrap();
    let http = host.url.replace("ws://", "http://");
    let mut browser = Browser::launch().unwrap();
    browser.navigate(&format!("{http}/viewer.html?file=demo-galaxy.hdf5")).unwrap();
    browser
        .wait_for(
            "window.cvolViewer && (window.cvolViewer.ready || window.cvolViewer.errors.length > 0)",
            Duration::from_secs(120),
        )
        .unwrap();
    let errors = browser.evaluate("window.cvolViewer.errors").unwrap();
    assert_eq!(errors, serde_json::json!([]), "{errors}");
    // The first still after load (the view settles 200 ms after the last level arrives).
    browser.wait_for("window.cvolViewer.stillsShown >= 1", Duration::from_secs(60)).unwrap();
    browser.screenshot(&artifact("viewer.png")).unwrap();

    // Proxy against still, same level, view and size.
    // The finest level first, so that the coarsest is the proxy left for the drags below
    // (SwiftShader draws a full-resolution proxy at seconds per frame).
    // Last: the spectral axis stretched 2× and cropped to channels 30–90 (a box edge through
    // the disk).
    let cases = [
        ("composite", true, "1, null"),
        ("composite", false, "1, null"),
        ("mip", false, "1, null"),
        ("composite", false, "2, [0, 250, 0, 230, 30, 90]"),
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
        // A scene with something in it: an empty frame would agree trivially.
        let lit = still
            .as_raw()
            .chunks_exact(4)
            .filter(|p| p[0] as u32 + p[1] as u32 + p[2] as u32 > 30)
            .count();
        assert!(lit * 20 > width * height, "{mode}: only {lit} pixels lit");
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
    browser.evaluate("document.getElementById('proxy').style.width = ''").unwrap();
    browser.evaluate("window.cvolViewer.redraw()").unwrap();

    // A drag, then stillness: exactly one Image request, for the view the drag ended on.
    browser
        .wait_for("new Promise((r) => setTimeout(() => r(true), 400))", Duration::from_secs(5))
        .unwrap();
    let before = browser
        .evaluate("[window.cvolViewer.imageRequests, window.cvolViewer.stillsShown]")
        .unwrap();
    let centre = browser
        .evaluate("(() => { const r = document.getElementById('proxy').getBoundingClientRect(); return [r.x + r.width / 2, r.y + r.height / 2]; })()")
        .unwrap();
    let (x, y) = (centre[0].as_f64().unwrap() - 40.0, centre[1].as_f64().unwrap() - 15.0);
    browser.mouse("mousePressed", x, y).unwrap();
    for step in 1..=10 {
        browser.mouse("mouseMoved", x + 8.0 * step as f64, y + 3.0 * step as f64).unwrap();
    }
    browser.mouse("mouseReleased", x + 80.0, y + 30.0).unwrap();
    let view_at_release =
        browser.evaluate("JSON.stringify(window.cvolViewer.view.camera)").unwrap();
    browser
        .wait_for(
            &format!("window.cvolViewer.stillsShown > {}", before[1]),
            Duration::from_secs(60),
        )
        .unwrap();
    let after = browser
        .evaluate("[window.cvolViewer.imageRequests, window.cvolViewer.stillsShown]")
        .unwrap();
    assert_eq!(
        after[0].as_u64().unwrap(),
        before[0].as_u64().unwrap() + 1,
        "one Image request per pause"
    );
    let asked = browser.evaluate("JSON.stringify(window.cvolViewer.lastRequest.camera)").unwrap();
    assert_eq!(asked, view_at_release, "the still asked for is the view the drag ended on");

    // Moving again before the still arrives: that still is never shown. (The request and the
    // next input in one task, so that no reply can come between them, whatever the timing.)
    let shown = browser.evaluate("window.cvolViewer.stillsShown").unwrap().as_u64().unwrap();
    browser.evaluate("window.cvolViewer.askForStill(); window.cvolViewer.changed(); 0").unwrap();
    browser.wait_for("window.cvolViewer.stillsDropped >= 1", Duration::from_secs(60)).unwrap();
    // The input's own still then follows, and is shown.
    browser
        .wait_for(&format!("window.cvolViewer.stillsShown > {shown}"), Duration::from_secs(60))
        .unwrap();

    // Two fingers moving apart zoom in, and lifting them sends one Image request.
    browser
        .call(
            "Emulation.setTouchEmulationEnabled",
            serde_json::json!({"enabled": true, "maxTouchPoints": 2}),
        )
        .unwrap();
    let distance = browser.evaluate("window.cvolViewer.orbit.distance").unwrap().as_f64().unwrap();
    let requests = browser.evaluate("window.cvolViewer.imageRequests").unwrap().as_u64().unwrap();
    browser.touch("touchStart", &[(x - 30.0, y), (x + 30.0, y)]).unwrap();
    for step in 1..=5 {
        let d = 30.0 + 10.0 * step as f64;
        browser.touch("touchMove", &[(x - d, y), (x + d, y)]).unwrap();
    }
    browser.touch("touchEnd", &[]).unwrap();
    let zoomed = browser.evaluate("window.cvolViewer.orbit.distance").unwrap().as_f64().unwrap();
    assert!(
        (zoomed - distance * 60.0 / 160.0).abs() < 1e-6 * distance,
        "pinch: {distance} → {zoomed}"
    );
    browser
        .wait_for(&format!("window.cvolViewer.imageRequests > {requests}"), Duration::from_secs(10))
        .unwrap();
    browser
        .wait_for("new Promise((r) => setTimeout(() => r(true), 500))", Duration::from_secs(5))
        .unwrap();
    let after = browser.evaluate("window.cvolViewer.imageRequests").unwrap().as_u64().unwrap();
    assert_eq!(after, requests + 1, "one Image request per gesture");

    // The transfer function's threshold changes the local frame and the next still.
    let frame = "(() => { const p = window.cvolViewer.renderer.pixels(); let h = 0; for (let i = 0; i < p.length; i++) h = (h * 31 + p[i]) >>> 0; return h; })()";
    let shown = browser.evaluate("window.cvolViewer.stillsShown").unwrap().as_u64().unwrap();
    let before = browser.evaluate(frame).unwrap();
    browser
        .evaluate("(() => { const t = document.getElementById('threshold'); t.value = '6'; t.dispatchEvent(new Event('input')); return 0; })()")
        .unwrap();
    browser
        .wait_for(&format!("window.cvolViewer.stillsShown > {shown}"), Duration::from_secs(60))
        .unwrap();
    let after = browser.evaluate(frame).unwrap();
    assert_ne!(before, after, "the proxy frame changed with the threshold");
    let sigma = browser
        .evaluate("window.cvolViewer.lastRequest.transfer_function.opacity[0][0] / 6")
        .unwrap();
    let noise = browser.evaluate("window.cvolViewer.noiseSigma").unwrap();
    assert!((sigma.as_f64().unwrap() - noise.as_f64().unwrap()).abs() < 1e-9, "{sigma} vs {noise}");
    assert!(browser.errors.is_empty(), "console errors: {:?}", browser.errors);
    // Figures of this run, for the record (SwiftShader here: correctness, not frame rates).
    let timings = browser.evaluate("window.cvolViewer.timings").unwrap();
    assert!(timings["firstProxy"].as_f64().is_some(), "{timings}");
    println!("viewer timings (ms): {timings}");
    drop(browser);
    host.stop().unwrap();
}
