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

/// A controller record's (A row-major, B, C, D), from its JSON (the shipped one's
/// layout, which `resotrack design` writes too).
fn controller_ss(json: &str) -> (Vec<f64>, Vec<f64>, Vec<f64>, f64) {
    let v: serde_json::Value = serde_json::from_str(json).expect("controller JSON");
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

/// The shipped controller's (A row-major, B, C, D).
pub fn shipped_controller() -> (Vec<f64>, Vec<f64>, Vec<f64>, f64) {
    controller_ss(CONTROLLER_JSON)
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

/// The controller `resotrack design --device benches/devices/lab12k.toml` made (its
/// record names the device: 12 kHz, Q 20000, 160 kHz).
const LAB12K_JSON: &str = include_str!("devices/lab12k-controller.json");

/// The lab12k device of its controller's record, as the core takes it.
pub fn lab12k_device() -> resotrack_core::presets::DeviceParams {
    let v: serde_json::Value = serde_json::from_str(LAB12K_JSON).expect("controller JSON");
    let d = &v["device"];
    let f = |k: &str| d[k].as_f64().unwrap();
    resotrack_core::presets::DeviceParams {
        ts: f("ts"),
        omega_r: f("resonance"),
        xi: f("damping"),
        k: f("gain"),
        window: (
            d["window_rad_s"][0].as_f64().unwrap(),
            d["window_rad_s"][1].as_f64().unwrap(),
        ),
        drift_rate: f("temp_coeff").abs() * f("max_temp_rate"),
        amplitude: f("drive_amplitude"),
        u_limit: f("u_limit"),
        noise_floor: Some(f("noise_floor")),
        model_theta_sd: None,
        delay: 0.0,
    }
}

/// eq. (6)'s theta = (b1, b2, b3, f1, f2, f3) of the zero-order hold of `plant` at `ts`
/// (its transfer function from the core's discretisation: the characteristic
/// polynomial and the adjugate by Faddeev-LeVerrier, as scipy.signal.ss2tf gives it).
pub fn zoh_theta(plant: PlantParams, ts: f64) -> [f64; 6] {
    let p = resotrack_core::plant::DrivePlant::new(plant, ts).unwrap();
    let (a, b) = p.discrete();
    let (a, b) = (*a, *b);
    let a2 = a * a;
    let f1 = -a.trace();
    let f2 = 0.5 * (a.trace() * a.trace() - a2.trace());
    let f3 = -a.determinant();
    // C adj(zI - A) B with adj = I z^2 + (A + f1 I) z + (A^2 + f1 A + f2 I), C = (0, 0, 1)
    let (ab, a2b) = (a * b, a2 * b);
    [
        b[2],
        ab[2] + f1 * b[2],
        a2b[2] + f1 * ab[2] + f2 * b[2],
        f1,
        f2,
        f3,
    ]
}

/// The lab12k device's drive mass at its reference temperature.
pub fn lab12k_plant() -> PlantParams {
    let d = lab12k_device();
    let v: serde_json::Value = serde_json::from_str(LAB12K_JSON).unwrap();
    PlantParams {
        xi: d.xi,
        omega_n: d.omega_r / (1.0 - 2.0 * d.xi * d.xi).sqrt(),
        k: d.k,
        kf: v["device"]["extra_pole"].as_f64().unwrap(),
    }
}

/// Its model at 160 kHz, the trackers' start (Python's `Device.theta()`).
pub fn lab12k_theta0() -> [f64; 6] {
    zoh_theta(lab12k_plant(), lab12k_device().ts)
}

/// The closed loop of the lab12k device at its 160 kHz in `mode` around its preset
/// `name` (`presets::for_device`), its designed controller, the bench's front end
/// ([`FRONT_END`]: the same operations per sample whatever its coefficients), seed 1.
pub fn lab12k_loop(mode: RefMode, name: &str) -> ClosedLoop {
    let d = lab12k_device();
    let (ka, kb, kc, kd) = controller_ss(LAB12K_JSON);
    let k = Controller::<4>::from_ss(&ka, &kb, &kc, kd, 4).unwrap();
    let s = resotrack_core::presets::for_device(name, &d)
        .unwrap()
        .unwrap();
    let b = resotrack_core::presets::bench_for_device(&d).unwrap();
    let reference = ReferenceConfig::from_physical(b.amplitude, b.ramp_s, b.ramp, d.ts).unwrap();
    let plant = lab12k_plant();
    let tc = TrackerConfig::from_settings(&s, d.ts, lab12k_theta0(), d.omega_r, reference).unwrap();
    let cfg = LoopConfig::bench(d.ts, mode, d.omega_r).unwrap();
    ClosedLoop::with_precision(cfg, plant, k, &FRONT_END, tc, 1, Precision::F64).unwrap()
}
