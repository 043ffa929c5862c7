//! Cuts already computed, shared by the balancers of many replayed configurations.
//!
//! A partitioner's cut is a function of its input alone: the grid (fixed by the trace), the
//! part count and the cell weights. Replayed configurations of one trace ask for the same cut
//! again and again: every scheme starts from the same unit-weight decomposition, and "once",
//! "frequent" and "dynamic" with the same weights rebalance on the same cell counts at the
//! shared check times. The cache keys a cut by (partitioner, parts, SHA-256 of the weights'
//! bytes) and stores it before the relabelling to the previous assignment, which is cheap and
//! depends on the caller's history, so it is always done by the caller. A hit gives exactly
//! the assignment the partitioner would compute (the partitioners are deterministic, which the
//! invariance tests rely on already), and it carries the measured time of the cut it reuses,
//! so the replays' measured partition time stays the partitioner's. The stored cuts are bounded
//! by a byte budget: past it, cuts are computed and not kept.

use partitioners::PartitionInfo;
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// A stored cut: one part per cell, before relabelling, and the partitioner's report of
/// the call that computed it (its measured time included).
pub struct Cut {
    pub parts: Vec<u32>,
    pub info: PartitionInfo,
}

type Key = (&'static str, usize, [u8; 32]);

/// The shared store (see the module doc). Thread-safe: the runner's jobs share one per trace.
pub struct CutCache {
    inner: Mutex<Inner>,
    max_bytes: usize,
}

#[derive(Default)]
struct Inner {
    cuts: HashMap<Key, Arc<Cut>>,
    bytes: usize,
    hits: u64,
    misses: u64,
}

/// What a cache did: lookups answered from it, cuts computed, bytes kept.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CutStats {
    pub hits: u64,
    pub misses: u64,
    pub bytes: usize,
}

/// The budget of [`CutCache::default`]: 1 GiB of stored cuts (256 Mi cells).
pub const DEFAULT_MAX_BYTES: usize = 1 << 30;

impl Default for CutCache {
    fn default() -> Self {
        CutCache::new(DEFAULT_MAX_BYTES)
    }
}

impl CutCache {
    pub fn new(max_bytes: usize) -> Self {
        CutCache {
            inner: Mutex::default(),
            max_bytes,
        }
    }

    /// The key of a cut of `weights` into `parts` parts by `partitioner`.
    pub fn key(partitioner: &'static str, parts: usize, weights: &[f64]) -> Key {
        let mut h = Sha256::new();
        for w in weights {
            h.update(w.to_bits().to_le_bytes());
        }
        (partitioner, parts, h.finalize().into())
    }

    pub fn get(&self, key: &Key) -> Option<Arc<Cut>> {
        let mut g = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        let hit = g.cuts.get(key).cloned();
        match hit {
            Some(_) => g.hits += 1,
            None => g.misses += 1,
        }
        hit
    }

    /// Keeps `cut` under `key` unless the budget is spent (two jobs computing the same cut
    /// at once store it once; both got the same answer).
    pub fn put(&self, key: Key, cut: Arc<Cut>) {
        let mut g = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        let size = cut.parts.len() * std::mem::size_of::<u32>();
        if g.bytes + size <= self.max_bytes && !g.cuts.contains_key(&key) {
            g.bytes += size;
            g.cuts.insert(key, cut);
        }
    }

    pub fn stats(&self) -> CutStats {
        let g = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        CutStats {
            hits: g.hits,
            misses: g.misses,
            bytes: g.bytes,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn keys_tell_weights_parts_and_partitioners_apart() {
        let w = [1.0, 2.0, 3.0];
        let k = CutCache::key("rcb", 2, &w);
        assert_eq!(k, CutCache::key("rcb", 2, &[1.0, 2.0, 3.0]));
        assert_ne!(k, CutCache::key("rcb", 3, &w));
        assert_ne!(k, CutCache::key("sfc-morton", 2, &w));
        assert_ne!(k, CutCache::key("rcb", 2, &[1.0, 2.0, 3.000000000000001]));
        // -0.0 and 0.0 are different bits, so different keys (never a wrong hit).
        assert_ne!(
            CutCache::key("rcb", 2, &[0.0]),
            CutCache::key("rcb", 2, &[-0.0])
        );
    }

    #[test]
    fn the_budget_bounds_what_is_kept() {
        let c = CutCache::new(8); // two cells' worth
        let cut = |n| {
            Arc::new(Cut {
                parts: vec![0; n],
                info: PartitionInfo {
                    algorithm: "rcb",
                    elapsed: Duration::ZERO,
                    detail: partitioners::Detail::SinglePart,
                    renumbered: false,
                },
            })
        };
        let (a, b) = (
            CutCache::key("rcb", 2, &[1.0]),
            CutCache::key("rcb", 2, &[2.0]),
        );
        c.put(a, cut(2));
        c.put(b, cut(1));
        assert!(c.get(&a).is_some());
        assert!(c.get(&b).is_none(), "over the budget: not kept");
        assert_eq!(
            c.stats(),
            CutStats {
                hits: 1,
                misses: 1,
                bytes: 8
            }
        );
    }
}
