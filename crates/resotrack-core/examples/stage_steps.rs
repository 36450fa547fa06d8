//! Runs the `robust` estimator stage (band-pass + RPE) a fixed number of samples in
//! float64 or in float32 (delta + UD), for instruction counting:
//! `valgrind --tool=callgrind target/release/examples/stage_steps 200000 f32`
//! (`f64`, `f32`, `f32-compensated`; `solve32`: the float32 read-out n times; issue 23:
//! `f64-delay`, `f64-b0`, `f64-oe`, `f64-oe-delay`, `f64-oe-b0`).
#[path = "../../../benches/fixture.rs"]
mod fixture;

use resotrack_core::estimator::{Estimator, InputDelay};
use resotrack_core::prefilter::butter_bandpass;
use resotrack_core::presets;
use resotrack_core::rpe32::{Accumulation, Estimator32, Factor};
use resotrack_core::{OMEGA_R_NOMINAL, TS};

fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(200_000);
    let form = args.next().unwrap_or_else(|| "f64".into());
    let s = presets::ROBUST;
    let pf = s.prefilter_band.map(|(lo, hi)| butter_bandpass(lo, hi, TS).unwrap());
    let mut st = 1u32;
    let (u, x): (Vec<f64>, Vec<f64>) = (0..4096)
        .map(|t| {
            st = st.wrapping_mul(1664525).wrapping_add(1013904223);
            let r = 1e-4 * ((st >> 8) as f64 / (1u32 << 24) as f64 - 0.5);
            let ph = t as f64 * OMEGA_R_NOMINAL * TS;
            (0.02 * ph.sin(), 0.5 * ph.cos() + r)
        })
        .unzip();
    let mut acc = 0.0f64;
    match form.as_str() {
        "solve32" => {
            // The float32 read-out alone (Newton in delta form, atan2f, log1pf), n
            // times on the state after 20,000 samples.
            let mut e = Estimator32::new(fixture::THETA0, s.estimator, Accumulation::Compensated, Factor::Ud, pf.as_ref(), TS, OMEGA_R_NOMINAL).unwrap();
            for t in 0..20_000 {
                e.step(u[t & 4095] as f32, x[t & 4095] as f32, true);
            }
            for _ in 0..n {
                let (r, _) = std::hint::black_box(&e).solve().unwrap();
                acc += r.offset as f64;
            }
        }
        "f64" | "f64-delay" | "f64-oe" | "f64-oe-delay" => {
            // issue 23: `-delay` with the estimator's 2 us front-end delay on u; `-oe` the
            // output-error form (robust-oe).
            let est = if form.contains("oe") { presets::ROBUST_OE.estimator } else { s.estimator };
            let d = form
                .ends_with("delay")
                .then(|| InputDelay::matched(2e-6, TS, OMEGA_R_NOMINAL).unwrap())
                .flatten();
            let mut e = Estimator::<6>::new(fixture::THETA0, est, pf).unwrap().with_input_delay(d);
            for t in 0..n {
                acc += e.step(u[t & 4095], x[t & 4095], true).unwrap();
            }
        }
        "f64-b0" | "f64-oe-b0" => {
            // issue 23: the form with the direct term b0 (N = 7), robust-b0 / robust-oe-b0.
            let est = if form.contains("oe") { presets::ROBUST_OE.estimator } else { s.estimator };
            let t0 = fixture::THETA0;
            let th = [0.0, t0[0], t0[1], t0[2], t0[3], t0[4], t0[5]];
            let mut e = Estimator::<7>::new(th, est, pf).unwrap();
            for t in 0..n {
                acc += e.step(u[t & 4095], x[t & 4095], true).unwrap();
            }
        }
        _ => {
            let acc32 = match form.as_str() {
                "f32-compensated" => Accumulation::Compensated,
                _ => Accumulation::Delta,
            };
            let mut e = Estimator32::new(fixture::THETA0, s.estimator, acc32, Factor::Ud, pf.as_ref(), TS, OMEGA_R_NOMINAL).unwrap();
            let (u32s, x32s): (Vec<f32>, Vec<f32>) = u.iter().zip(&x).map(|(&a, &b)| (a as f32, b as f32)).unzip();
            for t in 0..n {
                acc += e.step(u32s[t & 4095], x32s[t & 4095], true).unwrap() as f64;
            }
        }
    }
    println!("{acc}");
}
