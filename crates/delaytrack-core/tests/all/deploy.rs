//! The discrete tracker in the sampled-data loop: convergence to the
//! continuous loop as Ts → 0, the realistic plant, noise, jitter.

use delaytrack_core::scenario::{DeploySpec, SimulationMode, Timestamps};
use delaytrack_core::{simulate, PlantSpec, Scenario, Trajectory};

fn sampled(ts: f64, duration: f64) -> Scenario {
    let mut s = Scenario::paper();
    s.duration = duration;
    s.deploy = DeploySpec { mode: SimulationMode::Sampled, control_period: Some(ts), ..DeploySpec::default() };
    s
}

/// max over common times of the world-position distance between two runs.
fn distance(a: &Trajectory, b: &Trajectory) -> f64 {
    let mut worst: f64 = 0.0;
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        let (ta, tb) = (a.t[i], b.t[j]);
        if (ta - tb).abs() < 1e-9 {
            let d = (a.pose[3 * i] - b.pose[3 * j]).hypot(a.pose[3 * i + 1] - b.pose[3 * j + 1]);
            worst = worst.max(d);
            i += 1;
            j += 1;
        } else if ta < tb {
            i += 1;
        } else {
            j += 1;
        }
    }
    worst
}

#[test]
fn sampled_loop_converges_to_the_continuous_one_at_first_order() {
    let mut cont = Scenario::paper();
    cont.duration = 20.0;
    let c = simulate(&cont).unwrap();
    let errs: Vec<f64> = [0.04, 0.02, 0.01, 0.005].iter().map(|&ts| distance(&simulate(&sampled(ts, 20.0)).unwrap(), &c)).collect();
    let ratios: Vec<f64> = errs.windows(2).map(|w| w[0] / w[1]).collect();
    eprintln!("errors {errs:?} ratios {ratios:?}");
    // First order: halving Ts halves the distance (ratios measured 1.9-2.0).
    for r in &ratios {
        assert!((1.8..2.2).contains(r), "{ratios:?}");
    }
    assert!(errs[3] < 5e-3, "{errs:?}");
}

#[test]
fn seeded_noisy_run_is_reproducible_bit_for_bit() {
    let mut s = sampled(0.01, 10.0);
    s.noise = Some(delaytrack_core::scenario::NoiseSpec { position: 1e-3, heading: 5e-3, seed: 4 });
    s.deploy.drop_rate = 0.1;
    s.deploy.drop_seed = 3;
    s.deploy.jitter = 0.02;
    s.deploy.jitter_seed = 9;
    let (a, b) = (simulate(&s).unwrap(), simulate(&s).unwrap());
    assert_eq!(a, b);
    s.noise.as_mut().unwrap().seed = 5;
    assert_ne!(simulate(&s).unwrap().pose, a.pose);
}

#[test]
fn robot_limits_and_truncation_are_what_the_plant_applies() {
    let mut s = sampled(0.01, 10.0);
    s.deploy.plant =
        PlantSpec { command_resolution: Some(0.01), max_linear_speed: Some(0.26), max_angular_speed: Some(1.82), ..PlantSpec::default() };
    let r = simulate(&s).unwrap();
    // The robot's θ over a tick h after a command moves by exactly the
    // received ω·Ts, with received = clamp(trunc(100 u)/100).
    let h = 12;
    let mut saturated = 0;
    for k in 0..r.len() - h - 1 {
        let (v, w) = (r.command[2 * k], r.command[2 * k + 1]);
        let want = s.deploy.plant.received([v, w]);
        assert_eq!(want[1], (((w * 100.0) as i32) as f64 / 100.0).clamp(-1.82, 1.82));
        let dtheta = r.pose[3 * (k + h + 1) + 2] - r.pose[3 * (k + h) + 2];
        assert!((dtheta - want[1] * 0.01).abs() < 1e-12, "tick {k}");
        saturated += (w.abs() > 1.82) as usize;
    }
    assert!(saturated > 0, "the transient should reach the limit");
}

/// Tail RMS of the position error, m.
fn tail_rms(r: &Trajectory, from: f64) -> f64 {
    let mut sum = 0.0;
    let mut n = 0;
    for i in 0..r.len() {
        if r.t[i] >= from {
            let (x, y) = (r.pose[3 * i], r.pose[3 * i + 1]);
            let (xd, yd) = (r.reference[3 * i], r.reference[3 * i + 1]);
            sum += (x - xd).powi(2) + (y - yd).powi(2);
            n += 1;
        }
    }
    (sum / n as f64).sqrt()
}

#[test]
fn jitter_within_the_margin_converges_to_a_pinned_bound() {
    // J = 30 ms on the measurement path with h = 0.12 s, n = 3: the plain
    // chain sees h(t) ∈ [0.12, 0.16] s; the fixed-age chain sees 0.15 s
    // constant (h̄ = 0.05 s < h̄max = 0.092 s for λ = 4). Measured tail RMS
    // (40-60 s): 7.18 mm plain, 6.12 mm fixed-age; pinned 25 % above.
    for (mode, bound) in [(Timestamps::Latest, 0.009), (Timestamps::FixedAge, 0.0075)] {
        let mut s = sampled(0.01, 60.0);
        s.deploy.jitter = 0.03;
        s.deploy.jitter_seed = 1;
        s.deploy.timestamps = mode;
        let r = simulate(&s).unwrap();
        let rms = tail_rms(&r, 40.0);
        eprintln!("{mode:?}: tail RMS {rms}");
        assert!(rms < bound, "{mode:?}: {rms}");
    }
}

#[test]
fn a_truncating_robot_is_predicted_exactly_when_the_tracker_knows_its_grid() {
    // The Waffle Pi reads int32(100 u)/100. The tracker (told the grid by
    // plant.command_resolution) sends each command nudged onto the nearest
    // grid value and feeds its chain that value, which is what the wheels
    // get: the chain's model is exact again, so after its transient the
    // prediction ŵn(t_k) equals the state reached h later to rounding.
    let mut s = sampled(0.01, 60.0);
    s.deploy.plant = PlantSpec { command_resolution: Some(0.01), ..PlantSpec::default() };
    let r = simulate(&s).unwrap();
    // With a firmware clamp too, tight enough (0.2 m/s, 0.4 rad/s) that the
    // lemniscate's own turns saturate, which the tracker feeds back as well:
    // started from the measured pose, the prediction is exact from the first
    // tick on, saturated ticks included.
    let mut clamped = s.clone();
    clamped.deploy.plant = PlantSpec { max_linear_speed: Some(0.2), max_angular_speed: Some(0.4), ..s.deploy.plant };
    clamped.predictor.initial = delaytrack_core::InitialPrediction::Measured;
    let rc = simulate(&clamped).unwrap();
    assert!(rc.command.chunks(2).filter(|c| c[1].abs() > 0.4).count() > 100, "the limit should be reached");
    let h = 12;
    let mut worst_clamped: f64 = 0.0;
    for k in 0..(rc.len() - h) {
        let (p, b) = (&rc.prediction[3 * k..3 * k + 3], &rc.body[3 * (k + h)..3 * (k + h) + 3]);
        worst_clamped = p.iter().zip(b).fold(worst_clamped, |m, (p, b)| m.max((p - b).abs()));
    }
    assert!(worst_clamped < 1e-9, "{worst_clamped:e}");
    let mut worst: f64 = 0.0;
    for k in (r.len() - 1000)..(r.len() - h) {
        let p = &r.prediction[3 * k..3 * k + 3];
        let b = &r.body[3 * (k + h)..3 * (k + h) + 3];
        worst = p.iter().zip(b).fold(worst, |m, (p, b)| m.max((p - b).abs()));
    }
    let rms = tail_rms(&r, 50.0);
    eprintln!("prediction error over the last 10 s: {worst:e}; tail RMS position error: {rms:e} m");
    assert!(worst < 1e-9, "{worst:e}");
    // Every command sent reads back as a grid value (the nudge is kept
    // below a millionth of a step).
    for c in &r.command {
        let k = (c * 100.0).trunc();
        assert!(*c == 0.0 || (c * 100.0 - k).abs() < 2e-6 && (c * 100.0 - k).abs() > 0.0, "{c}");
    }
}
