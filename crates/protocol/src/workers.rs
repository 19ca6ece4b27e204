//! The service's task workers: plain threads taking jobs from one queue.
//!
//! Not a rayon pool, on purpose. Jobs take locks (the renderer's frame lock, a session's state)
//! and call rayon's parallel iterators while holding them; a rayon worker waiting inside a
//! parallel iterator runs other jobs of its own pool meanwhile, so a job queued there could
//! start on a thread that already holds the lock it wants and wait for itself forever (the
//! 50-session soak hung this way). Jobs here run on threads rayon does not own: their parallel
//! iterators go to rayon's global pool and the job's thread only waits.

use std::sync::mpsc;
use std::sync::{Arc, Mutex};

type Job = Box<dyn FnOnce() + Send + 'static>;

pub(crate) struct Workers {
    sender: Mutex<Option<mpsc::Sender<Job>>>,
}

impl Workers {
    /// `count` threads named `cvol-worker-N`.
    pub(crate) fn new(count: usize) -> std::io::Result<Workers> {
        let (sender, receiver) = mpsc::channel::<Job>();
        let receiver = Arc::new(Mutex::new(receiver));
        for index in 0..count.max(1) {
            let receiver = Arc::clone(&receiver);
            std::thread::Builder::new().name(format!("cvol-worker-{index}")).spawn(move || {
                loop {
                    let job = {
                        let receiver = receiver.lock().unwrap_or_else(|p| p.into_inner());
                        receiver.recv()
                    };
                    let Ok(job) = job else { return };
                    // A panicking job must not take the worker with it; the session it served has
                    // reported nothing, but every other session goes on.
                    if std::panic::catch_unwind(std::panic::AssertUnwindSafe(job)).is_err() {
                        tracing::error!("a worker job panicked");
                    }
                }
            })?;
        }
        Ok(Workers { sender: Mutex::new(Some(sender)) })
    }

    pub(crate) fn spawn(&self, job: impl FnOnce() + Send + 'static) {
        if let Some(sender) = self.sender.lock().unwrap_or_else(|p| p.into_inner()).as_ref() {
            // Fails only once the workers are gone, when nothing is left to do the job for.
            let _ = sender.send(Box::new(job));
        }
    }
}

impl Drop for Workers {
    fn drop(&mut self) {
        // Closing the queue ends every worker once it finishes its job.
        self.sender.lock().unwrap_or_else(|p| p.into_inner()).take();
    }
}
