//! The MPI transport: one process per rank under `mpirun -n R dembal sim SCENE --transport mpi`
//! (cargo feature `mpi`; the default build has no MPI). `hosted()` is `r..r+1`, so the domain
//! driver runs the same stage loop as with virtual ranks, each process on its own rank's state.
//!
//! What it is for: moving the `Transport` calls' bytes and values between processes, timing
//! how long each process waits in them, and tying the job's life to MPI (`MpiSession`: init,
//! a panic hook that aborts the whole job, finalize). What it must not touch: particles,
//! physics, files and the message format (`wire`) - it sees opaque byte messages and one f64
//! per rank, exactly what the in-process transport sees. Nothing else in dembal calls MPI.
//!
//! Choices:
//! - `exchange`: first an `MPI_Alltoall` of one u64 per peer (the bytes this rank has for it,
//!   0 = nothing), then nonblocking point-to-point sends and receives with only the peers that
//!   have something. Ghost, kinematics and ghost-request traffic therefore goes to neighbouring
//!   ranks only, migration to the ranks that receive particles. The counts all-to-all is O(R)
//!   per exchange: fine for tens of ranks; a sparse scheme (neighbour collectives or NBX) would
//!   remove it at scale. Several envelopes to one peer are framed as `[u64 len][bytes]` in one
//!   MPI message, so the trait's "ordered by sender" (and, within a sender, in send order) holds.
//! - `max`/`sum`: an `MPI_Allgather` of the per-rank values, folded in rank order exactly as
//!   `InProcess` folds them, rather than `MPI_Allreduce`: MPI_SUM's association order is the
//!   library's choice and NaN under MPI_MAX is unspecified, while the domain's decisions
//!   (rebuild, failure) and the kinetic-energy bound must not depend on the transport. At one
//!   f64 per rank it costs the same as the allreduce.
//! - `allgather`: an `MPI_Allgather` of the lengths, then `MPI_Allgatherv` of the bytes.
//! - Messages over MPI's int counts (2 GiB) are split, not refused (`chunks`): point-to-point
//!   messages go as pieces of at most `max_message` bytes (1 GiB; the environment variable
//!   `DEMBAL_MPI_MAX_MESSAGE` sets it, for the tests that check the split with a few bytes),
//!   an allgather in rounds of at most that many bytes in all.
//! - Clocks: `wall_clocks()` is true, so the domain times each rank's stages on a wall clock;
//!   `wait_s()` is the wall time spent inside this transport's calls (communication plus
//!   waiting for slower ranks at the collectives).

use super::chunks::{allgather_rounds, MAX_MESSAGE};
use super::transport::{Envelope, Transport};
use mpi::datatype::PartitionMut;
use mpi::environment::Universe;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Whether MPI is initialised and not yet finalised: the panic hook may call MPI_Abort only then.
static LIVE: AtomicBool = AtomicBool::new(false);

/// The MPI environment of one `dembal sim --transport mpi` process: initialised by `init`,
/// finalised when dropped. Keep it alive until every rank is done with the transport (the CLI
/// holds it in `main` and aborts the job through it on an error, so a failing rank cannot
/// leave the others blocked in a collective).
pub struct MpiSession {
    // Dropped last: MPI_Finalize.
    _universe: Universe,
    rank: usize,
    size: usize,
}

impl MpiSession {
    /// Initialises MPI and installs a panic hook that prints the panic, then aborts the whole
    /// job (MPI_Abort): otherwise the other ranks would wait forever in their next collective.
    pub fn init() -> Result<Self, String> {
        // Serialized: every call comes from one thread at a time (the transport is `&mut`),
        // though not necessarily the main one.
        let (universe, _provided) = mpi::initialize_with_threading(mpi::Threading::Serialized)
            .ok_or_else(|| "MPI was already initialised in this process".to_string())?;
        let world = universe.world();
        let (rank, size) = (world.rank() as usize, world.size() as usize);
        LIVE.store(true, Ordering::SeqCst);
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            previous(info);
            if LIVE.load(Ordering::SeqCst) {
                eprintln!("dembal: rank {rank} of {size} panicked: aborting the MPI job");
                SimpleCommunicator::world().abort(101);
            }
        }));
        Ok(MpiSession {
            _universe: universe,
            rank,
            size,
        })
    }

    pub fn rank(&self) -> usize {
        self.rank
    }

    pub fn size(&self) -> usize {
        self.size
    }

    /// The transport over MPI_COMM_WORLD (one rank per process), splitting messages at
    /// `DEMBAL_MPI_MAX_MESSAGE` bytes when that is set to a positive number (a test hook:
    /// every rank of a job must see the same value), else at `chunks::MAX_MESSAGE`.
    pub fn transport(&self) -> MpiTransport {
        let max_message = std::env::var("DEMBAL_MPI_MAX_MESSAGE")
            .ok()
            .and_then(|v| v.parse::<usize>().ok())
            .filter(|&n| n > 0)
            .unwrap_or(MAX_MESSAGE);
        MpiTransport {
            rank: self.rank,
            size: self.size,
            bytes: 0,
            wait_s: 0.0,
            max_message,
        }
    }

    /// Ends every process of the job with `code` (MPI_Abort).
    pub fn abort(&self, code: i32) -> ! {
        SimpleCommunicator::world().abort(code)
    }
}

impl Drop for MpiSession {
    fn drop(&mut self) {
        // Before the Universe field finalises MPI.
        LIVE.store(false, Ordering::SeqCst);
    }
}

/// One rank per process over MPI_COMM_WORLD. Holds no MPI handle (the world communicator is
/// named at each call), so it is `Send` like every transport; it must not be used after its
/// `MpiSession` is dropped.
#[derive(Debug)]
pub struct MpiTransport {
    rank: usize,
    size: usize,
    bytes: u64,
    wait_s: f64,
    /// The most bytes one MPI call moves; larger messages are split.
    max_message: usize,
}

impl MpiTransport {
    /// This process's single value, checked.
    fn one<T: Copy>(&self, local: &[T]) -> T {
        assert_eq!(local.len(), 1, "one rank per MPI process");
        local[0]
    }

    /// Every rank's value of `x`, in rank order.
    fn gather_f64(&mut self, x: f64) -> Vec<f64> {
        let t0 = Instant::now();
        let mut all = vec![0.0f64; self.size];
        SimpleCommunicator::world().all_gather_into(&x, &mut all[..]);
        self.wait_s += t0.elapsed().as_secs_f64();
        all
    }
}

impl Transport for MpiTransport {
    fn size(&self) -> usize {
        self.size
    }

    fn hosted(&self) -> std::ops::Range<usize> {
        self.rank..self.rank + 1
    }

    fn exchange(&mut self, out: Vec<Vec<Envelope>>) -> Vec<Vec<Envelope>> {
        assert_eq!(out.len(), 1, "one rank per MPI process");
        let t0 = Instant::now();
        let world = SimpleCommunicator::world();
        let mut send: Vec<Vec<u8>> = vec![Vec::new(); self.size];
        for m in out.into_iter().flatten() {
            let p = m.peer as usize;
            assert!(p < self.size, "message to rank {p} of {}", self.size);
            assert_ne!(p, self.rank, "a rank does not message itself");
            self.bytes += m.bytes.len() as u64;
            send[p].extend_from_slice(&(m.bytes.len() as u64).to_le_bytes());
            send[p].extend_from_slice(&m.bytes);
        }
        let send_counts: Vec<u64> = send.iter().map(|b| b.len() as u64).collect();
        let mut recv_counts = vec![0u64; self.size];
        world.all_to_all_into(&send_counts[..], &mut recv_counts[..]);
        let mut recv: Vec<Vec<u8>> = recv_counts.iter().map(|&n| vec![0u8; n as usize]).collect();
        let max = self.max_message;
        mpi::request::scope(|scope| {
            let mut reqs = Vec::new();
            // Receives first, so a send can complete straight into a posted buffer. A
            // message over `max` goes as consecutive pieces on one tag: MPI matches them in
            // the order they were sent (`chunks::pieces` is this split).
            for (p, buf) in recv.iter_mut().enumerate() {
                for piece in buf.chunks_mut(max) {
                    reqs.push(
                        world
                            .process_at_rank(p as i32)
                            .immediate_receive_into(scope, piece),
                    );
                }
            }
            for (p, buf) in send.iter().enumerate() {
                for piece in buf.chunks(max) {
                    reqs.push(world.process_at_rank(p as i32).immediate_send(scope, piece));
                }
            }
            for r in reqs {
                r.wait();
            }
        });
        let mut inbox = Vec::new();
        for (p, buf) in recv.iter().enumerate() {
            let mut k = 0;
            while k < buf.len() {
                let n = u64::from_le_bytes(buf[k..k + 8].try_into().expect("8 bytes")) as usize;
                k += 8;
                inbox.push(Envelope {
                    peer: p as u32,
                    bytes: buf[k..k + n].to_vec(),
                });
                k += n;
            }
        }
        self.wait_s += t0.elapsed().as_secs_f64();
        vec![inbox]
    }

    fn max(&mut self, local: &[f64]) -> f64 {
        let x = self.one(local);
        // The same fold as `InProcess::max` (f64::max ignores a NaN operand).
        self.gather_f64(x)
            .into_iter()
            .fold(f64::NEG_INFINITY, f64::max)
    }

    fn sum(&mut self, local: &[f64]) -> f64 {
        let x = self.one(local);
        // In rank order, as `InProcess::sum`: the same bits whatever the MPI library.
        self.gather_f64(x).iter().sum()
    }

    fn allgather(&mut self, local: Vec<Vec<u8>>) -> Vec<Vec<u8>> {
        assert_eq!(local.len(), 1, "one rank per MPI process");
        let t0 = Instant::now();
        let world = SimpleCommunicator::world();
        let mine = &local[0];
        let n = mine.len() as u64;
        let mut lens = vec![0u64; self.size];
        world.all_gather_into(&n, &mut lens[..]);
        let lens: Vec<usize> = lens.iter().map(|&n| n as usize).collect();
        let mut out: Vec<Vec<u8>> = lens.iter().map(|&n| Vec::with_capacity(n)).collect();
        // In rounds of at most `max_message` bytes in all (one round below the limit).
        for round in allgather_rounds(&lens, self.max_message) {
            let mut buf = vec![0u8; round.total];
            {
                let mut part =
                    PartitionMut::new(&mut buf[..], &round.counts[..], &round.displs[..]);
                world.all_gather_varcount_into(&mine[round.ranges[self.rank].clone()], &mut part);
            }
            for (r, o) in out.iter_mut().enumerate() {
                let d = round.displs[r] as usize;
                o.extend_from_slice(&buf[d..d + round.counts[r] as usize]);
            }
        }
        self.wait_s += t0.elapsed().as_secs_f64();
        out
    }

    fn bytes_sent(&self) -> u64 {
        self.bytes
    }

    fn wall_clocks(&self) -> bool {
        true
    }

    fn wait_s(&self) -> f64 {
        self.wait_s
    }
}
