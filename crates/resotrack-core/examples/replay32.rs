//! Replays a recording (raw little-endian float64 pairs u, x per sample, e.g. from
//! `resotrack simulate --record` converted with NumPy) through the float64
//! estimator stage of a preset and through the float32 stage in each
//! accumulation form, reading ω̂ every 10 ms, and prints how far each float32
//! form's ω̂ is from the float64 one's:
//! `cargo run --release --example replay32 -- FILE.f64 [preset] [--tracker-form]`
//! (`--tracker-form`: the tracker's form alone, compensated δ with UD). On stderr, every
//! 200 s: ω̂ of each form, and P's eigenvalues in float64 beside the float32 forms'
//! (the evidence that a dense float32 P loses its poorly excited directions).
#[path = "../../../benches/fixture.rs"]
mod fixture;

use std::io::Read;

use resotrack_core::estimator::Estimator;
use resotrack_core::pole::{resonance_frequency, unit_pole};
use resotrack_core::prefilter::butter_bandpass;
use resotrack_core::presets;
use resotrack_core::rpe32::{Accumulation, Estimator32, Factor};
use resotrack_core::{OMEGA_R_NOMINAL, TS};

fn main() {
    let mut args = std::env::args().skip(1);
    let path = args.next().expect("FILE.f64");
    let name = args.next().unwrap_or_else(|| "robust".into());
    let only_tracker = args.next().as_deref() == Some("--tracker-form");
    // The tracker's form is forms[3].
    let run = |i: usize| !only_tracker || i == 3;
    let s = presets::preset(&name).expect("a preset");
    let pf = s.prefilter_band.map(|(lo, hi)| butter_bandpass(lo, hi, TS).unwrap());
    let mut e64 = Estimator::<6>::new(fixture::THETA0, s.estimator, pf).unwrap();
    // The float64 stage on the data rounded to float32: what the data's rounding alone does.
    let mut e64r = e64.clone();
    let mut warm_r = unit_pole(OMEGA_R_NOMINAL, TS);
    let mut worst_r = 0.0f64;
    let forms = [
        (Accumulation::Plain, Factor::Dense),
        (Accumulation::Delta, Factor::Dense),
        (Accumulation::Delta, Factor::Ud),
        (Accumulation::Compensated, Factor::Ud),
        (Accumulation::Plain, Factor::Ud),
    ];
    let mut e32: Vec<Estimator32> = forms
        .iter()
        .map(|&(a, fa)| Estimator32::new(fixture::THETA0, s.estimator, a, fa, pf.as_ref(), TS, OMEGA_R_NOMINAL).unwrap())
        .collect();
    let mut f = std::io::BufReader::with_capacity(1 << 20, std::fs::File::open(path).unwrap());
    let mut buf = vec![0u8; 16 * 625];
    let mut up = 0.0f64;
    let mut warm = unit_pole(OMEGA_R_NOMINAL, TS);
    let mut worst = [0.0f64; 5];
    let mut sq = [0.0f64; 5];
    let mut n = 0usize;
    let mut block = 0usize;
    let mut last = (0.0, [0.0; 5]);
    while f.read_exact(&mut buf).is_ok() {
        for k in 0..625 {
            let u = f64::from_le_bytes(buf[16 * k..16 * k + 8].try_into().unwrap());
            let x = f64::from_le_bytes(buf[16 * k + 8..16 * k + 16].try_into().unwrap());
            e64.step(up, x, true).unwrap();
            e64r.step(up as f32 as f64, x as f32 as f64, true).unwrap();
            for (i, e) in e32.iter_mut().enumerate() {
                if run(i) {
                    e.step(up as f32, x as f32, true);
                }
            }
            up = u;
        }
        block += 1;
        let (w64, p) = resonance_frequency(&e64.f(), TS, warm).unwrap();
        warm = p;
        let (wr, pr) = resonance_frequency(&e64r.f(), TS, warm_r).unwrap();
        warm_r = pr;
        let mut ws = [0.0; 5];
        for (i, e) in e32.iter_mut().enumerate() {
            if !run(i) {
                continue;
            }
            ws[i] = match e.read() {
                Ok(r) => e.omega0() + r.offset as f64,
                Err(_) => f64::NAN,
            };
        }
        last = (w64, ws);
        if block >= 3000 {
            // after 30 s
            n += 1;
            worst_r = worst_r.max((wr - w64).abs());
            for i in 0..5 {
                let d = (ws[i] - w64).abs();
                worst[i] = if d.is_nan() { f64::INFINITY } else { worst[i].max(d) };
                sq[i] += d * d;
            }
        }
        if block % 20000 == 0 && !only_tracker {
            let p64 = e64.rpe().covariance();
            let eig64 = p64.symmetric_eigenvalues();
            eprintln!("P f64 eig {:?}", eig64.as_slice());
            for e in e32.iter().skip(1).take(3) {
                let p = e.rpe().covariance();
                let mut diff = 0.0f64;
                for i in 0..6 { for j in 0..6 { diff = diff.max((p[(i, j)] as f64 - p64[(i, j)]).abs()); } }
                let eig = p.map(|v| v as f64).symmetric_eigenvalues();
                eprintln!("  max|dP| {diff:.3e}  eig {:?}", eig.as_slice());
            }
        }
        if block % 10000 == 0 {
            eprintln!("t = {:.0} s: f64 {:.4}  f32 {:?}", block as f64 * 0.01, w64, ws.map(|w| w - w64));
        }
    }
    println!("preset {name}, {} s, omega_hat f64 at the end {:.4} rad/s", block as f64 * 0.01, last.0);
    println!("float64 on the data rounded to float32: max {worst_r:.3e} rad/s");
    for i in (0..5).filter(|&i| run(i)) {
        println!(
            "{:?}: |f32 - f64| max {:.3e} rms {:.3e} rad/s (after 30 s); counts {:?}",
            forms[i],
            worst[i],
            (sq[i] / n as f64).sqrt(),
            e32[i].rpe().counts()
        );
    }
}
