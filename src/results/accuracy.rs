//! Speed against error: for experiments whose runs table has runs of matrix `reference`.
//!
//! Per `case`, the reference is the mean over the runs of matrix "reference" of that case
//! (its repeats: different seeds). Their spread, the largest relative deviation of a repeat
//! from that mean, is the case's error floor: a granular flow is chaotic, so any change (a
//! seed, a step size) gives a different but equally valid state, and errors below the floor
//! do not rank runs. Its reference quantities (runs-table columns; a column the table does
//! not have is skipped) are [`quantities`] of the case: packing: core solid fraction and
//! coordination number; drum: repose angle and flowing-layer velocity; silo: mass flow rate;
//! V-blender: Lacey index. The overlaps `metric_mean_overlap_over_d` and
//! `metric_max_overlap_over_d` are reported for every case, not part of the error.
//!
//! Every other run of the case (repeats of one configuration, same `config_id`, averaged) gets
//! the relative error |q - q_ref| / |q_ref| of each quantity, its error = the largest of them,
//! its speed = simulated_time / wall_s (simulated seconds per wall second) and
//! particle_steps_per_s. The Pareto front: runs no other run dominates (dominating = at least
//! as fast and at most as wrong, and better in one of the two). The recommendation: the
//! fastest run with an error under [`ERROR_LIMIT`].

use super::columns as c;
use super::figure_list::{Figures, FIGURES_DIR};
use super::format::{self, markdown_table, percent, slug, Digits};
use super::frame::{
    first_run, is_numeric, mean_std, num, num_or_none, param_columns, text, text_or,
};
use super::plots::{self, Labels, LineOptions};
use polars::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// The error a recommended run must stay under (relative, 5 %).
pub const ERROR_LIMIT: f64 = 0.05;

/// The matrix name of the reference runs.
pub const REFERENCE: &str = "reference";

/// The overlap columns reported for every case (not part of the error).
pub const OVERLAPS: [&str; 2] = [c::METRIC_MEAN_OVERLAP_OVER_D, c::METRIC_MAX_OVERLAP_OVER_D];

/// The reference quantities of a case (runs-table columns).
pub fn quantities(case: &str) -> &'static [&'static str] {
    match case {
        "packing" => &[c::METRIC_CORE_SOLID_FRACTION, c::METRIC_COORDINATION_NUMBER],
        // The steady-state means over the second half of the run (cases/drum.rs): a single
        // snapshot's angle scatters by a degree or two with the surface's avalanches.
        "drum" => &[
            c::METRIC_REPOSE_ANGLE_STEADY_DEG,
            c::METRIC_FLOWING_LAYER_VELOCITY_STEADY_M_S,
        ],
        "silo" => &[c::METRIC_MASS_FLOW_RATE_KG_S],
        "vblender" => &[c::METRIC_LACEY_MIXING_INDEX],
        _ => &[],
    }
}

/// One configuration of a case measured against the reference.
#[derive(Clone, Debug, PartialEq)]
pub struct RunAccuracy {
    /// `config_id` (or `run_id` without it).
    pub id: String,
    pub repeats: usize,
    /// The case's varying parameter columns and their values.
    pub params: Vec<(String, String)>,
    /// Simulated seconds per wall second (mean over repeats).
    pub speed: f64,
    pub particle_steps_per_s: f64,
    /// Relative error per quantity (None: missing value or zero reference).
    pub errors: Vec<(String, Option<f64>)>,
    /// The largest relative error (NaN when no quantity could be compared).
    pub error: f64,
    pub mean_overlap: Option<f64>,
    pub max_overlap: Option<f64>,
    /// On the speed (simulated s per wall s) against error front.
    pub pareto: bool,
    /// On the particle-steps/s against error front.
    pub pareto_particle_steps: bool,
}

/// The analysis of one case.
#[derive(Clone, Debug, PartialEq)]
pub struct CaseAccuracy {
    pub case: String,
    pub reference_id: String,
    /// The quantities compared, with the reference's values.
    pub reference: Vec<(String, f64)>,
    pub reference_speed: f64,
    pub reference_particle_steps_per_s: f64,
    pub reference_max_overlap: Option<f64>,
    /// Reference repeats averaged, and their spread (largest relative deviation of a repeat
    /// from the mean, over the quantities): the error floor. 0 with a single reference run.
    pub reference_repeats: usize,
    pub noise_floor: f64,
    pub runs: Vec<RunAccuracy>,
    /// Index into `runs` of the recommended run: the fastest with error < ERROR_LIMIT.
    pub recommended: Option<usize>,
}

/// Pareto front of (speed, error) points, higher speed and lower error better: a point is on
/// it unless another point is at least as good in both and better in one. Points with a
/// non-finite coordinate are never on it (nor dominate).
pub fn pareto_front(points: &[(f64, f64)]) -> Vec<bool> {
    let ok = |p: &(f64, f64)| p.0.is_finite() && p.1.is_finite();
    points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            ok(p)
                && !points.iter().enumerate().any(|(j, q)| {
                    j != i && ok(q) && q.0 >= p.0 && q.1 <= p.1 && (q.0 > p.0 || q.1 < p.1)
                })
        })
        .collect()
}

/// The fastest run whose error is finite and under `limit`.
pub fn recommend(runs: &[RunAccuracy], limit: f64) -> Option<usize> {
    runs.iter()
        .enumerate()
        .filter(|(_, r)| r.error.is_finite() && r.error < limit && r.speed.is_finite())
        .max_by(|a, b| a.1.speed.total_cmp(&b.1.speed))
        .map(|(i, _)| i)
}

/// True when the runs table has reference runs (a `matrix` value "reference").
pub fn applies(runs: &DataFrame) -> bool {
    text(runs, c::MATRIX).is_some_and(|m| m.iter().any(|x| x.as_deref() == Some(REFERENCE)))
}

/// The analysis per case (sorted by case); empty when there are no reference runs.
pub fn analyse(runs: &DataFrame) -> anyhow::Result<Vec<CaseAccuracy>> {
    if !applies(runs) {
        return Ok(Vec::new());
    }
    let n = runs.height();
    let col_text = |col: &str| text_or(runs, col, "");
    let col_num = |col: &str| num_or_none(runs, col);
    let matrix = col_text(c::MATRIX);
    let case = col_text(c::CASE);
    let run_id = col_text(c::RUN_ID);
    let config = if runs.column(c::CONFIG_ID).is_ok() {
        col_text(c::CONFIG_ID)
    } else {
        run_id.clone()
    };
    let repeat = col_num(c::REPEAT);
    let sim_t = col_num(c::SIMULATED_TIME);
    let wall = col_num(c::WALL_S);
    let psps = col_num(c::PARTICLE_STEPS_PER_S);
    let speed: Vec<Option<f64>> = (0..n)
        .map(|i| match (sim_t[i], wall[i]) {
            (Some(t), Some(w)) if w > 0.0 => Some(t / w),
            _ => None,
        })
        .collect();
    let overlaps: Vec<Vec<Option<f64>>> = OVERLAPS.iter().map(|col| col_num(col)).collect();
    // Parameter values as they read exactly (they name a configuration), not rounded.
    let param_vals: Vec<(String, Vec<String>)> = param_columns(runs)
        .into_iter()
        .filter(|p| p != c::CASE)
        .map(|p| {
            let vals = match num(runs, &p).filter(|_| is_numeric(runs, &p)) {
                Some(v) => v
                    .into_iter()
                    .map(|x| {
                        x.map(|x| format::number(x, Digits::Exact))
                            .unwrap_or_else(|| "–".into())
                    })
                    .collect(),
                None => text_or(runs, &p, "–"),
            };
            (p, vals)
        })
        .collect();

    let mut cases: Vec<String> = (0..n)
        .filter(|&i| matrix[i] == REFERENCE)
        .map(|i| case[i].clone())
        .collect();
    cases.sort();
    cases.dedup();
    let mut out = Vec::new();
    for this in cases {
        let rows: Vec<usize> = (0..n).filter(|&i| case[i] == this).collect();
        let ref_rows: Vec<usize> = rows
            .iter()
            .copied()
            .filter(|&i| matrix[i] == REFERENCE)
            .collect();
        let r = first_run(ref_rows.iter().copied(), &repeat, &run_id).expect("a reference row");
        let mut reference = Vec::new();
        let mut qcols = Vec::new();
        let mut noise_floor: f64 = 0.0;
        for q in quantities(&this) {
            if let Some(v) = num(runs, q) {
                let x: Vec<f64> = ref_rows.iter().filter_map(|&i| v[i]).collect();
                if !x.is_empty() {
                    let m = mean_std(&x).0;
                    if m != 0.0 {
                        for xi in &x {
                            noise_floor = noise_floor.max((xi - m).abs() / m.abs());
                        }
                    }
                    reference.push((q.to_string(), m));
                    qcols.push(v);
                }
            }
        }
        let others: Vec<usize> = rows
            .iter()
            .copied()
            .filter(|&i| matrix[i] != REFERENCE)
            .collect();
        // Parameters that vary among this case's runs (the reference included).
        let shown: Vec<&(String, Vec<String>)> = param_vals
            .iter()
            .filter(|(_, v)| {
                let mut d: Vec<&String> = rows.iter().map(|&i| &v[i]).collect();
                d.sort();
                d.dedup();
                d.len() > 1
            })
            .collect();
        // Configurations in first-seen order.
        let mut configs: Vec<(String, Vec<usize>)> = Vec::new();
        for &i in &others {
            match configs.iter_mut().find(|(k, _)| *k == config[i]) {
                Some((_, v)) => v.push(i),
                None => configs.push((config[i].clone(), vec![i])),
            }
        }
        let mean = |v: &[Option<f64>], idx: &[usize]| -> Option<f64> {
            let x: Vec<f64> = idx.iter().filter_map(|&i| v[i]).collect();
            (!x.is_empty()).then(|| mean_std(&x).0)
        };
        let mut list: Vec<RunAccuracy> = configs
            .into_iter()
            .map(|(id, idx)| {
                let errors: Vec<(String, Option<f64>)> = reference
                    .iter()
                    .zip(&qcols)
                    .map(|((name, q_ref), v)| {
                        let e = mean(v, &idx).and_then(|q| {
                            if *q_ref != 0.0 {
                                Some((q - q_ref).abs() / q_ref.abs())
                            } else if q == 0.0 {
                                Some(0.0)
                            } else {
                                None
                            }
                        });
                        (name.clone(), e)
                    })
                    .collect();
                let error = errors
                    .iter()
                    .filter_map(|(_, e)| *e)
                    .fold(f64::NAN, f64::max);
                RunAccuracy {
                    params: shown
                        .iter()
                        .map(|(k, v)| (k.clone(), v[idx[0]].clone()))
                        .collect(),
                    repeats: idx.len(),
                    speed: mean(&speed, &idx).unwrap_or(f64::NAN),
                    particle_steps_per_s: mean(&psps, &idx).unwrap_or(f64::NAN),
                    errors,
                    error,
                    mean_overlap: mean(&overlaps[0], &idx),
                    max_overlap: idx
                        .iter()
                        .filter_map(|&i| overlaps[1][i])
                        .fold(None, |a: Option<f64>, x| Some(a.map_or(x, |a| a.max(x)))),
                    pareto: false,
                    pareto_particle_steps: false,
                    id,
                }
            })
            .collect();
        let f1 = pareto_front(&list.iter().map(|r| (r.speed, r.error)).collect::<Vec<_>>());
        let f2 = pareto_front(
            &list
                .iter()
                .map(|r| (r.particle_steps_per_s, r.error))
                .collect::<Vec<_>>(),
        );
        for (k, r) in list.iter_mut().enumerate() {
            r.pareto = f1[k];
            r.pareto_particle_steps = f2[k];
        }
        let recommended = recommend(&list, ERROR_LIMIT);
        out.push(CaseAccuracy {
            case: this,
            reference_id: run_id[r].clone(),
            reference,
            reference_speed: speed[r].unwrap_or(f64::NAN),
            reference_particle_steps_per_s: psps[r].unwrap_or(f64::NAN),
            reference_max_overlap: overlaps[1][r],
            reference_repeats: ref_rows.len(),
            noise_floor,
            runs: list,
            recommended,
        });
    }
    Ok(out)
}

/// A measured value as in the report's tables (four significant digits).
fn fmt(v: f64) -> String {
    format::number(v, Digits::Significant(4))
}

/// A relative error as a percentage, "–" when there is none.
fn pct(v: Option<f64>) -> String {
    match v {
        Some(x) if x.is_finite() => percent(x, 2),
        _ => "–".into(),
    }
}

fn short_quantity(q: &str) -> String {
    q.trim_start_matches(c::METRIC_PREFIX).to_string()
}

/// The parameters of a run as `k = v, ...`.
pub fn describe(params: &[(String, String)]) -> String {
    params
        .iter()
        .map(|(k, v)| format!("{k} = {v}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// A short point label for the figures: dt_rayleigh 0.1 -> "dt/tR 0.1", etc.
fn point_label(params: &[(String, String)]) -> String {
    params
        .iter()
        .map(|(k, v)| match k.as_str() {
            c::DT_RAYLEIGH => format!("dt/tR {v}"),
            c::YOUNGS_MODULUS_DIVISOR => format!("E/{v}"),
            c::NEIGHBOUR_SKIN => format!("skin {v} m"),
            other => format!("{} {v}", other.trim_start_matches(c::BALANCE_PREFIX)),
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// The markdown section (without figures): a table of every run, the Pareto points and the
/// recommendation per case.
pub fn markdown(cases: &[CaseAccuracy]) -> String {
    let mut md = String::new();
    if cases.is_empty() {
        return md;
    }
    let _ = writeln!(md, "## Speed against error (reference runs)\n");
    let _ = writeln!(
        md,
        "Error: the largest relative error |q - q_ref| / |q_ref| over the case's reference \
         quantities, against the mean of the runs of matrix `{REFERENCE}` of the case (their \
         seed-to-seed spread is the error floor: below it a difference does not rank runs). Speed: simulated \
         seconds per wall second (simulated_time / wall_s); particle-steps/s as measured. \
         Pareto: no other run at least as fast and at most as wrong (better in one). \
         Recommended: the fastest run with an error under {}.\n",
        percent(ERROR_LIMIT, 0)
    );
    for c in cases {
        let _ = writeln!(md, "### {}\n", c.case);
        let refs: Vec<String> = c
            .reference
            .iter()
            .map(|(q, v)| format!("{} = {}", short_quantity(q), fmt(*v)))
            .collect();
        let _ = writeln!(
            md,
            "Reference (mean of {} run(s), first `{}`): {}; {} simulated s per wall s, {} particle-steps/s, max overlap/d {}. \
             Seed-to-seed spread of the reference (the error floor): {}.\n",
            c.reference_repeats,
            c.reference_id,
            if refs.is_empty() {
                "no reference quantity in the table".to_string()
            } else {
                refs.join(", ")
            },
            fmt(c.reference_speed),
            fmt(c.reference_particle_steps_per_s),
            c.reference_max_overlap.map(fmt).unwrap_or_else(|| "–".into()),
            if c.reference_repeats > 1 {
                pct(Some(c.noise_floor))
            } else {
                "unknown (one reference run)".into()
            },
        );
        if c.runs.is_empty() {
            let _ = writeln!(md, "No other run of this case.\n");
            continue;
        }
        let mut head: Vec<String> = vec!["run".into()];
        if let Some(r) = c.runs.first() {
            head.extend(r.params.iter().map(|(k, _)| k.clone()));
        }
        head.extend(["repeats", "sim s / wall s", "particle-steps/s"].map(String::from));
        head.extend(
            c.reference
                .iter()
                .map(|(q, _)| format!("err {}", short_quantity(q))),
        );
        head.extend(
            [
                "max error",
                "mean overlap/d",
                "max overlap/d",
                "pareto",
                "pareto (particle-steps/s)",
            ]
            .map(String::from),
        );
        let rows: Vec<Vec<String>> = c
            .runs
            .iter()
            .enumerate()
            .map(|(k, r)| {
                let mut row = vec![if c.recommended == Some(k) {
                    format!("**{}**", r.id)
                } else {
                    r.id.clone()
                }];
                row.extend(r.params.iter().map(|(_, v)| v.clone()));
                row.push(r.repeats.to_string());
                row.push(fmt(r.speed));
                row.push(fmt(r.particle_steps_per_s));
                row.extend(r.errors.iter().map(|(_, e)| pct(*e)));
                row.push(pct(Some(r.error)));
                row.push(r.mean_overlap.map(fmt).unwrap_or_else(|| "–".into()));
                row.push(r.max_overlap.map(fmt).unwrap_or_else(|| "–".into()));
                row.push(if r.pareto { "yes" } else { "no" }.into());
                row.push(if r.pareto_particle_steps { "yes" } else { "no" }.into());
                row
            })
            .collect();
        md.push_str(&markdown_table(&head, &rows));
        md.push('\n');
        let mut front: Vec<&RunAccuracy> = c.runs.iter().filter(|r| r.pareto).collect();
        front.sort_by(|a, b| a.error.total_cmp(&b.error));
        let _ = writeln!(md, "Pareto front (simulated s per wall s against error):\n");
        if front.is_empty() {
            let _ = writeln!(md, "- none (no run with both a speed and an error)");
        }
        for r in front {
            let _ = writeln!(
                md,
                "- `{}` ({}): {} sim s / wall s, error {}",
                r.id,
                describe(&r.params),
                fmt(r.speed),
                pct(Some(r.error))
            );
        }
        md.push('\n');
        match c.recommended {
            Some(k) => {
                let r = &c.runs[k];
                let _ = writeln!(
                    md,
                    "**Recommendation ({})**: `{}` with {}: {} simulated s per wall s ({}x the reference), {} particle-steps/s, error {}.\n",
                    c.case,
                    r.id,
                    if r.params.is_empty() {
                        "its parameters".to_string()
                    } else {
                        describe(&r.params)
                    },
                    fmt(r.speed),
                    format::number(r.speed / c.reference_speed, Digits::Decimals(3)),
                    fmt(r.particle_steps_per_s),
                    pct(Some(r.error)),
                );
            }
            None => {
                let _ = writeln!(
                    md,
                    "**Recommendation ({})**: none: no run has an error under {}.\n",
                    c.case,
                    percent(ERROR_LIMIT, 0)
                );
            }
        }
    }
    md
}

/// Per case, speed (log y) against error (log x) with the Pareto front joined: one figure for
/// simulated s per wall s (`speed_vs_error_<case>.png`), one for particle-steps/s
/// (`particle_steps_vs_error_<case>.png`). Errors of 0 are drawn a decade under the smallest
/// other error.
pub fn draw(dir: &Path, cases: &[CaseAccuracy], out: &mut Figures) {
    let fig_dir = dir.join(FIGURES_DIR);
    for c in cases {
        if c.runs.is_empty() {
            continue;
        }
        let labels: Vec<String> = c.runs.iter().map(|r| point_label(&r.params)).collect();
        // Errors of 0 cannot sit on a log axis: drawn a decade under the smallest other one.
        let floor = c
            .runs
            .iter()
            .map(|r| r.error)
            .filter(|e| e.is_finite() && *e > 0.0)
            .fold(f64::INFINITY, f64::min);
        let floor = if floor.is_finite() {
            floor / 10.0
        } else {
            1e-6
        };
        let err = |r: &RunAccuracy| if r.error == 0.0 { floor } else { r.error };
        let zero_note = if c.runs.iter().any(|r| r.error == 0.0) {
            format!("; errors of 0 drawn at {}", fmt(floor))
        } else {
            String::new()
        };
        let qs: Vec<String> = c.reference.iter().map(|(q, _)| short_quantity(q)).collect();
        let qtxt = if qs.is_empty() {
            "no quantities".to_string()
        } else {
            qs.join(", ")
        };
        for (file, ylabel, what, pts, front) in [
            (
                format!("speed_vs_error_{}.png", slug(&c.case)),
                "speed (simulated s per wall s; log scale)",
                "simulated seconds per wall second",
                c.runs.iter().map(|r| (err(r), r.speed)).collect::<Vec<_>>(),
                c.runs.iter().map(|r| r.pareto).collect::<Vec<_>>(),
            ),
            (
                format!("particle_steps_vs_error_{}.png", slug(&c.case)),
                "particle-steps per second (1/s; log scale)",
                "particle-steps per second",
                c.runs
                    .iter()
                    .map(|r| (err(r), r.particle_steps_per_s))
                    .collect::<Vec<_>>(),
                c.runs
                    .iter()
                    .map(|r| r.pareto_particle_steps)
                    .collect::<Vec<_>>(),
            ),
        ] {
            let title = format!("{}: {what} against error", c.case);
            let l = Labels::new(
                &title,
                "largest relative error against the reference (–; log scale)",
                ylabel,
            );
            let res = plots::pareto_chart(
                &fig_dir.join(&file),
                &l,
                &pts,
                &front,
                &labels,
                LineOptions {
                    log_x: true,
                    log_y: true,
                    ..LineOptions::default()
                },
                (c.reference_repeats > 1 && c.noise_floor > 0.0)
                    .then_some((c.noise_floor, "reference seed spread (error floor)")),
            );
            out.push(
                &file,
                format!(
                    "{title} (error: largest relative error of {qtxt} against the mean of {} reference run(s){zero_note}; red line: their seed-to-seed spread); Pareto front joined and labelled",
                    c.reference_repeats
                ),
                res,
            );
        }
    }
}
