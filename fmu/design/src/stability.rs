//! Stability of a local loop: a controller D = N / M (eq. 5.1) on a local model's heater
//! path H = B / A, with the model's feedthrough taken as it is (no computational delay).
//! The closed-loop poles are the roots of `A M + B N` (polynomials in q^-1, leading term
//! first), and the loop is stable when all lie inside the unit circle. A pole at exactly
//! z = 1 that `M` and `N` share (a PD controller written over `1 - q^-1`, as the paper's
//! are) is cancelled in the filter and belongs to no loop; it is left out.

use multimodel::{roots, Armax, Complex, PidFilter};

fn multiply(p: &[f64], q: &[f64]) -> Vec<f64> {
    let mut product = vec![0.0; p.len() + q.len() - 1];
    for (i, a) in p.iter().enumerate() {
        for (j, b) in q.iter().enumerate() {
            product[i + j] += a * b;
        }
    }
    product
}

/// The closed-loop poles of `filter` on the heater path of `model`.
pub fn closed_loop_poles(model: &Armax, filter: &PidFilter) -> Vec<Complex<f64>> {
    let a: Vec<f64> = std::iter::once(1.0)
        .chain(model.a.iter().copied())
        .collect();
    let m = [1.0, filter.b[0], filter.b[1]];
    let mut characteristic = multiply(&a, &m);
    let bn = multiply(&model.b[0], &filter.a);
    if bn.len() > characteristic.len() {
        characteristic.resize(bn.len(), 0.0);
    }
    for (c, x) in characteristic.iter_mut().zip(&bn) {
        *c += x;
    }
    let leading = characteristic[0];
    let monic: Vec<f64> = characteristic[1..].iter().map(|c| c / leading).collect();
    let cancelled = filter.integral_gain_times_t().abs() < 1e-12
        && (1.0 + filter.b[0] + filter.b[1]).abs() < 1e-12;
    let mut poles = roots(&monic);
    if cancelled {
        if let Some(at_one) = poles
            .iter()
            .position(|p| (p - Complex::new(1.0, 0.0)).norm() < 1e-6)
        {
            poles.remove(at_one);
        }
    }
    poles
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper_pair(a: &[f64], b_u: &[f64], d: [f64; 3]) -> f64 {
        let model = Armax {
            a: a.to_vec(),
            b: vec![b_u.to_vec(), vec![0.0]],
            intercept: 0.0,
        };
        let filter = PidFilter {
            a: d,
            b: [-1.0, 0.0],
        };
        closed_loop_poles(&model, &filter)
            .iter()
            .map(|p| p.norm())
            .fold(0.0, f64::max)
    }

    #[test]
    fn the_papers_matched_pairs() {
        // numpy.roots of A (1 - q^-1) + B N (coefficients of q^0, q^-1, ..., padded at the end)
        // for the paper's section 3.3 models and section 5 controllers gives, besides the
        // cancelled root at 1: H11/D11 0.9852 +- 0.0174i (modulus 0.9854), H12/D12 0.9782 +-
        // 0.0117i (0.9783), H21/D21 -1.1931, 1.3459, 0.7001, H22/D22 -13.0271, 0.9893.
        let cases = [
            (
                paper_pair(
                    &[-1.9838, 0.9839],
                    &[-0.000458, 0.000526],
                    [195.5, -385.5, 190.0],
                ),
                0.9854,
            ),
            (
                paper_pair(
                    &[-1.9765, 0.9766],
                    &[-0.00072, 0.000804],
                    [205.0, -405.0, 200.0],
                ),
                0.9783,
            ),
            (
                paper_pair(
                    &[-1.0973, -0.9706, 0.8879],
                    &[-0.00113, 0.001184],
                    [186.0, -366.0, 180.0],
                ),
                1.3459,
            ),
            (
                paper_pair(
                    &[-0.7273, -0.2697],
                    &[-0.00396, 0.007835],
                    [215.0, -425.0, 210.0],
                ),
                13.0271,
            ),
        ];
        for (found, expected) in cases {
            assert!(
                (found - expected).abs() < 1e-3,
                "{found} against {expected}"
            );
        }
    }
}
