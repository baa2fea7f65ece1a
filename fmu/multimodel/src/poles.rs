//! Roots of polynomials, by a method that always returns within a bound: zero roots
//! deflated exactly, a closed form up to degree two, then the eigenvalues of the companion
//! matrix by a Schur decomposition of at most [`MAX_SCHUR_ITERATIONS`] QR sweeps, and, if
//! that does not converge, the Aberth-Ehrlich iteration of at most [`MAX_ABERTH_ITERATIONS`]
//! steps from points on a circle that holds every root. (Unbounded, nalgebra's
//! `complex_eigenvalues` never returns on a nilpotent companion matrix, the all-zero
//! denominator of a legitimate FIR model.)

use nalgebra::linalg::Schur;
pub use nalgebra::Complex;
use nalgebra::DMatrix;

/// The QR sweeps the Schur decomposition of a companion matrix may take.
pub const MAX_SCHUR_ITERATIONS: usize = 1000;

/// The steps of the Aberth-Ehrlich iteration, when the Schur decomposition did not converge.
pub const MAX_ABERTH_ITERATIONS: usize = 500;

/// The roots of `z^n + c[0] z^(n-1) + ... + c[n-1]` (a monic polynomial given by its
/// lower coefficients, as `A(z) = z^n + a1 z^(n-1) + ... + an` is by `[a1, ..., an]`).
pub fn roots(c: &[f64]) -> Vec<Complex<f64>> {
    let zero = Complex::new(0.0, 0.0);
    let nonzero = c.iter().rposition(|&x| x != 0.0).map_or(0, |last| last + 1);
    let (c, mut found) = (&c[..nonzero], vec![zero; c.len() - nonzero]);
    match *c {
        [] => {}
        [c0] => found.push(Complex::new(-c0, 0.0)),
        [c0, c1] => found.extend(quadratic(c0, c1)),
        _ => {
            let n = c.len();
            let companion = DMatrix::from_fn(n, n, |i, j| {
                if i == 0 {
                    -c[j]
                } else if i == j + 1 {
                    1.0
                } else {
                    0.0
                }
            });
            let schur = Schur::try_new(companion, f64::EPSILON, MAX_SCHUR_ITERATIONS)
                .map(|schur| quasi_triangular_eigenvalues(&schur.unpack().1));
            match schur {
                Some(values) if values.iter().all(|z| z.is_finite()) => found.extend(values),
                _ => found.extend(aberth(c)),
            }
        }
    }
    found
}

/// The eigenvalues of a real Schur form `t` (quasi-triangular): each 1 x 1 diagonal block,
/// and each 2 x 2 block's pair by [`quadratic`] on its trace and determinant. (nalgebra's
/// `complex_eigenvalues` gives a NaN imaginary part where a block's discriminant rounds
/// below zero: on `(z + 0.0854)^2 (z - 1.1153)^2` it hid the double root at 1.1153, and a
/// largest modulus taken over the roots called the polynomial stable.)
fn quasi_triangular_eigenvalues(t: &DMatrix<f64>) -> Vec<Complex<f64>> {
    let n = t.nrows();
    let mut values = Vec::with_capacity(n);
    let mut i = 0;
    while i < n {
        if i + 1 < n && t[(i + 1, i)] != 0.0 {
            let (p, q, r, s) = (t[(i, i)], t[(i, i + 1)], t[(i + 1, i)], t[(i + 1, i + 1)]);
            values.extend(quadratic(-(p + s), p * s - q * r));
            i += 2;
        } else {
            values.push(Complex::new(t[(i, i)], 0.0));
            i += 1;
        }
    }
    values
}

/// The roots of `z^2 + c0 z + c1`, without cancellation.
fn quadratic(c0: f64, c1: f64) -> [Complex<f64>; 2] {
    let discriminant = c0 * c0 / 4.0 - c1;
    if discriminant >= 0.0 {
        let larger = -c0 / 2.0 - discriminant.sqrt().copysign(c0);
        let smaller = if larger != 0.0 { c1 / larger } else { 0.0 };
        [Complex::new(larger, 0.0), Complex::new(smaller, 0.0)]
    } else {
        let im = (-discriminant).sqrt();
        [Complex::new(-c0 / 2.0, im), Complex::new(-c0 / 2.0, -im)]
    }
}

/// The Aberth-Ehrlich iteration on the monic polynomial of `c`, from points on a circle of
/// the Cauchy bound `1 + max |c_i|`, for at most [`MAX_ABERTH_ITERATIONS`] steps.
fn aberth(c: &[f64]) -> Vec<Complex<f64>> {
    let n = c.len();
    let radius = 1.0 + c.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
    let mut z: Vec<Complex<f64>> = (0..n)
        .map(|k| {
            Complex::from_polar(
                radius,
                (2.0 * k as f64 + 0.5) * std::f64::consts::PI / n as f64,
            )
        })
        .collect();
    let evaluate = |x: Complex<f64>| {
        // Horner: p(x) and p'(x).
        let (mut p, mut dp) = (Complex::new(1.0, 0.0), Complex::new(0.0, 0.0));
        for &ck in c {
            dp = dp * x + p;
            p = p * x + ck;
        }
        (p, dp)
    };
    for _ in 0..MAX_ABERTH_ITERATIONS {
        let mut largest_move = 0.0_f64;
        for i in 0..n {
            let (p, dp) = evaluate(z[i]);
            if p.norm() == 0.0 {
                continue;
            }
            let newton = p / dp;
            let repulsion: Complex<f64> = (0..n)
                .filter(|&j| j != i)
                .map(|j| Complex::new(1.0, 0.0) / (z[i] - z[j]))
                .sum();
            let step = newton / (Complex::new(1.0, 0.0) - newton * repulsion);
            if step.is_finite() {
                z[i] -= step;
                largest_move = largest_move.max(step.norm() / z[i].norm().max(1.0));
            }
        }
        if largest_move < 1e-15 {
            break;
        }
    }
    z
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
    fn a_double_root_beside_another_keeps_its_place() {
        // (z + 0.0854...)^2 (z - 1.1153...)^2, which a property test drew: the double root
        // outside the unit circle comes back (to sqrt(1e-16) = 1e-8, as a double root
        // may move), so the polynomial is unstable.
        let (a, b) = (-0.08540257390918392f64, 1.1152796427133636f64);
        let (p, q) = ([-2.0 * a, a * a], [-2.0 * b, b * b]);
        let c = [
            p[0] + q[0],
            p[1] + q[1] + p[0] * q[0],
            p[0] * q[1] + p[1] * q[0],
            p[1] * q[1],
        ];
        let m = sorted_moduli(&c);
        assert!(m.iter().all(|x| x.is_finite()), "{m:?}");
        for (found, root) in m.iter().zip([-a, -a, b, b]) {
            assert!((found - root).abs() < 1e-7, "{m:?}");
        }
    }

    #[test]
    fn complex_pair() {
        // z^2 - z + 0.5: roots 0.5 +- 0.5i, modulus sqrt(0.5)
        for z in roots(&[-1.0, 0.5]) {
            assert!((z.re - 0.5).abs() < 1e-12 && (z.im.abs() - 0.5).abs() < 1e-12);
        }
    }

    #[test]
    fn nilpotent_and_near_nilpotent_denominators_return_at_once() {
        // A FIR model's denominator: z^3, and z^3 + 1e-20 z (roots 0 and +-1e-10 i).
        assert_eq!(roots(&[0.0, 0.0, 0.0]), vec![Complex::new(0.0, 0.0); 3]);
        let m = sorted_moduli(&[0.0, 1e-20, 0.0]);
        assert_eq!(m[0], 0.0);
        assert!(
            (m[1] - 1e-10).abs() < 1e-22 && (m[2] - 1e-10).abs() < 1e-22,
            "{m:?}"
        );
        // (z - 0.5)^3, a triple root: z^3 - 1.5 z^2 + 0.75 z - 0.125.
        let m = sorted_moduli(&[-1.5, 0.75, -0.125]);
        assert!(m.iter().all(|r| (r - 0.5).abs() < 1e-4), "{m:?}");
    }

    #[test]
    fn the_aberth_iteration_finds_the_roots_on_its_own() {
        // (z - 0.9)(z + 0.3) = z^2 - 0.6 z - 0.27; times (z^2 - z + 0.5):
        // z^4 - 1.6 z^3 + (0.5 + 0.6 - 0.27) z^2 + (-0.3 + 0.27) z - 0.135 = z^4 - 1.6 z^3 + 0.83 z^2 - 0.03 z - 0.135.
        let mut m: Vec<f64> = aberth(&[-1.6, 0.83, -0.03, -0.135])
            .iter()
            .map(|z| z.norm())
            .collect();
        m.sort_by(f64::total_cmp);
        let expected = [0.3, 0.5f64.sqrt(), 0.5f64.sqrt(), 0.9];
        assert!(
            m.iter().zip(expected).all(|(a, b)| (a - b).abs() < 1e-12),
            "{m:?}"
        );
    }

    #[test]
    fn paper_h21_denominator_is_unstable() {
        // DESIGN section 4: z^3 - 1.0973 z^2 - 0.9706 z + 0.8879 has a root at 1.3238.
        let largest = *sorted_moduli(&[-1.0973, -0.9706, 0.8879]).last().unwrap();
        assert!((largest - 1.3238).abs() < 5e-4, "{largest}");
    }

    /// The coefficients `[c0, ..]` of the monic polynomial with the given roots (each complex
    /// one stands for its conjugate pair too).
    fn monic(real: &[f64], complex: &[(f64, f64)]) -> Vec<f64> {
        let mut p = vec![1.0];
        let mut times = |factor: &[f64]| {
            let mut next = vec![0.0; p.len() + factor.len() - 1];
            for (i, a) in p.iter().enumerate() {
                for (j, b) in factor.iter().enumerate() {
                    next[i + j] += a * b;
                }
            }
            p = next;
        };
        for &r in real {
            times(&[1.0, -r]);
        }
        for &(re, im) in complex {
            times(&[1.0, -2.0 * re, re * re + im * im]);
        }
        p[1..].to_vec()
    }

    proptest::proptest! {
        /// Denominators of every kind an identified or typed-in model may have, up to order 6
        /// (two real roots drawn, each once or twice, and a complex pair): zero, repeated,
        /// complex and near-unit roots. The roots return (within the bounds of the methods),
        /// and the stability verdict is right wherever the largest root is not within 5e-3
        /// of the unit circle: a root of multiplicity m moves by about (1e-16)^(1/m) under
        /// rounding, 1e-4 for the fourfold roots drawn here. (Three real roots drawn twice
        /// made sixfold roots, which move by 2e-3 and more: a sixfold 0.99 beside a double
        /// 0.984 came back at 1.0057, a wrong verdict from exact arithmetic's view, though
        /// no sampled plant has such a denominator.)
        #[test]
        fn every_denominator_gets_its_roots_and_its_verdict(
            real in proptest::collection::vec(proptest::prop_oneof![
                proptest::prelude::Just(0.0), -1.3..1.3f64, proptest::prelude::Just(0.99), proptest::prelude::Just(1.0)], 0..3),
            complex in proptest::collection::vec((-1.0..1.0f64, 0.0..1.0f64), 0..2),
            repeat in 1..3usize,
        ) {
            let real: Vec<f64> = real.iter().flat_map(|&r| std::iter::repeat_n(r, repeat)).collect();
            let c = monic(&real, &complex);
            let found = roots(&c);
            proptest::prop_assert_eq!(found.len(), c.len());
            let largest = real.iter().map(|r| r.abs()).chain(complex.iter().map(|&(re, im)| (re * re + im * im).sqrt())).fold(0.0, f64::max);
            let found_largest = found.iter().map(|z| z.norm()).fold(0.0, f64::max);
            if (largest - 1.0).abs() > 5e-3 {
                proptest::prop_assert_eq!(largest >= 1.0, found_largest >= 1.0, "{:?} {:?}: {} against {}", real, complex, found_largest, largest);
            }
        }
    }
}
