//! Criterion benchmarks of the closed loop.
//!
//! `paper_60s`: the paper's scenario (h = 0.12 s, n = 3, 60 s at 1 ms,
//! 60,000 steps) recorded in full, as `simulate` does (27 numbers a row,
//! 13 MB, allocated afresh by every call). `paper_60s_summary`: the same run
//! reduced to its metrics as it goes, as a batch or sweep runs it (no
//! output to allocate). `paper_60s_loop`: the integrator alone, its rows
//! handed to an observer that keeps only the last, and
//! `paper_60s_loop_portable` the same through the portable integrator (no
//! SIMD lanes), the baseline the lanes are read against. `paper_60s_none`:
//! the recorded run with the law on the measured state (no predictor).

use std::ops::ControlFlow;

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use delaytrack_core::measurement::Exact;
use delaytrack_core::plant::KinematicUnicycle;
use delaytrack_core::sim::{ClosedLoop, Observer, Sample};
use delaytrack_core::{batch::run_one, simulate, PredictorKind, Scenario, SubpredictorChain, SummaryOptions};

/// Keeps the last row's plant state.
struct Last(f64);

impl Observer for Last {
    fn observe(&mut self, s: &Sample<'_>) -> ControlFlow<()> {
        self.0 = s.body[0];
        ControlFlow::Continue(())
    }
}

fn closed_loop(c: &mut Criterion) {
    let paper = Scenario::paper();
    c.bench_function("paper_60s", |b| b.iter(|| simulate(black_box(&paper)).unwrap()));
    let options = SummaryOptions::default();
    c.bench_function("paper_60s_summary", |b| b.iter(|| run_one(black_box(&paper), &options).unwrap()));

    let (grid, law) = paper.validate().unwrap();
    let n = paper.predictor.stages;
    let chain = SubpredictorChain::new(paper.stage_gains().unwrap(), paper.predictor.initial, grid.horizon_steps / n).unwrap();
    let cl = ClosedLoop { plant: &KinematicUnicycle, predictor: &chain, reference: &paper.reference, law: &law };
    c.bench_function("paper_60s_loop", |b| {
        b.iter(|| {
            let mut last = Last(0.0);
            cl.run(black_box(&paper.initial_pose), grid, &mut last).unwrap();
            last.0
        })
    });
    c.bench_function("paper_60s_loop_portable", |b| {
        b.iter(|| {
            let mut last = Last(0.0);
            cl.run_portable(&Exact, black_box(&paper.initial_pose), grid, &mut last).unwrap();
            last.0
        })
    });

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
