//! A growable array of plain values whose large allocations are aligned to 2 MB and offered
//! to the kernel for transparent huge pages (`madvise(MADV_HUGEPAGE)`, as Embree's allocator
//! does). A BVH build writes several megabytes of fresh memory (references, nodes, leaf
//! packets); with 4 KB pages each first touch is a page fault, a measurable share of the
//! build on a virtual machine, while one 2 MB page costs one fault. Where the kernel gives
//! no huge pages (THP `never`, or none free), the memory is ordinary 4 KB pages.

use std::alloc::{self, Layout};
use std::fmt;
use std::ops::{Deref, DerefMut};
use std::ptr::NonNull;

/// Size (and alignment) of a huge page; smaller allocations stay ordinary.
pub(crate) const HUGE: usize = 2 << 20;

/// A `Vec` of `Copy` values for the BVH's large arrays (see the module doc).
pub(crate) struct PageVec<T: Copy> {
    ptr: NonNull<T>,
    len: usize,
    cap: usize,
}

// SAFETY: a `PageVec` owns its values as a `Vec` does.
unsafe impl<T: Copy + Send> Send for PageVec<T> {}
// SAFETY: shared access only reads, as for a `Vec`.
unsafe impl<T: Copy + Sync> Sync for PageVec<T> {}

impl<T: Copy> PageVec<T> {
    pub(crate) const fn new() -> PageVec<T> {
        PageVec {
            ptr: NonNull::dangling(),
            len: 0,
            cap: 0,
        }
    }

    /// The layout of `cap` values: aligned to a huge page once it spans one.
    fn layout(cap: usize) -> Layout {
        let layout = Layout::array::<T>(cap).unwrap_or_else(|_| capacity_overflow());
        if layout.size() >= HUGE {
            layout
                .align_to(HUGE)
                .unwrap_or_else(|_| capacity_overflow())
        } else {
            layout
        }
    }

    /// Make room for `extra` more values.
    pub(crate) fn reserve(&mut self, extra: usize) {
        let need = self
            .len
            .checked_add(extra)
            .unwrap_or_else(|| capacity_overflow());
        if need <= self.cap {
            return;
        }
        assert!(size_of::<T>() > 0, "PageVec holds sized values only");
        let cap = need.max(2 * self.cap).max(4);
        let layout = Self::layout(cap);
        // SAFETY: `layout` has a non-zero size (`cap > 0`, `T` sized).
        let raw = unsafe { alloc::alloc(layout) };
        let Some(new) = NonNull::new(raw.cast::<T>()) else {
            alloc::handle_alloc_error(layout)
        };
        if layout.align() == HUGE {
            advise_huge_pages(raw, layout.size());
        }
        // SAFETY: the old buffer holds `len` initialised values and the new one room for
        // `cap >= len`; distinct allocations do not overlap.
        unsafe { std::ptr::copy_nonoverlapping(self.ptr.as_ptr(), new.as_ptr(), self.len) };
        self.free();
        self.ptr = new;
        self.cap = cap;
    }

    pub(crate) fn push(&mut self, value: T) {
        if self.len == self.cap {
            self.reserve(1);
        }
        // SAFETY: `len < cap` after the reserve, so the slot is inside the buffer.
        unsafe { self.ptr.as_ptr().add(self.len).write(value) };
        self.len += 1;
    }

    pub(crate) fn extend_from_slice(&mut self, values: &[T]) {
        self.reserve(values.len());
        // SAFETY: the reserve made room for `values` after the `len` values; a slice
        // borrowed from elsewhere cannot overlap this buffer's spare room.
        unsafe {
            std::ptr::copy_nonoverlapping(
                values.as_ptr(),
                self.ptr.as_ptr().add(self.len),
                values.len(),
            )
        };
        self.len += values.len();
    }

    /// Lengthen to `len` values, the new ones `value`.
    pub(crate) fn resize(&mut self, len: usize, value: T) {
        if len <= self.len {
            return;
        }
        self.reserve(len - self.len);
        for i in self.len..len {
            // SAFETY: the reserve made room for `len` values.
            unsafe { self.ptr.as_ptr().add(i).write(value) };
        }
        self.len = len;
    }

    fn free(&mut self) {
        if self.cap > 0 {
            // SAFETY: allocated in `reserve` with the layout of `cap` values.
            unsafe { alloc::dealloc(self.ptr.as_ptr().cast(), Self::layout(self.cap)) };
        }
    }
}

/// Room for `n` values of `T`, rounded up to whole huge pages once they span one: the
/// kernel backs a 2 MB range with a huge page only where the allocation covers all of it,
/// so the last, partial range would be faulted in 4 KB at a time.
pub(crate) fn whole_huge_pages<T>(n: usize) -> usize {
    let bytes = n * size_of::<T>();
    if bytes < HUGE {
        n
    } else {
        bytes.div_ceil(HUGE) * HUGE / size_of::<T>()
    }
}

#[cold]
fn capacity_overflow() -> ! {
    panic!("BVH array capacity overflow")
}

/// Ask for transparent huge pages on `bytes` at `ptr` (2 MB aligned, not yet touched). A
/// refusal leaves ordinary pages, so the result is not checked.
#[cfg(target_os = "linux")]
fn advise_huge_pages(ptr: *mut u8, bytes: usize) {
    use std::ffi::{c_int, c_void};
    extern "C" {
        fn madvise(addr: *mut c_void, len: usize, advice: c_int) -> c_int;
    }
    /// `MADV_HUGEPAGE` of Linux's `<sys/mman.h>`.
    const MADV_HUGEPAGE: c_int = 14;
    // SAFETY: the range is one live allocation of ours, page aligned; the advice changes
    // no contents, only how the kernel backs the pages.
    unsafe { madvise(ptr.cast(), bytes, MADV_HUGEPAGE) };
}

#[cfg(not(target_os = "linux"))]
fn advise_huge_pages(_ptr: *mut u8, _bytes: usize) {}

impl<T: Copy> Drop for PageVec<T> {
    fn drop(&mut self) {
        self.free();
    }
}

impl<T: Copy> Default for PageVec<T> {
    fn default() -> PageVec<T> {
        PageVec::new()
    }
}

impl<T: Copy> Deref for PageVec<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        // SAFETY: `ptr` holds `len` initialised values (dangling and `len == 0` when empty).
        unsafe { std::slice::from_raw_parts(self.ptr.as_ptr(), self.len) }
    }
}

impl<T: Copy> DerefMut for PageVec<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        // SAFETY: as in `deref`, and `&mut self` is the only access.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.as_ptr(), self.len) }
    }
}

impl<T: Copy> Clone for PageVec<T> {
    fn clone(&self) -> PageVec<T> {
        let mut v = PageVec::new();
        v.extend_from_slice(self);
        v
    }
}

impl<T: Copy + fmt::Debug> fmt::Debug for PageVec<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values survive growth across the huge-page size, clones and extension, in order.
    #[test]
    fn keeps_its_values_through_growth() {
        let mut v = PageVec::<[u64; 4]>::new();
        assert!(v.is_empty());
        let n = 3 * HUGE / size_of::<[u64; 4]>();
        for i in 0..n as u64 {
            v.push([i, i + 1, i + 2, i + 3]);
        }
        assert_eq!(v.len(), n);
        assert!(v
            .iter()
            .enumerate()
            .all(|(i, x)| x[0] == i as u64 && x[3] == i as u64 + 3));
        assert_eq!(v.as_ptr() as usize % HUGE, 0);
        let mut w = v.clone();
        w.extend_from_slice(&v[..10]);
        assert_eq!(w.len(), n + 10);
        assert_eq!(w[n + 9], v[9]);
        w[0][0] = 7;
        assert_eq!((w[0][0], v[0][0]), (7, 0));
        let small: PageVec<u8> = PageVec::default();
        assert_eq!(format!("{small:?}"), "[]");
    }
}
