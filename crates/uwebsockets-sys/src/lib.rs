//! uSockets and uWebSockets' C API (v20.58.0, plain TCP, epoll), compiled by this crate's build
//! script from the source inside the `libuwebsockets-sys` package (a source-only dependency),
//! and the part of the C API `crates/server` calls, declared here as `capi/libuwebsockets.h` and
//! `uSockets/src/libusockets.h` declare it, under the names bindgen gives them (that package's
//! own build runs bindgen over the whole header: half a minute of every clean build for
//! twenty-odd declarations). Raw FFI only: the safe wrapper is in `crates/server`.
//!
//! It knows nothing of carta-volume.

// The C names, as the headers spell them.
#![allow(non_camel_case_types, non_upper_case_globals, non_snake_case)]

use std::ffi::{c_char, c_int, c_uint, c_ushort, c_void};

/// Where the uWebSockets source this crate compiled lives (with `uSockets/` and `capi/`).
pub const SOURCE_DIR: &str = env!("UWEBSOCKETS_SOURCE_DIR");

macro_rules! opaque {
    ($($name:ident),*) => {
        $(#[repr(C)] pub struct $name { _opaque: [u8; 0] })*
    };
}
opaque!(
    uws_app_t,
    uws_req_t,
    uws_res_t,
    uws_socket_context_t,
    uws_websocket_t,
    us_listen_socket_t,
    us_loop_t,
    us_socket_t
);

/// `uws_compress_options_t`, a C enum.
pub type uws_compress_options_t = c_uint;
pub const uws_compress_options_t_DISABLED: uws_compress_options_t = 0;
pub const uws_compress_options_t_DEDICATED_COMPRESSOR_256KB: uws_compress_options_t = 15 << 4 | 8;

/// `uws_opcode_t`, a C enum.
pub type uws_opcode_t = c_uint;
pub const uws_opcode_t_TEXT: uws_opcode_t = 1;
pub const uws_opcode_t_BINARY: uws_opcode_t = 2;

/// `uws_sendstatus_t`, a C enum.
pub type uws_sendstatus_t = c_uint;

/// uSockets' TLS options (`struct us_socket_context_options_t`): all null for plain TCP.
#[repr(C)]
pub struct us_socket_context_options_t {
    pub key_file_name: *const c_char,
    pub cert_file_name: *const c_char,
    pub passphrase: *const c_char,
    pub dh_params_file_name: *const c_char,
    pub ca_file_name: *const c_char,
    pub ssl_ciphers: *const c_char,
    pub ssl_prefer_low_memory_usage: c_int,
}

#[repr(C)]
#[derive(Clone, Copy)]
pub struct uws_app_listen_config_t {
    pub port: c_int,
    pub host: *const c_char,
    pub options: c_int,
}

pub type uws_websocket_handler =
    Option<unsafe extern "C" fn(ws: *mut uws_websocket_t, user_data: *mut c_void)>;
pub type uws_websocket_message_handler = Option<
    unsafe extern "C" fn(
        ws: *mut uws_websocket_t,
        message: *const c_char,
        length: usize,
        opcode: uws_opcode_t,
        user_data: *mut c_void,
    ),
>;
pub type uws_websocket_ping_pong_handler = Option<
    unsafe extern "C" fn(
        ws: *mut uws_websocket_t,
        message: *const c_char,
        length: usize,
        user_data: *mut c_void,
    ),
>;
pub type uws_websocket_close_handler = Option<
    unsafe extern "C" fn(
        ws: *mut uws_websocket_t,
        code: c_int,
        message: *const c_char,
        length: usize,
        user_data: *mut c_void,
    ),
>;
pub type uws_websocket_upgrade_handler = Option<
    unsafe extern "C" fn(
        response: *mut uws_res_t,
        request: *mut uws_req_t,
        context: *mut uws_socket_context_t,
        user_data: *mut c_void,
    ),
>;
pub type uws_websocket_subscription_handler = Option<
    unsafe extern "C" fn(
        ws: *mut uws_websocket_t,
        topic_name: *const c_char,
        topic_name_length: usize,
        new_number_of_subscriber: c_int,
        old_number_of_subscriber: c_int,
        user_data: *mut c_void,
    ),
>;
pub type uws_listen_handler = Option<
    unsafe extern "C" fn(
        listen_socket: *mut us_listen_socket_t,
        config: uws_app_listen_config_t,
        user_data: *mut c_void,
    ),
>;
pub type uws_method_handler = Option<
    unsafe extern "C" fn(response: *mut uws_res_t, request: *mut uws_req_t, user_data: *mut c_void),
>;

/// A WebSocket route's settings and callbacks, passed by value (`uws_socket_behavior_t`).
#[repr(C)]
pub struct uws_socket_behavior_t {
    pub compression: uws_compress_options_t,
    pub maxPayloadLength: c_uint,
    pub idleTimeout: c_ushort,
    pub maxBackpressure: c_uint,
    pub closeOnBackpressureLimit: bool,
    pub resetIdleTimeoutOnSend: bool,
    pub sendPingsAutomatically: bool,
    pub maxLifetime: c_ushort,
    pub upgrade: uws_websocket_upgrade_handler,
    pub open: uws_websocket_handler,
    pub message: uws_websocket_message_handler,
    pub drain: uws_websocket_handler,
    pub ping: uws_websocket_ping_pong_handler,
    pub pong: uws_websocket_ping_pong_handler,
    pub close: uws_websocket_close_handler,
    pub subscription: uws_websocket_subscription_handler,
}

extern "C" {
    pub fn uws_create_app(ssl: c_int, options: us_socket_context_options_t) -> *mut uws_app_t;
    pub fn uws_app_destroy(ssl: c_int, app: *mut uws_app_t);
    pub fn uws_app_get(
        ssl: c_int,
        app: *mut uws_app_t,
        pattern: *const c_char,
        handler: uws_method_handler,
        user_data: *mut c_void,
    );
    pub fn uws_app_run(ssl: c_int, app: *mut uws_app_t);
    pub fn uws_app_listen_with_config(
        ssl: c_int,
        app: *mut uws_app_t,
        config: uws_app_listen_config_t,
        handler: uws_listen_handler,
        user_data: *mut c_void,
    );
    pub fn uws_app_close(ssl: c_int, app: *mut uws_app_t);
    pub fn uws_ws(
        ssl: c_int,
        app: *mut uws_app_t,
        pattern: *const c_char,
        behavior: uws_socket_behavior_t,
        user_data: *mut c_void,
    );
    pub fn uws_ws_send_with_options(
        ssl: c_int,
        ws: *mut uws_websocket_t,
        message: *const c_char,
        length: usize,
        opcode: uws_opcode_t,
        compress: bool,
        fin: bool,
    ) -> uws_sendstatus_t;
    pub fn uws_ws_end(
        ssl: c_int,
        ws: *mut uws_websocket_t,
        code: c_int,
        message: *const c_char,
        length: usize,
    );
    pub fn uws_ws_get_buffered_amount(ssl: c_int, ws: *mut uws_websocket_t) -> c_uint;
    pub fn uws_res_end(
        ssl: c_int,
        res: *mut uws_res_t,
        data: *const c_char,
        length: usize,
        close_connection: bool,
    );
    pub fn uws_res_write_status(
        ssl: c_int,
        res: *mut uws_res_t,
        status: *const c_char,
        length: usize,
    );
    pub fn uws_res_write_header(
        ssl: c_int,
        res: *mut uws_res_t,
        key: *const c_char,
        key_length: usize,
        value: *const c_char,
        value_length: usize,
    );
    pub fn uws_res_upgrade(
        ssl: c_int,
        res: *mut uws_res_t,
        data: *mut c_void,
        sec_web_socket_key: *const c_char,
        sec_web_socket_key_length: usize,
        sec_web_socket_protocol: *const c_char,
        sec_web_socket_protocol_length: usize,
        sec_web_socket_extensions: *const c_char,
        sec_web_socket_extensions_length: usize,
        ws: *mut uws_socket_context_t,
    );
    pub fn uws_req_get_url(res: *mut uws_req_t, dest: *mut *const c_char) -> usize;
    pub fn uws_req_get_header(
        res: *mut uws_req_t,
        lower_case_header: *const c_char,
        lower_case_header_length: usize,
        dest: *mut *const c_char,
    ) -> usize;
    pub fn uws_req_get_query(
        res: *mut uws_req_t,
        key: *const c_char,
        key_length: usize,
        dest: *mut *const c_char,
    ) -> usize;
    pub fn uws_get_loop() -> *mut us_loop_t;
    pub fn uws_loop_defer(
        loop_: *mut us_loop_t,
        cb: Option<unsafe extern "C" fn(user_data: *mut c_void)>,
        user_data: *mut c_void,
    );
    pub fn us_listen_socket_close(ssl: c_int, ls: *mut us_listen_socket_t);
    pub fn us_socket_local_port(ssl: c_int, s: *mut us_socket_t) -> c_int;
}
