//! Per-sample cost of the core: `cargo bench -p resotrack-core`.
//!
//! Criterion reports the time per iteration; every benchmark here runs one sample
//! per iteration (or one solve), so the median is the per-sample cost in ns.

use criterion::{criterion_group, criterion_main, Criterion};
use resotrack_core::closed_loop::{Faults, RefMode};
use resotrack_core::controller::Controller;
use resotrack_core::estimator::{Estimator, Prefilter};
use resotrack_core::pole::{resonance_frequency, unit_pole};
use resotrack_core::presets;
use resotrack_core::rpe::{Regressor, RpeConfig};
use resotrack_core::{OMEGA_R_NOMINAL, TS};
use std::hint::black_box;

mod fixture;
use fixture::{closed_loop, THETA0};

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

/// One estimator step (prefilter, if any, and the RPE recursion) per iteration over
/// the synthetic signals.
fn bench_steps<const N: usize>(
    c: &mut Criterion,
    name: &str,
    mut est: Estimator<N>,
    u: &[f64],
    x: &[f64],
) {
    let mut t = 0usize;
    c.bench_function(name, |b| {
        b.iter(|| {
            t = (t + 1) & 4095;
            black_box(est.step(black_box(u[t]), black_box(x[t]), true).unwrap())
        })
    });
}

/// The estimator stage of a preset (its recursion behind its prefilter).
fn stage(s: &resotrack_core::tracker::TrackerSettings) -> Estimator<6> {
    let cfg = fixture::tracker(s);
    Estimator::new(THETA0, cfg.estimator, cfg.prefilter).unwrap()
}

fn bench_rpe(c: &mut Criterion) {
    let (u, x) = signals();
    let est = Estimator::<6>::new(THETA0, RpeConfig::PAPER, None).unwrap();
    bench_steps(c, "rpe_step_nb3", est, &u, &x);
    let nb2 = [THETA0[0], THETA0[1], THETA0[3], THETA0[4], THETA0[5]];
    bench_steps(
        c,
        "rpe_step_nb2",
        Estimator::<5>::new(nb2, RpeConfig::PAPER, None).unwrap(),
        &u,
        &x,
    );
}

fn bench_rpe_variants(c: &mut Criterion) {
    let (u, x) = signals();
    let none: Option<Prefilter> = None;
    let variants: [(&str, Estimator<6>); 6] = [
        (
            "rpe_step_kalman (OE, no prefilter)",
            Estimator::new(
                THETA0,
                RpeConfig {
                    clip: None,
                    ..presets::ROBUST_OE.estimator
                },
                none,
            )
            .unwrap(),
        ),
        (
            "rpe_step_trace_bound",
            Estimator::new(
                THETA0,
                RpeConfig {
                    max_trace: Some(1e-3),
                    p0: 1e-4,
                    ..RpeConfig::PAPER
                },
                none,
            )
            .unwrap(),
        ),
        (
            "rpe_step_a_posteriori",
            Estimator::new(
                THETA0,
                RpeConfig {
                    regressor: Regressor::OutputErrorAPosteriori,
                    ..RpeConfig::PAPER
                },
                none,
            )
            .unwrap(),
        ),
        (
            "rpe_step_equation_error",
            Estimator::new(
                THETA0,
                RpeConfig {
                    regressor: Regressor::EquationError,
                    ..RpeConfig::PAPER
                },
                none,
            )
            .unwrap(),
        ),
        ("rpe_step_robust (default)", stage(&presets::ROBUST)),
        ("rpe_step_robust_oe", stage(&presets::ROBUST_OE)),
    ];
    for (name, est) in variants {
        bench_steps(c, name, est, &u, &x);
    }
}

fn bench_closed_loop(c: &mut Criterion) {
    // One 10 ms block (625 samples) per iteration; the report divides by 625.
    let mut g = c.benchmark_group("closed_loop_625_samples");
    g.throughput(criterion::Throughput::Elements(625));
    let cases = [
        ("fixed", closed_loop(RefMode::Fixed, &presets::PAPER)),
        ("paper", closed_loop(RefMode::Adaptive, &presets::PAPER)),
        ("robust", closed_loop(RefMode::Adaptive, &presets::ROBUST)),
        (
            "robust_oe",
            closed_loop(RefMode::Adaptive, &presets::ROBUST_OE),
        ),
        ("pll", closed_loop(RefMode::Adaptive, &presets::PLL)),
        ("hybrid", closed_loop(RefMode::Adaptive, &presets::HYBRID)),
    ];
    for (name, mut lp) in cases {
        g.bench_function(name, |b| {
            b.iter(|| {
                black_box(
                    lp.run_block(625, black_box(OMEGA_R_NOMINAL - 1.0), Faults::NONE, None)
                        .unwrap(),
                )
            })
        });
    }
    g.finish();
}

fn bench_closed_loop_rates(c: &mut Criterion) {
    // Side by side in one run: the paper's device at 62.5 kHz and the lab12k device
    // (benches/devices/lab12k.toml) at 160 kHz, 625 samples per iteration each (issue 22:
    // the cost per sample at another rate).
    let mut g = c.benchmark_group("closed_loop_rate_625_samples");
    g.throughput(criterion::Throughput::Elements(625));
    let lab = fixture::lab12k_device();
    let cases = [
        (
            "fixed_paper_62k5",
            closed_loop(RefMode::Fixed, &presets::PAPER),
            OMEGA_R_NOMINAL - 1.0,
        ),
        (
            "fixed_lab12k_160k",
            fixture::lab12k_loop(RefMode::Fixed, "paper"),
            lab.omega_r + 1.0,
        ),
        (
            "pll_paper_62k5",
            closed_loop(RefMode::Adaptive, &presets::PLL),
            OMEGA_R_NOMINAL - 1.0,
        ),
        (
            "pll_lab12k_160k",
            fixture::lab12k_loop(RefMode::Adaptive, "pll"),
            lab.omega_r + 1.0,
        ),
        (
            "robust_paper_62k5",
            closed_loop(RefMode::Adaptive, &presets::ROBUST),
            OMEGA_R_NOMINAL - 1.0,
        ),
        (
            "robust_lab12k_160k",
            fixture::lab12k_loop(RefMode::Adaptive, "robust"),
            lab.omega_r + 1.0,
        ),
    ];
    for (name, mut lp, w) in cases {
        g.bench_function(name, |b| {
            b.iter(|| black_box(lp.run_block(625, black_box(w), Faults::NONE, None).unwrap()))
        });
    }
    g.finish();
}

fn bench_controller(c: &mut Criterion) {
    // A fourth-order controller with poles near the unit circle.
    let mut k =
        Controller::<4>::from_tf(&[0.1, -0.2, 0.3, -0.2, 0.1], &[1.0, -1.6, 2.1, -1.5, 0.8])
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

criterion_group!(
    benches,
    bench_rpe,
    bench_rpe_variants,
    bench_controller,
    bench_pole,
    bench_closed_loop,
    bench_closed_loop_rates
);
criterion_main!(benches);
