//! Every typed error, produced by the matching bad input, for every partitioner.

use super::{names, Grid};
use partitioners::grid::{grid_graph, Stencil};
use partitioners::quality;
use partitioners::{by_name, Graph, PartitionError as E, Problem};

fn err(name: &str, p: &Problem, out_len: usize) -> E {
    let mut out = vec![0u32; out_len];
    by_name(name)
        .unwrap()
        .partition(p, &mut out)
        .expect_err("bad input must fail")
}

#[test]
fn input_errors_for_every_partitioner() {
    let g = Grid::new([3, 3, 3]);
    let n = g.cells();
    let w = vec![1.0; n];
    for name in names() {
        assert_eq!(err(name, &g.problem(&w, 0), n), E::ZeroParts, "{name}");
        assert_eq!(
            err(name, &g.problem(&w[..5], 2), n),
            E::LenMismatch {
                what: "weights",
                expected: n,
                actual: 5
            }
        );
        assert_eq!(
            err(name, &g.problem(&w, 2), n + 1),
            E::LenMismatch {
                what: "out",
                expected: n,
                actual: n + 1
            }
        );
        let prev = vec![0u32; 3];
        assert_eq!(
            err(name, &g.problem(&w, 2).with_previous(&prev), n),
            E::LenMismatch {
                what: "previous",
                expected: n,
                actual: 3
            }
        );
        for bad in [-1.0, f64::INFINITY] {
            let mut wb = w.clone();
            wb[4] = bad;
            assert_eq!(
                err(name, &g.problem(&wb, 2), n),
                E::InvalidWeight {
                    index: 4,
                    value: bad
                }
            );
        }
        let huge = vec![f64::MAX; n];
        assert_eq!(
            err(name, &g.problem(&huge, 2), n),
            E::WeightSumOverflow { max: f64::MAX }
        );
        let mut wb = w.clone();
        wb[6] = f64::NAN;
        assert!(matches!(
            err(name, &g.problem(&wb, 2), n),
            E::InvalidWeight { index: 6, value } if value.is_nan()
        ));
        let mut cb = g.centres.clone();
        cb[2][1] = f64::NEG_INFINITY;
        let p = Problem::new(&cb, &w, 2).with_graph(g.graph.as_graph());
        assert!(matches!(
            err(name, &p, n),
            E::InvalidCentre { index: 2, .. }
        ));
        assert_eq!(
            err(name, &g.problem(&w, n + 1), n),
            E::TooManyParts {
                parts: n + 1,
                cells: n
            }
        );
        let empty = Problem::new(&[], &[], 1);
        assert_eq!(err(name, &empty, 0), E::TooManyParts { parts: 1, cells: 0 });
    }
}

#[test]
fn unknown_name_lists_valid_names() {
    let e = by_name("x").err().unwrap();
    assert_eq!(e, E::UnknownPartitioner { name: "x".into() });
    assert_eq!(
        e.to_string(),
        "unknown partitioner \"x\"; valid: sfc-morton, sfc-hilbert, rcb, metis-kway, metis-recursive"
    );
    for name in partitioners::NAMES {
        match by_name(name) {
            Ok(p) => assert_eq!(p.name(), *name),
            Err(e) => assert_eq!(
                e,
                E::FeatureDisabled {
                    name: name.to_string(),
                    feature: "metis"
                }
            ),
        }
    }
}

#[cfg(not(feature = "metis"))]
#[test]
fn metis_names_without_the_feature() {
    let e = by_name("metis-kway").err().unwrap();
    assert!(e.to_string().contains("without the `metis` feature"), "{e}");
}

#[cfg(feature = "metis")]
#[test]
fn metis_graph_errors() {
    let g = Grid::new([3, 3, 1]);
    let n = g.cells();
    let w = vec![1.0; n];
    for name in ["metis-kway", "metis-recursive"] {
        let p = Problem::new(&g.centres, &w, 2);
        assert_eq!(err(name, &p, n), E::GraphRequired { algorithm: name });
        let bad_graph = |xadj: &[usize], adjncy: &[usize]| {
            let p = Problem::new(&g.centres, &w, 2).with_graph(Graph { xadj, adjncy });
            match err(name, &p, n) {
                E::BadGraph { reason } => reason,
                e => panic!("{name}: expected BadGraph, got {e:?}"),
            }
        };
        let x = &g.graph.xadj;
        let a = &g.graph.adjncy;
        assert!(bad_graph(&x[..n], a).contains("xadj has length"));
        let mut x2 = x.clone();
        x2[0] = 1;
        assert!(bad_graph(&x2, a).contains("xadj[0]"));
        let mut x2 = x.clone();
        x2[3] = x2[4] + 1;
        assert!(bad_graph(&x2, a).contains("decreases"));
        assert!(bad_graph(x, &a[..a.len() - 1]).contains("adjncy has length"));
        let mut a2 = a.clone();
        a2[0] = n;
        assert!(bad_graph(x, &a2).contains("not a cell index"));
        // Cell 0's first neighbour (1) replaced by itself: a self-loop.
        let mut a2 = a.clone();
        a2[0] = 0;
        assert!(bad_graph(x, &a2).contains("self-loop"));
        // Cell 0's neighbours (1, 3) replaced by (1, 1): a duplicate.
        let mut a2 = a.clone();
        a2[1] = 1;
        assert!(bad_graph(x, &a2).contains("twice"));
        // Cell 0: neighbour 3 replaced by 4 (degrees then disagree).
        let mut a2 = a.clone();
        a2[1] = 4;
        assert!(bad_graph(x, &a2).contains("not symmetric"));
        // Directed 3-cycle 0 -> 1 -> 2 -> 0: every degree is 1, still not symmetric.
        let c3 = [[0.0; 3], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]];
        let p = Problem::new(&c3, &w[..3], 2).with_graph(Graph {
            xadj: &[0, 1, 2, 3],
            adjncy: &[1, 2, 0],
        });
        assert!(
            matches!(err(name, &p, 3), E::BadGraph { reason } if reason.contains("not symmetric"))
        );
    }
}

#[test]
fn geometric_partitioners_ignore_the_graph() {
    let g = Grid::new([3, 3, 3]);
    let w = vec![1.0; g.cells()];
    let p = Problem::new(&g.centres, &w, 2).with_graph(Graph {
        xadj: &[0],
        adjncy: &[],
    });
    for name in ["sfc-morton", "sfc-hilbert", "rcb"] {
        let mut out = vec![0; g.cells()];
        by_name(name).unwrap().partition(&p, &mut out).unwrap();
    }
}

#[test]
fn quality_errors() {
    let g = grid_graph([2, 2, 1], Stencil::Face6).unwrap();
    let gr = g.as_graph();
    assert_eq!(
        quality::imbalance(&[0, 1, 2], &[1.0; 3], 2),
        Err(E::PartOutOfRange {
            what: "parts",
            index: 2,
            value: 2,
            parts: 2
        })
    );
    assert_eq!(quality::imbalance(&[0], &[1.0], 0), Err(E::ZeroParts));
    assert!(matches!(
        quality::cut_edges(&gr, &[0, 1, 0]),
        Err(E::BadGraph { .. })
    ));
    assert!(matches!(
        quality::migration(&[0, 1], &[0], &[1.0, 1.0]),
        Err(E::LenMismatch {
            what: "current",
            ..
        })
    ));
    let mut cur = vec![0, 5];
    assert!(matches!(
        quality::renumber_to_match(&[0, 1], &mut cur, 2, &[1.0, 1.0]),
        Err(E::PartOutOfRange { value: 5, .. })
    ));
    let mut cur = vec![0, 1];
    assert!(matches!(
        quality::renumber_to_match(&[0, 1], &mut cur, 2, &[1.0, -1.0]),
        Err(E::InvalidWeight { index: 1, .. })
    ));
    assert_eq!(
        partitioners::grid::grid_centres([usize::MAX, 2, 1], [0.0; 3], [1.0; 3]),
        Err(E::GridTooLarge {
            dims: [usize::MAX, 2, 1]
        })
    );
    assert_eq!(
        grid_graph([usize::MAX, 2, 1], Stencil::Face6),
        Err(E::GridTooLarge {
            dims: [usize::MAX, 2, 1]
        })
    );
}

/// Finite but extreme input: huge coordinates (extent overflows to infinity), weights spanning
/// the whole f64 range. Valid, so every partitioner must answer without panicking.
#[test]
fn extreme_finite_values_do_not_panic() {
    let centres = [
        [-1e308, 0.0, 0.0],
        [1e308, 0.0, 0.0],
        [0.0, 1e-300, 0.0],
        [0.0, 0.0, 5.0],
    ];
    let w = [f64::MAX / 8.0, 1e-300, 0.0, 1.0];
    let xadj = [0, 1, 3, 5, 6];
    let adjncy = [1, 0, 2, 1, 3, 2];
    for name in names() {
        for k in 1..=4 {
            let p = Problem::new(&centres, &w, k).with_graph(Graph {
                xadj: &xadj,
                adjncy: &adjncy,
            });
            let mut out = vec![0; 4];
            by_name(name).unwrap().partition(&p, &mut out).unwrap();
            let sizes = quality::part_sizes(&out, k).unwrap();
            assert!(sizes.iter().all(|&s| s > 0), "{name} k={k}: {out:?}");
        }
    }
}
