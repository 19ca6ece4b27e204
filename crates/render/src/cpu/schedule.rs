//! The CPU renderer's threads and how frames share them. A frame is split into tiles; the
//! threads take one tile at a time, always from the frame that has had the least drawing time
//! (a frame arriving starts level with the least served one, as in a fair-share scheduler), so
//! a small frame is never queued behind a large one — with `n` frames drawing, each gets about
//! `1/n` of the machine whatever their sizes or their tiles' costs — and a cancelled frame
//! stops within one tile (well under a millisecond at 32² pixels on this machine's scenes).
//! Taking tiles in plain turn was not fair: a large frame's tiles at a fine step cost several
//! times a small frame's, and a small still beside one took 5× its own time instead of 2×.

use std::collections::VecDeque;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use parking_lot::{Condvar, Mutex};
use std::time::{Duration, Instant};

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

/// Set for good by [`stop_all`]: every frame counts as cancelled.
static STOPPING: AtomicBool = AtomicBool::new(false);

/// Cancels every frame drawn now or later: for a process about to exit, whose frames would
/// otherwise hold up its exit for as long as they take. Async-signal-safe (one atomic store),
/// so a host's signal handler may call it; there is no way back.
pub fn stop_all() {
    STOPPING.store(true, Ordering::SeqCst);
}

fn stopped(cancel: &Cancel) -> bool {
    cancel.is_cancelled() || STOPPING.load(Ordering::SeqCst)
}

/// Why a frame's tiles did not all arrive.
pub(super) enum Stopped {
    Cancelled,
    Panicked(String),
}

/// A drawn tile: its RGBA bytes, and its depths when the frame has a depth image.
pub(super) struct Piece {
    pub(super) rgba: Vec<u8>,
    pub(super) depth: Vec<f32>,
}

type Work = dyn Fn(usize) -> Piece + Send + Sync;

struct Job {
    tiles: usize,
    /// Drawing time this frame has had, in nanoseconds (from the level it started at).
    spent: AtomicU64,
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
    results: Vec<Option<Piece>>,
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

impl Scheduler {
    /// Starts `threads` drawing threads (at least one); they live as long as the process.
    pub(super) fn start(threads: usize) -> Arc<Scheduler> {
        let threads = threads.max(1);
        let scheduler = Arc::new(Scheduler {
            queue: Mutex::new(VecDeque::new()),
            work_ready: Condvar::new(),
            threads,
        });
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
            let started = Instant::now();
            let drawn = catch_unwind(AssertUnwindSafe(|| (job.work)(tile)));
            job.spent.fetch_add(started.elapsed().as_nanos() as u64, Ordering::Relaxed);
            let mut progress = job.progress.lock();
            match drawn {
                Ok(piece) => progress.results[tile] = Some(piece),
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

    /// The next tile of the frame that has had the least drawing time; frames done or
    /// cancelled leave the queue.
    fn next_tile(&self) -> (Arc<Job>, usize) {
        let mut queue = self.queue.lock();
        loop {
            queue.retain(|job| {
                let mut progress = job.progress.lock();
                if stopped(&job.cancel) || progress.taken == job.tiles {
                    job.abandon(&mut progress);
                    false
                } else {
                    true
                }
            });
            let Some(index) =
                (0..queue.len()).min_by_key(|&i| queue[i].spent.load(Ordering::Relaxed))
            else {
                self.work_ready.wait(&mut queue);
                continue;
            };
            let job = Arc::clone(&queue[index]);
            let mut progress = job.progress.lock();
            // The frame's caller gives up its untaken tiles under this lock alone when it is
            // cancelled (`run`), so the check in `retain` above may be stale by now: taking a
            // tile past the last would index past the results (seen under CTest's parallel
            // load). The next pass drops the frame.
            if progress.taken == job.tiles {
                continue;
            }
            let tile = progress.taken;
            progress.taken += 1;
            return (Arc::clone(&job), tile);
        }
    }

    /// Draws `tiles` tiles with `work` and returns them in order, or why not.
    pub(super) fn run(
        &self,
        tiles: usize,
        work: Box<Work>,
        cancel: &Cancel,
    ) -> Result<Vec<Piece>, Stopped> {
        let job = Arc::new(Job {
            tiles,
            spent: AtomicU64::new(0),
            work,
            cancel: cancel.clone(),
            progress: Mutex::new(Progress {
                taken: 0,
                done: 0,
                results: (0..tiles).map(|_| None).collect(),
                panic: None,
            }),
            finished: Condvar::new(),
        });
        if tiles > 0 {
            let mut queue = self.queue.lock();
            // Level with the least served frame: neither ahead of those drawing nor owed the
            // time they had before it came.
            let level = queue.iter().map(|j| j.spent.load(Ordering::Relaxed)).min().unwrap_or(0);
            job.spent.store(level, Ordering::Relaxed);
            queue.push_back(Arc::clone(&job));
            drop(queue);
            self.work_ready.notify_all();
        }
        let mut progress = job.progress.lock();
        while progress.done < tiles {
            job.finished.wait_for(&mut progress, Duration::from_millis(5));
            if stopped(cancel) && progress.taken < tiles {
                // The threads may all be busy with other frames: give the tiles up here rather
                // than when a thread next reaches this frame.
                job.abandon(&mut progress);
            }
        }
        if let Some(text) = progress.panic.take() {
            return Err(Stopped::Panicked(text));
        }
        if stopped(cancel) {
            return Err(Stopped::Cancelled);
        }
        Ok(progress.results.iter_mut().map(|r| r.take().expect("every tile drawn")).collect())
    }
}
