//! Move blocking: the prediction horizon's samples grouped into a few blocks, the heater
//! voltage held within each, so that the quadratic program has as many variables as
//! blocks, not as samples. The blocks double in length from one sample (fine control of
//! the next moves, coarse of the far ones), and the last takes the rest of the horizon.

/// The most samples a horizon may have (200 s at 0.1 s).
pub const MAX_HORIZON: usize = 2000;

/// The most blocks (decision variables): 11 doubling blocks need 1024 samples, 12 would
/// need more than [`MAX_HORIZON`].
pub const MAX_MOVES: usize = 11;

/// A horizon split into blocks.
#[derive(Debug, Clone, PartialEq)]
pub struct Blocking {
    /// The block of each sample of the horizon.
    pub block_of: Vec<usize>,
    pub moves: usize,
}

/// Why a horizon cannot be split so.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BlockingError {
    #[error("horizon = {0}: the prediction horizon has from 1 to {MAX_HORIZON} samples")]
    Horizon(i64),
    #[error("moves = {0}: from 1 to {MAX_MOVES} blocks of held heater voltage")]
    Moves(i64),
    #[error("horizon = {horizon} samples cannot hold {moves} blocks doubling from one sample (it needs at least {needed})")]
    TooShort {
        horizon: usize,
        moves: usize,
        needed: usize,
    },
}

impl Blocking {
    /// `moves` blocks of 1, 2, 4, ... samples, the last taking the rest of `horizon`.
    pub fn doubling(horizon: i64, moves: i64) -> Result<Blocking, BlockingError> {
        let horizon = usize::try_from(horizon)
            .ok()
            .filter(|h| (1..=MAX_HORIZON).contains(h))
            .ok_or(BlockingError::Horizon(horizon))?;
        let moves = usize::try_from(moves)
            .ok()
            .filter(|m| (1..=MAX_MOVES).contains(m))
            .ok_or(BlockingError::Moves(moves))?;
        // Blocks 0 .. moves - 2 hold 2^j samples, 2^(moves - 1) - 1 in all; the last at least one.
        let needed = 1usize << (moves - 1);
        if horizon < needed {
            return Err(BlockingError::TooShort {
                horizon,
                moves,
                needed,
            });
        }
        let mut block_of = Vec::with_capacity(horizon);
        for j in 0..moves - 1 {
            block_of.extend(std::iter::repeat_n(j, 1 << j));
        }
        block_of.resize(horizon, moves - 1);
        Ok(Blocking { block_of, moves })
    }

    pub fn horizon(&self) -> usize {
        self.block_of.len()
    }

    /// The first sample of each block.
    pub fn starts(&self) -> Vec<usize> {
        (0..self.moves)
            .map(|j| {
                self.block_of
                    .iter()
                    .position(|&b| b == j)
                    .expect("every block has a sample")
            })
            .collect()
    }

    /// The per-sample plan of block values.
    pub fn expand(&self, blocks: &[f64]) -> Vec<f64> {
        self.block_of.iter().map(|&j| blocks[j]).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_double_and_the_last_takes_the_rest() {
        // 10 samples in 3 blocks: 1, 2, then 10 - 3 = 7.
        let b = Blocking::doubling(10, 3).unwrap();
        assert_eq!(b.block_of, [0, 1, 1, 2, 2, 2, 2, 2, 2, 2]);
        assert_eq!(b.starts(), [0, 1, 3]);
        assert_eq!(b.expand(&[5.0, 6.0, 7.0])[..4], [5.0, 6.0, 6.0, 7.0]);
        // 4 blocks need 1 + 2 + 4 + 1 = 8 samples.
        assert_eq!(Blocking::doubling(8, 4).unwrap().starts(), [0, 1, 3, 7]);
        assert_eq!(
            Blocking::doubling(7, 4),
            Err(BlockingError::TooShort {
                horizon: 7,
                moves: 4,
                needed: 8
            })
        );
        assert_eq!(Blocking::doubling(0, 1), Err(BlockingError::Horizon(0)));
        assert_eq!(Blocking::doubling(100, 12), Err(BlockingError::Moves(12)));
        assert_eq!(
            Blocking::doubling(MAX_HORIZON as i64, MAX_MOVES as i64)
                .unwrap()
                .moves,
            MAX_MOVES
        );
        assert_eq!(Blocking::doubling(-3, 2), Err(BlockingError::Horizon(-3)));
    }
}
