//! The core's integration tests, one module per concern, built as one test
//! binary: each integration-test file of its own would be linked (with the
//! release profile's optimisation) once per file, which cost most of the
//! test suite's build time. `cargo test --profile test-opt -p delaytrack-core
//! --test all -- accuracy::` runs one module.

mod accuracy;
mod any_reference;
mod architecture;
mod baselines;
mod circle;
mod deploy;
mod fuzz_scenario;
mod fuzz_tracker;
mod one_wording;
mod platoon;
mod tracker_config;
