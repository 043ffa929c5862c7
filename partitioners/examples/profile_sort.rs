use std::time::Instant;
fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}
fn radix(pairs: &mut Vec<(u64, u32)>, scratch: &mut Vec<(u64, u32)>, bits: u32) {
    let n = pairs.len();
    let nd = (63 + bits - 1) / bits;
    let nb = 1usize << bits;
    let mask = (nb - 1) as u64;
    let mut hist = vec![0usize; nb * nd as usize];
    for &(k, _) in pairs.iter() {
        for d in 0..nd as usize {
            hist[d * nb + ((k >> (bits as usize * d)) & mask) as usize] += 1;
        }
    }
    scratch.clear();
    scratch.resize(n, (0, 0));
    let mut ins = false;
    for d in 0..nd as usize {
        let h = &hist[d * nb..(d + 1) * nb];
        if h.iter().any(|&c| c == n) { continue; }
        let mut off = vec![0usize; nb];
        let mut s = 0;
        for (o, &c) in off.iter_mut().zip(h) { *o = s; s += c; }
        let (src, dst) = if ins { (&*scratch, &mut *pairs) } else { (&*pairs, &mut *scratch) };
        for &p in src.iter() {
            let b = ((p.0 >> (bits as usize * d)) & mask) as usize;
            dst[off[b]] = p; off[b] += 1;
        }
        ins = !ins;
    }
    if ins { std::mem::swap(pairs, scratch); }
}
fn msd(keys: &[u64], b: u32) -> Vec<u128> {
    let n = keys.len();
    let min = *keys.iter().min().unwrap();
    let max = *keys.iter().max().unwrap();
    let range = max - min;
    let width = 64 - range.leading_zeros();
    let shift = width.saturating_sub(b);
    let nb = 1usize << b;
    let mut hist = vec![0usize; nb + 1];
    for &k in keys { hist[(((k - min) >> shift) as usize) + 1] += 1; }
    for i in 0..nb { hist[i + 1] += hist[i]; }
    let starts = hist.clone();
    let mut out = vec![0u128; n];
    for (i, &k) in keys.iter().enumerate() {
        let bk = ((k - min) >> shift) as usize;
        out[hist[bk]] = ((k as u128) << 32) | i as u128;
        hist[bk] += 1;
    }
    for w in starts.windows(2) { out[w[0]..w[1]].sort_unstable(); }
    out
}
fn main() {
    let mut st = 1;
    let keys: Vec<u64> = (0..1_000_000).map(|_| splitmix64(&mut st) >> 1).collect();
    for _ in 0..3 {
        let mut a: Vec<u128> = keys.iter().enumerate().map(|(i, &k)| ((k as u128) << 32) | i as u128).collect();
        let t = Instant::now(); a.sort_unstable(); let t1 = t.elapsed();
        let mut b: Vec<(u64, u32)> = keys.iter().enumerate().map(|(i, &k)| (k, i as u32)).collect();
        let t = Instant::now(); b.sort_unstable(); let t2 = t.elapsed();
        let mut s = Vec::new();
        let mut c: Vec<(u64, u32)> = keys.iter().enumerate().map(|(i, &k)| (k, i as u32)).collect();
        let t = Instant::now(); radix(&mut c, &mut s, 8); let t3 = t.elapsed();
        let mut c: Vec<(u64, u32)> = keys.iter().enumerate().map(|(i, &k)| (k, i as u32)).collect();
        let t = Instant::now(); radix(&mut c, &mut s, 11); let t4 = t.elapsed();
        let mut c: Vec<(u64, u32)> = keys.iter().enumerate().map(|(i, &k)| (k, i as u32)).collect();
        let t = Instant::now(); radix(&mut c, &mut s, 16); let t5 = t.elapsed();
        let t = Instant::now(); let m12 = msd(&keys, 12); let t6 = t.elapsed();
        let t = Instant::now(); let m16 = msd(&keys, 16); let t7 = t.elapsed();
        let t = Instant::now(); let m18 = msd(&keys, 18); let t8 = t.elapsed();
        assert_eq!(m12, a); assert_eq!(m16, a);assert_eq!(m18, a);
        println!("msd12 {:?} msd16 {:?} msd18 {:?}", t6, t7, t8);
        println!("u128 {:?} tuple {:?} radix8 {:?} radix11 {:?} radix16 {:?}", t1, t2, t3, t4, t5);
    }
}
