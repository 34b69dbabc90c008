"""Two transfer functions in series with bias and gain faults (seed chapter 4)."""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass, fields
from typing import Any, ClassVar

import numba
import numpy as np
import scipy.linalg
import scipy.signal

from fdd_envs.core.blas import one_blas_thread
from fdd_envs.core.config import check_float, check_range
from fdd_envs.core.env import FaultEnv
from fdd_envs.core.excitation import aprbs
from fdd_envs.core.plant import BASE_CONFIG, Plant
from fdd_envs.core.schema import Component, FaultMode, Signal
from fdd_envs.core.vector_env import FaultVectorEnv


@dataclass(frozen=True)
class SeriesPlantParams:
    """``G1(s) = k1 / (s + a1)`` feeding ``G2(s) = num2(s) / den2(s)``."""

    k1: float = 2.0  # G1 numerator [1/s]
    a1: float = 0.5  # G1 pole [1/s]
    num2: tuple[float, ...] = (1.0, 4.0)  # G2 numerator, highest power first: s + 4
    den2: tuple[float, ...] = (1.0, 2.0, 3.0)  # G2 denominator: s^2 + 2 s + 3
    dt: float = 0.1  # sample time [s]
    u_low: float = -1.0  # excitation range, low [-]
    u_high: float = 1.0  # excitation range, high [-]
    hold_min: float = 1.0  # excitation hold time, shortest [s]
    hold_max: float = 8.0  # excitation hold time, longest [s]

    @property
    def u_scale(self) -> float:
        return max(abs(self.u_low), abs(self.u_high))

    @property
    def dc_gains(self) -> tuple[float, float]:
        """Static gains of G1 and of the series G1 G2."""
        g1 = self.k1 / self.a1
        return g1, g1 * self.num2[-1] / self.den2[-1]


def continuous_series(p: SeriesPlantParams, g1: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """State space of the series with tf1's gain ``g1`` in the coupling.

    State ``[x1, x2...]`` (x1: G1's state, x2: G2's controllable canonical form), inputs
    ``[u, b1]`` (b1: tf1's bias, which G2 receives with tf1's output). Returns ``A, B`` and the
    healthy output rows ``c1`` (y1 = g1 c1 x + b1) and ``c2, d2`` (y2 = c2 x + d2 z1).
    """
    a2, b2, c2, d2 = scipy.signal.tf2ss(p.num2, p.den2)
    n2 = a2.shape[0]
    A = np.zeros((1 + n2, 1 + n2))
    A[0, 0] = -p.a1
    A[1:, 0] = b2[:, 0] * g1
    A[1:, 1:] = a2
    B = np.zeros((1 + n2, 2))
    B[0, 0] = p.k1
    B[1:, 1] = b2[:, 0]
    c1 = np.zeros(1 + n2)
    c1[0] = 1.0
    return A, B, c1, np.concatenate([[0.0], c2[0]]), float(d2[0, 0])


def discretize(p: SeriesPlantParams, g1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation for each value of ``g1`` (batched ``expm``)."""
    A, B = (a.copy() for a in _unit_gain_series(p))
    n, m = B.shape
    coupling = A[1:, 0].copy()  # b2 * 1.0: tf1's gain scales only the coupling column
    mats = np.zeros((len(np.atleast_1d(g1)), n + m, n + m))
    for M, g in zip(mats, np.atleast_1d(g1).tolist(), strict=True):
        A[1:, 0] = coupling * g  # as continuous_series(p, g) builds it, without tf2ss each time
        M[:n, :n], M[:n, n:] = A, B
        M *= p.dt
    # A 5x5 expm: one thread gives the same bits, and an incipient tf1 gain fault discretises a
    # new gain every sample.
    with one_blas_thread():
        E = scipy.linalg.expm(mats)
    return E[:, :n, :n], E[:, :n, n:]


@functools.lru_cache(maxsize=256)
def _unit_gain_series(p: SeriesPlantParams) -> tuple[np.ndarray, np.ndarray]:
    """``A, B`` of :func:`continuous_series` at tf1's gain 1 (tf2ss once per plant, not per call)."""
    A, B, *_ = continuous_series(p, 1.0)
    A.flags.writeable = B.flags.writeable = False
    return A, B


class SeriesPlant(Plant):
    """Batched physics of the series plant."""

    name = "SeriesPlant"
    spread_params = ("k1", "a1", "num2", "den2")
    CACHE_SIZE: ClassVar[int] = 4096  # discretised tf1 gains kept

    def __init__(self, params: SeriesPlantParams):
        self.params = params
        self.dt = params.dt
        _, _, self._c1, self._c2, self._d2 = continuous_series(params, 1.0)
        self._cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        fs1, fs2 = (abs(g) * params.u_scale for g in params.dc_gains)
        self.components = (
            Component("tf1", _faults(fs1), inputs=("u",), outputs=("y1",), doc="G1 = 2/(s+0.5)"),
            Component("tf2", _faults(fs2), inputs=("y1",), outputs=("y2",), doc="G2 = (s+4)/(s^2+2s+3)"),
        )
        self.signals = (
            Signal("u", "-", params.u_scale, "input", "excitation (APRBS), input of tf1"),
            Signal("y1", "-", fs1, "sensor", "output of tf1 (with its fault), input of tf2"),
            Signal("y2", "-", fs2, "sensor", "output of tf2 (with its fault)"),
        )

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return {
            **BASE_CONFIG,
            "episode_length": 1000,  # samples (100 s)
            "warmup": 50,  # samples (5 s): model lags filled, start-up transient past
            "snr_db": 60.0,  # dB against full scale, groups "input" (u) and "sensor" (y1, y2)
            "fault_onset": 400,  # samples (40 s)
            "fault_duration": 400,  # samples (40 s)
            "params": asdict(SeriesPlantParams()),  # see SeriesPlantParams for units
        }

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> SeriesPlant:
        values = dict(config["params"])
        for name in ("num2", "den2"):
            values[name] = _coefficients(f"params.{name}", values[name])
        for name, (low, high) in PARAM_RANGES.items():
            values[name] = check_float(f"params.{name}", values[name], low, high)
        params = SeriesPlantParams(**{f.name: values[f.name] for f in fields(SeriesPlantParams)})
        check_range("params.(u_low, u_high)", (params.u_low, params.u_high))
        check_range("params.(hold_min, hold_max)", (params.hold_min, params.hold_max), params.dt)
        if params.k1 == 0 or params.u_scale == 0:
            raise ValueError(
                f"params.k1 and the excitation range must not be 0, got k1={params.k1}, u={params.u_scale}"
            )
        if params.den2[0] == 0 or len(params.num2) > len(params.den2):
            raise ValueError(
                f"params.num2 / params.den2 must give a proper G2 (den2 leading coefficient not 0, "
                f"degree of num2 <= degree of den2), got num2={params.num2}, den2={params.den2}"
            )
        poles = np.roots(params.den2)
        if (poles.real >= 0).any():
            raise ValueError(
                f"params.den2 {params.den2} must give a stable G2 (poles in the left half-plane), got poles {poles}"
            )
        if params.num2[-1] == 0:
            raise ValueError(f"params.num2 {params.num2} gives G2 no DC gain: y2's full scale is set from it")
        return cls(params)

    def exogenous(self, rng: np.random.Generator, length: int) -> np.ndarray:
        p = self.params
        hold = (round(p.hold_min / p.dt), round(p.hold_max / p.dt))
        return aprbs(rng, length, (p.u_low, p.u_high), hold)[:, None]

    def initial_state(self, batch: int) -> np.ndarray:
        return np.zeros((batch, len(self._c1)))

    #: The loop of one sample is the same whatever the block, and the plant never fails.
    plays_ahead = True
    #: Both blocks start from a zero state (``initial_state``), which u = 0 holds.
    starts_at_rest = True

    def simulate(self, state, exo, modes, values, noise, sick=None):
        # Mode 1 is bias and mode 2 gain for both components (see _faults).
        bias = np.where(modes == 1, values, 0.0)
        gain = np.where(modes == 2, values, 1.0)
        u = exo[..., 0]
        Ad, Bd, index = self._matrices(gain[..., 0])
        if len(self._c1) <= MAX_COMPILED_STATES:
            rows = (self._c1[None], self._c2[None], np.array([self._d2]))
            x, measured = _series_loop(state, u, gain, bias, Ad, Bd, index, *rows)
        else:
            x, measured = _series_numpy(state, u, gain, bias, Ad, Bd, index, self._c1, self._c2, self._d2)
        return x, measured + noise, np.zeros(len(u), bool)

    @classmethod
    def simulate_units(cls, units, state, exo, modes, values, noise, sick=None):
        """Every copy through its own unit in one compiled call: each unit's matrices (of the
        gains in its copy's block), stacked, and its output rows."""
        if len(units[0]._c1) > MAX_COMPILED_STATES or len({len(unit._c1) for unit in units}) > 1:
            return super().simulate_units(units, state, exo, modes, values, noise, sick)
        bias = np.where(modes == 1, values, 0.0)
        gain = np.where(modes == 2, values, 1.0)
        plain = (gain[..., 0] == 1.0).all(axis=1).tolist()  # most blocks: tf1's own gain throughout
        Ads, Bds, index, offset = [], [], np.empty(gain.shape[:2], np.int64), 0
        for i, unit in enumerate(units):
            Ad, Bd, k = unit._nominal if plain[i] else unit._matrices(gain[i : i + 1, :, 0])
            Ads.append(Ad)
            Bds.append(Bd)
            index[i] = k[0] + offset
            offset += len(Ad)
        c1, c2, d2 = _output_rows(units)
        x, measured = _series_loop(
            state, exo[..., 0], gain, bias, np.concatenate(Ads), np.concatenate(Bds), index, c1, c2, d2
        )
        return x, measured + noise, np.zeros(len(units), bool)

    @functools.cached_property
    def _nominal(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`_matrices` of a block with tf1's gain 1 throughout (index 0 everywhere)."""
        Ad, Bd, _ = self._matrices(np.ones((1, 1)))
        return Ad, Bd, np.zeros((1, 1), np.int64)

    def _matrices(self, g1: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Discretised matrices for every distinct tf1 gain in the block, and their index."""
        unique, index = np.unique(g1, return_inverse=True)
        missing = [g for g in unique.tolist() if g not in self._cache]
        if missing:
            # Incipient gain faults make a new gain every sample: start afresh when full, with
            # every gain of this block (those cached too) discretised again.
            if len(self._cache) + len(missing) > self.CACHE_SIZE:
                self._cache.clear()
                missing = unique.tolist()
            for g, Ad, Bd in zip(missing, *discretize(self.params, np.array(missing)), strict=True):
                self._cache[g] = (Ad, Bd)
        Ad = np.stack([self._cache[g][0] for g in unique.tolist()])
        Bd = np.stack([self._cache[g][1] for g in unique.tolist()])
        return Ad, Bd, index.reshape(g1.shape)


_last_rows: tuple[tuple, tuple] = ((), ())  # the units of the last call, their stacked output rows


def _output_rows(units: list[SeriesPlant]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``c1, c2, d2`` of every unit, stacked; kept while the units stay (they change at restarts)."""
    global _last_rows
    last, rows = _last_rows  # one read: another thread may replace the pair
    if len(last) != len(units) or any(a is not b for a, b in zip(last, units, strict=True)):
        rows = (np.stack([u._c1 for u in units]), np.stack([u._c2 for u in units]), np.array([u._d2 for u in units]))
        _last_rows = (tuple(units), rows)
    return rows


#: Longest state (G2's order + 1) that the compiled loop takes: up to it its sums add their
#: terms in the order of numpy's einsum (below), so both give the same bits.
MAX_COMPILED_STATES = 7


def _series_numpy(state, u, gain, bias, Ad, Bd, index, c1, c2, d2):
    """The samples of a block in numpy, one sample at a time over the copies (the reference)."""
    batch, n = u.shape
    measured = np.empty((batch, n, 3))
    x = state
    rows = np.arange(batch)
    for j in range(n):
        z1 = gain[:, j, 0] * (x @ c1) + bias[:, j, 0]
        y2 = gain[:, j, 1] * (x @ c2 + d2 * z1) + bias[:, j, 1]
        measured[:, j] = np.stack([u[:, j], z1, y2], axis=1)
        k = index[rows, j]
        x = np.einsum("bij,bj->bi", Ad[k], x) + np.einsum("bij,bj->bi", Bd[k], np.stack([u[:, j], bias[:, j, 0]], 1))
    return x, measured


@numba.njit(cache=True)
def _series_loop(state, u, gain, bias, Ad, Bd, index, c1, c2, d2):  # pragma: no cover (compiled)
    """:func:`_series_numpy` compiled, copy by copy; the output rows ``c1, c2, d2`` are per copy
    (a unit each) or one row for all. The sums keep numpy's order: the output rows as
    left-to-right dot products, the state update as einsum adds its terms (two lanes, even
    and odd terms, then the lanes), so that results do not change with the loop."""
    batch, n = u.shape
    nx = state.shape[1]
    measured = np.empty((batch, n, 3))
    end = np.empty_like(state)
    x, nxt = np.empty(nx), np.empty(nx)
    for b in range(batch):
        r = b if len(d2) > 1 else 0
        for i in range(nx):
            x[i] = state[b, i]
        for j in range(n):
            dot1, dot2 = 0.0, 0.0
            for i in range(nx):
                dot1 += x[i] * c1[r, i]
            for i in range(nx):
                dot2 += x[i] * c2[r, i]
            z1 = gain[b, j, 0] * dot1 + bias[b, j, 0]
            y2 = gain[b, j, 1] * (dot2 + d2[r] * z1) + bias[b, j, 1]
            measured[b, j, 0], measured[b, j, 1], measured[b, j, 2] = u[b, j], z1, y2
            k = index[b, j]
            for i in range(nx):
                even, odd = 0.0, 0.0
                for m in range(0, nx, 2):
                    even += Ad[k, i, m] * x[m]
                for m in range(1, nx, 2):
                    odd += Ad[k, i, m] * x[m]
                nxt[i] = (even + odd) + (Bd[k, i, 0] * u[b, j] + Bd[k, i, 1] * bias[b, j, 0])
            x, nxt = nxt, x
        for i in range(nx):
            end[b, i] = x[i]
    return end, measured


#: Ranges of the scalar parameters: wide, but the discretised series and its full scales stay finite.
PARAM_RANGES: dict[str, tuple[float, float]] = {
    "k1": (-1e6, 1e6),
    "a1": (1e-6, 1e6),  # a stable G1
    "dt": (1e-6, 1e3),  # [s]
    "u_low": (-1e6, 1e6),
    "u_high": (-1e6, 1e6),
    "hold_min": (0.0, 1e6),
    "hold_max": (0.0, 1e6),
}


def _coefficients(name: str, value: Any) -> tuple[float, ...]:
    """A polynomial's coefficients, highest power first, each finite and within +-1e6."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple, np.ndarray)) or len(value) == 0:
        raise ValueError(f"{name} must be a list of coefficients, highest power first, got {value!r}")
    return tuple(check_float(f"{name}[{i}]", v, -1e6, 1e6) for i, v in enumerate(value))


def _faults(full_scale: float) -> tuple[FaultMode, ...]:
    return (
        FaultMode("bias", 0.1 * full_scale, -full_scale, full_scale, 0.0, "output units", "added to the output"),
        FaultMode("gain", 1.25, 0.0, 3.0, 1.0, "x", "multiplies the output"),
    )


class SeriesPlantEnv(FaultEnv):
    """
    ## Description

    Two linear blocks in series, the simple plant of the dissertation's chapter 4:
    ``G1(s) = 2/(s+0.5)`` (component ``tf1``) feeds ``G2(s) = (s+4)/(s^2+2s+3)`` (component
    ``tf2``). Each block can suffer a bias fault (a constant added to its output) or a gain fault
    (its output multiplied). The fault sits in the coupling: tf1's faulty output ``g1 y1 + b1``
    is both what is measured as ``y1`` and what G2 receives. The continuous series is
    discretised exactly (zero-order hold on the input, ``expm``) with the fault in the coupling,
    once per tf1 gain (cached), so the samples are exact, not a chain of separately discretised
    blocks. Sample time 0.1 s; DC gain of the series 5.33; 2% settling about 8 s. The input is an
    APRBS: levels uniform in [-1, 1], held 1 to 8 s.

    | component | inputs | outputs | modes (default magnitude, range) |
    |-----------|--------|---------|----------------------------------|
    | tf1 | u  | y1 | healthy; bias (+0.4, [-4, 4]); gain (x1.25, [0, 3]) |
    | tf2 | y1 | y2 | healthy; bias (+0.533, [-5.33, 5.33]); gain (x1.25, [0, 3]) |

    ## Observation Space

    ``Box(-inf, inf, (window, 3), float32)``: the last ``window`` samples (default the decision
    interval K) of the measured signals, oldest first, newest last:

    | column | signal | unit | full scale | noise group |
    |--------|--------|------|------------|-------------|
    | 0 | u  | - | 1.0  | input |
    | 1 | y1 | - | 4.0  | sensor |
    | 2 | y2 | - | 5.33 | sensor |

    White noise of ``sigma = full_scale * 10**(-snr_db/20)`` is added to each measurement.

    ## Action Space

    ``MultiDiscrete([4, 4])``: one label per component: 0 healthy, 1 bias, 2 gain, 3 unknown
    (a novel fault). The label given after an observation is the diagnosis as of its last sample
    and holds for the next K samples (so no label uses a sample after its own).

    ## Rewards

    Per component and labelled sample past the warm-up: 1 if the label equals the true mode,
    minus ``reward.false_alarm`` if healthy but labelled faulty, minus ``reward.missed`` if faulty but
    labelled healthy (both 0 by default); summed over the K samples, divided by K, averaged over
    the components. ``info["reward_components"]`` has the per-component values.

    ## Starting State

    Both blocks at rest (zero state, which u = 0 holds): every signal was 0 before the first
    sample, and the schema says so (``starts_at_rest``), so that a diagnoser's models can read
    their taps there as zeros rather than wait 10 s for them to fill. Without a given scenario one is drawn from the env's
    ``np_random``: fault-free with probability 0.2, else one fault of a random component and
    mode, onset uniform in [warmup, 600], 400 samples long, at the default magnitude
    (see ``random_faults``).

    ## Episode End

    Truncation after 1000 samples (100 s): the step that labels the last sample returns
    ``truncated=True``, and as its observation the plant's next K samples with the input and the
    faults held as at the last sample. The plant never fails, so the episode never terminates.

    ## Info

    ``t`` (first sample of the newest K), ``modes`` (``(K, 2)`` true mode of each component at
    each of those samples), ``scenario`` (the resolved FaultSpecs), ``active_faults`` (those
    on in the newest K samples); after a step also ``labelled`` (first and one-past-last sample
    the action labelled) and ``reward_components``.

    ## Arguments

    ```python
    gym.make("fdd_envs/SeriesPlant-v0", snr_db=60.0, decision_interval=1, window=None,
             faults=None, episode_length=1000, warmup=50, fault_onset=400, fault_duration=400,
             random_faults={...}, reward={"false_alarm": 0.0, "missed": 0.0}, params={...},
             params_spread=0.0)
    ```
    ``faults`` fixes the scenario (a list of ``FaultSpec`` or dicts; ``[]`` is fault-free);
    ``reset(options={"faults": [...]})`` sets it for one episode. ``snr_db=None`` is noise-free;
    ``{"input": None, "sensor": 40}`` sets groups apart. ``params_spread=s`` makes every episode
    another unit of the plant: ``k1``, ``a1`` and the coefficients of ``num2`` and ``den2`` each
    drawn in nominal x (1 +- s) from the episode's seed (``info["params"]`` at reset; the same
    seed, the same unit, whatever the scenario). Unknown keys are errors.

    ## Version History

    * v0: initial version.
    """

    plant_cls = SeriesPlant
    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}
    #: Samples drawn by ``render()``: the recent window of signals, truth and labels.
    RENDER_SAMPLES: ClassVar[int] = 200

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = super().reset(seed=seed, options=options)
        if self.render_mode == "rgb_array":
            C, S = len(self.schema.components), len(self.schema.signals)
            self._trace = (np.zeros((0, S)), np.zeros((0, C), np.int64), np.zeros((0, C)), int(info["t"]))
            self._record(obs, info)
        return obs, info

    def _stepped(self, action: Any, obs: np.ndarray, info: dict[str, Any]) -> None:
        if self.render_mode == "rgb_array":
            self._record(obs, info)
            _, _, labels, t0 = self._trace
            start, stop = (int(v) - t0 for v in info["labelled"])
            labels[max(start, 0) : max(stop, 0)] = np.asarray(action)  # NaN where not yet labelled

    def _record(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        """Append the new samples of ``obs`` and their truth; keep the last RENDER_SAMPLES."""
        signals, truth, labels, t0 = self._trace
        K, n = self.schema.decision_interval, self.RENDER_SAMPLES
        if int(info["t"]) == t0 + len(signals):
            signals = np.vstack([signals, obs[-K:]])
            truth = np.vstack([truth, info["modes"]])
            labels = np.vstack([labels, np.full((K, truth.shape[1]), np.nan)])
        drop = max(len(signals) - n, 0)
        self._trace = signals[drop:], truth[drop:], labels[drop:], t0 + drop

    def render(self) -> np.ndarray | None:
        """The recent samples: the signals over their full scales, and per component the true
        mode beside the label given (an RGB array, 400x600)."""
        if self.render_mode != "rgb_array":
            return None
        if not hasattr(self, "_trace"):
            raise RuntimeError("call reset() before render()")
        return render_frame(self.schema, *self._trace)


def render_frame(schema: Any, signals: np.ndarray, truth: np.ndarray, labels: np.ndarray, t0: int) -> np.ndarray:
    """Signals (scaled by their full scales), truth and labels of samples ``t0 ..`` as RGB."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 4), dpi=100)
    canvas = FigureCanvasAgg(fig)
    C = len(schema.components)
    axes = fig.subplots(1 + C, 1, sharex=True, gridspec_kw={"height_ratios": [2] + [1] * C})
    t = t0 + np.arange(len(signals))
    for k, s in enumerate(schema.signals):
        axes[0].plot(t, signals[:, k] / s.full_scale, lw=1, label=s.name)
    axes[0].set(ylim=(-1.5, 1.5), ylabel="/ full scale")
    axes[0].legend(loc="upper left", fontsize=7, ncol=len(schema.signals))
    for c, (ax, component) in enumerate(zip(axes[1:], schema.components, strict=True)):
        ax.step(t, truth[:, c], where="post", color="black", lw=1.5, label="truth")
        ax.step(t, labels[:, c], where="post", color="tab:red", lw=1, ls="--", label="label")
        ax.set(ylim=(-0.5, len(component.labels) - 0.5), yticks=range(len(component.labels)), ylabel=component.name)
        ax.set_yticklabels(component.labels, fontsize=6)
    axes[1].legend(loc="upper left", fontsize=7, ncol=2)
    axes[-1].set_xlabel(f"sample (dt = {schema.dt:g} s)")
    if len(t):
        axes[-1].set_xlim(t[0], max(t[-1], t[0] + 1))
    fig.tight_layout(pad=0.4)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


class SeriesPlantVectorEnv(FaultVectorEnv):
    """Vector version of :class:`SeriesPlantEnv`: ``num_envs`` copies in one numpy batch."""

    plant_cls = SeriesPlant
