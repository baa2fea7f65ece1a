//! `cargo xtask identify`: the paper's identification (sections 3.2 to 4) from logs or
//! from experiments generated on the heating plant, writing the parameter files the
//! NARMAX and ARMAX plant FMUs load, the experiments as CSV, and a report (Markdown
//! with the paper's Tables 2, 3a, 3b and PNG figures of Fig. 3, 5, 7, 8 and the
//! steady-state map).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

use identification::experiments::{steady_state_map, SAMPLE_TIME};
use identification::multiple::{Sharing, PAPER_REGIMES};
use identification::pipeline::{
    describe_scheduling, identify_with_progress, Experiments, Identification, Setting,
};
use identification::{Experiment, Orders};
use indicatif::{ProgressBar, ProgressStyle};
use multimodel::SchedulingDelays;
use thermal_physics::PlantParameters;

use crate::fmus::to_json;
use crate::identified::{narmax_config, single_config};
use figures::{heat_maps, register_font, stacked, Panel};

/// Where the data come from.
pub enum Source {
    /// Experiments generated on the heating plant with these parameters.
    Plant(PlantParameters),
    /// Logs: the full-range estimation and validation experiments, and one per regime.
    Logs {
        estimation: PathBuf,
        validation: PathBuf,
        regimes: Vec<PathBuf>,
    },
}

/// Writes `text` to `path` through a new file beside it and a rename, so that a failure
/// never leaves a half-written file under the name.
fn write(path: &Path, text: &str) -> Result<(), String> {
    files::replace_atomically(path, text.as_bytes())
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// The output folder, made before the run so that a bad one is named at once; a symbolic
/// link there is refused rather than followed.
pub fn output_folder(out: &Path) -> Result<(), String> {
    if std::fs::symlink_metadata(out).is_ok_and(|m| m.file_type().is_symlink()) {
        return Err(format!(
            "--out {}: it is a symbolic link; name the folder itself",
            out.display()
        ));
    }
    std::fs::create_dir_all(out)
        .map_err(|e| format!("--out {}: cannot create it: {e}", out.display()))
}

/// The most samples a log may have: 50,000 is 83 minutes of a rig at 0.1 s, five times the
/// paper's experiments. Measured on this machine (2 cores), logs of 10,000 samples take 14.5 s
/// and 106 MB to identify, logs of 50,000 take 116 s and 804 MB: more would take many
/// minutes and gigabytes with no word.
pub const MAX_LOG_SAMPLES: usize = 50_000;

/// A log for the identification: read, not empty, at most [`MAX_LOG_SAMPLES`] long, and
/// sampled every [`SAMPLE_TIME`], the period the models run at.
pub fn read_log(path: &Path) -> Result<Experiment, String> {
    let log = Experiment::read_csv(path).map_err(|e| e.to_string())?;
    if log.is_empty() {
        return Err(format!(
            "{}: the log has its header and no samples",
            path.display()
        ));
    }
    if log.len() > MAX_LOG_SAMPLES {
        return Err(format!(
            "{}: the log has {} samples, more than the {MAX_LOG_SAMPLES} ({:.0} min at {SAMPLE_TIME} s) one identification takes: its time and memory grow faster than the samples (2 minutes and 0.8 GB at that length on 2 cores, 2026-12-21); cut the log, or identify from its parts",
            path.display(),
            log.len(),
            MAX_LOG_SAMPLES as f64 * SAMPLE_TIME / 60.0
        ));
    }
    let step = log.time[1] - log.time[0];
    if (step - SAMPLE_TIME).abs() > 1e-6 * SAMPLE_TIME {
        return Err(format!(
            "{}: its time steps by {step} s (lines 2 and 3), and the models are sampled every {SAMPLE_TIME} s: resample the log",
            path.display()
        ));
    }
    Ok(log)
}

/// Runs the identification and writes everything into `out`.
pub fn run(root: &Path, source: Source, orders: Option<Orders>, out: &Path) -> Result<(), String> {
    output_folder(out)?;
    let plant = match &source {
        Source::Plant(plant) => plant.clone(),
        Source::Logs { .. } => PlantParameters::default(),
    };
    let setting = Setting {
        orders,
        ..Setting::paper(plant)
    };
    let (plant, experiments) = match source {
        Source::Plant(_) => {
            let experiments =
                Experiments::generate(&setting).map_err(|e| format!("heating plant: {e}"))?;
            (Some(setting.plant.clone()), experiments)
        }
        Source::Logs {
            estimation,
            validation,
            regimes,
        } => {
            if regimes.len() != PAPER_REGIMES.len() {
                return Err(format!(
                    "give one --regime log for each of the {} regimes, not {}",
                    PAPER_REGIMES.len(),
                    regimes.len()
                ));
            }
            let regimes = regimes
                .iter()
                .map(|p| read_log(p))
                .collect::<Result<Vec<_>, _>>()?;
            (
                None,
                Experiments::from_logs(read_log(&estimation)?, read_log(&validation)?, regimes),
            )
        }
    };
    let stages = stage_count(&setting);
    let bar = ProgressBar::new(stages).with_style(
        ProgressStyle::with_template("[{pos}/{len}] {spinner} {msg} ({elapsed})")
            .map_err(|e| e.to_string())?,
    );
    bar.enable_steady_tick(Duration::from_millis(120));
    let identification = identify_with_progress(&setting, &experiments, &mut |stage| {
        if !bar.message().is_empty() {
            bar.inc(1);
        }
        bar.set_message(stage.to_owned());
    })
    .map_err(|e| e.to_string());
    bar.finish_and_clear();
    let identification = identification?;

    let origin = if plant.is_some() {
        "the heating plant's generated experiments by `cargo xtask identify`"
    } else {
        "logs by `cargo xtask identify`"
    };
    write(
        &out.join("narmax_plant.json"),
        &to_json(&narmax_config(&identification, origin, root)?)?,
    )?;
    write(
        &out.join("identified_armax_plant.json"),
        &to_json(&single_config(&identification))?,
    )?;
    for (name, data) in [
        ("estimation", &experiments.estimation),
        ("selection", &experiments.selection),
        ("validation", &experiments.validation),
    ]
    .into_iter()
    .chain(
        experiments
            .regimes
            .iter()
            .enumerate()
            .map(|(i, d)| (["regime1", "regime2", "regime3", "regime4"][i], d)),
    ) {
        write(&out.join(format!("{name}.csv")), &data.to_csv())?;
    }
    write_report(out, &experiments, &identification, plant.as_ref())?;
    println!("identification written to {}", out.display());
    println!(
        "validation NRMSE: single {:.4} (refined {:.4}), multiple: local learning {:.4}, shipped {:.4}",
        identification.single_errors.nrmse,
        identification.refined_single_errors.nrmse,
        identification.local_learning_errors.nrmse,
        identification.multiple_errors.nrmse
    );
    if !identification.shape_errors.is_empty() {
        print!("{}", shape_table(&identification));
    }
    Ok(())
}

/// The identification's figures (the estimation experiment, the validation with every model
/// run free, the sigma search, the validity functions; the steady-state map when the plant
/// is known) and its `report.md`, into `out`.
pub fn write_report(
    out: &Path,
    data: &Experiments,
    found: &Identification,
    plant: Option<&PlantParameters>,
) -> Result<(), String> {
    register_font()?;
    figures(out, data, found, plant)?;
    write(&out.join("report.md"), &report(found, plant))
}

/// The stages [`identify_with_progress`] announces: orders (when chosen), the fits, the
/// sigma grid, the single model's refinement, the scheduled structure (when chosen), one
/// per candidate grid, the shared structure (when chosen) and the shared candidates.
fn stage_count(setting: &Setting) -> u64 {
    (usize::from(setting.orders.is_none())
        + usize::from(setting.scheduled_orders.is_none())
        + usize::from(setting.shared_structure.is_none())
        + 4
        + setting.grids.len()) as u64
}

/// The shipped single and multiple models on each validation experiment of another shape,
/// with every candidate, as Markdown.
fn shape_table(found: &Identification) -> String {
    let columns: Vec<usize> = (0..found.candidates.len()).collect();
    let names: Vec<String> = columns
        .iter()
        .map(|&i| found.candidates[i].describe())
        .collect();
    let mut md = format!(
        "| validation experiment | single NRMSE | {} | shipped / single |\n|---|---|{}---|\n",
        names
            .iter()
            .map(|n| format!("{n} NRMSE"))
            .collect::<Vec<_>>()
            .join(" | "),
        "---|".repeat(names.len())
    );
    for s in &found.shape_errors {
        let candidates: Vec<String> = columns
            .iter()
            .map(|&i| format!("{:.4}", s.candidates[i]))
            .collect();
        let _ = writeln!(
            md,
            "| {} | {:.4} | {} | {:.2} |",
            s.shape,
            s.single.nrmse,
            candidates.join(" | "),
            s.ratio()
        );
    }
    let means: Vec<String> = columns
        .iter()
        .map(|&i| {
            format!(
                "{:.2}",
                found
                    .shape_errors
                    .iter()
                    .map(|s| s.candidates[i] / s.single.nrmse)
                    .sum::<f64>()
                    / found.shape_errors.len() as f64
            )
        })
        .collect();
    let _ = writeln!(
        md,
        "| mean ratio to single | 1 | {} | {:.2} |",
        means.join(" | "),
        found.mean_shape_ratio()
    );
    md
}

fn figures(
    out: &Path,
    data: &Experiments,
    found: &Identification,
    plant: Option<&PlantParameters>,
) -> Result<(), String> {
    let e = &data.estimation;
    stacked(
        &out.join("fig3_identification_data.png"),
        &e.time,
        "time (s)",
        &[
            Panel {
                title: "Fig. 3: heater voltage u",
                y_label: "u (V)",
                curves: vec![("u", &e.u)],
            },
            Panel {
                title: "fan voltage v",
                y_label: "v (V)",
                curves: vec![("v", &e.v)],
            },
            Panel {
                title: "sensor output y",
                y_label: "y (V)",
                curves: vec![("y", &e.y)],
            },
        ],
    )?;
    let v = &data.validation;
    stacked(
        &out.join("fig8_validation.png"),
        &v.time,
        "time (s)",
        &[Panel {
            title: "Fig. 8: validation data and the models run free on its inputs",
            y_label: "y (V)",
            curves: vec![
                ("measured", &v.y),
                ("single ARMAX (shipped)", &found.single_simulation),
                ("multiple, local learning", &found.local_simulation),
                ("multiple (shipped)", &found.multiple_simulation),
            ],
        }],
    )?;
    let grid = &found.grid;
    heat_maps(
        &out.join("fig7_nrmse_vs_sigma.png"),
        &["Fig. 7: log10 NRMSE, local learning".to_owned()],
        ("sigma_u (V)", "sigma_v (V)"),
        &grid.sigma_u,
        &grid.sigma_v,
        &|_, i, j| grid.nrmse[i][j],
        true,
    )?;
    let validity = found.local_validity();
    let us: Vec<f64> = (0..=40).map(|i| 0.05 * i as f64).collect();
    let vs: Vec<f64> = (0..=40).map(|i| 3.0 + 0.05 * i as f64).collect();
    let titles: Vec<String> = (1..=4).map(|i| format!("Fig. 5: w{i}")).collect();
    let weight = |panel: usize, i: usize, j: usize| {
        let mut w = vec![0.0; validity.len()];
        validity.validity_weights(&[us[i], vs[j]], &mut w);
        w[panel]
    };
    heat_maps(
        &out.join("fig5_validity_functions.png"),
        &titles,
        ("u (V)", "v (V)"),
        &us,
        &vs,
        &weight,
        false,
    )?;
    if let Some(plant) = plant {
        let us: Vec<f64> = (0..=20).map(|i| 0.1 * i as f64).collect();
        let fans = [3.0, 3.5, 4.0, 4.5, 5.0];
        let hold = 5.0 * plant.time_constant(3.0);
        let map = steady_state_map(plant, &us, &fans, hold).map_err(|e| e.to_string())?;
        let labels = [
            "v = 3.0 V",
            "v = 3.5 V",
            "v = 4.0 V",
            "v = 4.5 V",
            "v = 5.0 V",
        ];
        stacked(&out.join("steady_state_map.png"), &us, "u (V)", &[Panel {
            title: "Steady-state map of the heating plant (step series, each held 5 time constants)",
            y_label: "y (V)",
            curves: labels.iter().zip(&map).map(|(l, ys)| (*l, ys.as_slice())).collect(),
        }])?;
    }
    Ok(())
}

fn poles_text(model: &multimodel::Armax) -> String {
    model
        .poles()
        .iter()
        .map(multimodel::pole_text)
        .collect::<Vec<_>>()
        .join(", ")
}

/// `na`, and per input its delay and number of coefficients, read off the polynomials.
fn structure(model: &multimodel::Armax) -> String {
    let input = |b: &[f64]| {
        let delay = b.iter().take_while(|&&x| x == 0.0).count();
        format!("nk {delay}, nb {}", b.len() - delay)
    };
    format!(
        "na {}; u: {}; v: {}",
        model.a.len(),
        input(&model.b[0]),
        input(&model.b[1])
    )
}

fn report(found: &Identification, plant: Option<&PlantParameters>) -> String {
    let mut md = String::new();
    let o = found.orders;
    let _ = writeln!(md, "# Identification report\n");
    match plant {
        Some(p) => {
            let _ = writeln!(md, "Data: experiments generated on the heating plant (eq. 3.1), {} V sensor noise, 10,000 samples each at 0.1 s: a full-range estimation experiment (Fig. 3), one per regime, broadband full-range experiments (heater levels held 0.1 to 20 s, log-uniform), full-range selection experiments (one like Fig. 3, one broadband) on which the widths, the grid of local models and the stopping of the refinement are chosen, and separate validation experiments with other seeds: one like Fig. 3 and {} of other shapes (6,000 samples each). No error below is measured on data a fit or a choice has seen.\n", p.noise_std, found.shape_errors.len());
        }
        None => {
            let _ = writeln!(md, "Data: the logs given; each regime log split in halves (first half fitted, second half for Table 2), and the validation log too (first half for choosing the widths, second half for the errors).\n");
        }
    }
    let _ = writeln!(md, "Structure of the single model and of the local models of global learning scheduled as the paper does, at w(u(k), v(k)) (chosen by AIC on the simulation error of the estimation data, unless given): na = {}, nb = {:?}, delays nk = {:?} samples, noise order nc = {} (ARMAX by extended least squares), with an intercept. Local learning chooses each local model's structure on its own regime's data (Table 2).\n", o.na, o.nb, o.nk, o.nc);
    if let Some(c) = found
        .candidates
        .iter()
        .find(|c| c.delays != SchedulingDelays::SAME_SAMPLE && c.sharing == Sharing::None)
    {
        let s = c.orders;
        let _ = writeln!(md, "Structure of the local models scheduled at their heater delay, w(u(k - nk_u), v(k)) (one heater coefficient, so that the blend of their heater terms is a static nonlinearity of the heater voltage whose heat arrives; na and nk_u chosen by AIC on the simulation error of a 2 x 2 blend on the selection data, from the same delays and orders as the single model's search): na = {}, nb = {:?}, delays nk = {:?} samples, with an intercept.\n", s.na, s.nb, s.nk);
    }
    if let Some(c) = found.candidates.iter().find(|c| c.sharing != Sharing::None) {
        let _ = writeln!(md, "Structure of the second-order local models sharing their denominators along u, scheduled at {} (the local models of one fan level share A(q), so that the blend's poles move with the fan only and its heater terms are a static nonlinearity of u(k - nk_u); started by instrumental variables on the free run of the best model scheduled at its heater delay; nk_u, then the fan's scheduling delay, chosen by AIC on the simulation error of a 2 x 2 blend on the selection data): na = {}, nb = {:?}, delays nk = {:?} samples, with an intercept.\n", describe_scheduling(c.delays), c.orders.na, c.orders.nb, c.orders.nk);
    }
    let _ = writeln!(
        md,
        "## Table 2: local models (local learning), each on its own regime's validation data\n"
    );
    let _ = writeln!(md, "| model | regime | structure | NRMSE (eq. 3.3) | fit % | poles |\n|---|---|---|---|---|---|");
    for (i, ((fit, errors), regime)) in found
        .local
        .iter()
        .zip(&found.local_errors)
        .zip(PAPER_REGIMES)
        .enumerate()
    {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {:.4} | {:.1} | {} |",
            i + 1,
            regime.describe(),
            structure(&fit.model),
            errors.nrmse,
            errors.fit_percent,
            poles_text(&fit.model)
        );
    }
    let _ = writeln!(md, "\nThe paper: 0.0801, 0.0973, 0.1006, 0.0253.\n");
    let _ = writeln!(md, "## Table 3a: widths of the validity functions\n");
    let _ = writeln!(md, "| | sigma_u | sigma_v |\n|---|---|---|");
    let _ = writeln!(
        md,
        "| local learning, best of the 41 x 41 grid (Fig. 7) | {:.3} | {:.3} |",
        found.grid.best.0, found.grid.best.1
    );
    for c in &found.candidates {
        let _ = writeln!(
            md,
            "| global learning, {}, refined (Levenberg-Marquardt) | {:.3} | {:.3} |",
            c.describe(),
            c.validity.sigma[0],
            c.validity.sigma[1]
        );
    }
    let _ = writeln!(md, "| the paper | 0.43 | 0.40 |\n");
    let _ = writeln!(
        md,
        "## Table 3b: single and multiple models on the validation data\n"
    );
    let _ = writeln!(md, "| model | NRMSE (eq. 3.3) | fit % |\n|---|---|---|");
    for (name, e) in [
        ("single ARMAX, extended least squares", &found.single_errors),
        (
            "single ARMAX, refined on the simulation error (shipped)",
            &found.refined_single_errors,
        ),
        ("multiple, local learning", &found.local_learning_errors),
        (
            "multiple, global learning refined, chosen grid (shipped)",
            &found.multiple_errors,
        ),
    ] {
        let _ = writeln!(md, "| {name} | {:.4} | {:.1} |", e.nrmse, e.fit_percent);
    }
    let _ = writeln!(md, "\n## Candidate multiple models (selection data)\n");
    let _ = writeln!(md, "| grid, scheduling | parameters | selection MSE, start (least squares; instrumental variables for second order) | selection MSE, refined | AIC | |\n|---|---|---|---|---|---|");
    for (i, c) in found.candidates.iter().enumerate() {
        let chosen = if found.chosen == Some(i) {
            "chosen and shipped"
        } else if !c.usable() {
            "a local model unstable"
        } else {
            ""
        };
        let _ = writeln!(
            md,
            "| {} | {} | {:.3e} | {:.3e} | {:.0} | {chosen} |",
            c.describe(),
            c.parameters,
            c.start_selection_mse,
            c.selection_mse,
            c.score
        );
    }
    if !found.shape_errors.is_empty() {
        let _ = writeln!(
            md,
            "\n## Validation experiments of other shapes (shipped models, run free)\n"
        );
        let _ = writeln!(md, "{}", shape_table(found));
        let _ = writeln!(
            md,
            "The target of issue 9: every ratio at most 0.5, their mean at most 0.36.\n"
        );
    }
    let _ = writeln!(md, "\nThe paper: single 0.1453, multiple 0.0517. NRMSE (eq. 3.3) divides by the sum of y squared, so with the room-temperature offset in y it is several times smaller than 1 - fit/100.\n");
    match found.shipped_model() {
        Ok(shipped) => {
            let _ = writeln!(
                md,
                "Shipped in NarmaxPlant.fmu: the set from {}, sigma = ({:.3}, {:.3}).\n",
                shipped.method, shipped.validity.sigma[0], shipped.validity.sigma[1]
            );
        }
        Err(e) => {
            let _ = writeln!(md, "No set can be shipped: {e}.\n");
        }
    }
    let unstable: Vec<String> = found
        .local
        .iter()
        .enumerate()
        .filter_map(|(i, f)| {
            f.model
                .unstable_pole()
                .map(|p| format!("local model {} (pole modulus {:.4})", i + 1, p.norm()))
        })
        .collect();
    if !unstable.is_empty() {
        let _ = writeln!(
            md,
            "Unstable local models from local learning: {}. An FMU refuses them.\n",
            unstable.join(", ")
        );
    }
    let _ = writeln!(md, "## Figures\n\n![Fig. 3](fig3_identification_data.png)\n\n![Fig. 5](fig5_validity_functions.png)\n\n![Fig. 7](fig7_nrmse_vs_sigma.png)\n\n![Fig. 8](fig8_validation.png)\n");
    if plant.is_some() {
        let _ = writeln!(md, "![steady-state map](steady_state_map.png)");
    }
    md
}

/// Prints the ARX identification of dryer.dat as Markdown.
pub fn dryer(path: &Path) -> Result<(), String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let log = Experiment::parse_daisy_siso(&text, &path.display().to_string(), 0.08)
        .map_err(|e| e.to_string())?;
    let search = identification::Search {
        max_delay: 6,
        max_order: 3,
        noise_order: 0,
        inputs: 1,
    };
    let found =
        identification::pipeline::identify_split(&log, search).map_err(|e| e.to_string())?;
    let model = &found.fit.model;
    let list = |x: &[f64]| {
        x.iter()
            .map(|c| format!("{c:.5}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    println!("dryer.dat: {} samples at 0.08 s; means removed from each half; ARX estimated on samples 1-{}, validated on {}-{}", log.len(), log.len() / 2, log.len() / 2 + 1, log.len());
    println!(
        "| orders (AIC on simulation error) | na = {}, nb = {}, delay nk = {} samples |",
        found.orders.na, found.orders.nb[0], found.orders.nk[0]
    );
    println!("| A(q) coefficients a1.. | {} |", list(&model.a));
    println!("| B(q) coefficients b0.. | {} |", list(&model.b[0]));
    println!("| poles | {} |", poles_text(model));
    println!(
        "| validation (second half, run free) | fit {:.1} %, NRMSE (eq. 3.3) {:.4} |",
        found.validation.fit_percent, found.validation.nrmse
    );
    Ok(())
}
