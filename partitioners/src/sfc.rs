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

use crate::{with_scratch, Algorithm, Bbox, Detail, Outcome, Problem};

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
    static KEYS: std::cell::Cell<Vec<u64>> = const { std::cell::Cell::new(Vec::new()) };
    static PREFIX: std::cell::Cell<Vec<f64>> = const { std::cell::Cell::new(Vec::new()) };
}

impl Algorithm for Sfc {
    fn registry_name(&self) -> &'static str {
        match self.curve {
            Curve::Morton => "sfc-morton",
            Curve::Hilbert => "sfc-hilbert",
        }
    }

    fn cut(&self, problem: &Problem, bbox: Bbox, out: &mut [u32]) -> Outcome {
        let k = problem.parts;
        let zero_weight_fallback = with_scratch(&KEYS, |keys| {
            let idx_bits = sorted_keys(keys, problem.centres, bbox, self.curve);
            let mask = (1u64 << idx_bits) - 1;
            with_scratch(&PREFIX, |prefix| {
                prefix.reserve(keys.len() + 1);
                prefix.push(0.0);
                let mut acc = 0.0;
                for &key in keys.iter() {
                    acc += problem.weights[(key & mask) as usize];
                    prefix.push(acc);
                }
                let (bounds, zero) = cut_prefix(prefix, k);
                for (part, w) in bounds.windows(2).enumerate() {
                    for &key in &keys[w[0]..w[1]] {
                        out[(key & mask) as usize] = part as u32;
                    }
                }
                zero
            })
        });
        Ok(Detail::Sfc {
            curve: self.curve,
            bits_per_axis: BITS,
            zero_weight_fallback,
        })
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
/// `0..8^bits`; consecutive keys belong to face-neighbouring points. `bits` outside `1..=21` is
/// clamped into it.
///
/// Skilling's `AxestoTranspose` turns the coordinates into the "transposed" Hilbert index in
/// place, whose bits interleaved (axis 0 most significant) are the index.
#[inline]
pub fn hilbert_key(q: [u32; 3], bits: u32) -> u64 {
    let bits = bits.clamp(1, BITS);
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
    let idx_bits = sorted_keys(&mut keys, centres, [lo, hi], curve);
    let mask = (1u64 << idx_bits) - 1;
    keys.into_iter().map(|k| (k & mask) as u32).collect()
}

/// Maps centres into the 21-bit octree of the bounding cube.
struct Quantiser {
    lo: [f64; 3],
    scale: f64,
}

impl Quantiser {
    fn new(bbox: Bbox) -> Self {
        let [lo, hi] = bbox;
        let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max);
        // A single point (or no cell) gives extent 0: every key is 0 and the index decides.
        let scale = if extent > 0.0 {
            (1u64 << BITS) as f64 / extent
        } else {
            0.0
        };
        Quantiser { lo, scale }
    }

    #[inline]
    fn axis(&self, c: &[f64; 3], a: usize) -> u32 {
        // `as u32` saturates; the max corner lands exactly on 2^21 and is clamped into the tree.
        (((c[a] - self.lo[a]) * self.scale) as u32).min((1 << BITS) - 1)
    }

    fn key(&self, c: &[f64; 3], curve: Curve) -> u64 {
        let q = [0, 1, 2].map(|a| self.axis(c, a));
        match curve {
            Curve::Morton => morton_key(q),
            Curve::Hilbert => hilbert_key(q, BITS),
        }
    }
}

/// Fills `keys` with the cells sorted by curve key, then cell index, each packed as
/// `truncated key << idx_bits | cell`, and returns `idx_bits` (the cell is `k & (2^idx_bits - 1)`).
///
/// Why packed into a `u64`: sorting 1e6 `u64` takes ~17 ms here against ~27 ms for `u128`
/// (`key << 32 | cell`) and the arrays after it are half the size. The price is that the key
/// keeps only its top `64 - idx_bits` bits (44 at a million cells: octree level 14, far finer
/// than any cell grid this crate sees); runs of cells whose truncated keys collide are re-sorted
/// by their full 63-bit key, so the order is exactly that of the full key in every case. (An LSD
/// radix sort of `(key, cell)` pairs was tried too: no faster here, the sort is memory bound.)
fn sorted_keys(keys: &mut Vec<u64>, centres: &[[f64; 3]], bbox: Bbox, curve: Curve) -> u32 {
    let n = centres.len();
    let idx_bits = (usize::BITS - n.saturating_sub(1).leading_zeros()).max(1);
    let keep = 64 - idx_bits;
    let drop = (3 * BITS).saturating_sub(keep); // low key bits lost to the index
    let quant = Quantiser::new(bbox);
    let transpose = block_transform();
    keys.reserve(n);
    const BLOCK: usize = 64;
    let mut x = [[0u32; BLOCK]; 3];
    for (b, chunk) in centres.chunks(BLOCK).enumerate() {
        let m = chunk.len();
        for (j, c) in chunk.iter().enumerate() {
            for (a, xa) in x.iter_mut().enumerate() {
                xa[j] = quant.axis(c, a);
            }
        }
        if curve == Curve::Hilbert {
            transpose(&mut x, m);
        }
        let [x0, x1, x2] = &x;
        for (j, ((&a, &b1), &c)) in x0[..m].iter().zip(&x1[..m]).zip(&x2[..m]).enumerate() {
            let key = interleave([a, b1, c]) >> drop;
            keys.push((key << idx_bits) | (b * BLOCK + j) as u64);
        }
    }
    keys.sort_unstable();
    if drop > 0 {
        let mask = (1u64 << idx_bits) - 1;
        let mut i = 0;
        while i < n {
            let head = keys[i] >> idx_bits;
            let mut j = i + 1;
            while j < n && keys[j] >> idx_bits == head {
                j += 1;
            }
            if j - i > 1 {
                keys[i..j].sort_by_cached_key(|&k| {
                    let cell = k & mask;
                    (quant.key(&centres[cell as usize], curve), cell)
                });
            }
            i = j;
        }
    }
    idx_bits
}

type BlockFn = fn(&mut [[u32; 64]; 3], usize);

/// The Hilbert block transform for this CPU: the same code compiled for AVX2 (8 lanes) when the
/// CPU has it, else for the x86-64 baseline (SSE2, 4 lanes); about 2x on the transform.
fn block_transform() -> BlockFn {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            return |x, m| {
                // SAFETY: only reached after detecting AVX2 on this CPU.
                unsafe { hilbert_transpose_block_avx2(x, m) }
            };
        }
    }
    hilbert_transpose_block::<64>
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn hilbert_transpose_block_avx2(x: &mut [[u32; 64]; 3], m: usize) {
    hilbert_transpose_block(x, m)
}

/// Skilling's `AxestoTranspose` (21 bits, 3 axes) on a block of coordinates, branch-free and
/// lane by lane so the compiler vectorises it: the branchy scalar version mispredicts about
/// half its 60 branches per key and is ~5x slower on a million cells. Same result as
/// [`hilbert_key`] before interleaving.
#[inline(always)]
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

/// The smallest bottleneck (heaviest chunk) over all cuts of the prefix sums into `k`
/// contiguous chunks, to a relative 1e-9, slightly rounded up so it is always feasible:
/// bisection on the bottleneck with the greedy probe of chains-on-chains partitioning,
/// O(k log n) a probe.
fn optimal_bottleneck(prefix: &[f64], k: usize) -> f64 {
    let n = prefix.len() - 1;
    let total = prefix[n];
    let feasible = |cap: f64| {
        let mut s = 0;
        for _ in 0..k {
            s += prefix[s..].partition_point(|&p| p - prefix[s] <= cap) - 1;
            if s == n {
                return true;
            }
        }
        false
    };
    let heaviest = prefix.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
    let mut lo = (total / k as f64).max(heaviest);
    if feasible(lo) {
        return lo;
    }
    // Greedy filling to W/k then one more cell never exceeds W/k + heaviest: a tight bracket,
    // so ~20 probes reach 1e-9 (each probe is k binary searches that miss the cache).
    let mut hi = (total / k as f64 + heaviest).min(total);
    if !feasible(hi) {
        hi = total;
    }
    while hi - lo > 1e-9 * lo {
        let mid = 0.5 * (lo + hi);
        if feasible(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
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
///
/// Greedy cuts alone can still be fooled by a heavy cell a little after a target (the chunk
/// before it stops short, the one with it then carries extra cells). So the optimal bottleneck
/// `B*` (the least possible heaviest chunk) is computed first, by bisection with the classic
/// greedy probe, and every cut is confined to the corridor where the chunk stays `<= B*` and the
/// rest still fits in the remaining chunks at `<= B*`. The heaviest chunk is therefore optimal
/// (to 1e-9), and with smooth weights the corridor is wide and the cuts are the greedy ones.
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
    let zero = prefix[n] == 0.0; // weights are >= 0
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
    // Feasibility corridor from the optimal bottleneck (see [`chunk_bounds`]): `reach[m]` is the
    // first index from which the suffix fits in `m` chunks of weight <= cap.
    let cap = optimal_bottleneck(prefix, k);
    let fits = |from: usize, to: usize| prefix[to] - prefix[from] <= cap;
    let mut reach = vec![n; k + 1];
    for m in 1..=k {
        let end = reach[m - 1];
        // First s with prefix[end] - prefix[s] <= cap, leaving at least one cell per chunk.
        let s = prefix[..end].partition_point(|&p| prefix[end] - p > cap);
        reach[m] = s.min(end.saturating_sub(1));
    }
    for j in 1..k {
        let start = bounds[j - 1];
        let left = (k - j + 1) as f64; // chunks still to fill, this one included
        let after = (k - j) as f64; // chunks after this one
        let target = prefix[start] + (total - prefix[start]) / left;
        let (mut lo, mut hi) = (start + 1, n - (k - j));
        // Stay where the optimal bottleneck is still reachable; a float edge case that empties
        // the corridor falls back to the plain count bounds.
        let furthest = start + prefix[start..].partition_point(|&p| p - prefix[start] <= cap) - 1;
        let (clo, chi) = (lo.max(reach[k - j]), hi.min(furthest));
        if clo <= chi && fits(start, clo) {
            (lo, hi) = (clo, chi);
        }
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
    #[allow(clippy::needless_range_loop)] // lanes and axes indexed as the transform sees them
    fn block_transpose_matches_scalar_hilbert() {
        let mut state = 7u64;
        let mut x = [[0u32; 64]; 3];
        let mut q = Vec::new();
        for j in 0..64 {
            let mut c = [0u32; 3];
            for a in 0..3 {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                c[a] = ((state >> 33) as u32) & ((1 << BITS) - 1);
                x[a][j] = c[a];
            }
            q.push(c);
        }
        let mut y = x;
        hilbert_transpose_block(&mut x, 64);
        block_transform()(&mut y, 64); // the AVX2 build where the CPU has it
        assert_eq!(x, y);
        for (j, c) in q.iter().enumerate() {
            assert_eq!(
                interleave([x[0][j], x[1][j], x[2][j]]),
                hilbert_key(*c, BITS)
            );
        }
    }
}
