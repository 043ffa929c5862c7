//! The force stage: every listed pair computed once, in slot order, and added to both its
//! particles as it is computed; then every owned particle adds its wall contacts in wall
//! order. The slots run in the order of the sums (`dem::order`), so each particle's sum runs
//! in its partners' order: that fixed order is what makes R ranks bit-identical to one.
//!
//! The pair pass tests every slot's distance in slot order and lists the touching ones; then
//! the list goes N at a time through the lane kernel (`contact::hertz_mindlin_lanes`, N
//! contacts at once in vector registers), the fewer than N left at the end through the
//! scalar `hertz_mindlin`, and each result is added lane by lane, in slot order. Both kernels
//! give the same bits per contact, so which contacts share a pass changes nothing.
//! `PairKernel` is the choice of N and instruction set, made once per process from what the
//! CPU offers (`DEMBAL_PAIR_KERNEL` overrides it, for measuring).
//!
//! The slots come at their later ends' turns (`Contacts::pairs`): the pass streams through
//! the later ends, which the hardware fetches ahead itself, and reads the earlier ends behind
//! it, mostly in lines the stream has just brought in. On a store larger than the caches
//! (`neighbour::FETCH_FROM` particles) both loops still ask for lines ahead of use: the
//! distance tests for the far particles a block ahead (`Contacts::far`), the lane kernel for
//! its contacts' lower-index ends (in memory, usually the earlier) a few chunks ahead.

use std::ops::{Add, Div, Mul};
use std::sync::OnceLock;

use super::contact::{
    hertz_mindlin, hertz_mindlin_lanes, ContactInput, History, HistoryLanes, InputLanes, PairLanes,
    Rolling, Tangential,
};
use super::integrate::{self, KickCheck};
use super::lanes::{Lanes, V3L};
use super::material::PairTable;
use super::neighbour::Contacts;
use super::particles::{Particles, V3};
use super::walls::{Wall, WallFrame};

/// How the pair pass computes its touching contacts. Every kernel gives the same bits; they
/// differ only in speed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PairKernel {
    /// One contact at a time (`hertz_mindlin`): the reference.
    Scalar,
    /// Four at a time, compiled for the baseline instruction set (SSE2 on x86-64).
    Lanes4,
    /// Four at a time in AVX2 registers (x86-64 with AVX2).
    Avx2,
    /// Eight at a time in AVX-512 registers (x86-64 with AVX-512F).
    Avx512,
}

impl PairKernel {
    pub const ALL: [PairKernel; 4] = [
        PairKernel::Scalar,
        PairKernel::Lanes4,
        PairKernel::Avx2,
        PairKernel::Avx512,
    ];
    /// The environment variable that overrides the detected kernel.
    pub const ENV: &'static str = "DEMBAL_PAIR_KERNEL";

    pub fn name(self) -> &'static str {
        match self {
            PairKernel::Scalar => "scalar",
            PairKernel::Lanes4 => "lanes4",
            PairKernel::Avx2 => "avx2",
            PairKernel::Avx512 => "avx512",
        }
    }
    /// Whether this CPU can run the kernel.
    pub fn available(self) -> bool {
        match self {
            PairKernel::Scalar | PairKernel::Lanes4 => true,
            #[cfg(target_arch = "x86_64")]
            PairKernel::Avx2 => std::is_x86_feature_detected!("avx2"),
            #[cfg(target_arch = "x86_64")]
            PairKernel::Avx512 => std::is_x86_feature_detected!("avx512f"),
            #[cfg(not(target_arch = "x86_64"))]
            PairKernel::Avx2 | PairKernel::Avx512 => false,
        }
    }
    /// The kernel for this CPU: AVX2 where it has it (on the settled bed the eight AVX-512
    /// lanes measured no faster than four AVX2 ones, README "Benchmarks"), else four lanes
    /// in baseline registers.
    pub fn detect() -> PairKernel {
        [PairKernel::Avx2]
            .into_iter()
            .find(|k| k.available())
            .unwrap_or(PairKernel::Lanes4)
    }
    /// `detect`, or the kernel `DEMBAL_PAIR_KERNEL` names.
    pub fn from_env() -> Result<PairKernel, String> {
        Self::parse(std::env::var(Self::ENV).ok().as_deref())
    }
    /// The kernel a value of `DEMBAL_PAIR_KERNEL` names (`None`: `detect`).
    pub fn parse(value: Option<&str>) -> Result<PairKernel, String> {
        let Some(v) = value else {
            return Ok(Self::detect());
        };
        let list = |f: fn(&PairKernel) -> bool| {
            Self::ALL
                .iter()
                .filter(|k| f(k))
                .map(|k| k.name())
                .collect::<Vec<_>>()
                .join(", ")
        };
        let k = Self::ALL
            .into_iter()
            .find(|k| k.name() == v)
            .ok_or_else(|| {
                format!(
                    "environment variable {}: unknown pair kernel {v:?}; allowed: {}",
                    Self::ENV,
                    list(|_| true)
                )
            })?;
        if !k.available() {
            return Err(format!(
                "environment variable {}: pair kernel {v:?} needs an instruction set this CPU \
                 lacks; available here: {}",
                Self::ENV,
                list(|k| k.available())
            ));
        }
        Ok(k)
    }
    /// The kernel of this process: `from_env`, decided once.
    pub fn current() -> PairKernel {
        static KERNEL: OnceLock<PairKernel> = OnceLock::new();
        *KERNEL.get_or_init(|| Self::from_env().unwrap_or_else(|e| panic!("{e}")))
    }
}

/// The closing half kick fused into the force stage (`compute`): gravity and dt/2, and with
/// `drift = Some(dt)` the next step's opening half kick and drift as well, in the same pass
/// (what `integrate::kick_drift` would do at the next step's start, the same operations in
/// the same order: the same bits). A driver asks for the drift only when nothing reads the
/// state between the two steps (`Domain::end_step`).
#[derive(Clone, Copy, Debug)]
pub struct Kick {
    pub gravity: V3,
    pub half_dt: f64,
    pub drift: Option<f64>,
}

/// Work counters of one force evaluation.
#[derive(Clone, Copy, Debug, Default)]
pub struct ForceStats {
    pub pairs_checked: u64,
    pub contacts: u64,
    pub wall_contacts: u64,
}

/// Computes forces and torques on every owned particle of `p`, with rolling law `R` and
/// tangential law `T` (both compile-time: a law a scene does not use is not in the loop).
///
/// With `kick` it also applies the step's closing half kick to every particle once its force
/// is summed (pairs, then walls), and returns the blow-up check figures: one pass over the
/// particle arrays instead of two (the wall pass reads only the particles near a wall). The
/// arithmetic is exactly that of a separate half kick followed by a check pass (same
/// operations, same order).
pub fn compute<R: Rolling, T: Tangential>(
    c: &mut Contacts,
    p: &mut Particles,
    table: &PairTable,
    walls: &[Wall],
    frames: &[WallFrame],
    dt: f64,
    kick: Option<Kick>,
) -> (ForceStats, Option<KickCheck>) {
    // Periodic images are a compile-time choice too: a scene without periodic axes has no
    // slot shifts and runs the loop without them.
    compute_using::<R, T>(PairKernel::current(), c, p, table, walls, frames, dt, kick)
}

/// `compute` with the pair kernel given (every kernel gives the same bits).
#[allow(clippy::too_many_arguments)]
pub fn compute_using<R: Rolling, T: Tangential>(
    kernel: PairKernel,
    c: &mut Contacts,
    p: &mut Particles,
    table: &PairTable,
    walls: &[Wall],
    frames: &[WallFrame],
    dt: f64,
    kick: Option<Kick>,
) -> (ForceStats, Option<KickCheck>) {
    // The pair pass adds into every particle's force and torque (a ghost's are scratch),
    // from zero: the opening kick left the owned ones so (`Particles::sums_zero`).
    let from = if p.sums_zero { p.n_owned } else { 0 };
    p.force[from..].fill(V3::zeros());
    p.torque[from..].fill(V3::zeros());
    p.sums_zero = false;
    let (contacts, deep) = if c.image.is_empty() {
        pair_pass::<R, T, false>(kernel, c, p, table, dt)
    } else {
        pair_pass::<R, T, true>(kernel, c, p, table, dt)
    };
    let stats = ForceStats {
        pairs_checked: c.pairs.len() as u64,
        contacts,
        wall_contacts: 0,
    };
    let args = (c, p, table, walls, frames, dt, kick, stats, deep);
    match kernel {
        PairKernel::Scalar | PairKernel::Lanes4 => walls_kick::<R, T>(args),
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `pair_pass` asserted that the CPU has AVX2.
        PairKernel::Avx2 => unsafe { walls_kick_avx2::<R, T>(args) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `pair_pass` asserted that the CPU has AVX-512F.
        PairKernel::Avx512 => unsafe { walls_kick_avx512::<R, T>(args) },
        #[cfg(not(target_arch = "x86_64"))]
        PairKernel::Avx2 | PairKernel::Avx512 => unreachable!("checked by available"),
    }
}

/// What the wall pass and the kick need: the stores, the laws' inputs, the kick, and the pair
/// pass's figures.
type WallArgs<'a> = (
    &'a mut Contacts,
    &'a mut Particles,
    &'a PairTable,
    &'a [Wall],
    &'a [WallFrame],
    f64,
    Option<Kick>,
    ForceStats,
    f64,
);

fn walls_kick<R: Rolling, T: Tangential>(a: WallArgs) -> (ForceStats, Option<KickCheck>) {
    walls_and_kick::<R, T>(a.0, a.1, a.2, a.3, a.4, a.5, a.6, a.7, a.8)
}

// The wall pass and the kick compiled with the pair kernel's instruction set too (the same
// operations: three-component sums in wider registers).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn walls_kick_avx2<R: Rolling, T: Tangential>(a: WallArgs) -> (ForceStats, Option<KickCheck>) {
    walls_and_kick::<R, T>(a.0, a.1, a.2, a.3, a.4, a.5, a.6, a.7, a.8)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn walls_kick_avx512<R: Rolling, T: Tangential>(a: WallArgs) -> (ForceStats, Option<KickCheck>) {
    walls_and_kick::<R, T>(a.0, a.1, a.2, a.3, a.4, a.5, a.6, a.7, a.8)
}

/// The pair pass with the kernel given; returns the touching contacts and the deepest
/// overlap figure (`KickCheck::deep`).
fn pair_pass<R: Rolling, T: Tangential, const PERIODIC: bool>(
    kernel: PairKernel,
    c: &mut Contacts,
    p: &mut Particles,
    table: &PairTable,
    dt: f64,
) -> (u64, f64) {
    assert!(
        kernel.available(),
        "pair kernel {} not available",
        kernel.name()
    );
    match kernel {
        PairKernel::Scalar => pairs_scalar::<R, T, PERIODIC>(c, p, table, dt),
        PairKernel::Lanes4 => pairs_lanes::<R, T, PERIODIC, 4>(c, p, table, dt),
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `available` checked above that the CPU has AVX2.
        PairKernel::Avx2 => unsafe { pairs_avx2::<R, T, PERIODIC>(c, p, table, dt) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `available` checked above that the CPU has AVX-512F.
        PairKernel::Avx512 => unsafe { pairs_avx512::<R, T, PERIODIC>(c, p, table, dt) },
        #[cfg(not(target_arch = "x86_64"))]
        PairKernel::Avx2 | PairKernel::Avx512 => unreachable!("checked by available"),
    }
}

// The same generic body compiled with wider registers: `#[inline(always)]` puts the whole
// pass (lane operations included) inside these functions, so it is all compiled for their
// instruction set. No "fma" here: Rust never fuses a multiply and an add on its own, and the
// feature stays out so that nothing could.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn pairs_avx2<R: Rolling, T: Tangential, const PERIODIC: bool>(
    c: &mut Contacts,
    p: &mut Particles,
    table: &PairTable,
    dt: f64,
) -> (u64, f64) {
    pairs_lanes::<R, T, PERIODIC, 4>(c, p, table, dt)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn pairs_avx512<R: Rolling, T: Tangential, const PERIODIC: bool>(
    c: &mut Contacts,
    p: &mut Particles,
    table: &PairTable,
    dt: f64,
) -> (u64, f64) {
    pairs_lanes::<R, T, PERIODIC, 8>(c, p, table, dt)
}

/// The distance test of slot `s`: the separation vector (across a periodic face: to the
/// higher-id particle's image, the same bits on every rank that computes the pair,
/// `dem::periodic`), its squared length and the sum of radii.
#[inline(always)]
fn separation<const PERIODIC: bool>(c: &Contacts, p: &Particles, s: usize) -> (V3, f64, f64) {
    let shift = if PERIODIC {
        &c.offsets[c.image[s] as usize]
    } else {
        &ZERO
    };
    separation_of::<PERIODIC>(c.pairs[s], shift, &p.pos, &p.radius)
}

static ZERO: V3 = V3::new(0.0, 0.0, 0.0);

/// `separation` of the pair `(a, b)` with its image shift (unused without `PERIODIC`), on
/// the arrays themselves: the one body of the distance test, for the loops that take their
/// slices once.
#[inline(always)]
fn separation_of<const PERIODIC: bool>(
    (a, b): (u32, u32),
    shift: &V3,
    pos: &[V3],
    radius: &[f64],
) -> (V3, f64, f64) {
    let (a, b) = (a as usize, b as usize);
    let d = if PERIODIC {
        (pos[b] + shift) - pos[a]
    } else {
        pos[b] - pos[a]
    };
    (d, d.norm_squared(), radius[a] + radius[b])
}

/// Slots per block of the distance tests.
const BLOCK: usize = 256;

/// The first pass: every slot's distance test, in slot order. A slot that stops touching
/// forgets its history and gives its entry back, reading entry 0's zeros from then on; one
/// that starts touching takes an entry and starts without history. The touching slots go to
/// `c.touching`, written without a branch on the test (whether a slot touches is a coin flip
/// the branch predictor cannot learn).
///
/// The slots go in blocks: a block's tests read only positions, radii and entries, through
/// slices, and write the touching slots and the block's changes of state without a branch
/// or a call, so nothing the loop reads can change under it and its counters and arrays
/// stay in registers (inlined into the lane kernel, or with a call in the loop, they were
/// spilled to the stack: a store and a load per slot on the loop's critical path). Then the
/// block's few changes are applied, in slot order: the same starts and stops in the same
/// order as when each was applied at its test, so the same entries.
///
/// This tests the slots `slots` and appends their touching ones to `c.touching`; `fetch` is
/// the next far particle to fetch (`Contacts::far`), carried from one span to the next.
#[inline(never)]
fn touching_slots<const PERIODIC: bool>(
    c: &mut Contacts,
    p: &Particles,
    slots: std::ops::Range<usize>,
    fetch: &mut usize,
) {
    let n = slots.end;
    let mut touching = std::mem::take(&mut c.touching);
    // A block's touching slots are written to `block` (up to one per slot, plus the one
    // written past the last), then appended: the list holds only the touching slots (about
    // two of three on a settled bed), not room for every slot, and is not zeroed each step.
    let mut block = [0u32; BLOCK + 1];
    let mut changed = [0u32; BLOCK + 1];
    for start in slots.step_by(BLOCK) {
        let end = (start + BLOCK).min(n);
        // Fetched a block ahead: the next block's far particles arrive while this one runs.
        while let Some(&(s, j)) = c.far.get(*fetch) {
            if s as usize >= end + BLOCK {
                break;
            }
            prefetch(&p.pos, j as usize);
            prefetch(&p.radius, j as usize);
            *fetch += 1;
        }
        let mut nc = 0;
        {
            let (pairs, entry) = (&c.pairs[start..end], &c.entry[start..end]);
            let (image, offsets) = if PERIODIC {
                (&c.image[start..end], &c.offsets[..])
            } else {
                (&[][..], &[][..])
            };
            let (pos, radius) = (&p.pos[..], &p.radius[..]);
            let mut count = 0;
            for k in 0..end - start {
                let sh = if PERIODIC {
                    &offsets[image[k] as usize]
                } else {
                    &ZERO
                };
                let (_, d2, rsum) = separation_of::<PERIODIC>(pairs[k], sh, pos, radius);
                // Negated so that a NaN distance counts as touching, as in `pairs_scalar`.
                #[allow(clippy::neg_cmp_op_on_partial_ord)]
                let touches = !(d2 >= rsum * rsum);
                let s = (start + k) as u32;
                changed[nc] = s;
                nc += usize::from(touches != (entry[k] != 0));
                block[count] = s;
                count += usize::from(touches);
            }
            if touching.capacity() - touching.len() < count {
                // A sixteenth more, not a doubling: the count moves slowly from step to step.
                touching.reserve_exact(count + touching.len() / 16);
            }
            touching.extend_from_slice(&block[..count]);
        }
        for &s in &changed[..nc] {
            let s = s as usize;
            if c.is_active(s) {
                c.stop(s);
            } else {
                c.start(s);
            }
        }
    }
    c.touching = touching;
}

/// How many chunks ahead the lane pass fetches its contacts' lower-index ends.
const LEAD: usize = 8;

/// Asks the cache for what the pair pass reads and writes of particle `j` (a hint: no
/// effect on any result).
#[inline(always)]
fn prefetch_particle(p: &Particles, j: usize) {
    prefetch(&p.pos, j);
    prefetch(&p.radius, j);
    prefetch(&p.vel, j);
    prefetch(&p.omega, j);
    prefetch(&p.force, j);
    prefetch(&p.torque, j);
    prefetch(&p.mass, j);
    prefetch(&p.material, j);
}

#[inline(always)]
fn prefetch<X>(v: &[X], i: usize) {
    #[cfg(target_arch = "x86_64")]
    if let Some(x) = v.get(i) {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        // SAFETY: a prefetch reads nothing and cannot fault; SSE is in every x86-64 CPU.
        unsafe { _mm_prefetch::<_MM_HINT_T0>((x as *const X).cast::<i8>()) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (v, i);
}

/// Every slot one at a time (the reference: the force loop as it was before lanes).
#[inline(always)]
fn pairs_scalar<R: Rolling, T: Tangential, const PERIODIC: bool>(
    c: &mut Contacts,
    p: &mut Particles,
    table: &PairTable,
    dt: f64,
) -> (u64, f64) {
    let (mut contacts, mut deep) = (0u64, f64::NEG_INFINITY);
    for s in 0..c.pairs.len() {
        let (d, d2, rsum) = separation::<PERIODIC>(c, p, s);
        if d2 >= rsum * rsum {
            if c.is_active(s) {
                c.stop(s);
            }
            continue;
        }
        if !c.is_active(s) {
            c.start(s);
        }
        contacts += 1;
        deep = deep.max(pair_scalar::<R, T>(c, p, table, s, &d, d2, dt));
    }
    (contacts, deep)
}

/// Slots tested per span of the pair pass: their touching ones are computed before the next
/// span is tested, while the span's particles are still in the core's cache (about a
/// thousand particles and their slots, a few hundred kilobytes).
const SPAN: usize = 16 * BLOCK;

/// The touching slots found (`touching_slots`) a span at a time and computed N at a time
/// after each span; the last fewer than N one by one at the end. The chunks of N are those
/// of the whole touching list (a span's last incomplete chunk waits for the next span), so
/// every contact is computed by the same lanes in the same order as over the whole list.
#[inline(always)]
fn pairs_lanes<R: Rolling, T: Tangential, const PERIODIC: bool, const N: usize>(
    c: &mut Contacts,
    p: &mut Particles,
    table: &PairTable,
    dt: f64,
) -> (u64, f64) {
    let n = c.pairs.len();
    c.touching.clear();
    let mut far = 0;
    let mut done = 0;
    let mut deep_l = Lanes::<N>::splat(f64::NEG_INFINITY);
    for start in (0..n).step_by(SPAN) {
        touching_slots::<PERIODIC>(c, p, start..(start + SPAN).min(n), &mut far);
        let touching = std::mem::take(&mut c.touching);
        done += lane_chunks::<R, T, PERIODIC, N>(c, p, table, dt, &touching, done, &mut deep_l);
        c.touching = touching;
    }
    let touching = std::mem::take(&mut c.touching);
    let mut deep = f64::NEG_INFINITY;
    for &s in &touching[done..] {
        let s = s as usize;
        let (d, d2, _) = separation::<PERIODIC>(c, p, s);
        deep = deep.max(pair_scalar::<R, T>(c, p, table, s, &d, d2, dt));
    }
    for x in deep_l.0 {
        deep = deep.max(x);
    }
    let contacts = touching.len() as u64;
    c.touching = touching;
    (contacts, deep)
}

/// The whole chunks of N of `touching[from..]` through the lane kernel; returns how many
/// slots it computed (a multiple of N).
#[inline(always)]
fn lane_chunks<R: Rolling, T: Tangential, const PERIODIC: bool, const N: usize>(
    c: &mut Contacts,
    p: &mut Particles,
    table: &PairTable,
    dt: f64,
    touching: &[u32],
    from: usize,
    deep_l: &mut Lanes<N>,
) -> usize {
    let touching = &touching[from..];
    let chunks = touching.chunks_exact(N);
    let computed = touching.len() - chunks.remainder().len();
    // The build lists far particles only on a store large enough to fetch ahead.
    let fetch = !c.far.is_empty();
    for (k, chunk) in chunks.enumerate() {
        let slots: [usize; N] = std::array::from_fn(|l| chunk[l] as usize);
        // On a store larger than the caches, the other ends of the contacts a few chunks
        // ahead fetched now: the pass streams through the later ends' arrays (the hardware
        // fetches those ahead itself); the lower index is an owned pair's earlier end (the
        // store keeps its owned particles in the order of the sums, `Store::sort_owned`),
        // behind the stream, in the last-level cache if not evicted to memory yet.
        if fetch {
            if let Some(ahead) = touching.get((k + LEAD) * N..(k + LEAD + 1) * N) {
                for &s in ahead {
                    let (a, b) = c.pairs[s as usize];
                    prefetch_particle(p, a.min(b) as usize);
                }
            }
        }
        let x = pair_lanes::<R, T, PERIODIC, N>(c, p, table, &slots, dt);
        *deep_l = Lanes::select(x.gt(*deep_l), x, *deep_l);
    }
    computed
}

/// One touching slot through the scalar kernel; returns its overlap figure for
/// `KickCheck::deep`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn pair_scalar<R: Rolling, T: Tangential>(
    c: &mut Contacts,
    p: &mut Particles,
    table: &PairTable,
    s: usize,
    d: &V3,
    d2: f64,
    dt: f64,
) -> f64 {
    let (a, b) = c.pairs[s];
    let (a, b) = (a as usize, b as usize);
    let (ra, rb) = (p.radius[a], p.radius[b]);
    let rsum = ra + rb;
    let dist = d2.sqrt();
    // Coincident centres have no normal; pick a fixed one so the result stays defined. One
    // division, then products (three divisions cost more than the rest of the normal).
    let n = if dist > 0.0 {
        d * (1.0 / dist)
    } else {
        V3::z()
    };
    let (ma, mb) = (p.mass[a], p.mass[b]);
    let (r_eff, m_eff) = harmonic(ra, rb, rsum, ma, mb);
    let (wa, wb) = (p.omega[a], p.omega[b]);
    let v_rot = (wa * ra + wb * rb).cross(&n);
    // Without a tangential law only the normal velocity matters, and v_rot is normal to n.
    let v_ij = if T::ACTIVE {
        p.vel[a] - p.vel[b] + v_rot
    } else {
        p.vel[a] - p.vel[b]
    };
    let input = ContactInput {
        n,
        delta_n: rsum - dist,
        r_eff,
        m_eff,
        v_ij,
        v_rot,
        w_rel: wa - wb,
        r_i: ra,
        m_i: ma,
        r_j: rb,
        m_j: mb,
    };
    let params = table.get(p.material[a], p.material[b]);
    let mut hist = c.history(s);
    let out = hertz_mindlin::<R, T>(params, &input, &mut hist, dt);
    c.set_history(s, &hist);
    let (t_lo, t_hi) = if T::ACTIVE {
        let nxft = n.cross(&out.f_t);
        (nxft * ra + out.m_roll, nxft * rb - out.m_roll)
    } else {
        (out.m_roll, -out.m_roll)
    };
    add_pair(p, a, b, &out.force, &t_lo, &t_hi);
    0.5 * rsum - dist
}

/// The effective radius and mass of a pair, r_a r_b / (r_a + r_b) and m_a m_b / (m_a + m_b),
/// from one division shared by both (written once for the scalar and the lane kernels, so
/// both give the same bits).
#[inline(always)]
fn harmonic<X>(ra: X, rb: X, rsum: X, ma: X, mb: X) -> (X, X)
where
    X: Copy + From<f64> + Add<Output = X> + Mul<Output = X> + Div<Output = X>,
{
    let msum = ma + mb;
    let q = X::from(1.0) / (rsum * msum);
    (ra * rb * (msum * q), ma * mb * (rsum * q))
}

/// Lane l of each field: `f(l)`, built from registers (one load per lane, no round trip
/// through memory).
#[inline(always)]
fn lanes<const N: usize>(f: impl Fn(usize) -> f64) -> Lanes<N> {
    Lanes(std::array::from_fn(f))
}

#[inline(always)]
fn lanes3<const N: usize>(v: &[V3], ix: &[usize; N]) -> V3L<N> {
    V3L {
        x: lanes(|l| v[ix[l]].x),
        y: lanes(|l| v[ix[l]].y),
        z: lanes(|l| v[ix[l]].z),
    }
}

/// N touching slots through the lane kernel: `pair_scalar` of each, lane by lane the same
/// operations (the inputs gathered into lanes, the results added to the particles lane by
/// lane).
#[inline(always)]
#[allow(clippy::needless_range_loop)]
fn pair_lanes<R: Rolling, T: Tangential, const PERIODIC: bool, const N: usize>(
    c: &mut Contacts,
    p: &mut Particles,
    table: &PairTable,
    slots: &[usize; N],
    dt: f64,
) -> Lanes<N> {
    let a: [usize; N] = std::array::from_fn(|l| c.pairs[slots[l]].0 as usize);
    let b: [usize; N] = std::array::from_fn(|l| c.pairs[slots[l]].1 as usize);
    let (pa, pb) = (lanes3(&p.pos, &a), lanes3(&p.pos, &b));
    let d = if PERIODIC {
        let code: [usize; N] = std::array::from_fn(|l| c.image[slots[l]] as usize);
        (pb + lanes3(&c.offsets, &code)) - pa
    } else {
        pb - pa
    };
    let d2 = d.norm_squared();
    let ra = lanes(|l| p.radius[a[l]]);
    let rb = lanes(|l| p.radius[b[l]]);
    let ma = lanes(|l| p.mass[a[l]]);
    let mb = lanes(|l| p.mass[b[l]]);
    let (wa, wb) = (lanes3(&p.omega, &a), lanes3(&p.omega, &b));
    let rsum = ra + rb;
    let dist = d2.sqrt();
    let n = V3L::select(
        dist.gt(Lanes::splat(0.0)),
        &(d * (Lanes::splat(1.0) / dist)),
        &V3L::splat(&V3::z()),
    );
    let (r_eff, m_eff) = harmonic(ra, rb, rsum, ma, mb);
    let v_rot = (wa * ra + wb * rb).cross(&n);
    let v_ij = if T::ACTIVE {
        lanes3(&p.vel, &a) - lanes3(&p.vel, &b) + v_rot
    } else {
        lanes3(&p.vel, &a) - lanes3(&p.vel, &b)
    };
    let input = InputLanes {
        n,
        delta_n: rsum - dist,
        r_eff,
        m_eff,
        v_ij,
        v_rot,
        w_rel: wa - wb,
        r_i: ra,
        m_i: ma,
        r_j: rb,
        m_j: mb,
    };
    // One material pair in every lane (the common case) is one set of constants for all.
    let mat: [(u16, u16); N] = std::array::from_fn(|l| (p.material[a[l]], p.material[b[l]]));
    let params = if mat.iter().all(|&m| m == mat[0]) {
        PairLanes::splat(table.get(mat[0].0, mat[0].1))
    } else {
        PairLanes::gather(std::array::from_fn(|l| table.get(mat[l].0, mat[l].1)))
    };
    // Each touching slot's entry: its springs.
    let e: [usize; N] = std::array::from_fn(|l| c.entry[slots[l]] as usize);
    let mut hist = HistoryLanes {
        tangential: V3L {
            x: lanes(|l| c.tangential[e[l]].x),
            y: lanes(|l| c.tangential[e[l]].y),
            z: lanes(|l| c.tangential[e[l]].z),
        },
        rolling: if c.spring {
            V3L {
                x: lanes(|l| c.rolling[e[l]].x),
                y: lanes(|l| c.rolling[e[l]].y),
                z: lanes(|l| c.rolling[e[l]].z),
            }
        } else {
            V3L::zeros()
        },
    };
    let out = hertz_mindlin_lanes::<R, T, N>(&params, &input, &mut hist, dt);
    let (t_lo, t_hi) = if T::ACTIVE {
        let nxft = n.cross(&out.f_t);
        (nxft * ra + out.m_roll, nxft * rb - out.m_roll)
    } else {
        (out.m_roll, -out.m_roll)
    };
    // Lane by lane: the slots' order, which is the order of the sums.
    for l in 0..N {
        add_pair(
            p,
            a[l],
            b[l],
            &out.force.lane(l),
            &t_lo.lane(l),
            &t_hi.lane(l),
        );
        let e = e[l];
        c.tangential[e] = hist.tangential.lane(l);
        if c.spring {
            c.rolling[e] = hist.rolling.lane(l);
        }
    }
    0.5 * rsum - dist
}

/// A touching pair's result added to its two particles: the force on the lower-id one `a`
/// (the other gets its negative) and each one's torque.
#[inline(always)]
fn add_pair(p: &mut Particles, a: usize, b: usize, f: &V3, t_lo: &V3, t_hi: &V3) {
    p.force[a] += f;
    p.torque[a] += t_lo;
    p.force[b] -= f;
    p.torque[b] += t_hi;
}

/// Every owned particle's wall contacts added to its pair sum, and the fused kick.
///
/// Two loops: the wall contacts of the particles that have wall candidates (a minority: the
/// particles within a cutoff of a wall), added to their sums in candidate order; then the
/// kick of every particle, over slices taken once and without a call, so its sums and
/// arrays stay in registers (with the wall contacts in the same loop, a call to the wall
/// geometry per candidate, the force, the kinetic energy and the mass sums went through the
/// stack at every particle). A particle's force is its pair sum plus its wall forces in
/// candidate order either way, and the kick reads only the particle's own state: the same
/// operations in the same order, the same bits.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn walls_and_kick<R: Rolling, T: Tangential>(
    c: &mut Contacts,
    p: &mut Particles,
    table: &PairTable,
    walls: &[Wall],
    frames: &[WallFrame],
    dt: f64,
    kick: Option<Kick>,
    mut stats: ForceStats,
    mut deep: f64,
) -> (ForceStats, Option<KickCheck>) {
    for i in 0..p.n_owned {
        let (k0, k1) = (c.wall_start[i] as usize, c.wall_start[i + 1] as usize);
        if k0 == k1 {
            continue;
        }
        // The pair pass's sum, in the partners' order.
        let mut f = p.force[i];
        let mut t = p.torque[i];
        let (ri, mi) = (p.radius[i], p.mass[i]);
        for k in k0..k1 {
            let w = c.wall[k] as usize;
            let frame = &frames[w];
            let contact = if frame.active {
                walls[w].contact(frame, &p.pos[i], ri)
            } else {
                None
            };
            let Some(wc) = contact else {
                c.wall_active[k] = false;
                continue;
            };
            if !c.wall_active[k] {
                c.set_wall_history(k, &History::default());
                c.wall_active[k] = true;
            }
            stats.wall_contacts += 1;
            deep = deep.max(wc.delta_n - ri);
            let wi = p.omega[i];
            let v_rot = (wi * ri).cross(&wc.n);
            let input = ContactInput {
                n: wc.n,
                delta_n: wc.delta_n,
                r_eff: ri,
                m_eff: mi,
                v_ij: if T::ACTIVE {
                    p.vel[i] - wc.v_wall + v_rot
                } else {
                    p.vel[i] - wc.v_wall
                },
                v_rot,
                w_rel: wi - wc.w_wall,
                r_i: ri,
                m_i: mi,
                r_j: 0.0,
                m_j: f64::INFINITY,
            };
            let params = table.get(p.material[i], walls[w].material);
            let mut hist = c.wall_history(k);
            let out = hertz_mindlin::<R, T>(params, &input, &mut hist, dt);
            c.set_wall_history(k, &hist);
            f += out.force;
            if T::ACTIVE {
                t += wc.n.cross(&out.f_t) * ri + out.m_roll;
            } else {
                t += out.m_roll;
            }
        }
        p.force[i] = f;
        p.torque[i] = t;
    }
    (stats, kick.map(|k| kick_pass(p, k, deep)))
}

/// The closing half kick of every owned particle with its summed force, and with `k.drift`
/// the next step's opening kick and drift too (which leaves the sums zero); `deep` is the
/// force pass's deepest overlap, passed through to the check.
#[inline(always)]
fn kick_pass(p: &mut Particles, k: Kick, deep: f64) -> KickCheck {
    let n = p.n_owned;
    let (mut a, c) = integrate::split(p);
    // Blow-up check figures (four independent max lanes).
    let mut vmax = [0.0f64; 4];
    let mut moved = [0.0f64; 4];
    let mut bad = false;
    let (mut ke, mut mass) = (0.0f64, 0.0f64);
    for i in 0..n {
        let (ri, mi) = (c.radius[i], c.mass[i]);
        let f = a.force[i];
        let t = a.torque[i];
        let acc = (f * c.inv_mass[i] + k.gravity) * k.half_dt;
        let b = t * (c.inv_inertia[i] * k.half_dt);
        let v = a.vel[i] + acc;
        let w = a.omega[i] + b;
        let (v2, w2) = (v.norm_squared(), w.norm_squared() * ri * ri);
        let s2 = v2 + w2;
        bad |= s2.is_nan();
        let l = i & 3;
        vmax[l] = if s2 > vmax[l] { s2 } else { vmax[l] };
        ke += mi * (v2 + 0.4 * w2);
        mass += mi;
        if let Some(dt) = k.drift {
            // The next step's opening kick with the same force (hence the same acc and b,
            // what `integrate::kick_drift` adds) and its drift; the sums left zero.
            let d2 = a.drift(i, v + acc, w + b, dt);
            moved[l] = if d2 > moved[l] { d2 } else { moved[l] };
            continue;
        }
        a.vel[i] = v;
        a.omega[i] = w;
    }
    if k.drift.is_some() {
        p.sums_zero = true;
    }
    KickCheck {
        vmax2: if bad {
            f64::NAN
        } else {
            vmax[0].max(vmax[1]).max(vmax[2].max(vmax[3]))
        },
        kinetic: 0.5 * ke,
        mass,
        deep,
        moved2: k
            .drift
            .map(|_| moved[0].max(moved[1]).max(moved[2].max(moved[3]))),
    }
}

#[cfg(test)]
mod tests {
    //! Every pair kernel this CPU runs against the scalar one on a random dense store: forces,
    //! torques, kicked velocities and histories bit for bit, for every rolling
    //! law (uniform and mixed) and both tangential laws, with and without periodic shifts.
    use super::*;
    use crate::dem::contact::{
        ConstantRolling, DynRolling, EpsdRolling, HistoryTangential, NoRolling, NoTangential,
        ViscousRolling,
    };
    use crate::dem::material::{Material, RollingLaw};
    use crate::dem::neighbour::{CellGrid, HistoryRows};
    use crate::dem::particles::ParticleState;
    use crate::dem::periodic::{CODES, NO_SHIFT};
    use crate::util::Rng;

    /// The side of the cube that holds `n` particles at `store`'s density (600 in 20 mm).
    fn side(n: u64) -> f64 {
        0.02 * (n as f64 / 600.0).cbrt()
    }

    /// The cell grid `store` builds its lists on.
    fn grid(n: u64) -> CellGrid {
        let side = side(n);
        CellGrid::new(V3::zeros(), V3::new(side, side, side), 2.5e-3)
    }

    /// `n` particles in a cube of the same density at every `n` (600 in 20 mm).
    fn store(seed: u64, spring: bool, n: u64) -> (Contacts, Particles) {
        let mut rng = Rng::new(seed);
        let mut p = Particles::default();
        let side = side(n);
        for id in 0..n {
            let r = rng.uniform(0.8e-3, 1.2e-3);
            p.push_owned(&ParticleState {
                id,
                key: crate::dem::NO_KEY,
                pos: V3::new(
                    rng.uniform(0.0, side),
                    rng.uniform(0.0, side),
                    rng.uniform(0.0, side),
                ),
                vel: V3::new(
                    rng.uniform(-0.3, 0.3),
                    rng.uniform(-0.3, 0.3),
                    rng.uniform(-0.3, 0.3),
                ),
                // Every fifth particle does not spin (rolling's w == 0 case between two).
                omega: if id % 5 == 0 {
                    V3::zeros()
                } else {
                    V3::new(
                        rng.uniform(-80.0, 80.0),
                        rng.uniform(-80.0, 80.0),
                        rng.uniform(-80.0, 80.0),
                    )
                },
                radius: r,
                mass: 2500.0 * 4.0 / 3.0 * std::f64::consts::PI * r * r * r,
                material: (id % 2) as u16,
            });
        }
        // Two coincident centres (the fixed normal).
        p.pos[1] = p.pos[0];
        let grid = grid(n);
        let mut c = Contacts::default();
        c.spring = spring;
        c.build(
            &p,
            &grid,
            2e-4,
            &[],
            &[],
            &HistoryRows::empty(p.n_owned),
            None,
        );
        // A store this small fetches nothing ahead. Its far particles, were it larger
        // (`Contacts::far`): each listed once, in slot order, at the first slot that holds it.
        assert!(c.far.is_empty());
        let place = crate::dem::order::places(&p, None);
        let far = crate::dem::neighbour::far_particles(&c.pairs, &place, p.n_owned);
        let mut first = vec![usize::MAX; p.len()];
        for (s, &(a, b)) in c.pairs.iter().enumerate().rev() {
            first[a as usize] = s;
            first[b as usize] = s;
        }
        assert!(far.len() > 100, "only {} far particles", far.len());
        assert!(far.windows(2).all(|w| w[0].0 <= w[1].0 && w[0] != w[1]));
        for &(s, j) in &far {
            assert_eq!(first[j as usize], s as usize, "particle {j}");
        }
        // Some slots carry history (a long spring slides), some start new.
        for s in 0..c.pairs.len() {
            if rng.next_f64() < 0.6 {
                c.start(s);
                let scale = if rng.next_f64() < 0.2 { 1e-3 } else { 1e-6 };
                let tangential = V3::new(
                    rng.uniform(-scale, scale),
                    rng.uniform(-scale, scale),
                    rng.uniform(-scale, scale),
                );
                let rolling = if spring {
                    V3::new(
                        rng.uniform(-1e-6, 1e-6),
                        rng.uniform(-1e-6, 1e-6),
                        rng.uniform(-1e-6, 1e-6),
                    )
                } else {
                    V3::zeros()
                };
                c.set_history(
                    s,
                    &History {
                        tangential,
                        rolling,
                    },
                );
            }
        }
        (c, p)
    }

    /// A build gives the carried contacts their entries in slot order, so that the pair pass
    /// reads the springs as a stream, and each slot its own spring back. (In row order, as
    /// before, a pair found in its earlier end's row took an entry out of slot order.)
    #[test]
    fn a_build_gives_the_carried_springs_entries_in_slot_order() {
        let n = 2000;
        let (c0, p) = store(3, true, n);
        let grid = grid(n);
        let mut c = Contacts::default();
        c.spring = true;
        c.build(&p, &grid, 2e-4, &[], &[], &c0.export_history(&p), None);
        assert_eq!(c.pairs, c0.pairs);
        let entries: Vec<u32> = c.entry.iter().copied().filter(|&e| e != 0).collect();
        assert!(entries.len() > 1000, "only {} carried", entries.len());
        assert!(
            entries.windows(2).all(|w| w[0] < w[1]),
            "entries out of slot order"
        );
        for s in 0..c.pairs.len() {
            assert_eq!(c.is_active(s), c0.is_active(s), "slot {s}");
            assert_eq!(c.history(s), c0.history(s), "slot {s}");
        }
    }

    fn table(laws: [RollingLaw; 2]) -> PairTable {
        let m = |e: f64, mu: f64| Material {
            name: "m".into(),
            density: 2500.0,
            youngs_modulus: 5e7 * e,
            poisson: 0.3,
            restitution: 0.5 * e,
            friction: mu,
            rolling_friction: 0.1 * e,
        };
        PairTable::new(&[m(1.0, 0.5), m(1.5, 0.3)], 0.3, move |a, b| {
            laws[(a + b) % 2]
        })
    }

    fn bits(v: &[V3]) -> Vec<[u64; 3]> {
        v.iter()
            .map(|x| [x.x.to_bits(), x.y.to_bits(), x.z.to_bits()])
            .collect()
    }

    fn run<R: Rolling, T: Tangential>(laws: [RollingLaw; 2], periodic: bool, n: u64) {
        let t = table(laws);
        let (mut c0, p0) = store(7, t.keeps_rolling_spring(), n);
        if periodic {
            let mut rng = Rng::new(9);
            // Arbitrary offsets (the kernels must agree on any), the no-shift code's zero.
            c0.offsets = (0..CODES)
                .map(|k| {
                    if k == NO_SHIFT {
                        V3::zeros()
                    } else {
                        V3::new(rng.uniform(-1e-3, 1e-3), 0.0, rng.uniform(-1e-3, 1e-3))
                    }
                })
                .collect();
            c0.image = (0..c0.pairs.len())
                .map(|s| if s % 3 == 0 { (s % 26) as u8 } else { NO_SHIFT })
                .collect();
        }
        let kick = Some(Kick {
            gravity: V3::new(0.0, 0.0, -9.81),
            half_dt: 0.5e-6,
            drift: None,
        });
        let mut reference = None;
        for kernel in PairKernel::ALL.into_iter().filter(|k| k.available()) {
            let (mut c, mut p) = (c0.clone(), p0.clone());
            // Two force passes: the second sees the first's histories and transitions.
            let mut checks = Vec::new();
            for _ in 0..2 {
                let (st, k) =
                    compute_using::<R, T>(kernel, &mut c, &mut p, &t, &[], &[], 1e-6, kick);
                let k = k.expect("kick");
                checks.push((
                    st.contacts,
                    k.vmax2.to_bits(),
                    k.kinetic.to_bits(),
                    k.deep.to_bits(),
                ));
            }
            let hist: Vec<V3> = (0..c.pairs.len())
                .map(|s| c.history(s))
                .flat_map(|h| [h.tangential, h.rolling])
                .collect();
            let got = (
                bits(&p.force),
                bits(&p.torque),
                bits(&p.vel),
                bits(&p.omega),
                bits(&hist),
                (0..c.pairs.len())
                    .map(|s| c.is_active(s))
                    .collect::<Vec<_>>(),
                checks,
            );
            match &reference {
                None => {
                    assert!(got.6[0].0 > 500, "too few contacts: {}", got.6[0].0);
                    reference = Some(got);
                }
                Some(r) => assert!(
                    *r == got,
                    "kernel {} differs from scalar ({laws:?}, periodic {periodic})",
                    kernel.name()
                ),
            }
        }
    }

    /// The next step's opening kick and drift fused into the force pass give the bits of the
    /// closing kick followed by `integrate::kick_drift`, and its displacement.
    #[test]
    fn the_fused_drift_gives_the_bits_of_a_separate_kick_and_drift() {
        let t = table([RollingLaw::Constant; 2]);
        let (c0, mut p0) = store(11, t.keeps_rolling_spring(), 600);
        let mut rng = Rng::new(3);
        for k in 0..p0.n_owned {
            p0.ref_pos[k] = p0.pos[k] + V3::new(rng.uniform(-1e-5, 1e-5), 0.0, 0.0);
        }
        let (g, h, dt) = (V3::new(0.0, 0.0, -9.81), 0.5e-6, 1e-6);
        let kick = |drift| {
            Some(Kick {
                gravity: g,
                half_dt: h,
                drift,
            })
        };
        let kernel = PairKernel::current();
        let run = |drift| {
            let (mut c, mut p) = (c0.clone(), p0.clone());
            let (_, k) = compute_using::<ConstantRolling, HistoryTangential>(
                kernel,
                &mut c,
                &mut p,
                &t,
                &[],
                &[],
                dt,
                kick(drift),
            );
            (p, k)
        };
        let (mut p1, k1) = run(None);
        let d2 = crate::dem::integrate::kick_drift(&mut p1, g, h, dt);
        let (p2, k2) = run(Some(dt));
        let (k1, k2) = (k1.expect("kick"), k2.expect("kick"));
        assert_eq!(k1.moved2, None);
        assert_eq!(k2.moved2.map(f64::to_bits), Some(d2.to_bits()));
        assert!(d2 > 0.0);
        assert_eq!(k1.vmax2.to_bits(), k2.vmax2.to_bits());
        assert_eq!(k1.kinetic.to_bits(), k2.kinetic.to_bits());
        let n = p1.n_owned;
        for (a, b) in [
            (&p1.pos, &p2.pos),
            (&p1.vel, &p2.vel),
            (&p1.omega, &p2.omega),
            (&p1.force, &p2.force),
            (&p1.torque, &p2.torque),
        ] {
            assert_eq!(bits(&a[..n]), bits(&b[..n]));
        }
        assert!(p1.sums_zero && p2.sums_zero);
    }

    #[test]
    fn every_pair_kernel_gives_the_scalar_bits() {
        use RollingLaw::*;
        for periodic in [false, true] {
            run::<NoRolling, HistoryTangential>([None, None], periodic, 600);
            run::<ConstantRolling, HistoryTangential>([Constant, Constant], periodic, 600);
            run::<ViscousRolling, HistoryTangential>([Viscous, Viscous], periodic, 600);
            run::<EpsdRolling, HistoryTangential>([Epsd, Epsd], periodic, 600);
            run::<DynRolling, HistoryTangential>([Constant, Epsd], periodic, 600);
            run::<DynRolling, HistoryTangential>([Viscous, None], periodic, 600);
            run::<ConstantRolling, NoTangential>([Constant, Constant], periodic, 600);
            run::<DynRolling, NoTangential>([Epsd, Viscous], periodic, 600);
        }
    }

    /// A store of more than two spans of slots (`SPAN`): the lanes' chunks run across the
    /// spans' ends (a span's last incomplete chunk waits for the next span's slots) and give
    /// the scalar bits.
    #[test]
    fn the_pair_pass_over_several_spans_gives_the_scalar_bits() {
        let (c, _) = store(7, false, 8000);
        assert!(c.pairs.len() > 2 * SPAN, "{} slots", c.pairs.len());
        for periodic in [false, true] {
            run::<ConstantRolling, HistoryTangential>([RollingLaw::Constant; 2], periodic, 8000);
            run::<EpsdRolling, HistoryTangential>([RollingLaw::Epsd; 2], periodic, 8000);
        }
    }

    #[test]
    fn a_bad_kernel_name_is_refused_with_the_allowed_ones() {
        assert_eq!(PairKernel::parse(None), Ok(PairKernel::detect()));
        assert!(PairKernel::detect().available());
        assert_eq!(PairKernel::parse(Some("scalar")), Ok(PairKernel::Scalar));
        let e = PairKernel::parse(Some("sse9")).unwrap_err();
        assert!(e.contains("DEMBAL_PAIR_KERNEL"), "{e}");
        assert!(e.contains("\"sse9\""), "{e}");
        assert!(e.contains("scalar, lanes4, avx2, avx512"), "{e}");
    }
}
