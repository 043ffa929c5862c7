//! Bytes held by the physics' arrays, structure by structure: each `Vec` of a store named,
//! with what its capacity holds (what the allocator gave it, the figure that counts) and what
//! its length uses (the rest is slack a trim would return). `Store::memory` lists every part;
//! the summary's `bytes_per_particle` is their sum, so a part cannot be left out of one and in
//! the other.

/// One structure's bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Part {
    /// `owner.field`, e.g. `contacts.tangential`.
    pub name: &'static str,
    /// Capacity times element size.
    pub bytes: usize,
    /// Length times element size.
    pub used: usize,
}

/// The part a `Vec` is.
pub fn part<T>(name: &'static str, v: &Vec<T>) -> Part {
    let size = std::mem::size_of::<T>();
    Part {
        name,
        bytes: v.capacity() * size,
        used: v.len() * size,
    }
}

/// The parts' capacity bytes summed.
pub fn total(parts: &[Part]) -> usize {
    parts.iter().map(|p| p.bytes).sum()
}
