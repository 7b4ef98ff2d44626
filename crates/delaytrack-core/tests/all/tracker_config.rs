//! The scenario side of the deployable tracker: `Scenario::tracker_config`
//! gives the tracker plain values, `Scenario::fixed_age` the fixed-age
//! mode's D, `Scenario::sampled_run` the parts of a sampled run.

use delaytrack_core::sampled::simulate_sampled;
use delaytrack_core::scenario::{DeploySpec, NoiseSpec, SimulationMode, Timestamps};
use delaytrack_core::tracker::fixed_age;
use delaytrack_core::{
    simulate, CommandLimits, ErrorDefinition, InitialPrediction, Lemniscate, PlantSpec, PredictorKind, ReferenceSpec, Scenario,
    TrackerConfig, TrackerStats, TrackingLaw, ValidScenario,
};

#[test]
fn the_papers_scenario_gives_the_papers_tracker() {
    let mut s = Scenario::paper();
    s.max_linear_speed = Some(0.3);
    s.max_linear_accel = Some(2.5);
    s.deploy.plant = PlantSpec { command_resolution: Some(0.01), max_linear_speed: Some(0.26), ..PlantSpec::default() };
    let expected = TrackerConfig {
        period: 0.01,
        delay: 0.12,
        pose_age: Some(0.03),
        // One triple for all n = 3 stages, repeated.
        gains: vec![[4.0; 3]; 3],
        initial: InitialPrediction::Zero,
        law: TrackingLaw::new([1.0, 5.0, 2.0], ErrorDefinition::Paper, CommandLimits { linear: 0.3, angular: f64::INFINITY }).unwrap(),
        reference: ReferenceSpec::Lemniscate(Lemniscate::PAPER),
        timeout: 0.5,
        command_resolution: Some(0.01),
        robot_limits: CommandLimits { linear: 0.26, angular: f64::INFINITY },
        accel_limits: CommandLimits { linear: 2.5, angular: f64::INFINITY },
    };
    assert_eq!(s.tracker_config(0.01, Some(0.03)).unwrap(), expected);
    // Without a predictor the law acts on the pose: no stages.
    s.predictor.kind = PredictorKind::None;
    assert!(s.tracker_config(0.01, None).unwrap().gains.is_empty());
}

#[test]
fn predictors_the_tracker_does_not_run_are_refused_by_name() {
    for kind in [PredictorKind::OpenLoop, PredictorKind::AlvarezAguirre] {
        let mut s = Scenario::paper();
        s.predictor.kind = kind;
        let e = s.tracker_config(0.01, None).unwrap_err();
        assert_eq!(e.key, "predictor.kind");
        assert_eq!(e.problem, "the discrete tracker runs the sub-predictor chain (\"subpredictor\") or none (\"none\")");
    }
    let mut s = Scenario::paper();
    s.predictor.gains = vec![[4.0; 3]; 2];
    assert_eq!(s.tracker_config(0.01, None).unwrap_err().key, "predictor.gains");
}

#[test]
fn fixed_age_is_the_smallest_whole_age_past_the_jitter_that_keeps_hbar_whole() {
    // h = 12 ticks of 10 ms, n = 3: J = 20 ms gives 2 ticks, but 12 + 2 is
    // not a multiple of 3, so 3 ticks (30 ms).
    assert_eq!(fixed_age(0.12, 0.01, 0.02, 3).unwrap(), Some(0.03));
    assert_eq!(fixed_age(0.12, 0.01, 0.02, 1).unwrap(), Some(0.02));
    assert_eq!(fixed_age(0.12, 0.01, 0.0, 3).unwrap(), None);
    assert_eq!(fixed_age(0.125, 0.01, 0.02, 3).unwrap_err().key, "delay.input");
    let mut s = Scenario::paper();
    s.deploy = DeploySpec { mode: SimulationMode::Sampled, control_period: Some(0.01), jitter: 0.02, ..DeploySpec::default() };
    assert_eq!(s.fixed_age().unwrap(), Some(0.03));
    // Without a chain any age keeps h̄ whole.
    s.predictor.kind = PredictorKind::None;
    assert_eq!(s.fixed_age().unwrap(), Some(0.02));
    s.deploy.control_period = None;
    assert_eq!(s.fixed_age().unwrap_err().key, "simulation.control_period");
}

#[test]
fn a_sampled_run_carries_the_scenarios_tracker_and_plant() {
    let mut s = Scenario::paper();
    s.duration = 2.0;
    s.deploy = DeploySpec {
        mode: SimulationMode::Sampled,
        control_period: Some(0.01),
        timestamps: Timestamps::FixedAge,
        jitter: 0.02,
        jitter_seed: 9,
        ..DeploySpec::default()
    };
    let run = s.sampled_run().unwrap();
    assert_eq!(run.tracker, s.tracker_config(0.01, Some(0.03)).unwrap());
    assert_eq!((run.duration, run.step, run.jitter, run.jitter_seed), (2.0, 1e-3, 0.02, 9));
    // The run the scenario simulates is this one.
    assert_eq!(simulate(&s).unwrap(), delaytrack_core::sampled::simulate_sampled(&run).unwrap());
}

#[test]
fn a_valid_sampled_scenario_keeps_the_tracker_it_built_and_runs_from_copies() {
    let mut s = Scenario::paper();
    s.duration = 2.0;
    s.noise = Some(NoiseSpec { position: 1e-3, heading: 5e-3, seed: 7 });
    s.deploy = DeploySpec {
        mode: SimulationMode::Sampled,
        control_period: Some(0.01),
        timestamps: Timestamps::FixedAge,
        jitter: 0.02,
        jitter_seed: 9,
        drop_rate: 0.1,
        drop_seed: 3,
        ..DeploySpec::default()
    };
    let v = ValidScenario::new(s.clone()).unwrap();
    let run = s.sampled_run().unwrap();
    let kept = v.sampled_tracker().expect("a sampled scenario keeps its tracker");
    assert_eq!((kept.config(), kept.stats()), (&run.tracker, TrackerStats::default()));
    // Its run is the scenario's run, bit for bit, and leaves the kept
    // tracker fresh: a second run is the same.
    let a = v.simulate().unwrap();
    assert_eq!(a, simulate(&s).unwrap());
    assert_eq!(a, simulate_sampled(&run).unwrap());
    assert_eq!(v.sampled_tracker().unwrap().stats(), TrackerStats::default());
    assert_eq!(v.simulate().unwrap(), a);
    // A continuous scenario has none.
    assert!(ValidScenario::new(Scenario::paper()).unwrap().sampled_tracker().is_none());
}

#[test]
fn a_valid_scenario_may_be_shared_between_threads() {
    // The batch runner's pool and the binding's Python object need it.
    fn shared<T: Send + Sync>() {}
    shared::<ValidScenario>();
}
