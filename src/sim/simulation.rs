//! The simulation of one scene, stepped: the domain (R ranks), the balancer, the insertion
//! schedule and the work ledger. A step inserts what is due, lets the balancer decide (one
//! call, `Balancer::rebalance`), runs the physics on every rank and books the ranks' work.
//! The step loop around it (sampling, output, progress) is `driver`'s.

use super::checkpoint::{Body, Checkpoint, Header, TraceState};
use super::insertion::Inserter;
use super::ledger::{rank_rows, Ledger};
use super::{default_threads, LbEvent, SimError, StepRecord};
use crate::balance::{Balancer, Costs, WeightModel};
use crate::config::Scene;
use crate::dem::V3;
use crate::domain::{Decomposition, Domain, InProcess, Transport};
use std::time::Instant;

/// What one step did, for tests and drivers.
#[derive(Clone, Copy, Debug, Default)]
pub struct StepOutcome {
    pub rebuilt: bool,
    pub balanced: bool,
    pub migrated: u64,
}

/// A scene on R virtual ranks (or, with another transport, this process's ranks of R): the
/// domain, the balancer, the insertion schedule and the work accounting. `driver::run` drives
/// it to the end; tests step it and compare states.
pub struct Simulation<'a, T: Transport = InProcess> {
    pub scene: &'a Scene,
    pub dom: Domain<T>,
    pub balancer: Balancer,
    pub(super) inserter: Inserter,
    pub lb_events: Vec<LbEvent>,
    pub ledger: Ledger,
}

impl<'a> Simulation<'a> {
    pub fn new(scene: &'a Scene) -> Result<Self, SimError> {
        Self::with_threads(scene, default_threads(1))
    }

    pub fn with_threads(scene: &'a Scene, threads: usize) -> Result<Self, SimError> {
        Self::with_transport(scene, InProcess::new(scene.balance.ranks), threads)
    }
}

impl<'a, T: Transport> Simulation<'a, T> {
    /// The scene on `transport`, whose rank count must be `balance.ranks`.
    pub fn with_transport(
        scene: &'a Scene,
        transport: T,
        threads: usize,
    ) -> Result<Self, SimError> {
        let mut sim = Self::setup(scene, transport, threads, None)?;
        sim.dom.insert(&scene.particles);
        sim.insert_due(0)?;
        sim.dom.prime();
        sim.trace_for_cost_weight()?;
        Ok(sim)
    }

    /// The scene on `transport`, continuing from a checkpoint (already checked against the
    /// scene, `checkpoint::check`). The saved owner map is kept when the rank count,
    /// partitioner and background grid are the saved ones; otherwise the run starts from the
    /// initial partition of its own setting, as a fresh run would, and the physics is the
    /// same (the decomposition never changes it).
    pub fn from_checkpoint(
        scene: &'a Scene,
        transport: T,
        threads: usize,
        ck: &Checkpoint,
    ) -> Result<Self, SimError> {
        let mut sim = Self::setup(scene, transport, threads, Some(ck))?;
        sim.dom.restore(&ck.body.domain);
        sim.inserter
            .restore(&ck.body.inserter)
            .map_err(SimError::Checkpoint)?;
        sim.lb_events = ck.body.lb_events.clone();
        sim.ledger.restore(&ck.body.ledger);
        sim.trace_for_cost_weight()?;
        Ok(sim)
    }

    fn setup(
        scene: &'a Scene,
        transport: T,
        threads: usize,
        ck: Option<&Checkpoint>,
    ) -> Result<Self, SimError> {
        let b = &scene.balance;
        if transport.size() != b.ranks {
            return Err(SimError::Setup(format!(
                "balance.ranks = {} but the transport has {} ranks",
                b.ranks,
                transport.size()
            )));
        }
        let phys = &scene.phys;
        let grid = phys.grid(b.cell_size);
        let balancer = Balancer::new(
            b.scheme,
            b.weights,
            &b.partitioner,
            b.ranks,
            grid.dims,
            [grid.origin.x, grid.origin.y, grid.origin.z],
            grid.size.into(),
            phys.periodic.map_or([false; 3], |p| p.axes),
            phys.dt,
        )
        .map_err(SimError::Partition)?;
        let owner = match ck {
            Some(ck)
                if ck.header.ranks == b.ranks
                    && ck.header.partitioner == b.partitioner
                    && ck.header.grid_dims == grid.dims =>
            {
                ck.body.domain.owner.clone()
            }
            _ => balancer.initial().map_err(SimError::Partition)?.0,
        };
        let grid_cells = grid.n_cells();
        let decomp = Decomposition::with_periodic(grid, b.ranks, owner, phys.periodic);
        let dom = Domain::new(phys.clone(), decomp, transport, threads);
        Ok(Simulation {
            scene,
            dom,
            balancer,
            inserter: Inserter::new(scene),
            lb_events: Vec::new(),
            ledger: Ledger::new(
                b.ranks,
                crate::cost::CostModel::default_model(),
                &b.partitioner,
                grid_cells,
            ),
        })
    }

    /// The cost weight reads the cells' counted work since the last check (a trace).
    fn trace_for_cost_weight(&mut self) -> Result<(), SimError> {
        if self.scene.balance.weights.model != WeightModel::Cost || self.dom.tracing() {
            return Ok(());
        }
        if self.dom.distributed() {
            return Err(SimError::Setup(
                "balance.weight = \"cost\" runs in process only (the per-cell work is not \
                 gathered under MPI)"
                    .into(),
            ));
        }
        self.dom.trace_on();
        Ok(())
    }

    /// The run's state now, with the sampled series and a trace's closed intervals
    /// (collective under MPI: every process gets all of it).
    pub fn checkpoint(&mut self, records: &[StepRecord], trace: Option<TraceState>) -> Checkpoint {
        let grid = &self.dom.decomp.grid;
        let header = Header {
            code_version: super::checkpoint::CODE_VERSION.to_string(),
            scene: self.scene.name.clone(),
            scene_hash: super::checkpoint::scene_hash(&self.scene.doc),
            scene_doc: crate::util::text::canonical_json(&self.scene.doc),
            step: self.dom.step,
            time: self.dom.time,
            ranks: self.balancer.ranks,
            partitioner: self.scene.balance.partitioner.clone(),
            grid_dims: grid.dims,
        };
        let domain = self.dom.snapshot();
        let keys = domain.particles.iter().map(|p| p.key).collect();
        Checkpoint {
            header,
            body: Body {
                domain,
                inserter: self.inserter.state(),
                ledger: self.ledger.state(),
                lb_events: self.lb_events.clone(),
                records: records.to_vec(),
                trace,
                keys,
            },
        }
    }

    fn insert_due(&mut self, step: u64) -> Result<(), SimError> {
        let dt = self.scene.phys.dt;
        if !self.inserter.is_due(step, dt) {
            return Ok(());
        }
        let occ: Vec<(V3, f64)> = self
            .dom
            .all_states()
            .iter()
            .map(|s| (s.pos, s.radius))
            .collect();
        let new = self
            .inserter
            .due(step, dt, &self.scene.materials, &occ)
            .map_err(SimError::Insertion)?;
        self.dom.insert(&new);
        Ok(())
    }

    /// What the cost-aware scheme weighs now: the modelled time lost to imbalance since the
    /// last rebalance, and the predicted cost of one (see `balance::predicted_rebalance_s`).
    fn costs(&self) -> Costs {
        let ranks = self.balancer.ranks;
        let per_rank = self.dom.n_particles() as f64 / ranks as f64;
        let (migrants, rebuilt) =
            crate::balance::predicted_rebalance(self.lb_events.last(), per_rank);
        Costs {
            lost_s: self.ledger.lost_now(),
            rebalance_s: self.ledger.counted_event_s(ranks, migrants, rebuilt),
        }
    }

    /// Modelled parallel time so far: slowest rank per step plus balancing.
    pub fn modelled_s(&self) -> f64 {
        self.ledger.modelled_s()
    }

    /// One time step (insertion, balancing if due, the physics).
    pub fn step(&mut self) -> Result<StepOutcome, SimError> {
        self.step_then(false)
    }

    /// `step`, and with `drift_next` the next step's opening kick and drift fused into this
    /// one's force pass (`Domain::end_step`): the caller promises to read and write nothing
    /// of the state before the next step (no sample, frame, picture, trace interval or
    /// checkpoint). An insertion due at the next step keeps them apart here.
    pub fn step_then(&mut self, drift_next: bool) -> Result<StepOutcome, SimError> {
        let step = self.dom.step + 1;
        self.insert_due(step)?;
        self.ledger.particle_steps += self.dom.n_particles() as u64;
        self.dom.begin_step();
        let mut event = None;
        let mut partition_s = 0.0;
        if self.balancer.due(step).is_some() {
            let counts = self.dom.cell_counts();
            let t0 = Instant::now();
            let costs = self.costs();
            let cell_costs = (self.balancer.weights.model == WeightModel::Cost)
                .then(|| self.dom.trace_close())
                .flatten()
                .map(|iv| {
                    let n = self.dom.decomp.grid.n_cells();
                    crate::cost::cell_costs(&iv, iv.steps(), &self.ledger.model, n)
                });
            let decision = self
                .balancer
                .rebalance(
                    step,
                    self.dom.time,
                    &counts,
                    &self.dom.decomp.owner,
                    costs,
                    cell_costs.as_deref(),
                )
                .map_err(SimError::Partition)?;
            if let Some(rb) = decision {
                // The new ghost maps (halo of every cell) are part of the serial work.
                self.dom.repartition(rb.owner);
                partition_s = t0.elapsed().as_secs_f64();
                event = Some(rb.event);
            }
        }
        let drift_next = drift_next && !self.inserter.is_due(step + 1, self.scene.phys.dt);
        let info = self.dom.end_step(drift_next).map_err(SimError::Numerical)?;
        let rows = rank_rows(&mut self.dom, partition_s);
        if let Some(ev) = event.as_mut() {
            ev.migrated_particles = info.migrated;
        }
        self.ledger.book(&rows, event.as_mut());
        let balanced = event.is_some();
        if let Some(ev) = event {
            self.lb_events.push(ev);
        }
        Ok(StepOutcome {
            rebuilt: info.rebuilt,
            balanced,
            migrated: info.migrated,
        })
    }

    /// Hash of every particle's state (see `digest::state_digest`); collective under MPI.
    pub fn digest(&mut self) -> String {
        if self.dom.distributed() {
            return super::states_digest(&self.dom.all_states());
        }
        super::state_digest(&self.dom.stores())
    }

    /// Hash of the contact history (see `digest::history_entries`); collective under MPI.
    pub fn history_digest(&mut self) -> String {
        let local: Vec<Vec<super::digest::HistoryEntry>> = self
            .dom
            .ranks
            .iter()
            .map(|r| super::history_entries(&r.store))
            .collect();
        if !self.dom.distributed() {
            return super::history_digest(local.into_iter().flatten().collect());
        }
        let bytes = local
            .iter()
            .map(|e| super::digest::encode_history(e))
            .collect();
        let all = self.dom.transport.allgather(bytes);
        super::history_digest(
            all.iter()
                .flat_map(|b| super::digest::decode_history(b))
                .collect(),
        )
    }

    /// The state and the history digest; collective under MPI.
    pub fn digests(&mut self) -> super::Digests {
        super::Digests {
            state: self.digest(),
            history: self.history_digest(),
        }
    }
}
