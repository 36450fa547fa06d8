"""The bench's drifts (issue 23, docs/drifts.md): the front-end delay and feedthrough against
their closed forms, the drifting damping and gain against the device's law, the phase loop's
lock point against the predicted one, and bad drifts refused in one line."""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from resotrack import cli, thermal
from resotrack.device import NOMINAL_DEVICE, Device
from resotrack.noise import NoiseModel
from resotrack.oracle import model_resonance
from resotrack.plant import TS
from resotrack.simulation import SimConfig, TrackerSettings, build_loop, simulate

OMEGA = NOMINAL_DEVICE.resonance
SIGMA = NOMINAL_DEVICE.half_width


def _phase_at_resonance(device, seconds=8.0, window=0.5):
    """The bench's measured phase of x/u at the true resonance (oracle loop, no noise): a lock-in
    of u(t) and x(t) at omega_r over the run's last ``window`` s (X/U is G(e^{j omega Ts}))."""
    cfg = SimConfig(profile=thermal.constant(30.0, seconds), mode="oracle", noise=NoiseModel(floor=0.0),
                    device=device)
    loop = build_loop(cfg)
    if device.coupled:
        loop.set_coupling(device.delay, device.feedthrough_gain)
    n = int(round(seconds / TS))
    keep = int(round(window / TS))
    loop.run_block(n - keep, OMEGA)
    us, xs = [], []
    for _ in range(keep // 625):
        _, tr = loop.run_block(625, OMEGA, traces=True)
        us.append(tr["u"])
        xs.append(tr["x"])
    u, x = np.concatenate(us), np.concatenate(xs)
    ph = np.exp(-1j * OMEGA * TS * np.arange(len(u)))
    return float(np.angle(np.sum(x * ph) / np.sum(u * ph)))


@pytest.mark.parametrize("delay", [0.4e-6, 2e-6, 0.5 * TS])
def test_the_phase_at_resonance_falls_by_omega_r_times_the_delay(delay):
    """Closed form: a front-end delay d rotates x/u at resonance by -omega_r d, any fraction of a sample
    (in the closed loop, so delays the shipped controller tolerates; longer ones: the core's front_end tests)."""
    p0 = _phase_at_resonance(NOMINAL_DEVICE)
    p = _phase_at_resonance(Device.paper(delay=delay))
    assert math.remainder(p - p0 + OMEGA * delay, 2 * math.pi) == pytest.approx(0.0, abs=2e-4)
    # The device's own law says the same (the trim's and the matrix's prediction).
    assert Device.paper(delay=delay).phase_at_resonance(30.0) - NOMINAL_DEVICE.phase_at_resonance(30.0) \
        == pytest.approx(-OMEGA * delay, abs=1e-9)


def test_a_trimmed_model_holds_the_phase_at_resonance():
    """The trackers' starting model (the trim at 30 °C) has the delay's and the feedthrough's phase in it."""
    for kw in (dict(delay=2e-6), dict(feedthrough=0.1), dict(delay=5e-6, feedthrough=-0.3)):
        d = Device.paper(**kw)
        assert model_resonance(d.theta(), TS)[2] == pytest.approx(d.phase_at_resonance(30.0), abs=1e-5)
    assert np.array_equal(Device.paper().theta(), NOMINAL_DEVICE.model().theta(TS))  # no drift: the ZOH, to the bit


def _pll_offset(device, coupling=None, seconds=60.0, temperature=30.0):
    """The pll's mean omega_ref - omega_r over the last 20 s at a constant temperature, without
    noise, rad/s."""
    cfg = SimConfig(profile=thermal.constant(temperature, seconds), tracker=TrackerSettings.preset("pll"),
                    noise=NoiseModel(floor=0.0), device=device, seed=4)
    loop = build_loop(cfg)
    if coupling is not None:
        loop.set_coupling(*coupling)
    w = float(device.omega_r_at(temperature))
    out = []
    for i in range(int(seconds / 0.01)):
        st = loop.run_block(625, w)
        if i * 0.01 >= seconds - 20.0:
            out.append(st.omega_ref - w)
    return float(np.mean(out))


@pytest.mark.parametrize("r", [0.006, -0.015])  # within what the shipped K_x holds: (-0.0172, 0.0070)
def test_an_untrimmed_feedthrough_moves_the_phase_loops_lock_point_by_r_sigma(r):
    """Closed form: a feedthrough the phase loop's target does not hold moves its lock point to
    x / (1 + x^2) = Im c (x in half-widths), c = D z^-1 / G at resonance (the coupling's share in
    quadrature with the motional response; 0.948 r on the paper's device, whose G is 0.08 rad and
    whose D arrives a sample late): about r xi omega_r. The bench's pll lands there."""
    dev = Device.paper(feedthrough=r)
    measured = _pll_offset(NOMINAL_DEVICE, coupling=(0.0, dev.feedthrough_gain))
    target = model_resonance(NOMINAL_DEVICE.theta(), TS)[2]
    exact = dev.phase_loop_lock(30.0, target) - OMEGA
    c = dev.feedthrough_gain * np.exp(-1j * OMEGA * TS) / NOMINAL_DEVICE.response_at(30.0, OMEGA)
    q = c.imag
    x = (1 - math.sqrt(1 - 4 * q * q)) / (2 * q)
    assert abs(q) == pytest.approx(0.948 * abs(r), rel=1e-3)
    assert exact == pytest.approx(SIGMA * x, rel=0.01)
    assert measured == pytest.approx(exact, abs=2e-4)
    # Trimmed (the device's model has r in it): no bias left.
    assert abs(_pll_offset(dev)) < 2e-4


def test_a_delay_drift_biases_the_phase_loop_by_sigma_tan_dphi():
    """A delay that drifts after the trim: the pll's bias is the predicted xi omega_r tan(omega_r dd)."""
    dev = Device.paper(delay=2e-6, delay_temp_coeff=2e-6 / 80)  # +1 us at 70 °C
    dphi = -OMEGA * 1e-6
    predicted = dev.phase_loop_lock(70.0) - float(dev.omega_r_at(70.0))
    assert abs(predicted) == pytest.approx(SIGMA * abs(math.tan(dphi)), rel=0.05)
    assert _pll_offset(dev, temperature=70.0) == pytest.approx(predicted, abs=2e-4)


def test_the_plant_follows_the_damping_and_gain_drifts_and_the_model_is_read_beside_it():
    dev = Device.paper(damping_temp_coeff=0.01, gain_temp_coeff=-0.005)
    prof = thermal.through([30.0, 31.5], start_hold_s=2.0)
    cfg = SimConfig(profile=prof, tracker=TrackerSettings.preset("robust"), device=dev, duration_s=40.0,
                    noise=NoiseModel(floor=3e-4))
    r = simulate(cfg, progress=False)
    law = dev.drifts_at(r.temperature)
    np.testing.assert_allclose(r.damping, law["xi"], rtol=2e-4)  # the block's end against its middle
    np.testing.assert_allclose(r.gain, dev.resonant_gain(law["xi"], law["k"], law["kf"], r.omega_r), rtol=2e-3)
    assert np.isfinite(r.damping_hat[-100:]).all()
    late = r.t >= 30.0
    assert r.metrics["damping_err_peak"] == pytest.approx(np.nanmax(np.abs(r.damping_hat[late] / r.damping[late] - 1)))
    pll = simulate(replace(cfg, tracker=TrackerSettings.preset("pll")), progress=False)
    assert pll.metrics["damping_err_peak"] is None and np.isnan(pll.damping_hat).all()


def test_no_drift_leaves_the_paper_device_and_its_key_as_they_were():
    assert Device.paper() == NOMINAL_DEVICE and not NOMINAL_DEVICE.drifting
    from resotrack import sweep

    assert sweep.key_of(sweep.resolve({"delay": 0.0, "feedthrough": 0.0})[0]) == sweep.key_of(sweep.resolve({})[0])
    assert sweep.key_of(sweep.resolve({"delay": 1e-6})[0]) != sweep.key_of(sweep.resolve({})[0])


@pytest.mark.parametrize("argv,field", [
    (["--delay", "1e-3"], "delay"),
    (["--feedthrough", "0.5"], "feedthrough"),
    (["--feedthrough", "0.3", "--feedthrough-temp-coeff", "0.02"], "feedthrough_temp_coeff"),
    (["--feedthrough", "0.1"], "feedthrough"),  # beyond what the shipped K_x holds: an unstable loop
    (["--feedthrough", "-0.01", "--feedthrough-temp-coeff", "0.03"], "feedthrough_temp_coeff"),  # unstable at 70 °C
    (["--delay", "2.1e-5"], "delay"),
    (["--damping-temp-coeff", "0.03"], "damping_temp_coeff"),
    (["--gain-temp-coeff", "-0.03"], "gain_temp_coeff"),
    (["--delay", "1e-6", "--delay-temp-coeff", "1e-7"], "delay_temp_coeff"),
    (["--extra-pole-temp-coeff", "-0.03"], "extra_pole_temp_coeff"),
])
def test_bad_drifts_are_refused_in_one_line(argv, field, capsys):
    assert cli.main(["simulate", "--duration", "1", "--quiet", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"error: {field}:" in err and "Traceback" not in err


def test_the_stability_check_counts_the_loops_unstable_poles():
    """The Nyquist count against the loop's own behaviour: r = 0.01 pumps the oracle loop to the rail,
    -0.01 does not (the check's range: (-0.0172, 0.0070))."""
    from resotrack.controller import shipped, unstable_poles

    k = shipped()
    assert unstable_poles(k, NOMINAL_DEVICE, 30.0) == 0
    assert unstable_poles(k, Device.paper(feedthrough=0.01), 30.0) == 2
    assert unstable_poles(k, Device.paper(feedthrough=-0.01), 30.0) == 0
    for r, rails in ((0.01, True), (-0.01, False)):
        cfg = SimConfig(profile=thermal.constant(30.0, 6.0), mode="oracle", noise=NoiseModel(floor=0.0))
        loop = build_loop(cfg)
        loop.set_coupling(0.0, Device.paper(feedthrough=r).feedthrough_gain)
        for _ in range(600):
            loop.run_block(625, OMEGA)
        assert (loop.metrics()["u_peak"] >= cfg.u_limit) == rails


def test_a_refused_coupling_changes_nothing():
    cfg = SimConfig(profile=thermal.constant(30.0, 1.0), noise=NoiseModel(floor=0.0))
    a, b = build_loop(cfg), build_loop(cfg)
    a.set_coupling(1e-6, 0.01)
    b.set_coupling(1e-6, 0.01)
    with pytest.raises(ValueError, match="delay_s"):
        b.set_coupling(1.0, 0.0)
    with pytest.raises(ValueError, match="feedthrough"):
        b.set_coupling(0.0, float("nan"))
    sa, sb = a.run_block(625, OMEGA), b.run_block(625, OMEGA)
    assert sa.as_tuple() == sb.as_tuple()


# -- issue 23 §2: the trackers' own terms (the estimator's front-end delay, the model's direct term) ----------

def test_the_estimators_delay_is_exact_at_resonance_and_derived_from_the_device():
    """The two taps are e^{-j omega_r d} at the resonance (one place: the core's InputDelay); for_device
    gives the pole-lock presets the device's trimmed delay, not the phase locks nor the direct-term form."""
    from resotrack import _core

    d = 2e-6
    h0, h1 = _core.input_delay_taps(d, TS, OMEGA)
    assert h0 + h1 * np.exp(-1j * OMEGA * TS) == pytest.approx(np.exp(-1j * OMEGA * d), abs=1e-12)
    assert _core.input_delay_taps(0.0, TS, OMEGA) is None
    dev = Device.paper(delay=d)
    got = {n: TrackerSettings.preset(n, dev).front_end_delay_s for n in ("robust", "robust-oe", "pll", "hybrid",
                                                                         "robust-b0", "paper")}
    assert got == {"robust": d, "robust-oe": d, "pll": 0.0, "hybrid": 0.0, "robust-b0": 0.0, "paper": 0.0}
    assert TrackerSettings.preset("robust").front_end_delay_s == 0.0  # the paper's device: none
    # The starting model through the taps holds the phase at resonance as the trim does.
    th = dev.theta(front_end_delay=d)
    assert np.angle(_core_response(th, OMEGA) * (h0 + h1 * np.exp(-1j * OMEGA * TS))) == pytest.approx(
        dev.phase_at_resonance(30.0), abs=1e-5)


def _core_response(theta, w):
    from resotrack.device import _response

    return _response(theta, w, TS)


def test_the_direct_term_starts_at_the_trimmed_feedthrough():
    """theta0 with the direct term: b0 = D first, and b0 z^-1 + B/F is the bench's response at resonance."""
    dev = Device.paper(feedthrough=-0.01)
    th = dev.theta(direct_term=True)
    assert len(th) == 7 and th[0] == dev.feedthrough_gain
    g = th[0] * np.exp(-1j * OMEGA * TS) + _core_response(th[1:], OMEGA)
    assert g == pytest.approx(dev.response_at(30.0, OMEGA), rel=1e-5)
    np.testing.assert_allclose(th[1:], NOMINAL_DEVICE.model().theta(TS), rtol=1e-4)  # B/F: the plant's own
    assert np.array_equal(Device.paper().theta(direct_term=True), np.r_[0.0, NOMINAL_DEVICE.model().theta(TS)])


def test_the_direct_term_holds_the_resonance_through_a_feedthrough():
    """-40 dB (r = -0.01) at 30 °C, 0.3 mV, 40 s: robust loses the resonance (the feedthrough is outside its
    model); robust-b0 holds it and reads the motional gain with b0 excluded."""
    dev = Device.paper(feedthrough=-0.01)
    out = {}
    for name in ("robust", "robust-b0"):
        cfg = SimConfig(profile=thermal.constant(30.0, 40.0), tracker=TrackerSettings.preset(name, dev), device=dev,
                        noise=NoiseModel(floor=3e-4))
        out[name] = simulate(cfg, progress=False).metrics
    assert out["robust"]["omega_err_peak"] > 0.2 and out["robust"]["gain_err_peak"] > 0.1
    assert out["robust-b0"]["omega_err_peak"] < 0.03 and out["robust-b0"]["gain_err_peak"] < 0.02


def test_a_delay_the_estimator_cannot_hold_is_refused_in_one_line(capsys):
    """lab12k at 160 kHz: one sample is 6.25 us, the longest delay the estimator holds."""
    lab = Path(__file__).resolve().parent.parent / "benches" / "devices"
    argv = ["--device", str(lab / "lab12k.toml"), "--controller", str(lab / "lab12k-controller.json"),
            "--tracker", "robust", "--delay", "7e-6"]
    field = "front_end_delay_s"
    assert cli.main(["simulate", "--duration", "1", "--quiet", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"error: {field}:" in err and "one sample" in err


def test_the_trackers_terms_are_refused_where_they_cannot_run():
    for kw, field in ((dict(lock="phase", direct_term=True), "direct_term"),
                      (dict(lock="hybrid", front_end_delay_s=2e-6), "front_end_delay_s"),
                      (dict(direct_term=True, front_end_delay_s=2e-6), "front_end_delay_s")):
        with pytest.raises(ValueError, match=f"^{field}:"):
            TrackerSettings(**kw)


def test_the_averaged_readout_is_a_first_order_low_pass():
    """Known answer: a unit step through the averaged read-out rises as 1 - (1 - Ts/tau)^k, a missing read
    holds its neighbours' line, and a paper-device run reports the averaged peaks with its time constant."""
    from resotrack.simulation import READOUT_AVERAGE_S, averaged_readout, readout_average_s

    t = np.arange(0.0, 4.0, 0.01)
    r = np.where(t >= 1.0 - 1e-9, 2.0, 1.0)
    r[50] = np.nan
    y = averaged_readout(t, r, 0.5)
    k = np.arange(len(t)) - 100
    np.testing.assert_allclose(y[100:], 1.0 + (1.0 - 0.98 ** (k[100:] + 1)), rtol=1e-12)
    assert np.all(y[:100] == 1.0)
    assert averaged_readout(t, np.full(len(t), np.nan), 0.5) is None
    assert readout_average_s(NOMINAL_DEVICE) == READOUT_AVERAGE_S
