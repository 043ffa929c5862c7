//! Tiles a settled periodic bed: `k x k` copies of a checkpoint's particles side by side,
//! written into a checkpoint of the wider scene (`dembal::sim::tile`, whose doc says what is
//! kept and how the copies join; benches/dense_scaling.sh).
//!
//! ```text
//! cargo run --release --example tile_bed -- SOURCE.ckpt TEMPLATE.ckpt K OUT.ckpt
//! ```
//!
//! TEMPLATE: a checkpoint of the wide scene taken after it inserted its `K^2` times as many
//! particles as SOURCE holds.

use dembal::sim::{checkpoint, tile};
use std::path::PathBuf;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() != 4 {
        eprintln!("usage: tile_bed SOURCE.ckpt TEMPLATE.ckpt K OUT.ckpt");
        std::process::exit(2);
    }
    let fail = |m: String| -> ! {
        eprintln!("tile_bed: {m}");
        std::process::exit(1)
    };
    let read =
        |f: &str| checkpoint::read(&PathBuf::from(f)).unwrap_or_else(|e| fail(e.to_string()));
    let (source, template) = (read(&args[0]), read(&args[1]));
    let k: u64 = args[2]
        .parse()
        .ok()
        .filter(|&k| k >= 1)
        .unwrap_or_else(|| fail(format!("K = '{}': a whole number of at least 1", args[2])));
    let n = source.body.domain.particles.len();
    let tiled = tile::tile(&source, template, k)
        .unwrap_or_else(|e| fail(format!("{} into {}: {e}", args[0], args[1])));
    let bytes =
        checkpoint::write(&PathBuf::from(&args[3]), &tiled).unwrap_or_else(|e| fail(e.to_string()));
    eprintln!(
        "tile_bed: {k} x {k} copies of {n} particles -> {} ({bytes} bytes)",
        args[3]
    );
}
