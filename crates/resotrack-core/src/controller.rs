//! The controller's difference equation: a discrete state space of order up to `N`,
//! one `step(e) -> u` per sample. K_x(z) of Fig. 1: e = x_ref − x in V, u in V.

use crate::error::{all_finite, finite, Error};
use nalgebra::{SMatrix, SVector};

/// A discrete LTI controller x(t+1) = A x(t) + B e(t), u(t) = C x(t) + D e(t).
///
/// A controller of lower order than `N` is padded with decoupled zero states,
/// which changes no output bit.
///
/// ```
/// use resotrack_core::controller::Controller;
/// // u(t) = 0.5 e(t) + 0.5 e(t-1): the FIR (0.5 + 0.5 z⁻¹) / 1
/// let mut k = Controller::<4>::from_tf(&[0.5, 0.5], &[1.0, 0.0]).unwrap();
/// assert_eq!(k.step(1.0).unwrap(), 0.5);
/// assert_eq!(k.step(0.0).unwrap(), 0.5);
/// assert_eq!(k.step(0.0).unwrap(), 0.0);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct Controller<const N: usize> {
    a: SMatrix<f64, N, N>,
    b: SVector<f64, N>,
    c: SVector<f64, N>,
    d: f64,
    x: SVector<f64, N>,
}

impl<const N: usize> Controller<N> {
    /// From a state space of order `order` ≤ N: `a` row-major (order × order), `b`, `c` (order), `d`.
    pub fn from_ss(a: &[f64], b: &[f64], c: &[f64], d: f64, order: usize) -> Result<Self, Error> {
        if order > N {
            return Err(Error::OutOfRange {
                field: "order",
                expected: "at most the core's maximum controller order",
            });
        }
        if a.len() != order * order {
            return Err(Error::Length {
                field: "A",
                expected: order * order,
                got: a.len(),
            });
        }
        if b.len() != order {
            return Err(Error::Length {
                field: "B",
                expected: order,
                got: b.len(),
            });
        }
        if c.len() != order {
            return Err(Error::Length {
                field: "C",
                expected: order,
                got: c.len(),
            });
        }
        all_finite("A", a)?;
        all_finite("B", b)?;
        all_finite("C", c)?;
        finite("D", d)?;
        let mut k = Self::zero();
        for i in 0..order {
            for j in 0..order {
                k.a[(i, j)] = a[i * order + j];
            }
            k.b[i] = b[i];
            k.c[i] = c[i];
        }
        k.d = d;
        Ok(k)
    }

    /// The same controller (coefficients and state) with room for `M` states: refused
    /// if a state beyond `M` is coupled (the controller's order exceeds `M`).
    pub fn resized<const M: usize>(&self) -> Result<Controller<M>, Error> {
        let coupled = |i: usize| {
            self.b[i] != 0.0
                || self.c[i] != 0.0
                || self.x[i] != 0.0
                || (0..N).any(|j| self.a[(i, j)] != 0.0 || self.a[(j, i)] != 0.0)
        };
        if (M..N).any(coupled) {
            return Err(Error::OutOfRange {
                field: "controller",
                expected: "of an order the closed loop holds",
            });
        }
        let mut k = Controller::<M>::zero();
        for i in 0..M.min(N) {
            for j in 0..M.min(N) {
                k.a[(i, j)] = self.a[(i, j)];
            }
            k.b[i] = self.b[i];
            k.c[i] = self.c[i];
            k.x[i] = self.x[i];
        }
        k.d = self.d;
        Ok(k)
    }

    /// From a transfer function num(z)/den(z), coefficients in descending powers
    /// of z (as `scipy.signal.lfilter`'s b and a), realised in the transposed
    /// direct form II that lfilter uses (observer canonical form).
    pub fn from_tf(num: &[f64], den: &[f64]) -> Result<Self, Error> {
        if den.is_empty() {
            return Err(Error::Length {
                field: "den",
                expected: 1,
                got: 0,
            });
        }
        if num.len() > den.len() {
            return Err(Error::OutOfRange {
                field: "num",
                expected: "no longer than den (a proper transfer function)",
            });
        }
        all_finite("num", num)?;
        all_finite("den", den)?;
        let a0 = den[0];
        if a0 == 0.0 {
            return Err(Error::OutOfRange {
                field: "den",
                expected: "den[0] != 0",
            });
        }
        let order = den.len() - 1;
        if order > N {
            return Err(Error::OutOfRange {
                field: "den",
                expected: "of order at most the core's maximum controller order",
            });
        }
        // Pad num on the left to den's length.
        let mut bn = [0.0; 16];
        let off = den.len() - num.len();
        if den.len() > bn.len() {
            return Err(Error::Length {
                field: "den",
                expected: bn.len(),
                got: den.len(),
            });
        }
        for (i, v) in num.iter().enumerate() {
            bn[off + i] = v / a0;
        }
        let mut k = Self::zero();
        let d = bn[0];
        for i in 0..order {
            let ai = den[i + 1] / a0;
            k.a[(i, 0)] = -ai;
            if i + 1 < order {
                k.a[(i, i + 1)] = 1.0;
            }
            k.b[i] = bn[i + 1] - ai * d;
        }
        if order > 0 {
            k.c[0] = 1.0;
        }
        k.d = d;
        Ok(k)
    }

    fn zero() -> Self {
        Self {
            a: SMatrix::zeros(),
            b: SVector::zeros(),
            c: SVector::zeros(),
            d: 0.0,
            x: SVector::zeros(),
        }
    }

    /// One sample: the actuation u(t) for the error e(t). Refuses non-finite e.
    #[inline]
    pub fn step(&mut self, e: f64) -> Result<f64, Error> {
        finite("e", e)?;
        Ok(self.step_finite(e))
    }

    #[inline]
    pub(crate) fn step_finite(&mut self, e: f64) -> f64 {
        let u = self.c.dot(&self.x) + self.d * e;
        self.x = self.a * self.x + self.b * e;
        u
    }

    /// Zeroes the controller state.
    pub fn reset(&mut self) {
        self.x = SVector::zeros();
    }

    /// The controller state x(t).
    pub fn state(&self) -> &SVector<f64, N> {
        &self.x
    }
}

/// Snapshots ([`crate::snapshot`]): N, A, B, C, D and the state x.
impl<const N: usize> Controller<N> {
    const TAG: u64 = crate::snapshot::tag(b"CTRL v1 ");

    /// Writes the coefficients and the state as words; [`Controller::restore`] reads them back.
    pub fn save(&self, out: &mut impl FnMut(u64)) {
        use crate::snapshot::{put_f64, put_f64s};
        let Self { a, b, c, d, x } = self;
        out(Self::TAG);
        out(N as u64);
        put_f64s(out, a.iter());
        put_f64s(out, b.iter());
        put_f64s(out, c.iter());
        put_f64(out, *d);
        put_f64s(out, x.iter());
    }

    /// The controller [`Controller::save`] wrote (of the same N); refuses a
    /// snapshot of another type or size, cut short, or with non-finite values.
    pub fn restore(r: &mut crate::snapshot::Reader<'_>) -> Result<Self, Error> {
        r.expect(Self::TAG)?;
        r.expect(N as u64)?;
        let mut k = Self::zero();
        for v in k.a.iter_mut().chain(k.b.iter_mut()).chain(k.c.iter_mut()) {
            *v = r.f64()?;
        }
        k.d = r.f64()?;
        for v in k.x.iter_mut() {
            *v = r.f64()?;
        }
        all_finite("state", k.a.as_slice())?;
        all_finite("state", k.b.as_slice())?;
        all_finite("state", k.c.as_slice())?;
        all_finite("state", k.x.as_slice())?;
        finite("state", k.d)?;
        Ok(k)
    }
}
