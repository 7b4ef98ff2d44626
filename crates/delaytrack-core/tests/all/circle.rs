//! The circle reference (docs/scenario.md, `reference.kind = "circle"`):
//! the flatness identities of (35), the chain's prediction and the RK4
//! order on it, as on the paper's lemniscate.

use delaytrack_core::{simulate, Circle, InitialPrediction, Reference, ReferenceSpec, Scenario, Trajectory};

fn circle_scenario() -> Scenario {
    // The paper's loop (h = 0.12 s, n = 3, λ = 4) on a circle of 0.5 m at
    // 0.2 rad/s, the robot on the circle heading along it, at rest.
    let circle = Circle { center: [0.2, -0.1], radius: 0.5, rate: 0.2, phase: 0.3 };
    let start = circle.at(0.0);
    Scenario {
        reference: ReferenceSpec::Circle(circle),
        initial_pose: [start.x, start.y, start.theta],
        controller_gains: [1.0, 30.0, 2.0],
        error: delaytrack_core::ErrorDefinition::RobotFrame,
        ..Scenario::paper()
    }
}

#[test]
fn the_circles_heading_and_inputs_are_those_of_its_path() {
    // θd, vd, ωd against finite differences of xd, yd (central, 1e-5 s):
    // the identities vd = |ṗ|, θd = atan2(ẏ, ẋ), ωd = θ̇d.
    for c in [
        Circle { center: [0.0, 0.0], radius: 0.5, rate: 0.2, phase: 0.0 },
        Circle { center: [1.0, 2.0], radius: 2.0, rate: -1.3, phase: 2.0 },
    ] {
        let eps = 1e-5;
        for k in 0..2000 {
            let t = k as f64 * 0.0173;
            let (a, p, b) = (c.at(t - eps), c.at(t), c.at(t + eps));
            let (dx, dy) = ((b.x - a.x) / (2.0 * eps), (b.y - a.y) / (2.0 * eps));
            assert!((p.v - dx.hypot(dy)).abs() < 1e-7, "vd at t = {t}");
            assert!((p.theta - dy.atan2(dx)).abs() < 1e-7, "θd at t = {t}");
            let dth = delaytrack_core::model::wrap_angle(b.theta - a.theta) / (2.0 * eps);
            assert!((p.omega - dth).abs() < 1e-7, "ωd at t = {t}");
        }
    }
}

#[test]
fn with_a_measured_start_the_prediction_is_exact_and_the_robot_stays_on_the_circle() {
    // Started on the circle with ŵj(0) = ξr(0), the chain predicts the
    // state h ahead exactly, so the loop is the delay-free one: the robot
    // never leaves the circle by more than the integration error.
    let s = Scenario {
        predictor: delaytrack_core::PredictorSpec { initial: InitialPrediction::Measured, ..circle_scenario().predictor },
        duration: 60.0,
        ..circle_scenario()
    };
    let tr = simulate(&s).unwrap();
    let last = tr.len() - 1;
    let pose = Trajectory::row(&tr.pose, 3, last);
    let reference = Trajectory::row(&tr.reference, 3, last);
    let miss = (pose[0] - reference[0]).hypot(pose[1] - reference[1]);
    assert!(miss < 1e-6, "distance to the reference at 60 s: {miss:e} m");
}

#[test]
fn rk4_keeps_fourth_order_on_the_circle() {
    // Steps of 40, 20 and 10 ms against 0.5 ms, 20 s. (At 5 ms the end-state
    // error, 1.2e-11 m, no longer falls 16×: measured 3.2e-9, 5.5e-11,
    // 1.2e-11 m at 20, 10, 5 ms, a floor the lemniscate reaches lower.)
    let end = |step: f64| {
        let tr = simulate(&Scenario { step, duration: 20.0, ..circle_scenario() }).unwrap();
        Trajectory::row(&tr.pose, 3, tr.len() - 1).to_vec()
    };
    let reference = end(0.04 / 80.0);
    let errors: Vec<f64> = [0.04, 0.04 / 2.0, 0.04 / 4.0]
        .iter()
        .map(|&dt| end(dt).iter().zip(&reference).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max))
        .collect();
    for pair in errors.windows(2) {
        assert!(pair[0] / pair[1] >= 12.0, "halving the step cut the error only {:.2}× ({errors:?})", pair[0] / pair[1]);
    }
}
