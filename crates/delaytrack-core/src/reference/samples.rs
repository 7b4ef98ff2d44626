//! The `file` and `samples` references: a path given as timed samples
//! `(t, x, y)`, interpolated by the quintic spline in t through them
//! (docs/numerics.md, "Sampled paths").
//!
//! Between the first and the last sample the flatness map (35) applies to
//! the spline; where it is at rest (`ẋ = ẏ = 0`, as at a sampled stop) the
//! heading is the direction in which it moves off (that of the first
//! non-zero derivative) and `ωd = 0`. Below [`REST_SPEED`] the turn rate
//! is scaled down by `(vd/REST_SPEED)²`: near a stop the heading of
//! interpolated samples (rounded to a micrometre, say) turns fast for no
//! motion, which a robot would follow by spinning on the spot. Before the
//! first sample the reference rests on the first point, after the last on
//! the last.
//!
//! Samples may carry headings (`theta`, a follower's record of the robot
//! ahead: docs/platoon.md, "In the node"). Then of the path's two
//! directions the reference takes the one nearer the headings, linearly
//! interpolated: where the path runs against them the robot backs along
//! it (`θd` the tangent's turned by π, `vd < 0`, as the exact semantics of
//! a platoon have it where the robot ahead reverses or a parallel path
//! folds back), and below [`REST_SPEED`] the heading is theirs.

use super::{RefPoint, Reference};
use crate::error::ConfigError;
use crate::spline::PlanarSpline;

/// The fastest a file's step may imply, m/s: a faster one is a typo or a
/// unit mistake (millimetres for metres).
pub const MAX_FILE_SPEED: f64 = 10.0;

/// The fewest rows of a `file` reference (the quintic spline's not-a-knot
/// ends need six).
pub const MIN_FILE_ROWS: usize = 6;

/// The speed below which a sampled path's turn rate is damped, m/s.
pub const REST_SPEED: f64 = 1e-3;

/// Below this speed a sampled path with headings turns from its tangent to
/// its headings, by `(vd/HINT_SPEED)²`, m/s.
pub const HINT_SPEED: f64 = 0.02;

/// The largest CSV file [`Samples::from_csv`] reads, bytes (16 MB: some
/// 500,000 rows). A larger file, or one that is not a regular file (a
/// device, a pipe), is refused before it is read, and no more than this
/// is ever read from it.
pub const MAX_CSV_BYTES: u64 = 16_000_000;

/// A path through timed samples.
#[derive(Debug, Clone, PartialEq)]
pub struct Samples {
    curve: PlanarSpline,
    /// First and last sample times, s.
    first: f64,
    last: f64,
    /// The sample times (s) and headings there, unwrapped (rad), if given.
    headings: Option<(Vec<f64>, Vec<f64>)>,
}

/// The text of a regular file of at most [`MAX_CSV_BYTES`] bytes.
fn read_bounded(path: &std::path::Path) -> Result<String, String> {
    use std::io::Read;
    let file = std::fs::File::open(path).map_err(|e| format!("cannot read: {e}"))?;
    let meta = file.metadata().map_err(|e| format!("cannot read: {e}"))?;
    if !meta.is_file() {
        return Err("not a regular file".into());
    }
    if meta.len() > MAX_CSV_BYTES {
        return Err(format!("larger than {MAX_CSV_BYTES} bytes ({} bytes), the limit for a reference CSV", meta.len()));
    }
    // The file may grow between the check and the read: read one byte more
    // than the limit at most, and refuse it if that byte is there.
    let mut bytes = Vec::new();
    file.take(MAX_CSV_BYTES + 1).read_to_end(&mut bytes).map_err(|e| format!("cannot read: {e}"))?;
    if bytes.len() as u64 > MAX_CSV_BYTES {
        return Err(format!("larger than {MAX_CSV_BYTES} bytes, the limit for a reference CSV"));
    }
    String::from_utf8(bytes).map_err(|e| format!("not UTF-8 text (byte {} is not)", e.utf8_error().valid_up_to()))
}

impl Samples {
    /// The path through `(t[i], x[i], y[i])` (s, m, m): at least 2
    /// samples, `t` strictly increasing, every value finite. Refusals name
    /// `key` and the (1-based) sample.
    pub fn new(key: &str, t: &[f64], x: &[f64], y: &[f64]) -> Result<Self, ConfigError> {
        if t.len() != x.len() || t.len() != y.len() {
            return Err(ConfigError::new(key, format!("t, x and y must have one length, not {}, {} and {}", t.len(), x.len(), y.len())));
        }
        if t.len() < 2 {
            return Err(ConfigError::new(key, format!("needs at least 2 samples, not {}", t.len())));
        }
        for i in 0..t.len() {
            if !(t[i].is_finite() && x[i].is_finite() && y[i].is_finite()) {
                return Err(ConfigError::new(key, format!("sample {}: ({}, {}, {}) is not finite", i + 1, t[i], x[i], y[i])));
            }
            if i > 0 && t[i] <= t[i - 1] {
                return Err(ConfigError::new(key, format!("sample {}: t = {} s does not increase (after {} s)", i + 1, t[i], t[i - 1])));
            }
        }
        let points: Vec<[f64; 2]> = x.iter().zip(y).map(|(&a, &b)| [a, b]).collect();
        let curve = PlanarSpline::open(t, &points).map_err(|e| ConfigError::new(key, e.to_string()))?;
        Ok(Self { curve, first: t[0], last: t[t.len() - 1], headings: None })
    }

    /// [`Samples::new`] with a heading (rad) at each sample: the reference
    /// moves along the path in the direction nearer them (the module's
    /// docs). Refusals name `key` (a length unlike `t`'s, a heading that
    /// is not finite).
    pub fn with_headings(key: &str, t: &[f64], x: &[f64], y: &[f64], theta: &[f64]) -> Result<Self, ConfigError> {
        let mut s = Self::new(key, t, x, y)?;
        if theta.len() != t.len() {
            return Err(ConfigError::new(key, format!("t and theta must have one length, not {} and {}", t.len(), theta.len())));
        }
        let mut unwrapped = Vec::with_capacity(theta.len());
        for (i, &th) in theta.iter().enumerate() {
            if !th.is_finite() {
                return Err(ConfigError::new(key, format!("sample {}: theta = {th} is not finite", i + 1)));
            }
            let next = match unwrapped.last() {
                None => th,
                Some(&prev) => prev + crate::model::wrap_angle(th - prev),
            };
            unwrapped.push(next);
        }
        s.headings = Some((t.to_vec(), unwrapped));
        Ok(s)
    }

    /// The given headings linearly interpolated at `t` (inside the samples):
    /// the heading (rad) and its rate there (rad/s).
    fn heading_at(&self, t: f64) -> Option<(f64, f64)> {
        let (times, theta) = self.headings.as_ref()?;
        let i = times.partition_point(|&s| s <= t).clamp(1, times.len() - 1);
        let (t0, t1) = (times[i - 1], times[i]);
        let a = ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
        let rate = (theta[i] - theta[i - 1]) / (t1 - t0);
        Some((theta[i - 1] + a * (theta[i] - theta[i - 1]), rate))
    }

    /// Whether headings were given with the samples.
    pub fn has_headings(&self) -> bool {
        self.headings.is_some()
    }

    /// `p` turned to the direction of the given headings at `t` (the
    /// module's docs); `p` itself without headings.
    #[inline]
    fn directed(&self, p: RefPoint, t: f64) -> RefPoint {
        match self.heading_at(t) {
            Some((hint, rate)) => toward(p, hint, rate),
            None => p,
        }
    }
}

/// The point `p` of a path (its heading the tangent's, `vd ≥ 0`) moving in
/// the direction nearer the heading `hint` (rad, turning at `rate` rad/s):
/// backing where the tangent points against it, and turned from the
/// tangent to `hint` below [`HINT_SPEED`] (`ωd` from the tangent's rate to
/// `rate` alike: a robot turning on the spot keeps its turn rate).
#[inline]
pub(crate) fn toward(p: RefPoint, hint: f64, rate: f64) -> RefPoint {
    {
        let backs = (p.theta - hint).cos() < 0.0;
        let (theta, v) = if backs { (p.theta + std::f64::consts::PI, -p.v) } else { (p.theta, p.v) };
        if p.v >= HINT_SPEED {
            let (s, c) = if backs { (-p.sin_theta, -p.cos_theta) } else { (p.sin_theta, p.cos_theta) };
            return RefPoint::with_heading(p.x, p.y, crate::model::wrap_angle(theta), c, s, v, p.omega);
        }
        // Slow: the tangent of samples about a stop or a start (a spline
        // rings about a kink) turns for no motion; the headings hold.
        let w = (p.v / HINT_SPEED) * (p.v / HINT_SPEED);
        let heading = hint + w * crate::model::wrap_angle(theta - hint);
        let (s, c) = heading.sin_cos();
        RefPoint::with_heading(p.x, p.y, crate::model::wrap_angle(heading), c, s, v, rate + w * (p.omega - rate))
    }
}

impl Samples {
    /// The samples of a CSV file with columns `t, x, y` (s, m, m; further
    /// columns ignored; a first row that is not numbers is a header; blank
    /// lines and lines starting with `#` are skipped). Refusals name
    /// `reference.path` and the file's row: too few rows (fewer than
    /// [`MIN_FILE_ROWS`]), a value that is not a finite number, `t` not
    /// increasing, a step faster than [`MAX_FILE_SPEED`], a file over
    /// `MAX_CSV_BYTES` (16 MB) or not a regular file.
    pub fn from_csv(path: &std::path::Path) -> Result<Self, ConfigError> {
        let key = "reference.path";
        let text = read_bounded(path).map_err(|e| ConfigError::new(key, format!("{}: {e}", path.display())))?;
        let (mut t, mut x, mut y): (Vec<f64>, Vec<f64>, Vec<f64>) = (Vec::new(), Vec::new(), Vec::new());
        let mut rows: Vec<usize> = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let row = i + 1;
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let fields: Vec<&str> = line.split([',', ';', '\t']).map(str::trim).collect();
            let numbers: Vec<Option<f64>> = fields.iter().take(3).map(|f| f.parse::<f64>().ok()).collect();
            if rows.is_empty() && t.is_empty() && numbers.iter().all(Option::is_none) {
                continue; // the header
            }
            let bad = |what: String| ConfigError::new(key, format!("{} row {row}: {what}", path.display()));
            if fields.len() < 3 {
                return Err(bad(format!("needs 3 columns t, x, y, not {}", fields.len())));
            }
            let mut v = [0.0; 3];
            for (c, name) in ["t", "x", "y"].iter().enumerate() {
                v[c] =
                    numbers[c].filter(|n| n.is_finite()).ok_or_else(|| bad(format!("{name} = {:?} is not a finite number", fields[c])))?;
            }
            if let (Some(&tp), Some(&xp), Some(&yp)) = (t.last(), x.last(), y.last()) {
                if v[0] <= tp {
                    return Err(bad(format!("t = {} s does not increase (after {tp} s)", v[0])));
                }
                let speed = (v[1] - xp).hypot(v[2] - yp) / (v[0] - tp);
                if speed > MAX_FILE_SPEED {
                    return Err(bad(format!("the step from the row before implies {speed:.4} m/s, over {MAX_FILE_SPEED} m/s")));
                }
            }
            t.push(v[0]);
            x.push(v[1]);
            y.push(v[2]);
            rows.push(row);
        }
        if t.len() < MIN_FILE_ROWS {
            return Err(ConfigError::new(
                key,
                format!("{} has {} rows of samples; a path takes at least {MIN_FILE_ROWS}", path.display(), t.len()),
            ));
        }
        Self::new(key, &t, &x, &y)
    }

    /// First and last sample times, s.
    pub fn span(&self) -> (f64, f64) {
        (self.first, self.last)
    }

    /// The point at `t`.
    #[inline]
    fn point(&self, t: f64, hint: &mut usize) -> RefPoint {
        let inside = t.clamp(self.first, self.last);
        let j = self.curve.jet(inside, hint);
        if inside != t {
            // At rest on an end point, heading as the path there.
            let p = self.directed(RefPoint::from_jet(j), inside);
            return RefPoint::with_heading(j[0][0], j[0][1], p.theta, p.cos_theta, p.sin_theta, 0.0, 0.0);
        }
        let mut p = RefPoint::from_jet(j);
        if p.v < REST_SPEED {
            p.omega *= (p.v / REST_SPEED) * (p.v / REST_SPEED);
        }
        self.directed(p, t)
    }
}

impl Samples {
    /// [`Reference::sample`]'s points: the spline in t where it moves well
    /// clear of rest, [`Samples::at`] elsewhere.
    #[inline]
    fn sample_points(&self, t0: f64, dt: f64, out: &mut [RefPoint]) {
        if self.headings.is_some() {
            for (k, r) in out.iter_mut().enumerate() {
                *r = self.at(t0 + k as f64 * dt);
            }
            return;
        }
        let param = |k: usize| {
            let t = t0 + k as f64 * dt;
            (t >= self.first && t <= self.last).then_some((t, 1.0))
        };
        // Below 1 mm/s, where `at` damps the turn rate, `at` itself.
        super::sample_spline(out, &self.curve, param, REST_SPEED, |k| self.at(t0 + k as f64 * dt));
    }
}

impl Reference for Samples {
    fn at(&self, t: f64) -> RefPoint {
        self.point(t, &mut 0)
    }

    /// The points of [`Samples::at`] without an `atan2` per point where the
    /// path moves (the shared spline sampler), compiled for AVX2 and FMA
    /// where the CPU has them.
    fn sample(&self, t0: f64, dt: f64, out: &mut [RefPoint]) {
        self.sample_points(t0, dt, out)
    }

    fn jet(&self, t: f64) -> [[f64; 2]; 3] {
        let inside = t.clamp(self.first, self.last);
        let j = self.curve.jet(inside, &mut 0);
        if inside != t {
            return [j[0], [0.0; 2], [0.0; 2]];
        }
        [j[0], j[1], j[2]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_csv_over_the_limit_or_not_a_regular_file_is_refused_unread() {
        let dir = std::env::temp_dir().join(format!("delaytrack-samples-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let big = dir.join("big.csv");
        // A sparse file one byte over the limit: nothing is written, and
        // nothing is read from it.
        std::fs::File::create(&big).unwrap().set_len(MAX_CSV_BYTES + 1).unwrap();
        let e = Samples::from_csv(&big).unwrap_err().to_string();
        assert!(e.contains("reference.path") && e.contains("larger than 16000000 bytes"), "{e}");
        let e = Samples::from_csv(&dir).unwrap_err().to_string();
        assert!(e.contains("not a regular file"), "{e}");
        #[cfg(unix)]
        {
            let e = Samples::from_csv(std::path::Path::new("/dev/zero")).unwrap_err().to_string();
            assert!(e.contains("not a regular file"), "{e}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A circle of radius 0.5 m at 0.2 rad/s, counterclockwise, sampled
    /// every 20 ms for 20 s: `(t, x, y)` and its tangent's heading.
    fn circle() -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
        let t: Vec<f64> = (0..=1000).map(|k| k as f64 * 0.02).collect();
        let x = t.iter().map(|&s| 0.5 * (0.2 * s).cos()).collect();
        let y = t.iter().map(|&s| 0.5 * (0.2 * s).sin()).collect();
        let theta = t.iter().map(|&s| 0.2 * s + std::f64::consts::FRAC_PI_2).collect();
        (t, x, y, theta)
    }

    #[test]
    fn headings_along_the_path_change_nothing_and_against_it_make_the_robot_back() {
        let (t, x, y, theta) = circle();
        let plain = Samples::new("t", &t, &x, &y).unwrap();
        let along = Samples::with_headings("theta", &t, &x, &y, &theta).unwrap();
        // The robot facing backward as it goes (its heading the tangent's + π).
        let back: Vec<f64> = theta.iter().map(|th| th + std::f64::consts::PI).collect();
        let backing = Samples::with_headings("theta", &t, &x, &y, &back).unwrap();
        for k in 50..950 {
            let s = k as f64 * 0.0201;
            let (p, a, b) = (plain.at(s), along.at(s), backing.at(s));
            assert_eq!((a.x, a.y, a.theta, a.v, a.omega), (p.x, p.y, p.theta, p.v, p.omega));
            // Exact to the spline's error: vd = ±r·ω, ωd = ω, θd = the robot's.
            assert!((p.v - 0.1).abs() < 1e-6 && (b.v + 0.1).abs() < 1e-6, "{} {}", p.v, b.v);
            assert!((b.omega - 0.2).abs() < 1e-5, "{}", b.omega);
            assert!(crate::model::wrap_angle(b.theta - (0.2 * s + 1.5 * std::f64::consts::PI)).abs() < 1e-6);
            assert!((b.cos_theta - b.theta.cos()).abs() < 1e-12 && (b.sin_theta - b.theta.sin()).abs() < 1e-12);
            let mut block = [RefPoint::default(); 1];
            backing.sample(s, 0.01, &mut block);
            assert_eq!(block[0], b);
        }
    }

    #[test]
    fn below_the_hint_speed_the_headings_hold() {
        // Standing at the origin with a wobble of a micrometre, facing 1 rad:
        // the tangent turns every way, the heading is the given one.
        let t: Vec<f64> = (0..=100).map(|k| k as f64 * 0.02).collect();
        let x: Vec<f64> = t.iter().map(|&s| 1e-6 * (7.0 * s).sin()).collect();
        let y: Vec<f64> = t.iter().map(|&s| 1e-6 * (5.0 * s).cos()).collect();
        let theta = vec![1.0; t.len()];
        let s = Samples::with_headings("theta", &t, &x, &y, &theta).unwrap();
        for k in 0..200 {
            let p = s.at(k as f64 * 0.01 + 0.003);
            assert!((p.theta - 1.0).abs() < 1e-6 && p.omega.abs() < 1e-6, "{} {}", p.theta, p.omega);
        }
        // Turning on the spot at 1 rad/s: the heading and its rate are the samples'.
        let spin: Vec<f64> = t.iter().map(|&s| 1.0 + s).collect();
        let s = Samples::with_headings("theta", &t, &x, &y, &spin).unwrap();
        for k in 0..190 {
            let u = k as f64 * 0.01 + 0.003;
            let p = s.at(u);
            assert!((p.theta - (1.0 + u)).abs() < 1e-6 && (p.omega - 1.0).abs() < 1e-6, "{} {}", p.theta, p.omega);
        }
        let e = Samples::with_headings("theta", &t, &x, &y, &theta[1..]).unwrap_err().to_string();
        assert!(e.starts_with("theta: t and theta must have one length"), "{e}");
        let mut bad = theta.clone();
        bad[3] = f64::NAN;
        let e = Samples::with_headings("theta", &t, &x, &y, &bad).unwrap_err().to_string();
        assert!(e.contains("sample 4: theta = NaN is not finite"), "{e}");
    }
}
