"""Renamed settings (issue 27, one name per concept): the sensor guard's
``sensor_guard_threshold`` / ``sensor_guard_max_hold_s`` (were ``sensor_fault_threshold``
/ ``sensor_max_hold_s``) and the stability guard's ``stability_guard`` /
``stability_radius`` (were ``guard`` / ``rho``). In every Python layer a former name is
accepted for one release, warned naming the new one, mapped to the same result, and
never written. The Rust items and the C fields have their own tests (core
``rpe::tests::the_former_names_are_the_new_items``, ffi ``tests/header.rs``)."""

import dataclasses
import json
import warnings

import numpy as np
import pytest

from resotrack import _core, scenarios, sweep, tracking
from resotrack.plant import NOMINAL
from resotrack.simulation import RENAMED_SETTINGS, TrackerSettings

OLD = {"guard": "project", "rho": 0.99, "sensor_fault_threshold": 0.3, "sensor_max_hold_s": 12.0}
NEW = {"stability_guard": "project", "stability_radius": 0.99, "sensor_guard_threshold": 0.3,
       "sensor_guard_max_hold_s": 12.0}


def _no_former_name(text: str):
    for old in RENAMED_SETTINGS:
        assert f'"{old}"' not in text, f"{old}: a former name written"


def test_the_renames_are_the_cores_list():
    assert RENAMED_SETTINGS == dict(zip(OLD, NEW))
    assert set(RENAMED_SETTINGS.values()) <= set(_core.TRACKER_FIELDS)
    assert not set(RENAMED_SETTINGS) & set(_core.TRACKER_FIELDS)


def _robust_without_renamed():
    return {k: v for k, v in scenarios.TRACKERS["robust"].settings().items() if k not in NEW}


def test_tracker_settings_take_a_former_keyword_warned_and_write_only_the_new():
    with pytest.warns(DeprecationWarning, match="renamed to") as caught:
        old = TrackerSettings(name="robust", **_robust_without_renamed(), **OLD)
    assert sorted(str(w.message).split(":")[0] for w in caught) == sorted(OLD)
    assert all(issubclass(w.category, DeprecationWarning) for w in caught)
    new = TrackerSettings(name="robust", **_robust_without_renamed(), **NEW)
    assert old == new and old.settings() == new.settings()
    assert not set(RENAMED_SETTINGS) & set(new.settings())
    # read as an attribute: the new field, warned
    with pytest.warns(DeprecationWarning, match="^sensor_fault_threshold: renamed to sensor_guard_threshold"):
        assert new.sensor_fault_threshold == 0.3
    # dataclasses.replace passes every field: the former name given is the one taken
    with pytest.warns(DeprecationWarning, match="^sensor_max_hold_s"):
        moved = dataclasses.replace(new, sensor_max_hold_s=5.0)
    assert moved.sensor_guard_max_hold_s == 5.0 and moved == dataclasses.replace(new, sensor_guard_max_hold_s=5.0)


def test_the_core_takes_a_former_key_warned_and_refuses_both():
    base = {k: v for k, v in _core.tracker_presets()["robust"].items() if k not in NEW}
    with pytest.warns(DeprecationWarning, match="renamed to"):
        got = _core.normalize_tracker({**base, **OLD})
    assert got == _core.normalize_tracker({**base, **NEW})
    assert not set(RENAMED_SETTINGS) & set(got)
    with pytest.raises(ValueError, match="^guard: the former name of stability_guard: give stability_guard alone"):
        _core.normalize_tracker({"guard": "project", "stability_guard": "project"})


def test_the_estimator_takes_the_former_keywords_and_runs_the_same():
    theta0 = np.asarray(NOMINAL.theta())
    rng = np.random.default_rng(3)
    u = rng.choice([-0.02, 0.02], 400)
    x = np.convolve(u, [0.0, 1e-4, 5e-5], mode="same") + 1e-5 * rng.standard_normal(400)
    with pytest.warns(DeprecationWarning, match="renamed to") as caught:
        old = _core.RpeOe(theta0, 0.999, 1e3, guard="project", rho=0.9999)
    assert sorted(str(w.message) for w in caught) == [
        "guard: renamed to stability_guard (the former name is accepted for one release)",
        "rho: renamed to stability_radius (the former name is accepted for one release)"]
    new = _core.RpeOe(theta0, 0.999, 1e3, stability_guard="project", stability_radius=0.9999)
    for e in (old, new):
        e.run(u, x)
    assert np.array_equal(old.theta, new.theta)
    with pytest.raises(ValueError, match="^rho: the former name of stability_radius"):
        _core.RpeOe(theta0, rho=0.9, stability_radius=0.9)


def test_a_sweep_spec_takes_a_former_key_with_the_same_run_and_key():
    with pytest.warns(DeprecationWarning, match=r"^spec: \[base\] (guard|rho): renamed to stability_"):
        old = sweep.parse_spec({"base": {"tracker": "paper", "guard": "project", "rho": 0.99}, "grid": {"seed": [0]}})
    new = sweep.parse_spec({"base": {"tracker": "paper", "stability_guard": "project", "stability_radius": 0.99},
                            "grid": {"seed": [0]}})
    assert old.base == new.base
    with pytest.raises(sweep.SpecError, match="rho: the former name of stability_radius"):
        sweep.parse_spec({"base": {"rho": 0.9, "stability_radius": 0.9}, "grid": {"seed": [0]}})
    inputs, _ = sweep.resolve(new.base)
    assert not set(RENAMED_SETTINGS) & set(inputs) and inputs["stability_radius"] == 0.99
    with pytest.warns(DeprecationWarning):
        assert sweep.key_of(sweep.resolve({"tracker": "paper", "guard": "project", "rho": 0.99})[0]) \
            == sweep.key_of(inputs)
    # every renamed setting keeps its former name in the key (earlier sweeps resume)
    assert set(RENAMED_SETTINGS.values()) <= set(sweep._FORMER_NAME)
    assert all(sweep._FORMER_NAME[n] in sweep._KEYED_ALWAYS for n in RENAMED_SETTINGS.values())


def test_a_sweep_row_written_before_the_rename_reads_back_under_the_new_names(tmp_path):
    pytest.importorskip("pyarrow")
    inputs, _ = sweep.resolve({"tracker": "robust"})
    row = {"key": sweep.key_of(inputs), **inputs}
    before = {sweep._FORMER_NAME.get(k, k): v for k, v in row.items()}  # the columns as written before
    sweep.write_part(tmp_path, before)
    (got,) = sweep.read_rows(tmp_path).values()
    assert {k: got[k] for k in row} == row and not set(RENAMED_SETTINGS) & set(got)


def test_a_recording_made_before_the_rename_is_the_same_loop():
    settings = scenarios.TRACKERS["robust"].settings()
    stored = {sweep._FORMER_NAME.get(k, k): v for k, v in json.loads(json.dumps(settings)).items()}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a file is read silently: its writer cannot change it
        assert tracking._comparable(stored) == tracking._comparable(settings)


def test_no_output_writes_a_former_name(tmp_path, capsys):
    from resotrack.cli import main

    assert main(["trackers", "--json"]) == 0
    out = capsys.readouterr().out
    _no_former_name(out)
    assert '"stability_guard"' in out and '"sensor_guard_threshold"' in out
    js = tmp_path / "run.json"
    assert main(["simulate", "--tracker", "robust", "--duration", "0.2", "--quiet", "--json", str(js)]) == 0
    capsys.readouterr()
    text = js.read_text()
    _no_former_name(text)
    assert json.loads(text)["tracker"]["sensor_guard_threshold"] == 0.25
    _no_former_name(json.dumps(_core.tracker_presets()))
