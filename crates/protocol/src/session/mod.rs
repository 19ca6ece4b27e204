//! A session: one connection's state, and what a host calls on it. [`Session::on_message`]
//! runs on the host's event-loop thread and only parses and queues: FileList, FileSelect,
//! FileStatus, Coordinates, Catalogue, Slice, Spectrum, Sources and Volume go to the serial lane,
//! Image and Movie to the frame lane (`lanes.rs`); replies leave through the host's [`Sink`], paced by what the
//! host reports written (`pacing.rs`).
//! What each request does is a handler's (`crate::handlers`); a session decides when each runs
//! and where its reply goes.

mod images;
mod lanes;
mod pacing;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use crate::error::{ErrorCode, ProtocolError, Result};
use crate::guard::guarded;
use crate::messages;
use crate::outbound::{Outbound, Sink};
use crate::service::Service;

use images::Images;
use lanes::Lanes;
use pacing::Pacing;

/// One connection's state. Nothing in it is shared with other sessions.
///
/// Its locks, and the one order in which they may nest: the serial lane's (`Lanes::serial`)
/// before the frame lane's (`Lanes::frame`) — a FileSelect that ends hands the frames queued
/// behind it to the frame lane under its own lock, so that no later frame overtakes them. The
/// send window's lock (`Pacing::flow`) is never held while another is taken, and no lock is
/// held while the sink is called with a reply. The registered images' lock (`Images`) is taken
/// alone or inside the serial lane's, never around another.
pub struct Session {
    id: u64,
    service: Arc<Service>,
    sink: Arc<dyn Sink>,
    closed: AtomicBool,
    lanes: Lanes,
    pacing: Pacing,
    images: Images,
}

impl Session {
    /// A session of `service` for a new connection whose replies go to `sink`; with the
    /// service's `list_on_connect`, the root's FileList is queued as its first message.
    pub fn open(service: &Arc<Service>, sink: Arc<dyn Sink>) -> Arc<Session> {
        let id = service.next_session_id();
        let session = Arc::new(Session {
            id,
            service: Arc::clone(service),
            sink,
            closed: AtomicBool::new(false),
            lanes: Lanes::default(),
            pacing: Pacing::default(),
            images: Images::default(),
        });
        // Debug, not info: a backend serving many users would log two lines per connection.
        tracing::debug!(session = id, "session opened");
        if service.list_on_connect() {
            let listing = messages::parse(r#"{"type": "FileList"}"#).expect("a valid request");
            session.enqueue(listing);
        }
        session
    }

    /// The session's id (unique within the service), for logs.
    pub fn id(&self) -> u64 {
        self.id
    }

    /// One inbound frame. Returns at once: work is queued on the pool.
    pub fn on_message(self: &Arc<Self>, data: &[u8], binary: bool) {
        if self.is_closed() {
            return;
        }
        let limit = self.service.limits.max_inbound_bytes;
        if data.len() > limit {
            return self.send_error(
                None,
                None,
                ProtocolError::new(
                    ErrorCode::TooLarge,
                    format!("a {}-byte message exceeds the {limit}-byte limit", data.len()),
                ),
            );
        }
        if binary {
            return self.send_error(
                None,
                None,
                ProtocolError::new(ErrorCode::BadJson, "requests are JSON text frames, not binary"),
            );
        }
        let Ok(text) = std::str::from_utf8(data) else {
            return self.send_error(
                None,
                None,
                ProtocolError::new(ErrorCode::BadJson, "the frame is not UTF-8"),
            );
        };
        if text == "PING" {
            // CARTA's application keep-alive.
            return self.send_now(Outbound {
                bytes: b"PONG".to_vec(),
                binary: false,
                compress: false,
            });
        }
        let parsed = guarded("request", || {
            Ok(messages::parse(text)
                .map_err(|failure| (failure.request_type, failure.request_id, failure.error)))
        })
        .unwrap_or_else(|error| Err((None, None, error)));
        match parsed {
            Ok(request) => {
                tracing::debug!(session = self.id, request = request.type_name(), id = ?request.request_id(), "request");
                self.enqueue(request)
            }
            Err((request_type, request_id, error)) => {
                self.send_error(request_type, request_id, error)
            }
        }
    }

    /// The host wrote `bytes` of a message this session handed it; `buffered_amount` is what the
    /// socket holds unsent now.
    pub fn on_sent(self: &Arc<Self>, bytes: usize, buffered_amount: usize) {
        self.report_written(Some(bytes), buffered_amount);
    }

    /// The socket drained to `buffered_amount` bytes.
    pub fn on_drain(self: &Arc<Self>, buffered_amount: usize) {
        self.report_written(None, buffered_amount);
    }

    /// The connection closed: queued work is dropped, work in flight stops at its next step and
    /// nothing more reaches the sink.
    pub fn close(&self) {
        if self.closed.swap(true, Ordering::AcqRel) {
            return;
        }
        self.lanes.close();
        self.pacing.close();
        self.release_images();
        tracing::debug!(session = self.id, "session closed");
    }

    /// True once [`Session::close`] ran, or the process prepares to exit
    /// ([`crate::prepare_for_exit`]).
    pub fn is_closed(&self) -> bool {
        self.closed.load(Ordering::Acquire) || crate::workers::exiting()
    }

    fn send_json(&self, value: &impl serde::Serialize) {
        self.send_now(Outbound::json(value));
    }

    fn send_error(
        &self,
        request_type: Option<String>,
        request_id: Option<u64>,
        error: ProtocolError,
    ) {
        let message = self.service.root.redact(&error.message);
        tracing::info!(session = self.id, request = ?request_type, id = ?request_id, code = ?error.code, reason = %message, "request refused");
        self.send_json(&messages::ErrorReply {
            message_type: "Error",
            request_id,
            request_type,
            code: error.code,
            message,
        });
    }

    /// Runs one request's handler (or one step of it) so that a panic inside becomes an
    /// `internal` Error for that request and the lane goes on (see `guard.rs`).
    fn handle<T>(&self, request: &str, work: impl FnOnce() -> Result<T>) -> Result<T> {
        guarded(request, || {
            #[cfg(test)]
            if self.service.panic_in.lock().is_some_and(|target| target == request) {
                panic!("injected into the {request} handler");
            }
            work()
        })
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        tracing::debug!(session = self.id, "session dropped");
    }
}
