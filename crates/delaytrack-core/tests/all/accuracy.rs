//! Accuracy of the closed-loop integrator and of the chain, on the paper's
//! scenario (docs/numerics.md, "Accuracy").

use delaytrack_core::{simulate, InitialPrediction, Scenario, Trajectory};

fn paper_with_step(step: f64) -> Scenario {
    Scenario { step, ..Scenario::paper() }
}

/// The end state: world pose and every stage state.
fn end_state(tr: &Trajectory) -> Vec<f64> {
    let i = tr.len() - 1;
    let w = 3 * tr.stages;
    let mut v = Trajectory::row(&tr.pose, 3, i).to_vec();
    v.extend_from_slice(Trajectory::row(&tr.stage_states, w, i));
    v
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

#[test]
fn rk4_is_fourth_order_on_the_paper_scenario() {
    // h̄ = 0.04 s: steps of 20, 10 and 5 ms all divide it; the reference run
    // at 0.5 ms is 10× finer than the finest. (At 1 ms the end-state error is
    // already ~1e-14, at the rounding floor, so coarser steps show the order.)
    let reference = end_state(&simulate(&paper_with_step(0.04 / 80.0)).unwrap());
    let errors: Vec<f64> = [0.04 / 2.0, 0.04 / 4.0, 0.04 / 8.0]
        .iter()
        .map(|&dt| max_diff(&end_state(&simulate(&paper_with_step(dt)).unwrap()), &reference))
        .collect();
    eprintln!("end-state errors: {errors:?}");
    for pair in errors.windows(2) {
        let ratio = pair[0] / pair[1];
        assert!(ratio >= 12.0, "halving the step cut the error only {ratio:.2}× ({errors:?})");
    }
}

/// The largest error over every row of the plant and the stages on the
/// first second of `scenario` (to the next whole h̄, h̄ = h/n), at steps of
/// h̄/8, h̄/16, h̄/32, against a run at h̄/640.
fn transient_errors(scenario: &Scenario) -> Vec<f64> {
    let hbar = scenario.delay / scenario.predictor.stages as f64;
    let duration = (1.0 / hbar - 1e-9).ceil() * hbar;
    let run = |step: f64| simulate(&Scenario { step, duration, ..scenario.clone() }).unwrap();
    let fine_step = hbar / 640.0;
    let fine = run(fine_step);
    let n = fine.stages;
    let states = |tr: &Trajectory, i: usize| -> Vec<f64> {
        let mut v = Trajectory::row(&tr.body, 3, i).to_vec();
        v.extend_from_slice(Trajectory::row(&tr.stage_states, 3 * n, i));
        v
    };
    [hbar / 8.0, hbar / 16.0, hbar / 32.0]
        .iter()
        .map(|&dt| {
            let tr = run(dt);
            let stride = (dt / fine_step).round() as usize;
            (0..tr.len()).map(|i| max_diff(&states(&tr, i), &states(&fine, i * stride))).fold(0.0, f64::max)
        })
        .collect()
}

#[test]
fn rk4_is_fourth_order_over_the_transient() {
    // The first second or so, where the delayed inputs jump (t = 0, h̄, 2h̄, h)
    // and the derivatives of the stages and of the command kink: the
    // midpoint command's cubic (`sim::mid_command`) must not span a kink of
    // the command's second derivative (at h̄, and at h for n = 1), or the
    // method drops to third order there. The end state alone would not show
    // an error made here (the loop damps it by 60 s). The paper's case, one
    // and two stages, and three stages with a longer delay. Measured: 14.0,
    // 15.0 (paper); 14.9, 15.4 (n = 1, which gave 7.7, 8.0 while the cubic
    // spanned the kinks); 14.8, 15.4 (n = 2); 13.6, 14.9 (n = 3, h = 0.48);
    // 15.4–15.7 at the next halving.
    let mut cases = vec![Scenario::paper()];
    for (stages, delay) in [(1, 0.12), (2, 0.12), (3, 0.48)] {
        let mut s = Scenario::paper();
        s.predictor.stages = stages;
        s.predictor.gains = vec![[4.0; 3]; stages];
        s.delay = delay;
        cases.push(s);
    }
    for s in &cases {
        let errors = transient_errors(s);
        eprintln!("n = {}, h = {}: largest errors over the first second: {errors:?}", s.predictor.stages, s.delay);
        for pair in errors.windows(2) {
            let ratio = pair[0] / pair[1];
            assert!(
                ratio >= 12.0,
                "n = {}, h = {}: halving the step cut the error only {ratio:.2}× ({errors:?})",
                s.predictor.stages,
                s.delay
            );
        }
    }
}

/// Steps per h̄ of a run of the paper scenario with step `dt`.
fn steps_per_stage(s: &Scenario) -> usize {
    (s.delay / s.predictor.stages as f64 / s.step).round() as usize
}

/// Prediction errors (13) w̃j(t_i) = ξr(t_i + j h̄) − ŵj(t_i), for every row
/// where t_i + j h̄ is still inside the run: `out[j-1][i]` is a triple.
fn prediction_errors(tr: &Trajectory, m: usize) -> Vec<Vec<[f64; 3]>> {
    let n = tr.stages;
    (1..=n)
        .map(|j| {
            (0..tr.len() - j * m)
                .map(|i| {
                    let xi = Trajectory::row(&tr.body, 3, i + j * m);
                    let w = &Trajectory::row(&tr.stage_states, 3 * n, i)[3 * (j - 1)..3 * j];
                    [xi[0] - w[0], xi[1] - w[1], xi[2] - w[2]]
                })
                .collect()
        })
        .collect()
}

/// Injection errors (11)–(12) e_wj(t_i) on the same rows.
fn injection_errors(tr: &Trajectory, m: usize) -> Vec<Vec<[f64; 3]>> {
    let n = tr.stages;
    let w = |i: usize, j: usize| -> [f64; 3] {
        let r = &Trajectory::row(&tr.stage_states, 3 * n, i)[3 * (j - 1)..3 * j];
        [r[0], r[1], r[2]]
    };
    (1..=n)
        .map(|j| {
            (0..tr.len() - m)
                .map(|i| {
                    let ahead = if j == 1 {
                        let b = Trajectory::row(&tr.body, 3, i + m);
                        [b[0], b[1], b[2]]
                    } else {
                        w(i + m, j - 1)
                    };
                    let now = w(i, j);
                    [ahead[0] - now[0], ahead[1] - now[1], ahead[2] - now[2]]
                })
                .collect()
        })
        .collect()
}

#[test]
fn lemma1_identity_holds_along_a_run() {
    // (15): w̃j(t) = Σ_{k≤j} e_wk(t + (j−k) h̄).
    let s = Scenario::paper();
    let m = steps_per_stage(&s);
    let tr = simulate(&s).unwrap();
    let pe = prediction_errors(&tr, m);
    let ie = injection_errors(&tr, m);
    let n = tr.stages;
    let mut worst: f64 = 0.0;
    for j in 1..=n {
        for i in 0..tr.len() - n * m {
            for c in 0..3 {
                let sum: f64 = (1..=j).map(|k| ie[k - 1][i + (j - k) * m][c]).sum();
                worst = worst.max((pe[j - 1][i][c] - sum).abs());
            }
        }
    }
    // The error sizes are O(1) early on, so 1e-9 is far above rounding yet
    // far below any bookkeeping mistake (an off-by-one-step index is ~1e-3).
    assert!(worst < 1e-9, "Lemma 1 violated by {worst}");
    // And the identity is not vacuous: the errors themselves are large early.
    assert!(pe[n - 1][0].iter().any(|e| e.abs() > 0.1));
}

#[test]
fn measured_initial_prediction_is_exact_from_the_start() {
    // At rest before t = 0 the robot does not move until t = h, so
    // ŵj(0) = ξr(0) = ξr(j h̄) and the exact model keeps ŵn(t) = ξr(t + h).
    let mut s = Scenario::paper();
    s.predictor.initial = InitialPrediction::Measured;
    let m = steps_per_stage(&s);
    let tr = simulate(&s).unwrap();
    let pe = prediction_errors(&tr, m);
    let worst = pe.iter().flatten().flatten().fold(0.0f64, |a, e| a.max(e.abs()));
    assert!(worst < 1e-9, "prediction error {worst}");
    // The robot did move (the test would be empty otherwise).
    let last = Trajectory::row(&tr.pose, 3, tr.len() - 1);
    assert!((last[0] - 0.7).abs() + (last[1] + 0.5).abs() > 0.1);
}

#[test]
fn zero_initial_prediction_converges_and_the_robot_tracks() {
    let s = Scenario::paper();
    let m = steps_per_stage(&s);
    let tr = simulate(&s).unwrap();
    let pe = prediction_errors(&tr, m);
    let after = (10.0 / s.step).round() as usize;
    for (j, errs) in pe.iter().enumerate() {
        let worst = errs[after..].iter().flatten().fold(0.0f64, |a, e| a.max(e.abs()));
        assert!(worst < 1e-9, "stage {} prediction error after 10 s: {worst}", j + 1);
        // Not trivially zero: the chain starts wrong.
        assert!(errs[0].iter().any(|e| e.abs() > 0.1));
    }
    let i = tr.len() - 1;
    let (p, r) = (Trajectory::row(&tr.pose, 3, i), Trajectory::row(&tr.reference, 3, i));
    let dist = ((p[0] - r[0]).powi(2) + (p[1] - r[1]).powi(2)).sqrt();
    eprintln!("position error at 60 s: {dist:e} m");
    assert!(dist < 5e-3, "position error at 60 s: {dist} m");
}
