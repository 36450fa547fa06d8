"""The sweep engine on a real Dask LocalCluster (2 worker processes): the rows equal
the same runs made one by one with `resotrack simulate`, a re-run runs nothing new,
1 and 2 workers give the same Parquet content, a malformed spec is refused in one
line naming the key with nothing lost, and a worker killed mid-sweep loses no
finished row. Runs are 1-2 s of simulated time; nothing here depends on timing."""

import functools
import json
import math
import os
import sys

import pytest

pytest.importorskip("distributed")
pq = pytest.importorskip("pyarrow.parquet")

import dask  # noqa: E402

from resotrack import cli, sweep  # noqa: E402
from resotrack.device import Device  # noqa: E402
from resotrack.simulation import TrackerSettings  # noqa: E402

SPEC = """
[base]
duration = 1.5
tracker = "robust"

[grid]
seed = [0, 1]
resonance = [72788.728864, 72800.0]
"""


@pytest.fixture(scope="module")
def cluster2():
    with sweep.Cluster(workers=2) as c:
        yield c


@pytest.fixture(scope="module")
def grid_run(tmp_path_factory, cluster2):
    d = tmp_path_factory.mktemp("sweep")
    spec_path = d / "spec.toml"
    spec_path.write_text(SPEC)
    spec = sweep.load_spec(spec_path)
    runs = sweep.expand(spec)
    res = sweep.run_sweep(runs, d / "out", cluster=cluster2, progress=False)
    return d, runs, res


def _content(path):
    """results.parquet without the wall time, as comparable text (NaN included)."""
    t = pq.read_table(path)
    t = t.drop_columns(["wall_s"])
    return str(t.schema), json.dumps(t.to_pylist(), sort_keys=True)


def test_a_small_grid_gives_the_runs_of_simulate_one_by_one(grid_run, tmp_path):
    d, runs, res = grid_run
    assert len(runs) == 4 and res.ran == 4 and not res.failed
    table = pq.read_table(d / "out" / "results.parquet").to_pylist()
    assert [r["key"] for r in table] == sorted(r["key"] for r in table)
    by_input = {(r["seed"], r["resonance"]): r for r in table}
    for raw in runs:
        out = tmp_path / f"{raw['seed']}-{raw['resonance']}.json"
        rc = cli.main(["simulate", "--duration", str(raw["duration"]), "--seed", str(raw["seed"]),
                       "--resonance", repr(raw["resonance"]), "--tracker", "robust", "--quiet", "--json", str(out)])
        assert rc == 0
        js = json.loads(out.read_text())
        row = by_input[(raw["seed"], raw["resonance"])]
        metrics = [k for k in js if k in row and k not in sweep.SIM_KEYS and k not in ("wall_s", "notes")]
        assert {"u_peak", "eps_peak", "omega_err_peak", "omega_ref_final", "samples", "warnings"} <= set(metrics)
        for k in metrics:
            # a metric with no value is null in both: u_peak of a 1.5 s run (it counts from 4 s)
            assert js[k] == row[k], k
        assert js["u_peak"] is None and row["u_peak"] is None and row["omega_err_rms"] is None
        assert row["duration"] == 1.5 and row["damping"] == js["device"]["damping"]
        want = TrackerSettings.preset("robust", Device.paper(resonance=raw["resonance"])).prefilter_band  # the core's rule
        assert tuple(row["prefilter_band"]) == want


def test_a_rerun_runs_nothing_new(grid_run, cluster2):
    d, runs, res = grid_run
    before = _content(d / "out" / "results.parquet")
    again = sweep.run_sweep(runs, d / "out", cluster=cluster2, progress=False)
    assert again.ran == 0 and len(again.rows) == 4
    assert _content(d / "out" / "results.parquet") == before


def test_one_and_two_workers_give_the_same_parquet(grid_run, tmp_path):
    d, runs, res = grid_run
    with sweep.Cluster(workers=1) as c1:
        one = sweep.run_sweep(list(reversed(runs)), tmp_path / "one", cluster=c1, progress=False)
    assert one.ran == 4
    assert _content(tmp_path / "one" / "results.parquet") == _content(d / "out" / "results.parquet")


@pytest.mark.parametrize("body, names", [
    ('[grid]\nsed = [0, 1]\n', "sed: unknown key"),
    ('[base]\nseed = "zero"\n[grid]\nresonance = [72790.0]\n', "[base] seed: must be an integer"),
    ('[grid]\nseed = []\n', "[grid] seed: empty list"),
    ('[grid]\n', "[grid]: empty table"),
    ('[grid]\ndamping = [-1.0]\n', "damping: must be in"),
    ('[random]\ncount = 4\nresonance = { dist = "uniform", low = 1.0 }\n', "resonance.high: must be a finite"),
    ('[grid\nseed = [0]\n', "not valid TOML"),
    ('[base]\ntracker = "robust"\n[grid]\nphase_kp = [0.1, 0.2]\n', "phase_kp: the tracker 'robust' does not use it"),
    ('[base]\ntracker = "pll"\n[grid]\nforgetting_factor = [0.9999]\n',
     "forgetting_factor: the tracker 'pll' does not use it (lock='phase'"),
])
def test_a_malformed_spec_is_one_line_naming_the_key_and_loses_nothing(grid_run, body, names, capsys):
    d, _, _ = grid_run
    out = d / "out"
    before = {p.name: p.read_bytes() for p in [out / "results.parquet", *sorted((out / "parts").iterdir())]}
    bad = d / "bad.toml"
    bad.write_text(body)
    rc = cli.main(["sweep", str(bad), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("resotrack: error: ") and names in err[0], err
    after = {p.name: p.read_bytes() for p in [out / "results.parquet", *sorted((out / "parts").iterdir())]}
    assert after == before


def _dies_on(raw, keep_traces=False, *, kill_key):
    """The sweep's task, except that the run ``kill_key`` kills its worker process."""
    inputs, _ = sweep.resolve(raw)
    if sweep.key_of(inputs) == kill_key:
        os._exit(1)
    return sweep.run_one(raw, keep_traces)


def test_a_killed_worker_loses_no_finished_row_and_a_rerun_completes(tmp_path):
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    runs = [{"duration": 1.0, "seed": s} for s in range(6)]
    keys = sorted(sweep.key_of(sweep.resolve(r)[0]) for r in runs)
    victim = keys[-1]  # submitted last: alone on its worker when it kills it
    out = tmp_path / "out"
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        with sweep.Cluster(workers=2) as c:
            res = sweep.run_sweep(runs, out, cluster=c, progress=False,
                                  task=functools.partial(_dies_on, kill_key=victim))
    # The victim fails; a run queued behind it on the same worker (each worker
    # thread holds two, one waiting) may die with it, depending on the
    # scheduler's timing. What must hold whatever the timing: every run that
    # finished is on disk, every run that failed is reported, and a re-run
    # runs exactly the failed ones.
    assert victim in res.failed and "KilledWorker" in res.failed[victim]
    failed = sorted(res.failed)
    finished = [k for k in keys if k not in res.failed]
    assert len(failed) <= 2 and len(finished) + len(failed) == len(keys)
    done = sorted(p.stem for p in (out / "parts").glob("*.parquet"))
    assert done == finished
    assert [r["key"] for r in pq.read_table(out / "results.parquet").to_pylist()] == finished
    with sweep.Cluster(workers=2) as c:
        again = sweep.run_sweep(runs, out, cluster=c, progress=False)
    assert again.ran == len(failed) and not again.failed
    assert [r["key"] for r in pq.read_table(out / "results.parquet").to_pylist()] == keys


def test_random_samples_are_seeded_and_within_their_distribution():
    spec = sweep.parse_spec({"grid": {"seed": [0, 1]},
                             "random": {"count": 8, "random_seed": 3,
                                        "resonance": {"dist": "uniform", "low": 72790.0, "high": 72820.0},
                                        "damping": {"dist": "lognormal", "median": 5.9e-6, "sigma": 0.2}}})
    a, b = sweep.expand(spec), sweep.expand(spec)
    assert a == b and len(a) == 16
    assert all(72790.0 <= r["resonance"] <= 72820.0 and r["damping"] > 0 for r in a)
    assert spec.swept == ["seed", "damping", "resonance"] or set(spec.swept) == {"seed", "damping", "resonance"}


def test_tracker_fields_sweep_by_the_presets_names():
    inputs, cfg = sweep.resolve({"tracker": "robust", "drift_f": 3e-6, "omega_rate_limit": math.inf,
                                 "prefilter_band": [72100.0, 73500.0]})
    assert cfg.tracker.drift_f == 3e-6 and cfg.tracker.omega_rate_limit is None
    assert cfg.tracker.prefilter_band == (72100.0, 73500.0)
    assert inputs["drift_f"] == 3e-6
    with pytest.raises(ValueError, match="^drift_f"):
        sweep.resolve({"tracker": "robust", "drift_f": -1.0})


def test_a_tracker_key_the_tracker_does_not_use_is_refused_naming_both():
    for raw, key, tracker in (({"tracker": "robust", "phase_kp": 0.2}, "phase_kp", "robust"),
                              ({"tracker": "robust", "acquisition_amplitude": 0.2}, "acquisition_amplitude", "robust"),
                              ({"tracker": "pll", "drift_f": 3e-6}, "drift_f", "pll"),
                              ({"tracker": "paper", "stability_radius": 0.99}, "stability_radius", "paper")):
        with pytest.raises(ValueError, match=f"^{key}: the tracker '{tracker}' does not use it"):
            sweep.resolve(raw)
    # what the chosen settings make used is accepted: a projecting guard's radius, pll's gains
    projecting = sweep.resolve({"tracker": "paper", "stability_guard": "project", "stability_radius": 0.99})[1]
    assert projecting.tracker.stability_radius == 0.99
    assert sweep.resolve({"tracker": "pll", "phase_kp": 0.2})[1].tracker.phase_kp == 0.2
    assert sweep.unused_settings(sweep.resolve({"tracker": "hybrid"})[1].tracker.settings()).get("phase_kp") is None


def test_the_shipped_specs_use_only_keys_their_trackers_use():
    from pathlib import Path

    specs = sorted((Path(__file__).parents[1] / "benches").glob("*.toml"))
    assert specs
    for path in specs:
        for raw in sweep.expand(sweep.load_spec(path))[:2]:
            sweep.resolve(raw)  # raises, naming the key, if one is unused


def test_the_local_cluster_listens_on_the_loopback_interface_only(cluster2):
    info = cluster2.client.scheduler_info()
    addrs = [info["address"], *info["workers"]]
    assert len(info["workers"]) == 2
    assert all(a.startswith("tcp://127.0.0.1:") for a in addrs), addrs
    assert all(w["nthreads"] == 1 for w in info["workers"].values())


def test_the_workers_run_with_the_engines_quiet_settings(monkeypatch):
    """A worker process has the engine's intervals (not Dask's 20 ms tick and 100 ms memory
    monitor, no profiler) and Dask's worker environment but its malloc trim threshold."""
    # (a Dask nanny leaves its environment in this process: none left from an earlier cluster)
    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)
    want = {k: v for k, v in sweep.WORKER_CONFIG.items() if k != "distributed.scheduler.worker-saturation"}
    assert want["distributed.admin.tick.interval"] != dask.config.get("distributed.admin.tick.interval")

    def settings():
        import os

        import dask

        return {k: dask.config.get(k) for k in want}, {k: os.environ.get(k) for k in ("MALLOC_TRIM_THRESHOLD_",
                                                                                      "OMP_NUM_THREADS")}

    with sweep.Cluster(workers=1) as c:
        (cfg, env), = c.client.run(settings).values()
    assert cfg == want
    assert env == {"MALLOC_TRIM_THRESHOLD_": None, "OMP_NUM_THREADS": "1"}


def test_the_command_prints_the_summary_and_draws_the_figures(grid_run, capsys):
    d, _, _ = grid_run
    rc = cli.main(["sweep", str(d / "spec.toml"), "--out", str(d / "out"), "--quiet"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "4 of 4 runs" in out and "(0 run now, 4 present" in out and "| robust | 4 | " in out
    assert (d / "out" / "figures" / "histograms.png").exists()
    assert (d / "out" / "figures" / "vs-resonance.png").exists() and (d / "out" / "figures" / "vs-seed.png").exists()
    assert json.loads((d / "out" / "summary.json").read_text())["robust"]["runs"] == 4


def _openssl_certs(d):
    """A CA and a certificate it signed for 127.0.0.1 (PEM files in d)."""
    import shutil
    import subprocess

    if shutil.which("openssl") is None:
        pytest.skip("openssl not found")
    run = functools.partial(subprocess.run, check=True, capture_output=True, cwd=d)
    run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem",
         "-days", "2", "-subj", "/CN=resotrack test CA"])
    run(["openssl", "req", "-newkey", "rsa:2048", "-nodes", "-keyout", "key.pem", "-out", "req.csr",
         "-subj", "/CN=127.0.0.1"])
    (d / "ext.cnf").write_text("subjectAltName = IP:127.0.0.1\n")
    run(["openssl", "x509", "-req", "-in", "req.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
         "-out", "cert.pem", "-days", "2", "-extfile", "ext.cnf"])


def test_a_tls_scheduler_is_used_with_the_security_file_and_refused_without(tmp_path):
    from distributed import LocalCluster
    from distributed.security import Security

    _openssl_certs(tmp_path)
    pem = {k: str(tmp_path / v) for k, v in (("ca", "ca.pem"), ("cert", "cert.pem"), ("key", "key.pem"))}
    sec = Security(tls_ca_file=pem["ca"], tls_scheduler_cert=pem["cert"], tls_scheduler_key=pem["key"],
                   tls_worker_cert=pem["cert"], tls_worker_key=pem["key"], tls_client_cert=pem["cert"],
                   tls_client_key=pem["key"], require_encryption=True)
    (tmp_path / "tls.toml").write_text('ca_file = "ca.pem"\ncert = "cert.pem"\nkey = "key.pem"\n')
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, protocol="tls", host="127.0.0.1",
                      security=sec, dashboard_address="127.0.0.1:0") as lc:
        addr = lc.scheduler_address
        assert addr.startswith("tls://127.0.0.1:")
        with pytest.raises(sweep.SpecError, match="needs --security"):
            sweep.Cluster(scheduler=addr)
        with sweep.Cluster(scheduler=addr, security=tmp_path / "tls.toml") as c:
            res = sweep.run_sweep([{"duration": 0.5}], tmp_path / "out", cluster=c, progress=False)
    assert res.ran == 1 and res.rows[0]["samples"] == 31250


def test_precision_is_a_sweep_key_and_the_default_keeps_old_keys():
    import hashlib

    inputs, cfg = sweep.resolve({"tracker": "robust", "precision": "f32"})
    assert cfg.precision == "f32" and inputs["precision"] == "f32"
    base, cfg64 = sweep.resolve({"tracker": "robust"})
    assert cfg64.precision == "f64" and base["precision"] == "f64"
    assert sweep.key_of(inputs) != sweep.key_of(base)
    # The default is left out of the hash: a run's key is what it was before the key existed.
    # every later key is at its default; a renamed setting is keyed by its former name
    old = {sweep._FORMER_NAME.get(k, k): v for k, v in base.items()
           if sweep._FORMER_NAME.get(k, k) in sweep._KEYED_ALWAYS}
    text = json.dumps({"format": sweep.FORMAT, **old}, sort_keys=True, separators=(",", ":"))
    assert sweep.key_of(base) == hashlib.sha256(text.encode()).hexdigest()[:20]
    for bad, needle in (({"precision": "f16"}, "^precision"), ({"tracker": "hybrid", "precision": "f32"}, "^precision")):
        with pytest.raises(ValueError, match=needle):
            sweep.resolve(bad)
    with pytest.raises(sweep.SpecError, match="precision: must be a string"):
        sweep.parse_spec({"base": {"precision": 32}})


def test_a_row_written_before_precision_existed_reads_as_f64(tmp_path):
    out = tmp_path / "old"
    sweep.write_part(out, {"key": "abc", "seed": 0, "omega_err_peak": 0.1})
    rows = sweep.read_rows(out)
    assert rows["abc"]["precision"] == "f64" and rows["abc"]["seed"] == 0
