//! A small safe layer over uWebSockets' C API: an app with one WebSocket route (and plain GET
//! requests answered from a table of files), a handler trait called on the loop thread, and a
//! waker that other threads use to run code there.
//!
//! Every callback runs on the loop thread. A callback that uWebSockets makes while another is
//! still running (a send that closes its socket, say) is queued and delivered right after, so
//! the handler never sees two calls at once and no event is lost.

use std::cell::{Cell, RefCell};
use std::collections::VecDeque;
use std::ffi::{c_char, c_int, c_void, CString};
use std::panic::AssertUnwindSafe;

use uwebsockets_sys as ffi;

use crate::access::{Access, RequestHead, Verdict};

/// What the host does with socket events; all on the loop thread.
pub trait Handler {
    /// A WebSocket connected.
    fn open(&mut self, socket: Socket);
    /// A frame arrived.
    fn message(&mut self, socket: Socket, data: &[u8], binary: bool);
    /// The socket's send buffer drained.
    fn drain(&mut self, socket: Socket);
    /// The socket closed; it must not be used after this returns.
    fn close(&mut self, socket: Socket, code: i32);
    /// Another thread asked the loop to run (see [`Waker`]).
    fn deferred(&mut self);
    /// Stop was requested: close every socket.
    fn stop(&mut self);
}

/// A WebSocket, valid on the loop thread from its `open` to its `close`. It is a handle, not
/// an owner: comparing and hashing it is always safe, using it is not (see each method).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Socket(*mut ffi::uws_websocket_t);

impl Socket {
    /// Sends one frame (never dropped: the route has no backpressure limit).
    ///
    /// # Safety
    ///
    /// On the loop thread, between the socket's `open` and its `close` event.
    pub unsafe fn send(&self, bytes: &[u8], binary: bool, compress: bool) {
        let opcode = if binary { ffi::uws_opcode_t_BINARY } else { ffi::uws_opcode_t_TEXT };
        // SAFETY: the socket is open (the caller's promise) and the bytes outlive the call,
        // which copies them.
        unsafe {
            ffi::uws_ws_send_with_options(
                0,
                self.0,
                bytes.as_ptr().cast::<c_char>(),
                bytes.len(),
                opcode,
                compress,
                true,
            );
        }
    }

    /// Bytes written to the socket but not yet to the network.
    ///
    /// # Safety
    ///
    /// As for [`Socket::send`].
    pub unsafe fn buffered_amount(&self) -> usize {
        // SAFETY: the socket is open (the caller's promise).
        unsafe { ffi::uws_ws_get_buffered_amount(0, self.0) as usize }
    }

    /// Closes with a status code and reason.
    ///
    /// # Safety
    ///
    /// As for [`Socket::send`]; the socket's `close` event follows.
    pub unsafe fn end(&self, code: i32, reason: &str) {
        // SAFETY: the socket is open (the caller's promise); uWebSockets copies the reason.
        unsafe { ffi::uws_ws_end(0, self.0, code, reason.as_ptr().cast::<c_char>(), reason.len()) }
    }
}

enum Event {
    Open(Socket),
    Message(Socket, Vec<u8>, bool),
    Drain(Socket),
    Close(Socket, i32),
    Deferred,
    Stop,
    ForceStop,
}

struct State<H> {
    handler: RefCell<H>,
    access: Access,
    queued: RefCell<VecDeque<Event>>,
    listen_socket: Cell<*mut ffi::us_listen_socket_t>,
    app: *mut ffi::uws_app_t,
}

impl<H: Handler> State<H> {
    /// Delivers `event` now, or after the callback under way when there is one.
    fn deliver(&self, event: Event) {
        let Ok(mut handler) = self.handler.try_borrow_mut() else {
            self.queued.borrow_mut().push_back(event);
            return;
        };
        let mut next = Some(event);
        while let Some(event) = next {
            self.handle(&mut handler, event);
            next = self.queued.borrow_mut().pop_front();
        }
    }

    fn handle(&self, handler: &mut H, event: Event) {
        // A panic must not unwind into C++; log it and carry on with the next event.
        let result = std::panic::catch_unwind(AssertUnwindSafe(|| match event {
            Event::Open(socket) => handler.open(socket),
            Event::Message(socket, data, binary) => handler.message(socket, &data, binary),
            Event::Drain(socket) => handler.drain(socket),
            Event::Close(socket, code) => handler.close(socket, code),
            Event::Deferred => handler.deferred(),
            Event::Stop => {
                let listen = self.listen_socket.replace(std::ptr::null_mut());
                if !listen.is_null() {
                    // SAFETY: the listen socket is open until closed here, once.
                    unsafe { ffi::us_listen_socket_close(0, listen) };
                }
                handler.stop();
            }
            // Whatever is still open (a peer that never answers the close frame, or reads
            // nothing while its socket holds unsent bytes): closed at once, so the loop ends.
            // SAFETY: the app is live until the loop ends, and this runs on the loop.
            Event::ForceStop => unsafe { ffi::uws_app_close(0, self.app) },
        }));
        if result.is_err() {
            tracing::error!("a socket handler panicked; the event was dropped");
        }
    }
}

/// The state a callback's `user` pointer carries.
///
/// # Safety
///
/// `user` is the `State<H>` that `App::websocket` leaked for the lifetime of the loop, and the
/// callback runs on the loop (uWebSockets calls its callbacks nowhere else).
unsafe fn state<'a, H>(user: *mut c_void) -> &'a State<H> {
    // SAFETY: the caller's promise: a live, leaked `State<H>`, only read through `&`.
    unsafe { &*(user as *const State<H>) }
}

// The trampolines below are what uWebSockets calls, on the loop, with the `user` pointer it was
// registered with (`App::websocket`) and, for socket events, the socket the event is about,
// open for the duration of the call. Each is `unsafe extern "C"` because C calls it with
// those promises; each `unsafe` block inside relies on them alone.

unsafe extern "C" fn on_open<H: Handler>(ws: *mut ffi::uws_websocket_t, user: *mut c_void) {
    // SAFETY: `user` is the registered state (see above).
    unsafe { state::<H>(user) }.deliver(Event::Open(Socket(ws)));
}

unsafe extern "C" fn on_message<H: Handler>(
    ws: *mut ffi::uws_websocket_t,
    message: *const c_char,
    length: usize,
    opcode: ffi::uws_opcode_t,
    user: *mut c_void,
) {
    // SAFETY: `user` is the registered state (see above).
    let state = unsafe { state::<H>(user) };
    let data = if length == 0 {
        &[][..]
    } else {
        // SAFETY: uWebSockets passes a valid buffer of `length` bytes for this call.
        unsafe { std::slice::from_raw_parts(message.cast::<u8>(), length) }
    };
    let binary = opcode == ffi::uws_opcode_t_BINARY;
    let socket = Socket(ws);
    // The common case lends the frame to the handler; only a reentrant delivery copies it.
    match state.handler.try_borrow_mut() {
        Ok(mut handler) => {
            let result = std::panic::catch_unwind(AssertUnwindSafe(|| {
                handler.message(socket, data, binary)
            }));
            if result.is_err() {
                tracing::error!("the message handler panicked; the frame was dropped");
            }
            loop {
                let next = state.queued.borrow_mut().pop_front();
                match next {
                    Some(event) => state.handle(&mut handler, event),
                    None => break,
                }
            }
        }
        Err(_) => {
            state.queued.borrow_mut().push_back(Event::Message(socket, data.to_vec(), binary))
        }
    }
}

unsafe extern "C" fn on_drain<H: Handler>(ws: *mut ffi::uws_websocket_t, user: *mut c_void) {
    // SAFETY: `user` is the registered state (see above).
    unsafe { state::<H>(user) }.deliver(Event::Drain(Socket(ws)));
}

unsafe extern "C" fn on_close<H: Handler>(
    ws: *mut ffi::uws_websocket_t,
    code: c_int,
    _message: *const c_char,
    _length: usize,
    user: *mut c_void,
) {
    // SAFETY: `user` is the registered state (see above).
    unsafe { state::<H>(user) }.deliver(Event::Close(Socket(ws), code));
}

unsafe extern "C" fn on_deferred<H: Handler>(user: *mut c_void) {
    // SAFETY: `user` is the registered state (see above).
    unsafe { state::<H>(user) }.deliver(Event::Deferred);
}

unsafe extern "C" fn on_stop<H: Handler>(user: *mut c_void) {
    // SAFETY: `user` is the registered state (see above).
    unsafe { state::<H>(user) }.deliver(Event::Stop);
}

unsafe extern "C" fn on_force_stop<H: Handler>(user: *mut c_void) {
    // SAFETY: `user` is the registered state (see above).
    unsafe { state::<H>(user) }.deliver(Event::ForceStop);
}

unsafe extern "C" fn on_listen<H: Handler>(
    listen_socket: *mut ffi::us_listen_socket_t,
    _config: ffi::uws_app_listen_config_t,
    user: *mut c_void,
) {
    // SAFETY: `user` is the registered state (see above).
    unsafe { state::<H>(user) }.listen_socket.set(listen_socket);
}

/// A uWebSockets app (plain TCP) on this thread's loop.
pub struct App {
    app: *mut ffi::uws_app_t,
}

impl App {
    /// A new app.
    pub fn new() -> App {
        // SAFETY: plain TCP needs no options; a zeroed struct is "none".
        let app = unsafe { ffi::uws_create_app(0, std::mem::zeroed()) };
        assert!(!app.is_null(), "uWebSockets could not create its app");
        App { app }
    }

    /// One WebSocket route handled by `handler`, with CARTA's settings; upgrades that `access`
    /// refuses get 403.
    pub fn websocket<H: Handler>(
        self,
        pattern: &str,
        max_payload: u32,
        handler: H,
        access: Access,
    ) -> Running<H> {
        let state = Box::into_raw(Box::new(State {
            handler: RefCell::new(handler),
            access,
            queued: RefCell::new(VecDeque::new()),
            listen_socket: Cell::new(std::ptr::null_mut()),
            app: self.app,
        }));
        // SAFETY: zeroed is the C API's "no handler / default" for every field set below.
        let mut behavior: ffi::uws_socket_behavior_t = unsafe { std::mem::zeroed() };
        behavior.compression = ffi::uws_compress_options_t_DEDICATED_COMPRESSOR_256KB;
        behavior.maxPayloadLength = max_payload;
        behavior.idleTimeout = 120;
        behavior.maxBackpressure = 0;
        behavior.closeOnBackpressureLimit = false;
        behavior.resetIdleTimeoutOnSend = false;
        behavior.sendPingsAutomatically = true;
        behavior.upgrade = Some(on_upgrade::<H>);
        behavior.open = Some(on_open::<H>);
        behavior.message = Some(on_message::<H>);
        behavior.drain = Some(on_drain::<H>);
        behavior.close = Some(on_close::<H>);
        let pattern = CString::new(pattern).expect("no NUL in the route");
        // SAFETY: the app is live; the state outlives the loop (freed in `Running::drop`).
        unsafe { ffi::uws_ws(0, self.app, pattern.as_ptr(), behavior, state.cast()) };
        Running { app: self.app, state, pages: std::ptr::null_mut() }
    }
}

/// An app with its route, ready to listen and run.
pub struct Running<H: Handler> {
    app: *mut ffi::uws_app_t,
    state: *mut State<H>,
    pages: *mut PageRoute,
}

/// Runs code on the loop thread from any thread.
#[derive(Clone, Copy)]
pub struct Waker {
    loop_: *mut ffi::us_loop_t,
    target: *mut c_void,
    callback: unsafe extern "C" fn(*mut c_void),
}

// SAFETY: `uws_loop_defer` is uWebSockets' thread-safe call; the pointers are only passed to it,
// and the owner stops every use before the loop ends (see `Mailbox::alive` in lib.rs).
unsafe impl Send for Waker {}
// SAFETY: as for `Send`: `wake` only passes the pointers to `uws_loop_defer`.
unsafe impl Sync for Waker {}

impl Waker {
    /// Asks the loop to make its callback soon.
    pub fn wake(&self) {
        // SAFETY: see the `Send` implementation.
        unsafe { ffi::uws_loop_defer(self.loop_, Some(self.callback), self.target) }
    }
}

impl<H: Handler> Running<H> {
    /// Listens on `host:port`; the port bound (useful with port 0), or `None` when it failed.
    pub fn listen(&mut self, host: &str, port: u16) -> Option<u16> {
        let host = CString::new(host).ok()?;
        let config =
            ffi::uws_app_listen_config_t { port: port as c_int, host: host.as_ptr(), options: 0 };
        // SAFETY: the app and state are live; uWebSockets calls back before returning.
        unsafe {
            ffi::uws_app_listen_with_config(
                0,
                self.app,
                config,
                Some(on_listen::<H>),
                self.state.cast(),
            )
        };
        // SAFETY: the state lives as long as the loop (leaked by `App::websocket`).
        let listen = unsafe { &*self.state }.listen_socket.get();
        if listen.is_null() {
            return None;
        }
        // SAFETY: a listen socket is a socket for this query.
        let bound = unsafe { ffi::us_socket_local_port(0, listen.cast()) };
        u16::try_from(bound).ok()
    }

    fn waker_with(&self, callback: unsafe extern "C" fn(*mut c_void)) -> Waker {
        // SAFETY: called on the loop thread, which owns this loop.
        let loop_ = unsafe { ffi::uws_get_loop() };
        Waker { loop_, target: self.state.cast(), callback }
    }

    /// A waker that makes the loop call [`Handler::deferred`].
    pub fn waker(&self) -> Waker {
        self.waker_with(on_deferred::<H>)
    }

    /// A waker that stops listening and makes the loop call [`Handler::stop`]; the loop then
    /// ends once every socket has closed.
    pub fn stop_handle(&self) -> Waker {
        self.waker_with(on_stop::<H>)
    }

    /// A waker that closes every socket at once (after [`Running::stop_handle`]'s graceful
    /// close has had its time).
    pub fn force_stop_handle(&self) -> Waker {
        self.waker_with(on_force_stop::<H>)
    }

    /// Runs the loop until nothing is left to wait for.
    pub fn run(&mut self) {
        // SAFETY: the app is live and this is its thread.
        unsafe { ffi::uws_app_run(0, self.app) }
    }

    /// The handler, once the loop has ended.
    pub fn handler(&mut self) -> std::cell::RefMut<'_, H> {
        // SAFETY: the state lives until `Drop` (leaked by `App::websocket`), and `&mut self`
        // keeps this borrow within it.
        unsafe { &*self.state }.handler.borrow_mut()
    }
}

impl<H: Handler> Drop for Running<H> {
    fn drop(&mut self) {
        // SAFETY: the loop has ended (or never ran); nothing refers to the state any more.
        unsafe {
            let state = Box::from_raw(self.state);
            ffi::uws_app_destroy(0, state.app);
            if !self.pages.is_null() {
                drop(Box::from_raw(self.pages));
            }
        }
    }
}

/// A file served over HTTP on the WebSocket's port.
#[derive(Clone, Copy, Debug)]
pub struct Page {
    /// Its bytes.
    pub bytes: &'static [u8],
    /// Its `Content-Type`.
    pub mime: &'static str,
}

/// The file for a URL's path (query removed), if any.
pub type Pages = fn(&str) -> Option<Page>;

struct PageRoute {
    pages: Pages,
    access: Access,
}

impl<H: Handler> Running<H> {
    /// Answers GET requests that are not WebSocket upgrades (uWebSockets' WebSocket route
    /// yields those to the next route) from `pages`, as `access` allows; anything else is 404.
    pub fn serve_pages(&mut self, pages: Pages, access: Access) {
        assert!(self.pages.is_null(), "one page route");
        self.pages = Box::into_raw(Box::new(PageRoute { pages, access }));
        // SAFETY: the app is live; the route outlives the loop (freed in `Drop`).
        unsafe { ffi::uws_app_get(0, self.app, c"/*".as_ptr(), Some(on_get), self.pages.cast()) }
    }
}

/// A header's bytes as uWebSockets holds them (valid during the callback), or an empty slice.
unsafe fn raw_header<'a>(req: *mut ffi::uws_req_t, lower_case_name: &str) -> &'a [u8] {
    let mut value: *const c_char = std::ptr::null();
    // SAFETY: `req` is valid during the callback; the name is lower case as uWS requires.
    let length = unsafe {
        ffi::uws_req_get_header(
            req,
            lower_case_name.as_ptr().cast(),
            lower_case_name.len(),
            &mut value,
        )
    };
    if value.is_null() || length == 0 {
        &[]
    } else {
        // SAFETY: uWebSockets gives `length` valid bytes.
        unsafe { std::slice::from_raw_parts(value.cast::<u8>(), length) }
    }
}

fn text(bytes: &[u8]) -> Option<String> {
    (!bytes.is_empty()).then(|| String::from_utf8_lossy(bytes).into_owned())
}

/// What the access rules look at.
unsafe fn request_head(req: *mut ffi::uws_req_t) -> RequestHead {
    let mut value: *const c_char = std::ptr::null();
    // SAFETY: as for `raw_header`.
    let length = unsafe { ffi::uws_req_get_query(req, c"token".as_ptr(), 5, &mut value) };
    let query_token = if value.is_null() || length == 0 {
        None
    } else {
        // SAFETY: uWebSockets gives `length` valid bytes.
        text(unsafe { std::slice::from_raw_parts(value.cast::<u8>(), length) })
    };
    // SAFETY: `req` is valid during the callback that called this.
    unsafe {
        RequestHead {
            origin: text(raw_header(req, "origin")),
            host: text(raw_header(req, "host")),
            query_token,
            authorization: text(raw_header(req, "authorization")),
            cookie: text(raw_header(req, "cookie")),
        }
    }
}

fn respond(res: *mut ffi::uws_res_t, status: &str, mime: &str, body: &[u8], cookie: Option<&str>) {
    let header = |key: &str, value: &str| {
        // SAFETY: `res` is the live response of this callback; the strings outlive the call.
        unsafe {
            ffi::uws_res_write_header(
                0,
                res,
                key.as_ptr().cast(),
                key.len(),
                value.as_ptr().cast(),
                value.len(),
            )
        }
    };
    // SAFETY: as above; uWebSockets copies what it is given before returning.
    unsafe { ffi::uws_res_write_status(0, res, status.as_ptr().cast(), status.len()) };
    header("Content-Type", mime);
    // The page is the dev server's own and changes with the binary: never cached stale.
    header("Cache-Control", "no-cache");
    header("X-Content-Type-Options", "nosniff");
    if let Some(cookie) = cookie {
        header("Set-Cookie", cookie);
    }
    // SAFETY: as above.
    unsafe { ffi::uws_res_end(0, res, body.as_ptr().cast(), body.len(), false) };
}

fn forbidden(res: *mut ffi::uws_res_t, reason: &str) {
    respond(
        res,
        "403 Forbidden",
        "text/plain; charset=utf-8",
        format!("{reason}\n").as_bytes(),
        None,
    );
}

unsafe extern "C" fn on_get(res: *mut ffi::uws_res_t, req: *mut ffi::uws_req_t, user: *mut c_void) {
    // SAFETY: `user` is the `PageRoute` `serve_pages` registered, alive until the app goes.
    let route = unsafe { &*(user as *const PageRoute) };
    // SAFETY: `req` is valid during this callback.
    let head = unsafe { request_head(req) };
    // SAFETY: as above.
    let url = unsafe { request_path(req) };
    let cookie = match route.access.check_page(&head) {
        Verdict::Refuse(reason) => {
            tracing::warn!(path = %String::from_utf8_lossy(url), "refused a page request: {reason}");
            return forbidden(res, &reason);
        }
        Verdict::AllowSettingCookie(cookie) => Some(cookie),
        Verdict::Allow => None,
    };
    let page = std::str::from_utf8(url)
        .ok()
        .and_then(|path| std::panic::catch_unwind(|| (route.pages)(path)).ok().flatten());
    match page {
        Some(page) => respond(res, "200 OK", page.mime, page.bytes, cookie.as_deref()),
        None => respond(res, "404 Not Found", "text/plain; charset=utf-8", b"not found\n", None),
    }
}

/// The request's path, without its query.
unsafe fn request_path<'a>(req: *mut ffi::uws_req_t) -> &'a [u8] {
    let mut url: *const c_char = std::ptr::null();
    // SAFETY: `req` is valid during the callback; the URL it points to too.
    let length = unsafe { ffi::uws_req_get_url(req, &mut url) };
    if url.is_null() || length == 0 {
        &[]
    } else {
        // SAFETY: uWebSockets gives `length` valid bytes.
        unsafe { std::slice::from_raw_parts(url.cast::<u8>(), length) }
    }
}

unsafe extern "C" fn on_upgrade<H: Handler>(
    res: *mut ffi::uws_res_t,
    req: *mut ffi::uws_req_t,
    context: *mut ffi::uws_socket_context_t,
    user: *mut c_void,
) {
    // SAFETY: `user` is the registered state (see above).
    let state = unsafe { state::<H>(user) };
    // SAFETY: `req` is valid during this callback, and so are the header bytes below, which
    // uws_res_upgrade copies.
    let head = unsafe { request_head(req) };
    match state.access.check_upgrade(&head) {
        // SAFETY: as above; `res` and `context` are this upgrade's, valid during the callback.
        Verdict::Allow | Verdict::AllowSettingCookie(_) => unsafe {
            let key = raw_header(req, "sec-websocket-key");
            let protocol = raw_header(req, "sec-websocket-protocol");
            let extensions = raw_header(req, "sec-websocket-extensions");
            ffi::uws_res_upgrade(
                0,
                res,
                std::ptr::null_mut(),
                key.as_ptr().cast(),
                key.len(),
                protocol.as_ptr().cast(),
                protocol.len(),
                extensions.as_ptr().cast(),
                extensions.len(),
                context,
            )
        },
        Verdict::Refuse(reason) => {
            tracing::warn!(
                origin = head.origin.as_deref().unwrap_or("(none)"),
                "refused a WebSocket upgrade: {reason}"
            );
            forbidden(res, &reason);
        }
    }
}

/// Blocks SIGINT and SIGTERM on this thread (and the threads it starts).
pub fn block_stop_signals() -> libc::sigset_t {
    // SAFETY: plain libc signal-mask calls on a local set.
    unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGINT);
        libc::sigaddset(&mut set, libc::SIGTERM);
        libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut());
        set
    }
}

/// Waits for one of the blocked signals; returns its number.
pub fn wait_for(set: &libc::sigset_t) -> i32 {
    let mut signal = 0;
    // SAFETY: `set` holds blocked signals; sigwait writes the one received.
    unsafe { libc::sigwait(set, &mut signal) };
    signal
}
