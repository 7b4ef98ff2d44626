//! Runs the paper's scenario `N` times (default 20), prints the end pose and
//! the fastest run's wall time: a target for profilers (`perf record`,
//! `valgrind --tool=callgrind`) and a quick timing between criterion runs.

fn main() {
    let runs: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(20);
    let scenario = delaytrack_core::Scenario::paper();
    let (mut last, mut best) = (0.0, f64::INFINITY);
    for _ in 0..runs {
        let start = std::time::Instant::now();
        let tr = delaytrack_core::simulate(&scenario).expect("paper scenario runs");
        best = best.min(start.elapsed().as_secs_f64());
        last = tr.pose[tr.pose.len() - 3];
    }
    println!("x(60 s) = {last}; fastest of {runs} runs: {:.2} ms", best * 1e3);
}
