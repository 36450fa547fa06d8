"""The tracker's cost on a drive card, measured through the C ABI.

    python benches/ffi_cost.py [--seconds 2] [--out benches/results/ffi_cost.json]

Builds the static library (cargo build --release -p resotrack-ffi) and the C
example examples/track.c, records a closed-loop run per preset with
``simulate(..., record=...)``, and replays it under ``valgrind --tool=callgrind``
collecting only inside ``resotrack_tracker_step`` / ``resotrack_tracker32_step``
(and what they call). With ``--dump-instr=yes`` every executed x86-64 instruction's
count is known; joined with ``objdump -d`` it gives, per sample:

* Ir: instructions executed (all kinds);
* the floating-point operations by kind, dynamically counted (scalar SSE: the
  build has no FMA): add/sub, mul, div, sqrt, and the rest (compares, conversions,
  min/max, moves between registers are counted as "other FP");
* calls into libm's transcendental functions (atan2f, sin, cos, log ...: each a
  few dozen FP operations, already inside the counts above).

From those counts a Cortex-M4F estimate (168 MHz, 62.5 kHz: 2,688 cycles per
sample), under the assumptions written in ASSUME below.

The per-sample distribution is measured too, not added up: the harness
``benches/ffi_cost_samples.c`` replays the same recording with callgrind's client
requests (``CALLGRIND_TOGGLE_COLLECT`` around each step of two read-out periods,
``CALLGRIND_DUMP_STATS`` after it), so each sample's instructions are a dump of
their own and get the same Cortex-M4F estimate. Per preset and precision the JSON
has ``typical_sample_cycles`` (the median), ``worst_sample_cycles`` (the largest,
with its sample), percentiles, a histogram and the samples around each read-out,
for two read-out periods during the reference's ramp and two after it; the figure
(``--figure``, default benches/results/ffi_cost.png) draws the histograms, one
panel per preset/precision, with the 1,500-cycle aim and the 2,688-cycle budget.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import tempfile
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from resotrack import _core
from resotrack.plant import NOMINAL, OMEGA_R_NOMINAL, TS
from resotrack.simulation import SimConfig, TrackerSettings, simulate
from resotrack.thermal import through

ROOT = Path(__file__).resolve().parents[1]
FFI = ROOT / "crates" / "resotrack-ffi"
BUDGET = 2688  # cycles per sample: 168 MHz / 62.5 kHz
AIM = 1500  # the most cycles any float32 sample may take (issue 26: 56 % of the budget)
PERIOD = 625  # samples per read-out of the presets measured (10 ms at 62.5 kHz)
HARNESS = ROOT / "benches" / "ffi_cost_samples.c"

# Cortex-M4F cycle assumptions (ARMv7E-M with FPv4-SP, single precision only):
ASSUME = {
    # float32 in hardware: VADD/VSUB/VMUL 1 cycle, VFMA/VMLA 1 issue (the issue's
    # "single-cycle multiply-add"; the ARM TRM gives 3 for a dependent chain),
    # VDIV/VSQRT 14 cycles.
    "f32_add": 1, "f32_mul": 1, "f32_div": 14, "f32_sqrt": 14, "f32_other": 1,
    # float64 in software (compiler-rt/libgcc __aeabi_d*: unpack, integer
    # arithmetic, normalise, round; figures of optimised Thumb-2 soft-float, within
    # the "tens of cycles" of the issue): add 60, mul 60, div 150, sqrt 250, compare
    # or convert 25.
    "f64_add": 60, "f64_mul": 60, "f64_div": 150, "f64_sqrt": 250, "f64_other": 25,
    # Register moves, negation and abs: 1 cycle (VMOV/VNEG/VABS), 2 for a double
    # (a pair of core registers); packed arithmetic (if any) as two additions.
    "f32_move": 1, "f64_move": 2,
    # Everything else (integer, load/store, branch, call): one Thumb-2 instruction
    # per x86-64 instruction at 1.3 cycles on average (loads 2, taken branches 2-4,
    # most ALU 1; no cache, zero-wait-state flash through the ART accelerator).
    "int_cycles_per_instr": 1.3,
}

FP_CLASSES = {
    "add": re.compile(r"^v?(add|sub)s[sd]$"),
    "mul": re.compile(r"^v?muls[sd]$"),
    "div": re.compile(r"^v?divs[sd]$"),
    "sqrt": re.compile(r"^v?sqrts[sd]$"),
    "fma": re.compile(r"^vf(n)?m(add|sub)\d+s[sd]$"),
    # arithmetic on packed registers (absent from the scalar build; counted to show it)
    "packed_arith": re.compile(r"^v?(add|sub|mul|div|sqrt|min|max)p[sd]$"),
    # register moves and sign/abs masks on whole registers (movaps, xorps, andps, unpcklpd ...)
    "move": re.compile(r"^v?\w+p[sd]$|^v?movs[sd]$"),
    "other": re.compile(r"^v?(u?comis[sd]|cmp\w*s[sd]|cvt\w+|min|max)(s[sd])?$|^v?(min|max|round)s[sd]$"),
}


# The library is built without LLVM's auto-vectorisation (a target dir of its own),
# so that every floating-point operation is one scalar SSE instruction, as on a
# Cortex-M4F (no SIMD floating point): the counts are then operation counts.
SCALAR_TARGET = ROOT / "target" / "scalar-cost"
SCALAR_FLAGS = "-C no-vectorize-loops -C no-vectorize-slp"


def build(tmp: Path) -> Path:
    env = dict(os.environ, CARGO_TARGET_DIR=str(SCALAR_TARGET), RUSTFLAGS=SCALAR_FLAGS)
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "resotrack-ffi"], cwd=ROOT, check=True, env=env)
    exe = tmp / "track"
    for src, out in ((FFI / "examples" / "track.c", exe), (HARNESS, tmp / "samples")):
        subprocess.run(["gcc", "-std=c99", "-O2", "-g", "-I", str(FFI / "include"), str(src),
                        str(SCALAR_TARGET / "release" / "libresotrack.a"), "-lm", "-lpthread", "-ldl", "-o", str(out)],
                       check=True)
    return exe


def record(tmp: Path, name: str, seconds: float) -> tuple[Path, Path]:
    """The recording of `seconds` (> the 4 s ramp) and its first half, as raw files."""
    d = tmp / name
    d.mkdir()
    cfg = SimConfig(profile=through([32.0, 33.0], start_hold_s=0.5), tracker=TrackerSettings.preset(name),
                    seed=3, duration_s=seconds)
    simulate(cfg, progress=False, record=d / "rec.npz")
    with np.load(d / "rec.npz") as z:
        u, x = np.asarray(z["u"], "<f8"), np.asarray(z["x"], "<f8")
    half = d / "half"
    half.mkdir()
    for where, n in ((d, len(u)), (half, len(u) // 2)):
        u[:n].tofile(where / "u.bin")
        x[:n].tofile(where / "x.bin")
        np.asarray(NOMINAL.theta(), "<f8").tofile(where / "theta.bin")
    return d, half


def mnemonics(exe: Path) -> dict[int, tuple[str, str]]:
    """Address -> (mnemonic, operands) of every instruction in the executable."""
    out = subprocess.run(["objdump", "-d", "--no-show-raw-insn", str(exe)], capture_output=True, text=True,
                         check=True).stdout
    table = {}
    for line in out.splitlines():
        m = re.match(r"^\s*([0-9a-f]+):\s+(\S+)\s*(.*)$", line)
        if m:
            table[int(m.group(1), 16)] = (m.group(2), m.group(3))
    return table


# The read-out's cold functions (not inlined): their inclusive cost is the extra
# cost of a read-out sample, the worst case of the per-sample time.
READ_FNS = re.compile(r"Tracker32::read$|Lock32::read$|Readout::read$|Tracker::finish::\{\{closure\}\}$")
INCLUSIVE: Counter = Counter()


def parse_callgrind(path: Path, exe: Path, harness: str | None = None) -> tuple[Counter, int, set]:
    """Self Ir per instruction address of `exe` (other objects' under -1), total Ir,
    and the functions seen; the self cost of the function `harness` (the caller's
    loop around the step) left out. Needs --dump-instr=yes --compress-pos=no
    --compress-strings=no."""
    per_addr: Counter = Counter()
    fns = set()
    ob = None
    fn = None
    cfn = None
    skip_next = False
    for line in path.read_text().splitlines():
        if line.startswith("ob="):
            ob = line[3:]
            continue
        if line.startswith("cfn="):
            cfn = line[4:]
            continue
        if line.startswith("calls="):
            skip_next = True  # the next cost line is the call's inclusive cost
            continue
        if line.startswith("fn="):
            fn = line[3:]
            fns.add(fn)
            continue
        if not line.startswith("0x"):
            continue
        parts = line.split()  # address, line, Ir
        if skip_next:
            skip_next = False
            if READ_FNS.search(cfn or ""):
                INCLUSIVE[cfn] += int(parts[-1])
            continue
        if fn == harness:
            continue
        addr = int(parts[0], 16) if ob == str(exe) else -1
        per_addr[addr] += int(parts[-1])
    return per_addr, sum(per_addr.values()), fns


def measure(exe: Path, d: Path, name: str, f32: bool) -> dict:
    fn = "resotrack_tracker32_step" if f32 else "resotrack_tracker_step"
    out = d / f"callgrind.{'f32' if f32 else 'f64'}.out"
    args = [str(exe), name, str(d / "u.bin"), str(d / "x.bin"), str(d / "theta.bin"), repr(TS),
            repr(OMEGA_R_NOMINAL), repr(_core.BENCH_DEFAULTS["amplitude"]), repr(_core.BENCH_DEFAULTS["ramp_s"])]
    if f32:
        args.append("--f32")
    p = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", f"--toggle-collect={fn}",
                        "--dump-instr=yes", "--compress-pos=no", "--compress-strings=no", *args],
                       capture_output=True, text=True, check=True)
    samples = int([ln for ln in p.stdout.splitlines() if ln.startswith("final")][0].split()[5])
    state = [ln for ln in p.stdout.splitlines() if ln.startswith("state")][0].split()
    state = {"bytes": int(state[1 + 5 * f32]), "used": int(state[4 + 5 * f32].rstrip("),"))}
    INCLUSIVE.clear()
    per_addr, total, fns = parse_callgrind(out, exe)
    readouts = samples // 625
    read_ir = sum(INCLUSIVE.values()) / max(readouts, 1)
    table = mnemonics(exe)
    kinds = classify(per_addr, table)
    unknown = Counter({"?": sum(n for addr, n in per_addr.items() if table.get(addr, ("?",))[0] == "?")})
    per = {w: {k: v / samples for k, v in c.items()} for w, c in kinds.items()}
    fp_total = sum(sum(c.values()) for c in kinds.values())
    ir = total / samples
    cyc = cycles(ir, per)
    libm_calls = sorted(f for f in fns if re.search(r"libm|sin|cos|atan|tan|log|exp|hypot|sqrt", f))
    return {
        "preset": name, "precision": "f32" if f32 else "f64", "samples": samples, "state": state,
        "ir_per_sample": round(ir, 1), "fp_per_sample": {w: {k: round(v, 2) for k, v in c.items()} for w, c in per.items()},
        "m4f_cycles_per_sample": round(cyc), "budget": BUDGET, "share_of_budget": round(cyc / BUDGET, 3),
        "readout_extra_ir": round(read_ir, 1), "readout_fns": sorted(INCLUSIVE),
        "functions_called": libm_calls, "unmapped_ir": unknown.get("?", 0),
        "_raw": {"samples": samples, "ir": total, "kinds": {w: dict(c) for w, c in kinds.items()}},
    }


def classify(per_addr: Counter, table: dict) -> dict[str, Counter]:
    """FP operations by width and kind (FP_CLASSES) of per-address Ir counts."""
    kinds: dict[str, Counter] = defaultdict(Counter)
    for addr, n in per_addr.items():
        mn = table.get(addr, ("?", ""))[0] if addr >= 0 else "?"
        width = "f32" if ("ss" in mn or "ps" in mn) and "sd" not in mn else "f64" if ("sd" in mn or "pd" in mn) else None
        for k, rx in FP_CLASSES.items():
            if rx.match(mn):
                kinds[width or "f64"][k] += n
                break
    return kinds


def per_sample(samples_exe: Path, table: dict, d: Path, name: str, f32: bool, first: int, count: int) -> dict:
    """Each of samples first .. first+count-1 measured alone (one callgrind dump each,
    benches/ffi_cost_samples.c): its Ir and Cortex-M4F estimate; the read-outs among them."""
    out = d / f"samples.{'f32' if f32 else 'f64'}.{first}" / "cg.out"
    out.parent.mkdir()
    args = [str(samples_exe), name, str(d / "u.bin"), str(d / "x.bin"), str(d / "theta.bin"), repr(TS),
            repr(OMEGA_R_NOMINAL), repr(_core.BENCH_DEFAULTS["amplitude"]), repr(_core.BENCH_DEFAULTS["ramp_s"]),
            str(first), str(count)] + (["--f32"] if f32 else [])
    p = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", "--collect-atstart=no",
                        "--dump-instr=yes", "--compress-pos=no", "--compress-strings=no", *args],
                       capture_output=True, text=True, check=True)
    readouts = [int(ln.split()[1]) for ln in p.stdout.splitlines() if ln.startswith("readout")]
    irs, cyc = [], []
    for k in range(1, count + 1):
        per_addr, total, _ = parse_callgrind(out.parent / f"cg.out.{k}", samples_exe, harness="main")
        kinds = classify(per_addr, table)
        irs.append(total)
        cyc.append(cycles(total, {w: dict(c) for w, c in kinds.items()}))
    INCLUSIVE.clear()
    cyc = np.array(cyc)
    worst = int(np.argmax(cyc))
    edges = np.arange(0, max(BUDGET, cyc.max()) + 50, 50)
    counts, _ = np.histogram(cyc, bins=edges)
    around = {str(t): [round(float(c)) for c in cyc[max(t - first - 15, 0):t - first + 3]] for t in readouts}
    return {
        "first_sample": first, "samples": count, "readout_samples": readouts,
        "typical_sample_cycles": round(float(np.median(cyc))),
        "worst_sample_cycles": round(float(cyc[worst])), "worst_sample": first + worst,
        "worst_sample_ir": irs[worst], "worst_is_readout": first + worst in readouts,
        "samples_over_aim": int(np.sum(cyc > AIM)), "samples_over_budget": int(np.sum(cyc > BUDGET)),
        "cycles_percentiles": {q: round(float(np.percentile(cyc, int(q)))) for q in ("50", "90", "99", "100")},
        "histogram": {"bin_cycles": 50, "counts": [int(c) for c in counts]},
        "around_readouts": {"from": -15, "to": 2, "cycles": around},
        "_cycles": cyc,
    }


def figure(rows: list[dict], path: Path) -> None:
    """Histograms of per-sample estimated cycles, one panel per preset/precision."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(rows), 1, figsize=(7, 1.9 * len(rows)), sharex=False)
    for ax, r in zip(np.atleast_1d(axes), rows):
        for w, colour in (("ramp", "tab:orange"), ("steady", "tab:blue")):
            ps = r["per_sample"][w]
            ax.hist(ps["_cycles"], bins=np.arange(0, max(BUDGET, ps["_cycles"].max()) + 50, 50), color=colour,
                    alpha=0.6, label=f"{w}: median {ps['typical_sample_cycles']}, worst {ps['worst_sample_cycles']}")
        ax.axvline(AIM, color="k", ls="--", lw=1)
        ax.axvline(BUDGET, color="r", lw=1)
        ax.set_yscale("log")
        ax.set_title(f"{r['preset']} {r['precision']}", fontsize=9, loc="left")
        ax.legend(fontsize=7, loc="upper right")
        ax.set_ylabel("samples")
        if r["precision"] == "f64" and r["preset"] != "pll":
            ax.set_xscale("log")
    np.atleast_1d(axes)[-1].set_xlabel("estimated Cortex-M4F cycles per sample (dashed: 1,500 aim; red: 2,688 budget)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def cycles(ir: float, per: dict) -> float:
    """The Cortex-M4F estimate from per-sample Ir and FP counts (ASSUME)."""
    cyc, fp = 0.0, 0.0
    for w, c in per.items():
        add = c.get("add", 0) + c.get("fma", 0)
        mul = c.get("mul", 0) + c.get("fma", 0)
        cyc += add * ASSUME[f"{w}_add"] + mul * ASSUME[f"{w}_mul"] + c.get("div", 0) * ASSUME[f"{w}_div"]
        cyc += c.get("sqrt", 0) * ASSUME[f"{w}_sqrt"] + c.get("other", 0) * ASSUME[f"{w}_other"]
        cyc += c.get("move", 0) * ASSUME[f"{w}_move"] + c.get("packed_arith", 0) * 2 * ASSUME[f"{w}_add"]
        fp += sum(c.values())
    return cyc + (ir - fp) * ASSUME["int_cycles_per_instr"]


def steady(full: dict, half: dict) -> dict:
    """Per-sample cost of the second half of the recording alone (after the ramp)."""
    a, b = full["_raw"], half["_raw"]
    n = a["samples"] - b["samples"]
    per = {w: {k: (v - b["kinds"].get(w, {}).get(k, 0)) / n for k, v in c.items()} for w, c in a["kinds"].items()}
    ir = (a["ir"] - b["ir"]) / n
    cyc = cycles(ir, per)
    return {"ir_per_sample": round(ir, 1), "fp_per_sample": {w: {k: round(v, 2) for k, v in c.items()} for w, c in per.items()},
            "m4f_cycles_per_sample": round(cyc), "share_of_budget": round(cyc / BUDGET, 3)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=8.0, help="recording length, s (> 2 x the 4 s ramp)")
    ap.add_argument("--out", default=str(ROOT / "benches" / "results" / "ffi_cost.json"))
    ap.add_argument("--figure", default=str(ROOT / "benches" / "results" / "ffi_cost.png"))
    a = ap.parse_args()
    for tool in ("cargo", "gcc", "valgrind", "objdump"):
        if shutil.which(tool) is None:
            raise SystemExit(f"needs {tool}")
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        exe = build(tmp)
        table = mnemonics(tmp / "samples")
        # Two read-out periods in the ramp (from a quarter of the recording: 2 s of
        # 8 s) and two after it (from three quarters: 6 s), each sample measured alone.
        n = int(round(a.seconds / TS))
        windows = {"ramp": n // 4 // PERIOD * PERIOD, "steady": 3 * n // 4 // PERIOD * PERIOD}
        rows = []
        recs = {}
        for name, f32 in (("robust", False), ("robust", True), ("hybrid", False), ("pll", False), ("pll", True)):
            if name not in recs:
                recs[name] = record(tmp, name, a.seconds)
            d, half = recs[name]
            full, first = measure(exe, d, name, f32), measure(exe, half, name, f32)
            r = {k: v for k, v in first.items() if k != "_raw"}
            r["window"] = f"first {a.seconds / 2:g} s (the reference's 4 s ramp)"
            r["steady"] = dict(steady(full, first), window=f"{a.seconds / 2:g}-{a.seconds:g} s (after the ramp)")
            r["per_sample"] = {w: dict(per_sample(tmp / "samples", table, d, name, f32, at, 2 * PERIOD),
                                       window=f"samples {at}-{at + 2 * PERIOD - 1} ({at * TS:g} s on)")
                               for w, at in windows.items()}
            ps = r["per_sample"]
            r["typical_sample_cycles"] = ps["steady"]["typical_sample_cycles"]
            r["worst_sample_cycles"] = max(ps[w]["worst_sample_cycles"] for w in ps)
            rows.append(r)
            print(json.dumps({k: v for k, v in r.items() if k != "per_sample"}))
            print({w: {k: v for k, v in p.items() if k in ("typical_sample_cycles", "worst_sample_cycles", "worst_sample",
                                                             "worst_is_readout", "samples_over_aim")}
                   for w, p in ps.items()})
        figure(rows, Path(a.figure))
        print(f"wrote {a.figure}")
    for r in rows:
        for p in r["per_sample"].values():
            p.pop("_cycles")
    res = {"assumptions": ASSUME, "seconds": a.seconds, "aim_cycles": AIM, "rows": rows}
    Path(a.out).write_text(json.dumps(res, indent=1) + "\n")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
