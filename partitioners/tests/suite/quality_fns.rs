//! Quality functions on hand-built examples, and the relabelling.

use super::{names, run, Grid};
use partitioners::grid::{grid_graph, periodic_grid_graph, Stencil};
use partitioners::quality::{self, Migration};

/// A 2 x 2 x 1 grid: cells 0 1 / 2 3, edges 0-1, 0-2, 1-3, 2-3.
#[test]
fn cut_and_halo_on_a_square() {
    let g = grid_graph([2, 2, 1], Stencil::Face6).unwrap();
    assert_eq!(g.xadj, vec![0, 2, 4, 6, 8]);
    assert_eq!(g.adjncy, vec![1, 2, 0, 3, 0, 3, 1, 2]);
    let gr = g.as_graph();
    assert_eq!(quality::cut_edges(&gr, &[0, 0, 1, 1]).unwrap(), 2);
    assert_eq!(quality::halo_cells(&gr, &[0, 0, 1, 1]).unwrap(), 4);
    assert_eq!(quality::cut_edges(&gr, &[0, 0, 0, 1]).unwrap(), 2);
    assert_eq!(quality::halo_cells(&gr, &[0, 0, 0, 1]).unwrap(), 3);
    assert_eq!(quality::cut_edges(&gr, &[0, 0, 0, 0]).unwrap(), 0);
    assert_eq!(quality::halo_cells(&gr, &[0, 0, 0, 0]).unwrap(), 0);
    assert_eq!(quality::cut_edges(&gr, &[0, 1, 1, 0]).unwrap(), 4);
}

/// A periodic axis joins its two faces; along an axis of two cells the neighbour across the
/// face is the one inside (listed once), along an axis of one cell the cell itself (not
/// listed). Every periodic graph is symmetric, sorted and without repeats.
#[test]
fn periodic_grid_graphs_join_the_faces_once() {
    // 4 x 1 x 1 periodic along x: a ring.
    let g = periodic_grid_graph([4, 1, 1], Stencil::Face6, [true, false, false]).unwrap();
    assert_eq!(g.as_graph().neighbours(0), &[1, 3]);
    assert_eq!(g.as_graph().neighbours(3), &[0, 2]);
    // Periodic along y too, but y has one cell: nothing more.
    let h = periodic_grid_graph([4, 1, 1], Stencil::Face6, [true, true, false]).unwrap();
    assert_eq!(h.adjncy, g.adjncy);
    // 3 x 2 x 1 periodic along y (two cells): 0's y-neighbour is 3, once.
    let g = periodic_grid_graph([3, 2, 1], Stencil::Face6, [false, true, false]).unwrap();
    assert_eq!(g.as_graph().neighbours(0), &[1, 3]);
    assert_eq!(g.as_graph().neighbours(4), &[1, 3, 5]);
    // Without periodic axes it is the plain graph.
    let plain = grid_graph([3, 3, 3], Stencil::Full26).unwrap();
    let same = periodic_grid_graph([3, 3, 3], Stencil::Full26, [false; 3]).unwrap();
    assert_eq!((plain.xadj, plain.adjncy), (same.xadj, same.adjncy));
    for (dims, per, st) in [
        ([5, 2, 3], [true, true, false], Stencil::Face6),
        ([3, 3, 3], [true, true, true], Stencil::Full26),
        ([2, 2, 2], [true, false, true], Stencil::Full26),
    ] {
        let g = periodic_grid_graph(dims, st, per).unwrap();
        let gr = g.as_graph();
        let n = dims.iter().product::<usize>();
        for c in 0..n {
            let nb = gr.neighbours(c);
            assert!(
                nb.windows(2).all(|w| w[0] < w[1]),
                "{dims:?} cell {c}: {nb:?}"
            );
            assert!(!nb.contains(&c), "{dims:?} cell {c} lists itself");
            for &o in nb {
                assert!(
                    gr.neighbours(o).contains(&c),
                    "{dims:?}: {c} -> {o} one way"
                );
            }
        }
    }
    // Fully periodic 3 x 3 x 3 with 26 neighbours: every cell sees all 26 others.
    let g = periodic_grid_graph([3, 3, 3], Stencil::Full26, [true; 3]).unwrap();
    assert!((0..27).all(|c| g.as_graph().neighbours(c).len() == 26));
}

#[test]
fn grid_graph_degrees() {
    let g = grid_graph([3, 3, 3], Stencil::Face6).unwrap();
    let centre = 13;
    assert_eq!(g.as_graph().neighbours(centre), &[4, 10, 12, 14, 16, 22]);
    assert_eq!(g.as_graph().neighbours(0), &[1, 3, 9]);
    let g = grid_graph([3, 3, 3], Stencil::Full26).unwrap();
    assert_eq!(g.as_graph().neighbours(centre).len(), 26);
    assert_eq!(g.as_graph().neighbours(0).len(), 7);
    assert_eq!(g.adjncy.len(), 8 * 7 + 12 * 11 + 6 * 17 + 26);
}

#[test]
fn imbalance_and_weights() {
    let parts = [0, 0, 1, 2];
    let w = [1.0, 2.0, 3.0, 0.0];
    assert_eq!(
        quality::part_weights(&parts, &w, 3).unwrap(),
        vec![3.0, 3.0, 0.0]
    );
    assert_eq!(quality::imbalance(&parts, &w, 3).unwrap(), 3.0 / 2.0);
    assert_eq!(quality::imbalance(&parts, &[0.0; 4], 3).unwrap(), 1.0);
    assert_eq!(quality::part_sizes(&parts, 4).unwrap(), vec![2, 1, 1, 0]);
}

#[test]
fn migration_counts_cells_and_weight() {
    let m = quality::migration(&[0, 0, 1, 1], &[0, 1, 1, 0], &[1.0, 2.0, 3.0, 4.0]).unwrap();
    assert_eq!(
        m,
        Migration {
            cells: 2,
            weight: 6.0,
            weight_fraction: 0.6
        }
    );
}

#[test]
fn renumber_undoes_a_permutation() {
    let prev = [0, 0, 1, 1, 2, 2, 3];
    let mut cur = [2, 2, 3, 3, 0, 0, 1];
    let map = quality::renumber_to_match(&prev, &mut cur, 4, &[1.0; 7]).unwrap();
    assert_eq!(cur, prev);
    assert_eq!(map, vec![2, 3, 0, 1]);
}

#[test]
fn renumber_prefers_weight_then_fills_free_labels() {
    // New part 0 overlaps previous 1 by weight 5 (one cell) and previous 0 by weight 2 (two
    // cells): weight wins. New part 1 then gets the free label 0.
    let prev = [1, 0, 0, 0];
    let mut cur = [0, 0, 0, 1];
    let w = [5.0, 1.0, 1.0, 1.0];
    quality::renumber_to_match(&prev, &mut cur, 2, &w).unwrap();
    assert_eq!(cur, [1, 1, 1, 0]);
    // Previous ids beyond k (the part count shrank) are never labels.
    let prev = [7, 7, 1, 1];
    let mut cur = [0, 0, 1, 1];
    quality::renumber_to_match(&prev, &mut cur, 2, &[1.0; 4]).unwrap();
    assert_eq!(cur, [0, 0, 1, 1]);
    // Zero weights: counts decide.
    let prev = [1, 1, 0];
    let mut cur = [0, 0, 1];
    quality::renumber_to_match(&prev, &mut cur, 2, &[0.0; 3]).unwrap();
    assert_eq!(cur, [1, 1, 0]);
}

/// A partition, relabelled by a permutation and given back as `previous`: the partitioner
/// recomputes the same cut and relabels it back, so nothing migrates.
#[test]
fn partitioners_renumber_to_zero_migration() {
    let g = Grid::new([12, 10, 8]);
    let w: Vec<f64> = (0..g.cells()).map(|i| 1.0 + (i % 5) as f64).collect();
    let k = 13;
    for name in names() {
        let (first, _) = run(name, &g.problem(&w, k));
        let perm: Vec<u32> = (0..k as u32).map(|p| (p * 5 + 3) % k as u32).collect();
        let prev: Vec<u32> = first.iter().map(|&p| perm[p as usize]).collect();
        let (again, info) = run(name, &g.problem(&w, k).with_previous(&prev));
        assert!(info.renumbered);
        let m = quality::migration(&prev, &again, &w).unwrap();
        assert_eq!(m.cells, 0, "{name}");
    }
}

/// After a small perturbation, relabelling moves far less than raw labels would.
#[test]
fn renumbering_reduces_migration_after_perturbation() {
    let g = Grid::new([16, 16, 16]);
    let w: Vec<f64> = g.centres.iter().map(|c| 1.0 + c[2]).collect();
    let w2: Vec<f64> = g.centres.iter().map(|c| 1.0 + c[2] + 0.05 * c[0]).collect();
    let k = 8;
    for name in names() {
        let (first, _) = run(name, &g.problem(&w, k));
        // The previous assignment, labels rotated: without relabelling almost everything moves.
        let prev: Vec<u32> = first.iter().map(|&p| (p + 1) % k as u32).collect();
        let (raw, _) = run(name, &g.problem(&w2, k));
        let (matched, _) = run(name, &g.problem(&w2, k).with_previous(&prev));
        let m_raw = quality::migration(&prev, &raw, &w2).unwrap();
        let m = quality::migration(&prev, &matched, &w2).unwrap();
        assert!(
            m.cells * 2 < m_raw.cells,
            "{name}: {} moved with relabelling, {} without",
            m.cells,
            m_raw.cells
        );
    }
}

#[test]
fn measure_collects_everything() {
    let g = Grid::new([4, 4, 4]);
    let w = vec![1.0; 64];
    let prev = vec![0u32; 64];
    let p = g.problem(&w, 2).with_previous(&prev);
    let (parts, _) = run("rcb", &p);
    let q = quality::measure(&p, &parts).unwrap();
    assert_eq!(q.imbalance, 1.0);
    assert_eq!(q.cut_edges, Some(16));
    assert_eq!(q.halo_cells, Some(32));
    assert_eq!(q.migration.unwrap().cells, 32);
    assert_eq!(q.empty_parts, 0);
}
