//! The Rust reference client of carta-volume: a WebSocket session with a host ([`Client`], the
//! [`Frame`]s it receives, split as `docs/protocol.md` says), a host started as a process on a
//! folder and a free loopback port ([`HostProcess`]), what a process holds in memory
//! ([`resident_bytes`]) and a memory cgroup to hold it in ([`MemoryCgroup`]), and the catalogue
//! of malformed requests with the Error code each must get ([`malformed_request`]), and the
//! requests the conformance suite and the benchmarks both send ([`requests`]), and CARTA's own
//! OPEN_FILE/CLOSE_FILE messages for hosts that open images as CARTA does ([`carta`]). The
//! conformance suite, `cvol-bench` and other tools share it; [`browser`] drives a headless
//! Chromium for the browser client's tests.
//!
//! It knows the protocol's framing and request shapes, not how a host is built: no
//! uWebSockets, no C++, nothing of the handlers.

pub mod browser;
pub mod carta;
mod host;
pub mod requests;

pub use host::{resident_bytes, HostProcess, MemoryCgroup};

use std::net::TcpStream;
use std::time::Duration;

use serde_json::{json, Value};
use tungstenite::{stream::MaybeTlsStream, Message, WebSocket};

/// What went wrong talking to a host or running one.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The WebSocket could not be opened.
    #[error("connecting to {url}: {source}")]
    Connect {
        /// The URL tried.
        url: String,
        /// Why.
        source: tungstenite::Error,
    },
    /// Sending a frame failed.
    #[error("sending: {0}")]
    Send(tungstenite::Error),
    /// Receiving failed (a timeout included).
    #[error("receiving: {0}")]
    Receive(tungstenite::Error),
    /// The host closed the connection.
    #[error("the server closed the connection")]
    Closed,
    /// A frame that is not what the protocol says.
    #[error("{0}")]
    Malformed(String),
    /// Something a host or browser sent that did not parse.
    #[error("{what}: {source}")]
    Parse {
        /// What was being read.
        what: String,
        /// The parser's error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A frame other than the one expected.
    #[error("{0}")]
    Unexpected(String),
    /// Starting, watching or stopping a host process, or its cgroup.
    #[error("{0}")]
    Host(String),
    /// A system call.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// Why it failed.
        source: std::io::Error,
    },
}

/// The crate's result type.
pub type Result<T, E = ClientError> = std::result::Result<T, E>;

pub(crate) fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> ClientError {
    let what = what.into();
    move |source| ClientError::Io { what, source }
}

type Socket = WebSocket<MaybeTlsStream<TcpStream>>;

/// A client connection with a receive timeout.
pub struct Client {
    socket: Socket,
    /// Whether binary frames that are not the plugin's are passed over (see
    /// [`Client::pass_over_host_frames`]), and how many were.
    pass_over_host_frames: bool,
    host_frames_passed: usize,
}

/// A received frame: JSON (text, or the header of a binary frame) and the binary payload.
pub struct Frame {
    /// The JSON object.
    pub json: Value,
    /// The bytes after a binary frame's header (empty for text frames).
    pub payload: Vec<u8>,
    /// True for a binary frame.
    pub binary: bool,
}

impl Client {
    /// Connects to `url`; a reply may take up to a minute.
    pub fn connect(url: &str) -> Result<Client> {
        Client::connect_waiting(url, Duration::from_secs(60))
    }

    /// Connects to `url`; a reply may take up to `wait`.
    pub fn connect_waiting(url: &str, wait: Duration) -> Result<Client> {
        let (socket, _) = tungstenite::connect(url)
            .map_err(|source| ClientError::Connect { url: url.to_string(), source })?;
        if let MaybeTlsStream::Plain(stream) = socket.get_ref() {
            stream.set_read_timeout(Some(wait)).map_err(io("setting the receive timeout"))?;
        }
        Ok(Client { socket, pass_over_host_frames: false, host_frames_passed: 0 })
    }

    /// From now on, binary frames that do not start with the plugin's `CVOL` are the host's own
    /// (CARTA's ICD messages, such as the REGION_HISTOGRAM_DATA it sends unasked after every
    /// OPEN_FILE_ACK): [`Client::receive`] passes over them, counting them, as a plugin-aware
    /// frontend does, instead of failing on them.
    pub fn pass_over_host_frames(&mut self) {
        self.pass_over_host_frames = true;
    }

    /// How many of the host's own frames [`Client::receive`] passed over.
    pub fn host_frames_passed(&self) -> usize {
        self.host_frames_passed
    }

    /// Sends a JSON request.
    pub fn send(&mut self, request: &Value) -> Result<()> {
        self.send_text(&request.to_string())
    }

    /// Sends a text frame as is.
    pub fn send_text(&mut self, text: &str) -> Result<()> {
        self.socket.send(Message::text(text)).map_err(ClientError::Send)
    }

    /// Sends a binary frame.
    pub fn send_binary(&mut self, bytes: Vec<u8>) -> Result<()> {
        self.socket.send(Message::binary(bytes)).map_err(ClientError::Send)
    }

    /// The next frame.
    pub fn receive(&mut self) -> Result<Frame> {
        loop {
            match self.socket.read().map_err(ClientError::Receive)? {
                Message::Text(text) => {
                    let json = serde_json::from_str(text.as_str()).map_err(|_| {
                        ClientError::Malformed(format!(
                            "a text frame that is not JSON: {text:.200}"
                        ))
                    })?;
                    return Ok(Frame { json, payload: Vec::new(), binary: false });
                }
                Message::Binary(bytes)
                    if self.pass_over_host_frames && !bytes.starts_with(b"CVOL") =>
                {
                    self.host_frames_passed += 1;
                    continue;
                }
                Message::Binary(bytes) => {
                    let (json, payload) =
                        protocol::split_binary_frame(&bytes).map_err(|error| {
                            ClientError::Parse {
                                what: "a binary frame".into(),
                                source: Box::new(error),
                            }
                        })?;
                    return Ok(Frame { json, payload: payload.to_vec(), binary: true });
                }
                Message::Close(_) => return Err(ClientError::Closed),
                _ => continue,
            }
        }
    }

    /// The next text frame as is (for replies that are not JSON, such as `PONG`).
    pub fn receive_text(&mut self) -> Result<String> {
        loop {
            match self.socket.read().map_err(ClientError::Receive)? {
                Message::Text(text) => return Ok(text.as_str().to_string()),
                Message::Binary(_) => {
                    return Err(ClientError::Unexpected(
                        "expected a text frame, got a binary one".into(),
                    ))
                }
                Message::Close(_) => return Err(ClientError::Closed),
                _ => continue,
            }
        }
    }

    /// The next frame of `kind` (skipping others, up to 10 000), failing on an Error.
    pub fn expect(&mut self, kind: &str) -> Result<Frame> {
        for _ in 0..10_000 {
            let frame = self.receive()?;
            let got = frame.json["type"].as_str().unwrap_or("");
            if got == kind {
                return Ok(frame);
            }
            if got == "Error" {
                return Err(ClientError::Unexpected(format!(
                    "expected {kind}, got an Error: {}",
                    frame.json
                )));
            }
        }
        Err(ClientError::Unexpected(format!("no {kind} in 10 000 frames")))
    }

    /// The next binary frame's bytes as they came (a host's own frames beside the plugin's, such
    /// as CARTA's), skipping text frames.
    pub fn receive_raw_binary(&mut self) -> Result<Vec<u8>> {
        loop {
            match self.socket.read().map_err(ClientError::Receive)? {
                Message::Binary(bytes) => return Ok(bytes.to_vec()),
                Message::Close(_) => return Err(ClientError::Closed),
                _ => continue,
            }
        }
    }

    /// Selects `file` (request id 1) and returns its BigFileDimensions reply.
    pub fn select(&mut self, file: &str) -> Result<Value> {
        self.send(&requests::file_select(file, 1))?;
        Ok(self.expect("BigFileDimensions")?.json)
    }

    /// Reads the Error that must answer a bad request.
    pub fn expect_error(&mut self, code: &str) -> Result<Value> {
        let frame = self.receive()?;
        let unexpected = |what: String| Err(ClientError::Unexpected(what));
        if frame.json["type"] != "Error" {
            return unexpected(format!("expected an Error ({code}), got {}", frame.json));
        }
        if frame.json["code"] != code {
            return unexpected(format!("expected code {code}, got {}", frame.json));
        }
        if frame.json["message"].as_str().is_none_or(|m| m.is_empty()) {
            return unexpected("the Error has no message".into());
        }
        Ok(frame.json)
    }

    /// The TCP stream under the WebSocket (the same socket), for checks that misbehave below
    /// the protocol.
    pub fn tcp(&self) -> Result<TcpStream> {
        match self.socket.get_ref() {
            MaybeTlsStream::Plain(stream) => {
                stream.try_clone().map_err(io("cloning the client's socket"))
            }
            _ => Err(ClientError::Unexpected("the client connects over plain TCP".into())),
        }
    }

    /// Closes the connection.
    pub fn close(mut self) {
        let _ = self.socket.close(None);
        let _ = self.socket.flush();
    }
}

/// A malformed or out-of-range request with id `index` (one of six kinds, by `kind`) and the
/// Error code that must answer it, for any served cube.
pub fn malformed_request(kind: u64, index: u64) -> (Value, &'static str) {
    let bad = [
        (
            json!({"type": "Volume", "request_id": index, "level": {"xy": 3, "z": 1}}),
            "unknown_level",
        ),
        (
            json!({"type": "Volume", "request_id": index, "level": {"xy": 1, "z": 1}, "crop": [0, 1000000, 0, 5, 0, 5]}),
            "bad_crop",
        ),
        (json!({"type": "Image", "request_id": index, "width": 0, "height": 10}), "bad_field"),
        (
            json!({"type": "Volume", "request_id": index, "level": {"xy": 1, "z": 1}, "bricks": [99999]}),
            "unknown_brick",
        ),
        (
            json!({"type": "FileSelect", "request_id": index, "file": "../../etc/passwd"}),
            "unknown_file",
        ),
        (json!({"type": "Warp", "request_id": index}), "unknown_type"),
    ];
    bad[kind as usize % bad.len()].clone()
}
