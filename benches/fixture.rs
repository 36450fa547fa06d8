//! Shared by `benches/core.rs`, the core's instruction-count examples and its property tests: the
//! shipped controller, the robust tracker's settings and the bench's closed loop.
#![allow(dead_code)]

use resotrack_core::closed_loop::{ClosedLoop, LoopConfig, RefMode};
use resotrack_core::controller::Controller;
use resotrack_core::noise::NoiseConfig;
use resotrack_core::plant::PlantParams;
use resotrack_core::reference::Ramp;
use resotrack_core::rpe::{Gain, Prefilter, ResetTheta, RpeConfig};
use resotrack_core::{OMEGA_R_NOMINAL, TS};

/// The shipped H-infinity controller (python/resotrack/data/hinf_controller.json).
const K_A: [f64; 16] = [
    0.3930164277443788,
    0.9172680377866598,
    -0.00418232118694142,
    0.00257168553838757,
    -0.9172680377866627,
    0.39599340108971043,
    0.002948092044968079,
    -0.00180575239795046,
    0.004182321186957083,
    0.0029480920449852866,
    0.38470337697166296,
    -0.9118458654458729,
    0.0025716855383568983,
    0.001805752397933772,
    0.9118458654459675,
    0.3994987455836016,
];
const K_B: [f64; 4] = [
    0.42789854557158485,
    -0.2567205480424347,
    -0.366715142098954,
    -0.2196266931476612,
];
const K_C: [f64; 4] = [
    0.4278985455711029,
    0.2567205480431138,
    0.3667151420973234,
    -0.21962669315039973,
];
const K_D: f64 = 0.03364010832356456;

/// The robust tracker's band-pass 72000-73600 rad/s (scenarios.ROBUST).
const BAND: [[f64; 5]; 2] = [
    [
        0.0001609184356694281,
        0.0003218368713388562,
        0.0001609184356694281,
        -0.7662749211028665,
        0.981991742635016,
    ],
    [1.0, -2.0, 1.0, -0.7992938639592557, 0.9821301071253499],
];

/// The default `robust` tracker's estimator (scenarios.ROBUST): equation-error form,
/// Kalman update q_f/r = 1e-6, P0 = I, the band-pass, the Huber clip at 10 sigma.
pub fn robust_config() -> RpeConfig {
    RpeConfig {
        gain: Gain::Kalman {
            r: 1.0,
            q_b: 0.0,
            q_f: 1e-6,
        },
        p0: 1.0,
        prefilter: Some(Prefilter { sections: BAND }),
        equation_error: true,
        outlier_gate: 10.0,
        sigma0: 5e-6,
        scale_time: 31250.0,
        ..RpeConfig::PAPER
    }
}

/// The `robust-oe` tracker's estimator (scenarios.ROBUST_OE): the paper's output-error
/// form with the Kalman update q_f/r = 1e-12, P0 = 1e-4 I, the band-pass and the clip.
pub fn robust_oe_config() -> RpeConfig {
    RpeConfig {
        gain: Gain::Kalman {
            r: 1.0,
            q_b: 0.0,
            q_f: 1e-12,
        },
        p0: 1e-4,
        equation_error: false,
        ..robust_config()
    }
}

pub const THETA0: [f64; 6] = [
    -8.456e-6, -2.564e-5, -5.425e-6, -1.191914, 1.317423, -0.401714,
];

pub fn closed_loop(mode: RefMode, rpe: RpeConfig, readout: u64, reset: u64) -> ClosedLoop {
    let cfg = LoopConfig {
        ts: TS,
        amplitude: 0.5,
        ramp_samples: 250_000,
        ramp: Ramp::RaisedCosine,
        rbs_amplitude: 0.02,
        u_limit: 10.0,
        mode,
        omega_nominal: OMEGA_R_NOMINAL,
        reset_period: reset,
        reset_theta: ResetTheta::Keep,
        readout_period: readout,
        omega_min: 72700.0,
        omega_max: 72900.0,
        omega_rate_limit: 1.0,
        // The robust trackers' sensor guard (0.25 V); it never fires without faults.
        sensor_fault_threshold: if readout == 625 { 0.25 } else { f64::INFINITY },
        sensor_max_hold: 937_500,
        peaks_from: 250_000,
        omega_err_from: 1_875_000,
    };
    let noise = NoiseConfig {
        lp_b: [
            6.392766048595084e-07,
            1.2785532097190167e-06,
            6.392766048595084e-07,
        ],
        lp_a: [-1.9977372592640028, 0.9977398163704222],
        lp_gain: 0.11352104023490968,
        floor_rms: 1e-4,
        warmup: 12500,
    };
    let k = Controller::<4>::from_ss(&K_A, &K_B, &K_C, K_D, 4).unwrap();
    ClosedLoop::new(cfg, PlantParams::PAPER, k, &noise, THETA0, rpe, 1).unwrap()
}
