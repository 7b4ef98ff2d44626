//! Runs a batch of `N` paper-length runs (default 8) at the RK4 step `STEP`
//! (default 1 ms) through `run_batch`, five times, and prints the best
//! batch's runs per second: a target for profilers (`perf record`) and a
//! quick timing of the packed runs. The runs differ in their initial pose,
//! as `bench/batch_throughput.py`'s do; set `RAYON_NUM_THREADS=1` for one
//! thread. `batch_paper N STEP noisy` measures each run with motion-capture
//! noise (σ = 1 mm, 5 mrad), run `k` with seed `k`, as a seed sweep does.
//!
//!     cargo run --release -p delaytrack-core --example batch_paper -- 8 0.001 [noisy]

fn main() {
    let mut args = std::env::args().skip(1);
    let runs: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(8);
    let step: f64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(1e-3);
    let noisy = args.next().as_deref() == Some("noisy");
    let scenarios: Vec<delaytrack_core::Scenario> = (0..runs)
        .map(|k| {
            let mut s = delaytrack_core::Scenario::paper();
            s.step = step;
            s.initial_pose[0] += 1e-3 * k as f64;
            if noisy {
                s.noise = Some(delaytrack_core::scenario::NoiseSpec { position: 1e-3, heading: 5e-3, seed: k as u64 });
            }
            s
        })
        .collect();
    let options = delaytrack_core::SummaryOptions::default();
    let mut best = f64::INFINITY;
    let mut rms = 0.0;
    for _ in 0..5 {
        let start = std::time::Instant::now();
        let sums = delaytrack_core::run_batch(&scenarios, &options).expect("paper scenarios run");
        best = best.min(start.elapsed().as_secs_f64());
        rms = sums[0].rms_position_error;
    }
    println!("{runs} runs at step {step} s: {:.1} runs/s (best of 5 batches); run 0's RMS position error {rms:.6e} m", runs as f64 / best);
}
