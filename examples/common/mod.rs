//! What the examples share: the scene named on their command line, with its overrides.

use dembal::config::{load_scene, Scene};
use std::path::Path;

/// The scene of `PROGRAM SCENE [KEY=VALUE ...]` (the overrides applied like `--set`); without
/// a scene, prints the usage and exits with code 2.
pub fn scene_from_args(program: &str) -> Scene {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some((path, sets)) = args.split_first() else {
        eprintln!("usage: {program} SCENE [KEY=VALUE ...]");
        std::process::exit(2);
    };
    load_scene(Path::new(path), sets).unwrap_or_else(|e| panic!("{e}"))
}
