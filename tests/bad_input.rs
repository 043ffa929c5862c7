//! Input a careless or hostile user gives: resources past their limits (refused before
//! anything of that size is allocated, naming the key and the figure, unless `[limits]`
//! allows it), accepted nonsense that must be a named error or a warning, errors that must
//! name the right key, and `--set` keys in TOML's own syntax. Every test asserts the key in
//! the message.

use dembal::config::scene::parse_scene;
use dembal::runner::spec;
use dembal::sim::{self, SimError, SimOptions};

use crate::runner::setup;
use crate::scenes::{insertion, Material, SceneToml, Table};

/// Two glass spheres in a 20 mm box, 1 000 steps of 1 us.
fn scene() -> SceneToml {
    SceneToml::new("bad", 1e-6, 1e-3)
        .domain([-0.01, -0.01, 0.0], [0.01, 0.01, 0.02])
        .material("glass", Material::new(2500.0, 1e8, 0.9, 0.3))
        .particle([0.0, 0.0, 0.005], [0.0; 3], 0.001, "glass")
        .particle([0.0, 0.0, 0.010], [0.0; 3], 0.001, "glass")
}

fn base() -> String {
    scene().toml()
}

/// The error text of `text` with `sets`, which must be refused.
fn error_of(text: &str, sets: &[&str]) -> String {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    match parse_scene("scene.toml", text, &sets) {
        Ok(_) => panic!("expected an error for {sets:?}"),
        Err(e) => e.to_string(),
    }
}

/// Asserts the message names the file, the key (as `` key `KEY` ``) and every part.
fn assert_key(msg: &str, key: &str, parts: &[&str]) {
    assert!(msg.starts_with("scene.toml"), "no file named: {msg}");
    assert!(
        msg.contains(&format!("key `{key}`")),
        "key `{key}` not named: {msg}"
    );
    for p in parts {
        assert!(msg.contains(p), "{p:?} not in: {msg}");
    }
}

/// One test per refused scene: base text (or another), `--set`s => key, parts of the message.
macro_rules! refused {
    ($($test:ident: $text:expr, $sets:expr => $key:expr, $parts:expr;)*) => {$(
        #[test]
        fn $test() {
            assert_key(&error_of(&$text, &$sets), $key, &$parts);
        }
    )*};
}

/// The base scene with an insertion plan of `count` spheres of 2 mm over the whole box
/// (`extra` lines added to the plan).
fn with_insertion(count: usize, extra: &[&str]) -> String {
    let mut t = insertion(
        [-0.009, -0.009, 0.012],
        [0.009, 0.009, 0.019],
        count,
        "glass",
    )
    .key("diameter", 0.002);
    for l in extra {
        t = t.line(l);
    }
    scene().table(t).toml()
}

// ---- Resources past their limits ----------------------------------------------------------

refused! {
    an_insertion_of_1e12_particles_is_refused_by_the_particle_limit:
        with_insertion(1_000_000_000_000, &["per_batch = 10", "every = 1e-4"]), []
        => "insertion[0].count", ["1.000e12 particles", "limits.particles"];
    an_insertion_the_region_cannot_hold_names_its_count:
        with_insertion(1_000_000_000_000, &[]), []
        => "insertion[0].count", ["region holds at most"];
    an_empty_10_m_domain_is_refused_by_the_grid_limit:
        base(), ["domain.min=[-5.0, -5.0, -5.0]", "domain.max=[5.0, 5.0, 5.0]"]
        => "domain", ["grid_cells", "limits.grid_cells", "neighbour grid"];
    an_empty_1000_m_domain_is_refused_by_the_grid_limit:
        base(), ["domain.min=[-500.0, -500.0, -500.0]", "domain.max=[500.0, 500.0, 500.0]"]
        => "domain", ["limits.grid_cells"];
    a_time_step_of_1e_minus_300_is_refused_by_the_step_limit:
        base(), ["dt=1e-300"] => "dt", ["1.000e297 steps", "limits.steps"];
    an_end_time_of_1e300_is_refused_by_the_step_limit:
        base(), ["end_time=1e300"] => "end_time", ["limits.steps"];
    sampling_every_step_of_a_long_run_is_refused_by_the_sample_limit:
        base(), ["end_time=10.0", "output.every=1e-6"] => "output.every", ["limits.samples"];
    vtu_frames_past_the_output_limit_are_refused:
        base(), ["end_time=1.0", "output.vtu=true", "output.every=1e-4", "limits.output_bytes=1e6"]
        => "output.vtu_every", ["VTU frames", "limits.output_bytes"];
    a_skin_larger_than_the_domain_is_refused:
        base(), ["neighbour.skin=1e8"] => "neighbour.skin", ["largest extent"];
    a_limit_must_be_a_number_of_at_least_one:
        base(), ["limits.steps=0"] => "limits.steps", [">= 1"];
    an_unknown_limit_is_named:
        base(), ["limits.memory=1"] => "limits.memory", ["unknown field"];
}

/// `n` materials, each a table of its own.
fn many_materials(n: usize) -> String {
    let mut s = scene();
    for i in 0..n {
        s = s.material(&format!("m{i}"), Material::new(2500.0, 1e8, 0.9, 0.3));
    }
    s.toml()
}

#[test]
fn seventy_thousand_materials_are_refused_before_the_pair_table() {
    let text = many_materials(70_000);
    assert_key(
        &error_of(&text, &[]),
        "materials",
        &["70001 materials", "limits.materials"],
    );
    // Past what a 16-bit material index holds, no override helps.
    assert_key(
        &error_of(&text, &["limits.materials=70001"]),
        "limits.materials",
        &["16-bit"],
    );
}

#[test]
fn a_limits_key_lets_a_large_request_through_and_the_estimate_tells_it() {
    let sc = parse_scene(
        "scene.toml",
        &base(),
        &[
            "domain.min=[-5.0, -5.0, -5.0]".into(),
            "domain.max=[5.0, 5.0, 5.0]".into(),
            "limits.grid_cells=1e11".into(),
        ],
    )
    .expect("the override allows it");
    let e = &sc.resources.estimate;
    // 10 m over cells of 2 r + skin = 2.4 mm: 4166 cells an axis.
    assert_eq!(e.neighbour_cells, 4166f64.powi(3));
    assert_eq!((e.particles, e.steps), (2, 1000));
    assert_eq!(sc.resources.limits.grid_cells, 100_000_000_000);
}

// ---- Experiments: repeats and matrix points ------------------------------------------------

const HEAD: &str = "name = \"bad\"\n[scenes]\nsmall = \"scenes/small.toml\"\n";

fn experiment_error(text: &str, sets: &[&str]) -> dembal::config::ConfigError {
    let (_d, path) = setup(text, 10, 0.01);
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    match spec::load(&path, &sets).and_then(|e| e.plan()) {
        Ok(_) => panic!("expected an error for:\n{text}"),
        Err(e) => e,
    }
}

#[test]
fn four_billion_repeats_are_refused_before_expansion() {
    let e = experiment_error(
        // Top-level keys before HEAD's [scenes] table.
        &format!("repeats = 4000000000\n{HEAD}[[matrix]]\n[matrix.axes]\nseed = [1]\n"),
        &[],
    );
    assert_eq!(e.key, "repeats", "{e}");
    assert!(e.message.contains("limits.runs"), "{e}");
    assert!(e.message.contains("= 4.000e9 runs"), "{e}");
}

#[test]
fn a_matrix_of_a_billion_points_is_refused_before_expansion() {
    let axis = |k: &str| {
        let v: Vec<String> = (0..1000).map(|i| i.to_string()).collect();
        format!("{k} = [{}]\n", v.join(", "))
    };
    let text = format!(
        "{HEAD}[[matrix]]\n[matrix.axes]\n{}{}{}",
        axis("seed"),
        axis("balance.ranks"),
        axis("balance.alpha")
    );
    let e = experiment_error(&text, &[]);
    assert_eq!(e.key, "matrix.0", "{e}");
    assert!(e.message.contains("1.000e9 runs"), "{e}");
    assert!(e.message.contains("limits.runs"), "{e}");
}

#[test]
fn an_exclude_that_removes_every_run_is_refused() {
    let e = experiment_error(
        &format!(
            "{HEAD}[[matrix]]\n[matrix.axes]\nseed = [1, 2]\n\
             [[matrix.exclude]]\ncase = \"small\"\n"
        ),
        &[],
    );
    assert_eq!(e.key, "matrix.0.exclude", "{e}");
    assert!(e.message.contains("remove every one"), "{e}");
}

#[test]
fn a_set_with_a_quoted_key_overrides_an_axis_of_an_experiment() {
    let text = format!("{HEAD}[[matrix]]\n[matrix.axes]\n\"balance.ranks\" = [1, 2]\n");
    let (_d, path) = setup(&text, 10, 0.01);
    for set in [
        "matrix.0.axes.\"balance.ranks\"=[2]",
        "matrix[0].axes.'balance.ranks'=[2]",
        "matrix.0.axes.balance.ranks=[2]",
    ] {
        let plan = spec::load(&path, &[set.to_string()])
            .and_then(|e| e.plan())
            .unwrap_or_else(|e| panic!("{set}: {e}"));
        let ranks: Vec<usize> = plan.runs.iter().map(|r| r.scene.balance.ranks).collect();
        assert_eq!(ranks, [2], "{set}");
    }
}

// ---- Accepted nonsense: named errors -------------------------------------------------------

refused! {
    an_insertion_region_wholly_outside_the_domain_is_refused:
        with_insertion(10, &[]), ["insertion.0.region.min=[0.0, 0.0, 0.05]",
                                   "insertion.0.region.max=[0.01, 0.01, 0.06]"]
        => "insertion[0].region", ["wholly outside the domain"];
    an_explicit_particle_outside_the_domain_is_refused:
        base(), ["particles.0.position=[0.0, 0.0, 0.5]"]
        => "particles[0].position", ["outside the domain"];
    a_box_wall_larger_than_the_domain_is_refused:
        scene().box_walls_between([-0.02, -0.02, 0.0], [0.02, 0.02, 0.02], "glass").toml(), []
        => "walls[0]", ["reaches outside the domain"];
    an_insertion_that_starts_after_the_end_in_an_empty_scene_is_refused:
        SceneToml::new("late", 1e-6, 1e-3)
            .domain([-0.01, -0.01, 0.0], [0.01, 0.01, 0.02])
            .material("glass", Material::new(2500.0, 1e8, 0.9, 0.3))
            .table(insertion([-0.009, -0.009, 0.001], [0.009, 0.009, 0.019], 10, "glass")
                .key("diameter", 0.002).key("first", 0.5))
            .toml(), []
        => "insertion[0].first", ["after end_time"];
    an_end_time_shorter_than_one_step_is_refused:
        base(), ["end_time=1e-7"] => "end_time", ["shorter than one step"];
    an_end_time_of_zero_is_refused:
        base(), ["end_time=0"] => "end_time", ["shorter than one step"];
    a_nan_dt_beside_dt_rayleigh_is_refused:
        base(), ["dt=nan", "dt_rayleigh=0.1"] => "dt", ["finite number > 0"];
    a_nan_output_every_is_refused:
        base(), ["output.every=nan"] => "output.every", ["finite number > 0"];
    a_negative_output_every_is_refused:
        base(), ["output.every=-1.0"] => "output.every", ["> 0"];
    a_zero_output_every_is_refused:
        base(), ["output.every=0"] => "output.every", ["> 0"];
    a_zero_vtu_every_is_refused:
        base(), ["output.vtu_every=0.0"] => "output.vtu_every", ["> 0"];
    an_empty_output_dir_is_refused:
        base(), ["output.dir=\"\""] => "output.dir", ["empty"];
    an_empty_scene_name_is_refused:
        base(), ["name=\" \""] => "name", ["empty"];
    an_alpha_of_1e308_is_refused_before_the_weights_overflow:
        base(), ["balance.alpha=1e308"] => "balance.alpha", ["overflow"];
    a_quadratic_alpha_that_overflows_is_refused:
        with_insertion(100, &[]), ["balance.weight=\"quadratic\"", "balance.alpha=1e305"]
        => "balance.alpha", ["overflow", "quadratic"];
}

#[test]
fn a_set_value_with_text_after_a_line_break_is_refused() {
    let msg = error_of(&base(), &["end_time=0.002\nseed = 3"]);
    assert!(msg.contains("end_time"), "{msg}");
    assert!(msg.contains("line break"), "{msg}");
}

#[test]
fn legitimate_oddities_are_warnings_in_the_scene_and_the_summary() {
    // A second plan that starts after the end, a region partly outside the domain, a
    // sampling cadence below one step, a name that is no file stem.
    let text = scene()
        .key("name", "../../x")
        .table(
            insertion([-0.009, -0.009, 0.012], [0.009, 0.009, 0.03], 2, "glass")
                .key("diameter", 0.002)
                .key("first", 0.5),
        )
        .table(
            Table::new("[output]")
                .key("every", 1e-7)
                .key("vtu_every", 2.5e-4),
        )
        .toml();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let sc = parse_scene(
        "scene.toml",
        &text,
        &[format!("output.dir={:?}", out.display().to_string())],
    )
    .expect("warnings only");
    for part in [
        "insertion[0].first",
        "insertion[0].region",
        "output.every",
        "\"_._.._x\"",
    ] {
        assert!(
            sc.warnings.iter().any(|w| w.contains(part)),
            "no warning naming {part}: {:?}",
            sc.warnings
        );
    }
    let run = sim::run(
        &sc,
        &SimOptions {
            quiet: true,
            vtu: Some(true),
            ..Default::default()
        },
    )
    .expect("runs");
    let s = &run.summary;
    assert_eq!(s.warnings, sc.warnings);
    assert_eq!(s.expected_steps, s.steps);
    assert!(s.output_bytes_expected > 0.0);
    // The name `../../x` wrote nothing outside output.dir: every file is in it.
    let mut outside: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n != "out")
        .collect();
    outside.sort();
    assert!(outside.is_empty(), "{outside:?}");
    let written: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .collect();
    assert!(written.iter().any(|n| n == "_._.._x.pvd"), "{written:?}");
    // The estimate bounds what a frame is: the largest file of the series.
    let largest = std::fs::read_dir(&out)
        .unwrap()
        .flatten()
        .map(|e| e.metadata().unwrap().len())
        .max()
        .unwrap();
    assert!(
        (largest as f64) <= sc.resources.estimate.bytes_per_frame(),
        "{largest} > {}",
        sc.resources.estimate.bytes_per_frame()
    );
}

/// A short run of the base scene with `opts` (10 steps), in a temporary output folder.
fn run_err(sets: &[String], opts: SimOptions) -> String {
    let mut sets = sets.to_vec();
    sets.push("end_time=1e-5".into());
    let sc = parse_scene("scene.toml", &base(), &sets).expect("valid");
    match sim::run(&sc, &opts) {
        Ok(_) => panic!("expected a run error"),
        Err(SimError::Setup(m)) => m,
        Err(e) => panic!("expected a setup error, got {e}"),
    }
}

#[test]
fn a_picture_time_that_is_nan_infinite_or_after_the_end_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let set = format!(
        "output.dir={:?}",
        dir.path().join("o").display().to_string()
    );
    for t in [f64::NAN, f64::INFINITY, -1.0, 1.0] {
        let msg = run_err(
            std::slice::from_ref(&set),
            SimOptions {
                quiet: true,
                rank_pictures: vec![t],
                ..Default::default()
            },
        );
        assert!(msg.contains("--picture-at"), "{t}: {msg}");
        assert!(msg.contains("end_time"), "{t}: {msg}");
    }
}

#[test]
fn an_output_dir_that_is_a_file_is_named_with_its_path() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("taken");
    std::fs::write(&file, "x").unwrap();
    let path = file.display().to_string();
    let msg = run_err(
        &[format!("output.dir={path:?}")],
        SimOptions {
            quiet: true,
            vtu: Some(true),
            ..Default::default()
        },
    );
    assert!(msg.contains("key `output.dir`"), "{msg}");
    assert!(msg.contains(&path), "{msg}");
    assert!(msg.contains("existing file"), "{msg}");
}

// ---- Errors that name the right key --------------------------------------------------------

/// A cylinder wall with its `rotate` table (one line of TOML).
fn with_rotate(rotate: &str) -> String {
    scene()
        .table(
            Table::new("[[walls]]")
                .key("type", "cylinder")
                .key("ends", [[0.0, 0.0, 0.0], [0.0, 0.0, 0.02]])
                .key("radius", 0.009)
                .key("material", "glass")
                .line(&format!("rotate = {rotate}")),
        )
        .toml()
}

refused! {
    a_one_metre_particle_names_its_diameter_not_the_ranks:
        with_insertion(1, &[]), ["insertion.0.diameter=1.0"]
        => "insertion[0].diameter", ["larger than the domain"];
    a_one_metre_explicit_particle_names_its_radius:
        base(), ["particles.0.radius=0.5"] => "particles[0].radius", ["larger than the domain"];
    a_wrong_type_in_an_insertion_names_its_key:
        with_insertion(1, &[]), ["insertion.0.diameter=false"]
        => "insertion[0].diameter", ["invalid type"];
    an_insertion_region_above_the_box_names_the_region:
        with_insertion(10, &[]), ["insertion.0.region.min=[-0.009, -0.009, 0.03]",
                                   "insertion.0.region.max=[0.009, 0.009, 0.04]"]
        => "insertion[0].region", ["outside the domain"];
    a_bad_key_inside_rotate_names_rotate:
        with_rotate("{ point = [0.0, 0.0, 0.0], axis = [0.0, 0.0, 1.0], omga = 1.0 }"), []
        => "walls[0].rotate.omga", ["unknown field", "omega"];
    a_wrong_type_inside_rotate_names_rotate:
        with_rotate("{ point = [0.0, 0.0, 0.0], axis = \"z\", omega = 1.0 }"), []
        => "walls[0].rotate.axis", ["invalid type"];
    an_infinite_rotation_names_omega:
        with_rotate("{ point = [0.0, 0.0, 0.0], axis = [0.0, 0.0, 1.0], omega = inf }"), []
        => "walls[0].rotate.omega", ["finite"];
}

#[test]
fn an_infinite_radius_range_names_the_range() {
    let text = scene()
        .table(
            insertion([-0.009, -0.009, 0.012], [0.009, 0.009, 0.019], 1, "glass")
                .line("radius_range = [0.001, inf]"),
        )
        .toml();
    assert_key(
        &error_of(&text, &[]),
        "insertion[0].radius_range",
        &["finite"],
    );
}

// ---- `--set` keys in TOML syntax -----------------------------------------------------------

#[test]
fn set_keys_follow_toml_syntax_with_quotes_and_indices() {
    let sc = parse_scene(
        "scene.toml",
        &base(),
        &[
            "materials.\"glass\".friction=0.5".into(),
            "particles[1].radius=0.0015".into(),
            "'end_time' = 0.002".into(),
        ],
    )
    .expect("valid keys");
    assert_eq!(sc.materials[0].friction, 0.5);
    assert_eq!(sc.particles[1].radius, 0.0015);
    assert_eq!(sc.end_time, 0.002);
    // The index form of an error's key is a --set key too.
    assert_key(
        &error_of(&base(), &["particles[1].radius=-0.001"]),
        "particles[1].radius",
        &["> 0"],
    );
    assert_key(
        &error_of(&base(), &["particles[7].radius=1"]),
        "particles[7].radius",
        &["out of range"],
    );
    // A quoted segment is one key: a literal dotted name is an unknown key, named.
    assert_key(
        &error_of(&base(), &["\"balance.ranks\"=2"]),
        "balance.ranks",
        &["unknown field"],
    );
}
