//! A session's two lanes. The serial lane runs FileList, FileSelect, FileStatus, Coordinates,
//! Catalogue, Slice, Spectrum, Sources and Volume in order (a Volume sees the FileSelect before
//! it); the frame lane runs Image and Movie, where a new request replaces a queued one and
//! cancels the one being drawn: a burst of camera moves renders only the newest, and a frame in
//! progress stops within one tile of the renderer when the user moves on, so the latest always
//! arrives and never waits behind a stale one (a movie stopped so is answered `cancelled`).

use std::collections::VecDeque;
use std::sync::Arc;

use parking_lot::Mutex;

use super::pacing::Pumped;
use super::Session;
use crate::error::{ErrorCode, ProtocolError, Result};
use crate::handlers::{self, Selected};
use crate::messages::{self, Framing, Request};
use crate::outbound::Outbound;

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
    fn take_frames_before_next_select(&mut self) -> Vec<QueuedFrame> {
        let mut frames = Vec::new();
        let mut kept = VecDeque::with_capacity(self.queue.len());
        let mut past_select = false;
        for request in self.queue.drain(..) {
            match request {
                Request::Image { view, framing, file_id } if !past_select => {
                    frames.push((FrameWork::Image(view), framing, file_id))
                }
                Request::Movie(movie) if !past_select => {
                    let file_id = movie.file_id;
                    frames.push((FrameWork::Movie(movie), Framing::Binary, file_id))
                }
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

/// What the frame lane draws: a still, or a movie of stills. The newest replaces the one
/// waiting and stops the one drawing.
pub(super) enum FrameWork {
    Image(Box<render::ImageRequest>),
    Movie(Box<messages::MovieRequest>),
}

impl FrameWork {
    fn request_id(&self) -> Option<u64> {
        match self {
            FrameWork::Image(view) => view.request_id,
            FrameWork::Movie(movie) => movie.request_id,
        }
    }
}

type QueuedFrame = (FrameWork, Framing, Option<i64>);

#[derive(Default)]
struct ImageSlot {
    /// The next frame, with the cube it draws (or why there is none).
    pending: Option<(FrameWork, Framing, Result<Arc<Selected>>)>,
    running: bool,
    /// Stops the frame being drawn: a newer request or the session's close sets it.
    drawing: Option<render::Cancel>,
}

impl Session {
    pub(super) fn enqueue(self: &Arc<Self>, request: Request) {
        if matches!(request, Request::Image { .. } | Request::Movie(_)) {
            let mut state = self.lanes.serial.lock();
            if state.selects_pending > 0 {
                // Behind the FileSelect it follows.
                state.queue.push_back(request);
                drop(state);
                return self.kick_lane();
            }
            let (work, framing, file_id) = match request {
                Request::Image { view, framing, file_id } => {
                    (FrameWork::Image(view), framing, file_id)
                }
                Request::Movie(movie) => {
                    let file_id = movie.file_id;
                    (FrameWork::Movie(movie), Framing::Binary, file_id)
                }
                _ => unreachable!("matched above"),
            };
            let selection = self.selection(file_id, state.selected.clone());
            drop(state);
            return self.queue_image(work, framing, selection, file_id);
        }
        let mut state = self.lanes.serial.lock();
        let queued = state
            .queue
            .iter()
            .filter(|r| !matches!(r, Request::Image { .. } | Request::Movie(_)))
            .count()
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
                    let chosen = self.handle(kind, || {
                        let mask = self.mask_named(&select)?;
                        match select.file_id {
                            Some(file_id) => {
                                let cube = self.host_cube(file_id)?;
                                handlers::file_select_host(
                                    &self.service,
                                    file_id,
                                    cube,
                                    &select,
                                    mask,
                                )
                                .map_err(|error| error.for_file_id(file_id))
                            }
                            None => handlers::file_select(&self.service, &select, mask),
                        }
                    });
                    match chosen {
                        Ok((selected, reply)) => {
                            if let Some(file_id) = select.file_id {
                                self.keep_selection(file_id, &selected);
                            }
                            // Also the session's selection: requests without an id use it.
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
                    for (view, framing, file_id) in state.take_frames_before_next_select() {
                        let selection = self.selection(file_id, selected.clone());
                        self.queue_image(view, framing, selection, file_id);
                    }
                }
                Request::FileStatus(status) => {
                    self.answer(kind, id, status.file_id, |selected| {
                        handlers::file_status(&self.service, &*selected()?, &status)
                    });
                }
                Request::Coordinates(request) => {
                    self.answer(kind, id, request.file_id, |selected| {
                        let (name, cube) = match handlers::named_cube(&self.service, &request)? {
                            Some(named) => named,
                            None => {
                                let selected = selected()?;
                                (selected.name.clone(), Arc::clone(&selected.cube))
                            }
                        };
                        handlers::coordinates(name, &cube, &request)
                    });
                }
                Request::Slice(request) => {
                    self.answer_with(kind, id, request.file_id, |selected| {
                        let (name, cube) = self.named_or_selected(
                            kind,
                            request.file.as_deref(),
                            request.file_id,
                            selected,
                        )?;
                        handlers::slice(self.service.brick_cache(), name, &cube, &request)
                    });
                }
                Request::Spectrum(request) => {
                    self.answer(kind, id, request.file_id, |selected| {
                        let (name, cube) = self.named_or_selected(
                            kind,
                            request.file.as_deref(),
                            request.file_id,
                            selected,
                        )?;
                        handlers::spectrum(self.service.brick_cache(), name, &cube, &request)
                    });
                }
                Request::Catalogue(request) => {
                    self.answer(kind, id, request.file_id, |selected| {
                        let selected = selected()?;
                        handlers::catalogue(
                            &self.service,
                            selected.name.clone(),
                            &selected.cube,
                            &request,
                        )
                    });
                }
                Request::Sources(request) => {
                    self.answer(kind, id, request.file_id, |selected| {
                        handlers::sources(&*selected()?, &request, &|| self.is_closed())
                    });
                }
                Request::Volume(volume) => {
                    let selected = self.lanes.serial.lock().selected.clone();
                    let stream = self.handle(kind, || {
                        let max_bricks = self.service.limits.max_bricks_per_request;
                        let selected = self.selection(volume.file_id, selected)?;
                        handlers::plan_volume(&volume, selected, max_bricks)
                            .map_err(|error| error.naming(volume.file_id))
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
                Request::Image { view, framing, file_id } => {
                    // Only as a fallback: frames queued behind a FileSelect leave the queue
                    // when it ends (above), so none is normally left here.
                    let selected = self.lanes.serial.lock().selected.clone();
                    let selection = self.selection(file_id, selected);
                    self.queue_image(FrameWork::Image(view), framing, selection, file_id);
                }
                Request::Movie(movie) => {
                    let selected = self.lanes.serial.lock().selected.clone();
                    let file_id = movie.file_id;
                    let selection = self.selection(file_id, selected);
                    self.queue_image(FrameWork::Movie(movie), Framing::Binary, selection, file_id);
                }
            }
        }
    }

    /// A request answered by one JSON reply from `work`, given the image it names (`file_id`, or
    /// the session's selection) when it asks for it; an Error names the id.
    fn answer<T: serde::Serialize>(
        self: &Arc<Self>,
        kind: &'static str,
        id: Option<u64>,
        file_id: Option<i64>,
        work: impl FnOnce(&dyn Fn() -> Result<Arc<Selected>>) -> Result<T>,
    ) {
        self.answer_with(kind, id, file_id, |selected| {
            work(selected).map(|reply| Outbound::json(&reply))
        });
    }

    /// As [`Session::answer`], for a reply `work` frames itself (binary, say).
    fn answer_with(
        self: &Arc<Self>,
        kind: &'static str,
        id: Option<u64>,
        file_id: Option<i64>,
        work: impl FnOnce(&dyn Fn() -> Result<Arc<Selected>>) -> Result<Outbound>,
    ) {
        let current = self.lanes.serial.lock().selected.clone();
        let selected = || self.selection(file_id, current.clone());
        match self.handle(kind, || work(&selected).map_err(|error| error.naming(file_id))) {
            Ok(reply) => self.send_now(reply),
            Err(error) => self.send_error(Some(kind.into()), id, error),
        }
    }

    /// The mask a FileSelect names beside its cube: a file of the root (`mask`) or a host's
    /// image (`mask_file_id`), with its name and id.
    fn mask_named(
        &self,
        select: &messages::FileSelectRequest,
    ) -> Result<Option<handlers::NamedMask>> {
        match (&select.mask, select.mask_file_id) {
            (None, None) => Ok(None),
            (Some(_), Some(_)) => Err(ProtocolError::new(
                ErrorCode::BadField,
                "FileSelect: \"mask\" and \"mask_file_id\" name two masks; give one",
            )),
            (Some(file), None) => {
                let (path, cube) = handlers::open_named(&self.service, file)?;
                let name = self.service.root.relative_name(&path);
                Ok(Some(handlers::NamedMask { name, file_id: None, cube }))
            }
            (None, Some(file_id)) => {
                let cube = self.host_cube(file_id).map_err(|error| {
                    ProtocolError::new(error.code, format!("mask_file_id: {}", error.message))
                })?;
                let name = cube.path().display().to_string();
                Ok(Some(handlers::NamedMask { name, file_id: Some(file_id), cube }))
            }
        }
    }

    /// The cube a request names by `file` (opened, not selected), else the image its `file_id`
    /// names or the session's selection, with the name its reply gives it.
    fn named_or_selected(
        &self,
        kind: &str,
        file: Option<&str>,
        file_id: Option<i64>,
        selected: &dyn Fn() -> Result<Arc<Selected>>,
    ) -> Result<(String, Arc<cube::Cube>)> {
        match handlers::cube_named(kind, &self.service, file, file_id)? {
            Some(named) => Ok(named),
            None => {
                let selected = selected()?;
                Ok((selected.name.clone(), Arc::clone(&selected.cube)))
            }
        }
    }

    pub(super) fn queue_image(
        self: &Arc<Self>,
        image: FrameWork,
        framing: Framing,
        selection: Result<Arc<Selected>>,
        file_id: Option<i64>,
    ) {
        let selection = selection.map_err(|error| error.naming(file_id));
        let mut slot = self.lanes.frame.lock();
        if let Some((superseded, ..)) = slot.pending.replace((image, framing, selection)) {
            tracing::debug!(session = self.id, id = ?superseded.request_id(), "image request superseded");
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
            let (work, framing, selected) = {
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
            let request = match work {
                FrameWork::Image(request) => request,
                FrameWork::Movie(movie) => {
                    self.make_movie(&movie, selected, &cancel);
                    self.lanes.frame.lock().drawing = None;
                    continue;
                }
            };
            // A progressive request is drawn twice: its preview (a quarter of its rays), then
            // the rest of it.
            let stages = if request.progressive { 2 } else { 1 };
            let mut preview: Option<std::sync::Arc<render::Frame>> = None;
            for stage in 0..stages {
                let stage = match (request.progressive, stage) {
                    (false, _) => handlers::Stage::Only,
                    (true, 0) => handlers::Stage::Preview,
                    (true, _) => handlers::Stage::Final(preview.take()),
                };
                let is_preview = matches!(stage, handlers::Stage::Preview);
                let result = self.handle("Image", || {
                    let selected = selected.clone()?;
                    handlers::render_reply(
                        &self.service,
                        &selected.cube,
                        selected.mask.as_ref(),
                        &request,
                        framing,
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
                    Ok((message, frame)) => {
                        if is_preview {
                            preview = Some(std::sync::Arc::new(frame));
                        }
                        self.send_now(message)
                    }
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

impl Session {
    /// Draws and sends a movie (`handlers::movie`): a progress message per frame, then the
    /// file; stopped by a newer Image or Movie request, which it answers with `cancelled`.
    fn make_movie(
        self: &Arc<Self>,
        movie: &messages::MovieRequest,
        selected: Result<Arc<Selected>>,
        cancel: &render::Cancel,
    ) {
        let result = self.handle("Movie", || {
            let selected = selected?;
            let mut progress = |frame: u32, frames: u32| {
                self.send_json(&messages::MovieProgress {
                    message_type: "MovieProgress",
                    request_id: movie.request_id,
                    frame,
                    frames,
                });
            };
            handlers::movie::movie_bytes(
                &self.service,
                &selected.cube,
                selected.mask.as_ref(),
                movie,
                cancel,
                &mut progress,
            )
        });
        if self.is_closed() {
            return;
        }
        match result {
            Ok((header, bytes)) => self.send_now(Outbound {
                bytes: messages::binary_frame(&header, &bytes),
                binary: true,
                compress: false,
            }),
            Err(error) => {
                // A frame stopped mid-way is the renderer's Cancelled: the movie's, to the client.
                let error = if cancel.is_cancelled() {
                    ProtocolError::new(
                        ErrorCode::Cancelled,
                        "Movie: stopped by a newer Image or Movie request",
                    )
                } else {
                    error
                };
                self.send_error(Some("Movie".into()), movie.request_id, error)
            }
        }
    }

    /// The serial lane's selection, for the registry of host images to clear.
    pub(super) fn lanes_selection(
        &self,
    ) -> parking_lot::MappedMutexGuard<'_, Option<Arc<Selected>>> {
        parking_lot::MutexGuard::map(self.lanes.serial.lock(), |state| &mut state.selected)
    }
}
