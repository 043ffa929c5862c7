//! Weighted recursive coordinate bisection (Berger & Bokhari 1987), for any part count.
//!
//! The cell set is cut by a plane normal to the longest extent of its bounding box so that the
//! left side gets the weight fraction `k1 / k` with `k1 = k / 2`, `k2 = k - k1`; both sides are
//! bisected again until one part is left. Odd `k` is handled by the uneven fractions, so any
//! `k` works, not only powers of two.
//!
//! Centres are quantised once to 32-bit integers in the bounding cube (precision 2^-32 of the
//! domain: far below any cell size) and packed with the weight and cell index into one 24-byte
//! item, so each level streams through contiguous memory instead of chasing indices. The cut is
//! found by weighted quickselect (`select_nth_unstable` on `(coordinate, cell index)` keys,
//! which are distinct, hence a deterministic total order): expected O(m) per set of `m` cells,
//! O(n log k) in all.

use crate::{with_scratch, Algorithm, Bbox, Detail, Outcome, Problem};

/// Recursive coordinate bisection partitioner (registry name `rcb`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Rcb {}

#[derive(Clone, Copy)]
struct Item {
    q: [u32; 3],
    cell: u32,
    w: f64,
}

#[inline]
fn key(it: &Item, axis: usize) -> u64 {
    ((it.q[axis] as u64) << 32) | it.cell as u64
}

impl Algorithm for Rcb {
    fn registry_name(&self) -> &'static str {
        "rcb"
    }

    fn cut(&self, problem: &Problem, bbox: Bbox, out: &mut [u32]) -> Outcome {
        let k = problem.parts;
        // Validated weights are >= 0, so their sum is 0 only if every weight is.
        let zero_weight_fallback = problem.weights.iter().sum::<f64>() == 0.0;
        let mut levels = 0;
        with_scratch(&ITEMS, |items| {
            quantise(items, problem, bbox, zero_weight_fallback);
            bisect(items, k, 0, 0, &mut levels, out);
        });
        Ok(Detail::Rcb {
            levels,
            cuts: k - 1,
            zero_weight_fallback,
        })
    }
}

thread_local! {
    static ITEMS: std::cell::Cell<Vec<Item>> = const { std::cell::Cell::new(Vec::new()) };
}

fn quantise(items: &mut Vec<Item>, problem: &Problem, bbox: Bbox, unit_weights: bool) {
    let [lo, hi] = bbox;
    // One scale for all axes, so integer extents compare like physical ones.
    let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max);
    let scale = if extent > 0.0 {
        u32::MAX as f64 / extent
    } else {
        0.0
    };
    items.extend(
        problem
            .centres
            .iter()
            .zip(problem.weights)
            .enumerate()
            .map(|(i, (c, &w))| Item {
                q: [0, 1, 2].map(|a| ((c[a] - lo[a]) * scale) as u32),
                cell: i as u32,
                w: if unit_weights { 1.0 } else { w },
            }),
    );
}

/// Splits `items` into `k` parts numbered from `first`.
fn bisect(items: &mut [Item], k: usize, first: u32, depth: u32, levels: &mut u32, out: &mut [u32]) {
    *levels = (*levels).max(depth);
    if k == 1 {
        for it in items.iter() {
            out[it.cell as usize] = first;
        }
        return;
    }
    let mut lo = [u32::MAX; 3];
    let mut hi = [0u32; 3];
    let mut total = 0.0;
    for it in items.iter() {
        for a in 0..3 {
            lo[a] = lo[a].min(it.q[a]);
            hi[a] = hi[a].max(it.q[a]);
        }
        total += it.w;
    }
    // Longest extent; ties go to the lowest axis.
    let mut axis = 0;
    for a in 1..3 {
        if hi[a] - lo[a] > hi[axis] - lo[axis] {
            axis = a;
        }
    }
    let k1 = k / 2;
    let k2 = k - k1;
    let p = weighted_split(items, axis, total, k1, k2);
    let (left, right) = items.split_at_mut(p);
    bisect(left, k1, first, depth + 1, levels, out);
    bisect(right, k2, first + k1 as u32, depth + 1, levels, out);
}

/// Reorders `items` so that its first `p` items are the `p` smallest along `axis` and returns
/// the `p` in `[k1, m - k2]` minimising `max(left / k1, right / k2)`, the heavier side's weight
/// per part. With smooth weights that is the cut closest to the target fraction `k1 / k`; with a
/// very heavy cell it keeps the heavy side as light as possible. The bounds keep at least one
/// cell per part on either side.
fn weighted_split(items: &mut [Item], axis: usize, total: f64, k1: usize, k2: usize) -> usize {
    let m = items.len();
    let target = total * k1 as f64 / (k1 + k2) as f64;
    let cost = |left: f64| (left / k1 as f64).max((total - left) / k2 as f64);
    // Invariant: items[..lo] <= items[lo..hi] <= items[hi..] (by key) and `acc` is the weight of
    // items[..lo]; the best cut lies in lo..=hi because the cost is unimodal in the cut.
    let (mut lo, mut hi, mut acc) = (0usize, m, 0.0f64);
    while hi - lo > 32 {
        let mid = lo + (hi - lo) / 2;
        items[lo..hi].select_nth_unstable_by_key(mid - lo, |it| key(it, axis));
        let wl: f64 = items[lo..mid].iter().map(|it| it.w).sum();
        if acc + wl >= target {
            hi = mid;
        } else {
            acc += wl;
            lo = mid;
        }
    }
    items[lo..hi].sort_unstable_by_key(|it| key(it, axis));
    let (mut best, mut best_cost, mut left) = (lo, cost(acc), acc);
    for (i, it) in items[lo..hi].iter().enumerate() {
        left += it.w;
        let c = cost(left);
        if c < best_cost {
            best = lo + i + 1;
            best_cost = c;
        }
    }
    let p = best.clamp(k1, m - k2);
    if p < lo || p > hi {
        // Only when the cell-count bounds override the weights: make items[..p] exact.
        items.select_nth_unstable_by_key(p, |it| key(it, axis));
    }
    p
}
