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

/// A field of a recorded run: one or more columns of a [`Table`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Field {
    /// Time, s (1 column).
    Time,
    /// World pose `(x, y, θ)`, m, m, rad, θ continuous (3).
    Pose,
    /// Command `(v, ω)` computed at t, m/s and rad/s (2).
    Command,
    /// The reference at t, `(xd, yd, θd)`, θd in (−π, π] (3).
    Reference,
    /// Stage states ŵ1..ŵn (10), body frame (3n).
    StageStates,
    /// The tracking error es(t) (34) (3).
    TrackingError,
    /// Body-frame state ξr (4) (3).
    Body,
    /// The prediction the law used, ξ̂r(t + h) (3).
    Prediction,
}

impl Field {
    /// Every field, in table order: the trajectory CSV's columns
    /// (docs/numerics.md, "The trajectory CSV") first, so that a table of
    /// every field starts with the CSV's table.
    pub const ALL: [Field; 8] = [
        Field::Time,
        Field::Pose,
        Field::Command,
        Field::Reference,
        Field::StageStates,
        Field::TrackingError,
        Field::Body,
        Field::Prediction,
    ];

    /// The field's name, as the Python package spells it (`"t"`, `"pose"`, …).
    pub fn name(self) -> &'static str {
        match self {
            Field::Time => "t",
            Field::Pose => "pose",
            Field::Command => "command",
            Field::Reference => "reference",
            Field::StageStates => "stage_states",
            Field::TrackingError => "tracking_error",
            Field::Body => "body",
            Field::Prediction => "prediction",
        }
    }

    /// The field named `name` ([`Field::name`]).
    pub fn parse(name: &str) -> Option<Field> {
        Field::ALL.into_iter().find(|f| f.name() == name)
    }

    /// Its number of columns in a run of `stages` stages.
    pub fn width(self, stages: usize) -> usize {
        match self {
            Field::Time => 1,
            Field::Command => 2,
            Field::StageStates => 3 * stages,
            _ => 3,
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// A run's chosen fields, one row per grid time, in one row-major buffer:
/// what `delaytrack.simulate(..., record=...)` hands to numpy whole, each
/// field a view of its columns.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Table {
    /// Number of chain stages `n` (0 for predictors without stages).
    pub stages: usize,
    /// The recorded fields in [`Field::ALL`]'s order, each with its first
    /// column.
    pub fields: Vec<(Field, usize)>,
    /// Numbers in a row (the sum of the fields' widths).
    pub width: usize,
    /// `rows × width` numbers, row-major.
    pub data: Vec<f64>,
}

impl Table {
    /// An empty table of `fields` (in any order, repeats ignored) for a run
    /// of `stages` stages, with room for `rows` rows.
    pub fn new(fields: &[Field], stages: usize, rows: usize) -> Self {
        let mut chosen = Vec::new();
        let mut width = 0;
        for f in Field::ALL.into_iter().filter(|f| fields.contains(f)) {
            chosen.push((f, width));
            width += f.width(stages);
        }
        Table { stages, fields: chosen, width, data: Vec::with_capacity(rows * width) }
    }

    /// Number of rows (0 for a table of no field).
    pub fn rows(&self) -> usize {
        self.data.len().checked_div(self.width).unwrap_or(0)
    }

    /// The first column and width of `field`, if recorded.
    pub fn columns(&self, field: Field) -> Option<(usize, usize)> {
        self.fields.iter().find(|(f, _)| *f == field).map(|&(f, at)| (at, f.width(self.stages)))
    }

    /// The chosen `fields` of a recorded trajectory (a copy).
    pub fn from_trajectory(tr: &Trajectory, fields: &[Field]) -> Self {
        let rows = tr.len();
        let mut table = Table::new(fields, tr.stages, rows);
        for i in 0..rows {
            for &(f, _) in &table.fields {
                let w = f.width(tr.stages);
                table.data.extend_from_slice(Trajectory::row(trajectory_field(tr, f), w, i));
            }
        }
        table
    }
}

/// The `Vec` of a [`Trajectory`] that holds `field`.
pub(crate) fn trajectory_field(tr: &Trajectory, field: Field) -> &[f64] {
    match field {
        Field::Time => &tr.t,
        Field::Pose => &tr.pose,
        Field::Command => &tr.command,
        Field::Reference => &tr.reference,
        Field::StageStates => &tr.stage_states,
        Field::TrackingError => &tr.tracking_error,
        Field::Body => &tr.body,
        Field::Prediction => &tr.prediction,
    }
}

/// An [`Observer`] that fills a [`Table`]: each row written in place, and
/// only what the chosen fields need computed (the world pose, the
/// reference, the tracking error).
pub struct TableRecorder<'a, R> {
    pub table: Table,
    /// Each field's first column, by [`Field::index`].
    at: [Option<usize>; 8],
    /// Whether every field is recorded.
    every_field: bool,
    reference: &'a R,
    law: &'a TrackingLaw,
}

impl<'a, R: Reference> TableRecorder<'a, R> {
    /// A recorder of `fields` for a loop driven by `reference` (whose rows
    /// carry it, [`Sample::reference`], from t = h on), room for `rows` rows.
    pub fn new(reference: &'a R, law: &'a TrackingLaw, fields: &[Field], stages: usize, rows: usize) -> Self {
        let table = Table::new(fields, stages, rows);
        let mut at = [None; 8];
        for &(f, column) in &table.fields {
            at[f.index()] = Some(column);
        }
        let every_field = table.fields.len() == Field::ALL.len();
        Self { table, at, every_field, reference, law }
    }
}

impl<R: Reference> Observer for TableRecorder<'_, R> {
    fn observe(&mut self, s: &Sample<'_>) -> ControlFlow<()> {
        let tb = &mut self.table;
        if tb.width == 0 {
            return ControlFlow::Continue(());
        }
        if self.every_field {
            // The default, in table order, each field appended whole.
            let r = match s.reference {
                Some(r) => *r,
                None => self.reference.at(s.t),
            };
            let d = &mut tb.data;
            d.push(s.t);
            d.extend_from_slice(&body_to_world(&s.body));
            d.extend_from_slice(&s.command);
            d.extend_from_slice(&[r.x, r.y, r.theta]);
            // Three at a time: fixed-size copies, not a call to memmove per row.
            for stage in s.predictor_state[..3 * tb.stages].chunks_exact(3) {
                d.extend_from_slice(&[stage[0], stage[1], stage[2]]);
            }
            d.extend_from_slice(&self.law.errors(&s.body, &r));
            d.extend_from_slice(&s.body);
            d.extend_from_slice(&s.prediction);
            return ControlFlow::Continue(());
        }
        let start = tb.data.len();
        tb.data.reserve(tb.width);
        // The row is written in place, not zeroed first: every column is
        // written below (the recorded fields tile the row, `Table::new`).
        let row = &mut tb.data.spare_capacity_mut()[..tb.width];
        let mut put = |field: Field, values: &[f64]| {
            if let Some(at) = self.at[field.index()] {
                for (slot, &v) in row[at..at + values.len()].iter_mut().zip(values) {
                    slot.write(v);
                }
            }
        };
        put(Field::Time, &[s.t]);
        put(Field::Body, &s.body);
        put(Field::Command, &s.command);
        put(Field::StageStates, &s.predictor_state[..3 * tb.stages]);
        put(Field::Prediction, &s.prediction);
        if self.at[Field::Pose.index()].is_some() {
            put(Field::Pose, &body_to_world(&s.body));
        }
        let (want_ref, want_err) = (self.at[Field::Reference.index()].is_some(), self.at[Field::TrackingError.index()].is_some());
        if want_ref || want_err {
            let r = match s.reference {
                Some(r) => *r,
                None => self.reference.at(s.t),
            };
            put(Field::Reference, &[r.x, r.y, r.theta]);
            if want_err {
                put(Field::TrackingError, &self.law.errors(&s.body, &r));
            }
        }
        // SAFETY: the `width` slots past the length were reserved above and
        // each written once: every recorded field is put, at its own
        // columns, and the fields' columns cover the row (`Table::new`).
        unsafe { tb.data.set_len(start + tb.width) };
        ControlFlow::Continue(())
    }
}
