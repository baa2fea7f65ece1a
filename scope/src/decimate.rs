//! Decimation to what a browser draws: frames at a fixed wall-clock rate (about 30 a
//! second), and at each frame the last sample recorded since the previous one, if any,
//! however fast the master steps.

use std::time::{Duration, Instant};

use crate::ring::Ring;

/// The frame rate of the event stream.
pub const FRAMES_PER_SECOND: u32 = 30;

/// Picks the sample of each frame.
#[derive(Debug, Default)]
pub struct Decimator {
    /// The sequence number after the last sample sent.
    sent: u64,
}

impl Decimator {
    /// The newest sample recorded since the last frame, with its sequence number.
    pub fn frame<T: Copy + Default>(&mut self, ring: &Ring<T>) -> Option<(u64, T)> {
        let (seq, item) = ring.newest()?;
        (seq >= self.sent).then(|| {
            self.sent = seq + 1;
            (seq, item)
        })
    }

    /// The sequence number after the last sample sent: a new client's backlog ends there.
    pub fn sent(&self) -> u64 {
        self.sent
    }
}

/// Absolute frame deadlines; a thread that falls behind skips the frames it missed rather
/// than bursting to catch up.
#[derive(Debug)]
pub struct FrameClock {
    period: Duration,
    next: Instant,
}

impl FrameClock {
    pub fn new(period: Duration) -> Self {
        FrameClock {
            period,
            next: Instant::now() + period,
        }
    }

    /// How long to sleep until the next frame (zero if it is due), and moves on to it.
    pub fn until_next(&mut self, now: Instant) -> Duration {
        let wait = self.next.saturating_duration_since(now);
        self.next += self.period;
        if self.next < now {
            self.next = now + self.period;
        }
        wait
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_frame_sends_the_last_sample_recorded_since_the_previous_one() {
        let mut ring = Ring::with_capacity(4);
        let mut decimator = Decimator::default();
        assert_eq!(decimator.frame(&ring), None);
        ring.push('a');
        assert_eq!(decimator.frame(&ring), Some((0, 'a')));
        assert_eq!(decimator.frame(&ring), None, "nothing new: no frame");
        ['b', 'c', 'd'].into_iter().for_each(|c| ring.push(c));
        assert_eq!(
            decimator.frame(&ring),
            Some((3, 'd')),
            "b and c are decimated away"
        );
        assert_eq!(decimator.sent(), 4);
        // More pushed than the ring holds between two frames: still the newest.
        (0..10).for_each(|_| ring.push('e'));
        ring.push('f');
        assert_eq!(decimator.frame(&ring), Some((14, 'f')));
    }

    #[test]
    fn the_clock_keeps_absolute_deadlines_and_skips_missed_frames() {
        let period = Duration::from_millis(10);
        let start = Instant::now();
        let mut clock = FrameClock {
            period,
            next: start + period,
        };
        assert_eq!(clock.until_next(start), period);
        // Asked 3 ms after the second deadline was set (start + 20 ms): 17 ms to wait.
        assert_eq!(
            clock.until_next(start + Duration::from_millis(3)),
            Duration::from_millis(17)
        );
        // Asked 100 ms late: no wait, and the next deadline is a period from now, not in the past.
        let late = start + Duration::from_millis(130);
        assert_eq!(clock.until_next(late), Duration::ZERO);
        assert_eq!(clock.until_next(late), period);
    }
}
