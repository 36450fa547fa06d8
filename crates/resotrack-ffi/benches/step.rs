//! One tracker sample through the C ABI: `cargo bench -p resotrack-ffi --bench step`.
//! Each tracker (robust, pll) in float64 and in float32 through the C ABI; each
//! iteration is one sample of a closed-loop recording (the median is ns/sample).

use criterion::{criterion_group, criterion_main, Criterion};
use resotrack::f32lock::*;
use resotrack::*;
use resotrack_core::{OMEGA_R_NOMINAL, TS};
use std::hint::black_box;

#[path = "../../../benches/fixture.rs"]
mod fixture;

/// u and x of 15 s of the bench's closed loop around `preset` at 30 °C.
fn recording(preset: &resotrack_core::tracker::TrackerSettings) -> (Vec<f64>, Vec<f64>) {
    use resotrack_core::closed_loop::{Faults, RefMode, Traces};
    let mut l = fixture::closed_loop(RefMode::Adaptive, preset);
    let n = 1500 * 625;
    let (mut u, mut x, mut xr, mut w) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    for b in 0..1500 {
        let r = b * 625..(b + 1) * 625;
        let tr = Traces {
            u: &mut u[r.clone()],
            x: &mut x[r.clone()],
            x_ref: &mut xr[r.clone()],
            omega_ref: &mut w[r],
        };
        l.run_block(625, OMEGA_R_NOMINAL, Faults::default(), Some(tr))
            .unwrap();
    }
    (u, x)
}

/// The tracker warmed up on the first 5 s, then timed on 5-15 s (cyclically: a
/// jump at each wrap, every 625,000 samples).
const WARM: usize = 312_500;

fn bench(c: &mut Criterion) {
    let th = fixture::THETA0;
    for (name, preset) in [
        (c"robust", resotrack_core::presets::ROBUST),
        (c"pll", resotrack_core::presets::PLL),
    ] {
        let (u, x) = recording(&preset);
        let mut t = Box::new(resotrack_tracker {
            opaque: [0; RESOTRACK_TRACKER_WORDS],
        });
        let mut xr = 0.0;
        unsafe {
            assert_eq!(
                resotrack_tracker_init_preset(
                    &mut *t,
                    name.as_ptr(),
                    TS,
                    OMEGA_R_NOMINAL,
                    th.as_ptr(),
                    0.5,
                    4.0
                ),
                0
            );
            for i in 1..WARM {
                assert!(resotrack_tracker_step(&mut *t, u[i - 1], x[i], &mut xr) >= 0);
            }
        }
        let mut i = WARM;
        c.bench_function(&format!("ffi step {} f64", name.to_str().unwrap()), |b| {
            b.iter(|| {
                i = if i + 1 == u.len() { WARM } else { i + 1 };
                unsafe {
                    resotrack_tracker_step(&mut *t, black_box(u[i - 1]), black_box(x[i]), &mut xr)
                };
                xr
            })
        });
        let (u32s, x32s): (Vec<f32>, Vec<f32>) = u
            .iter()
            .zip(&x)
            .map(|(&a, &b)| (a as f32, b as f32))
            .unzip();
        let mut t = Box::new(resotrack_tracker32 {
            opaque: [0; RESOTRACK_TRACKER32_WORDS],
        });
        let mut xr = 0.0f32;
        unsafe {
            assert_eq!(
                resotrack_tracker32_init_preset(
                    &mut *t,
                    name.as_ptr(),
                    TS,
                    OMEGA_R_NOMINAL,
                    th.as_ptr(),
                    0.5,
                    4.0
                ),
                0
            );
            for i in 1..WARM {
                assert!(resotrack_tracker32_step(&mut *t, u32s[i - 1], x32s[i], &mut xr) >= 0);
            }
        }
        let mut i = WARM;
        c.bench_function(&format!("ffi step {} f32", name.to_str().unwrap()), |b| {
            b.iter(|| {
                i = if i + 1 == u32s.len() { WARM } else { i + 1 };
                unsafe {
                    resotrack_tracker32_step(
                        &mut *t,
                        black_box(u32s[i - 1]),
                        black_box(x32s[i]),
                        &mut xr,
                    )
                };
                xr
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
