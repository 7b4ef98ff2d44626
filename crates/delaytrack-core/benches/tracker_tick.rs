//! Criterion benchmark of one tick of the discrete tracker: the paper's
//! chain (n = 3, h = 0.12 s) at Ts = 10 ms, fed the exact pose of a robot
//! on the lemniscate (a fresh, accepted pose every tick).

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use delaytrack_core::{PoseSample, Scenario, Tracker};

fn tick(c: &mut Criterion) {
    let cfg = Scenario::paper().tracker_config(0.01, None).unwrap();
    let mut tr = Tracker::new(cfg).unwrap();
    let mut k = 0u64;
    c.bench_function("tracker_tick", |b| {
        b.iter(|| {
            let t = k as f64 * 0.01;
            k += 1;
            let pose = [0.7 * (0.157 * t).cos(), 0.4 * (0.314 * t).sin(), 0.1 * t];
            black_box(tr.update(t, Some(PoseSample { stamp: t, pose: black_box(pose) })))
        })
    });
}

criterion_group!(benches, tick);
criterion_main!(benches);
