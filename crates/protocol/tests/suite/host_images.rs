//! Images a host opened and registered under its file ids (CARTA's OPEN_FILE): requests that
//! name `file_id` are served from the host's reads exactly as the same cube read by the plugin
//! from its file; ids never opened, closed, reused or out of range, and a failing host, are
//! refused with an Error naming the id, and the session goes on.

use crate::common;

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use common::{parts, Harness};
use cube::{HostImage, HostImageInfo, MemoryImage, Region};
use serde_json::{json, Value};

const SHAPE: cube::Shape3 = cube::Shape3 { x: 150, y: 77, z: 70 };

/// The harness's cube (`cube.fits`) as an image a host holds.
fn same_as_file() -> MemoryImage {
    let spec = cube::synthetic::CubeSpec::radio(SHAPE, 11);
    MemoryImage::new("cube (host)", spec.to_array(), &spec.header_cards())
}

fn image_request(id: u64, file_id: Option<i64>) -> Value {
    let mut request = json!({
        "type": "Image", "request_id": id, "width": 96, "height": 64, "format": "png",
        "camera": {"position": [400, 38, 35], "focal_point": [74.5, 38, 34.5], "view_up": [0, 0, 1],
                   "view_angle": 30},
        "transfer_function": {"colors": [[0, 1, 1, 1]], "opacity": [[-1, 0.0], [8, 0.8]]}
    });
    if let Some(file_id) = file_id {
        request["file_id"] = json!(file_id);
    }
    request
}

fn volume_request(file_id: Option<i64>) -> Value {
    let mut request = json!({"type": "Volume", "level": {"xy": 2, "z": 2}, "binary": true,
                             "codec": {"mode": "accuracy_sigma", "value": 0.5}});
    if let Some(file_id) = file_id {
        request["file_id"] = json!(file_id);
    }
    request
}

/// Each brick's payload, by id.
fn bricks(frames: &[(Value, Vec<u8>)]) -> Vec<(u64, Vec<u8>)> {
    let mut out: Vec<(u64, Vec<u8>)> = frames
        .iter()
        .filter(|(h, _)| h["type"] == "Volume")
        .map(|(h, payload)| (h["brick"].as_u64().unwrap(), payload.clone()))
        .collect();
    out.sort();
    out
}

fn without_names(mut reply: Value) -> Value {
    for field in ["file", "file_id", "format", "request_id"] {
        reply.as_object_mut().unwrap().remove(field);
    }
    reply
}

#[test]
fn an_image_by_file_id_is_served_as_its_file_is() {
    let mut harness = Harness::with_renderer(SHAPE, render::RendererChoice::Cpu);
    let from_file = harness.reply(json!({"type": "FileSelect", "file": "cube.fits"}));
    let file_volume = bricks(&harness.reply(volume_request(None)));
    let file_image = harness.reply(image_request(1, None)).pop().unwrap();

    harness.session.register_image(3, Arc::new(same_as_file())).unwrap();
    let from_host = harness.reply(json!({"type": "FileSelect", "file_id": 3, "request_id": 7}));
    let (dimensions, _) = &from_host[0];
    assert_eq!(dimensions["type"], "BigFileDimensions", "{dimensions}");
    assert_eq!(
        (dimensions["file_id"].as_i64(), dimensions["format"].as_str()),
        (Some(3), Some("host"))
    );
    assert_eq!(dimensions["file"], "cube (host)");
    assert_eq!(without_names(dimensions.clone()), without_names(from_file[0].0.clone()));

    let host_volume = bricks(&harness.reply(volume_request(Some(3))));
    assert!(!host_volume.is_empty());
    assert_eq!(host_volume, file_volume, "the bricks differ from the file's");
    let host_image = harness.reply(image_request(2, Some(3))).pop().unwrap();
    assert_eq!(host_image.0["type"], "Image", "{}", host_image.0);
    assert_eq!(host_image.1, file_image.1, "the still differs from the file's");

    let status = harness.reply(json!({"type": "FileStatus", "file_id": 3})).pop().unwrap().0;
    assert_eq!(
        (status["type"].as_str(), status["exact"].as_bool()),
        (Some("FileStatus"), Some(true))
    );
    assert_eq!(status["file_id"], 3);
}

#[test]
fn ids_never_opened_unselected_closed_or_out_of_range_are_refused() {
    let mut harness = Harness::new(SHAPE);
    let error = |harness: &mut Harness, request: Value| {
        let (reply, _) = harness.reply(request.clone()).pop().unwrap();
        assert_eq!(reply["type"], "Error", "{request} was accepted: {reply}");
        (
            reply["code"].as_str().unwrap().to_string(),
            reply["message"].as_str().unwrap().to_string(),
        )
    };
    let (code, message) = error(&mut harness, volume_request(Some(9)));
    assert_eq!(code, "unknown_file");
    assert!(message.contains("file_id 9"), "{message}");
    for bad in [json!(-1), json!(1u64 << 40), json!("3"), json!(1.5)] {
        let (code, message) = error(&mut harness, json!({"type": "FileSelect", "file_id": bad}));
        assert_eq!(code, "bad_field", "{bad}: {message}");
        let mut image = image_request(1, None);
        image["file_id"] = bad.clone();
        assert_eq!(error(&mut harness, image).0, "bad_field", "{bad}");
    }
    assert!(harness.session.register_image(-4, Arc::new(same_as_file())).is_err());

    harness.session.register_image(3, Arc::new(same_as_file())).unwrap();
    let (code, message) = error(&mut harness, image_request(1, Some(3)));
    assert_eq!(code, "no_file_selected");
    assert!(message.contains("file_id 3") && message.contains("FileSelect"), "{message}");
    let (code, _) =
        error(&mut harness, json!({"type": "FileSelect", "file_id": 3, "file": "cube.fits"}));
    assert_eq!(code, "bad_field");
    let (code, _) = error(&mut harness, json!({"type": "FileSelect"}));
    assert_eq!(code, "bad_field");

    let reply = harness.reply(json!({"type": "FileSelect", "file_id": 3})).pop().unwrap().0;
    assert_eq!(reply["type"], "BigFileDimensions");
    assert!(harness.session.release_image(3));
    assert!(!harness.session.release_image(3), "released twice");
    for request in [volume_request(Some(3)), image_request(2, Some(3))] {
        let (code, message) = error(&mut harness, request);
        assert_eq!(code, "unknown_file");
        assert!(message.contains("file_id 3"), "{message}");
    }
    // It was the session's selection too: requests without an id lose it as well.
    assert_eq!(error(&mut harness, volume_request(None)).0, "no_file_selected");
    // The session goes on.
    let listing = harness.reply(json!({"type": "FileList"})).pop().unwrap().0;
    assert_eq!(listing["type"], "FileList");
}

/// A host image whose reads can be slowed, made to fail, and counted.
struct Controlled {
    image: MemoryImage,
    reads: AtomicUsize,
    slow: AtomicBool,
    failing: AtomicBool,
}

impl HostImage for Controlled {
    fn info(&self) -> HostImageInfo {
        self.image.info()
    }
    fn read(&self, region: &Region, out: &mut [f32]) -> Result<(), String> {
        self.reads.fetch_add(1, Ordering::SeqCst);
        if self.failing.load(Ordering::SeqCst) {
            return Err("the image's table is locked by another process".into());
        }
        if self.slow.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(20));
        }
        self.image.read(region, out)
    }
}

fn controlled() -> Arc<Controlled> {
    Arc::new(Controlled {
        image: same_as_file(),
        reads: AtomicUsize::new(0),
        slow: AtomicBool::new(false),
        failing: AtomicBool::new(false),
    })
}

#[test]
fn a_failing_host_read_is_an_error_naming_the_id() {
    let mut harness = Harness::new(SHAPE);
    let image = controlled();
    image.failing.store(true, Ordering::SeqCst);
    harness.session.register_image(5, image.clone()).unwrap();
    let (reply, _) = harness.reply(json!({"type": "FileSelect", "file_id": 5})).pop().unwrap();
    assert_eq!((reply["type"].as_str(), reply["code"].as_str()), (Some("Error"), Some("bad_file")));
    let message = reply["message"].as_str().unwrap();
    assert!(message.contains("file_id 5") && message.contains("table is locked"), "{message}");
    // Once the host reads again, the same id works.
    image.failing.store(false, Ordering::SeqCst);
    let (reply, _) = harness.reply(json!({"type": "FileSelect", "file_id": 5})).pop().unwrap();
    assert_eq!(reply["type"], "BigFileDimensions", "{reply}");
}

/// What the service keeps of each image, in bytes (bricks and the renderer's volumes).
fn kept(harness: &Harness, cubes: &[&Arc<cube::Cube>]) -> Vec<u64> {
    cubes.iter().map(|cube| harness.service.cached_bytes_of(cube)).collect()
}

#[test]
fn a_released_image_leaves_nothing_in_the_caches_and_the_others_stay() {
    let mut harness = Harness::with_renderer(SHAPE, render::RendererChoice::Cpu);
    for file_id in [3, 4] {
        harness.session.register_image(file_id, Arc::new(same_as_file())).unwrap();
    }
    let cubes: Vec<Arc<cube::Cube>> =
        [3, 4].map(|id| harness.session.registered_cube(id).unwrap()).into();
    let (a, b) = (&cubes[0], &cubes[1]);
    for file_id in [3, 4] {
        let mut volume = volume_request(Some(file_id));
        volume["level"] = json!({"xy": 1, "z": 1});
        harness.reply(json!({"type": "FileSelect", "file_id": file_id}));
        assert!(!bricks(&harness.reply(volume)).is_empty());
        let (still, _) = harness.reply(image_request(9, Some(file_id))).pop().unwrap();
        assert_eq!(still["type"], "Image", "{still}");
    }
    let before = kept(&harness, &[a, b]);
    let brick_bytes = |cube: &cube::Cube| cube.cached_bytes(harness.service.brick_cache()) as u64;
    assert!(before.iter().all(|&bytes| bytes > 0), "nothing kept to drop: {before:?}");
    assert!(before[0] > brick_bytes(a), "no rendered volume kept of the image: {before:?}");

    // CLOSE_FILE of 3: every byte of it goes, none of 4's.
    assert!(harness.session.release_image(3));
    assert_eq!(kept(&harness, &[a, b]), vec![0, before[1]]);
    assert_eq!(harness.service.brick_cache().held_bytes() as u64, brick_bytes(b));
    // Released twice: nothing more happens.
    assert!(!harness.session.release_image(3));
    assert_eq!(kept(&harness, &[a, b]), vec![0, before[1]]);
    // 4 is still served from what was kept: the still reads nothing again.
    let (still, _) = harness.reply(image_request(10, Some(4))).pop().unwrap();
    assert_eq!(
        (still["type"].as_str(), still["timings"]["read_ms"].as_f64()),
        (Some("Image"), Some(0.0))
    );

    // The session's close drops the rest.
    harness.session.close();
    assert_eq!(kept(&harness, &[a, b]), vec![0, 0]);
    assert_eq!(harness.service.brick_cache().held_bytes(), 0);
}

#[test]
fn an_image_released_while_its_still_is_drawn_keeps_nothing() {
    let mut harness = Harness::with_renderer(SHAPE, render::RendererChoice::Cpu);
    let image = controlled();
    harness.session.register_image(6, image.clone()).unwrap();
    let cube = harness.session.registered_cube(6).unwrap();
    harness.reply(json!({"type": "FileSelect", "file_id": 6}));
    // Slow reads: the release lands while the still's volume is read.
    image.slow.store(true, Ordering::SeqCst);
    let still = image_request(11, Some(6));
    let reads = image.reads.load(Ordering::SeqCst);
    harness.session.on_message(still.to_string().as_bytes(), false);
    let started = Instant::now();
    while image.reads.load(Ordering::SeqCst) == reads {
        assert!(started.elapsed() < Duration::from_secs(30), "the still never read");
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(harness.session.release_image(6));
    let started = Instant::now();
    while harness.sink.messages.lock().unwrap().iter().all(|m| parts(m).0["request_id"] != 11) {
        assert!(started.elapsed() < Duration::from_secs(30), "the still never ended");
        std::thread::sleep(Duration::from_millis(5));
    }
    harness.service.shutdown(Duration::from_secs(10));
    assert_eq!(harness.service.cached_bytes_of(&cube), 0);
}

#[test]
fn an_image_closed_while_its_stream_runs_is_not_read_afterwards() {
    let mut harness = Harness::new(SHAPE);
    let image = controlled();
    harness.session.register_image(8, image.clone()).unwrap();
    let (reply, _) = harness.reply(json!({"type": "FileSelect", "file_id": 8})).pop().unwrap();
    assert_eq!(reply["type"], "BigFileDimensions");
    // The full level, brick by brick from slow host reads.
    image.slow.store(true, Ordering::SeqCst);
    let mut request = volume_request(Some(8));
    request["level"] = json!({"xy": 1, "z": 1});
    harness.session.on_message(request.to_string().as_bytes(), false);
    let started = Instant::now();
    while image.reads.load(Ordering::SeqCst) < 3 {
        assert!(started.elapsed() < Duration::from_secs(30), "the stream never read");
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(harness.session.release_image(8));
    let reads_at_release = image.reads.load(Ordering::SeqCst);
    // The stream ends with an Error naming the id; at most the reads already under way finish.
    let started = Instant::now();
    let last = loop {
        let messages = harness.sink.messages.lock().unwrap().clone();
        for message in &messages {
            harness.session.on_sent(message.bytes.len(), 0);
        }
        if let Some(last) = messages.last().map(|m| parts(m).0) {
            if last["type"] != "Volume" && last["type"] != "BigFileDimensions" {
                break last;
            }
        }
        assert!(started.elapsed() < Duration::from_secs(30), "the stream did not end");
        std::thread::sleep(Duration::from_millis(5));
    };
    assert_eq!(last["type"], "Error", "{last}");
    let message = last["message"].as_str().unwrap();
    assert!(message.contains("file_id 8") && message.contains("closed"), "{message}");
    let workers = 2;
    assert!(
        image.reads.load(Ordering::SeqCst) <= reads_at_release + workers,
        "the closed image was read {} more times",
        image.reads.load(Ordering::SeqCst) - reads_at_release
    );
}

#[test]
fn a_blank_image_is_described_streamed_and_drawn_without_error() {
    // An image with no finite voxel (a moment map of an empty region, a fully masked cube).
    let mut harness = Harness::with_renderer(SHAPE, render::RendererChoice::Cpu);
    let blank = ndarray::Array3::<f32>::from_elem((9, 20, 33), f32::NAN);
    harness
        .session
        .register_image(5, Arc::new(MemoryImage::new("blank (host)", blank, &[])))
        .unwrap();
    let reply = harness.reply(json!({"type": "FileSelect", "file_id": 5})).pop().unwrap().0;
    assert_eq!(reply["type"], "BigFileDimensions", "{reply}");
    assert_eq!(reply["statistics"]["nan_count"], 33 * 20 * 9);
    assert_eq!(reply["statistics"]["finite_count"], 0);
    assert!(reply["statistics"]["noise_sigma"].is_null(), "{}", reply["statistics"]);
    let stream = harness
        .reply(json!({"type": "Volume", "file_id": 5, "level": reply["coarsest"], "binary": true}));
    let (done, _) = stream.last().unwrap();
    assert_eq!(done["type"], "VolumeDone", "{done}");
    let mut decoder = codec::Decoder::new();
    for (header, payload) in stream.iter().filter(|(h, _)| h["type"] == "Volume") {
        let brick = decoder.decode(payload).unwrap();
        assert!(
            brick.values.iter().all(|v| v.is_nan()),
            "brick {}: a blank came back finite",
            header["brick"]
        );
    }
    let mut still = image_request(6, Some(5));
    still["camera"] = json!({"position": [16, -60, 4], "focal_point": [16, 9.5, 4], "view_up": [0, 0, 1], "view_angle": 30});
    let (image, _) = harness.reply(still).pop().unwrap();
    assert_eq!(image["type"], "Image", "{image}");
}

/// Configured so that every image counts as big and its estimate reads `planes` planes.
fn every_image_big(planes: usize) -> impl FnOnce(&mut protocol::Config) {
    move |config: &mut protocol::Config| {
        config.estimate_above_bytes = 0;
        config.estimate_sample_bytes = SHAPE.x * SHAPE.y * 4 * planes;
    }
}

/// FileStatus of `file_id` (else of the selection) until its statistics are exact.
fn wait_for_exact(harness: &mut Harness, file_id: Option<i64>) -> Value {
    let started = Instant::now();
    loop {
        let mut request = json!({"type": "FileStatus"});
        if let Some(file_id) = file_id {
            request["file_id"] = json!(file_id);
        }
        let status = harness.reply(request).pop().unwrap().0;
        assert_eq!(status["type"], "FileStatus", "{status}");
        assert!(status["error"].is_null(), "{status}");
        if status["exact"] == true {
            return status;
        }
        assert!(started.elapsed() < Duration::from_secs(60), "no exact statistics: {status}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_big_host_image_opens_with_estimates_then_turns_exact() {
    let mut harness = Harness::with_config(SHAPE, every_image_big(7));
    // The file too is big here: its exact numbers once its own pass is done.
    harness.reply(json!({"type": "FileSelect", "file": "cube.fits"}));
    let file_statistics = wait_for_exact(&mut harness, None)["statistics"].clone();
    let image = controlled();
    harness.session.register_image(4, image.clone()).unwrap();
    // Slow reads: the pass is still under way when the estimates are looked at.
    image.slow.store(true, Ordering::SeqCst);
    let started = Instant::now();
    let reply = harness.reply(json!({"type": "FileSelect", "file_id": 4})).pop().unwrap().0;
    let answered = started.elapsed();
    assert_eq!(reply["type"], "BigFileDimensions", "{reply}");
    let estimated = &reply["statistics"]["estimated"];
    assert_eq!(
        (estimated["planes"].as_u64(), estimated["of_planes"].as_u64()),
        (Some(7), Some(70))
    );
    assert_eq!(reply["levels"].as_array().unwrap().last().unwrap()["approximate"], true);
    let reads_at_reply = image.reads.load(Ordering::SeqCst);
    println!("FileSelect answered in {answered:?} after {reads_at_reply} host reads");
    let status = harness.reply(json!({"type": "FileStatus", "file_id": 4})).pop().unwrap().0;
    assert_eq!(status["exact"], false, "{status}");
    assert!(status["progress"].as_f64().unwrap() < 1.0, "{status}");

    image.slow.store(false, Ordering::SeqCst);
    let status = wait_for_exact(&mut harness, Some(4));
    assert!(status["statistics"]["estimated"].is_null(), "{status}");
    assert!(status["levels"].as_array().unwrap().iter().all(|l| l["approximate"] == false));
    // The exact numbers are the file's, read by the plugin itself.
    for field in ["finite_count", "nan_count", "min", "max", "noise_sigma", "histogram"] {
        assert_eq!(status["statistics"][field], file_statistics[field], "{field}");
    }
    // A new FileSelect of the same id is exact at once, and starts no second pass.
    let reads_done = image.reads.load(Ordering::SeqCst);
    let again = harness.reply(json!({"type": "FileSelect", "file_id": 4})).pop().unwrap().0;
    assert!(again["statistics"]["estimated"].is_null(), "{again}");
    assert_eq!(image.reads.load(Ordering::SeqCst), reads_done, "the image was read again");
}

#[test]
fn a_big_host_image_released_during_its_pass_is_not_read_afterwards() {
    let mut harness = Harness::with_config(SHAPE, every_image_big(3));
    let image = controlled();
    harness.session.register_image(6, image.clone()).unwrap();
    image.slow.store(true, Ordering::SeqCst);
    let reply = harness.reply(json!({"type": "FileSelect", "file_id": 6})).pop().unwrap().0;
    assert_eq!(reply["type"], "BigFileDimensions", "{reply}");
    assert!(harness.session.release_image(6));
    let reads_at_release = image.reads.load(Ordering::SeqCst);
    std::thread::sleep(Duration::from_millis(300));
    // The read under way at the release may finish; none starts after it.
    assert!(
        image.reads.load(Ordering::SeqCst) <= reads_at_release + 1,
        "the released image was read {} more times",
        image.reads.load(Ordering::SeqCst) - reads_at_release
    );
    let (status, _) = harness.reply(json!({"type": "FileStatus", "file_id": 6})).pop().unwrap();
    assert_eq!(status["code"], "unknown_file", "{status}");
    // The same id names the next image the host opens, from the start.
    harness.session.register_image(6, controlled()).unwrap();
    let reply = harness.reply(json!({"type": "FileSelect", "file_id": 6})).pop().unwrap().0;
    assert_eq!(reply["type"], "BigFileDimensions", "{reply}");
}
