"""Self-sensing: a magnetic bearing's rotor position from its coils' currents and voltages.

A coil's flux linkage is ``psi = A i / gap`` and ``v - R i = d psi / dt``. Integrated from a
known start, the flux and the measured current give the coil's gap, and the two magnets' gaps
the rotor's position, whatever the position sensor reads. The fault model bank's sensor unit
checks ``x_m`` against this estimate, ``x_flux``, instead of the coil currents alone: a position
that the currents explain only through the controller (which reads ``x_m`` itself, faulty or
not) leaves a sensor fault a residual of about one noise unit once the loop settles, while
``x_m - x_flux`` holds the fault's whole effect (a bias: a constant; a gain: a share of the
distance the transducer reads, which moves with the rotor).

Each coil's resistance, start flux, magnet constant ``A`` and nominal gap are fitted per episode
over a window of the warm-up (the bank's, on AMB-v0, from the start: the rotor at rest on its
backup bearing, its lift-off and its settling; the travel makes the gap identifiable, and a unit
of the plant with other parameters is fitted as it is), with the sensor healthy there. Before the
window's end ``x_flux`` is ``x_m`` itself. The current, and with it the gap, is sampled at a plant
step's end and the position sensor at its start, so ``x_flux`` at a sample is where ``x_m`` reads
the rotor one sample later (the sensor unit's taps take that up). Noise-free, the fit recovers the
plant's model. The measured current is the fit's target, so its noise hardly biases the fit; what
noise leaves is the fit's random error, a resistance off by a little, which the summed flux turns
into a drift over the episode: the longer the window, the less of it.

A coil fault (a short changes ``A``, an open circuit drives no current) moves that coil's position,
and for good: its summed flux keeps the offset after the fault has ended. The sensor and the two
coils are three readings of one position, so where the coils disagree and one of them agrees with
the sensor, the other is the one that is off (a 2-of-3 vote, :func:`vote`), and the estimate is the
healthy coil until the two agree again: the sensor is then checked against it alone, and a coil's
fault is not taken for the sensor's. Where the coils agree, or they disagree with no coil found off
(a sensor fault: neither agrees with it), the estimate is their mean.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numba
import numpy as np
from scipy.optimize import minimize_scalar

from fdd_envs import PlantSchema
from fdd_envs.core.blas import one_blas_thread
from fdd_envs.core.schema import Signal

#: The estimate's signal name in the bank's layout.
SIGNAL = "x_flux"
#: What it needs: the position sensor, and each magnet's current and voltage (upper, lower).
NEEDS = ("x_m", "i1", "i2", "v1", "v2")
#: The unit that reads the estimate instead of its own inputs.
UNIT = "sensor"
#: The fewest samples a fit takes (``self_sensing``, 0 off): three unknowns and a gap to search.
MIN_SAMPLES = 10
#: The vote's thresholds, in the position's full scale, over a causal mean of :data:`VOTE_SAMPLES`:
#: two coils further apart than :data:`DISAGREE` (12.5 um on AMB-v0; healthy units' coils stay
#: within about a fifth of it at the nominal SNR, where a coil's fault moves its own 0.1-0.8 full
#: scales off), and a coil within :data:`AGREE` of the sensor (a fifth of the smallest sensor bias
#: the suite draws). The mean keeps a noisier plant's samples from voting.
DISAGREE, AGREE, VOTE_SAMPLES = 0.05, 0.02, 32


def check_samples(samples: object, collected: str | None = None) -> None:
    """``self_sensing`` must be 0 (off) or at least :data:`MIN_SAMPLES`, and off for a collected
    diagnoser (``collected``: its name; the estimate is its sensor unit's, which a unit of the
    whole plant is not)."""
    if not isinstance(samples, int) or isinstance(samples, bool) or not (samples == 0 or samples >= MIN_SAMPLES):
        raise ValueError(f"self_sensing must be 0 (off) or an integer >= {MIN_SAMPLES} (samples), got {samples!r}")
    if samples and collected:
        raise ValueError(f"self_sensing is for the distributed diagnoser (its sensor unit), not {collected}")


def self_sensing_schema(schema: PlantSchema) -> PlantSchema:
    """``schema`` with :data:`SIGNAL` as its last signal and the sensor unit's only input.

    Raises ``ValueError`` for a plant without the signals (:data:`NEEDS`) or the unit."""
    missing = [n for n in NEEDS if n not in schema.signal_names]
    if missing or UNIT not in schema.component_names:
        raise ValueError(
            f"self_sensing needs a magnetic bearing's signals {NEEDS} and a {UNIT!r} component; "
            f"plant {schema.name!r} has signals {schema.signal_names} and components {schema.component_names}"
        )
    x_m = schema.signals[schema.signal_names.index("x_m")]
    signal = Signal(SIGNAL, x_m.unit, x_m.full_scale, "self-sensing", "rotor position from the coils' flux")
    components = tuple(replace(c, inputs=(SIGNAL,)) if c.name == UNIT else c for c in schema.components)
    return replace(schema, signals=(*schema.signals, signal), components=components)


@dataclass(frozen=True)
class Coil:
    """One coil's fit: resistance, flux at the window's last sample, magnet constant, nominal gap."""

    resistance: float
    flux: float
    magnet: float
    gap: float


#: A coil whose fit failed: the estimate is NaN from the window's end on.
NO_COIL = Coil(np.nan, np.nan, np.nan, np.nan)


def fit_coil(x_next: np.ndarray, i: np.ndarray, v: np.ndarray, sign: float, dt: float, scale: float) -> Coil:
    """Fit one coil over a window of healthy samples: ``x_next`` the sensor one sample later
    (it reads the rotor at a step's start, the current is at its end), ``sign`` +1 for the upper
    magnet (gap ``g0 - x``), -1 for the lower; ``scale`` the position's full scale (the gap is
    sought within 1 to 4 times it).

    With ``C``, ``D`` the running sums of ``v dt`` and ``i dt``, the current is
    ``(g0 - sign x) (psi0 + C - R D) / A``: linear in ``(psi0 / A, 1 / A, R / A)`` for a given
    ``g0``, found by a bounded scalar search. The measured current is the target, not a regressor:
    its noise, which the current loop also feeds into ``v``, would otherwise bias ``A`` and with it
    ``R`` (it still enters ``D`` and ``v``, a bias about a tenth as large), and a resistance off by
    a little drifts the flux over an episode."""
    C, D = np.cumsum(v) * dt, np.cumsum(i) * dt
    # The regressors at a gap g0, (g0 - sign x) [1, C, D], are g0 W - sign X over the fixed
    # columns [W, X] = [1, C, D, x, x C, x D]: one QR of those for the whole search, and each
    # candidate gap a least-squares problem of 6 rows.
    W = np.stack([np.ones_like(C), C, D], axis=1)
    Q, Rm = np.linalg.qr(np.hstack([W, x_next[:, None] * W]))
    qi = Q.T @ i
    rest = max(float(i @ i - qi @ qi), 0.0)  # what no gap's regressors explain

    def solve(g0: float) -> tuple[np.ndarray, float]:
        M = g0 * Rm[:, :3] - sign * Rm[:, 3:]
        coef = np.linalg.lstsq(M, qi, rcond=None)[0]
        return coef, rest + float(np.sum((M @ coef - qi) ** 2))

    # To a millionth of the scale: the search's default tolerance (1e-5, absolute) is 2% of a gap.
    search = minimize_scalar(
        lambda g: solve(g)[1], bounds=(scale, 4 * scale), method="bounded", options={"xatol": 1e-6 * scale}
    )
    g0 = float(search.x)
    (a_flux, a_inverse, a_resistance), _ = solve(g0)
    if not (np.isfinite([a_flux, a_inverse, a_resistance]).all() and a_inverse != 0.0):
        return NO_COIL  # no current in the window (a coil that carries none tells no gap)
    A, R = 1.0 / a_inverse, -a_resistance / a_inverse
    psi0 = a_flux * A
    return Coil(resistance=float(R), flux=float(psi0 + C[-1] - R * D[-1]), magnet=float(A), gap=g0)


#: Samples at the warm-up's end after the fit: the rotor has settled there, and a diagnoser measures
#: its healthy noise on the estimate (the fault model bank's noise window, at most as long).
QUIET = 2000


def warmup_window(warmup: int, samples: int, quiet: int = QUIET) -> tuple[int, int]:
    """The fit's samples ``[start, stop)``: ``samples`` of them, ending ``quiet`` before the warm-up's
    end (on AMB-v0 the rotor's travel in its lift-off makes the gap identifiable). Raises
    ``ValueError`` where the warm-up is too short."""
    start, stop = warmup - quiet - samples, warmup - quiet
    if quiet < 0:
        raise ValueError(
            f"self_sensing's fit must end within the warm-up ({warmup} samples), got {quiet} samples before its end"
        )
    if start < 0:
        raise ValueError(
            f"self_sensing {samples} needs that many warm-up samples before the last {quiet} "
            f"(warm-up {warmup}); at most {max(0, warmup - quiet)} fit here"
        )
    return start, stop


def vote(x_coils: np.ndarray, x_m: np.ndarray, scale: float, off: int = -1) -> tuple[np.ndarray, int]:
    """The position of each sample from its coils' ``x_coils (n, 2)`` and the sensor ``x_m (n,)``,
    the first :data:`VOTE_SAMPLES` ``- 1`` rows only the history of the causal means; ``off`` the
    coil found off before them (-1: none). Returns the positions ``(n - VOTE_SAMPLES + 1,)`` and
    the coil found off after the last.

    The coils' mean, but where they disagree and one agrees with the sensor, the other is off, and
    stays off until the two agree again, whatever the sensor does meanwhile: its summed flux keeps
    its offset, and a sensor fault that begins then (one that comes to read what the faulty coil
    reads included) is the sensor against the healthy coil, not against the mean.

    The coils' estimate of a sample is where the sensor reads the rotor one sample later: compared
    with the sensor of the same sample, the difference is the rotor's travel over one sample, well
    within :data:`AGREE`."""
    x_coils, x_m = np.ascontiguousarray(x_coils, np.float64), np.ascontiguousarray(x_m, np.float64)
    out = np.empty(max(len(x_m) - VOTE_SAMPLES + 1, 0))
    return out, int(_vote(x_coils, x_m, 1.0 / scale, off, out))


@numba.njit(cache=True)
def _vote(x: np.ndarray, x_m: np.ndarray, inv_scale: float, off: int, out: np.ndarray) -> int:
    """:func:`vote` into ``out``, sample by sample: each mean sums its window oldest first, so a
    sample's vote is the same bit for bit however the samples come in blocks (a NaN in a window
    makes its means NaN: no comparison holds, and the state holds)."""
    w = VOTE_SAMPLES
    for t in range(len(out)):
        d12 = d1 = d2 = 0.0
        for j in range(t, t + w):
            d12 += x[j, 0] - x[j, 1]
            d1 += x[j, 0] - x_m[j]
            d2 += x[j, 1] - x_m[j]
        d12, d1, d2 = abs(d12) / w * inv_scale, abs(d1) / w * inv_scale, abs(d2) / w * inv_scale
        if d12 <= DISAGREE:
            off = -1
        elif d12 > DISAGREE and off == -1 and (d1 <= AGREE or d2 <= AGREE):
            off = 1 if d1 <= d2 else 0
        now = x[t + w - 1]
        out[t] = now[1] if off == 0 else now[0] if off == 1 else 0.5 * (now[0] + now[1])
    return off


class FluxPosition:
    """The :data:`SIGNAL` column of one plant's episodes: fitted over samples ``[start, stop)``
    (with ``stop`` itself for the sensor's next reading), ``x_m`` before ``stop``.

    :meth:`stream` gives the per-episode state for signals that come a block at a time; the
    result does not depend on how an episode is cut into blocks (:meth:`episode` is one block).
    """

    def __init__(self, schema: PlantSchema, start: int, stop: int):
        if not 0 <= start < stop - 2:
            raise ValueError(f"self_sensing needs a window of at least 3 samples, got [{start}, {stop})")
        index = schema.signal_index(NEEDS)
        self.columns, self.dt = index, schema.dt
        self.scale = schema.signals[int(index[0])].full_scale
        self.start, self.stop = start, stop

    def stream(self) -> FluxStream:
        return FluxStream(self)

    def episode(self, signals: np.ndarray) -> np.ndarray:
        """Signals ``(..., T, S)`` (episodes from their first sample) with the column appended."""
        signals = np.asarray(signals, dtype=np.float64)
        if signals.ndim == 3:
            return np.stack([self.episode(s) for s in signals])
        return self.stream().push(signals)


class FluxStream:
    """One episode's self-sensing state: :meth:`push` takes its next samples."""

    def __init__(self, sensing: FluxPosition):
        self.sensing = sensing
        self.t = 0
        self.window: list[np.ndarray] = []  # the fit window's rows, block by block, until fitted
        self.coils: tuple[Coil, Coil] | None = None
        self.flux = np.zeros(2)
        self._off = -1  # the coil the vote found off (-1: none)
        # The last samples' coil positions and sensor reading: the vote's causal means' history.
        self._recent = np.full((VOTE_SAMPLES - 1, 3), np.nan)

    def push(self, rows: np.ndarray) -> np.ndarray:
        """``rows (n, S)``, the episode's next samples, with the :data:`SIGNAL` column appended."""
        s = self.sensing
        rows = np.asarray(rows, dtype=np.float64)
        sel = rows[:, s.columns]  # x_m, i1, i2, v1, v2
        out = sel[:, 0].copy()
        t = self.t + np.arange(len(rows))
        if self.coils is None:
            keep = (t >= s.start) & (t <= s.stop)
            self.window.append(sel[keep])
            if t[-1:].size and t[-1] >= s.stop:
                self._fit(np.concatenate(self.window))
        if self.coils is not None:
            on = t >= s.stop
            out[on] = self._position(sel[on])
        self.t += len(rows)
        return np.concatenate([rows, out[:, None]], axis=1)

    def _fit(self, window: np.ndarray) -> None:
        s = self.sensing
        x_next, rows = window[1:, 0], window[:-1]
        if np.isfinite(window).all():
            with one_blas_thread():  # a QR of thousands of rows by six: threads cost more than they gain
                self.coils = tuple(
                    fit_coil(x_next, rows[:, 1 + k], rows[:, 3 + k], sign, s.dt, s.scale)
                    for k, sign in ((0, 1.0), (1, -1.0))
                )
        else:  # the plant failed before the window's end: no estimate from then on
            self.coils = (NO_COIL,) * 2
        self.flux = np.array([c.flux for c in self.coils])
        self.window = []

    def _position(self, sel: np.ndarray) -> np.ndarray:
        """The position of samples from the window's end on; the fluxes summed sample by sample."""
        if not len(sel):
            return np.empty(0)
        xs = []
        for k, (coil, sign) in enumerate(zip(self.coils, (1.0, -1.0), strict=True)):
            i, v = sel[:, 1 + k], sel[:, 3 + k]
            psi = np.cumsum(np.concatenate([self.flux[k : k + 1], (v - coil.resistance * i) * self.sensing.dt]))
            self.flux[k] = psi[-1]
            with np.errstate(divide="ignore", invalid="ignore"):
                xs.append(sign * (coil.gap - coil.magnet * i / psi[1:]))
        # Bounded: a coil that lost its current or its flux reads a gap of nothing or everything
        # (NaN stays NaN: a current and a flux of exactly zero together read nothing at all).
        limit = 4 * self.sensing.scale
        rows = np.vstack(
            [self._recent, np.column_stack([np.clip(xs[0], -limit, limit), np.clip(xs[1], -limit, limit), sel[:, 0]])]
        )
        self._recent = rows[len(rows) - (VOTE_SAMPLES - 1) :]
        x, self._off = vote(rows[:, :2], rows[:, 2], self.sensing.scale, self._off)
        return x
