//! The service (what a host creates once) and its sessions (one per connection).
//!
//! A host hands each inbound frame to [`Session::on_message`] on its event-loop thread; the
//! call parses and queues, nothing more. Work runs on the service's pool: FileList, FileSelect
//! and Volume in one serial lane per session (so a Volume sees the FileSelect before it), Image
//! in a second lane where a new request replaces a queued one (a burst of camera moves renders
//! only the newest; the one already rendering finishes but is dropped if a newer one is waiting,
//! so the latest always arrives). Replies leave through the host's [`Sink`], from any thread.
//!
//! Pacing: every message handed to the sink counts as in transit until the host reports it
//! written ([`Session::on_sent`]) together with its socket's buffered amount; brick streams
//! stop while in-transit plus buffered bytes exceed the send window, parked without holding a
//! thread, and resume when the host reports a drain ([`Session::on_drain`]). Per-connection
//! memory stays near the window and nothing is dropped, whatever the client's link.

use cube::{BrickCache, Cube};
use render::GpuRenderer;
use std::collections::{HashMap, VecDeque};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, OnceLock};

use crate::config::{Config, Limits};
use crate::error::{ErrorCode, ProtocolError, Result};
use crate::files::ServedRoot;
use crate::guard::guarded;
use crate::messages::{self, Request};
use crate::workers::Workers;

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

/// Where a session's replies go. Called from any thread; must not block for long (queue and
/// hand over to the event loop, as `uWS::Loop::defer` does).
pub trait Sink: Send + Sync {
    /// Sends one message on the session's connection (or drops it if the connection is gone).
    fn send(&self, message: Outbound);
}

/// How long a host waits at exit for the jobs under way (see [`Service::shutdown`]): longer
/// than the slowest frame a software renderer draws within the limits, shorter than the 15 s
/// a supervisor (and the conformance suite) gives a host to exit after SIGTERM.
pub const SHUTDOWN_WAIT: std::time::Duration = std::time::Duration::from_secs(10);

/// What every session shares: the root, the pool, read-only caches and the renderer.
pub struct Service {
    root: ServedRoot,
    limits: Limits,
    pool: Workers,
    bricks: BrickCache,
    cubes: Mutex<OpenCubes>,
    renderer: OnceLock<std::result::Result<Arc<GpuRenderer>, String>>,
    next_session: AtomicU64,
    open_cubes: usize,
    gpu_texture_bytes: u64,
    list_on_connect: bool,
    /// Test-only fault injection: the request type whose handler panics.
    #[cfg(test)]
    pub(crate) panic_in: Mutex<Option<&'static str>>,
}

struct OpenCubes {
    by_path: HashMap<PathBuf, OpenCube>,
    clock: u64,
}

struct OpenCube {
    cube: Arc<Cube>,
    last_used: u64,
    identity: Option<FileIdentity>,
}

/// What tells one file from another under the same name: a file replaced (renamed over),
/// rewritten or truncated since it was opened is opened again, not served from the old handle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct FileIdentity {
    device: u64,
    inode: u64,
    length: u64,
    modified: Option<std::time::SystemTime>,
}

impl FileIdentity {
    fn of(path: &std::path::Path) -> Option<FileIdentity> {
        use std::os::unix::fs::MetadataExt;
        let metadata = std::fs::metadata(path).ok()?;
        Some(FileIdentity {
            device: metadata.dev(),
            inode: metadata.ino(),
            length: metadata.len(),
            modified: metadata.modified().ok(),
        })
    }
}

fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl Service {
    /// A service for `config`.
    pub fn new(config: Config) -> Result<Arc<Service>> {
        config.validate()?;
        let root = ServedRoot::new(&config.root).map_err(|error| {
            ProtocolError::new(
                ErrorCode::UnknownFile,
                format!("served folder {}: {error}", config.root.display()),
            )
        })?;
        let threads = if config.worker_threads == 0 {
            std::thread::available_parallelism().map_or(2, |n| n.get())
        } else {
            config.worker_threads
        };
        crate::guard::install_panic_log();
        // Rayon's global pool runs the jobs' parallel loops; its threads block the stop
        // signals like the workers (fails harmlessly when something built it already).
        let _ = rayon::ThreadPoolBuilder::new()
            .start_handler(|_| crate::workers::block_stop_signals())
            .build_global();
        let pool = Workers::new(threads)
            .map_err(|error| ProtocolError::new(ErrorCode::Internal, error.to_string()))?;
        tracing::info!(root = %root.path().display(), threads, "service ready");
        Ok(Arc::new(Service {
            root,
            limits: config.limits,
            pool,
            bricks: BrickCache::new(config.brick_cache_bytes),
            cubes: Mutex::new(OpenCubes { by_path: HashMap::new(), clock: 0 }),
            renderer: OnceLock::new(),
            next_session: AtomicU64::new(1),
            open_cubes: config.open_cubes.max(1),
            gpu_texture_bytes: config.gpu_texture_bytes,
            list_on_connect: config.list_on_connect,
            #[cfg(test)]
            panic_in: Mutex::new(None),
        }))
    }

    /// The served root.
    pub fn root(&self) -> &ServedRoot {
        &self.root
    }

    /// The limits in force.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The brick cache shared by all sessions.
    pub fn brick_cache(&self) -> &BrickCache {
        &self.bricks
    }

    /// Stops taking work and waits up to `wait` for the jobs under way to end; true when they
    /// all did. Close the sessions first, so that their jobs return at once. A host calls this
    /// before it exits: the process's exit handlers (Mesa's and LLVM's among them) must not
    /// run while a worker is still inside the renderer.
    pub fn shutdown(&self, wait: std::time::Duration) -> bool {
        let ended = self.pool.shutdown(wait);
        if !ended {
            tracing::warn!(?wait, "worker jobs still running at shutdown");
        }
        ended
    }

    /// A session for a new connection; with `list_on_connect`, the root's FileList is queued as
    /// its first message.
    pub fn open_session(self: &Arc<Self>, sink: Arc<dyn Sink>) -> Arc<Session> {
        let id = self.next_session.fetch_add(1, Ordering::Relaxed);
        let session = Arc::new(Session {
            id,
            service: Arc::clone(self),
            sink,
            closed: AtomicBool::new(false),
            state: Mutex::new(LaneState::default()),
            flow: Mutex::new(Flow::default()),
            image: Mutex::new(ImageSlot::default()),
        });
        tracing::info!(session = id, "session opened");
        if self.list_on_connect {
            let listing = messages::parse(r#"{"type": "FileList"}"#).expect("a valid request");
            session.enqueue(listing);
        }
        session
    }

    fn renderer(&self) -> Result<Arc<GpuRenderer>> {
        self.renderer
            .get_or_init(|| {
                let renderer = GpuRenderer::shared().map_err(|e| e.to_string())?;
                renderer.set_texture_budget(self.gpu_texture_bytes);
                Ok(renderer)
            })
            .clone()
            .map_err(|error| ProtocolError::new(ErrorCode::RenderFailed, error))
    }

    fn open_cube(&self, path: &std::path::Path) -> Result<Arc<Cube>> {
        let identity = FileIdentity::of(path);
        {
            let mut cubes = lock(&self.cubes);
            cubes.clock += 1;
            let now = cubes.clock;
            match cubes.by_path.get_mut(path) {
                Some(entry) if entry.identity == identity => {
                    entry.last_used = now;
                    return Ok(Arc::clone(&entry.cube));
                }
                Some(_) => {
                    tracing::info!(file = %path.display(), "the file changed since it was opened; opening it again");
                    cubes.by_path.remove(path);
                }
                None => {}
            }
        }
        // Opened outside the lock: a slow open must not hold up other sessions.
        let cube = Arc::new(Cube::open(path)?);
        let mut cubes = lock(&self.cubes);
        let last_used = cubes.clock;
        let entry = cubes.by_path.entry(path.to_path_buf()).or_insert(OpenCube {
            cube,
            last_used,
            identity,
        });
        let cube = Arc::clone(&entry.cube);
        while cubes.by_path.len() > self.open_cubes {
            let oldest = cubes
                .by_path
                .iter()
                .min_by_key(|(_, entry)| entry.last_used)
                .map(|(path, _)| path.clone())
                .expect("not empty");
            cubes.by_path.remove(&oldest);
        }
        Ok(cube)
    }
}

/// The cube a session selected.
pub(crate) struct Selected {
    pub(crate) name: String,
    pub(crate) cube: Arc<Cube>,
    /// Robust noise σ, for `accuracy_sigma`.
    pub(crate) noise_sigma: Option<f64>,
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
    fn take_frames_before_next_select(&mut self) -> Vec<(Box<render::ImageRequest>, bool)> {
        let mut frames = Vec::new();
        let mut kept = VecDeque::with_capacity(self.queue.len());
        let mut past_select = false;
        for request in self.queue.drain(..) {
            match request {
                Request::Image(image, binary) if !past_select => frames.push((image, binary)),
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
struct Flow {
    in_transit: usize,
    buffered: usize,
    parked: Option<VolumeStream>,
}

#[derive(Default)]
struct ImageSlot {
    pending: Option<(Box<render::ImageRequest>, bool, Option<Arc<Selected>>)>,
    running: bool,
}

/// One connection's state. Nothing in it is shared with other sessions.
pub struct Session {
    id: u64,
    service: Arc<Service>,
    sink: Arc<dyn Sink>,
    closed: AtomicBool,
    state: Mutex<LaneState>,
    flow: Mutex<Flow>,
    image: Mutex<ImageSlot>,
}

enum Pumped {
    Done,
    Parked,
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
        let mut flow = lock(&self.flow);
        flow.in_transit = flow.in_transit.saturating_sub(bytes);
        flow.buffered = buffered_amount;
        self.resume_if_room(flow);
    }

    /// The socket drained to `buffered_amount` bytes.
    pub fn on_drain(self: &Arc<Self>, buffered_amount: usize) {
        let mut flow = lock(&self.flow);
        flow.buffered = buffered_amount;
        self.resume_if_room(flow);
    }

    /// The connection closed: queued work is dropped, work in flight stops at its next step and
    /// nothing more reaches the sink.
    pub fn close(&self) {
        if self.closed.swap(true, Ordering::AcqRel) {
            return;
        }
        lock(&self.state).queue.clear();
        lock(&self.flow).parked = None;
        lock(&self.image).pending = None;
        tracing::info!(session = self.id, "session closed");
    }

    /// True once [`Session::close`] ran, or the process prepares to exit
    /// ([`crate::prepare_for_exit`]).
    pub fn is_closed(&self) -> bool {
        self.closed.load(Ordering::Acquire) || crate::workers::exiting()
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

    /// Hands a message to the sink at once, counting it as in transit.
    fn send_now(&self, message: Outbound) {
        if self.is_closed() {
            return;
        }
        lock(&self.flow).in_transit += message.bytes.len();
        self.sink.send(message);
    }

    fn send_json(&self, value: &impl serde::Serialize) {
        let bytes = serde_json::to_vec(value).expect("replies serialise");
        self.send_now(Outbound { bytes, binary: false, compress: true });
    }

    fn send_error(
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

    fn enqueue(self: &Arc<Self>, request: Request) {
        if let Request::Image(image, binary) = request {
            let mut state = lock(&self.state);
            if state.selects_pending > 0 {
                // Behind the FileSelect it follows.
                state.queue.push_back(Request::Image(image, binary));
                drop(state);
                return self.kick_lane();
            }
            let selected = state.selected.clone();
            drop(state);
            return self.queue_image(image, binary, selected);
        }
        let mut state = lock(&self.state);
        let queued = state.queue.iter().filter(|r| !matches!(r, Request::Image(..))).count()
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

    fn kick_lane(self: &Arc<Self>) {
        let mut state = lock(&self.state);
        if state.running {
            return;
        }
        state.running = true;
        drop(state);
        let session = Arc::clone(self);
        self.service.pool.spawn(move || session.run_lane());
    }

    /// Runs the lane's requests in order until it is empty or a brick stream parks.
    fn run_lane(self: &Arc<Self>) {
        loop {
            let request = {
                let mut state = lock(&self.state);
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
                Request::FileList(list) => match self.handle(kind, || self.file_list(&list)) {
                    Ok(reply) => self.send_json(&reply),
                    Err(error) => self.send_error(Some(kind.into()), id, error),
                },
                Request::FileSelect(select) => {
                    match self.handle(kind, || self.file_select(&select)) {
                        Ok((selected, reply)) => {
                            lock(&self.state).selected = Some(selected);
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
                    let mut state = lock(&self.state);
                    state.selects_pending -= 1;
                    let selected = state.selected.clone();
                    for (image, binary) in state.take_frames_before_next_select() {
                        self.queue_image(image, binary, selected.clone());
                    }
                }
                Request::Volume(volume) => {
                    match self.handle(kind, || self.volume_stream(&volume)) {
                        Ok(stream) => {
                            if let Pumped::Parked = self.pump(stream) {
                                // The lane stays marked running; `resume_if_room` continues it.
                                return;
                            }
                        }
                        Err(error) => self.send_error(Some(kind.into()), id, error),
                    }
                }
                Request::Image(image, binary) => {
                    // Only as a fallback: frames queued behind a FileSelect leave the queue
                    // when it ends (above), so none is normally left here.
                    let selected = lock(&self.state).selected.clone();
                    self.queue_image(image, binary, selected);
                }
            }
        }
    }

    /// Runs one request's handler (or one step of it) so that a panic inside becomes an
    /// `internal` Error for that request and the lane goes on (see `guard.rs`).
    fn handle<T>(&self, request: &str, work: impl FnOnce() -> Result<T>) -> Result<T> {
        guarded(request, || {
            #[cfg(test)]
            if lock(&self.service.panic_in).is_some_and(|target| target == request) {
                panic!("injected into the {request} handler");
            }
            work()
        })
    }

    fn selected(&self, from: Option<Arc<Selected>>) -> Result<Arc<Selected>> {
        from.ok_or_else(|| {
            ProtocolError::new(ErrorCode::NoFileSelected, "no cube selected: send FileSelect first")
        })
    }

    fn file_list(&self, request: &messages::FileListRequest) -> Result<messages::FileListReply> {
        let (directory, entries) =
            self.service.root.list(&request.directory, self.service.limits.max_list_entries)?;
        Ok(messages::FileListReply {
            message_type: "FileList",
            request_id: request.request_id,
            directory,
            entries,
        })
    }

    fn file_select(
        &self,
        request: &messages::FileSelectRequest,
    ) -> Result<(Arc<Selected>, messages::BigFileDimensions)> {
        let path = self.service.root.resolve(&request.file)?;
        if !path.is_file() {
            return Err(ProtocolError::new(
                ErrorCode::UnknownFile,
                format!("{:?} is not a file", request.file),
            ));
        }
        let cube = self.service.open_cube(&path)?;
        let stats = cube.statistics()?;
        let finite = |v: f64| v.is_finite().then_some(v);
        let noise_sigma = stats.histogram.as_ref().and_then(crate::volume::histogram_noise_sigma);
        let ladder = cube.ladder();
        let coarsest = ladder.coarsest();
        let reply = messages::BigFileDimensions {
            message_type: "BigFileDimensions",
            request_id: request.request_id,
            file: self.service.root.relative_name(&path),
            format: cube.format().name(),
            dimensions: cube.shape().to_array(),
            brick_size: cube::BRICK_SIZE,
            levels: cube
                .levels()
                .into_iter()
                .map(|info| messages::LevelDescription {
                    xy: info.level.xy,
                    z: info.level.z,
                    dimensions: info.dimensions,
                    bricks: info.bricks,
                    stored: info.stored,
                })
                .collect(),
            coarsest: messages::LevelRequest { xy: coarsest.xy, z: coarsest.z },
            statistics: messages::StatisticsDescription {
                min: finite(stats.min),
                max: finite(stats.max),
                mean: finite(stats.mean()),
                std_dev: finite(stats.std_dev()),
                noise_sigma,
                finite_count: stats.finite_count,
                nan_count: stats.nan_count,
                infinite_count: stats.infinite_count,
                histogram: stats.histogram.clone(),
            },
            axes: cube.axes().clone(),
            notes: cube.notes().to_vec(),
        };
        let selected =
            Arc::new(Selected { name: reply.file.clone(), cube: Arc::clone(&cube), noise_sigma });
        Ok((selected, reply))
    }

    fn volume_stream(&self, request: &messages::VolumeRequest) -> Result<VolumeStream> {
        let selected = self.selected(lock(&self.state).selected.clone())?;
        crate::volume::plan(request, selected, self.service.limits.max_bricks_per_request)
    }

    /// Streams bricks until done, or parks the stream when the window is full.
    fn pump(self: &Arc<Self>, mut stream: VolumeStream) -> Pumped {
        loop {
            if self.is_closed() {
                return Pumped::Done;
            }
            if let Some(message) = stream.ready.pop_front() {
                let mut flow = lock(&self.flow);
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
                self.send_error(Some("Volume".into()), stream.request_id, error);
                return Pumped::Done;
            }
        }
    }

    fn queue_image(
        self: &Arc<Self>,
        image: Box<render::ImageRequest>,
        binary: bool,
        selected: Option<Arc<Selected>>,
    ) {
        let mut slot = lock(&self.image);
        if let Some((superseded, ..)) = slot.pending.replace((image, binary, selected)) {
            tracing::debug!(session = self.id, id = ?superseded.request_id, "image request superseded");
        }
        if slot.running {
            return;
        }
        slot.running = true;
        drop(slot);
        let session = Arc::clone(self);
        self.service.pool.spawn(move || session.run_images());
    }

    fn run_images(self: &Arc<Self>) {
        loop {
            let (request, binary, selected) = {
                let mut slot = lock(&self.image);
                match slot.pending.take() {
                    Some(next) if !self.is_closed() => next,
                    _ => {
                        slot.running = false;
                        return;
                    }
                }
            };
            let result = self.handle("Image", || {
                let selected = self.selected(selected)?;
                let renderer = self.service.renderer()?;
                crate::image::render_reply(&renderer, &selected.cube, &request, binary)
            });
            if lock(&self.image).pending.is_some() {
                // A newer request is waiting: this frame is stale.
                tracing::debug!(session = self.id, id = ?request.request_id, "stale frame dropped");
                continue;
            }
            match result {
                Ok(message) => self.send_now(message),
                Err(error) => self.send_error(Some("Image".into()), request.request_id, error),
            }
        }
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        tracing::debug!(session = self.id, "session dropped");
    }
}

pub(crate) use crate::volume::VolumeStream;
