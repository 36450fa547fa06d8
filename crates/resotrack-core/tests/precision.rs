//! The closed loop with its tracker in float32: it is the float32 tracker stepped
//! sample by sample (bit for bit), it stays within the aim of the float64
//! loop on a short ramp (phase lock and pole lock), and it refuses what float32 does
//! not run, naming the field.

use resotrack_core::closed_loop::{ClosedLoop, Faults, LoopConfig, Precision, RefMode, BENCH};
use resotrack_core::controller::Controller;
use resotrack_core::front_end::FrontEnd;
use resotrack_core::plant::{DrivePlant, PlantParams};
use resotrack_core::presets;
use resotrack_core::track::Track;
use resotrack_core::tracker::TrackerSettings;
use resotrack_core::tracker32::Tracker32;
use resotrack_core::{Error, OMEGA_R_NOMINAL, TS};

#[path = "../../../benches/fixture.rs"]
mod fixture;

fn samples(s: f64) -> u64 {
    resotrack_core::tracker::samples("seconds", s, TS).unwrap()
}

fn lp(
    mode: RefMode,
    s: &TrackerSettings,
    precision: Precision,
    seed: u64,
) -> Result<ClosedLoop, Error> {
    let cfg = LoopConfig::bench(TS, mode, OMEGA_R_NOMINAL)?;
    let (a, b, c, d) = fixture::shipped_controller();
    let k = Controller::<4>::from_ss(&a, &b, &c, d, 4).unwrap();
    ClosedLoop::with_precision(
        cfg,
        PlantParams::PAPER,
        k,
        &fixture::FRONT_END,
        fixture::tracker(s),
        seed,
        precision,
    )
}

#[test]
fn the_float32_loop_is_the_float32_tracker_sample_for_sample() {
    // 6 s with a spike burst: the loop's two halves are Tracker32::step, and the
    // frequency of the metrics is the NCO's.
    let mut core = lp(RefMode::Adaptive, &presets::PLL, Precision::F32, 1).unwrap();
    assert_eq!(core.precision(), Precision::F32);
    let spikes = Faults {
        spike: true,
        ..Faults::NONE
    };
    for b in 0..600 {
        let f = if (300..310).contains(&b) {
            spikes
        } else {
            Faults::NONE
        };
        core.run_block(625, OMEGA_R_NOMINAL - 0.5, f, None).unwrap();
    }
    let mut trk = Tracker32::from_settings(
        &presets::PLL,
        TS,
        OMEGA_R_NOMINAL,
        fixture::THETA0,
        0.5,
        4.0,
    )
    .unwrap();
    let (a, b, c, d) = fixture::shipped_controller();
    let mut k = Controller::<4>::from_ss(&a, &b, &c, d, 4).unwrap();
    let mut plant = DrivePlant::new(PlantParams::PAPER, TS).unwrap();
    plant.set_omega_r(OMEGA_R_NOMINAL - 0.5).unwrap();
    let mut front_end = FrontEnd::new(&fixture::FRONT_END, 1);
    let (mut u_prev, mut u_peak) = (0.0f64, 0.0f64);
    for t in 0..375_000u64 {
        let f = if (187_500..193_750).contains(&t) {
            spikes
        } else {
            Faults::NONE
        };
        let x = front_end.measure(plant.output(), t, f);
        let o = trk.step(u_prev as f32, x as f32).unwrap();
        let u = k
            .step(o.x_ref as f64 - x)
            .unwrap()
            .clamp(-BENCH.u_limit, BENCH.u_limit);
        plant.advance(u);
        u_prev = u;
        if t >= samples(BENCH.peaks_from_s) {
            u_peak = u_peak.max(u.abs());
        }
    }
    let inside = core.tracker().as_f32().unwrap();
    assert_eq!(format!("{inside:?}"), format!("{trk:?}"));
    assert_eq!(core.metrics().u_peak, u_peak);
    assert_eq!(core.tracker().omega_ref(), trk.omega_generated());
    assert!((trk.omega_generated() - trk.omega_ref()).abs() < 4.6e-5);
    let c = core.tracker().readout_counts();
    assert!(c.used + c.held == 600 && c.held > 0, "{c:?}");
}

#[test]
fn the_float32_loop_keeps_to_the_float64_loop_on_a_ramp() {
    // 40 s, 30 -> 30.5 °C (-0.5 rad/s) from 10 s: the aim per run, for the
    // phase lock (pll) and the pole lock (robust, with its RBS).
    for s in [presets::PLL, presets::ROBUST] {
        let run = |p| {
            let mut l = lp(RefMode::Adaptive, &s, p, 2).unwrap();
            for b in 0..4000 {
                let t = (b as f64 + 0.5) * 0.01;
                let w = OMEGA_R_NOMINAL - ((t - 10.0) / 60.0).clamp(0.0, 0.5);
                l.run_block(625, w, Faults::NONE, None).unwrap();
            }
            (*l.metrics(), l.tracker().omega_ref())
        };
        let ((m64, w64), (m32, w32)) = (run(Precision::F64), run(Precision::F32));
        eprintln!(
            "omega_err_peak f64 {:.4e} f32 {:.4e}, u_peak f64 {:.5} f32 {:.5}, omega_ref f64 {w64:.5} f32 {w32:.5}",
            m64.omega_err_peak, m32.omega_err_peak, m64.u_peak, m32.u_peak
        );
        assert!((m32.omega_err_peak - m64.omega_err_peak).abs() < 0.01);
        assert!((m32.u_peak / m64.u_peak - 1.0).abs() < 0.02);
        assert!(m64.omega_err_peak < 0.05 && m32.saturated == 0);
        assert!((w32 - w64).abs() < 0.01, "{w32} {w64}");
    }
}

#[test]
fn float32_refuses_what_it_does_not_run_naming_the_field() {
    match lp(RefMode::Adaptive, &presets::HYBRID, Precision::F32, 0) {
        Err(Error::OutOfRange { field, .. }) => assert_eq!(field, "lock"),
        other => panic!("{:?}", other.map(|_| ())),
    }
    // Every estimator form runs in float32 (the projecting guard too).
    assert!(lp(
        RefMode::Adaptive,
        &presets::ROBUST_PROJECT,
        Precision::F32,
        0
    )
    .is_ok());
    for mode in [RefMode::Fixed, RefMode::Oracle] {
        match lp(mode, &presets::PLL, Precision::F32, 0) {
            Err(Error::OutOfRange { field, .. }) => assert_eq!(field, "precision"),
            other => panic!("{:?}", other.map(|_| ())),
        }
    }
    let l = lp(RefMode::Fixed, &presets::PAPER, Precision::F64, 0).unwrap();
    assert_eq!(l.precision(), Precision::F64);
}
