//! This machine's latency of one dependent f64 multiply and one dependent
//! add, in ns: the unit that turns a step's operation count into a time
//! floor (bench/batch_throughput.py). Multiplies take 4 cycles on the x86
//! cores of the last decade, so `4 / ns_per_mul` estimates the clock.
//!
//!     cargo run --release -p delaytrack-core --example fp_latency

use std::hint::black_box;
use std::time::Instant;

/// Median over 7 tries of the time per operation of a chain of `n`
/// dependent applications of `op` (each uses the last result, so they cannot
/// overlap; without fast-math the compiler may not reassociate them).
fn ns_per_op(n: u64, op: impl Fn(f64, f64) -> f64) -> f64 {
    let mut times: Vec<f64> = (0..7)
        .map(|_| {
            let (mut x, c) = (black_box(1.0), black_box(1.000_000_000_1));
            let start = Instant::now();
            for _ in 0..n {
                x = op(x, c);
            }
            black_box(x);
            start.elapsed().as_secs_f64() * 1e9 / n as f64
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[3]
}

fn main() {
    let n = 200_000_000;
    let mul = ns_per_op(n, |x, c| x * c);
    let add = ns_per_op(n, |x, c| x + c);
    println!("dependent f64 multiply: {mul:.3} ns; add: {add:.3} ns; clock ≈ {:.2} GHz (4-cycle multiply)", 4.0 / mul);
}
