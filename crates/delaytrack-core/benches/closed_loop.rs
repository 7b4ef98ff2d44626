//! Criterion benchmarks of the closed loop.
//!
//! `paper_60s`: the paper's scenario (h = 0.12 s, n = 3, 60 s at 1 ms,
//! 60,000 steps) recorded in full, as `simulate` does (27 numbers a row,
//! 13 MB, allocated afresh by every call). `paper_60s_summary`: the same run
//! reduced to its metrics as it goes, as a batch or sweep runs it (no
//! output to allocate). `paper_60s_none`: the recorded run with the law on
//! the measured state (no predictor), the baseline the chain's cost is read
//! against.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use delaytrack_core::{batch::run_one, simulate, PredictorKind, Scenario, SummaryOptions};

fn closed_loop(c: &mut Criterion) {
    let paper = Scenario::paper();
    c.bench_function("paper_60s", |b| b.iter(|| simulate(black_box(&paper)).unwrap()));
    let options = SummaryOptions::default();
    c.bench_function("paper_60s_summary", |b| b.iter(|| run_one(black_box(&paper), &options).unwrap()));
    let mut none = Scenario::paper();
    none.predictor.kind = PredictorKind::None;
    c.bench_function("paper_60s_none", |b| b.iter(|| simulate(black_box(&none)).unwrap()));
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = closed_loop
}
criterion_main!(benches);
