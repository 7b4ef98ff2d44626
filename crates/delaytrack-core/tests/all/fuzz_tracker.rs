//! Property tests of the deployable tracker: fed random pose streams (NaN,
//! ±inf, 1e308, stamps backwards and far ahead, repeats, gaps) at random
//! tick times, `Tracker::update` never panics and always returns a finite
//! command within the law's speed limits, and within the acceleration
//! limits when they are set (a·Ts a tick; plus one grid step with a
//! command resolution).
//!
//! Bounded by default (a few seconds in `cargo test --release`); set
//! `PROPTEST_CASES` for more. The test prints how many cases it ran
//! (`-- --nocapture` shows it).

use std::cell::Cell;

use delaytrack_core::plant::truncated;
use delaytrack_core::tracker::fixed_age;
use delaytrack_core::{
    Circle, CommandLimits, ErrorDefinition, InitialPrediction, Lemniscate, PoseSample, ReferenceSpec, Tracker, TrackerConfig, TrackingLaw,
};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

/// `default` cases, or `PROPTEST_CASES` when it is set.
fn config(default: u32) -> Config {
    let mut c = Config { failure_persistence: None, ..Config::default() };
    if std::env::var_os("PROPTEST_CASES").is_none() {
        c.cases = default;
    }
    c
}

/// A limit: off (infinite) or a value between tiny and large.
fn limit() -> impl Strategy<Value = f64> {
    prop_oneof![2 => Just(f64::INFINITY), 1 => prop::sample::select(vec![1e-6, 0.01, 0.26, 1.82, 2.5, 3.2, 1e6]), 1 => 1e-3..10.0f64]
}

/// A tracker configuration that builds: h = 0.12 s, Ts dividing h̄.
fn tracker_config() -> impl Strategy<Value = TrackerConfig> {
    (
        prop::sample::select(vec![(0usize, 0.01), (1, 0.02), (2, 0.01), (3, 0.01), (3, 0.02), (3, 0.04), (4, 0.01), (6, 0.02)]),
        prop::sample::select(vec![0.0, 0.01, 0.05]),
        (limit(), limit(), limit(), limit(), limit(), limit()),
        prop::option::of(prop::sample::select(vec![0.01, 0.001, 0.1])),
        any::<bool>(),
        any::<bool>(),
        any::<bool>(),
    )
        .prop_map(|((n, ts), jitter, (lv, lw, rv, rw, av, aw), resolution, measured, circle, robot_frame)| {
            let age = fixed_age(0.12, ts, jitter, n).unwrap();
            let error = if robot_frame { ErrorDefinition::RobotFrame } else { ErrorDefinition::Paper };
            TrackerConfig {
                period: ts,
                delay: 0.12,
                pose_age: age,
                gains: vec![[4.0; 3]; n],
                initial: if measured { InitialPrediction::Measured } else { InitialPrediction::Zero },
                law: TrackingLaw::new([1.0, 5.0, 2.0], error, CommandLimits { linear: lv, angular: lw }).unwrap(),
                reference: if circle {
                    ReferenceSpec::Circle(Circle { center: [0.0, 0.0], radius: 0.5, rate: 0.3, phase: 0.0 })
                } else {
                    ReferenceSpec::Lemniscate(Lemniscate::PAPER)
                },
                timeout: 0.5,
                command_resolution: resolution,
                robot_limits: CommandLimits { linear: rv, angular: rw },
                accel_limits: CommandLimits { linear: av, angular: aw },
            }
        })
}

/// A number a pose coordinate or a stamp may be, hostile ones often.
fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -2.0..2.0f64,
        1 => prop::sample::select(vec![f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e308, -1e308, f64::MAX, 1e150, 5e-324, 0.0]),
        1 => any::<f64>(),
    ]
}

/// When the next tick comes, relative to the last: mostly one period.
#[derive(Debug, Clone, Copy)]
enum Tick {
    Period,
    After(f64),
    Same,
    Back(f64),
    Bad(f64),
}

/// How a sample is stamped, relative to the tick.
#[derive(Debug, Clone, Copy)]
enum Stamp {
    Now,
    Lag(f64),
    Ahead(f64),
    RepeatLast,
    Backwards,
    Value(f64),
}

#[derive(Debug, Clone, Copy)]
struct Event {
    tick: Tick,
    pose: Option<([f64; 3], Stamp)>,
}

fn tick() -> impl Strategy<Value = Tick> {
    prop_oneof![
        10 => Just(Tick::Period),
        2 => (0.0..0.2f64).prop_map(Tick::After),
        1 => prop::sample::select(vec![1.0, 10.0, 1e6, 1e300]).prop_map(Tick::After),
        1 => Just(Tick::Same),
        1 => (0.0..1.0f64).prop_map(Tick::Back),
        1 => prop::sample::select(vec![f64::NAN, f64::INFINITY, f64::NEG_INFINITY]).prop_map(Tick::Bad),
    ]
}

fn stamp() -> impl Strategy<Value = Stamp> {
    prop_oneof![
        8 => Just(Stamp::Now),
        3 => (0.0..0.3f64).prop_map(Stamp::Lag),
        1 => prop::sample::select(vec![1e-6, 0.5, 1e9, 1e300]).prop_map(Stamp::Ahead),
        2 => Just(Stamp::RepeatLast),
        1 => Just(Stamp::Backwards),
        1 => wild().prop_map(Stamp::Value),
    ]
}

/// A pose: near the path (small steps about a walk) or wild.
fn pose() -> impl Strategy<Value = [f64; 3]> {
    prop_oneof![6 => (-1.0..1.0f64, -1.0..1.0f64, -4.0..4.0f64).prop_map(|(x, y, t)| [x, y, t]), 1 => [wild(), wild(), wild()]]
}

fn event() -> impl Strategy<Value = Event> {
    (tick(), prop::option::weighted(0.8, (pose(), stamp()))).prop_map(|(tick, pose)| Event { tick, pose })
}

/// Runs one stream and checks every command.
fn check(cfg: TrackerConfig, events: &[Event]) -> Result<(), TestCaseError> {
    let mut tr = Tracker::new(cfg.clone()).expect("the strategy builds valid configurations");
    let (ts, lim, acc, q) = (cfg.period, cfg.law.limits, cfg.accel_limits, cfg.command_resolution);
    // A sent command exceeds its grid value by 1e-6 of a step (the nudge
    // that makes the robot's truncation read the grid value).
    let nudge = q.map_or(0.0, |q| 2e-6 * q);
    let grid_step = q.unwrap_or(0.0);
    let (mut t, mut last_stamp) = (0.0f64, 0.0f64);
    let mut prev = [0.0f64; 2];
    for (k, e) in events.iter().enumerate() {
        let tick_at = match e.tick {
            Tick::Period => t + ts,
            Tick::After(dt) => t + dt,
            Tick::Same => t,
            Tick::Back(dt) => t - dt,
            Tick::Bad(x) => x,
        };
        if k == 0 {
            t = 0.0;
        } else if tick_at.is_finite() && tick_at > t {
            t = tick_at;
        }
        let at = if k == 0 { 0.0 } else { tick_at };
        let sample = e.pose.map(|(pose, s)| {
            let stamp = match s {
                Stamp::Now => at,
                Stamp::Lag(d) => at - d,
                Stamp::Ahead(d) => at + d,
                Stamp::RepeatLast => last_stamp,
                Stamp::Backwards => last_stamp - 1.0,
                Stamp::Value(x) => x,
            };
            last_stamp = stamp;
            PoseSample { stamp, pose }
        });
        let u = tr.update(at, sample);
        prop_assert!(u[0].is_finite() && u[1].is_finite(), "tick {k}: {u:?}");
        // Within the law's limits (its grid value when there is a grid).
        prop_assert!(u[0].abs() <= lim.linear + nudge && u[1].abs() <= lim.angular + nudge, "tick {k}: {u:?} past {lim:?}");
        for i in 0..2 {
            let a = [acc.linear, acc.angular][i];
            if a.is_finite() {
                let (now, before) = match q {
                    Some(q) => (truncated(u[i], q), truncated(prev[i], q)),
                    None => (u[i], prev[i]),
                };
                let bound = a * ts + grid_step + 1e-9 * (1.0 + now.abs());
                prop_assert!((now - before).abs() <= bound, "tick {k}, axis {i}: {before} to {now}, more than {bound}");
            }
        }
        prev = u;
    }
    let st = tr.stats();
    let counted = st.ticks + st.waiting_ticks + st.refused_ticks;
    prop_assert_eq!(counted, events.len() as u64, "every tick is counted once: {:?}", st);
    Ok(())
}

#[test]
fn random_pose_streams_give_finite_commands_within_the_limits() {
    let mut runner = TestRunner::new(config(256));
    let cases = Cell::new(0u64);
    runner
        .run(&(tracker_config(), prop::collection::vec(event(), 1..400)), |(cfg, events)| {
            cases.set(cases.get() + 1);
            check(cfg, &events)
        })
        .unwrap();
    println!("random_pose_streams_give_finite_commands_within_the_limits: {} cases", cases.get());
}

#[test]
fn a_good_stream_broken_by_bad_samples_stays_within_the_limits() {
    // Long clean stretches at the period with the hostile events mixed in
    // sparsely: the chain runs long enough to move, so the limits bite.
    let stream = prop::collection::vec(prop_oneof![20 => Just(None), 1 => event().prop_map(Some)], 50..1500);
    let mut runner = TestRunner::new(config(128));
    let cases = Cell::new(0u64);
    runner
        .run(&(tracker_config(), stream, (-1.0..1.0f64, -1.0..1.0f64, -3.0..3.0f64)), |(cfg, stream, start)| {
            cases.set(cases.get() + 1);
            let mut pose = [start.0, start.1, start.2];
            let events: Vec<Event> = stream
                .iter()
                .map(|e| {
                    e.unwrap_or_else(|| {
                        pose = [pose[0] + 0.002, pose[1] - 0.001, pose[2] + 0.003];
                        Event { tick: Tick::Period, pose: Some((pose, Stamp::Now)) }
                    })
                })
                .collect();
            check(cfg, &events)
        })
        .unwrap();
    println!("a_good_stream_broken_by_bad_samples_stays_within_the_limits: {} cases", cases.get());
}
