//! Faults inside the service: a handler that panics (injected through the test-only hook on
//! [`Service`]) and a served file whose header lies about its size. Each is answered with an
//! Error, and the session answers what comes after.

use std::sync::Arc;

use parking_lot::Mutex;
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use crate::{Config, Outbound, Service, Session, Sink};

#[derive(Default)]
struct Replies(Mutex<Vec<Outbound>>);

impl Sink for Replies {
    fn send(&self, message: Outbound) {
        self.0.lock().push(message);
    }
}

impl Replies {
    /// Waits for the next reply after the first `seen` and returns its JSON (a binary frame's
    /// header).
    fn next(&self, seen: &mut usize) -> Value {
        let started = Instant::now();
        loop {
            if let Some(message) = self.0.lock().get(*seen) {
                *seen += 1;
                return if message.binary {
                    crate::split_binary_frame(&message.bytes).unwrap().0
                } else {
                    serde_json::from_slice(&message.bytes).unwrap()
                };
            }
            assert!(started.elapsed() < Duration::from_secs(60), "no reply after {seen} replies");
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Reports everything handed over so far as written (a host with a fast socket).
    fn written(&self, session: &Arc<Session>) {
        for message in self.0.lock().iter() {
            session.on_sent(message.bytes.len(), 0);
        }
    }
}

fn service() -> (tempfile::TempDir, Arc<Service>) {
    let dir = tempfile::tempdir().unwrap();
    cube::synthetic::CubeSpec::radio(cube::Shape3::new(70, 66, 20), 4)
        .write_fits(&dir.path().join("cube.fits"), cube::fits_writer::FitsSpec::float32(vec![]))
        .unwrap();
    let mut config = Config::new(dir.path());
    config.worker_threads = 2;
    (dir, Service::new(config).unwrap())
}

fn send(session: &Arc<Session>, request: Value) {
    session.on_message(request.to_string().as_bytes(), false);
}

/// The request of each type, with `id`.
fn request_of(kind: &str, id: u64) -> Value {
    match kind {
        "FileList" => json!({"type": "FileList", "request_id": id}),
        "FileSelect" => json!({"type": "FileSelect", "request_id": id, "file": "cube.fits"}),
        "Volume" => {
            json!({"type": "Volume", "request_id": id, "budget_voxels": 100000, "binary": true})
        }
        _ => json!({
            "type": "Image", "request_id": id, "width": 64, "height": 48, "binary": true,
            "camera": {"position": [200, -150, 120], "focal_point": [35, 33, 10], "view_up": [0, 0, 1], "view_angle": 30},
            "transfer_function": {"colors": [[0, 0, 0, 1], [10, 1, 1, 1]], "opacity": [[1, 0], [10, 0.8]]}
        }),
    }
}

/// The reply that ends a request of each type.
fn final_reply(kind: &str) -> &'static str {
    match kind {
        "FileList" => "FileList",
        "FileSelect" => "BigFileDimensions",
        "Volume" => "VolumeDone",
        _ => "Image",
    }
}

/// Reads replies until the one that ends request `id`, and returns it.
fn final_reply_to(replies: &Replies, session: &Arc<Session>, seen: &mut usize, id: u64) -> Value {
    loop {
        replies.written(session);
        let reply = replies.next(seen);
        let ends = matches!(
            reply["type"].as_str(),
            Some("Error" | "FileList" | "BigFileDimensions" | "VolumeDone" | "Image")
        );
        if ends && reply["request_id"] == id {
            return reply;
        }
    }
}

#[test]
fn a_panicking_handler_is_answered_with_an_internal_error_and_the_lanes_go_on() {
    let (_dir, service) = service();
    let replies = Arc::new(Replies::default());
    let session = Session::open(&service, replies.clone());
    let mut seen = 0;
    assert_eq!(replies.next(&mut seen)["type"], "FileList", "the root's listing on connect");
    let mut id = 0;
    for kind in ["FileList", "FileSelect", "Volume", "Image"] {
        *service.panic_in.lock() = Some(kind);
        id += 1;
        send(&session, request_of(kind, id));
        let reply = final_reply_to(&replies, &session, &mut seen, id);
        assert_eq!(reply["type"], "Error", "{kind}: {reply}");
        assert_eq!(reply["code"], "internal", "{kind}: {reply}");
        assert_eq!(reply["request_type"], kind, "{kind}: {reply}");
        let message = reply["message"].as_str().unwrap();
        assert!(message.contains(&format!("injected into the {kind} handler")), "{message}");
        *service.panic_in.lock() = None;
        // The same lane answers the same request once the fault is gone, and so does the
        // other lane.
        for kind_after in [kind, "FileList", "FileSelect", "Image"] {
            id += 1;
            send(&session, request_of(kind_after, id));
            let reply = final_reply_to(&replies, &session, &mut seen, id);
            assert_eq!(reply["type"], final_reply(kind_after), "after a panic in {kind}: {reply}");
        }
    }
}

#[test]
fn a_header_that_lies_about_its_size_is_refused_and_the_session_goes_on() {
    let (dir, service) = service();
    let mut block = String::new();
    for card in [
        "SIMPLE  =                    T",
        "BITPIX  =                  -64",
        "NAXIS   =                    3",
        "NAXIS1  =        1099511627776",
        "NAXIS2  =        1099511627776",
        "NAXIS3  =        1099511627776",
        "END",
    ] {
        block.push_str(&format!("{card:<80}"));
    }
    let mut bytes = format!("{block:<2880}").into_bytes();
    bytes.resize(5760, 0);
    std::fs::write(dir.path().join("huge.fits"), bytes).unwrap();

    let replies = Arc::new(Replies::default());
    let session = Session::open(&service, replies.clone());
    let mut seen = 0;
    replies.next(&mut seen);
    send(&session, json!({"type": "FileSelect", "request_id": 1, "file": "huge.fits"}));
    let reply = final_reply_to(&replies, &session, &mut seen, 1);
    assert_eq!(reply["type"], "Error", "{reply}");
    assert_eq!(reply["code"], "bad_file", "{reply}");
    let message = reply["message"].as_str().unwrap();
    assert!(message.contains("huge.fits") && message.contains("2^64"), "{message}");
    send(&session, json!({"type": "FileList", "request_id": 2}));
    assert_eq!(final_reply_to(&replies, &session, &mut seen, 2)["type"], "FileList");
    send(&session, request_of("FileSelect", 3));
    assert_eq!(final_reply_to(&replies, &session, &mut seen, 3)["type"], "BigFileDimensions");
}
