//! Reproducible Gaussian noise: SplitMix64 for uniform numbers, Box-Muller for normal ones.
//!
//! The whole generator state is one `u64` (plus a cached second normal sample), so an
//! FMU can save and restore it exactly, and a seed gives the same sequence on every
//! platform and in every version.

/// Normal samples with mean 0 and a given standard deviation.
#[derive(Debug, Clone, PartialEq)]
pub struct GaussianNoise {
    state: u64,
    spare: Option<f64>,
}

impl GaussianNoise {
    pub fn new(seed: u64) -> Self {
        GaussianNoise {
            state: seed,
            spare: None,
        }
    }

    /// SplitMix64 (Steele, Lea, Flood 2014): a uniform 64-bit number.
    fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1]: 53 random bits, never zero (the logarithm below needs that).
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) + 1) as f64 / (1u64 << 53) as f64
    }

    /// One standard normal sample (Box-Muller; the second sample of each pair is kept).
    pub fn standard_normal(&mut self) -> f64 {
        if let Some(spare) = self.spare.take() {
            return spare;
        }
        let (u1, u2) = (self.uniform(), self.uniform());
        let radius = (-2.0 * u1.ln()).sqrt();
        let angle = 2.0 * std::f64::consts::PI * u2;
        self.spare = Some(radius * angle.sin());
        radius * angle.cos()
    }

    /// The generator state, for an FMU state: `(state, spare sample or NaN)`.
    pub fn state(&self) -> (u64, f64) {
        (self.state, self.spare.unwrap_or(f64::NAN))
    }

    pub fn from_state(state: u64, spare: f64) -> Self {
        GaussianNoise {
            state,
            spare: (!spare.is_nan()).then_some(spare),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_reference_values() {
        // First outputs of SplitMix64 seeded with 1234567, as published with the algorithm
        // (Vigna's splitmix64.c test vector): 6457827717110365317, 3203168211198807973.
        let mut noise = GaussianNoise::new(1234567);
        assert_eq!(noise.next_u64(), 6457827717110365317);
        assert_eq!(noise.next_u64(), 3203168211198807973);
    }

    #[test]
    fn moments_of_a_long_sequence() {
        // 200,000 samples: the mean's standard error is 1/sqrt(n) = 0.0022, the variance's
        // sqrt(2/n) = 0.0032; bounds of five standard errors.
        let mut noise = GaussianNoise::new(7);
        let n = 200_000;
        let samples: Vec<f64> = (0..n).map(|_| noise.standard_normal()).collect();
        let mean = samples.iter().sum::<f64>() / n as f64;
        let variance = samples.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.011, "{mean}");
        assert!((variance - 1.0).abs() < 0.016, "{variance}");
    }

    #[test]
    fn the_state_restores_the_sequence() {
        let mut noise = GaussianNoise::new(42);
        noise.standard_normal();
        let (state, spare) = noise.state();
        let ahead: Vec<f64> = (0..5).map(|_| noise.standard_normal()).collect();
        let mut restored = GaussianNoise::from_state(state, spare);
        assert_eq!(
            (0..5)
                .map(|_| restored.standard_normal())
                .collect::<Vec<_>>(),
            ahead
        );
    }
}
