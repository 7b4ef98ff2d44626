//! What the timing examples share.
use std::ops::ControlFlow;

use delaytrack_core::sim::{Observer, Sample};

/// An observer that keeps only the last row's x: the loop's rows are
/// handed over and dropped, so that a timing sees the integrator alone.
pub struct Last(pub f64);

impl Observer for Last {
    fn observe(&mut self, s: &Sample<'_>) -> ControlFlow<()> {
        self.0 = s.body[0];
        ControlFlow::Continue(())
    }
}
