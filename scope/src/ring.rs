//! The ring buffer between the master's thread and the server: a fixed capacity allocated
//! once, so that recording a sample is a copy into a slot, never an allocation. Every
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
            slots: vec![T::default(); capacity.max(1)],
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

    #[test]
    fn a_zero_capacity_keeps_one() {
        let mut ring = Ring::with_capacity(0);
        ring.push(1.5);
        ring.push(2.5);
        assert_eq!((ring.capacity(), ring.newest()), (1, Some((1, 2.5))));
    }
}
