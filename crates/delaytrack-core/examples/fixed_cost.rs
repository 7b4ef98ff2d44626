//! Where a short run's time goes: the paper's scenario at Δ = h̄ = 0.04 s
//! (1,500 steps): recorded (`ValidScenario::simulate`, a `Vec` a field),
//! every field in one table (`ValidScenario::simulate_table`, what
//! `delaytrack.simulate` returns), nothing recorded (the same with no
//! field), and the loop alone with an observer that keeps only the last
//! row.
//! `fixed_cost [RUNS]` prints the fastest and median of each, alternately in
//! one process.
mod common;
use common::Last;

use delaytrack_core::plant::KinematicUnicycle;
use delaytrack_core::sim::ClosedLoop;
use delaytrack_core::{Field, Scenario, SubpredictorChain, ValidScenario};

fn main() {
    let runs: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(2000);
    let mut s = Scenario::paper();
    s.step = 0.04;
    let valid = ValidScenario::new(s.clone()).expect("valid");
    let (grid, law) = s.validate().expect("paper scenario");
    let n = s.predictor.stages;
    let chain = SubpredictorChain::new(s.stage_gains().expect("gains"), s.predictor.initial, grid.horizon_steps / n).expect("chain");
    let cl = ClosedLoop { plant: &KinematicUnicycle, predictor: &chain, reference: &s.reference, law: &law };
    let (mut recorded, mut table, mut unrecorded, mut bare) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut last = Last(0.0);
    let mut rows = 0;
    for _ in 0..runs {
        let t0 = std::time::Instant::now();
        rows += valid.simulate().expect("runs").len();
        recorded.push(t0.elapsed().as_secs_f64());
        let t0 = std::time::Instant::now();
        rows += valid.simulate_table(&Field::ALL).expect("runs").rows();
        table.push(t0.elapsed().as_secs_f64());
        let t0 = std::time::Instant::now();
        rows += valid.simulate_table(&[]).expect("runs").rows();
        unrecorded.push(t0.elapsed().as_secs_f64());
        let t0 = std::time::Instant::now();
        cl.run(&s.initial_pose, grid, &mut last).expect("runs");
        bare.push(t0.elapsed().as_secs_f64());
    }
    println!("{} steps, {rows} rows", grid.steps);
    for (name, times) in [
        ("recorded", &mut recorded),
        ("every field, one table", &mut table),
        ("nothing recorded", &mut unrecorded),
        ("loop alone", &mut bare),
    ] {
        times.sort_by(f64::total_cmp);
        println!("{name}: fastest {:.1} µs, median {:.1} µs", times[0] * 1e6, times[runs / 2] * 1e6);
    }
}
