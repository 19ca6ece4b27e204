//! Where a panic stops. Each request's handler runs inside [`guarded`]: a panic there (a bug,
//! or a library that panics on input it did not expect) becomes an `internal` Error reply to
//! the request that caused it, and the lane that ran it goes on with the next request, so one
//! bad file or message can never silence a session. The panic is logged once, through
//! `tracing`, with its location: the hook [`install_panic_log`] sets up replaces the default
//! stderr report for panics inside a guard and leaves every other panic to the previous hook.

use std::cell::Cell;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::Once;

use crate::error::{ErrorCode, ProtocolError, Result};

thread_local! {
    static GUARDED: Cell<usize> = const { Cell::new(0) };
}

/// Installs (once per process) the panic hook that logs panics inside [`guarded`] as errors.
pub(crate) fn install_panic_log() {
    static INSTALL: Once = Once::new();
    INSTALL.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if GUARDED.with(Cell::get) == 0 {
                return previous(info);
            }
            let location = info.location().map(|l| format!("{}:{}", l.file(), l.line()));
            tracing::error!(
                panic = %panic_text(info.payload()),
                location = location.as_deref().unwrap_or("?"),
                "a request handler panicked; the request is answered with an internal Error"
            );
        }));
    });
}

/// A panic's message, when it carried one (`panic!` with a literal or a format string).
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> Option<String> {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
}

fn panic_text(payload: &(dyn std::any::Any + Send)) -> String {
    panic_message(payload).unwrap_or_else(|| "a panic without a message".into())
}

/// Runs `work` for a request of type `request`; a panic inside it becomes an `internal` Error.
pub(crate) fn guarded<T>(request: &str, work: impl FnOnce() -> Result<T>) -> Result<T> {
    GUARDED.with(|depth| depth.set(depth.get() + 1));
    let outcome = catch_unwind(AssertUnwindSafe(work));
    GUARDED.with(|depth| depth.set(depth.get() - 1));
    outcome.unwrap_or_else(|payload| {
        Err(ProtocolError::new(
            ErrorCode::Internal,
            format!(
                "{request}: the server failed while handling this request ({}); the connection \
                 goes on",
                panic_text(payload.as_ref())
            ),
        ))
    })
}
