use partitioners::grid::*;
use partitioners::sfc::*;
use partitioners::*;
use std::time::Instant;
fn main() {
    let dims = [100; 3];
    let c = grid_centres(dims, [0.0; 3], [1.0; 3]);
    let g = grid_graph(dims, Stencil::Face6).unwrap();
    let w = vec![1.0; c.len()];
    let out = vec![0u32; c.len()];
    for _ in 0..3 {
        let p = Problem::new(&c, &w, 64).with_graph(g.as_graph());
        let t = Instant::now();
        p.validate(&out).unwrap();
        let t1 = t.elapsed();
        let o = curve_order(&c, Curve::Morton);
        let t2 = t.elapsed();
        let o2 = curve_order(&c, Curve::Hilbert);
        let t3 = t.elapsed();
        let ow: Vec<f64> = o.iter().map(|&i| w[i as usize]).collect();
        let b = chunk_bounds(&ow, 64);
        let t4 = t.elapsed();
        let mut keys: Vec<u64> = c.iter().map(|x| hilbert_key([x[0] as u32, x[1] as u32, x[2] as u32], 21)).collect();
        let t5 = t.elapsed();
        keys.sort_unstable();
        let t6 = t.elapsed();
        println!("validate {:?} morton {:?} hilbert {:?} chunk {:?} hkeys {:?} sort {:?} {} {}", t1, t2 - t1, t3 - t2, t4 - t3, t5-t4, t6-t5, b.len(), o2.len());
    }
}
