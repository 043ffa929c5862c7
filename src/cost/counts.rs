//! What a rank counts and where the time goes: the counted features, the stages of a step with
//! the features allowed to drive each, `Counts` (one number per feature), `Sample` (one rank
//! over one interval, with the measured seconds of each stage) and `CellCounts` (one background
//! cell's work per step, the input of the cost weight).
//!
//! The snake_case names are the keys of the cost file: renaming one breaks every fitted file,
//! so they are part of the format.

use std::fmt;
use std::ops::{AddAssign, Index, IndexMut};

use serde::Serialize;

use crate::util::choice::impl_choice;
pub use crate::util::Choice;

/// A counted feature of one rank over an interval of steps; each is a sum over the interval's
/// steps (so `owned` is particle-steps, not particles).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Feature {
    /// Steps in the interval: the per-rank, per-step constant.
    Steps,
    /// Owned particles, summed over steps.
    Owned,
    /// Ghost particles, summed over steps.
    Ghosts,
    /// Listed pair slots evaluated by the force loop (touching or not).
    PairChecks,
    /// Touching particle pairs computed.
    Contacts,
    /// Particle-wall contacts computed.
    WallContacts,
    /// Particles binned into the neighbour grid at rebuilds.
    Binned,
    /// Pairs written into neighbour lists at rebuilds.
    Listed,
    /// Bytes sent plus bytes received.
    Bytes,
    /// Particles packed or unpacked as migrants.
    Migrants,
    /// Wall candidates of owned particles tested (touching or not), summed over steps: a
    /// curved or composite wall costs its distance computation whether or not it touches.
    WallChecks,
    /// Neighbouring ranks (those holding one of this rank's cells as a ghost cell), summed
    /// over steps: every step exchanges ghost kinematics with each, and each message has a
    /// fixed cost whatever its size.
    Peers,
}

impl Feature {
    pub const COUNT: usize = 12;
    /// Every feature, in the order of `Counts` and of the cost file.
    pub const ALL: [Feature; Feature::COUNT] = [
        Feature::Steps,
        Feature::Owned,
        Feature::Ghosts,
        Feature::PairChecks,
        Feature::Contacts,
        Feature::WallContacts,
        Feature::Binned,
        Feature::Listed,
        Feature::Bytes,
        Feature::Migrants,
        Feature::WallChecks,
        Feature::Peers,
    ];
    /// Position in `ALL` (and in `Counts`).
    pub fn index(self) -> usize {
        self as usize
    }
}

// The names are the cost file's keys, in the order of `ALL`.
impl_choice!(Feature, "feature", {
    Steps => "steps",
    Owned => "owned",
    Ghosts => "ghosts",
    PairChecks => "pair_checks",
    Contacts => "contacts",
    WallContacts => "wall_contacts",
    Binned => "binned",
    Listed => "listed",
    Bytes => "bytes",
    Migrants => "migrants",
    WallChecks => "wall_checks",
    Peers => "peers",
});

impl_choice!(Stage, "stage", {
    Integrate => "integrate",
    Forces => "forces",
    Neighbour => "neighbour",
    Exchange => "exchange",
});

impl Serialize for Feature {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl fmt::Display for Feature {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A stage of the time step whose per-rank CPU time is measured and modelled.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Stage {
    /// Kick and drift of owned particles.
    Integrate,
    /// Pair slots, ordered sums and wall contacts.
    Forces,
    /// Binning and Verlet list builds.
    Neighbour,
    /// Ghost refreshes, ghost builds and migration messages.
    Exchange,
}

impl Stage {
    pub const COUNT: usize = 4;
    /// Every stage, in the order of a step and of the cost file.
    pub const ALL: [Stage; Stage::COUNT] = [
        Stage::Integrate,
        Stage::Forces,
        Stage::Neighbour,
        Stage::Exchange,
    ];
    pub fn index(self) -> usize {
        self as usize
    }

    /// The features that may drive this stage; its model uses only these. A feature outside
    /// the list has no causal path into the stage, and letting the fit use it would only soak
    /// up noise through correlation (owned particles and bytes grow together).
    pub fn features(self) -> &'static [Feature] {
        use Feature::*;
        match self {
            Stage::Integrate => &[Steps, Owned],
            Stage::Forces => &[Steps, Owned, PairChecks, Contacts, WallContacts, WallChecks],
            Stage::Neighbour => &[Steps, Binned, Listed],
            // Bytes are counted but left out: a replayed partition knows its ghosts and
            // migrants, not which ghosts the lists will ask to be refreshed.
            Stage::Exchange => &[Steps, Ghosts, Migrants, Peers],
        }
    }

    pub fn allows(self, f: Feature) -> bool {
        self.features().contains(&f)
    }
}

impl Serialize for Stage {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl fmt::Display for Stage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// One number per feature: what one rank did over an interval. Counts are kept as f64 so sums
/// over long intervals and the model's dot products need no conversions (f64 is exact for
/// integers up to 2^53).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Counts(pub [f64; Feature::COUNT]);

impl Counts {
    pub fn zero() -> Self {
        Self::default()
    }

    /// Counts with the given features set and the others zero.
    pub fn from_pairs(pairs: &[(Feature, f64)]) -> Self {
        let mut c = Self::zero();
        for &(f, v) in pairs {
            c[f] = v;
        }
        c
    }
}

impl Index<Feature> for Counts {
    type Output = f64;
    fn index(&self, f: Feature) -> &f64 {
        &self.0[f.index()]
    }
}

impl IndexMut<Feature> for Counts {
    fn index_mut(&mut self, f: Feature) -> &mut f64 {
        &mut self.0[f.index()]
    }
}

impl AddAssign for Counts {
    fn add_assign(&mut self, rhs: Self) {
        for (a, b) in self.0.iter_mut().zip(rhs.0) {
            *a += b;
        }
    }
}

/// Seconds per stage (measured or predicted).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct StageSeconds(pub [f64; Stage::COUNT]);

impl StageSeconds {
    pub fn total(&self) -> f64 {
        self.0.iter().sum()
    }
}

impl Index<Stage> for StageSeconds {
    type Output = f64;
    fn index(&self, s: Stage) -> &f64 {
        &self.0[s.index()]
    }
}

impl IndexMut<Stage> for StageSeconds {
    fn index_mut(&mut self, s: Stage) -> &mut f64 {
        &mut self.0[s.index()]
    }
}

/// One rank over one interval of steps: what it counted and the CPU seconds each stage took.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Sample {
    /// What the fit report groups by (scene, rank count, ...): errors are reported per group.
    pub group: String,
    pub counts: Counts,
    pub seconds: StageSeconds,
}

/// One background cell's work per step, the input of the cost weight: what the cell's owned
/// particles cost wherever the cell goes. Ghost, list and message work depend on the
/// partition, so they are not a property of the cell and are left out.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CellCounts {
    pub particles: f64,
    pub contacts: f64,
    pub pair_checks: f64,
    pub wall_contacts: f64,
    pub wall_checks: f64,
}

impl CellCounts {
    /// The cell's counts as one step of a rank that owns only this cell, without the step
    /// constant (a cell does not add a step).
    pub fn as_counts(&self) -> Counts {
        Counts::from_pairs(&[
            (Feature::Owned, self.particles),
            (Feature::PairChecks, self.pair_checks),
            (Feature::Contacts, self.contacts),
            (Feature::WallContacts, self.wall_contacts),
            (Feature::WallChecks, self.wall_checks),
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_stages_use_known_features() {
        for f in Feature::ALL {
            assert_eq!(Feature::parse(f.name()), Some(f));
            assert_eq!(Feature::ALL[f.index()], f);
        }
        for s in Stage::ALL {
            assert_eq!(Stage::parse(s.name()), Some(s));
            assert!(s.allows(Feature::Steps));
        }
        assert_eq!(Feature::parse("nope"), None);
        assert!(!Stage::Integrate.allows(Feature::Contacts));
    }

    #[test]
    fn counts_add_per_feature() {
        let mut a = Counts::from_pairs(&[(Feature::Owned, 2.0), (Feature::Steps, 1.0)]);
        a += Counts::from_pairs(&[(Feature::Owned, 3.0), (Feature::Bytes, 7.0)]);
        assert_eq!(a[Feature::Owned], 5.0);
        assert_eq!(a[Feature::Steps], 1.0);
        assert_eq!(a[Feature::Bytes], 7.0);
        assert_eq!(a[Feature::Ghosts], 0.0);
    }
}
