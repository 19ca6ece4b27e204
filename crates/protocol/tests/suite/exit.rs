//! `prepare_for_exit` as CARTA's exit path uses it: from a signal handler, with a brick stream,
//! a frame and a host image's reads under way. In a process of its own
//! (`own_process`), because the call is for good: no worker of that process runs a job afterwards.

use std::sync::atomic::{AtomicU8, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use protocol::{Config, Service};

use crate::common;

use common::{parts, Recorder};

/// A host image that counts its reads.
struct CountingImage {
    image: cube::MemoryImage,
    reads: AtomicUsize,
}

impl cube::HostImage for CountingImage {
    fn info(&self) -> cube::HostImageInfo {
        self.image.info()
    }
    fn read(&self, region: &cube::Region, out: &mut [f32]) -> Result<(), String> {
        self.reads.fetch_add(1, Ordering::SeqCst);
        self.image.read(region, out)
    }
}

fn has(recorder: &Recorder, kind: &str) -> bool {
    recorder.messages.lock().unwrap().iter().any(|message| parts(message).0["type"] == kind)
}

/// 0: not yet called, 1: returned true, 2: returned false.
static HANDLER_OUTCOME: AtomicU8 = AtomicU8::new(0);

extern "C" fn exit_backend(_signal: libc::c_int) {
    // What a host's handler does before `exit(0)`.
    let quiet = protocol::prepare_for_exit(Duration::from_secs(10));
    HANDLER_OUTCOME.store(if quiet { 1 } else { 2 }, Ordering::SeqCst);
}

#[test]
fn from_a_signal_handler_work_under_way_ends_and_nothing_more_is_sent() {
    crate::own_process::in_own_process(
        "exit::from_a_signal_handler_work_under_way_ends_and_nothing_more_is_sent",
        from_a_signal_handler_work_under_way_ends_and_nothing_more_is_sent_alone,
    );
}

fn from_a_signal_handler_work_under_way_ends_and_nothing_more_is_sent_alone() {
    let dir = tempfile::tempdir().unwrap();
    cube::synthetic::CubeSpec::radio(cube::Shape3::new(300, 260, 120), 4)
        .write_fits(&dir.path().join("cube.fits"), cube::fits_writer::FitsSpec::float32(vec![]))
        .unwrap();
    let mut config = Config::new(dir.path());
    config.worker_threads = 2;
    let service = Service::new(config).unwrap();
    let sink = Arc::new(Recorder::default());
    let session = protocol::Session::open(&service, sink.clone());
    let send = |json: serde_json::Value| session.on_message(json.to_string().as_bytes(), false);
    send(serde_json::json!({"type": "FileSelect", "file": "cube.fits"}));
    send(
        serde_json::json!({"type": "Volume", "level": {"xy": 1, "z": 1}, "codec": {"mode": "reversible"}, "binary": true}),
    );
    // A still of seconds (2048² at a fine step): at exit it is stopped, not waited for.
    send(serde_json::json!({
        "type": "Image", "request_id": 9, "width": 2048, "height": 2048, "binary": true, "step": 0.1,
        "camera": {"position": [800, -500, 600], "focal_point": [150, 130, 60], "view_up": [0, 0, 1], "view_angle": 30},
        "transfer_function": {"colors": [[2, 0, 0, 1], [20, 1, 1, 1]], "opacity": [[2.5, 0], [20, 0.8]]}
    }));
    // A host writing everything at once, so that the stream never waits for the window.
    let host = {
        let (sink, session) = (Arc::clone(&sink), Arc::clone(&session));
        std::thread::spawn(move || {
            let mut reported = 0;
            while HANDLER_OUTCOME.load(Ordering::SeqCst) == 0 {
                let lengths: Vec<usize> = sink.messages.lock().unwrap()[reported..]
                    .iter()
                    .map(|m| m.bytes.len())
                    .collect();
                reported += lengths.len();
                for length in lengths {
                    session.on_sent(length, 0);
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        })
    };
    let started = Instant::now();
    while !has(&sink, "Volume") {
        assert!(started.elapsed() < Duration::from_secs(60), "no brick arrived");
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(!has(&sink, "VolumeDone"), "the stream ended before the signal; make the cube larger");
    // And a host's image read over and over, as a big image's background pass reads it (no
    // worker: nothing but the exit call stops it).
    let image = Arc::new(CountingImage {
        image: {
            let spec = cube::synthetic::CubeSpec::radio(cube::Shape3::new(64, 48, 40), 2);
            cube::MemoryImage::new("host image", spec.to_array(), &spec.header_cards())
        },
        reads: AtomicUsize::new(0),
    });
    let (host_cube, _release) = cube::Cube::from_host(image.clone()).unwrap();
    let (pass_ended, pass_end) = std::sync::mpsc::channel();
    std::thread::spawn(move || loop {
        let plane = cube::Region { start: [0, 0, 7], end: [64, 48, 8] };
        if let Err(error) = host_cube.read_region(cube::Level::FULL, &plane) {
            let _ = pass_ended.send(error.to_string());
            return;
        }
    });
    // The frame under way too.
    std::thread::sleep(Duration::from_millis(300));
    assert!(image.reads.load(Ordering::SeqCst) > 0, "the host's image was never read");
    let signalled = Instant::now();

    // SAFETY: installing a handler for a signal this test owns, then raising it on this thread.
    unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = exit_backend as *const () as usize;
        libc::sigemptyset(&mut action.sa_mask);
        assert_eq!(libc::sigaction(libc::SIGUSR1, &action, std::ptr::null_mut()), 0);
        libc::raise(libc::SIGUSR1);
    }
    assert_eq!(HANDLER_OUTCOME.load(Ordering::SeqCst), 1, "work was still under way after 10 s");
    let waited = signalled.elapsed();
    assert!(
        waited < Duration::from_secs(2),
        "the exit waited {waited:?}: the frame was not stopped"
    );
    assert!(!has(&sink, "Image"), "the frame was finished and sent");
    let stopped = pass_end.recv_timeout(Duration::from_secs(5)).expect("the host's reads went on");
    assert!(stopped.contains("exiting"), "the host's reads ended with {stopped:?}");
    let reads = image.reads.load(Ordering::SeqCst);
    std::thread::sleep(Duration::from_millis(100));
    assert_eq!(
        image.reads.load(Ordering::SeqCst),
        reads,
        "the host's image was read after the exit call"
    );
    host.join().unwrap();
    let sent = sink.count();
    assert!(!has(&sink, "VolumeDone"), "the stream stopped instead of finishing");

    // Nothing more leaves, whatever arrives.
    send(serde_json::json!({"type": "FileList", "request_id": 2}));
    session.on_sent(1 << 20, 0);
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(sink.count(), sent, "a message was sent after prepare_for_exit");
    assert!(service.root().path().exists());
}
