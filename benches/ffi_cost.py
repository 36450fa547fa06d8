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
    subprocess.run(["gcc", "-std=c99", "-O2", "-g", "-I", str(FFI / "include"), str(FFI / "examples" / "track.c"),
                    str(SCALAR_TARGET / "release" / "libresotrack.a"), "-lm", "-lpthread", "-ldl", "-o", str(exe)],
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


def parse_callgrind(path: Path, exe: Path) -> tuple[Counter, int, set]:
    """Self Ir per instruction address of `exe` (other objects' under -1), total Ir,
    and the functions seen. Needs --dump-instr=yes --compress-pos=no --compress-strings=no."""
    per_addr: Counter = Counter()
    fns = set()
    ob = None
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
            fns.add(line[3:])
            continue
        if not line.startswith("0x"):
            continue
        parts = line.split()  # address, line, Ir
        if skip_next:
            skip_next = False
            if READ_FNS.search(cfn or ""):
                INCLUSIVE[cfn] += int(parts[-1])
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
    kinds: dict[str, Counter] = defaultdict(Counter)
    unknown = Counter()
    for addr, n in per_addr.items():
        mn = table.get(addr, ("?", ""))[0] if addr >= 0 else "?"
        width = "f32" if ("ss" in mn or "ps" in mn) and "sd" not in mn else "f64" if ("sd" in mn or "pd" in mn) else None
        for k, rx in FP_CLASSES.items():
            if rx.match(mn):
                kinds[width or "f64"][k] += n
                break
        else:
            if mn == "?":
                unknown["?"] += n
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
    a = ap.parse_args()
    for tool in ("cargo", "gcc", "valgrind", "objdump"):
        if shutil.which(tool) is None:
            raise SystemExit(f"needs {tool}")
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        exe = build(tmp)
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
            rows.append(r)
            print(json.dumps(r))
    res = {"assumptions": ASSUME, "seconds": a.seconds, "rows": rows}
    Path(a.out).write_text(json.dumps(res, indent=1) + "\n")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
