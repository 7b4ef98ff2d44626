//! One reference handed over to another: how a tracker takes a new path
//! while it runs without a jump in its command (docs/numerics.md,
//! "Changing the path").
//!
//! From `start` over `length` seconds the position moves from the old
//! path's to the new one's by the smooth step
//! `β(u) = 35u⁴ − 84u⁵ + 70u⁶ − 20u⁷` (zero first three derivatives at both
//! ends): `p = p_old + β (p_new − p_old)`, differentiated by the product
//! rule, so the blend is C³ like its parts, and the flatness map (35)
//! gives its heading and inputs.

use super::{RefPoint, Reference, ReferenceSpec};

/// The old reference until `start`, the new one after `start + length`.
#[derive(Debug, Clone, PartialEq)]
pub struct Joined {
    pub old: ReferenceSpec,
    pub new: ReferenceSpec,
    /// When the hand-over begins, s.
    pub start: f64,
    /// How long it takes, s (> 0).
    pub length: f64,
}

impl Joined {
    /// `β, β̇, β̈` at `t`.
    #[inline]
    fn weight(&self, t: f64) -> (f64, f64, f64) {
        let u = (t - self.start) / self.length;
        let l = self.length;
        let u2 = u * u;
        let u3 = u2 * u;
        let b = u2 * u2 * (35.0 + u * (-84.0 + u * (70.0 - 20.0 * u)));
        let db = u3 * (140.0 + u * (-420.0 + u * (420.0 - 140.0 * u))) / l;
        let ddb = u2 * (420.0 + u * (-1680.0 + u * (2100.0 - 840.0 * u))) / (l * l);
        (b, db, ddb)
    }
}

impl Reference for Joined {
    fn at(&self, t: f64) -> RefPoint {
        if t <= self.start {
            self.old.at(t)
        } else if t >= self.start + self.length {
            self.new.at(t)
        } else {
            let j = self.jet(t);
            let p = RefPoint::from_jet([j[0], j[1], j[2], [0.0; 2]]);
            if !(self.old.headed() || self.new.headed()) {
                return p;
            }
            // Samples with headings in the blend: their headings blended too
            // say the direction (a backing follower's reference backs on).
            let (a, b) = (self.old.at(t), self.new.at(t));
            let (w, dw, _) = self.weight(t);
            let turn = crate::model::wrap_angle(b.theta - a.theta);
            super::samples::toward(p, a.theta + w * turn, a.omega + w * (b.omega - a.omega) + dw * turn)
        }
    }

    fn jet(&self, t: f64) -> [[f64; 2]; 3] {
        if t <= self.start {
            return self.old.jet(t);
        }
        if t >= self.start + self.length {
            return self.new.jet(t);
        }
        let (a, b) = (self.old.jet(t), self.new.jet(t));
        let (w, dw, ddw) = self.weight(t);
        let mut out = [[0.0; 2]; 3];
        for k in 0..2 {
            let d = [b[0][k] - a[0][k], b[1][k] - a[1][k], b[2][k] - a[2][k]];
            out[0][k] = a[0][k] + w * d[0];
            out[1][k] = a[1][k] + w * d[1] + dw * d[0];
            out[2][k] = a[2][k] + w * d[2] + 2.0 * dw * d[1] + ddw * d[0];
        }
        out
    }
}
