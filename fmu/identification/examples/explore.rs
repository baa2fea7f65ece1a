use identification::pipeline::*;
fn main() {
    let mut setting = Setting::paper(thermal_physics::PlantParameters::default());
    let args: Vec<String> = std::env::args().collect();
    if args.len() > 1 { let v: Vec<usize> = args[1].split(',').map(|x| x.parse().unwrap()).collect(); setting.orders = Some(identification::Orders { na: v[0], nb: [v[1], v[1]], nk: [v[2], v[3]], nc: v[4] }); }
    let data = Experiments::generate(&setting).unwrap();
    let t1 = std::time::Instant::now();
    let id = identify(&setting, &data).unwrap();
    println!("identify {:?}", t1.elapsed());
    println!("orders {:?}", id.orders);
    println!("single {:?}", id.single_errors);
    for e in &id.local_errors { println!("local {:?}", e); }
    println!("grid best {:?}", id.grid.best);
    println!("local learning {:?}", id.local_learning_errors);
    println!("global learning {:?}", id.global_learning_errors);
}
