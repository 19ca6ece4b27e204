//! Checks of a host shaped like CARTA's backend: images opened with CARTA's OPEN_FILE and named
//! by its `file_id` (read through the host, not the plugin's own readers), closed with
//! CLOSE_FILE; CARTA's idle timeout counting the plugin's messages as the client's activity.
//! CARTA's binary messages come from the reference client (`client::carta`).

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{ensure, Context, Result};
use serde_json::json;

use client::browser::Browser;
use client::carta::{
    close_file, open_expression, open_file, open_hdu, receive_open_file_ack, write_casa_image,
    write_miriad_image, OpenFileAck,
};

use crate::{check_stream, image_request, Target, RADIO, SMALL, STOKES_VRAD};

/// The CASA image the open-file check writes beside [`RADIO`] (the same voxels).
pub const RADIO_CASA: &str = "radio.image";
/// The MIRIAD image the open-file check writes beside [`RADIO`] (the same voxels and WCS).
pub const RADIO_MIRIAD: &str = "radio.mir";

fn open(
    client: &mut crate::Client,
    request_id: u32,
    file: &str,
    file_id: i32,
) -> Result<OpenFileAck> {
    acknowledged(client, request_id, open_file(request_id, "", file, file_id))
}

/// The Coordinates of `pixels` through the image registered under `file_id` equal those of the
/// file the plugin reads itself: the same axes (names, so the same spectral kind) and world
/// values.
fn same_world(
    client: &mut crate::Client,
    file_id: i32,
    file: &str,
    pixels: serde_json::Value,
) -> Result<()> {
    client.send(
        &json!({"type": "Coordinates", "file_id": file_id, "request_id": 16, "pixels": pixels}),
    )?;
    let through_host = client.expect("Coordinates")?.json;
    client
        .send(&json!({"type": "Coordinates", "file": file, "request_id": 17, "pixels": pixels}))?;
    let by_path = client.expect("Coordinates")?.json;
    // The axes along the voxel grid (x, y, z): a file's Stokes axis, which the plugin reads
    // beside them, is no axis of a host's image, which serves one plane of it.
    let gridded = |reply: &serde_json::Value| -> Vec<usize> {
        reply["axes"].as_array().map_or(Vec::new(), |axes| {
            (0..axes.len()).filter(|&i| !axes[i]["voxel"].is_null()).collect()
        })
    };
    let (ours, theirs) = (gridded(&through_host), gridded(&by_path));
    let names = |reply: &serde_json::Value, axes: &[usize]| -> Vec<serde_json::Value> {
        axes.iter().map(|&i| reply["axes"][i]["name"].clone()).collect()
    };
    ensure!(
        theirs.len() == 3 && names(&through_host, &ours) == names(&by_path, &theirs),
        "axes {} vs {}",
        through_host["axes"],
        by_path["axes"]
    );
    let points = pixels.as_array().map_or(0, Vec::len);
    let converted = |reply: &serde_json::Value| {
        reply["world"].as_array().map(|w| w.iter().filter(|p| p.is_array()).count())
    };
    ensure!(
        converted(&through_host) == Some(points) && converted(&by_path) == Some(points),
        "every point converts: {through_host} / {by_path}"
    );
    for point in 0..points {
        let value = |reply: &serde_json::Value, axis: usize| {
            reply["world"][point][axis].as_f64().unwrap_or(f64::NAN)
        };
        let same = ours.iter().zip(&theirs).all(|(&a, &b)| {
            let (a, b) = (value(&through_host, a), value(&by_path, b));
            (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0)
        });
        ensure!(
            same,
            "point {point}: through the host {}, the file {}",
            through_host["world"][point],
            by_path["world"][point]
        );
    }
    Ok(())
}

/// Sends an OPEN_FILE and reads its ack.
fn acknowledged(
    client: &mut crate::Client,
    request_id: u32,
    open_file: Vec<u8>,
) -> Result<OpenFileAck> {
    client.send_binary(open_file)?;
    let ack = receive_open_file_ack(client)?;
    ensure!(
        ack.request_id == request_id,
        "OPEN_FILE_ACK for request {} (sent {request_id})",
        ack.request_id
    );
    Ok(ack)
}

/// OPEN_FILE of a CASA image and of a FITS file (read by casacore, in the host), served by
/// `file_id`: the same bricks and still as the file the plugin reads itself; an image
/// expression (LEL) served from the host's memory; bad opens (damaged, missing, outside the top
/// level, an expression that could reach outside, an HDU the file lacks) refused in
/// OPEN_FILE_ACK; CLOSE_FILE ends the id (mid-stream too); a reused id serves the new image.
pub fn check_open_file(host: &Target, data: &Path) -> Result<()> {
    write_casa_image(data, RADIO, RADIO_CASA)?;
    write_miriad_image(data, RADIO, RADIO_MIRIAD)?;
    let cube = cube::Cube::open(data.join(RADIO))?;
    let mut client = host.connect()?;
    client.expect("FileList")?;

    let ack = open(&mut client, 11, RADIO_CASA, 3)?;
    ensure!(ack.success && ack.file_id == 3, "OPEN_FILE of the CASA image: {ack:?}");
    // What CARTA's frontend makes its frame from: the shape, and a header with the WCS.
    let Some([width, height, depth, _]) = ack.shape else {
        anyhow::bail!(
            "OPEN_FILE_ACK has no file_info_extended (CARTA's frontend cannot show the image)"
        );
    };
    let [x, y, z] = cube.shape().to_array();
    ensure!(
        [width, height, depth] == [x as i32, y as i32, z as i32],
        "OPEN_FILE_ACK's shape {:?} is not the cube's {:?}",
        ack.shape,
        cube.shape()
    );
    ensure!(
        ack.header.iter().any(|(name, value)| name == "CTYPE1" && value.starts_with("RA")),
        "OPEN_FILE_ACK's header has no CTYPE1 RA: {:?}",
        ack.header
    );
    client.send(&json!({"type": "FileSelect", "file_id": 3, "request_id": 12}))?;
    let reply = client.expect("BigFileDimensions")?.json;
    ensure!(reply["file_id"] == 3 && reply["request_id"] == 12, "{reply:.300}");
    ensure!(
        reply["dimensions"] == json!(cube.shape().to_array()),
        "dimensions {}",
        reply["dimensions"]
    );
    ensure!(reply["format"] == "host", "format {}", reply["format"]);
    let blanks = cube.statistics()?.nan_count;
    ensure!(
        reply["statistics"]["nan_count"] == json!(blanks),
        "blanks {} read through casacore, {blanks} in the FITS file",
        reply["statistics"]["nan_count"]
    );

    // The coarsest level, reversible: every brick as the plugin reads the FITS file itself.
    let coarsest = cube.ladder().coarsest();
    client.send(&json!({"type": "Volume", "file_id": 3, "request_id": 13, "level": reply["coarsest"], "codec": {"mode": "reversible"}}))?;
    let all: Vec<u32> = (0..cube.grid(coarsest)?.brick_count() as u32).collect();
    check_stream(&mut client, &cube, coarsest, &all, 0.0, false)
        .context("the CASA image's stream")?;

    // The still: the same PNG bytes as the FITS file's, selected by path in the same session.
    let mut still = image_request(120, 90, "png", 14);
    still["file_id"] = json!(3);
    client.send(&still)?;
    let by_id = client.expect("Image")?.json;
    client.select(RADIO)?;
    still.as_object_mut().unwrap().remove("file_id");
    still["request_id"] = json!(15);
    client.send(&still)?;
    let by_path = client.expect("Image")?.json;
    ensure!(
        by_id["data"] == by_path["data"],
        "the still of file_id 3 differs from the FITS file's"
    );

    // World coordinates through the WCS casacore wrote for the host: the FITS file's, by path.
    same_world(&mut client, 3, RADIO, json!([[0, 0, 0], [20.5, 13.25, 4], [39, 29, 9]]))?;

    // The other formats CARTA opens, by file id, against the same cubes read by the plugin from
    // their files: a 4-D cube with two Stokes planes and a radio-velocity axis (plane I, the
    // axis still VRAD in m/s), an IDIA HDF5 file (read by the host's libhdf5), and a MIRIAD
    // image of the FITS file (casacore's MIRIADImage, which the plugin cannot read itself).
    // Every voxel of the coarsest level, and the world coordinates.
    for (file, same_as, file_id) in [
        (STOKES_VRAD, STOKES_VRAD, 40),
        (crate::GALAXY, crate::GALAXY, 41),
        (RADIO_MIRIAD, RADIO, 42),
    ] {
        let by_path = cube::Cube::open(data.join(same_as))?;
        let ack = open(&mut client, 40, file, file_id)?;
        ensure!(ack.success, "OPEN_FILE of {file}: {ack:?}");
        client.send(&json!({"type": "FileSelect", "file_id": file_id, "request_id": 41}))?;
        let reply = client.expect("BigFileDimensions")?.json;
        ensure!(
            reply["dimensions"] == json!(by_path.shape().to_array()),
            "{file} by file id: dimensions {}",
            reply["dimensions"]
        );
        let coarsest = by_path.ladder().coarsest();
        client.send(&json!({"type": "Volume", "file_id": file_id, "request_id": 42, "level": reply["coarsest"], "codec": {"mode": "reversible"}}))?;
        let all: Vec<u32> = (0..by_path.grid(coarsest)?.brick_count() as u32).collect();
        check_stream(&mut client, &by_path, coarsest, &all, 0.0, false)
            .with_context(|| format!("{file} by file id"))?;
        let shape = by_path.shape();
        let far = [shape.x as f64 - 1.0, shape.y as f64 - 1.0, shape.z as f64 - 1.0];
        same_world(&mut client, file_id, same_as, json!([[0, 0, 0], [3.5, 7.25, 2], far]))
            .with_context(|| format!("{file} by file id"))?;
        client.send_binary(close_file(file_id))?;
    }

    // Refused in OPEN_FILE_ACK, with the file and the reason, the session going on.
    let outside = "../".repeat(40) + "etc/passwd";
    for (file, why) in [
        (crate::DAMAGED, crate::DAMAGED),
        ("notes.txt", "notes.txt"),
        ("missing.image", "no such file"),
        (outside.as_str(), "outside the top-level folder"),
    ] {
        let ack = open(&mut client, 20, file, 4)?;
        ensure!(!ack.success, "OPEN_FILE of {file} succeeded");
        ensure!(
            ack.file_id == 4 && ack.message.contains(why),
            "{file}: {ack:?} (should say {why:?})"
        );
    }
    // An id the plugin cannot take (CARTA's are 0 and up): refused in the ack too.
    let ack = open(&mut client, 20, RADIO_CASA, -5)?;
    ensure!(!ack.success && ack.message.contains("-5"), "OPEN_FILE with file_id -5: {ack:?}");
    client.send(&json!({"type": "FileSelect", "file_id": 4, "request_id": 21}))?;
    let refused = client.expect_error("unknown_file")?;
    ensure!(refused["message"].as_str().unwrap_or("").contains("file_id 4"), "{refused}");

    // Closed mid-stream: the stream stops, the id is refused, the session keeps working.
    client.send(&json!({"type": "Volume", "file_id": 3, "request_id": 22, "level": {"xy": 1, "z": 1}, "codec": {"mode": "reversible"}}))?;
    client.send_binary(close_file(3))?;
    client.send(&json!({"type": "FileList", "request_id": 23}))?;
    loop {
        let frame = client.receive()?.json;
        if frame["request_id"] == 23 && frame["type"] == "FileList" {
            break;
        }
    }
    client.send(
        &json!({"type": "Volume", "file_id": 3, "request_id": 24, "level": {"xy": 1, "z": 1}}),
    )?;
    let refused = client.expect_error("unknown_file")?;
    ensure!(refused["request_id"] == 24, "{refused}");

    // An image expression (casacore's LEL, as CARTA opens one): twice the CASA image, in the
    // host's memory only; its statistics are twice the file's, exactly (a power of two).
    let expression = format!("2 * {RADIO_CASA}");
    let ack = acknowledged(&mut client, 30, open_expression(30, "", &expression, 5))?;
    ensure!(ack.success && ack.file_id == 5, "OPEN_FILE of {expression:?}: {ack:?}");
    client.send(&json!({"type": "FileSelect", "file_id": 5, "request_id": 31}))?;
    let doubled = client.expect("BigFileDimensions")?.json;
    let truth = cube.statistics()?;
    for (field, value) in [("max", truth.max), ("min", truth.min)] {
        // (within serde_json's parsing, an ulp)
        let read = doubled["statistics"][field].as_f64().unwrap_or(f64::NAN);
        ensure!(
            (read - 2.0 * value).abs() <= 1e-12 * value.abs(),
            "{expression}: {field} {} (the file's is {value})",
            doubled["statistics"][field]
        );
    }
    ensure!(doubled["file"] == expression.as_str(), "named {}", doubled["file"]);
    // Expressions that could read outside the top-level folder, or that name nothing
    // readable, are refused in the ack; so is an HDU the file does not have.
    for (expression, why) in [
        (format!("'{}' * 2", "../".repeat(40) + "etc/passwd"), "quoted"),
        ("~root/x.image + 1".to_string(), "refused"),
        ("missing.image + 1".to_string(), "missing.image"),
    ] {
        let ack = acknowledged(&mut client, 32, open_expression(32, "", &expression, 6))?;
        ensure!(!ack.success, "OPEN_FILE of {expression:?} succeeded");
        ensure!(ack.message.contains(why), "{expression}: {ack:?} (should say {why:?})");
    }
    // A plain name that is a symbolic link to an image outside: refused once resolved.
    let outside = data.parent().context("the data folder has a parent")?.join("outside.image");
    let linked = data.join("linked.image");
    let _ = std::fs::remove_dir_all(&outside);
    let _ = std::fs::remove_file(&linked);
    let copied = std::process::Command::new("cp")
        .arg("-r")
        .arg(data.join(RADIO_CASA))
        .arg(&outside)
        .status()?;
    ensure!(copied.success(), "cp -r {RADIO_CASA} {}", outside.display());
    std::os::unix::fs::symlink(&outside, &linked)?;
    let ack = acknowledged(&mut client, 32, open_expression(32, "", "linked.image + 1", 6));
    let _ = std::fs::remove_file(&linked);
    let _ = std::fs::remove_dir_all(&outside);
    let ack = ack?;
    ensure!(
        !ack.success && ack.message.contains("outside the top-level folder"),
        "an expression over a link to an image outside: {ack:?}"
    );
    let ack = acknowledged(&mut client, 33, open_hdu(33, "", RADIO, "3", 6))?;
    ensure!(!ack.success && ack.message.contains(RADIO), "HDU 3 of {RADIO}: {ack:?}");
    let ack = acknowledged(&mut client, 34, open_hdu(34, "", RADIO_CASA, "1", 6))?;
    ensure!(
        !ack.success && ack.message.contains("only a FITS file has HDUs"),
        "HDU 1 of a CASA image: {ack:?}"
    );
    let ack = acknowledged(&mut client, 35, open_hdu(35, "", RADIO, "0", 6))?;
    ensure!(ack.success, "HDU 0 of {RADIO}: {ack:?}");

    // The id reused for another image (a FITS file, read by casacore too).
    let ack = open(&mut client, 25, SMALL, 3)?;
    ensure!(ack.success, "OPEN_FILE of {SMALL}: {ack:?}");
    client.send(&json!({"type": "FileSelect", "file_id": 3, "request_id": 26}))?;
    let small = cube::Cube::open(data.join(SMALL))?;
    let reply = client.expect("BigFileDimensions")?.json;
    ensure!(reply["dimensions"] == json!(small.shape().to_array()), "the reused id: {reply:.300}");
    // CLOSE_FILE -1 closes every image of the session, as CARTA's does.
    client.send_binary(close_file(-1))?;
    client.send(&json!({"type": "FileSelect", "file_id": 3, "request_id": 27}))?;
    client.expect_error("unknown_file")?;
    client.close();
    Ok(())
}

/// CARTA's `--idle_timeout` of `seconds`, as CARTA checks it: when a PING arrives (its only
/// idle check), the connection is closed if the client's last other message is that old. A
/// client that only uses the 3-D view (plugin requests and PINGs, no CARTA message) for twice
/// the timeout stays connected: the plugin's requests count as messages. One that only sends
/// PINGs is closed at its first PING past the timeout. One that sends nothing at all stays (CARTA
/// never looks at it).
pub fn check_idle_timeout(host: &Target, seconds: u64) -> Result<()> {
    let timeout = Duration::from_secs(seconds);
    let mut active = host.connect()?;
    active.expect("FileList")?;
    let mut pinging = host.connect()?;
    pinging.expect("FileList")?;
    let pinging_since = Instant::now();
    let mut silent = host.connect()?;
    silent.expect("FileList")?;
    let dropped = |client: &str, started: Instant| {
        format!("{client} was dropped after {:.1} s", started.elapsed().as_secs_f64())
    };
    let pong = |client: &mut crate::Client| -> Result<bool> {
        client.send_text("PING")?;
        Ok(client.receive_text()? == "PONG")
    };

    let started = Instant::now();
    let mut request_id = 100;
    let mut pinging_closed_after = None;
    while started.elapsed() < 2 * timeout + Duration::from_secs(1) {
        std::thread::sleep(Duration::from_millis(500));
        request_id += 1;
        active
            .send(&json!({"type": "FileList", "request_id": request_id}))
            .with_context(|| dropped("a 3-D-only client", started))?;
        let reply =
            active.expect("FileList").with_context(|| dropped("a 3-D-only client", started))?;
        ensure!(reply.json["request_id"] == request_id, "{:.200}", reply.json);
        ensure!(
            pong(&mut active).with_context(|| dropped("a 3-D-only client", started))?,
            "PING not answered PONG"
        );
        if pinging_closed_after.is_none() && !pong(&mut pinging).unwrap_or(false) {
            pinging_closed_after = Some(pinging_since.elapsed());
        }
    }
    let after = pinging_closed_after.with_context(|| {
        format!("a client sending only PINGs was never dropped (timeout {seconds} s)")
    })?;
    ensure!(
        after >= timeout && after <= timeout + Duration::from_secs(2),
        "a client sending only PINGs was dropped after {:.1} s (timeout {seconds} s)",
        after.as_secs_f64()
    );
    // Silent all along, past twice the timeout: still served.
    silent.send(&json!({"type": "FileList", "request_id": 7}))?;
    let reply =
        silent.expect("FileList").with_context(|| dropped("a silent client", pinging_since))?;
    ensure!(reply.json["request_id"] == 7, "{:.200}", reply.json);
    active.close();
    silent.close();
    Ok(())
}

/// Files over HTTP on a loopback port, found by `lookup` (the URL's path, query stripped →
/// MIME type and bytes): the web assets for the CARTA-shaped page (what `cvol serve` answers GET
/// with; the CARTA-shaped host serves no pages, as CARTA's backend does not), a built app for
/// the widget check.
pub(crate) struct PageServer {
    pub(crate) port: u16,
}

impl PageServer {
    pub(crate) fn start(
        lookup: impl Fn(&str) -> Option<(String, Vec<u8>)> + Send + Sync + 'static,
    ) -> Result<PageServer> {
        use std::io::{BufRead, BufReader, Write};
        let listener = std::net::TcpListener::bind("127.0.0.1:0")?;
        let port = listener.local_addr()?.port();
        let lookup = std::sync::Arc::new(lookup);
        std::thread::spawn(move || {
            for stream in listener.incoming().flatten() {
                let lookup = lookup.clone();
                std::thread::spawn(move || {
                    let mut reader = BufReader::new(&stream);
                    let mut line = String::new();
                    if reader.read_line(&mut line).is_err() {
                        return;
                    }
                    let path = line.split_whitespace().nth(1).unwrap_or("/");
                    let path = path.split('?').next().unwrap_or(path);
                    let mut writer = &stream;
                    let _ = match lookup(path) {
                        Some((mime, bytes)) => write!(
                            writer,
                            "HTTP/1.1 200 OK\r\nContent-Type: {mime}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
                            bytes.len()
                        )
                        .and_then(|()| writer.write_all(&bytes)),
                        None => write!(writer, "HTTP/1.1 404 Not Found\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"),
                    };
                });
            }
        });
        Ok(PageServer { port })
    }

    /// The web assets `cvol serve` embeds.
    fn assets() -> Result<PageServer> {
        PageServer::start(|path| web::asset(path).map(|a| (a.mime.to_string(), a.bytes.to_vec())))
    }
}

/// A drag of 80 × 30 pixels from (`x`, `y`) in ten moves, as a hand orbits the view.
pub(crate) fn drag_across(browser: &mut Browser, x: f64, y: f64) -> Result<()> {
    browser.mouse("mousePressed", x, y)?;
    for step in 1..=10 {
        browser.mouse("mouseMoved", x + 8.0 * step as f64, y + 3.0 * step as f64)?;
        std::thread::sleep(Duration::from_millis(30));
    }
    browser.mouse("mouseReleased", x + 80.0, y + 30.0)?;
    Ok(())
}

/// The session URL of `host` as a query parameter's value.
pub(crate) fn backend_parameter(host: &Target) -> String {
    host.session_url()
        .bytes()
        .map(|b| match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'.' | b'_' | b'~' => {
                (b as char).to_string()
            }
            _ => format!("%{b:02X}"),
        })
        .collect()
}

/// A CARTA-shaped frontend page in Chromium (`crates/web/assets/carta.html`): on one socket to
/// the host it registers (REGISTER_VIEWER → ACK 18), opens a CASA image with OPEN_FILE under a
/// file id it picks and shows its 3-D view through the library (`CvolClient.attach`, the proxy
/// renderer, the hybrid policy): the proxy drawn, a drag sends one Image request, the still
/// shown, no console error, and no frame reaches the wrong decoder.
pub fn check_carta_page(host: &Target, data: &Path) -> Result<()> {
    write_casa_image(data, RADIO, RADIO_CASA)?;
    write_miriad_image(data, RADIO, RADIO_MIRIAD)?;
    let server = PageServer::assets()?;
    let mut browser = Browser::launch()?;
    let backend = backend_parameter(host);
    let url = format!(
        "http://127.0.0.1:{}/carta.html?backend={backend}&file={RADIO_CASA}&fileId=7",
        server.port
    );
    browser.navigate(&url)?;
    let wait = Duration::from_secs(60);
    browser.wait_for(
        "window.cartaPage && (window.cartaPage.ready || window.cartaPage.errors.length > 0)",
        wait,
    )?;
    let facts = |browser: &mut Browser| -> Result<serde_json::Value> {
        Ok(browser.evaluate(
            "(({cartaEvents, pluginFramesInCartaDecoder, cartaFramesClaimed, openFileAck, proxyFrames, stillsShown, errors, view, levels}) => \
             ({cartaEvents, pluginFramesInCartaDecoder, cartaFramesClaimed, openFileAck, proxyFrames, stillsShown, errors, levels, \
               asked: view ? view.state.imageRequests : null, camera: view ? view.camera : null}))(window.cartaPage)",
        )?)
    };
    // The view's first still after the pause that follows its first level.
    browser.wait_for(
        "window.cartaPage.stillsShown >= 1 || window.cartaPage.errors.length > 0",
        wait,
    )?;
    let before = facts(&mut browser)?;
    ensure!(before["errors"] == json!([]), "the page failed: {before}");
    let events = before["cartaEvents"].as_array().context("cartaEvents")?;
    ensure!(
        events.contains(&json!(18)) && events.contains(&json!(21)),
        "CARTA's acks not seen: {before}"
    );
    ensure!(before["openFileAck"]["success"] == true, "OPEN_FILE_ACK: {before}");
    ensure!(before["proxyFrames"].as_u64() >= Some(1), "no proxy frame: {before}");
    ensure!(
        before["levels"].as_array().is_some_and(|levels| !levels.is_empty()),
        "the level loader showed no level: {before}"
    );
    ensure!(
        before["asked"] == 1 && before["stillsShown"] == 1,
        "one still of the opened view, before any input: {before}"
    );
    // A drag across the canvas, then the pause.
    drag_across(&mut browser, 320.0, 240.0)?;
    browser.wait_for(
        "window.cartaPage.stillsShown >= 2 || window.cartaPage.errors.length > 0",
        wait,
    )?;
    std::thread::sleep(Duration::from_millis(600));
    let after = facts(&mut browser)?;
    ensure!(after["errors"] == json!([]), "the page failed: {after}");
    ensure!(after["asked"] == 2, "a drag should send one Image request: {after}");
    ensure!(after["stillsShown"] == 2, "the still is not shown: {after}");
    ensure!(after["camera"] != before["camera"], "the drag did not turn the camera: {after}");
    ensure!(
        after["proxyFrames"].as_u64() > before["proxyFrames"].as_u64(),
        "the drag drew no proxy frame: {after}"
    );
    ensure!(
        after["pluginFramesInCartaDecoder"] == 0,
        "plugin frames reached the page's CARTA decoder: {after}"
    );
    ensure!(after["cartaFramesClaimed"] == 0, "the plugin's client claimed CARTA frames: {after}");
    ensure!(browser.errors.is_empty(), "console errors: {:?}", browser.errors);
    Ok(())
}
