//! The float32 estimator stage (`rpe32`) against the float64 one on the same data:
//! a closed loop of the `robust` tracker through a 0.05 rad/s per s drift, its u
//! and x replayed into both. The delta form with UD factors follows float64 to a
//! few mrad/s; θ̂ held plainly in float32 freezes and misses by far more (the
//! trap of issue #14, kept as a test so that it stays shown).
#[path = "../../../benches/fixture.rs"]
mod fixture;

use resotrack_core::closed_loop::{Faults, RefMode, Traces};
use resotrack_core::estimator::Estimator;
use resotrack_core::pole::{resonance_frequency, unit_pole};
use resotrack_core::prefilter::butter_bandpass;
use resotrack_core::presets;
use resotrack_core::rpe32::{Accumulation, Estimator32, Factor};
use resotrack_core::readout::ReadoutEvent;
use resotrack_core::tracker::Tracker;
use resotrack_core::tracker32::Tracker32;
use resotrack_core::{OMEGA_R_NOMINAL, TS};

const BLOCK: usize = 625;

/// u and x of 40 s of the robust loop: 10 s at the nominal resonance, then a drift
/// of −0.05 rad/s per s.
fn recording() -> (Vec<f64>, Vec<f64>) {
    static REC: std::sync::OnceLock<(Vec<f64>, Vec<f64>)> = std::sync::OnceLock::new();
    REC.get_or_init(record).clone()
}

fn record() -> (Vec<f64>, Vec<f64>) {
    let mut lp = fixture::closed_loop(RefMode::Adaptive, &presets::ROBUST);
    let blocks = 4000;
    let (mut u, mut x) = (vec![0.0; blocks * BLOCK], vec![0.0; blocks * BLOCK]);
    let (mut xr, mut wr) = (vec![0.0; BLOCK], vec![0.0; BLOCK]);
    for b in 0..blocks {
        let t = b as f64 * BLOCK as f64 * TS;
        let omega = OMEGA_R_NOMINAL - 0.05 * (t - 10.0).max(0.0);
        let s = b * BLOCK..(b + 1) * BLOCK;
        let tr = Traces {
            u: &mut u[s.clone()],
            x: &mut x[s],
            x_ref: &mut xr,
            omega_ref: &mut wr,
        };
        lp.run_block(BLOCK, omega, Faults::NONE, Some(tr)).unwrap();
    }
    (u, x)
}

/// The largest |ω̂32 − ω̂64| over the read-outs (every 10 ms) after 10 s, per form.
fn worst_difference(forms: &[(Accumulation, Factor)]) -> Vec<f64> {
    let (u, x) = recording();
    let s = presets::ROBUST;
    let pf = s.prefilter_band.map(|(lo, hi)| butter_bandpass(lo, hi, TS).unwrap());
    let mut e64 = Estimator::<6>::new(fixture::THETA0, s.estimator, pf).unwrap();
    let mut e32: Vec<_> = forms
        .iter()
        .map(|&(a, f)| {
            Estimator32::new(fixture::THETA0, s.estimator, a, f, pf.as_ref(), TS, OMEGA_R_NOMINAL)
                .unwrap()
        })
        .collect();
    let mut warm = unit_pole(OMEGA_R_NOMINAL, TS);
    let mut worst = vec![0.0f64; forms.len()];
    let mut up = 0.0;
    for (k, (&ut, &xt)) in u.iter().zip(&x).enumerate() {
        e64.step(up, xt, true).unwrap();
        for e in e32.iter_mut() {
            assert!(e.step(up as f32, xt as f32, true).is_some());
        }
        up = ut;
        if (k + 1) % BLOCK == 0 && k >= 1000 * BLOCK {
            let (w64, p) = resonance_frequency(&e64.f(), TS, warm).unwrap();
            warm = p;
            for (w, e) in worst.iter_mut().zip(e32.iter_mut()) {
                let got = e.read().map_or(f64::INFINITY, |r| e.omega0() + r.offset as f64);
                *w = w.max((got - w64).abs());
            }
        }
    }
    worst
}

#[test]
fn the_float32_robust_tracker_replays_like_the_float64_one() {
    // The recording replayed into the loop's own tracker (float64: it reproduces the
    // loop's x_ref) and into the float32 tracker of the same configuration.
    let (u, x) = recording();
    let cfg = fixture::tracker(&presets::ROBUST);
    let mut f64t = Tracker::new(cfg).unwrap();
    let mut f32t = Tracker32::new(&cfg).unwrap();
    let (mut up, mut worst, mut worst_x, mut reads, mut same) = (0.0, 0.0f64, 0.0f64, 0, 0);
    for (&ut, &xt) in u.iter().zip(&x) {
        let a = f64t.step(up, xt).unwrap();
        let b = f32t.step(up as f32, xt as f32).unwrap();
        worst_x = worst_x.max((a.x_ref - b.x_ref as f64).abs());
        if let (Some(ea), Some(eb)) = (a.status.readout, b.status.readout) {
            reads += 1;
            let kind = |e: ReadoutEvent<f64>| core::mem::discriminant(&e);
            let eb64 = match eb {
                ReadoutEvent::Used(w) => ReadoutEvent::Used(w as f64),
                ReadoutEvent::Refused(w) => ReadoutEvent::Refused(w as f64),
                ReadoutEvent::Held => ReadoutEvent::Held,
            };
            same += (kind(ea) == kind(eb64)) as u32;
            worst = worst.max((f64t.omega_ref() - f32t.omega_ref()).abs());
        }
        up = ut;
    }
    eprintln!("read-outs {reads}, same decision {same}, worst |omega_ref32 - omega_ref64| {worst:.3e} rad/s, |x_ref32 - x_ref64| {worst_x:.3e} V");
    assert_eq!(reads, 4000);
    assert!(same >= 3990, "{same}");
    assert!(worst < 2e-3, "{worst}");
    // The float32 read-out is spread over the 11 samples before it (its reading is
    // θ̂ 11 samples older than float64's): the reference phases wander apart by
    // 2.4e-4 V over the 40 s (6.4e-5 V when it solved at once at the read-out).
    assert!(worst_x < 5e-4, "{worst_x}");
    // The model's damping and gain as float64's, no acquisition.
    let th: [f64; 6] = f64t.estimator().theta();
    let pole = resotrack_core::pole::unit_pole(f64t.omega_ref(), TS);
    let r64 = resotrack_core::phase_lock::model_response(&th, TS, pole).unwrap();
    let z64 = resotrack_core::pole::damping(r64.pole);
    assert!((f32t.damping() as f64 / z64 - 1.0).abs() < 1e-2, "{} {z64}", f32t.damping());
    assert!((f32t.gain() as f64 / r64.gain - 1.0).abs() < 1e-3, "{} {}", f32t.gain(), r64.gain);
    assert!(!f32t.acquiring());
}

#[test]
fn delta_ud_follows_float64_and_plain_float32_does_not() {
    let forms = [
        (Accumulation::Delta, Factor::Ud),
        (Accumulation::Compensated, Factor::Ud),
        (Accumulation::Plain, Factor::Dense),
    ];
    let w = worst_difference(&forms);
    eprintln!("worst |omega32 - omega64| after 10 s: {w:?}");
    assert!(w[0] < 2e-3, "delta + UD: {}", w[0]);
    assert!(w[1] < 2e-3, "compensated + UD: {}", w[1]);
    assert!(w[2] > 0.05, "plain float32 unexpectedly close: {}", w[2]);
}
