//! Global learning of local models that share their denominators along u, by least squares
//! and by instrumental variables, against a blend generated here by hand from known local
//! models (its weights computed here from the Gaussian formula, not by the crate).

use identification::multiple::{global_learning_with, Sharing};
use identification::{Experiment, Orders};
use multimodel::{Armax, SchedulingDelays, Validity};
use thermal_physics::GaussianNoise;

/// Centres (u outer, v inner): (0.5, 3.5), (0.5, 4.5), (1.5, 3.5), (1.5, 4.5); model i
/// has fan level i % 2.
const CENTRES: [[f64; 2]; 4] = [[0.5, 3.5], [0.5, 4.5], [1.5, 3.5], [1.5, 4.5]];
const SIGMA: [f64; 2] = [0.5, 0.5];
/// Denominators per fan level: poles 0.99 and 0.9 (a1 = -1.89, a2 = 0.891), and 0.98
/// and 0.85 (a1 = -1.83, a2 = 0.833): near one, as the heating plant's.
const A: [[f64; 2]; 2] = [[-1.89, 0.891], [-1.83, 0.833]];
const B: [f64; 4] = [0.0002, 0.0004, 0.0008, 0.0011];
const C: [f64; 4] = [0.0001, 0.0, -0.0002, 0.0003];
const DELAY: usize = 2;
const ORDERS: Orders = Orders {
    na: 2,
    nb: [1, 0],
    nk: [DELAY, 0],
    nc: 0,
};

/// `y(k) = sum_i w_i(u(k-2), v(k)) (-a1 y(k-1) - a2 y(k-2) + b_i u(k-2) + c_i)`, with the
/// Gaussian weights by hand; the measured output adds white noise of `noise`.
fn blend(samples: usize, noise: f64, seed: u64) -> (Experiment, Vec<f64>) {
    let mut rng = GaussianNoise::new(seed);
    let held = |rng: &mut GaussianNoise, low: f64, high: f64, hold: usize| -> Vec<f64> {
        let mut x = Vec::new();
        while x.len() < samples {
            let level = low + (high - low) * rng.uniform();
            x.extend(std::iter::repeat_n(level, hold));
        }
        x.truncate(samples);
        x
    };
    let u = held(&mut rng, 0.0, 2.0, 7);
    let v = held(&mut rng, 3.0, 5.0, 40);
    let mut y = vec![0.0; samples];
    for k in DELAY..samples {
        let rho: Vec<f64> = CENTRES
            .iter()
            .map(|c| {
                (-0.5
                    * (((u[k - DELAY] - c[0]) / SIGMA[0]).powi(2)
                        + ((v[k] - c[1]) / SIGMA[1]).powi(2)))
                .exp()
            })
            .collect();
        let total: f64 = rho.iter().sum();
        y[k] = (0..4)
            .map(|i| {
                rho[i] / total
                    * (-A[i % 2][0] * y[k - 1] - A[i % 2][1] * y[k - 2]
                        + B[i] * u[k - DELAY]
                        + C[i])
            })
            .sum();
    }
    let measured = y
        .iter()
        .map(|y| y + noise * rng.standard_normal())
        .collect();
    (
        Experiment {
            time: (0..samples).map(|k| k as f64 * 0.1).collect(),
            u,
            v,
            y: measured,
        },
        y,
    )
}

fn validity() -> Validity {
    Validity {
        centres: CENTRES.to_vec(),
        sigma: SIGMA,
    }
}

const SHARING: Sharing = Sharing::DenominatorsAlongU { fan_levels: 2 };

fn fit(data: &Experiment, instruments: Option<&[Vec<f64>]>) -> Vec<Armax> {
    global_learning_with(
        &[data],
        ORDERS,
        &validity(),
        SchedulingDelays { u: DELAY, v: 0 },
        SHARING,
        instruments,
        0.0,
    )
    .unwrap()
}

/// The largest error of the denominators, and of the heater coefficients relative to the truth's.
fn errors(locals: &[Armax]) -> (f64, f64) {
    let a = (0..4)
        .flat_map(|i| (0..2).map(move |j| (locals[i].a[j] - A[i % 2][j]).abs()))
        .fold(0.0, f64::max);
    let b = (0..4)
        .map(|i| (locals[i].b[0][DELAY] / B[i] - 1.0).abs())
        .fold(0.0, f64::max);
    (a, b)
}

#[test]
fn least_squares_recovers_a_noise_free_blend_exactly() {
    let (data, _) = blend(4000, 0.0, 1);
    let locals = fit(&data, None);
    let (a, b) = errors(&locals);
    assert!(a < 1e-9 && b < 1e-5, "{a} {b}: {locals:?}");
    for i in 0..4 {
        assert!((locals[i].intercept - C[i]).abs() < 1e-9);
        // Shared, not merely close: the models of one fan level have one denominator.
        assert_eq!(locals[i].a, locals[i % 2].a);
    }
}

#[test]
fn instrumental_variables_remove_the_bias_that_output_noise_gives_least_squares() {
    // White noise on the measured output enters the regressors y(k-1), y(k-2), so least
    // squares is biased (towards faster poles); the instruments built on an output free of
    // the noise (here the blend's own, in the pipeline the free run of a first-order blend)
    // are uncorrelated with it, and the estimate is consistent.
    let (data, clean) = blend(40_000, 0.002, 2);
    // (The heater coefficients, with poles this near one, are poorly determined either way.)
    let (ls_a, _) = errors(&fit(&data, None));
    let (iv_a, _) = errors(&fit(&data, Some(&[clean])));
    assert!(ls_a > 0.1, "least squares should be biased here: {ls_a}");
    assert!(
        iv_a < ls_a / 20.0,
        "instrumental variables {iv_a} against least squares {ls_a}"
    );
}
