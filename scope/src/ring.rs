//! The ring buffer between the master's thread and the server: a fixed capacity allocated
//! once and written through at once, so that recording a sample is a copy into a slot
//! already in memory, never an allocation or a page fault. Every
//! sample gets a sequence number (0, 1, 2, ... in the order pushed); the newest
//! `capacity` of them are kept, and readers copy them out by sequence number.

use std::sync::{Mutex, MutexGuard, PoisonError};

#[derive(Debug)]
pub struct Ring<T> {
    slots: Vec<T>,
    pushed: u64,
}

impl<T: Copy + Default> Ring<T> {
    /// A ring keeping the newest `capacity` items (at least one).
    pub fn with_capacity(capacity: usize) -> Self {
        Ring {
            slots: resident(capacity.max(1)),
            pushed: 0,
        }
    }

    #[cfg(test)]
    fn capacity(&self) -> usize {
        self.slots.len()
    }

    fn slot(&self, seq: u64) -> usize {
        (seq % self.slots.len() as u64) as usize
    }

    /// Stores `item` under the next sequence number, over the oldest when full.
    #[inline]
    pub fn push(&mut self, item: T) {
        let slot = self.slot(self.pushed);
        self.slots[slot] = item;
        self.pushed += 1;
    }

    /// How many items were ever pushed: the sequence number the next one gets.
    pub fn pushed(&self) -> u64 {
        self.pushed
    }

    /// The sequence number of the oldest item kept.
    pub fn oldest(&self) -> u64 {
        self.pushed.saturating_sub(self.slots.len() as u64)
    }

    /// The newest item and its sequence number.
    pub fn newest(&self) -> Option<(u64, T)> {
        let seq = self.pushed.checked_sub(1)?;
        Some((seq, self.slots[self.slot(seq)]))
    }

    /// Appends to `out` the kept items with sequence numbers in `[from, until)`, at most
    /// `max` of them, oldest first; returns the sequence number of the first one copied
    /// (`from` moved up to the oldest kept, if that was overwritten).
    pub fn copy_range(&self, from: u64, until: u64, max: usize, out: &mut Vec<T>) -> u64 {
        let first = from.max(self.oldest());
        let end = until.min(self.pushed).min(first.saturating_add(max as u64));
        out.extend((first..end).map(|seq| self.slots[self.slot(seq)]));
        first
    }
}

/// `n` default items, each page of them written once. Memory fresh from the allocator is
/// mapped on first write: a step writing there would take a page fault, and a fault
/// sleeps while another thread maps or unmaps memory (the server starting or ending a
/// connection's thread does). `black_box` keeps the compiler from dropping the writes of
/// zeros into memory it knows `calloc` zeroed.
pub fn resident<T: Copy + Default>(n: usize) -> Vec<T> {
    let mut items = Vec::with_capacity(n);
    items.extend((0..n).map(|_| std::hint::black_box(T::default())));
    items
}

/// Locks a shared ring; a panic of another holder leaves its data usable (a push or a
/// copy cannot leave it half-written in a way that matters to a plot).
pub fn lock<T>(ring: &Mutex<Ring<T>>) -> MutexGuard<'_, Ring<T>> {
    ring.lock().unwrap_or_else(PoisonError::into_inner)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_newest_items_in_order_with_their_sequence_numbers() {
        let mut ring = Ring::with_capacity(3);
        assert_eq!(ring.newest(), None);
        for x in 10..15 {
            ring.push(x);
        }
        // Pushed 10, 11, 12, 13, 14 (sequence 0 to 4): 12, 13, 14 are kept.
        assert_eq!(
            (ring.pushed(), ring.oldest(), ring.newest()),
            (5, 2, Some((4, 14)))
        );
        let mut out = Vec::new();
        assert_eq!(ring.copy_range(0, u64::MAX, usize::MAX, &mut out), 2);
        assert_eq!(out, [12, 13, 14]);
    }

    #[test]
    fn copies_a_bounded_range() {
        let mut ring = Ring::with_capacity(8);
        (0..6).for_each(|x| ring.push(x * 2));
        let mut out = Vec::new();
        assert_eq!(ring.copy_range(1, 5, 2, &mut out), 1);
        assert_eq!(out, [2, 4]);
        out.clear();
        assert_eq!(ring.copy_range(3, 5, 10, &mut out), 3);
        assert_eq!(out, [6, 8]);
        out.clear();
        ring.copy_range(6, 100, 10, &mut out);
        assert!(out.is_empty());
    }

    /// The pages of `items` the kernel reports as in memory (`mincore`), of all they span.
    #[cfg(unix)]
    fn resident_pages<T>(items: &[T]) -> (usize, usize) {
        // SAFETY: sysconf and mincore read nothing but their arguments; the range starts at
        // a page boundary and ends within the last page of a live allocation.
        let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) } as usize;
        let start = items.as_ptr() as usize / page * page;
        let end = items.as_ptr() as usize + std::mem::size_of_val(items);
        let mut map = vec![0u8; (end - start).div_ceil(page)];
        assert_eq!(
            unsafe { libc::mincore(start as *mut libc::c_void, end - start, map.as_mut_ptr()) },
            0
        );
        (map.iter().filter(|&&m| m & 1 == 1).count(), map.len())
    }

    #[cfg(unix)]
    #[test]
    fn every_page_of_a_ring_is_in_memory_before_the_first_push() {
        // 16 MiB: far above the allocator's threshold for mapping fresh pages, so that
        // `vec!` of zeros returns pages that are not in memory until written, the contrast
        // that shows the measure can tell.
        let n = (16 << 20) / std::mem::size_of::<[f64; 9]>();
        let ring = Ring::<[f64; 9]>::with_capacity(n);
        let (kept, all) = resident_pages(&ring.slots);
        assert_eq!(kept, all, "pages of the ring not in memory");
        let zeros = vec![[0.0f64; 9]; n];
        let (kept, all) = resident_pages(&zeros);
        assert!(
            kept < all / 2,
            "a vec! of zeros was in memory ({kept} of {all} pages): the check cannot tell"
        );
    }

    #[test]
    fn a_zero_capacity_keeps_one() {
        let mut ring = Ring::with_capacity(0);
        ring.push(1.5);
        ring.push(2.5);
        assert_eq!((ring.capacity(), ring.newest()), (1, Some((1, 2.5))));
    }
}
