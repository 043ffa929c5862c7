//! The threads the virtual ranks run on: the calling thread plus a pool of `threads - 1`
//! workers kept for the whole run (spawning threads for every phase of every step cost more
//! than a small rank's phase).
//!
//! Why the results cannot depend on it: a phase is one function applied to every rank, and
//! each rank's call reads only shared data that no call writes (the physics, the grids, the
//! wall frames) and writes only its own rank, so its arithmetic is the same whichever thread
//! runs it and whichever ranks run beside it; every reduction across ranks happens after the
//! phase, on the calling thread, in rank order. A rank's call runs from start to end on one
//! thread, so its thread CPU clock measures that rank's work only.
//!
//! The clock is read once per boundary between stages (`Lap`), not twice per stage: reading
//! a thread's CPU clock is a system call, and on the small ranks of the drum (700 particles)
//! the reads took a fifth of the step.

use super::Rank;
use std::sync::Mutex;

/// The calling thread and its pool; ranks are handed out one at a time, heaviest first (by
/// the last step's seconds), so a heavy rank starts early instead of finishing last.
pub(super) struct Crew {
    threads: usize,
    pool: Option<rayon::ThreadPool>,
    /// Rank indices, heaviest first at the last `reorder`.
    order: Vec<usize>,
}

impl Crew {
    /// Up to `threads` threads for `ranks` ranks (never more threads than ranks). If the pool
    /// cannot be started (the system refuses a thread), the ranks run on the calling thread.
    pub(super) fn new(threads: usize, ranks: usize) -> Self {
        let threads = threads.clamp(1, ranks.max(1));
        let pool = (threads > 1)
            .then(|| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads - 1)
                    .thread_name(|k| format!("dembal-rank-{k}"))
                    .build()
                    .ok()
            })
            .flatten();
        Crew {
            threads: if pool.is_some() { threads } else { 1 },
            pool,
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

    /// Runs `f` on every rank: on the calling thread alone, or on it and the pool's workers,
    /// each taking the next rank from a shared queue until none is left. `f` gets the
    /// thread's `Lap` on `clock`, started when the thread joined the phase.
    pub(super) fn each<F: Fn(&mut Rank, &mut Lap) + Sync>(
        &self,
        ranks: &mut [Rank],
        clock: fn() -> f64,
        f: F,
    ) {
        let Some(pool) = self.pool.as_ref().filter(|_| ranks.len() > 1) else {
            let mut lap = Lap::start(clock);
            ranks.iter_mut().for_each(|r| f(r, &mut lap));
            return;
        };
        let n = ranks.len();
        let mut slots: Vec<Option<&mut Rank>> = ranks.iter_mut().map(Some).collect();
        let queue: Vec<&mut Rank> = if self.order.len() == slots.len() {
            self.order
                .iter()
                .map(|&k| slots[k].take().expect("the order is a permutation"))
                .collect()
        } else {
            slots.into_iter().flatten().collect()
        };
        let queue = Mutex::new(queue.into_iter());
        let next = || queue.lock().expect("rank queue").next();
        let work = || {
            let mut lap = Lap::start(clock);
            while let Some(r) = next() {
                f(r, &mut lap)
            }
        };
        pool.in_place_scope(|s| {
            for _ in 1..self.threads.min(n) {
                s.spawn(|_| work());
            }
            work();
        });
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
