//! The paper's loop alone, its rows handed to an observer that only keeps
//! the last: how long the integrator takes without recording or summarising.
use std::ops::ControlFlow;

use delaytrack_core::plant::KinematicUnicycle;
use delaytrack_core::sim::{ClosedLoop, Observer, Sample};
use delaytrack_core::{Scenario, SubpredictorChain};

struct Last(f64);
impl Observer for Last {
    fn observe(&mut self, s: &Sample<'_>) -> ControlFlow<()> {
        self.0 = s.body[0];
        ControlFlow::Continue(())
    }
}

fn main() {
    let runs: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(40);
    let s = Scenario::paper();
    let (grid, law) = s.validate().expect("paper scenario");
    let n = s.predictor.stages;
    let chain = SubpredictorChain::new(vec![[4.0; 3]; n], s.predictor.initial, grid.horizon_steps / n).unwrap();
    let cl = ClosedLoop { plant: &KinematicUnicycle, predictor: &chain, reference: &s.reference, law: &law };
    let mut times = Vec::new();
    let mut obs = Last(0.0);
    for _ in 0..runs {
        let t0 = std::time::Instant::now();
        cl.run(&s.initial_pose, grid, &mut obs).unwrap();
        times.push(t0.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    println!("xr(60 s) = {}; fastest {:.2} ms, median {:.2} ms", obs.0, times[0] * 1e3, times[runs / 2] * 1e3);
}
