//! Per-sample cost of the core: `cargo bench -p resotrack-core`.
//!
//! Criterion reports the time per iteration; every benchmark here runs one sample
//! per iteration (or one solve), so the median is the per-sample cost in ns.

use criterion::{criterion_group, criterion_main, Criterion};
use resotrack_core::controller::Controller;
use resotrack_core::pole::{resonance_frequency, unit_pole};
use resotrack_core::rpe::{RpeConfig, RpeOe};
use resotrack_core::{OMEGA_R_NOMINAL, TS};
use std::hint::black_box;

const THETA0: [f64; 6] = [
    -8.456e-6, -2.564e-5, -5.425e-6, -1.191914, 1.317423, -0.401714,
];

/// Synthetic input u and output x: the nominal resonance plus a binary excitation.
fn signals() -> (Vec<f64>, Vec<f64>) {
    let mut s = 1u32;
    (0..4096)
        .map(|t| {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            let ph = (t as f64) * OMEGA_R_NOMINAL * TS;
            let r = if s >> 31 == 1 { 0.02 } else { -0.02 };
            (0.2 * libm::sin(ph) + r, 0.5 * libm::cos(ph))
        })
        .unzip()
}

fn bench_rpe(c: &mut Criterion) {
    let (u, x) = signals();
    let mut est = RpeOe::<6>::new(THETA0, RpeConfig::PAPER).unwrap();
    let mut t = 0usize;
    c.bench_function("rpe_step_nb3", |b| {
        b.iter(|| {
            t = (t + 1) & 4095;
            black_box(est.step(black_box(u[t]), black_box(x[t])).unwrap())
        })
    });
    let mut est5 = RpeOe::<5>::new([THETA0[0], THETA0[1], THETA0[3], THETA0[4], THETA0[5]], RpeConfig::PAPER).unwrap();
    c.bench_function("rpe_step_nb2", |b| {
        b.iter(|| {
            t = (t + 1) & 4095;
            black_box(est5.step(black_box(u[t]), black_box(x[t])).unwrap())
        })
    });
}

fn bench_controller(c: &mut Criterion) {
    // A fourth-order controller with poles near the unit circle.
    let mut k = Controller::<4>::from_tf(
        &[0.1, -0.2, 0.3, -0.2, 0.1],
        &[1.0, -1.6, 2.1, -1.5, 0.8],
    )
    .unwrap();
    let mut e = 0.001;
    c.bench_function("controller_step_order4", |b| {
        b.iter(|| {
            e = -e;
            black_box(k.step(black_box(e)).unwrap())
        })
    });
}

fn bench_pole(c: &mut Criterion) {
    let f = [THETA0[3], THETA0[4], THETA0[5]];
    let z0 = unit_pole(OMEGA_R_NOMINAL + 20.0, TS);
    c.bench_function("pole_solve_newton_warm", |b| {
        b.iter(|| black_box(resonance_frequency(black_box(&f), TS, black_box(z0)).unwrap()))
    });
    c.bench_function("pole_solve_closed_form", |b| {
        b.iter(|| black_box(resotrack_core::pole::closed_form_pole(black_box(&f)).unwrap()))
    });
}

criterion_group!(benches, bench_rpe, bench_controller, bench_pole);
criterion_main!(benches);
