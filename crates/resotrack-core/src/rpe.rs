//! Recursive prediction-error identification of the output-error model, eqs. (4)-(7).
//!
//! Model (6): G(z, θ) = (b1 z⁻¹ + b2 z⁻² \[+ b3 z⁻³\]) / (1 + f1 z⁻¹ + f2 z⁻² + f3 z⁻³),
//! θ = (b1, b2, \[b3,\] f1, f2, f3). `N` is the number of parameters: 6 (nb = 3) or
//! 5 (nb = 2, the paper's footnote 3 with b3 = 0).
//!
//! `N` = 7 is the form with a direct term b0 (issue 23 §2, a capacitive feedthrough
//! of u into x): G(z, θ) = b0 z⁻¹ + B(z)/F(z), θ = (b0, b1, b2, b3, f1, f2, f3). b0
//! multiplies the newest u the step is given, u(t−1) (the DAC's held u, which is
//! what a feedthrough couples into x(t)), outside 1/F; the motional part B/F, its
//! pole and its gain are read with b0 excluded. Its regressor entry: u(t−1) in the
//! output-error forms (x̂(t) = b0 u(t−1) + x̂ₘ(t), the predictor's history holds the
//! motional x̂ₘ), (F̂u)(t−1) = u(t−1) + Σ f̂ᵢ u(t−1−i) in the equation-error form
//! (F x = B u + b0 F u(t−1): the measured x stays in the prediction, and the f's
//! gradient is −(x(t−i) − b̂0 u(t−1−i)), the measured x less the direct term).
//!
//! One step at sample t, from θ(t-1), u(t-1) and x(t):
//! - predictor and gradient through the state space (5) of [G; ∂G/∂θ]:
//!   x̂(t) = Σ bᵢ u(t-i) − Σ fᵢ x̂(t-i),
//!   ψ_bᵢ(t) = (q⁻ⁱ u / F)(t), ψ_fᵢ(t) = −(q⁻ⁱ x̂ / F)(t);
//! - covariance P = R⁻¹ by the matrix-inversion lemma applied to (7):
//!   P(t) = [P − Pψψᵀ P / (λ + ψᵀPψ)] / λ, computed on one triangle and mirrored;
//! - update (4): θ̂(t) = θ̂(t-1) + P(t) ψ(t) (x(t) − x̂(t)), with P(t)ψ = Pψ / (λ + ψᵀPψ);
//! - the stability guard ([`StabilityGuard`]): if F(θ̂(t)) is not stable, θ̂(t) = θ̂(t-1).
//!
//! Options beyond the paper ([`RpeConfig`]): the Kalman (random-walk) form of the
//! gain, the regressor form ([`Regressor`]: equation error, x(t-i) measured in the
//! regressor and ψ = φ, or the a-posteriori output error), a Huber clip of ε
//! ([`Clip`]), bounds on trace(P) and on the step, stability projection.
//! [`RpeConfig::PAPER`] has none. A prefilter on u and x is a stage of its own in
//! front of the recursion ([`crate::estimator`]).

use crate::error::{all_finite, finite, Error};
use crate::pole::{is_stable, project_stable};
use crate::real::Real;
use nalgebra::{SMatrix, SVector};

/// How the gain and the covariance P are updated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Gain {
    /// The paper's eq. (7) with forgetting factor λ in (0, 1]:
    /// P(t) = [P − Pψψᵀ P / (λ + ψᵀPψ)] / λ.
    Forgetting {
        /// λ, 0 < λ ≤ 1.
        lambda: f64,
    },
    /// The Kalman-filter (random-walk) form, as the 'kf' method of MATLAB's
    /// `recursiveOE`: θ₀ drifts as a random walk of covariance diag(q_b…, q_f…)
    /// per sample, the measurement noise has variance r:
    /// P(t) = P − Pψψᵀ P / (r + ψᵀPψ) + Q.
    Kalman {
        /// Measurement-noise variance r > 0 (V²).
        r: f64,
        /// Random-walk variance per sample of each b parameter, ≥ 0.
        q_b: f64,
        /// Random-walk variance per sample of each f parameter, ≥ 0.
        q_f: f64,
    },
}

/// What happens when an update would make F(θ̂) unstable.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StabilityGuard {
    /// The paper's guard: keep θ̂(t-1).
    Reject,
    /// Reflect the unstable roots of F into the circle of radius `stability_radius` < 1.
    Project {
        /// The largest root radius kept, 0 < ρ < 1 (the setting `stability_radius`).
        stability_radius: f64,
    },
}

/// The former name of [`StabilityGuard`] (until 2026-12-16; one release).
#[deprecated(
    note = "renamed to `StabilityGuard` (one name per concept: \"guard\" alone was also the sensor guard)"
)]
pub type Guard = StabilityGuard;

/// Which regressor the recursion uses (eqs. (5)-(6) and their variants).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Regressor {
    /// The paper's output error: x̂(t-i) of the model in the regressor, ψ filtered by 1/F.
    OutputError,
    /// Output error with the a-posteriori prediction θ̂(t)ᵀφ(t) fed back into the
    /// regressor (Ljung's RPE) instead of the a-priori x̂(t) of eq. (5).
    OutputErrorAPosteriori,
    /// The equation-error (ARX) form: the regressor holds the measured x(t-i) in place
    /// of x̂(t-i) and is not filtered by 1/F, so ψ = φ and the criterion is quadratic
    /// in θ (one minimum, found from any start), at the price of a bias under coloured
    /// noise that a band-pass prefilter keeps small.
    EquationError,
}

/// Huber's ψ on the prediction error: an error beyond `gate`·σ̂ enters the update
/// clipped to ±`gate`·σ̂. σ̂² is a running mean of the clipped ε², so isolated
/// outliers barely move it while a lasting change of the plant raises it and is
/// followed: the direction of every error still reaches θ̂, only its size is bounded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Clip {
    /// The clip in units of σ̂, > 0.
    pub gate: f64,
    /// Time constant of σ̂², in samples (≥ 1).
    pub scale_time: f64,
    /// Initial σ̂ and its floor, V (> 0): errors below `gate`·`sigma0` are never clipped.
    pub sigma0: f64,
}

/// Tuning of the recursion. [`RpeConfig::PAPER`] is the paper's algorithm and nothing
/// else; every option beyond it is an `Option` or an enum, so a meaningless
/// combination cannot be written.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RpeConfig {
    /// Gain and covariance update.
    pub gain: Gain,
    /// Initial covariance P(0) = p0·I, p0 > 0 (the paper's R(0) = 0.01 I, so p0 = 100).
    pub p0: f64,
    /// Upper bound on trace(P): a larger P is scaled down to it (None: no bound, the paper).
    pub max_trace: Option<f64>,
    /// The stability guard.
    pub stability_guard: StabilityGuard,
    /// The regressor form (the paper: [`Regressor::OutputError`]).
    pub regressor: Regressor,
    /// The Huber clip of ε (None: off, the paper).
    pub clip: Option<Clip>,
    /// Largest change of any f coefficient in one update; a larger step is scaled
    /// down (None: no bound, the paper).
    pub max_step: Option<f64>,
}

/// The paper's forgetting factor λ (section III.A).
pub const PAPER_LAMBDA: f64 = 0.99998;
/// The paper's initial covariance: R(0) = 0.01 I, so P(0) = 100 I.
pub const PAPER_P0: f64 = 100.0;

/// σ̂ a fresh estimator starts from when it has no clip (it is only reported then), V.
pub const SIGMA0_DEFAULT: f64 = 1e-3;

impl RpeConfig {
    /// The paper's tuning: λ = 0.99998, P(0) = 100 I, guard by rejection, nothing else.
    pub const PAPER: Self = Self::new(PAPER_LAMBDA, PAPER_P0);

    /// The paper's algorithm with forgetting factor `lambda` and P(0) = `p0`·I.
    pub const fn new(lambda: f64, p0: f64) -> Self {
        Self {
            gain: Gain::Forgetting { lambda },
            p0,
            max_trace: None,
            stability_guard: StabilityGuard::Reject,
            regressor: Regressor::OutputError,
            clip: None,
            max_step: None,
        }
    }

    /// True for the equation-error form.
    #[inline]
    pub const fn equation_error(&self) -> bool {
        matches!(self.regressor, Regressor::EquationError)
    }

    /// Refuses λ outside (0, 1], p0 ≤ 0, r ≤ 0, q < 0, ρ outside (0, 1), a
    /// non-positive bound or a bad clip, naming the field.
    pub fn validate(&self) -> Result<(), Error> {
        match self.gain {
            Gain::Forgetting { lambda } => {
                let l = finite("forgetting_factor", lambda)?;
                if !(l > 0.0 && l <= 1.0) {
                    return Err(Error::OutOfRange {
                        field: "forgetting_factor",
                        expected: "in (0, 1]",
                    });
                }
            }
            Gain::Kalman { r, q_b, q_f } => {
                if !(finite("noise_variance", r)? > 0.0) {
                    return Err(Error::OutOfRange {
                        field: "noise_variance",
                        expected: "> 0",
                    });
                }
                if !(finite("drift_b", q_b)? >= 0.0) {
                    return Err(Error::OutOfRange {
                        field: "drift_b",
                        expected: ">= 0",
                    });
                }
                if !(finite("drift_f", q_f)? >= 0.0) {
                    return Err(Error::OutOfRange {
                        field: "drift_f",
                        expected: ">= 0",
                    });
                }
            }
        }
        if !(finite("initial_covariance", self.p0)? > 0.0) {
            return Err(Error::OutOfRange {
                field: "initial_covariance",
                expected: "> 0",
            });
        }
        if let Some(m) = self.max_trace {
            if !(finite("max_trace", m)? > 0.0) {
                return Err(Error::OutOfRange {
                    field: "max_trace",
                    expected: "> 0 (or None)",
                });
            }
        }
        if let StabilityGuard::Project {
            stability_radius: rho,
        } = self.stability_guard
        {
            let r = finite("stability_radius", rho)?;
            if !(r > 0.0 && r < 1.0) {
                return Err(Error::OutOfRange {
                    field: "stability_radius",
                    expected: "in (0, 1)",
                });
            }
        }
        if let Some(c) = self.clip {
            if !(finite("outlier_gate", c.gate)? > 0.0) {
                return Err(Error::OutOfRange {
                    field: "outlier_gate",
                    expected: "> 0 (or None)",
                });
            }
            if !(finite("scale_time", c.scale_time)? >= 1.0) {
                return Err(Error::OutOfRange {
                    field: "scale_time",
                    expected: ">= 1 sample",
                });
            }
            if !(finite("sigma0", c.sigma0)? > 0.0) {
                return Err(Error::OutOfRange {
                    field: "sigma0",
                    expected: "> 0 V",
                });
            }
        }
        if let Some(m) = self.max_step {
            if !(finite("max_step", m)? > 0.0) {
                return Err(Error::OutOfRange {
                    field: "max_step",
                    expected: "> 0 (or None)",
                });
            }
        }
        Ok(())
    }
}

/// What [`RpeOe::reset`] does with θ̂ (and, for [`ResetTheta::CovarianceOnly`],
/// with the filter states).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResetTheta {
    /// Keep the current estimate θ̂(t); P = p0·I and the filter states zeroed.
    Keep,
    /// Restore the initial estimate θ̂(0); P = p0·I and the filter states zeroed.
    Initial,
    /// Reset P = p0·I alone: θ̂(t), the predictor, gradient and regressor states of
    /// (5) and ε(t) are kept, so x̂ goes on predicting the oscillation it was
    /// predicting (not one of the paper's readings: its "re-initialise" zeroes x̂ and ψ).
    CovarianceOnly,
}

/// What happened to the samples an estimator was given, one counter per event.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    /// Samples run without learning (known corrupt: [`RpeOe::step_hold`], the sensor guard).
    pub held: u64,
    /// Prediction errors that entered the update clipped by the Huber clip.
    pub clipped: u64,
    /// Updates the stability guard rejected (or projected): F(θ̂(t)) was not stable.
    pub unstable: u64,
    /// Updates refused because the gain's denominator, θ̂ or P would not be finite
    /// (θ̂(t-1) and P(t-1) kept).
    pub degenerate: u64,
    /// Samples refused whole because the prediction or a filter would overflow
    /// (skipped by the block runner and the tracker; [`RpeOe::step`] returns an error).
    pub refused: u64,
}

// ---------------------------------------------------------------------------
// The recursion, written once over the number format
// ---------------------------------------------------------------------------

/// The configuration's numbers in the recursion's float type, precomputed so that a
/// step does one division: the gain update P(t) = (P − Pψψᵀ P / (c + ψᵀPψ))·scale +
/// diag(q), the bounds (∞ for "none", so the per-sample path tests a float), the
/// clip's constants and the forms.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Terms<F> {
    /// λ (forgetting) or r (Kalman): the denominator's constant.
    pub c: F,
    /// 1/λ (forgetting) or 1 (Kalman).
    pub scale: F,
    /// The random walk per sample of each b and each f parameter (0: forgetting).
    pub q_b: F,
    /// See `q_b`.
    pub q_f: F,
    /// P(0) = p0·I.
    pub p0: F,
    /// The trace bound (∞: none).
    pub max_trace: F,
    /// The step bound (∞: none).
    pub max_step: F,
    /// gate², floor σ0², 1/scale_time (the Huber clip), or None.
    pub clip: Option<(F, F, F)>,
    /// σ̂² at the start, V².
    pub sigma2_0: F,
    /// The equation-error regressor.
    pub equation_error: bool,
    /// The a-posteriori output error: θ̂(t)ᵀφ(t) fed back into the regressor.
    pub a_posteriori: bool,
    /// The projecting guard's radius ρ (None: the paper's rejection).
    pub project: Option<f64>,
}

impl<F: Real> Terms<F> {
    /// The numbers of `cfg` (computed in float64, then rounded to `F` once).
    pub fn of(cfg: &RpeConfig) -> Self {
        let (c, scale, q_b, q_f) = match cfg.gain {
            Gain::Forgetting { lambda } => (lambda, 1.0 / lambda, 0.0, 0.0),
            Gain::Kalman { r, q_b, q_f } => (r, 1.0, q_b, q_f),
        };
        let s0 = cfg.clip.map_or(SIGMA0_DEFAULT, |k| k.sigma0);
        Self {
            c: F::of(c),
            scale: F::of(scale),
            q_b: F::of(q_b),
            q_f: F::of(q_f),
            p0: F::of(cfg.p0),
            max_trace: F::of(cfg.max_trace.unwrap_or(f64::INFINITY)),
            max_step: F::of(cfg.max_step.unwrap_or(f64::INFINITY)),
            clip: cfg.clip.map(|k| {
                (
                    F::of(k.gate * k.gate),
                    F::of(k.sigma0 * k.sigma0),
                    F::of(1.0 / k.scale_time),
                )
            }),
            sigma2_0: F::of(s0 * s0),
            equation_error: cfg.equation_error(),
            a_posteriori: cfg.regressor == Regressor::OutputErrorAPosteriori,
            project: match cfg.stability_guard {
                StabilityGuard::Project { stability_radius } => Some(stability_radius),
                StabilityGuard::Reject => None,
            },
        }
    }
}

/// How θ̂ is held: plainly ([`Plain`], float64), or as a nominal θ₀ plus a
/// compensated deviation (the float32 [`crate::rpe32::Split32`]). The store
/// computes every product with θ̂ in its own arithmetic; the recursion around it is
/// [`Rpe`]'s, written once.
pub trait ThetaStore<F: Real, const N: usize>: Copy + core::fmt::Debug + PartialEq {
    /// A proposed θ̂(t), not stored yet.
    type Candidate: Copy;
    /// The low part the store keeps beside each value of a recursive history (the
    /// output-error model's x̂ and the 1/F filters' outputs, whose pole at radius
    /// 0.999993 amplifies every rounding by ~270): `()` where a value is held whole
    /// (float64), a float32 carry in [`crate::rpe32::Split32`].
    type Lo: Copy + core::fmt::Debug + PartialEq;
    /// The low part of a value held whole (a measured x, a history at rest).
    const LO_ZERO: Self::Lo;
    /// The model's output Σ bᵢ u(t−i) − Σ fᵢ `xh`(t−i) with θ̂ now, on a measured
    /// history (the equation-error form: no recursion); the motional part only (the
    /// direct term b0 of `N` = 7 is [`ThetaStore::direct`]), as in `predict_recursive`.
    fn predict(&self, u: &[F; 3], xh: &[F; 3]) -> F;
    /// The direct term b0 of the form `N` = 7 (0 for the other forms).
    #[inline(always)]
    fn direct(&self) -> F {
        F::ZERO
    }
    /// The output-error model's x̂(t) = Σ bᵢ u(t−i) − Σ fᵢ x̂(t−i), a recursion on
    /// its own history (`xh` and its low parts `xl`): x̂(t) and its low part.
    fn predict_recursive(&self, u: &[F; 3], xh: &[F; 3], xl: &[Self::Lo; 3]) -> (F, Self::Lo);
    /// One step of 1/F: (`v` + `vl`) − Σ fᵢ (`h` + `hl`)(t−i), and its low part.
    fn inverse_f(&self, v: F, vl: Self::Lo, h: &[F; 3], hl: &[Self::Lo; 3]) -> (F, Self::Lo);
    /// θ̂ + `pp`·`step` (the update (4), P(t)ψε = Pψ·step).
    fn propose(&self, pp: &[F; N], step: F) -> Self::Candidate;
    /// `sum` plus every number `c` is held in (finite only if each is).
    fn add_to(c: &Self::Candidate, sum: F) -> F;
    /// Whether F of `c` is stable (Jury's test, in the store's arithmetic).
    fn is_stable(&self, c: &Self::Candidate) -> bool;
    /// Stores `c` as θ̂(t).
    fn accept(&mut self, c: Self::Candidate);
    /// The projecting guard's rare path: reflects the unstable roots of F of `c`
    /// into radius `rho` (in float64) and stores the result if it is stable;
    /// otherwise θ̂(t−1) stays.
    fn project(&mut self, c: Self::Candidate, rho: f64);
    /// Back to θ̂(0).
    fn restore_initial(&mut self);
}

/// How P is held: the paper's dense update by the matrix-inversion lemma
/// ([`DenseMil`]), or the float32 forms of [`crate::rpe32::Cov32`] (UD factors).
pub trait CovStore<F: Real, const N: usize>: Copy + core::fmt::Debug + PartialEq {
    /// The new P (or what it is computed from), not stored yet.
    type Next;
    /// P(t−1)ψ, c + ψᵀP(t−1)ψ and the new P; None when the denominator is not
    /// positive and finite (nothing stored). A store may compute the new P into a
    /// spare of its own (`&mut`: the UD form's, so that no factor is copied), but P
    /// is what it was until [`CovStore::commit`].
    fn measure(&mut self, psi: &[F; N], t: &Terms<F>) -> Option<([F; N], F, Self::Next)>;
    /// The step ε / (c + ψᵀPψ) the update multiplies P(t−1)ψ by.
    fn step(next: &Self::Next, denom: F, eps: F) -> F;
    /// A sum finite only if every number the new P is held in is.
    fn finite_sum(next: &Self::Next) -> F;
    /// Stores the new P (the trace bound applied).
    fn commit(&mut self, pp: &[F; N], next: Self::Next, t: &Terms<F>);
    /// P = p0·I.
    fn reset(&mut self, p0: F);
    /// P = p0·I and any schedule of the store back to its start.
    fn restart(&mut self, p0: F) {
        self.reset(p0);
    }
}

/// θ̂ held plainly, in the float type `F` (float64: the paper's recursion), with θ̂(0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plain<F: Real, const N: usize> {
    theta0: SVector<F, N>,
    theta: SVector<F, N>,
}

impl<F: Real, const N: usize> Plain<F, N> {
    /// θ̂ = θ̂(0) = `theta0`.
    pub fn new(theta0: [F; N]) -> Self {
        let theta0 = SVector::from(theta0);
        Self {
            theta0,
            theta: theta0,
        }
    }
}

impl<F: Real, const N: usize> ThetaStore<F, N> for Plain<F, N> {
    type Candidate = SVector<F, N>;
    type Lo = ();
    const LO_ZERO: () = ();
    #[inline(always)]
    fn predict(&self, u: &[F; 3], xh: &[F; 3]) -> F {
        let th = &self.theta;
        let mut v = -th[N - 3] * xh[0] - th[N - 2] * xh[1] - th[N - 1] * xh[2];
        // The motional b's: θ[0..nb] (N = 5, 6), θ[1..4] after b0 (N = 7).
        let (nb, off) = if N == 7 { (3, 1) } else { (N - 3, 0) };
        for i in 0..nb {
            v += th[off + i] * u[i];
        }
        v
    }
    #[inline(always)]
    fn direct(&self) -> F {
        if N == 7 {
            self.theta[0]
        } else {
            F::ZERO
        }
    }
    #[inline(always)]
    fn predict_recursive(&self, u: &[F; 3], xh: &[F; 3], _: &[(); 3]) -> (F, ()) {
        (self.predict(u, xh), ())
    }
    #[inline(always)]
    fn inverse_f(&self, v: F, _: (), h: &[F; 3], _: &[(); 3]) -> (F, ()) {
        let th = &self.theta;
        (v - th[N - 3] * h[0] - th[N - 2] * h[1] - th[N - 1] * h[2], ())
    }
    #[inline(always)]
    fn propose(&self, pp: &[F; N], step: F) -> Self::Candidate {
        let mut theta = self.theta;
        for i in 0..N {
            theta[i] += pp[i] * step;
        }
        theta
    }
    #[inline(always)]
    fn add_to(c: &Self::Candidate, mut sum: F) -> F {
        for v in c.iter() {
            sum += *v;
        }
        sum
    }
    #[inline(always)]
    fn is_stable(&self, c: &Self::Candidate) -> bool {
        is_stable(&[c[N - 3].to_f64(), c[N - 2].to_f64(), c[N - 1].to_f64()])
    }
    #[inline(always)]
    fn accept(&mut self, c: Self::Candidate) {
        self.theta = c;
    }
    fn project(&mut self, mut c: Self::Candidate, rho: f64) {
        let f = [c[N - 3].to_f64(), c[N - 2].to_f64(), c[N - 1].to_f64()];
        if let Ok(fp) = project_stable(&f, rho) {
            if is_stable(&fp) {
                for j in 0..3 {
                    c[N - 3 + j] = F::of(fp[j]);
                }
                self.theta = c;
            }
        }
    }
    fn restore_initial(&mut self) {
        self.theta = self.theta0;
    }
}

/// P held as a dense matrix, updated by the matrix-inversion lemma on its upper
/// triangle and mirrored (eq. (7)): exactly symmetric.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DenseMil<F: Real, const N: usize> {
    p: SMatrix<F, N, N>,
}

impl<F: Real, const N: usize> DenseMil<F, N> {
    /// P = `p0`·I.
    pub fn new(p0: F) -> Self {
        let mut me = Self {
            p: SMatrix::from_element(F::ZERO),
        };
        me.reset(p0);
        me
    }
    /// P.
    pub fn matrix(&self) -> &SMatrix<F, N, N> {
        &self.p
    }
    /// P, to restore a snapshot.
    pub(crate) fn matrix_mut(&mut self) -> &mut SMatrix<F, N, N> {
        &mut self.p
    }
}

/// What [`DenseMil`]'s update computes before anything is stored: 1 / (c + ψᵀPψ),
/// the gain g = P(t−1)ψ / (c + ψᵀPψ), the new diagonal and its trace.
#[derive(Clone, Copy, Debug)]
pub struct MilNext<F, const N: usize> {
    inv: F,
    g: [F; N],
    diag: [F; N],
    trace: F,
}

impl<F: Real, const N: usize> CovStore<F, N> for DenseMil<F, N> {
    type Next = MilNext<F, N>;
    #[inline(always)]
    fn measure(&mut self, psi: &[F; N], t: &Terms<F>) -> Option<([F; N], F, Self::Next)> {
        // P is exactly symmetric, so P ψ is a sum of P's columns (contiguous in
        // nalgebra's column-major storage).
        let p: &[[F; N]; N] = &self.p.data.0; // p[j][i] = P(i, j), column-major
        let mut pp = p[0].map(|v| v * psi[0]);
        for j in 1..N {
            for i in 0..N {
                pp[i] += p[j][i] * psi[j];
            }
        }
        let mut denom = t.c;
        for i in 0..N {
            denom += psi[i] * pp[i];
        }
        if !((denom > F::ZERO) & (denom < F::INFINITY)) {
            return None;
        }
        let inv = F::ONE / denom;
        let mut g = [F::ZERO; N];
        for i in 0..N {
            g[i] = pp[i] * inv;
        }
        // The new diagonal first: for a symmetric positive semi-definite P,
        // |P_ij| ≤ √(P_ii P_jj), so a NaN or an overflow anywhere in the new P
        // shows on its diagonal, and the update can be refused before P is touched.
        let mut diag = [F::ZERO; N];
        let mut trace = F::ZERO;
        for j in 0..N {
            let q = if j < N - 3 { t.q_b } else { t.q_f };
            diag[j] = (p[j][j] - g[j] * pp[j]) * t.scale + q;
            trace += diag[j];
        }
        Some((pp, denom, MilNext { inv, g, diag, trace }))
    }
    #[inline(always)]
    fn step(next: &Self::Next, _denom: F, eps: F) -> F {
        next.inv * eps
    }
    #[inline(always)]
    fn finite_sum(next: &Self::Next) -> F {
        next.trace
    }
    #[inline(always)]
    fn commit(&mut self, pp: &[F; N], next: Self::Next, t: &Terms<F>) {
        let MilNext { g, diag, trace, .. } = next;
        // In place: each entry depends only on its own old value. Upper triangle
        // computed, lower mirrored: exactly symmetric.
        let p = &mut self.p.data.0;
        for j in 0..N {
            for i in 0..j {
                let v = (p[j][i] - g[i] * pp[j]) * t.scale;
                p[j][i] = v;
                p[i][j] = v;
            }
            p[j][j] = diag[j];
        }
        if trace > t.max_trace {
            // The trace bound: scale the whole P down (rare, so out of the common path).
            let k = t.max_trace / trace;
            for v in self.p.iter_mut() {
                *v = *v * k;
            }
        }
    }
    fn reset(&mut self, p0: F) {
        for (k, v) in self.p.iter_mut().enumerate() {
            *v = if k % (N + 1) == 0 { p0 } else { F::ZERO };
        }
    }
}

/// One sample's prediction, regressor and filter values, computed by
/// [`Rpe::prepare`] before anything is stored.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Prepared<F, L, const N: usize> {
    x: F,
    /// The motional prediction x̂ₘ(t) (x̂(t) without the direct term; x̂ for N ≠ 7).
    xhat_m: F,
    u: [F; 3],
    uf: [F; 3],
    xf: [F; 3],
    uf_lo: [L; 3],
    xf_lo: [L; 3],
    psi: [F; N],
    xhat: F,
    xhat_lo: L,
    eps: F,
}

/// Filter histories of the state space (5): the last three values of u, x̂ (x in
/// the equation-error form), u/F, x̂/F, and the low parts `L` the θ̂ store keeps
/// beside the recursive ones (`()` in float64: see [`ThetaStore::Lo`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct History<F, L> {
    pub(crate) u: [F; 3],
    pub(crate) xhat: [F; 3],
    pub(crate) uf: [F; 3],
    pub(crate) xf: [F; 3],
    pub(crate) xhat_lo: [L; 3],
    pub(crate) uf_lo: [L; 3],
    pub(crate) xf_lo: [L; 3],
}

impl<F: Real, L: Copy> History<F, L> {
    /// Every history at rest (`lo` the store's zero low part).
    pub(crate) const fn zero(lo: L) -> Self {
        Self {
            u: [F::ZERO; 3],
            xhat: [F::ZERO; 3],
            uf: [F::ZERO; 3],
            xf: [F::ZERO; 3],
            xhat_lo: [lo; 3],
            uf_lo: [lo; 3],
            xf_lo: [lo; 3],
        }
    }
}

/// The RPE recursion of eqs. (4)-(7) in the float type `F`, θ̂ held as `T` says and
/// P as `C` says, `N` parameters (θ = (b…, f1, f2, f3), nb = N − 3). Written once:
/// the predictor and the gradient filters of (5), the Huber clip, the gain, the
/// bounds and the guard; the stores do the arithmetic their representation needs.
/// [`RpeOe`] is the float64 instance (the paper's), [`crate::rpe32::Rpe32`] the
/// float32 one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rpe<F: Real, T: ThetaStore<F, N>, C, const N: usize, K = RpeConfig> {
    cfg: K,
    terms: Terms<F>,
    pub(crate) theta: T,
    pub(crate) p: C,
    pub(crate) hist: History<F, T::Lo>,
    pub(crate) last_error: F,
    pub(crate) sigma2: F,
    pub(crate) counts: Counts,
}

/// What a recursion keeps of its configuration besides its numbers ([`Terms`]):
/// the whole [`RpeConfig`] (float64: [`RpeOe::config`] and its snapshots), or
/// nothing (`()`, float32: its state fits the drive card's budget of
/// `crate::tracker32`).
pub trait KeepConfig: Copy + core::fmt::Debug + PartialEq {
    /// What is kept of `cfg`.
    fn keep(cfg: &RpeConfig) -> Self;
}

impl KeepConfig for RpeConfig {
    fn keep(cfg: &RpeConfig) -> Self {
        *cfg
    }
}

impl KeepConfig for () {
    fn keep(_: &RpeConfig) -> Self {}
}

/// The OE version of RPE, exactly as eqs. (4)-(7) of the paper with
/// [`RpeConfig::PAPER`], in float64 (θ̂ plain, P dense by the matrix-inversion lemma).
///
/// ```
/// use resotrack_core::rpe::{RpeOe, RpeConfig};
/// let theta0 = [-8.456e-6, -2.564e-5, -5.425e-6, -1.191914, 1.317423, -0.401714];
/// let mut est = RpeOe::<6>::new(theta0, RpeConfig::PAPER).unwrap();
/// let xhat = est.step(0.0, 0.01).unwrap();
/// assert_eq!(xhat, 0.0); // x̂(0) = 0: all histories start at zero
/// assert!(est.step(f64::NAN, 0.0).is_err()); // refused, nothing changed
/// ```
pub type RpeOe<const N: usize> = Rpe<f64, Plain<f64, N>, DenseMil<f64, N>, N>;

impl<F: Real, T: ThetaStore<F, N>, C: CovStore<F, N>, const N: usize, K: KeepConfig> Rpe<F, T, C, N, K> {
    const NB: usize = N - 3;
    /// The form with the direct term b0 (θ[0]), the motional b's after it.
    const DIRECT: bool = N == 7;
    /// Where the motional b's start in θ.
    const OFF: usize = if N == 7 { 1 } else { 0 };
    const ORDER_OK: () = assert!(
        N == 5 || N == 6 || N == 7,
        "Rpe: N must be 5 (nb = 2), 6 (nb = 3) or 7 (nb = 3 and the direct term b0)"
    );

    /// The recursion over the stores `theta` (at θ̂(0)) and `p` (at P(0)), all
    /// histories zero; `cfg` validated by the caller.
    pub(crate) fn with_stores(cfg: RpeConfig, theta: T, p: C) -> Self {
        #[allow(clippy::let_unit_value)]
        let () = Self::ORDER_OK;
        let terms = Terms::of(&cfg);
        Self {
            cfg: K::keep(&cfg),
            terms,
            theta,
            p,
            hist: History::zero(T::LO_ZERO),
            last_error: F::ZERO,
            sigma2: terms.sigma2_0,
            counts: Counts::default(),
        }
    }

    /// The last prediction error ε(t) = x(t) − x̂(t), in V (of the data the estimator was
    /// given: prefiltered if it sits behind a prefilter).
    pub fn last_error(&self) -> F {
        self.last_error
    }
    /// What happened to the samples so far.
    pub fn counts(&self) -> &Counts {
        &self.counts
    }
    /// The running scale σ̂ of the prediction error used by the outlier clip, V.
    pub fn error_scale(&self) -> F {
        self.sigma2.sqrt()
    }

    /// Re-initialises P = p0·I and the filter states of (5) (x̂ = 0, ψ = 0); θ̂ as
    /// `theta` says; [`ResetTheta::CovarianceOnly`] resets P alone. (A prefilter in
    /// front, a data path outside the recursion, keeps running.)
    pub fn reset(&mut self, theta: ResetTheta) {
        self.p.reset(self.terms.p0);
        if theta == ResetTheta::CovarianceOnly {
            return;
        }
        self.hist = History::zero(T::LO_ZERO);
        self.last_error = F::ZERO;
        if theta == ResetTheta::Initial {
            self.theta.restore_initial();
        }
    }

    /// Back to the state right after construction (θ̂(0), P(0), histories, σ̂, counts).
    pub fn restart(&mut self) {
        self.reset(ResetTheta::Initial);
        self.p.restart(self.terms.p0);
        self.sigma2 = self.terms.sigma2_0;
        self.counts = Counts::default();
    }

    /// Counts a sample refused by [`Self::step_inner`] and skipped by its caller.
    #[cold]
    pub(crate) fn skipped(&mut self) {
        self.counts.refused += 1;
    }

    /// One sample, `learn` = false for a sample known to be corrupt. `None`: the
    /// prediction or a filter state would not be finite; the sample is refused
    /// with the state unchanged (a caller that skips it counts it: [`Self::skipped`]).
    // Always inlined: its callers (the estimator stage, the tracker, the loop) are
    // one per-sample path, and a call here cost 7 % of the loop's instructions.
    #[inline(always)]
    pub(crate) fn step_inner(&mut self, u_prev: F, x: F, learn: bool) -> Option<F> {
        let st = self.prepare(u_prev, x)?;
        Some(self.apply(st, learn))
    }

    /// The first half of a step, which changes nothing: the prediction, the
    /// regressor and the filters' next values from θ̂(t-1); `None` if the sample
    /// must be refused (the prediction or a filter would overflow).
    #[inline(always)]
    pub(crate) fn prepare(&self, u_prev: F, x: F) -> Option<Prepared<F, T::Lo, N>> {
        let h = &self.hist;
        // State space (5) with θ̂(t-1): shift in u(t-1), filter by 1/F.
        let u = [u_prev, h.u[0], h.u[1]];
        let (xhat_m, xhat_lo) = if self.terms.equation_error {
            (self.theta.predict(&u, &h.xhat), T::LO_ZERO)
        } else {
            self.theta.predict_recursive(&u, &h.xhat, &h.xhat_lo)
        };
        let mut psi = [F::ZERO; N];
        // The direct term's regressor (N = 7): u(t−1) (output error) or (F̂u)(t−1)
        // (equation error; h.u[2] is u(t−4) until the shift below).
        let d = if !Self::DIRECT {
            F::ZERO
        } else if self.terms.equation_error {
            let lo = [T::LO_ZERO; 3];
            self.theta
                .inverse_f(u_prev, T::LO_ZERO, &[-h.u[0], -h.u[1], -h.u[2]], &lo)
                .0
        } else {
            u_prev
        };
        let xhat = if Self::DIRECT {
            psi[0] = d;
            xhat_m + self.theta.direct() * d
        } else {
            xhat_m
        };
        let eps = x - xhat;
        let (uf, xf, uf_lo, xf_lo, check) = if self.terms.equation_error {
            // ψ = φ = (u(t-1..), −x(t-1), −x(t-2), −x(t-3)); h.xhat holds the measured
            // x, and the 1/F filters, unused, do not run.
            for i in 0..Self::NB - Self::OFF {
                psi[Self::OFF + i] = u[i];
            }
            if Self::DIRECT {
                // ∂x̂/∂fᵢ = −(x(t−i) − b0 u(t−1−i)): the measured x less the direct term.
                let b0 = self.theta.direct();
                for j in 0..3 {
                    psi[Self::NB + j] = b0 * h.u[j] - h.xhat[j];
                }
            } else {
                for j in 0..3 {
                    psi[Self::NB + j] = -h.xhat[j];
                }
            }
            (h.uf, h.xf, h.uf_lo, h.xf_lo, eps + u_prev + d)
        } else {
            // (A store's low parts are within its values' rounding: a non-finite low
            // part makes its value non-finite, which the test below refuses.)
            let (uf0, ufl) = self.theta.inverse_f(u_prev, T::LO_ZERO, &h.uf, &h.uf_lo);
            let (xf0, xfl) = self.theta.inverse_f(h.xhat[0], h.xhat_lo[0], &h.xf, &h.xf_lo);
            let uf = [uf0, h.uf[0], h.uf[1]];
            let xf = [xf0, h.xf[0], h.xf[1]];
            let uf_lo = [ufl, h.uf_lo[0], h.uf_lo[1]];
            let xf_lo = [xfl, h.xf_lo[0], h.xf_lo[1]];
            for i in 0..Self::NB - Self::OFF {
                psi[Self::OFF + i] = uf[i];
            }
            for j in 0..3 {
                psi[Self::NB + j] = -xf[j];
            }
            (uf, xf, uf_lo, xf_lo, eps + uf0 + xf0)
        };
        // Finite input can still overflow the prediction or the filters (|x| near
        // the float type's limit): refuse the sample before anything is stored.
        if !(check.abs() < F::INFINITY) {
            return None;
        }
        Some(Prepared {
            x,
            xhat_m,
            u,
            uf,
            xf,
            uf_lo,
            xf_lo,
            psi,
            xhat,
            xhat_lo,
            eps,
        })
    }

    /// The second half: the update (4), (7) (unless `learn` is false) and the new
    /// filter histories. Returns x̂(t).
    #[inline(always)]
    pub(crate) fn apply(&mut self, st: Prepared<F, T::Lo, N>, learn: bool) -> F {
        let Prepared {
            x,
            xhat_m,
            u,
            uf,
            xf,
            uf_lo,
            xf_lo,
            psi,
            xhat,
            xhat_lo,
            eps,
        } = st;
        let h = self.hist;
        if !learn {
            self.counts.held += 1;
        } else if let Some((gate2, floor2, a)) = self.terms.clip {
            let e_in = huber(eps, &mut self.sigma2, gate2, floor2, a, &mut self.counts);
            self.update(&psi, e_in);
        } else {
            self.update(&psi, eps);
        }
        // The value fed back into the regressor: x̂(t), or θ̂(t)ᵀφ(t) a posteriori.
        let (fed, fed_lo) = if self.terms.equation_error {
            (x, T::LO_ZERO)
        } else if self.terms.a_posteriori {
            let (v, vl) = self.theta.predict_recursive(&u, &h.xhat, &h.xhat_lo);
            if v.abs() < F::INFINITY {
                (v, vl)
            } else {
                (xhat_m, xhat_lo)
            }
        } else {
            // The motional prediction (x̂ itself but for the form with b0).
            (xhat_m, xhat_lo)
        };
        let hist = &mut self.hist;
        hist.u = u;
        hist.xhat = [fed, h.xhat[0], h.xhat[1]];
        // The filters (and the low parts) move in the output-error forms only.
        if !self.terms.equation_error {
            hist.uf = uf;
            hist.xf = xf;
            hist.xhat_lo = [fed_lo, h.xhat_lo[0], h.xhat_lo[1]];
            hist.uf_lo = uf_lo;
            hist.xf_lo = xf_lo;
        }
        self.last_error = eps;
        xhat
    }

    /// Eqs. (4) and (7): P ψ, the gain, θ̂ and P as their stores hold them; a
    /// non-finite result keeps θ̂(t-1) and P(t-1), an unstable one goes to the guard.
    /// Always inlined: the step is one path, and a call here cost the RPE step
    /// a quarter of its time in the benchmark (callgrind showed it out of line).
    #[inline(always)]
    fn update(&mut self, psi: &[F; N], eps: F) {
        let t = &self.terms;
        let (pp, denom, next) = match self.p.measure(psi, t) {
            Some(m) if eps.abs() < F::INFINITY => m,
            _ => {
                self.counts.degenerate += 1;
                return;
            }
        };
        let mut step = C::step(&next, denom, eps);
        if t.max_step.is_finite() {
            let mut big = F::ZERO;
            for v in &pp[Self::NB..] {
                big = big.max((*v * step).abs());
            }
            if big > t.max_step {
                step = step * (t.max_step / big);
            }
        }
        let theta = self.theta.propose(&pp, step);
        // One test for θ and P: a sum is finite only if every term is (an overflow
        // of the sum itself only refuses the update).
        let sum = T::add_to(&theta, C::finite_sum(&next));
        if !(sum.abs() < F::INFINITY) {
            self.counts.degenerate += 1;
            return;
        }
        self.p.commit(&pp, next, t);
        if self.theta.is_stable(&theta) {
            self.theta.accept(theta);
            return;
        }
        self.unstable(theta);
    }

    /// The guard's rare path: θ̂(t) would make F unstable. The paper's guard keeps
    /// θ̂(t−1); the projecting one reflects F's unstable roots into ρ. Kept out of
    /// line so the common path of [`Self::update`] stays small.
    #[cold]
    #[inline(never)]
    pub(crate) fn unstable(&mut self, theta: T::Candidate) {
        self.counts.unstable += 1;
        if let Some(rho) = self.terms.project {
            self.theta.project(theta, rho);
        }
    }
}

impl<const N: usize> RpeOe<N> {
    /// A new estimator at θ̂(0) = `theta0`, P(0) = p0·I, all histories zero.
    ///
    /// Refuses a bad configuration, a non-finite θ0 and an unstable F(θ0).
    pub fn new(theta0: [f64; N], cfg: RpeConfig) -> Result<Self, Error> {
        cfg.validate()?;
        all_finite("theta0", &theta0)?;
        let f = [theta0[N - 3], theta0[N - 2], theta0[N - 1]];
        if !is_stable(&f) {
            return Err(Error::Unstable("theta0"));
        }
        Ok(Self::with_stores(cfg, Plain::new(theta0), DenseMil::new(cfg.p0)))
    }

    /// The configuration.
    pub fn config(&self) -> RpeConfig {
        self.cfg
    }
    /// The current estimate θ̂(t) = (b…, f1, f2, f3).
    pub fn theta(&self) -> &SVector<f64, N> {
        &self.theta.theta
    }
    /// The initial estimate θ̂(0).
    pub fn theta0(&self) -> &SVector<f64, N> {
        &self.theta.theta0
    }
    /// The denominator coefficients (f1, f2, f3) of θ̂(t).
    pub fn f(&self) -> [f64; 3] {
        let t = &self.theta.theta;
        [t[N - 3], t[N - 2], t[N - 1]]
    }
    /// The covariance P(t) = R(t)⁻¹ (symmetric by construction).
    pub fn covariance(&self) -> &SMatrix<f64, N, N> {
        &self.p.p
    }

    /// One sample of the recursion: `u_prev` = u(t-1) in V, `x` = x(t) in V.
    /// Returns the a-priori prediction x̂(t) in V.
    ///
    /// Non-finite input is refused with the state unchanged, and so is finite input
    /// so large that the prediction or the filters would overflow
    /// ([`Error::Overflow`]). An update whose
    /// F(θ̂(t)) is unstable keeps θ̂(t-1) (the paper's guard) or is projected;
    /// one whose θ̂ or P would not be finite keeps θ̂(t-1) and P(t-1).
    #[inline]
    pub fn step(&mut self, u_prev: f64, x: f64) -> Result<f64, Error> {
        finite("u_prev", u_prev)?;
        finite("x", x)?;
        self.step_finite(u_prev, x).ok_or(Error::Overflow("x_hat"))
    }

    /// [`RpeOe::step`] for inputs already known to be finite (the closed loop's path).
    #[inline]
    pub(crate) fn step_finite(&mut self, u_prev: f64, x: f64) -> Option<f64> {
        self.step_inner(u_prev, x, true)
    }

    /// Runs the predictor and the filters on one sample without updating θ̂ or P
    /// (the sample is known to be corrupt). Refuses non-finite input like [`RpeOe::step`].
    #[inline]
    pub fn step_hold(&mut self, u_prev: f64, x: f64) -> Result<f64, Error> {
        finite("u_prev", u_prev)?;
        finite("x", x)?;
        self.step_inner(u_prev, x, false)
            .ok_or(Error::Overflow("x_hat"))
    }
}

/// The Huber clip of [`Clip`], for both float types: ε beyond √(gate²·max(σ̂², σ0²))
/// enters clipped to that (counted in `counts.clipped`), and σ̂² (`sigma2`) moves
/// towards the clipped ε² by `a` = 1/scale_time (an overflowing σ̂² is not stored).
/// Returns the error the update uses.
#[inline(always)]
pub(crate) fn huber<F: Real>(eps: F, sigma2: &mut F, gate2: F, floor2: F, a: F, counts: &mut Counts) -> F {
    let lim2 = gate2 * sigma2.max(floor2);
    let e2 = eps * eps;
    let (e_in, s_new) = if e2 > lim2 {
        counts.clipped += 1;
        (lim2.sqrt().copysign(eps), *sigma2 + a * (lim2 - *sigma2))
    } else {
        (eps, *sigma2 + a * (e2 - *sigma2))
    };
    if s_new < F::INFINITY {
        *sigma2 = s_new;
    }
    e_in
}

/// Snapshots ([`crate::snapshot`]): the configuration, θ̂(0), θ̂, P, the filter
/// histories, ε, σ̂² and the counters. The gain terms are derived from the
/// configuration again, so a restored estimator continues bit for bit.
impl<const N: usize> RpeOe<N> {
    const TAG: u64 = crate::snapshot::tag(match N {
        7 => b"RPE7 v1 ",
        6 => b"RPE6 v1 ",
        _ => b"RPE5 v1 ",
    });

    /// Writes the whole state as words; [`RpeOe::restore`] reads it back.
    pub fn save(&self, out: &mut impl FnMut(u64)) {
        use crate::snapshot::{put_f64, put_f64s};
        // Every field named, so a field added later cannot be forgotten here.
        let Self {
            cfg,
            theta: Plain { theta0, theta },
            p: DenseMil { p },
            hist,
            terms: _,
            last_error,
            sigma2,
            counts,
        } = self;
        out(Self::TAG);
        save_config(cfg, out);
        put_f64s(out, theta0.iter());
        put_f64s(out, theta.iter());
        put_f64s(out, p.iter());
        let History { u, xhat, uf, xf, .. } = hist;
        for h in [u, xhat, uf, xf] {
            put_f64s(out, h.iter());
        }
        put_f64(out, *last_error);
        put_f64(out, *sigma2);
        let Counts {
            held,
            clipped,
            unstable,
            degenerate,
            refused,
        } = *counts;
        for c in [held, clipped, unstable, degenerate, refused] {
            out(c);
        }
    }

    /// The estimator [`RpeOe::save`] wrote. Refuses a snapshot of another type, a
    /// truncated one, and one whose configuration or θ̂(0) a new estimator refuses.
    pub fn restore(r: &mut crate::snapshot::Reader<'_>) -> Result<Self, Error> {
        r.expect(Self::TAG)?;
        let cfg = load_config(r)?;
        let theta0: [f64; N] = r.f64s()?;
        let mut e = Self::new(theta0, cfg)?;
        let theta: [f64; N] = r.f64s()?;
        all_finite("state", &theta)?;
        e.theta.theta = SVector::from(theta);
        for v in e.p.p.iter_mut() {
            *v = r.f64()?;
        }
        e.hist = History {
            u: r.f64s()?,
            xhat: r.f64s()?,
            uf: r.f64s()?,
            xf: r.f64s()?,
            ..History::zero(())
        };
        e.last_error = r.f64()?;
        e.sigma2 = r.f64()?;
        e.counts = Counts {
            held: r.word()?,
            clipped: r.word()?,
            unstable: r.word()?,
            degenerate: r.word()?,
            refused: r.word()?,
        };
        Ok(e)
    }
}

fn save_config(cfg: &RpeConfig, out: &mut impl FnMut(u64)) {
    use crate::snapshot::{put_f64, put_opt_f64};
    let RpeConfig {
        gain,
        p0,
        max_trace,
        stability_guard,
        regressor,
        clip,
        max_step,
    } = *cfg;
    match gain {
        Gain::Forgetting { lambda } => {
            out(0);
            for v in [lambda, 0.0, 0.0] {
                put_f64(out, v);
            }
        }
        Gain::Kalman { r, q_b, q_f } => {
            out(1);
            for v in [r, q_b, q_f] {
                put_f64(out, v);
            }
        }
    }
    put_f64(out, p0);
    put_opt_f64(out, max_trace);
    match stability_guard {
        StabilityGuard::Reject => {
            out(0);
            put_f64(out, 0.0);
        }
        StabilityGuard::Project {
            stability_radius: rho,
        } => {
            out(1);
            put_f64(out, rho);
        }
    }
    out(match regressor {
        Regressor::OutputError => 0,
        Regressor::OutputErrorAPosteriori => 1,
        Regressor::EquationError => 2,
    });
    out(clip.is_some() as u64);
    let c = clip.unwrap_or(Clip {
        gate: 0.0,
        scale_time: 0.0,
        sigma0: 0.0,
    });
    for v in [c.gate, c.scale_time, c.sigma0] {
        put_f64(out, v);
    }
    put_opt_f64(out, max_step);
}

fn load_config(r: &mut crate::snapshot::Reader<'_>) -> Result<RpeConfig, Error> {
    use crate::snapshot::BAD_SNAPSHOT;
    let gain_tag = r.word()?;
    let [g0, g1, g2] = r.f64s()?;
    let gain = match gain_tag {
        0 => Gain::Forgetting { lambda: g0 },
        1 => Gain::Kalman {
            r: g0,
            q_b: g1,
            q_f: g2,
        },
        _ => return Err(BAD_SNAPSHOT),
    };
    let p0 = r.f64()?;
    let max_trace = r.opt_f64()?;
    let guard_tag = r.word()?;
    let rho = r.f64()?;
    let stability_guard = match guard_tag {
        0 => StabilityGuard::Reject,
        1 => StabilityGuard::Project {
            stability_radius: rho,
        },
        _ => return Err(BAD_SNAPSHOT),
    };
    let regressor = match r.word()? {
        0 => Regressor::OutputError,
        1 => Regressor::OutputErrorAPosteriori,
        2 => Regressor::EquationError,
        _ => return Err(BAD_SNAPSHOT),
    };
    let has_clip = r.bool()?;
    let [gate, scale_time, sigma0] = r.f64s()?;
    let clip = has_clip.then_some(Clip {
        gate,
        scale_time,
        sigma0,
    });
    let max_step = r.opt_f64()?;
    let cfg = RpeConfig {
        gain,
        p0,
        max_trace,
        stability_guard,
        regressor,
        clip,
        max_step,
    };
    cfg.validate()?;
    Ok(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;

    const THETA0: [f64; 6] = [
        -8.456e-6, -2.564e-5, -5.425e-6, -1.191914, 1.317423, -0.401714,
    ];

    /// issue 27: the former names (`Guard`, `guard::`, `DEFAULT_RHO`) are the new items,
    /// for one release, and a bad radius names the setting by its new name.
    #[test]
    #[allow(deprecated)]
    fn the_former_names_are_the_new_items() {
        let g: Guard = StabilityGuard::Project {
            stability_radius: crate::presets::DEFAULT_RHO,
        };
        assert_eq!(
            g,
            StabilityGuard::Project {
                stability_radius: crate::presets::DEFAULT_STABILITY_RADIUS
            }
        );
        let old = crate::guard::SensorGuard {
            threshold: 0.25,
            holdoff: 3,
            max_hold: None,
        };
        let new: crate::sensor_guard::SensorGuard = old;
        assert_eq!(new.validate(), Ok(()));
        let cfg = RpeConfig {
            stability_guard: StabilityGuard::Project {
                stability_radius: 1.0,
            },
            ..RpeConfig::PAPER
        };
        assert!(matches!(
            cfg.validate(),
            Err(Error::OutOfRange {
                field: "stability_radius",
                ..
            })
        ));
    }

    #[test]
    fn bad_config_is_refused() {
        assert!(RpeOe::<6>::new(THETA0, RpeConfig::new(0.0, 100.0)).is_err());
        assert!(RpeOe::<6>::new(THETA0, RpeConfig::new(1.01, 100.0)).is_err());
        assert!(RpeOe::<6>::new(THETA0, RpeConfig::new(0.99, 0.0)).is_err());
        let mut bad = THETA0;
        bad[5] = 1.5;
        assert_eq!(
            RpeOe::<6>::new(bad, RpeConfig::PAPER).unwrap_err(),
            Error::Unstable("theta0")
        );
    }

    #[test]
    fn refused_step_changes_nothing() {
        let mut e = RpeOe::<6>::new(THETA0, RpeConfig::PAPER).unwrap();
        for t in 0..100 {
            e.step(libm::sin(t as f64), 0.1).unwrap();
        }
        let before = e.clone();
        assert_eq!(e.step(f64::INFINITY, 0.0), Err(Error::NonFinite("u_prev")));
        assert_eq!(e.step(0.0, f64::NAN), Err(Error::NonFinite("x")));
        assert_eq!(e, before);
    }

    #[test]
    fn covariance_only_reset_keeps_the_filter_states() {
        let mut e = RpeOe::<6>::new(THETA0, RpeConfig::PAPER).unwrap();
        for t in 0..2000 {
            let u = 0.5 * libm::sin(1.1647 * t as f64);
            e.step(u, 0.3 * libm::sin(1.1647 * (t as f64) - 0.4))
                .unwrap();
        }
        let before = e.clone();
        let mut full = e.clone();
        e.reset(ResetTheta::CovarianceOnly);
        full.reset(ResetTheta::Keep);
        // P alone: P = p0 I, θ̂, the histories and ε exactly as they were.
        assert_eq!(*e.covariance(), SMatrix::<f64, 6, 6>::identity() * PAPER_P0);
        assert_eq!(e.theta(), before.theta());
        assert_eq!(e.hist, before.hist);
        assert_eq!(e.last_error(), before.last_error());
        assert_eq!(full.covariance(), e.covariance());
        assert_eq!(full.hist, History::zero(()));
        // So the next prediction is the one the estimator would have made without
        // the reset, while the full reset predicts x̂ = 0 from zeroed states.
        let mut twin = before.clone();
        let (u, x) = (0.2, 0.1);
        assert_eq!(e.step(u, x).unwrap(), twin.step(u, x).unwrap());
        assert_eq!(full.step(u, x).unwrap(), before.theta()[0] * u);
    }

    /// A plant with a feedthrough: x(t) = D u(t−1) + (B/F) u, D = 0.3, F's complex pole
    /// at radius 0.95 and 1.17 rad/sample (0.19 of the rate), a real one at 0.5.
    fn feedthrough_data(n: usize) -> ([f64; 3], [f64; 3], f64, std::vec::Vec<(f64, f64)>) {
        let c = libm::cos(1.17);
        // F = (1 − 0.5 z⁻¹)(1 − 2·0.95 c z⁻¹ + 0.9025 z⁻²)
        let (a1, a2) = (-2.0 * 0.95 * c, 0.9025);
        let f = [a1 - 0.5, a2 - 0.5 * a1, -0.5 * a2];
        let b = [0.1, 0.05, -0.02];
        let dd = 0.3;
        let (mut u, mut y) = ([0.0f64; 3], [0.0f64; 3]);
        let mut s = 7u32;
        let mut out = std::vec::Vec::with_capacity(n);
        for _ in 0..n {
            // y(t) = Σ bᵢ u(t−i) − Σ fᵢ y(t−i); x(t) = y(t) + D u(t−1)
            let yt = b[0] * u[0] + b[1] * u[1] + b[2] * u[2] - f[0] * y[0] - f[1] * y[1] - f[2] * y[2];
            let x = yt + dd * u[0];
            out.push((u[0], x));
            y = [yt, y[0], y[1]];
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            let ut = if s >> 31 == 1 { 1.0 } else { -1.0 };
            u = [ut, u[0], u[1]];
        }
        (b, f, dd, out)
    }

    /// issue 23 §2: the form with the direct term (N = 7) identifies a feedthrough
    /// exactly in both regressor forms (b0 = D, the motional B and F the plant's), from
    /// b0 = 0 and B, F 10 % off; the form without it (N = 6) cannot hold it (its F moves).
    #[test]
    fn the_direct_term_identifies_a_feedthrough() {
        let (b, f, dd, data) = feedthrough_data(20_000);
        for regressor in [Regressor::OutputError, Regressor::EquationError] {
            let cfg = RpeConfig {
                regressor,
                ..RpeConfig::new(0.999, 100.0)
            };
            let th0 = [0.0, 0.9 * b[0], 0.9 * b[1], 0.9 * b[2], 0.9 * f[0], f[1], f[2]];
            let mut e = RpeOe::<7>::new(th0, cfg).unwrap();
            for &(u, x) in &data {
                e.step(u, x).unwrap();
            }
            let th = e.theta();
            let want = [dd, b[0], b[1], b[2], f[0], f[1], f[2]];
            for k in 0..7 {
                assert!((th[k] - want[k]).abs() < 1e-6, "{regressor:?} θ[{k}] = {} against {}", th[k], want[k]);
            }
            assert_eq!(e.f(), [th[4], th[5], th[6]]);
            let mut six = RpeOe::<6>::new([th0[1], th0[2], th0[3], th0[4], th0[5], th0[6]], cfg).unwrap();
            for &(u, x) in &data {
                six.step(u, x).unwrap();
            }
            let f6 = six.f();
            assert!((f6[0] - f[0]).abs() > 1e-3, "{regressor:?}: N = 6 held the feedthrough: {f6:?}");
        }
    }

    /// The direct term's snapshot tag is its own, and it restores bit for bit.
    #[test]
    fn the_direct_term_form_restores() {
        let (b, f, _, data) = feedthrough_data(500);
        let mut e = RpeOe::<7>::new([0.0, b[0], b[1], b[2], f[0], f[1], f[2]], RpeConfig::PAPER).unwrap();
        for &(u, x) in &data {
            e.step(u, x).unwrap();
        }
        let mut w = std::vec::Vec::new();
        e.save(&mut |v| w.push(v));
        let r = RpeOe::<7>::restore(&mut crate::snapshot::Reader::new(&w)).unwrap();
        assert_eq!(r, e);
        assert!(RpeOe::<6>::restore(&mut crate::snapshot::Reader::new(&w)).is_err());
    }

    #[test]
    fn covariance_stays_symmetric() {
        let mut e =
            RpeOe::<5>::new([0.1, 0.05, -1.2, 0.5, -0.1], RpeConfig::new(0.999, 10.0)).unwrap();
        let mut s = 1u32;
        for _ in 0..10_000 {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            let u = if s >> 31 == 1 { 1.0 } else { -1.0 };
            e.step(u, 0.3 * u).unwrap();
        }
        let p = e.covariance();
        assert_eq!(*p, p.transpose());
    }
}
