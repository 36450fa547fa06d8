"""Type stubs of resotrack._core, the PyO3 layer over resotrack-core (Rust).

Units: s, rad/s, V. Every refusal is a ValueError whose message starts with the
field's name, and a refused call changes no state.
"""

from typing import Literal, Mapping, Sequence, TypedDict, overload

import numpy as np
import numpy.typing as npt

ArrayLike = npt.ArrayLike
Float1D = npt.NDArray[np.float64]

Method = Literal["forgetting", "kalman"]
StabilityGuardKind = Literal["reject", "project"]
RampShape = Literal["linear", "raised-cosine"]
Mode = Literal["fixed", "oracle", "adaptive"]
FaultKind = Literal["dropout", "freeze", "spike", "saturate", "no-excitation", "freq-step"]
Precision = Literal["f64", "f32"]
PresetName = Literal[
    "paper", "paper-restore", "forgetting-bp", "kalman", "robust", "robust-oe",
    "robust-unguarded", "robust-project", "robust-oe-aposteriori", "robust-b0", "robust-oe-b0", "pll", "hybrid",
]
"""The core's presets in their order (tracker_presets()); tests/test_stub.py checks it."""

TS: float
"""Sampling time of the paper's card, 1.6e-5 s."""
OMEGA_R_NOMINAL: float
"""The nominal resonance at 30 °C, 72788.728864 rad/s."""
MAX_DELAY_SAMPLES: int
"""The longest front-end delay the bench holds, samples (front_end::MAX_DELAY_SAMPLES)."""
DEFAULT_TRACKER: PresetName
"""The default tracker, named once in the core's presets (resotrack-core presets::DEFAULT)."""
TRACKER_FIELDS: list[str]
BENCH_KEYS: list[str]
"""The keys ClosedLoop(bench=...) takes, the core's one list (closed_loop.rs BENCH_KEYS)."""
RENAMED_SETTINGS: dict[str, str]
"""{former name: name} of the renamed tracker settings: a former name is accepted for
one release (a DeprecationWarning) and never written (resotrack-py settings.rs)."""
PRECISIONS: list[Precision]
"""The float types the loop's tracker runs in, the default ("f64") first."""
FAULT_KINDS: dict[FaultKind, int]


class AcquisitionDict(TypedDict):
    rate: float
    amplitude: float
    enter: float
    leave: float
    blocks: int
    quiet_s: float
    probe: float
    crossing: float


class PresetConstants(TypedDict):
    band: tuple[float, float]
    physical_interval: tuple[float, float]
    acquisition: AcquisitionDict


PRESET_CONSTANTS: PresetConstants


class TrackerDict(TypedDict, total=False):
    """A tracker's flat settings (see resotrack.simulation.TrackerSettings); None: off."""

    name: str
    forgetting_factor: float
    initial_covariance: float
    reset_period_s: float | None
    reset_keep_theta: bool
    reset_kind: Literal["all", "covariance"]
    readout_period_s: float
    omega_min: float | None
    omega_max: float | None
    omega_rate_limit: float | None
    method: Method
    noise_variance: float
    drift_b: float
    drift_f: float
    max_trace: float | None
    stability_guard: StabilityGuardKind
    stability_radius: float
    a_posteriori: bool
    prefilter_band: tuple[float, float] | None
    outlier_gate: float | None
    scale_time: float
    sigma0: float
    max_step: float | None
    equation_error: bool
    sensor_guard_threshold: float | None
    sensor_guard_max_hold_s: float | None
    lock: Literal["pole", "phase", "hybrid"]
    phase_kp: float
    phase_ki: float
    excitation: Literal["rbs", "narrowband"] | None
    excitation_amplitude: float
    excitation_hold_s: float
    acquisition_rate: float | None
    acquisition_amplitude: float
    acquisition_quiet_s: float
    acquisition_probe: float
    acquisition_crossing: float
    front_end_delay_s: float
    direct_term: bool


class BenchDict(TypedDict):
    ts: float
    u_limit: float
    mode: Mode
    omega_nominal: float
    amplitude: float
    ramp_s: float
    ramp: RampShape
    peaks_from_s: float
    omega_err_from_s: float


class BenchDefaults(TypedDict):
    u_limit: float
    amplitude: float
    ramp_s: float
    ramp: RampShape
    peaks_from_s: float
    omega_err_from_s: float


BENCH_DEFAULTS: BenchDefaults


class PlantDict(TypedDict):
    xi: float
    omega_n: float
    k: float
    kf: float


PAPER_PLANT: PlantDict
"""The paper's drive mass at 30 °C (the core's PlantParams::PAPER): xi, omega_n (rad/s), k (V/V), kf (rad/s)."""


class NoiseDict(TypedDict):
    lp_b: Sequence[float]
    lp_a: Sequence[float]
    lp_gain: float
    floor_rms: float
    warmup: int


class RpeEstimator:
    """Recursive prediction-error estimator of eqs. (4)-(7), output-error (the paper's) or
    equation-error form; the defaults are the paper's algorithm. ``RpeOe``: its former name."""

    def __init__(
        self,
        theta0: Sequence[float],
        forgetting_factor: float = 0.99998,
        initial_covariance: float = 100.0,
        nb: Literal[2, 3] = 3,
        *,
        method: Method = "forgetting",
        noise_variance: float = 1.0,
        drift_b: float = 0.0,
        drift_f: float = 0.0,
        max_trace: float | None = None,
        stability_guard: StabilityGuardKind = "reject",
        stability_radius: float = 0.999999,
        a_posteriori: bool = False,
        prefilter: Sequence[Sequence[float]] | None = None,
        outlier_gate: float | None = None,
        scale_time: float = 62500.0,
        sigma0: float = 0.001,
        max_step: float | None = None,
        equation_error: bool = False,
        guard: StabilityGuardKind | None = None,
        rho: float | None = None,
    ) -> None: ...
    @property
    def theta(self) -> Float1D: ...
    @property
    def theta0(self) -> Float1D: ...
    @property
    def covariance(self) -> npt.NDArray[np.float64]: ...
    @property
    def n(self) -> int: ...
    @property
    def forgetting_factor(self) -> float | None: ...
    @property
    def initial_covariance(self) -> float: ...
    @property
    def held(self) -> int: ...
    @property
    def gated(self) -> int: ...
    @property
    def clipped(self) -> int: ...
    @property
    def unstable(self) -> int: ...
    @property
    def degenerate(self) -> int: ...
    @property
    def refused(self) -> int: ...
    @property
    def rejected(self) -> int: ...
    @property
    def last_error(self) -> float: ...
    def step(self, u_prev: float, x: float) -> float: ...
    def step_hold(self, u_prev: float, x: float) -> float: ...
    def run(self, u: ArrayLike, x: ArrayLike, every: int = 1) -> npt.NDArray[np.float64]: ...
    def reset(self, keep_theta: bool = True, keep_states: bool = False) -> None: ...
    def copy(self) -> "RpeEstimator": ...
    # pickle / copy.deepcopy: the whole state as bytes; a restored estimator continues bit for bit.
    def __getstate__(self) -> bytes: ...
    def __setstate__(self, state: bytes) -> None: ...
    def __getnewargs_ex__(self) -> tuple[tuple[Float1D], dict[str, int]]: ...


class Controller:
    """A discrete controller's difference equation of order <= 8, one step(e) per sample."""

    def __init__(self, num: Sequence[float], den: Sequence[float]) -> None: ...
    @staticmethod
    def from_ss(a: Sequence[Sequence[float]], b: Sequence[float], c: Sequence[float], d: float) -> "Controller": ...
    @property
    def order(self) -> int: ...
    def step(self, e: float) -> float: ...
    def run(self, e: ArrayLike) -> Float1D: ...
    def reset(self) -> None: ...
    def copy(self) -> "Controller": ...
    # pickle / copy.deepcopy: coefficients and state as bytes, restored bit for bit.
    def __getstate__(self) -> bytes: ...
    def __setstate__(self, state: bytes) -> None: ...
    def __getnewargs__(self) -> tuple[list[float], list[float]]: ...


RpeOe = RpeEstimator
"""The former name of RpeEstimator, kept one release."""


class Rbs:
    """PRBS-31 of amplitude ±amplitude (V)."""

    def __init__(self, amplitude: float = 0.02, seed: int = 0) -> None: ...
    def take(self, n: int) -> Float1D: ...
    def copy(self) -> "Rbs": ...
    # pickle / copy.deepcopy: the register and the amplitude as bytes.
    def __getstate__(self) -> bytes: ...
    def __setstate__(self, state: bytes) -> None: ...


class TrackResult(TypedDict, total=False):
    sample: npt.NDArray[np.uint64]
    omega_hat: Float1D
    omega_ref: Float1D
    status: npt.NDArray[np.uint8]
    theta: npt.NDArray[np.float64]
    error_rms: Float1D
    x_ref: Float1D
    omega: Float1D


class Tracker:
    """The tracker of Fig. 5 as one unit: prefilter, estimator, read-out, sensor guard, reference,
    in float64 or float32 (``precision="f32"``: the drive card's arithmetic, the pole locks
    and the phase lock; inputs rounded to float32 going in)."""

    def __init__(
        self,
        settings: TrackerDict | Mapping[str, object],
        theta0: Sequence[float],
        *,
        ts: float,
        omega_start: float,
        amplitude: float = 0.5,
        ramp_s: float = 4.0,
        ramp: RampShape = "raised-cosine",
        precision: Precision = "f64",
    ) -> None: ...
    @property
    def precision(self) -> Precision: ...
    def step(self, u_prev: float, x: float) -> float: ...
    def run(self, u: ArrayLike, x: ArrayLike, u_before: float = 0.0, traces: bool = False) -> TrackResult: ...
    @property
    def omega_ref(self) -> float: ...
    @property
    def omega_hat(self) -> float: ...
    @property
    def theta(self) -> Float1D: ...
    @property
    def damping(self) -> float: ...
    @property
    def samples(self) -> int: ...
    @property
    def identifies(self) -> bool: ...
    def counts(self) -> dict[str, int]: ...
    def copy(self) -> "Tracker": ...
    def __getstate__(
        self,
    ) -> tuple[TrackerDict, list[float], float, float, float, float, RampShape, Precision, bytes]: ...
    def __setstate__(
        self, state: tuple[TrackerDict, list[float], float, float, float, float, RampShape, Precision, bytes]
    ) -> None: ...
    def __getnewargs_ex__(self) -> tuple[tuple[TrackerDict, list[float]], dict[str, float | str]]: ...


class Tracker32(Tracker):
    """The former float32 class, kept for one release: ``Tracker(..., precision="f32")``
    (the same results; an instance of both). Use ``Tracker(precision="f32")``."""

    def __init__(
        self,
        settings: TrackerDict | Mapping[str, object],
        theta0: Sequence[float],
        *,
        ts: float,
        omega_start: float,
        amplitude: float = 0.5,
        ramp_s: float = 4.0,
        ramp: RampShape = "raised-cosine",
        precision: Literal["f32"] = "f32",
    ) -> None: ...
    def copy(self) -> "Tracker32": ...


class BlockStats:
    """One block's min/max of u and eps (V), and its reference frequency and omega_hat (rad/s)."""

    u_min: float
    u_max: float
    eps_min: float
    eps_max: float
    omega_ref: float
    omega_hat: float
    def as_tuple(self) -> tuple[float, float, float, float, float, float]: ...


class ClosedLoop:
    """The simulated bench of Fig. 5, a block of samples per call."""

    def __init__(
        self,
        *,
        bench: BenchDict,
        plant: PlantDict,
        controller: Controller,
        noise: NoiseDict,
        tracker: TrackerDict | Mapping[str, object],
        theta0: Sequence[float],
        omega_start: float,
        seed: int,
        precision: Precision = "f64",
    ) -> None:
        """precision: the tracker's float type ("f32": the drive card's float32
        tracker, lock="phase" in the adaptive mode only; anything else is a
        ValueError naming precision or lock). Plant, noise, controller and metrics
        are float64."""
    @property
    def precision(self) -> Precision: ...
    def set_extra_pole(self, kf: float) -> None: ...
    def set_damping_gain(self, xi: float, k: float) -> None: ...
    def set_coupling(self, delay_s: float, feedthrough: float) -> None: ...
    def model_readout(self) -> tuple[float, float, float] | None: ...
    def plant_readout(self) -> tuple[float, float, float]: ...
    @overload
    def run_block(self, n: int, omega_r: float, traces: Literal[False] = False, faults: int = 0) -> BlockStats: ...
    @overload
    def run_block(self, n: int, omega_r: float, traces: Literal[True], faults: int = 0) -> tuple[BlockStats, dict[str, Float1D]]: ...
    def metrics(self) -> dict[str, float]: ...
    @property
    def theta(self) -> Float1D: ...
    @property
    def omega_ref(self) -> float: ...
    @property
    def samples(self) -> int: ...


# resonance_frequency: a single unstable or pole-less theta is a ValueError naming theta;
# an (N, n) array gives NaN in each row whose F(z) is unstable or has no complex pole.
@overload
def resonance_frequency(theta: Sequence[float], ts: float, z0: complex | None = None) -> float: ...
@overload
def resonance_frequency(theta: npt.NDArray[np.float64], ts: float, z0: complex | None = None) -> float | Float1D: ...
@overload
def damping(theta: Sequence[float], ts: float, z0: complex | None = None) -> float: ...
@overload
def damping(theta: npt.NDArray[np.float64], ts: float, z0: complex | None = None) -> float | Float1D: ...
def complex_pole(theta: Sequence[float], z0: complex | None = None) -> complex: ...
def is_stable(theta: Sequence[float]) -> bool: ...
def noise_sequence(n: int, seed: int, lp_b: Sequence[float], lp_a: Sequence[float], lp_gain: float,
                   floor_rms: float, warmup: int) -> Float1D: ...
def plant_zoh(xi: float, omega_n: float, k: float, kf: float, ts: float) -> tuple[npt.NDArray[np.float64], Float1D]: ...
def tracker_presets(device: dict | None = None) -> dict[PresetName, TrackerDict]:
    """Every preset for ``device`` (``resotrack.device.Device.core_args()``; None: the
    paper's, PAPER_DEVICE): every device-dependent setting derived by the core's
    ``presets::for_device``."""
    ...


def input_delay_taps(delay_s: float, ts: float, omega: float) -> tuple[float, float] | None:
    """The estimator's front-end delay taps (h0, h1), exact at ``omega`` (``estimator::InputDelay``)."""
    ...


def bench_for_device(device: dict) -> dict:
    """BENCH_DEFAULTS for ``device``: its drive amplitude, rail and the ramp in time constants."""
    ...


PAPER_DEVICE: dict
"""The paper's device as the core holds it (``presets::DeviceParams::PAPER``)."""
def normalize_tracker(settings: TrackerDict | Mapping[str, object]) -> TrackerDict: ...
def butter_bandpass(low: float, high: float, ts: float) -> list[list[float]]: ...
def runs_in_float32(tracker: TrackerDict | Mapping[str, object]) -> bool:
    """Whether the tracker of these flat settings runs in float32 (precision="f32"): the
    phase lock at the nominal target and the pole lock (every estimator form); not the
    hybrid."""
