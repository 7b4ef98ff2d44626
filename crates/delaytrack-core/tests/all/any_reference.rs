//! The references beyond the paper's lemniscate (docs/scenario.md,
//! `reference.kind`): `waypoints`, `file` and `samples`. The flatness
//! identities (35) against finite differences of the position, the limits a
//! waypoints path keeps, a sampled circle against the circle itself, RK4's
//! order, and the refusals.

use std::sync::Arc;

use delaytrack_core::reference::{Samples, WaypointOptions, Waypoints};
use delaytrack_core::{simulate, Circle, Reference, ReferenceSpec, Scenario, Trajectory, ValidScenario, Value};

/// The Waffle Pi's limits (m/s, rad/s).
const WAFFLE: (f64, f64) = (0.26, 1.82);

fn course(closed: bool) -> Waypoints {
    // A rounded square of 2 m with a cut corner, and a spur.
    let points = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.2], [2.0, 1.0], [1.8, 2.0], [1.0, 2.1], [0.0, 2.0], [-0.2, 1.0]];
    let options = WaypointOptions { speed: 0.2, accel: 0.5, closed, start: 0.5, max_linear_speed: WAFFLE.0, max_angular_speed: WAFFLE.1 };
    Waypoints::new(&points, options).unwrap()
}

fn circle_samples(circle: &Circle, step: f64, until: f64) -> Samples {
    let n = (until / step).round() as usize + 1;
    let t: Vec<f64> = (0..n).map(|k| k as f64 * step).collect();
    let (x, y): (Vec<f64>, Vec<f64>) = t.iter().map(|&t| (circle.at(t).x, circle.at(t).y)).unzip();
    Samples::new("reference.t", &t, &x, &y).unwrap()
}

/// θd, vd and ωd of `r` at `t` against finite differences of its
/// position: central 5-point stencils, 1 ms apart (rounding ~ 64 ε |x|/12e²
/// ≈ 2e-9 m/s² in the second derivative; the stencils are exact for the
/// quintic pieces in cruise).
fn flatness_misfit(r: &dyn Reference, t: f64) -> [f64; 3] {
    let e = 1e-3;
    let p: Vec<[f64; 2]> = [-2.0, -1.0, 0.0, 1.0, 2.0].iter().map(|k| r.at(t + k * e)).map(|q| [q.x, q.y]).collect();
    let d1 = |a: usize| (p[0][a] - 8.0 * p[1][a] + 8.0 * p[3][a] - p[4][a]) / (12.0 * e);
    let d2 = |a: usize| (-p[0][a] + 16.0 * p[1][a] - 30.0 * p[2][a] + 16.0 * p[3][a] - p[4][a]) / (12.0 * e * e);
    let (dx, dy, ddx, ddy) = (d1(0), d1(1), d2(0), d2(1));
    let q = r.at(t);
    let v = dx.hypot(dy);
    let theta = delaytrack_core::model::wrap_angle(q.theta - dy.atan2(dx)).abs();
    let omega = (q.omega - (dx * ddy - dy * ddx) / (v * v)).abs();
    [(q.v - v).abs(), theta, omega]
}

#[test]
fn every_kind_meets_the_flatness_identities() {
    let circle = Circle { center: [0.3, -0.2], radius: 0.8, rate: 0.25, phase: 1.0 };
    let sampled = circle_samples(&circle, 0.01, 40.0);
    let open = course(false);
    let closed = course(true);
    let end = open.end().unwrap();
    let cases: [(&str, &dyn Reference, f64, f64); 3] = [
        ("open waypoints", &open, 0.5, end),
        ("closed waypoints", &closed, 0.5, 0.5 + 2.0 * closed.lap().unwrap()),
        ("samples", &sampled, 0.0, 40.0),
    ];
    for (name, r, from, to) in cases {
        let n = 4000;
        let mut worst = [0.0f64; 3];
        for k in 0..=n {
            let t = from + (to - from) * k as f64 / n as f64;
            // Away from rest (within 0.2 s of it vd is small, and ωd from
            // differences divides by it); rest is checked below.
            if r.at(t).v < 0.02 || t - from < 1e-3 || to - t < 1e-3 {
                continue;
            }
            let m = flatness_misfit(r, t);
            for i in 0..3 {
                worst[i] = worst[i].max(m[i]);
            }
        }
        assert!(worst.iter().all(|&w| w < 1e-7), "{name}: vd, θd, ωd off by {worst:?}");
    }
}

#[test]
fn at_rest_the_heading_is_the_paths_tangent_and_nothing_divides_by_zero() {
    let w = course(false);
    let end = w.end().unwrap();
    for (t, toward) in [(0.0, 1e-2), (0.5, 0.5 + 0.3), (end, end - 0.3), (end + 5.0, end - 0.3)] {
        let p = w.at(t);
        // (At the end as summed in floating point the smooth step is 1e-43 from 0.)
        assert!(p.v < 1e-12 && p.omega.abs() < 1e-12, "at rest at t = {t}: {} {}", p.v, p.omega);
        assert!(p.theta.is_finite() && p.body_x.is_finite());
        // The heading is the direction of travel just after the start and
        // just before the end.
        let q = w.at(toward);
        let (dx, dy) = if toward > t { (q.x - p.x, q.y - p.y) } else { (p.x - q.x, p.y - q.y) };
        if dx.hypot(dy) > 0.0 {
            let off = delaytrack_core::model::wrap_angle(p.theta - dy.atan2(dx)).abs();
            assert!(off < 0.02, "θd at rest at t = {t} is {off} rad off the direction of travel");
        }
    }
    // Just after the start: vd grows from 0, ωd stays finite and small.
    for k in 1..100 {
        let p = w.at(0.5 + k as f64 * 1e-4);
        assert!(p.v > 0.0 && p.omega.is_finite() && p.omega.abs() < 1.0);
    }
}

#[test]
fn waypoints_pass_every_point_and_keep_the_limits() {
    for closed in [false, true] {
        let w = course(closed);
        let points = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.2], [2.0, 1.0], [1.8, 2.0], [1.0, 2.1], [0.0, 2.0], [-0.2, 1.0]];
        let span = if closed { 0.5 + w.ramp() + w.lap().unwrap() } else { w.end().unwrap() };
        let dt = 1e-3;
        let steps = (span / dt) as usize;
        let mut block = vec![Default::default(); steps + 1];
        w.sample(0.0, dt, &mut block);
        for p in &points {
            let near = block.iter().map(|r| (r.x - p[0]).hypot(r.y - p[1])).fold(f64::INFINITY, f64::min);
            assert!(near < 1e-3, "closed = {closed}: the reference passes {near} m from {p:?}");
        }
        let (vmax, wmax) = block.iter().fold((0.0f64, 0.0f64), |(v, o), r| (v.max(r.v), o.max(r.omega.abs())));
        assert!(vmax <= 0.2 && wmax <= WAFFLE.1, "closed = {closed}: peak vd {vmax}, |ωd| {wmax}");
        assert!(vmax > 0.1, "closed = {closed}: it should cruise near its speed, peak {vmax}");
        // |acceleration| ≤ accel, from second differences of the position.
        let amax = block
            .windows(3)
            .map(|r| ((r[0].x - 2.0 * r[1].x + r[2].x) / (dt * dt)).hypot((r[0].y - 2.0 * r[1].y + r[2].y) / (dt * dt)))
            .fold(0.0f64, f64::max);
        assert!(amax <= 0.5 * 1.001, "closed = {closed}: peak acceleration {amax} m/s²");
        // ωd continuous: its largest change from step to step shrinks with the step.
        let jump = |dt: f64| {
            let mut b = vec![Default::default(); (span / dt) as usize];
            w.sample(0.0, dt, &mut b);
            b.windows(2).map(|r: &[delaytrack_core::RefPoint]| (r[1].omega - r[0].omega).abs()).fold(0.0f64, f64::max)
        };
        let (coarse, fine) = (jump(1e-2), jump(1e-3));
        assert!(fine < 0.2 * coarse, "closed = {closed}: largest ωd step {coarse} at 10 ms, {fine} at 1 ms");
    }
}

#[test]
fn a_sampled_circle_is_the_circle() {
    let circle = Circle { center: [0.2, -0.1], radius: 0.5, rate: 0.2, phase: 0.3 };
    let samples = circle_samples(&circle, 0.01, 62.0);
    let mut worst = 0.0f64;
    for k in 0..=60_000 {
        let t = k as f64 * 1e-3;
        let (a, b) = (samples.at(t), circle.at(t));
        let th = delaytrack_core::model::wrap_angle(a.theta - b.theta);
        worst = [a.x - b.x, a.y - b.y, th, a.v - b.v, a.omega - b.omega].iter().fold(worst, |m, d| m.max(d.abs()));
    }
    assert!(worst < 1e-6, "the sampled circle is off by {worst}");
    // The loop on both: the same end pose to 1e-5.
    let start = circle.at(0.0);
    let on = |reference: ReferenceSpec| {
        let s = Scenario {
            reference,
            initial_pose: [start.x, start.y - 0.1, start.theta],
            controller_gains: [1.0, 30.0, 2.0],
            error: delaytrack_core::ErrorDefinition::RobotFrame,
            ..Scenario::paper()
        };
        let tr = simulate(&s).unwrap();
        Trajectory::row(&tr.pose, 3, tr.len() - 1).to_vec()
    };
    let (a, b) = (on(ReferenceSpec::Samples(Arc::new(samples))), on(ReferenceSpec::Circle(circle)));
    let off = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    assert!(off < 1e-5, "end poses differ by {off}: {a:?} vs {b:?}");
}

#[test]
fn rk4_keeps_fourth_order_on_sampled_paths_and_waypoints() {
    // Steps of 40, 20 and 10 ms against 0.5 ms, 20 s (as for the circle).
    let circle = Circle { center: [0.2, -0.1], radius: 0.5, rate: 0.2, phase: 0.3 };
    let references = [
        ("samples", ReferenceSpec::Samples(Arc::new(circle_samples(&circle, 0.01, 21.0)))),
        ("waypoints", ReferenceSpec::Waypoints(Arc::new(course(true)))),
    ];
    for (name, reference) in references {
        let start = reference.at(0.0);
        let end = |step: f64| {
            let s = Scenario {
                reference: reference.clone(),
                initial_pose: [start.x, start.y - 0.05, start.theta],
                controller_gains: [1.0, 30.0, 2.0],
                error: delaytrack_core::ErrorDefinition::RobotFrame,
                step,
                duration: 20.0,
                ..Scenario::paper()
            };
            let tr = simulate(&s).unwrap();
            Trajectory::row(&tr.pose, 3, tr.len() - 1).to_vec()
        };
        let fine = end(0.04 / 80.0);
        let errors: Vec<f64> =
            [0.04, 0.02, 0.01].iter().map(|&dt| end(dt).iter().zip(&fine).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)).collect();
        for pair in errors.windows(2) {
            assert!(pair[0] / pair[1] >= 12.0, "{name}: halving the step cut the error only {:.2}× ({errors:?})", pair[0] / pair[1]);
        }
    }
}

/// The paper's scenario with the `[reference]` table of `reference`.
fn document(reference: &str) -> Value {
    let Value::Table(mut top) = Value::from_toml(delaytrack_core::PAPER_TOML).unwrap() else { unreachable!() };
    let Value::Table(mut new) = Value::from_toml(&format!("[reference]\n{reference}")).unwrap() else { unreachable!() };
    let table = new.remove(0).1;
    top.iter_mut().find(|(name, _)| name == "reference").unwrap().1 = table;
    Value::Table(top)
}

fn refusal(reference: &str) -> (String, String) {
    let e = ValidScenario::from_value(&document(reference)).unwrap_err();
    (e.key, e.problem)
}

#[test]
fn bad_references_are_refused_naming_the_key() {
    let dir = std::env::temp_dir().join(format!("delaytrack-any-reference-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = |name: &str, rows: &str| {
        let p = dir.join(name);
        std::fs::write(&p, rows).unwrap();
        format!("kind = \"file\"\npath = {:?}", p.to_str().unwrap())
    };
    let good_rows: String = (0..=700).map(|k| format!("{},{},0\n", k as f64 * 0.1, k as f64 * 0.01)).collect();
    let cases: Vec<(String, &str, &str)> = vec![
        ("kind = \"waypoints\"\npoints = [[0, 0]]\nspeed = 0.1".into(), "reference.points", "at least 2"),
        (
            "kind = \"waypoints\"\npoints = [[0, 0], [1, 0], [1, 0], [2, 1]]\nspeed = 0.1".into(),
            "reference.points",
            "points 2 and 3 are the same",
        ),
        ("kind = \"waypoints\"\npoints = [[0, 0], [1, 0]]\nspeed = 0".into(), "reference.speed", "> 0"),
        ("kind = \"waypoints\"\npoints = [[0, 0], [1, 0]]\nspeed = 0.1\naccel = -1".into(), "reference.accel", "> 0"),
        ("kind = \"waypoints\"\npoints = [[0, 0], [1, \"a\"]]\nspeed = 0.1".into(), "reference.points", "point 2"),
        ("kind = \"waypoints\"\npoints = [[0, 0], [1, 0]]\nspeed = 0.1\nradius = 2".into(), "reference.radius", "applies only"),
        ("kind = \"waypoints\"\npoints = [[0, 0], [1, 0]]\nspeed = 0.1\nclosed = 1".into(), "reference.closed", "true or false"),
        (csv("short.csv", "t,x,y\n0,0,0\n1,0.1,0\n2,0.2,0\n"), "reference.path", "at least 6"),
        (csv("back.csv", "0,0,0\n1,0.1,0\n2,0.2,0\n1.5,0.3,0\n4,0.4,0\n5,0.5,0\n"), "reference.path", "row 4: t = 1.5 s does not increase"),
        (csv("nan.csv", "0,0,0\n1,0.1,0\n2,nan,0\n3,0.3,0\n4,0.4,0\n5,0.5,0\n"), "reference.path", "row 3: x"),
        (csv("fast.csv", "0,0,0\n1,0.1,0\n2,50,0\n3,0.3,0\n4,0.4,0\n5,0.5,0\n"), "reference.path", "row 3: the step"),
        (csv("ends.csv", &good_rows.lines().take(351).map(|l| format!("{l}\n")).collect::<String>()), "simulation.duration", "ends at"),
        ("kind = \"file\"\npath = \"/nonexistent/ref.csv\"".into(), "reference.path", "cannot read"),
        ("kind = \"samples\"\nt = [0, 1, 1]\nx = [0, 1, 2]\ny = [0, 0, 0]".into(), "reference.t", "sample 3"),
        ("kind = \"samples\"\nt = [0, 1]\nx = [0, 1, 2]\ny = [0, 0]".into(), "reference.t", "one length"),
    ];
    for (reference, key, words) in &cases {
        let (k, problem) = refusal(reference);
        assert_eq!(&k, key, "{reference}: {problem}");
        assert!(problem.contains(words), "{reference}: {problem:?} lacks {words:?}");
    }
    // The good file runs (70 s of samples for 60 s + h).
    let ok = ValidScenario::from_value(&document(&csv("good.csv", &good_rows))).unwrap();
    assert_eq!(ok.scenario().reference.defined_until(), Some(70.0));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_reference_over_a_limit_is_refused_and_one_near_it_warned_of() {
    // The circle's vd = R·|rate|: 0.3 m/s against 0.26 (refused), 0.24 (92 %, warned), 0.1 (quiet).
    let with = |radius: f64| {
        let text = document(&format!("kind = \"circle\"\ncenter = [0, 0]\nradius = {radius}\nrate = 0.5"));
        let Value::Table(mut top) = text else { unreachable!() };
        for (name, section) in top.iter_mut() {
            if let (true, Value::Table(keys)) = (name == "robot", section) {
                keys.push(("max_linear_speed".into(), Value::Float(0.26)));
            }
        }
        ValidScenario::from_value(&Value::Table(top)).unwrap()
    };
    let over = with(0.6).feasibility().unwrap_err();
    assert_eq!(over.key, "reference");
    // A circle's vd is constant: no time of its own.
    assert!(
        over.problem.contains("its vd = 0.3000 m/s (constant)") && over.problem.contains("robot.max_linear_speed = 0.26"),
        "{}",
        over.problem
    );
    assert!(with(0.6).simulate().is_err());
    let near = with(0.48);
    assert_eq!(near.feasibility().unwrap().len(), 1);
    assert!(near.feasibility().unwrap()[0].contains("92 %"), "{:?}", near.feasibility());
    assert!(with(0.2).feasibility().unwrap().is_empty());
}

#[test]
fn a_peak_is_constant_or_timed_where_the_path_first_reaches_it() {
    use delaytrack_core::{Circle, Lemniscate};
    // A circle holds vd = R·|rate| = 0.4 m/s and |ωd| = 0.5 rad/s throughout.
    let circle = ReferenceSpec::Circle(Circle { center: [0.0, 0.0], radius: 0.8, rate: 0.5, phase: 0.0 });
    let (v, w) = circle.peak_report(0.0, 20.0, 0.005);
    assert!(v.constant && w.constant && v.at == 0.0, "{v:?} {w:?}");
    assert_eq!(v.describe("vd", "m/s"), "vd = 0.4000 m/s (constant)");
    // The paper's lemniscate: vd = p·√(A² sin² pt + 4B² cos² 2pt) peaks at
    // t = 10 s (pt = π/2), first of the lap's two peaks (t = 10 s, 30 s).
    let lemniscate = ReferenceSpec::Lemniscate(Lemniscate::PAPER);
    let (v, _) = lemniscate.peak_report(0.0, 40.0, 0.005);
    assert!(!v.constant && (v.at - 10.0).abs() < 1e-9, "{v:?}");
    assert_eq!(v.describe("vd", "m/s"), "peak vd = 0.1670 m/s at t = 10.000 s");
}
