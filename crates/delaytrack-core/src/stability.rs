//! Delay bounds of the sub-predictor chain (§III-D): how large may each
//! stage's delay `h̄ = h/n` be, and so how many stages `n` does a delay `h`
//! need.
//!
//! Three bounds for one stage with gains `(λj1, λj2, λj3)`, `λj = max(λj1, λj2)`:
//!
//! * [`corollary1_hbar_max`], Corollary 1 (31):
//!   `h̄ < min{1/(λj e), π/(2 λj3)}`.
//! * [`theorem1_hbar_max`], Theorem 1 (24):
//!   `h̄ < min{(1/α) ln(√(ε(η − ε)) / (λj p̄)), π/(2 λj3)}` with
//!   `p̄ = sup_{t>t0} ‖P(t) + βI‖`, `P(t)` the solution of Lemma 2's (18)
//!   (integrated here numerically, [`lemma2_extremes`], for the reference's
//!   `ω(t)`), maximised over `α, β, ε, η > 0` with `2αβ > η > ε`.
//! * [`scalar_hbar_max`], the exact delay margin of the decoupled channels
//!   `ė = −λ e(t − h̄)` (23b), and of (23a) when `ω = 0`: `λ h̄ < π/2`, so
//!   `h̄ < π/(2 max(λj1, λj2, λj3))`. With a constant `ω` the 2-D channel
//!   (23a) (λj1 = λj2 = λ) is `ė = −iω e − λ e(t − h̄)` in complex form,
//!   whose margin is `(λ + |ω|) h̄ < π/2` ([`frozen_omega_hbar_max`]).
//!
//! **What the numbers say.** With `P(t0) = 0`, (22) keeps `z2 = z3 = 0` for
//! any `ω`, so `P(t) = z1(t) I`, `z1(t) = −η/(2α) (1 − e^{−2αt})`, and
//! `p̄ = β` (attained at `t0`). The first term of (24) is then at most
//! `(1/α) ln(α/λj)` (at `ε = η/2`, `β → η/(2α)`), whose maximum over `α`
//! is `1/(λj e)` at `α = λj e`: Corollary 1 is the supremum of Theorem 1
//! over its free parameters, and the search in [`theorem1_hbar_max`] finds
//! it numerically. Against the exact scalar margin `π/(2λ)`, both are
//! conservative by the factor `πe/2 ≈ 4.27`. (`λ h̄ = 1/e` is, incidentally,
//! where `s + λ e^{−s h̄} = 0` has its real double root `s = −1/h̄`: the
//! delay of fastest decay, not of lost stability.)

use std::f64::consts::{E, FRAC_PI_2};

use crate::error::ConfigError;
use crate::reference::{Reference, ReferenceSpec};
use crate::rules::{positive, positive_entries};

/// One stage's gains `(λj1, λj2, λj3)`, 1/s.
pub type StageGains = [f64; 3];

fn check_gains(gains: &StageGains) -> Result<(), ConfigError> {
    positive_entries("predictor.gains", gains)
}

/// `λj = max(λj1, λj2) = ‖Λj‖`, the gain of the 2-D channel (23a).
#[inline]
pub fn lambda_j(gains: &StageGains) -> f64 {
    gains[0].max(gains[1])
}

/// The bound of (23b), `π/(2 λj3)` (30), s.
#[inline]
pub fn heading_hbar_max(gains: &StageGains) -> f64 {
    FRAC_PI_2 / gains[2]
}

/// Corollary 1 (31): `h̄max = min{1/(λj e), π/(2 λj3)}`, s.
///
/// The paper's λ = (4, 4, 4) gives `1/(4e) = 0.0920 s` (its "0.092 s").
pub fn corollary1_hbar_max(gains: &StageGains) -> Result<f64, ConfigError> {
    check_gains(gains)?;
    Ok((1.0 / (lambda_j(gains) * E)).min(heading_hbar_max(gains)))
}

/// The exact margin of the decoupled scalar channels `ė = −λji e(t − h̄)`:
/// `h̄ < π/(2 max_i λji)`, s. It is (23a)–(23b)'s own margin when `ω = 0`,
/// the limit the paper's sufficient conditions approach.
pub fn scalar_hbar_max(gains: &StageGains) -> Result<f64, ConfigError> {
    check_gains(gains)?;
    Ok(FRAC_PI_2 / gains[0].max(gains[1]).max(gains[2]))
}

/// The margin of (23) with `ω` frozen at `omega` (rad/s): `h̄ < π/(2(λj + |ω|))`
/// for the 2-D channel, `π/(2 λj3)` for the heading, whichever is smaller, s.
///
/// Exact for `λj1 = λj2` and constant `ω` (the characteristic equation
/// `s + iω + λ e^{−s h̄} = 0` first reaches the imaginary axis at
/// `(λ + |ω|) h̄ = π/2`); with `λj1 ≠ λj2` it uses `λj = max(λj1, λj2)` and
/// is an estimate.
pub fn frozen_omega_hbar_max(gains: &StageGains, omega: f64) -> Result<f64, ConfigError> {
    check_gains(gains)?;
    if !omega.is_finite() {
        return Err(ConfigError::new("omega", format!("{omega} is not a finite number")));
    }
    Ok((FRAC_PI_2 / (lambda_j(gains) + omega.abs())).min(heading_hbar_max(gains)))
}

/// The least number of stages `n ≥ 1` with `h/n < hbar_max` (strictly).
pub fn min_stages(delay: f64, hbar_max: f64) -> Result<usize, ConfigError> {
    positive("delay", delay)?;
    positive("hbar_max", hbar_max)?;
    let guess = (delay / hbar_max).floor();
    if guess >= 1e12 {
        return Err(ConfigError::new("delay", format!("{delay} s needs more than 10^12 stages of {hbar_max} s")));
    }
    let mut n = guess as usize + 1;
    // Settle rounding in the division either way.
    while n > 1 && delay / ((n - 1) as f64) < hbar_max {
        n -= 1;
    }
    while delay / (n as f64) >= hbar_max {
        n += 1;
    }
    Ok(n)
}

/// The eigenvalue extremes of Lemma 2's `P(t)` over `[t0, t0 + T]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lemma2Extremes {
    /// `sup_t μmax(P(t))`.
    pub max_eigenvalue: f64,
    /// `inf_t μmin(P(t))`.
    pub min_eigenvalue: f64,
    /// `(p1, p2, p3)` at the end of the horizon.
    pub last: [f64; 3],
    /// The horizon actually integrated, s.
    pub horizon: f64,
}

impl Lemma2Extremes {
    /// `p̄ = sup_t ‖P(t) + βI‖` (spectral norm). `|μ + β|` is convex in `μ`,
    /// so the supremum over every eigenvalue at every time is taken at one
    /// of the two extremes.
    pub fn p_bar(&self, beta: f64) -> f64 {
        (self.max_eigenvalue + beta).abs().max((self.min_eigenvalue + beta).abs())
    }
}

/// Integrates Lemma 2's (18) in the coordinates (19),
/// `ṗ = A*(t) p + η̄` with `p = (p1, p2, p3)`, `P = [[p1, p2], [p2, p3]]`,
///
/// ```text
///        ⎡ −2α   2ω    0  ⎤          ⎡ η ⎤
/// A*  =  ⎢ −ω   −2α    ω  ⎥,  η̄ = − ⎢ 0 ⎥,
///        ⎣  0   −2ω  −2α  ⎦          ⎣ η ⎦
/// ```
///
/// from `p(t0) = p0` with `ω = omega(t)`, by RK4, and returns the extremes
/// of `P`'s eigenvalues over `[t0, t0 + horizon]`.
///
/// The solution is a transient decaying as `e^{−2α(t − t0)}` plus the
/// particular solution `P = −η/(2α) I`, which (22) shows is the same for
/// every `ω`. So the integration stops once the transient is below
/// `e^{−40}` of its start (`t − t0 = 20/α`) when that comes before the end
/// of `horizon`; later times cannot change the extremes.
///
/// (The paper's closed form writes the `z2, z3` rotation as
/// `cos(2ω*(t))`; for a time-varying ω the angle is `2∫ω`. The numerical
/// solution needs neither.)
///
/// `alpha` and `horizon` must be finite and > 0, and the integration at
/// most [`LEMMA2_MAX_STEPS`] steps long; otherwise a [`ConfigError`] naming
/// them.
pub fn lemma2_extremes<W: Fn(f64) -> f64>(
    omega: &W,
    t0: f64,
    alpha: f64,
    eta: f64,
    p0: [f64; 3],
    horizon: f64,
) -> Result<Lemma2Extremes, ConfigError> {
    let (steps, span) = lemma2_grid(alpha, horizon)?;
    let dt = span / steps as f64;
    let rates = |w: f64, p: &[f64; 3]| -> [f64; 3] {
        [-2.0 * alpha * p[0] + 2.0 * w * p[1] - eta, -w * p[0] - 2.0 * alpha * p[1] + w * p[2], -2.0 * w * p[1] - 2.0 * alpha * p[2] - eta]
    };
    let eig = |p: &[f64; 3]| {
        let m = 0.5 * (p[0] + p[2]);
        let r = (0.25 * (p[0] - p[2]).powi(2) + p[1] * p[1]).sqrt();
        (m + r, m - r)
    };
    let mut p = p0;
    let (mut hi, mut lo) = eig(&p);
    let mut w_start = omega(t0);
    for i in 0..steps {
        let t = t0 + i as f64 * dt;
        let (w_mid, w_end) = (omega(t + 0.5 * dt), omega(t + dt));
        let k1 = rates(w_start, &p);
        let a: [f64; 3] = std::array::from_fn(|k| p[k] + 0.5 * dt * k1[k]);
        let k2 = rates(w_mid, &a);
        let b: [f64; 3] = std::array::from_fn(|k| p[k] + 0.5 * dt * k2[k]);
        let k3 = rates(w_mid, &b);
        let c: [f64; 3] = std::array::from_fn(|k| p[k] + dt * k3[k]);
        let k4 = rates(w_end, &c);
        for k in 0..3 {
            p[k] += dt / 6.0 * (k1[k] + 2.0 * (k2[k] + k3[k]) + k4[k]);
        }
        let (h, l) = eig(&p);
        hi = hi.max(h);
        lo = lo.min(l);
        w_start = w_end;
    }
    Ok(Lemma2Extremes { max_eigenvalue: hi, min_eigenvalue: lo, last: p, horizon: span })
}

/// The most RK4 steps one integration of (18) takes: 10⁷ (a second or so).
/// A small α over a long horizon would otherwise run for hours.
pub const LEMMA2_MAX_STEPS: usize = 10_000_000;

/// [`lemma2_extremes`]'s grid for `alpha` over `horizon`: (steps, span).
/// The span stops once the transient is below `e^{−40}` of its start
/// (`20/α`); the step resolves both the decay (2α Δ ≤ 0.05: RK4's
/// relative error stays below 1e-7) and the reference (Δ ≤ 50 ms against
/// a 40 s lap).
fn lemma2_grid(alpha: f64, horizon: f64) -> Result<(usize, f64), ConfigError> {
    positive("alpha", alpha)?;
    positive("horizon", horizon)?;
    let span = horizon.min(20.0 / alpha);
    let steps = (span / (0.025 / alpha).min(0.05)).ceil();
    if steps > LEMMA2_MAX_STEPS as f64 {
        return Err(ConfigError::new(
            "horizon",
            format!(
                "{horizon:e} s with α = {alpha:e} 1/s is {steps:.3e} steps of (18), more than {LEMMA2_MAX_STEPS:.0e}: shorten the horizon"
            ),
        ));
    }
    Ok(((steps as usize).max(1), span))
}

/// The first term of (24), `(1/α) ln(√(ε(η − ε)) / (λj p̄))`, s; `None`
/// where the parameters break `2αβ > η > ε > 0` or `p̄ ≤ 0`. A negative
/// value means the theorem admits no delay at these parameters.
pub fn theorem1_first_term(alpha: f64, beta: f64, epsilon: f64, eta: f64, lambda_j: f64, p_bar: f64) -> Option<f64> {
    let ok = alpha > 0.0 && beta > 0.0 && epsilon > 0.0 && eta > epsilon && 2.0 * alpha * beta > eta && p_bar > 0.0 && lambda_j > 0.0;
    ok.then(|| ((epsilon * (eta - epsilon)).sqrt() / (lambda_j * p_bar)).ln() / alpha)
}

/// The largest `h̄` Theorem 1 admits for one stage, and where the search
/// found it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Theorem1Bound {
    /// `min{first term, π/(2λj3)}` at the best parameters, s (0 when no
    /// parameters admit a positive delay).
    pub hbar_max: f64,
    /// The first term of (24) at the best parameters, s.
    pub first_term: f64,
    /// `π/(2 λj3)`, s.
    pub heading_term: f64,
    /// The best parameters found (η is fixed at 1: (24) is invariant to
    /// scaling β, ε and η together, since P is linear in η).
    pub alpha: f64,
    pub beta: f64,
    pub epsilon: f64,
    pub eta: f64,
    /// `p̄ = sup ‖P(t) + βI‖` at the best parameters.
    pub p_bar: f64,
    /// Evaluations of the first term made by the search.
    pub evaluations: usize,
}

/// Golden-section iterations per search: brackets shrink by 0.618⁴⁰ ≈ 4e-9.
const GOLDEN_ITERS: usize = 40;

/// Maximises `f` on `[a, b]` by golden-section search (`iters` shrinks
/// the bracket by `0.618^iters`); returns `(x, f(x))` of the best point seen.
fn golden_max<F: FnMut(f64) -> f64>(mut f: F, mut a: f64, mut b: f64, iters: usize) -> (f64, f64) {
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let mut c = b - g * (b - a);
    let mut d = a + g * (b - a);
    let (mut fc, mut fd) = (f(c), f(d));
    let mut best = if fc >= fd { (c, fc) } else { (d, fd) };
    for _ in 0..iters {
        if fc >= fd {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = f(c);
            if fc > best.1 {
                best = (c, fc);
            }
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = f(d);
            if fd > best.1 {
                best = (d, fd);
            }
        }
    }
    best
}

/// Theorem 1 (24) for one stage: the largest `h̄` it admits, over a
/// numerical search of `α, β, ε` (η = 1) with `P(t)` from Lemma 2
/// integrated for `ω*(t) = omega(t)` over `[0, horizon]` from `P(t0) = 0`.
///
/// Search: `α` on a log grid over `λj·[10⁻², 10³]` (41 points), refined by
/// golden-section in `ln α` between the best point's neighbours; for each
/// `α`, `β = η/(2α)(1 + s)` by golden-section in `ln s ∈ [ln 10⁻¹⁰, ln 10⁴]`
/// (the constraint `2αβ > η` is `s > 0`), and `ε = η/2`, where
/// `√(ε(η − ε))` and with it the first term of (24) is largest. The search
/// takes `p̄ = β`, exact along `P` from `P(t0) = 0` (module docs); the bound
/// at its best point takes `p̄` from (18) integrated for `omega` (the same
/// number, tested). The result is at most the supremum, which (module
/// docs) is Corollary 1's `1/(λj e)`.
///
/// **Why `P(t0) = 0`.** Lemma 2 only asks for *a* symmetric solution of (18).
/// The stationary one, `P ≡ −η/(2α) I`, gives `p̄ = β − η/(2α)`, which
/// tends to 0 as `β → η/(2α)`, so the first term of (24) would grow
/// without bound and the theorem would admit every delay — which the
/// scalar margin `π/(2λ)` shows is false. The theorem is therefore
/// evaluated with `p̄` taken along the solution that starts at
/// `P(t0) = 0`, the reading under which its supremum is Corollary 1.
///
/// (A caution on the proof, not on the arithmetic: by (18),
/// `AᵀP + PA + Ṗ = −2αP − ηI`, so `V̇1` holds `−2α ēᵀPē` besides
/// `−η‖ē‖²`, and (28) leaves it out. Along the solution from `P(t0) = 0`,
/// `P = z1 I` with `z1 ≤ 0`, so that term is `≥ 0` and grows to cancel
/// `−η‖ē‖²`. (24) is computed here as the paper states it; that it is
/// sufficient for this loop is what the simulated map checks: every run
/// below Corollary 1's bound converges.)
pub fn theorem1_hbar_max<W: Fn(f64) -> f64>(gains: &StageGains, omega: &W, horizon: f64) -> Result<Theorem1Bound, ConfigError> {
    check_gains(gains)?;
    positive("horizon", horizon)?;
    let lam = lambda_j(gains);
    let heading = heading_hbar_max(gains);
    let eta = 1.0;
    let evaluations = std::cell::Cell::new(0usize);
    // ε ∈ (0, η) for one (α, β, p̄): (ε, first term). ε enters (24) only
    // through √(ε(η − ε)), largest at ε = η/2, whatever α, β and p̄.
    let best_eps = |alpha: f64, beta: f64, p_bar: f64| {
        evaluations.set(evaluations.get() + 1);
        let eps = 0.5 * eta;
        (eps, theorem1_first_term(alpha, beta, eps, eta, lam, p_bar).unwrap_or(f64::NEG_INFINITY))
    };
    // For one α: (best first term, β, ε), with p̄ = β. Along P from
    // P(t0) = 0, P = z1 I with −η/(2α) < z1 ≤ 0 for any ω (module docs), so
    // ‖P + βI‖ peaks at t0 at exactly β: the search needs no integration of
    // (18), and its best point is then evaluated with P integrated.
    let at_alpha = |alpha: f64| -> (f64, f64, f64) {
        let beta_of = |ls: f64| eta / (2.0 * alpha) * (1.0 + ls.exp());
        let (ls, _) = golden_max(|ls| best_eps(alpha, beta_of(ls), beta_of(ls)).1, (1e-10f64).ln(), (1e4f64).ln(), GOLDEN_ITERS);
        let beta = beta_of(ls);
        let (eps, v) = best_eps(alpha, beta, beta);
        (v, beta, eps)
    };
    let grid: Vec<f64> = (0..41).map(|i| lam.ln() + (-2.0 + 5.0 * i as f64 / 40.0) * std::f64::consts::LN_10).collect();
    let values: Vec<f64> = grid.iter().map(|&la| at_alpha(la.exp()).0).collect();
    let k = (0..values.len()).fold(0, |b, i| if values[i] > values[b] { i } else { b });
    let (lo, hi) = (grid[k.saturating_sub(1)], grid[(k + 1).min(grid.len() - 1)]);
    // 25 steps leave ln α within 3e-5 of the optimum, where the bound is
    // flat to ~1e-9 relative.
    let (la, _) = golden_max(|la| at_alpha(la.exp()).0, lo, hi, 25);
    let la = if at_alpha(la.exp()).0 >= values[k] { la } else { grid[k] };
    let alpha = la.exp();
    let (_, beta, _) = at_alpha(alpha);
    // The bound at the best (α, β), p̄ from (18) integrated for ω(t).
    let p_bar = lemma2_extremes(omega, 0.0, alpha, eta, [0.0; 3], horizon)?.p_bar(beta);
    let (epsilon, first) = best_eps(alpha, beta, p_bar);
    Ok(Theorem1Bound {
        hbar_max: first.min(heading).max(0.0),
        first_term: first,
        heading_term: heading,
        alpha,
        beta,
        epsilon,
        eta,
        p_bar,
        evaluations: evaluations.get(),
    })
}

/// `ωd(t)` of a scenario's reference (rad/s), without the heading and
/// speed [`Reference::at`] also derives: the Lemma 2 integration calls it
/// thousands of times per `α`.
pub fn reference_omega(reference: &ReferenceSpec) -> impl Fn(f64) -> f64 + Sync + '_ {
    move |t: f64| match reference {
        ReferenceSpec::Lemniscate(l) => {
            let (s1, c1) = crate::fastmath::sin_cos(l.p * t);
            let (s2, c2) = (2.0 * s1 * c1, c1 * c1 - s1 * s1);
            let p = l.p;
            let (dx, dy) = (-l.a * p * s1, 2.0 * l.b * p * c2);
            let (ddx, ddy) = (-l.a * p * p * c1, -4.0 * l.b * p * p * s2);
            let speed_sq = dx * dx + dy * dy;
            if speed_sq == 0.0 {
                0.0
            } else {
                (dx * ddy - dy * ddx) / speed_sq
            }
        }
        ReferenceSpec::Circle(c) => c.rate,
        other => other.at(t).omega,
    }
}

/// The natural horizon for Lemma 2's `P(t)` (s): one lap of a reference
/// that repeats, the time until it comes to rest for one that ends
/// ([`ReferenceSpec::horizon`]).
pub fn reference_period(reference: &ReferenceSpec) -> f64 {
    reference.horizon()
}

/// [`theorem1_hbar_max`] for many gain triples on rayon's pool, in order,
/// with `ω*(t) = ωd(t)` of `reference` over `[0, horizon]`.
pub fn theorem1_hbar_max_many(gains: &[StageGains], reference: &ReferenceSpec, horizon: f64) -> Result<Vec<Theorem1Bound>, ConfigError> {
    use rayon::prelude::*;
    let omega = reference_omega(reference);
    gains.par_iter().map(|g| theorem1_hbar_max(g, &omega, horizon)).collect()
}

/// The largest `|ωd(t)|` of a reference over `[0, horizon]`, sampled every
/// `horizon/4000` s (rad/s).
pub fn max_abs_omega<R: Reference>(reference: &R, horizon: f64) -> f64 {
    (0..=4000).map(|i| reference.at(horizon * i as f64 / 4000.0).omega.abs()).fold(0.0, f64::max)
}

/// Every bound for one gain triple (the same for every stage) and a delay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DesignBounds {
    /// The input delay h, s.
    pub delay: f64,
    pub gains: StageGains,
    /// `λj = max(λj1, λj2)`.
    pub lambda_j: f64,
    /// Corollary 1 (31), s.
    pub hbar_max_corollary1: f64,
    /// Theorem 1 (24) by numerical search, s.
    pub hbar_max_theorem1: f64,
    pub theorem1: Theorem1Bound,
    /// The exact scalar margin `π/(2 max λji)`, s.
    pub hbar_max_scalar: f64,
    /// The frozen-ω margin at the reference's largest `|ωd|`, s.
    pub hbar_max_frozen_omega: f64,
    /// The reference's largest `|ωd|` over the horizon, rad/s.
    pub omega_max: f64,
    /// The least n with `h/n < h̄max` for each bound.
    pub n_min: usize,
    pub n_min_theorem1: usize,
    pub n_min_scalar: usize,
    pub n_min_frozen_omega: usize,
}

/// Computes every bound for delay `h`, one gain triple for all stages and
/// the reference whose `ωd(t)` drives Lemma 2 over `[0, horizon]` (one lap,
/// [`reference_period`], is the natural choice).
pub fn design_bounds(delay: f64, gains: &StageGains, reference: &ReferenceSpec, horizon: f64) -> Result<DesignBounds, ConfigError> {
    positive("delay", delay)?;
    check_gains(gains)?;
    positive("horizon", horizon)?;
    let omega = reference_omega(reference);
    let c1 = corollary1_hbar_max(gains)?;
    let t1 = theorem1_hbar_max(gains, &omega, horizon)?;
    let sc = scalar_hbar_max(gains)?;
    let omega_max = max_abs_omega(reference, horizon);
    let fo = frozen_omega_hbar_max(gains, omega_max)?;
    let n_of = |b: f64| {
        if b > 0.0 {
            min_stages(delay, b)
        } else {
            Err(ConfigError::new("predictor.gains", "Theorem 1 admits no delay for these gains"))
        }
    };
    Ok(DesignBounds {
        delay,
        gains: *gains,
        lambda_j: lambda_j(gains),
        hbar_max_corollary1: c1,
        hbar_max_theorem1: t1.hbar_max,
        theorem1: t1,
        hbar_max_scalar: sc,
        hbar_max_frozen_omega: fo,
        omega_max,
        n_min: min_stages(delay, c1)?,
        n_min_theorem1: n_of(t1.hbar_max)?,
        n_min_scalar: min_stages(delay, sc)?,
        n_min_frozen_omega: min_stages(delay, fo)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::Lemniscate;
    use std::f64::consts::PI;

    fn lemniscate_omega(t: f64) -> f64 {
        Lemniscate::PAPER.at(t).omega
    }

    #[test]
    fn corollary1_paper_value() {
        // The paper (§V): λ = 4 gives h̄max = 0.092 s; 1/(4e) = 0.09196986…
        let b = corollary1_hbar_max(&[4.0, 4.0, 4.0]).unwrap();
        assert!((b - 0.091_969_860_292_860_58).abs() < 1e-15, "{b}");
        assert_eq!((b * 1e4).round() / 1e4, 0.0920);
        // The heading term wins when λ3 is large: π/(2·40) = 0.03927 < 1/(4e).
        let b = corollary1_hbar_max(&[4.0, 1.0, 40.0]).unwrap();
        assert!((b - PI / 80.0).abs() < 1e-15);
        // λj is the larger of λj1, λj2.
        assert_eq!(corollary1_hbar_max(&[1.0, 4.0, 1.0]).unwrap(), 1.0 / (4.0 * E));
    }

    #[test]
    fn n_min_by_hand() {
        // λ = 0.6: h̄max = 1/(0.6e) = 0.61313 s; h = 1.7: 1.7/2 = 0.85 ≥ 0.613,
        // 1.7/3 = 0.567 < 0.613 → n = 3.
        let hb = corollary1_hbar_max(&[0.6, 0.6, 0.6]).unwrap();
        assert_eq!(min_stages(1.7, hb).unwrap(), 3);
        // The paper's h = 0.12 with λ = 4: 0.12/0.092 = 1.3 → n = 2 (it uses 3).
        assert_eq!(min_stages(0.12, 1.0 / (4.0 * E)).unwrap(), 2);
        // Strict inequality: h/n == h̄max is not enough.
        assert_eq!(min_stages(0.5, 0.25).unwrap(), 3);
        assert_eq!(min_stages(0.05, 0.1).unwrap(), 1);
        assert!(min_stages(0.0, 0.1).is_err() && min_stages(1.0, -1.0).is_err() && min_stages(f64::NAN, 0.1).is_err());
    }

    #[test]
    fn scalar_and_frozen_omega_by_hand() {
        assert!((scalar_hbar_max(&[4.0, 4.0, 4.0]).unwrap() - PI / 8.0).abs() < 1e-15);
        assert!((scalar_hbar_max(&[1.0, 2.0, 5.0]).unwrap() - PI / 10.0).abs() < 1e-15);
        // (λ + |ω|) h̄ < π/2 with λ = 4, ω = −1: π/10.
        assert!((frozen_omega_hbar_max(&[4.0, 4.0, 4.0], -1.0).unwrap() - PI / 10.0).abs() < 1e-15);
        assert!(scalar_hbar_max(&[4.0, 0.0, 4.0]).is_err());
    }

    #[test]
    fn frozen_omega_margin_is_where_the_characteristic_root_crosses() {
        // s = iy solves s + iω + λ e^{−s h̄} = 0 at y = −λ − ω, h̄ = π/(2(λ+ω)).
        let (lam, w) = (4.0, 0.7);
        let h = frozen_omega_hbar_max(&[lam, lam, lam], w).unwrap();
        let y = -lam - w;
        let (re, im) = (lam * (y * h).cos(), y + w - lam * (y * h).sin());
        assert!(re.abs() < 1e-12 && im.abs() < 1e-12, "{re} {im}");
    }

    #[test]
    fn lemma2_refuses_what_it_cannot_integrate() {
        for (alpha, horizon) in [(0.0, 1.0), (-1.0, 1.0), (f64::NAN, 1.0), (1.0, f64::INFINITY), (1.0, 0.0)] {
            assert!(lemma2_extremes(&lemniscate_omega, 0.0, alpha, 1.0, [0.0; 3], horizon).is_err(), "α = {alpha}, horizon = {horizon}");
        }
        // λ = 1e-6 over 1e9 s: (18) at the best α, about λe, is 1.5e8
        // steps of 50 ms; refused rather than run for minutes.
        let tiny = [1e-6; 3];
        let e = theorem1_hbar_max(&tiny, &lemniscate_omega, 1e9).unwrap_err();
        assert_eq!(e.key, "horizon");
        // The same gains over one lap: 800 steps an α, computed.
        assert!(theorem1_hbar_max(&tiny, &lemniscate_omega, 40.0).is_ok());
    }

    #[test]
    fn lemma2_from_zero_is_scalar_for_any_omega() {
        // z(0) = 0 ⇒ P(t) = z1(t) I, z1 = −η/(2α)(1 − e^{−2αt}), whatever ω is.
        let (alpha, eta) = (3.0, 1.0);
        for w in [lemniscate_omega as fn(f64) -> f64, |t: f64| 5.0 * (2.0 * t).sin(), |_| -3.0] {
            let e = lemma2_extremes(&w, 0.0, alpha, eta, [0.0; 3], 1.0).unwrap();
            let z1 = -eta / (2.0 * alpha) * (1.0 - (-2.0 * alpha * e.horizon).exp());
            assert_eq!(e.last[1], 0.0);
            assert!((e.last[0] - z1).abs() < 1e-9 && (e.last[2] - z1).abs() < 1e-9, "{:?} vs {z1}", e.last);
            assert_eq!(e.max_eigenvalue, 0.0);
            assert!((e.min_eigenvalue - z1).abs() < 1e-9);
            // p̄ = sup ‖P + βI‖ = β, attained at t0.
            assert_eq!(e.p_bar(0.4), 0.4);
        }
    }

    #[test]
    fn lemma2_solves_18_from_a_general_start() {
        // Check Ṗ + AᵀP + PA + 2αP + ηI = 0 along the numerical solution by
        // finite differences, with ω constant so the closed form is known:
        // z2 + i z3 rotates by −2ωt and decays as e^{−2αt}.
        let (alpha, eta, w) = (1.5, 2.0, 0.8);
        let p0 = [0.3, -0.2, 0.1];
        let z0 = [(p0[0] + p0[2]) / 2.0, (p0[0] - p0[2]) / 2.0, p0[1]];
        let t = 0.7;
        let e = lemma2_extremes(&|_| w, 0.0, alpha, eta, p0, t).unwrap();
        let d = (-2.0 * alpha * t).exp();
        let z1 = z0[0] * d - eta / (2.0 * alpha) * (1.0 - d);
        let (c, s) = ((2.0 * w * t).cos(), (2.0 * w * t).sin());
        let z2 = d * (z0[1] * c + z0[2] * s);
        let z3 = d * (-z0[1] * s + z0[2] * c);
        let want = [z1 + z2, z3, z1 - z2];
        for (k, (got, w)) in e.last.iter().zip(want).enumerate() {
            // RK4 at 2α Δ = 0.05: global error ~1e-7 relative (fourth order).
            assert!((got - w).abs() < 1e-7, "{k}: {got} vs {w}");
        }
    }

    #[test]
    fn theorem1_search_reaches_corollary1_from_below() {
        for lam in [0.6, 4.0, 25.0] {
            let g = [lam, lam, lam];
            let t1 = theorem1_hbar_max(&g, &lemniscate_omega, 40.0).unwrap();
            let c1 = corollary1_hbar_max(&g).unwrap();
            assert!(t1.hbar_max <= c1, "λ = {lam}: {} > {c1}", t1.hbar_max);
            assert!(t1.hbar_max > 0.99 * c1, "λ = {lam}: {} vs {c1}", t1.hbar_max);
            // Found where the analysis puts it: α = λe, ε = η/2, β → η/(2α).
            assert!((t1.alpha / (lam * E) - 1.0).abs() < 0.05, "α = {}", t1.alpha);
            assert!((t1.epsilon - 0.5).abs() < 1e-3 && 2.0 * t1.alpha * t1.beta > 1.0);
            // p̄ from (18) integrated is β exactly, as the search takes it.
            assert_eq!(t1.p_bar, t1.beta);
        }
        // In parallel, the same numbers in the same order.
        let gains: Vec<StageGains> = [0.6, 4.0, 25.0].iter().map(|&l| [l; 3]).collect();
        let many = theorem1_hbar_max_many(&gains, &ReferenceSpec::Lemniscate(Lemniscate::PAPER), 40.0).unwrap();
        for (g, m) in gains.iter().zip(&many) {
            assert_eq!(*m, theorem1_hbar_max(g, &lemniscate_omega, 40.0).unwrap());
        }
        // λ = 4 to four places, as the paper.
        let t1 = theorem1_hbar_max(&[4.0, 4.0, 4.0], &lemniscate_omega, 40.0).unwrap();
        assert_eq!((t1.hbar_max * 1e4).round() / 1e4, 0.0920);
    }

    #[test]
    fn stationary_p_would_make_theorem1_unbounded() {
        // With P ≡ −η/(2α) I (a solution of (18) too), p̄ = β − η/(2α) → 0.
        let (alpha, eta, lam) = (4.0 * E, 1.0, 4.0);
        let p = -eta / (2.0 * alpha);
        let e = lemma2_extremes(&lemniscate_omega, 0.0, alpha, eta, [p, 0.0, p], 40.0).unwrap();
        let beta = eta / (2.0 * alpha) * (1.0 + 1e-9);
        let pb = e.p_bar(beta);
        assert!(pb < 1e-9, "{pb}");
        let first = theorem1_first_term(alpha, beta, 0.5, eta, lam, pb).unwrap();
        assert!(first > 10.0 * corollary1_hbar_max(&[lam; 3]).unwrap(), "{first}");
    }

    #[test]
    fn theorem1_constraints_are_enforced() {
        assert!(theorem1_first_term(1.0, 0.4, 0.5, 1.0, 1.0, 0.4).is_none()); // 2αβ < η
        assert!(theorem1_first_term(1.0, 1.0, 1.0, 1.0, 1.0, 1.0).is_none()); // ε = η
        assert!(theorem1_first_term(1.0, 1.0, 0.5, 1.0, 1.0, 1.0).is_some());
        assert!(theorem1_hbar_max(&[1.0, -1.0, 1.0], &|_| 0.0, 1.0).is_err());
    }

    #[test]
    fn design_bounds_for_the_paper() {
        let spec = ReferenceSpec::Lemniscate(Lemniscate::PAPER);
        assert!((reference_period(&spec) - 40.0).abs() < 1e-12);
        for t in [0.0, 5.0, 12.3, 31.0] {
            assert!((reference_omega(&spec)(t) - spec.at(t).omega).abs() < 1e-15);
        }
        let d = design_bounds(0.12, &[4.0, 4.0, 4.0], &spec, 40.0).unwrap();
        assert_eq!(d.n_min, 2);
        assert!(d.hbar_max_theorem1 <= d.hbar_max_corollary1 && d.hbar_max_corollary1 < d.hbar_max_frozen_omega);
        assert!(d.hbar_max_frozen_omega < d.hbar_max_scalar);
        assert_eq!(d.n_min_scalar, 1);
        // The lemniscate's largest |ωd| (at the lobes): A p/(2B)·… ≥ its t = 0 value.
        assert!(d.omega_max >= 0.7 * (PI / 20.0) / 0.8);
    }
}
