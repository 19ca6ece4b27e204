//! The session without a transport: replies paced by what the host reports written, and work
//! that stops when the session closes.

use std::sync::Arc;
use std::time::{Duration, Instant};

use protocol::{Config, Service, Session};

use crate::common;

use common::Recorder;

impl Recorder {
    fn wait_for(&self, count: usize) {
        let started = Instant::now();
        while self.count() < count {
            assert!(started.elapsed() < Duration::from_secs(60), "only {} messages", self.count());
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// The request ids of the Image replies so far, in order.
    fn image_ids(&self) -> Vec<u64> {
        self.messages
            .lock()
            .unwrap()
            .iter()
            .filter(|m| m.binary)
            .filter_map(|m| {
                let header = protocol::split_binary_frame(&m.bytes).unwrap().0;
                (header["type"] == "Image").then(|| header["request_id"].as_u64().unwrap())
            })
            .collect()
    }

    /// Plays a host that writes everything it is given, reporting each message written, until
    /// a VolumeDone has arrived.
    fn write_until_volume_done(&self, session: &Arc<Session>) {
        let mut reported = 0;
        let started = Instant::now();
        loop {
            let lengths: Vec<usize> =
                self.messages.lock().unwrap()[reported..].iter().map(|m| m.bytes.len()).collect();
            for length in &lengths {
                session.on_sent(*length, 0);
            }
            reported += lengths.len();
            if self.kinds().iter().any(|k| k == "VolumeDone") {
                return;
            }
            assert!(started.elapsed() < Duration::from_secs(60), "the stream did not finish");
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Waits until no message has arrived for a while.
    fn settle(&self) -> usize {
        let mut last = self.count();
        loop {
            std::thread::sleep(Duration::from_millis(300));
            let now = self.count();
            if now == last {
                return now;
            }
            last = now;
        }
    }
}

fn service(window: usize) -> (tempfile::TempDir, Arc<Service>) {
    service_with(|config| config.limits.send_window_bytes = window)
}

/// A service on a folder with one cube, two workers, and `tweak` applied to its configuration.
fn service_with(tweak: impl FnOnce(&mut Config)) -> (tempfile::TempDir, Arc<Service>) {
    let dir = tempfile::tempdir().unwrap();
    cube::synthetic::CubeSpec::radio(cube::Shape3::new(150, 140, 70), 1)
        .write_fits(&dir.path().join("cube.fits"), cube::fits_writer::FitsSpec::float32(vec![]))
        .unwrap();
    let mut config = Config::new(dir.path());
    config.worker_threads = 2;
    tweak(&mut config);
    (dir, Service::new(config).unwrap())
}

/// A binary Image request of the test cube from one three-quarter view.
fn image_request(id: u64, width: u32, height: u32) -> serde_json::Value {
    serde_json::json!({
        "type": "Image", "request_id": id, "width": width, "height": height, "binary": true,
        "camera": {"position": [420, -260, 300], "focal_point": [75, 70, 35], "view_up": [0, 0, 1], "view_angle": 30},
        "transfer_function": {"colors": [[2, 0, 0, 1], [20, 1, 1, 1]], "opacity": [[2.5, 0], [20, 0.8]]}
    })
}

fn request(session: &Arc<Session>, json: serde_json::Value) {
    session.on_message(json.to_string().as_bytes(), false);
}

#[test]
fn brick_streams_wait_for_the_host_and_lose_nothing() {
    let window = 1 << 20;
    let (_dir, service) = service(window);
    let sink = Arc::new(Recorder::default());
    let session = protocol::Session::open(&service, sink.clone());
    request(&session, serde_json::json!({"type": "FileSelect", "file": "cube.fits"}));
    sink.wait_for(2);
    // Level (1, 1): 3 × 3 × 2 = 18 bricks of up to 1 MiB each, losslessly coded.
    request(
        &session,
        serde_json::json!({"type": "Volume", "level": {"xy": 1, "z": 1}, "codec": {"mode": "reversible"}, "binary": true}),
    );
    // Nothing reported written: the stream stops once the window is full.
    let held = sink.settle();
    let in_flight: usize = sink.messages.lock().unwrap()[2..].iter().map(|m| m.bytes.len()).sum();
    assert!(held > 2 && held < 2 + 18, "{held} messages before any was written");
    assert!(
        in_flight <= window + (1 << 20),
        "{in_flight} bytes handed over for a {window}-byte window"
    );
    // The host writes everything it was given; the stream resumes until done.
    sink.write_until_volume_done(&session);
    let kinds = sink.kinds();
    assert_eq!(kinds.iter().filter(|k| *k == "Volume").count(), 18, "{kinds:?}");
}

#[test]
fn a_closed_session_sends_nothing_more() {
    let (_dir, service) = service(64 << 10);
    let sink = Arc::new(Recorder::default());
    let session = protocol::Session::open(&service, sink.clone());
    request(&session, serde_json::json!({"type": "FileSelect", "file": "cube.fits"}));
    sink.wait_for(2);
    let written: usize = sink.messages.lock().unwrap().iter().map(|m| m.bytes.len()).sum();
    session.on_sent(written, 0);
    request(&session, serde_json::json!({"type": "Volume", "level": {"xy": 1, "z": 1}}));
    sink.wait_for(3);
    session.close();
    let at_close = sink.settle();
    session.on_drain(0);
    request(&session, serde_json::json!({"type": "FileList"}));
    assert_eq!(sink.settle(), at_close, "messages after close");
    assert!(!sink.kinds().contains(&"VolumeDone".to_string()));
}

/// Many sessions whose frames need different levels of the cube (so textures are uploaded while
/// other frames wait) and brick streams at once: every request is answered. A rayon task pool
/// once let a worker waiting inside the upload's parallel iterator start a queued frame that
/// wanted the frame lock the same worker held, and the whole service hung.
#[test]
fn concurrent_uploads_frames_and_streams_all_finish() {
    let (_dir, service) = service_with(|config| {
        config.worker_threads = 4;
        config.limits.send_window_bytes = 64 << 20;
        // Room for about one volume texture (the full level is 7.4 MB): nearly every frame
        // uploads (under the frame lock).
        config.gpu_texture_bytes = 8 << 20;
    });
    let sessions: Vec<(Arc<Recorder>, Arc<Session>)> = (0..12)
        .map(|_| {
            let recorder = Arc::new(Recorder::default());
            let session = protocol::Session::open(&service, recorder.clone());
            (recorder, session)
        })
        .collect();
    for (_, session) in &sessions {
        request(session, serde_json::json!({"type": "FileSelect", "file": "cube.fits"}));
        request(
            session,
            serde_json::json!({"type": "Volume", "level": {"xy": 2, "z": 2}, "binary": true}),
        );
    }
    // Rounds of frames at alternating levels; each waits for the last (latest-wins would
    // otherwise drop most of them unrendered).
    for round in 0..4 {
        for (index, (_, session)) in sessions.iter().enumerate() {
            let lod = [1.0, 2.0, 4.0, 8.0][(index + round) % 4];
            let mut image = image_request(100 + round as u64, 96, 72);
            image["lod_factor"] = lod.into();
            request(session, image);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let started = Instant::now();
    for (index, (recorder, session)) in sessions.iter().enumerate() {
        loop {
            let kinds = recorder.kinds();
            let last_image = recorder.image_ids().contains(&103);
            if last_image && kinds.iter().any(|k| k == "VolumeDone") {
                break;
            }
            let errors: Vec<String> = recorder
                .messages
                .lock()
                .unwrap()
                .iter()
                .filter(|m| !m.binary && m.bytes.starts_with(b"{\"type\":\"Error\""))
                .map(|m| String::from_utf8_lossy(&m.bytes).into_owned())
                .collect();
            assert!(errors.is_empty(), "session {index}: {errors:?}");
            assert!(
                started.elapsed() < Duration::from_secs(120),
                "session {index} is still waiting after 120 s: {kinds:?}"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        session.close();
    }
}

/// A host exits after `shutdown`: the work already queued finishes first (here a frame and a
/// stream), nothing runs after it returns, and nothing new starts.
#[test]
fn shutdown_returns_once_the_work_under_way_has_ended() {
    let (_dir, service) = service_with(|config| config.limits.send_window_bytes = 64 << 20);
    let recorder = Arc::new(Recorder::default());
    let session = protocol::Session::open(&service, recorder.clone());
    recorder.wait_for(1);
    request(&session, serde_json::json!({"type": "FileSelect", "file": "cube.fits"}));
    recorder.wait_for(2);
    request(
        &session,
        serde_json::json!({"type": "Volume", "level": {"xy": 2, "z": 2}, "binary": true}),
    );
    request(&session, image_request(5, 320, 240));
    assert!(service.shutdown(protocol::SHUTDOWN_WAIT), "the workers ended in time");
    let at_shutdown = recorder.count();
    assert_eq!(recorder.settle(), at_shutdown, "nothing was sent after shutdown returned");
    let kinds = recorder.kinds();
    assert!(kinds.iter().any(|k| k == "Image"), "the queued frame was drawn: {kinds:?}");
    assert!(kinds.iter().any(|k| k == "VolumeDone"), "the queued stream ended: {kinds:?}");
    request(&session, serde_json::json!({"type": "FileList"}));
    assert_eq!(recorder.settle(), at_shutdown, "a request after shutdown starts nothing");
}

/// A frame asked for right behind a FileSelect waits for the select, not for a brick stream
/// queued between them; and a frame asked for later is the one drawn last. (The frame lane
/// draws the latest request; before, the early frame reached it only after the stream ended,
/// replaced the later one and was drawn last: the client was left showing a stale view.)
#[test]
fn frames_behind_a_select_are_not_overtaken_by_later_ones() {
    // A window the first bricks fill: with nothing reported written the stream parks.
    let (_dir, service) = service(1 << 20);
    let recorder = Arc::new(Recorder::default());
    let session = protocol::Session::open(&service, recorder.clone());
    recorder.wait_for(1);
    let image = |id: u64| image_request(id, 64, 48);
    // All three before the select can finish: the frame queues behind it.
    request(&session, serde_json::json!({"type": "FileSelect", "file": "cube.fits"}));
    request(
        &session,
        serde_json::json!({"type": "Volume", "level": {"xy": 1, "z": 1}, "codec": {"mode": "reversible"}, "binary": true}),
    );
    request(&session, image(1));
    let image_ids = || recorder.image_ids();
    let started = Instant::now();
    while image_ids().is_empty() {
        assert!(started.elapsed() < Duration::from_secs(60), "frame 1 waits behind the stream");
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(!recorder.kinds().iter().any(|k| k == "VolumeDone"), "the stream is still parked");
    request(&session, image(2));
    while image_ids() != [1, 2] {
        assert!(started.elapsed() < Duration::from_secs(60), "frames so far: {:?}", image_ids());
        std::thread::sleep(Duration::from_millis(5));
    }
    // Let the stream finish: nothing it held back may draw an old frame after the new one.
    recorder.write_until_volume_done(&session);
    recorder.settle();
    assert_eq!(image_ids(), [1, 2]);
}
