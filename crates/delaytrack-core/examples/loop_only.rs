//! The paper's loop alone, its rows handed to an observer that keeps only
//! the last: how long the integrator takes without recording or
//! summarising, through the SIMD lanes (where the CPU has them) and through
//! the portable integrator, alternately in one process (so that both see
//! the same machine). `loop_only [RUNS]` prints the fastest and median of
//! each.
mod common;
use common::Last;

use delaytrack_core::measurement::Exact;
use delaytrack_core::plant::KinematicUnicycle;
use delaytrack_core::sim::ClosedLoop;
use delaytrack_core::{Scenario, SubpredictorChain};

fn main() {
    let runs: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(40);
    let s = Scenario::paper();
    let (grid, law) = s.validate().expect("paper scenario");
    let n = s.predictor.stages;
    let chain = SubpredictorChain::new(s.stage_gains().expect("gains"), s.predictor.initial, grid.horizon_steps / n).expect("chain");
    let cl = ClosedLoop { plant: &KinematicUnicycle, predictor: &chain, reference: &s.reference, law: &law };
    let (mut lanes, mut portable) = (Vec::new(), Vec::new());
    let (mut a, mut b) = (Last(0.0), Last(0.0));
    for _ in 0..runs {
        let t0 = std::time::Instant::now();
        cl.run(&s.initial_pose, grid, &mut a).expect("runs");
        lanes.push(t0.elapsed().as_secs_f64());
        let t0 = std::time::Instant::now();
        cl.run_portable(&Exact, &s.initial_pose, grid, &mut b).expect("runs");
        portable.push(t0.elapsed().as_secs_f64());
    }
    for (name, times, last) in [("run", &mut lanes, a.0), ("run_portable", &mut portable, b.0)] {
        times.sort_by(f64::total_cmp);
        println!("{name}: xr(60 s) = {last:.15}; fastest {:.2} ms, median {:.2} ms", times[0] * 1e3, times[runs / 2] * 1e3);
    }
}
