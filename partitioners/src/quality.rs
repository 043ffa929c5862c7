//! Measures of a partition, and the relabelling that keeps rebalances cheap.
//!
//! Quality is measured outside the partitioners so every algorithm is judged by the same
//! yardstick: load imbalance (max part weight over mean part weight), cut edges and halo cells
//! (proxies for ghost-exchange volume) and migration against a previous assignment (what a
//! rebalance costs). [`renumber_to_match`] relabels a new partition's parts to overlap the
//! previous one as much as possible; the partitioners call it automatically when
//! [`crate::Problem::previous`] is set.
//!
//! All functions check their inputs and answer with [`PartitionError`], never a panic.

use crate::{check_len, Graph, PartitionError, Problem};

fn check_ids(what: &'static str, parts: &[u32], k: usize) -> Result<(), PartitionError> {
    match parts.iter().position(|&p| p as usize >= k) {
        Some(index) => Err(PartitionError::PartOutOfRange {
            what,
            index,
            value: parts[index],
            parts: k,
        }),
        None => Ok(()),
    }
}

/// The total weight of each part `0..k`.
pub fn part_weights(parts: &[u32], weights: &[f64], k: usize) -> Result<Vec<f64>, PartitionError> {
    check_len("weights", parts.len(), weights.len())?;
    check_ids("parts", parts, k)?;
    crate::check_weights(weights)?;
    let mut sums = vec![0.0; k];
    for (&p, &w) in parts.iter().zip(weights) {
        sums[p as usize] += w;
    }
    Ok(sums)
}

/// The number of cells in each part `0..k`.
pub fn part_sizes(parts: &[u32], k: usize) -> Result<Vec<usize>, PartitionError> {
    check_ids("parts", parts, k)?;
    let mut sizes = vec![0; k];
    for &p in parts {
        sizes[p as usize] += 1;
    }
    Ok(sizes)
}

/// Load imbalance: the heaviest part's weight over the mean part weight `W / k` (1.0 is
/// perfect; the modelled parallel time of a step is proportional to it). 1.0 when `W = 0`.
pub fn imbalance(parts: &[u32], weights: &[f64], k: usize) -> Result<f64, PartitionError> {
    if k == 0 {
        return Err(PartitionError::ZeroParts);
    }
    let sums = part_weights(parts, weights, k)?;
    let total: f64 = sums.iter().sum();
    if total == 0.0 {
        return Ok(1.0);
    }
    let max = sums.iter().cloned().fold(0.0, f64::max);
    Ok(max / (total / k as f64))
}

fn check_graph(graph: &Graph, parts: &[u32]) -> Result<(), PartitionError> {
    graph.validate(parts.len())
}

/// Undirected edges whose two cells lie in different parts. Each edge `{u, v}` is counted once,
/// from its `u < v` entry, as stored in a symmetric CSR graph (METIS's "edge cut").
pub fn cut_edges(graph: &Graph, parts: &[u32]) -> Result<usize, PartitionError> {
    check_graph(graph, parts)?;
    let mut cut = 0;
    for u in 0..parts.len() {
        let pu = parts[u];
        cut += graph
            .neighbours(u)
            .iter()
            .filter(|&&v| v > u && parts[v] != pu)
            .count();
    }
    Ok(cut)
}

/// Cells with at least one neighbour in another part: the cells some other part must see as
/// ghosts (each counted once, however many parts see it).
pub fn halo_cells(graph: &Graph, parts: &[u32]) -> Result<usize, PartitionError> {
    check_graph(graph, parts)?;
    Ok((0..parts.len())
        .filter(|&u| graph.neighbours(u).iter().any(|&v| parts[v] != parts[u]))
        .count())
}

/// What moves between two assignments of the same cells.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Migration {
    /// Cells whose part changed.
    pub cells: usize,
    /// Their total weight.
    pub weight: f64,
    /// `weight` over the total weight (0 when the total is 0).
    pub weight_fraction: f64,
}

/// Cells (and their weight) whose part differs between `previous` and `current`. Labels are
/// compared as they are: relabel first ([`renumber_to_match`]) to count only real moves.
pub fn migration(
    previous: &[u32],
    current: &[u32],
    weights: &[f64],
) -> Result<Migration, PartitionError> {
    check_len("current", previous.len(), current.len())?;
    check_len("weights", previous.len(), weights.len())?;
    let (mut cells, mut weight, mut total) = (0, 0.0, 0.0);
    for ((&a, &b), &w) in previous.iter().zip(current).zip(weights) {
        total += w;
        if a != b {
            cells += 1;
            weight += w;
        }
    }
    Ok(Migration {
        cells,
        weight,
        weight_fraction: if total > 0.0 { weight / total } else { 0.0 },
    })
}

/// Relabels the parts of `current` (ids in `0..k`) so they overlap `previous` as much as
/// possible, and returns the map applied (`new label = map[old label]`).
///
/// The overlap of new part `b` with previous part `a` is the weight (then, to break ties and
/// to handle zero weights, the count) of the cells in both. The entries of that `k x k_prev`
/// matrix are sorted by decreasing overlap and taken greedily: `b -> a` if neither is taken yet.
/// Greedy matching is within a factor 2 of the maximum-weight matching and, for the typical
/// rebalance where most parts keep most of their cells, finds the same one. Parts left unmatched
/// (new parts, or parts whose previous label is `>= k`) take the free labels in increasing
/// order. `previous` may use any ids (the part count may have changed); `weights` are checked.
pub fn renumber_to_match(
    previous: &[u32],
    current: &mut [u32],
    k: usize,
    weights: &[f64],
) -> Result<Vec<u32>, PartitionError> {
    let n = current.len();
    check_len("previous", n, previous.len())?;
    check_len("weights", n, weights.len())?;
    check_ids("current", current, k)?;
    crate::check_weights(weights)?;
    // Overlap entries (weight, count) keyed by (previous, new). Only previous ids < k can be
    // kept as labels; cells whose previous id is >= k must move in any case.
    let dense = k.checked_mul(k).is_some_and(|kk| kk <= 1 << 22);
    let mut entries: Vec<(f64, usize, u32, u32)> = Vec::new();
    if dense {
        let mut w = vec![0.0f64; k * k];
        let mut c = vec![0usize; k * k];
        for ((&a, &b), &x) in previous.iter().zip(current.iter()).zip(weights) {
            if (a as usize) < k {
                let i = a as usize * k + b as usize;
                w[i] += x;
                c[i] += 1;
            }
        }
        for i in 0..k * k {
            if c[i] > 0 {
                entries.push((w[i], c[i], (i / k) as u32, (i % k) as u32));
            }
        }
    } else {
        let mut map = std::collections::HashMap::new();
        for ((&a, &b), &x) in previous.iter().zip(current.iter()).zip(weights) {
            if (a as usize) < k {
                let e = map.entry((a, b)).or_insert((0.0f64, 0usize));
                e.0 += x;
                e.1 += 1;
            }
        }
        entries.extend(map.into_iter().map(|((a, b), (w, c))| (w, c, a, b)));
    }
    // Descending overlap; the labels break the remaining ties so the result is deterministic.
    entries.sort_unstable_by(|x, y| {
        y.0.total_cmp(&x.0)
            .then(y.1.cmp(&x.1))
            .then(x.2.cmp(&y.2))
            .then(x.3.cmp(&y.3))
    });
    const FREE: u32 = u32::MAX;
    let mut map = vec![FREE; k];
    let mut taken = vec![false; k];
    for &(_, _, a, b) in &entries {
        if map[b as usize] == FREE && !taken[a as usize] {
            map[b as usize] = a;
            taken[a as usize] = true;
        }
    }
    let mut free = (0..k as u32).filter(|&a| !taken[a as usize]);
    for m in map.iter_mut() {
        if *m == FREE {
            // As many free labels as unmatched parts: the matching is one-to-one.
            *m = free.next().unwrap_or(0);
        }
    }
    for p in current.iter_mut() {
        *p = map[*p as usize];
    }
    Ok(map)
}

/// Every measure at once, for reports and benchmarks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quality {
    /// See [`imbalance`].
    pub imbalance: f64,
    /// See [`cut_edges`]; `None` without a graph.
    pub cut_edges: Option<usize>,
    /// See [`halo_cells`]; `None` without a graph.
    pub halo_cells: Option<usize>,
    /// Against `problem.previous`; `None` without one.
    pub migration: Option<Migration>,
    /// Parts with no cell.
    pub empty_parts: usize,
}

/// Measures `parts` as a solution of `problem` (graph and previous assignment taken from it).
pub fn measure(problem: &Problem, parts: &[u32]) -> Result<Quality, PartitionError> {
    check_len("parts", problem.cells(), parts.len())?;
    let k = problem.parts;
    let imbalance = imbalance(parts, problem.weights, k)?;
    let empty_parts = part_sizes(parts, k)?.iter().filter(|&&s| s == 0).count();
    let (cut_edges, halo_cells) = match &problem.graph {
        Some(g) => (Some(cut_edges(g, parts)?), Some(halo_cells(g, parts)?)),
        None => (None, None),
    };
    let migration = match problem.previous {
        Some(prev) => Some(migration(prev, parts, problem.weights)?),
        None => None,
    };
    Ok(Quality {
        imbalance,
        cut_edges,
        halo_cells,
        migration,
        empty_parts,
    })
}
