//! A session's two lanes. The serial lane runs FileList, FileSelect, FileStatus and Volume in
//! order (a Volume sees the FileSelect before it); the frame lane runs Image, where a new request
//! replaces a queued one and cancels the one being drawn: a burst of camera moves renders only
//! the newest, and a frame in progress stops within one tile of the renderer when the user
//! moves on, so the latest always arrives and never waits behind a stale one.

use std::collections::VecDeque;
use std::sync::Arc;

use parking_lot::Mutex;

use super::pacing::Pumped;
use super::Session;
use crate::error::{ErrorCode, ProtocolError};
use crate::handlers::{self, require_selected, Selected};
use crate::messages::{Framing, Request};

/// The two lanes' state; the lock order is the session's (`serial` before `frame`).
#[derive(Default)]
pub(super) struct Lanes {
    serial: Mutex<LaneState>,
    frame: Mutex<ImageSlot>,
}

impl Lanes {
    /// Drops what is queued and stops the frame being drawn.
    pub(super) fn close(&self) {
        self.serial.lock().queue.clear();
        let mut frame = self.frame.lock();
        frame.pending = None;
        if let Some(drawing) = frame.drawing.take() {
            drawing.cancel();
        }
    }
}

#[derive(Default)]
struct LaneState {
    selected: Option<Arc<Selected>>,
    queue: VecDeque<Request>,
    running: bool,
    /// FileSelect requests queued or running: an Image must wait for them.
    selects_pending: usize,
}

impl LaneState {
    /// Removes and returns, in order, the Image requests queued before the next FileSelect.
    fn take_frames_before_next_select(&mut self) -> Vec<(Box<render::ImageRequest>, Framing)> {
        let mut frames = Vec::new();
        let mut kept = VecDeque::with_capacity(self.queue.len());
        let mut past_select = false;
        for request in self.queue.drain(..) {
            match request {
                Request::Image { view, framing } if !past_select => frames.push((view, framing)),
                other => {
                    past_select |= matches!(other, Request::FileSelect(_));
                    kept.push_back(other);
                }
            }
        }
        self.queue = kept;
        frames
    }
}

#[derive(Default)]
struct ImageSlot {
    pending: Option<(Box<render::ImageRequest>, Framing, Option<Arc<Selected>>)>,
    running: bool,
    /// Stops the frame being drawn: a newer request or the session's close sets it.
    drawing: Option<render::Cancel>,
}

impl Session {
    pub(super) fn enqueue(self: &Arc<Self>, request: Request) {
        if let Request::Image { view, framing } = request {
            let mut state = self.lanes.serial.lock();
            if state.selects_pending > 0 {
                // Behind the FileSelect it follows.
                state.queue.push_back(Request::Image { view, framing });
                drop(state);
                return self.kick_lane();
            }
            let selected = state.selected.clone();
            drop(state);
            return self.queue_image(view, framing, selected);
        }
        let mut state = self.lanes.serial.lock();
        let queued = state.queue.iter().filter(|r| !matches!(r, Request::Image { .. })).count()
            + usize::from(state.running);
        if queued >= self.service.limits.max_requests_in_flight {
            drop(state);
            let limit = self.service.limits.max_requests_in_flight;
            return self.send_error(
                Some(request.type_name().into()),
                request.request_id(),
                ProtocolError::new(
                    ErrorCode::LimitExceeded,
                    format!("more than {limit} requests in flight on this connection"),
                ),
            );
        }
        if matches!(request, Request::FileSelect(_)) {
            state.selects_pending += 1;
        }
        state.queue.push_back(request);
        drop(state);
        self.kick_lane();
    }

    pub(super) fn kick_lane(self: &Arc<Self>) {
        let mut state = self.lanes.serial.lock();
        if state.running {
            return;
        }
        state.running = true;
        drop(state);
        let session = Arc::clone(self);
        self.service.pool.spawn(move || session.run_lane());
    }

    /// Runs the lane's requests in order until it is empty or a brick stream parks.
    pub(super) fn run_lane(self: &Arc<Self>) {
        loop {
            let request = {
                let mut state = self.lanes.serial.lock();
                match state.queue.pop_front() {
                    Some(request) if !self.is_closed() => request,
                    _ => {
                        state.running = false;
                        return;
                    }
                }
            };
            let (kind, id) = (request.type_name(), request.request_id());
            match request {
                Request::FileList(list) => {
                    match self.handle(kind, || handlers::file_list(&self.service, &list)) {
                        Ok(reply) => self.send_json(&reply),
                        Err(error) => self.send_error(Some(kind.into()), id, error),
                    }
                }
                Request::FileSelect(select) => {
                    match self.handle(kind, || handlers::file_select(&self.service, &select)) {
                        Ok((selected, reply)) => {
                            self.lanes.serial.lock().selected = Some(selected);
                            self.send_json(&reply);
                        }
                        Err(error) => self.send_error(Some(kind.into()), id, error),
                    }
                    // Frames asked for behind this FileSelect need nothing more than the
                    // selection: they go to the frame lane now, in the order they came, instead
                    // of waiting behind a brick stream queued between them. Under the lock that
                    // counts the select done, so that no frame asked for later (which goes to
                    // the frame lane directly once no select is pending) can overtake them:
                    // the frame lane draws the latest request, and an older one reaching it
                    // last would replace the newer.
                    let mut state = self.lanes.serial.lock();
                    state.selects_pending -= 1;
                    let selected = state.selected.clone();
                    for (view, framing) in state.take_frames_before_next_select() {
                        self.queue_image(view, framing, selected.clone());
                    }
                }
                Request::FileStatus(status) => {
                    let selected = self.lanes.serial.lock().selected.clone();
                    let status = self.handle(kind, || {
                        handlers::file_status(&self.service, &*require_selected(selected)?, &status)
                    });
                    match status {
                        Ok(reply) => self.send_json(&reply),
                        Err(error) => self.send_error(Some(kind.into()), id, error),
                    }
                }
                Request::Volume(volume) => {
                    let selected = self.lanes.serial.lock().selected.clone();
                    let stream = self.handle(kind, || {
                        let max_bricks = self.service.limits.max_bricks_per_request;
                        handlers::plan_volume(&volume, require_selected(selected)?, max_bricks)
                    });
                    match stream {
                        Ok(stream) => {
                            if let Pumped::Parked = self.pump(stream) {
                                // The lane stays marked running; `resume_if_room` continues it.
                                return;
                            }
                        }
                        Err(error) => self.send_error(Some(kind.into()), id, error),
                    }
                }
                Request::Image { view, framing } => {
                    // Only as a fallback: frames queued behind a FileSelect leave the queue
                    // when it ends (above), so none is normally left here.
                    let selected = self.lanes.serial.lock().selected.clone();
                    self.queue_image(view, framing, selected);
                }
            }
        }
    }

    pub(super) fn queue_image(
        self: &Arc<Self>,
        image: Box<render::ImageRequest>,
        framing: Framing,
        selected: Option<Arc<Selected>>,
    ) {
        let mut slot = self.lanes.frame.lock();
        if let Some((superseded, ..)) = slot.pending.replace((image, framing, selected)) {
            tracing::debug!(session = self.id, id = ?superseded.request_id, "image request superseded");
        }
        if let Some(drawing) = &slot.drawing {
            drawing.cancel();
        }
        if slot.running {
            return;
        }
        slot.running = true;
        drop(slot);
        let session = Arc::clone(self);
        self.service.pool.spawn(move || session.run_images());
    }

    pub(super) fn run_images(self: &Arc<Self>) {
        loop {
            let cancel = render::Cancel::new();
            let (request, framing, selected) = {
                let mut slot = self.lanes.frame.lock();
                match slot.pending.take() {
                    Some(next) if !self.is_closed() => {
                        slot.drawing = Some(cancel.clone());
                        next
                    }
                    _ => {
                        slot.running = false;
                        slot.drawing = None;
                        return;
                    }
                }
            };
            // A progressive request is drawn twice: its preview, then itself.
            let stages = if request.progressive {
                vec![(Box::new(request.preview()), Some("preview")), (request, Some("final"))]
            } else {
                vec![(request, None)]
            };
            for (request, stage) in stages {
                let result = self.handle("Image", || {
                    let selected = require_selected(selected.clone())?;
                    let renderer = self.service.renderer()?;
                    let budget = self.service.limits.max_frame_samples;
                    handlers::render_reply(
                        &renderer,
                        &selected.cube,
                        &request,
                        framing,
                        budget,
                        &cancel,
                        stage,
                    )
                });
                let stale = {
                    let slot = self.lanes.frame.lock();
                    slot.pending.is_some() || cancel.is_cancelled()
                };
                if stale {
                    // A newer request is waiting (or the session closed): this frame is
                    // stale, and was most likely stopped before its end.
                    tracing::debug!(session = self.id, id = ?request.request_id, "stale frame dropped");
                    break;
                }
                match result {
                    Ok(message) => self.send_now(message),
                    Err(error) => {
                        self.send_error(Some("Image".into()), request.request_id, error);
                        break;
                    }
                }
            }
            self.lanes.frame.lock().drawing = None;
        }
    }
}
