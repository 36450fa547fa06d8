//! The phase lock's acquisition level, which the tracker moves only at the samples
//! where it can change (`Tracker::level_due`): checked sample by sample against the
//! rule as written per sample (towards 1 once locked, the acquisition's amplitude
//! while acquiring, the probe's after `quiet` samples without a used reading), through
//! acquisition, lock, a dropout long enough to go quiet and the recovery; and a tracker
//! restored from a snapshot at any sample equals the running one (the derived state
//! included).
#[path = "../../../benches/fixture.rs"]
mod fixture;

use resotrack_core::closed_loop::{ClosedLoop, Faults, LoopConfig, RefMode};
use resotrack_core::controller::Controller;
use resotrack_core::plant::PlantParams;
use resotrack_core::presets::{ACQUISITION, PLL};
use resotrack_core::reference::{Ramp, ReferenceConfig};
use resotrack_core::snapshot::{Reader, BAD_SNAPSHOT};
use resotrack_core::track::AnyTracker;
use resotrack_core::tracker::{Tracker, TrackerConfig, TrackerSettings};
use resotrack_core::{OMEGA_R_NOMINAL, TS};

fn tracker_of(lp: &ClosedLoop) -> &Tracker {
    match lp.tracker() {
        AnyTracker::F64(t) => t,
        AnyTracker::F32(_) => unreachable!("a float64 loop"),
    }
}

#[test]
fn level_follows_the_per_sample_rule_and_restores() {
    // pll with a short ramp (0.05 s) and quiet time (0.0301 s), so that one short run
    // ramps, holds, locks, goes quiet and comes back.
    let settings = TrackerSettings {
        acquisition: Some(resotrack_core::phase_lock::Acquisition {
            quiet_s: 0.0301, // 1881 samples: not a multiple of the read-out period
            ..ACQUISITION
        }),
        ..PLL
    };
    let reference = ReferenceConfig {
        amplitude: 0.5,
        ramp_samples: 3125,
        ramp: Ramp::RaisedCosine,
    };
    let cfg =
        TrackerConfig::from_settings(&settings, TS, fixture::THETA0, OMEGA_R_NOMINAL, reference)
            .unwrap();
    let a = cfg.acquisition.unwrap();
    let (ka, kb, kc, kd) = fixture::shipped_controller();
    let k = Controller::<4>::from_ss(&ka, &kb, &kc, kd, 4).unwrap();
    let lcfg = LoopConfig::bench(TS, RefMode::Adaptive, OMEGA_R_NOMINAL).unwrap();
    let mut lp = ClosedLoop::new(lcfg, PlantParams::PAPER, k, &fixture::FRONT_END, cfg, 1).unwrap();

    // The rule's own state: the progress, the last used reading and the mode before
    // this sample's read-out.
    let (mut p, mut last_used, mut acquiring) = (0.0f64, 0u64, true);
    let (mut used, mut held) = (0, 0);
    let (mut seen_quiet, mut seen_locked, mut moves) = (false, false, 0);
    let dropout = Faults {
        dropout: true,
        ..Faults::NONE
    };
    let n = 40_000u64;
    for s in 1..=n {
        let faults = if (20_000..26_000).contains(&s) {
            dropout
        } else {
            Faults::NONE
        };
        lp.run_block(1, OMEGA_R_NOMINAL, faults, None).unwrap();
        let t = tracker_of(&lp);
        let quiet = s - last_used > a.quiet;
        let target = if quiet {
            a.probe_progress
        } else if acquiring {
            a.hold_progress
        } else {
            1.0
        };
        if p != target {
            p = if p < target {
                (p + a.level_step).min(target)
            } else {
                (p - a.level_step).max(target)
            };
            moves += 1;
        }
        let want = reference.ramp.at(p);
        assert_eq!(t.level().to_bits(), want.to_bits(), "sample {s}");
        seen_quiet |= quiet && p == a.probe_progress;
        seen_locked |= !acquiring && p == 1.0;
        // After this sample's read-out: the mode and the last used reading.
        acquiring = t.phase_lock().unwrap().acquiring();
        if t.readout().counts().used > used {
            used = t.readout().counts().used;
            last_used = s;
        }
        // Restored at this sample onto a tracker at rest: equal, derived state included.
        if s % 97 == 0 || (s > 19_990 && s < 26_100) {
            let mut words = Vec::new();
            t.save_state(&mut |w| words.push(w));
            let mut r = Tracker::new(*t.config()).unwrap();
            r.restore_state(&mut Reader::new(&words)).unwrap();
            assert_eq!(&r, t, "sample {s}");
            if s > 20_000 {
                // A guarded tracker's snapshot after the dropout tripped its guard, onto
                // one without a guard (whose guard never holds): refused, unchanged.
                let unguarded = TrackerConfig {
                    sensor_guard: None,
                    ..*t.config()
                };
                let (mut u, fresh) = (
                    Tracker::new(unguarded).unwrap(),
                    Tracker::new(unguarded).unwrap(),
                );
                assert_eq!(u.restore_state(&mut Reader::new(&words)), Err(BAD_SNAPSHOT));
                assert_eq!(u, fresh);
                held += 1;
            }
        }
    }
    assert!(
        seen_locked && seen_quiet,
        "locked {seen_locked}, quiet {seen_quiet}"
    );
    assert!(held > 0, "no snapshot taken after the guard tripped");
    assert!(
        moves > 3_000 && moves < n / 2,
        "the level moved on {moves} samples"
    );
}
