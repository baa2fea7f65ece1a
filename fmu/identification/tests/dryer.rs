//! The pipeline on real data: DaISy's dryer.dat (a PT326 air heater), read from
//! `THERMO_DATA_DIR` or `../shared/data` beside the checkout, never copied into the repo.
//! Skipped where the file is absent, except under `CI=true`, where that is a failure.

use std::path::PathBuf;

use identification::pipeline::identify_split;
use identification::{Experiment, Search};

fn dryer() -> Option<Experiment> {
    let folders: Vec<PathBuf> = std::env::var_os("THERMO_DATA_DIR")
        .map(PathBuf::from)
        .into_iter()
        .chain([PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data")])
        .collect();
    let Some(path) = folders
        .iter()
        .map(|f| f.join("dryer.dat"))
        .find(|p| p.exists())
    else {
        let looked = folders
            .iter()
            .map(|f| f.display().to_string())
            .collect::<Vec<_>>()
            .join(", ");
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "dryer.dat is missing under CI=true (looked in {looked})"
        );
        eprintln!("skipped: dryer.dat not found (looked in {looked}; set THERMO_DATA_DIR)");
        return None;
    };
    let text = std::fs::read_to_string(&path).unwrap();
    Some(Experiment::parse_daisy_siso(&text, &path.display().to_string(), 0.08).unwrap())
}

#[test]
fn arx_on_the_dryer_validates_on_the_second_half() {
    let Some(log) = dryer() else { return };
    assert_eq!(log.len(), 1000);
    let found = identify_split(
        &log,
        Search {
            max_delay: 6,
            max_order: 3,
            noise_order: 0,
            inputs: 1,
        },
    )
    .unwrap();
    // The data's README: an input delay of about 3 samples.
    assert!((2..=4).contains(&found.orders.nk[0]), "{:?}", found.orders);
    assert!(
        found.fit.model.unstable_pole().is_none(),
        "{:?}",
        found.fit.model.poles()
    );
    // A good linear model of this process simulates the second half to well over 80 %.
    assert!(
        found.validation.fit_percent > 80.0,
        "{:?} {:?}",
        found.orders,
        found.validation
    );
}
