//! The boundary between C++ hosts and carta-volume's shared handlers: a `cxx::bridge` that
//! exposes [`protocol::Service`] as `carta_volume::Plugin` and [`protocol::Session`] as
//! `carta_volume::Session`, with replies leaving through a C++ `carta_volume::Sink` the host
//! implements. Built as a static library; `cpp/include/carta_volume/plugin.h` is what a host
//! includes.
//!
//! This crate knows no sockets and no uWebSockets: a host hands it frames and takes frames back.
//! It is the only place where Rust meets C++, so it is where errors become C++ exceptions and
//! where no panic may cross (each call catches unwinding and reports it as an exception).

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::Arc;

#[cxx::bridge(namespace = "carta_volume")]
mod ffi {
    /// How the plugin is set up; `DefaultPluginConfig` fills in the defaults.
    #[derive(Clone, Debug)]
    struct PluginConfig {
        /// The folder served; nothing outside it is reachable.
        root: String,
        /// Worker threads (0: one per core, at least 8).
        worker_threads: usize,
        /// Bytes of decoded bricks cached for all sessions.
        brick_cache_bytes: usize,
        /// Bytes of volume textures the renderer keeps on the GPU.
        gpu_texture_bytes: u64,
        /// Most cubes kept open for all sessions.
        open_cubes: usize,
        /// FITS files at least this large open with estimated statistics and an approximate
        /// coarsest level while one background pass computes the exact ones.
        estimate_above_bytes: u64,
        /// Where those exact results are kept between runs ("": not kept); never inside
        /// `root`. CARTA's own cache folder (e.g. `~/.carta/cache/volume`) is a good place.
        derived_cache_dir: String,
        /// Largest inbound frame, bytes.
        max_inbound_bytes: usize,
        /// Most bricks one Volume request may produce.
        max_bricks_per_request: usize,
        /// Most FileList, FileSelect and Volume requests queued or running per session.
        max_requests_in_flight: usize,
        /// Bytes written but not yet drained above which a session's brick stream waits.
        send_window_bytes: usize,
        /// Most entries a FileList reply lists.
        max_list_entries: usize,
        /// Whether a new session sends the root's FileList unasked. Off by default: CARTA's
        /// stock frontend logs an ICD warning for every frame it did not ask for, and arrives
        /// before REGISTER_VIEWER_ACK would; a plugin client asks with a FileList request.
        list_on_connect: bool,
        /// What draws stills: "auto" (wgpu on a hardware GPU, else the CPU ray caster), "cpu"
        /// or "gpu".
        renderer: String,
        /// Most samples one Image may take (pixels × samples along the longest ray).
        max_frame_samples: u64,
    }

    /// A host image's shape (`carta_volume::HostImage::Shape`).
    #[derive(Clone, Copy, Debug)]
    struct ImageShape {
        x: u64,
        y: u64,
        z: u64,
    }

    /// A FITS-style header entry (`carta_volume::HostImage::Header`).
    #[derive(Clone, Debug)]
    struct HeaderEntry {
        key: String,
        value: String,
    }

    /// A half-open box in full-resolution voxels (`carta_volume::HostImage::Read`).
    #[derive(Clone, Copy, Debug)]
    struct ImageRegion {
        x0: u64,
        x1: u64,
        y0: u64,
        y1: u64,
        z0: u64,
        z1: u64,
    }

    unsafe extern "C++" {
        include!("carta_volume/sink.h");
        include!("carta_volume/host_image.h");

        /// Implemented by the host: an image it opened.
        type HostImage;

        #[cxx_name = "Name"]
        fn name(self: &HostImage) -> Result<String>;
        #[cxx_name = "Shape"]
        fn shape(self: &HostImage) -> Result<ImageShape>;
        #[cxx_name = "Header"]
        fn header(self: &HostImage) -> Result<Vec<HeaderEntry>>;
        #[cxx_name = "Read"]
        fn read(self: &HostImage, region: &ImageRegion, out: &mut [f32]) -> Result<()>;

        /// Implemented by the host: where a session's replies go.
        type Sink;

        #[cxx_name = "Send"]
        fn send(self: &Sink, bytes: &[u8], binary: bool, compress: bool) -> Result<()>;

        /// Implemented by a host that routes the plugin's log into its own logger.
        type LogSink;

        #[cxx_name = "Log"]
        fn log(self: &LogSink, level: u8, target: &str, message: &str) -> Result<()>;
    }

    extern "Rust" {
        /// One per process: the served root, the worker pool, the caches and the renderer.
        /// Destroying it (before the process exits) waits up to 10 s for the work under way;
        /// close the sessions first so that their work stops at once.
        type Plugin;
        /// One per connection.
        type Session;

        /// The defaults for serving `root`.
        #[cxx_name = "DefaultPluginConfig"]
        fn default_plugin_config(root: &str) -> PluginConfig;

        /// Starts the plugin; throws when the root is not a readable folder or a setting is
        /// out of range.
        #[cxx_name = "NewPlugin"]
        fn new_plugin(config: &PluginConfig) -> Result<Box<Plugin>>;

        /// A session for a new connection; with `list_on_connect` it sends the root's FileList
        /// through `sink` at once.
        #[cxx_name = "OpenSession"]
        fn open_session(self: &Plugin, sink: SharedPtr<Sink>) -> Result<Box<Session>>;

        /// An inbound frame. Bad input is answered with an Error message, never an exception.
        #[cxx_name = "OnMessage"]
        fn on_message(self: &Session, data: &[u8], binary: bool) -> Result<()>;

        /// After the host wrote a frame the sink gave it: its size and the socket's buffered
        /// amount afterwards (uWS: `getBufferedAmount()`).
        #[cxx_name = "OnSent"]
        fn on_sent(self: &Session, bytes: usize, buffered_amount: usize) -> Result<()>;

        /// When the socket drained (uWS: the `drain` handler), with its buffered amount.
        #[cxx_name = "OnDrain"]
        fn on_drain(self: &Session, buffered_amount: usize) -> Result<()>;

        /// The connection closed: work in flight stops and nothing more reaches the sink.
        #[cxx_name = "Close"]
        fn close(self: &Session);

        #[cxx_name = "IsClosed"]
        fn is_closed(self: &Session) -> bool;

        /// The session's number, for logs.
        #[cxx_name = "Id"]
        fn id(self: &Session) -> u64;

        /// Registers an image the host opened (CARTA: OPEN_FILE) under its `file_id`, so that
        /// requests naming the id are served from its reads; an id registered before is
        /// replaced (and its image released). Reads the image's name, shape and header now, its
        /// voxels later from the plugin's threads. Throws when the id is out of range (0 to
        /// 2³¹−1) or the image cannot be served (an empty axis, a throwing description).
        #[cxx_name = "RegisterImage"]
        fn register_image(self: &Session, file_id: i32, image: SharedPtr<HostImage>) -> Result<()>;

        /// The host closed the image (CARTA: CLOSE_FILE): no read of it starts afterwards,
        /// work under way included; requests naming the id are refused. False when the id named
        /// no image. The plugin lets go of the image once the reads under way end.
        #[cxx_name = "ReleaseImage"]
        fn release_image(self: &Session, file_id: i32) -> bool;

        /// Sends the plugin's log (tracing) to stderr, filtered as `RUST_LOG` would be (for
        /// example "info" or "protocol=debug"); throws if the filter does not parse.
        #[cxx_name = "InitLogging"]
        fn init_logging(filter: &str) -> Result<()>;

        /// Sends the plugin's log, filtered as `RUST_LOG` would be, to `sink` (level, target,
        /// message) instead of stderr: one event per call, fields appended as `key=value`, no
        /// colours. Throws if the filter does not parse or logging is already set up.
        #[cxx_name = "SetLogSink"]
        fn set_log_sink(sink: SharedPtr<LogSink>, filter: &str) -> Result<()>;

        /// Readies the process for an `exit()` that does not destroy the plugin first, such as
        /// CARTA's `exit(0)` from its SIGINT handler: no plugin thread starts work afterwards,
        /// sessions send nothing, work under way stops at its next step, and it waits up to
        /// `wait_ms` for that work to end. True when none was left. Async-signal-safe (a flag
        /// and a polled counter, no lock, no allocation); the plugin's threads block SIGINT,
        /// SIGTERM, SIGHUP and SIGQUIT, so a handler never runs on one of them. For good: call
        /// it only on the way out.
        #[cxx_name = "PrepareForExit"]
        fn prepare_for_exit(wait_ms: u32) -> bool;

        /// The plugin's version.
        #[cxx_name = "Version"]
        fn version() -> &'static str;
    }
}

// SAFETY: `carta_volume::Sink` documents that `Send` may be called from any thread, at once
// from several; the host's implementation promises it.
unsafe impl Send for ffi::Sink {}
// SAFETY: as for `Send`: several threads may call `Send` at once.
unsafe impl Sync for ffi::Sink {}
// SAFETY: `carta_volume::HostImage` documents that `Read` may be called from any thread, at
// once from several; the host's implementation promises it (its other methods are called once,
// at registration).
unsafe impl Send for ffi::HostImage {}
// SAFETY: as for `Send`: several threads may read at once.
unsafe impl Sync for ffi::HostImage {}
// SAFETY: `carta_volume::LogSink` documents that `Log` may be called from any thread.
unsafe impl Send for ffi::LogSink {}
// SAFETY: as for `Send`: several threads may log at once.
unsafe impl Sync for ffi::LogSink {}

pub use ffi::PluginConfig;

/// Runs `work`, turning a panic into an error message, so that no unwinding reaches C++.
fn guarded<T>(what: &str, work: impl FnOnce() -> T) -> Result<T, String> {
    catch_unwind(AssertUnwindSafe(work)).map_err(|payload| {
        let reason =
            protocol::panic_message(payload.as_ref()).unwrap_or_else(|| "unknown panic".into());
        format!("carta-volume: {what} failed inside the plugin: {reason}")
    })
}

pub fn default_plugin_config(root: &str) -> PluginConfig {
    let defaults = protocol::Config::new(root);
    PluginConfig {
        root: root.to_string(),
        worker_threads: defaults.worker_threads,
        brick_cache_bytes: defaults.brick_cache_bytes,
        gpu_texture_bytes: defaults.gpu_texture_bytes,
        open_cubes: defaults.open_cubes,
        estimate_above_bytes: defaults.estimate_above_bytes,
        derived_cache_dir: String::new(),
        max_inbound_bytes: defaults.limits.max_inbound_bytes,
        max_bricks_per_request: defaults.limits.max_bricks_per_request,
        max_requests_in_flight: defaults.limits.max_requests_in_flight,
        send_window_bytes: defaults.limits.send_window_bytes,
        max_list_entries: defaults.limits.max_list_entries,
        list_on_connect: false,
        renderer: "auto".into(),
        max_frame_samples: defaults.limits.max_frame_samples,
    }
}

/// The protocol crate's configuration from the C++ one, field for field. Checked by
/// `protocol::Config::validate` (in `Service::new`), the rule every host shares.
pub fn service_config(config: &PluginConfig) -> Result<protocol::Config, String> {
    let mut service = protocol::Config::new(&config.root);
    service.worker_threads = config.worker_threads;
    service.brick_cache_bytes = config.brick_cache_bytes;
    service.gpu_texture_bytes = config.gpu_texture_bytes;
    service.open_cubes = config.open_cubes;
    service.estimate_above_bytes = config.estimate_above_bytes;
    service.derived_cache_dir =
        (!config.derived_cache_dir.is_empty()).then(|| config.derived_cache_dir.clone().into());
    service.limits.max_inbound_bytes = config.max_inbound_bytes;
    service.limits.max_bricks_per_request = config.max_bricks_per_request;
    service.limits.max_requests_in_flight = config.max_requests_in_flight;
    service.limits.send_window_bytes = config.send_window_bytes;
    service.limits.max_list_entries = config.max_list_entries;
    service.list_on_connect = config.list_on_connect;
    service.limits.max_frame_samples = config.max_frame_samples;
    service.renderer = config.renderer.parse().map_err(|e| format!("setting {e}"))?;
    Ok(service)
}

pub struct Plugin {
    service: Arc<protocol::Service>,
}

impl Drop for Plugin {
    fn drop(&mut self) {
        // The host is about to exit or unload us: no job may still be inside the renderer.
        let _ = guarded("Plugin destructor", || self.service.shutdown(protocol::SHUTDOWN_WAIT));
    }
}

pub fn new_plugin(config: &PluginConfig) -> Result<Box<Plugin>, String> {
    guarded("NewPlugin", || {
        let settings = service_config(config)
            .map_err(|error| format!("carta-volume: cannot start the plugin: {error}"))?;
        let service = protocol::Service::new(settings)
            .map_err(|error| format!("carta-volume: cannot start the plugin: {error}"))?;
        Ok(Box::new(Plugin { service }))
    })?
}

/// The host's sink, as the protocol crate sees it.
struct CppSink {
    sink: cxx::SharedPtr<ffi::Sink>,
}

impl protocol::Sink for CppSink {
    fn send(&self, message: protocol::Outbound) {
        let Some(sink) = self.sink.as_ref() else { return };
        if let Err(error) = sink.send(&message.bytes, message.binary, message.compress) {
            tracing::error!(%error, "the host's Sink::Send threw; a message was lost");
        }
    }
}

impl Plugin {
    fn open_session(&self, sink: cxx::SharedPtr<ffi::Sink>) -> Result<Box<Session>, String> {
        if sink.is_null() {
            return Err("carta-volume: OpenSession was given a null sink".into());
        }
        guarded("OpenSession", || {
            let sink = Arc::new(CppSink { sink });
            let session = protocol::Session::open(&self.service, sink);
            Box::new(Session { session })
        })
    }
}

pub struct Session {
    session: Arc<protocol::Session>,
}

impl Session {
    fn on_message(&self, data: &[u8], binary: bool) -> Result<(), String> {
        guarded("OnMessage", || self.session.on_message(data, binary))
    }

    fn on_sent(&self, bytes: usize, buffered_amount: usize) -> Result<(), String> {
        guarded("OnSent", || self.session.on_sent(bytes, buffered_amount))
    }

    fn on_drain(&self, buffered_amount: usize) -> Result<(), String> {
        guarded("OnDrain", || self.session.on_drain(buffered_amount))
    }

    fn close(&self) {
        let _ = guarded("Close", || self.session.close());
    }

    fn is_closed(&self) -> bool {
        self.session.is_closed()
    }

    fn id(&self) -> u64 {
        self.session.id()
    }
}

/// The host's image, as the cube crate sees it: its description read once.
struct CppImage {
    image: cxx::SharedPtr<ffi::HostImage>,
    info: cube::HostImageInfo,
}

impl CppImage {
    fn new(image: cxx::SharedPtr<ffi::HostImage>) -> Result<CppImage, String> {
        let Some(host) = image.as_ref() else {
            return Err("carta-volume: RegisterImage was given a null image".into());
        };
        fn threw(what: &'static str) -> impl Fn(cxx::Exception) -> String {
            move |error| format!("HostImage::{what} threw: {error}")
        }
        let name = host.name().map_err(threw("Name"))?;
        let shape = host.shape().map_err(threw("Shape"))?;
        let header = host.header().map_err(threw("Header"))?;
        let axis = |length: u64| usize::try_from(length).unwrap_or(usize::MAX);
        let info = cube::HostImageInfo {
            name,
            shape: [axis(shape.x), axis(shape.y), axis(shape.z)],
            header: header.into_iter().map(|entry| (entry.key, entry.value)).collect(),
        };
        Ok(CppImage { image, info })
    }
}

impl cube::HostImage for CppImage {
    fn info(&self) -> cube::HostImageInfo {
        self.info.clone()
    }

    fn read(&self, region: &cube::Region, out: &mut [f32]) -> Result<(), String> {
        let Some(host) = self.image.as_ref() else { return Err("no image".into()) };
        let [x0, y0, z0] = region.start.map(|v| v as u64);
        let [x1, y1, z1] = region.end.map(|v| v as u64);
        let region = ffi::ImageRegion { x0, x1, y0, y1, z0, z1 };
        host.read(&region, out).map_err(|error| format!("HostImage::Read threw: {error}"))
    }
}

impl Session {
    fn register_image(
        &self,
        file_id: i32,
        image: cxx::SharedPtr<ffi::HostImage>,
    ) -> Result<(), String> {
        guarded("RegisterImage", || {
            let image = CppImage::new(image).map_err(|e| format!("file_id {file_id}: {e}"))?;
            self.session
                .register_image(file_id.into(), Arc::new(image))
                .map_err(|error| format!("carta-volume: {error}"))
        })?
    }

    fn release_image(&self, file_id: i32) -> bool {
        guarded("ReleaseImage", || self.session.release_image(file_id.into())).unwrap_or(false)
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        // A host that destroys the session without Close must not get sends afterwards.
        let _ = guarded("Session destructor", || self.session.close());
    }
}

fn log_filter(filter: &str) -> Result<tracing_subscriber::EnvFilter, String> {
    tracing_subscriber::EnvFilter::try_new(filter)
        .map_err(|error| format!("carta-volume: log filter {filter:?}: {error}"))
}

pub fn init_logging(filter: &str) -> Result<(), String> {
    use std::io::IsTerminal;
    tracing_subscriber::fmt()
        .with_env_filter(log_filter(filter)?)
        .with_writer(std::io::stderr)
        // Colour codes only for a person at a terminal, never into a log file.
        .with_ansi(std::io::stderr().is_terminal())
        .try_init()
        .map_err(|error| format!("carta-volume: logging is already set up: {error}"))
}

pub fn set_log_sink(sink: cxx::SharedPtr<ffi::LogSink>, filter: &str) -> Result<(), String> {
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    if sink.is_null() {
        return Err("carta-volume: SetLogSink was given a null sink".into());
    }
    tracing_subscriber::registry()
        .with(log_filter(filter)?)
        .with(HostLog { sink })
        .try_init()
        .map_err(|error| format!("carta-volume: logging is already set up: {error}"))
}

/// A `tracing` layer that hands each event to the host's `LogSink`.
struct HostLog {
    sink: cxx::SharedPtr<ffi::LogSink>,
}

/// The event's message, then its other fields as `key=value`.
#[derive(Default)]
struct EventText {
    message: String,
    fields: String,
}

impl tracing::field::Visit for EventText {
    fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn std::fmt::Debug) {
        use std::fmt::Write;
        if field.name() == "message" {
            let _ = write!(self.message, "{value:?}");
        } else {
            let _ = write!(self.fields, " {}={value:?}", field.name());
        }
    }

    fn record_str(&mut self, field: &tracing::field::Field, value: &str) {
        if field.name() == "message" {
            self.message.push_str(value);
        } else {
            self.fields.push_str(&format!(" {}={value}", field.name()));
        }
    }
}

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for HostLog {
    fn on_event(&self, event: &tracing::Event<'_>, _: tracing_subscriber::layer::Context<'_, S>) {
        let Some(sink) = self.sink.as_ref() else { return };
        let metadata = event.metadata();
        let level = match *metadata.level() {
            tracing::Level::ERROR => 0,
            tracing::Level::WARN => 1,
            tracing::Level::INFO => 2,
            tracing::Level::DEBUG => 3,
            tracing::Level::TRACE => 4,
        };
        let mut text = EventText::default();
        event.record(&mut text);
        text.message.push_str(&text.fields);
        // A throwing host logger must not take the plugin down; there is nowhere left to say so.
        let _ = sink.log(level, metadata.target(), &text.message);
    }
}

pub fn prepare_for_exit(wait_ms: u32) -> bool {
    protocol::prepare_for_exit(std::time::Duration::from_millis(wait_ms.into()))
}

pub fn version() -> &'static str {
    env!("CARGO_PKG_VERSION")
}
