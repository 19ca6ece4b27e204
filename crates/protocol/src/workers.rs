//! The service's task workers: plain threads taking jobs from one queue.
//!
//! Not a rayon pool, on purpose. Jobs take locks (the renderer's frame lock, a session's state)
//! and call rayon's parallel iterators while holding them; a rayon worker waiting inside a
//! parallel iterator runs other jobs of its own pool meanwhile, so a job queued there could
//! start on a thread that already holds the lock it wants and wait for itself forever (the
//! 50-session soak hung this way). Jobs here run on threads rayon does not own: their parallel
//! iterators go to rayon's global pool and the job's thread only waits.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;
use std::sync::Arc;

use parking_lot::{Condvar, Mutex};
use std::time::{Duration, Instant};

/// Set by [`prepare_for_exit`]: no worker starts a job from then on, in any service.
static EXITING: AtomicBool = AtomicBool::new(false);
/// Jobs running now, in every service of the process.
static BUSY: AtomicUsize = AtomicUsize::new(0);

/// Readies the process for an `exit()` that does not destroy the services first — CARTA's,
/// which calls `exit(0)` from its SIGINT handler while the plugin lives on in its session
/// manager. From this call on no worker starts a job, sessions send nothing, no read of a host's
/// image starts (a big image's background pass included) and jobs under way stop at their next
/// step; it then waits up to `wait` for those jobs to end, so that the exit handlers of Mesa,
/// LLVM, libhdf5 and the host's casacore do not run under a worker inside them. True when no job
/// was left. There is no way back: the process is expected to exit.
///
/// Async-signal-safe: it stores a flag and polls a counter with `clock_gettime` and
/// `nanosleep`; it takes no lock and allocates nothing. The workers block the termination
/// signals, so the handler never runs on one of them.
pub fn prepare_for_exit(wait: Duration) -> bool {
    EXITING.store(true, Ordering::SeqCst);
    // A still being drawn on the CPU would hold the exit up for as long as it takes (seconds
    // for a large one): its next tile ends it.
    render::cpu::stop_all();
    // Nor may a host's image be read from here on (a big image's background pass is no worker):
    // inside CARTA, casacore's exit handlers would run under it.
    cube::stop_host_reads();
    let deadline = Instant::now() + wait;
    while BUSY.load(Ordering::SeqCst) > 0 {
        if Instant::now() >= deadline {
            return false;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    true
}

/// True once [`prepare_for_exit`] was called.
pub(crate) fn exiting() -> bool {
    EXITING.load(Ordering::SeqCst)
}

/// Blocks the signals a host stops on in the calling thread, so that the kernel delivers them
/// to one of the host's threads: a handler that waits for the workers must not run on one.
pub(crate) fn block_stop_signals() {
    // SAFETY: plain signal-mask calls on a local set.
    unsafe {
        let mut signals: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut signals);
        // SIGALRM too: CARTA's second exit path (`ExitNoSessions`, its `--exit_timeout`) runs
        // from that signal, and a handler that waits for the plugin's work must not run on a
        // thread of that work.
        for signal in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP, libc::SIGQUIT, libc::SIGALRM] {
            libc::sigaddset(&mut signals, signal);
        }
        libc::pthread_sigmask(libc::SIG_BLOCK, &signals, std::ptr::null_mut());
    }
}

/// Runs `job` counted as busy, unless the process is exiting: then the thread stops here for
/// good, holding nothing, without touching the job.
fn run_counted(job: Job) {
    BUSY.fetch_add(1, Ordering::SeqCst);
    if EXITING.load(Ordering::SeqCst) {
        BUSY.fetch_sub(1, Ordering::SeqCst);
        std::mem::forget(job);
        loop {
            std::thread::park();
        }
    }
    // A panicking job must not take the worker with it; the session it served has reported
    // nothing, but every other session goes on.
    if std::panic::catch_unwind(std::panic::AssertUnwindSafe(job)).is_err() {
        tracing::error!("a worker job panicked");
    }
    BUSY.fetch_sub(1, Ordering::SeqCst);
}

type Job = Box<dyn FnOnce() + Send + 'static>;

pub(crate) struct Workers {
    sender: Mutex<Option<mpsc::Sender<Job>>>,
    /// Workers still running, and a signal for each one that ends.
    running: Arc<(Mutex<usize>, Condvar)>,
}

/// Counts its worker out when the thread ends, however it ends.
struct Running(Arc<(Mutex<usize>, Condvar)>);

impl Drop for Running {
    fn drop(&mut self) {
        let (count, ended) = &*self.0;
        *count.lock() -= 1;
        ended.notify_all();
    }
}

impl Workers {
    /// `count` threads named `cvol-worker-N`.
    pub(crate) fn new(count: usize) -> std::io::Result<Workers> {
        let (sender, receiver) = mpsc::channel::<Job>();
        let receiver = Arc::new(Mutex::new(receiver));
        let running = Arc::new((Mutex::new(0usize), Condvar::new()));
        for index in 0..count.max(1) {
            let receiver = Arc::clone(&receiver);
            *running.0.lock() += 1;
            let counted = Running(Arc::clone(&running));
            let started =
                std::thread::Builder::new().name(format!("cvol-worker-{index}")).spawn(move || {
                    let _counted = counted;
                    block_stop_signals();
                    loop {
                        let job = {
                            let receiver = receiver.lock();
                            receiver.recv()
                        };
                        let Ok(job) = job else { return };
                        run_counted(job);
                    }
                });
            // A thread that did not start dropped its closure, and with it its count.
            started?;
        }
        Ok(Workers { sender: Mutex::new(Some(sender)), running })
    }

    /// Closes the queue and waits up to `wait` for every worker to end; jobs already queued
    /// still run (a closed session's jobs return at once). True when all ended in time.
    ///
    /// A host calls this before its process exits: exiting runs the C and C++ libraries'
    /// exit handlers (Mesa's and LLVM's among them) while a worker may still be inside the
    /// renderer, which can corrupt the heap. Not from a job: it would wait for itself.
    pub(crate) fn shutdown(&self, wait: Duration) -> bool {
        self.sender.lock().take();
        let deadline = Instant::now() + wait;
        let (count, ended) = &*self.running;
        let mut left = count.lock();
        while *left > 0 {
            let now = Instant::now();
            if now >= deadline {
                return false;
            }
            ended.wait_for(&mut left, deadline - now);
        }
        true
    }

    pub(crate) fn spawn(&self, job: impl FnOnce() + Send + 'static) {
        if let Some(sender) = self.sender.lock().as_ref() {
            // Fails only once the workers are gone, when nothing is left to do the job for.
            let _ = sender.send(Box::new(job));
        }
    }
}

impl Drop for Workers {
    fn drop(&mut self) {
        // Closing the queue ends every worker once it finishes its job.
        self.sender.lock().take();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn shutdown_waits_for_queued_jobs_and_refuses_new_ones() {
        let workers = Workers::new(2).unwrap();
        let done = Arc::new(AtomicUsize::new(0));
        for _ in 0..6 {
            let done = Arc::clone(&done);
            workers.spawn(move || {
                std::thread::sleep(Duration::from_millis(50));
                done.fetch_add(1, Ordering::SeqCst);
            });
        }
        assert!(workers.shutdown(Duration::from_secs(10)));
        assert_eq!(done.load(Ordering::SeqCst), 6, "every queued job ran before the end");
        let late = Arc::clone(&done);
        workers.spawn(move || {
            late.fetch_add(1, Ordering::SeqCst);
        });
        std::thread::sleep(Duration::from_millis(50));
        assert_eq!(done.load(Ordering::SeqCst), 6, "nothing runs after shutdown");
    }

    #[test]
    fn shutdown_gives_up_after_its_wait() {
        let workers = Workers::new(1).unwrap();
        let (release, blocked) = mpsc::channel::<()>();
        workers.spawn(move || {
            let _ = blocked.recv();
        });
        let started = Instant::now();
        assert!(!workers.shutdown(Duration::from_millis(100)));
        assert!(started.elapsed() >= Duration::from_millis(100));
        release.send(()).unwrap();
        assert!(workers.shutdown(Duration::from_secs(10)), "the worker ends once its job does");
    }
}
