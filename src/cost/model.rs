//! The cost model itself: per stage a non-negative coefficient (seconds per unit) for each
//! feature the stage allows, and the balancing model (partitioner calls, migration, rebuilds).
//! Pure arithmetic on counts: the same counts give the same seconds on every run.

use crate::util::Choice;
use std::collections::BTreeMap;
use std::ops::{Index, IndexMut};

use super::counts::{CellCounts, Counts, Feature, Stage, StageSeconds};

/// The coefficients of one stage: seconds per unit of each allowed feature. Features the stage
/// does not allow are held at zero (`set` refuses them), so a stage's cost never depends on
/// counts outside `Stage::features`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageModel {
    stage: Stage,
    coef: [f64; Feature::COUNT],
}

impl StageModel {
    /// A stage that costs nothing.
    pub fn zero(stage: Stage) -> Self {
        StageModel {
            stage,
            coef: [0.0; Feature::COUNT],
        }
    }

    pub fn stage(&self) -> Stage {
        self.stage
    }

    /// Seconds per unit of `f` (zero for a feature the stage does not allow).
    pub fn get(&self, f: Feature) -> f64 {
        self.coef[f.index()]
    }

    /// Sets the coefficient of `f`; an error for a feature the stage does not allow or a
    /// coefficient that is negative or not finite.
    pub fn set(&mut self, f: Feature, seconds_per_unit: f64) -> Result<(), String> {
        if !self.stage.allows(f) {
            return Err(format!(
                "feature `{f}` does not drive stage `{}`; allowed: {}",
                self.stage,
                feature_list(self.stage)
            ));
        }
        if !(seconds_per_unit.is_finite() && seconds_per_unit >= 0.0) {
            return Err(format!(
                "a coefficient must be finite and >= 0, got {seconds_per_unit:e}"
            ));
        }
        self.coef[f.index()] = seconds_per_unit;
        Ok(())
    }

    /// The allowed features with their coefficients, in `Stage::features` order.
    pub fn coefficients(&self) -> impl Iterator<Item = (Feature, f64)> + '_ {
        self.stage.features().iter().map(|&f| (f, self.get(f)))
    }

    /// Modelled seconds of this stage for `c`.
    pub fn cost(&self, c: &Counts) -> f64 {
        self.stage
            .features()
            .iter()
            .map(|&f| self.coef[f.index()] * c[f])
            .sum()
    }
}

pub(crate) fn feature_list(stage: Stage) -> String {
    stage
        .features()
        .iter()
        .map(|f| f.name())
        .collect::<Vec<_>>()
        .join(", ")
}

/// One `StageModel` per stage, indexed by `Stage`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageModels(pub [StageModel; Stage::COUNT]);

impl Default for StageModels {
    fn default() -> Self {
        StageModels(Stage::ALL.map(StageModel::zero))
    }
}

impl Index<Stage> for StageModels {
    type Output = StageModel;
    fn index(&self, s: Stage) -> &StageModel {
        &self.0[s.index()]
    }
}

impl IndexMut<Stage> for StageModels {
    fn index_mut(&mut self, s: Stage) -> &mut StageModel {
        &mut self.0[s.index()]
    }
}

/// Cost of one partitioner call: `per_call + per_cell * cells * (1 + log_k * log2(k))`, with
/// `k` the number of parts. `log_k = 0` is a partitioner linear in the cells whatever `k`
/// (a space-filling curve cut); recursive bisection and multilevel k-way grow with `log2 k`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PartitionCost {
    pub per_call: f64,
    pub per_cell: f64,
    pub log_k: f64,
}

impl PartitionCost {
    pub fn seconds(&self, cells: f64, parts: f64) -> f64 {
        let log = if parts > 1.0 { parts.log2() } else { 0.0 };
        self.per_call + self.per_cell * cells * (1.0 + self.log_k * log)
    }
}

/// What a balancing step costs beyond the steps themselves.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BalanceModel {
    /// Per partitioner registry name (`partitioners::NAMES`).
    pub partition: BTreeMap<String, PartitionCost>,
    /// Seconds per particle moved to another rank.
    pub migration: f64,
    /// Seconds per particle rebuilt (owned plus ghosts) in the rebuild that follows.
    pub rebuild: f64,
}

impl BalanceModel {
    /// Seconds of one call of `partitioner` on `cells` cells into `parts` parts; `None` for a
    /// partitioner the model has no figures for.
    pub fn partition_seconds(&self, partitioner: &str, cells: f64, parts: f64) -> Option<f64> {
        self.partition
            .get(partitioner)
            .map(|p| p.seconds(cells, parts))
    }

    pub fn migration_seconds(&self, moved: f64) -> f64 {
        self.migration * moved
    }

    pub fn rebuild_seconds(&self, particles: f64) -> f64 {
        self.rebuild * particles
    }
}

/// The cost model: counts in, modelled CPU seconds out.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CostModel {
    pub stages: StageModels,
    pub balance: BalanceModel,
}

impl CostModel {
    /// Modelled seconds of `stage` for counts `c`.
    pub fn stage_cost(&self, stage: Stage, c: &Counts) -> f64 {
        self.stages[stage].cost(c)
    }

    /// Modelled seconds of every stage.
    pub fn stage_costs(&self, c: &Counts) -> StageSeconds {
        StageSeconds(Stage::ALL.map(|s| self.stage_cost(s, c)))
    }

    /// Modelled seconds of the steps `c` counts: the sum of the stages.
    pub fn step_cost(&self, c: &Counts) -> f64 {
        Stage::ALL.iter().map(|&s| self.stage_cost(s, c)).sum()
    }

    /// The cost weight of one background cell: the integrate and forces cost of its counts
    /// per step, without the per-rank step constant (it does not move with the cell). This is
    /// the weight model `weight = "cost"`.
    pub fn cell_weight(&self, c: &CellCounts) -> f64 {
        let counts = c.as_counts();
        self.stage_cost(Stage::Integrate, &counts) + self.stage_cost(Stage::Forces, &counts)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> CostModel {
        let mut m = CostModel::default();
        let s = &mut m.stages;
        s[Stage::Integrate].set(Feature::Steps, 1e-6).unwrap();
        s[Stage::Integrate].set(Feature::Owned, 2e-8).unwrap();
        s[Stage::Forces].set(Feature::Steps, 3e-6).unwrap();
        s[Stage::Forces].set(Feature::Owned, 1e-8).unwrap();
        s[Stage::Forces].set(Feature::PairChecks, 4e-9).unwrap();
        s[Stage::Forces].set(Feature::Contacts, 5e-8).unwrap();
        s[Stage::Forces].set(Feature::WallContacts, 6e-8).unwrap();
        s[Stage::Exchange].set(Feature::Ghosts, 1e-10).unwrap();
        m
    }

    #[test]
    fn stages_use_only_their_features_and_steps_sum_them() {
        let m = model();
        let c = Counts::from_pairs(&[
            (Feature::Steps, 10.0),
            (Feature::Owned, 1000.0),
            (Feature::PairChecks, 8000.0),
            (Feature::Contacts, 3000.0),
            (Feature::Ghosts, 1e6),
            (Feature::Listed, 1e9),
        ]);
        let integrate = 10.0 * 1e-6 + 1000.0 * 2e-8;
        let forces = 10.0 * 3e-6 + 1000.0 * 1e-8 + 8000.0 * 4e-9 + 3000.0 * 5e-8;
        assert!((m.stage_cost(Stage::Integrate, &c) - integrate).abs() < 1e-18);
        assert!((m.stage_cost(Stage::Forces, &c) - forces).abs() < 1e-18);
        assert_eq!(m.stage_cost(Stage::Neighbour, &c), 0.0);
        let total = integrate + forces + 1e6 * 1e-10;
        assert!((m.step_cost(&c) - total).abs() < 1e-15);
        assert!((m.stage_costs(&c).total() - total).abs() < 1e-15);
    }

    #[test]
    fn set_refuses_foreign_features_and_negative_values() {
        let mut s = StageModel::zero(Stage::Integrate);
        let e = s.set(Feature::Contacts, 1.0).unwrap_err();
        assert!(e.contains("contacts") && e.contains("steps, owned"), "{e}");
        assert!(s.set(Feature::Owned, -1.0).is_err());
        assert!(s.set(Feature::Owned, f64::NAN).is_err());
        assert!(s.set(Feature::Owned, f64::INFINITY).is_err());
        assert_eq!(s.get(Feature::Owned), 0.0);
    }

    #[test]
    fn cell_weight_is_integrate_plus_forces_without_the_step_constant() {
        let m = model();
        let cell = CellCounts {
            particles: 20.0,
            contacts: 30.0,
            pair_checks: 100.0,
            wall_contacts: 2.0,
            wall_checks: 0.0,
        };
        let want = 20.0 * 2e-8 + 20.0 * 1e-8 + 100.0 * 4e-9 + 30.0 * 5e-8 + 2.0 * 6e-8;
        assert!((m.cell_weight(&cell) - want).abs() < 1e-20);
        assert_eq!(m.cell_weight(&CellCounts::default()), 0.0);
    }

    #[test]
    fn partition_cost_follows_its_formula() {
        let p = PartitionCost {
            per_call: 1e-4,
            per_cell: 2e-8,
            log_k: 0.5,
        };
        assert!((p.seconds(1000.0, 8.0) - (1e-4 + 2e-8 * 1000.0 * 2.5)).abs() < 1e-18);
        assert!((p.seconds(1000.0, 1.0) - (1e-4 + 2e-8 * 1000.0)).abs() < 1e-18);
        let mut b = BalanceModel {
            migration: 2e-7,
            rebuild: 5e-7,
            ..Default::default()
        };
        b.partition.insert("rcb".into(), p);
        assert_eq!(
            b.partition_seconds("rcb", 1000.0, 8.0),
            Some(p.seconds(1000.0, 8.0))
        );
        assert_eq!(b.partition_seconds("sfc-morton", 1000.0, 8.0), None);
        assert!((b.migration_seconds(10.0) - 2e-6).abs() < 1e-20);
        assert!((b.rebuild_seconds(10.0) - 5e-6).abs() < 1e-20);
    }
}
