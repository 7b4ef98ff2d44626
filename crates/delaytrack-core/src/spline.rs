//! Interpolating quintic splines in the plane: the smooth curve through a
//! list of points that the `waypoints`, `file` and `samples` references
//! are built on (docs/numerics.md, "Splines").
//!
//! A quintic spline is C⁴: the reference's position, velocity and
//! acceleration (hence θd, vd and ωd of the flatness map) are continuous,
//! and so is the jerk, so ωd is differentiable. The spline is found in the
//! B-spline basis (a banded, totally positive collocation system, solved
//! without pivoting; de Boor, *A Practical Guide to Splines*, ch. XIII),
//! then stored piecewise as local polynomials, so that a point costs one
//! Horner evaluation per coordinate.
//!
//! - **Open** ([`PlanarSpline::open`]): "not-a-knot" end conditions (the
//!   data sites are the knots, less two at each end), which reproduce any
//!   polynomial of degree ≤ 5 exactly. With fewer than 6 points the curve
//!   is the one polynomial of degree `N − 1` through them.
//! - **Periodic** ([`PlanarSpline::periodic`]): the closed curve, C⁴ across
//!   the seam too.

/// Degree of the splines (quintic).
const DEGREE: usize = 5;

/// The most values [`PlanarSpline::jets2`] takes at once.
pub const BULK: usize = 64;

/// The most points of a periodic spline: its collocation system is solved
/// densely (`N³/3` operations).
pub const MAX_PERIODIC_POINTS: usize = 1000;

/// A curve `(x, y)(u)` in the plane, a polynomial of degree ≤ 5 between
/// successive breaks.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanarSpline {
    /// `u` at the breaks, increasing (N + 1 values for N pieces).
    breaks: Vec<f64>,
    /// Per piece, the Taylor coefficients at its left break, x then y:
    /// `x(u) = Σ_k cx[k] (u − u_i)^k`.
    coef: Vec<[[f64; DEGREE + 1]; 2]>,
    /// `Some(L)`: the curve repeats with period L in `u`.
    period: Option<f64>,
}

/// A point of a curve and its first three derivatives in `u`:
/// `[position, d/du, d²/du², d³/du³]`, each `[x, y]`.
pub type Jet = [[f64; 2]; 4];

/// Why a spline cannot be built.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SplineError {
    /// Fewer points than the spline needs.
    TooFew { needed: usize },
    /// Parameters not strictly increasing at this (0-based) point.
    NotIncreasing { at: usize },
    /// A periodic spline of more than [`MAX_PERIODIC_POINTS`] points.
    TooMany,
    /// The collocation system is singular (it is not, for valid input).
    Singular,
}

impl std::fmt::Display for SplineError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::TooFew { needed } => write!(f, "needs at least {needed} points"),
            Self::NotIncreasing { at } => write!(f, "parameter not increasing at point {}", at + 1),
            Self::TooMany => write!(f, "a closed curve takes at most {MAX_PERIODIC_POINTS} points"),
            Self::Singular => write!(f, "the points admit no interpolating spline"),
        }
    }
}

#[allow(clippy::needless_range_loop)] // basis rows and columns by index, as in the collocation equations
impl PlanarSpline {
    /// The open spline through `points[i]` at parameters `u[i]` (strictly
    /// increasing, at least 2), not-a-knot at both ends.
    pub fn open(u: &[f64], points: &[[f64; 2]]) -> Result<Self, SplineError> {
        let n = u.len();
        debug_assert_eq!(n, points.len());
        if n < 2 {
            return Err(SplineError::TooFew { needed: 2 });
        }
        increasing(u)?;
        let degree = DEGREE.min(n - 1);
        // Knots: each end repeated degree + 1 times, the data sites between
        // less (degree − 1)/2 at each end (none below degree 5).
        let mut knots = vec![u[0]; degree + 1];
        if degree == DEGREE {
            knots.extend_from_slice(&u[3..n - 3]);
        }
        knots.extend(std::iter::repeat_n(u[n - 1], degree + 1));
        // The collocation matrix, banded: row i's nonzeros lie in columns
        // i − degree ..= i + degree.
        let width = 2 * degree + 1;
        let mut band = vec![0.0; n * width];
        let mut basis = [[0.0; DEGREE + 1]; DEGREE + 1];
        for (i, &ui) in u.iter().enumerate() {
            let span = find_span(&knots, degree, ui);
            basis_derivatives(&knots, degree, span, ui, 0, &mut basis);
            for r in 0..=degree {
                let col = span - degree + r;
                let off = col as isize - i as isize + degree as isize;
                debug_assert!((0..width as isize).contains(&off));
                band[i * width + off as usize] = basis[0][r];
            }
        }
        let mut rhs: Vec<[f64; 2]> = points.to_vec();
        solve_banded(&mut band, n, degree, &mut rhs)?;
        Ok(Self::from_bspline(&knots, degree, &rhs, None))
    }

    /// The open spline through `points[i]` at parameters `u[i]` (strictly
    /// increasing, at least 2, at most [`MAX_PERIODIC_POINTS`]) with a knot
    /// at every point and the first and second derivatives given at both
    /// ends (`ends = [[p′(u0), p″(u0)], [p′(uN), p″(uN)]]`). Unlike
    /// not-a-knot, which few points leave close to one polynomial that can
    /// swing wide of them, every piece here is held by its neighbours: the
    /// curve for a short list of waypoints.
    pub fn clamped(u: &[f64], points: &[[f64; 2]], ends: [[[f64; 2]; 2]; 2]) -> Result<Self, SplineError> {
        let n = u.len();
        if n < 2 {
            return Err(SplineError::TooFew { needed: 2 });
        }
        if n > MAX_PERIODIC_POINTS {
            return Err(SplineError::TooMany);
        }
        increasing(u)?;
        let mut knots = vec![u[0]; DEGREE + 1];
        knots.extend_from_slice(&u[1..n - 1]);
        knots.extend(std::iter::repeat_n(u[n - 1], DEGREE + 1));
        let size = n + 4;
        // Rows: the values at every point, then p′ and p″ at each end.
        let mut rows: Vec<(f64, usize, [f64; 2])> = u.iter().zip(points).map(|(&ui, &p)| (ui, 0, p)).collect();
        for (end, &at) in [u[0], u[n - 1]].iter().enumerate() {
            rows.push((at, 1, ends[end][0]));
            rows.push((at, 2, ends[end][1]));
        }
        let mut dense = vec![0.0; size * size];
        let mut rhs = Vec::with_capacity(size);
        let mut basis = [[0.0; DEGREE + 1]; DEGREE + 1];
        for (i, &(at, order, value)) in rows.iter().enumerate() {
            let span = find_span(&knots, DEGREE, at);
            basis_derivatives(&knots, DEGREE, span, at, order, &mut basis);
            for r in 0..=DEGREE {
                dense[i * size + span - DEGREE + r] = basis[order][r];
            }
            rhs.push(value);
        }
        solve_dense(&mut dense, size, &mut rhs)?;
        Ok(Self::from_bspline(&knots, DEGREE, &rhs, None))
    }

    /// The closed spline through `points[i]` at parameters `u[i]` (strictly
    /// increasing, at least 3), periodic with period `period` (greater than
    /// `u[N−1] − u[0]`: the curve returns to `points[0]` at `u[0] + period`).
    pub fn periodic(u: &[f64], points: &[[f64; 2]], period: f64) -> Result<Self, SplineError> {
        let n = u.len();
        if n < 3 {
            return Err(SplineError::TooFew { needed: 3 });
        }
        if n > MAX_PERIODIC_POINTS {
            return Err(SplineError::TooMany);
        }
        increasing(u)?;
        if u[n - 1] - u[0] >= period {
            return Err(SplineError::NotIncreasing { at: 0 });
        }
        // Below 2·degree points a basis function would wrap onto itself;
        // the same data twice over, with twice the period, has the same
        // periodic spline (it is unique, and a shift by the period maps one
        // solution to another).
        if n < 2 * DEGREE {
            let reps = (2 * DEGREE).div_ceil(n);
            let (mut u2, mut p2) = (Vec::with_capacity(n * reps), Vec::with_capacity(n * reps));
            for r in 0..reps {
                u2.extend(u.iter().map(|x| x + r as f64 * period));
                p2.extend_from_slice(points);
            }
            return Self::periodic(&u2, &p2, reps as f64 * period);
        }
        // Knots at the data sites, continued periodically DEGREE past each end.
        let knot = |m: isize| {
            let (q, r) = (m.div_euclid(n as isize), m.rem_euclid(n as isize) as usize);
            u[r] + q as f64 * period
        };
        let ext: Vec<f64> = (-(DEGREE as isize)..=(n + DEGREE) as isize).map(knot).collect();
        // Basis j of the extended knots (ext[k] = knot(k − DEGREE)) starts at
        // knot(j − DEGREE); its coefficient is that of j mod n.
        let mut dense = vec![0.0; n * n];
        let mut basis = [[0.0; DEGREE + 1]; DEGREE + 1];
        for (i, &ui) in u.iter().enumerate() {
            let span = i + DEGREE;
            basis_derivatives(&ext, DEGREE, span, ui, 0, &mut basis);
            for r in 0..=DEGREE {
                let j = (span - DEGREE + r) as isize - DEGREE as isize;
                dense[i * n + j.rem_euclid(n as isize) as usize] += basis[0][r];
            }
        }
        let mut rhs: Vec<[f64; 2]> = points.to_vec();
        solve_dense(&mut dense, n, &mut rhs)?;
        // The coefficients of the extended basis, wrapped.
        let wrapped: Vec<[f64; 2]> = (0..n + DEGREE).map(|j| rhs[(j as isize - DEGREE as isize).rem_euclid(n as isize) as usize]).collect();
        // Its spans are the n intervals of one period, [u0, u0 + period).
        Ok(Self::from_bspline(&ext, DEGREE, &wrapped, Some(period)))
    }

    /// The local polynomials of the B-spline of `knots`, `degree` and
    /// coefficients `c` (one per basis function) on every nonempty knot
    /// interval.
    fn from_bspline(knots: &[f64], degree: usize, c: &[[f64; 2]], period: Option<f64>) -> Self {
        let mut breaks = Vec::new();
        let mut coef = Vec::new();
        let mut basis = [[0.0; DEGREE + 1]; DEGREE + 1];
        let mut right = knots[degree];
        // Spans degree ..= c.len() − 1 cover the domain.
        for span in degree..c.len() {
            let (a, b) = (knots[span], knots[span + 1]);
            if b <= a {
                continue;
            }
            basis_derivatives(knots, degree, span, a, degree, &mut basis);
            let mut piece = [[0.0; DEGREE + 1]; 2];
            let mut factorial = 1.0;
            for (k, row) in basis.iter().enumerate().take(degree + 1) {
                if k > 0 {
                    factorial *= k as f64;
                }
                for (r, &nk) in row.iter().enumerate().take(degree + 1) {
                    let cj = c[span - degree + r];
                    piece[0][k] += nk * cj[0] / factorial;
                    piece[1][k] += nk * cj[1] / factorial;
                }
            }
            breaks.push(a);
            coef.push(piece);
            right = b;
        }
        breaks.push(right);
        Self { breaks, coef, period }
    }

    /// The parameter range `[u_first, u_last]` (one period of a closed curve).
    pub fn domain(&self) -> (f64, f64) {
        (self.breaks[0], self.breaks[self.breaks.len() - 1])
    }

    /// The period in `u` of a closed curve.
    pub fn period(&self) -> Option<f64> {
        self.period
    }

    /// The number of polynomial pieces.
    pub fn pieces(&self) -> usize {
        self.coef.len()
    }

    /// The breaks, `pieces() + 1` of them.
    pub fn breaks(&self) -> &[f64] {
        &self.breaks
    }

    /// The curve and its first three derivatives at `u`. An open curve is
    /// continued past its ends by its end pieces' polynomials (callers
    /// clamp `u` where that is not wanted); a closed one periodically.
    /// `hint` is the piece of the last call (0 to start): successive calls
    /// at nearby `u` find their piece in a step or two.
    #[inline]
    pub fn jet(&self, u: f64, hint: &mut usize) -> Jet {
        let u = self.wrapped(u);
        let i = self.piece(u, hint);
        let d = u - self.breaks[i];
        let mut out = [[0.0; 2]; 4];
        for (axis, c) in self.coef[i].iter().enumerate() {
            // Horner for the value and the three derivatives together.
            let p0 = ((((c[5] * d + c[4]) * d + c[3]) * d + c[2]) * d + c[1]) * d + c[0];
            let p1 = (((5.0 * c[5] * d + 4.0 * c[4]) * d + 3.0 * c[3]) * d + 2.0 * c[2]) * d + c[1];
            let p2 = ((20.0 * c[5] * d + 12.0 * c[4]) * d + 6.0 * c[3]) * d + 2.0 * c[2];
            let p3 = (60.0 * c[5] * d + 24.0 * c[4]) * d + 6.0 * c[3];
            out[0][axis] = p0;
            out[1][axis] = p1;
            out[2][axis] = p2;
            out[3][axis] = p3;
        }
        out
    }

    /// The curve and its first two derivatives at `u`: [`PlanarSpline::jet`]
    /// without the third (what the flatness map needs).
    #[inline]
    pub fn jet2(&self, u: f64, hint: &mut usize) -> [[f64; 2]; 3] {
        let u = self.wrapped(u);
        let i = self.piece(u, hint);
        let d = u - self.breaks[i];
        let mut out = [[0.0; 2]; 3];
        for (axis, c) in self.coef[i].iter().enumerate() {
            out[0][axis] = ((((c[5] * d + c[4]) * d + c[3]) * d + c[2]) * d + c[1]) * d + c[0];
            out[1][axis] = (((5.0 * c[5] * d + 4.0 * c[4]) * d + 3.0 * c[3]) * d + 2.0 * c[2]) * d + c[1];
            out[2][axis] = ((20.0 * c[5] * d + 12.0 * c[4]) * d + 6.0 * c[3]) * d + 2.0 * c[2];
        }
        out
    }

    /// [`PlanarSpline::jet2`] at each of `u` (at most [`BULK`] values),
    /// into `out` (`[x, y, x′, y′, x″, y″]`, one array each): the values
    /// that fall in one piece after one another are evaluated together, its
    /// coefficients loaded once and several points per instruction (a block
    /// sampler asks for points a fraction of a piece apart).
    #[inline(always)]
    pub fn jets2(&self, u: &[f64], hint: &mut usize, out: &mut [[f64; BULK]; 6]) {
        let n = u.len();
        assert!(n <= BULK, "at most BULK values at once");
        let mut w = [0.0f64; BULK];
        for (wk, &uk) in w.iter_mut().zip(u) {
            *wk = self.wrapped(uk);
        }
        let last = self.coef.len() - 1;
        let mut k = 0;
        while k < n {
            let i = self.piece(w[k], hint);
            let a = self.breaks[i];
            let (lo, hi) = (if i == 0 { f64::NEG_INFINITY } else { a }, if i == last { f64::INFINITY } else { self.breaks[i + 1] });
            let mut e = k + 1;
            while e < n && w[e] >= lo && w[e] < hi {
                e += 1;
            }
            let [cx, cy] = &self.coef[i];
            for (axis, c) in [cx, cy].into_iter().enumerate() {
                let (d1, d2) = ([c[1], 2.0 * c[2], 3.0 * c[3], 4.0 * c[4], 5.0 * c[5]], [2.0 * c[2], 6.0 * c[3], 12.0 * c[4], 20.0 * c[5]]);
                for j in k..e {
                    let d = w[j] - a;
                    out[axis][j] = ((((c[5] * d + c[4]) * d + c[3]) * d + c[2]) * d + c[1]) * d + c[0];
                    out[2 + axis][j] = (((d1[4] * d + d1[3]) * d + d1[2]) * d + d1[1]) * d + d1[0];
                    out[4 + axis][j] = ((d2[3] * d + d2[2]) * d + d2[1]) * d + d2[0];
                }
            }
            k = e;
        }
    }

    /// `u` brought into one period of a closed curve.
    #[inline]
    fn wrapped(&self, u: f64) -> f64 {
        match self.period {
            Some(p) => {
                let u0 = self.breaks[0];
                if u >= u0 && u < u0 + p {
                    return u;
                }
                // A floor, not `rem_euclid` (a call to fmod), in the loop.
                let w = u - p * ((u - u0) / p).floor();
                // Rounding may land on either end of the period.
                if w >= u0 + p || w < u0 {
                    u0
                } else {
                    w
                }
            }
            None => u,
        }
    }

    /// The piece holding `u` (the first or last piece outside the domain).
    #[inline]
    fn piece(&self, u: f64, hint: &mut usize) -> usize {
        let last = self.coef.len() - 1;
        let mut i = (*hint).min(last);
        // A few steps from the hint, then a binary search.
        for _ in 0..4 {
            if u < self.breaks[i] && i > 0 {
                i -= 1;
            } else if u >= self.breaks[i + 1] && i < last {
                i += 1;
            } else {
                *hint = i;
                return i;
            }
        }
        let i = self.breaks[1..last + 1].partition_point(|&b| b <= u);
        *hint = i;
        i
    }
}

/// A pivot that is neither zero (to within 1e-300) nor NaN.
fn usable_pivot(p: f64) -> bool {
    p.abs().partial_cmp(&1e-300) == Some(std::cmp::Ordering::Greater)
}

fn increasing(u: &[f64]) -> Result<(), SplineError> {
    match u.windows(2).position(|w| w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater)) {
        Some(i) => Err(SplineError::NotIncreasing { at: i + 1 }),
        None => Ok(()),
    }
}

/// The knot span `s` with `knots[s] ≤ u < knots[s + 1]` (the last nonempty
/// one at the right end) of an open knot vector.
fn find_span(knots: &[f64], degree: usize, u: f64) -> usize {
    let n = knots.len() - degree - 1; // basis functions
    if u >= knots[n] {
        return n - 1;
    }
    // The last s in degree..n with knots[s] <= u.
    let s = knots[degree..n].partition_point(|&k| k <= u) + degree - 1;
    s.max(degree)
}

/// The nonzero B-splines of `degree` on `knots` at `u` in span `span`, and
/// their derivatives up to `order`: `out[k][r]` is the k-th derivative of
/// basis `span − degree + r` (Piegl and Tiller, *The NURBS Book*, A2.3).
#[allow(clippy::needless_range_loop)] // the book's indices, kept as written
fn basis_derivatives(knots: &[f64], degree: usize, span: usize, u: f64, order: usize, out: &mut [[f64; DEGREE + 1]; DEGREE + 1]) {
    let p = degree;
    let mut ndu = [[0.0; DEGREE + 1]; DEGREE + 1];
    let (mut left, mut right) = ([0.0; DEGREE + 1], [0.0; DEGREE + 1]);
    ndu[0][0] = 1.0;
    for j in 1..=p {
        left[j] = u - knots[span + 1 - j];
        right[j] = knots[span + j] - u;
        let mut saved = 0.0;
        for r in 0..j {
            ndu[j][r] = right[r + 1] + left[j - r];
            let temp = ndu[r][j - 1] / ndu[j][r];
            ndu[r][j] = saved + right[r + 1] * temp;
            saved = left[j - r] * temp;
        }
        ndu[j][j] = saved;
    }
    *out = [[0.0; DEGREE + 1]; DEGREE + 1];
    for j in 0..=p {
        out[0][j] = ndu[j][p];
    }
    let mut a = [[0.0; DEGREE + 1]; 2];
    for r in 0..=p {
        let (mut s1, mut s2) = (0, 1);
        a[0][0] = 1.0;
        for k in 1..=order.min(p) {
            let mut d = 0.0;
            let rk = r as isize - k as isize;
            let pk = p - k;
            if r >= k {
                a[s2][0] = a[s1][0] / ndu[pk + 1][rk as usize];
                d = a[s2][0] * ndu[rk as usize][pk];
            }
            let j1 = if rk >= -1 { 1 } else { (-rk) as usize };
            let j2 = if r as isize - 1 <= pk as isize { k - 1 } else { p - r };
            for j in j1..=j2 {
                let idx = (rk + j as isize) as usize;
                a[s2][j] = (a[s1][j] - a[s1][j - 1]) / ndu[pk + 1][idx];
                d += a[s2][j] * ndu[idx][pk];
            }
            if r <= pk {
                a[s2][k] = -a[s1][k - 1] / ndu[pk + 1][r];
                d += a[s2][k] * ndu[r][pk];
            }
            out[k][r] = d;
            std::mem::swap(&mut s1, &mut s2);
        }
    }
    let mut factor = p as f64;
    for k in 1..=order.min(p) {
        for v in out[k].iter_mut().take(p + 1) {
            *v *= factor;
        }
        factor *= (p - k) as f64;
    }
}

/// Solves the banded system (`band[i·w + (j − i + half)]` = A[i][j],
/// `w = 2·half + 1`) for two right-hand sides, in place, by Gaussian
/// elimination without pivoting: a B-spline collocation matrix is totally
/// positive, for which that is stable (de Boor and Pinkus, 1977).
fn solve_banded(band: &mut [f64], n: usize, half: usize, rhs: &mut [[f64; 2]]) -> Result<(), SplineError> {
    let w = 2 * half + 1;
    let at = |i: usize, j: usize| i * w + j + half - i;
    for k in 0..n {
        let pivot = band[at(k, k)];
        if !usable_pivot(pivot) {
            return Err(SplineError::Singular);
        }
        for i in k + 1..(k + half + 1).min(n) {
            let f = band[at(i, k)] / pivot;
            if f == 0.0 {
                continue;
            }
            for j in k..(k + half + 1).min(n) {
                band[at(i, j)] -= f * band[at(k, j)];
            }
            rhs[i][0] -= f * rhs[k][0];
            rhs[i][1] -= f * rhs[k][1];
        }
    }
    for k in (0..n).rev() {
        let mut s = rhs[k];
        for j in k + 1..(k + half + 1).min(n) {
            s[0] -= band[at(k, j)] * rhs[j][0];
            s[1] -= band[at(k, j)] * rhs[j][1];
        }
        let d = band[at(k, k)];
        rhs[k] = [s[0] / d, s[1] / d];
    }
    if rhs.iter().all(|r| r[0].is_finite() && r[1].is_finite()) {
        Ok(())
    } else {
        Err(SplineError::Singular)
    }
}

/// Solves the dense `n × n` system for two right-hand sides, in place, by
/// Gaussian elimination with partial pivoting.
fn solve_dense(a: &mut [f64], n: usize, rhs: &mut [[f64; 2]]) -> Result<(), SplineError> {
    for k in 0..n {
        let p = (k..n).max_by(|&i, &j| a[i * n + k].abs().total_cmp(&a[j * n + k].abs())).unwrap_or(k);
        if !usable_pivot(a[p * n + k]) {
            return Err(SplineError::Singular);
        }
        if p != k {
            for j in 0..n {
                a.swap(k * n + j, p * n + j);
            }
            rhs.swap(k, p);
        }
        let pivot = a[k * n + k];
        for i in k + 1..n {
            let f = a[i * n + k] / pivot;
            if f == 0.0 {
                continue;
            }
            for j in k..n {
                a[i * n + j] -= f * a[k * n + j];
            }
            rhs[i][0] -= f * rhs[k][0];
            rhs[i][1] -= f * rhs[k][1];
        }
    }
    for k in (0..n).rev() {
        let mut s = rhs[k];
        for j in k + 1..n {
            s[0] -= a[k * n + j] * rhs[j][0];
            s[1] -= a[k * n + j] * rhs[j][1];
        }
        rhs[k] = [s[0] / a[k * n + k], s[1] / a[k * n + k]];
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn poly(c: &[f64], u: f64) -> [f64; 4] {
        // Value and three derivatives of Σ c[k] u^k.
        let mut out = [0.0; 4];
        for (k, &ck) in c.iter().enumerate() {
            let k = k as i32;
            out[0] += ck * u.powi(k);
            if k >= 1 {
                out[1] += ck * k as f64 * u.powi(k - 1);
            }
            if k >= 2 {
                out[2] += ck * (k * (k - 1)) as f64 * u.powi(k - 2);
            }
            if k >= 3 {
                out[3] += ck * (k * (k - 1) * (k - 2)) as f64 * u.powi(k - 3);
            }
        }
        out
    }

    #[test]
    fn an_open_spline_reproduces_a_quintic_exactly() {
        // Not-a-knot reproduces every polynomial of degree ≤ 5 (it is a
        // spline through its own values, and the interpolant is unique).
        let (cx, cy) = ([0.3, -1.0, 0.5, 0.2, -0.05, 0.01], [1.0, 0.0, -0.3, 0.0, 0.02, -0.003]);
        for n in [6usize, 7, 13, 40] {
            let u: Vec<f64> = (0..n).map(|i| i as f64 * 0.37 + 0.05 * ((i * 7) % 5) as f64).collect();
            let pts: Vec<[f64; 2]> = u.iter().map(|&t| [poly(&cx, t)[0], poly(&cy, t)[0]]).collect();
            let s = PlanarSpline::open(&u, &pts).unwrap();
            let mut hint = 0;
            for k in 0..=200 {
                let t = u[0] + (u[n - 1] - u[0]) * k as f64 / 200.0;
                let j = s.jet(t, &mut hint);
                let (px, py) = (poly(&cx, t), poly(&cy, t));
                for d in 0..4 {
                    let scale = 1.0 + px[d].abs() + py[d].abs();
                    assert!((j[d][0] - px[d]).abs() < 1e-9 * scale * 10f64.powi(d as i32), "n {n} t {t} d {d}: {} vs {}", j[d][0], px[d]);
                    assert!((j[d][1] - py[d]).abs() < 1e-9 * scale * 10f64.powi(d as i32));
                }
            }
        }
    }

    #[test]
    fn few_points_give_the_one_polynomial_through_them() {
        // Two points: the straight line; three: the parabola.
        let s = PlanarSpline::open(&[0.0, 2.0], &[[0.0, 0.0], [2.0, 4.0]]).unwrap();
        let j = s.jet(0.5, &mut 0);
        assert!((j[0][0] - 0.5).abs() < 1e-15 && (j[0][1] - 1.0).abs() < 1e-15 && (j[1][1] - 2.0).abs() < 1e-15);
        let s = PlanarSpline::open(&[0.0, 1.0, 2.0], &[[0.0, 0.0], [1.0, 1.0], [2.0, 4.0]]).unwrap();
        let j = s.jet(1.5, &mut 0);
        assert!((j[0][1] - 2.25).abs() < 1e-14 && (j[2][1] - 2.0).abs() < 1e-13);
    }

    #[test]
    fn a_periodic_spline_through_a_circle_is_c4_across_the_seam() {
        for n in [3usize, 4, 7, 24] {
            let u: Vec<f64> = (0..n).map(|i| i as f64 / n as f64 * std::f64::consts::TAU).collect();
            let pts: Vec<[f64; 2]> = u.iter().map(|&t| [t.cos(), t.sin()]).collect();
            let s = PlanarSpline::periodic(&u, &pts, std::f64::consts::TAU).unwrap();
            let mut hint = 0;
            for (i, &t) in u.iter().enumerate() {
                let j = s.jet(t, &mut hint);
                assert!((j[0][0] - pts[i][0]).abs() < 1e-12 && (j[0][1] - pts[i][1]).abs() < 1e-12, "n {n}: point {i}");
            }
            // Both sides of the seam agree in every derivative.
            let (a, b) = (s.jet(std::f64::consts::TAU - 1e-12, &mut hint), s.jet(0.0, &mut hint));
            for d in 0..4 {
                assert!((a[d][0] - b[d][0]).abs() < 1e-8 && (a[d][1] - b[d][1]).abs() < 1e-8, "n {n} d {d}: {a:?} vs {b:?}");
            }
            if n == 24 {
                // Dense: close to the circle itself (h⁶ accuracy).
                let j = s.jet(0.1, &mut hint);
                assert!((j[0][0] - 0.1f64.cos()).abs() < 1e-7 && (j[1][1] - 0.1f64.cos()).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn pieces_are_continuous_in_four_derivatives() {
        let u: Vec<f64> = (0..20).map(|i| (i as f64).powf(1.3)).collect();
        let pts: Vec<[f64; 2]> = u.iter().map(|&t| [(0.3 * t).sin(), (0.2 * t).cos() * t]).collect();
        let s = PlanarSpline::open(&u, &pts).unwrap();
        for &b in &s.breaks()[1..s.pieces()] {
            let (l, r) = (s.jet(b - 1e-11, &mut 0), s.jet(b, &mut 0));
            for d in 0..4 {
                for a in 0..2 {
                    assert!((l[d][a] - r[d][a]).abs() < 1e-6 * (1.0 + r[d][a].abs()), "break {b} d {d}: {} vs {}", l[d][a], r[d][a]);
                }
            }
        }
    }

    #[test]
    fn a_clamped_spline_takes_its_end_derivatives_and_reproduces_a_quintic() {
        let (cx, cy) = ([0.3, -1.0, 0.5, 0.2, -0.05, 0.01], [1.0, 0.0, -0.3, 0.0, 0.02, -0.003]);
        for n in [2usize, 3, 5, 9] {
            let u: Vec<f64> = (0..n).map(|i| i as f64 * 0.61 + 0.1 * ((i * 3) % 4) as f64).collect();
            let pts: Vec<[f64; 2]> = u.iter().map(|&t| [poly(&cx, t)[0], poly(&cy, t)[0]]).collect();
            let end = |t: f64| [[poly(&cx, t)[1], poly(&cy, t)[1]], [poly(&cx, t)[2], poly(&cy, t)[2]]];
            let s = PlanarSpline::clamped(&u, &pts, [end(u[0]), end(u[n - 1])]).unwrap();
            for k in 0..=50 {
                let t = u[0] + (u[n - 1] - u[0]) * k as f64 / 50.0;
                let j = s.jet(t, &mut 0);
                assert!((j[0][0] - poly(&cx, t)[0]).abs() < 1e-9 && (j[1][1] - poly(&cy, t)[1]).abs() < 1e-8, "n {n} t {t}");
            }
        }
    }

    #[test]
    fn bad_parameters_are_refused() {
        assert_eq!(PlanarSpline::open(&[0.0], &[[0.0, 0.0]]).unwrap_err(), SplineError::TooFew { needed: 2 });
        assert_eq!(PlanarSpline::open(&[0.0, 1.0, 1.0], &[[0.0; 2]; 3]).unwrap_err(), SplineError::NotIncreasing { at: 2 });
    }
}
