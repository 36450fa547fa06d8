//! Property tests of the core's facts: bad input never panics and changes nothing,
//! P stays symmetric, the pole solver finds the pole it was built from, the
//! controller realises its transfer function.
//!
//! Deterministic: every proptest runs from a fixed seed (and the committed
//! regressions), so CI cannot pass or fail by chance. `PROPTEST_EXPLORE=1 cargo
//! test` explores from a random seed instead, for local runs.

use nalgebra::Complex;
use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use resotrack_core::controller::Controller;
use resotrack_core::estimator::{Estimator, ModelEstimator};
use resotrack_core::pole::{
    closed_form_pole, complex_pole, is_stable, resonance_frequency, unit_pole,
};
use resotrack_core::presets;
use resotrack_core::rpe::{Regressor, RpeConfig, RpeOe, StabilityGuard};
use resotrack_core::tracker::Tracker;

/// The bench's closed loop and trackers, built from the core's presets.
#[path = "../../../benches/fixture.rs"]
mod fixture;

/// `cases` cases from a fixed seed (random with PROPTEST_EXPLORE set).
fn config(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        rng_seed: if std::env::var_os("PROPTEST_EXPLORE").is_some() {
            RngSeed::Random
        } else {
            RngSeed::Fixed(0x7e50_7ac4)
        },
        ..ProptestConfig::default()
    }
}

fn cubic(r: f64, ang: f64, p: f64) -> [f64; 3] {
    let a1 = -2.0 * r * ang.cos();
    let a0 = r * r;
    [a1 - p, a0 - p * a1, -p * a0]
}

/// Every number the estimator stores (θ̂, P, the error scale) is finite, in
/// either model form (with or without the direct term b0).
fn stores_finite(e: &ModelEstimator) -> bool {
    fn finite<const N: usize>(e: &Estimator<N>) -> bool {
        let r = e.rpe();
        r.theta().iter().all(|v| v.is_finite())
            && r.covariance().iter().all(|v| v.is_finite())
            && r.error_scale().is_finite()
    }
    match e {
        ModelEstimator::Motional(e) => finite(e),
        ModelEstimator::Direct(e) => finite(e),
    }
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn pole_solver_recovers_the_pole(r in 0.3f64..0.99999, ang in 0.05f64..3.0, p in -0.95f64..0.95,
                                     w0 in 0.0f64..196000.0) {
        let f = cubic(r, ang, p);
        prop_assert!(is_stable(&f));
        let z = complex_pole(&f, unit_pole(w0, 1.6e-5)).unwrap();
        let want = Complex::new(r * ang.cos(), r * ang.sin());
        prop_assert!((z - want).norm_sqr() < 1e-18, "{} vs {}", z, want);
        let zc = closed_form_pole(&f).unwrap();
        prop_assert!((zc - want).norm_sqr() < 1e-18);
        let (w, _) = resonance_frequency(&f, 1.6e-5, unit_pole(w0, 1.6e-5)).unwrap();
        prop_assert!((w - ang / 1.6e-5).abs() < 1e-6 * ang / 1.6e-5);
    }

    #[test]
    fn jury_agrees_with_roots(r in 0.0f64..1.5, ang in 0.05f64..3.0, p in -1.5f64..1.5) {
        let f = cubic(r, ang, p);
        let stable = r < 1.0 && p.abs() < 1.0;
        // Away from the boundary the test is exact.
        if (r - 1.0).abs() > 1e-9 && (p.abs() - 1.0).abs() > 1e-9 {
            prop_assert_eq!(is_stable(&f), stable);
        }
    }

    #[test]
    fn bad_numbers_never_panic_and_change_nothing(u in prop::num::f64::ANY, x in prop::num::f64::ANY,
                                                   steps in prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0), 0..200)) {
        let theta0 = [-8.456e-6, -2.564e-5, -5.425e-6, -1.191914, 1.317423, -0.401714];
        let mut e = RpeOe::<6>::new(theta0, RpeConfig::PAPER).unwrap();
        for (a, b) in steps {
            e.step(a, b).unwrap();
        }
        let before = e.clone();
        match e.step(u, x) {
            Ok(_) => {
                prop_assert!(u.is_finite() && x.is_finite());
                // Whatever the numbers, nothing non-finite is ever stored.
                prop_assert!(e.theta().iter().all(|v| v.is_finite()));
                prop_assert!(e.covariance().iter().all(|v| v.is_finite()));
            }
            Err(_) => prop_assert_eq!(e, before),
        }
    }

    #[test]
    fn every_configuration_survives_any_numbers(cfg_i in 0usize..4,
            block in prop::collection::vec((prop_oneof![Just(f64::NAN), Just(1e300), Just(-1e300), -1e3f64..1e3,
                                                        prop::num::f64::ANY],
                                            prop_oneof![Just(f64::INFINITY), Just(1e300), -1e3f64..1e3,
                                                        prop::num::f64::ANY]), 0..300),
            hold in any::<bool>()) {
        // The paper, the default robust stage (equation error, Kalman, clip, band-pass),
        // its output-error twin, and everything else switched on.
        let robust = fixture::tracker(&presets::ROBUST);
        let oe = fixture::tracker(&presets::ROBUST_OE);
        let cfgs = [
            (RpeConfig::PAPER, None),
            (robust.estimator, robust.prefilter),
            (oe.estimator, oe.prefilter),
            (RpeConfig { max_trace: Some(1e-3), stability_guard: StabilityGuard::Project { stability_radius: 0.999 },
                         regressor: Regressor::OutputErrorAPosteriori, max_step: Some(1e-4),
                         ..robust.estimator }, robust.prefilter),
        ];
        let (rpe, pf) = cfgs[cfg_i];
        let mut e = Estimator::<6>::new(fixture::THETA0, rpe, pf).unwrap();
        let (u, x): (Vec<f64>, Vec<f64>) = block.iter().copied().unzip();
        // A block with any non-finite value is refused whole, and changes nothing.
        let before = e.clone();
        let mut seen = 0;
        match e.run(0.0, &u, &x, 1, |_| seen += 1) {
            Ok(()) => prop_assert!(u.iter().chain(&x).all(|v| v.is_finite()) && seen == u.len()),
            Err(_) => prop_assert!(seen == 0 && e == before),
        }
        // Sample by sample: every finite sample is taken, and nothing non-finite is ever stored.
        for (&a, &b) in u.iter().zip(&x) {
            let before = e.clone();
            match e.step(a, b, !hold) {
                Ok(_) => prop_assert!(a.is_finite() && b.is_finite()),
                Err(_) => prop_assert_eq!(&e, &before),
            }
            let r = e.rpe();
            prop_assert!(r.theta().iter().all(|v| v.is_finite()));
            prop_assert!(r.covariance().iter().all(|v| v.is_finite()));
            prop_assert!(r.error_scale().is_finite());
        }
    }

    /// The whole tracker (every preset): a refused sample changes nothing at all,
    /// and an accepted one stores nothing non-finite.
    #[test]
    fn tracker_refuses_without_change(preset_i in 0usize..presets::PRESETS.len(),
            block in prop::collection::vec((prop_oneof![Just(f64::NAN), Just(1e300), Just(-1e300), -1e3f64..1e3,
                                                        prop::num::f64::ANY],
                                            prop_oneof![Just(f64::INFINITY), Just(1e308), -1e3f64..1e3,
                                                        prop::num::f64::ANY]), 0..200)) {
        let mut tr = Tracker::new(fixture::tracker(&presets::PRESETS[preset_i].1)).unwrap();
        for &(u, x) in &block {
            let before = tr.clone();
            match tr.step(u, x) {
                Ok(o) => prop_assert!(o.x_ref.is_finite() && o.omega.is_finite()),
                Err(_) => prop_assert_eq!(&tr, &before),
            }
            prop_assert!(stores_finite(tr.estimator()));
            prop_assert!(tr.omega_ref().is_finite());
        }
    }

    #[test]
    fn covariance_is_exactly_symmetric(lambda in 0.95f64..1.0, seed in any::<u32>()) {
        let mut e = RpeOe::<5>::new([0.3, -0.2, -1.2, 0.6, -0.1], RpeConfig::new(lambda, 10.0)).unwrap();
        let mut s = seed;
        for _ in 0..2000 {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            let u = if s >> 31 == 1 { 1.0 } else { -1.0 };
            e.step(u, 0.1 * u).unwrap();
        }
        let p = e.covariance();
        prop_assert_eq!(*p, p.transpose());
    }

    #[test]
    fn controller_from_tf_is_the_difference_equation(b in prop::collection::vec(-1.0f64..1.0, 1..5),
                                                     a in prop::collection::vec(-0.2f64..0.2, 4),
                                                     e in prop::collection::vec(-1.0f64..1.0, 50)) {
        // Direct evaluation of a0 u(t) = sum b_i e(t-i) - sum a_i u(t-i) against the state space.
        let mut den = vec![1.0];
        den.extend_from_slice(&a);
        let mut num = vec![0.0; den.len() - b.len()];
        num.extend_from_slice(&b);
        let mut k = Controller::<6>::from_tf(&num, &den).unwrap();
        let mut us: Vec<f64> = Vec::new();
        for t in 0..e.len() {
            let mut u = 0.0;
            for i in 0..num.len() {
                if t >= i { u += num[i] * e[t - i]; }
            }
            for i in 1..den.len() {
                if t >= i { u -= den[i] * us[t - i]; }
            }
            us.push(u);
            let got = k.step(e[t]).unwrap();
            prop_assert!((got - u).abs() <= 1e-12 * (1.0 + u.abs()), "t={} {} vs {}", t, got, u);
        }
    }
}

#[test]
fn controller_rejects_bad_shapes() {
    assert!(Controller::<4>::from_tf(&[1.0, 2.0, 3.0], &[1.0, 0.5]).is_err());
    assert!(Controller::<4>::from_tf(&[1.0], &[0.0, 1.0]).is_err());
    assert!(Controller::<4>::from_tf(&[1.0], &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]).is_err());
    assert!(Controller::<4>::from_ss(&[1.0; 4], &[1.0], &[1.0, 1.0], 0.0, 2).is_err());
    let mut k = Controller::<4>::from_tf(&[1.0], &[1.0]).unwrap();
    assert!(k.step(f64::NAN).is_err());
}

mod loop_props {
    use proptest::prelude::*;
    use resotrack_core::closed_loop::{ClosedLoop, Faults, LoopConfig, RefMode};
    use resotrack_core::controller::Controller;
    use resotrack_core::front_end::FrontEndConfig;
    use resotrack_core::noise::NoiseConfig;
    use resotrack_core::plant::PlantParams;
    use resotrack_core::presets;
    use resotrack_core::reference::{Ramp, ReferenceConfig};
    use resotrack_core::rpe::RpeConfig;
    use resotrack_core::tracker::{TrackerConfig, TrackerSettings};

    const THETA0: [f64; 6] = [
        -8.456e-6, -2.564e-5, -5.425e-6, -1.191914, 1.317423, -0.401714,
    ];

    fn any_f64() -> impl Strategy<Value = f64> {
        prop_oneof![
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(-f64::INFINITY),
            Just(0.0),
            -1e6f64..1e6,
            prop::num::f64::ANY
        ]
    }

    proptest! {
        #![proptest_config(super::config(64))]

        /// Whatever the settings and inputs, building and running the loop never panics:
        /// bad values come back as errors, and the loop's outputs stay finite or are refused.
        #[test]
        fn closed_loop_never_panics(ts in any_f64(), amp in any_f64(), ulim in any_f64(), wmin in any_f64(),
                                    wr in any_f64(), lambda in any_f64(), p0 in any_f64(), bits in 0u32..32,
                                    mode in 0u8..3, n in 0usize..700) {
            let mode = [RefMode::Fixed, RefMode::Oracle, RefMode::Adaptive][mode as usize];
            let cfg = LoopConfig {
                ts, u_limit: ulim, peaks_from: 0, omega_err_from: 0,
                ..LoopConfig::bench(1.6e-5, mode, 72788.7).unwrap()
            };
            let settings = TrackerSettings {
                estimator: RpeConfig::new(lambda, p0),
                readout_period_s: 100.0 * 1.6e-5,
                interval: Some((wmin, 72900.0)),
                sensor_guard_threshold: Some(0.25),
                sensor_guard_max_hold_s: Some(15.0),
                ..presets::ROBUST
            };
            let reference = ReferenceConfig { amplitude: amp, ramp_samples: 100, ramp: Ramp::Linear };
            let tracker = TrackerConfig::from_settings(&settings, ts, THETA0, 72788.7, reference);
            let noise = NoiseConfig { lp_b: [1e-6, 2e-6, 1e-6], lp_a: [-1.99, 0.99], lp_gain: 0.1, floor_rms: 1e-4, warmup: 10 };
            let k = Controller::<4>::from_tf(&[0.2, -0.1], &[1.0, -0.3]).unwrap();
            if let Ok(mut lp) = tracker.and_then(|t| ClosedLoop::new(cfg, PlantParams::PAPER, k, &FrontEndConfig::new(noise), t, 3)) {
                let before = lp.samples();
                match lp.run_block(n, wr, Faults::from_bits(bits), None) {
                    Ok(_) => prop_assert_eq!(lp.samples(), before + n as u64),
                    Err(_) => prop_assert_eq!(lp.samples(), before),
                }
                prop_assert!(super::stores_finite(lp.tracker().as_f64().unwrap().estimator()));
            }
        }
    }
}

/// The bug of issue #10, kept as a regression: with a prefilter, a sample refused
/// for overflow used to store the prefilter's new state, so a refused sample
/// changed the estimator (after reset() the next prediction differed from a twin's).
#[test]
fn refused_sample_leaves_the_prefilter_as_it_was() {
    use resotrack_core::prefilter::{Biquad, Cascade};
    let pf = Cascade {
        sections: [
            Biquad::from_array([0.5, 0.5, 0.0, 0.0, 0.0]),
            Biquad::from_array([1.0, 0.0, 0.0, 0.0, 0.0]),
        ],
    };
    let mut e = Estimator::<6>::new(fixture::THETA0, RpeConfig::PAPER, Some(pf)).unwrap();
    let twin_before = {
        let _ = e.step(1e308, 0.0, true);
        let _ = e.step(1e308, 0.0, true);
        e.clone()
    };
    // The reproduction: this sample overflows the 1/F filters and is refused.
    assert!(e.step(0.0, 0.0, true).is_err());
    assert_eq!(e, twin_before, "a refused sample changed the estimator");
    let mut twin = twin_before.clone();
    e.reset(resotrack_core::rpe::ResetTheta::Keep);
    twin.reset(resotrack_core::rpe::ResetTheta::Keep);
    assert_eq!(e.step(0.1, 0.2, true), twin.step(0.1, 0.2, true));
}
