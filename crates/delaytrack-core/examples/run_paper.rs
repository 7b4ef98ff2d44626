//! Runs the paper's scenario `N` times (default 20), prints the end pose and
//! the fastest and the median run's wall time: a target for profilers (`perf record`,
//! `valgrind --tool=callgrind`) and a quick timing between criterion runs.
//! `run_paper N summary` runs the summarised path (what sweeps use) instead
//! of recording every row; `noisy` adds motion-capture pose noise.

fn main() {
    let mut args = std::env::args().skip(1);
    let runs: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(20);
    let rest: Vec<String> = args.collect();
    let summary = rest.iter().any(|a| a == "summary");
    let mut scenario = delaytrack_core::Scenario::paper();
    if rest.iter().any(|a| a == "noisy") {
        // Motion-capture noise, as the paper table's "mocap noise" rows.
        scenario.noise = Some(delaytrack_core::scenario::NoiseSpec { position: 1e-3, heading: 5e-3, seed: 1 });
    }
    let options = delaytrack_core::SummaryOptions::default();
    let (mut last, mut times) = (0.0, Vec::with_capacity(runs));
    for _ in 0..runs {
        let start = std::time::Instant::now();
        last = if summary {
            delaytrack_core::batch::run_one(&scenario, &options).expect("paper scenario runs").rms_position_error
        } else {
            let tr = delaytrack_core::simulate(&scenario).expect("paper scenario runs");
            tr.pose[tr.pose.len() - 3]
        };
        times.push(start.elapsed().as_secs_f64());
    }
    let what = if summary { "RMS position error" } else { "x(60 s)" };
    times.sort_by(f64::total_cmp);
    let (best, median) = (times[0], times[times.len() / 2]);
    println!("{what} = {last}; fastest of {runs} runs: {:.2} ms, median {:.2} ms", best * 1e3, median * 1e3);
}
