//! The estimator stage (prefilter L(q) + the RPE recursion of eqs. (4)-(7)) in
//! float32, for a card whose FPU has single precision only.
//!
//! The trap (issue #14): in the z-domain model (6) the complex pole sits at radius
//! 0.999993 and f1, f2, f3 are near −1.19, 1.32, −0.40, where one float32 step is
//! 1.2e-7 (0.004 rad/s of ω̂ on f1); the per-sample increments of a slowly tracking
//! estimator are orders of magnitude below that, so a float32 θ̂ rounds them away
//! and freezes. How θ̂ is held is therefore a setting here ([`Accumulation`]):
//!
//! - [`Accumulation::Plain`]: θ̂ in float32, as a generic port would hold it
//!   (the baseline the issue predicts to fail);
//! - [`Accumulation::Delta`]: θ̂ = θ₀ + δ, θ₀ a float32 pair (hi + lo, 48 bits)
//!   fixed at construction and δ in float32: δ is small, so its float32 step is too
//!   (1e-10 at 40 rad/s from θ₀ instead of 1.2e-7);
//! - [`Accumulation::Compensated`]: as `Delta`, and each increment of δ is added
//!   by an error-free TwoSum into δ + c (c the rounding error carried to the next
//!   sample), so nothing is lost however small the increment.
//!
//! P is the second trap ([`Factor`]): its unexcited directions grow to 10-50 while
//! its excited ones are ~1e-3, and their per-sample changes are below a float32
//! step of P's entries; P is held as U D Uᵀ (Bierman, Agee-Turner), D as a TwoSum
//! pair, the random walk added every [`Q_LUMP`] samples.
//!
//! Everything per sample is float32; the float64 arithmetic is in the constructor
//! (splitting θ₀, the nominal pole and the stability margins of θ₀) and in the
//! projecting guard's rare path (an update that would be unstable). The
//! stability guard (Jury's test) and the pole read-out of eq. (8) are written as
//! deviations from θ₀ too ([`Stability32`], [`Pole32`]), for the same reason: the
//! complex pair's stability margin 1 − f3² − |f2 − f1 f3| ≈ 1e-5 and the pole's
//! angle ω Ts = 1.16 rad (one float32 step = 0.0075 rad/s) are not resolved in
//! float32 from θ̂ directly.
//!
//! The forms: every one of [`RpeConfig`]: both gains ([`Gain`]), the three
//! regressors, the Huber clip, the trace and step bounds and both guards (the
//! projecting guard's rare path computes the projection in float64).

use nalgebra::{Complex, SMatrix};

use crate::error::{all_finite, Error};
use crate::pole::{complex_pole, is_stable, unit_pole};
use crate::estimator::{Prefilter, Stage};
use crate::rpe::{CovStore, Counts, DenseMil, History, MilNext, ResetTheta, Rpe, RpeConfig, Terms, ThetaStore};
use crate::tracker::N_THETA;

const N: usize = N_THETA;
const NB: usize = N - 3;

/// How θ̂ is held in float32 (see the module's text).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Accumulation {
    /// θ̂ in float32.
    Plain,
    /// θ̂ = θ₀ + δ, δ in float32.
    Delta,
    /// θ̂ = θ₀ + δ + c, δ updated by TwoSum with the rounding error c carried.
    Compensated,
}

/// How the covariance P is held in float32.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Factor {
    /// P itself, updated as in float64 (eq. (7) on one triangle, mirrored).
    Dense,
    /// P = U D Uᵀ (U unit upper triangular, D diagonal): Bierman's measurement
    /// update and, for the random walk, Agee-Turner's rank-one updates (every
    /// [`Q_LUMP`] samples). Written for
    /// the single-precision computers of the 1970s: P's excited directions (~1e-3)
    /// and its unexcited ones (~10) are kept apart in D instead of being differences
    /// of entries of P, which float32 does not resolve.
    Ud,
}

/// Entries of U above its unit diagonal (U is N × N unit upper triangular).
const NU: usize = N * (N - 1) / 2;

/// Where column `j` of U starts in [`Ud32`]'s packed entries: U(i, j) (i < j) is
/// `u[col(j) + i]`.
#[inline(always)]
const fn col(j: usize) -> usize {
    (j * j - j) / 2
}

/// P = U D Uᵀ in float32 (the [`Factor::Ud`] form): U's entries above its unit
/// diagonal packed column by column (U(i, j), i < j, at `u[col(j) + i]`: 15 numbers
/// for N = 6 where a square array held 36), D held as d + dlo (its carried rounding
/// error).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ud32 {
    u: [f32; NU],
    d: [f32; N],
    dlo: [f32; N],
}

impl Ud32 {
    /// P = `p0`·I.
    fn identity(p0: f32) -> Self {
        Self {
            u: [0.0; NU],
            d: [p0; N],
            dlo: [0.0; N],
        }
    }

    /// U(i, j) for i < j.
    #[inline(always)]
    fn at(&self, i: usize, j: usize) -> f32 {
        self.u[col(j) + i]
    }

    /// trace(P) = Σ_j d_j (1 + Σ_{i<j} U(i, j)²).
    #[inline(always)]
    fn trace(&self) -> f32 {
        let mut t = 0.0;
        for j in 0..N {
            let mut s = 1.0;
            for i in 0..j {
                s += self.at(i, j) * self.at(i, j);
            }
            t += self.d[j] * s;
        }
        t
    }

    /// A sum that is finite only if every number of U and D is (in the order
    /// [`bierman`] adds them as it computes them).
    #[inline(always)]
    fn finite_sum(&self) -> f32 {
        let mut t = 0.0;
        for j in 0..N {
            t += self.d[j];
            for i in 0..j {
                t += self.at(i, j);
            }
        }
        t
    }

    /// P multiplied out, P(i, j) = Σ_k U(i, k) d_k U(j, k), k ≥ max(i, j).
    fn matrix(&self) -> SMatrix<f32, N, N> {
        SMatrix::from_fn(|i, j| {
            let mut v = 0.0;
            for k in i.max(j)..N {
                let uik = if i == k { 1.0 } else { self.at(i, k) };
                let ujk = if j == k { 1.0 } else { self.at(j, k) };
                v += uik * self.d[k] * ujk;
            }
            v
        })
    }

    /// U in the square layout of the snapshots (column j: U(i, j) for i < j, zero
    /// elsewhere).
    fn square(&self) -> [[f32; N]; N] {
        core::array::from_fn(|j| core::array::from_fn(|i| if i < j { self.at(i, j) } else { 0.0 }))
    }

    /// U from [`Ud32::square`]'s layout; None if an entry outside the strict upper
    /// triangle is not zero (not a unit upper triangular U).
    fn from_square(&mut self, sq: &[[f32; N]; N]) -> Option<()> {
        for (j, c) in sq.iter().enumerate() {
            for (i, &v) in c.iter().enumerate() {
                if i < j {
                    self.u[col(j) + i] = v;
                } else if v != 0.0 {
                    return None;
                }
            }
        }
        Some(())
    }
}

/// The UD form's factors twice: P(t−1) (`f[cur]`) and the spare an update is
/// computed into, committed by switching `cur`, so no factor is copied (the copies
/// of the new U and D into and out of the update were 230 of the float32 `robust`
/// sample's 1,350 x86-64 instructions). Only P(t−1) is the state: equality and the
/// snapshots see it alone.
#[derive(Clone, Copy, Debug)]
struct UdPair {
    f: [Ud32; 2],
    cur: u32,
}

impl PartialEq for UdPair {
    fn eq(&self, other: &Self) -> bool {
        self.now() == other.now()
    }
}

impl UdPair {
    fn identity(p0: f32) -> Self {
        Self {
            f: [Ud32::identity(p0); 2],
            cur: 0,
        }
    }
    /// P(t−1)'s factors.
    #[inline(always)]
    fn now(&self) -> &Ud32 {
        &self.f[(self.cur & 1) as usize]
    }
    #[inline(always)]
    fn now_mut(&mut self) -> &mut Ud32 {
        &mut self.f[(self.cur & 1) as usize]
    }
    /// P(t−1)'s factors and the spare.
    #[inline(always)]
    fn split(&mut self) -> (&Ud32, &mut Ud32) {
        let [a, b] = &mut self.f;
        if self.cur & 1 == 0 {
            (a, b)
        } else {
            (b, a)
        }
    }
    /// The spare (the update computed into it) becomes P.
    #[inline(always)]
    fn flip(&mut self) {
        self.cur = (self.cur & 1) ^ 1;
    }
}

/// P's numbers in float32 as [`Factor`] says.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Form32 {
    /// The float64 form's dense matrix-inversion-lemma update, in float32.
    Dense(DenseMil<f32, N>),
    Ud(UdPair),
}

/// What [`Cov32`]'s update computes besides the new factors (which the UD form
/// writes into its spare).
#[derive(Clone, Copy, Debug)]
pub enum Next32 {
    /// The dense form's (see [`DenseMil`]).
    Dense(MilNext<f32, N>),
    /// 1/(c + ψᵀPψ) (Bierman's last reciprocal), a sum finite only if every new
    /// factor is, and the random walk's count-down.
    Ud(f32, f32, u32),
}

/// Bierman's measurement update of P = U D Uᵀ (`old`) with regressor ψ and noise
/// weight `c`, written into `new` (U and D for P − PψψᵀP/(c + ψᵀPψ)); returns
/// P(t−1)ψ, c + ψᵀPψ, its reciprocal and a sum finite only if every new number of
/// U and D is. One reciprocal per parameter, the last one shared with the gain's step. D is held as d + dlo (TwoSum), since its
/// per-sample changes in P's poorly excited directions are below a float32 step
/// of d: measured on the thermal recording, |ω̂32 − ω̂64| at most 2.2e-3 rad/s with
/// d alone, 2.1e-4 with d + dlo (as with P in float64: 2.3e-4).
#[inline(always)]
fn bierman(old: &Ud32, new: &mut Ud32, psi: &[f32; N], c: f32) -> ([f32; N], f32, f32, f32) {
    let (u, d, dlo) = (&old.u, &old.d, &old.dlo);
    // Column by column: f_j = (Uᵀψ)_j and v_j = d_j f_j from U's old column j, then
    // that column's update from the same loaded numbers (U read once, no f or v
    // held across columns).
    let mut k = [0.0f32; N];
    let f0 = psi[0];
    let v0 = d[0] * f0;
    let mut alpha = c + v0 * f0;
    let mut inv_prev = 1.0 / alpha;
    let dec = d[0] * (v0 * f0) * inv_prev;
    // The decrement is at most d_j (d_j f_j² ≤ α_j), so |d_j| ≥ |dlo_j − dec| and
    // Fast2Sum is exact (the same numbers as TwoSum, half the operations).
    (new.d[0], new.dlo[0]) = fast_two_sum(d[0], dlo[0] - dec);
    let mut sum = new.d[0];
    k[0] = v0;
    for j in 1..N {
        let cj = col(j);
        let mut fj = psi[j];
        for i in 0..j {
            fj += u[cj + i] * psi[i];
        }
        let vj = d[j] * fj;
        let a_new = alpha + vj * fj;
        let inv = 1.0 / a_new;
        let lambda = -fj * inv_prev;
        // d_j α_{j−1}/α_j = d_j − d_j v_j f_j/α_j: the decrement (1e-7 of d_j and
        // less in P's poorly excited directions) added into d + dlo.
        let dec = d[j] * (vj * fj) * inv;
        (new.d[j], new.dlo[j]) = fast_two_sum(d[j], dlo[j] - dec);
        sum += new.d[j];
        for i in 0..j {
            let uij = u[cj + i];
            let un = uij + lambda * k[i];
            new.u[cj + i] = un;
            sum += un;
            k[i] += vj * uij;
        }
        k[j] = vj;
        alpha = a_new;
        inv_prev = inv;
    }
    (k, alpha, inv_prev, sum)
}

/// Agee-Turner's rank-one update U D Uᵀ + q e_j e_jᵀ (q > 0), in place.
#[inline(always)]
fn add_diagonal(ud: &mut Ud32, j: usize, q: f32) {
    let Ud32 { u, d, dlo } = ud;
    let mut a = [0.0f32; N];
    a[j] = 1.0;
    let mut c = q;
    for k in (1..=j).rev() {
        let s = a[k];
        let inc = c * s * s;
        let dk = d[k] + inc;
        let b = c / dk;
        let beta = s * b;
        c = b * d[k];
        (d[k], dlo[k]) = two_sum(d[k], dlo[k] + inc);
        let ck = col(k);
        for i in 0..k {
            a[i] -= s * u[ck + i];
            u[ck + i] += beta * a[i];
        }
    }
    let inc = c * a[0] * a[0];
    (d[0], dlo[0]) = two_sum(d[0], dlo[0] + inc);
}

/// The UD form adds the random walk Q every this many updates, as Q_LUMP·Q: added
/// every sample, q_f = 1e-6 is 1e-7 of P's unexcited eigenvalue (~10-50), below a
/// float32 step of it, and Agee-Turner's changes of U are as small. Measured on the
/// 860 s thermal recording (examples/replay32, `robust`, D without its dlo):
/// |ω̂32 − ω̂64| at most 4.2e-3 rad/s adding Q every sample, 2.2e-3 every 16, 2.5e-3
/// every 256; with dlo, 2.2e-3 every sample and 2.1e-4 every 16. The float64 form
/// adds it every sample. Each parameter's lump comes on a sample of its own (the
/// count-down at j + 1), so no sample carries more than one rank-one update.
pub const Q_LUMP: u32 = 16;
const _: () = assert!(Q_LUMP as usize >= N, "one lump per parameter per Q_LUMP samples");

/// A float64 value as the sum of two float32 (hi + lo, about 48 bits).
#[inline]
fn split(v: f64) -> (f32, f32) {
    let hi = v as f32;
    (hi, (v - hi as f64) as f32)
}

/// Veltkamp's splitter for float32, 2¹² + 1: a = hi + lo with 12 bits each.
const SPLITTER: f32 = 4097.0;

/// Error-free product (Dekker, no fused multiply-add assumed): p + e = a·b exactly
/// (17 operations; for |a|, |b| below 8e34, where the split cannot overflow).
#[inline(always)]
fn two_prod(a: f32, b: f32) -> (f32, f32) {
    let p = a * b;
    let split = |x: f32| {
        let t = SPLITTER * x;
        let h = t - (t - x);
        (h, x - h)
    };
    let (ah, al) = split(a);
    let (bh, bl) = split(b);
    (p, ((ah * bh - p) + ah * bl + al * bh) + al * bl)
}

/// Error-free sum for |a| ≥ |b| (more precisely: a's exponent at least b's):
/// s + e = a + b exactly, s and e the same numbers as [`two_sum`]'s (Dekker's
/// Fast2Sum, 3 operations).
#[inline(always)]
fn fast_two_sum(a: f32, b: f32) -> (f32, f32) {
    let s = a + b;
    (s, b - (s - a))
}

/// Error-free sum: s + e = a + b exactly (Knuth's TwoSum, 6 operations).
#[inline(always)]
fn two_sum(a: f32, b: f32) -> (f32, f32) {
    let s = a + b;
    let bp = s - a;
    let e = (a - (s - bp)) + (b - bp);
    (s, e)
}

// ---------------------------------------------------------------------------
// Stability
// ---------------------------------------------------------------------------

/// Jury's test of [`is_stable`] on F = F₀ + δ, evaluated as the margins of F₀
/// (computed once in float64) plus their changes with δ (small numbers, so float32
/// resolves them): F(1) > 0, −F(−1) > 0, |f3| < 1, 1 − f3² > |f2 − f1 f3|.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stability32 {
    /// F₀ (f1, f2, f3).
    f: [f32; 3],
    /// F₀(1), −F₀(−1), 1 − f3₀², f2₀ − f1₀ f3₀.
    margins: [f32; 4],
    /// (1 − f3₀²) − |f2₀ − f1₀ f3₀|, the complex pair's margin (≈ 1e-5 for the drive mode).
    pair: f32,
}

impl Stability32 {
    /// The test around F₀ = `f0` (float64).
    pub fn around(f0: [f64; 3]) -> Self {
        let [f1, f2, f3] = f0;
        let a = 1.0 - f3 * f3;
        let b = f2 - f1 * f3;
        Self {
            f: [f1 as f32, f2 as f32, f3 as f32],
            margins: [
                (1.0 + f1 + f2 + f3) as f32,
                (1.0 - f1 + f2 - f3) as f32,
                a as f32,
                b as f32,
            ],
            pair: (a - libm::fabs(b)) as f32,
        }
    }

    /// `true` if F₀ + `d` is stable (`d` the change of (f1, f2, f3)).
    #[inline(always)]
    pub fn is_stable(&self, d: [f32; 3]) -> bool {
        let [d1, d2, d3] = d;
        let [f1, _, f3] = self.f;
        let [p1, m1, a0, b0] = self.margins;
        let da = -d3 * (2.0 * f3 + d3);
        let db = d2 - d1 * f3 - f1 * d3 - d1 * d3;
        let b = b0 + db;
        // |B| = sign(B₀)·B while B keeps its sign; otherwise F is far from F₀ and the
        // margin is computed from A and B directly.
        let pair = if (b >= 0.0) == (b0 >= 0.0) {
            let s = if b0 >= 0.0 { 1.0 } else { -1.0 };
            self.pair + da - s * db
        } else {
            (a0 + da) - b.abs()
        };
        (p1 + (d1 + d2 + d3) > 0.0)
            & (m1 + (-d1 + d2 - d3) > 0.0)
            & ((f3 + d3).abs() < 1.0)
            & (pair > 0.0)
    }
}

// ---------------------------------------------------------------------------
// Pole read-out
// ---------------------------------------------------------------------------

/// The complex pole of eq. (8) for F = F₀ + δ, as z = z₀ + w around F₀'s pole z₀
/// (found once in float64): Newton on w of
/// F(z₀ + w) = F₀(z₀) + F₀'(z₀) w + (3 z₀ + f1₀) w² + w³ + D(z₀ + w),
/// D(z) = δ1 z² + δ2 z + δ3, all in float32; ω̂ = ω₀ + arg(1 + w/z₀)/Ts. w is
/// small, so float32 resolves it to ~1e-7 of itself (1e-5 rad/s at 40 rad/s from ω₀).
/// Around F₀ = 0 (the plain form) it is the plain float32 solver.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pole32 {
    /// ω₀ = arg(z₀)/Ts, rad/s (float64: reported, never used per sample).
    omega0: f64,
    ts: f32,
    z0: Complex<f32>,
    z0sq: Complex<f32>,
    /// F₀(z₀), F₀'(z₀), 3 z₀ + f1₀.
    c: [Complex<f32>; 3],
    ln_r0: f32,
    arg0: f32,
    /// The last w (Newton's warm start).
    w: Complex<f32>,
}

/// Newton iterations of [`Pole32::read`] at most.
pub const NEWTON32_MAX_ITER: usize = 8;

/// A reading of [`Pole32::read`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reading32 {
    /// ω̂ − ω₀, rad/s.
    pub offset: f32,
    /// The damping ratio ξ of the pole.
    pub damping: f32,
}

impl Pole32 {
    /// The read-out around F₀ = `f0` (its complex pole found from e^{jω Ts} at
    /// `omega_start`, rad/s), at `ts` (s); for F₀ = 0 (`f0` all zero) the centre
    /// is e^{jω_start Ts} itself.
    pub fn around(f0: [f64; 3], ts: f64, omega_start: f64) -> Result<Self, Error> {
        let zs = unit_pole(omega_start, ts);
        let z0 = if f0 == [0.0; 3] {
            zs
        } else {
            complex_pole(&f0, zs)?
        };
        let [f1, f2, f3] = f0;
        let val = ((z0 + f1) * z0 + f2) * z0 + f3;
        let der = (z0 * 3.0 + 2.0 * f1) * z0 + f2;
        let c2 = z0 * 3.0 + f1;
        let c32 = |z: Complex<f64>| Complex::new(z.re as f32, z.im as f32);
        let arg0 = libm::atan2(z0.im, z0.re);
        Ok(Self {
            omega0: arg0 / ts,
            ts: ts as f32,
            z0: c32(z0),
            z0sq: c32(z0 * z0),
            c: [c32(val), c32(der), c32(c2)],
            ln_r0: (0.5 * libm::log(z0.norm_sqr())) as f32,
            arg0: arg0 as f32,
            w: Complex::new(0.0, 0.0),
        })
    }

    /// ω₀, rad/s.
    pub fn omega0(&self) -> f64 {
        self.omega0
    }

    /// The pole of F₀ + `d` (`d` the change of (f1, f2, f3)); Newton warm-started
    /// at the last reading. [`Error::NoComplexPole`] when Newton does not converge
    /// to a pole in the upper half plane (the warm start is then kept).
    pub fn read(&mut self, d: [f32; 3]) -> Result<Reading32, Error> {
        let (r, w) = self.solve(d)?;
        self.accept(w);
        Ok(r)
    }

    /// [`Pole32::read`] without moving the warm start: the reading and its w
    /// (hand it to [`Pole32::accept`] once the reading is used). All of
    /// [`Pole32::begin`]'s pieces at once: the same arithmetic as the spread solve.
    pub fn solve(&self, d: [f32; 3]) -> Result<(Reading32, Complex<f32>), Error> {
        let mut s = self.begin(d);
        while !s.advance(self) {}
        s.result().unwrap_or(Err(Error::NoComplexPole))
    }

    /// A solve from the change `d` of (f1, f2, f3) (the θ̂ snapshot) and the warm
    /// start now, to be run one piece per call of [`Solve32::advance`] (on a card,
    /// one piece per sample: see [`SOLVE32_PIECES`]). Forms Newton's polynomial
    /// (a few float32 operations).
    pub fn begin(&self, d: [f32; 3]) -> Solve32 {
        let [d1, d2, d3] = d;
        let z0 = self.z0;
        // P(w) = ((w + k2) w + k1) w + k0.
        let k0 = self.c[0] + self.z0sq * d1 + z0 * d2 + Complex::new(d3, 0.0);
        let k1 = self.c[1] + z0 * (2.0 * d1) + Complex::new(d2, 0.0);
        let k2 = self.c[2] + Complex::new(d1, 0.0);
        Solve32 {
            w: self.w,
            stage: SolveStage::Newton {
                iter: 0,
                k: [k0, k1, k2],
            },
        }
    }

    /// Warm-starts the next solve at `w` (a used reading's).
    pub fn accept(&mut self, w: Complex<f32>) {
        self.w = w;
    }

    /// Forgets the warm start (back to F₀'s pole).
    pub fn restart(&mut self) {
        self.w = Complex::new(0.0, 0.0);
    }
}

/// The most pieces a [`Solve32`] takes ([`Solve32::advance`] calls until it
/// returns the reading): [`NEWTON32_MAX_ITER`] Newton iterations, the angle
/// (`atan2f`) and the damping (`log1pf`, `hypotf`). Fewer when Newton converges
/// sooner (from the last used pole: 2-3 iterations).
pub const SOLVE32_PIECES: usize = NEWTON32_MAX_ITER + 2;

/// Where a [`Solve32`] is, with what the next piece needs (the state of a card's
/// read-out between samples: 36 bytes with the solve's w).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SolveStage {
    /// Newton, `iter` iterations run, on P(w) = ((w + k2) w + k1) w + k0 (`k`).
    Newton {
        /// Iterations run.
        iter: u8,
        /// (k0, k1, k2).
        k: [Complex<f32>; 3],
    },
    /// Converged: the angle next.
    Angle,
    /// The angle known: the damping next.
    Damping {
        /// w / z₀.
        v: Complex<f32>,
        /// The pole's angle from z₀, rad.
        angle: f32,
    },
    /// Finished: the reading (its pole's w is the solve's), or None: Newton did not
    /// converge to a pole in the upper half plane ([`Error::NoComplexPole`]).
    Done(Option<Reading32>),
}

/// A [`Pole32`] solve spread over calls (on a card: over samples), from one θ̂
/// snapshot and warm start ([`Pole32::begin`]); the pieces run the arithmetic of
/// the at-once [`Pole32::solve`] in the same order (it is this, run to the end),
/// so the reading is the same to the bit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Solve32 {
    /// Newton's w (the warm start, then each iterate).
    w: Complex<f32>,
    stage: SolveStage,
}

impl Solve32 {
    /// Where it is.
    pub fn stage(&self) -> SolveStage {
        self.stage
    }

    /// Newton's w now (the pole z₀ + w once finished).
    #[inline(always)]
    pub fn w(&self) -> Complex<f32> {
        self.w
    }

    /// True once every piece has run (further [`Solve32::advance`] calls do nothing).
    #[inline(always)]
    pub fn is_done(&self) -> bool {
        matches!(self.stage, SolveStage::Done(_))
    }

    /// The reading once finished (None: pieces left).
    pub fn result(&self) -> Option<Result<(Reading32, Complex<f32>), Error>> {
        match self.stage {
            SolveStage::Done(r) => Some(r.map(|r| (r, self.w)).ok_or(Error::NoComplexPole)),
            _ => None,
        }
    }

    /// Runs the next piece (`pole`: the read-out it was begun from, unchanged since);
    /// true once finished ([`Solve32::result`] has the reading).
    pub fn advance(&mut self, pole: &Pole32) -> bool {
        self.stage = match self.stage {
            SolveStage::Newton { iter, k } => self.newton(pole, iter, k),
            SolveStage::Angle => {
                let v = self.w / pole.z0;
                SolveStage::Damping {
                    v,
                    angle: libm::atan2f(v.im, 1.0 + v.re),
                }
            }
            SolveStage::Damping { v, angle } => {
                let ln_r = pole.ln_r0 + 0.5 * libm::log1pf(2.0 * v.re + v.norm_sqr());
                let arg = pole.arg0 + angle;
                // |s| Ts = √(ln²r + arg²) in float32 (libm's hypotf squares in
                // float64 when the two are within 2²⁵ of each other, as here:
                // ln r ≈ −7e-6, arg ≈ 1.16; nothing here can overflow: |ln r| < 104
                // for a finite float32 pole, |arg| < 2π).
                SolveStage::Done(Some(Reading32 {
                    offset: angle / pole.ts,
                    damping: -ln_r / libm::sqrtf(ln_r * ln_r + arg * arg),
                }))
            }
            done @ SolveStage::Done(_) => done,
        };
        self.is_done()
    }

    /// Writes the solve's state as words ([`crate::snapshot`]).
    pub fn save_state(&self, out: &mut impl FnMut(u64)) {
        use crate::snapshot::put_f32s;
        put_f32s(out, [self.w.re, self.w.im].iter());
        let (stage, v): (u64, [f32; 6]) = match self.stage {
            SolveStage::Newton { iter, k: [a, b, c] } => (iter as u64, [a.re, a.im, b.re, b.im, c.re, c.im]),
            SolveStage::Angle => (100, [0.0; 6]),
            SolveStage::Damping { v, angle } => (101, [v.re, v.im, angle, 0.0, 0.0, 0.0]),
            SolveStage::Done(Some(r)) => (102, [r.offset, r.damping, 0.0, 0.0, 0.0, 0.0]),
            SolveStage::Done(None) => (103, [0.0; 6]),
        };
        out(stage);
        put_f32s(out, v.iter());
    }

    /// Reads what [`Solve32::save_state`] wrote (refused: a stage no solve reaches).
    pub fn restore_state(r: &mut crate::snapshot::Reader<'_>) -> Result<Self, Error> {
        let w = Complex::new(r.f32()?, r.f32()?);
        let stage = r.word()?;
        let [a, b, c, d, e, f] = r.f32s()?;
        let stage = match stage {
            i if (i as usize) < NEWTON32_MAX_ITER => SolveStage::Newton {
                iter: i as u8,
                k: [Complex::new(a, b), Complex::new(c, d), Complex::new(e, f)],
            },
            100 => SolveStage::Angle,
            101 => SolveStage::Damping {
                v: Complex::new(a, b),
                angle: c,
            },
            102 => SolveStage::Done(Some(Reading32 { offset: a, damping: b })),
            103 => SolveStage::Done(None),
            _ => return Err(crate::snapshot::BAD_SNAPSHOT),
        };
        Ok(Self { w, stage })
    }

    /// Newton's iteration `i` (0-based) on w; what follows it.
    fn newton(&mut self, pole: &Pole32, i: u8, k: [Complex<f32>; 3]) -> SolveStage {
        let [k0, k1, k2] = k;
        let w = self.w;
        let val = ((w + k2) * w + k1) * w + k0;
        let der = (w * 3.0 + k2 * 2.0) * w + k1;
        let dn = der.norm_sqr();
        let fail = SolveStage::Done(None);
        if !(dn > 0.0) {
            return fail;
        }
        let dw = val * der.conj() / dn;
        self.w = w - dw;
        if !(self.w.re.is_finite() && self.w.im.is_finite()) {
            return fail;
        }
        // Converged when the step is within float32's rounding of w, or below
        // 1e-10 (6e-6 rad/s at 62.5 kHz) when w itself is that small.
        if dw.norm_sqr() <= 1e-13 * self.w.norm_sqr() + 1e-20 {
            return if (pole.z0.im + self.w.im) > 0.0 {
                SolveStage::Angle
            } else {
                fail
            };
        }
        if i as usize + 1 >= NEWTON32_MAX_ITER {
            return fail;
        }
        SolveStage::Newton { iter: i + 1, k }
    }
}

// ---------------------------------------------------------------------------
// The recursion: the float64 one (crate::rpe::Rpe) over the float32 stores
// ---------------------------------------------------------------------------

/// θ̂ in float32 as [`Accumulation`] says: θ̂ = hi + lo + δ + c, θ₀ = hi + lo a
/// float32 pair fixed at construction (zero for [`Accumulation::Plain`], which
/// holds θ̂ in δ), δ and its carried rounding error c; the stability test around θ₀.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Split32 {
    acc: Accumulation,
    /// θ₀ (hi, lo): the fixed part of θ̂ (zero for [`Accumulation::Plain`]).
    hi: [f32; N],
    lo: [f32; N],
    /// The value δ a reset to θ̂(0) restores (θ₀ rounded to float32 for the plain form, else 0).
    d0: [f32; N],
    /// δ and its carried rounding error c.
    d: [f32; N],
    c: [f32; N],
    /// What the predictor multiplies: for the b entries θ̂ itself, hi + (lo + δ)
    /// (b is ~1e-5: float32 resolves it whole), for the f entries lo + δ beside hi.
    /// c is left out: it is below half a float32 step of δ (Fast2Sum's error), so
    /// δ + c rounds to δ.
    tail: [f32; N],
    stability: Stability32,
}

impl Split32 {
    /// θ̂(0) = `theta0` (float64, split as `acc` says).
    fn new(theta0: &[f64; N], acc: Accumulation) -> Self {
        let mut hi = [0.0f32; N];
        let mut lo = [0.0f32; N];
        let mut d0 = [0.0f32; N];
        for i in 0..N {
            match acc {
                Accumulation::Plain => d0[i] = theta0[i] as f32,
                _ => (hi[i], lo[i]) = split(theta0[i]),
            }
        }
        let base_f = match acc {
            Accumulation::Plain => [0.0; 3],
            _ => [theta0[NB], theta0[NB + 1], theta0[NB + 2]],
        };
        let mut me = Self {
            acc,
            hi,
            lo,
            d0,
            d: d0,
            c: [0.0; N],
            tail: [0.0; N],
            stability: Stability32::around(base_f),
        };
        me.refresh_tail();
        me
    }

    #[inline(always)]
    fn refresh_tail(&mut self) {
        for i in 0..N {
            let t = self.lo[i] + self.d[i];
            self.tail[i] = if i < NB { self.hi[i] + t } else { t };
        }
    }

    /// (f1, f2, f3)ᵀ`v` as hiᵀv + tailᵀv: the large fixed part and the small moving one.
    #[inline(always)]
    fn fdot(&self, v: &[f32; 3]) -> f32 {
        let (hi, tail) = (&self.hi, &self.tail);
        (hi[NB] * v[0] + hi[NB + 1] * v[1] + hi[NB + 2] * v[2])
            + (tail[NB] * v[0] + tail[NB + 1] * v[1] + tail[NB + 2] * v[2])
    }

    /// One step of a recursion y(t) = (v + vl) − Σ fᵢ (h + hl)(t−i) of the
    /// output-error form (its x̂ and its 1/F filters, pole at radius 0.999993: a
    /// rounding of y is remembered for ~10⁵ samples, ~270 times its size), with each
    /// value held as a float32 pair (y, yl): the three large products hiᵢ·hᵢ exact
    /// ([`two_prod`]) and summed by TwoSum, the small terms (tailᵢ·hᵢ, hiᵢ·hlᵢ, vl
    /// and those errors) in float32 beside them, then renormalised. A non-finite
    /// carry makes y non-finite (refused by the recursion's overflow test).
    #[inline(always)]
    fn recur(&self, v: f32, vl: f32, h: &[f32; 3], hl: &[f32; 3]) -> (f32, f32) {
        let (hi, tail) = (&self.hi, &self.tail);
        let mut s = v;
        let mut lo = vl;
        for i in 0..3 {
            let (p, e) = two_prod(hi[NB + i], h[i]);
            let (s2, e2) = two_sum(s, -p);
            s = s2;
            lo += (e2 - e) - (tail[NB + i] * h[i] + hi[NB + i] * hl[i]);
        }
        fast_two_sum(s, lo)
    }

    /// θ₀ + `d` + `cc` in float64.
    fn sum64(&self, d: &[f32; N], cc: &[f32; N]) -> [f64; N] {
        core::array::from_fn(|i| self.hi[i] as f64 + self.lo[i] as f64 + d[i] as f64 + cc[i] as f64)
    }
}

/// A proposed θ̂(t) of [`Split32`]: δ, c and the sum of their numbers (finite
/// only if each is), added as they are computed.
#[derive(Clone, Copy, Debug)]
pub struct Proposal32 {
    d: [f32; N],
    c: [f32; N],
    sum: f32,
}

impl ThetaStore<f32, N> for Split32 {
    /// δ and c (and their sum).
    type Candidate = Proposal32;
    /// The compensated form's carry beside each value of a recursive history (the
    /// other forms keep it zero).
    type Lo = f32;
    const LO_ZERO: f32 = 0.0;
    #[inline(always)]
    fn predict(&self, u: &[f32; 3], xh: &[f32; 3]) -> f32 {
        let mut bu = 0.0f32;
        for i in 0..NB {
            bu += self.tail[i] * u[i];
        }
        bu - self.fdot(xh)
    }
    #[inline(always)]
    fn predict_recursive(&self, u: &[f32; 3], xh: &[f32; 3], xl: &[f32; 3]) -> (f32, f32) {
        if self.acc != Accumulation::Compensated {
            return (self.predict(u, xh), 0.0);
        }
        let mut bu = 0.0f32;
        for i in 0..NB {
            bu += self.tail[i] * u[i];
        }
        self.recur(bu, 0.0, xh, xl)
    }
    #[inline(always)]
    fn inverse_f(&self, v: f32, vl: f32, h: &[f32; 3], hl: &[f32; 3]) -> (f32, f32) {
        if self.acc != Accumulation::Compensated {
            return (v - self.fdot(h), 0.0);
        }
        self.recur(v, vl, h, hl)
    }
    #[inline(always)]
    /// The compensated form adds each increment by Fast2Sum (3 operations, not
    /// TwoSum's 6): exact while |δ| ≥ |increment + c|, which holds but for the few
    /// samples where δ crosses zero, and there the error is within a float32 step of
    /// the new δ, which is then as small as one increment.
    fn propose(&self, pp: &[f32; N], step: f32) -> Self::Candidate {
        let (mut d, mut cc) = (self.d, self.c);
        let mut sum = 0.0f32;
        for i in 0..N {
            let inc = pp[i] * step;
            match self.acc {
                Accumulation::Compensated => (d[i], cc[i]) = fast_two_sum(d[i], inc + cc[i]),
                _ => d[i] += inc,
            }
            sum += d[i] + cc[i];
        }
        Proposal32 { d, c: cc, sum }
    }
    #[inline(always)]
    fn add_to(p: &Self::Candidate, sum: f32) -> f32 {
        p.sum + sum
    }
    #[inline(always)]
    fn is_stable(&self, p: &Self::Candidate) -> bool {
        let (d, cc) = (&p.d, &p.c);
        self.stability
            .is_stable([d[NB] + cc[NB], d[NB + 1] + cc[NB + 1], d[NB + 2] + cc[NB + 2]])
    }
    #[inline(always)]
    fn accept(&mut self, p: Self::Candidate) {
        self.d = p.d;
        self.c = p.c;
        self.refresh_tail();
    }
    /// In float64 (rare, so the card's software float64 is paid only then); the
    /// result is kept if float32's test finds it stable too.
    fn project(&mut self, Proposal32 { mut d, c: mut cc, .. }: Self::Candidate, rho: f64) {
        let t = self.sum64(&d, &cc);
        let Ok(fp) = crate::pole::project_stable(&[t[NB], t[NB + 1], t[NB + 2]], rho) else {
            return;
        };
        if !is_stable(&fp) {
            return;
        }
        for j in 0..3 {
            let i = NB + j;
            d[i] = (fp[j] - (self.hi[i] as f64 + self.lo[i] as f64)) as f32;
            cc[i] = 0.0;
        }
        if self.stability.is_stable([d[NB], d[NB + 1], d[NB + 2]]) {
            self.accept(Proposal32 { d, c: cc, sum: 0.0 });
        }
    }
    fn restore_initial(&mut self) {
        self.d = self.d0;
        self.c = [0.0; N];
        self.refresh_tail();
    }
}

/// P in float32 as [`Factor`] says, and the UD form's count-down to the next
/// random-walk lump ([`Q_LUMP`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cov32 {
    form: Form32,
    q_left: u32,
}

impl Cov32 {
    fn new(factor: Factor, p0: f32) -> Self {
        Self {
            form: match factor {
                Factor::Dense => Form32::Dense(DenseMil::new(p0)),
                Factor::Ud => Form32::Ud(UdPair::identity(p0)),
            },
            q_left: 1,
        }
    }
    fn factor(&self) -> Factor {
        match self.form {
            Form32::Dense(_) => Factor::Dense,
            Form32::Ud(_) => Factor::Ud,
        }
    }
}

impl CovStore<f32, N> for Cov32 {
    type Next = Next32;
    /// The UD form writes the new factors into its spare (not the state: nothing
    /// is seen to change until [`CovStore::commit`]).
    #[inline(always)]
    fn measure(&mut self, psi: &[f32; N], t: &Terms<f32>) -> Option<([f32; N], f32, Next32)> {
        let pair = match &mut self.form {
            Form32::Dense(m) => {
                return m.measure(psi, t).map(|(pp, denom, n)| (pp, denom, Next32::Dense(n)));
            }
            Form32::Ud(pair) => pair,
        };
        let Terms {
            c, scale, q_b, q_f, ..
        } = *t;
        let (old, new) = pair.split();
        let (pp, denom, inv, mut sum) = bierman(old, new, psi, c);
        if !((denom > 0.0) & (denom < f32::INFINITY)) {
            return None;
        }
        // Bierman's sum covers U and D as computed; scaling or a lump changes them,
        // and then the sum is taken again.
        let mut again = false;
        if scale != 1.0 {
            for (v, lo) in new.d.iter_mut().zip(new.dlo.iter_mut()) {
                *v *= scale;
                *lo *= scale;
            }
            again = true;
        }
        // Parameter j's lump when the count-down is at j + 1: one rank-one update on
        // a sample at most (the sample's worst case), each once per Q_LUMP samples.
        let q_left = self.q_left;
        let j = (q_left - 1) as usize;
        if j < N {
            let q = if j < NB { q_b } else { q_f };
            if q > 0.0 {
                add_diagonal(new, j, q * Q_LUMP as f32);
                again = true;
            }
        }
        let q_left = if q_left <= 1 { Q_LUMP } else { q_left - 1 };
        if again {
            sum = new.finite_sum();
        }
        Some((pp, denom, Next32::Ud(inv, sum, q_left)))
    }
    /// ε·(1/(c + ψᵀPψ)) with Bierman's last reciprocal (the UD form: no division
    /// of its own, as in float64), ε / (c + ψᵀPψ) in the dense form (as it was).
    #[inline(always)]
    fn step(next: &Next32, denom: f32, eps: f32) -> f32 {
        match next {
            Next32::Ud(inv, ..) => *inv * eps,
            Next32::Dense(_) => eps / denom,
        }
    }
    #[inline(always)]
    fn finite_sum(next: &Next32) -> f32 {
        match next {
            Next32::Dense(n) => DenseMil::finite_sum(n),
            Next32::Ud(_, sum, _) => *sum,
        }
    }
    #[inline(always)]
    fn commit(&mut self, pp: &[f32; N], next: Next32, t: &Terms<f32>) {
        match (&mut self.form, next) {
            (Form32::Dense(m), Next32::Dense(n)) => m.commit(pp, n, t),
            (Form32::Ud(pair), Next32::Ud(_, _, q_left)) => {
                let (_, n) = pair.split();
                if t.max_trace.is_finite() {
                    let trace = n.trace();
                    if trace > t.max_trace {
                        let k = t.max_trace / trace;
                        for v in n.d.iter_mut() {
                            *v *= k;
                        }
                    }
                }
                pair.flip();
                self.q_left = q_left;
            }
            _ => unreachable!("a covariance's update is of its own form"),
        }
    }
    fn reset(&mut self, p0: f32) {
        match &mut self.form {
            Form32::Dense(m) => m.reset(p0),
            Form32::Ud(pair) => *pair = UdPair::identity(p0),
        }
    }
    fn restart(&mut self, p0: f32) {
        self.reset(p0);
        self.q_left = 1;
    }
}

/// The RPE recursion of [`crate::rpe::RpeOe`] (6 parameters) in float32: the same
/// recursion ([`Rpe`]) over θ̂ as [`Split32`] and P as [`Cov32`], keeping only the
/// configuration's float32 numbers.
pub type Rpe32 = Rpe<f32, Split32, Cov32, N, ()>;

impl Rpe32 {
    /// The recursion at θ̂(0) = `theta0` (float64, split as [`Accumulation`] says).
    /// Refuses what [`crate::rpe::RpeOe::new`] refuses, naming the field (every
    /// estimator form runs in float32, the a-posteriori regressor and the projecting
    /// guard included).
    pub fn new(
        theta0: [f64; N],
        cfg: RpeConfig,
        acc: Accumulation,
        factor: Factor,
    ) -> Result<Self, Error> {
        cfg.validate()?;
        all_finite("theta0", &theta0)?;
        if !is_stable(&[theta0[NB], theta0[NB + 1], theta0[NB + 2]]) {
            return Err(Error::Unstable("theta0"));
        }
        Ok(Self::with_stores(
            cfg,
            Split32::new(&theta0, acc),
            Cov32::new(factor, cfg.p0 as f32),
        ))
    }

    /// How θ̂ is held.
    pub fn accumulation(&self) -> Accumulation {
        self.theta.acc
    }
    /// F₀ of the read-out and the stability test: θ₀'s (f1, f2, f3), or zero for the
    /// plain form.
    pub fn base_f(&self) -> [f64; 3] {
        let t = &self.theta;
        core::array::from_fn(|j| t.hi[NB + j] as f64 + t.lo[NB + j] as f64)
    }
    /// The change of (f1, f2, f3) from [`Self::base_f`] (δ + c).
    #[inline]
    pub fn delta_f(&self) -> [f32; 3] {
        let t = &self.theta;
        core::array::from_fn(|j| t.d[NB + j] + t.c[NB + j])
    }
    /// θ̂(t) in float64 (hi + lo + δ + c summed in float64; for reports).
    pub fn theta(&self) -> [f64; N] {
        self.theta.sum64(&self.theta.d, &self.theta.c)
    }
    /// The covariance P(t) (multiplied out of its factors for the UD form).
    pub fn covariance(&self) -> SMatrix<f32, N, N> {
        match &self.p.form {
            Form32::Dense(m) => *m.matrix(),
            Form32::Ud(pair) => pair.now().matrix(),
        }
    }
    /// How P is held.
    pub fn factor(&self) -> Factor {
        self.p.factor()
    }

    /// One sample, `u_prev` = u(t−1) and `x` = x(t) in V, `learn` = false for a
    /// sample known to be corrupt. Returns x̂(t), or None with nothing changed if
    /// the input, the prediction or a filter is not finite.
    #[inline]
    pub fn step(&mut self, u_prev: f32, x: f32, learn: bool) -> Option<f32> {
        self.step_inner(u_prev, x, learn)
    }
}

// ---------------------------------------------------------------------------
// The stage: prefilter + recursion
// ---------------------------------------------------------------------------

/// The float32 estimator stage: the optional prefilter L(q) of [`crate::estimator`]
/// (the float64 design's coefficients rounded, run by the same [`Cascade`] code) +
/// [`Rpe32`] + the read-out [`Pole32`] around the same F₀.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimator32 {
    stage: Stage<f32, Split32, Cov32, N, ()>,
    pole: Pole32,
}

impl Estimator32 {
    /// The stage at θ̂(0) = `theta0` behind `prefilter`, its read-out warm-started at
    /// `omega_start` (rad/s) with sampling time `ts` (s).
    pub fn new(
        theta0: [f64; N],
        cfg: RpeConfig,
        acc: Accumulation,
        factor: Factor,
        prefilter: Option<&Prefilter>,
        ts: f64,
        omega_start: f64,
    ) -> Result<Self, Error> {
        if let Some(pf) = prefilter {
            pf.validate("prefilter")?;
        }
        let rpe = Rpe32::new(theta0, cfg, acc, factor)?;
        let pole = Pole32::around(rpe.base_f(), ts, omega_start)?;
        Ok(Self {
            stage: Stage::of(prefilter.map(|p| p.cast()), rpe),
            pole,
        })
    }

    /// The recursion.
    pub fn rpe(&self) -> &Rpe32 {
        self.stage.rpe()
    }
    /// ω₀ of the read-out, rad/s.
    pub fn omega0(&self) -> f64 {
        self.pole.omega0()
    }

    /// One sample (V); None: refused (non-finite input, prediction or filter), nothing changed.
    #[inline]
    pub fn step(&mut self, u_prev: f32, x: f32, learn: bool) -> Option<f32> {
        if !(u_prev.is_finite() && x.is_finite()) {
            return None;
        }
        self.stage.step_finite(u_prev, x, learn)
    }

    /// Eq. (8) on θ̂(t): ω̂ − ω₀ (rad/s) and the damping; the next solve starts there.
    pub fn read(&mut self) -> Result<Reading32, Error> {
        let d = self.rpe().delta_f();
        self.pole.read(d)
    }

    /// Eq. (8) on θ̂(t) without moving the warm start (see [`Pole32::solve`]).
    pub fn solve(&self) -> Result<(Reading32, Complex<f32>), Error> {
        self.pole.solve(self.rpe().delta_f())
    }

    /// Eq. (8) on θ̂(t) as a solve to spread over calls (see [`Pole32::begin`]).
    pub fn begin(&self) -> Solve32 {
        self.pole.begin(self.rpe().delta_f())
    }

    /// The read-out (what a [`Solve32`] from [`Estimator32::begin`] advances on).
    pub fn pole(&self) -> &Pole32 {
        &self.pole
    }

    /// Warm-starts the next solve at a used reading's w.
    pub fn accept(&mut self, w: Complex<f32>) {
        self.pole.accept(w);
    }

    /// What happened to the samples so far.
    pub fn counts(&self) -> &Counts {
        self.stage.counts()
    }

    /// Counts a sample [`Estimator32::step`] refused and its caller skipped.
    #[cold]
    pub fn skipped(&mut self) {
        self.stage.skipped();
    }

    /// Back to the state right after construction (the prefilter at rest too).
    pub fn restart(&mut self) {
        self.stage.restart();
        self.pole.restart();
    }

    /// Re-initialises the recursion; the prefilter runs on.
    pub fn reset(&mut self, theta: ResetTheta) {
        self.stage.reset(theta);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pole::resonance_frequency;
    use crate::rpe::{Regressor, StabilityGuard};
    use crate::presets;

    const THETA0: [f64; 6] = [-8.456e-6, -2.564e-5, -5.425e-6, -1.191914, 1.317423, -0.401714];

    #[test]
    fn stability_in_delta_form_agrees_with_jury() {
        let s = Stability32::around([THETA0[3], THETA0[4], THETA0[5]]);
        let s_plain = Stability32::around([0.0; 3]);
        let mut seed = 1u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let mut checked = 0;
        for k in 0..20000 {
            let scale = [1e-6, 1e-5, 1e-4, 1e-2][k % 4];
            let d = [rnd() * scale, rnd() * scale, rnd() * scale];
            let f = [THETA0[3] + d[0], THETA0[4] + d[1], THETA0[5] + d[2]];
            let d32 = [d[0] as f32, d[1] as f32, d[2] as f32];
            let f_of32 = [
                s.f[0] as f64 + d32[0] as f64,
                s.f[1] as f64 + d32[1] as f64,
                s.f[2] as f64 + d32[2] as f64,
            ];
            // Compare where the float64 test's margin is clear of float32's rounding.
            let a = 1.0 - f[2] * f[2] - (f[1] - f[0] * f[2]).abs();
            if a.abs() > 1e-8 {
                assert_eq!(s.is_stable(d32), is_stable(&f), "d = {d:?}");
                checked += 1;
            }
            let _ = f_of32;
            let fp = [f[0] as f32, f[1] as f32, f[2] as f32];
            if a.abs() > 1e-5 {
                assert_eq!(s_plain.is_stable(fp), is_stable(&f));
            }
        }
        assert!(checked > 19000);
    }

    #[test]
    fn pole_in_delta_form_equals_float64() {
        let f0 = [THETA0[3], THETA0[4], THETA0[5]];
        let mut p = Pole32::around(f0, crate::TS, crate::OMEGA_R_NOMINAL).unwrap();
        let (w0, _) = resonance_frequency(&f0, crate::TS, unit_pole(crate::OMEGA_R_NOMINAL, crate::TS)).unwrap();
        assert!((p.omega0() - w0).abs() < 1e-9);
        // Move the pole by up to 60 rad/s: f of the moved model in float64, its
        // change from f0 in float32.
        let p3 = crate::pole::real_root(&f0).unwrap();
        for dw in [-60.0, -10.0, -0.01, 0.0, 0.003, 1.0, 40.0, 60.0] {
            // (z - p3)(z² - 2 r cos(ω Ts) z + r²): the pole moved to ω0 + dw, radius r.
            let r = 0.999993;
            let a1 = -2.0 * r * libm::cos((w0 + dw) * crate::TS);
            let a0 = r * r;
            let f = [a1 - p3, a0 - p3 * a1, -p3 * a0];
            let (w, pz) = resonance_frequency(&f, crate::TS, unit_pole(w0, crate::TS)).unwrap();
            let d = [(f[0] - f0[0]) as f32, (f[1] - f0[1]) as f32, (f[2] - f0[2]) as f32];
            let got = p.read(d).unwrap();
            let err = p.omega0() + got.offset as f64 - w;
            assert!(err.abs() < 1e-5, "dw {dw}: {err}");
            let zeta = crate::pole::damping(pz);
            assert!(((got.damping as f64) - zeta).abs() < 1e-3 * zeta + 1e-9, "{} {}", got.damping, zeta);
        }
    }

    #[test]
    fn writes_every_form_and_refuses_a_bad_configuration_naming_the_field() {
        for (regressor, stability_guard) in [
            (Regressor::OutputErrorAPosteriori, StabilityGuard::Reject),
            (Regressor::OutputError, StabilityGuard::Project { stability_radius: 0.9999 }),
            (Regressor::EquationError, StabilityGuard::Reject),
        ] {
            let cfg = RpeConfig {
                regressor,
                stability_guard,
                ..presets::ROBUST.estimator
            };
            assert!(Rpe32::new(THETA0, cfg, Accumulation::Compensated, Factor::Ud).is_ok());
        }
        let mut cfg = presets::ROBUST.estimator;
        cfg.stability_guard = StabilityGuard::Project { stability_radius: 1.5 };
        assert!(matches!(
            Rpe32::new(THETA0, cfg, Accumulation::Delta, Factor::Ud),
            Err(Error::OutOfRange { field: "stability_radius", .. })
        ));
    }

    #[test]
    fn the_projecting_guard_reflects_an_unstable_update_as_float64_does() {
        let cfg = RpeConfig {
            stability_guard: StabilityGuard::Project { stability_radius: 0.9999 },
            ..presets::ROBUST.estimator
        };
        let mut e = Rpe32::new(THETA0, cfg, Accumulation::Compensated, Factor::Ud).unwrap();
        // F with its complex pair at radius 1.00002 (unstable), the real root kept.
        let p3 = crate::pole::real_root(&[THETA0[3], THETA0[4], THETA0[5]]).unwrap();
        let (r, c) = (1.00002, libm::cos(crate::OMEGA_R_NOMINAL * crate::TS));
        let (a1, a0) = (-2.0 * r * c, r * r);
        let f = [a1 - p3, a0 - p3 * a1, -p3 * a0];
        assert!(!is_stable(&f));
        let mut d = [0.0f32; N];
        for j in 0..3 {
            d[NB + j] = (f[j] - THETA0[NB + j]) as f32;
        }
        e.unstable(Proposal32 { d, c: [0.0; N], sum: 0.0 });
        assert_eq!(e.counts().unstable, 1);
        let th = e.theta();
        let got = [th[3], th[4], th[5]];
        assert!(is_stable(&got));
        let want = crate::pole::project_stable(&f, 0.9999).unwrap();
        for j in 0..3 {
            assert!((got[j] - want[j]).abs() < 1e-9, "{got:?} {want:?}");
        }
        // The rejecting guard keeps θ̂(t−1).
        let mut e = Rpe32::new(THETA0, presets::ROBUST.estimator, Accumulation::Compensated, Factor::Ud).unwrap();
        let before = e.theta();
        e.unstable(Proposal32 { d, c: [0.0; N], sum: 0.0 });
        assert_eq!(e.theta(), before);
    }

    /// U D Uᵀ in float64.
    fn ud64(ud: &Ud32) -> [[f64; N]; N] {
        let (u, d) = (ud.square(), ud.d);
        let mut m = [[0.0; N]; N];
        for i in 0..N {
            for j in 0..N {
                for k in i.max(j)..N {
                    let uik = if i == k { 1.0 } else { u[k][i] as f64 };
                    let ujk = if j == k { 1.0 } else { u[k][j] as f64 };
                    m[i][j] += uik * d[k] as f64 * ujk;
                }
            }
        }
        m
    }

    #[test]
    fn ud_updates_equal_the_dense_ones() {
        // A random positive definite P as U D Uᵀ, one measurement update and one
        // rank-one update, against the dense formulas in float64.
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        for _ in 0..50 {
            let mut u = [[0.0f32; N]; N];
            let mut d = [0.0f32; N];
            for j in 0..N {
                d[j] = (0.1 + rnd().abs()) as f32;
                for i in 0..j {
                    u[j][i] = rnd() as f32;
                }
            }
            let psi: [f32; N] = core::array::from_fn(|_| rnd() as f32);
            let mut ud = Ud32::identity(1.0);
            ud.from_square(&u).unwrap();
            ud.d = d;
            let p = ud64(&ud);
            let c = 0.7f32;
            let mut ud2 = Ud32::identity(f32::NAN);
            let (pp, denom, inv, sum) = bierman(&ud, &mut ud2, &psi, c);
            assert_eq!(inv, 1.0 / denom);
            // Bierman writes every number of the new factors, and its sum is theirs.
            assert_eq!(sum, ud2.finite_sum());
            assert!(ud2.dlo.iter().all(|v| v.is_finite()));
            let mut pp64 = [0.0; N];
            for i in 0..N {
                for j in 0..N {
                    pp64[i] += p[i][j] * psi[j] as f64;
                }
            }
            let den64 = c as f64 + (0..N).map(|i| psi[i] as f64 * pp64[i]).sum::<f64>();
            assert!(((denom as f64) - den64).abs() < 1e-5 * den64);
            for i in 0..N {
                assert!(((pp[i] as f64) - pp64[i]).abs() < 1e-5 * (1.0 + pp64[i].abs()));
            }
            let p2 = ud64(&ud2);
            for i in 0..N {
                for j in 0..N {
                    let want = p[i][j] - pp64[i] * pp64[j] / den64;
                    assert!((p2[i][j] - want).abs() < 1e-4 * (1.0 + want.abs()), "{i} {j}");
                }
            }
            ud2.dlo = [0.0; N];
            let mut ud3 = ud2;
            let k = (rnd().abs() * 5.99) as usize;
            add_diagonal(&mut ud3, k, 0.3);
            let p3 = ud64(&ud3);
            for i in 0..N {
                for j in 0..N {
                    let want = p2[i][j] + if i == k && j == k { 0.3 } else { 0.0 };
                    assert!((p3[i][j] - want).abs() < 1e-4 * (1.0 + want.abs()), "{i} {j} k {k}");
                }
            }
        }
    }

    #[test]
    fn two_sum_is_exact() {
        let (s, e) = two_sum(1.0, 1e-9);
        assert_eq!(s, 1.0);
        assert_eq!(e as f64, 1e-9f32 as f64);
    }

    #[test]
    fn two_prod_is_exact() {
        let mut seed = 5u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for _ in 0..20000 {
            let a = (rnd() * libm::exp2(60.0 * rnd())) as f32;
            let b = (rnd() * libm::exp2(60.0 * rnd())) as f32;
            let (p, e) = two_prod(a, b);
            assert_eq!(p as f64 + e as f64, a as f64 * b as f64, "{a} {b}");
        }
    }

    #[test]
    fn compensated_recursions_follow_float64() {
        // The 1/F filter of θ₀ (pole radius 0.999993) driven at its resonance for
        // 0.8 s: float32 pairs against float64, and the plain float32 recursion.
        let th64 = crate::rpe::Plain::new(THETA0);
        let comp = Split32::new(&THETA0, Accumulation::Compensated);
        let plain = Split32::new(&THETA0, Accumulation::Delta);
        let (mut h64, mut hc, mut hl, mut hp) = ([0.0f64; 3], [0.0f32; 3], [0.0f32; 3], [0.0f32; 3]);
        let (mut err_c, mut err_p, mut peak) = (0.0f64, 0.0f64, 0.0f64);
        let w = crate::OMEGA_R_NOMINAL * crate::TS;
        for t in 0..50_000 {
            let v = libm::sin(w * t as f64) as f32;
            let (y64, ()) = th64.inverse_f(v as f64, (), &h64, &[(); 3]);
            let (yc, ycl) = comp.inverse_f(v, 0.0, &hc, &hl);
            let (yp, _) = plain.inverse_f(v, 0.0, &hp, &[0.0; 3]);
            h64 = [y64, h64[0], h64[1]];
            hc = [yc, hc[0], hc[1]];
            hl = [ycl, hl[0], hl[1]];
            hp = [yp, hp[0], hp[1]];
            err_c = err_c.max((yc as f64 + ycl as f64 - y64).abs());
            err_p = err_p.max((yp as f64 - y64).abs());
            peak = peak.max(y64.abs());
        }
        assert!(peak > 1e3, "{peak}");
        assert!(err_p > 1e-5 * peak, "plain {err_p} of {peak}");
        assert!(err_c < 1e-3 * err_p, "compensated {err_c}, plain {err_p}");
    }

    #[test]
    fn fast_two_sum_equals_two_sum_where_it_applies() {
        // |a| ≥ |b|, b of any sign and down to 2^-40 of a: the same s and e, and
        // s + e = a + b exactly (in float64, which holds both).
        let mut seed = 3u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for k in 0..20000 {
            let a = ((0.5 + rnd()) * libm::exp2(40.0 * rnd() - 20.0)) as f32;
            let m = if k % 3 == 0 { rnd() } else { libm::exp2(-40.0 * rnd()) };
            let b = (a as f64 * m * if k % 2 == 0 { 1.0 } else { -1.0 }) as f32;
            let (b, a) = if b.abs() > a.abs() { (a, b) } else { (b, a) };
            let fast = fast_two_sum(a, b);
            assert_eq!(fast, two_sum(a, b), "{a} {b}");
            assert_eq!(fast.0 as f64 + fast.1 as f64, a as f64 + b as f64);
        }
    }
}

/// Snapshots ([`crate::snapshot`]): the recursion's state (δ, its rounding error,
/// P, the filter histories, the counters); its coefficients and θ₀ are the
/// configuration's, rebuilt by [`Rpe32::new`].
impl Rpe32 {
    /// Writes the state (not the configuration) as words.
    pub fn save_state(&self, out: &mut impl FnMut(u64)) {
        use crate::snapshot::{put_f32, put_f32s};
        let t = &self.theta;
        put_f32s(out, t.d.iter());
        put_f32s(out, t.c.iter());
        put_f32s(out, t.tail.iter());
        match &self.p.form {
            Form32::Dense(p) => {
                out(0);
                put_f32s(out, p.matrix().iter());
            }
            Form32::Ud(pair) => {
                out(1);
                let ud = pair.now();
                for col in ud.square() {
                    put_f32s(out, col.iter());
                }
                put_f32s(out, ud.d.iter());
                put_f32s(out, ud.dlo.iter());
            }
        }
        let h = &self.hist;
        for a in [&h.u, &h.xhat, &h.uf, &h.xf, &h.xhat_lo, &h.uf_lo, &h.xf_lo] {
            put_f32s(out, a.iter());
        }
        out(self.p.q_left as u64);
        put_f32s(out, t.stability.f.iter());
        put_f32s(out, t.stability.margins.iter());
        put_f32(out, t.stability.pair);
        put_f32(out, self.last_error);
        put_f32(out, self.sigma2);
        let k = &self.counts;
        for w in [k.held, k.clipped, k.unstable, k.degenerate, k.refused] {
            out(w);
        }
    }

    /// Reads what [`Rpe32::save_state`] wrote onto a recursion of the same
    /// configuration (refused: a covariance of the other form).
    pub fn restore_state(&mut self, r: &mut crate::snapshot::Reader<'_>) -> Result<(), Error> {
        use crate::snapshot::BAD_SNAPSHOT;
        let mut n = *self;
        n.theta.d = r.f32s()?;
        n.theta.c = r.f32s()?;
        // The predictor's tail is derived from δ (in this build's definition), not read.
        let _tail: [f32; N] = r.f32s()?;
        n.theta.refresh_tail();
        let form = r.word()?;
        match &mut n.p.form {
            Form32::Dense(p) => {
                if form != 0 {
                    return Err(BAD_SNAPSHOT);
                }
                for v in p.matrix_mut().iter_mut() {
                    *v = r.f32()?;
                }
            }
            Form32::Ud(pair) => {
                if form != 1 {
                    return Err(BAD_SNAPSHOT);
                }
                let mut sq = [[0.0f32; N]; N];
                for col in sq.iter_mut() {
                    *col = r.f32s()?;
                }
                let ud = pair.now_mut();
                ud.from_square(&sq).ok_or(BAD_SNAPSHOT)?;
                ud.d = r.f32s()?;
                ud.dlo = r.f32s()?;
            }
        }
        n.hist = History {
            u: r.f32s()?,
            xhat: r.f32s()?,
            uf: r.f32s()?,
            xf: r.f32s()?,
            xhat_lo: r.f32s()?,
            uf_lo: r.f32s()?,
            xf_lo: r.f32s()?,
        };
        n.p.q_left = r.u32()?;
        n.theta.stability = Stability32 {
            f: r.f32s()?,
            margins: r.f32s()?,
            pair: r.f32()?,
        };
        n.last_error = r.f32()?;
        n.sigma2 = r.f32()?;
        n.counts = Counts {
            held: r.word()?,
            clipped: r.word()?,
            unstable: r.word()?,
            degenerate: r.word()?,
            refused: r.word()?,
        };
        *self = n;
        Ok(())
    }
}

/// Snapshots ([`crate::snapshot`]): the prefilter's states, the recursion's and the
/// read-out's warm start; the coefficients are the configuration's.
impl Estimator32 {
    /// Writes the state (not the configuration) as words.
    pub fn save_state(&self, out: &mut impl FnMut(u64)) {
        use crate::snapshot::{put_f32, put_f32s};
        // The layout of a [section][lane][delay] state (its order before the
        // prefilter was the float64 cascade's code).
        for sec in &self.stage.pre.0 {
            for lane in 0..2 {
                for delay in sec {
                    put_f32(out, delay[lane]);
                }
            }
        }
        self.stage.rpe.save_state(out);
        put_f32s(out, [self.pole.w.re, self.pole.w.im].iter());
    }

    /// Reads what [`Estimator32::save_state`] wrote onto a stage of the same
    /// configuration.
    pub fn restore_state(&mut self, r: &mut crate::snapshot::Reader<'_>) -> Result<(), Error> {
        let mut n = *self;
        for sec in n.stage.pre.0.iter_mut() {
            for lane in 0..2 {
                for delay in sec.iter_mut() {
                    delay[lane] = r.f32()?;
                }
            }
        }
        n.stage.rpe.restore_state(r)?;
        n.pole.w = Complex::new(r.f32()?, r.f32()?);
        *self = n;
        Ok(())
    }
}
