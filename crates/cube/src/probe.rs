//! Reading a file's structure in a forked child first, for the one library that can crash on
//! damaged input: libhdf5 (Debian 12's 1.10.8; the fuzzer found a segmentation fault inside
//! `H5Aiterate` on a mutated attribute table within seconds, and HDF5's CVE list has many
//! more). No check in this process can stop a C library from faulting, so an HDF5 file is
//! opened — metadata, statistics and a first block of each dataset, the reads that open and
//! the first bricks make — in a child process; a child killed by a signal refuses the file
//! with its name and the reason, and the server process never reads it. A file that passes is
//! then opened here as usual (the probe's result is not trusted beyond "it did not crash").
//!
//! libhdf5 can also loop: a damaged local heap kept `H5Gopen2` busy for good (found by the
//! fuzzer). A child that has not finished after the probe's wait ([`set_probe_wait`], 20 s by
//! default) is killed and the file refused too; opened here instead, it would have held a
//! worker and HDF5's global lock, which every other HDF5 read in the process waits for.
//!
//! The child is a plain `fork()` of a threaded process, so it runs only this crate's HDF5
//! code, under HDF5's global lock taken before the fork (no other thread can hold it then),
//! and leaves with `_exit`.

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crate::error::{invalid, Result};

/// How long a probe may take by default: far longer than any healthy file's structure takes
/// to read (milliseconds; seconds from a slow network disk).
pub const PROBE_WAIT: Duration = Duration::from_secs(20);

static WAIT_MS: AtomicU64 = AtomicU64::new(PROBE_WAIT.as_millis() as u64);

/// Sets how long an HDF5 probe may take before its file is refused (the fuzz harness shortens
/// it; a host on very slow storage may lengthen it).
pub fn set_probe_wait(wait: Duration) {
    WAIT_MS.store(wait.as_millis().max(1) as u64, Ordering::Relaxed);
}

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
    let wait = Duration::from_millis(WAIT_MS.load(Ordering::Relaxed));
    let deadline = Instant::now() + wait;
    let mut status = 0;
    loop {
        // SAFETY: waiting for our own child.
        let done = unsafe { libc::waitpid(child, &mut status, libc::WNOHANG) };
        if done == child {
            break;
        }
        if done < 0 {
            // Not our child to wait for (a host that reaps every child itself): no word.
            tracing::warn!(file = %path.display(), "lost the HDF5 probe; opening without it");
            return Ok(());
        }
        if Instant::now() > deadline {
            // SAFETY: our own child.
            unsafe {
                libc::kill(child, libc::SIGKILL);
                libc::waitpid(child, &mut status, 0);
            }
            return Err(invalid(
                path,
                format!(
                    "damaged: the HDF5 library did not finish reading its structure within \
                     {:.0} s in a probe process; the file is not served",
                    wait.as_secs_f64()
                ),
            ));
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
