//! The output-error refinement and the choice of the multiple model: the refinement
//! lowers the selection error and never raises it; a blend generated from known local
//! models and widths (noise-free) is recovered exactly, its number of local models too;
//! the choices depend on selection data only; and on the heating plant the shipped
//! multiple model beats the shipped single model by the target margin on validation
//! experiments whose seeds the pipeline never uses.

use identification::experiments::{shaped_experiment, Fan, Shape, FULL_RANGE};
use identification::multiple::{
    global_learning, grid_centres, simulate_multiple, simulate_single, Sharing,
};
use identification::pipeline::{candidate, identify, Experiments, Setting};
use identification::refine::{refine, simulation_mse};
use identification::{paper_nrmse, Experiment, Orders};
use multimodel::{equilibrium, Armax, SchedulingDelays, Validity};
use thermal_physics::{GaussianNoise, PlantParameters};

const ORDERS: Orders = Orders {
    na: 2,
    nb: [1, 1],
    nk: [1, 1],
    nc: 0,
};

/// Six stable second-order local models on the 3 x 2 grid (u outer), distinct gains,
/// poles and intercepts.
fn true_locals() -> Vec<Armax> {
    (0..6)
        .map(|i| {
            let x = i as f64;
            let (p1, p2) = (0.80 + 0.02 * x, 0.5 - 0.05 * x);
            Armax {
                a: vec![-(p1 + p2), p1 * p2],
                b: vec![
                    vec![0.0, 0.02 + 0.01 * x],
                    vec![0.0, -0.004 * (1.0 + 0.3 * x)],
                ],
                intercept: 0.01 * (x - 2.5),
            }
        })
        .collect()
}

/// Random levels of u in [0, 2] and v in [3, 5], held 0.2 to 5 s, and the output of the
/// blend scheduled with `delays` run free on them (y_offset 0).
fn blended_data(
    locals: &[Armax],
    validity: &Validity,
    delays: SchedulingDelays,
    samples: usize,
    seed: u64,
) -> Experiment {
    let mut rng = GaussianNoise::new(seed);
    let mut levels = |[low, high]: [f64; 2]| {
        let mut x = Vec::with_capacity(samples);
        while x.len() < samples {
            let level = low + (high - low) * rng.uniform();
            let hold = 2 + (48.0 * rng.uniform()) as usize;
            x.extend(std::iter::repeat_n(level, hold));
        }
        x.truncate(samples);
        x
    };
    let (u, v) = (levels(FULL_RANGE.u), levels(FULL_RANGE.v));
    // The simulation starts with its history at the first sample's output: at rest there,
    // the blend's equilibrium under the first inputs, so that the data are exactly the model's.
    let rest = equilibrium(locals, validity, [u[0], v[0]]).unwrap();
    let mut data = Experiment {
        time: (0..samples).map(|k| 0.1 * k as f64).collect(),
        u,
        v,
        y: vec![rest; samples],
    };
    data.y = simulate_multiple(locals, validity, delays, &data, 0.0);
    assert!((data.y[0] - rest).abs() < 1e-12);
    data
}

fn flat(m: &Armax) -> Vec<f64> {
    m.a.iter()
        .chain(m.b.iter().flatten())
        .chain([&m.intercept])
        .copied()
        .collect()
}

#[test]
fn a_blend_of_known_local_models_is_recovered_exactly_with_its_number_of_models_and_scheduling() {
    // The truth is scheduled at (u(k-3), v(k)); the candidates are the three grids at the
    // same sample's inputs and three samples back.
    let (centres, _) = grid_centres([3, 2], &FULL_RANGE);
    let truth = Validity {
        centres,
        sigma: [0.5, 0.8],
    };
    let delays = SchedulingDelays { u: 3, v: 0 };
    let locals = true_locals();
    let estimation = [
        blended_data(&locals, &truth, delays, 6000, 1),
        blended_data(&locals, &truth, delays, 6000, 2),
    ];
    let selection = blended_data(&locals, &truth, delays, 4000, 3);
    let estimation: Vec<&Experiment> = estimation.iter().collect();
    let candidates: Vec<_> = [[2, 2], [3, 2], [3, 3]]
        .iter()
        .flat_map(|&g| {
            [SchedulingDelays::SAME_SAMPLE, delays].map(|d| {
                candidate(
                    g,
                    d,
                    ORDERS,
                    Sharing::None,
                    None,
                    &estimation,
                    &[&selection],
                    0.0,
                )
                .unwrap()
            })
        })
        .collect();
    let chosen = candidates
        .iter()
        .min_by(|a, b| a.score.total_cmp(&b.score))
        .unwrap();
    let scores: Vec<_> = candidates.iter().map(|c| (c.describe(), c.score)).collect();
    assert_eq!(
        (chosen.grid, chosen.delays),
        ([3, 2], delays),
        "scores {scores:?}"
    );
    for (found, true_sigma) in chosen.validity.sigma.iter().zip(truth.sigma) {
        assert!(
            (found - true_sigma).abs() < 1e-6,
            "widths {:?}, mse {}",
            chosen.validity.sigma,
            chosen.selection_mse
        );
    }
    for (found, truth) in chosen.locals.iter().zip(&locals) {
        let error = flat(found)
            .iter()
            .zip(flat(truth))
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(error < 1e-6, "{found:?} against {truth:?}");
    }
    assert!(chosen.selection_mse < 1e-14, "{}", chosen.selection_mse);
}

#[test]
fn the_refinement_lowers_the_selection_error_and_never_raises_it() {
    // Noisy data of the known blend; the start is least squares under the wrong widths.
    let (centres, _) = grid_centres([3, 2], &FULL_RANGE);
    let truth = Validity {
        centres: centres.clone(),
        sigma: [0.5, 0.8],
    };
    let mut rng = GaussianNoise::new(9);
    let mut noisy = |seed| {
        let mut data = blended_data(
            &true_locals(),
            &truth,
            SchedulingDelays::SAME_SAMPLE,
            5000,
            seed,
        );
        data.y
            .iter_mut()
            .for_each(|y| *y += 0.002 * rng.standard_normal());
        data
    };
    let (estimation, selection) = (noisy(4), noisy(5));
    let start_validity = Validity {
        centres,
        sigma: [0.3, 1.2],
    };
    let same = SchedulingDelays::SAME_SAMPLE;
    let start = global_learning(&[&estimation], ORDERS, &start_validity, same, 0.0).unwrap();
    let refined = refine(
        &start,
        &start_validity,
        same,
        ORDERS,
        Sharing::None,
        &[&estimation],
        &[&selection],
        0.0,
    );
    let before = simulation_mse(&start, &start_validity, same, &[&selection], 0.0);
    let after = simulation_mse(&refined.locals, &refined.validity, same, &[&selection], 0.0);
    assert_eq!(
        (refined.selection_start, refined.selection_end),
        (before, after)
    );
    assert!(after < 0.5 * before, "selection MSE {before} -> {after}");
    // Near the noise floor (0.002^2 = 4e-6) once the widths are found.
    assert!(after < 6e-6, "{after}");

    // Started at its own optimum (the refined model), the selection error cannot rise,
    // even where the estimation data pull elsewhere: a selection experiment with an
    // offset that the estimation data do not have.
    let mut shifted = selection.clone();
    shifted.y.iter_mut().for_each(|y| *y += 0.01);
    let again = refine(
        &refined.locals,
        &refined.validity,
        same,
        ORDERS,
        Sharing::None,
        &[&estimation],
        &[&shifted],
        0.0,
    );
    assert!(
        again.selection_end <= again.selection_start,
        "{} -> {}",
        again.selection_start,
        again.selection_end
    );
    assert_eq!(
        again.selection_end,
        simulation_mse(&again.locals, &again.validity, same, &[&shifted], 0.0)
    );
}

fn shuffled(data: &Experiment, seed: u64) -> Experiment {
    // A Fisher-Yates permutation of the samples.
    let mut rng = GaussianNoise::new(seed);
    let mut order: Vec<usize> = (0..data.len()).collect();
    for i in (1..order.len()).rev() {
        order.swap(i, (rng.uniform() * (i + 1) as f64) as usize % (i + 1));
    }
    let pick = |x: &[f64]| order.iter().map(|&i| x[i]).collect();
    Experiment {
        time: data.time.clone(),
        u: pick(&data.u),
        v: pick(&data.v),
        y: pick(&data.y),
    }
}

/// The paper's setting with the orders that AIC chooses on it (see docs/identification.md),
/// so that the tests need not repeat the search.
fn setting() -> Setting {
    Setting {
        orders: Some(Orders {
            na: 3,
            nb: [1, 1],
            nk: [9, 1],
            nc: 2,
        }),
        ..Setting::paper(PlantParameters::default())
    }
}

#[test]
fn the_chosen_model_depends_on_selection_data_only() {
    let mut setting = setting();
    (setting.samples, setting.shape_samples, setting.broadband) = (4000, 2000, 1);
    (setting.sigma_u, setting.sigma_v, setting.grids) =
        (vec![0.3, 0.6], vec![0.3, 0.6], vec![[2, 2], [3, 2]]);
    let data = Experiments::generate(&setting).unwrap();
    let found = identify(&setting, &data).unwrap();
    let mut scrambled = data.clone();
    scrambled.validation = shuffled(&data.validation, 1);
    scrambled.regime_validation = data
        .regime_validation
        .iter()
        .map(|d| shuffled(d, 2))
        .collect();
    for (i, s) in scrambled.shapes.iter_mut().enumerate() {
        s.data = shuffled(&s.data, 3 + i as u64);
    }
    let again = identify(&setting, &scrambled).unwrap();
    assert_eq!(
        found.shipped_model().unwrap(),
        again.shipped_model().unwrap()
    );
    assert_eq!(found.refined_single, again.refined_single);
    assert_ne!(
        found.multiple_errors, again.multiple_errors,
        "the validation errors do see the shuffle"
    );
}

#[test]
fn on_unseen_seeds_the_multiple_model_beats_the_single_one_by_the_target_margin() {
    let setting = setting();
    let data = Experiments::generate(&setting).unwrap();
    let found = identify(&setting, &data).unwrap();
    let shipped = found.shipped_model().unwrap();
    // Seeds 4001 and 4002 are used by no experiment of the pipeline (it uses 1 to 71).
    for (shape, fan, seed) in [
        (Shape::Ramps, Fan::Constant(4.0), 4001),
        (Shape::Fig3, Fan::Constant(3.6), 4002),
    ] {
        let plant = PlantParameters {
            seed,
            ..setting.plant.clone()
        };
        let e = shaped_experiment(&plant, shape, fan, 6000, seed).unwrap();
        let single = paper_nrmse(&e.y, &simulate_single(&found.refined_single, &e, 1.0));
        let multiple = paper_nrmse(
            &e.y,
            &simulate_multiple(&shipped.locals, &shipped.validity, shipped.delays, &e, 1.0),
        );
        assert!(
            multiple <= 0.5 * single,
            "{shape:?}, {fan:?}: multiple {multiple:.4}, single {single:.4}"
        );
    }
}
