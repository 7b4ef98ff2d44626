//! Runs the runs of `delaytrack.stability_map()`'s default map through
//! `run_batch`, three times, and prints the fastest batch's wall time: a
//! target for profilers and a quick timing of the map without Python. The
//! map: λ = 1..20 1/s (100 values) × h̄ = 5..500 ms (100 multiples of the
//! 5 ms step), one stage (h = h̄), the paper's scenario otherwise, 20 s a
//! run. `map_batch L H F` runs `L` λ from the `F`-th × the first `H` h̄ of
//! it instead.
//!
//!     cargo run --release -p delaytrack-core --example map_batch -- [L H [F]]

use delaytrack_core::batch::LANES;

fn main() {
    let mut args = std::env::args().skip(1);
    let lambdas: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(100);
    let hbars: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(100);
    let first: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(0);
    let step = 0.005;
    let mut scenarios = Vec::with_capacity(lambdas * hbars);
    for a in first..first + lambdas {
        // np.linspace(1, 20, 100)
        let lambda = 1.0 + 19.0 * a as f64 / 99.0;
        for b in 1..=hbars {
            let mut s = delaytrack_core::Scenario::paper();
            s.predictor.stages = 1;
            s.predictor.gains = vec![[lambda; 3]];
            s.delay = step * b as f64;
            s.step = step;
            s.duration = 20.0;
            scenarios.push(s);
        }
    }
    let options = delaytrack_core::SummaryOptions::default();
    let mut best = f64::INFINITY;
    let (mut converged, mut steps, mut group_steps) = (0, 0.0, 0.0);
    for _ in 0..3 {
        let start = std::time::Instant::now();
        let sums = delaytrack_core::run_batch(&scenarios, &options).expect("map scenarios run");
        best = best.min(start.elapsed().as_secs_f64());
        converged = sums.iter().filter(|s| s.converged).count();
        steps = sums.iter().map(|s| s.end_time / step).sum::<f64>();
        // The runs of one h̄ in groups of LANES consecutive λ, as the batch
        // packs them: a group runs until its last run ends.
        group_steps = 0.0;
        for b in 0..hbars {
            let ends: Vec<f64> = (0..lambdas).map(|a| sums[a * hbars + b].end_time / step).collect();
            group_steps += ends.chunks(LANES).map(|c| LANES as f64 * c.iter().copied().fold(0.0, f64::max)).sum::<f64>();
        }
    }
    println!(
        "{} runs: {best:.3} s (best of 3 batches); {converged} converged; {:.1} M steps run, {:.1} M lane-steps in groups of {LANES}; {:.1} ns a step",
        scenarios.len(),
        steps / 1e6,
        group_steps / 1e6,
        best * 1e9 / steps
    );
}
