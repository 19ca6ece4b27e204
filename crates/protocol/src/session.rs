//! A session: one connection's state, and what a host calls on it. [`Session::on_message`]
//! runs on the host's event-loop thread and only parses and queues: FileList, FileSelect and
//! Volume go to the serial lane, Image to the frame lane (`lanes.rs`); replies leave through
//! the host's [`Sink`], paced by what the host reports written (`pacing.rs`).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use parking_lot::Mutex;

use crate::error::{ErrorCode, ProtocolError, Result};
use crate::guard::guarded;
use crate::lanes::{ImageSlot, LaneState};
use crate::messages;
use crate::pacing::Flow;
use crate::service::{Outbound, Selected, Service, Sink};

/// One connection's state. Nothing in it is shared with other sessions.
pub struct Session {
    pub(crate) id: u64,
    pub(crate) service: Arc<Service>,
    pub(crate) sink: Arc<dyn Sink>,
    pub(crate) closed: AtomicBool,
    pub(crate) state: Mutex<LaneState>,
    pub(crate) flow: Mutex<Flow>,
    pub(crate) image: Mutex<ImageSlot>,
}

impl Session {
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
        let mut flow = self.flow.lock();
        flow.in_transit = flow.in_transit.saturating_sub(bytes);
        flow.buffered = buffered_amount;
        self.resume_if_room(flow);
    }

    /// The socket drained to `buffered_amount` bytes.
    pub fn on_drain(self: &Arc<Self>, buffered_amount: usize) {
        let mut flow = self.flow.lock();
        flow.buffered = buffered_amount;
        self.resume_if_room(flow);
    }

    /// The connection closed: queued work is dropped, work in flight stops at its next step and
    /// nothing more reaches the sink.
    pub fn close(&self) {
        if self.closed.swap(true, Ordering::AcqRel) {
            return;
        }
        self.state.lock().queue.clear();
        self.flow.lock().parked = None;
        let mut image = self.image.lock();
        image.pending = None;
        if let Some(drawing) = image.drawing.take() {
            drawing.cancel();
        }
        drop(image);
        tracing::info!(session = self.id, "session closed");
    }

    /// True once [`Session::close`] ran, or the process prepares to exit
    /// ([`crate::prepare_for_exit`]).
    pub fn is_closed(&self) -> bool {
        self.closed.load(Ordering::Acquire) || crate::workers::exiting()
    }

    /// Hands a message to the sink at once, counting it as in transit.
    pub(crate) fn send_now(&self, message: Outbound) {
        if self.is_closed() {
            return;
        }
        self.flow.lock().in_transit += message.bytes.len();
        self.sink.send(message);
    }

    pub(crate) fn send_json(&self, value: &impl serde::Serialize) {
        let bytes = serde_json::to_vec(value).expect("replies serialise");
        self.send_now(Outbound { bytes, binary: false, compress: true });
    }

    pub(crate) fn send_error(
        &self,
        request_type: Option<String>,
        request_id: Option<u64>,
        error: ProtocolError,
    ) {
        let message = self.service.root.redact(&error.message);
        tracing::info!(session = self.id, request = ?request_type, id = ?request_id, code = ?error.code, %message, "request refused");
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
    pub(crate) fn handle<T>(&self, request: &str, work: impl FnOnce() -> Result<T>) -> Result<T> {
        guarded(request, || {
            #[cfg(test)]
            if self.service.panic_in.lock().is_some_and(|target| target == request) {
                panic!("injected into the {request} handler");
            }
            work()
        })
    }

    pub(crate) fn selected(&self, from: Option<Arc<Selected>>) -> Result<Arc<Selected>> {
        from.ok_or_else(|| {
            ProtocolError::new(ErrorCode::NoFileSelected, "no cube selected: send FileSelect first")
        })
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        tracing::debug!(session = self.id, "session dropped");
    }
}
