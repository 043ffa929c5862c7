//! Property tests: every partitioner, random grids, random weights, random part counts.

use super::{names, run, sizes, Grid};
use partitioners::{by_name, Problem};
use proptest::prelude::*;

fn weights_strategy(n: usize) -> impl Strategy<Value = Vec<f64>> {
    // A mix of zeros, light and heavy cells.
    proptest::collection::vec(
        prop_oneof![Just(0.0), 0.0..1.0f64, 1.0..1000.0f64, Just(1.0)],
        n,
    )
}

fn grid_case() -> impl Strategy<Value = ([usize; 3], Vec<f64>, usize)> {
    (1usize..9, 1usize..9, 1usize..9).prop_flat_map(|(a, b, c)| {
        let n = a * b * c;
        (Just([a, b, c]), weights_strategy(n), 1..=n)
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Ids in range, no empty part, same input same output; on grids, for all partitioners.
    #[test]
    fn grid_partitions_are_valid_and_deterministic((dims, w, k) in grid_case()) {
        let g = Grid::new(dims);
        let p = g.problem(&w, k);
        for name in names() {
            let (a, _) = run(name, &p);
            prop_assert!(a.iter().all(|&x| (x as usize) < k), "{name}: id out of range");
            prop_assert!(sizes(&a, k).iter().all(|&s| s > 0), "{name}: empty part, k={k}, dims={dims:?}");
            let (b, _) = run(name, &p);
            prop_assert_eq!(&a, &b, "{} not deterministic", name);
        }
    }

    /// The same with the previous assignment given: still valid, and relabelled.
    #[test]
    fn partitions_with_previous_are_valid((dims, w, k) in grid_case(), shift in 0u32..5) {
        let g = Grid::new(dims);
        let n = g.cells();
        let prev: Vec<u32> = (0..n as u32).map(|c| (c + shift) % (k as u32 + 1)).collect();
        let p = g.problem(&w, k).with_previous(&prev);
        for name in names() {
            let (a, info) = run(name, &p);
            prop_assert!(a.iter().all(|&x| (x as usize) < k));
            prop_assert!(sizes(&a, k).iter().all(|&s| s > 0), "{name}: empty part");
            prop_assert_eq!(info.renumbered, k > 1);
        }
    }

    /// Scattered (non-grid) centres, with duplicates, for the geometric partitioners.
    #[test]
    fn scattered_centres(
        centres in proptest::collection::vec(
            prop_oneof![
                Just([0.0, 0.0, 0.0]),
                (-1e3..1e3f64, -1e3..1e3f64, -1e3..1e3f64).prop_map(|(x, y, z)| [x, y, z]),
            ],
            1..200,
        ),
        seed in 0u64..1000,
        kf in 0.0..1.0f64,
    ) {
        let n = centres.len();
        let w: Vec<f64> = (0..n).map(|i| ((i as u64 * 7919 + seed) % 13) as f64).collect();
        let k = 1 + ((n - 1) as f64 * kf) as usize;
        let p = Problem::new(&centres, &w, k);
        for name in ["sfc-morton", "sfc-hilbert", "rcb"] {
            let mut a = vec![0; n];
            by_name(name).unwrap().partition(&p, &mut a).unwrap();
            prop_assert!(a.iter().all(|&x| (x as usize) < k));
            prop_assert!(sizes(&a, k).iter().all(|&s| s > 0), "{name}: empty part");
            let mut b = vec![0; n];
            by_name(name).unwrap().partition(&p, &mut b).unwrap();
            prop_assert_eq!(a, b);
        }
    }
}
