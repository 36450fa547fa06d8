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
use resotrack_core::{OMEGA_R_NOMINAL, TS};

const BLOCK: usize = 625;

/// u and x of 40 s of the robust loop: 10 s at the nominal resonance, then a drift
/// of −0.05 rad/s per s.
fn recording() -> (Vec<f64>, Vec<f64>) {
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
