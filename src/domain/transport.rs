//! How ranks talk: personalised all-to-all exchanges of owned byte messages, and collective
//! reductions. One process hosts one or more ranks: the in-process transport ("virtual ranks")
//! hosts all of them, the MPI transport (`mpi.rs`, cargo feature `mpi`) hosts one. Every call
//! is collective over all ranks, and the arguments are the messages/values of the ranks hosted
//! here, so the domain code above is the same loop for both.
//!
//! Nothing here may rely on shared memory the MPI side cannot copy: messages are moved whole
//! from the sender's outbox into the receiver's inbox, and reductions see only the values
//! passed in.

/// One message: to `peer` in an outbox, from `peer` in an inbox.
#[derive(Clone, Debug, Default)]
pub struct Envelope {
    pub peer: u32,
    pub bytes: Vec<u8>,
}

pub trait Transport: Send {
    /// Total rank count R.
    fn size(&self) -> usize;
    /// The ranks this process hosts (`0..R` in process, `r..r+1` under MPI).
    fn hosted(&self) -> std::ops::Range<usize>;
    /// Personalised all-to-all (MPI_Alltoallv). `out[i]` holds the messages of the i-th hosted
    /// rank, each addressed to a peer; the result holds, per hosted rank, the messages
    /// addressed to it, ordered by sender.
    fn exchange(&mut self, out: Vec<Vec<Envelope>>) -> Vec<Vec<Envelope>>;
    /// Global maximum (MPI_Allreduce MAX) of one value per hosted rank.
    fn max(&mut self, local: &[f64]) -> f64;
    /// Global sum of one value per hosted rank.
    fn sum(&mut self, local: &[f64]) -> f64;
    /// Every rank's bytes, indexed by rank (MPI_Allgatherv), from one buffer per hosted rank.
    fn allgather(&mut self, local: Vec<Vec<u8>>) -> Vec<Vec<u8>>;
    /// Bytes moved by `exchange` so far (for the work accounting).
    fn bytes_sent(&self) -> u64;
    /// Whether each rank runs in a process of its own, so its work is timed on a wall clock
    /// (virtual ranks share threads: their work is timed on thread CPU clocks).
    fn wall_clocks(&self) -> bool {
        false
    }
    /// Wall seconds this process spent inside transport calls so far (communication plus
    /// waiting for slower ranks); zero in process, where nothing waits.
    fn wait_s(&self) -> f64 {
        0.0
    }
}

/// All R ranks in this process; a message is a `Vec<u8>` moved from one rank to another.
#[derive(Clone, Debug)]
pub struct InProcess {
    size: usize,
    bytes: u64,
}

impl InProcess {
    pub fn new(size: usize) -> Self {
        assert!(size >= 1, "at least one rank");
        InProcess { size, bytes: 0 }
    }
}

impl Transport for InProcess {
    fn size(&self) -> usize {
        self.size
    }
    fn hosted(&self) -> std::ops::Range<usize> {
        0..self.size
    }
    fn exchange(&mut self, out: Vec<Vec<Envelope>>) -> Vec<Vec<Envelope>> {
        assert_eq!(out.len(), self.size);
        let mut inbox: Vec<Vec<Envelope>> = (0..self.size).map(|_| Vec::new()).collect();
        // Senders in ascending order, so each inbox comes out ordered by sender.
        for (src, msgs) in out.into_iter().enumerate() {
            for m in msgs {
                assert_ne!(m.peer as usize, src, "a rank does not message itself");
                self.bytes += m.bytes.len() as u64;
                inbox[m.peer as usize].push(Envelope {
                    peer: src as u32,
                    bytes: m.bytes,
                });
            }
        }
        inbox
    }
    fn max(&mut self, local: &[f64]) -> f64 {
        local.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    }
    fn sum(&mut self, local: &[f64]) -> f64 {
        local.iter().sum()
    }
    fn allgather(&mut self, local: Vec<Vec<u8>>) -> Vec<Vec<u8>> {
        assert_eq!(local.len(), self.size);
        local
    }
    fn bytes_sent(&self) -> u64 {
        self.bytes
    }
}
