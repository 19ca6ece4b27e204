//! What the protocol's integration tests share: a host's sink that records every message, and
//! the split of a recorded message into its JSON and payload.
#![allow(dead_code)] // each test binary uses part of it

use std::sync::Mutex;

use protocol::{Outbound, Sink};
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
