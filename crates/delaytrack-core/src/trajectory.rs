//! The recorded run: every grid row of a closed loop, as flat row-major
//! arrays (what the Python binding hands to numpy and the CSV writer prints).

use std::ops::ControlFlow;

use crate::control::TrackingLaw;
use crate::model::body_to_world;
use crate::reference::Reference;
use crate::sim::{Observer, Sample};

/// A run, one row per grid time. Every `Vec` holds `rows × width` numbers,
/// row-major; widths are given with each field.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trajectory {
    /// Number of chain stages `n` (0 for predictors without stages).
    pub stages: usize,
    /// Time, s (width 1).
    pub t: Vec<f64>,
    /// World pose `(x, y, θ)`, m, m, rad, θ continuous (width 3).
    pub pose: Vec<f64>,
    /// Body-frame state ξr (4) (width 3).
    pub body: Vec<f64>,
    /// Command `(v, ω)` computed at t, m/s and rad/s (width 2).
    pub command: Vec<f64>,
    /// The reference at t, `(xd, yd, θd)` with θd in (−π, π] (width 3).
    pub reference: Vec<f64>,
    /// Stage states ŵ1..ŵn, body frame (width `3·stages`).
    pub stage_states: Vec<f64>,
    /// The prediction the law used, ξ̂r(t + h) (width 3).
    pub prediction: Vec<f64>,
    /// The tracking error es(t) (34) of the true state against the reference
    /// at t, in the law's error definition (width 3).
    pub tracking_error: Vec<f64>,
}

impl Trajectory {
    /// An empty trajectory with room for `rows` rows of a run with `stages` stages.
    pub fn with_capacity(stages: usize, rows: usize) -> Self {
        Trajectory {
            stages,
            t: Vec::with_capacity(rows),
            pose: Vec::with_capacity(3 * rows),
            body: Vec::with_capacity(3 * rows),
            command: Vec::with_capacity(2 * rows),
            reference: Vec::with_capacity(3 * rows),
            stage_states: Vec::with_capacity(3 * stages * rows),
            prediction: Vec::with_capacity(3 * rows),
            tracking_error: Vec::with_capacity(3 * rows),
        }
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// True when no row was recorded.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Row `i` of a field of width `w`.
    pub fn row(field: &[f64], w: usize, i: usize) -> &[f64] {
        &field[i * w..(i + 1) * w]
    }
}

/// An [`Observer`] that fills a [`Trajectory`].
pub struct Recorder<'a, R> {
    pub trajectory: Trajectory,
    reference: &'a R,
    law: &'a TrackingLaw,
    /// Whether `reference` is the observed loop's own, so that the
    /// reference a [`Sample`] carries may be recorded as is.
    loop_reference: bool,
}

impl<'a, R: Reference> Recorder<'a, R> {
    /// A recorder with room for `rows` rows of a run with `stages` stages.
    pub fn new(reference: &'a R, law: &'a TrackingLaw, stages: usize, rows: usize) -> Self {
        let trajectory = Trajectory::with_capacity(stages, rows);
        Self { trajectory, reference, law, loop_reference: false }
    }

    /// A recorder for a loop driven by this same `reference`: rows that
    /// carry the loop's reference ([`Sample::reference`]) take it from
    /// there instead of evaluating it again.
    pub(crate) fn for_loop_reference(reference: &'a R, law: &'a TrackingLaw, stages: usize, rows: usize) -> Self {
        Self { loop_reference: true, ..Self::new(reference, law, stages, rows) }
    }
}

impl<R: Reference> Observer for Recorder<'_, R> {
    fn observe(&mut self, s: &Sample<'_>) -> ControlFlow<()> {
        let tr = &mut self.trajectory;
        let r = match s.reference {
            Some(r) if self.loop_reference => *r,
            _ => self.reference.at(s.t),
        };
        tr.t.push(s.t);
        tr.pose.extend_from_slice(&body_to_world(&s.body));
        tr.body.extend_from_slice(&s.body);
        tr.command.extend_from_slice(&s.command);
        tr.reference.extend_from_slice(&[r.x, r.y, r.theta]);
        // Three at a time: fixed-size copies, not a call to memmove per row.
        for stage in s.predictor_state[..3 * tr.stages].chunks_exact(3) {
            tr.stage_states.extend_from_slice(&[stage[0], stage[1], stage[2]]);
        }
        tr.prediction.extend_from_slice(&s.prediction);
        tr.tracking_error.extend_from_slice(&self.law.errors(&s.body, &r));
        ControlFlow::Continue(())
    }
}
