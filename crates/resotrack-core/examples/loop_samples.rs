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
    let mut lp = match args.next().as_deref().unwrap_or("robust") {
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
    // Past the 4 s amplitude ramp first, so the count is the steady state's.
    for _ in 0..450 {
        lp.run_block(625, OMEGA_R_NOMINAL - 1.0, Faults::NONE, None)
            .unwrap();
    }
    let mut acc = 0.0;
    for _ in 0..blocks {
        acc += lp
            .run_block(625, OMEGA_R_NOMINAL - 1.0, Faults::NONE, None)
            .unwrap()
            .u_max;
    }
    println!("{acc}");
}
