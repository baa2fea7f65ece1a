//! How well a model's output `yhat` matches the measured `y`, and how structures are
//! compared by Akaike's criterion.

/// The paper's NRMSE (eq. 3.3): `sqrt(sum (y - yhat)^2 / sum y^2)`. It divides by the
/// sum of y squared, not by the variance, so an offset in y (room temperature) makes it
/// several times smaller than the usual fit suggests.
pub fn paper_nrmse(y: &[f64], yhat: &[f64]) -> f64 {
    let error: f64 = y.iter().zip(yhat).map(|(y, yh)| (y - yh).powi(2)).sum();
    let scale: f64 = y.iter().map(|y| y * y).sum();
    (error / scale).sqrt()
}

/// The usual fit percent: `100 (1 - ||y - yhat|| / ||y - mean(y)||)`.
pub fn fit_percent(y: &[f64], yhat: &[f64]) -> f64 {
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    let error: f64 = y.iter().zip(yhat).map(|(y, yh)| (y - yh).powi(2)).sum();
    let spread: f64 = y.iter().map(|y| (y - mean).powi(2)).sum();
    100.0 * (1.0 - (error / spread).sqrt())
}

/// Akaike's criterion `N ln V + 2 p` of a model with mean squared error `mse` over
/// `samples` samples and `parameters` parameters; infinite where it is not finite (an
/// unstable fit).
pub fn akaike(samples: usize, mse: f64, parameters: usize) -> f64 {
    let score = samples as f64 * mse.ln() + 2.0 * parameters as f64;
    if score.is_finite() {
        score
    } else {
        f64::INFINITY
    }
}

/// The first of the scored candidates with the lowest score, a NaN score counting as
/// infinite (`None` without candidates).
pub fn lowest<T>(scored: impl IntoIterator<Item = (f64, T)>) -> Option<T> {
    let mut best: Option<(f64, T)> = None;
    for (score, candidate) in scored {
        let score = if score.is_nan() { f64::INFINITY } else { score };
        if best.as_ref().is_none_or(|(b, _)| score < *b) {
            best = Some((score, candidate));
        }
    }
    best.map(|(_, candidate)| candidate)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn by_hand() {
        // y = [1, 2, 3], yhat = [1, 2, 4]: sum e^2 = 1, sum y^2 = 14, sum (y - 2)^2 = 2.
        let (y, yhat) = ([1.0, 2.0, 3.0], [1.0, 2.0, 4.0]);
        assert!((paper_nrmse(&y, &yhat) - (1.0f64 / 14.0).sqrt()).abs() < 1e-15);
        assert!((fit_percent(&y, &yhat) - 100.0 * (1.0 - (0.5f64).sqrt())).abs() < 1e-12);
    }

    #[test]
    fn akaike_and_the_lowest_by_hand() {
        // 100 samples, V = e^-2, 3 parameters: 100 * (-2) + 6 = -194. V = 0 gives -inf, not a score.
        assert!((akaike(100, (-2.0f64).exp(), 3) + 194.0).abs() < 1e-9);
        assert_eq!(akaike(100, 0.0, 3), f64::INFINITY);
        assert_eq!(akaike(100, f64::NAN, 3), f64::INFINITY);
        // The first of two equal lowest wins; a NaN of either sign (0/0 is a negative one on
        // x86) counts as infinite, so it loses to any finite score and ties with infinity.
        assert_eq!(
            lowest([
                (2.0, 'a'),
                (1.0, 'b'),
                (1.0, 'c'),
                (f64::NAN, 'd'),
                (-f64::NAN, 'e')
            ]),
            Some('b')
        );
        assert_eq!(lowest([(-f64::NAN, 'a'), (5.0, 'b')]), Some('b'));
        assert_eq!(lowest([(f64::NAN, 'a'), (f64::INFINITY, 'b')]), Some('a'));
        assert_eq!(lowest(Vec::<(f64, char)>::new()), None);
    }
}
