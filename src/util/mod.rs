//! Small shared helpers with no physics in them, which every room may use (the bottom floor:
//! it imports nothing of the crate): a seeded random generator, the state digest, process
//! measurements (thread CPU time, peak memory), the binary's allocator and its setting
//! (`hugepages`, `reuse_freed_memory`), atomic file writes (`files`), canonical text of
//! values and column names (`text`), progress on stderr (`progress`), the one rule that turns
//! simulated time into steps (`time`), the one pattern for values chosen by name
//! (`choice`) and SIGUSR1 as a checkpoint request (`signal`).

pub mod choice;
pub mod files;
pub mod hugepages;
pub mod progress;
pub mod signal;
pub mod text;
pub mod time;

pub use choice::Choice;
pub use files::atomic_write;
pub use time::steps_in;

/// SplitMix64: tiny, seedable and good enough for jittering lattices. A run must be a pure
/// function of its seed, so nothing here reads the clock or the OS.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed ^ 0x9E37_79B9_7F4A_7C15)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }
}

/// FNV-1a over 64 bits, fed with exact bit patterns: two states hash equal only if every
/// field is bit-identical, which is what the decomposition-invariance contract asks for.
#[derive(Clone, Debug)]
pub struct Digest(u64);

impl Default for Digest {
    fn default() -> Self {
        Digest(0xcbf2_9ce4_8422_2325)
    }
}

impl Digest {
    pub fn u64(&mut self, v: u64) {
        for b in v.to_le_bytes() {
            self.0 ^= b as u64;
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01B3);
        }
    }
    pub fn f64(&mut self, v: f64) {
        self.u64(v.to_bits());
    }
    pub fn finish(&self) -> u64 {
        self.0
    }
    pub fn hex(&self) -> String {
        format!("{:016x}", self.0)
    }
}

/// CPU time consumed by the calling thread, in seconds. Virtual ranks are measured with this:
/// it counts the work of one rank even when the OS interleaves several on one core.
pub fn thread_cpu_time() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime only writes into the timespec we pass.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return 0.0;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// Keeps freed memory in the process for the next allocation instead of handing it back to
/// the kernel (glibc; elsewhere nothing). glibc serves a block above its mmap threshold (at
/// most 32 MB) with a fresh mapping and unmaps it when freed, so every large temporary (the
/// states gathered in id order at each sample, the metrics' store, a rebuild's new arrays)
/// is faulted in and zeroed by the kernel page by page again: at a million particles that
/// was a tenth of a run (README, "Cost per particle-step"), below the threshold nothing.
/// Blocks then come from the heap, which is not trimmed either, so the memory of the last
/// sample is there for the next one. Called once at the start of the program, before
/// anything large is allocated.
pub fn reuse_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets allocator parameters; an unsupported value is refused (the
    // return value, ignored: the defaults are then kept, which is only slower).
    unsafe {
        libc::mallopt(libc::M_MMAP_MAX, 0);
        libc::mallopt(libc::M_TRIM_THRESHOLD, libc::c_int::MAX);
    }
}

/// Peak resident memory of this process, in bytes (Linux reports ru_maxrss in KiB).
pub fn peak_memory_bytes() -> u64 {
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage only writes into the struct we pass.
    let rc = unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) };
    if rc != 0 {
        return 0;
    }
    ru.ru_maxrss.max(0) as u64 * 1024
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn rng_is_seeded() {
        let a: Vec<u64> = (0..4)
            .scan(Rng::new(7), |r, _| Some(r.next_u64()))
            .collect();
        let b: Vec<u64> = (0..4)
            .scan(Rng::new(7), |r, _| Some(r.next_u64()))
            .collect();
        let c: Vec<u64> = (0..4)
            .scan(Rng::new(8), |r, _| Some(r.next_u64()))
            .collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }
    #[test]
    fn digest_sees_one_bit() {
        let mut a = Digest::default();
        a.f64(1.0);
        let mut b = Digest::default();
        b.f64(f64::from_bits(1.0f64.to_bits() + 1));
        assert_ne!(a.finish(), b.finish());
    }
}
