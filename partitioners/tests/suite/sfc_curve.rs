//! The curves themselves: Hilbert is a Hilbert curve, Morton is Z-order, cuts are sane.

use partitioners::grid::grid_centres;
use partitioners::sfc::{chunk_bounds, curve_order, hilbert_key, morton_key, Curve};

fn manhattan(a: [u32; 3], b: [u32; 3]) -> u32 {
    (0..3).map(|i| a[i].abs_diff(b[i])).sum()
}

/// On a full 2^b grid the Hilbert keys are a permutation of 0..8^b, consecutive keys are face
/// neighbours, and the curve starts at the origin.
#[test]
fn hilbert_keys_walk_face_neighbours() {
    for bits in 1..=5u32 {
        let side = 1u32 << bits;
        let n = (side * side * side) as usize;
        let mut by_key = vec![None; n];
        for x in 0..side {
            for y in 0..side {
                for z in 0..side {
                    let h = hilbert_key([x, y, z], bits) as usize;
                    assert!(h < n, "bits {bits}: key {h} out of range");
                    assert!(by_key[h].is_none(), "bits {bits}: key {h} twice");
                    by_key[h] = Some([x, y, z]);
                }
            }
        }
        assert_eq!(by_key[0], Some([0, 0, 0]));
        for w in by_key.windows(2) {
            let (a, b) = (w[0].unwrap(), w[1].unwrap());
            assert_eq!(manhattan(a, b), 1, "bits {bits}: {a:?} -> {b:?}");
        }
    }
}

/// The same through the full pipeline (quantisation to 21 bits, vectorised transform, sort) on
/// a 16^3 grid of cells with arbitrary origin and spacing.
#[test]
fn hilbert_order_of_a_grid_walks_face_neighbours() {
    let dims = [16, 16, 16];
    let centres = grid_centres(dims, [-3.2, 7.0, 0.1], [0.3, 0.3, 0.3]).unwrap();
    let order = curve_order(&centres, Curve::Hilbert);
    let ijk = |c: u32| [c % 16, (c / 16) % 16, c / 256];
    for w in order.windows(2) {
        assert_eq!(manhattan(ijk(w[0]), ijk(w[1])), 1);
    }
    let mut sorted = order.clone();
    sorted.sort_unstable();
    assert_eq!(sorted, (0..4096).collect::<Vec<_>>());
}

#[test]
fn morton_is_bit_interleaving() {
    assert_eq!(morton_key([0, 0, 1]), 1);
    assert_eq!(morton_key([0, 1, 0]), 2);
    assert_eq!(morton_key([1, 0, 0]), 4);
    assert_eq!(morton_key([3, 0, 0]), 0b100_100);
    let top = (1 << 21) - 1;
    assert_eq!(morton_key([top, top, top]), (1u64 << 63) - 1);
    // A 4^3 grid in Morton order: the first octant (2^3 cells) comes first.
    let centres = grid_centres([4, 4, 4], [0.0; 3], [1.0; 3]).unwrap();
    let order = curve_order(&centres, Curve::Morton);
    let first: Vec<u32> = order[..8].to_vec();
    let mut f = first.clone();
    f.sort_unstable();
    assert_eq!(f, vec![0, 1, 4, 5, 16, 17, 20, 21]);
    assert_eq!(order[0], 0);
}

#[test]
fn identical_centres_order_by_index() {
    let centres = vec![[1.0, 2.0, 3.0]; 5];
    for curve in [Curve::Morton, Curve::Hilbert] {
        assert_eq!(curve_order(&centres, curve), vec![0, 1, 2, 3, 4]);
    }
}

#[test]
fn chunk_bounds_uniform_and_heavy() {
    assert_eq!(chunk_bounds(&[1.0; 10], 2), vec![0, 5, 10]);
    assert_eq!(chunk_bounds(&[1.0; 10], 3), vec![0, 3, 6, 10]);
    // A heavy head: the others must still get one cell each.
    assert_eq!(
        chunk_bounds(&[100.0, 1.0, 1.0, 1.0], 4),
        vec![0, 1, 2, 3, 4]
    );
    // A heavy tail.
    assert_eq!(chunk_bounds(&[1.0, 1.0, 1.0, 100.0], 2), vec![0, 3, 4]);
    // 100 light cells then a heavy one then 899 light ones, 4 parts: the heavy cell is alone
    // (nearest-boundary rounding would have put it with the 100 before it).
    let mut w = vec![1.0; 1000];
    w[100] = 500.0;
    let b = chunk_bounds(&w, 4);
    assert_eq!(&b[..3], &[0, 100, 101]);
    // Zero weights: counts.
    assert_eq!(chunk_bounds(&[0.0; 9], 3), vec![0, 3, 6, 9]);
}

/// The sort packs a truncated key with the cell index into a `u64`; cells whose truncated keys
/// collide must still come out in full-key order. 2^17 + 1 cells leave 46 key bits, so a
/// cluster of cells a few 2^-21 apart collides; compare with a plain sort on the full key.
#[test]
fn packed_sort_matches_full_key_order() {
    let mut state = 12345u64;
    let mut next = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let n = (1 << 17) + 1;
    let mut centres: Vec<[f64; 3]> = (0..n - 200).map(|_| [next(), next(), next()]).collect();
    centres.push([0.0; 3]);
    centres.push([1.0; 3]); // pins the bounding cube to [0, 1]^3
    for i in 0..198 {
        let d = 2f64.powi(-21) * 1.5;
        centres.push([
            0.5 + d * (i % 7) as f64,
            0.25 + d * (i % 5) as f64,
            0.75 + d * (i % 3) as f64,
        ]);
    }
    let scale = (1u64 << 21) as f64;
    let q = |c: &[f64; 3]| c.map(|x| ((x * scale) as u32).min((1 << 21) - 1));
    for curve in [Curve::Morton, Curve::Hilbert] {
        let key = |c: &[f64; 3]| match curve {
            Curve::Morton => morton_key(q(c)),
            Curve::Hilbert => hilbert_key(q(c), 21),
        };
        let mut reference: Vec<u32> = (0..n as u32).collect();
        reference.sort_by_key(|&i| (key(&centres[i as usize]), i));
        assert_eq!(curve_order(&centres, curve), reference, "{curve:?}");
    }
}
