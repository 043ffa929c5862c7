//! Space-filling-curve partitioners: Morton and Hilbert order, cut into weighted chunks.
//!
//! This is the p4est way (Burstedde et al. 2011), as Lethe uses it: cells are ordered along a
//! space-filling curve through the octree of the domain and the order is cut into `k`
//! contiguous chunks of (nearly) equal cumulative weight. The curve keeps each chunk compact, so
//! halos stay small, and a small change of weights moves the cuts a little, so rebalancing
//! migrates little.
//!
//! The octree is that of the bounding *cube* of the centres (the longest extent on every axis,
//! as a single p4est tree would be), 21 levels deep: each centre is quantised to 21 bits per axis
//! and its 63-bit key is computed from those. For a regular grid of `2^n` cells per axis each
//! cell lands in its own level-`n` octant, so the order is exactly the level-`n` curve.
//!
//! The module must not know anything about particles or ranks: it sees centres and weights.

use std::time::Instant;

use crate::{finish, single_part, with_scratch, Detail, PartitionError, PartitionInfo, Partitioner, Problem};

/// Bits per axis of the quantised centres: 3 x 21 = 63 bits fit one `u64` key.
pub const BITS: u32 = 21;

/// Which curve orders the cells.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub enum Curve {
    /// Z-order (Morton 1966): bit interleaving. Cheap; chunks may be split in two pieces.
    Morton,
    /// Hilbert (1891), by Skilling's transpose algorithm (2004): consecutive cells are always
    /// face neighbours, so chunks are connected and halos are smaller.
    #[default]
    Hilbert,
}

/// Space-filling-curve partitioner (registry names `sfc-morton`, `sfc-hilbert`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Sfc {
    /// The curve to order cells along.
    pub curve: Curve,
}

thread_local! {
    static KEYS: std::cell::Cell<Vec<u128>> = const { std::cell::Cell::new(Vec::new()) };
    static PREFIX: std::cell::Cell<Vec<f64>> = const { std::cell::Cell::new(Vec::new()) };
}

impl Partitioner for Sfc {
    fn name(&self) -> &'static str {
        match self.curve {
            Curve::Morton => "sfc-morton",
            Curve::Hilbert => "sfc-hilbert",
        }
    }

    fn partition(
        &self,
        problem: &Problem,
        out: &mut [u32],
    ) -> Result<PartitionInfo, PartitionError> {
        let start = Instant::now();
        let bbox = problem.validate(out)?;
        let k = problem.parts;
        if k == 1 {
            return Ok(single_part(self.name(), start, out));
        }
        let zero_weight_fallback = with_scratch(&KEYS, |keys| {
            fill_keys(keys, problem.centres, bbox, self.curve);
            keys.sort_unstable();
            with_scratch(&PREFIX, |prefix| {
                prefix.reserve(keys.len() + 1);
                prefix.push(0.0);
                let mut acc = 0.0;
                for &key in keys.iter() {
                    acc += problem.weights[key as u32 as usize];
                    prefix.push(acc);
                }
                let (bounds, zero) = cut_prefix(prefix, k);
                for (part, w) in bounds.windows(2).enumerate() {
                    for &key in &keys[w[0]..w[1]] {
                        out[key as u32 as usize] = part as u32;
                    }
                }
                zero
            })
        });
        let detail = Detail::Sfc {
            curve: self.curve,
            bits_per_axis: BITS,
            zero_weight_fallback,
        };
        finish(self.name(), start, problem, out, detail)
    }
}

/// Spreads the low 21 bits of `v` to every third bit of a `u64` (bit `i` goes to bit `3i`).
#[inline]
fn spread3(v: u32) -> u64 {
    let mut x = (v as u64) & 0x1f_ffff;
    x = (x | (x << 32)) & 0x001f_0000_0000_ffff;
    x = (x | (x << 16)) & 0x001f_0000_ff00_00ff;
    x = (x | (x << 8)) & 0x100f_00f0_0f00_f00f;
    x = (x | (x << 4)) & 0x10c3_0c30_c30c_30c3;
    x = (x | (x << 2)) & 0x1249_2492_4924_9249;
    x
}

/// Interleaves three coordinates of up to 21 bits, `q[0]` most significant within each triple.
#[inline]
fn interleave(q: [u32; 3]) -> u64 {
    (spread3(q[0]) << 2) | (spread3(q[1]) << 1) | spread3(q[2])
}

/// The Morton key of quantised coordinates (21 bits each; higher bits are ignored).
#[inline]
pub fn morton_key(q: [u32; 3]) -> u64 {
    interleave(q)
}

/// The Hilbert key of quantised coordinates on a `2^bits` grid (`1 <= bits <= 21`), in
/// `0..8^bits`; consecutive keys belong to face-neighbouring points.
///
/// Skilling's `AxestoTranspose` turns the coordinates into the "transposed" Hilbert index in
/// place, whose bits interleaved (axis 0 most significant) are the index.
#[inline]
pub fn hilbert_key(q: [u32; 3], bits: u32) -> u64 {
    debug_assert!((1..=BITS).contains(&bits));
    let mask = (1u32 << bits) - 1;
    let mut x = [q[0] & mask, q[1] & mask, q[2] & mask];
    let m = 1u32 << (bits - 1);
    // Inverse undo: from the top level down, reflect or exchange the lower bits.
    let mut level = m;
    while level > 1 {
        let p = level - 1;
        for i in 0..3 {
            if x[i] & level != 0 {
                x[0] ^= p;
            } else {
                let t = (x[0] ^ x[i]) & p;
                x[0] ^= t;
                x[i] ^= t;
            }
        }
        level >>= 1;
    }
    // Gray encode.
    x[1] ^= x[0];
    x[2] ^= x[1];
    let mut t = 0;
    let mut level = m;
    while level > 1 {
        if x[2] & level != 0 {
            t ^= level - 1;
        }
        level >>= 1;
    }
    x[0] ^= t;
    x[1] ^= t;
    x[2] ^= t;
    interleave(x)
}

/// The cells in curve order (ties, i.e. cells in the same finest octant, by cell index).
///
/// Centres must be finite (as [`Problem::validate`] ensures) and fewer than `2^32`.
pub fn curve_order(centres: &[[f64; 3]], curve: Curve) -> Vec<u32> {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for c in centres {
        for a in 0..3 {
            lo[a] = lo[a].min(c[a]);
            hi[a] = hi[a].max(c[a]);
        }
    }
    let mut keys = Vec::with_capacity(centres.len());
    fill_keys(&mut keys, centres, [lo, hi], curve);
    keys.sort_unstable();
    keys.into_iter().map(|k| k as u32).collect()
}

/// Appends the curve key of every cell to `keys`, packed as `key << 32 | cell`.
///
/// The packing makes keys distinct, so the unstable sort that follows is deterministic and
/// breaks ties by cell index. Measured on 1e6 cells, pdqsort on u128 is as fast as an LSD radix
/// sort of (u64, u32) pairs here (both ~25 ms, memory bound) and much simpler.
fn fill_keys(keys: &mut Vec<u128>, centres: &[[f64; 3]], bbox: [[f64; 3]; 2], curve: Curve) {
    let [lo, hi] = bbox;
    let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max);
    // A single point (or no cell) gives extent 0: every key is 0 and the index decides.
    let scale = if extent > 0.0 {
        (1u64 << BITS) as f64 / extent
    } else {
        0.0
    };
    let top = (1u32 << BITS) - 1;
    // `as u32` saturates; the max corner lands exactly on 2^21 and is clamped into the tree.
    let quant = |c: &[f64; 3], a: usize| (((c[a] - lo[a]) * scale) as u32).min(top);
    keys.reserve(centres.len());
    const BLOCK: usize = 64;
    let mut x = [[0u32; BLOCK]; 3];
    for (b, chunk) in centres.chunks(BLOCK).enumerate() {
        let m = chunk.len();
        for (j, c) in chunk.iter().enumerate() {
            for a in 0..3 {
                x[a][j] = quant(c, a);
            }
        }
        if curve == Curve::Hilbert {
            hilbert_transpose_block(&mut x, m);
        }
        for j in 0..m {
            let key = interleave([x[0][j], x[1][j], x[2][j]]);
            keys.push(((key as u128) << 32) | (b * BLOCK + j) as u128);
        }
    }
}

/// Skilling's `AxestoTranspose` (21 bits, 3 axes) on a block of coordinates, branch-free and
/// lane by lane so the compiler vectorises it: the branchy scalar version mispredicts about
/// half its 60 branches per key and is ~5x slower on a million cells. Same result as
/// [`hilbert_key`] before interleaving.
fn hilbert_transpose_block<const B: usize>(x: &mut [[u32; B]; 3], m: usize) {
    let [x0, x1, x2] = x;
    let (x0, x1, x2) = (&mut x0[..m], &mut x1[..m], &mut x2[..m]);
    for level in (1..BITS).rev() {
        let p = (1u32 << level) - 1;
        // i = 0: reflect the low bits of x0 where its own bit is set.
        for v in x0.iter_mut() {
            let set = 0u32.wrapping_sub((*v >> level) & 1);
            *v ^= p & set;
        }
        for xi in [&mut *x1, &mut *x2] {
            for (a, b) in x0.iter_mut().zip(xi.iter_mut()) {
                let set = 0u32.wrapping_sub((*b >> level) & 1);
                *a ^= p & set;
                let t = (*a ^ *b) & p & !set;
                *a ^= t;
                *b ^= t;
            }
        }
    }
    // Gray encode, then undo the excess work: t's bit l is the parity of x2's bits above l
    // (bit 0 excluded), a suffix XOR.
    for ((a, b), c) in x0.iter_mut().zip(x1.iter_mut()).zip(x2.iter_mut()) {
        *b ^= *a;
        *c ^= *b;
        let mut y = *c & !1;
        y ^= y >> 1;
        y ^= y >> 2;
        y ^= y >> 4;
        y ^= y >> 8;
        y ^= y >> 16;
        let t = y >> 1;
        *a ^= t;
        *b ^= t;
        *c ^= t;
    }
}

/// Cuts a sequence of weights into `k` contiguous non-empty chunks of nearly equal weight.
///
/// Returns `k + 1` bounds: chunk `j` is `bounds[j]..bounds[j + 1]`. Requires
/// `1 <= k <= weights.len()` and weights finite and `>= 0` (otherwise the bounds are
/// meaningless but nothing panics). If the weights sum to zero, cell counts are balanced
/// instead.
///
/// The cuts are placed greedily from the front. Cut `j` aims at an equal share of the weight
/// still unassigned, `(W - P[start]) / (k - j + 1)`, and of the two cell boundaries around that
/// target it takes the one with the smaller "bottleneck estimate" `max(this chunk, mean of the
/// chunks after it)`. Re-aiming at the remaining share (instead of `j W / k`) and the lookahead
/// make a very heavy cell end up alone in its chunk instead of dragging a neighbour's share in;
/// with smooth weights it is the nearest-boundary rule of p4est. Each cut is kept inside
/// `[previous + 1, n - (k - j)]`, so no chunk is empty.
pub fn chunk_bounds(weights: &[f64], k: usize) -> Vec<usize> {
    chunk_bounds_inner(weights, k).0
}

fn chunk_bounds_inner(weights: &[f64], k: usize) -> (Vec<usize>, bool) {
    let mut prefix = Vec::with_capacity(weights.len() + 1);
    prefix.push(0.0);
    let mut acc = 0.0;
    for &w in weights {
        acc += w;
        prefix.push(acc);
    }
    cut_prefix(&mut prefix, k)
}

/// [`chunk_bounds`] on the prefix sums (`prefix[i]` = weight of the first `i` items, `n + 1`
/// entries); replaces them by counts if they sum to zero. Returns the bounds and that flag.
fn cut_prefix(prefix: &mut [f64], k: usize) -> (Vec<usize>, bool) {
    let n = prefix.len() - 1;
    let zero = !(prefix[n] > 0.0);
    if zero {
        for (i, p) in prefix.iter_mut().enumerate() {
            *p = i as f64;
        }
    }
    let prefix = &*prefix;
    let total = prefix[n];
    let mut bounds = Vec::with_capacity(k + 1);
    bounds.push(0);
    if k == 0 || k > n {
        return (bounds, zero);
    }
    for j in 1..k {
        let start = bounds[j - 1];
        let left = (k - j + 1) as f64; // chunks still to fill, this one included
        let after = (k - j) as f64; // chunks after this one
        let target = prefix[start] + (total - prefix[start]) / left;
        let (lo, hi) = (start + 1, n - (k - j));
        let c = lo + prefix[lo..=hi].partition_point(|&p| p < target);
        let cost = |b: usize| (prefix[b] - prefix[start]).max((total - prefix[b]) / after);
        let below = (c - 1).clamp(lo, hi);
        let above = c.clamp(lo, hi);
        bounds.push(if cost(above) < cost(below) {
            above
        } else {
            below
        });
    }
    bounds.push(n);
    (bounds, zero)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_transpose_matches_scalar_hilbert() {
        let mut state = 7u64;
        let mut x = [[0u32; 64]; 3];
        let mut q = Vec::new();
        for j in 0..64 {
            let mut c = [0u32; 3];
            for a in 0..3 {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                c[a] = ((state >> 33) as u32) & ((1 << BITS) - 1);
                x[a][j] = c[a];
            }
            q.push(c);
        }
        hilbert_transpose_block(&mut x, 64);
        for (j, c) in q.iter().enumerate() {
            assert_eq!(interleave([x[0][j], x[1][j], x[2][j]]), hilbert_key(*c, BITS));
        }
    }
}
