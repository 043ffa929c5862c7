//! Bad `[balance]` input: every error names the key and what is allowed, before any work.

use dembal::config::scene::parse_scene;

use crate::scenes::{Material, SceneToml};

/// One particle in a small box: every error here comes from a `--set` of `[balance]`.
fn tiny() -> String {
    SceneToml::new("tiny", 1e-5, 1e-3)
        .domain([0.0; 3], [0.02; 3])
        .material("m", Material::new(1000.0, 1.0e6, 0.5, 0.4))
        .particle([0.01; 3], [0.0; 3], 0.001, "m")
        .toml()
}

fn err(sets: &[&str]) -> dembal::config::ConfigError {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    match parse_scene("tiny.toml", &tiny(), &sets) {
        Ok(_) => panic!("{sets:?} was accepted"),
        Err(e) => e,
    }
}

#[test]
fn unknown_scheme_names_key_and_allowed_values() {
    let e = err(&["balance.scheme=\"sometimes\""]);
    assert_eq!(e.key, "balance.scheme");
    let s = e.to_string();
    assert!(
        s.contains("unknown scheme \"sometimes\"; allowed: none, once, frequent, dynamic"),
        "{s}"
    );
    assert!(s.contains("tiny.toml"), "{s}");
}

#[test]
fn unknown_partitioner_lists_the_registry() {
    let e = err(&["balance.partitioner=\"zoltan\""]);
    assert_eq!(e.key, "balance.partitioner");
    assert!(
        e.message.contains("zoltan")
            && e.message.contains("sfc-morton")
            && e.message.contains("rcb"),
        "{e}"
    );
}

#[test]
fn zero_ranks_is_refused() {
    let e = err(&["balance.ranks=0"]);
    assert_eq!(e.key, "balance.ranks");
    assert!(e.message.contains("at least 1"), "{e}");
}

#[test]
fn frequent_and_dynamic_need_every_once_needs_at() {
    for s in ["frequent", "dynamic"] {
        let e = err(&[&format!("balance.scheme=\"{s}\"")]);
        assert_eq!(e.key, "balance.every", "{e}");
    }
    let e = err(&["balance.scheme=\"once\""]);
    assert_eq!(e.key, "balance.at", "{e}");
}

#[test]
fn other_bad_values() {
    let e = err(&["balance.weight=\"cubic\""]);
    assert_eq!(e.key, "balance.weight");
    assert!(e.message.contains("allowed: linear, quadratic"), "{e}");
    let e = err(&["balance.cell_size=0.001"]);
    assert_eq!(e.key, "balance.cell_size");
    assert!(e.message.contains("cutoff"), "{e}");
    let e = err(&["balance.every=-1", "balance.scheme=\"frequent\""]);
    assert_eq!(e.key, "balance.every");
    let e = err(&["balance.ranks=100000"]);
    assert_eq!(e.key, "balance.ranks");
    let e = err(&["balance.colour=1"]);
    assert_eq!(e.key, "balance.colour");
}

#[test]
fn defaults_and_good_values_resolve() {
    let sc = parse_scene("tiny.toml", &tiny(), &[]).expect("defaults");
    assert_eq!(sc.balance.ranks, 1);
    assert_eq!(sc.balance.scheme, dembal::balance::Scheme::None);
    let sets: Vec<String> = [
        "balance.ranks=8",
        "balance.scheme=dynamic",
        "balance.every=0.01",
        "balance.weight=quadratic",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let sc = parse_scene("tiny.toml", &tiny(), &sets).expect("bare strings via --set");
    assert_eq!(sc.balance.ranks, 8);
    assert_eq!(
        sc.balance.scheme,
        dembal::balance::Scheme::Dynamic {
            every: 0.01,
            threshold: 0.8
        }
    );
}
