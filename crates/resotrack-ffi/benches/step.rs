//! One tracker sample through the C ABI: `cargo bench -p resotrack-ffi --bench step`.
//! Each tracker (robust, pll) in float64 and in float32 through the C ABI; each
//! iteration is one sample of a closed-loop recording (the median is ns/sample).

use criterion::{criterion_group, criterion_main, Criterion};
use resotrack::float32::*;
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

/// Times one sample of `state` under `label`: initialised by `init` (the preset
/// `name`), warmed up on the first [`WARM`] samples of u, x, then `step` per
/// iteration (closures over the C functions: static calls, as a C caller makes).
fn time_steps<S, F: Copy + Default>(
    c: &mut Criterion,
    label: &str,
    mut state: Box<S>,
    init: impl Fn(&mut S, &core::ffi::CStr) -> core::ffi::c_int,
    step: impl Fn(&mut S, F, F, &mut F) -> core::ffi::c_int,
    name: &core::ffi::CStr,
    (u, x): (&[F], &[F]),
) {
    let mut xr = F::default();
    assert_eq!(init(&mut state, name), 0);
    for i in 1..WARM {
        assert!(step(&mut state, u[i - 1], x[i], &mut xr) >= 0);
    }
    let mut i = WARM;
    c.bench_function(label, |b| {
        b.iter(|| {
            i = if i + 1 == u.len() { WARM } else { i + 1 };
            step(&mut state, black_box(u[i - 1]), black_box(x[i]), &mut xr);
            xr
        })
    });
}

fn bench(c: &mut Criterion) {
    let th = fixture::THETA0;
    for (name, preset) in [
        (c"robust", resotrack_core::presets::ROBUST),
        (c"pll", resotrack_core::presets::PLL),
    ] {
        let (u, x) = recording(&preset);
        let label = name.to_str().unwrap();
        time_steps(
            c,
            &format!("ffi step {label} f64"),
            Box::new(resotrack_tracker {
                opaque: [0; RESOTRACK_TRACKER_WORDS],
            }),
            |s, n| unsafe { resotrack_tracker_init_preset(s, n.as_ptr(), TS, OMEGA_R_NOMINAL, th.as_ptr(), 0.5, 4.0) },
            |s, u, x, xr| unsafe { resotrack_tracker_step(s, u, x, xr) },
            name,
            (&u, &x),
        );
        let (u32s, x32s): (Vec<f32>, Vec<f32>) = u
            .iter()
            .zip(&x)
            .map(|(&a, &b)| (a as f32, b as f32))
            .unzip();
        time_steps(
            c,
            &format!("ffi step {label} f32"),
            Box::new(resotrack_tracker32 {
                opaque: [0; RESOTRACK_TRACKER32_WORDS],
            }),
            |s, n| unsafe { resotrack_tracker32_init_preset(s, n.as_ptr(), TS, OMEGA_R_NOMINAL, th.as_ptr(), 0.5, 4.0) },
            |s, u, x, xr| unsafe { resotrack_tracker32_step(s, u, x, xr) },
            name,
            (&u32s, &x32s),
        );
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
