//! Runs the RPE step a fixed number of times, for instruction counting:
//! `valgrind --tool=callgrind target/release/examples/rpe_steps 100000`.
use resotrack_core::rpe::{RpeConfig, RpeOe};

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(100_000);
    let theta0 = [
        -8.456e-6, -2.564e-5, -5.425e-6, -1.191914, 1.317423, -0.401714,
    ];
    let mut e = RpeOe::<6>::new(theta0, RpeConfig::PAPER).unwrap();
    let mut s = 1u32;
    let (u, x): (Vec<f64>, Vec<f64>) = (0..4096)
        .map(|t| {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            let r = if s >> 31 == 1 { 0.02 } else { -0.02 };
            let ph = t as f64 * 1.1646;
            (0.2 * ph.sin() + r, 0.5 * ph.cos())
        })
        .unzip();
    let mut acc = 0.0;
    for t in 0..n {
        acc += e.step(u[t & 4095], x[t & 4095]).unwrap();
    }
    println!("{acc} {}", e.theta()[3]);
}
