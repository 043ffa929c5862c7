//! A settled bed tiled: `k x k` copies of a checkpoint's particles side by side in the
//! horizontal plane, put into a checkpoint of the wider scene, so that the same bed (its
//! packing, coordination number and contact history) can be timed at 1e4, 1e5 and 1e6
//! particles without settling each size (`benches/dense_scaling.sh`, through
//! `examples/tile_bed.rs`; settling 1e6 particles takes hours on one core).
//!
//! The source is the settled bed (one insertion, ids 0..n), periodic along x and y
//! (experiments/scenes/bench-dense.toml). The template is a checkpoint of the wide scene (the
//! source's box `k` times as wide along x and y, the same height, materials, contact law and
//! periodic axes) taken after it inserted its `k^2 n` particles: its header, clocks, owner
//! map and insertion state are kept, its particles replaced by the copies. Copy `c = i k + j`
//! is shifted by `(i Lx, j Ly, 0)` and its ids by `c n`; a contact within the source stays
//! within the copy, one through a periodic face of the source joins the neighbouring copy's
//! particle (modulo `k`: the wide box is periodic too), each with its tangential and rolling
//! springs, negated where the pair's lower id (which orients them) changes end. So a periodic
//! source gives the same bed `k^2` times over, every particle in the forces it had, and it
//! moves on as `k^2` copies of the source would (test `restart::a_tiled_periodic_bed_moves_as_copies_of_itself`).
//! A source with side walls instead leaves seams: the beads that leaned on a wall face the
//! next copy's, their wall history ends and the bed slumps there. The order keys are dropped
//! (the restart's sort gives the keys of the wide box's Morton order).

use super::checkpoint::Checkpoint;

/// `k x k` copies of `source`'s particles in `template` (see the module doc); an error names
/// what does not fit (ids not 0..n, a template of another particle count, no domain box).
pub fn tile(source: &Checkpoint, mut template: Checkpoint, k: u64) -> Result<Checkpoint, String> {
    if k == 0 {
        return Err("k = 0: at least one copy".into());
    }
    let doc: serde_json::Value = serde_json::from_str(&source.header.scene_doc)
        .map_err(|e| format!("the source's scene document: {e}"))?;
    let corner = |key: &str| -> Result<[f64; 3], String> {
        let v = doc["domain"][key]
            .as_array()
            .ok_or_else(|| format!("the source's scene has no domain.{key}"))?;
        Ok([0, 1, 2].map(|a| v.get(a).and_then(|x| x.as_f64()).unwrap_or(0.0)))
    };
    let (lo, hi) = (corner("min")?, corner("max")?);
    let side = [hi[0] - lo[0], hi[1] - lo[1]];
    let periodic: Vec<&str> = doc["domain"]["periodic"]
        .as_array()
        .map(|a| a.iter().filter_map(|v| v.as_str()).collect())
        .unwrap_or_default();
    let wraps = [periodic.contains(&"x"), periodic.contains(&"y")];
    let src = &source.body.domain.particles;
    let n = src.len() as u64;
    if src.iter().enumerate().any(|(i, p)| p.id != i as u64) {
        return Err(format!(
            "the source's ids are not 0..{n} (a bed with removals or several insertions)"
        ));
    }
    let want = (k * k * n) as usize;
    let have = template.body.domain.particles.len();
    if have != want {
        return Err(format!(
            "the template holds {have} particles; {k} x {k} copies of {n} are {want}"
        ));
    }
    // The copy a partner lies in along one axis: the same, or the next one either side when
    // the contact runs through the source's periodic face (the partner over half a box away).
    let step = |axis: usize, from: f64, to: f64| -> i64 {
        let d = to - from;
        match wraps[axis] {
            true if d > 0.5 * side[axis] => -1,
            true if d < -0.5 * side[axis] => 1,
            _ => 0,
        }
    };
    let kk = k as i64;
    let mut out = Vec::with_capacity(want);
    for i in 0..k {
        for j in 0..k {
            let c = i * k + j;
            let shift = [i as f64 * side[0], j as f64 * side[1]];
            let moved = |x: &[f64; 3]| [x[0] + shift[0], x[1] + shift[1], x[2]];
            for p in src {
                let mut q = p.clone();
                q.id = c * n + p.id;
                q.key = crate::dem::NO_KEY;
                q.pos = moved(&p.pos);
                q.ref_pos = moved(&p.ref_pos);
                for contact in &mut q.contacts {
                    let b = src
                        .get(contact.0 as usize)
                        .ok_or_else(|| format!("particle {}: no partner {}", p.id, contact.0))?;
                    let ib = (i as i64 + step(0, p.pos[0], b.pos[0])).rem_euclid(kk) as u64;
                    let jb = (j as i64 + step(1, p.pos[1], b.pos[1])).rem_euclid(kk) as u64;
                    let partner = (ib * k + jb) * n + b.id;
                    if (p.id < b.id) != (q.id < partner) {
                        contact.1 = contact.1.map(|x| -x);
                        contact.2 = contact.2.map(|x| -x);
                    }
                    contact.0 = partner;
                }
                // A history row runs by partner id (`Contacts::export_history`).
                q.contacts.sort_by_key(|h| h.0);
                out.push(q);
            }
        }
    }
    template.body.domain.particles = out;
    template.body.keys = Vec::new();
    Ok(template)
}
