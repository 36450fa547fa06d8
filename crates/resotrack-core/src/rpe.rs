//! Recursive prediction-error identification of the output-error model, eqs. (4)-(7).
//!
//! Model (6): G(z, θ) = (b1 z⁻¹ + b2 z⁻² \[+ b3 z⁻³\]) / (1 + f1 z⁻¹ + f2 z⁻² + f3 z⁻³),
//! θ = (b1, b2, \[b3,\] f1, f2, f3). `N` is the number of parameters: 6 (nb = 3) or
//! 5 (nb = 2, the paper's footnote 3 with b3 = 0).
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

/// One sample's prediction, regressor and filter values, computed by
/// `RpeOe::prepare` before anything is stored.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Prepared<const N: usize> {
    x: f64,
    u: [f64; 3],
    uf: [f64; 3],
    xf: [f64; 3],
    psi: [f64; N],
    xhat: f64,
    eps: f64,
}

/// Filter histories of the state space (5): the last three values of u, x̂, u/F, x̂/F.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct History {
    u: [f64; 3],
    xhat: [f64; 3],
    uf: [f64; 3],
    xf: [f64; 3],
}

/// The OE version of RPE, exactly as eqs. (4)-(7) of the paper with [`RpeConfig::PAPER`].
///
/// ```
/// use resotrack_core::rpe::{RpeOe, RpeConfig};
/// let theta0 = [-8.456e-6, -2.564e-5, -5.425e-6, -1.191914, 1.317423, -0.401714];
/// let mut est = RpeOe::<6>::new(theta0, RpeConfig::PAPER).unwrap();
/// let xhat = est.step(0.0, 0.01).unwrap();
/// assert_eq!(xhat, 0.0); // x̂(0) = 0: all histories start at zero
/// assert!(est.step(f64::NAN, 0.0).is_err()); // refused, nothing changed
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct RpeOe<const N: usize> {
    cfg: RpeConfig,
    theta0: SVector<f64, N>,
    theta: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    hist: History,
    terms: GainTerms,
    last_error: f64,
    sigma2: f64,
    counts: Counts,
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

/// The gain update P(t) = (P − Pψψᵀ P / (c + ψᵀPψ))·scale + diag(q), precomputed
/// from [`Gain`] so that a step does one division.
#[derive(Clone, Copy, Debug, PartialEq)]
struct GainTerms {
    c: f64,
    scale: f64,
    q_b: f64,
    q_f: f64,
    /// The bounds as numbers, ∞ for "none", so the per-sample path tests a float.
    max_trace: f64,
    max_step: f64,
}

impl GainTerms {
    fn of(cfg: &RpeConfig) -> Self {
        let (c, scale, q_b, q_f) = match cfg.gain {
            Gain::Forgetting { lambda } => (lambda, 1.0 / lambda, 0.0, 0.0),
            Gain::Kalman { r, q_b, q_f } => (r, 1.0, q_b, q_f),
        };
        Self {
            c,
            scale,
            q_b,
            q_f,
            max_trace: cfg.max_trace.unwrap_or(f64::INFINITY),
            max_step: cfg.max_step.unwrap_or(f64::INFINITY),
        }
    }
}

impl<const N: usize> RpeOe<N> {
    const NB: usize = N - 3;
    const ORDER_OK: () = assert!(
        N == 5 || N == 6,
        "RpeOe<N>: N must be 5 (nb = 2) or 6 (nb = 3)"
    );

    /// A new estimator at θ̂(0) = `theta0`, P(0) = p0·I, all histories zero.
    ///
    /// Refuses a bad configuration, a non-finite θ0 and an unstable F(θ0).
    pub fn new(theta0: [f64; N], cfg: RpeConfig) -> Result<Self, Error> {
        #[allow(clippy::let_unit_value)]
        let () = Self::ORDER_OK;
        cfg.validate()?;
        all_finite("theta0", &theta0)?;
        let f = [theta0[N - 3], theta0[N - 2], theta0[N - 1]];
        if !is_stable(&f) {
            return Err(Error::Unstable("theta0"));
        }
        let theta0 = SVector::from(theta0);
        Ok(Self {
            cfg,
            theta0,
            theta: theta0,
            p: SMatrix::identity() * cfg.p0,
            hist: History::default(),
            terms: GainTerms::of(&cfg),
            last_error: 0.0,
            sigma2: {
                let s0 = match cfg.clip {
                    Some(c) => c.sigma0,
                    None => SIGMA0_DEFAULT,
                };
                s0 * s0
            },
            counts: Counts::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> RpeConfig {
        self.cfg
    }
    /// The current estimate θ̂(t) = (b…, f1, f2, f3).
    pub fn theta(&self) -> &SVector<f64, N> {
        &self.theta
    }
    /// The initial estimate θ̂(0).
    pub fn theta0(&self) -> &SVector<f64, N> {
        &self.theta0
    }
    /// The denominator coefficients (f1, f2, f3) of θ̂(t).
    pub fn f(&self) -> [f64; 3] {
        [self.theta[N - 3], self.theta[N - 2], self.theta[N - 1]]
    }
    /// The covariance P(t) = R(t)⁻¹ (symmetric by construction).
    pub fn covariance(&self) -> &SMatrix<f64, N, N> {
        &self.p
    }
    /// The last prediction error ε(t) = x(t) − x̂(t), in V (of the data the estimator was
    /// given: prefiltered if it sits behind a prefilter).
    pub fn last_error(&self) -> f64 {
        self.last_error
    }
    /// What happened to the samples so far.
    pub fn counts(&self) -> &Counts {
        &self.counts
    }
    /// The running scale σ̂ of the prediction error used by the outlier clip, V.
    pub fn error_scale(&self) -> f64 {
        libm::sqrt(self.sigma2)
    }

    /// Re-initialises P = p0·I and the filter states of (5) (x̂ = 0, ψ = 0); θ̂ as
    /// `theta` says; [`ResetTheta::CovarianceOnly`] resets P alone. (A prefilter in
    /// front, a data path outside the recursion, keeps running.)
    pub fn reset(&mut self, theta: ResetTheta) {
        self.p = SMatrix::identity() * self.cfg.p0;
        if theta == ResetTheta::CovarianceOnly {
            return;
        }
        self.hist = History::default();
        self.last_error = 0.0;
        if theta == ResetTheta::Initial {
            self.theta = self.theta0;
        }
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

    /// Counts a sample refused by [`Self::step_inner`] and skipped by its caller.
    #[cold]
    pub(crate) fn skipped(&mut self) {
        self.counts.refused += 1;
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

    /// One sample, `learn` = false for a sample known to be corrupt. `None`: the
    /// prediction or a filter state would not be finite; the sample is refused
    /// with the state unchanged (a caller that skips it counts it: [`Self::skipped`]).
    // Always inlined: its callers (the estimator stage, the tracker, the loop) are
    // one per-sample path, and a call here cost 7 % of the loop's instructions.
    #[inline(always)]
    pub(crate) fn step_inner(&mut self, u_prev: f64, x: f64, learn: bool) -> Option<f64> {
        let st = self.prepare(u_prev, x)?;
        Some(self.apply(st, learn))
    }

    /// The first half of a step, which changes nothing: the prediction, the
    /// regressor and the filters' next values from θ̂(t-1); `None` if the sample
    /// must be refused (the prediction or a filter would overflow).
    #[inline(always)]
    pub(crate) fn prepare(&self, u_prev: f64, x: f64) -> Option<Prepared<N>> {
        let th = &self.theta;
        let (f1, f2, f3) = (th[N - 3], th[N - 2], th[N - 1]);
        let h = &self.hist;

        // State space (5) with θ̂(t-1): shift in u(t-1), filter by 1/F.
        let u = [u_prev, h.u[0], h.u[1]];
        let mut xhat = -f1 * h.xhat[0] - f2 * h.xhat[1] - f3 * h.xhat[2];
        for i in 0..Self::NB {
            xhat += th[i] * u[i];
        }
        let uf0 = u_prev - f1 * h.uf[0] - f2 * h.uf[1] - f3 * h.uf[2];
        let xf0 = h.xhat[0] - f1 * h.xf[0] - f2 * h.xf[1] - f3 * h.xf[2];
        let uf = [uf0, h.uf[0], h.uf[1]];
        let xf = [xf0, h.xf[0], h.xf[1]];
        let mut psi = [0.0; N];
        if self.cfg.equation_error() {
            // ψ = φ = (u(t-1..), −x(t-1), −x(t-2), −x(t-3)); h.xhat holds the measured x
            // (the 1/F filters above run on, unused).
            for i in 0..Self::NB {
                psi[i] = u[i];
            }
            for j in 0..3 {
                psi[Self::NB + j] = -h.xhat[j];
            }
        } else {
            for i in 0..Self::NB {
                psi[i] = uf[i];
            }
            for j in 0..3 {
                psi[Self::NB + j] = -xf[j];
            }
        }
        let eps = x - xhat;
        // Finite input can still overflow the prediction or the filters (|x| near
        // 1e300): refuse the sample before anything is stored.
        if !((eps + uf0 + xf0).abs() < f64::INFINITY) {
            return None;
        }
        Some(Prepared {
            x,
            u,
            uf,
            xf,
            psi,
            xhat,
            eps,
        })
    }

    /// The second half: the update (4), (7) (unless `learn` is false) and the new
    /// filter histories. Returns x̂(t).
    #[inline(always)]
    pub(crate) fn apply(&mut self, st: Prepared<N>, learn: bool) -> f64 {
        let Prepared {
            x,
            u,
            uf,
            xf,
            psi,
            xhat,
            eps,
        } = st;
        let h = self.hist;
        if !learn {
            self.counts.held += 1;
        } else if let Some(clip) = self.cfg.clip {
            let (gate2, floor2, a) = (
                clip.gate * clip.gate,
                clip.sigma0 * clip.sigma0,
                1.0 / clip.scale_time,
            );
            let e_in = huber(eps, &mut self.sigma2, gate2, floor2, a, &mut self.counts);
            self.update(&psi, e_in);
        } else {
            self.update(&psi, eps);
        }
        // The value fed back into the regressor: x̂(t), or θ̂(t)ᵀφ(t) a posteriori.
        let fed = if self.cfg.regressor == Regressor::EquationError {
            x
        } else if self.cfg.regressor == Regressor::OutputErrorAPosteriori {
            let t = &self.theta;
            let mut v = -t[N - 3] * h.xhat[0] - t[N - 2] * h.xhat[1] - t[N - 1] * h.xhat[2];
            for i in 0..Self::NB {
                v += t[i] * u[i];
            }
            if v.abs() < f64::INFINITY {
                v
            } else {
                xhat
            }
        } else {
            xhat
        };
        self.hist = History {
            u,
            xhat: [fed, h.xhat[0], h.xhat[1]],
            uf,
            xf,
        };
        self.last_error = eps;
        xhat
    }

    /// Eqs. (4) and (7) with the matrix-inversion lemma, upper triangle mirrored.
    /// Always inlined: the step is one path, and a call here cost the RPE step
    /// a quarter of its time in the benchmark (callgrind showed it out of line).
    #[inline(always)]
    fn update(&mut self, psi: &[f64; N], eps: f64) {
        let GainTerms {
            c,
            scale,
            q_b,
            q_f,
            max_trace,
            max_step,
        } = self.terms;
        // P is exactly symmetric, so P ψ is a sum of P's columns (contiguous in
        // nalgebra's column-major storage).
        let p: &[[f64; N]; N] = &self.p.data.0; // p[j][i] = P(i, j), column-major
        let mut pp = p[0].map(|v| v * psi[0]);
        for j in 1..N {
            for i in 0..N {
                pp[i] += p[j][i] * psi[j];
            }
        }
        let mut denom = c;
        for i in 0..N {
            denom += psi[i] * pp[i];
        }
        if !((denom > 0.0) & (denom < f64::INFINITY) & (eps.abs() < f64::INFINITY)) {
            self.counts.degenerate += 1;
            return;
        }
        let inv = 1.0 / denom;
        let mut step = inv * eps;
        if max_step.is_finite() {
            let mut big = 0.0f64;
            for i in Self::NB..N {
                big = big.max((pp[i] * step).abs());
            }
            if big > max_step {
                step *= max_step / big;
            }
        }
        let mut theta = self.theta;
        let mut g = [0.0; N]; // the gain P(t-1)ψ / denom
        for i in 0..N {
            theta[i] += pp[i] * step; // θ + P(t) ψ ε, P(t)ψ = Pψ / denom
            g[i] = pp[i] * inv;
        }
        // The new diagonal first: for a symmetric positive semi-definite P,
        // |P_ij| ≤ √(P_ii P_jj), so a NaN or an overflow anywhere in the new P
        // shows on its diagonal, and the update can be refused before P is touched.
        let mut diag = [0.0; N];
        let mut trace = 0.0;
        for j in 0..N {
            let q = if j < Self::NB { q_b } else { q_f };
            diag[j] = (p[j][j] - g[j] * pp[j]) * scale + q;
            trace += diag[j];
        }
        // One test for θ and the trace: a sum is finite only if every term is
        // (an overflow of the sum itself only refuses the update).
        let mut sum = trace;
        for v in theta.iter() {
            sum += v;
        }
        let ok = sum.abs() < f64::INFINITY;
        if !ok {
            self.counts.degenerate += 1;
            return;
        }
        // In place: each entry depends only on its own old value. Upper triangle
        // computed, lower mirrored: exactly symmetric.
        let p = &mut self.p.data.0;
        for j in 0..N {
            for i in 0..j {
                let v = (p[j][i] - g[i] * pp[j]) * scale;
                p[j][i] = v;
                p[i][j] = v;
            }
            p[j][j] = diag[j];
        }
        if trace > max_trace {
            // The trace bound: scale the whole P down (rare, so out of the common path).
            self.p *= max_trace / trace;
        }
        let f = [theta[N - 3], theta[N - 2], theta[N - 1]];
        if is_stable(&f) {
            self.theta = theta;
            return;
        }
        self.unstable(theta);
    }

    /// The guard's rare path: θ̂(t) would make F unstable. Kept out of line so the
    /// common path of [`Self::update`] stays small.
    #[cold]
    #[inline(never)]
    fn unstable(&mut self, mut theta: SVector<f64, N>) {
        self.counts.unstable += 1;
        if let StabilityGuard::Project {
            stability_radius: rho,
        } = self.cfg.stability_guard
        {
            let f = [theta[N - 3], theta[N - 2], theta[N - 1]];
            if let Ok(fp) = project_stable(&f, rho) {
                if is_stable(&fp) {
                    theta[N - 3] = fp[0];
                    theta[N - 2] = fp[1];
                    theta[N - 1] = fp[2];
                    self.theta = theta;
                }
            }
        }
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
    const TAG: u64 = crate::snapshot::tag(if N == 6 { b"RPE6 v1 " } else { b"RPE5 v1 " });

    /// Writes the whole state as words; [`RpeOe::restore`] reads it back.
    pub fn save(&self, out: &mut impl FnMut(u64)) {
        use crate::snapshot::{put_f64, put_f64s};
        // Every field named, so a field added later cannot be forgotten here.
        let Self {
            cfg,
            theta0,
            theta,
            p,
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
        let History { u, xhat, uf, xf } = hist;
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
        e.theta = SVector::from(theta);
        for v in e.p.iter_mut() {
            *v = r.f64()?;
        }
        e.hist = History {
            u: r.f64s()?,
            xhat: r.f64s()?,
            uf: r.f64s()?,
            xf: r.f64s()?,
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
        assert_eq!(full.hist, History::default());
        // So the next prediction is the one the estimator would have made without
        // the reset, while the full reset predicts x̂ = 0 from zeroed states.
        let mut twin = before.clone();
        let (u, x) = (0.2, 0.1);
        assert_eq!(e.step(u, x).unwrap(), twin.step(u, x).unwrap());
        assert_eq!(full.step(u, x).unwrap(), before.theta()[0] * u);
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
