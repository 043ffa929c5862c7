//! `[balance]`: rank count, partitioner, background cell size, cell weights and the balancing
//! scheme, with the paper's defaults.

use super::check::Check;
use super::limits::{figure_text, grid_cells, within, Limits};
use super::raw::RawBalance;
use crate::balance::{Scheme, SchemeKind, WeightModel, Weights};
use crate::config::ConfigError;
use crate::dem::neighbour::CellGrid;
use crate::dem::Physics;
use crate::util::Choice;

/// The resolved `[balance]` table.
#[derive(Clone, Debug, PartialEq)]
pub struct Balance {
    pub ranks: usize,
    pub partitioner: String,
    pub cell_size: f64,
    pub weights: Weights,
    pub scheme: Scheme,
}

/// Defaults of `[balance]`. The partitioner is the Morton curve because p4est, which Lethe
/// (the paper's code) balances with, orders its octree along it. alpha/beta = 50 is the
/// paper's best linear weight (figure 3: global minimum at alpha/beta = 50); the threshold 0.8
/// is the value the paper uses for every dynamic run.
pub const DEFAULT_PARTITIONER: &str = "sfc-morton";
pub const DEFAULT_ALPHA: f64 = 50.0;
pub const DEFAULT_BETA: f64 = 1.0;
pub const DEFAULT_THRESHOLD: f64 = 0.8;

/// A partitioner by its registry name. The registry stays in the partitioners crate
/// (`partitioners::NAMES`, `by_name`); this only lets `balance.partitioner` be chosen like
/// every other named choice.
struct PartitionerName(&'static str);

impl Choice for PartitionerName {
    const WHAT: &'static str = "partitioner";
    const NAMES: &'static [&'static str] = partitioners::NAMES;
    fn parse(s: &str) -> Option<Self> {
        partitioners::NAMES
            .iter()
            .find(|n| **n == s)
            .map(|n| PartitionerName(n))
    }
    fn name(&self) -> &'static str {
        self.0
    }
}

/// `[balance]` of a scene whose particles are `phys` and at most `particles` many; the
/// background grid's cells (returned with it) within `limits.grid_cells`.
pub(super) fn resolve(
    c: &Check,
    raw: &RawBalance,
    phys: &Physics,
    limits: &Limits,
    particles: u64,
) -> Result<(Balance, f64), ConfigError> {
    let ranks = raw.ranks.unwrap_or(1);
    if ranks < 1 {
        return Err(c.err("balance.ranks", format!("= {ranks}: must be at least 1")));
    }
    let ranks = ranks as usize;
    let partitioner = c.choice_or(
        "balance.partitioner",
        raw.partitioner.as_deref(),
        PartitionerName(DEFAULT_PARTITIONER),
    )?;
    // A known name can still be compiled out of this build (METIS without its feature).
    if let Err(e) = partitioners::by_name(partitioner.name()) {
        return Err(c.err("balance.partitioner", e.to_string()));
    }
    let cutoff = phys.cutoff();
    let cell_size = match raw.cell_size {
        None => cutoff,
        Some(v) => {
            c.positive("balance.cell_size", v)?;
            if v < cutoff {
                return Err(c.err(
                    "balance.cell_size",
                    format!("= {v}: must be at least the neighbour cutoff 2 r_max + skin = {cutoff:e} m (the ghost layer is one cell)"),
                ));
            }
            v
        }
    };
    let ext = phys.bounds.1 - phys.bounds.0;
    let cells_f = grid_cells([ext.x, ext.y, ext.z], cell_size);
    within(
        c,
        if raw.cell_size.is_some() {
            "balance.cell_size"
        } else {
            "domain"
        },
        cells_f,
        limits.grid_cells,
        "grid_cells",
        &format!(
            "the background grid of {cell_size:e} m cells over the domain {:?} m would have",
            [ext.x, ext.y, ext.z]
        ),
    )?;
    let grid = phys.grid(cell_size);
    if let Some(per) = &phys.periodic {
        periodic_length(c, per, &grid, cutoff, cell_size, raw.cell_size.is_some())?;
    }
    let cells = grid.n_cells();
    if ranks > cells {
        return Err(c.err(
            "balance.ranks",
            format!("= {ranks}: more ranks than background cells ({cells})"),
        ));
    }
    let model = c.choice_or("balance.weight", raw.weight.as_deref(), WeightModel::Linear)?;
    let alpha = raw.alpha.unwrap_or(DEFAULT_ALPHA);
    let beta = raw.beta.unwrap_or(DEFAULT_BETA);
    c.non_negative("balance.alpha", alpha)?;
    c.non_negative("balance.beta", beta)?;
    if alpha + beta <= 0.0 {
        return Err(c.err(
            "balance.alpha",
            "alpha and beta are both 0: every cell would weigh nothing",
        ));
    }
    // The largest total weight the grid can carry (every particle in one cell, or spread:
    // alpha n (or alpha n^2) plus beta per cell) must stay finite, or the loads and the
    // imbalance become inf and NaN.
    let n = particles as f64;
    let particle_part = match model {
        WeightModel::Quadratic => alpha * n * n,
        _ => alpha * n,
    };
    let total = particle_part + beta * cells_f;
    if !(total.is_finite() && total < 1e300) {
        let key = if particle_part.is_finite() && particle_part < 1e300 {
            "balance.beta"
        } else {
            "balance.alpha"
        };
        return Err(c.err(
            key,
            format!(
                "alpha = {alpha:e}, beta = {beta:e}: the weights of {n} particles in {} cells ({} model) would overflow (total {total:e}); only the ratio alpha/beta matters, so scale both down",
                figure_text(cells_f),
                model.name()
            ),
        ));
    }
    Ok((
        Balance {
            ranks,
            partitioner: partitioner.name().to_string(),
            cell_size,
            weights: Weights { model, alpha, beta },
            scheme: scheme(c, raw)?,
        },
        cells_f,
    ))
}

/// `balance.scheme` (default none) with the times it needs. Keys a scheme does not use are
/// accepted and ignored, so an experiment matrix can vary `scheme` over a scene that sets
/// `every`, `at` and `threshold` once.
fn scheme(c: &Check, raw: &RawBalance) -> Result<Scheme, ConfigError> {
    let kind = c.choice_or("balance.scheme", raw.scheme.as_deref(), SchemeKind::None)?;
    let every = || -> Result<f64, ConfigError> {
        let every = raw.every.ok_or_else(|| {
            c.err(
                "balance.every",
                format!(
                    "scheme \"{}\" needs `every` (simulated seconds)",
                    kind.name()
                ),
            )
        })?;
        c.positive("balance.every", every)?;
        Ok(every)
    };
    Ok(match kind {
        SchemeKind::None => Scheme::None,
        SchemeKind::Once => {
            let at = raw.at.ok_or_else(|| {
                c.err(
                    "balance.at",
                    "scheme \"once\" needs `at` (simulated seconds)",
                )
            })?;
            c.non_negative("balance.at", at)?;
            Scheme::Once { at }
        }
        SchemeKind::Frequent => Scheme::Frequent { every: every()? },
        SchemeKind::CostAware => Scheme::CostAware { every: every()? },
        SchemeKind::Dynamic => {
            let every = every()?;
            let threshold = raw.threshold.unwrap_or(DEFAULT_THRESHOLD);
            c.non_negative("balance.threshold", threshold)?;
            Scheme::Dynamic { every, threshold }
        }
    })
}

/// The fewest background cells a periodic axis may hold: two, so its length is at least twice
/// the cutoff and a pair has one minimum image (two images of a partner within the cutoff
/// would need a box shorter than twice it). The ghost layer is one cell: with two cells along
/// the axis each neighbours the other on both sides, and the halo sends its particles at both
/// shifts (`Decomposition::with_periodic`, one entry per rank and image); the neighbour build
/// keeps only the image within the cutoff, the minimum one.
pub const MIN_PERIODIC_CELLS: usize = 2;

/// Every periodic axis holds at least `MIN_PERIODIC_CELLS` background cells (which are at
/// least the neighbour cutoff, so the neighbour grid holds as many).
fn periodic_length(
    c: &Check,
    per: &crate::dem::periodic::Periodic,
    grid: &CellGrid,
    cutoff: f64,
    cell_size: f64,
    cell_size_given: bool,
) -> Result<(), ConfigError> {
    for k in 0..3 {
        if per.axes[k] && grid.dims[k] < MIN_PERIODIC_CELLS {
            let axis = ["x", "y", "z"][k];
            let min = MIN_PERIODIC_CELLS as f64 * cell_size;
            return Err(c.err(
                "domain.periodic",
                format!(
                    "= {:?}: the domain is {} m long along the periodic axis {axis} (domain.min \
                     to domain.max), below the minimum of {} m: a periodic axis needs at least \
                     {MIN_PERIODIC_CELLS} background cells of at least {} m ({})",
                    per.names(),
                    metres(per.len[k]),
                    metres(min),
                    metres(cell_size),
                    if cell_size_given {
                        "balance.cell_size".to_string()
                    } else {
                        format!("the neighbour cutoff 2 r_max + skin = {} m", metres(cutoff))
                    },
                ),
            ));
        }
    }
    Ok(())
}

/// A length in metres to 6 significant digits, in the exponent form of the other messages
/// (4.8e-3, not 4.8000000000000004e-3).
fn metres(x: f64) -> String {
    let short: f64 = format!("{x:.5e}").parse().unwrap_or(x);
    format!("{short:e}")
}
