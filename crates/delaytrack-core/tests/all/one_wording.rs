//! Every part that refuses a value refuses it with the rule of
//! `delaytrack_core::rules` (one wording each, docs/architecture.md "One
//! schema"), under the scenario key the value comes from.

use delaytrack_core::baselines::AlvarezAguirrePredictor;
use delaytrack_core::measurement::PoseNoise;
use delaytrack_core::rules;
use delaytrack_core::stability::{corollary1_hbar_max, design_bounds, min_stages, scalar_hbar_max};
use delaytrack_core::{
    CommandLimits, ConfigError, ErrorDefinition, InitialPrediction, Lemniscate, PlantSpec, ReferenceSpec, SubpredictorChain,
    SummaryOptions, Tracker, TrackerConfig, TrackingLaw,
};

const BAD: [f64; 4] = [0.0, -1.0, f64::NAN, f64::INFINITY];

fn law() -> TrackingLaw {
    TrackingLaw::new([1.0, 5.0, 2.0], ErrorDefinition::Paper, CommandLimits::NONE).unwrap()
}

/// The paper's tracker (h = 0.12 s, n = 3, λ = 4) at Ts = 10 ms.
fn tracker_config() -> TrackerConfig {
    TrackerConfig {
        period: 0.01,
        delay: 0.12,
        pose_age: None,
        gains: vec![[4.0; 3]; 3],
        initial: InitialPrediction::Zero,
        law: law(),
        reference: ReferenceSpec::Lemniscate(Lemniscate::PAPER),
        timeout: 0.5,
        command_resolution: None,
        robot_limits: CommandLimits::NONE,
        accel_limits: CommandLimits::NONE,
    }
}

fn refusal<T: std::fmt::Debug>(r: Result<T, ConfigError>) -> ConfigError {
    r.unwrap_err()
}

#[test]
fn gains_are_refused_by_the_rule_of_positive_entries() {
    for bad in BAD {
        let g = [4.0, bad, 4.0];
        let want = rules::positive_entries("predictor.gains", &g).unwrap_err();
        assert_eq!(want.problem, format!("entry 2 = {bad} must be a finite number > 0"));
        assert_eq!(refusal(corollary1_hbar_max(&g)), want);
        assert_eq!(refusal(scalar_hbar_max(&g)), want);
        assert_eq!(refusal(design_bounds(0.12, &g, &ReferenceSpec::Lemniscate(Lemniscate::PAPER), 10.0)), want);
        assert_eq!(refusal(AlvarezAguirrePredictor::new(g, InitialPrediction::Zero, 120)), want);
        // One triple: the same words; several: the triple is named.
        assert_eq!(refusal(SubpredictorChain::new(vec![g], InitialPrediction::Zero, 40)), want);
        let chain = vec![[4.0; 3], g, [4.0; 3]];
        let want3 = rules::positive_triples("predictor.gains", &chain).unwrap_err();
        assert_eq!(want3.problem, format!("triple 2 entry 2 = {bad} must be a finite number > 0"));
        assert_eq!(refusal(SubpredictorChain::new(chain.clone(), InitialPrediction::Zero, 40)), want3);
        assert_eq!(refusal(Tracker::new(TrackerConfig { gains: chain, ..tracker_config() })), want3);

        let k = [1.0, 5.0, bad];
        let want = rules::positive_entries("controller.gains", &k).unwrap_err();
        assert_eq!(refusal(TrackingLaw::new(k, ErrorDefinition::Paper, CommandLimits::NONE)), want);
    }
}

#[test]
fn the_laws_limits_take_infinity_for_unlimited() {
    assert!(TrackingLaw::new([1.0, 5.0, 2.0], ErrorDefinition::Paper, CommandLimits { linear: 0.26, angular: f64::INFINITY }).is_ok());
    for bad in [0.0, -1.0, f64::NAN, f64::NEG_INFINITY] {
        let limits = CommandLimits { linear: f64::INFINITY, angular: bad };
        let err = refusal(TrackingLaw::new([1.0, 5.0, 2.0], ErrorDefinition::Paper, limits));
        assert_eq!(err, rules::positive_limit("robot.max_angular_speed", bad).unwrap_err());
        let limits = CommandLimits { linear: bad, angular: 1.0 };
        assert_eq!(refusal(TrackingLaw::new([1.0, 5.0, 2.0], ErrorDefinition::Paper, limits)).key, "robot.max_linear_speed");
    }
}

#[test]
fn positive_values_are_refused_by_the_rule_of_positive() {
    for bad in BAD {
        let want = |key: &str| rules::positive(key, bad).unwrap_err();
        assert_eq!(want("k").problem, format!("must be a finite number > 0, not {bad}"));
        let cfg = tracker_config();
        assert_eq!(refusal(Tracker::new(TrackerConfig { period: bad, ..cfg.clone() })), want("simulation.control_period"));
        assert_eq!(refusal(Tracker::new(TrackerConfig { delay: bad, ..cfg.clone() })), want("delay.input"));
        assert_eq!(refusal(Tracker::new(TrackerConfig { timeout: bad, ..cfg.clone() })), want("timeout"));
        assert_eq!(refusal(Tracker::new(TrackerConfig { command_resolution: Some(bad), ..cfg.clone() })), want("plant.command_resolution"));
        assert_eq!(refusal(Tracker::new(TrackerConfig { pose_age: Some(bad), ..cfg })), want("delay.pose_age"));
        assert_eq!(refusal(PlantSpec { lag: Some(bad), ..PlantSpec::default() }.validate()), want("plant.lag"));
        assert_eq!(refusal(PlantSpec { wheel_radius: bad, ..PlantSpec::default() }.validate()), want("plant.wheel_radius"));
        assert_eq!(refusal(min_stages(bad, 0.04)), want("delay"));
        assert_eq!(refusal(min_stages(0.12, bad)), want("hbar_max"));
        assert_eq!(refusal(SummaryOptions { settle_radius: bad, ..SummaryOptions::default() }.validate()), want("settle_radius"));
        assert_eq!(refusal(SummaryOptions { tail: Some(bad), ..SummaryOptions::default() }.validate()), want("tail"));
    }
}

#[test]
fn noise_is_refused_by_the_rule_of_non_negative() {
    assert!(PoseNoise::new(0.0, 0.0, 1).is_ok());
    for bad in [-1e-300, f64::NAN, f64::INFINITY] {
        assert_eq!(refusal(PoseNoise::new(bad, 0.0, 1)), rules::non_negative("noise.position", bad).unwrap_err());
        assert_eq!(refusal(PoseNoise::new(0.0, bad, 1)), rules::non_negative("noise.heading", bad).unwrap_err());
    }
}
