use identification::*;
use identification::experiments::*;
fn main() {
    let noise: f64 = std::env::args().nth(1).map(|s| s.parse().unwrap()).unwrap_or(0.0);
    let p = thermal_physics::PlantParameters { noise_std: noise, ..Default::default() };
    let data = random_experiment(&p, &FULL_RANGE, 10000, 1).unwrap();
    for nk in [0usize, 2, 3, 4, 5, 6, 8, 10, 12] {
        let o = Orders { na: 2, nb: [2, 2], nk: [nk, 6], nc: 0 };
        let f = fit_arx(&[&data], o, 1.0, "x").unwrap();
        let sim = multiple::simulate_single(&f.model, &data, 1.0);
        println!("nk_u {nk}: one-step {:.3e} sim nrmse {:.4} fit {:.1}", f.residual_variance, paper_nrmse(&data.y, &sim), fit_percent(&data.y, &sim));
    }
}
