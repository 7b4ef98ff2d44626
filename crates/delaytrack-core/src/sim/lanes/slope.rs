//! The last stage's slope under the law's command, the SIMD loop's critical
//! path.
//!
//! The last stage ŵn of the chain (10)–(12) is driven by the command being
//! computed, `u(t) = κ(ŵn(t), ξd(t + h))` (37), so each RK stage of a step
//! waits for the one before through the law: state → errors → `sin`/`cos`
//! of `e3` → command → slope → next state. [`LastStageLaw::slope`] takes an
//! RK stage's state as `base + a·k`, with `k` the slope just computed, and
//! for the paper's law ([`PaperLaw`]) forms the errors from the base state,
//! which is known early: `e = (ξd − base) − a·k`, one multiply–add after
//! `k`. And it folds the law into the heading's slope, `θ̇ = ω + inj3` with
//! `ω = A·sinc(e3) + B`, as `A·sinc(e3) + (B + inj3)`. The heading's path
//! from one RK stage to the next is then a multiply–add, the series of
//! `sin e3 / e3`, and a multiply–add. Every other case (robot-frame errors,
//! saturation) goes through [`TrackingLaw::command_with`] ([`AnyLaw`]).
//!
//! Both are the same law and right-hand side to rounding (tested).
//!
//! States and slopes are poses `[x, y, θ, ·]` in one register ([`F4`]; lane 3 unused),
//! which keeps the loop's many live values in few registers; the arithmetic
//! of one slope is in scalars, and a slope's heading component is handed
//! on as a scalar too, so that the heading's path never goes through a
//! register's lanes.

use super::F4;
use crate::control::TrackingLaw;
use crate::fastmath::{sin_cos_sinc_with, Fused};
use crate::model::{wrap_angle, Command, Pose};
use crate::reference::RefPoint;

/// A slope of the last stage: the pose `[ẋ, ẏ, θ̇, θ̇]`, and `θ̇` apart.
#[derive(Clone, Copy)]
pub(super) struct Slope {
    pub(super) rate: F4,
    pub(super) theta: f64,
}

impl Slope {
    /// From its three components.
    #[inline(always)]
    fn of(rate: &Pose) -> Self {
        Self { rate: F4::from_pose(rate), theta: rate[2] }
    }

    /// The zero slope: with `a = 0`, [`LastStageLaw::slope`] at the base
    /// state itself.
    #[inline(always)]
    pub(super) fn zero() -> Self {
        Self::of(&[0.0; 3])
    }
}

/// The law (37) and the last stage's right-hand side at one RK stage.
pub(super) trait LastStageLaw {
    /// At `t = base + a·k` against the law's target `r`, with `inj` the
    /// stage's injection `λn ⊙ (ŵ_{n−1} − ŵn(t − h̄))`: `(t, ŵ̇n(t), u)`,
    /// `u` the command the law gives at `t`.
    fn slope(&self, base: F4, a: f64, k: &Slope, r: &RefPoint, inj: F4) -> (F4, Slope, Command);

    /// The command the law gives at the state `w` against `r`.
    fn command(&self, w: F4, r: &RefPoint) -> Command;
}

/// `base + a·k`, fused.
#[inline(always)]
fn advance(base: F4, a: f64, k: &Slope) -> F4 {
    k.rate.mul_add(F4::splat(a), base)
}

/// The unicycle's coupling in the body frame (5) plus the injection:
/// `(u1 + u2 y, −u2 x, u2) + inj` at `t = (x, y, θ)`.
#[inline(always)]
fn coupled(t: &Pose, u: Command, inj: &Pose) -> Pose {
    [u[1].mul_add(t[1], u[0] + inj[0]), (-u[1]).mul_add(t[0], inj[1]), u[1] + inj[2]]
}

/// Any [`TrackingLaw`], through [`TrackingLaw::command_with`].
pub(super) struct AnyLaw<'a>(pub(super) &'a TrackingLaw);

impl LastStageLaw for AnyLaw<'_> {
    #[inline(always)]
    fn slope(&self, base: F4, a: f64, k: &Slope, r: &RefPoint, inj: F4) -> (F4, Slope, Command) {
        let t = advance(base, a, k);
        let tp = t.pose();
        let u = self.0.command_with::<Fused>(&tp, r);
        (t, Slope::of(&coupled(&tp, u, &inj.pose())), u)
    }

    #[inline(always)]
    fn command(&self, w: F4, r: &RefPoint) -> Command {
        self.0.command_with::<Fused>(&w.pose(), r)
    }
}

/// The law with the paper's errors (34) and no saturation, its errors formed
/// from the base state (see the module's documentation).
pub(super) struct PaperLaw {
    /// `k = (k1, k2, k3)` of (37).
    pub(super) gains: [f64; 3],
}

impl PaperLaw {
    /// `Some` for a law with the paper's errors and no limits.
    pub(super) fn of(law: &TrackingLaw) -> Option<Self> {
        (law.error == crate::control::ErrorDefinition::Paper && law.limits == crate::control::CommandLimits::NONE)
            .then_some(Self { gains: law.gains })
    }
}

impl LastStageLaw for PaperLaw {
    #[inline(always)]
    fn slope(&self, base: F4, a: f64, k: &Slope, r: &RefPoint, inj: F4) -> (F4, Slope, Command) {
        let t = advance(base, a, k);
        let (b, kp, inj, tp) = (base.pose(), k.rate.pose(), inj.pose(), t.pose());
        // (34) at t: (xrd − x, yrd − y, θd − θ), each the base's error (known
        // before k is) less a·k.
        let e1 = (-a).mul_add(kp[0], r.body_x - b[0]);
        let e2 = (-a).mul_add(kp[1], r.body_y - b[1]);
        let e3 = wrap_angle((-a).mul_add(k.theta, r.theta - b[2]));
        let (_, cos_e3, sinc_e3) = sin_cos_sinc_with::<Fused>(e3);
        let [k1, k2, k3] = self.gains;
        // (37): v = vd cos e3 + k1 e1, ω = A sinc e3 + B.
        let (big_a, big_b) = (k2 * r.v * e2, k3.mul_add(e3, r.omega));
        let u = [r.v.mul_add(cos_e3, k1 * e1), big_a.mul_add(sinc_e3, big_b)];
        let mut rate = coupled(&tp, u, &inj);
        // θ̇ = ω + inj3 without waiting for ω.
        rate[2] = big_a.mul_add(sinc_e3, big_b + inj[2]);
        (t, Slope::of(&rate), u)
    }

    #[inline(always)]
    fn command(&self, w: F4, r: &RefPoint) -> Command {
        self.slope(w, 0.0, &Slope::zero(), r, F4::splat(0.0)).2
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{CommandLimits, ErrorDefinition};
    use crate::reference::{Lemniscate, Reference};

    #[test]
    fn the_paper_law_fused_is_the_law_to_rounding() {
        if !crate::cpu::has_avx2_fma() {
            eprintln!("this CPU has no AVX2/FMA: the lanes' laws are not run here");
            return;
        }
        // SAFETY: the CPU has AVX2 and FMA (just checked).
        unsafe { compare_laws() }
    }

    #[target_feature(enable = "avx2,fma")]
    unsafe fn compare_laws() {
        let law = TrackingLaw::new([1.0, 5.0, 2.0], ErrorDefinition::Paper, CommandLimits::NONE).unwrap();
        let paper = PaperLaw::of(&law).expect("the paper's law");
        assert!(PaperLaw::of(&TrackingLaw { error: ErrorDefinition::RobotFrame, ..law }).is_none());
        assert!(PaperLaw::of(&TrackingLaw { limits: CommandLimits { linear: 0.3, angular: 1.0 }, ..law }).is_none());
        // States about the path, with small and large heading errors (the
        // series and the kernels), one heading a turn off the reference's.
        let mut worst = 0.0f64;
        for i in 0..2000 {
            let s = i as f64;
            let r = Lemniscate::PAPER.at(0.03 * s);
            let base = [
                r.body_x + 0.3 * (0.7 * s).sin(),
                r.body_y - 0.2 * (1.3 * s).cos(),
                r.theta + 1.5 * (0.11 * s).sin() + if i % 7 == 0 { std::f64::consts::TAU } else { 0.0 },
            ];
            let k = [0.4 * (0.9 * s).cos(), -0.3 * (0.5 * s).sin(), 2.0 * (0.2 * s).cos()];
            let inj = [0.1 * (0.3 * s).sin(), -0.05, 0.2 * (0.7 * s).cos()];
            let a = [0.0, 5e-4, 1e-3, 1e-3 / 6.0][i % 4];
            let (base, k, inj) = (F4::from_pose(&base), Slope::of(&k), F4::from_pose(&inj));
            let (tp, rp, up) = paper.slope(base, a, &k, &r, inj);
            let (ta, ra, ua) = AnyLaw(&law).slope(base, a, &k, &r, inj);
            assert_eq!(tp.to_array(), ta.to_array());
            assert_eq!((rp.theta, ra.theta), (rp.rate.pose()[2], ra.rate.pose()[2]));
            assert_eq!((rp.rate.to_array()[3], ra.rate.to_array()[3]), (rp.theta, ra.theta));
            // The unfused law, from t as the portable integrator forms it.
            let u = law.command(&ta.pose(), &r);
            for (x, y) in rp.rate.pose().iter().zip(&ra.rate.pose()).chain(up.iter().zip(&ua)).chain(up.iter().zip(&u)) {
                worst = worst.max((x - y).abs() / y.abs().max(1.0));
            }
            assert_eq!(paper.command(base, &r), paper.slope(base, 0.0, &k, &r, inj).2);
        }
        assert!(worst < 1e-14, "{worst}");
    }
}
