//! The C ABI's contract, called from Rust as C would: refusals by code with nothing
//! changed, settings that reproduce their preset, the float32 lock's checks.

use core::ffi::CStr;
use resotrack::f32lock::*;
use resotrack::*;
use resotrack_core::{OMEGA_R_NOMINAL, TS};

#[path = "../../../benches/fixture.rs"]
mod fixture;
use fixture::THETA0;

fn zeroed() -> Box<resotrack_tracker> {
    Box::new(resotrack_tracker {
        opaque: [0; RESOTRACK_TRACKER_WORDS],
    })
}

fn msg(code: i32) -> String {
    unsafe { CStr::from_ptr(resotrack_error_message(code)) }
        .to_str()
        .unwrap()
        .to_owned()
}

fn field(t: &resotrack_tracker) -> String {
    unsafe { CStr::from_ptr(resotrack_tracker_error_field(t)) }
        .to_str()
        .unwrap()
        .to_owned()
}

#[test]
fn refusals_are_codes_and_change_nothing() {
    unsafe {
        let mut t = zeroed();
        // never initialised, NULL
        assert_eq!(
            resotrack_tracker_step(&mut *t, 0.0, 0.0, core::ptr::null_mut()),
            RESOTRACK_ERR_UNINIT
        );
        assert_eq!(
            resotrack_tracker_step(core::ptr::null_mut(), 0.0, 0.0, core::ptr::null_mut()),
            RESOTRACK_ERR_NULL
        );
        assert!(resotrack_tracker_omega_ref(&*t).is_nan());
        // unknown preset, bad theta0 (unstable F), NaN ts: refused, naming the field
        let c = resotrack_tracker_init_preset(
            &mut *t,
            c"nope".as_ptr(),
            TS,
            OMEGA_R_NOMINAL,
            THETA0.as_ptr(),
            0.5,
            4.0,
        );
        assert_eq!(c, RESOTRACK_ERR_UNKNOWN_PRESET);
        assert_eq!(field(&t), "name");
        let bad = [0.0, 0.0, 0.0, -3.0, 3.0, -1.0];
        let c = resotrack_tracker_init_preset(
            &mut *t,
            c"robust".as_ptr(),
            TS,
            OMEGA_R_NOMINAL,
            bad.as_ptr(),
            0.5,
            4.0,
        );
        assert!(c < 0, "{c}");
        assert_eq!(
            resotrack_tracker_step(&mut *t, 0.0, 0.0, core::ptr::null_mut()),
            RESOTRACK_ERR_UNINIT
        );
        let c = resotrack_tracker_init_preset(
            &mut *t,
            c"robust".as_ptr(),
            f64::NAN,
            OMEGA_R_NOMINAL,
            THETA0.as_ptr(),
            0.5,
            4.0,
        );
        assert_eq!(c, RESOTRACK_ERR_NON_FINITE);
        assert_eq!(field(&t), "ts");
        assert!(msg(c).contains("NaN"));
        // a good one
        let c = resotrack_tracker_init_preset(
            &mut *t,
            c"robust".as_ptr(),
            TS,
            OMEGA_R_NOMINAL,
            THETA0.as_ptr(),
            0.5,
            4.0,
        );
        assert_eq!(c, RESOTRACK_OK, "{}", msg(c));
        let mut xr = 0.0;
        for i in 0..2000 {
            let ph = i as f64 * OMEGA_R_NOMINAL * TS;
            assert!(resotrack_tracker_step(&mut *t, 0.1 * ph.sin(), 0.01 * ph.cos(), &mut xr) >= 0);
        }
        let before = t.opaque;
        assert_eq!(
            resotrack_tracker_step(&mut *t, f64::NAN, 0.0, &mut xr),
            RESOTRACK_ERR_NON_FINITE
        );
        assert_eq!(
            resotrack_tracker_step(&mut *t, 0.0, f64::INFINITY, &mut xr),
            RESOTRACK_ERR_NON_FINITE
        );
        // nothing changed but the error field
        let (s0, s1) = (&before[6..], &t.opaque[6..]);
        assert_eq!(s0, s1);
        assert_eq!(resotrack_tracker_samples(&*t), 2000);
        assert!((resotrack_tracker_damping(&*t) - 5.9e-6).abs() < 3e-6);
        assert!(resotrack_tracker_gain(&*t) > 0.0);
        assert_eq!(resotrack_tracker_reset(&mut *t), RESOTRACK_OK);
        assert_eq!(resotrack_tracker_samples(&*t), 0);
        assert_eq!(resotrack_tracker_omega_ref(&*t), OMEGA_R_NOMINAL);
        // misaligned
        let mis = (&mut *t as *mut resotrack_tracker)
            .cast::<u8>()
            .add(4)
            .cast::<resotrack_tracker>();
        assert_eq!(
            resotrack_tracker_step(mis, 0.0, 0.0, core::ptr::null_mut()),
            RESOTRACK_ERR_ALIGN
        );
        assert_eq!(msg(-999), "unknown error code");
        assert_eq!(msg(RESOTRACK_STEP_READOUT), "ok");
    }
}

#[test]
fn settings_from_a_preset_give_that_preset() {
    unsafe {
        for (name, ok) in [
            (c"robust", true),
            (c"pll", true),
            (c"hybrid", true),
            (c"robust-project", false),
            (c"paper", false),
            (c"robust-oe", false),
            (c"robust-unguarded", false),
        ] {
            let mut s = core::mem::zeroed::<resotrack_settings>();
            let c = resotrack_settings_from_preset(name.as_ptr(), &mut s);
            assert_eq!(c == RESOTRACK_OK, ok, "{name:?}: {}", msg(c));
            if !ok {
                assert_eq!(c, RESOTRACK_ERR_UNSUPPORTED);
                continue;
            }
            // the same tracker, sample for sample
            let (mut a, mut b) = (zeroed(), zeroed());
            assert_eq!(
                resotrack_tracker_init_preset(
                    &mut *a,
                    name.as_ptr(),
                    TS,
                    OMEGA_R_NOMINAL,
                    THETA0.as_ptr(),
                    0.5,
                    0.1
                ),
                0
            );
            assert_eq!(
                resotrack_tracker_init(&mut *b, &s, TS, OMEGA_R_NOMINAL, THETA0.as_ptr(), 0.5, 0.1),
                0
            );
            let (mut xa, mut xb, mut up) = (0.0, 0.0, 0.0);
            for i in 0..20_000 {
                let ph = i as f64 * (OMEGA_R_NOMINAL - 0.3) * TS;
                let x = 0.2 * (ph - 1.5).sin();
                assert_eq!(
                    resotrack_tracker_step(&mut *a, up, x, &mut xa),
                    resotrack_tracker_step(&mut *b, up, x, &mut xb)
                );
                assert_eq!(xa, xb);
                up = xa - x;
            }
            assert_eq!(
                resotrack_tracker_omega_ref(&*a),
                resotrack_tracker_omega_ref(&*b)
            );
        }
        // an unknown lock kind, a bad field
        let mut s = core::mem::zeroed::<resotrack_settings>();
        resotrack_settings_from_preset(c"robust".as_ptr(), &mut s);
        let mut t = zeroed();
        let bad = resotrack_settings { lock: 7, ..s };
        assert_eq!(
            resotrack_tracker_init(
                &mut *t,
                &bad,
                TS,
                OMEGA_R_NOMINAL,
                THETA0.as_ptr(),
                0.5,
                4.0
            ),
            RESOTRACK_ERR_UNSUPPORTED
        );
        let bad = resotrack_settings {
            readout_period_s: -1.0,
            ..s
        };
        assert_eq!(
            resotrack_tracker_init(
                &mut *t,
                &bad,
                TS,
                OMEGA_R_NOMINAL,
                THETA0.as_ptr(),
                0.5,
                4.0
            ),
            RESOTRACK_ERR_OUT_OF_RANGE
        );
        assert_eq!(field(&t), "readout_period_s");
    }
}

#[test]
fn float32_runs_the_pole_and_the_phase_lock_not_the_hybrid() {
    unsafe {
        let mut t = Box::new(resotrack_tracker32 {
            opaque: [0; RESOTRACK_TRACKER32_WORDS],
        });
        let c = resotrack_tracker32_init_preset(
            &mut *t,
            c"hybrid".as_ptr(),
            TS,
            OMEGA_R_NOMINAL,
            THETA0.as_ptr(),
            0.5,
            4.0,
        );
        assert_eq!(c, RESOTRACK_ERR_OUT_OF_RANGE);
        let field = |t: &resotrack_tracker32| {
            std::ffi::CStr::from_ptr(resotrack_tracker32_error_field(t))
                .to_str()
                .unwrap()
                .to_owned()
        };
        assert_eq!(field(&t), "lock");
        // The hybrid from settings: the same code and field as from its name.
        let mut hs = core::mem::zeroed::<resotrack_settings>();
        assert_eq!(
            resotrack_settings_from_preset(c"hybrid".as_ptr(), &mut hs),
            RESOTRACK_OK
        );
        let c =
            resotrack_tracker32_init(&mut *t, &hs, TS, OMEGA_R_NOMINAL, THETA0.as_ptr(), 0.5, 4.0);
        assert_eq!(
            (c, field(&t).as_str()),
            (RESOTRACK_ERR_OUT_OF_RANGE, "lock")
        );
        // ... and derived for a device: the same again (every float32 init refuses it alike).
        let d = paper_device();
        let c = resotrack_tracker32_init_device(
            &mut *t,
            c"hybrid".as_ptr(),
            &d,
            OMEGA_R_NOMINAL,
            THETA0.as_ptr(),
        );
        assert_eq!(
            (c, field(&t).as_str()),
            (RESOTRACK_ERR_OUT_OF_RANGE, "lock")
        );
        assert_eq!(
            resotrack_tracker32_step(&mut *t, 0.0, 0.0, core::ptr::null_mut()),
            RESOTRACK_ERR_UNINIT
        );
        let c = resotrack_tracker32_init_preset(
            &mut *t,
            c"robust".as_ptr(),
            TS,
            OMEGA_R_NOMINAL,
            THETA0.as_ptr(),
            0.5,
            4.0,
        );
        assert_eq!(c, RESOTRACK_OK);
        assert_eq!(field(&t), "");
        let mut xr = 0.0f32;
        assert_eq!(
            resotrack_tracker32_step(&mut *t, 0.0, f32::INFINITY, &mut xr),
            RESOTRACK_ERR_NON_FINITE
        );
        assert_eq!(field(&t), "x");
        assert!(resotrack_tracker32_step(&mut *t, 0.0, 0.0, &mut xr) >= 0);
        // θ̂ after one sample at rest (no excitation): θ₀ to float32's rounding.
        let mut th = [f64::NAN; 6];
        assert_eq!(
            resotrack_tracker32_theta(&*t, th.as_mut_ptr()),
            RESOTRACK_OK
        );
        for (a, b) in th.iter().zip(THETA0) {
            assert!((a - b).abs() <= 1e-6 * b.abs().max(1e-3), "{th:?}");
        }
        assert_eq!(
            resotrack_tracker32_theta(&*t, core::ptr::null_mut()),
            RESOTRACK_ERR_NULL
        );
        // The model's damping, θ̂(0)'s after one sample at rest: about 5.9e-6.
        let z = resotrack_tracker32_damping(&*t);
        assert!(z > 4e-6 && z < 8e-6, "{z}");
        assert!(resotrack_tracker32_gain(&*t) > 0.0);
        let c = resotrack_tracker32_init_preset(
            &mut *t,
            c"pll".as_ptr(),
            TS,
            OMEGA_R_NOMINAL,
            THETA0.as_ptr(),
            0.5,
            4.0,
        );
        assert_eq!(c, RESOTRACK_OK);
        let mut xr = 0.0f32;
        assert_eq!(
            resotrack_tracker32_step(&mut *t, f32::NAN, 0.0, &mut xr),
            RESOTRACK_ERR_NON_FINITE
        );
        assert!(resotrack_tracker32_step(&mut *t, 0.0, 0.0, &mut xr) >= 0);
        assert_eq!(resotrack_tracker32_samples(&*t), 1);
        assert!(resotrack_tracker32_damping(&*t).is_nan());
        // The phase lock identifies nothing: its θ̂ is θ₀, exactly.
        assert_eq!(
            resotrack_tracker32_theta(&*t, th.as_mut_ptr()),
            RESOTRACK_OK
        );
        assert_eq!(th, THETA0);
        assert_eq!(resotrack_tracker32_reset(&mut *t), RESOTRACK_OK);
        assert_eq!(resotrack_tracker32_samples(&*t), 0);
        assert!(resotrack_tracker32_used_size() <= resotrack_tracker32_size());
        assert!(resotrack_tracker_used_size() <= resotrack_tracker_size());
    }
}

fn paper_device() -> resotrack_device {
    resotrack_device {
        sample_rate: 62500.0,
        resonance: OMEGA_R_NOMINAL,
        damping: 5.9e-6,
        gain: -5.46e-5,
        window_low: OMEGA_R_NOMINAL - 40.0,
        window_high: OMEGA_R_NOMINAL + 40.0,
        drift_rate: 0.05,
        drive_amplitude: 0.5,
        u_limit: 10.0,
        noise_floor: 1e-4,
        model_theta_sd: [0.0; 6],
    }
}

/// A stable third-order model with its resonance at `w` rad/s, half-width `hw`, at `ts`.
fn model(w: f64, hw: f64, ts: f64) -> [f64; 6] {
    let (r, c, p) = ((-hw * ts).exp(), (w * ts).cos(), 0.4);
    [
        1e-5,
        1e-5,
        0.0,
        -(2.0 * r * c + p),
        r * r + 2.0 * r * c * p,
        -r * r * p,
    ]
}

#[test]
fn a_device_gives_its_presets_and_refuses_a_start_outside_its_window() {
    unsafe {
        // The paper's device: the tracker of init_preset with the paper's numbers, to the bit.
        for name in [c"robust", c"pll", c"paper", c"kalman"] {
            let (mut a, mut b) = (zeroed(), zeroed());
            let d = paper_device();
            assert_eq!(
                resotrack_tracker_init_device(
                    &mut *a,
                    name.as_ptr(),
                    &d,
                    OMEGA_R_NOMINAL,
                    THETA0.as_ptr()
                ),
                RESOTRACK_OK
            );
            assert_eq!(
                resotrack_tracker_init_preset(
                    &mut *b,
                    name.as_ptr(),
                    TS,
                    OMEGA_R_NOMINAL,
                    THETA0.as_ptr(),
                    0.5,
                    4.0
                ),
                RESOTRACK_OK
            );
            let (mut xa, mut xb) = (0.0, 0.0);
            for t in 0..3000 {
                let u = 0.1 * (OMEGA_R_NOMINAL * TS * t as f64).sin();
                let x = 0.3 * (OMEGA_R_NOMINAL * TS * t as f64 - 1.0).sin();
                assert_eq!(
                    resotrack_tracker_step(&mut *a, u, x, &mut xa),
                    resotrack_tracker_step(&mut *b, u, x, &mut xb)
                );
                assert_eq!(xa.to_bits(), xb.to_bits(), "{name:?} at {t}");
            }
        }
        // omega_start outside the window: refused, naming it, the state uninitialised.
        let mut t = zeroed();
        let d = paper_device();
        for w in [OMEGA_R_NOMINAL + 41.0, 1e9, f64::NAN] {
            let c =
                resotrack_tracker_init_device(&mut *t, c"robust".as_ptr(), &d, w, THETA0.as_ptr());
            assert!(
                c == RESOTRACK_ERR_OUT_OF_RANGE || c == RESOTRACK_ERR_NON_FINITE,
                "{w}: {c}"
            );
            assert_eq!(field(&t), "omega_start");
            assert_eq!(
                resotrack_tracker_step(&mut *t, 0.0, 0.0, core::ptr::null_mut()),
                RESOTRACK_ERR_UNINIT
            );
        }
        // ... and through init_preset (the read-out interval; the paper's scheme: Nyquist).
        for name in [c"robust", c"paper"] {
            let c = resotrack_tracker_init_preset(
                &mut *t,
                name.as_ptr(),
                TS,
                1e9,
                THETA0.as_ptr(),
                0.5,
                4.0,
            );
            assert_eq!(
                (c, field(&t).as_str()),
                (RESOTRACK_ERR_OUT_OF_RANGE, "omega_start")
            );
        }
        // An impossible device names its conflict.
        let bad = resotrack_device {
            resonance: 2e5,
            window_low: 1.9e5,
            window_high: 2.1e5,
            ..d
        }; // Nyquist 196350
        let c =
            resotrack_tracker_init_device(&mut *t, c"robust".as_ptr(), &bad, 2e5, THETA0.as_ptr());
        assert_eq!(
            (c, field(&t).as_str()),
            (RESOTRACK_ERR_OUT_OF_RANGE, "resonance")
        );
        let c = resotrack_tracker_init_device(
            &mut *t,
            c"robust".as_ptr(),
            core::ptr::null(),
            OMEGA_R_NOMINAL,
            THETA0.as_ptr(),
        );
        assert_eq!(
            (c, field(&t).as_str()),
            (RESOTRACK_ERR_OUT_OF_RANGE, "device")
        );
        // Standard deviations that cannot be are refused by name; none (all 0) is a nominal model.
        for sd in [[-1e-9, 0.0, 0.0, 1e-6, 0.0, 0.0], [f64::NAN, 0.0, 0.0, 1e-6, 0.0, 0.0]] {
            let bad = resotrack_device {
                model_theta_sd: sd,
                ..d
            };
            let c = resotrack_tracker_init_device(
                &mut *t,
                c"robust".as_ptr(),
                &bad,
                OMEGA_R_NOMINAL,
                THETA0.as_ptr(),
            );
            assert_eq!(field(&t).as_str(), "model_theta_sd", "{sd:?}");
            assert_ne!(c, RESOTRACK_OK);
        }
        // Another device at 250 kHz: its presets run there, float64 and float32.
        let other = resotrack_device {
            sample_rate: 250e3,
            resonance: 94247.78,
            damping: 1.0 / 60000.0,
            window_low: 94200.0,
            window_high: 94300.0,
            drift_rate: 0.2,
            ..d
        };
        let th = model(94247.78, 94247.78 / 60000.0, 4e-6);
        for name in [c"robust", c"pll", c"hybrid"] {
            let c = resotrack_tracker_init_device(
                &mut *t,
                name.as_ptr(),
                &other,
                94247.78,
                th.as_ptr(),
            );
            assert_eq!(c, RESOTRACK_OK, "{name:?}: {}", field(&t));
            assert!(resotrack_tracker_step(&mut *t, 0.0, 0.0, core::ptr::null_mut()) >= 0);
        }
        let mut t32 = Box::new(resotrack_tracker32 {
            opaque: [0; RESOTRACK_TRACKER32_WORDS],
        });
        for name in [c"robust", c"pll"] {
            let c = resotrack_tracker32_init_device(
                &mut *t32,
                name.as_ptr(),
                &other,
                94247.78,
                th.as_ptr(),
            );
            assert_eq!(c, RESOTRACK_OK, "{name:?}");
        }
        let c = resotrack_tracker32_init_device(
            &mut *t32,
            c"robust".as_ptr(),
            &other,
            94400.0,
            th.as_ptr(),
        );
        assert_eq!(c, RESOTRACK_ERR_OUT_OF_RANGE);
        assert_eq!(
            resotrack_tracker32_step(&mut *t32, 0.0, 0.0, core::ptr::null_mut()),
            RESOTRACK_ERR_UNINIT
        );
    }
}
