"""The oracle bound: the shortest detection delay a false-alarm rate allows.

For a residual of i.i.d. Gaussian noise and a known mean shift the matched CUSUM is optimal
(Lorden, Moustakides); its delay at average run length ``gamma`` follows from Siegmund's
approximation (``agents.cusum.stats``). A vector shift ``d`` in noise of covariance ``Sigma`` is the
scalar case with ``theta = sqrt(d^T Sigma^-1 d)`` (the log-likelihood ratio's increments have
mean ``theta^2 / 2`` and variance ``theta^2``). For a transient signature ``d_k`` (a plant's
response to a fault) the bound is the first ``n`` with ``sum_{k<=n} 0.5 d_k^T Sigma^-1 d_k >= log gamma``;
that is the asymptotic rule, which overestimates at finite gamma, so :func:`transient_run_length`
corrects it as Siegmund does a constant shift.

Delays here are *run lengths*: samples seen from the onset up to and including the alarm, so a
detection delay ``D`` of ``benchmarks.metrics`` (0 at the onset sample) is ``D + 1`` samples.

The oracle knows the plant, the fault and its onset's signature: the signature of a scenario is
the difference of the noise-free faulty run and its fault-free twin (the same seed gives the same
excitation), and the noise is the env's white measurement noise, ``Sigma = diag(sigma_s^2)``.
Knowing the true input makes it a bound, not an achievable rate.

The isolation bound (:func:`isolation_information`, :func:`accuracy_bound`) asks the same of naming
a fault: the evidence against the nearest other fault mode, at whatever size explains the samples
best, with the fault's own timing. The noise is taken as measurement noise alone, as if the oracle
also knew the noise that a closed loop feeds back: where it does, the bound is loose.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
from scipy.special import ndtr

from agents.common.rollout import collect
from agents.cusum.stats import cusum_threshold, siegmund_arl
from benchmarks.metrics import false_alarm_rate
from fdd_envs import FaultSpec, schema_of
from fdd_envs.core.noise import signal_sigmas


def _check_gamma(gamma: float) -> float:
    if not gamma > 1:
        raise ValueError(f"gamma (the in-control average run length) must be > 1, got {gamma!r}")
    return float(gamma)


def held_to(scores: Sequence[Any]) -> tuple[float, bool]:
    """The ARL0 a diagnoser's oracle is held to, from its healthy episodes' component scores:
    1 / its false-alarm rate, or (no false alarm seen) the samples it watched, an upper bound.
    Returns the ARL0 and whether it is exact."""
    rate = false_alarm_rate(list(scores))
    if rate:
        return max(1.0 / rate, 1.0 + 1e-9), True
    return max(float(sum(s.healthy_samples for s in scores)), 2.0), False


def shift_run_length(theta: float, gamma: float) -> float:
    """Mean samples to alarm of the matched CUSUM for a shift of ``theta`` noise sigmas at ARL0 ``gamma``."""
    gamma = _check_gamma(gamma)
    if not theta > 0:
        raise ValueError(f"theta (shift / sigma) must be > 0, got {theta!r}")
    k = theta / 2
    # A shift so large that even h = 0 keeps ARL0 above gamma: alarm at the first sample or so.
    h = 0.0 if siegmund_arl(0.0, k, 0.0) >= gamma else cusum_threshold(k, gamma)
    return max(1.0, siegmund_arl(theta, k, h))


def vector_run_length(d: np.ndarray, sigma: np.ndarray, gamma: float) -> float:
    """:func:`shift_run_length` for a constant vector shift ``d`` in noise of covariance ``sigma`` (m, m)."""
    d = np.asarray(d, dtype=np.float64)
    theta = float(np.sqrt(d @ np.linalg.solve(np.asarray(sigma, dtype=np.float64), d)))
    return shift_run_length(theta, gamma)


def information_run_length(info: np.ndarray, gamma: float) -> int | None:
    """First ``n`` with the cumulative information ``info[n-1] >= log gamma`` (the rule for a
    transient signature); ``None`` if it never gets there within the fault."""
    gamma = _check_gamma(gamma)
    hit = np.flatnonzero(np.asarray(info) >= np.log(gamma))
    return int(hit[0]) + 1 if len(hit) else None


def transient_run_length(info: np.ndarray, gamma: float) -> float | None:
    """The oracle's run length for a signature with cumulative information ``info`` (from the onset).

    :func:`information_run_length` is the asymptotic ``log(gamma) / I`` in disguise and overestimates
    at finite gamma (for theta = 1, gamma = 200: 10.6 samples against the matched CUSUM's 7.3), so
    it would not bound a good detector. The bound is the matched CUSUM's run length for the mean
    information per sample up to that point, ``theta^2 = 2 info[n-1] / n``: exact (Siegmund) for a
    constant shift, the same finite-gamma correction for a changing one.
    """
    n = information_run_length(info, gamma)
    if n is None:
        return None
    return min(float(n), shift_run_length(float(np.sqrt(2.0 * info[n - 1] / n)), gamma))


def signature_information(
    env_id: str, env_kwargs: dict[str, Any], scenario: Sequence[FaultSpec], seed: int
) -> tuple[np.ndarray, int]:
    """Cumulative information ``sum_k 0.5 d_k^T Sigma^-1 d_k`` over the fault window of ``scenario``.

    Returns the curve (one value per sample from the first onset to the end of the last fault)
    and the first onset. The noise is that of ``env_kwargs`` (its ``snr_db``); the runs are noise-free.
    """
    if not scenario:
        raise ValueError("signature_information needs a scenario with at least one fault")
    quiet = _QuietRuns(env_id, env_kwargs)
    runs = quiet.collect([seed, seed], [[], list(scenario)])
    resolved = runs.scenarios[1]
    onset, end = min(s.onset for s in resolved), max(s.end for s in resolved)
    return quiet.information(runs.signals[1], runs.signals[0], onset, min(int(runs.length[1]), end)), onset


#: The isolation bound's first pass over each other mode's sizes: multiples of the mode's default
#: deviation from no fault, on both sides where its range allows.
FIRST_SIZES = (0.05, 0.1, 0.15, 0.22, 0.33, 0.5, 0.7, 1.0, 1.4, 2.0, 3.0, 5.0)
#: Golden-section steps between the best first-pass size's neighbours (the bracket shrinks to
#: 0.618^steps of its width: well below a part in a thousand of the size).
REFINE_STEPS = 18
_GOLD = (np.sqrt(5.0) - 1.0) / 2.0


def isolation_information(
    env_id: str, env_kwargs: dict[str, Any], fault: FaultSpec, seed: int
) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
    """Cumulative information from the onset of one ``fault`` against no fault (its signature
    information) and against its nearest other explanation: any other fault mode of the plant,
    at the size that explains the samples so far best, with the fault's onset, duration and profile.

    Per other mode, within its range (any size of it, not only those a suite draws): a first
    pass over :data:`FIRST_SIZES`, a golden-section search for the size whose run is nearest the
    faulty one over the whole fault, then the sizes nearest over the first samples (at
    :data:`PREFIXES` log-spaced lengths), found on the run linearised in the size and played.
    Every played run counts, sample by sample: the curve is the least information of any of
    them so far. Other timings and two faults are left out: the oracle knows the fault's timing,
    and more explanations would only make naming harder.

    Returns the two curves (per sample from the onset to the fault's end; empty where the plant
    failed at the onset), the onset, and which of those samples the fault is on (an intermittent
    one is off at times).
    """
    quiet = _QuietRuns(env_id, env_kwargs)
    runs = quiet.collect([seed, seed], [[], [fault]])
    spec = runs.scenarios[1][0]
    onset, end = spec.onset, min(int(runs.length[1]), spec.end)
    on = runs.modes[1, onset:end, quiet.schema.component_names.index(spec.component)] != 0
    if end <= onset:
        return np.zeros(0), np.zeros(0), onset, on
    faulty = runs.signals[1]
    detect = quiet.information(faulty, runs.signals[0], onset, end)
    best = np.full(end - onset, np.inf)
    schema = quiet.schema
    others = [(c, m) for c, m in schema.system_states[1:] if (c, m) != (spec.component, spec.mode)]
    others = [(c, m, _first_sizes(schema.component(c).fault(m))) for c, m in others]
    others = [o for o in others if o[2]]

    def at(component: str, mode: str, k: float) -> FaultSpec:
        m = schema.component(component).fault(mode)
        magnitude = min(max(m.magnitude_at(k), m.low), m.high)  # exp(log(k)) may pass an end
        return replace(spec, component=component, mode=mode, magnitude=float(magnitude))

    def play(specs: list[FaultSpec]) -> list[np.ndarray]:
        out: list[np.ndarray] = []
        for i in range(0, len(specs), ALTERNATIVES_PER_BATCH):
            part = specs[i : i + ALTERNATIVES_PER_BATCH]
            out += list(quiet.collect([seed] * len(part), [[s] for s in part]).signals)
        return out

    def distances(specs: list[FaultSpec]) -> list[float]:
        """Each alternative's information over the whole fault; every prefix's kept in ``best``."""
        nonlocal best
        out = []
        for run in play(specs):
            curve = quiet.information(faulty, run, onset, end)
            best = np.minimum(best, curve)
            out.append(float(curve[-1]))
        return out

    # First pass; per mode the bracket of its nearest size, then a golden-section search in it.
    far = distances([at(c, m, k) for c, m, ks in others for k in ks])
    brackets, i = [], 0
    for c, m, ks in others:
        brackets.append(_bracket(ks, far[i : i + len(ks)], schema.component(c).fault(m)))
        i += len(ks)
    ks = _golden_search(brackets, lambda todo: distances([at(*others[n][:2], k) for n, k in todo]))
    # Per sample the size nearest over the samples so far, from each run linearised in the size
    # about its search's (exact for a plant linear in the fault's size), played at log-spaced
    # prefixes: only played runs set the curve, so a poor linearisation only loosens it.
    steps = [_slope_step(schema.component(c).fault(m), k) for (c, m, _), k in zip(others, ks, strict=True)]
    pairs = play([x for (c, m, _), k, h in zip(others, ks, steps, strict=True) for x in (at(c, m, k), at(c, m, k + h))])
    w = 1.0 / np.where(quiet.sigmas > 0, quiet.sigmas, np.inf)
    prefixes = np.unique(np.geomspace(1, end - onset, PREFIXES).astype(int)) - 1
    proposals = []
    for n, ((c, m, _), k, step) in enumerate(zip(others, ks, steps, strict=True)):
        run, near = pairs[2 * n], pairs[2 * n + 1]
        best = np.minimum(best, quiet.information(faulty, run, onset, end))
        r = np.nan_to_num((faulty - run)[onset:end]) * w
        slope = np.nan_to_num((near - run)[onset:end]) * w / step
        rj, jj = (np.cumsum(np.sum(x * y, axis=1)) for x, y in ((r, slope), (slope, slope)))
        lo, hi = schema.component(c).fault(m).multiples()
        sizes = k + np.divide(rj[prefixes], jj[prefixes], out=np.zeros(len(prefixes)), where=jj[prefixes] > 0)
        sizes = np.unique(np.clip(sizes, lo, hi).round(12))
        proposals += [at(c, m, x) for x in sizes if abs(x) > 1e-9 and abs(x - k) > 1e-12]  # 0: no fault
    distances(proposals)
    return detect, best, onset, on


def accuracy_bound(
    detect: np.ndarray, isolate: np.ndarray, on: np.ndarray, gamma: float, start: int = 0
) -> float | None:
    """The most of a fault's samples (%) a diagnoser with false-alarm odds ``gamma`` can name,
    from the curves of :func:`isolation_information`: among the samples ``on`` (from the onset)
    where the fault is on, from ``start`` (an incipient fault's end of rise) on, the mean over
    samples of 0 before the detection bound (:func:`transient_run_length` at ``gamma``, the
    matched CUSUM's mean run length), then
    ``Phi(sqrt(I / 2))`` with ``I`` the information against the nearest other fault so far: the
    best any test between two known signals in Gaussian noise does at even odds (a coin flip
    where they coincide). ``None`` where no such sample is left. Curves shorter than ``on`` (cut
    once they pass any false-alarm rate's needs) hold their last value.

    What it bounds: a diagnoser not told which sizes of a mode to expect (the alternatives are
    any size in the mode's range), at even odds between two faults. One that favours one of two
    faults it cannot tell apart names that one beyond its bound and the other as far below; one
    told a suite's size ranges can pass both where the ranges keep alike faults apart.
    """
    on = np.asarray(on, dtype=bool)
    counted = on.copy()
    counted[: max(start, 0)] = False
    if not counted.any():
        return None
    n = len(on)
    first = transient_run_length(_held(detect, n), gamma)
    if first is None:
        return 0.0
    p = ndtr(np.sqrt(_held(isolate, n) / 2.0))
    p[: max(int(first) - 1, 0)] = 0.0  # the samples surely before the alarm (its run length is a mean)
    return 100.0 * float(p[counted].mean())


def _held(curve: np.ndarray, n: int) -> np.ndarray:
    """``curve`` over ``n`` samples, its last value held (empty: no information)."""
    curve = np.asarray(curve, dtype=np.float64)[:n]
    if len(curve) == n:
        return curve
    return np.concatenate([curve, np.full(n - len(curve), curve[-1] if len(curve) else 0.0)])


#: The step beside a mode's nearest size, relative, that gives the run's slope in the size
#: (well above the float32 observations' resolution).
SLOPE_STEP = 1e-2
#: Prefixes (log-spaced over the fault) at which each mode's per-prefix nearest size is played.
PREFIXES = 16


def _bracket(ks: list[float], far: list[float], mode: Any) -> tuple[float, float]:
    """The multiples on either side of the nearest first-pass size ``ks[argmin far]``, on its
    side of no fault; past the grid's ends, the mode's range's end on that side, or a tenth of
    the grid's smallest size (a nearest size beyond the grid is then still found)."""
    j = int(np.argmin(far))
    side = [k for k in ks if np.sign(k) == np.sign(ks[j])]
    at_j = side.index(ks[j])
    lo, hi = mode.multiples()
    end = hi if ks[j] > 0 else lo
    below = side[at_j - 1] if at_j > 0 else side[0] / 10
    above = side[at_j + 1] if at_j + 1 < len(side) else end
    return below, above


def _slope_step(mode: Any, k: float) -> float:
    """A step of :data:`SLOPE_STEP` times ``k`` beside multiple ``k``, inwards where outwards
    leaves the mode's range."""
    lo, hi = mode.multiples()
    return k * SLOPE_STEP if lo <= k * (1 + SLOPE_STEP) <= hi else -k * SLOPE_STEP


def _golden_search(brackets: list[tuple[float, float]], distances: Any) -> list[float]:
    """Per bracket ``(lo, hi)`` of multiples of one sign, the multiple in it of the least
    distance, by golden-section search in ``log |multiple|`` (:data:`REFINE_STEPS` steps);
    ``distances([(bracket index, multiple), ...])`` evaluates a batch at once."""
    sign = [float(np.sign(lo)) for lo, _ in brackets]
    ends = [[np.log(abs(lo)), np.log(abs(hi))] for lo, hi in brackets]
    xs = [[a + (1 - _GOLD) * (b - a), a + _GOLD * (b - a)] for a, b in ends]
    values = [[np.inf, np.inf] for _ in brackets]
    todo = [(n, w) for w in (0, 1) for n in range(len(brackets))]
    for _ in range(REFINE_STEPS):
        found = distances([(n, sign[n] * np.exp(xs[n][w])) for n, w in todo])
        for (n, w), value in zip(todo, found, strict=True):
            values[n][w] = value
        todo = []
        for n, e in enumerate(ends):
            (x1, x2), (f1, f2) = xs[n], values[n]
            if f1 <= f2:  # the least lies in [a, x2]
                e[1] = x2
                xs[n], values[n] = [e[0] + (1 - _GOLD) * (x2 - e[0]), x1], [np.inf, f1]
                todo.append((n, 0))
            else:  # in [x1, b]
                e[0] = x1
                xs[n], values[n] = [x2, x1 + _GOLD * (e[1] - x1)], [f2, np.inf]
                todo.append((n, 1))
    return [sign[n] * np.exp(0.5 * (a + b)) for n, (a, b) in enumerate(ends)]


#: Alternative runs played side by side in one vector env.
ALTERNATIVES_PER_BATCH = 64


def _first_sizes(mode: Any) -> list[float]:
    """:data:`FIRST_SIZES` multiples of ``mode``'s default deviation that its range holds, both
    signs (negative multiples: the other direction)."""
    out = []
    for sign in (1.0, -1.0):
        for k in FIRST_SIZES:
            magnitude = mode.magnitude_at(sign * k)
            if mode.low <= magnitude <= mode.high and magnitude != mode.neutral:
                out.append(sign * k)
    return out


class _QuietRuns:
    """Noise-free runs of an env, and the information between two of them in the noise of
    ``env_kwargs`` (its ``snr_db``)."""

    def __init__(self, env_id: str, env_kwargs: dict[str, Any]):
        noisy = gym.make(env_id, disable_env_checker=True, **env_kwargs)
        self.schema = schema_of(noisy)
        self.sigmas = signal_sigmas(self.schema.signals, noisy.unwrapped.config.get("snr_db"))
        noisy.close()
        # The runs in few long blocks: the labels do not act on the plant.
        T = self.schema.episode_length
        block = max(k for k in range(1, min(T, 1000) + 1) if T % k == 0)
        self.envs = _EvaluationEnvs(env_id, {**env_kwargs, "snr_db": None, "decision_interval": block, "window": None})

    def collect(self, seeds: Sequence[int], scenarios: Sequence[Any]) -> Any:
        return collect(self.envs, seeds, scenarios)

    def information(self, a: np.ndarray, b: np.ndarray, onset: int, end: int) -> np.ndarray:
        """Cumulative ``0.5 |(a - b) / sigma|^2`` over samples ``onset .. end - 1`` of two runs
        ``(T, S)``; infinite from where one run has stopped (a plant that failed) and the other not,
        or where a noise-free signal differs."""
        d = a[onset:end] - b[onset:end]
        gone = np.isnan(d).any(axis=1)
        seen = self.sigmas > 0  # noise-free signals: the oracle would see any change at once
        step = 0.5 * np.sum((np.nan_to_num(d[:, seen]) / self.sigmas[seen]) ** 2, axis=1)
        step[gone & ~(np.isnan(a[onset:end]).all(axis=1) & np.isnan(b[onset:end]).all(axis=1))] = np.inf
        if not seen.all():
            step[np.any(np.abs(np.nan_to_num(d[:, ~seen])) > 0, axis=1)] = np.inf
        return np.cumsum(step)


class _EvaluationEnvs:
    """Envs for :func:`~agents.common.rollout.collect` that are not a diagnoser's training envs (an
    :class:`~agents.EnvMaker` refuses the held-out seeds the oracle runs at)."""

    def __init__(self, env_id: str, kwargs: dict[str, Any]):
        self.env_id, self.kwargs = env_id, kwargs

    def __call__(self) -> gym.Env:
        return gym.make(self.env_id, disable_env_checker=True, **self.kwargs)

    def vector(self, n: int) -> gym.vector.VectorEnv | None:
        if gym.spec(self.env_id).vector_entry_point is None:
            return None
        return gym.make_vec(self.env_id, num_envs=n, vectorization_mode="vector_entry_point", **self.kwargs)
