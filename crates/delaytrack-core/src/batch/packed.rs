//! A batch's runs of one structure packed one per SIMD lane
//! (`sim::packed`), each summarised as [`super::SummaryObserver`] would
//! summarise it alone.
//!
//! Runs share a structure when they share the time grid (step, length,
//! plant delay, horizon), the number of chain stages, the error definition,
//! the command limits, the reference and whether they are measured with
//! noise, and each is the paper's loop: the ideal unicycle with the
//! sub-predictor chain and a plant delay of at least one step. Their gains,
//! initial poses, initial predictions and noise (σs and seed) are each
//! lane's own. Every lane is its run through the portable integrator bit
//! for bit, and so is its summary ([`Tally`] per lane, formed with the
//! single run's operations).

use std::collections::HashMap;

use super::{RunSummary, Schedule, SummaryOptions, Tally};
use crate::control::{CommandLimits, ErrorDefinition};
use crate::error::{ConfigError, SimError};
use crate::measurement::{Exact, Measurement, PoseNoise};
use crate::model::world_to_body;
use crate::predictor::{Predictor, PredictorKind, SubpredictorChain};
use crate::reference::{RefPoint, Reference, ReferenceSpec};
use crate::scenario::ValidScenario;
use crate::sim::packed::{
    any, sin_cos_sinc_lanes, wrap_lanes, Lanes, Mask, NoisyLanes, Pack, PackedChain, PackedLaw, PackedLoop, PackedMeasurement,
    PackedObserver, PackedRow, LANES,
};
use crate::sim::Grid;

/// What runs packed together share.
#[derive(Debug, Clone, PartialEq)]
struct Structure<'a> {
    grid: Grid,
    stages: usize,
    error: ErrorDefinition,
    limits: CommandLimits,
    reference: &'a ReferenceSpec,
    /// Measured with noise (each run its own), or exactly.
    noisy: bool,
}

/// A [`Structure`]'s numbers, which hash: its reference, which does not,
/// is compared apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
struct StructureKey {
    /// The grid: its step's bits, steps, plant delay and horizon in steps.
    grid: (u64, usize, usize, usize),
    stages: usize,
    error: ErrorDefinition,
    /// The command limits' bits, linear and angular.
    limits: (u64, u64),
    noisy: bool,
}

impl Structure<'_> {
    fn key(&self) -> StructureKey {
        let g = self.grid;
        StructureKey {
            grid: (g.step.to_bits(), g.steps, g.delay_steps, g.horizon_steps),
            stages: self.stages,
            error: self.error,
            limits: (self.limits.linear.to_bits(), self.limits.angular.to_bits()),
            noisy: self.noisy,
        }
    }
}

/// The fewest runs a group is run for: a group costs about what two and a
/// half runs alone cost (the paper's loop at 1 ms, one thread, alternately:
/// 18.8–20.2 ms a group of eight, 7.4–7.5 ms a run alone;
/// `RAYON_NUM_THREADS=1 taskset -c 1 examples/batch_paper 8 0.001` against
/// `... 1 0.001`), so two run alone and three pack.
const MIN_GROUP: usize = 3;

/// The structure of a scenario whose loop the lanes run (`None`: it runs
/// alone).
fn structure(s: &ValidScenario) -> Option<Structure<'_>> {
    let sc = s.scenario();
    let grid = s.grid();
    let packable = sc.deploy.plant.is_ideal() && sc.predictor.kind == PredictorKind::Subpredictor && grid.delay_steps > 0;
    packable.then(|| Structure {
        grid,
        stages: sc.predictor.stages,
        error: s.law().error,
        limits: s.law().limits,
        reference: &sc.reference,
        noisy: sc.noise.is_some(),
    })
}

/// How a batch runs: groups of up to [`LANES`] runs of one structure (by
/// their indices in the batch), and the runs that run alone.
#[derive(Debug, Default)]
pub(super) struct Plan {
    pub packed: Vec<Vec<usize>>,
    pub alone: Vec<usize>,
}

/// Groups of one structure whose last group a run is checked against
/// before it starts another of its own: a bound on the work of grouping
/// when structures differ only in their references.
const GROUPS_SEARCHED: usize = 8;

/// Packs the runs of `scenarios` that share a structure, in the batch's
/// order; a group of fewer than [`MIN_GROUP`] runs runs them alone.
pub(super) fn plan(scenarios: &[ValidScenario]) -> Plan {
    // Structures by their keys, each with its groups' runs.
    type Bucket<'a> = Vec<(Structure<'a>, Vec<usize>)>;
    let mut buckets: HashMap<StructureKey, Bucket<'_>> = HashMap::new();
    let mut order: Vec<StructureKey> = Vec::new();
    let mut plan = Plan::default();
    for (i, s) in scenarios.iter().enumerate() {
        let Some(st) = structure(s) else {
            plan.alone.push(i);
            continue;
        };
        let key = st.key();
        let bucket = buckets.entry(key).or_insert_with(|| {
            order.push(key);
            Vec::new()
        });
        let from = bucket.len().saturating_sub(GROUPS_SEARCHED);
        match bucket[from..].iter_mut().find(|(other, _)| *other == st) {
            Some((_, runs)) => runs.push(i),
            None => bucket.push((st, vec![i])),
        }
    }
    for key in order {
        for (_, runs) in buckets.remove(&key).unwrap_or_default() {
            for chunk in runs.chunks(LANES) {
                if chunk.len() >= MIN_GROUP {
                    plan.packed.push(chunk.to_vec());
                } else {
                    plan.alone.extend_from_slice(chunk);
                }
            }
        }
    }
    plan
}

/// Runs one group (1 to [`LANES`] scenarios of one structure), a short
/// group padded with copies of its last run; one summary per scenario.
pub(super) fn run_group(group: &[&ValidScenario], options: &SummaryOptions) -> Result<Vec<RunSummary>, ConfigError> {
    run_group_on(group, options, false)
}

/// [`run_group`], in plain arrays whatever the CPU when `any_cpu`.
fn run_group_on(group: &[&ValidScenario], options: &SummaryOptions, any_cpu: bool) -> Result<Vec<RunSummary>, ConfigError> {
    assert!(!group.is_empty() && group.len() <= LANES, "a group fills 1 to LANES lanes");
    let lane = |l: usize| group[l.min(group.len() - 1)];
    let first = group[0];
    let grid = first.grid();
    let n = first.scenario().predictor.stages;
    let m = grid.horizon_steps / n;
    // Each lane's gains, noise and starting state, as the portable
    // integrator forms them: ξr(0) from the pose (4), each stage from the
    // chain's initial prediction of the measurement at step 0.
    let noisy = first.scenario().noise.is_some();
    let mut noise = Vec::with_capacity(if noisy { LANES } else { 0 });
    let mut chain_gains = vec![[Lanes::splat(0.0); 3]; n];
    let mut law_gains = [Lanes::splat(0.0); 3];
    let mut initial = vec![Lanes::splat(0.0); 3 + 3 * n];
    for l in 0..LANES {
        let s = lane(l);
        let sc = s.scenario();
        let gains = sc.stage_gains()?;
        for (j, g) in gains.iter().enumerate() {
            for c in 0..3 {
                chain_gains[j][c].0[l] = g[c];
            }
        }
        for (g, k) in law_gains.iter_mut().zip(s.law().gains) {
            g.0[l] = k;
        }
        let chain = SubpredictorChain::new(gains, sc.predictor.initial, m)?;
        let body = world_to_body(&sc.initial_pose);
        let measured = match sc.noise {
            Some(spec) => {
                let lane_noise = PoseNoise::new(spec.position, spec.heading, spec.seed)?;
                let measured = lane_noise.measure(0, &body);
                noise.push(lane_noise);
                measured
            }
            None => body,
        };
        let mut stages = vec![0.0; 3 * n];
        chain.initial_state(&measured, &mut stages);
        for (k, v) in body.iter().chain(&stages).enumerate() {
            initial[k].0[l] = *v;
        }
    }
    let law = PackedLaw { gains: law_gains, error: first.law().error, limits: first.law().limits };
    let chain = PackedChain { gains: chain_gains, steps_per_stage: m };
    let reference = &first.scenario().reference;
    let mut obs = PackedSummary::new(reference, Schedule::new(reference, grid, n, m, *options), n);
    let packed = PackedLoop { law: &law, chain: &chain, reference };
    let ran = if noisy {
        run_measured(&packed, &mut NoisyLanes::new(&noise), &initial, grid, &mut obs, any_cpu)
    } else {
        run_measured(&packed, &mut Exact, &initial, grid, &mut obs, any_cpu)
    };
    match ran {
        Ok(()) => {}
        Err(SimError::Config(c)) => return Err(c),
        Err(SimError::Diverged { .. }) => unreachable!("the packed loop reports a blow-up to its observer"),
    }
    Ok((0..group.len()).map(|l| obs.done[l].unwrap_or_else(|| obs.tally(l).summary(&obs.schedule, true))).collect())
}

/// The packed loop measured by `meas`, in plain arrays when `any_cpu`.
fn run_measured<Me: PackedMeasurement>(
    packed: &PackedLoop<'_, ReferenceSpec>,
    meas: &mut Me,
    initial: &[Lanes],
    grid: Grid,
    obs: &mut PackedSummary<'_>,
    any_cpu: bool,
) -> Result<(), SimError> {
    if any_cpu {
        packed.run_any_cpu(meas, initial, grid, obs)
    } else {
        packed.run(meas, initial, grid, obs)
    }
}

/// [`super::SummaryObserver`] of every lane: the same running maxima and
/// sums, lane by lane, and a lane's summary taken when its run ends.
struct PackedSummary<'a> {
    reference: &'a ReferenceSpec,
    schedule: Schedule,
    stages: usize,
    /// The stage states of the last steps: row `k mod capacity`, one pose
    /// per stage, holds step `k`.
    past: Vec<[Lanes; 3]>,
    mask: usize,
    final_max: Lanes,
    q3_max: Lanes,
    q4_max: Lanes,
    checked_final: Mask,
    sq_sum: Lanes,
    sq_count: usize,
    /// The last step outside the settle radius (−1: none).
    last_outside: Lanes,
    last_inside: Mask,
    peak_v: Lanes,
    peak_w: Lanes,
    /// When each lane's run blew up (NaN: it has not).
    diverged_at: Lanes,
    end_time: f64,
    /// The summary of each lane whose run has ended.
    done: [Option<RunSummary>; LANES],
}

impl<'a> PackedSummary<'a> {
    fn new(reference: &'a ReferenceSpec, schedule: Schedule, stages: usize) -> Self {
        let capacity = (schedule.lags.last().map_or(0, |l| l + 1)).max(1).next_power_of_two();
        let zero = Lanes::splat(0.0);
        Self {
            reference,
            schedule,
            stages,
            past: vec![[zero; 3]; stages * capacity],
            mask: capacity - 1,
            final_max: zero,
            q3_max: zero,
            q4_max: zero,
            checked_final: [false; LANES],
            sq_sum: zero,
            sq_count: 0,
            last_outside: Lanes::splat(-1.0),
            last_inside: [true; LANES],
            peak_v: zero,
            peak_w: zero,
            diverged_at: Lanes::splat(f64::NAN),
            end_time: 0.0,
            done: [None; LANES],
        }
    }

    /// Lane `l`'s tally, as the single run's observer holds it.
    fn tally(&self, l: usize) -> Tally {
        let outside = self.last_outside.lane(l);
        let diverged = self.diverged_at.lane(l);
        Tally {
            final_max: self.final_max.lane(l),
            q3_max: self.q3_max.lane(l),
            q4_max: self.q4_max.lane(l),
            checked_final: self.checked_final[l],
            sq_sum: self.sq_sum.lane(l),
            sq_count: self.sq_count,
            last_outside: (outside >= 0.0).then_some(outside as usize),
            last_inside: self.last_inside[l],
            peak_v: self.peak_v.lane(l),
            peak_w: self.peak_w.lane(l),
            diverged_at: (!diverged.is_nan()).then_some(diverged),
            end_time: self.end_time,
        }
    }

    /// Ends the runs of the lanes of `lanes` not ended yet; returns those.
    fn end(&mut self, lanes: Mask, finished: bool) -> Mask {
        let mut ended = [false; LANES];
        for l in 0..LANES {
            if lanes[l] && self.done[l].is_none() {
                self.done[l] = Some(self.tally(l).summary(&self.schedule, finished));
                ended[l] = true;
            }
        }
        ended
    }
}

/// `RefPoint::distance_sq` of each lane's body-frame state against the
/// shared point `r`: the same operations, lane by lane.
#[inline(always)]
fn distance_sq<V: Pack>(r: &RefPoint, body: &[V; 3]) -> V {
    let e = wrap_lanes(V::splat(r.theta) - body[2]);
    let (s, c, _) = sin_cos_sinc_lanes(e);
    let dx = body[0] - (c * r.body_x - s * r.body_y);
    let dy = body[1] - (s * r.body_x + c * r.body_y);
    dx * dx + dy * dy
}

/// A lane's running number in the loop's lanes, and back.
#[inline(always)]
fn load<V: Pack>(l: Lanes) -> V {
    V::from_array(l.0)
}

#[inline(always)]
fn keep<V: Pack>(v: V) -> Lanes {
    Lanes(v.to_array())
}

impl PackedObserver for PackedSummary<'_> {
    #[inline(always)]
    fn observe<V: Pack>(&mut self, row: &PackedRow<'_, V>) -> Mask {
        let i = row.index;
        let sched = &self.schedule;
        self.end_time = row.t;
        let n = self.stages;
        let at = (i & self.mask) * n;
        for (slot, w) in self.past[at..at + n].iter_mut().zip(row.stages.chunks_exact(3)) {
            *slot = [keep(w[0]), keep(w[1]), keep(w[2])];
        }
        // The largest prediction error whose true state is measured now
        // (−1 if none is; a NaN is passed over), as `PastRows::largest_miss`.
        let mut err = V::splat(-1.0);
        for (j, &lag) in sched.lags.iter().enumerate() {
            if i < lag {
                break;
            }
            let then = &self.past[((i - lag) & self.mask) * n + j];
            for (&now, &then) in row.body.iter().zip(then) {
                err = err.max_of((now - load::<V>(then)).abs());
            }
        }
        // `err ≥ 0`: a prediction was checked.
        let checked = V::splat(0.0).le(err);
        let raise = |m: Lanes| keep(load::<V>(m).pick(checked, load::<V>(m).max_of(err)));
        if i >= sched.final_from {
            self.final_max = raise(self.final_max);
            let c = V::flags(checked);
            for (f, k) in self.checked_final.iter_mut().zip(c) {
                *f |= k;
            }
        }
        if i >= sched.three_quarters {
            self.q4_max = raise(self.q4_max);
        } else if i >= sched.half {
            self.q3_max = raise(self.q3_max);
        }
        let (v, w) = (row.command[0].abs(), row.command[1].abs());
        self.peak_v = keep(load::<V>(self.peak_v).max_of(v));
        self.peak_w = keep(load::<V>(self.peak_w).max_of(w));
        // `!(e ≤ big && v ≤ big && w ≤ big)`, true for NaN too.
        let big = V::splat(sched.options.blow_up);
        let within = V::and(V::and(err.le(big), v.le(big)), w.le(big));
        if V::any(V::not(within)) {
            let within = V::flags(within);
            for (at, within) in self.diverged_at.0.iter_mut().zip(within) {
                if !within && at.is_nan() {
                    *at = row.t;
                }
            }
        }
        let d2 = match row.reference {
            Some(r) => distance_sq(r, &row.body),
            None => distance_sq(&self.reference.at(row.t), &row.body),
        };
        let inside = d2.lt(V::splat(sched.settle_sq));
        self.last_inside = V::flags(inside);
        self.last_outside = keep(load::<V>(self.last_outside).pick(V::not(inside), V::splat(i as f64)));
        if i >= sched.tail_from {
            self.sq_sum = keep(load::<V>(self.sq_sum) + d2);
            self.sq_count += 1;
        }
        if sched.options.stop_on_blow_up {
            let stopped = self.diverged_at.0.map(|t| !t.is_nan());
            if any(stopped) {
                return self.end(stopped, true);
            }
        }
        [false; LANES]
    }

    fn blew_up(&mut self, lanes: Mask, time: f64) {
        for (at, blown) in self.diverged_at.0.iter_mut().zip(lanes) {
            if blown && at.is_nan() {
                *at = time;
            }
        }
        self.end(lanes, false);
    }
}

#[cfg(test)]
mod tests {
    use super::super::{run_batch, run_batch_valid, run_one, SummaryObserver};
    use super::*;
    use crate::measurement::Measurement;
    use crate::plant::Plant;
    use crate::predictor::InitialPrediction;
    use crate::scenario::{LoopVisitor, Scenario};
    use crate::sim::ClosedLoop;

    /// A scenario's summary through the portable integrator (what every
    /// lane must equal bit for bit).
    fn portable(s: &ValidScenario, options: &SummaryOptions) -> RunSummary {
        struct Portable<'a>(&'a ValidScenario, &'a SummaryOptions);
        impl LoopVisitor for Portable<'_> {
            type Output = RunSummary;
            fn visit<Pl: Plant, Pr: Predictor, M: Measurement>(self, plant: &Pl, predictor: &Pr, meas: &M, lag: usize) -> RunSummary {
                let (s, options) = (self.0, self.1);
                let sc = s.scenario();
                let mut obs = SummaryObserver::new(&sc.reference, s.grid(), predictor.stages(), lag, *options);
                let cl = ClosedLoop { plant, predictor, reference: &sc.reference, law: s.law() };
                match cl.run_portable(meas, &sc.initial_pose, s.grid(), &mut obs) {
                    Ok(()) => obs.summary(true),
                    Err(SimError::Diverged { time }) => {
                        obs.mark_diverged(time);
                        obs.summary(false)
                    }
                    Err(e) => panic!("{e:?}"),
                }
            }
        }
        s.scenario().with_loop(&s.grid(), Portable(s, options)).unwrap()
    }

    /// Equal, NaN equal to NaN (their printed forms).
    fn same(a: &RunSummary, b: &RunSummary) -> bool {
        format!("{a:?}") == format!("{b:?}")
    }

    fn valid(s: Scenario) -> ValidScenario {
        ValidScenario::new(s).unwrap()
    }

    /// The paper's loop, 10 s at Δ = 10 ms (n = 3, 4 steps a stage), with
    /// lane `k`'s own gains, pose and initial prediction.
    fn paper_lane(k: usize) -> Scenario {
        let mut s = Scenario::paper();
        s.duration = 10.0;
        s.step = 0.01;
        let f = k as f64;
        s.controller_gains = [1.0 + 0.3 * f, 5.0 - f, 2.0 + 0.5 * f];
        s.predictor.gains = vec![[4.0 + f, 3.0, 5.0 - 0.5 * f], [2.0, 4.0, 4.0], [6.0 - f, 4.0, 3.0 + f]];
        s.initial_pose = [0.7 - 0.2 * f, -0.5 + 0.1 * f, 1.5 - 0.4 * f];
        if k % 2 == 1 {
            s.predictor.initial = InitialPrediction::Measured;
        }
        s
    }

    /// `scenarios` run in groups of up to [`LANES`], in order, each lane
    /// checked against its portable run; the summaries.
    fn check_group(scenarios: &[Scenario], options: &SummaryOptions) -> Vec<RunSummary> {
        let valid: Vec<ValidScenario> = scenarios.iter().cloned().map(valid).collect();
        let mut sums = Vec::new();
        for group in valid.chunks(LANES) {
            let group: Vec<&ValidScenario> = group.iter().collect();
            let got = run_group(&group, options).unwrap();
            assert_eq!(got.len(), group.len());
            // The arrays for any CPU give the same numbers as AVX registers.
            let any_cpu = run_group_on(&group, options, true).unwrap();
            assert!(got.iter().zip(&any_cpu).all(|(a, b)| same(a, b)), "{got:?}\n{any_cpu:?}");
            sums.extend(got);
        }
        for (k, (s, sum)) in valid.iter().zip(&sums).enumerate() {
            let alone = portable(s, options);
            assert!(same(sum, &alone), "lane {k}:\n packed   {sum:?}\n portable {alone:?}");
        }
        sums
    }

    #[test]
    fn every_lane_is_its_portable_run_bit_for_bit() {
        let lanes: Vec<Scenario> = (0..4).map(paper_lane).collect();
        let sums = check_group(&lanes, &SummaryOptions::default());
        // Four different runs, all tracking.
        assert!(sums.windows(2).all(|w| w[0].rms_position_error != w[1].rms_position_error));
        assert!(sums.iter().all(|s| s.diverged_at.is_none() && s.final_prediction_error < 1e-3), "{sums:?}");
        // A short group is padded; each run is still its own.
        check_group(&lanes[..3], &SummaryOptions::default());
        check_group(&lanes[1..2], &SummaryOptions::default());
    }

    #[test]
    fn robot_frame_errors_saturation_and_a_delay_mismatch_too() {
        let lanes: Vec<Scenario> = (0..4)
            .map(|k| {
                let mut s = paper_lane(k);
                s.error = ErrorDefinition::RobotFrame;
                s.max_linear_speed = Some(0.3);
                s.max_angular_speed = Some(1.0);
                s.actual_delay = Some(0.15);
                s
            })
            .collect();
        let sums = check_group(&lanes, &SummaryOptions::default());
        assert!(sums.iter().all(|s| s.peak_linear_speed <= 0.3 && s.peak_angular_speed <= 1.0));
        assert!(sums.iter().any(|s| s.peak_linear_speed == 0.3), "saturated: {sums:?}");
    }

    /// Two stages of h̄ = 0.3 s: a large λ h̄ blows up.
    fn two_stages(lambda: f64) -> Scenario {
        let mut s = Scenario::paper();
        s.predictor.stages = 2;
        s.predictor.gains = vec![[lambda; 3]];
        s.delay = 0.6;
        s.duration = 20.0;
        s.step = 0.01;
        s
    }

    /// A run of the stability map: one stage, h = h̄ = 0.3 s, 5 ms steps.
    fn map_run(lambda: f64) -> Scenario {
        let mut s = Scenario::paper();
        s.predictor.stages = 1;
        s.predictor.gains = vec![[lambda; 3]];
        s.delay = 0.3;
        s.duration = 20.0;
        s.step = 0.005;
        s
    }

    #[test]
    fn map_runs_of_one_stage_that_converge_turn_away_and_blow_up() {
        // Runs that blow up first turn away from the path, their heading
        // errors past π/4 and their headings many turns round: the lanes'
        // reduction by π/2 and general wrap, against the scalar functions.
        let lanes: Vec<Scenario> = [1.0, 2.5, 6.0, 9.0, 1.5, 12.0, 4.0, 20.0].map(map_run).to_vec();
        for options in [SummaryOptions::default(), SummaryOptions { stop_on_blow_up: false, ..SummaryOptions::default() }] {
            let sums = check_group(&lanes, &options);
            assert!(sums[0].converged && sums[4].converged, "{sums:?}");
            assert!(sums[3].diverged_at.is_some() && sums[7].diverged_at.is_some(), "{sums:?}");
        }
    }

    #[test]
    fn lanes_that_blow_up_end_alone_and_the_others_run_on() {
        let lanes: Vec<Scenario> = [2.0, 9.0, 4.0, 14.0].map(two_stages).to_vec();
        let stop = SummaryOptions::default();
        let sums = check_group(&lanes, &stop);
        assert!(sums[0].converged && sums[2].diverged_at.is_none(), "{sums:?}");
        assert!(sums[1].diverged_at.is_some() && sums[3].diverged_at.is_some(), "{sums:?}");
        assert!(sums[3].end_time < sums[1].end_time && sums[1].end_time < 20.0);
        // Integrated on past the blow-up, to a state that is no longer
        // finite: the same times as alone.
        let on = SummaryOptions { stop_on_blow_up: false, ..stop };
        let sums = check_group(&lanes, &on);
        assert!(sums[1].diverged_at.is_some() && sums[3].end_time > sums[3].diverged_at.unwrap());
        // Every lane blows up.
        check_group(&[9.0, 14.0, 12.0, 10.0].map(two_stages), &stop);
        check_group(&[9.0, 14.0, 12.0, 10.0].map(two_stages), &on);
    }

    /// `s` measured with motion-capture noise of seed `seed`.
    fn noisy(mut s: Scenario, seed: u64) -> Scenario {
        let position = 1e-3 * (1 + seed % 2) as f64;
        s.noise = Some(crate::scenario::NoiseSpec { position, heading: 5e-3, seed });
        s
    }

    #[test]
    fn noisy_lanes_are_their_portable_runs_bit_for_bit() {
        // Each lane its own seed (and σ): the draws, the measurement in the
        // lanes and every step's one-sided end, against the portable run.
        let lanes: Vec<Scenario> = (0..8).map(|k| noisy(paper_lane(k % 4), k as u64)).collect();
        let sums = check_group(&lanes, &SummaryOptions::default());
        let exact = check_group(&(0..4).map(paper_lane).collect::<Vec<_>>(), &SummaryOptions::default());
        for k in 0..4 {
            // Noise moves a run, and two seeds move it differently.
            assert!(sums[k].rms_position_error != exact[k].rms_position_error, "{k}");
            assert!(sums[k].rms_position_error != sums[k + 4].rms_position_error, "{k}");
        }
        // Lanes that blow up are refilled with a running lane's copy and
        // its noise; the others run on.
        let lanes: Vec<Scenario> = [2.0, 9.0, 4.0, 14.0, 1.0].map(two_stages).into_iter().zip(10..).map(|(s, k)| noisy(s, k)).collect();
        let sums = check_group(&lanes, &SummaryOptions::default());
        assert!(sums[1].diverged_at.is_some() && sums[3].diverged_at.is_some() && sums[0].diverged_at.is_none(), "{sums:?}");
        check_group(&lanes, &SummaryOptions { stop_on_blow_up: false, ..SummaryOptions::default() });
        // Robot-frame errors and saturation, and heading noise of up to a
        // radian (offsets past π/4: the lanes' reduction in the draws).
        let lanes: Vec<Scenario> = (0..8)
            .map(|k| {
                let mut s = noisy(paper_lane(k % 4), 20 + k as u64);
                s.error = ErrorDefinition::RobotFrame;
                s.max_linear_speed = Some(0.3);
                s.noise.as_mut().unwrap().heading = 0.25 * (k % 5) as f64;
                s
            })
            .collect();
        check_group(&lanes, &SummaryOptions::default());
        // One stage (its input the command now, no lag), some blowing up:
        // the end slope that reuses the next step's first slope.
        let lanes: Vec<Scenario> =
            [1.0, 2.5, 6.0, 9.0, 1.5, 12.0, 4.0, 20.0].map(map_run).into_iter().zip(30..).map(|(s, k)| noisy(s, k)).collect();
        check_group(&lanes, &SummaryOptions::default());
    }

    #[test]
    fn a_batch_packs_runs_of_one_structure_and_runs_the_rest_alone() {
        let mut runs: Vec<Scenario> = Vec::new();
        for k in 0..6 {
            runs.push(paper_lane(k % 4));
            runs.push(two_stages(1.0 + 2.0 * k as f64));
        }
        // Runs that run alone: a noisy one (a structure of its own: too few
        // to pack), one without a predictor (never packed), one of another
        // step.
        let mut noisy = paper_lane(0);
        noisy.noise = Some(crate::scenario::NoiseSpec { position: 1e-3, heading: 5e-3, seed: 7 });
        let mut none = paper_lane(1);
        none.predictor.kind = PredictorKind::None;
        let mut lone = paper_lane(2);
        lone.step = 0.005;
        runs.extend([noisy, none, lone]);
        // One stage packs too (the stability map's runs).
        runs.extend([2.0, 3.0, 4.0, 5.0].map(|g| {
            let mut one = paper_lane(3);
            (one.predictor.stages, one.predictor.gains) = (1, vec![[g; 3]]);
            one
        }));
        let valid: Vec<ValidScenario> = runs.iter().cloned().map(valid).collect();
        let p = plan(&valid);
        // Two structures of six runs each, in groups of up to LANES (a
        // group short of MIN_GROUP alone).
        let six: Vec<usize> = (0..6).step_by(LANES).map(|k| (6 - k).min(LANES)).filter(|&g| g >= MIN_GROUP).collect();
        assert_eq!(p.packed.iter().map(Vec::len).collect::<Vec<_>>(), [six.clone(), six.clone(), vec![4]].concat());
        assert_eq!(p.packed.last().unwrap(), &[15, 16, 17, 18]);
        let mut alone = p.alone.clone();
        alone.sort_unstable();
        assert!(alone.ends_with(&[12, 13, 14]) && alone.len() == 3 + 12 - 2 * six.iter().sum::<usize>());
        let opts = SummaryOptions::default();
        let batch = run_batch(&runs, &opts).unwrap();
        for (i, (s, b)) in valid.iter().zip(&batch).enumerate() {
            if alone.contains(&i) {
                assert!(same(b, &run_one(&runs[i], &opts).unwrap()), "run {i}");
            } else {
                assert!(same(b, &portable(s, &opts)), "run {i}");
            }
        }
        assert!(batch.iter().zip(&run_batch_valid(&valid, &opts).unwrap()).all(|(a, b)| same(a, b)));
    }

    #[test]
    fn packed_summaries_agree_with_single_runs_to_1e_12() {
        // A single run takes the SIMD lanes within one run where the CPU
        // has them (other roundings): the packed runs agree with it to
        // rounding, and in every verdict.
        let opts = SummaryOptions::default();
        let lanes: Vec<Scenario> = (0..4).map(paper_lane).chain([2.0, 9.0, 4.0, 14.0].map(two_stages)).collect();
        let batch = run_batch(&lanes, &opts).unwrap();
        for (s, b) in lanes.iter().zip(&batch) {
            let one = run_one(s, &opts).unwrap();
            // In m, rad, m/s and rad/s: absolute. (The trend, a ratio of
            // two errors near rounding, is not compared.)
            let close = |a: f64, b: f64| (a.is_nan() && b.is_nan()) || (a - b).abs() <= 1e-12;
            assert_eq!(b.diverged_at.is_some(), one.diverged_at.is_some());
            if let (Some(a), Some(o)) = (b.diverged_at, one.diverged_at) {
                // A growing run amplifies its roundings: the blow-up is
                // seen within two steps of the other's.
                assert!((a - o).abs() <= 2.0 * s.step + 1e-12, "{a} {o}");
                continue;
            }
            assert!(close(b.rms_position_error, one.rms_position_error), "{b:?}\n{one:?}");
            assert!(close(b.final_prediction_error, one.final_prediction_error), "{b:?}\n{one:?}");
            assert!(close(b.peak_linear_speed, one.peak_linear_speed) && close(b.peak_angular_speed, one.peak_angular_speed));
            assert_eq!(
                (b.converged, b.settling_time.is_some(), b.diverged_at.is_some()),
                (one.converged, one.settling_time.is_some(), one.diverged_at.is_some())
            );
        }
    }
}
