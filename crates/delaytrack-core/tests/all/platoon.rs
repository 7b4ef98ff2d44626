//! Platoons (docs/platoon.md): the exact semantics of a follower's reference
//! on the continuous loop, their accuracy, and the refusals.

use delaytrack_core::{Field, Platoon, Table, PAPER_TOML};
use proptest::prelude::*;

/// The paper's file, `duration` s at `step` s, with the follower tables
/// `followers` appended.
fn platoon_text(duration: f64, step: f64, followers: &str) -> String {
    let base =
        PAPER_TOML.replace("duration = 60.0", &format!("duration = {duration:?}")).replace("step = 0.001", &format!("step = {step:?}"));
    format!("{base}\n{followers}")
}

fn platoon(duration: f64, step: f64, followers: &str) -> Platoon {
    Platoon::from_toml(&platoon_text(duration, step, followers)).unwrap()
}

fn refusal(followers: &str) -> (String, String) {
    let e = Platoon::from_toml(&platoon_text(5.0, 0.001, followers)).unwrap_err();
    (e.key, e.problem)
}

/// Every robot's run, every field recorded.
fn run(p: &Platoon) -> Vec<Table> {
    p.simulate(&Field::ALL).unwrap()
}

/// `width` numbers of `field` at row `i`.
fn field(t: &Table, field: Field, i: usize) -> &[f64] {
    let (at, width) = t.columns(field).expect("recorded");
    &t.data[i * t.width + at..i * t.width + at + width]
}

fn pose(t: &Table, i: usize) -> [f64; 3] {
    let r = field(t, Field::Pose, i);
    [r[0], r[1], r[2]]
}

/// The largest distance between the follower's pose at each row and the
/// followed robot's `gap` rows earlier (its initial pose before its start),
/// offset `d` to its left, and their headings' difference.
fn retrace_error(follower: &Table, followed: &Table, gap: usize, d: f64) -> f64 {
    (0..follower.rows())
        .map(|i| {
            let [x, y, th] = pose(followed, i.saturating_sub(gap));
            let [fx, fy, fth] = pose(follower, i);
            let (s, c) = th.sin_cos();
            (fx - (x - d * s)).hypot(fy - (y + d * c)).max((fth - th).abs())
        })
        .fold(0.0, f64::max)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

    /// A follower started on its reference (the followed robot's initial
    /// pose, offset by d: the default) with a measured initial prediction
    /// retraces the followed robot's path, τ later and offset by d, for any
    /// gains and any delay h ≤ τ: its errors stay zero, so its commands are
    /// the followed robot's applied inputs τ − h later. The bound, 1e-9 m
    /// and rad, is the integrator's: both robots are RK4 solutions of one
    /// path at 1 ms (errors O(Δ⁴) ≈ 1e-12 a unit of the path's derivatives).
    #[test]
    fn a_follower_started_on_its_reference_retraces_the_path_exactly(
        delay_steps in 1usize..=60,
        extra_gap_steps in 0usize..=400,
        offset in -0.4f64..0.4,
        k1 in 0.3f64..3.0, k2 in 1.0f64..10.0, k3 in 0.5f64..4.0,
        lambda in 1.0f64..8.0,
    ) {
        let h = delay_steps as f64 * 0.002;
        let tau = h + extra_gap_steps as f64 * 0.001;
        let followers = format!(
            "[[follower]]\nname = \"f1\"\nfollows = \"leader\"\ntime_gap = {tau:?}\noffset = {offset:?}\n\
             delay.input = {h:?}\npredictor.stages = 2\npredictor.gains = [{lambda:?}, {lambda:?}, {lambda:?}]\n\
             predictor.initial = \"measured\"\ncontroller.gains = [{k1:?}, {k2:?}, {k3:?}]\n"
        );
        let p = platoon(12.0, 0.001, &followers);
        let runs = run(&p);
        let gap = (tau / 0.001).round() as usize;
        let err = retrace_error(&runs[1], &runs[0], gap, offset);
        prop_assert!(err < 1e-9, "h = {h}, τ = {tau}, d = {offset}: the follower is {err:e} off the followed path");
        // The leader did move (it is not a trivially resting platoon).
        let travelled = (0..runs[0].rows()).map(|i| pose(&runs[0], i)[0]).fold(f64::INFINITY, f64::min);
        prop_assert!(travelled < 0.5);
    }
}

/// The largest error over every row (every robot's pose and every
/// follower's stages) of a platoon of `followers` whose robots start off
/// their references, at steps `dt` against a run at `fine`, over 2 s.
fn platoon_errors(followers: &str, steps: &[f64], fine: f64) -> Vec<f64> {
    let states = |runs: &[Table], i: usize| -> Vec<f64> {
        let mut v = pose(&runs[0], i).to_vec();
        for follower in &runs[1..] {
            v.extend_from_slice(&pose(follower, i));
            v.extend_from_slice(field(follower, Field::StageStates, i));
        }
        v
    };
    let reference = run(&platoon(2.0, fine, followers));
    steps
        .iter()
        .map(|&dt| {
            let runs = run(&platoon(2.0, dt, followers));
            let stride = (dt / fine).round() as usize;
            (0..runs[0].rows())
                .map(|i| {
                    let (a, b) = (states(&runs, i), states(&reference, i * stride));
                    a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
                })
                .fold(0.0, f64::max)
        })
        .collect()
}

/// The follower of [`rk4_is_fourth_order_on_a_platoon`]: 0.1 m off its
/// reference, with a zero initial prediction, so that its command and its
/// stages jump and kink where the leader's do, τ later, and at its own delays.
const F1: &str = "[[follower]]\nname = \"f1\"\nfollows = \"leader\"\ntime_gap = 0.4\noffset = 0.2\n\
                  delay.input = 0.2\npredictor.stages = 2\nrobot.initial_pose = [0.8, -0.1, 1.4]\n";

/// Halving the step cuts every error at least 12× (16 for fourth order).
fn assert_fourth_order(errors: &[f64]) {
    for pair in errors.windows(2) {
        let ratio = pair[0] / pair[1];
        assert!(ratio >= 12.0, "halving the step cut the error only {ratio:.2}× ({errors:?})");
    }
}

#[test]
fn rk4_is_fourth_order_on_a_platoon() {
    // Over the first 2 s, where the leader's command jumps at t = 0 and its
    // applied input at h = 0.12 s, so the follower's reference jumps at
    // τ + h = 0.52 s and its own command then (and kinks where the leader's
    // does, τ later). Steps of 5, 2.5 and 1.25 ms (every delay and gap is a
    // whole number of them) against 0.15625 ms. An unhandled jump in the
    // reference makes a step first order there (ratios near 2 or 4); an
    // interpolated midpoint across one of its kinks, third order (near 8).
    let errors = platoon_errors(F1, &[0.005, 0.0025, 0.00125], 0.00015625);
    eprintln!("platoon errors over the first 2 s: {errors:?}");
    assert_fourth_order(&errors);
}

/// The `[[follower]]` table of f2, 0.3 s behind f1, its delay 0.1 s, with
/// `extra` keys.
fn follower_of_f1(extra: &str) -> String {
    format!(
        "[[follower]]\nname = \"f2\"\nfollows = \"f1\"\ntime_gap = 0.3\n{extra}\
         delay.input = 0.1\npredictor.stages = 2\nrobot.initial_pose = [0.9, -0.3, 1.3]\n"
    )
}

#[test]
fn rk4_is_fourth_order_down_a_chain_of_followers() {
    // f2 follows f1, which follows the leader: f2's reference kinks where
    // f1's command does, and f1's both where the leader's does and at its
    // own delays, each carried down the chain by the recorded run.
    let errors = platoon_errors(&format!("{F1}{}", follower_of_f1("offset = -0.1\n")), &[0.005, 0.0025, 0.00125], 0.00015625);
    eprintln!("chain errors over the first 2 s: {errors:?}");
    assert_fourth_order(&errors);
}

#[test]
fn rk4_is_fourth_order_behind_a_follower_whose_command_kinks() {
    // f1 without a predictor: its command's first derivative jumps at its
    // delay h = 0.2 s (where its applied input reaches its own start) and
    // its second at 2h, so f2's reference kinks there, τ + h later. A
    // midpoint interpolated across such a kink is off by O(Δ), and the
    // method is then second order about it.
    let f1 = F1.replace("predictor.stages = 2\n", "predictor.kind = \"none\"\npredictor.stages = 1\n");
    let errors = platoon_errors(&format!("{f1}{}", follower_of_f1("")), &[0.005, 0.0025, 0.00125], 0.00015625);
    eprintln!("errors behind a kinking follower over the first 2 s: {errors:?}");
    assert_fourth_order(&errors);
}

#[test]
fn a_follower_of_a_follower_follows_the_chain_and_each_default_is_the_leaders() {
    let followers = "[[follower]]\nname = \"b\"\nfollows = \"a\"\ntime_gap = 1.0\npredictor.initial = \"measured\"\n\
                     [[follower]]\nname = \"a\"\nfollows = \"leader\"\ntime_gap = 1.5\noffset = 0.3\n";
    let p = platoon(10.0, 0.001, followers);
    let robots = p.robots();
    assert_eq!(robots.iter().map(|r| r.name.as_str()).collect::<Vec<_>>(), ["leader", "b", "a"]);
    // b follows a (listed after it); its gap and offset from the leader sum.
    assert_eq!(p.shift_from_leader(1), (2.5, 0.3));
    // Defaults: the leader's delay and stages (n_min for its delay and
    // gains: 2 for 0.12 s at λ = 4, h̄max = 1/(4e) ≈ 0.092 s, where the
    // leader runs 3); the initial pose is its reference at t = 0.
    let a = robots[2].scenario.scenario();
    assert_eq!((a.delay, a.predictor.stages), (0.12, 2));
    let [x, y, th] = a.initial_pose;
    assert!((x - (0.7 - 0.3 * th.sin())).abs() < 1e-12 && (y - (-0.5 + 0.3 * th.cos())).abs() < 1e-12);
    let runs = run(&p);
    assert_eq!(runs.len(), 3);
    // b starts on its reference, its prediction measured, and retraces a's
    // path a second later.
    let err = retrace_error(&runs[1], &runs[2], 1000, 0.0);
    assert!(err < 1e-9, "{err:e}");
}

#[test]
fn a_followers_stage_count_defaults_to_the_least_that_meets_corollary_1() {
    // h = 0.3 s at λ = 4: Corollary 1's h̄max = 1/(4e) ≈ 0.092 s, so n ≥ 4
    // (0.075 s a stage, 75 whole steps).
    let p = platoon(1.0, 0.001, "[[follower]]\nname = \"f\"\nfollows = \"leader\"\ntime_gap = 1.0\ndelay.input = 0.3\n");
    assert_eq!(p.robots()[1].scenario.scenario().predictor.stages, 4);
}

#[test]
fn bad_platoons_are_refused_by_the_key() {
    let link =
        |name: &str, follows: &str, gap: &str| format!("[[follower]]\nname = \"{name}\"\nfollows = \"{follows}\"\ntime_gap = {gap}\n");
    let cases = [
        (link("a", "b", "1.0") + &link("b", "a", "1.0"), "follower[1].follows", "cycle"),
        (link("a", "a", "1.0"), "follower[1].follows", "follows itself"),
        (link("a", "ghost", "1.0"), "follower[1].follows", "no robot"),
        (link("a", "leader", "1.0") + &link("a", "leader", "1.0"), "follower[2].name", "names two robots"),
        (link("leader", "leader", "1.0"), "follower[1].name", "names two robots"),
        (link("a", "leader", "0.1"), "follower[1].time_gap", "shorter than"),
        (link("a", "leader", "-1.0"), "follower[1].time_gap", ">= 0"),
        (link("a", "leader", "nan"), "follower[1].time_gap", "finite"),
        (link("a", "leader", "inf"), "follower[1].time_gap", "finite"),
        (link("a", "leader", "1.0005"), "follower[1].time_gap", "whole number of steps"),
        (link("a", "leader", "1.0") + "offset = inf\n", "follower[1].offset", "finite"),
        (link("a", "leader", "1.0") + "delay.input = -1.0\n", "follower[1].delay.input", ""),
        (link("a", "leader", "1.0") + "simulation.duration = 3.0\n", "follower[1].simulation", "the platoon's"),
        (link("a", "leader", "1.0") + "reference.kind = \"circle\"\n", "follower[1].reference", "the platoon's"),
        (link("a", "leader", "1.0") + "speed = 3\n", "follower[1].speed", "unknown key"),
        ("[[follower]]\nfollows = \"leader\"\ntime_gap = 1.0\n".to_string(), "follower[1].name", "missing"),
    ];
    for (text, key, problem) in cases {
        let (k, p) = refusal(&text);
        assert_eq!(k, key, "{text}: {p}");
        assert!(p.contains(problem), "{text}: {k}: {p}");
    }
}

#[test]
fn a_platoon_of_64_robots_runs_and_one_of_257_is_refused() {
    let mut followers = String::new();
    for i in 1..64 {
        let prev = if i == 1 { "leader".to_string() } else { format!("r{}", i - 1) };
        followers += &format!("[[follower]]\nname = \"r{i}\"\nfollows = \"{prev}\"\ntime_gap = 0.5\n");
    }
    let runs = run(&platoon(1.0, 0.01, &followers));
    assert_eq!(runs.len(), 64);
    let mut many = String::new();
    for i in 1..=256 {
        many += &format!("[[follower]]\nname = \"r{i}\"\nfollows = \"leader\"\ntime_gap = 0.5\n");
    }
    let e = Platoon::from_toml(&platoon_text(1.0, 0.01, &many)).unwrap_err();
    assert_eq!(e.key, "follower");
    assert!(e.problem.contains("256"), "{}", e.problem);
}

#[test]
fn an_offset_past_the_paths_radius_of_curvature_is_a_warning_naming_when() {
    // The paper's lemniscate turns both ways, its tightest radius of
    // curvature 0.133 m (by sampling its jet over a lap, 10⁵ points): an
    // offset of 0.6 m folds the parallel path in the turns to its side,
    // 0.05 m nowhere.
    let p = platoon(60.0, 0.01, "[[follower]]\nname = \"wide\"\nfollows = \"leader\"\ntime_gap = 1.0\noffset = 0.6\n");
    let w = p.warnings();
    assert_eq!(w.len(), 1, "{w:?}");
    assert!(w[0].contains("\"wide\"") && w[0].contains("folds back") && w[0].contains("t = "), "{}", w[0]);
    let q = platoon(60.0, 0.01, "[[follower]]\nname = \"near\"\nfollows = \"leader\"\ntime_gap = 1.0\noffset = 0.05\n");
    assert!(q.warnings().is_empty(), "{:?}", q.warnings());
}

#[test]
fn the_summary_is_its_definitions_on_the_recorded_rows() {
    let followers = "[[follower]]\nname = \"f\"\nfollows = \"leader\"\ntime_gap = 2.0\noffset = 0.1\ndelay.input = 0.2\n";
    let p = platoon(8.0, 0.002, followers);
    let runs = run(&p);
    let sums = p.summarize(3.0).unwrap();
    let err = |t: &Table, i: usize| {
        let (a, b) = (field(t, Field::Pose, i), field(t, Field::Reference, i));
        (a[0] - b[0]).hypot(a[1] - b[1])
    };
    let rows = runs[0].rows();
    // The last 3 s: rows 2500..=4000 at 2 ms (1,501 rows).
    let tail: Vec<f64> = (rows - 1501..rows).map(|i| err(&runs[1], i)).collect();
    let rms = (tail.iter().map(|e| e * e).sum::<f64>() / tail.len() as f64).sqrt();
    assert!((sums[1].rms_error - rms).abs() <= 1e-15 * rms.max(1.0));
    let norm = |t: &Table| ((0..rows).map(|i| err(t, i).powi(2)).sum::<f64>() * 0.002).sqrt();
    assert!((sums[1].string_ratio - norm(&runs[1]) / norm(&runs[0])).abs() < 1e-12);
    // Spacing from t = 2 s (row 1000) on.
    let spacing = (1000..rows)
        .map(|i| {
            let (a, b) = (pose(&runs[1], i), pose(&runs[0], i));
            (a[0] - b[0]).hypot(a[1] - b[1])
        })
        .fold(f64::INFINITY, f64::min);
    assert_eq!(sums[1].min_spacing, spacing);
    assert!(sums[0].min_spacing.is_nan() && sums[0].string_ratio.is_nan());
    // Run side by side on rayon: the same numbers.
    let many = delaytrack_core::platoon::summarize_platoons(&[p.clone(), p], 3.0);
    // (NaN of the leader's spacing and ratio compared by their text.)
    assert_eq!(format!("{:?}", many[1].as_ref().unwrap()), format!("{sums:?}"));
}

#[test]
fn the_portable_integrator_retraces_the_path_exactly_too() {
    // A two-wheeled plant (`plant.drive = "differential"`, no wheel limit)
    // is the unicycle, run on the portable integrator (the SIMD lanes take
    // only the kinematic unicycle): the same property, the same bound.
    let text = platoon_text(8.0, 0.001, "").replace("[simulation]", "[plant]\ndrive = \"differential\"\n\n[simulation]")
        + "[[follower]]\nname = \"f\"\nfollows = \"leader\"\ntime_gap = 1.5\noffset = -0.2\ndelay.input = 0.3\n\
           predictor.stages = 3\npredictor.initial = \"measured\"\n";
    let p = Platoon::from_toml(&text).unwrap();
    let runs = run(&p);
    let err = retrace_error(&runs[1], &runs[0], 1500, -0.2);
    assert!(err < 1e-9, "{err:e}");
}
