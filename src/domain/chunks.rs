//! How the MPI transport (`mpi.rs`) splits messages over MPI's count limit: MPI counts and
//! displacements are C ints, so one call moves under 2 GiB, and a large scene's migration or
//! state gather can pass that. Point-to-point messages go as consecutive pieces of at most
//! `max` bytes on one tag (MPI's non-overtaking rule delivers them in order); an allgather
//! goes in rounds, each rank contributing the next `max / ranks` bytes of its buffer per
//! round, so no round's total passes `max`. Plain arithmetic on lengths, compiled without the
//! `mpi` feature too, so the default build's tests check it with a small `max`.

use std::ops::Range;

/// The default limit of one MPI call in bytes: 1 GiB, half the int limit (a margin for
/// libraries that count in signed bytes internally).
pub const MAX_MESSAGE: usize = 1 << 30;

/// The byte ranges a message of `len` bytes goes in: consecutive pieces of at most `max`
/// bytes (none for an empty message).
pub fn pieces(len: usize, max: usize) -> impl Iterator<Item = Range<usize>> {
    let max = max.max(1);
    (0..len.div_ceil(max)).map(move |k| k * max..((k + 1) * max).min(len))
}

/// One round of a chunked allgather: per rank, the range of its buffer it contributes, and
/// where that lands in the round's receive buffer (counts and displacements as C ints).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Round {
    pub ranges: Vec<Range<usize>>,
    pub counts: Vec<i32>,
    pub displs: Vec<i32>,
    pub total: usize,
}

/// The rounds of an allgather of buffers of `lens` bytes with at most `max` bytes per call:
/// each rank sends up to `max / ranks` bytes (at least one) per round, until every buffer is
/// sent. No rounds when every buffer is empty.
pub fn allgather_rounds(lens: &[usize], max: usize) -> Vec<Round> {
    let per = (max / lens.len().max(1)).max(1);
    let longest = lens.iter().copied().max().unwrap_or(0);
    (0..longest.div_ceil(per))
        .map(|k| {
            let ranges: Vec<Range<usize>> = lens
                .iter()
                .map(|&n| (k * per).min(n)..((k + 1) * per).min(n))
                .collect();
            let mut counts = Vec::with_capacity(lens.len());
            let mut displs = Vec::with_capacity(lens.len());
            let mut total = 0usize;
            for r in &ranges {
                displs.push(c_int(total));
                counts.push(c_int(r.len()));
                total += r.len();
            }
            c_int(total);
            Round {
                ranges,
                counts,
                displs,
                total,
            }
        })
        .collect()
}

/// A count or displacement as MPI's C int; the plans above keep them under `max`, so a
/// failure here is a bug in the plan, not a large message.
fn c_int(n: usize) -> i32 {
    i32::try_from(n)
        .unwrap_or_else(|_| panic!("{n} bytes in one MPI call: the chunk plan is wrong"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pieces_cover_the_message_in_order_within_the_limit() {
        assert_eq!(pieces(0, 4).count(), 0);
        assert_eq!(pieces(4, 4).collect::<Vec<_>>(), vec![0..4]);
        assert_eq!(pieces(10, 4).collect::<Vec<_>>(), vec![0..4, 4..8, 8..10]);
        for len in 0..200 {
            for max in 1..20 {
                let p: Vec<_> = pieces(len, max).collect();
                assert!(p.iter().all(|r| !r.is_empty() && r.len() <= max));
                let joined: Vec<usize> = p.iter().flat_map(|r| r.clone()).collect();
                assert_eq!(joined, (0..len).collect::<Vec<_>>(), "len {len} max {max}");
            }
        }
    }

    /// An allgather done round by round, as `mpi.rs` does it, on buffers in memory: every
    /// rank's buffer comes back whole, no round passes the limit.
    #[test]
    fn allgather_rounds_reassemble_every_buffer_within_the_limit() {
        let cases: Vec<Vec<usize>> = vec![
            vec![],
            vec![0, 0],
            vec![5],
            vec![0, 17, 3, 64],
            vec![100, 1, 0, 99, 50, 7, 33],
            vec![1000, 1000],
        ];
        for lens in cases {
            let bufs: Vec<Vec<u8>> = lens
                .iter()
                .enumerate()
                .map(|(r, &n)| (0..n).map(|k| (k * 7 + r * 13) as u8).collect())
                .collect();
            for max in [1usize, 2, 7, 16, 100, 1 << 20] {
                let mut got: Vec<Vec<u8>> = vec![Vec::new(); lens.len()];
                for round in allgather_rounds(&lens, max) {
                    // The round's receive buffer, as MPI_Allgatherv fills it.
                    let mut recv = vec![0u8; round.total];
                    for (r, range) in round.ranges.iter().enumerate() {
                        let d = round.displs[r] as usize;
                        recv[d..d + range.len()].copy_from_slice(&bufs[r][range.clone()]);
                        assert_eq!(round.counts[r] as usize, range.len());
                    }
                    assert!(
                        round.total <= max.max(lens.len()),
                        "{lens:?} max {max}: a round of {}",
                        round.total
                    );
                    for (r, g) in got.iter_mut().enumerate() {
                        let d = round.displs[r] as usize;
                        g.extend_from_slice(&recv[d..d + round.counts[r] as usize]);
                    }
                }
                assert_eq!(got, bufs, "{lens:?} max {max}");
            }
        }
    }
}
