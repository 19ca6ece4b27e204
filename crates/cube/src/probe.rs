//! Reading a file's structure in a forked child first, for the one library that can crash on
//! damaged input: libhdf5 (Debian 12's 1.10.8; the fuzzer found a segmentation fault inside
//! `H5Aiterate` on a mutated attribute table within seconds, and HDF5's CVE list has many
//! more). No check in this process can stop a C library from faulting, so an HDF5 file is
//! opened — metadata, statistics and a first block of each dataset, the reads that open and
//! the first bricks make — in a child process; a child killed by a signal refuses the file
//! with its name and the reason, and the server process never reads it. A file that passes is
//! then opened here as usual (the probe's result is not trusted beyond "it did not crash").
//!
//! The child is a plain `fork()` of a threaded process, so it runs only this crate's HDF5
//! code, under HDF5's global lock taken before the fork (no other thread can hold it then),
//! and leaves with `_exit`. Should it hang all the same, it is killed after [`PROBE_WAIT`] and
//! the file is opened here without the probe's word.

use std::path::Path;
use std::time::{Duration, Instant};

use crate::error::{invalid, Result};

/// How long a probe may take before it is given up (not counted against the file).
pub const PROBE_WAIT: Duration = Duration::from_secs(20);

/// Runs `probe` in a forked child; fails, naming `path`, when the child dies of a signal.
pub(crate) fn survives(path: &Path, probe: impl FnOnce()) -> Result<()> {
    // SAFETY: fork in a threaded process; the child calls only code that the held HDF5 lock
    // serialises with every other thread's HDF5 use, then `_exit`s without unwinding.
    let child = hdf5::sync::sync(|| unsafe {
        let pid = libc::fork();
        if pid == 0 {
            let ok = std::panic::catch_unwind(std::panic::AssertUnwindSafe(probe)).is_ok();
            libc::_exit(if ok { 0 } else { 1 });
        }
        pid
    });
    if child < 0 {
        tracing::warn!(file = %path.display(), "could not fork the HDF5 probe; opening without it");
        return Ok(());
    }
    let deadline = Instant::now() + PROBE_WAIT;
    let mut status = 0;
    loop {
        // SAFETY: waiting for our own child.
        let done = unsafe { libc::waitpid(child, &mut status, libc::WNOHANG) };
        if done == child {
            break;
        }
        if done < 0 || Instant::now() > deadline {
            // SAFETY: our own child.
            unsafe {
                libc::kill(child, libc::SIGKILL);
                libc::waitpid(child, &mut status, 0);
            }
            tracing::warn!(file = %path.display(), "the HDF5 probe did not finish; opening without it");
            return Ok(());
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    if libc::WIFSIGNALED(status) {
        let signal = libc::WTERMSIG(status);
        // SAFETY: strsignal returns a static string for any signal number.
        let name = unsafe { std::ffi::CStr::from_ptr(libc::strsignal(signal)) };
        return Err(invalid(
            path,
            format!(
                "damaged: the HDF5 library crashed reading its structure ({}) in a probe \
                 process; the file is not served",
                name.to_string_lossy()
            ),
        ));
    }
    Ok(())
}
