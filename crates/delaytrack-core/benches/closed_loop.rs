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
//!
//! `reference_60s_loop/<kind>`: `paper_60s_loop` with the lemniscate
//! swapped for the reference of `scenarios/circle.toml`,
//! `scenarios/waypoints.toml` or `scenarios/from_file.toml` (everything
//! else the paper's), and the lemniscate itself in the same group, the
//! baseline the other kinds are read against (docs/performance.md,
//! "Reference kinds"). `reference_60s_sample/<kind>`: the same references
//! alone, the targets `ξd(t + h)` of a 60 s run on its half-step grid
//! (0.5 ms), 937 blocks of 129 points (64 steps each) as the loop asks for
//! them: the part of `reference_60s_loop` that depends on the kind.

use std::ops::ControlFlow;

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use delaytrack_core::measurement::Exact;
use delaytrack_core::plant::KinematicUnicycle;
use delaytrack_core::schema::Value;
use delaytrack_core::sim::{ClosedLoop, Observer, Sample};
use delaytrack_core::{
    batch::run_one, simulate, PredictorKind, RefPoint, Reference, Scenario, SubpredictorChain, SummaryOptions, ValidScenario,
};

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

/// The scenario file `scenarios/<name>.toml`, validated, with a `file`
/// reference's relative path taken from the file's folder (as the command
/// line does), not from the bench's working directory.
fn scenario_file(name: &str) -> ValidScenario {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios");
    let text = std::fs::read_to_string(format!("{dir}/{name}.toml")).unwrap();
    let text = text.replace("path = \"s_curve.csv\"", &format!("path = \"{dir}/s_curve.csv\""));
    ValidScenario::from_value(&Value::from_toml(&text).unwrap()).unwrap()
}

fn reference_kinds(c: &mut Criterion) {
    let mut group = c.benchmark_group("reference_60s_loop");
    let kinds = [("lemniscate", "paper"), ("circle", "circle"), ("waypoints", "waypoints"), ("file", "from_file")];
    for (kind, file) in kinds {
        let scenario = Scenario { reference: scenario_file(file).scenario().reference.clone(), ..Scenario::paper() };
        let (grid, law) = scenario.validate().unwrap();
        let n = scenario.predictor.stages;
        let chain = SubpredictorChain::new(scenario.stage_gains().unwrap(), scenario.predictor.initial, grid.horizon_steps / n).unwrap();
        let cl = ClosedLoop { plant: &KinematicUnicycle, predictor: &chain, reference: &scenario.reference, law: &law };
        group.bench_function(kind, |b| {
            b.iter(|| {
                let mut last = Last(0.0);
                cl.run(black_box(&scenario.initial_pose), grid, &mut last).unwrap();
                last.0
            })
        });
    }
    group.finish();

    let mut group = c.benchmark_group("reference_60s_sample");
    for (kind, file) in kinds {
        let reference = scenario_file(file).scenario().reference.clone();
        group.bench_function(kind, |b| {
            let mut block = [RefPoint::default(); 129];
            b.iter(|| {
                let mut sum = 0.0;
                for i in 0..(120_000 / 128) {
                    black_box(&reference).sample(0.12 + i as f64 * 0.064, 5e-4, &mut block);
                    sum += block[128].omega;
                }
                sum
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = closed_loop, reference_kinds
}
criterion_main!(benches);
