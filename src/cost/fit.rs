//! Fitting the cost model to measurements and checking its predictions.
//!
//! `fit` solves, per stage, a non-negative least-squares problem of the stage's measured
//! seconds on its allowed features; `fit_balance` does the same for the balancing terms.
//! `evaluate` and `evaluate_balance` compute the same figures for a model on samples it was not
//! fitted on: a cost model is only worth using where it predicts.
//!
//! Rows are weighted by the inverse of their measured seconds, so the fit minimises relative
//! errors: CPU-time noise on a shared machine is multiplicative, the report judges relative
//! errors, and an unweighted fit would let the largest ranks decide every coefficient (the step
//! constant would be whatever the big ranks' rounding leaves over).

use crate::util::Choice;
use std::collections::BTreeMap;
use std::fmt;

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use super::counts::{Feature, Sample, Stage};
use super::model::{BalanceModel, CostModel, PartitionCost, StageModels};
use super::nnls::nnls_scaled;

/// Why samples cannot be fitted or evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    #[error("no samples")]
    NoSamples,
    #[error(
        "sample {index} (group `{group}`): {what} is {value}; counts and seconds must be finite and >= 0"
    )]
    BadValue {
        index: usize,
        group: String,
        what: String,
        value: f64,
    },
}

/// How well a model explains one stage.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StageFit {
    pub stage: Stage,
    /// Coefficient of determination of the stage's seconds over the samples (None when the
    /// measured seconds do not vary). Below zero on held-out data means worse than the mean.
    pub r2: Option<f64>,
    /// Measured and modelled seconds of the stage, summed over the samples.
    pub measured_s: f64,
    pub predicted_s: f64,
}

/// Relative errors of the modelled per-rank step time (the sum of the stages) in one group.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GroupFit {
    pub group: String,
    pub samples: usize,
    /// Median and 90th percentile of |pred - meas| / meas over the group's samples with
    /// measured time above zero (None when there is none).
    pub median: Option<f64>,
    pub p90: Option<f64>,
    /// (sum pred - sum meas) / sum meas: the signed error of the group's total time, the
    /// figure a modelled parallel time inherits.
    pub sum_error: Option<f64>,
}

/// The fit figures: per stage R^2, per group the relative errors of the step time.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FitReport {
    pub samples: usize,
    /// One per stage, in `Stage::ALL` order.
    pub stages: Vec<StageFit>,
    /// One per group label, sorted by label.
    pub groups: Vec<GroupFit>,
    /// Every sample as one group.
    pub all: GroupFit,
}

/// One balancing event: the partitioner call, the migration and the rebuild that followed,
/// each with its measured seconds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BalanceSample {
    pub group: String,
    /// Partitioner registry name.
    pub partitioner: String,
    pub cells: f64,
    /// Part count k.
    pub parts: f64,
    pub partition_s: f64,
    /// Particles moved to another rank.
    pub migrants: f64,
    pub migration_s: f64,
    /// Particles rebuilt (owned plus ghosts, over all ranks).
    pub rebuilt: f64,
    pub rebuild_s: f64,
}

/// How well one balancing term is explained.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TermFit {
    /// `partition <name>`, `migration` or `rebuild`.
    pub term: String,
    pub samples: usize,
    pub r2: Option<f64>,
    /// Median |pred - meas| / meas over samples with measured time above zero.
    pub median: Option<f64>,
    /// Whether the model has figures for the term (a partitioner it never saw has none).
    pub modelled: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BalanceFitReport {
    /// Partitioners by name, then migration and rebuild.
    pub terms: Vec<TermFit>,
}

/// Fits the stage models to `samples` and reports the fit on those same samples.
pub fn fit(samples: &[Sample]) -> Result<(StageModels, FitReport), FitError> {
    check_samples(samples)?;
    let mut models = StageModels::default();
    for stage in Stage::ALL {
        let features = stage.features();
        let y: Vec<f64> = samples.iter().map(|s| s.seconds[stage]).collect();
        let columns: Vec<Vec<f64>> = features
            .iter()
            .map(|&f| samples.iter().map(|s| s.counts[f]).collect())
            .collect();
        let x = relative_nnls(&columns, &y);
        for (&f, &c) in features.iter().zip(&x) {
            // nnls returns finite, non-negative values for finite inputs.
            models[stage]
                .set(f, c)
                .expect("fitted coefficient is valid");
        }
    }
    let report = evaluate_stages(&models, samples)?;
    Ok((models, report))
}

/// The fit figures of `model` on `samples` (typically ones it was not fitted on).
pub fn evaluate(model: &CostModel, samples: &[Sample]) -> Result<FitReport, FitError> {
    evaluate_stages(&model.stages, samples)
}

fn evaluate_stages(models: &StageModels, samples: &[Sample]) -> Result<FitReport, FitError> {
    check_samples(samples)?;
    let stages = Stage::ALL
        .iter()
        .map(|&stage| {
            let meas: Vec<f64> = samples.iter().map(|s| s.seconds[stage]).collect();
            let pred: Vec<f64> = samples
                .iter()
                .map(|s| models[stage].cost(&s.counts))
                .collect();
            StageFit {
                stage,
                r2: r_squared(&meas, &pred),
                measured_s: meas.iter().sum(),
                predicted_s: pred.iter().sum(),
            }
        })
        .collect();
    let step: Vec<(f64, f64)> = samples
        .iter()
        .map(|s| {
            let pred = Stage::ALL
                .iter()
                .map(|&st| models[st].cost(&s.counts))
                .sum();
            (pred, s.seconds.total())
        })
        .collect();
    let mut by_group: BTreeMap<&str, Vec<(f64, f64)>> = BTreeMap::new();
    for (s, &pm) in samples.iter().zip(&step) {
        by_group.entry(&s.group).or_default().push(pm);
    }
    let groups = by_group
        .into_iter()
        .map(|(g, pm)| group_fit(g, &pm))
        .collect();
    Ok(FitReport {
        samples: samples.len(),
        stages,
        groups,
        all: group_fit("all", &step),
    })
}

/// Fits the balancing model: per partitioner `per_call + per_cell * cells * (1 + log_k *
/// log2 k)`, migration seconds per migrant, rebuild seconds per rebuilt particle.
pub fn fit_balance(
    samples: &[BalanceSample],
) -> Result<(BalanceModel, BalanceFitReport), FitError> {
    check_balance_samples(samples)?;
    let mut model = BalanceModel::default();
    for (name, rows) in by_partitioner(samples) {
        model
            .partition
            .insert(name.to_string(), fit_partition(&rows));
    }
    let migrants: Vec<f64> = samples.iter().map(|s| s.migrants).collect();
    let migration_s: Vec<f64> = samples.iter().map(|s| s.migration_s).collect();
    model.migration = relative_nnls(&[migrants], &migration_s)[0];
    let rebuilt: Vec<f64> = samples.iter().map(|s| s.rebuilt).collect();
    let rebuild_s: Vec<f64> = samples.iter().map(|s| s.rebuild_s).collect();
    model.rebuild = relative_nnls(&[rebuilt], &rebuild_s)[0];
    let report = evaluate_balance(&model, samples)?;
    Ok((model, report))
}

/// The balancing figures of `model` on `samples`.
pub fn evaluate_balance(
    model: &BalanceModel,
    samples: &[BalanceSample],
) -> Result<BalanceFitReport, FitError> {
    check_balance_samples(samples)?;
    let mut terms = Vec::new();
    for (name, rows) in by_partitioner(samples) {
        let term = format!("partition {name}");
        match model.partition.get(name) {
            Some(p) => {
                let pm: Vec<(f64, f64)> = rows
                    .iter()
                    .map(|s| (p.seconds(s.cells, s.parts), s.partition_s))
                    .collect();
                terms.push(term_fit(term, &pm));
            }
            None => terms.push(TermFit {
                term,
                samples: rows.len(),
                r2: None,
                median: None,
                modelled: false,
            }),
        }
    }
    let pm: Vec<(f64, f64)> = samples
        .iter()
        .map(|s| (model.migration_seconds(s.migrants), s.migration_s))
        .collect();
    terms.push(term_fit("migration".into(), &pm));
    let pm: Vec<(f64, f64)> = samples
        .iter()
        .map(|s| (model.rebuild_seconds(s.rebuilt), s.rebuild_s))
        .collect();
    terms.push(term_fit("rebuild".into(), &pm));
    Ok(BalanceFitReport { terms })
}

fn by_partitioner(samples: &[BalanceSample]) -> BTreeMap<&str, Vec<&BalanceSample>> {
    let mut m: BTreeMap<&str, Vec<&BalanceSample>> = BTreeMap::new();
    for s in samples {
        m.entry(&s.partitioner).or_default().push(s);
    }
    m
}

/// The partition model is linear in (1, cells, cells log2 k) with coefficients (per_call,
/// per_cell, per_cell log_k). When every call had the same k the last two columns are
/// proportional and k's effect cannot be told apart from the per-cell cost, so log_k stays 0.
/// When the fit puts everything on the log term (per_cell = 0), the formula cannot express it;
/// the fit is then redone with log_k = 1, i.e. on (1, cells (1 + log2 k)).
fn fit_partition(rows: &[&BalanceSample]) -> PartitionCost {
    let y: Vec<f64> = rows.iter().map(|s| s.partition_s).collect();
    let ones = vec![1.0; rows.len()];
    let cells: Vec<f64> = rows.iter().map(|s| s.cells).collect();
    let log2k = |s: &BalanceSample| if s.parts > 1.0 { s.parts.log2() } else { 0.0 };
    let first_k = rows[0].parts;
    let k_varies = rows.iter().any(|s| s.parts != first_k);
    if !k_varies {
        let x = relative_nnls(&[ones, cells], &y);
        return PartitionCost {
            per_call: x[0],
            per_cell: x[1],
            log_k: 0.0,
        };
    }
    let cells_log: Vec<f64> = rows.iter().map(|s| s.cells * log2k(s)).collect();
    let x = relative_nnls(&[ones.clone(), cells, cells_log], &y);
    if x[1] > 0.0 || x[2] == 0.0 {
        let log_k = if x[1] > 0.0 { x[2] / x[1] } else { 0.0 };
        return PartitionCost {
            per_call: x[0],
            per_cell: x[1],
            log_k,
        };
    }
    let combined: Vec<f64> = rows.iter().map(|s| s.cells * (1.0 + log2k(s))).collect();
    let x = relative_nnls(&[ones, combined], &y);
    PartitionCost {
        per_call: x[0],
        per_cell: x[1],
        log_k: 1.0,
    }
}

/// NNLS of `y` on the given columns with rows weighted by 1 / y (see the module doc). A row
/// measured at zero would get an infinite weight; weights are capped at 1000 times the median
/// row's, so such rows still pull the prediction towards zero without deciding the fit.
fn relative_nnls(columns: &[Vec<f64>], y: &[f64]) -> Vec<f64> {
    let m = y.len();
    let mut positive: Vec<f64> = y.iter().copied().filter(|&v| v > 0.0).collect();
    let floor = match quantile(&mut positive, 0.5) {
        Some(med) => 1e-3 * med,
        // Nothing was ever measured: any weights give the zero model.
        None => 1.0,
    };
    let w: Vec<f64> = y.iter().map(|&v| 1.0 / v.max(floor)).collect();
    let a = DMatrix::from_fn(m, columns.len(), |i, j| w[i] * columns[j][i]);
    let b = DVector::from_fn(m, |i, _| w[i] * y[i]);
    nnls_scaled(&a, &b).iter().copied().collect()
}

fn check_samples(samples: &[Sample]) -> Result<(), FitError> {
    if samples.is_empty() {
        return Err(FitError::NoSamples);
    }
    for (index, s) in samples.iter().enumerate() {
        let bad = |what: String, value: f64| FitError::BadValue {
            index,
            group: s.group.clone(),
            what,
            value,
        };
        for f in Feature::ALL {
            let v = s.counts[f];
            if !valid(v) {
                return Err(bad(format!("count `{f}`"), v));
            }
        }
        for st in Stage::ALL {
            let v = s.seconds[st];
            if !valid(v) {
                return Err(bad(format!("seconds of stage `{st}`"), v));
            }
        }
    }
    Ok(())
}

fn check_balance_samples(samples: &[BalanceSample]) -> Result<(), FitError> {
    if samples.is_empty() {
        return Err(FitError::NoSamples);
    }
    for (index, s) in samples.iter().enumerate() {
        let fields = [
            ("cells", s.cells),
            ("parts", s.parts),
            ("partition_s", s.partition_s),
            ("migrants", s.migrants),
            ("migration_s", s.migration_s),
            ("rebuilt", s.rebuilt),
            ("rebuild_s", s.rebuild_s),
        ];
        if let Some(&(what, value)) = fields.iter().find(|(_, v)| !valid(*v)) {
            return Err(FitError::BadValue {
                index,
                group: s.group.clone(),
                what: what.to_string(),
                value,
            });
        }
    }
    Ok(())
}

fn valid(v: f64) -> bool {
    v.is_finite() && v >= 0.0
}

/// 1 - SS_res / SS_tot; None when the measurements do not vary.
fn r_squared(meas: &[f64], pred: &[f64]) -> Option<f64> {
    let n = meas.len() as f64;
    let mean = meas.iter().sum::<f64>() / n;
    let ss_tot: f64 = meas.iter().map(|m| (m - mean) * (m - mean)).sum();
    let ss_res: f64 = meas.iter().zip(pred).map(|(m, p)| (m - p) * (m - p)).sum();
    (ss_tot > 0.0).then(|| 1.0 - ss_res / ss_tot)
}

/// Relative errors |pred - meas| / meas of the pairs (pred, meas) with meas above zero.
fn relative_errors(pm: &[(f64, f64)]) -> Vec<f64> {
    pm.iter()
        .filter(|(_, m)| *m > 0.0)
        .map(|(p, m)| (p - m).abs() / m)
        .collect()
}

fn group_fit(group: &str, pm: &[(f64, f64)]) -> GroupFit {
    let mut rel = relative_errors(pm);
    let sum_pred: f64 = pm.iter().map(|x| x.0).sum();
    let sum_meas: f64 = pm.iter().map(|x| x.1).sum();
    GroupFit {
        group: group.to_string(),
        samples: pm.len(),
        median: quantile(&mut rel, 0.5),
        p90: quantile(&mut rel, 0.9),
        sum_error: (sum_meas > 0.0).then(|| (sum_pred - sum_meas) / sum_meas),
    }
}

fn term_fit(term: String, pm: &[(f64, f64)]) -> TermFit {
    let (pred, meas): (Vec<f64>, Vec<f64>) = pm.iter().copied().unzip();
    let mut rel = relative_errors(pm);
    TermFit {
        term,
        samples: pm.len(),
        r2: r_squared(&meas, &pred),
        median: quantile(&mut rel, 0.5),
        modelled: true,
    }
}

/// The q-quantile with linear interpolation between order statistics (sorts `v`).
fn quantile(v: &mut [f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let pos = q * (v.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    Some(v[lo] + (v[hi] - v[lo]) * (pos - lo as f64))
}

fn opt(v: Option<f64>, f: impl Fn(f64) -> String) -> String {
    v.map(f).unwrap_or_else(|| "-".to_string())
}

fn percent(v: f64) -> String {
    format!("{:.1}%", 100.0 * v)
}

fn signed_percent(v: f64) -> String {
    format!("{:+.1}%", 100.0 * v)
}

impl fmt::Display for FitReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{} samples", self.samples)?;
        writeln!(
            f,
            "{:<10} {:>8} {:>12} {:>12}",
            "stage", "R^2", "measured s", "modelled s"
        )?;
        for s in &self.stages {
            writeln!(
                f,
                "{:<10} {:>8} {:>12.4e} {:>12.4e}",
                s.stage.name(),
                opt(s.r2, |v| format!("{v:.4}")),
                s.measured_s,
                s.predicted_s
            )?;
        }
        writeln!(f)?;
        let width = self
            .groups
            .iter()
            .map(|g| g.group.len())
            .chain([5])
            .max()
            .unwrap_or(5);
        writeln!(
            f,
            "{:<width$} {:>8} {:>8} {:>8} {:>8}",
            "group", "samples", "median", "p90", "sum"
        )?;
        for g in self.groups.iter().chain([&self.all]) {
            writeln!(
                f,
                "{:<width$} {:>8} {:>8} {:>8} {:>8}",
                g.group,
                g.samples,
                opt(g.median, percent),
                opt(g.p90, percent),
                opt(g.sum_error, signed_percent)
            )?;
        }
        Ok(())
    }
}

impl fmt::Display for BalanceFitReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let width = self
            .terms
            .iter()
            .map(|t| t.term.len())
            .chain([4])
            .max()
            .unwrap_or(4);
        writeln!(
            f,
            "{:<width$} {:>8} {:>8} {:>8}",
            "term", "samples", "R^2", "median"
        )?;
        for t in &self.terms {
            let r2 = if t.modelled {
                opt(t.r2, |v| format!("{v:.4}"))
            } else {
                "no model".to_string()
            };
            writeln!(
                f,
                "{:<width$} {:>8} {:>8} {:>8}",
                t.term,
                t.samples,
                r2,
                opt(t.median, percent)
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::cost::counts::{Counts, StageSeconds};
    use crate::util::Rng;

    /// Log-uniform in [lo, hi).
    fn log_uniform(rng: &mut Rng, lo: f64, hi: f64) -> f64 {
        (rng.uniform(lo.ln(), hi.ln())).exp()
    }

    pub(crate) fn known_model() -> CostModel {
        use Feature::*;
        let mut m = CostModel::default();
        let coef: [(Stage, &[(Feature, f64)]); 4] = [
            (Stage::Integrate, &[(Steps, 2e-6), (Owned, 3e-8)]),
            (
                Stage::Forces,
                &[
                    (Steps, 4e-6),
                    (Owned, 2e-8),
                    (PairChecks, 5e-9),
                    (Contacts, 6e-8),
                    (WallContacts, 1e-7),
                    (WallChecks, 1e-8),
                ],
            ),
            (
                Stage::Neighbour,
                &[(Steps, 1e-6), (Binned, 5e-8), (Listed, 2e-8)],
            ),
            (
                Stage::Exchange,
                &[
                    (Steps, 3e-6),
                    (Ghosts, 2e-8),
                    (Migrants, 5e-7),
                    (Peers, 2e-7),
                ],
            ),
        ];
        for (stage, cs) in coef {
            for &(f, c) in cs {
                m.stages[stage].set(f, c).unwrap();
            }
        }
        m
    }

    /// Synthetic ranks: 10 to 1e4 steps of 10 to 1e5 particles (counts from 10 to 1e9), each
    /// ratio drawn on its own so no two features are proportional; the model's seconds with
    /// `noise` relative uniform noise.
    pub(crate) fn synthetic(
        model: &CostModel,
        group: &str,
        n: usize,
        noise: f64,
        seed: u64,
    ) -> Vec<Sample> {
        let mut rng = Rng::new(seed);
        (0..n)
            .map(|_| {
                let steps = log_uniform(&mut rng, 10.0, 1e4).round();
                let owned = steps * log_uniform(&mut rng, 10.0, 1e5).round();
                let ghosts = owned * rng.uniform(0.05, 0.5);
                let binned = owned * rng.uniform(0.02, 0.2);
                let counts = Counts::from_pairs(&[
                    (Feature::Steps, steps),
                    (Feature::Owned, owned),
                    (Feature::Ghosts, ghosts),
                    (Feature::PairChecks, owned * rng.uniform(4.0, 12.0)),
                    (Feature::Contacts, owned * rng.uniform(1.0, 3.0)),
                    (Feature::WallContacts, owned * rng.uniform(0.0, 0.3)),
                    (Feature::Binned, binned),
                    (Feature::Listed, binned * rng.uniform(5.0, 10.0)),
                    (Feature::Bytes, ghosts * rng.uniform(100.0, 300.0)),
                    (Feature::Migrants, owned * rng.uniform(0.0, 0.01)),
                    (Feature::WallChecks, owned * rng.uniform(0.0, 2.0)),
                    (Feature::Peers, steps * rng.uniform(1.0, 26.0)),
                ]);
                let mut seconds = model.stage_costs(&counts);
                for v in seconds.0.iter_mut() {
                    *v *= 1.0 + rng.uniform(-noise, noise);
                }
                Sample {
                    group: group.to_string(),
                    counts,
                    seconds,
                }
            })
            .collect()
    }

    #[test]
    fn fit_recovers_known_coefficients_under_noise() {
        let truth = known_model();
        let mut samples = synthetic(&truth, "a", 200, 0.02, 1);
        samples.extend(synthetic(&truth, "b", 200, 0.02, 2));
        let (fitted, report) = fit(&samples).unwrap();
        for stage in Stage::ALL {
            for (f, want) in truth.stages[stage].coefficients() {
                let got = fitted[stage].get(f);
                let rel = (got - want).abs() / want;
                assert!(rel < 0.05, "{stage}.{f}: fitted {got:e}, true {want:e}");
            }
            let r2 = report.stages[stage.index()].r2.unwrap();
            assert!(r2 > 0.99, "{stage}: R^2 {r2}");
        }
        assert_eq!(report.samples, 400);
        assert_eq!(report.groups.len(), 2);
        assert!(report.all.median.unwrap() < 0.02, "{report}");
        assert!(report.all.sum_error.unwrap().abs() < 0.01, "{report}");
    }

    #[test]
    fn exact_data_gives_exact_coefficients_and_zero_stays_zero() {
        let mut truth = known_model();
        // A stage cost that does not depend on a feature: the fit must not invent one.
        truth.stages[Stage::Forces]
            .set(Feature::WallContacts, 0.0)
            .unwrap();
        let samples = synthetic(&truth, "exact", 60, 0.0, 5);
        let (fitted, report) = fit(&samples).unwrap();
        for stage in Stage::ALL {
            for (f, want) in truth.stages[stage].coefficients() {
                let got = fitted[stage].get(f);
                if want == 0.0 {
                    // Against a contact cost of 1e-7: zero to rounding.
                    assert!(got < 1e-13, "{stage}.{f}: {got:e} vs 0");
                } else {
                    assert!(
                        (got - want).abs() <= 1e-6 * want,
                        "{stage}.{f}: {got:e} vs {want:e}"
                    );
                }
            }
        }
        assert!(report.all.p90.unwrap() < 1e-6);
    }

    #[test]
    fn evaluate_on_held_out_data_is_close_and_on_another_model_is_not() {
        let truth = known_model();
        let mut train = synthetic(&truth, "scene-a", 150, 0.02, 10);
        train.extend(synthetic(&truth, "scene-b", 150, 0.02, 11));
        let (stages, _) = fit(&train).unwrap();
        let model = CostModel {
            stages,
            ..Default::default()
        };

        let held_out = synthetic(&truth, "scene-c", 200, 0.02, 12);
        let good = evaluate(&model, &held_out).unwrap();
        assert_eq!(good.groups.len(), 1);
        let g = &good.groups[0];
        assert!(g.median.unwrap() < 0.02, "{good}");
        assert!(g.p90.unwrap() < 0.04, "{good}");
        assert!(g.sum_error.unwrap().abs() < 0.01, "{good}");

        // Another machine: contacts three times dearer, particles cheaper to integrate.
        let mut other = truth.clone();
        other.stages[Stage::Forces]
            .set(Feature::Contacts, 18e-8)
            .unwrap();
        other.stages[Stage::Integrate]
            .set(Feature::Owned, 1e-8)
            .unwrap();
        let foreign = synthetic(&other, "scene-d", 200, 0.02, 13);
        let bad = evaluate(&model, &foreign).unwrap();
        let g = &bad.groups[0];
        assert!(g.median.unwrap() > 0.2, "{bad}");
        assert!(g.sum_error.unwrap().abs() > 0.2, "{bad}");
        assert!(bad.stages[Stage::Forces.index()].r2.unwrap() < 0.9, "{bad}");
    }

    #[test]
    fn report_prints_a_table_per_stage_and_group() {
        let truth = known_model();
        let mut samples = synthetic(&truth, "drum/r4", 20, 0.02, 3);
        samples.extend(synthetic(&truth, "silo/r2", 20, 0.02, 4));
        let (_, report) = fit(&samples).unwrap();
        let text = report.to_string();
        for needle in [
            "integrate",
            "forces",
            "neighbour",
            "exchange",
            "drum/r4",
            "silo/r2",
            "all",
            "R^2",
            "median",
            "p90",
        ] {
            assert!(text.contains(needle), "{needle} missing:\n{text}");
        }
    }

    #[test]
    fn bad_samples_are_refused() {
        assert_eq!(fit(&[]).unwrap_err(), FitError::NoSamples);
        let mut s = synthetic(&known_model(), "g", 3, 0.0, 1);
        s[1].counts[Feature::Bytes] = f64::NAN;
        let e = fit(&s).unwrap_err().to_string();
        assert!(e.contains("sample 1") && e.contains("bytes"), "{e}");
        let mut s = synthetic(&known_model(), "g", 3, 0.0, 1);
        s[2].seconds = StageSeconds([0.0, -1.0, 0.0, 0.0]);
        let e = evaluate(&known_model(), &s).unwrap_err().to_string();
        assert!(e.contains("sample 2") && e.contains("forces"), "{e}");
    }

    fn balance_truth() -> BalanceModel {
        let mut b = BalanceModel {
            migration: 2e-7,
            rebuild: 5e-7,
            ..Default::default()
        };
        b.partition.insert(
            "sfc-morton".into(),
            PartitionCost {
                per_call: 1e-4,
                per_cell: 2e-8,
                log_k: 0.0,
            },
        );
        b.partition.insert(
            "metis-kway".into(),
            PartitionCost {
                per_call: 5e-4,
                per_cell: 1e-7,
                log_k: 0.5,
            },
        );
        b
    }

    fn balance_samples(
        model: &BalanceModel,
        n: usize,
        noise: f64,
        seed: u64,
    ) -> Vec<BalanceSample> {
        let mut rng = Rng::new(seed);
        let names: Vec<&String> = model.partition.keys().collect();
        (0..n)
            .map(|i| {
                let name = names[i % names.len()];
                let cells = log_uniform(&mut rng, 1e2, 1e6).round();
                let parts = [2.0, 4.0, 8.0, 16.0, 64.0][(rng.next_u64() % 5) as usize];
                let migrants = log_uniform(&mut rng, 10.0, 1e5).round();
                let rebuilt = log_uniform(&mut rng, 1e3, 1e6).round();
                let mut noisy = |v: f64| v * (1.0 + rng.uniform(-noise, noise));
                BalanceSample {
                    group: "g".into(),
                    partitioner: name.clone(),
                    cells,
                    parts,
                    partition_s: noisy(model.partition[name].seconds(cells, parts)),
                    migrants,
                    migration_s: noisy(model.migration_seconds(migrants)),
                    rebuilt,
                    rebuild_s: noisy(model.rebuild_seconds(rebuilt)),
                }
            })
            .collect()
    }

    #[test]
    fn balance_fit_recovers_known_coefficients() {
        let truth = balance_truth();
        let samples = balance_samples(&truth, 300, 0.02, 21);
        let (fitted, report) = fit_balance(&samples).unwrap();
        let close = |got: f64, want: f64, what: &str| {
            assert!(
                (got - want).abs() <= 0.05 * want,
                "{what}: fitted {got:e}, true {want:e}"
            );
        };
        close(fitted.migration, truth.migration, "migration");
        close(fitted.rebuild, truth.rebuild, "rebuild");
        for (name, want) in &truth.partition {
            let got = fitted.partition[name];
            close(got.per_call, want.per_call, &format!("{name}.per_call"));
            close(got.per_cell, want.per_cell, &format!("{name}.per_cell"));
            assert!(
                (got.log_k - want.log_k).abs() < 0.05,
                "{name}.log_k: {}",
                got.log_k
            );
        }
        assert_eq!(report.terms.len(), 4);
        for t in &report.terms {
            assert!(t.r2.unwrap() > 0.99, "{report}");
            assert!(t.median.unwrap() < 0.02, "{report}");
        }
        let text = report.to_string();
        assert!(
            text.contains("partition sfc-morton") && text.contains("rebuild"),
            "{text}"
        );

        // A partitioner the model never saw is reported, not guessed.
        let mut unseen = samples.clone();
        unseen[0].partitioner = "rcb".into();
        let report = evaluate_balance(&fitted, &unseen).unwrap();
        let rcb = report
            .terms
            .iter()
            .find(|t| t.term == "partition rcb")
            .unwrap();
        assert!(!rcb.modelled && rcb.r2.is_none());
    }

    #[test]
    fn a_partitioner_seen_at_one_part_count_gets_no_log_term() {
        let truth = balance_truth();
        let mut samples = balance_samples(&truth, 100, 0.0, 8);
        for s in &mut samples {
            s.parts = 8.0;
            s.partition_s = truth.partition[&s.partitioner].seconds(s.cells, 8.0);
        }
        let (fitted, _) = fit_balance(&samples).unwrap();
        let kway = fitted.partition["metis-kway"];
        assert_eq!(kway.log_k, 0.0);
        // The per-cell cost absorbs the log factor of the one k seen: 1e-7 * (1 + 0.5 * 3).
        assert!((kway.per_cell - 2.5e-7).abs() < 1e-12, "{kway:?}");
    }

    #[test]
    fn quantiles_interpolate() {
        let mut v = vec![4.0, 1.0, 3.0, 2.0];
        assert_eq!(quantile(&mut v, 0.5), Some(2.5));
        assert_eq!(quantile(&mut v, 0.0), Some(1.0));
        assert_eq!(quantile(&mut v, 1.0), Some(4.0));
        assert_eq!(quantile(&mut [], 0.5), None);
    }
}
