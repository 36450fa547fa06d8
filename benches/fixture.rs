//! Shared by `benches/core.rs`, the core's instruction-count examples and its property
//! tests: the bench's closed loop built from the same sources Python reads (the
//! shipped controller's JSON, the core's presets and bench defaults); nothing pasted.
#![allow(dead_code)]

use resotrack_core::closed_loop::{ClosedLoop, LoopConfig, Precision, RefMode, BENCH};
use resotrack_core::controller::Controller;
use resotrack_core::front_end::FrontEndConfig;
use resotrack_core::noise::NoiseConfig;
use resotrack_core::plant::PlantParams;
use resotrack_core::reference::ReferenceConfig;
use resotrack_core::tracker::{TrackerConfig, TrackerSettings};
use resotrack_core::{OMEGA_R_NOMINAL, TS};

/// The shipped H-infinity controller, read from the file the Python package ships.
const CONTROLLER_JSON: &str = include_str!("../python/resotrack/data/hinf_controller.json");

/// The shipped controller's (A row-major, B, C, D).
pub fn shipped_controller() -> (Vec<f64>, Vec<f64>, Vec<f64>, f64) {
    let v: serde_json::Value = serde_json::from_str(CONTROLLER_JSON).expect("controller JSON");
    let nums = |k: &str| -> Vec<f64> {
        let a = &v[k];
        match a {
            serde_json::Value::Array(rows) => rows
                .iter()
                .flat_map(|r| match r {
                    serde_json::Value::Array(xs) => {
                        xs.iter().map(|x| x.as_f64().unwrap()).collect()
                    }
                    x => vec![x.as_f64().unwrap()],
                })
                .collect(),
            x => vec![x.as_f64().unwrap()],
        }
    };
    (nums("A"), nums("B"), nums("C"), nums("D")[0])
}

/// A model near the nominal one (rounded; a test input, not a setting).
pub const THETA0: [f64; 6] = [
    -8.456e-6, -2.564e-5, -5.425e-6, -1.191914, 1.317423, -0.401714,
];

/// The noise model's coefficients at the default 1e-4 V floor:
/// `resotrack.noise.NoiseModel().core_args()` (scipy's Butterworth low-pass), checked
/// against it by `tests/test_single_source.py`.
pub const NOISE: NoiseConfig = NoiseConfig {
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

/// The bench's front end at the default floor: [`NOISE`], every other stage idle.
pub const FRONT_END: FrontEndConfig = FrontEndConfig::new(NOISE);

fn samples(s: f64) -> u64 {
    resotrack_core::tracker::samples("seconds", s, TS).unwrap()
}

/// The reference of the bench's defaults.
pub fn reference() -> ReferenceConfig {
    ReferenceConfig {
        amplitude: BENCH.amplitude,
        ramp_samples: samples(BENCH.ramp_s),
        ramp: BENCH.ramp,
    }
}

/// The tracker `settings` at Ts from [`THETA0`] and the nominal resonance.
pub fn tracker(settings: &TrackerSettings) -> TrackerConfig {
    TrackerConfig::from_settings(settings, TS, THETA0, OMEGA_R_NOMINAL, reference()).unwrap()
}

/// The bench's closed loop around the tracker `settings` (seed 1).
pub fn closed_loop(mode: RefMode, settings: &TrackerSettings) -> ClosedLoop {
    closed_loop_in(mode, settings, Precision::F64)
}

/// [`closed_loop`] with the tracker in `precision`.
pub fn closed_loop_in(
    mode: RefMode,
    settings: &TrackerSettings,
    precision: Precision,
) -> ClosedLoop {
    let cfg = LoopConfig::bench(TS, mode, OMEGA_R_NOMINAL).unwrap();
    let (a, b, c, d) = shipped_controller();
    let k = Controller::<4>::from_ss(&a, &b, &c, d, 4).unwrap();
    ClosedLoop::with_precision(
        cfg,
        PlantParams::PAPER,
        k,
        &FRONT_END,
        tracker(settings),
        1,
        precision,
    )
    .unwrap()
}
