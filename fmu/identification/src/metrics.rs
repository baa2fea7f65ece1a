//! How well a model's output `yhat` matches the measured `y`.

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
}
