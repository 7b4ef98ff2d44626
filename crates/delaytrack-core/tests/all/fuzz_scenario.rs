//! Property tests of scenario validation: random documents, and the paper's
//! document with random keys set to random (often absurd) values, are
//! either a valid scenario or a typed `ConfigError` naming a key — never a
//! panic, an abort or a run of validation longer than a second.
//!
//! Bounded by default (a few seconds in `cargo test --release`); set
//! `PROPTEST_CASES` for more. Each test prints how many cases it ran
//! (`-- --nocapture` shows it).

use std::time::{Duration, Instant};

use delaytrack_core::schema::{KEYS, MAX_DEPTH, SECTIONS};
use delaytrack_core::{ValidScenario, Value, PAPER_TOML};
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

/// Numbers a scenario key may be given, the hostile ones often.
fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => prop::sample::select(vec![
            0.0, -0.0, 1.0, -1.0, 0.001, 0.01, 0.02, 0.04, 0.12, 0.5, 2.0, 60.0, 1e-7, 1e-12, 1e-300, 5e-324,
            1e6, 1e12, 1e308, -1e308, f64::MAX, f64::MIN_POSITIVE, f64::NAN, f64::INFINITY, f64::NEG_INFINITY,
        ]),
        2 => -10.0..10.0f64,
        1 => any::<f64>(),
    ]
}

fn integer() -> impl Strategy<Value = i64> {
    prop_oneof![
        3 => -3i64..10,
        1 => prop::sample::select(vec![0, 1, 3, 120, 1_000_000, 1 << 40, i64::MAX, i64::MIN]),
        1 => any::<i64>(),
    ]
}

/// Strings: every choice a key takes, and some that none does.
fn text() -> impl Strategy<Value = String> {
    let words: Vec<String> = [
        "paper",
        "robot-frame",
        "subpredictor",
        "none",
        "open-loop",
        "alvarez-aguirre",
        "zero",
        "measured",
        "lemniscate",
        "circle",
        "waypoints",
        "file",
        "samples",
        "continuous",
        "sampled",
        "latest",
        "fixed-age",
        "unicycle",
        "differential",
        "",
        "x",
        "/nonexistent.csv",
        "\u{0}",
        "é",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    prop_oneof![4 => prop::sample::select(words), 1 => ".{0,12}"]
}

fn leaf() -> impl Strategy<Value = Value> {
    prop_oneof![
        any::<bool>().prop_map(Value::Bool),
        integer().prop_map(Value::Int),
        number().prop_map(Value::Float),
        text().prop_map(Value::Str),
        prop::collection::vec(number().prop_map(Value::Float), 0..5).prop_map(Value::List),
    ]
}

/// A key name: a section's, a key's (in or out of its section) or none.
fn name() -> impl Strategy<Value = String> {
    let mut names: Vec<String> = SECTIONS.iter().map(|s| s.name.to_string()).collect();
    names.extend(KEYS.iter().map(|k| k.name().to_string()));
    names.extend(KEYS.iter().map(|k| k.key.to_string()));
    prop_oneof![5 => prop::sample::select(names), 1 => "[a-z._]{0,10}"]
}

/// Any document tree, a few levels deep.
fn tree() -> impl Strategy<Value = Value> {
    leaf().prop_recursive(4, 48, 6, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..5).prop_map(Value::List),
            prop::collection::vec((name(), inner), 0..7).prop_map(Value::Table),
        ]
    })
}

fn paper() -> Value {
    Value::from_toml(PAPER_TOML).unwrap()
}

/// `doc` with `section.key` set to `value` (the section made if absent).
fn set(doc: &mut Value, dotted: &str, value: Value) {
    let Value::Table(top) = doc else { return };
    let Some((section, key)) = dotted.split_once('.') else {
        top.retain(|(k, _)| k != dotted);
        top.push((dotted.to_string(), value));
        return;
    };
    let at = match top.iter().position(|(k, _)| k == section) {
        Some(at) => at,
        None => {
            top.push((section.to_string(), Value::Table(Vec::new())));
            top.len() - 1
        }
    };
    if let Value::Table(entries) = &mut top[at].1 {
        entries.retain(|(k, _)| k != key);
        entries.push((key.to_string(), value));
    }
}

/// One change to a document: a key set to a value (a realistic one of its
/// kind or any), or removed.
fn change() -> impl Strategy<Value = (String, Option<Value>)> {
    let keys: Vec<String> = KEYS.iter().map(|k| k.key.to_string()).collect();
    (prop::sample::select(keys), prop::option::weighted(0.9, tree()))
}

fn remove(doc: &mut Value, dotted: &str) {
    let Value::Table(top) = doc else { return };
    match dotted.split_once('.') {
        None => top.retain(|(k, _)| k != dotted),
        Some((section, key)) => {
            if let Some((_, Value::Table(entries))) = top.iter_mut().find(|(k, _)| k == section) {
                entries.retain(|(k, _)| k != key);
            }
        }
    }
}

/// Validates `doc`: Ok or a typed error naming a key, within a second.
fn validate(doc: &Value) -> Result<(), TestCaseError> {
    let start = Instant::now();
    let result = ValidScenario::from_value(doc);
    let took = start.elapsed();
    prop_assert!(took < Duration::from_secs(1), "validation took {took:?}");
    if let Err(e) = result {
        prop_assert!(!e.key.is_empty() && !e.problem.is_empty(), "{e:?}");
        prop_assert!(!e.to_string().contains('\n'), "one line: {e}");
    }
    Ok(())
}

#[test]
fn random_documents_validate_or_are_refused() {
    let mut runner = TestRunner::new(config(512));
    let cases = std::cell::Cell::new(0u64);
    runner
        .run(&tree(), |doc| {
            cases.set(cases.get() + 1);
            validate(&doc)
        })
        .unwrap();
    println!("random_documents_validate_or_are_refused: {} cases", cases.get());
}

#[test]
fn the_papers_document_with_random_changes_validates_or_is_refused() {
    let mut runner = TestRunner::new(config(1024));
    let cases = std::cell::Cell::new(0u64);
    runner
        .run(&prop::collection::vec(change(), 1..5), |changes| {
            cases.set(cases.get() + 1);
            let mut doc = paper();
            for (key, value) in changes {
                match value {
                    Some(v) => set(&mut doc, &key, v),
                    None => remove(&mut doc, &key),
                }
            }
            validate(&doc)
        })
        .unwrap();
    println!("the_papers_document_with_random_changes_validates_or_is_refused: {} cases", cases.get());
}

#[test]
fn sizes_and_limits_of_a_valid_scenario_are_refused_by_name() {
    // Realistic keys with extreme values, several at once: the sampled
    // mode's tracker is built by validation, so its limits are fuzzed too.
    let extremes = (number(), number(), integer(), number(), number(), any::<bool>());
    let mut runner = TestRunner::new(config(1024));
    let cases = std::cell::Cell::new(0u64);
    runner
        .run(&extremes, |(step, duration, stages, accel, period, sampled)| {
            cases.set(cases.get() + 1);
            let mut doc = paper();
            set(&mut doc, "simulation.step", Value::Float(step));
            set(&mut doc, "simulation.duration", Value::Float(duration));
            set(&mut doc, "predictor.stages", Value::Int(stages));
            set(&mut doc, "robot.max_linear_accel", Value::Float(accel));
            if sampled {
                set(&mut doc, "simulation.mode", Value::Str("sampled".into()));
                set(&mut doc, "simulation.control_period", Value::Float(period));
            }
            validate(&doc)
        })
        .unwrap();
    println!("sizes_and_limits_of_a_valid_scenario_are_refused_by_name: {} cases", cases.get());
}

#[test]
fn mutated_toml_text_parses_and_validates_or_is_refused() {
    // Bytes of the paper's file flipped, dropped or repeated.
    let edits = prop::collection::vec((any::<prop::sample::Index>(), 0u8..3, any::<u8>()), 1..8);
    let mut runner = TestRunner::new(config(512));
    let cases = std::cell::Cell::new(0u64);
    runner
        .run(&edits, |edits| {
            cases.set(cases.get() + 1);
            let mut bytes = PAPER_TOML.as_bytes().to_vec();
            for (at, op, byte) in edits {
                let i = at.index(bytes.len());
                match op {
                    0 => bytes[i] = byte,
                    1 => {
                        bytes.remove(i);
                    }
                    _ => bytes.insert(i, byte),
                }
                if bytes.is_empty() {
                    break;
                }
            }
            let Ok(text) = String::from_utf8(bytes) else { return Ok(()) };
            let start = Instant::now();
            if let Ok(doc) = Value::from_toml(&text) {
                validate(&doc)?;
            }
            prop_assert!(start.elapsed() < Duration::from_secs(1));
            Ok(())
        })
        .unwrap();
    println!("mutated_toml_text_parses_and_validates_or_is_refused: {} cases", cases.get());
}

#[test]
fn nesting_deeper_than_the_limit_is_refused_by_key() {
    // Within the parser's own limit, beyond the document's: refused by the
    // key it is under, not a stack overflow.
    let depth = MAX_DEPTH + 8;
    let text = PAPER_TOML.replace("A = 0.7 ", &format!("A = {}0.7{} ", "[".repeat(depth), "]".repeat(depth)));
    let e = Value::from_toml(&text).unwrap_err();
    assert_eq!(e.key, "reference.A", "{e}");
    assert!(e.problem.contains("16 levels"), "{e}");
    // A hundred thousand levels: an error, whoever refuses it.
    let deep = format!("a = {}{}", "[".repeat(100_000), "]".repeat(100_000));
    assert!(Value::from_toml(&deep).is_err());
    let dotted = format!("{} = 1", vec!["a"; 100_000].join("."));
    let start = Instant::now();
    assert!(Value::from_toml(&dotted).is_err());
    assert!(start.elapsed() < Duration::from_secs(5), "{:?}", start.elapsed());
}
