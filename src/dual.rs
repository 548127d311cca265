//! Forward-mode automatic differentiation: a value with `K` partial derivatives.
//!
//! The dynamics are written once, generic over [`Real`], and evaluated either on
//! `f64` or on [`Dual`] to get exact state Jacobians (no finite differences).

use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

/// The scalar operations the dynamics need.
pub trait Real:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + Mul<f64, Output = Self>
{
    fn cst(v: f64) -> Self;
    fn val(self) -> f64;
    fn sin_cos(self) -> (Self, Self);
}

impl Real for f64 {
    #[inline]
    fn cst(v: f64) -> Self {
        v
    }
    #[inline]
    fn val(self) -> f64 {
        self
    }
    #[inline]
    fn sin_cos(self) -> (Self, Self) {
        f64::sin_cos(self)
    }
}

/// A value `v` and its gradient `d` with respect to `K` seeded inputs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dual<const K: usize> {
    pub v: f64,
    pub d: [f64; K],
}

impl<const K: usize> Dual<K> {
    /// The `i`-th seeded input with value `v`.
    pub fn var(v: f64, i: usize) -> Self {
        let mut d = [0.0; K];
        d[i] = 1.0;
        Dual { v, d }
    }
}

impl<const K: usize> Add for Dual<K> {
    type Output = Self;
    #[inline]
    fn add(mut self, o: Self) -> Self {
        self.v += o.v;
        for i in 0..K {
            self.d[i] += o.d[i];
        }
        self
    }
}
impl<const K: usize> Sub for Dual<K> {
    type Output = Self;
    #[inline]
    fn sub(mut self, o: Self) -> Self {
        self.v -= o.v;
        for i in 0..K {
            self.d[i] -= o.d[i];
        }
        self
    }
}
impl<const K: usize> Mul for Dual<K> {
    type Output = Self;
    #[inline]
    fn mul(self, o: Self) -> Self {
        let mut d = [0.0; K];
        for (i, di) in d.iter_mut().enumerate() {
            *di = self.d[i] * o.v + self.v * o.d[i];
        }
        Dual { v: self.v * o.v, d }
    }
}
impl<const K: usize> Mul<f64> for Dual<K> {
    type Output = Self;
    #[inline]
    fn mul(mut self, s: f64) -> Self {
        self.v *= s;
        for i in 0..K {
            self.d[i] *= s;
        }
        self
    }
}
impl<const K: usize> Div for Dual<K> {
    type Output = Self;
    #[inline]
    fn div(self, o: Self) -> Self {
        let inv = 1.0 / o.v;
        let v = self.v * inv;
        let mut d = [0.0; K];
        for (i, di) in d.iter_mut().enumerate() {
            *di = (self.d[i] - v * o.d[i]) * inv;
        }
        Dual { v, d }
    }
}
impl<const K: usize> Neg for Dual<K> {
    type Output = Self;
    #[inline]
    fn neg(self) -> Self {
        self * -1.0
    }
}
impl<const K: usize> AddAssign for Dual<K> {
    #[inline]
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}
impl<const K: usize> SubAssign for Dual<K> {
    #[inline]
    fn sub_assign(&mut self, o: Self) {
        *self = *self - o;
    }
}

impl<const K: usize> Real for Dual<K> {
    #[inline]
    fn cst(v: f64) -> Self {
        Dual { v, d: [0.0; K] }
    }
    #[inline]
    fn val(self) -> f64 {
        self.v
    }
    #[inline]
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = self.v.sin_cos();
        let mut ds = [0.0; K];
        let mut dc = [0.0; K];
        for i in 0..K {
            ds[i] = c * self.d[i];
            dc[i] = -s * self.d[i];
        }
        (Dual { v: s, d: ds }, Dual { v: c, d: dc })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivative_of_a_product_of_trig_and_quotient() {
        // g(x, y) = sin(x) * y / (1 + x^2): compare with the hand-derived gradient.
        let (x, y) = (0.7, -1.3);
        let dx = Dual::<2>::var(x, 0);
        let dy = Dual::<2>::var(y, 1);
        let (s, _) = dx.sin_cos();
        let g = s * dy / (Dual::cst(1.0) + dx * dx);
        let den = 1.0 + x * x;
        let gx = (x.cos() * y * den - x.sin() * y * 2.0 * x) / (den * den);
        let gy = x.sin() / den;
        assert!((g.d[0] - gx).abs() < 1e-15 && (g.d[1] - gy).abs() < 1e-15);
    }
}
