//! What leaves a session: the [`Outbound`] message and the host's [`Sink`] it goes through.

/// A message for the host to send.
#[derive(Clone, Debug, PartialEq)]
pub struct Outbound {
    /// The frame's bytes (UTF-8 JSON for text frames).
    pub bytes: Vec<u8>,
    /// Binary frame (otherwise text).
    pub binary: bool,
    /// Whether permessage-deflate is worth it: true for JSON control messages, false for ZFP
    /// payloads and images, which do not compress (as in CARTA).
    pub compress: bool,
}

impl Outbound {
    /// A JSON text frame, deflated.
    pub(crate) fn json(value: &impl serde::Serialize) -> Outbound {
        Outbound {
            bytes: serde_json::to_vec(value).expect("replies serialise"),
            binary: false,
            compress: true,
        }
    }
}

/// Where a session's replies go. Called from any thread; must not block for long (queue and
/// hand over to the event loop, as `uWS::Loop::defer` does).
pub trait Sink: Send + Sync {
    /// Sends one message on the session's connection (or drops it if the connection is gone).
    fn send(&self, message: Outbound);
}
