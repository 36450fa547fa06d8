//! Runs the bench's closed loop (robust tracker, or `paper` / `fixed` / a preset as the
//! second argument; a preset with `-f32` appended runs its tracker in float32) for a
//! number of 10 ms blocks after the amplitude ramp, for instruction counting:
//! `valgrind --tool=callgrind target/release/examples/loop_samples 200 robust`.
#[path = "../../../benches/fixture.rs"]
mod fixture;

use resotrack_core::closed_loop::{Faults, Precision, RefMode};
use resotrack_core::presets;
use resotrack_core::OMEGA_R_NOMINAL;

fn main() {
    let mut args = std::env::args().skip(1);
    let blocks: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(200);
    let which = args.next().unwrap_or_else(|| "robust".into());
    // `lab12k-NAME` (`lab12k-fixed` for the fixed loop): the lab12k device at its 160 kHz
    // (benches/devices/lab12k.toml, its designed controller, its preset NAME).
    if let Some(name) = which.strip_prefix("lab12k-") {
        let d = fixture::lab12k_device();
        let w = d.omega_r + 1.0;
        eprintln!(
            "lab12k theta0 (the ZOH at 160 kHz): {:?}",
            fixture::lab12k_theta0()
        );
        let mut lp = match name {
            "fixed" => fixture::lab12k_loop(RefMode::Fixed, "paper"),
            n => fixture::lab12k_loop(RefMode::Adaptive, n),
        };
        return run(&mut lp, w, blocks);
    }
    let mut lp = match which.as_str() {
        "fixed" => fixture::closed_loop(RefMode::Fixed, &presets::PAPER),
        "paper" => fixture::closed_loop(RefMode::Adaptive, &presets::PAPER),
        name => match name.strip_suffix("-f32").and_then(presets::preset) {
            Some(s) => fixture::closed_loop_in(RefMode::Adaptive, &s, Precision::F32),
            None => match presets::preset(name) {
                Some(s) => fixture::closed_loop(RefMode::Adaptive, &s),
                None => fixture::closed_loop(RefMode::Adaptive, &presets::ROBUST),
            },
        },
    };
    run(&mut lp, OMEGA_R_NOMINAL - 1.0, blocks);
}

/// `blocks` blocks of 625 samples at the resonance `w` (rad/s), after 450 blocks past
/// the amplitude ramp, so the count is the steady state's.
fn run(lp: &mut resotrack_core::closed_loop::ClosedLoop, w: f64, blocks: usize) {
    for _ in 0..450 {
        lp.run_block(625, w, Faults::NONE, None).unwrap();
    }
    let mut acc = 0.0;
    for _ in 0..blocks {
        acc += lp.run_block(625, w, Faults::NONE, None).unwrap().u_max;
    }
    println!("{acc}");
}
