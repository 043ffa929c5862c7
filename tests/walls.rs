//! Wall shapes against hand-computed expectations, each case a TOML scene (as in
//! `dembal::validate`): a particle resting on the shape (static Hertz overlap
//! m g = (4/3) Y* sqrt(R) d^(3/2), wall contact R* = R, m* = m), sliding along it (slide to roll,
//! Coulomb deceleration mu g), hitting it while it rotates (rigid-body impulse formulas in gross
//! sliding, wall surface velocity Omega x (q - a) included), the V-blender's seams (a particle
//! feels exactly the walls that bound the vessel), drag by a rotating drum, removal of particles
//! that leave the scene, and bad wall keys named in errors.

use dembal::config::scene::parse_scene;
use dembal::dem::stability::hertz_max_overlap;
use dembal::dem::{DemSystem, V3};
use dembal::validate::HERTZ_DURATION_CONSTANT;

use crate::scenes::{self, Material, SceneToml, Table};

const R: f64 = 0.001;
const RHO: f64 = 2500.0;
const Y: f64 = 1.0e8;
const NU: f64 = 0.3;
const G: f64 = 9.81;

fn mass() -> f64 {
    RHO * 4.0 / 3.0 * std::f64::consts::PI * R.powi(3)
}
fn y_eff() -> f64 {
    Y / (2.0 * (1.0 - NU * NU))
}
/// Hertz normal force of a wall contact (R* = R) at overlap d.
fn hertz(d: f64) -> f64 {
    4.0 / 3.0 * y_eff() * R.sqrt() * d.powf(1.5)
}
/// Static overlap under gravity on a horizontal support.
fn static_overlap() -> f64 {
    (mass() * G / (4.0 / 3.0 * y_eff() * R.sqrt())).powf(2.0 / 3.0)
}

/// The scene of every case here: the walls and particles given, material `m` with the given
/// restitution and friction, no rolling resistance.
fn scene(walls: &str, particles: &str, dt: f64, gravity: f64, e: f64, mu: f64) -> SceneToml {
    SceneToml::new("walls", dt, 1.0)
        .key("gravity", [0.0, 0.0, gravity])
        .domain([-0.2; 3], [0.2; 3])
        .material("m", Material::new(RHO, Y, e, mu).poisson(NU).rolling(0.0))
        .table(Table::new("[contact]").key("rolling", "none"))
        .raw(walls)
        .raw(particles)
}

fn scene_text(walls: &str, particles: &str, dt: f64, gravity: f64, e: f64, mu: f64) -> String {
    scene(walls, particles, dt, gravity, e, mu).toml()
}

fn system(walls: &str, particles: &str, dt: f64, gravity: f64, e: f64, mu: f64) -> DemSystem {
    let text = scene_text(walls, particles, dt, gravity, e, mu);
    let sc = parse_scene("walls.toml", &text, &[]).unwrap_or_else(|e| panic!("{e}\n{text}"));
    let mut sys = DemSystem::new(sc.phys.clone());
    sys.insert(&sc.particles);
    sys.prime();
    sys
}

fn particle(x: V3, v: V3, w: V3) -> String {
    let spin: [f64; 3] = w.into();
    scenes::particle(x.into(), v.into(), R, "m")
        .key("spin", spin)
        .to_string()
}

fn close(what: &str, expected: f64, measured: f64, rel: f64) {
    let err = ((measured - expected) / expected).abs();
    assert!(
        err <= rel,
        "{what}: expected {expected:e}, measured {measured:e} (relative error {err:e} > {rel:e})"
    );
}

/// A horizontal drum (axis x, radius 0.02 m, length 0.04 m, capped).
fn drum(rotate: &str) -> String {
    format!(
        "[[walls]]\ntype = \"cylinder\"\nname = \"drum\"\nends = [[-0.02, 0.0, 0.0], [0.02, 0.0, 0.0]]\n\
         radius = 0.02\nmaterial = \"m\"\n{rotate}\n"
    )
}
const RC: f64 = 0.02;

/// A horizontal rectangle floor at z = 0, 10 x 6 mm.
const RECT_FLOOR: &str =
    "[[walls]]\ntype = \"rectangle\"\ncentre = [0.0, 0.0, 0.0]\nnormal = [0.0, 0.0, 1.0]\n\
    u = [1.0, 0.0, 0.0]\nhalf_extents = [0.05, 0.03]\nmaterial = \"m\"\n";

/// A vertical capped cylinder (axis z) whose bottom cap is the disc z = 0.
const CAN: &str = "[[walls]]\ntype = \"cylinder\"\nends = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.05]]\nradius = 0.03\nmaterial = \"m\"\n";

fn resting_case(what: &str, walls: &str, x: V3) {
    let mut sys = system(
        walls,
        &particle(x, V3::zeros(), V3::zeros()),
        2e-6,
        -G,
        0.5,
        0.3,
    );
    // The wall force balances gravity exactly at the static overlap.
    close(
        &format!("{what}: wall force at the static overlap / m g"),
        1.0,
        sys.particles().force[0].z / (mass() * G),
        1e-9,
    );
    let z0 = sys.particles().pos[0].z;
    for _ in 0..10_000 {
        sys.step().expect("stable");
    }
    let dz = (sys.particles().pos[0].z - z0).abs();
    assert!(
        dz < 1e-3 * static_overlap(),
        "{what}: the resting particle moved {dz:e} m in 20 ms"
    );
}

#[test]
fn resting_on_each_shape() {
    let d = static_overlap();
    resting_case("rectangle", RECT_FLOOR, V3::new(0.01, -0.01, R - d));
    resting_case(
        "cylinder mantle",
        &drum(""),
        V3::new(0.005, 0.0, -RC + R - d),
    );
    resting_case("cylinder cap (disc)", CAN, V3::new(0.01, 0.005, R - d));
}

/// Slide to roll on a shape: Coulomb deceleration mu g while sliding, 5/7 v0 once rolling.
fn sliding_case(what: &str, walls: &str, x: V3, dir: V3) {
    let (v0, mu) = (0.1, 0.3);
    let mut sys = system(
        walls,
        &particle(x, dir * v0, V3::zeros()),
        2e-6,
        -G,
        0.5,
        mu,
    );
    // Mean deceleration over 2-6 ms (sliding lasts 2 v0 / (7 mu g) = 9.7 ms).
    for _ in 0..1_000 {
        sys.step().expect("stable");
    }
    let (t0, u0) = (sys.time, sys.particles().vel[0].dot(&dir));
    for _ in 0..2_000 {
        sys.step().expect("stable");
    }
    let a = (u0 - sys.particles().vel[0].dot(&dir)) / (sys.time - t0);
    close(&format!("{what}: sliding deceleration"), mu * G, a, 2e-3);
    for _ in 0..12_000 {
        sys.step().expect("stable");
    }
    close(
        &format!("{what}: final speed / initial (5/7)"),
        5.0 / 7.0,
        sys.particles().vel[0].dot(&dir) / v0,
        2e-3,
    );
}

#[test]
fn sliding_along_each_shape() {
    let d = static_overlap();
    sliding_case("rectangle", RECT_FLOOR, V3::new(-0.01, 0.0, R - d), V3::x());
    // Along the drum's axis at its bottom: a straight generator of the mantle.
    sliding_case(
        "cylinder mantle",
        &drum(""),
        V3::new(-0.01, 0.0, -RC + R - d),
        V3::x(),
    );
    sliding_case(
        "cylinder cap (disc)",
        CAN,
        V3::new(-0.01, 0.0, R - d),
        V3::x(),
    );
}

/// Impact on a rotating wall in gross sliding: with u the relative tangential velocity at the
/// contact (particle minus wall surface), the tangential impulse is mu (1 + e) m v_n against
/// u, so v_t' = v_t - mu (1 + e) v_n u_hat and w' = 5/2 mu (1 + e) v_n / R (n x (-u_hat)).
fn rotating_impact(what: &str, walls: &str, x: V3, n: V3, v_wall: V3) {
    let (e, mu, vn) = (0.8, 0.1, 0.5);
    let u = -v_wall; // the particle has no tangential velocity, the wall does
    assert!(u.norm() / vn > 3.5 * mu * (1.0 + e), "not gross sliding");
    let dmax = hertz_max_overlap(mass(), R, y_eff(), vn);
    let dt = HERTZ_DURATION_CONSTANT * dmax / vn / 2000.0;
    let mut sys = system(walls, &particle(x, n * vn, V3::zeros()), dt, 0.0, e, mu);
    let start = sys.particles().pos[0];
    let mut touched = false;
    loop {
        sys.step().expect("stable");
        let p = sys.particles();
        let gone_in = (p.pos[0] - start).dot(&n);
        if gone_in > 0.02 * R {
            touched = true;
        }
        if touched && p.vel[0].dot(&n) < 0.0 && gone_in < 0.01 * R {
            break;
        }
        assert!(
            sys.time < 1e-2,
            "{what}: no rebound: {:?} {:?} {}",
            p.pos[0],
            p.vel[0],
            touched
        );
    }
    let p = sys.particles();
    let j = mu * (1.0 + e) * vn;
    let uh = u.normalize();
    let vt = p.vel[0] - n * p.vel[0].dot(&n);
    let vt_expected = -uh * j;
    let w_expected = n.cross(&(-uh)) * (2.5 * j / R);
    close(
        &format!("{what}: tangential velocity after, along the wall motion"),
        vt_expected.norm(),
        vt.dot(&vt_expected.normalize()),
        3e-3,
    );
    close(
        &format!("{what}: spin after"),
        w_expected.norm(),
        p.omega[0].dot(&w_expected.normalize()),
        3e-3,
    );
    close(
        &format!("{what}: normal restitution"),
        e,
        -p.vel[0].dot(&n) / vn,
        2e-3,
    );
}

#[test]
fn hitting_rotating_walls() {
    // A drum of radius 0.15 m turning at 40/3 rad/s about x: the bottom surface moves at
    // omega x (q - a) = 40/3 x^ x (-0.15 z^) = +2 y^ m/s (u / v_n = 4, well inside gross
    // sliding: near the rigid-body threshold 7/2 mu (1 + e) the tangential compliance of the
    // Mindlin spring makes the impulse depart from the rigid-body value, by 0.7 % at u / v_n = 0.8). The drum is large because the
    // concave wall tilts the normal as the particle slides along it during the contact (by
    // about 1e-5 m / (R_c - R)), which turns part of the normal impulse against the sliding:
    // -0.75 % of the tangential velocity at R_c = 0.02 m, -0.1 % at 0.15 m.
    let (rc, omega) = (0.15, 2.0 / 0.15);
    let big = format!(
        "[[walls]]\ntype = \"cylinder\"\nends = [[-0.02, 0.0, 0.0], [0.02, 0.0, 0.0]]\n\
         radius = {rc}\nmaterial = \"m\"\n\
         rotate = {{ point = [0.0, 0.0, 0.0], axis = [1.0, 0.0, 0.0], omega = {omega} }}\n"
    );
    rotating_impact(
        "rotating drum",
        &big,
        V3::new(0.0, 0.0, -rc + 1.01 * R),
        -V3::z(),
        V3::new(0.0, omega * rc, 0.0),
    );
    let omega = 100.0;
    // A rectangle spinning in its own plane about its centre: at (0.02, 0, 0) the surface moves
    // at 100 z^ x 0.02 x^ = +2 y^ m/s.
    let spin = format!(
        "{RECT_FLOOR}rotate = {{ point = [0.0, 0.0, 0.0], axis = [0.0, 0.0, 1.0], omega = {omega} }}\n"
    );
    rotating_impact(
        "spinning rectangle",
        &spin,
        V3::new(0.02, 0.0, 1.01 * R),
        -V3::z(),
        V3::new(0.0, omega * 0.02, 0.0),
    );
}

#[test]
fn rectangle_edge_and_corner_contacts() {
    let d = 0.1 * R;
    let (s2, s3) = ((R - d) / 2f64.sqrt(), (R - d) / 3f64.sqrt());
    for (what, x, normal) in [
        // Past the edge x = 0.05 of the floor rectangle, at 45 degrees below the edge: the
        // contact is with the edge, normal along (-1, 0, 1)/sqrt 2, at the distance to the
        // edge line.
        (
            "edge",
            V3::new(0.05 + s2, 0.0, -s2),
            V3::new(1.0, 0.0, -1.0),
        ),
        // Beyond the corner (0.05, 0.03, 0) along the diagonal (1, 1, 1)/sqrt 3.
        (
            "corner",
            V3::new(0.05 + s3, 0.03 + s3, s3),
            V3::new(1.0, 1.0, 1.0),
        ),
    ] {
        let sys = system(
            RECT_FLOOR,
            &particle(x, V3::zeros(), V3::zeros()),
            2e-6,
            0.0,
            0.5,
            0.3,
        );
        let f = sys.particles().force[0];
        close(
            &format!("{what}: force magnitude"),
            hertz(d),
            f.norm(),
            1e-9,
        );
        close(
            &format!("{what}: direction"),
            1.0,
            f.dot(&normal.normalize()) / f.norm(),
            1e-12,
        );
    }
}

// The V-blender of the tests: apex at the origin, bisector +z, arm A towards +x, 40 degrees,
// inner radius 0.03 m, length 0.12 m.
const VB: &str = "[[walls]]\ntype = \"vblender\"\nname = \"vb\"\napex = [0.0, 0.0, 0.0]\nbisector = [0.0, 0.0, 1.0]\n\
    spread = [1.0, 0.0, 0.0]\nhalf_angle = 40.0\nradius = 0.03\nlength = 0.12\nmaterial = \"m\"\n";
const VR: f64 = 0.03;

/// Total wall force on one particle at `x` in the V-blender (no gravity) and the number of
/// wall contacts.
fn vb_force(x: V3) -> (V3, u64) {
    let mut sys = system(
        VB,
        &particle(x, V3::zeros(), V3::zeros()),
        2e-6,
        0.0,
        0.5,
        0.3,
    );
    let st = sys.prime();
    (sys.particles().force[0], st.wall_contacts)
}

#[test]
fn vblender_seams() {
    let th = 40f64.to_radians();
    let (s, c) = th.sin_cos();
    let d = 0.1 * R;
    // Arm A's mantle where it is inside arm B: the inner generator of arm A at the apex
    // station, p = R_c (-cos, 0, sin), lies inside arm B (distance R_c |cos 2 theta| from
    // B's axis). A particle overlapping that surface by d feels nothing.
    let o = V3::new(-c, 0.0, s);
    let p = o * VR;
    let (f, n) = vb_force(p - o * (R - d));
    assert_eq!(
        (f, n),
        (V3::zeros(), 0),
        "arm A's mantle inside arm B pushed"
    );
    // Arm A's outer generator halfway up: it bounds the vessel, full Hertz force, inward.
    let ea = V3::new(s, 0.0, c);
    let o = V3::new(c, 0.0, -s);
    let p = ea * 0.08 + o * VR;
    let (f, n) = vb_force(p - o * (R - d));
    assert_eq!(n, 1);
    close("arm A wall: force", hertz(d), f.norm(), 1e-9);
    close("arm A wall: direction", 1.0, -f.dot(&o) / f.norm(), 1e-12);
    // Under the ridge of the inner seam (top of the seam ellipse, z = R_c / sin theta): in
    // neither arm's face region, one contact with the seam point, pushing straight down.
    let ridge = V3::new(0.0, 0.0, VR / s);
    let (f, n) = vb_force(ridge - V3::z() * (R - d));
    assert_eq!(n, 1, "the ridge must give exactly one contact");
    close("ridge: force", hertz(d), -f.z, 1e-9);
    assert!(
        f.x.abs() + f.y.abs() < 1e-12 * f.norm(),
        "ridge force not vertical: {f:?}"
    );
    // Beside the ridge, in arm A's face region (x < 0 side is arm B, so go to +x and down
    // along A's inner normal): exactly one contact, from arm A's face.
    let oa = V3::new(-c, 0.0, s); // A's outward normal on its inner generator
    let q = ea * 0.06 + oa * VR; // a point of A's inner generator in arm A (x > 0)
    assert!(q.x > 0.0);
    let (f, n) = vb_force(q - oa * (R - d));
    assert_eq!(n, 1);
    close("arm A inner wall: force", hertz(d), f.norm(), 1e-9);
    // In the outer crease at the bottom (z = -R_c / sin theta on the mirror plane), a particle
    // touching both arms: two contacts of overlap d, sum 2 F sin(theta) upwards.
    let z = -(VR - R + d) / s;
    let (f, n) = vb_force(V3::new(0.0, 0.0, z));
    assert_eq!(n, 2, "the crease must give two contacts");
    close("crease: vertical force", 2.0 * hertz(d) * s, f.z, 1e-9);
    assert!(
        f.x.abs() < 1e-9 * f.norm(),
        "crease force not symmetric: {f:?}"
    );
    // The caps: a particle against arm A's cap, on its axis.
    let (f, n) = vb_force(ea * (0.12 - (R - d)));
    assert_eq!(n, 1);
    close("cap A: force", hertz(d), -f.dot(&ea), 1e-9);
}

#[test]
fn vblender_holds_a_bed_while_turning() {
    // 2 revolutions at 2 rev/s of a few particles in the V: none escapes (every particle stays
    // inside the vessel: within R_c of one arm's axis, on its side, below its cap).
    let th = 40f64.to_radians();
    let mut parts = String::new();
    let mut id = 0;
    for i in -2..=2 {
        for j in -2..=2 {
            for k in 0..3 {
                let x = V3::new(
                    i as f64 * 0.0035,
                    j as f64 * 0.0035,
                    0.0 + k as f64 * 0.0035,
                );
                parts += &particle(x, V3::zeros(), V3::zeros());
                id += 1;
            }
        }
    }
    let walls = format!(
        "{VB}rotate = {{ point = [0.0, 0.0, 0.05], axis = [0.0, 1.0, 0.0], omega = 12.566 }}\n"
    );
    let mut sys = system(&walls, &parts, 4e-6, -G, 0.5, 0.3);
    let axis = |sign: f64| V3::new(sign * th.sin(), 0.0, th.cos());
    for step in 0..250_000 {
        sys.step().expect("stable");
        if step % 2000 != 0 {
            continue;
        }
        // Back to the body frame: rotate by -omega t about the y axis through (0, 0, 0.05).
        let a = -12.566 * sys.time;
        let rot = nalgebra::Rotation3::from_axis_angle(&V3::y_axis(), a);
        let p = sys.particles();
        for i in 0..p.n_owned {
            let xb = V3::new(0.0, 0.0, 0.05) + rot * (p.pos[i] - V3::new(0.0, 0.0, 0.05));
            let sign = if xb.x >= 0.0 { 1.0 } else { -1.0 };
            let e = axis(sign);
            let s = xb.dot(&e);
            let rho = (xb - e * s).norm();
            assert!(
                rho < VR + 0.2 * R && s < 0.12 + 0.2 * R,
                "particle {} left the vessel at t = {}: body-frame {xb:?}",
                p.id[i],
                sys.time
            );
        }
    }
    assert_eq!(sys.particles().n_owned, id);
}

#[test]
fn rotating_drum_drags_a_resting_particle() {
    // A particle at rest at the bottom of a drum that turns at 2 rad/s: friction accelerates it
    // in the wall's direction (+y at the bottom) until its contact point moves with the wall,
    // after 2 V / (7 mu g) = 3.9 ms of slip (V = omega R_c = 0.04 m/s).
    let d = static_overlap();
    let omega = 2.0;
    let walls = drum(&format!(
        "rotate = {{ point = [0.0, 0.0, 0.0], axis = [1.0, 0.0, 0.0], omega = {omega} }}"
    ));
    let mut sys = system(
        &walls,
        &particle(V3::new(0.0, 0.0, -RC + R - d), V3::zeros(), V3::zeros()),
        2e-6,
        -G,
        0.5,
        0.3,
    );
    for _ in 0..1_000 {
        sys.step().expect("stable");
    }
    assert!(sys.particles().vel[0].y > 0.0, "not dragged along the wall");
    for _ in 0..9_000 {
        sys.step().expect("stable");
    }
    let p = sys.particles();
    let x = p.pos[0];
    let n = V3::new(0.0, x.y, x.z).normalize(); // from the axis through the centre to the wall
    let v_contact = p.vel[0] + p.omega[0].cross(&(n * R));
    let q = x + n * R;
    let v_wall = V3::x().cross(&q) * omega;
    let slip = (v_contact - v_wall).norm();
    assert!(
        slip < 1e-2 * v_wall.norm(),
        "contact point slips at {slip:e} m/s against the wall's {:e} m/s",
        v_wall.norm()
    );
}

#[test]
fn particles_leaving_the_scene_are_removed() {
    // Two particles on a rectangle floor, one falling past its edge out of the domain
    // (z < -0.2 - cutoff): after 0.25 s it is removed and counted; the others stay.
    let d = static_overlap();
    let parts = particle(V3::new(0.0, 0.0, R - d), V3::zeros(), V3::zeros())
        + &particle(V3::new(0.01, 0.0, R - d), V3::zeros(), V3::zeros())
        + &particle(V3::new(0.08, 0.0, 0.01), V3::zeros(), V3::zeros());
    let mut sys = system(RECT_FLOOR, &parts, 5e-6, -G, 0.5, 0.3);
    for _ in 0..50_000 {
        sys.step()
            .expect("a particle leaving must not fail the run");
    }
    assert_eq!(sys.removed, vec![2]);
    let p = sys.particles();
    assert_eq!(p.n_owned, 2);
    let mut ids: Vec<u64> = p.id.clone();
    ids.sort();
    assert_eq!(ids, vec![0, 1]);
}

#[test]
fn remove_outside_keeps_the_history_of_the_rest() {
    // Three sliding particles on a floor, 0 and 1 touching each other: remove 1 and check that
    // the others keep their rows (0's entry for 1 is dropped at the next build's merge by id).
    let d = static_overlap();
    let parts = particle(
        V3::new(0.0, 0.0, R - d),
        V3::new(0.1, 0.0, 0.0),
        V3::zeros(),
    ) + &particle(
        V3::new(2.0 * R + 1e-6, 0.0, R - d),
        V3::zeros(),
        V3::zeros(),
    ) + &particle(
        V3::new(0.02, 0.0, R - d),
        V3::new(0.1, 0.0, 0.0),
        V3::zeros(),
    );
    let mut sys = system(RECT_FLOOR, &parts, 2e-6, -G, 0.5, 0.3);
    for _ in 0..60 {
        sys.step().expect("stable");
    }
    let mut store = sys.store.clone();
    let hist = store.contacts.export_history(&store.p);
    let row_of = |id: u64, s: &dembal::dem::Store, h: &dembal::dem::neighbour::HistoryRows| {
        let i = s.p.id.iter().position(|&x| x == id).unwrap();
        h.row(i)
    };
    let before0 = row_of(0, &store, &hist);
    let before2 = row_of(2, &store, &hist);
    assert!(
        before0.contacts.iter().any(|c| c.0 == 1),
        "0 and 1 must touch"
    );
    assert!(!before0.walls.is_empty() && before0.walls[0].1.tangential.norm() > 0.0);
    let i1 = store.p.id.iter().position(|&x| x == 1).unwrap();
    store.p.pos[i1].z = -1.0; // out of the box
    let (hist, gone) = store.remove_outside(sys.phys.removal_box(), hist);
    assert_eq!(gone.iter().map(|s| s.id).collect::<Vec<_>>(), vec![1]);
    assert_eq!(hist.rows(), 2);
    assert_eq!(store.p.n_owned, 2);
    assert_eq!(row_of(2, &store, &hist), before2);
    let after0 = row_of(0, &store, &hist);
    assert_eq!(after0.walls, before0.walls);
}

#[test]
fn bad_wall_keys_are_named() {
    let cases = [
        (
            "[[walls]]\ntype = \"cylinder\"\nends = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]\nradius = 0.0\nmaterial = \"m\"\n",
            "walls[0].radius",
        ),
        (
            "[[walls]]\ntype = \"cylinder\"\nends = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]\nradius = 0.1\nmaterial = \"m\"\n",
            "walls[0].ends",
        ),
        (
            "[[walls]]\ntype = \"rectangle\"\ncentre = [0.0, 0.0, 0.0]\nnormal = [0.0, 0.0, 1.0]\nu = [1.0, 0.0, 1.0]\nhalf_extents = [0.1, 0.1]\nmaterial = \"m\"\n",
            "walls[0].u",
        ),
        (
            "[[walls]]\ntype = \"rectangle\"\ncentre = [0.0, 0.0, 0.0]\nnormal = [0.0, 0.0, 1.0]\nu = [1.0, 0.0, 0.0]\nhalf_extents = [0.1, -1.0]\nmaterial = \"m\"\n",
            "walls[0].half_extents[1]",
        ),
        (
            "[[walls]]\ntype = \"vblender\"\napex = [0.0, 0.0, 0.0]\nbisector = [0.0, 0.0, 1.0]\nspread = [1.0, 0.0, 0.0]\nhalf_angle = 40.0\nradius = 0.03\nlength = 0.02\nmaterial = \"m\"\n",
            "walls[0].length",
        ),
        (
            "[[walls]]\ntype = \"vblender\"\napex = [0.0, 0.0, 0.0]\nbisector = [0.0, 0.0, 1.0]\nspread = [1.0, 0.0, 0.5]\nhalf_angle = 40.0\nradius = 0.03\nlength = 0.12\nmaterial = \"m\"\n",
            "walls[0].spread",
        ),
        (
            "[[walls]]\ntype = \"cylinder\"\nends = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]\nradius = 0.1\nmaterial = \"m\"\nrotate = { point = [0.0, 0.0, 0.0], axis = [0.0, 0.0, 0.0], rpm = 10.0 }\n",
            "walls[0].rotate.axis",
        ),
        (
            "[[walls]]\ntype = \"rectangle\"\ncentre = [0.0, 0.0, 0.0]\nnormal = [0.0, 0.0, 1.0]\nu = [1.0, 0.0, 0.0]\nhalf_extents = [0.1, 0.1]\nmaterial = \"m\"\nactive = [4.0, 1.0]\n",
            "walls[0].active",
        ),
    ];
    let p = particle(V3::new(0.0, 0.0, 0.05), V3::zeros(), V3::zeros());
    for (walls, key) in cases {
        let text = scene_text(walls, &p, 1e-6, -G, 0.5, 0.3);
        let e = parse_scene("bad.toml", &text, &[]).expect_err(key);
        assert_eq!(e.key, key, "{e}");
    }
}

#[test]
fn a_turning_drum_never_forces_a_rebuild() {
    // The drum turns about its own axis: its gaps never change, so the rebuild criterion
    // counts no wall travel; a rectangle turning about its normal would be counted.
    let walls = drum("rotate = { point = [0.0, 0.0, 0.0], axis = [1.0, 0.0, 0.0], rpm = 11.6 }");
    let text = scene_text(
        &walls,
        &particle(V3::new(0.0, 0.0, -0.01), V3::zeros(), V3::zeros()),
        2e-6,
        -G,
        0.5,
        0.3,
    );
    let sc = parse_scene("drum.toml", &text, &[]).unwrap();
    assert_eq!(sc.phys.wall_step_travel(), 0.0);
    let spin = format!(
        "{RECT_FLOOR}rotate = {{ point = [0.0, 0.0, 0.0], axis = [0.0, 1.0, 0.0], rpm = 11.6 }}\n"
    );
    let text = scene_text(
        &spin,
        &particle(V3::new(0.0, 0.0, 0.01), V3::zeros(), V3::zeros()),
        2e-6,
        -G,
        0.5,
        0.3,
    );
    let sc = parse_scene("tilt.toml", &text, &[]).unwrap();
    assert!(sc.phys.wall_step_travel() > 0.0);
}

/// Particles of radius `r` on a lattice of spacing `2r`, where `keep` says so.
fn lattice(lo: V3, hi: V3, r: f64, keep: impl Fn(V3) -> Option<u16>) -> dembal::dem::Particles {
    let mut p = dembal::dem::Particles::default();
    let h = 2.0 * r;
    let n = [0, 1, 2].map(|k| ((hi[k] - lo[k]) / h).floor() as usize);
    let mut id = 0;
    for i in 0..n[0] {
        for j in 0..n[1] {
            for k in 0..n[2] {
                let x = lo + V3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5) * h;
                if let Some(material) = keep(x) {
                    p.push_owned(&dembal::dem::ParticleState {
                        id,
                        key: dembal::dem::NO_KEY,
                        pos: x,
                        vel: V3::zeros(),
                        omega: V3::zeros(),
                        radius: r,
                        mass: 1.0,
                        material,
                    });
                    id += 1;
                }
            }
        }
    }
    p
}

#[test]
fn drum_metrics_on_a_tilted_bed() {
    // A bed filling a drum (axis x, radius 0.06 m) below a plane tilted 30 degrees through the
    // axis; the surface layer (within 3 d of the plane) flows downhill (the -y, -z direction
    // for a positive slope), the rest turns with the drum (the wall turns so that the
    // validation's velocity profile has a sense).
    let walls = parse_scene(
        "drum.toml",
        &scene_text(
            "[[walls]]\ntype = \"cylinder\"\nends = [[-0.018, 0.0, 0.0], [0.018, 0.0, 0.0]]\nradius = 0.06\nmaterial = \"m\"\nrotate = { point = [0.0, 0.0, 0.0], axis = [1.0, 0.0, 0.0], rpm = 10.0 }\n",
            &particle(V3::zeros(), V3::zeros(), V3::zeros()),
            1e-6,
            -G,
            0.5,
            0.3,
        ),
        &[],
    )
    .unwrap()
    .phys
    .walls;
    let (r, slope) = (0.0015, 30f64.to_radians().tan());
    let mut p = lattice(
        V3::new(-0.018, -0.06, -0.06),
        V3::new(0.018, 0.06, 0.06),
        r,
        |x| {
            let inside = x.y * x.y + x.z * x.z < (0.06 - r) * (0.06 - r);
            (inside && x.z < slope * x.y).then_some(0)
        },
    );
    let down = -V3::new(0.0, 1.0, slope).normalize();
    for i in 0..p.n_owned {
        let x = p.pos[i];
        let depth = (slope * x.y - x.z) / (1.0 + slope * slope).sqrt();
        p.vel[i] = if depth < 6.0 * r {
            down * 0.1
        } else {
            V3::new(0.0, -x.z, x.y) * 1.0 // solid-body rotation at 1 rad/s about +x
        };
    }
    let m = dembal::cases::drum::metrics(&p, &walls);
    let angle = m["repose_angle_deg"];
    assert!((angle - 30.0).abs() < 1.5, "angle {angle} deg, expected 30");
    let depth = m["flowing_layer_depth_over_d"];
    assert!(
        (2.0..=4.0).contains(&depth),
        "flowing layer {depth} d, expected about 3"
    );
    // Each third of the length has the same surface, and the middle one is the metric's slab.
    for k in 0..3 {
        let a = dembal::cases::drum::surface_angle_deg(&p, &walls, (k, 3)).unwrap();
        assert!(
            (a - 30.0).abs() < 1.5,
            "third {k}: angle {a} deg, expected 30"
        );
    }
    assert_eq!(
        dembal::cases::drum::surface_angle_deg(&p, &walls, (1, 3)),
        Some(angle)
    );
    // The profiles of the thirds add up to the whole length's (each particle in one third).
    let stations: Vec<f64> = (0..20).map(|j| -0.057 + 0.003 * j as f64).collect();
    let v = dembal::cases::drum::velocity_profile(&p, &walls, 30.0, &stations, 2.0 * r, 3).unwrap();
    let whole = &v.whole;
    assert_eq!(v.parts.len(), 3);
    assert!(v
        .parts
        .iter()
        .all(|q| q.iter().map(|x| x.1).sum::<usize>() > 0));
    for (j, w) in whole.iter().enumerate() {
        let n: usize = v.parts.iter().map(|q| q[j].1).sum();
        let s: f64 = v.parts.iter().map(|q| q[j].0).sum();
        assert_eq!(
            n, w.1,
            "station {j}: particles of the thirds against the whole"
        );
        assert!(
            (s - w.0).abs() <= 1e-9 * (1.0 + w.0.abs()),
            "station {j}: {s} against {}",
            w.0
        );
    }
    assert!(whole.iter().map(|w| w.1).sum::<usize>() > 100);

    // The profile as tracking sees it: the bed moved on by its velocities for one interval,
    // seen at both ends. Without an error it is the particles' own profile (a move of 0.1 mm
    // changes few stations' members); with a 2 mm error each seen velocity is off by about
    // 0.3 m/s, but their means are not biased.
    use dembal::cases::drum::TrackedProfile;
    let moved_by = |dt: f64| {
        let mut q = p.clone();
        for i in 0..q.n_owned {
            let v = q.vel[i];
            q.pos[i] += v * dt;
        }
        q
    };
    let dt = 1e-3;
    let moved = moved_by(dt);
    let mut exact = TrackedProfile::new(&stations, 2.0 * r, 0.0, 1);
    exact.see(0.0, &p, &walls, 30.0, dt);
    exact.see(dt, &moved, &walls, 30.0, dt);
    for (j, (t, w)) in exact.sums.iter().zip(whole).enumerate() {
        if w.1 < 20 {
            continue;
        }
        let (a, b) = (t.0 / t.1 as f64, w.0 / w.1 as f64);
        assert!(
            (a - b).abs() < 0.01,
            "station {j}: tracked without error {a} m/s, the particles' own {b}"
        );
    }
    let mut noisy = TrackedProfile::new(&stations, 2.0 * r, 0.002, 1);
    let dt = 0.01;
    let moved = moved_by(dt);
    noisy.see(0.0, &p, &walls, 30.0, dt);
    noisy.see(dt, &moved, &walls, 30.0, dt);
    // A sample seen 2 intervals later is not differenced.
    let mut late = TrackedProfile::new(&stations, 2.0 * r, 0.002, 1);
    late.see(0.0, &p, &walls, 30.0, dt);
    late.see(2.0 * dt, &moved, &walls, 30.0, dt);
    assert!(late.sums.iter().all(|s| s.1 == 0));
    assert!((0..stations.len()).all(|j| late.mean(j).is_nan()));
    // A mean is reported only from `RPT_MIN_VISITS` seen velocities on.
    for j in 0..stations.len() {
        let n = noisy.sums[j].1;
        assert_eq!(
            noisy.mean(j).is_finite(),
            n >= dembal::cases::drum::RPT_MIN_VISITS,
            "station {j}: {n}"
        );
    }
    let mean = |s: &[(f64, usize)]| {
        let n: usize = s.iter().map(|x| x.1).sum();
        (s.iter().map(|x| x.0).sum::<f64>() / n as f64, n)
    };
    let ((got, n), (want, _)) = (mean(&noisy.sums), mean(&whole[..]));
    let sigma = 0.002 * 2f64.sqrt() / dt / (n as f64).sqrt();
    assert!(n > 300, "{n} tracked samples");
    assert!(
        (got - want).abs() < 5.0 * sigma + 0.01,
        "mean tracked speed {got} against {want} (sigma of the mean {sigma})"
    );
    assert!(noisy.sums.iter().zip(&exact.sums).any(|(a, b)| a.0 != b.0));

    // The speed along lines parallel to the surface (which passes through the axis here):
    // 3 r deep every particle within 2 r of a point is in the flowing layer (0.1 m/s
    // downhill); 10 r deep every one turns with the bed, whose downhill component on a line
    // parallel to the surface is the same everywhere on it, uphill, 1 rad/s times the
    // line's distance from the axis (0.015 m/s; the particles lie 8-12 r deep, so their
    // mean only about). A line through the wrong origin or along the wrong direction books
    // particles of other depths.
    let along: Vec<f64> = (0..17).map(|k| -0.04 + 0.005 * k as f64).collect();
    let line = |depth: f64| {
        dembal::cases::drum::surface_profile(&p, &walls, 30.0, -depth, &along, 2.0 * r).unwrap()
    };
    let (flowing, turning) = (line(3.0 * r), line(10.0 * r));
    for (k, (f, t)) in flowing.iter().zip(&turning).enumerate() {
        assert!(
            f.1 > 5 && t.1 > 5,
            "point {k}: {} and {} particles",
            f.1,
            t.1
        );
        let (vf, vt) = (f.0 / f.1 as f64, t.0 / t.1 as f64);
        assert!(
            (vf.abs() - 0.1).abs() < 1e-12,
            "point {k}, 3 r deep: {vf} m/s downhill, expected 0.1"
        );
        assert!(
            vt * vf < 0.0 && (vt.abs() - 0.015).abs() < 0.0015,
            "point {k}, 10 r deep: {vt} m/s downhill, expected 0.015 uphill (flow {vf})"
        );
    }
}

#[test]
fn lacey_index_of_segregated_and_random_beds() {
    let r = 0.0015;
    let (lo, hi) = (V3::new(-0.03, -0.015, 0.0), V3::new(0.03, 0.015, 0.03));
    let seg = lattice(lo, hi, r, |x| Some(if x.x > 0.0 { 1 } else { 0 }));
    let m = dembal::cases::vblender::lacey(&seg).unwrap();
    assert!(m < 0.15, "segregated bed: Lacey {m}");
    // Pseudo-random colours (a hash of the position).
    let mix = lattice(lo, hi, r, |x| {
        let h = ((x.x * 1e5) as i64 * 73856093)
            ^ ((x.y * 1e5) as i64 * 19349663)
            ^ ((x.z * 1e5) as i64 * 83492791);
        Some((h.rem_euclid(2)) as u16)
    });
    let m = dembal::cases::vblender::lacey(&mix).unwrap();
    assert!(m > 0.8, "random bed: Lacey {m}");
}

#[test]
fn beverloo_slot_rate() {
    // The small silo's outlet: w = 0.04 m, d = 5.833 mm, thickness 0.03 m, rho_b = 0.6 x 600.
    // By hand from W = C rho_b sqrt(g) (w - k d)^(3/2) T with the published constants
    // C = 1.03 (Mankoc et al. 2007) and k = 1.5 (Beverloo et al. 1961), not the code's:
    // sqrt(9.81) = 3.132092, w - k d = 0.0312505 m, its 3/2 power 5.524404e-3,
    // W = 1.03 * 360 * 3.132092 * 5.524404e-3 * 0.03 = 0.1924779 kg/s.
    let w = dembal::cases::silo::beverloo_slot(360.0, 9.81, 0.04, 0.005833, 0.03);
    close("Beverloo slot rate", 0.1924779, w, 1e-6);
    assert!((w - 0.19).abs() < 0.01);
}

#[test]
fn case_presets_are_valid_scenes() {
    // The six presets of the drum, silo and V-blender resolve (walls, time step under the
    // stability limit, [balance] keys), each with its case metrics.
    use dembal::cases::CaseKind;
    use dembal::config::scene::load_scene;
    for (name, case) in [
        ("drum", CaseKind::Drum),
        ("drum-small", CaseKind::Drum),
        ("silo", CaseKind::Silo),
        ("silo-small", CaseKind::Silo),
        ("vblender", CaseKind::Vblender),
        ("vblender-small", CaseKind::Vblender),
    ] {
        let path = format!(
            "{}/experiments/scenes/{name}.toml",
            env!("CARGO_MANIFEST_DIR")
        );
        let sc = load_scene(std::path::Path::new(&path), &[]).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(sc.case, case, "{name}");
        assert!(!sc.phys.walls.is_empty(), "{name}");
    }
}

#[test]
fn paper_scale_presets_keep_the_papers_particles() {
    // The scenes traced for the paper-scale studies (results/paper-scale/README.md) resolve,
    // with the paper's particle diameters (cases.md Table 1), the planned particle counts, and
    // background cells coarser than the neighbour cutoff.
    use dembal::cases::CaseKind;
    use dembal::config::scene::load_scene;
    for (name, case, d, n) in [
        ("drum-28k", CaseKind::Drum, 0.003, 28_260),
        ("silo-20k", CaseKind::Silo, 0.005833, 20_000),
        ("vblender-20k", CaseKind::Vblender, 0.00189, 20_000),
    ] {
        let path = format!(
            "{}/experiments/scenes/{name}.toml",
            env!("CARGO_MANIFEST_DIR")
        );
        let sc = load_scene(std::path::Path::new(&path), &[]).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(sc.case, case, "{name}");
        let count: usize = sc.insertion.iter().map(|p| p.count).sum();
        assert_eq!(count, n, "{name}");
        assert!(
            sc.insertion.iter().all(|p| p.radius == (d / 2.0, d / 2.0)),
            "{name}"
        );
        let cutoff = 2.0 * sc.phys.max_radius + sc.phys.skin;
        assert!(sc.balance.cell_size > 1.5 * cutoff, "{name}");
    }
}

#[test]
fn a_particle_leaving_a_decomposed_run_is_removed_and_counted() {
    // Two ranks; one of three particles falls past the floor's edge out of the domain: the run
    // finishes with two particles and reports one removed.
    let parts = particle(V3::new(0.0, 0.0, 0.002), V3::zeros(), V3::zeros())
        + &particle(V3::new(0.01, 0.0, 0.002), V3::zeros(), V3::zeros())
        + &particle(V3::new(0.08, 0.0, 0.01), V3::zeros(), V3::zeros());
    let text = scene(RECT_FLOOR, &parts, 5e-6, -G, 0.5, 0.3)
        .key("end_time", 0.3)
        .table(Table::new("[balance]").key("ranks", 2))
        .toml();
    let path = std::env::temp_dir().join(format!("dembal-fall-{}.toml", std::process::id()));
    std::fs::write(&path, text).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dembal"))
        .args(["sim", path.to_str().unwrap(), "--json", "-q"])
        .output()
        .unwrap();
    let _ = std::fs::remove_file(&path);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["particles"], 2);
    assert_eq!(v["removed_particles"], 1);
}
