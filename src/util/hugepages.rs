//! The binary's allocator: the system's, with every large block marked for transparent huge
//! pages. A million-particle run keeps several hundred MB of arrays that every step streams
//! through; in 4 KiB pages the translations of one pass do not fit the TLB, and where the
//! kernel gives huge pages only to memory that asks (`transparent_hugepage/enabled` set to
//! `madvise`, Debian's default) nothing asks. Marking a block changes only where its pages
//! come from, never its contents: the physics cannot see it (README, "Cost per
//! particle-step", has the measurement).

use std::alloc::{GlobalAlloc, Layout, System};

/// Blocks at least this large are marked: one huge page. Smaller ones cannot hold a whole
/// aligned huge page, so marking them would only split the heap's mapping.
const MARK_FROM: usize = 2 << 20;

/// The system allocator, with blocks of at least `MARK_FROM` bytes advised to use huge pages
/// (Linux; elsewhere exactly the system allocator).
pub struct HugePages;

impl HugePages {
    /// Marks the whole pages inside `[ptr, ptr + size)` for huge pages. The kernel uses
    /// them for the aligned 2 MiB extents inside the marked range that are faulted in after
    /// this (or collapses them later); the advice is a hint, and refusing it (an old kernel,
    /// THP disabled) leaves the block as it was, so the return value is ignored.
    fn mark(ptr: *mut u8, size: usize) {
        #[cfg(target_os = "linux")]
        if !ptr.is_null() && size >= MARK_FROM {
            const PAGE: usize = 4096;
            let start = (ptr as usize).div_ceil(PAGE) * PAGE;
            let end = (ptr as usize + size) / PAGE * PAGE;
            if end > start {
                // SAFETY: madvise with MADV_HUGEPAGE changes no contents and no protection;
                // the range lies inside a block this allocator just handed out.
                unsafe {
                    libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
                }
            }
        }
        #[cfg(not(target_os = "linux"))]
        let _ = (ptr, size);
    }
}

// SAFETY: every call is forwarded to `System` with the caller's layout; `mark` only advises
// the kernel about pages of the block returned.
unsafe impl GlobalAlloc for HugePages {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let ptr = unsafe { System.alloc(layout) };
        Self::mark(ptr, layout.size());
        ptr
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let ptr = unsafe { System.alloc_zeroed(layout) };
        Self::mark(ptr, layout.size());
        ptr
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let new = unsafe { System.realloc(ptr, layout, new_size) };
        Self::mark(new, new_size);
        new
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn large_and_small_blocks_keep_their_contents() {
        for size in [64, MARK_FROM - 1, MARK_FROM, 3 * MARK_FROM + 17] {
            let layout = Layout::from_size_align(size, 8).unwrap();
            unsafe {
                let p = HugePages.alloc_zeroed(layout);
                assert!(!p.is_null());
                assert!((0..size).step_by(4093).all(|i| *p.add(i) == 0));
                for i in (0..size).step_by(4093) {
                    *p.add(i) = (i % 251) as u8;
                }
                let q = HugePages.realloc(p, layout, 2 * size);
                assert!((0..size)
                    .step_by(4093)
                    .all(|i| *q.add(i) == (i % 251) as u8));
                HugePages.dealloc(q, Layout::from_size_align(2 * size, 8).unwrap());
            }
        }
    }
}
