//! This machine's clock, and its latency of one dependent f64 multiply and
//! one dependent add, in ns and in cycles: the units that turn a step's
//! operation count into a time floor (bench/batch_throughput.py).
//!
//! The clock comes from a chain of dependent integer adds, one cycle each
//! on the x86-64 and 64-bit ARM cores of the last two decades (the
//! floating-point latencies are not one number: a multiply takes 3 cycles
//! on AMD's Zen cores, 4 on Intel's of the last decade). On other CPUs the
//! clock is not estimated.
//!
//!     cargo run --release -p delaytrack-core --example fp_latency

use std::hint::black_box;
use std::time::Instant;

/// Median over 7 tries of the time per operation of a chain of `n`
/// dependent applications of `op` (each uses the last result, so they cannot
/// overlap; without fast-math the compiler may not reassociate them).
fn ns_per_op(n: u64, op: impl Fn(f64, f64) -> f64) -> f64 {
    median_of_7(|| {
        let (mut x, c) = (black_box(1.0), black_box(1.000_000_000_1));
        let start = Instant::now();
        for _ in 0..n {
            x = op(x, c);
        }
        black_box(x);
        start.elapsed().as_secs_f64() * 1e9 / n as f64
    })
}

fn median_of_7(f: impl Fn() -> f64) -> f64 {
    let mut times: Vec<f64> = (0..7).map(|_| f()).collect();
    times.sort_by(f64::total_cmp);
    times[3]
}

/// Nanoseconds per dependent integer add (one cycle), median of 7 chains of
/// `n` adds, eight to a loop pass (the loop's own counter runs beside the
/// chain, not in it).
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
fn ns_per_cycle(n: u64) -> Option<f64> {
    Some(median_of_7(|| {
        let mut x: u64 = black_box(1);
        let start = Instant::now();
        for _ in 0..n / 8 {
            // SAFETY: eight adds to one register, nothing else touched.
            #[cfg(target_arch = "x86_64")]
            unsafe {
                std::arch::asm!(
                    "add {x}, 1", "add {x}, 1", "add {x}, 1", "add {x}, 1",
                    "add {x}, 1", "add {x}, 1", "add {x}, 1", "add {x}, 1",
                    x = inout(reg) x, options(pure, nomem, nostack),
                );
            }
            // SAFETY: as above.
            #[cfg(target_arch = "aarch64")]
            unsafe {
                std::arch::asm!(
                    "add {x}, {x}, 1", "add {x}, {x}, 1", "add {x}, {x}, 1", "add {x}, {x}, 1",
                    "add {x}, {x}, 1", "add {x}, {x}, 1", "add {x}, {x}, 1", "add {x}, {x}, 1",
                    x = inout(reg) x, options(pure, nomem, nostack),
                );
            }
        }
        black_box(x);
        start.elapsed().as_secs_f64() * 1e9 / (n / 8 * 8) as f64
    }))
}

#[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
fn ns_per_cycle(_n: u64) -> Option<f64> {
    None
}

fn main() {
    let n = 200_000_000;
    let mul = ns_per_op(n, |x, c| x * c);
    let add = ns_per_op(n, |x, c| x + c);
    match ns_per_cycle(4 * n) {
        Some(cycle) => println!(
            "dependent f64 multiply: {mul:.3} ns ({:.1} cycles); add: {add:.3} ns ({:.1} cycles); clock ≈ {:.2} GHz (dependent integer adds)",
            mul / cycle,
            add / cycle,
            1.0 / cycle
        ),
        None => println!("dependent f64 multiply: {mul:.3} ns; add: {add:.3} ns; clock not estimated on this CPU"),
    }
}
