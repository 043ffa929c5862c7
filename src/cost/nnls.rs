//! Non-negative least squares: min |A x - b| subject to x >= 0, by the Lawson-Hanson active-set
//! method (Lawson & Hanson, "Solving Least Squares Problems", 1974, ch. 23). A cost per unit of
//! work cannot be negative; an unconstrained fit would happily trade a negative step constant
//! against an inflated per-particle cost when the two are correlated, and then predict negative
//! seconds for small ranks.
//!
//! The passive-set subproblems are solved by SVD, so nearly collinear columns (pair checks and
//! contacts grow together) give the minimum-norm solution instead of garbage. Callers with
//! columns of very different magnitudes use `nnls_scaled`.

use nalgebra::{DMatrix, DVector};

/// Solves min |A x - b| over x >= 0. Deterministic; at most `3 n + 10` outer iterations (the
/// method terminates in exact arithmetic, the bound only stops a loop caused by rounding).
pub fn nnls(a: &DMatrix<f64>, b: &DVector<f64>) -> DVector<f64> {
    let (m, n) = a.shape();
    assert_eq!(b.len(), m, "nnls: b has {} rows, A has {m}", b.len());
    let mut x = DVector::zeros(n);
    if n == 0 || m == 0 {
        return x;
    }
    // The tolerance of the dual test, as in the reference implementation: gradients smaller
    // than this are rounding, not a reason to free a variable.
    let norm1 = (0..n)
        .map(|j| a.column(j).iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    let tol = 10.0 * f64::EPSILON * norm1 * m.max(n) as f64;
    let mut passive = vec![false; n];
    for _ in 0..3 * n + 10 {
        // The dual: the negative gradient of the objective, w = A^T (b - A x).
        let w = a.tr_mul(&(b - a * &x));
        let Some(j) = (0..n)
            .filter(|&j| !passive[j] && w[j] > tol)
            .max_by(|&p, &q| w[p].total_cmp(&w[q]))
        else {
            break;
        };
        passive[j] = true;
        let mut s = passive_lstsq(a, b, &passive);
        if s[j] <= 0.0 {
            // Cannot happen in exact arithmetic (w_j > 0 means moving x_j up lowers the
            // residual); here it is rounding, and the current x is optimal to working precision.
            passive[j] = false;
            break;
        }
        // Inner loop: step back towards x until the passive solution is feasible, dropping the
        // variables that hit zero. Each pass frees at least one variable, so n passes suffice.
        for _ in 0..=n {
            if (0..n).all(|i| !passive[i] || s[i] > 0.0) {
                break;
            }
            let (k, alpha) = (0..n)
                .filter(|&i| passive[i] && s[i] <= 0.0)
                .map(|i| (i, x[i] / (x[i] - s[i])))
                .fold((usize::MAX, f64::INFINITY), |best, c| {
                    if c.1 < best.1 {
                        c
                    } else {
                        best
                    }
                });
            x += (&s - &x) * alpha;
            // The variable that set the step lands on zero; rounding must not keep it alive.
            x[k] = 0.0;
            for i in 0..n {
                if passive[i] && x[i] <= 0.0 {
                    passive[i] = false;
                    x[i] = 0.0;
                }
            }
            s = passive_lstsq(a, b, &passive);
        }
        x = s;
        for v in x.iter_mut() {
            if *v < 0.0 {
                *v = 0.0;
            }
        }
    }
    x
}

/// NNLS after scaling every column of A to unit length, then scaling the solution back. Counts
/// span 1 to 1e9, and unscaled columns would make the dual test and the SVD cut-off compare
/// numbers of unrelated units. Scaling by a positive factor keeps the sign constraint. An
/// all-zero column (a feature no sample exercised) gets coefficient zero.
pub fn nnls_scaled(a: &DMatrix<f64>, b: &DVector<f64>) -> DVector<f64> {
    let n = a.ncols();
    let norms: Vec<f64> = (0..n).map(|j| a.column(j).norm()).collect();
    let mut scaled = a.clone();
    for (j, &s) in norms.iter().enumerate() {
        if s > 0.0 {
            scaled.column_mut(j).scale_mut(1.0 / s);
        }
    }
    let y = nnls(&scaled, b);
    DVector::from_iterator(
        n,
        (0..n).map(|j| if norms[j] > 0.0 { y[j] / norms[j] } else { 0.0 }),
    )
}

/// Unconstrained least squares on the passive columns (zero elsewhere).
fn passive_lstsq(a: &DMatrix<f64>, b: &DVector<f64>, passive: &[bool]) -> DVector<f64> {
    let cols: Vec<usize> = (0..passive.len()).filter(|&j| passive[j]).collect();
    let mut out = DVector::zeros(passive.len());
    if cols.is_empty() {
        return out;
    }
    let sub = a.select_columns(&cols);
    let svd = sub.svd(true, true);
    let cutoff = svd.singular_values.max() * f64::EPSILON * a.nrows().max(cols.len()) as f64;
    if let Ok(z) = svd.solve(b, cutoff) {
        for (k, &j) in cols.iter().enumerate() {
            out[j] = z[k];
        }
    }
    out
}

/// Unconstrained least squares over all columns (for tests and diagnostics).
#[cfg(test)]
pub(crate) fn lstsq(a: &DMatrix<f64>, b: &DVector<f64>) -> DVector<f64> {
    passive_lstsq(a, b, &vec![true; a.ncols()])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::Rng;

    fn random_problem(rng: &mut Rng, m: usize, n: usize) -> (DMatrix<f64>, DVector<f64>) {
        let a = DMatrix::from_fn(m, n, |_, _| rng.uniform(-1.0, 1.0));
        let b = DVector::from_fn(m, |_, _| rng.uniform(-1.0, 1.0));
        (a, b)
    }

    /// The optimum over x >= 0 is the unconstrained least-squares solution on its support, so
    /// the best feasible one over all supports is the answer.
    fn brute_force(a: &DMatrix<f64>, b: &DVector<f64>) -> DVector<f64> {
        let n = a.ncols();
        let mut best = DVector::zeros(n);
        let mut best_r = b.norm();
        for mask in 1u32..(1 << n) {
            let passive: Vec<bool> = (0..n).map(|j| mask & (1 << j) != 0).collect();
            let s = passive_lstsq(a, b, &passive);
            if (0..n).any(|j| passive[j] && s[j] < 0.0) {
                continue;
            }
            let r = (b - a * &s).norm();
            if r < best_r {
                best_r = r;
                best = s;
            }
        }
        best
    }

    #[test]
    fn nnls_matches_brute_force_over_active_sets() {
        let mut rng = Rng::new(7);
        for case in 0..300 {
            let n = 3 + case % 3;
            let m = n + 2 + case % 7;
            let (a, b) = random_problem(&mut rng, m, n);
            let x = nnls(&a, &b);
            let want = brute_force(&a, &b);
            assert!(x.iter().all(|&v| v >= 0.0), "case {case}: {x}");
            let (r, r_want) = ((&b - &a * &x).norm(), (&b - &a * &want).norm());
            assert!(
                r <= r_want * (1.0 + 1e-10) + 1e-12,
                "case {case}: residual {r} > brute force {r_want}"
            );
            assert!((&x - &want).amax() < 1e-8, "case {case}: {x} vs {want}");
        }
    }

    #[test]
    fn a_negative_unconstrained_coefficient_becomes_zero() {
        let mut rng = Rng::new(11);
        let a = DMatrix::from_fn(30, 3, |_, _| rng.uniform(0.0, 1.0));
        let b = &a * DVector::from_column_slice(&[2.0, -1.5, 1.0]);
        let free = lstsq(&a, &b);
        assert!(free[1] < -1.0, "the unconstrained fit is negative: {free}");
        let x = nnls(&a, &b);
        assert_eq!(x[1], 0.0);
        assert!(x[0] > 0.0 && x[2] >= 0.0, "{x}");
        // KKT: zero gradient on the support, a non-negative dual off it.
        let w = a.tr_mul(&(&b - &a * &x));
        assert!(w[0].abs() < 1e-9 && w[1] < 0.0, "{w}");
        if x[2] > 0.0 {
            assert!(w[2].abs() < 1e-9, "{w}");
        }
    }

    #[test]
    fn scaling_handles_columns_of_very_different_sizes_and_zero_columns() {
        let mut rng = Rng::new(3);
        let m = 40;
        let scales = [1.0, 1e3, 1e6, 1e9, 0.0];
        let a = DMatrix::from_fn(m, 5, |_, j| scales[j] * rng.uniform(0.5, 2.0));
        let coef = [3e-6, 2e-8, 4e-11, 5e-14, 0.0];
        let b = &a * DVector::from_column_slice(&coef);
        let x = nnls_scaled(&a, &b);
        for j in 0..4 {
            assert!(((x[j] - coef[j]) / coef[j]).abs() < 1e-8, "{j}: {x}");
        }
        assert_eq!(x[4], 0.0);
    }

    #[test]
    fn empty_and_all_negative_problems_give_zero() {
        let a = DMatrix::from_fn(5, 2, |i, j| (i + j + 1) as f64);
        let b = -(&a * DVector::from_column_slice(&[1.0, 1.0]));
        assert_eq!(nnls(&a, &b), DVector::zeros(2));
        assert_eq!(
            nnls(&DMatrix::zeros(0, 0), &DVector::zeros(0)),
            DVector::<f64>::zeros(0)
        );
    }
}
