//! The standalone host: the protocol crate's service on uWebSockets (the same C++ library, and
//! the same behaviour settings, as CARTA's backend), for frontend developers and for the
//! conformance suite.
//!
//! Threading follows CARTA: one event-loop thread owns every socket; the protocol's workers
//! hand replies to a queue and wake the loop with `uws_loop_defer`, the only thread-safe call in
//! uWebSockets; the loop writes them and reports what it wrote and what the socket still
//! buffers, which is how the protocol paces itself. This crate holds no application logic.
//!
//! It must not know the messages: it moves frames, hands out the files it is given, and lets
//! in only whom the access rules admit (`access.rs`).

pub mod access;
mod uws;

pub use access::Access;
pub use uws::{Page, Pages};

use std::collections::HashMap;
use std::net::IpAddr;
use std::path::PathBuf;
use std::sync::Arc;

use parking_lot::{Mutex, RwLock};

use protocol::{Outbound, Service, Session, Sink};

/// What went wrong starting or running the host.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// The service could not start (bad root, no threads).
    #[error("{0}")]
    Service(#[from] protocol::ProtocolError),
    /// The listening socket could not be opened.
    #[error("cannot listen on {host}:{port} (in use, or not an address of this machine)")]
    Listen {
        /// The host asked for.
        host: String,
        /// The port asked for.
        port: u16,
    },
    /// An option is unusable.
    #[error("{0}")]
    Options(String),
}

/// How to serve.
#[derive(Clone, Debug)]
pub struct ServeOptions {
    /// The protocol service's configuration (served root, threads, caches, limits).
    pub config: protocol::Config,
    /// Address to bind (loopback by default).
    pub host: IpAddr,
    /// Port (0: any free port; the one chosen is reported).
    pub port: u16,
    /// Files answered to plain GET requests on the same port (the browser client); None: 404.
    pub pages: Option<Pages>,
    /// Who may connect: the Origin rule and the token (`access.rs`).
    pub access: Access,
}

/// Settings that mirror CARTA's backend (REFERENCE.md §2): a dedicated 256 KiB compressor per
/// socket, 256 MiB inbound frames (the protocol enforces its own, smaller limit with a proper
/// Error), no backpressure limit (uWebSockets would silently drop sends past it; the protocol
/// paces itself instead).
pub const MAX_PAYLOAD_LENGTH: u32 = 256 << 20;

/// How long a stopping server waits for its clients to answer the close frame before it
/// closes their connections itself: a client that reads nothing (its socket still holding
/// unsent bytes) or vanished without a FIN would otherwise keep the loop, and the process,
/// alive until its idle timeout.
pub const CLOSE_GRACE: std::time::Duration = std::time::Duration::from_secs(2);

/// One message on its way to the loop.
struct Pending {
    connection: u64,
    message: Outbound,
}

/// What worker threads share with the loop.
struct Mailbox {
    queue: Mutex<Vec<Pending>>,
    /// Held for reading while deferring to the loop; taken for writing when the loop ends, so
    /// no thread defers onto a loop that is gone.
    alive: RwLock<bool>,
    waker: std::sync::OnceLock<uws::Waker>,
}

impl Mailbox {
    fn post(self: &Arc<Self>, connection: u64, message: Outbound) {
        let alive = self.alive.read();
        if !*alive {
            return;
        }
        let first = {
            let mut queue = self.queue.lock();
            queue.push(Pending { connection, message });
            queue.len() == 1
        };
        if first {
            // One wake-up per batch: the loop takes everything queued when it runs.
            if let Some(waker) = self.waker.get() {
                waker.wake();
            }
        }
    }
}

struct ConnectionSink {
    connection: u64,
    mailbox: Arc<Mailbox>,
}

impl Sink for ConnectionSink {
    fn send(&self, message: Outbound) {
        self.mailbox.post(self.connection, message);
    }
}

/// Loop-thread state: the open connections.
struct Host {
    service: Arc<Service>,
    mailbox: Arc<Mailbox>,
    connections: HashMap<u64, (uws::Socket, Arc<Session>)>,
    by_socket: HashMap<uws::Socket, u64>,
    next_connection: u64,
    stopping: bool,
}

impl uws::Handler for Host {
    fn open(&mut self, socket: uws::Socket) {
        if self.stopping {
            // SAFETY: on the loop, in the socket's `open` event.
            unsafe { socket.end(1001, "the server is shutting down") };
            return;
        }
        self.next_connection += 1;
        let connection = self.next_connection;
        let sink = Arc::new(ConnectionSink { connection, mailbox: Arc::clone(&self.mailbox) });
        let session = protocol::Session::open(&self.service, sink);
        tracing::debug!(connection, session = session.id(), "connection opened");
        self.connections.insert(connection, (socket, session));
        self.by_socket.insert(socket, connection);
    }

    fn message(&mut self, socket: uws::Socket, data: &[u8], binary: bool) {
        if let Some(session) = self.session_of(socket) {
            session.on_message(data, binary);
        }
    }

    fn drain(&mut self, socket: uws::Socket) {
        if let Some(session) = self.session_of(socket) {
            // SAFETY: on the loop, in the socket's `drain` event.
            session.on_drain(unsafe { socket.buffered_amount() });
        }
    }

    fn close(&mut self, socket: uws::Socket, code: i32) {
        if let Some(connection) = self.by_socket.remove(&socket) {
            if let Some((_, session)) = self.connections.remove(&connection) {
                tracing::debug!(connection, code, "connection closed");
                session.close();
            }
        }
    }

    fn deferred(&mut self) {
        let batch = std::mem::take(&mut *self.mailbox.queue.lock());
        for Pending { connection, message } in batch {
            // A reply for a connection that closed meanwhile is dropped.
            let Some((socket, session)) = self.connections.get(&connection).cloned() else {
                continue;
            };
            let length = message.bytes.len();
            // SAFETY: on the loop; `connections` holds a socket from its `open` to its `close`.
            let buffered = unsafe {
                socket.send(&message.bytes, message.binary, message.compress);
                socket.buffered_amount()
            };
            session.on_sent(length, buffered);
        }
    }

    fn stop(&mut self) {
        self.stopping = true;
        for (socket, _) in self.connections.values() {
            // SAFETY: on the loop; `connections` holds a socket from its `open` to its `close`.
            unsafe { socket.end(1001, "the server is shutting down") };
        }
    }
}

impl Host {
    fn session_of(&self, socket: uws::Socket) -> Option<Arc<Session>> {
        let connection = self.by_socket.get(&socket)?;
        self.connections.get(connection).map(|(_, session)| Arc::clone(session))
    }
}

/// Blocks SIGINT and SIGTERM in the calling thread and every thread it starts later, so that
/// [`serve`]'s signal thread receives them. Call it first thing in `main` when other threads
/// start before `serve` (it is called by `serve` too).
pub fn block_stop_signals() {
    uws::block_stop_signals();
}

/// Serves until SIGINT or SIGTERM; `ready` is told the port once listening.
pub fn serve(options: ServeOptions, ready: impl FnOnce(u16)) -> Result<(), ServerError> {
    if !options.host.is_ipv4() && !options.host.is_ipv6() {
        return Err(ServerError::Options(format!("{} is not an IP address", options.host)));
    }
    // The signals go to a thread of ours, not to whichever thread the kernel picks: blocked
    // here before any other thread exists, so every thread inherits the mask.
    let signals = uws::block_stop_signals();
    let service = Service::new(options.config.clone())?;
    let app = uws::App::new();
    let mailbox = Arc::new(Mailbox {
        queue: Mutex::new(Vec::new()),
        alive: RwLock::new(true),
        waker: std::sync::OnceLock::new(),
    });
    let host = Host {
        service: Arc::clone(&service),
        mailbox: Arc::clone(&mailbox),
        connections: HashMap::new(),
        by_socket: HashMap::new(),
        next_connection: 0,
        stopping: false,
    };
    let mut running = app.websocket("/*", MAX_PAYLOAD_LENGTH, host, options.access.clone());
    if let Some(pages) = options.pages {
        running.serve_pages(pages, options.access.clone());
    }
    let _ = mailbox.waker.set(running.waker());
    let port = running.listen(&options.host.to_string(), options.port).ok_or_else(|| {
        ServerError::Listen { host: options.host.to_string(), port: options.port }
    })?;
    tracing::info!(host = %options.host, port, root = %service.root().path().display(), "listening");
    let stopper = running.stop_handle();
    let forcer = running.force_stop_handle();
    let loop_alive = Arc::clone(&mailbox);
    std::thread::Builder::new()
        .name("cvol-signals".into())
        .spawn(move || {
            let signal = uws::wait_for(&signals);
            tracing::info!(signal, "stopping");
            stopper.wake();
            // Clients get a close frame and this long to answer it; then the rest is cut.
            std::thread::sleep(CLOSE_GRACE);
            let alive = loop_alive.alive.read();
            if *alive {
                tracing::info!("closing the connections that did not close");
                forcer.wake();
            }
        })
        .map_err(|error| ServerError::Options(error.to_string()))?;
    ready(port);
    running.run();
    // No thread may defer onto the loop from here on.
    *mailbox.alive.write() = false;
    for (_, session) in running.handler().connections.drain().map(|(_, c)| c) {
        session.close();
    }
    service.shutdown(protocol::SHUTDOWN_WAIT);
    tracing::info!("stopped");
    Ok(())
}

/// The folder a command line's `DIR` argument names, checked.
pub fn served_folder(dir: &std::path::Path) -> Result<PathBuf, ServerError> {
    let canonical = dir
        .canonicalize()
        .map_err(|error| ServerError::Options(format!("{}: {error}", dir.display())))?;
    if !canonical.is_dir() {
        return Err(ServerError::Options(format!("{} is not a folder", dir.display())));
    }
    Ok(canonical)
}
