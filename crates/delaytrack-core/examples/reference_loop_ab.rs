//! The closed loop of a 60 s run (the integrator alone, as criterion's
//! `reference_60s_loop/<kind>`) for each reference kind, the kinds taking
//! turns round after round so that a slow spell of the host hits them all
//! alike; prints each kind's median over the rounds as a ratio to the
//! lemniscate's (docs/performance.md, "Reference kinds").
//!
//! `taskset -c 1 cargo run --release -p delaytrack-core --example reference_loop_ab [ROUNDS]`
mod common;
use common::Last;

use std::time::Instant;

use delaytrack_core::plant::KinematicUnicycle;
use delaytrack_core::schema::Value;
use delaytrack_core::sim::ClosedLoop;
use delaytrack_core::{Scenario, SubpredictorChain, ValidScenario};

fn main() {
    let rounds: usize = std::env::args().nth(1).map_or(15, |a| a.parse().expect("ROUNDS is a whole number"));
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios");
    let kinds = [("lemniscate", "paper"), ("circle", "circle"), ("waypoints", "waypoints"), ("file", "from_file")];
    let scenarios: Vec<Scenario> = kinds
        .iter()
        .map(|(_, file)| {
            let text = std::fs::read_to_string(format!("{dir}/{file}.toml")).unwrap();
            let text = text.replace("path = \"s_curve.csv\"", &format!("path = \"{dir}/s_curve.csv\""));
            let v = ValidScenario::from_value(&Value::from_toml(&text).unwrap()).unwrap();
            Scenario { reference: v.scenario().reference.clone(), ..Scenario::paper() }
        })
        .collect();
    let mut times = vec![Vec::new(); kinds.len()];
    for round in 0..=rounds {
        for (i, s) in scenarios.iter().enumerate() {
            let (grid, law) = s.validate().unwrap();
            let n = s.predictor.stages;
            let chain = SubpredictorChain::new(s.stage_gains().unwrap(), s.predictor.initial, grid.horizon_steps / n).unwrap();
            let cl = ClosedLoop { plant: &KinematicUnicycle, predictor: &chain, reference: &s.reference, law: &law };
            let mut last = Last(0.0);
            let start = Instant::now();
            cl.run(std::hint::black_box(&s.initial_pose), grid, &mut last).unwrap();
            let elapsed = start.elapsed().as_secs_f64();
            std::hint::black_box(last.0);
            if round > 0 {
                times[i].push(elapsed); // round 0 warms up
            }
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let base = median(&mut times[0].clone());
    for ((name, _), t) in kinds.iter().zip(times.iter_mut()) {
        let m = median(t);
        println!("{name:>10}: median {:.2} ms over {rounds} rounds, {:.2}x the lemniscate", m * 1e3, m / base);
    }
}
