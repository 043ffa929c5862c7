//! The time-step formulas of dem/stability.rs against numbers computed outside the code: the
//! Rayleigh time from its textbook formula by hand (the figures written here), and the Hertz
//! contact duration, peak overlap and peak force from a direct integration of the Hertz
//! equation of motion, which knows none of the closed forms.

use dembal::dem::stability::{hertz_duration, hertz_max_force, hertz_max_overlap, rayleigh_time};

fn close(what: &str, expected: f64, got: f64, rel: f64) {
    assert!(
        ((got - expected) / expected).abs() <= rel,
        "{what}: expected {expected:e}, got {got:e} (relative tolerance {rel:e})"
    );
}

#[test]
fn rayleigh_time_matches_the_textbook_formula_computed_by_hand() {
    // T_R = pi R sqrt(rho / G) / (0.1631 nu + 0.8766), G = Y / (2 (1 + nu)) (Li, Xu &
    // Thornton 2005, Powder Technology 160; Thornton's Rayleigh wave speed fit). By hand:
    // glass-like, R = 1 mm, rho = 2500, Y = 1e8, nu = 0.3: G = 3.846154e7 Pa,
    // sqrt(rho / G) = 8.062258e-3 s/m, pi R sqrt(..) = 2.532849e-5 s, denominator 0.92553:
    // T_R = 2.736630e-5 s.
    close(
        "Rayleigh time, glass",
        2.736630e-5,
        rayleigh_time(1e-3, 2500.0, 1e8, 0.3),
        1e-6,
    );
    // Steel, R = 1 mm, rho = 7800, Y = 1e11, nu = 0.3: G = 3.846154e10 Pa, T_R = 1.528598e-6 s.
    close(
        "Rayleigh time, steel",
        1.528598e-6,
        rayleigh_time(1e-3, 7800.0, 1e11, 0.3),
        1e-6,
    );
}

/// Integrates m* x'' = -(4/3) Y* sqrt(R*) x^(3/2) from x = 0 at closing speed `v` (velocity
/// Verlet, `n` steps across the estimate `t_guess`) until the overlap is gone: the contact's
/// duration, its peak overlap and peak force.
fn integrate_hertz(m: f64, r: f64, y: f64, v: f64, t_guess: f64, n: u64) -> (f64, f64, f64) {
    let k = 4.0 / 3.0 * y * r.sqrt();
    let h = t_guess / n as f64;
    let (mut x, mut u, mut a, mut t) = (0.0f64, v, 0.0f64, 0.0f64);
    let (mut x_max, mut f_max) = (0.0f64, 0.0f64);
    loop {
        let x_new = x + u * h + 0.5 * a * h * h;
        let f = k * x_new.max(0.0).powf(1.5);
        let a_new = -f / m;
        u += 0.5 * (a + a_new) * h;
        if x_new < 0.0 {
            // The crossing of zero, interpolated within the step.
            return (t + h * x / (x - x_new), x_max, f_max);
        }
        (x, a, t) = (x_new, a_new, t + h);
        x_max = x_max.max(x);
        f_max = f_max.max(f);
        assert!(t < 10.0 * t_guess, "the contact never ended");
    }
}

#[test]
fn hertz_duration_overlap_and_force_match_a_direct_integration() {
    // Two glass spheres of R = 1 mm closing at 1 m/s: m* = m / 2, R* = R / 2,
    // Y* = Y / (2 (1 - nu^2)) = 5.494505e7 Pa.
    let (r, rho, y, nu) = (1e-3, 2500.0, 1e8, 0.3);
    let m = rho * 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    let (m_eff, r_eff, y_eff) = (0.5 * m, 0.5 * r, y / (2.0 * (1.0 - nu * nu)));
    for v in [0.1, 1.0, 10.0] {
        let t_c = hertz_duration(m_eff, r_eff, y_eff, v);
        let (t, x_max, f_max) = integrate_hertz(m_eff, r_eff, y_eff, v, t_c, 200_000);
        // 2.8666 is the closed form's constant rounded (the integral gives 2.8683): 0.1 %.
        close("Hertz duration", t, t_c, 1e-3);
        close(
            "Hertz peak overlap",
            x_max,
            hertz_max_overlap(m_eff, r_eff, y_eff, v),
            1e-6,
        );
        close(
            "Hertz peak force",
            f_max,
            hertz_max_force(m_eff, r_eff, y_eff, v),
            1e-5,
        );
    }
    // And the by-hand figure at 1 m/s: t_c = 2.8666 (m*^2 / (R* Y*^2 v))^(1/5) with
    // m* = 5.235988e-6 kg: 8.113367e-5 s (Johnson 1985, Contact Mechanics, section 11.4).
    close(
        "Hertz duration by hand",
        8.113367e-5,
        hertz_duration(m_eff, r_eff, y_eff, 1.0),
        1e-6,
    );
}
