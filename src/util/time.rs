//! Simulated time to steps: one rule for every conversion (run length, sampling and output
//! cadences, balancing times, insertion batch times).

/// The number of whole steps of `dt` that cover `t`: the first step at or after `t`. A
/// quotient within a millionth of a step of a whole number counts as that number, so `0.1 /
/// 1e-6` is 100 000 steps whichever way the division rounds; anything further above goes up
/// to the next step (an event at `t` never fires before `t`, a run covers its whole end time).
/// Negative and NaN times give 0.
pub fn steps_in(t: f64, dt: f64) -> u64 {
    let x = t / dt;
    if x.is_nan() || x <= 0.0 {
        return 0;
    }
    let r = x.round();
    let n = if (x - r).abs() <= 1e-6 { r } else { x.ceil() };
    if n >= u64::MAX as f64 {
        u64::MAX
    } else {
        n as u64
    }
}

#[cfg(test)]
mod tests {
    use super::steps_in;

    #[test]
    fn whole_multiples_are_exact_whichever_way_the_division_rounds() {
        assert_eq!(steps_in(0.1, 1e-6), 100_000);
        assert_eq!(steps_in(0.3, 0.1), 3); // 0.3 / 0.1 = 2.9999999999999996
        assert_eq!(steps_in(0.7, 0.1), 7); // 7.000000000000001
        assert_eq!(steps_in(2.5, 1e-5), 250_000);
    }

    #[test]
    fn a_time_between_steps_goes_to_the_next_step() {
        assert_eq!(steps_in(0.25, 0.1), 3);
        assert_eq!(steps_in(1.0 + 1e-4, 1.0), 2);
        assert_eq!(steps_in(1.0 - 1e-4, 1.0), 1);
        // Within a millionth of a step: on the step.
        assert_eq!(steps_in(1.0 + 1e-7, 1.0), 1);
        assert_eq!(steps_in(1.0 - 1e-7, 1.0), 1);
    }

    #[test]
    fn nothing_before_zero() {
        assert_eq!(steps_in(0.0, 1e-6), 0);
        assert_eq!(steps_in(-1.0, 1e-6), 0);
        assert_eq!(steps_in(f64::NAN, 1e-6), 0);
        assert_eq!(steps_in(1e300, 1e-300), u64::MAX);
    }
}
