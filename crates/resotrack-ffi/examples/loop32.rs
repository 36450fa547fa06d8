//! The float32 phase lock against the float64 one in the closed loop (the bench of
//! Fig. 5: the plant and the noise in float64, as the physical world; the tracker
//! in float32 or float64), over the full thermal cycle 30 → 70 → −10 → 30 °C at
//! 0.05 °C/s (30 s at 30 °C first), at two noise floors and several seeds.
//!
//!     cargo run --release -p resotrack-ffi --example loop32 [-- SECONDS [SEEDS]]
//!     cargo run --release -p resotrack-ffi --example loop32 -- faults [SEEDS]
//!
//! `faults`: the faults matrix (`resotrack.scenarios.FAULT_CASES` in both
//! `fault_conditions`: 30 °C and the 30 -> 40 °C ramp at 0.05 °C/s).
//!
//! The loop is the core's `ClosedLoop` sample for sample (checked below against it
//! for the float64 tracker: the same omega_ref, bit for bit), without faults and
//! without excitation (`pll` has none). Prints one JSON line per run and a summary.

#[path = "../../../benches/fixture.rs"]
mod fixture;

use resotrack::float32::Abi32;
use resotrack_core::closed_loop::{Faults, RefMode, BENCH};
use resotrack_core::controller::Controller;
use resotrack_core::front_end::{FrontEnd, FrontEndConfig};
use resotrack_core::noise::NoiseConfig;
use resotrack_core::plant::{DrivePlant, PlantParams};
use resotrack_core::presets;
use resotrack_core::track::Track;
use resotrack_core::tracker::Tracker;
use resotrack_core::{OMEGA_R_NOMINAL, TS};

const BLOCK: u64 = 625; // 10 ms: omega_r is held over a block, at the block's middle
const PEAKS_FROM: u64 = 250_000; // 4 s
const OMEGA_ERR_FROM: u64 = 1_875_000; // 30 s
const FREQ_STEP: f64 = 5.0; // rad/s (resotrack.simulation.FREQ_STEP)

/// The full cycle 30 -> 70 -> -10 -> 30 °C at 0.05 °C/s after 30 s at 30 °C.
const FULL_CYCLE: &[(f64, f64)] = &[
    (0.0, 30.0),
    (30.0, 30.0),
    (830.0, 70.0),
    (2430.0, -10.0),
    (3230.0, 30.0),
];
/// The faults' conditions (`resotrack.scenarios.fault_conditions`).
const CONSTANT_30: &[(f64, f64)] = &[(0.0, 30.0), (200.0, 30.0)];
const RAMP_30_40: &[(f64, f64)] = &[(0.0, 30.0), (30.0, 30.0), (230.0, 40.0), (400.0, 40.0)];

/// A piecewise-linear profile's temperature (°C) at t (s).
fn temperature(pts: &[(f64, f64)], t: f64) -> f64 {
    for w in pts.windows(2) {
        let ((t0, a), (t1, b)) = (w[0], w[1]);
        if t <= t1 {
            return a + (b - a) * (t - t0) / (t1 - t0);
        }
    }
    pts.last().map_or(30.0, |p| p.1)
}

/// One fault of `resotrack.scenarios.FAULT_CASES`: kind, from `start` s for `len` s
/// (a freq-step of length 0: for good).
#[derive(Clone, Copy)]
struct Fault {
    kind: &'static str,
    start: f64,
    len: f64,
}

impl Fault {
    fn active(&self, t: f64) -> bool {
        if self.kind == "freq-step" && self.len == 0.0 {
            return t >= self.start;
        }
        self.start <= t && t < self.start + self.len
    }
}

const FAULT_CASES: [(Fault, f64); 6] = [
    (
        Fault {
            kind: "dropout",
            start: 40.0,
            len: 10.0,
        },
        75.0,
    ),
    (
        Fault {
            kind: "freeze",
            start: 40.0,
            len: 10.0,
        },
        75.0,
    ),
    (
        Fault {
            kind: "spike",
            start: 40.0,
            len: 10.0,
        },
        75.0,
    ),
    (
        Fault {
            kind: "saturate",
            start: 40.0,
            len: 10.0,
        },
        75.0,
    ),
    (
        Fault {
            kind: "freq-step",
            start: 40.0,
            len: 0.0,
        },
        75.0,
    ),
    (
        Fault {
            kind: "no-excitation",
            start: 40.0,
            len: 60.0,
        },
        110.0,
    ),
];

enum Trk {
    F64(Box<Tracker>),
    F32(Box<Abi32>),
}

impl Trk {
    fn step(&mut self, u_prev: f64, x: f64) -> (f64, f64) {
        match self {
            Trk::F64(t) => {
                let o = t.step_skipping(u_prev, x);
                (o.x_ref, o.omega)
            }
            Trk::F32(l) => {
                let omega = l.omega_ref();
                let o = l.step(u_prev as f32, x as f32).expect("finite");
                (o.x_ref as f64, omega)
            }
        }
    }
    fn omega_ref(&self) -> f64 {
        match self {
            Trk::F64(t) => t.omega_ref(),
            Trk::F32(l) => l.omega_ref(),
        }
    }
}

#[derive(Debug, Default)]
struct Metrics {
    omega_err_peak: f64,
    omega_err_sumsq: f64,
    n_err: u64,
    u_peak: f64,
    saturated: u64,
    omega_ref_final: f64,
}

fn run(
    f32: bool,
    floor: f64,
    seed: u64,
    seconds: f64,
    profile: &[(f64, f64)],
    fault: Option<Fault>,
) -> Metrics {
    let s = presets::PLL;
    let theta0 = fixture::THETA0;
    let mut trk = if f32 {
        Trk::F32(Box::new(
            Abi32::from_settings(
                &s,
                TS,
                OMEGA_R_NOMINAL,
                theta0,
                BENCH.amplitude,
                BENCH.ramp_s,
            )
            .unwrap(),
        ))
    } else {
        Trk::F64(Box::new(Tracker::new(fixture::tracker(&s)).unwrap()))
    };
    let (a, b, c, d) = fixture::shipped_controller();
    let mut k = Controller::<4>::from_ss(&a, &b, &c, d, 4).unwrap();
    let mut plant = DrivePlant::new(PlantParams::PAPER, TS).unwrap();
    let noise_cfg = NoiseConfig {
        floor_rms: floor,
        ..fixture::NOISE
    };
    let mut front_end = FrontEnd::new(&FrontEndConfig::new(noise_cfg), seed);
    let total = (seconds / TS).round() as u64;
    let mut m = Metrics::default();
    let mut u_prev = 0.0;
    let mut t = 0u64;
    while t < total {
        let n = BLOCK.min(total - t);
        let mid = (t as f64 + 0.5 * n as f64) * TS;
        let on = fault.filter(|f| f.active(t as f64 * TS)).map(|f| f.kind);
        let step = if on == Some("freq-step") {
            FREQ_STEP
        } else {
            0.0
        };
        let omega_r = OMEGA_R_NOMINAL - (temperature(profile, mid) - 30.0) + step;
        if omega_r != plant.params().omega_r() {
            plant.set_omega_r(omega_r).unwrap();
        }
        let u_limit = if on == Some("saturate") {
            0.1 * BENCH.u_limit
        } else {
            BENCH.u_limit
        };
        let faults = on.and_then(Faults::named).unwrap_or(Faults::NONE);
        for _ in 0..n {
            let x = front_end.measure(plant.output(), t, faults);
            let (x_ref, omega) = trk.step(u_prev, x);
            let mut u = k.step(x_ref - x).unwrap();
            if u.abs() > u_limit {
                u = u.clamp(-u_limit, u_limit);
                m.saturated += 1;
            }
            plant.advance(u);
            u_prev = u;
            if t >= PEAKS_FROM {
                m.u_peak = m.u_peak.max(u.abs());
            }
            if t >= OMEGA_ERR_FROM {
                let e = omega - omega_r;
                m.omega_err_peak = m.omega_err_peak.max(e.abs());
                m.omega_err_sumsq += e * e;
                m.n_err += 1;
            }
            t += 1;
        }
    }
    m.omega_ref_final = trk.omega_ref();
    m
}

/// This loop is the core's ClosedLoop: the same omega_ref after 10 s for the float64
/// tracker at the default floor, seed 1, constant 30 °C.
fn check_against_core() {
    let mut core = fixture::closed_loop(RefMode::Adaptive, &presets::PLL);
    for _ in 0..1000 {
        core.run_block(625, OMEGA_R_NOMINAL, Faults::default(), None)
            .unwrap();
    }
    let mut trk = Tracker::new(fixture::tracker(&presets::PLL)).unwrap();
    let (a, b, c, d) = fixture::shipped_controller();
    let mut k = Controller::<4>::from_ss(&a, &b, &c, d, 4).unwrap();
    let mut plant = DrivePlant::new(PlantParams::PAPER, TS).unwrap();
    if OMEGA_R_NOMINAL != plant.params().omega_r() {
        plant.set_omega_r(OMEGA_R_NOMINAL).unwrap(); // as run_block does
    }
    let mut front_end = FrontEnd::new(&fixture::FRONT_END, 1);
    let mut u_prev = 0.0;
    for t in 0..625_000 {
        let x = front_end.measure(plant.output(), t, Faults::NONE);
        let o = trk.step_skipping(u_prev, x);
        let u = k
            .step(o.x_ref - x)
            .unwrap()
            .clamp(-BENCH.u_limit, BENCH.u_limit);
        plant.advance(u);
        u_prev = u;
    }
    assert_eq!(
        trk.omega_ref(),
        core.tracker().omega_ref(),
        "the loop here is not the core's"
    );
    eprintln!(
        "loop == core ClosedLoop (pll, 10 s): omega_ref {}",
        trk.omega_ref()
    );
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    check_against_core();
    if args.get(1).map(String::as_str) == Some("faults") {
        let seeds: u64 = args.get(2).map_or(5, |s| s.parse().unwrap());
        return matrix(seeds);
    }
    let seconds: f64 = args.get(1).map_or(3230.0, |s| s.parse().unwrap());
    let seeds: u64 = args.get(2).map_or(5, |s| s.parse().unwrap());
    let cases: Vec<(String, &'static [(f64, f64)], Option<Fault>, f64)> =
        vec![("full cycle".into(), FULL_CYCLE, None, seconds)];
    report(&cases, seeds);
}

/// The faults matrix: every fault case in both conditions.
fn matrix(seeds: u64) {
    let mut cases = Vec::new();
    for (cond, prof) in [("30 C", CONSTANT_30), ("ramp 0.05 C/s", RAMP_30_40)] {
        for (f, len) in FAULT_CASES {
            cases.push((format!("{} / {cond}", f.kind), prof, Some(f), len));
        }
    }
    report(&cases, seeds);
}

type Case = (String, &'static [(f64, f64)], Option<Fault>, f64);

fn report(cases: &[Case], seeds: u64) {
    let mut worst_dw: f64 = 0.0;
    let mut worst_du: f64 = 0.0;
    // One thread per floor (two cores), the cases and seeds in turn.
    let handles: Vec<_> = [1e-4, 3e-4]
        .into_iter()
        .map(|floor| {
            let cases = cases.to_vec();
            std::thread::spawn(move || {
                let mut out = Vec::new();
                for (name, prof, fault, seconds) in cases {
                    for seed in 0..seeds {
                        let a = run(false, floor, seed, seconds, prof, fault);
                        let b = run(true, floor, seed, seconds, prof, fault);
                        out.push((name.clone(), floor, seed, seconds, a, b));
                    }
                }
                out
            })
        })
        .collect();
    for h in handles {
        for (name, floor, seed, seconds, a, b) in h.join().unwrap() {
            let rms = |m: &Metrics| (m.omega_err_sumsq / m.n_err.max(1) as f64).sqrt();
            let dw = (b.omega_err_peak - a.omega_err_peak).abs();
            let du = (b.u_peak - a.u_peak).abs() / a.u_peak;
            worst_dw = worst_dw.max(dw);
            worst_du = worst_du.max(du);
            println!(
                "{{\"case\": \"{name}\", \"floor_mV\": {}, \"seed\": {seed}, \"seconds\": {seconds}, \
                 \"f64\": {{\"omega_err_peak\": {:.6}, \"omega_err_rms\": {:.6}, \"u_peak\": {:.6}, \"saturated\": {}, \"omega_ref_final\": {:.6}}}, \
                 \"f32\": {{\"omega_err_peak\": {:.6}, \"omega_err_rms\": {:.6}, \"u_peak\": {:.6}, \"saturated\": {}, \"omega_ref_final\": {:.6}}}, \
                 \"d_omega_err_peak\": {dw:.6}, \"d_u_peak_rel\": {du:.5}}}",
                floor * 1e3,
                a.omega_err_peak, rms(&a), a.u_peak, a.saturated, a.omega_ref_final,
                b.omega_err_peak, rms(&b), b.u_peak, b.saturated, b.omega_ref_final,
            );
        }
    }
    println!(
        "{{\"worst_d_omega_err_peak\": {worst_dw:.6}, \"worst_d_u_peak_rel\": {worst_du:.5}}}"
    );
}
