//! A source finder's mask in the viewer (headless Chromium, `cvol serve`): the cube opened
//! with `?mask=`, its sources listed from the server's Sources reply, each drawn in its colour
//! at its projected centre in the proxy and in the still, a hidden source gone, a click on a
//! source selecting the source the test projects there, a bad mask said without breaking
//! the view, and the record button's movie a file that ffprobe plays.

use std::time::Duration;

use client::browser::Browser;
use client::HostProcess;
use cube::synthetic::CubeSpec;
use serde_json::Value;

const LABELS: [i64; 3] = [4, 900, 65_537];

fn folder() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let spec = CubeSpec::radio(cube::Shape3::new(97, 70, 41), 5);
    spec.write_fits(&dir.path().join("cube.fits"), cube::fits_writer::FitsSpec::float32(vec![]))
        .unwrap();
    spec.write_mask_fits(&dir.path().join("mask.fits"), &spec.source_labels(&LABELS, 2.0), 32)
        .unwrap();
    let other = CubeSpec::radio(cube::Shape3::new(50, 70, 41), 5);
    other
        .write_mask_fits(&dir.path().join("small.fits"), &other.source_labels(&LABELS, 2.0), 16)
        .unwrap();
    dir
}

/// The colour each pixel of the proxy and of the still has at each source's projected centroid,
/// with the view looking down the spectral axis at the brightest source, opaque enough that a
/// source's own colour shows.
const COLOURS: &str = r#"(async () => {
  const v = window.cvolView;
  const cvol = await import("/cvol/index.js");
  const { projector } = await import("/cvol/axes.js");
  const view = v.request();
  const project = projector(view);
  v.redraw(1);
  const proxy = v.proxy.pixels();
  const still = document.querySelector(".cvol-still");
  await still.decode();
  const canvas = document.createElement("canvas");
  [canvas.width, canvas.height] = [view.width, view.height];
  const g = canvas.getContext("2d");
  g.drawImage(still, 0, 0, view.width, view.height);
  const stillPixels = g.getImageData(0, 0, view.width, view.height).data;
  return JSON.stringify(v.state.sources.map((s) => {
    const at = project(s.centroid.map((c, k) => c * view.spacing[k]));
    const i = (Math.floor(at.y) * view.width + Math.floor(at.x)) * 4;
    return { id: s.id, x: at.x, y: at.y, proxy: [...proxy.slice(i, i + 3)], still: [...stillPixels.slice(i, i + 3)],
             colour: cvol.labelColour(s.id).map((c) => Math.round(c * 255)) };
  }));
})()"#;

fn colours(browser: &mut Browser) -> Vec<Value> {
    let text = browser.evaluate(COLOURS).unwrap();
    serde_json::from_str::<Value>(text.as_str().unwrap()).unwrap().as_array().unwrap().clone()
}

fn channel(value: &Value, k: usize) -> f64 {
    value[k].as_f64().unwrap()
}

#[test]
fn the_viewer_shows_a_masks_sources_and_picks_the_one_clicked() {
    let dir = folder();
    let command =
        [env!("CARGO_BIN_EXE_cvol"), "serve", "--threads", "2"].map(String::from).to_vec();
    let host = HostProcess::start(&command, dir.path()).unwrap();
    let http = host.url.replace("ws://", "http://");
    let mut browser = Browser::launch().unwrap();
    browser.navigate(&format!("{http}/viewer.html?file=cube.fits&mask=mask.fits")).unwrap();
    browser
        .wait_for(
            "window.cvolPage?.ready && window.cvolView.state.sources !== null",
            Duration::from_secs(120),
        )
        .unwrap();
    let state = browser.evaluate("window.cvolView.state").unwrap();
    assert_eq!(state["errors"], serde_json::json!([]), "{}", state["errors"]);
    assert_eq!(state["mask"], "mask.fits");
    let ids: Vec<u64> =
        state["sources"].as_array().unwrap().iter().map(|s| s["id"].as_u64().unwrap()).collect();
    assert_eq!(ids, vec![4, 900, 65_537]);
    let rows =
        browser.evaluate("document.querySelectorAll('#mask-sources tbody tr').length").unwrap();
    assert_eq!(rows, 3, "one row per source in the list");

    // Down the spectral axis, the sources in their colours, nothing else drawn.
    let shown_before =
        browser.evaluate("window.cvolView.state.stillsShown").unwrap().as_f64().unwrap();
    browser
        .evaluate(
            r#"(() => { const v = window.cvolView, [X, Y, Z] = v.state.cubeDimensions;
  v.setCamera({ position: [(X - 1) / 2, (Y - 1) / 2, 400], focal_point: [(X - 1) / 2, (Y - 1) / 2, (Z - 1) / 2], view_up: [0, 1, 0], view_angle: 30 });
  v.setMaskView({ dim: 0 });
  v.setTransferFunction({ colors: [[0, 1, 1, 1]], opacity: [[1, 0], [4, 1]] });
  return 0; })()"#,
        )
        .unwrap();
    browser
        .wait_for(
            &format!("window.cvolView.state.stillsShown > {shown_before}"),
            Duration::from_secs(60),
        )
        .unwrap();
    let measured = colours(&mut browser);
    for source in &measured {
        let colour = &source["colour"];
        for (what, tolerance) in [("proxy", 24.0), ("still", 24.0)] {
            let pixel = &source[what];
            let off =
                (0..3).map(|k| (channel(pixel, k) - channel(colour, k)).abs()).fold(0.0, f64::max);
            assert!(
                off <= tolerance,
                "source {}: the {what}'s pixel {pixel} is not its colour {colour}",
                source["id"]
            );
        }
    }

    // Hidden, source 900 leaves the background (dark) where it was.
    let shown_before =
        browser.evaluate("window.cvolView.state.stillsShown").unwrap().as_f64().unwrap();
    browser.evaluate("window.cvolView.showSource(900, false); 0").unwrap();
    browser
        .wait_for(
            &format!("window.cvolView.state.stillsShown > {shown_before}"),
            Duration::from_secs(60),
        )
        .unwrap();
    let hidden = colours(&mut browser);
    let gone = hidden.iter().find(|s| s["id"] == 900).unwrap();
    for what in ["proxy", "still"] {
        assert!(
            (0..3).all(|k| channel(&gone[what], k) < 40.0),
            "hidden source 900 in the {what}: {}",
            gone[what]
        );
    }
    let request = browser.evaluate("window.cvolView.state.lastRequest.mask").unwrap();
    assert_eq!(request["hidden"], serde_json::json!([900]), "{request}");
    browser.evaluate("window.cvolView.showSource(900, true); 0").unwrap();

    // A click where source 65537 projects selects it: its row, its box, the view centred on it.
    let target = measured.iter().find(|s| s["id"] == 65_537).unwrap();
    let (x, y) = (target["x"].as_f64().unwrap(), target["y"].as_f64().unwrap());
    let offset = browser
        .evaluate("(() => { const r = document.querySelector('.cvol-proxy').getBoundingClientRect(); const v = window.cvolView.request(); return [r.x, r.y, r.width / v.width]; })()")
        .unwrap();
    let scale = offset[2].as_f64().unwrap();
    let (px, py) =
        (offset[0].as_f64().unwrap() + x * scale, offset[1].as_f64().unwrap() + y * scale);
    browser.mouse("mousePressed", px, py).unwrap();
    browser.mouse("mouseReleased", px, py).unwrap();
    browser
        .wait_for("window.cvolView.state.selectedSource === 65537", Duration::from_secs(10))
        .unwrap();
    let state = browser.evaluate("window.cvolView.state").unwrap();
    assert!(
        state["selectedText"].as_str().unwrap().starts_with("source 65537:"),
        "{}",
        state["selectedText"]
    );
    assert_eq!(state["sourceBox"].as_array().unwrap().len(), 12, "the box's twelve edges");
    // Centred: the source's centroid projects to the frame's centre.
    let centred = browser
        .evaluate(
            r#"(async () => { const v = window.cvolView; const { projector } = await import("/cvol/axes.js");
  const view = v.request(), s = v.state.sources.find((s) => s.id === 65537);
  const at = projector(view)(s.centroid.map((c, k) => c * view.spacing[k]));
  return [at.x - view.width / 2, at.y - view.height / 2]; })()"#,
        )
        .unwrap();
    assert!((0..2).all(|k| channel(&centred, k).abs() < 1.0), "centred on the source: {centred}");
    // With SoFiA-2's catalogue of the same sources loaded, the selection shows its row too.
    let sources = state["sources"].as_array().unwrap();
    let mut catalogue = String::from(
        "# SoFiA source catalogue\n# Creator: SoFiA 2.5.1\n#\n#   1  2  3  4  5\n#   name  id  ra  dec  freq\n#   -  -  deg  deg  Hz\n#\n",
    );
    for source in sources {
        let w = &source["world"];
        catalogue += &format!(
            "  \"SoFiA J{}\"  {}  {:.10}  {:.10}  {:.3}\n",
            source["id"],
            source["id"],
            channel(w, 0),
            channel(w, 1),
            channel(w, 2)
        );
    }
    std::fs::write(dir.path().join("cube_cat.txt"), catalogue).unwrap();
    browser.evaluate("window.cvolView.loadCatalogue('cube_cat.txt').then(() => window.cvolView.selectSource(900)).then(() => 0)").unwrap();
    let text = browser.evaluate("window.cvolView.state.selectedText").unwrap();
    assert!(
        text.as_str().unwrap().contains("catalogue line")
            && text.as_str().unwrap().contains("SoFiA J900"),
        "{text}"
    );
    browser.evaluate("window.cvolView.selectSource(65537); 0").unwrap();
    let marked = browser
        .evaluate("document.querySelector('#mask-sources tr.cvol-source-selected').dataset.label")
        .unwrap();
    assert_eq!(marked, "65537");

    // A mask of another grid is said, and the view goes on showing the cube.
    browser.evaluate("document.getElementById('mask').value = 'small.fits'; document.getElementById('open-mask').click(); 0").unwrap();
    browser
        .wait_for(
            "document.getElementById('message').textContent.includes('grid')",
            Duration::from_secs(30),
        )
        .unwrap();
    let message = browser.evaluate("document.getElementById('message').textContent").unwrap();
    assert!(message.as_str().unwrap().contains("small.fits"), "{message}");
    let errors = browser.evaluate("window.cvolPage.errors").unwrap();
    assert_eq!(errors, serde_json::json!([]), "{errors}");

    // The record button: a movie of the view turning, as a file ffprobe plays.
    browser.evaluate("document.getElementById('movie-frames').value = '10'; document.getElementById('record').click(); 0").unwrap();
    browser.wait_for("window.cvolPage.movie !== null", Duration::from_secs(120)).unwrap();
    let data = browser
        .evaluate(
            r#"(async () => { const bytes = new Uint8Array(await window.cvolPage.movie.arrayBuffer()); let s = "";
  for (let i = 0; i < bytes.length; i += 32768) s += String.fromCharCode(...bytes.subarray(i, i + 32768)); return btoa(s); })()"#,
        )
        .unwrap();
    use base64::Engine;
    let movie = base64::engine::general_purpose::STANDARD.decode(data.as_str().unwrap()).unwrap();
    let path = dir.path().join("recorded.mp4");
    std::fs::write(&path, movie).unwrap();
    assert_eq!(crate::cli::codec_and_frames(&path), "h264,10");
    assert_eq!(browser.evaluate("window.cvolView.state.recording").unwrap(), Value::Null);
    drop(host);
}
