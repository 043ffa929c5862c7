//! Bad scene files: one test per class of error, each asserting that the message names the
//! file and the offending key (and, where there is a list, what is allowed).

use dembal::config::scene::parse_scene;

const BASE: &str = r#"
name = "bad"
dt = 1e-6
end_time = 1e-3
[domain]
min = [-0.01, -0.01, 0.0]
max = [0.01, 0.01, 0.02]
[materials.glass]
density = 2500.0
youngs_modulus = 1e8
poisson = 0.3
restitution = 0.9
friction = 0.3
[[particles]]
position = [0.0, 0.0, 0.005]
radius = 0.001
material = "glass"
[[particles]]
position = [0.0, 0.0, 0.010]
radius = 0.001
material = "glass"
"#;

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
    parse_scene("scene.toml", BASE, &[]).expect("base scene parses");
}

#[test]
fn unknown_key_is_named_with_the_allowed_keys() {
    let msg = error_of(
        &BASE.replace("friction = 0.3", "friction = 0.3\nfrction = 0.2"),
        &[],
    );
    assert_names(
        &msg,
        &["materials.glass.frction", "expected one of", "friction"],
    );
}

#[test]
fn unknown_top_level_key_via_set() {
    let msg = error_of(BASE, &["end_tme=0.01"]);
    assert_names(&msg, &["end_tme"]);
}

#[test]
fn wrong_type_names_the_key() {
    let msg = error_of(
        &BASE.replace("density = 2500.0", "density = \"heavy\""),
        &[],
    );
    assert_names(&msg, &["materials.glass.density", "invalid type"]);
}

#[test]
fn negative_radius_is_refused() {
    let msg = error_of(BASE, &["particles.1.radius=-0.001"]);
    assert_names(&msg, &["particles[1].radius", "> 0"]);
}

#[test]
fn restitution_above_one_is_refused() {
    let msg = error_of(BASE, &["materials.glass.restitution=1.2"]);
    assert_names(&msg, &["materials.glass.restitution", "[0, 1]"]);
}

#[test]
fn overlapping_explicit_particles_are_refused() {
    let msg = error_of(BASE, &["particles.1.position=[0.0, 0.0, 0.0065]"]);
    assert_names(&msg, &["particles[1]", "overlaps particles[0]"]);
}

#[test]
fn time_step_over_the_limit_is_refused_with_the_numbers() {
    let msg = error_of(BASE, &["dt=1e-4"]);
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
        BASE,
        &["dt=1e-4".into(), "allow_unsafe_dt=true".into()],
    )
    .expect("override allows it");
}

#[test]
fn unknown_material_lists_the_defined_ones() {
    let msg = error_of(BASE, &["particles.0.material=\"steel\""]);
    assert_names(
        &msg,
        &[
            "particles[0].material",
            "unknown material \"steel\"",
            "glass",
        ],
    );
}

#[test]
fn unknown_rolling_model_lists_the_allowed_ones() {
    let msg = error_of(BASE, &["contact.rolling=\"sticky\""]);
    assert_names(&msg, &["contact.rolling", "none, constant, viscous, epsd"]);
}

#[test]
fn unknown_wall_type_is_named() {
    let text = format!("{BASE}\n[[walls]]\ntype = \"sphere\"\nmaterial = \"glass\"\n");
    let msg = error_of(&text, &[]);
    assert_names(&msg, &["walls", "sphere"]);
}

#[test]
fn set_through_a_non_table_is_refused() {
    let msg = error_of(BASE, &["dt.x=1"]);
    assert_names(&msg, &["dt.x", "not a table"]);
}

#[test]
fn time_step_as_a_fraction_of_the_rayleigh_time() {
    let plain = parse_scene("scene.toml", BASE, &[]).expect("base");
    let t_r = plain.limits.rayleigh_s;
    // dt_rayleigh sets the step and wins over dt.
    let sc = parse_scene("scene.toml", BASE, &["dt_rayleigh=0.1".to_string()]).expect("0.1");
    assert!(
        (sc.phys.dt - 0.1 * t_r).abs() < 1e-15 * t_r.max(1.0),
        "{} vs {}",
        sc.phys.dt,
        t_r
    );
    // Over the limit: refused, naming the key that set it.
    let msg = error_of(BASE, &["dt_rayleigh=0.8"]);
    assert_names(&msg, &["dt_rayleigh", "Rayleigh"]);
    assert_names(&error_of(BASE, &["dt_rayleigh=-0.1"]), &["dt_rayleigh"]);
    // Neither key: what to give.
    let msg = error_of(&BASE.replace("dt = 1e-6\n", ""), &[]);
    assert_names(&msg, &["dt", "dt_rayleigh"]);
}

#[test]
fn youngs_modulus_divisor_softens_every_material() {
    let plain = parse_scene("scene.toml", BASE, &[]).expect("base");
    let soft = parse_scene(
        "scene.toml",
        BASE,
        &["youngs_modulus_divisor=100".to_string()],
    )
    .expect("divisor");
    // The Rayleigh time goes as Y^(-1/2): 100x softer, 10x longer.
    let ratio = soft.limits.rayleigh_s / plain.limits.rayleigh_s;
    assert!((ratio - 10.0).abs() < 1e-9, "ratio {ratio}");
    assert_names(
        &error_of(BASE, &["youngs_modulus_divisor=0"]),
        &["youngs_modulus_divisor"],
    );
}
