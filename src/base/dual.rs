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
    /// Square root (of a positive value).
    fn sqrt(self) -> Self;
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
    #[inline]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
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
    #[inline]
    fn sqrt(self) -> Self {
        let r = self.v.sqrt();
        let k = 0.5 / r;
        let mut d = [0.0; K];
        for i in 0..K {
            d[i] = k * self.d[i];
        }
        Dual { v: r, d }
    }
}

/// A value with its gradient and Hessian with respect to `K` seeded inputs: forward-mode
/// AD of second order, for the exact Hessians of the direct transcription. The Hessian's
/// lower triangle is packed row by row into `H = K (K + 1) / 2` entries ([`Jet::hess`]);
/// `H` is a parameter of its own because stable Rust cannot compute it from `K`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Jet<const K: usize, const H: usize> {
    pub v: f64,
    pub g: [f64; K],
    pub h: [f64; H],
}

/// Index of (i, j), j <= i, in a packed lower triangle.
#[inline(always)]
const fn tri(i: usize, j: usize) -> usize {
    i * (i + 1) / 2 + j
}

impl<const K: usize, const H: usize> Jet<K, H> {
    /// The `i`-th seeded input with value `v`.
    pub fn var(v: f64, i: usize) -> Self {
        let mut j = Self::cst(v);
        j.g[i] = 1.0;
        j
    }
    /// d2/dx_a dx_b (either order).
    #[inline]
    pub fn hess(&self, a: usize, b: usize) -> f64 {
        self.h[tri(a.max(b), a.min(b))]
    }
    /// phi(self) for a scalar function with phi, phi', phi'' at the value given.
    #[inline(always)]
    fn chain_rule(self, f: f64, f1: f64, f2: f64) -> Self {
        let mut out = Self::cst(f);
        for i in 0..K {
            out.g[i] = f1 * self.g[i];
        }
        let mut k = 0;
        for i in 0..K {
            let gi = f2 * self.g[i];
            for j in 0..=i {
                out.h[k] = f1 * self.h[k] + gi * self.g[j];
                k += 1;
            }
        }
        out
    }
}

impl<const K: usize, const H: usize> Add for Jet<K, H> {
    type Output = Self;
    #[inline(always)]
    fn add(mut self, o: Self) -> Self {
        self.v += o.v;
        for i in 0..K {
            self.g[i] += o.g[i];
        }
        for k in 0..H {
            self.h[k] += o.h[k];
        }
        self
    }
}
impl<const K: usize, const H: usize> Sub for Jet<K, H> {
    type Output = Self;
    #[inline(always)]
    fn sub(mut self, o: Self) -> Self {
        self.v -= o.v;
        for i in 0..K {
            self.g[i] -= o.g[i];
        }
        for k in 0..H {
            self.h[k] -= o.h[k];
        }
        self
    }
}
impl<const K: usize, const H: usize> Mul for Jet<K, H> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        let mut out = Self::cst(self.v * o.v);
        for i in 0..K {
            out.g[i] = self.g[i] * o.v + self.v * o.g[i];
        }
        let mut k = 0;
        for i in 0..K {
            let (a, b) = (self.g[i], o.g[i]);
            for j in 0..=i {
                out.h[k] = self.h[k] * o.v + self.v * o.h[k] + a * o.g[j] + self.g[j] * b;
                k += 1;
            }
        }
        out
    }
}
impl<const K: usize, const H: usize> Mul<f64> for Jet<K, H> {
    type Output = Self;
    #[inline(always)]
    fn mul(mut self, s: f64) -> Self {
        self.v *= s;
        for i in 0..K {
            self.g[i] *= s;
        }
        for k in 0..H {
            self.h[k] *= s;
        }
        self
    }
}
impl<const K: usize, const H: usize> Div for Jet<K, H> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        // a / b = a * (1 / b), with (1/b)' = -1/b^2, (1/b)'' = 2/b^3.
        let r = 1.0 / o.v;
        self * o.chain_rule(r, -r * r, 2.0 * r * r * r)
    }
}
impl<const K: usize, const H: usize> Neg for Jet<K, H> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self * -1.0
    }
}
impl<const K: usize, const H: usize> AddAssign for Jet<K, H> {
    #[inline(always)]
    fn add_assign(&mut self, o: Self) {
        self.v += o.v;
        for i in 0..K {
            self.g[i] += o.g[i];
        }
        for k in 0..H {
            self.h[k] += o.h[k];
        }
    }
}
impl<const K: usize, const H: usize> SubAssign for Jet<K, H> {
    #[inline(always)]
    fn sub_assign(&mut self, o: Self) {
        self.v -= o.v;
        for i in 0..K {
            self.g[i] -= o.g[i];
        }
        for k in 0..H {
            self.h[k] -= o.h[k];
        }
    }
}

impl<const K: usize, const H: usize> Real for Jet<K, H> {
    #[inline(always)]
    fn cst(v: f64) -> Self {
        debug_assert_eq!(H, K * (K + 1) / 2, "Jet<K, H> needs H = K (K + 1) / 2");
        Jet {
            v,
            g: [0.0; K],
            h: [0.0; H],
        }
    }
    #[inline(always)]
    fn val(self) -> f64 {
        self.v
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = self.v.sin_cos();
        (self.chain_rule(s, c, -s), self.chain_rule(c, -s, -c))
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        let r = self.v.sqrt();
        self.chain_rule(r, 0.5 / r, -0.25 / (r * self.v))
    }
}

/// A value and one directional derivative, over any [`Real`]: `Tangent<Dual<K>>` gives
/// the rate d/dt of a function along q' and that rate's gradient (e.g. the clearance rate
/// at a touch point and its derivatives with respect to switch times).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tangent<T> {
    pub v: T,
    pub d: T,
}

impl<T: Real> Tangent<T> {
    /// The value `v` moving at rate `d`.
    pub fn new(v: T, d: T) -> Self {
        Tangent { v, d }
    }
}

impl<T: Real> Add for Tangent<T> {
    type Output = Self;
    #[inline]
    fn add(self, o: Self) -> Self {
        Tangent::new(self.v + o.v, self.d + o.d)
    }
}
impl<T: Real> Sub for Tangent<T> {
    type Output = Self;
    #[inline]
    fn sub(self, o: Self) -> Self {
        Tangent::new(self.v - o.v, self.d - o.d)
    }
}
impl<T: Real> Mul for Tangent<T> {
    type Output = Self;
    #[inline]
    fn mul(self, o: Self) -> Self {
        Tangent::new(self.v * o.v, self.d * o.v + self.v * o.d)
    }
}
impl<T: Real> Mul<f64> for Tangent<T> {
    type Output = Self;
    #[inline]
    fn mul(self, s: f64) -> Self {
        Tangent::new(self.v * s, self.d * s)
    }
}
impl<T: Real> Div for Tangent<T> {
    type Output = Self;
    #[inline]
    fn div(self, o: Self) -> Self {
        let q = self.v / o.v;
        Tangent::new(q, (self.d - q * o.d) / o.v)
    }
}
impl<T: Real> Neg for Tangent<T> {
    type Output = Self;
    #[inline]
    fn neg(self) -> Self {
        Tangent::new(-self.v, -self.d)
    }
}
impl<T: Real> AddAssign for Tangent<T> {
    #[inline]
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}
impl<T: Real> SubAssign for Tangent<T> {
    #[inline]
    fn sub_assign(&mut self, o: Self) {
        *self = *self - o;
    }
}
impl<T: Real> Real for Tangent<T> {
    #[inline]
    fn cst(v: f64) -> Self {
        Tangent::new(T::cst(v), T::cst(0.0))
    }
    #[inline]
    fn val(self) -> f64 {
        self.v.val()
    }
    #[inline]
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = self.v.sin_cos();
        (Tangent::new(s, c * self.d), Tangent::new(c, -(s * self.d)))
    }
    #[inline]
    fn sqrt(self) -> Self {
        let r = self.v.sqrt();
        Tangent::new(r, self.d / (r * 2.0))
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

    #[test]
    fn jet_hessian_matches_the_hand_derived_one() {
        // g(x, y) = sqrt(x^2 + y) * sin(y) / x: its gradient and Hessian against central
        // differences of the Dual gradient (an independent first-order AD).
        let (x, y) = (0.8, 0.3);
        fn g<T: Real>(x: T, y: T) -> T {
            let (s, _) = y.sin_cos();
            (x * x + y).sqrt() * s / x
        }
        let j = g(Jet::<2, 3>::var(x, 0), Jet::<2, 3>::var(y, 1));
        let d = g(Dual::<2>::var(x, 0), Dual::<2>::var(y, 1));
        assert!((j.v - d.v).abs() < 1e-15);
        for i in 0..2 {
            assert!((j.g[i] - d.d[i]).abs() < 1e-15, "gradient {i}");
        }
        let e = 1e-5;
        for c in 0..2 {
            let at = |s: f64| {
                let (xx, yy) = if c == 0 { (x + s, y) } else { (x, y + s) };
                g(Dual::<2>::var(xx, 0), Dual::<2>::var(yy, 1)).d
            };
            let (p, m) = (at(e), at(-e));
            for r in 0..2 {
                let fd = (p[r] - m[r]) / (2.0 * e);
                // Central differences of an exact gradient: error ~ e^2 |g'''| ~ 1e-10.
                let h = j.hess(r, c);
                assert!((h - fd).abs() < 1e-9, "H[{r}][{c}] {h} vs {fd}");
            }
        }

        // A tangent over a dual: the directional derivative along (1, -2) and its gradient.
        let t = g(
            Tangent::new(Dual::<2>::var(x, 0), Dual::cst(1.0)),
            Tangent::new(Dual::<2>::var(y, 1), Dual::cst(-2.0)),
        );
        let dir = j.g[0] - 2.0 * j.g[1];
        assert!((t.d.v - dir).abs() < 1e-15);
        let hs = |a: usize, b: usize| j.hess(a, b);
        for i in 0..2 {
            let want = hs(i, 0) - 2.0 * hs(i, 1);
            assert!((t.d.d[i] - want).abs() < 1e-13, "{} vs {want}", t.d.d[i]);
        }
    }
}
