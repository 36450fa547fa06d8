"""The sweep's keys: they are ``resotrack simulate``'s input options (checked, not
promised), and a run's key (its hash) is stable: the keys of sweeps already written
stay, an input added later is left out at its default, and a sweep resumes."""

import argparse
import math

import pytest

from resotrack import cli, scenarios, sweep

OUTPUT_OPTIONS = {"help", "json", "npz", "record", "figures", "quiet"}
"""``simulate``'s options that choose what is written, not what is run."""
NOT_SWEPT_YET = {}
"""``simulate``'s inputs a sweep cannot set, each with the reason: a known gap, not a rule."""


def _simulate_actions():
    p = cli._parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return {a.dest: a for a in sub.choices["simulate"]._actions}


def test_the_sweep_keys_are_simulates_input_options():
    actions = _simulate_actions()
    stands_for = {dest: key for key, dests in sweep.CLI_OPTIONS.items() for dest in dests}
    keys = set(sweep.SIM_KEYS) | set(sweep.TRACKER_KEYS)
    unswept = [d for d in actions if d not in OUTPUT_OPTIONS and d not in NOT_SWEPT_YET
               and stands_for.get(d, d) not in keys]
    assert not unswept, (
        f"simulate's option(s) {unswept} are no sweep key: add each to sweep._defaults (its default read "
        "from where it lives), or to sweep.CLI_OPTIONS if it is a key under another name, or to "
        "OUTPUT_OPTIONS in this test if it only chooses an output (CONTRIBUTING.md, 'A CLI or sweep option')")
    stale = [d for d in NOT_SWEPT_YET if d not in actions or d in keys]
    assert not stale, f"{stale}: no longer a simulate option that is not swept; drop it from NOT_SWEPT_YET"
    no_option = [k for k in sweep.SIM_KEYS
                 if not set(sweep.CLI_OPTIONS.get(k, (k,))) <= set(actions)]
    assert not no_option, (
        f"sweep key(s) {no_option} have no simulate option of that name: add the option, or name the "
        "options the key stands for in sweep.CLI_OPTIONS")


def test_the_sweep_defaults_are_simulates():
    from resotrack.device import NOMINAL_DEVICE

    actions = _simulate_actions()
    d = sweep._defaults()
    for k in sweep.SIM_KEYS:
        if k in sweep.CLI_OPTIONS:
            continue
        cli_default = actions[k].default
        if k == "tracker":  # the CLI's None: the default tracker, refused with --no-adapt / --oracle
            cli_default = cli_default or scenarios.DEFAULT_TRACKER
        if k in NOMINAL_DEVICE.FIELDS and cli_default is None:  # the CLI's None: the device file's (the paper's)
            cli_default = getattr(NOMINAL_DEVICE, k)
        assert cli_default == d[k], f"{k}: simulate's default {cli_default!r}, the sweep's {d[k]!r}"
    assert d["mode"] == "adaptive" and not actions["no_adapt"].default and not actions["oracle"].default
    assert d["faults"] == actions["fault"].default == []


# Keys as the formula before this one gave them (every input, precision out at f64), before inputs were left out at their defaults
# automatically (2026-12-16): each must stay, or the sweeps written since stop resuming.
KNOWN_KEYS = [
    ({}, "de2f2611d894237795fe"),
    ({"precision": "f32", "tracker": "robust"}, "99e63d477b0ae6c03d3e"),
    # A device other than the paper's: its robust settings are derived from its half-width since
    # issue 21 (presets::for_device; before, only shifted to its resonance), so the run is another
    # run and its key moved on purpose (was 6196dbe438bbbe72926e): an old row must not be reused.
    # Again on 2026-12-16 (was 9250e1d2350fefa5186a): its RBS is the paper's share of its drive at
    # resonance (issue 22, presets::derive), 0.017 V here, not the absolute 0.02 V.
    ({"scenario": "thermal", "tracker": "robust", "seed": 0, "resonance": 72796.00245834558,
      "damping": 5.021954455945879e-06}, "21330029075a6e448ddf"),
    ({"tracker": "robust", "forgetting_factor": 0.9999, "omega_rate_limit": math.inf}, "eaa117925f4a5d00dfdb"),
    ({"mode": "oracle", "faults": ["dropout:10:1"], "noise_floor": 0.001}, "9ff8a716b7a93e2f52a6"),
    ({"tracker": "paper", "duration": 5.0, "prefilter_band": [72000.0, 73600.0], "precision": "f64"},
     "7a1e14f8cbca5b1745c3"),
]


@pytest.mark.parametrize("raw,key", KNOWN_KEYS)
def test_a_runs_key_is_the_one_written_before(raw, key):
    assert sweep.key_of(sweep.resolve(raw)[0]) == key


def test_an_input_added_later_is_out_of_the_key_at_its_default(monkeypatch):
    inputs, _ = sweep.resolve({"tracker": "robust", "seed": 3})
    before = sweep.key_of(inputs)
    defaults = sweep._defaults

    # A new simulate input (say a front-end delay, s) with its default 0: nothing else to edit.
    monkeypatch.setattr(sweep, "_defaults", lambda: {**defaults(), "delay": 0.0})
    assert sweep.key_of({**inputs, "delay": 0.0}) == before
    moved = sweep.key_of({**inputs, "delay": 1e-6})
    assert moved != before and moved == sweep.key_of({**inputs, "delay": 1e-6})
    # An input of the frozen set stays in the key at its default (earlier keys have it).
    assert "seed" in sweep._KEYED_ALWAYS
    assert sweep.key_of({**inputs, "seed": 0}) != sweep.key_of({**inputs, "seed": 3})


def test_a_tracker_setting_added_later_is_out_of_the_key_at_its_presets_value(monkeypatch):
    from resotrack.simulation import TrackerSettings

    inputs, _ = sweep.resolve({"tracker": "pll"})
    before = sweep.key_of(inputs)
    preset = TrackerSettings.preset

    class WithNewGain:  # the presets with one more setting, 2.0 in every preset
        def __init__(self, t):
            self.t = t

        def settings(self):
            return {**self.t.settings(), "new_gain": 2.0}

    monkeypatch.setattr(TrackerSettings, "preset", classmethod(lambda cls, n, dev=None: WithNewGain(preset(n, dev))))
    assert sweep.key_of({**inputs, "new_gain": 2.0}) == before
    assert sweep.key_of({**inputs, "new_gain": 3.0}) != before


def test_a_sweep_written_before_resumes_without_running(tmp_path):
    pytest.importorskip("pyarrow")
    out = tmp_path / "old"
    runs = [raw for raw, _ in KNOWN_KEYS]
    # Rows as an earlier sweep wrote them: under the known keys, without a precision column.
    for raw, key in KNOWN_KEYS:
        sweep.write_part(out, {"key": key, "seed": raw.get("seed", 0), "omega_err_peak": 0.01})
    res = sweep.run_sweep(runs, out, progress=False)  # nothing to run: no cluster is started
    assert res.ran == 0 and not res.failed
    assert sorted(r["key"] for r in res.rows) == sorted(k for _, k in KNOWN_KEYS)
    assert all(r["precision"] == "f64" for r in res.rows)  # read at its default
