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
//! The child is a `fork()` of a threaded process, made from inside an HDF5 call so that
//! libhdf5's own global lock is held by the forking thread (a host's threads may use libhdf5
//! directly: CARTA's do), under hdf5-metno's lock too; it runs only this crate's HDF5 code and
//! leaves with `_exit`.
//!
//! The child closes every descriptor it inherited except those on the probed file itself: an
//! inherited descriptor keeps its file's `flock` (HDF5 locks every file it opens) for as long
//! as the child lives, so a file the process had just written and closed stayed locked
//! exclusively, and reopening it failed with "unable to lock file, errno = 11" (a conversion
//! beside a concurrent open failed one run in four).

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

/// What the fork callback takes from, and gives back to, [`survives`].
struct Fork<'a> {
    probe: Option<Box<dyn FnOnce() + 'a>>,
    path: &'a Path,
    /// Descriptors the child keeps: those on the probed file (libhdf5 reuses a file the process
    /// already has open, descriptor included), ascending.
    keep: Vec<libc::c_int>,
    pid: libc::pid_t,
}

/// The process's descriptors (from 3 up) open on the file at `path`, ascending. Read in the
/// parent inside libhdf5's lock, so no HDF5 file opens or closes between this and the fork.
fn descriptors_on(path: &Path) -> Vec<libc::c_int> {
    use std::os::unix::fs::MetadataExt;
    let Ok(target) = std::fs::metadata(path) else { return Vec::new() };
    let Ok(entries) = std::fs::read_dir("/proc/self/fd") else { return Vec::new() };
    let mut keep: Vec<libc::c_int> = entries
        .filter_map(|entry| entry.ok()?.file_name().to_str()?.parse().ok())
        .filter(|&fd: &libc::c_int| fd > 2)
        .filter(|&fd| {
            // SAFETY: fstat on a descriptor number; a closed one fails harmlessly.
            let mut stat: libc::stat = unsafe { std::mem::zeroed() };
            // SAFETY: as above, with an out-pointer to a local.
            let open = unsafe { libc::fstat(fd, &mut stat) } == 0;
            open && stat.st_dev == target.dev() && stat.st_ino == target.ino()
        })
        .collect();
    keep.sort_unstable();
    keep
}

/// In the child: closes every descriptor from 3 up except `keep` (ascending).
fn close_inherited(keep: &[libc::c_int]) {
    let mut first: libc::c_uint = 3;
    for &fd in keep {
        let fd = fd as libc::c_uint;
        if fd > first {
            // SAFETY: closing the child's own copies; the parent's stay open.
            unsafe { libc::close_range(first, fd - 1, 0) };
        }
        first = fd + 1;
    }
    // SAFETY: as above.
    if unsafe { libc::close_range(first, libc::c_uint::MAX, 0) } != 0 {
        // Kernels before 5.9: one close per possible descriptor.
        // SAFETY: getrlimit and close on the child's own table.
        let mut limit: libc::rlimit = unsafe { std::mem::zeroed() };
        // SAFETY: an out-pointer to a local.
        let top = if unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) } == 0 {
            limit.rlim_cur.min(1 << 20) as libc::c_int
        } else {
            1024
        };
        for fd in first as libc::c_int..top {
            // SAFETY: closing a descriptor of the child's own table (one not open is EBADF).
            unsafe { libc::close(fd) };
        }
    }
}

/// Forks from inside an HDF5 API call: libhdf5 holds its own global lock while it runs a
/// property class's create callback, so no other thread of the process — a host's own HDF5
/// reads included, which take that lock and not hdf5-metno's — is inside the library at the
/// fork, and the child, the lock's owner, may call the library again. A plain `fork()` while a
/// host thread held the lock gave the child a lock no thread would ever release: it hung until
/// the probe's wait refused a healthy file (the coexistence test, reading the same file from
/// the host at the same time, failed 5 times in 6).
///
/// # Safety
///
/// Called by libhdf5 only, as the create callback `survives` registers, with `data` the `Fork`
/// it passed, alive and not otherwise borrowed for the call.
unsafe extern "C" fn fork_inside_the_library(
    _list: hdf5_sys::h5i::hid_t,
    data: *mut std::ffi::c_void,
) -> hdf5_sys::h5::herr_t {
    // SAFETY: `data` is the `Fork` that `survives` passed, alive for this call.
    let fork = unsafe { &mut *(data as *mut Fork) };
    fork.keep = descriptors_on(fork.path);
    // The child's copy of this pipe's write end closes with every other inherited descriptor,
    // and the parent holds libhdf5's lock until it sees that: until then the child shares the
    // locks of files other threads are waiting to close and reopen.
    let mut closed = [-1 as libc::c_int; 2];
    // SAFETY: a new pipe; both ends are closed below in each process.
    let have_pipe = unsafe { libc::pipe2(closed.as_mut_ptr(), libc::O_CLOEXEC) } == 0;
    // SAFETY: see `survives`; the child runs only the probe, then `_exit`s.
    let pid = unsafe { libc::fork() };
    if pid == 0 {
        close_inherited(&fork.keep);
        let probe = fork.probe.take().expect("the probe");
        let ok = std::panic::catch_unwind(std::panic::AssertUnwindSafe(probe)).is_ok();
        // SAFETY: leaving the child without unwinding or running exit handlers.
        unsafe { libc::_exit(if ok { 0 } else { 1 }) };
    }
    if have_pipe {
        // SAFETY: the parent's own ends of the pipe; read returns 0 once no writer is left.
        unsafe {
            libc::close(closed[1]);
            let mut byte = 0u8;
            while pid > 0
                && libc::read(closed[0], (&mut byte as *mut u8).cast(), 1) < 0
                && std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted
            {
            }
            libc::close(closed[0]);
        }
    }
    fork.pid = pid;
    0
}

/// Runs `probe` in a forked child; fails, naming `path`, when the child dies of a signal.
pub(crate) fn survives(path: &Path, probe: impl FnOnce()) -> Result<()> {
    use hdf5_sys::h5p::{H5Pclose, H5Pclose_class, H5Pcreate, H5Pcreate_class};
    // SAFETY: fork in a threaded process, from inside libhdf5 (see `fork_inside_the_library`)
    // and under hdf5-metno's lock: the child calls only this crate's HDF5 code, then `_exit`s.
    let child = hdf5::sync::sync(|| unsafe {
        hdf5_sys::h5::H5open();
        let mut fork = Fork { probe: Some(Box::new(probe)), path, keep: Vec::new(), pid: -1 };
        let class = H5Pcreate_class(
            *hdf5_sys::h5p::H5P_CLS_ROOT,
            c"carta-volume probe".as_ptr(),
            Some(fork_inside_the_library),
            (&mut fork as *mut Fork).cast(),
            None,
            std::ptr::null_mut(),
            None,
            std::ptr::null_mut(),
        );
        if class >= 0 {
            let list = H5Pcreate(class);
            if list >= 0 {
                H5Pclose(list);
            }
            H5Pclose_class(class);
        }
        fork.pid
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
