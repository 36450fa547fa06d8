//! `resotrack._core`: a thin PyO3 layer over resotrack-core. It converts and
//! validates; all the arithmetic is in the core. Errors become `ValueError`s
//! that name the field, and a refused call leaves every object as it was.
//!
//! One module per concept, as pydantic-core cuts its binding: `conversion`
//! (Python values in and out), `estimator` (`RpeEstimator`, alias `RpeOe`), `pole` (eq. (8) and the
//! model's pole), `controller`, `bench` (excitation, noise, plant), `tracker`
//! (`Tracker`, either format; `Tracker32` its former float32 alias), `closed_loop` (`ClosedLoop`, `BlockStats`),
//! `presets` (named trackers) and `settings` (the flat settings dicts). This file
//! only declares them and exports their names.

mod bench;
mod closed_loop;
mod controller;
mod conversion;
mod estimator;
mod pole;
mod presets;
mod settings;
mod tracker;

use bench::{noise_sequence, plant_dict, plant_zoh, Rbs};
use closed_loop::{BlockStats, ClosedLoop};
use controller::Controller;
use estimator::RpeEstimator;
use pole::{complex_pole, damping, is_stable, resonance_frequency};
use presets::{
    bench_for_device, butter_bandpass, input_delay_taps, normalize_tracker, preset_constants, runs_in_float32, tracker_presets,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use resotrack_core::closed_loop::{Faults, BENCH};
use tracker::{Tracker, Tracker32};

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<RpeEstimator>()?;
    // The former name (it runs the equation-error form too), kept one release.
    m.add("RpeOe", m.getattr("RpeEstimator")?)?;
    m.add_class::<Controller>()?;
    m.add_class::<Rbs>()?;
    m.add_class::<Tracker>()?;
    m.add_class::<Tracker32>()?;
    m.add_class::<BlockStats>()?;
    m.add_class::<ClosedLoop>()?;
    m.add_function(wrap_pyfunction!(resonance_frequency, m)?)?;
    m.add_function(wrap_pyfunction!(damping, m)?)?;
    m.add_function(wrap_pyfunction!(complex_pole, m)?)?;
    m.add_function(wrap_pyfunction!(is_stable, m)?)?;
    m.add_function(wrap_pyfunction!(noise_sequence, m)?)?;
    m.add_function(wrap_pyfunction!(plant_zoh, m)?)?;
    m.add_function(wrap_pyfunction!(tracker_presets, m)?)?;
    m.add_function(wrap_pyfunction!(bench_for_device, m)?)?;
    m.add_function(wrap_pyfunction!(input_delay_taps, m)?)?;
    m.add(
        "PAPER_DEVICE",
        settings::device_to_dict(m.py(), &resotrack_core::presets::DeviceParams::PAPER)?,
    )?;
    m.add_function(wrap_pyfunction!(normalize_tracker, m)?)?;
    m.add_function(wrap_pyfunction!(butter_bandpass, m)?)?;
    m.add_function(wrap_pyfunction!(runs_in_float32, m)?)?;
    m.add("TS", resotrack_core::TS)?;
    m.add("OMEGA_R_NOMINAL", resotrack_core::OMEGA_R_NOMINAL)?;
    m.add(
        "MAX_DELAY_SAMPLES",
        resotrack_core::front_end::MAX_DELAY_SAMPLES,
    )?;
    m.add("DEFAULT_TRACKER", resotrack_core::presets::DEFAULT)?;
    m.add("TRACKER_FIELDS", settings::TRACKER_FIELDS.to_vec())?;
    m.add(
        "RENAMED_SETTINGS",
        settings::RENAMED_SETTINGS
            .iter()
            .copied()
            .collect::<std::collections::BTreeMap<_, _>>(),
    )?;
    m.add("PRECISIONS", settings::PRECISIONS.to_vec())?;
    m.add("BENCH_DEFAULTS", settings::bench_to_dict(py, &BENCH)?)?;
    m.add("BENCH_KEYS", resotrack_core::closed_loop::BENCH_KEYS.to_vec())?;
    let kinds = PyDict::new(py);
    for (name, bits) in Faults::KINDS {
        kinds.set_item(name, bits)?;
    }
    m.add("FAULT_KINDS", kinds)?;
    m.add("PRESET_CONSTANTS", preset_constants(py)?)?;
    m.add(
        "PAPER_PLANT",
        plant_dict(py, &resotrack_core::plant::PlantParams::PAPER)?,
    )?;
    Ok(())
}
