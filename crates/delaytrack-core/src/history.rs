//! Stored pasts of the delay system: fixed-capacity ring buffers of rows and
//! cubic Hermite interpolation between stored points.
//!
//! The buffers are sized once; pushing never allocates.

/// A ring buffer of at least `capacity` rows of `width` numbers each,
/// indexed by an absolute (ever-increasing) row number. Row `k` is available
/// while `k > newest − capacity`.
///
/// The row count is rounded up to a power of two so that indexing is a
/// mask, not a division (lookups sit on the integrator's hot path).
#[derive(Debug, Clone)]
pub struct RingBuffer {
    width: usize,
    capacity: usize,
    mask: usize,
    data: Vec<f64>,
}

impl RingBuffer {
    /// A buffer able to hold at least the last `capacity` rows.
    pub fn new(width: usize, capacity: usize) -> Self {
        let capacity = capacity.max(1).next_power_of_two();
        Self { width, capacity, mask: capacity - 1, data: vec![0.0; width * capacity] }
    }

    /// Number of rows held (a power of two).
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Row `k` (absolute index).
    #[inline]
    pub fn row(&self, k: usize) -> &[f64] {
        let i = (k & self.mask) * self.width;
        &self.data[i..i + self.width]
    }

    /// Mutable row `k` (absolute index); writing it overwrites row `k − capacity`.
    #[inline]
    pub fn row_mut(&mut self, k: usize) -> &mut [f64] {
        let i = (k & self.mask) * self.width;
        &mut self.data[i..i + self.width]
    }

    /// Sets every row to `value` (a buffer of width 0 has nothing to set).
    ///
    /// # Panics
    /// If `value` is not one row long (`width` numbers).
    pub fn fill_rows(&mut self, value: &[f64]) {
        assert_eq!(value.len(), self.width, "a row of this buffer has {} numbers", self.width);
        if self.width == 0 {
            return;
        }
        for row in self.data.chunks_exact_mut(self.width) {
            row.copy_from_slice(value);
        }
    }
}

/// Cubic Hermite interpolation on one step of length `dt` between
/// `(y0, d0)` at its start and `(y1, d1)` at its end, at fraction `s ∈ [0, 1]`.
///
/// With exact endpoint values and derivatives the error is O(dt⁴), which
/// keeps a fourth-order Runge–Kutta method fourth order on a delay system.
#[inline]
pub fn hermite(y0: f64, d0: f64, y1: f64, d1: f64, dt: f64, s: f64) -> f64 {
    let s2 = s * s;
    let s3 = s2 * s;
    let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
    let h10 = s3 - 2.0 * s2 + s;
    let h01 = -2.0 * s3 + 3.0 * s2;
    let h11 = s3 - s2;
    h00 * y0 + h10 * dt * d0 + h01 * y1 + h11 * dt * d1
}

/// [`hermite`] at the midpoint (`s = 1/2`), the only point RK4 needs:
/// `(y0 + y1)/2 + dt (d0 − d1)/8`.
#[inline]
pub fn hermite_mid(y0: f64, d0: f64, y1: f64, d1: f64, dt: f64) -> f64 {
    0.5 * (y0 + y1) + 0.125 * dt * (d0 - d1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ring_buffer_wraps() {
        let mut b = RingBuffer::new(2, 3);
        for k in 0..7 {
            b.row_mut(k).copy_from_slice(&[k as f64, -(k as f64)]);
        }
        assert_eq!(b.row(6), &[6.0, -6.0]);
        assert_eq!(b.row(4), &[4.0, -4.0]);
        b.fill_rows(&[1.5, 2.5]);
        assert!((0..b.capacity()).all(|k| b.row(k) == [1.5, 2.5]));
        // A buffer of width 0 holds nothing and fills without complaint.
        let mut empty = RingBuffer::new(0, 3);
        empty.fill_rows(&[]);
        assert_eq!(empty.row(5), &[] as &[f64]);
    }

    #[test]
    fn hermite_is_exact_on_cubics() {
        let f = |t: f64| 2.0 * t * t * t - t * t + 0.5 * t - 3.0;
        let df = |t: f64| 6.0 * t * t - 2.0 * t + 0.5;
        let (a, dt) = (0.3, 0.2);
        for &s in &[0.0, 0.25, 0.5, 0.9, 1.0] {
            let got = hermite(f(a), df(a), f(a + dt), df(a + dt), dt, s);
            assert!((got - f(a + s * dt)).abs() < 1e-14);
        }
        let mid = hermite_mid(f(a), df(a), f(a + dt), df(a + dt), dt);
        assert!((mid - f(a + 0.5 * dt)).abs() < 1e-14);
    }

    #[test]
    fn hermite_error_is_fourth_order() {
        // On exp (all derivatives non-zero), halving dt divides the midpoint
        // error by 2⁴ = 16: the error is dt⁴ f''''/384.
        let err = |dt: f64| (hermite_mid(1.0, 1.0, dt.exp(), dt.exp(), dt) - (0.5 * dt).exp()).abs();
        let ratio = err(0.1) / err(0.05);
        assert!((ratio - 16.0).abs() < 0.5, "{ratio}");
    }
}
