//! The CPU renderer's threads and how frames share them. A frame is split into tiles; the
//! threads take one tile at a time from the frames waiting, in turn (round-robin), so a small
//! frame is never queued behind a large one — with `n` frames drawing, each gets about `1/n` of
//! the machine whatever their sizes — and a cancelled frame stops within one tile (well under a
//! millisecond at 32² pixels on this machine's scenes).

use std::collections::VecDeque;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

/// A flag a caller sets to stop a frame in progress; the frame then ends with
/// [`crate::RenderError::Cancelled`] and none of its pixels are used.
#[derive(Clone, Debug, Default)]
pub struct Cancel(Arc<AtomicBool>);

impl Cancel {
    /// A flag not set yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Stops the frames this flag was given to (and any given to it later).
    pub fn cancel(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// True once [`Cancel::cancel`] was called.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

/// Why a frame's tiles did not all arrive.
pub(super) enum Stopped {
    Cancelled,
    Panicked(String),
}

type Work = dyn Fn(usize) -> Vec<u8> + Send + Sync;

struct Job {
    tiles: usize,
    work: Box<Work>,
    cancel: Cancel,
    progress: Mutex<Progress>,
    finished: Condvar,
}

struct Progress {
    /// Tiles handed to a thread (or abandoned).
    taken: usize,
    /// Tiles drawn (or abandoned).
    done: usize,
    results: Vec<Option<Vec<u8>>>,
    panic: Option<String>,
}

impl Job {
    /// Gives up the tiles nobody has taken yet (the caller holds `progress`).
    fn abandon(&self, progress: &mut Progress) {
        progress.done += self.tiles - progress.taken;
        progress.taken = self.tiles;
        if progress.done == self.tiles {
            self.finished.notify_all();
        }
    }
}

/// The threads and the frames they draw from.
pub(super) struct Scheduler {
    queue: Mutex<VecDeque<Arc<Job>>>,
    work_ready: Condvar,
    /// Threads drawing.
    pub(super) threads: usize,
}

fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    // A tile that panicked is caught before it can poison anything; take the data regardless.
    mutex.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl Scheduler {
    /// Starts `threads` drawing threads (at least one); they live as long as the process.
    pub(super) fn start(threads: usize) -> Arc<Scheduler> {
        let threads = threads.max(1);
        let scheduler =
            Arc::new(Scheduler { queue: Mutex::new(VecDeque::new()), work_ready: Condvar::new(), threads });
        for index in 0..threads {
            let scheduler = Arc::clone(&scheduler);
            std::thread::Builder::new()
                .name(format!("cvol-render-{index}"))
                .spawn(move || scheduler.serve())
                .expect("the renderer's threads start");
        }
        scheduler
    }

    fn serve(&self) {
        loop {
            let (job, tile) = self.next_tile();
            let drawn = catch_unwind(AssertUnwindSafe(|| (job.work)(tile)));
            let mut progress = lock(&job.progress);
            match drawn {
                Ok(bytes) => progress.results[tile] = Some(bytes),
                Err(payload) => {
                    let text = payload
                        .downcast_ref::<&str>()
                        .map(|s| s.to_string())
                        .or_else(|| payload.downcast_ref::<String>().cloned())
                        .unwrap_or_else(|| "a panic".into());
                    progress.panic.get_or_insert(text);
                    job.abandon(&mut progress);
                }
            }
            progress.done += 1;
            if progress.done == job.tiles {
                job.finished.notify_all();
            }
        }
    }

    /// The next tile of the frame whose turn it is; a frame with tiles left goes to the back.
    fn next_tile(&self) -> (Arc<Job>, usize) {
        let mut queue = lock(&self.queue);
        loop {
            let Some(job) = queue.pop_front() else {
                queue = self.work_ready.wait(queue).unwrap_or_else(|p| p.into_inner());
                continue;
            };
            let mut progress = lock(&job.progress);
            if job.cancel.is_cancelled() || progress.taken == job.tiles {
                job.abandon(&mut progress);
                continue;
            }
            let tile = progress.taken;
            progress.taken += 1;
            let more = progress.taken < job.tiles;
            drop(progress);
            if more {
                queue.push_back(Arc::clone(&job));
            }
            return (job, tile);
        }
    }

    /// Draws `tiles` tiles with `work` and returns them in order, or why not.
    pub(super) fn run(
        &self,
        tiles: usize,
        work: Box<Work>,
        cancel: &Cancel,
    ) -> Result<Vec<Vec<u8>>, Stopped> {
        let job = Arc::new(Job {
            tiles,
            work,
            cancel: cancel.clone(),
            progress: Mutex::new(Progress {
                taken: 0,
                done: 0,
                results: vec![None; tiles],
                panic: None,
            }),
            finished: Condvar::new(),
        });
        if tiles > 0 {
            lock(&self.queue).push_back(Arc::clone(&job));
            self.work_ready.notify_all();
        }
        let mut progress = lock(&job.progress);
        while progress.done < tiles {
            let (next, _) = job
                .finished
                .wait_timeout(progress, Duration::from_millis(5))
                .unwrap_or_else(|p| p.into_inner());
            progress = next;
            if cancel.is_cancelled() && progress.taken < tiles {
                // The threads may all be busy with other frames: give the tiles up here rather
                // than when a thread next reaches this frame.
                job.abandon(&mut progress);
            }
        }
        if let Some(text) = progress.panic.take() {
            return Err(Stopped::Panicked(text));
        }
        if cancel.is_cancelled() {
            return Err(Stopped::Cancelled);
        }
        Ok(progress.results.iter_mut().map(|r| r.take().expect("every tile drawn")).collect())
    }
}
