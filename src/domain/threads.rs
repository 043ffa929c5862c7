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
struct TaskPtr(*const (dyn Fn(usize) + Sync + 'static));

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

/// The calling thread and its helpers. Every rank has a home thread that runs it first in
/// each phase, heaviest of its list first, so that a rank's arrays stay in one core's caches
/// from phase to phase; a thread whose list is done takes the lightest rank left on another
/// list, so a thread the system has not scheduled delays nothing.
///
/// Why homes and not one shared queue: with one queue the drum's ranks (a few hundred
/// kilobytes each) changed core from phase to phase and their work took up to a third more
/// CPU on two threads than on one; the caches, not the hand-over, were the cost.
pub(super) struct Crew {
    threads: usize,
    board: Arc<Board>,
    helpers: Vec<std::thread::JoinHandle<()>>,
    /// The home thread of each rank (index into `lists`).
    home: Vec<usize>,
    /// Each thread's ranks, heaviest first at the last `reorder`.
    lists: Vec<Vec<usize>>,
}

/// A move of a rank to another home must shorten the busier thread's share by this fraction:
/// the costs are one step's clock readings, and a rank moved back and forth would lose its
/// caches every time.
const MOVE_GAIN: f64 = 0.05;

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
                    .spawn(move || helper(&b, k))
                    .ok()
            })
            .collect();
        let threads = helpers.len() + 1;
        let mut crew = Crew {
            threads,
            board,
            helpers,
            home: Vec::new(),
            lists: Vec::new(),
        };
        crew.even_homes(ranks);
        crew
    }

    /// Threads the ranks actually run on.
    pub(super) fn threads(&self) -> usize {
        self.threads
    }

    /// Homes in contiguous blocks of ranks, the same number on every thread (give or take one).
    fn even_homes(&mut self, ranks: usize) {
        self.home = (0..ranks)
            .map(|k| k * self.threads / ranks.max(1))
            .collect();
        self.lists = vec![Vec::new(); self.threads];
        for (k, &t) in self.home.iter().enumerate() {
            self.lists[t].push(k);
        }
    }

    /// Moves ranks to other homes while a move shortens the busiest thread's share of `cost`
    /// by at least `MOVE_GAIN`, one rank at a time from the busiest thread to the idlest, the
    /// rank whose cost is nearest half their gap; then orders each list heaviest first (ties
    /// in rank order). Only the wall clock depends on the homes and the order.
    pub(super) fn reorder(&mut self, cost: impl Fn(usize) -> f64) {
        if self.threads == 1 {
            return;
        }
        let n = self.home.len();
        let c: Vec<f64> = (0..n).map(&cost).collect();
        let mut load = vec![0.0; self.threads];
        for k in 0..n {
            load[self.home[k]] += c[k];
        }
        for _ in 0..n {
            let busy = (0..self.threads)
                .max_by(|&a, &b| load[a].total_cmp(&load[b]))
                .expect("threads");
            let idle = (0..self.threads)
                .min_by(|&a, &b| load[a].total_cmp(&load[b]))
                .expect("threads");
            let gap = load[busy] - load[idle];
            let best = (0..n)
                .filter(|&k| self.home[k] == busy && c[k] > 0.0 && c[k] < gap)
                .min_by(|&a, &b| {
                    (c[a] - gap / 2.0)
                        .abs()
                        .total_cmp(&(c[b] - gap / 2.0).abs())
                });
            let Some(k) = best else { break };
            if (load[busy] - c[k]).max(load[idle] + c[k]) > load[busy] * (1.0 - MOVE_GAIN) {
                break;
            }
            load[busy] -= c[k];
            load[idle] += c[k];
            self.home[k] = idle;
        }
        for l in &mut self.lists {
            l.clear();
        }
        for (k, &t) in self.home.iter().enumerate() {
            self.lists[t].push(k);
        }
        for l in &mut self.lists {
            l.sort_by(|&a, &b| c[b].total_cmp(&c[a]).then(a.cmp(&b)));
        }
    }

    /// Runs `f` on every rank: on the calling thread alone, or on it and the helpers, each
    /// running its own ranks and then taking what is left on the others' lists. `f` gets the
    /// thread's `Lap` on `clock`, started when the thread joined the phase.
    pub(super) fn each<F: Fn(&mut Rank, &mut Lap) + Sync>(
        &mut self,
        ranks: &mut [Rank],
        clock: fn() -> f64,
        f: F,
    ) {
        if self.threads == 1 || ranks.len() < 2 {
            let mut lap = Lap::start(clock);
            ranks.iter_mut().for_each(|r| f(r, &mut lap));
            return;
        }
        if self.home.len() != ranks.len() {
            self.even_homes(ranks.len());
        }
        // Each slot's lock is taken once, by the thread that claimed the rank, so it never
        // waits; a rank is claimed from a list's span with one atomic update (a lock on a
        // whole list stalls every thread when its holder is preempted).
        let slots: Vec<Mutex<Option<&mut Rank>>> =
            ranks.iter_mut().map(|r| Mutex::new(Some(r))).collect();
        let lists = &self.lists;
        let spans: Vec<Span> = lists.iter().map(|l| Span::new(l.len())).collect();
        let run = |k: usize, lap: &mut Lap| {
            let r = slots[k]
                .lock()
                .expect("rank slot")
                .take()
                .expect("claimed once");
            f(r, lap);
        };
        let work = |t: usize| {
            let mut lap = Lap::start(clock);
            let own = t % lists.len();
            while let Some(i) = spans[own].front() {
                run(lists[own][i], &mut lap);
            }
            for d in 1..lists.len() {
                let other = (own + d) % lists.len();
                while let Some(i) = spans[other].back() {
                    run(lists[other][i], &mut lap);
                }
            }
        };
        let raw: *const (dyn Fn(usize) + Sync + '_) = &work;
        // SAFETY: only the lifetime is erased; `retract_and_wait` below keeps `work` (and all
        // it borrows) alive until no helper can call it any more, also when `work` panics.
        let ptr = TaskPtr(unsafe {
            std::mem::transmute::<
                *const (dyn Fn(usize) + Sync + '_),
                *const (dyn Fn(usize) + Sync + 'static),
            >(raw)
        });
        self.post(ptr);
        let mine = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| work(0)));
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

/// A helper's life: wait for a phase (spinning a little, then asleep), run it once as thread
/// `me`, repeat.
fn helper(board: &Board, me: usize) {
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
        let run =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| unsafe { (*task.0)(me) }));
        if run.is_err() {
            board.panicked.store(true, Ordering::SeqCst);
        }
        // The last touch of the task.
        board.inside.fetch_sub(1, Ordering::Release);
    }
}

/// The ranks of one list not yet claimed: positions `front..back`, packed in one word so that
/// the owner (from the front, heaviest first) and the other threads (from the back, lightest
/// first) claim each position exactly once.
struct Span(AtomicU64);

impl Span {
    fn new(len: usize) -> Self {
        Span(AtomicU64::new((len as u64) << 32))
    }

    fn front(&self) -> Option<usize> {
        self.claim(|f, b| (f < b).then(|| (f, (b << 32) | (f + 1))))
    }

    fn back(&self) -> Option<usize> {
        self.claim(|f, b| (f < b).then(|| (b - 1, ((b - 1) << 32) | f)))
    }

    /// `pick(front, back)` gives the claimed position and the new word, or `None` if empty.
    fn claim(&self, pick: impl Fn(u64, u64) -> Option<(u64, u64)>) -> Option<usize> {
        let mut v = self.0.load(Ordering::Relaxed);
        loop {
            let (pos, next) = pick(v & 0xffff_ffff, v >> 32)?;
            match self
                .0
                .compare_exchange_weak(v, next, Ordering::Relaxed, Ordering::Relaxed)
            {
                Ok(_) => return Some(pos as usize),
                Err(now) => v = now,
            }
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_span_gives_each_position_once_from_both_ends() {
        let s = Span::new(5);
        let taken = [s.front(), s.back(), s.front(), s.back(), s.front()];
        assert_eq!(taken, [Some(0), Some(4), Some(1), Some(3), Some(2)]);
        assert_eq!((s.front(), s.back()), (None, None));
        // Under contention: four threads drain one long span, every position exactly once.
        let s = Span::new(10_000);
        let seen: Vec<AtomicUsize> = (0..10_000).map(|_| AtomicUsize::new(0)).collect();
        std::thread::scope(|sc| {
            for t in 0..4 {
                let (s, seen) = (&s, &seen);
                sc.spawn(move || loop {
                    let got = if t % 2 == 0 { s.front() } else { s.back() };
                    let Some(i) = got else { break };
                    seen[i].fetch_add(1, Ordering::Relaxed);
                });
            }
        });
        assert!(seen.iter().all(|c| c.load(Ordering::Relaxed) == 1));
    }

    #[test]
    fn every_rank_runs_once_per_phase_on_any_thread_count() {
        for threads in [1, 2, 3, 8] {
            let mut crew = Crew::new(threads, 7);
            let mut ranks: Vec<Rank> = (0..7).map(Rank::new).collect();
            for phase in 0..50 {
                // Costs that change from phase to phase, so the homes move.
                crew.reorder(|k| ((k * 7 + phase) % 5) as f64 + 0.5);
                crew.each(&mut ranks, || 0.0, |r, _| r.d2 += 1.0);
            }
            assert!(ranks.iter().all(|r| r.d2 == 50.0), "threads {threads}");
            let mut homed: Vec<usize> = crew.lists.concat();
            homed.sort();
            assert_eq!(homed, (0..7).collect::<Vec<_>>());
        }
    }

    #[test]
    fn homes_move_only_for_a_real_gain_and_lists_run_heaviest_first() {
        let mut crew = Crew::new(2, 4);
        if crew.threads() < 2 {
            return; // the system refused the helper thread
        }
        assert_eq!(crew.lists, vec![vec![0, 1], vec![2, 3]]);
        // Loads 2 + 2 against 1 + 1: a rank of cost 2 is not below the gap of 2, so moving it
        // would not shorten the busier share; nothing moves.
        crew.reorder(|k| [2.0, 2.0, 1.0, 1.0][k]);
        assert_eq!(crew.lists, vec![vec![0, 1], vec![2, 3]]);
        // Loads 3 + 1 against 0.5 + 0.5: moving rank 1 (cost 1, nearest half the gap of 3)
        // gives 3 against 2.
        crew.reorder(|k| [3.0, 1.0, 0.5, 0.5][k]);
        assert_eq!(crew.lists, vec![vec![0], vec![1, 2, 3]]);
        // Loads 2 against 2.98: no rank of thread 1 is below the gap, nothing moves; the order
        // follows the costs, heaviest first, ties in rank order.
        crew.reorder(|k| [2.0, 1.0, 0.98, 1.0][k]);
        assert_eq!(crew.lists, vec![vec![0], vec![1, 3, 2]]);
        // A move that would gain less than MOVE_GAIN is not made: 1.06 against 1.0, moving a
        // rank of 0.03 would give 1.03, under 3 % shorter.
        let mut crew = Crew::new(2, 6);
        crew.reorder(|k| [1.0, 0.03, 0.03, 1.0, 0.0, 0.0][k]);
        assert_eq!(crew.lists, vec![vec![0, 1, 2], vec![3, 4, 5]]);
    }
}
