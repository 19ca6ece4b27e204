//! What the protocol's integration tests share: a host's sink that records every message, the
//! split of a recorded message into its JSON and payload, and a session over a synthetic cube.
#![allow(dead_code)] // each test binary uses part of it

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use protocol::{Config, Outbound, Service, Session, Sink};
use serde_json::Value;

/// Records every message the session sends, in order.
#[derive(Default)]
pub struct Recorder {
    pub messages: Mutex<Vec<Outbound>>,
}

impl Sink for Recorder {
    fn send(&self, message: Outbound) {
        self.messages.lock().unwrap().push(message);
    }
}

impl Recorder {
    /// Messages so far.
    pub fn count(&self) -> usize {
        self.messages.lock().unwrap().len()
    }

    /// The `type` of every message so far.
    pub fn kinds(&self) -> Vec<String> {
        let messages = self.messages.lock().unwrap();
        messages.iter().map(|m| parts(m).0["type"].as_str().unwrap().to_string()).collect()
    }
}

/// A message's JSON (a text frame whole, a binary frame's header) and its payload (empty for
/// text frames).
pub fn parts(message: &Outbound) -> (Value, &[u8]) {
    if message.binary {
        protocol::split_binary_frame(&message.bytes).unwrap()
    } else {
        (serde_json::from_slice(&message.bytes).unwrap(), &[])
    }
}

/// A session over a folder with `cube.fits` (`shape`, noise σ = 1), as a host that writes
/// everything at once.
pub struct Harness {
    pub dir: tempfile::TempDir,
    pub service: Arc<Service>,
    pub session: Arc<Session>,
    pub sink: Arc<Recorder>,
    pub path: std::path::PathBuf,
    seen: usize,
}

impl Harness {
    pub fn new(shape: cube::Shape3) -> Harness {
        Harness::with_renderer(shape, render::RendererChoice::Auto)
    }

    pub fn with_renderer(shape: cube::Shape3, renderer: render::RendererChoice) -> Harness {
        Harness::with_config(shape, |config| config.renderer = renderer)
    }

    /// As [`Harness::new`], with the service's settings changed by `configure`.
    pub fn with_config(shape: cube::Shape3, configure: impl FnOnce(&mut Config)) -> Harness {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cube.fits");
        cube::synthetic::CubeSpec::radio(shape, 11)
            .write_fits(&path, cube::fits_writer::FitsSpec::float32(vec![]))
            .unwrap();
        let mut config = Config::new(dir.path());
        config.worker_threads = 2;
        config.list_on_connect = false;
        configure(&mut config);
        let service = Service::new(config).unwrap();
        let sink = Arc::new(Recorder::default());
        let session = protocol::Session::open(&service, sink.clone());
        Harness { dir, service, session, sink, path, seen: 0 }
    }

    /// A session of `service` (already made, over the folder holding `path`).
    pub fn reusing(service: &Arc<Service>, path: &std::path::Path) -> Harness {
        let sink = Arc::new(Recorder::default());
        let session = protocol::Session::open(service, sink.clone());
        let dir = tempfile::tempdir().unwrap(); // unused: the folder belongs to another harness
        Harness {
            dir,
            service: Arc::clone(service),
            session,
            sink,
            path: path.to_path_buf(),
            seen: 0,
        }
    }

    /// Sends `request` and collects frames up to its final reply (header JSON, payload).
    pub fn reply(&mut self, request: Value) -> Vec<(Value, Vec<u8>)> {
        self.reply_until(request, |header| header["type"] != "Volume")
    }

    /// Sends `request` and collects frames up to the first that `last` says ends it.
    pub fn reply_until(
        &mut self,
        request: Value,
        last: impl Fn(&Value) -> bool,
    ) -> Vec<(Value, Vec<u8>)> {
        self.session.on_message(request.to_string().as_bytes(), false);
        self.collect_until(last)
    }

    /// Collects the frames sent from now on up to the first that `last` says ends them.
    pub fn collect_until(&mut self, last: impl Fn(&Value) -> bool) -> Vec<(Value, Vec<u8>)> {
        let started = Instant::now();
        let mut frames = Vec::new();
        loop {
            let fresh: Vec<Outbound> = self.sink.messages.lock().unwrap()[self.seen..].to_vec();
            self.seen += fresh.len();
            for message in fresh {
                self.session.on_sent(message.bytes.len(), 0);
                let (header, payload) = parts(&message);
                let payload = payload.to_vec();
                let done = last(&header);
                frames.push((header, payload));
                if done {
                    return frames;
                }
            }
            assert!(started.elapsed() < Duration::from_secs(120), "no final reply");
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    pub fn error_code(&mut self, request: Value) -> String {
        let frames = self.reply(request.clone());
        let (last, _) = frames.last().unwrap();
        assert_eq!(last["type"], "Error", "{request} was accepted: {last}");
        last["code"].as_str().unwrap().to_string()
    }
}
