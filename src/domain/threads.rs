//! The threads the virtual ranks run on: the calling thread plus `threads - 1` helper threads
//! kept for the whole run, which take ranks from the phase the caller posts.
//!
//! Why the results cannot depend on it: a phase is one function applied to every rank, and
//! each rank's call reads only shared data that no call writes (the physics, the grids, the
//! wall frames) and writes only its own rank, so its arithmetic is the same whichever thread
//! runs it and whichever ranks run beside it; every reduction across ranks happens after the
//! phase, on the calling thread, in rank order. A rank's call runs from start to end on one
//! thread, so its thread CPU clock measures that rank's work only.
//!
//! Why not a general pool (rayon, `std::thread::scope`): a phase of a small rank lasts tens of
//! microseconds, the drum's 700 particles a rank, so what counts is the hand-over. Spawning
//! threads per phase costs more than the phase; a pool that must wait for every job it was
//! given, started or not, waits for a helper the system has not scheduled yet, while the
//! caller could have run all the ranks itself. Here the caller works too, a helper that
//! arrives after the last rank was taken does nothing and is not waited for (it is only kept
//! out of the finished phase), helpers spin briefly for the next phase before they sleep, and
//! the caller spins briefly for the helpers before it yields.
//!
//! The clock is read once per boundary between stages (`Lap`), not twice per stage: reading
//! a thread's CPU clock is a system call, and on the small ranks of the drum the reads took
//! a fifth of the step.

use super::Rank;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

/// How long an idle helper spins for the next phase before it sleeps, and the caller for
/// the helpers still in a phase before it yields its core: about the gap between two phases
/// of a step (the exchange between them), far below a scheduler's time slice.
const SPIN: Duration = Duration::from_micros(100);

/// A phase as the helpers see it: the caller's closure, its lifetime erased. Valid while the
/// board holds it (see `Board`).
#[derive(Clone, Copy)]
struct TaskPtr(*const (dyn Fn() + Sync + 'static));

// SAFETY: the closure behind the pointer is `Sync`, and it is only called while the caller
// that owns it waits for every helper that took it (`Crew::each`).
unsafe impl Send for TaskPtr {}

struct Post {
    /// Counts the phases posted; a helper takes each one at most once.
    generation: u64,
    /// The phase being run; `None` once the caller has taken the last rank and retracted it.
    task: Option<TaskPtr>,
    /// Helpers asleep on `wake`.
    sleepers: usize,
    quit: bool,
}

/// What the caller and its helpers share. The one rule that makes the erased lifetime sound:
/// a helper takes the task and counts itself in `inside` under the `post` lock, and it
/// touches the task no more after it has counted itself out; the caller retracts the task
/// under the same lock and returns only when `inside` is zero.
struct Board {
    post: Mutex<Post>,
    wake: Condvar,
    /// `Post::generation`, readable without the lock (what a spinning helper watches).
    generation: AtomicU64,
    inside: AtomicUsize,
    /// A rank's call panicked on a helper (the caller panics in its turn).
    panicked: AtomicBool,
}

/// The calling thread and its helpers; ranks are handed out one at a time, heaviest first
/// (by the last step's seconds), so a heavy rank starts early instead of finishing last.
pub(super) struct Crew {
    threads: usize,
    board: Arc<Board>,
    helpers: Vec<std::thread::JoinHandle<()>>,
    /// Rank indices, heaviest first at the last `reorder`.
    order: Vec<usize>,
}

impl Crew {
    /// Up to `threads` threads for `ranks` ranks (never more threads than ranks). If the
    /// system refuses a helper thread, the ranks run on those that started.
    pub(super) fn new(threads: usize, ranks: usize) -> Self {
        let want = threads.clamp(1, ranks.max(1));
        let board = Arc::new(Board {
            post: Mutex::new(Post {
                generation: 0,
                task: None,
                sleepers: 0,
                quit: false,
            }),
            wake: Condvar::new(),
            generation: AtomicU64::new(0),
            inside: AtomicUsize::new(0),
            panicked: AtomicBool::new(false),
        });
        let helpers: Vec<_> = (1..want)
            .map_while(|k| {
                let b = Arc::clone(&board);
                std::thread::Builder::new()
                    .name(format!("dembal-rank-{k}"))
                    .spawn(move || helper(&b))
                    .ok()
            })
            .collect();
        Crew {
            threads: helpers.len() + 1,
            board,
            helpers,
            order: (0..ranks).collect(),
        }
    }

    /// Threads the ranks actually run on.
    pub(super) fn threads(&self) -> usize {
        self.threads
    }

    /// Hands out the ranks heaviest first by `cost` (ties in rank order). Only the wall
    /// clock depends on the order.
    pub(super) fn reorder(&mut self, cost: impl Fn(usize) -> f64) {
        if self.threads > 1 {
            self.order
                .sort_by(|&a, &b| cost(b).total_cmp(&cost(a)).then(a.cmp(&b)));
        }
    }

    /// Runs `f` on every rank: on the calling thread alone, or on it and the helpers, each
    /// taking the next rank until none is left. `f` gets the thread's `Lap` on `clock`,
    /// started when the thread joined the phase.
    pub(super) fn each<F: Fn(&mut Rank, &mut Lap) + Sync>(
        &self,
        ranks: &mut [Rank],
        clock: fn() -> f64,
        f: F,
    ) {
        if self.threads == 1 || ranks.len() < 2 {
            let mut lap = Lap::start(clock);
            ranks.iter_mut().for_each(|r| f(r, &mut lap));
            return;
        }
        let mut slots: Vec<Option<&mut Rank>> = ranks.iter_mut().map(Some).collect();
        let ordered: Vec<&mut Rank> = if self.order.len() == slots.len() {
            self.order
                .iter()
                .map(|&k| slots[k].take().expect("the order is a permutation"))
                .collect()
        } else {
            slots.into_iter().flatten().collect()
        };
        // The next rank is claimed with one atomic add (a lock on the whole queue stalls every
        // thread when its holder is preempted); each slot's own lock is taken once, by the
        // thread that claimed it, so it never waits.
        let queue: Vec<Mutex<Option<&mut Rank>>> =
            ordered.into_iter().map(|r| Mutex::new(Some(r))).collect();
        let claimed = AtomicUsize::new(0);
        let work = || {
            let mut lap = Lap::start(clock);
            loop {
                let k = claimed.fetch_add(1, Ordering::Relaxed);
                let Some(slot) = queue.get(k) else { break };
                let r = slot
                    .lock()
                    .expect("rank slot")
                    .take()
                    .expect("claimed once");
                f(r, &mut lap);
            }
        };
        let raw: *const (dyn Fn() + Sync + '_) = &work;
        // SAFETY: only the lifetime is erased; `retract_and_wait` below keeps `work` (and all
        // it borrows) alive until no helper can call it any more, also when `work` panics.
        let ptr = TaskPtr(unsafe {
            std::mem::transmute::<*const (dyn Fn() + Sync + '_), *const (dyn Fn() + Sync + 'static)>(
                raw,
            )
        });
        self.post(ptr);
        let mine = std::panic::catch_unwind(std::panic::AssertUnwindSafe(&work));
        self.retract_and_wait();
        if let Err(p) = mine {
            std::panic::resume_unwind(p);
        }
        assert!(
            !self.board.panicked.swap(false, Ordering::SeqCst),
            "a rank's phase panicked on a helper thread"
        );
    }

    fn post(&self, task: TaskPtr) {
        let mut p = self.board.post.lock().expect("crew board");
        p.generation += 1;
        p.task = Some(task);
        self.board.generation.store(p.generation, Ordering::Release);
        if p.sleepers > 0 {
            self.board.wake.notify_all();
        }
    }

    /// Keeps helpers that have not started out of the phase, then waits for those in it.
    fn retract_and_wait(&self) {
        self.board.post.lock().expect("crew board").task = None;
        let start = Instant::now();
        while self.board.inside.load(Ordering::Acquire) != 0 {
            if start.elapsed() < SPIN {
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
    }
}

impl Drop for Crew {
    fn drop(&mut self) {
        if let Ok(mut p) = self.board.post.lock() {
            p.quit = true;
            self.board.wake.notify_all();
        }
        for h in self.helpers.drain(..) {
            let _ = h.join();
        }
    }
}

/// A helper's life: wait for a phase (spinning a little, then asleep), run it once, repeat.
fn helper(board: &Board) {
    let mut seen = 0u64;
    loop {
        let start = Instant::now();
        while board.generation.load(Ordering::Acquire) == seen && start.elapsed() < SPIN {
            std::hint::spin_loop();
        }
        let mut p = board.post.lock().expect("crew board");
        while p.generation == seen && !p.quit {
            p.sleepers += 1;
            p = board.wake.wait(p).expect("crew board");
            p.sleepers -= 1;
        }
        if p.quit {
            return;
        }
        seen = p.generation;
        let Some(task) = p.task else { continue };
        board.inside.fetch_add(1, Ordering::SeqCst);
        drop(p);
        // SAFETY: the task is live: it was taken under the lock while posted, and the caller
        // does not return before `inside` drops back to zero.
        let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| unsafe { (*task.0)() }));
        if run.is_err() {
            board.panicked.store(true, Ordering::SeqCst);
        }
        // The last touch of the task.
        board.inside.fetch_sub(1, Ordering::Release);
    }
}

/// One thread's clock, read once per boundary: each `lap` is the seconds since the previous
/// one (or since the start). A rank's first lap of a phase also holds the few instructions
/// between ranks (taking it from the queue, the previous rank's counters), so the laps of a
/// thread add up to its whole time in the phase.
pub(super) struct Lap {
    clock: fn() -> f64,
    last: f64,
}

impl Lap {
    pub(super) fn start(clock: fn() -> f64) -> Self {
        Lap {
            clock,
            last: clock(),
        }
    }

    /// Seconds since the last lap.
    #[inline]
    pub(super) fn lap(&mut self) -> f64 {
        let now = (self.clock)();
        let t = now - self.last;
        self.last = now;
        t
    }
}
