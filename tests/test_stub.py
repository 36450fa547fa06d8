"""The type stub ``python/resotrack/_core.pyi`` against the module it describes: its
names, Literals, TypedDicts and signatures are checked here against ``resotrack._core``,
so the stub cannot go stale unnoticed. The stub is written by hand (PyO3 generates
none): when a test here fails, edit the stub as the message says."""

import ast
import inspect
from pathlib import Path

import pytest

from resotrack import _core
from resotrack.noise import NoiseModel

STUB = Path(__file__).resolve().parents[1] / "python" / "resotrack" / "_core.pyi"
FIX = "edit python/resotrack/_core.pyi to match resotrack._core (CONTRIBUTING.md, 'Generated and hand-kept files')"
TREE = ast.parse(STUB.read_text())


def _assigned(name):
    for node in TREE.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == name for t in node.targets):
            return node.value
    raise AssertionError(f"{name}: not in the stub; {FIX}")


def _literal(name):
    """The values of ``name = Literal[...]`` in the stub."""
    v = _assigned(name)
    assert isinstance(v, ast.Subscript) and getattr(v.value, "id", None) == "Literal", name
    elts = v.slice.elts if isinstance(v.slice, ast.Tuple) else [v.slice]
    return [ast.literal_eval(e) for e in elts]


def _class(name):
    for node in TREE.body:
        if isinstance(node, ast.ClassDef) and node.name == name:
            return node
    raise AssertionError(f"{name}: no class in the stub; {FIX}")


def _fields(name):
    """{field: annotation node} of a TypedDict of the stub."""
    return {n.target.id: n.annotation for n in _class(name).body if isinstance(n, ast.AnnAssign)}


def test_the_preset_names_are_the_cores():
    assert _literal("PresetName") == list(_core.tracker_presets()), f"PresetName; {FIX}"
    assert _core.DEFAULT_TRACKER in _literal("PresetName")


def test_the_tracker_fields_are_the_settings_the_core_accepts():
    fields = _fields("TrackerDict")
    assert list(fields) == ["name", *_core.TRACKER_FIELDS], f"TrackerDict; {FIX}"
    # ... and the core refuses any other key, naming the ones it knows.
    with pytest.raises(ValueError, match=r"^not_a_setting: unknown tracker setting \(known: (.*)\)") as e:
        _core.normalize_tracker({"not_a_setting": 1})
    known = e.value.args[0].split("(known: ")[1].rstrip(")").split(", ")
    assert sorted(known) == sorted(fields), f"TrackerDict; {FIX}"


def test_the_literal_fields_hold_every_presets_value():
    for field, ann in _fields("TrackerDict").items():
        lits = [n for n in ast.walk(ann) if isinstance(n, ast.Subscript) and getattr(n.value, "id", None) == "Literal"]
        if not lits:
            continue
        allowed = {ast.literal_eval(e) for e in lits[0].slice.elts}
        optional = "None" in ast.unparse(ann)
        for name, p in _core.tracker_presets().items():
            v = p[field]
            assert v in allowed or (v is None and optional), f"{name}.{field} = {v!r} not in the stub's {allowed}; {FIX}"


def test_the_enumerations_are_the_cores():
    assert _literal("FaultKind") == list(_core.FAULT_KINDS), f"FaultKind; {FIX}"
    assert _literal("Precision") == list(_core.PRECISIONS), f"Precision; {FIX}"
    assert list(_fields("BenchDefaults")) == list(_core.BENCH_DEFAULTS), f"BenchDefaults; {FIX}"
    assert list(_fields("PresetConstants")) == list(_core.PRESET_CONSTANTS), f"PresetConstants; {FIX}"
    assert list(_fields("PlantDict")) == list(_core.PAPER_PLANT), f"PlantDict; {FIX}"
    assert list(_fields("NoiseDict")) == list(NoiseModel().core_args(_core.TS)), f"NoiseDict; {FIX}"
    k = _core.Controller([1.0], [1.0])
    with pytest.raises(ValueError, match=r"^zz: unknown bench setting \(known: ") as e:
        _core.ClosedLoop(bench={"zz": 1}, plant={}, controller=k, noise={}, tracker={}, theta0=[0.0] * 6,
                         omega_start=1.0, seed=0)
    known = e.value.args[0].split("(known: ")[1].rstrip(")").split(", ")
    assert list(_fields("BenchDict")) == known == _core.BENCH_KEYS, f"BenchDict; {FIX}"


def test_the_bench_keys_are_the_cores_one_list(monkeypatch):
    """The bench's inputs are named once (core closed_loop.rs BENCH_KEYS): ClosedLoop takes
    exactly them (above), every bench default is one, and build_loop fills exactly them,
    each SimConfig field of that name read as it is."""
    from resotrack import simulation

    assert set(_core.BENCH_DEFAULTS) <= set(_core.BENCH_KEYS)
    assert len(set(_core.BENCH_KEYS)) == len(_core.BENCH_KEYS)
    seen = {}
    real = _core.ClosedLoop

    def spy(**kw):
        seen.update(kw["bench"])
        return real(**kw)

    monkeypatch.setattr(simulation._core, "ClosedLoop", spy)
    cfg = simulation.SimConfig(duration_s=0.1, u_limit=7.5, peaks_from_s=0.05)
    simulation.build_loop(cfg)
    assert list(seen) == _core.BENCH_KEYS
    assert seen["u_limit"] == 7.5 and seen["peaks_from_s"] == 0.05 and seen["ts"] == _core.TS
    assert seen["omega_nominal"] == cfg.device.resonance and seen["mode"] == cfg.mode


def _stub_signatures():
    """{qualified name: (ast arguments, takes self)} of the stub's functions and methods
    (the first of an overload)."""
    out = {}
    for node in TREE.body:
        if isinstance(node, ast.FunctionDef):
            out.setdefault(node.name, (node.args, False))
        elif isinstance(node, ast.ClassDef):
            for m in node.body:
                decorators = {getattr(d, "id", None) for d in getattr(m, "decorator_list", ())}
                if isinstance(m, ast.FunctionDef) and "property" not in decorators:
                    out.setdefault(f"{node.name}.{m.name}", (m.args, "staticmethod" not in decorators))
    return out


def _params(args, drop_self):
    pos = args.posonlyargs + args.args
    defaults = [None] * (len(pos) - len(args.defaults)) + list(args.defaults)
    out = [(a.arg, "positional", d) for a, d in zip(pos, defaults)]
    out += [(a.arg, "keyword", d) for a, d in zip(args.kwonlyargs, args.kw_defaults)]
    return out[1:] if drop_self else out


def test_the_signatures_are_the_cores():
    checked, wrong = 0, []
    for qual, (args, bound) in _stub_signatures().items():
        cls, _, meth = qual.rpartition(".")
        obj = getattr(_core, cls or meth)
        if cls:
            obj = obj if meth == "__init__" else getattr(obj, meth, None)
        if obj is None or (meth.startswith("__") and meth != "__init__"):
            continue
        try:
            sig = inspect.signature(obj)
        except (TypeError, ValueError):
            continue  # no text signature (e.g. a protocol method)
        stub = _params(args, drop_self=bound)
        real = [(p.name, "keyword" if p.kind is p.KEYWORD_ONLY else "positional", p.default)
                for p in sig.parameters.values() if p.name != "self"]
        checked += 1
        if [n for n, _, _ in stub] != [n for n, _, _ in real]:
            wrong.append(f"{qual}: parameters {[n for n, _, _ in stub]}, the core's {[n for n, _, _ in real]}")
            continue
        for (n, kind, d), (_, rkind, rd) in zip(stub, real):
            if kind != rkind:
                wrong.append(f"{qual}({n}): {kind} in the stub, {rkind} in the core")
            elif d is None and rd is not inspect.Parameter.empty:
                wrong.append(f"{qual}({n}): no default in the stub, the core's {rd!r}")
            elif d is not None and not (isinstance(d, ast.Constant) and d.value is Ellipsis) \
                    and ast.literal_eval(d) != rd:
                wrong.append(f"{qual}({n}): default {ast.unparse(d)} in the stub, the core's {rd!r}")
    assert checked >= 10  # the stub's classes and functions were found
    assert not wrong, f"{FIX}: " + "; ".join(wrong)
