//! Bad scene files: one test per class of error, each asserting that the message names the
//! file and the offending key (and, where there is a list, what is allowed).

use dembal::config::scene::parse_scene;

use crate::scenes::{Material, SceneToml};

/// A valid scene: two glass spheres in a small box.
fn base() -> String {
    SceneToml::new("bad", 1e-6, 1e-3)
        .domain([-0.01, -0.01, 0.0], [0.01, 0.01, 0.02])
        .material("glass", Material::new(2500.0, 1e8, 0.9, 0.3))
        .particle([0.0, 0.0, 0.005], [0.0; 3], 0.001, "glass")
        .particle([0.0, 0.0, 0.010], [0.0; 3], 0.001, "glass")
        .toml()
}

/// The base scene with its text `from` replaced by `to`: the bad part, visible in the test.
fn edited(from: &str, to: &str) -> String {
    let text = base();
    assert!(
        text.contains(from),
        "{from:?} is not in the base scene:\n{text}"
    );
    text.replace(from, to)
}

fn error_of(text: &str, sets: &[&str]) -> String {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    match parse_scene("scene.toml", text, &sets) {
        Ok(_) => panic!("expected an error"),
        Err(e) => e.to_string(),
    }
}

fn assert_names(msg: &str, parts: &[&str]) {
    assert!(
        msg.starts_with("scene.toml"),
        "message should name the file: {msg}"
    );
    for p in parts {
        assert!(msg.contains(p), "message should contain {p:?}: {msg}");
    }
}

#[test]
fn the_base_scene_is_valid() {
    parse_scene("scene.toml", &base(), &[]).expect("base scene parses");
}

/// One test per bad scene: the text (the base scene, or the base scene with its bad part
/// edited in) with the `--set` overrides is refused with a message that names the file and
/// contains every one of the listed parts.
macro_rules! refused {
    ($($test:ident: $text:expr, $sets:expr => $parts:expr;)*) => {$(
        #[test]
        fn $test() {
            assert_names(&error_of(&$text, &$sets), &$parts);
        }
    )*};
}

refused! {
    unknown_key_is_named_with_the_allowed_keys:
        edited("friction = 0.3", "friction = 0.3\nfrction = 0.2"), []
        => ["materials.glass.frction", "expected one of", "friction"];
    unknown_top_level_key_via_set: base(), ["end_tme=0.01"] => ["end_tme"];
    wrong_type_names_the_key:
        edited("density = 2500.0", "density = \"heavy\""), []
        => ["materials.glass.density", "invalid type"];
    negative_radius_is_refused:
        base(), ["particles.1.radius=-0.001"] => ["particles[1].radius", "> 0"];
    restitution_above_one_is_refused:
        base(), ["materials.glass.restitution=1.2"]
        => ["materials.glass.restitution", "[0, 1]"];
    overlapping_explicit_particles_are_refused:
        base(), ["particles.1.position=[0.0, 0.0, 0.0065]"]
        => ["particles[1]", "overlaps particles[0]"];
    unknown_material_lists_the_defined_ones:
        base(), ["particles.0.material=\"steel\""]
        => ["particles[0].material", "unknown material \"steel\"", "glass"];
    unknown_rolling_model_lists_the_allowed_ones:
        base(), ["contact.rolling=\"sticky\""]
        => ["contact.rolling", "none, constant, viscous, epsd"];
    unknown_wall_type_is_named:
        base() + "\n[[walls]]\ntype = \"sphere\"\nmaterial = \"glass\"\n", []
        => ["walls", "sphere"];
    set_through_a_non_table_is_refused: base(), ["dt.x=1"] => ["dt.x", "not a table"];
}

#[test]
fn time_step_over_the_limit_is_refused_with_the_numbers() {
    let msg = error_of(&base(), &["dt=1e-4"]);
    assert_names(
        &msg,
        &[
            "`dt`",
            "Rayleigh time",
            "steps per contact",
            "allow_unsafe_dt",
        ],
    );
    // The explicit override lets it through.
    parse_scene(
        "scene.toml",
        &base(),
        &["dt=1e-4".into(), "allow_unsafe_dt=true".into()],
    )
    .expect("override allows it");
}

#[test]
fn time_step_as_a_fraction_of_the_rayleigh_time() {
    let plain = parse_scene("scene.toml", &base(), &[]).expect("base");
    let t_r = plain.limits.rayleigh_s;
    // dt_rayleigh sets the step and wins over dt.
    let sc = parse_scene("scene.toml", &base(), &["dt_rayleigh=0.1".to_string()]).expect("0.1");
    assert!(
        (sc.phys.dt - 0.1 * t_r).abs() < 1e-15 * t_r.max(1.0),
        "{} vs {}",
        sc.phys.dt,
        t_r
    );
    // Over the limit: refused, naming the key that set it.
    let msg = error_of(&base(), &["dt_rayleigh=0.8"]);
    assert_names(&msg, &["dt_rayleigh", "Rayleigh"]);
    assert_names(&error_of(&base(), &["dt_rayleigh=-0.1"]), &["dt_rayleigh"]);
    // Neither key: what to give.
    let msg = error_of(&edited("dt = 1e-6\n", ""), &[]);
    assert_names(&msg, &["dt", "dt_rayleigh"]);
}

#[test]
fn youngs_modulus_divisor_softens_every_material() {
    let plain = parse_scene("scene.toml", &base(), &[]).expect("base");
    let soft = parse_scene(
        "scene.toml",
        &base(),
        &["youngs_modulus_divisor=100".to_string()],
    )
    .expect("divisor");
    // The Rayleigh time goes as Y^(-1/2): 100x softer, 10x longer.
    let ratio = soft.limits.rayleigh_s / plain.limits.rayleigh_s;
    assert!((ratio - 10.0).abs() < 1e-9, "ratio {ratio}");
    assert_names(
        &error_of(&base(), &["youngs_modulus_divisor=0"]),
        &["youngs_modulus_divisor"],
    );
}
