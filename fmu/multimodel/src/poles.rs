//! Roots of polynomials as eigenvalues of the companion matrix.

use nalgebra::DMatrix;
pub use nalgebra::Complex;

/// The roots of `z^n + c[0] z^(n-1) + ... + c[n-1]` (a monic polynomial given by its
/// lower coefficients, as `A(z) = z^n + a1 z^(n-1) + ... + an` is by `[a1, ..., an]`).
pub fn roots(c: &[f64]) -> Vec<Complex<f64>> {
    let n = c.len();
    if n == 0 {
        return Vec::new();
    }
    // Companion matrix: first row -c, ones on the subdiagonal.
    let companion = DMatrix::from_fn(n, n, |i, j| if i == 0 { -c[j] } else if i == j + 1 { 1.0 } else { 0.0 });
    companion.complex_eigenvalues().iter().copied().collect()
}

/// A pole as text: `0.9978` when real, `0.4505+0.0447i` when complex.
pub fn pole_text(pole: &Complex<f64>) -> String {
    if pole.im.abs() < 1e-12 {
        format!("{:.4}", pole.re)
    } else {
        format!("{:.4}{:+.4}i", pole.re, pole.im)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sorted_moduli(c: &[f64]) -> Vec<f64> {
        let mut m: Vec<f64> = roots(c).iter().map(|z| z.norm()).collect();
        m.sort_by(f64::total_cmp);
        m
    }

    #[test]
    fn real_roots() {
        // (z - 0.5)(z + 2) = z^2 + 1.5 z - 1
        let m = sorted_moduli(&[1.5, -1.0]);
        assert!((m[0] - 0.5).abs() < 1e-12 && (m[1] - 2.0).abs() < 1e-12);
    }

    #[test]
    fn complex_pair() {
        // z^2 - z + 0.5: roots 0.5 +- 0.5i, modulus sqrt(0.5)
        for z in roots(&[-1.0, 0.5]) {
            assert!((z.re - 0.5).abs() < 1e-12 && (z.im.abs() - 0.5).abs() < 1e-12);
        }
    }

    #[test]
    fn paper_h21_denominator_is_unstable() {
        // DESIGN section 4: z^3 - 1.0973 z^2 - 0.9706 z + 0.8879 has a root at 1.3238.
        let largest = *sorted_moduli(&[-1.0973, -0.9706, 0.8879]).last().unwrap();
        assert!((largest - 1.3238).abs() < 5e-4, "{largest}");
    }
}
