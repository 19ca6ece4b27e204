//! Pacing: every message handed to the sink counts as in transit until the host reports it
//! written ([`Session::on_sent`]) together with its socket's buffered amount; a brick stream
//! stops while in-transit plus buffered bytes exceed the send window, parked without holding a
//! thread, and resumes when the host reports a drain ([`Session::on_drain`]). Per-connection
//! memory stays near the window and nothing is dropped, whatever the client's link.

use std::sync::Arc;

use parking_lot::{Mutex, MutexGuard};

use super::Session;
use crate::handlers::VolumeStream;
use crate::outbound::Outbound;

/// The send window's state; its lock is never held while another is taken.
#[derive(Default)]
pub(super) struct Pacing {
    flow: Mutex<Flow>,
}

impl Pacing {
    /// Drops a parked stream: it will not resume.
    pub(super) fn close(&self) {
        self.flow.lock().parked = None;
    }
}

#[derive(Default)]
struct Flow {
    in_transit: usize,
    buffered: usize,
    parked: Option<VolumeStream>,
}

pub(super) enum Pumped {
    Done,
    Parked,
}

impl Session {
    /// Hands a message to the sink at once, counting it as in transit.
    pub(super) fn send_now(&self, message: Outbound) {
        if self.is_closed() {
            return;
        }
        self.pacing.flow.lock().in_transit += message.bytes.len();
        self.sink.send(message);
    }

    /// What the host reported: `bytes` of a message written (if any), `buffered_amount` left in
    /// the socket. A parked stream resumes when there is room.
    pub(super) fn report_written(self: &Arc<Self>, bytes: Option<usize>, buffered_amount: usize) {
        let mut flow = self.pacing.flow.lock();
        if let Some(bytes) = bytes {
            flow.in_transit = flow.in_transit.saturating_sub(bytes);
        }
        flow.buffered = buffered_amount;
        self.resume_if_room(flow);
    }

    fn has_room(&self, flow: &Flow, bytes: usize) -> bool {
        let held = flow.in_transit + flow.buffered;
        held == 0 || held + bytes <= self.service.limits.send_window_bytes
    }

    fn resume_if_room(self: &Arc<Self>, mut flow: MutexGuard<'_, Flow>) {
        let ready = match &flow.parked {
            Some(stream) => self.has_room(&flow, stream.next_message_bytes()),
            None => false,
        };
        if ready {
            let stream = flow.parked.take().expect("checked");
            drop(flow);
            let session = Arc::clone(self);
            self.service.pool.spawn(move || {
                if let Pumped::Done = session.pump(stream) {
                    session.run_lane();
                }
            });
        }
    }

    /// Streams bricks until done, or parks the stream when the window is full.
    pub(super) fn pump(self: &Arc<Self>, mut stream: VolumeStream) -> Pumped {
        loop {
            if self.is_closed() {
                return Pumped::Done;
            }
            if let Some(message) = stream.ready.pop_front() {
                let mut flow = self.pacing.flow.lock();
                if !self.has_room(&flow, message.bytes.len()) {
                    stream.ready.push_front(message);
                    flow.parked = Some(stream);
                    return Pumped::Parked;
                }
                flow.in_transit += message.bytes.len();
                drop(flow);
                self.sink.send(message);
                continue;
            }
            if stream.finished() {
                self.send_json(&stream.done());
                return Pumped::Done;
            }
            // One brick per thread of the pool the encode runs on (rayon's global pool).
            let batch = rayon::current_num_threads().max(1);
            let encoded = self.handle("Volume", || stream.encode_next(batch, &self.service.bricks));
            if let Err(error) = encoded {
                self.send_error(
                    Some("Volume".into()),
                    stream.request_id,
                    error.naming(stream.file_id),
                );
                return Pumped::Done;
            }
        }
    }
}
