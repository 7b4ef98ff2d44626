//! The baseline predictors, noise and delay mismatch on the paper's scenario
//! (docs/paper.md).

use delaytrack_core::scenario::NoiseSpec;
use delaytrack_core::{simulate, InitialPrediction, PredictorKind, Scenario, Trajectory};

fn with_kind(kind: PredictorKind) -> Scenario {
    let mut s = Scenario::paper();
    s.predictor.kind = kind;
    s.predictor.stages = 1;
    s
}

/// max over rows of |prediction(t) − ξr(t + k steps)|, on rows from `from`.
fn prediction_error(tr: &Trajectory, k: usize, from: usize) -> f64 {
    (from..tr.len() - k)
        .map(|i| {
            let p = Trajectory::row(&tr.prediction, 3, i);
            let b = Trajectory::row(&tr.body, 3, i + k);
            (0..3).map(|c| (p[c] - b[c]).abs()).fold(0.0, f64::max)
        })
        .fold(0.0, f64::max)
}

fn final_position_error(tr: &Trajectory) -> f64 {
    let i = tr.len() - 1;
    let (p, r) = (Trajectory::row(&tr.pose, 3, i), Trajectory::row(&tr.reference, 3, i));
    ((p[0] - r[0]).powi(2) + (p[1] - r[1]).powi(2)).sqrt()
}

#[test]
fn open_loop_prediction_is_exact_with_an_exact_model() {
    // X̂(t + h) = X(t) ∘ D(t) with D integrated to fourth order: the
    // prediction equals the state h later from t = 0 on.
    let s = with_kind(PredictorKind::OpenLoop);
    let tr = simulate(&s).unwrap();
    let err = prediction_error(&tr, 120, 0);
    assert!(err < 1e-9, "open-loop prediction error {err}");
    assert!(final_position_error(&tr) < 5e-3);
}

#[test]
fn alvarez_aguirre_converges_with_admissible_gains() {
    // k = 3 < 1/(e h) = 3.07 (the single-stage Corollary 1 bound).
    let mut s = with_kind(PredictorKind::AlvarezAguirre);
    s.predictor.gains = vec![[3.0; 3]];
    s.predictor.initial = InitialPrediction::Zero;
    let tr = simulate(&s).unwrap();
    let late = prediction_error(&tr, 120, 20_000);
    assert!(late < 1e-6, "prediction error after 20 s: {late}");
    assert!(prediction_error(&tr, 120, 0) > 0.1, "it starts wrong");
    assert!(final_position_error(&tr) < 5e-3);
}

#[test]
fn no_predictor_lags_behind_the_delay() {
    let tr = simulate(&with_kind(PredictorKind::None)).unwrap();
    // Acting on the measured state, the "prediction" is the present.
    assert!(prediction_error(&tr, 0, 0) == 0.0);
    assert!(prediction_error(&tr, 120, 20_000) > 1e-3);
}

#[test]
fn a_seeded_noisy_run_is_reproducible_bit_for_bit() {
    let mut s = Scenario::paper();
    s.duration = 10.0;
    s.noise = Some(NoiseSpec { position: 1e-3, heading: 5e-3, seed: 1 });
    let (a, b) = (simulate(&s).unwrap(), simulate(&s).unwrap());
    assert_eq!(a, b);
    s.noise = Some(NoiseSpec { position: 1e-3, heading: 5e-3, seed: 2 });
    let c = simulate(&s).unwrap();
    assert_ne!(a.pose, c.pose);
    // Noise enters through the measurement only: the exact run differs by
    // about σ, not by orders of magnitude.
    s.noise = None;
    let exact = simulate(&s).unwrap();
    let i = a.len() - 1;
    let d = (Trajectory::row(&a.pose, 3, i)[0] - Trajectory::row(&exact.pose, 3, i)[0]).abs();
    assert!(d > 1e-6 && d < 0.05, "{d}");
}

#[test]
fn delay_mismatch_and_delay_free_plant() {
    let mut s = Scenario::paper();
    s.actual_delay = Some(0.132);
    let (grid, _) = s.validate().unwrap();
    assert_eq!((grid.delay_steps, grid.horizon_steps), (132, 120));
    let mismatched = simulate(&s).unwrap();
    assert!(final_position_error(&mismatched) < 0.05);
    // The chain now predicts 120 steps ahead of a plant 132 steps late.
    assert!(prediction_error(&mismatched, 132, 30_000) > 1e-4);

    s.actual_delay = Some(0.0);
    assert_eq!(s.validate().unwrap().0.delay_steps, 0);
    s.predictor.kind = PredictorKind::None;
    s.delay = 0.001; // the design delay is irrelevant to "none" but must be > 0
    let free = simulate(&s).unwrap();
    assert!(final_position_error(&free) < 5e-3);

    s.actual_delay = Some(0.0005);
    assert_eq!(s.validate().unwrap_err().key, "delay.actual");
    s.actual_delay = Some(-1.0);
    assert_eq!(s.validate().unwrap_err().key, "delay.actual");
}
