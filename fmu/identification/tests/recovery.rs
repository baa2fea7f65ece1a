//! Identification recovers what generated the data: a known ARX system exactly without
//! noise; a known ARMAX system under coloured noise, where plain least squares is biased
//! and extended least squares is not (the heating plant: `tests/refinement.rs`).

use identification::{fit_armax, fit_arx, Experiment, Orders};
use multimodel::Armax;
use thermal_physics::GaussianNoise;

/// y(t) = 1.5 y(t-1) - 0.7 y(t-2) + 0.5 u(t-1) + 0.3 u(t-2) - 0.2 v(t-2) + 0.1 + e(t) + c1 e(t-1),
/// with u, v white in [0, 2], [3, 5]; returns the data (y_offset 0).
fn known_system(samples: usize, noise: f64, c1: f64, seed: u64) -> Experiment {
    let mut rng = GaussianNoise::new(seed);
    let u: Vec<f64> = (0..samples).map(|_| 2.0 * rng.uniform()).collect();
    let v: Vec<f64> = (0..samples).map(|_| 3.0 + 2.0 * rng.uniform()).collect();
    let e: Vec<f64> = (0..samples)
        .map(|_| noise * rng.standard_normal())
        .collect();
    let mut y = vec![0.0; samples];
    for t in 2..samples {
        y[t] = 1.5 * y[t - 1] - 0.7 * y[t - 2] + 0.5 * u[t - 1] + 0.3 * u[t - 2] - 0.2 * v[t - 2]
            + 0.1
            + e[t]
            + c1 * e[t - 1];
    }
    Experiment {
        time: (0..samples).map(|k| k as f64 * 0.1).collect(),
        u,
        v,
        y,
    }
}

const ORDERS: Orders = Orders {
    na: 2,
    nb: [2, 1],
    nk: [1, 2],
    nc: 0,
};

fn truth() -> Armax {
    Armax {
        a: vec![-1.5, 0.7],
        b: vec![vec![0.0, 0.5, 0.3], vec![0.0, 0.0, -0.2]],
        intercept: 0.1,
    }
}

fn largest_error(fit: &Armax, truth: &Armax) -> f64 {
    let flat = |m: &Armax| {
        m.a.iter()
            .chain(m.b.iter().flatten())
            .chain([&m.intercept])
            .copied()
            .collect::<Vec<f64>>()
    };
    flat(fit)
        .iter()
        .zip(flat(truth))
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
}

#[test]
fn arx_without_noise_is_exact() {
    let data = known_system(2000, 0.0, 0.0, 1);
    let fit = fit_arx(&[&data], ORDERS, 0.0, "test").unwrap();
    assert!(
        largest_error(&fit.model, &truth()) < 1e-9,
        "{:?}",
        fit.model
    );
    assert!(fit.residual_variance < 1e-20);
}

#[test]
fn arx_with_white_noise_is_consistent() {
    // White equation noise is what ARX assumes: with 20,000 samples the estimates land
    // within a few standard errors (about 0.005 here) of the truth.
    let data = known_system(20_000, 0.05, 0.0, 2);
    let fit = fit_arx(&[&data], ORDERS, 0.0, "test").unwrap();
    assert!(
        largest_error(&fit.model, &truth()) < 0.03,
        "{:?}",
        fit.model
    );
}

#[test]
fn extended_least_squares_removes_the_bias_of_coloured_noise() {
    // With C(q) = 1 + 0.9 q^-1 the equation error is coloured and correlated with y(t-1),
    // so least squares is biased; ELS estimates C along and is not.
    let data = known_system(20_000, 0.3, 0.9, 3);
    let arx = fit_arx(&[&data], ORDERS, 0.0, "test").unwrap();
    let els = fit_armax(&[&data], Orders { nc: 1, ..ORDERS }, 0.0, "test").unwrap();
    let (arx_error, els_error) = (
        largest_error(&arx.model, &truth()),
        largest_error(&els.model, &truth()),
    );
    assert!(arx_error > 0.05, "ARX should be biased here: {arx_error}");
    assert!(
        els_error < 0.03 && els_error < arx_error / 3.0,
        "ELS {els_error} against ARX {arx_error}"
    );
    assert!((els.noise[0] - 0.9).abs() < 0.05, "c1 = {:?}", els.noise);
}

#[test]
fn too_few_samples_and_flat_data_get_clear_errors() {
    let data = known_system(6, 0.0, 0.0, 4);
    let error = fit_arx(&[&data], ORDERS, 0.0, "local model 2")
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("local model 2") && error.contains("too few"),
        "{error}"
    );
    let flat = Experiment {
        time: (0..100).map(f64::from).collect(),
        u: vec![1.0; 100],
        v: vec![4.0; 100],
        y: vec![2.0; 100],
    };
    let error = fit_arx(&[&flat], ORDERS, 0.0, "flat")
        .unwrap_err()
        .to_string();
    assert!(error.contains("linearly dependent"), "{error}");
}
