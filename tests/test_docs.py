"""The Python package's docs name a rule, not today's value of it: the default tracker
is ``DEFAULT_TRACKER`` (the core's ``presets::DEFAULT``), what runs in float32 is what
``_core.runs_in_float32`` accepts. A doc that restates the value goes stale unnoticed
when the value changes (issue 27); this finds the usual ways of restating it."""

import re
import sys
from pathlib import Path

from resotrack import _core

PACKAGE = Path(__file__).resolve().parents[1] / "python" / "resotrack"


def _restatements():
    names = "|".join(re.escape(n) for n in _core.tracker_presets())
    patterns = [
        rf"DEFAULT_TRACKER`*\s*\(`*({names})`*\)",  # DEFAULT_TRACKER (``robust``)
        rf"`*({names})`*\s*\(the default\)",  # ``robust`` (the default)
        r"(float32|Tracker32)[^.]{0,120}(phase lock only|today the phase lock|the phase lock, for now)",
    ]
    for path in sorted(PACKAGE.glob("*.py")):
        flat = " ".join(path.read_text().split())
        for p in patterns:
            for m in re.finditer(p, flat):
                yield f"{path.name}: {m.group(0)!r}"


def test_the_docs_name_the_rule_not_todays_value():
    found = list(_restatements())
    assert not found, ("these docs restate a value a rule gives; name the rule instead (DEFAULT_TRACKER, "
                       f"runs_in_float32 / float32_trackers()): {found}")


def test_the_check_finds_a_restatement(tmp_path, monkeypatch):
    (tmp_path / "x.py").write_text('"""The default is DEFAULT_TRACKER (``robust``)."""\n')
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", tmp_path)
    assert len(list(_restatements())) == 1
