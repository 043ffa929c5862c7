//! The insertion schedule of a run: each plan's batches fire at the first step at or after
//! their time (`util::steps_in`), placed around every particle already in the scene.

use crate::config::Scene;
use crate::dem::insertion::InsertionPlan;
use crate::dem::{ParticleState, V3};
use crate::util::steps_in;
use serde::{Deserialize, Serialize};

/// Where the schedule stands (for a checkpoint): per plan the next batch and the particles
/// placed so far, the next particle id, the particles inserted. A batch's placement is
/// seeded by the plan's seed and the batch index, so this is the whole random state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InserterState {
    pub batches: Vec<(usize, usize)>,
    pub next_id: u64,
    pub inserted: usize,
}

/// Pending insertion batches, in the order they fire.
pub struct Inserter {
    plans: Vec<(InsertionPlan, usize, usize)>, // plan, next batch, inserted so far
    next_id: u64,
    pub inserted: usize,
    /// The scene's periodic axes: a new particle must also clear the images of those near
    /// the opposite face.
    periodic: Option<crate::dem::periodic::Periodic>,
}

impl Inserter {
    pub fn new(scene: &Scene) -> Self {
        let next_id = scene.particles.iter().map(|p| p.id + 1).max().unwrap_or(0);
        Inserter {
            plans: scene.insertion.iter().map(|p| (p.clone(), 0, 0)).collect(),
            next_id,
            inserted: 0,
            periodic: scene.phys.periodic,
        }
    }

    pub fn state(&self) -> InserterState {
        InserterState {
            batches: self.plans.iter().map(|(_, n, d)| (*n, *d)).collect(),
            next_id: self.next_id,
            inserted: self.inserted,
        }
    }

    /// Continues from a saved state of the same scene's schedule.
    pub fn restore(&mut self, st: &InserterState) -> Result<(), String> {
        if st.batches.len() != self.plans.len() {
            return Err(format!(
                "the checkpoint has {} insertion plans, the scene {}",
                st.batches.len(),
                self.plans.len()
            ));
        }
        for ((_, n, d), &(sn, sd)) in self.plans.iter_mut().zip(&st.batches) {
            (*n, *d) = (sn, sd);
        }
        self.next_id = st.next_id;
        self.inserted = st.inserted;
        Ok(())
    }

    /// Whether any batch is due at `step`: cheap, so the (many) steps where nothing is
    /// inserted skip gathering the occupied positions.
    pub fn is_due(&self, step: u64, dt: f64) -> bool {
        self.plans.iter().any(|(plan, next, done)| {
            *done < plan.count
                && *next < plan.batches() + 1000
                && steps_in(plan.batch_time(*next), dt) <= step
        })
    }

    /// The particles due at `step` (batch times are rounded up to whole steps).
    pub fn due(
        &mut self,
        step: u64,
        dt: f64,
        materials: &[crate::dem::material::Material],
        occupied: &[(V3, f64)],
    ) -> Result<Vec<ParticleState>, String> {
        let mut out = Vec::new();
        let mut occ: Vec<(V3, f64)> = occupied.to_vec();
        // A particle is within reach of a new one through a periodic face when it is nearer
        // the face than its radius plus the largest radius a plan inserts.
        let margin = self.plans.iter().map(|p| p.0.radius.1).fold(0.0, f64::max);
        if let Some(per) = &self.periodic {
            for &(x, r) in occupied {
                occ.extend(per.images_near(&x, r + margin).into_iter().map(|q| (q, r)));
            }
        }
        for (plan, next, done) in &mut self.plans {
            while *done < plan.count && *next < plan.batches() + 1000 {
                let at = steps_in(plan.batch_time(*next), dt);
                if at > step {
                    break;
                }
                let want = plan.per_batch.min(plan.count - *done);
                let placed = plan.place(*next, want, &occ)?;
                *next += 1;
                let rho = materials[plan.material as usize].density;
                for pl in placed {
                    let mass = rho * 4.0 / 3.0 * std::f64::consts::PI * pl.radius.powi(3);
                    occ.push((pl.pos, pl.radius));
                    if let Some(per) = &self.periodic {
                        let m = pl.radius + margin;
                        occ.extend(
                            per.images_near(&pl.pos, m)
                                .into_iter()
                                .map(|q| (q, pl.radius)),
                        );
                    }
                    out.push(ParticleState {
                        id: self.next_id,
                        key: crate::dem::NO_KEY,
                        pos: pl.pos,
                        vel: plan.velocity,
                        omega: V3::zeros(),
                        radius: pl.radius,
                        mass,
                        material: plan.material,
                    });
                    self.next_id += 1;
                    *done += 1;
                }
            }
        }
        self.inserted += out.len();
        Ok(out)
    }
}
