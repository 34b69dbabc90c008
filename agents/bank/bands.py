"""The fault model bank's size-band decisions: a fault is what a fault model explains at a size
no healthy unit of the plant reaches.

Per unit and sample, causally (``decision="band"`` of :class:`~agents.bank.diagnoser.ModelBankDiagnoser`):

1. every model's residual in the calibration's noise units (void where a clipped output is at its
   rail), denoised; ``e`` the healthy one's,
   ``d_m = e - r_m`` each fault model's signature (how far the fault at its trained size moves
   the prediction);
2. this episode's noise power, from the first differences of the raw healthy residual before
   the warm-up's end (slow model mismatch cancels in them), over the calibration's: a noisier
   env than the training one widens what counts as noise;
3. ``E``, the mean of ``|e|^2`` over the last ``window`` samples; samples where it, or the same
   mean over the size memory, exceeds its noise envelope (the largest of fault-free calibration
   runs, times ``margin`` and the episode's noise) are *active*: a fault, or a healthy unit that
   differs from the nominal one;
4. over the active samples of the last ``memory`` samples, each fault model's size ``a_m``
   (least squares of ``e`` on ``d_m``), its standard error and the energy ``J_m`` it leaves (with
   ``ramps``, what it leaves at its best ramp: a size rising from 0 from the first sample of the
   unit's run of active samples, then holding, and that ramp's size and error once it has risen);
   sizes are free within what the mode's range allows: a fault of another size or direction is
   still that fault, but a share lost (of a coil or an amplifier) is never negative, and a gain
   fitted below zero, where a block's output nears zero, is no gain fault;
   with ``joint``, also the sizes of all the unit's signatures fitted together;
5. a mode is a candidate where ``|a_m|`` (or, with ``joint``, its joint size) is beyond its
   healthy band by ``z`` standard errors (the band: the largest such size in fault-free runs of
   units drawn within ``band_spread`` of the nominal plant, at least their mean plus
   ``TAIL_SIGMAS`` deviations, times ``band_margin``), or with ``ramps`` where the size its best ramp
   has risen to is beyond what those units' best ramps reach (an incipient fault's size, above its
   mean over the memory), and it explains the active residual (``J_m`` at most
   ``explained`` of its energy); the label is the candidate that leaves the least (with ``keep``,
   the mode named at the unit's last active sample while it is a candidate and none leaves
   ``keep`` noise variances over the memory less), else
   ``unknown`` where ``E`` exceeds ``unknown_margin`` times the healthy units' envelope (nothing
   the bank knows), else healthy;
6. an alarm that an earlier, stronger one on another unit explains is reported healthy
   (``explain_away``), and a fault label holds through up to ``hold`` samples that look
   healthy (a gain fault whose output passes near zero).

No decision depends on where an onset falls on the decision grid: everything above runs per
sample, and a decision reads the state after its last sample. Steps 3-5 run compiled, one sample
after another (:mod:`agents.bank.band_kernel`), with moving sums carried from sample to sample: a
sample's label is the same whether the episode comes a decision at a time or all at once.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from agents.bank.band_kernel import BandState, band_fits

# The share of the active energy a mode may leave over the short memory: a fault leaves little but
# the noise there, while any smooth residual (another dynamics) looks roughly like some fault.
SHORT_EXPLAINED = 0.005
# Standard deviations over the healthy runs' mean largest size that a size band reaches at least
# (a run's largest size over 1 in 700 units of the spread, were they normal).
TAIL_SIGMAS = 3.0


@dataclass
class BandCalibration:
    """What the decisions need from calibration, per unit (``U``) and fault mode (``F``: the
    unit's modes after healthy, padded)."""

    noise_power: np.ndarray  # (U,) the raw healthy residual's noise power (first differences)
    envelope: np.ndarray  # (U,) largest short-window |e|^2 of nominal fault-free runs
    spread_envelope: np.ndarray  # (U,) the same over healthy units drawn within the spread
    band: np.ndarray  # (U, F) largest |a_m| - z se_m of those healthy units over the long memory (0 where none)
    band_short: np.ndarray  # (U, F) the same over the short memory
    envelope_long: np.ndarray  # (U,) largest |e|^2 over the size memory, fault-free (active_long: the spread's)
    band_joint: np.ndarray  # (U, F) the healthy units' largest |a| - z se of the joint fit (inf: no joint test)
    band_ramp: np.ndarray  # (U, F) the same of the best ramps' sizes (inf: no ramp test)

    def arrays(self, prefix: str) -> dict[str, np.ndarray]:
        return {prefix + k: np.asarray(v) for k, v in vars(self).items()}

    @classmethod
    def from_arrays(cls, state: dict[str, np.ndarray], prefix: str) -> BandCalibration:
        # Banks saved before the long-window test had no long envelope, and before the joint fit or
        # the ramps' sizes no band for them: without one, that test never fires.
        U, F = state[prefix + "band"].shape
        missing = {"envelope_long": np.full(U, np.inf), "band_joint": np.full((U, F), np.inf)}
        missing["band_ramp"] = np.full((U, F), np.inf)
        return cls(**{k: state.get(prefix + k, missing.get(k)) for k in cls.__dataclass_fields__})


@dataclass(frozen=True)
class BandSettings:
    window: int  # samples of the short energy window
    memory: int  # samples over which sizes are fitted
    short_memory: int  # samples of the fit that follows a change
    margin: float  # over the noise envelope: active
    z: float  # standard errors beyond the band
    band_margin: float
    explained: float  # share of the active energy a mode may leave
    unknown_margin: float  # over the healthy units' envelope: unknown
    hold: int  # samples
    explain_away: float | None  # a unit's alarm this many times weaker than another's: that one's effect
    joint: bool  # a size beyond its band in the joint fit of the unit's signatures also makes a candidate
    active_long: bool  # the energy over the size memory also marks active samples
    warmup: int  # samples never labelled (the env's warm-up)
    noise_from: int  # first sample of the noise estimate (every tap filled)
    noise_to: int  # one past its last
    baseline: tuple[int, ...] = ()  # units whose mean healthy residual over [zero_from, zero_to) is their zero
    zero_from: int = 0
    zero_to: int = 0  # from here on (so that no fit from noise_to on holds a sample before, where the warm-up allows)
    unexplaining: tuple[int, ...] = ()  # units whose alarms explain no other's away
    ramps: bool = False  # what the long memory's fits leave, at each mode's best ramp (agents.common.ramps)
    keep: float = 0.0  # noise variances over the memory another mode must leave less to replace the one named
    restart: bool = False  # the long memory starts again at a change (its change point, an energy jump)


class BandFilter:
    """The streaming state of the decisions over one episode: feed blocks of residuals in
    order; the labels of a block depend on nothing but the samples up to each."""

    def __init__(self, layout: Any, calibration: BandCalibration, settings: BandSettings, denoiser: Any):
        self.layout, self.cal, self.s = layout, calibration, settings
        self.denoiser = denoiser
        U = len(layout.base)
        self.models = [np.flatnonzero(layout.unit_of == u) for u in range(U)]
        F = max(len(m) - 1 for m in self.models)
        self.table = np.full((U, F + 1), -1, np.int64)  # each unit's model indices, healthy first
        for u, m in enumerate(self.models):
            self.table[u, : len(m)] = m
        self.n_models = np.array([len(m) for m in self.models], np.int64)
        # The modes each unit's models name (several for a mode of size_levels), and its unknown.
        self.unknown = np.array([layout.label_of[m].max() + 1 for m in self.models], np.int64)
        self.label_of = np.zeros((U, F + 2), np.int64)
        for u, m in enumerate(self.models):
            self.label_of[u, : len(m)] = layout.label_of[m]
            self.label_of[u, len(m)] = self.unknown[u]
        self.mode_of = np.ascontiguousarray(self.label_of[:, 1 : F + 1])  # per fault model
        # The moving sums of steps 3-4, carried from one sample to the next (compiled).
        # The joint fit takes each mode's default model: a unit's first `unknown` models (healthy first).
        F_joint = int(self.unknown.max()) - 1 if settings.joint else 0
        self.state = BandState(U, F, settings.window, settings.memory, settings.short_memory, F_joint, settings.ramps)
        self.t = 0
        self.noise_scale = np.ones(U)  # the episode's noise power over the calibration's (>= 1)
        self.zero: np.ndarray | None = None  # (U, O) the baseline units' own zero (others 0)
        self._zero_rows: list[np.ndarray] = []  # the baseline window's raw healthy residuals (U, n, O)
        self._noise_rows: list[np.ndarray] = []  # raw healthy residuals (n, U, O) of the noise window
        self.last = np.zeros(U, np.int64)  # the held label per unit
        # The first sample of each unit's current alarm (-1: none), or of its first named fault.
        self.began = np.full(U, -1)
        self.named = np.zeros(U, np.bool_)  # whether the current alarm has named a fault yet
        self.explains = np.ones(U, np.bool_)  # whose alarms may explain another's away
        self.explains[list(settings.unexplaining)] = False
        self.quiet = np.zeros(U, np.int64)  # samples each unit has looked healthy in a row
        self.t_first = 0  # the first sample of the block being decided
        self.since = np.zeros(U, np.int64)  # samples it has been held through
        self.fit: dict[str, np.ndarray] = {}  # the newest sample's fits (explain, traces)
        self.worst = np.zeros((0, U), np.int64)  # the last block's output that strays most, per unit

    def step(self, raw: np.ndarray) -> np.ndarray:
        """Residuals ``raw (M, n, O)`` (noise units, not denoised) of the next ``n`` samples ->
        unit labels ``(n, U)`` (0 healthy, a mode index, or the unit's ``unknown``)."""
        self.t_first = self.t
        f = self.fits(raw, every=False)
        s = self.s
        raw_labels = self.label_of[np.arange(len(self.models)), f["raw_labels"]]  # model -> mode
        if s.explain_away is not None:
            # Evidence over what healthy units reach: units differ in how much a residual their
            # healthy spread makes (an amplifier's fast current loop makes a huge one), and an
            # amplifier fault must not explain away every other unit's alarm by that alone.
            raw_labels = self._explain_away(raw_labels, f["evidence"])
        labels = self._hold(raw_labels)
        self.fit = {k: v[-1] for k, v in f.items()} if len(raw[0]) else self.fit
        self.worst = f["worst"]
        return labels

    def fits(self, raw: np.ndarray, every: bool = True) -> dict[str, np.ndarray]:
        """Steps 1-5 over the next ``n`` samples: per sample ``E``, ``active``, the active energy
        ``ee`` and ``raw_labels`` ``(n, U)``; ``a``, ``se``, ``J`` ``(n, U, F)`` (and ``_short``,
        ``_joint``; see :func:`~agents.bank.band_kernel.band_fits`); with ``every`` off, the
        fits of the last sample alone (the labels, ``active``, ``worst`` and ``evidence`` of every one)."""
        t = self.t + np.arange(raw.shape[1])
        scale = self._noise(raw, t)  # (n, U)
        raw = self._from_zero(raw, t)
        r = raw if self.denoiser is None else np.moveaxis(self.denoiser.step(np.moveaxis(raw, 0, 1)[None])[0], 1, 0)
        out = band_fits(
            np.ascontiguousarray(r, dtype=np.float64), self.table, self.n_models, self.unknown, self.layout.size_range,
            scale, self.cal, self.s, self.state, SHORT_EXPLAINED, self.mode_of, every,
        )  # fmt: skip
        self.t += raw.shape[1]
        return out | {"scale": scale}

    def _noise(self, raw: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Collect the raw healthy residuals of the noise window; at its end, set the noise scale.
        Returns the scale each sample of the block is judged with ``(n, U)``: the new one only
        from the window's end on (a sample never waits on later ones)."""
        s = self.s
        before = np.broadcast_to(self.noise_scale, (len(t), len(self.noise_scale))).copy()
        inside = (t >= s.noise_from) & (t < s.noise_to)
        if inside.any():
            self._noise_rows.append(np.moveaxis(raw[self.layout.base][:, inside], 1, 0))
        if self._noise_rows and t[-1] >= s.noise_to - 1:
            rows = np.concatenate(self._noise_rows)  # (n, U, O)
            self._noise_rows = []
            power = noise_power(rows)
            ok = np.isfinite(power) & (self.cal.noise_power > 0)
            self.noise_scale = np.where(ok, np.maximum(power / np.where(ok, self.cal.noise_power, 1.0), 1.0), 1.0)
            before[t >= s.noise_to] = self.noise_scale
        return before

    def _from_zero(self, raw: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The residuals ``raw (M, n, O)`` with the baseline units' own zero, their healthy
        residual's mean from ``zero_from`` to ``zero_to``, subtracted from there on (every model
        of the unit alike: the signatures stay as they were). Void samples (exactly 0: an output
        at its rail, taps not yet filled) count in no mean and stay void."""
        s = self.s
        if not s.baseline:
            return raw
        inside = (t >= s.zero_from) & (t < s.zero_to)
        if inside.any():
            self._zero_rows.append(raw[self.layout.base][:, inside])  # (U, n, O)
        if self.zero is None and len(t) and t[-1] >= s.zero_to - 1:
            # Summed once over the whole window, not block by block: the same bits whether the
            # episode came a decision at a time or at once.
            rows = (
                np.concatenate(self._zero_rows, axis=1)
                if self._zero_rows
                else np.zeros((len(self.layout.base), 0, raw.shape[2]))
            )
            self._zero_rows = []
            self.zero = np.zeros((len(self.layout.base), raw.shape[2]))
            units = list(s.baseline)
            self.zero[units] = rows[units].sum(axis=1) / np.maximum((rows[units] != 0).sum(axis=1), 1)
        after = t >= s.zero_to
        if self.zero is None or not after.any():
            return raw
        out = raw.copy()
        models = np.flatnonzero(np.isin(self.layout.unit_of, s.baseline))  # the baseline units' models
        block = out[models][:, after]
        zero = self.zero[self.layout.unit_of[models]][:, None, :]
        out[np.ix_(models, np.flatnonzero(after))] = np.where(block != 0, block - zero, 0.0)
        return out

    def _explain_away(self, labels: np.ndarray, evidence: np.ndarray) -> np.ndarray:
        """A unit's alarm is reported healthy while another unit's alarm that began earlier names
        a fault and either that one's evidence (active energy over its threshold) is
        ``explain_away`` times this one's or this one is ``unknown``: a fault's effect reaching
        the unit through the loop (the rotor moved under a coil), which its models were not made
        for. A weaker second fault is then missed while the first lasts. An ``unknown`` explains
        nothing away, and an alarm that began as ``unknown`` begins again where it first names a
        fault: it is no diagnosis, and a fault's consequences often show first as other units'
        unknowns (a sensor signal lost over a few ms moves the rotor under the coils; an amplifier
        whose bias drives it to its rail shows only after the rail, the rotor already moved)."""
        out = np.empty_like(labels)
        _explain_away(
            labels,
            evidence,
            self.unknown,
            self.explains,
            self.began,
            self.named,
            self.quiet,
            self.s.memory,
            self.t_first,
            float(self.s.explain_away),
            out,
        )
        return out

    def _hold(self, raw_labels: np.ndarray) -> np.ndarray:
        """A fault label stays through up to ``hold`` samples that look healthy."""
        out = np.empty_like(raw_labels)
        _hold(raw_labels, self.last, self.since, int(self.s.hold), out)
        return out


# The two sample-by-sample recursions of the decisions, compiled: they carry a unit's state from
# one sample to the next, so they do not vectorise over samples (in numpy: a Python loop per sample).
@numba.njit(cache=True)
def _explain_away(
    labels, evidence, unknown, explains, began, named, quiet, settle, t_first, factor, out
):  # pragma: no cover
    """``BandFilter._explain_away`` over samples ``labels (n, U)``; updates ``began``, ``named``
    and ``quiet`` in place. An alarm's start is kept through gaps shorter than ``settle`` samples:
    a fault that a unit's models explain only at times (a coil short away from its trained
    size) is still the first alarm, not a newer one that any later consequence explains away."""
    n, U = labels.shape
    for i in range(n):
        on = 0
        for u in range(U):
            if labels[i, u] != 0:
                on += 1
                quiet[u] = 0
                name = labels[i, u] != unknown[u]
                if began[u] < 0 or (name and not named[u]):
                    began[u] = t_first + i
                named[u] = named[u] or name
            else:
                quiet[u] += 1
                if quiet[u] >= settle:
                    began[u], named[u] = -1, False
            out[i, u] = labels[i, u]
        if on < 2:
            continue
        for u in range(U):
            if labels[i, u] == 0:
                continue
            for w in range(U):
                earlier = explains[w] and labels[i, w] != 0 and labels[i, w] != unknown[w] and began[w] < began[u]
                if earlier and (evidence[i, w] >= factor * evidence[i, u] or labels[i, u] == unknown[u]):
                    out[i, u] = 0
                    break


@numba.njit(cache=True)
def _hold(raw, last, since, hold, out):  # pragma: no cover (compiled)
    """``BandFilter._hold`` over samples ``raw (n, U)``; updates ``last`` and ``since`` in place."""
    n, U = raw.shape
    for i in range(n):
        for u in range(U):
            if raw[i, u] == 0 and last[u] != 0 and since[u] < hold:
                out[i, u] = last[u]
                since[u] += 1
            else:
                out[i, u] = raw[i, u]
                since[u] = 0
                last[u] = raw[i, u]


def noise_power(rows: np.ndarray) -> np.ndarray:
    """Per unit the white-noise power of residual rows ``(n, U, O)`` (summed over outputs), from
    the MAD of their first differences (a slow mismatch between model and plant cancels)."""
    if len(rows) < 8:
        return np.full(rows.shape[1], np.nan)
    diff = np.diff(rows, axis=0)
    mad = 1.4826 * np.median(np.abs(diff - np.median(diff, axis=0)), axis=0)  # (U, O)
    return (mad**2 / 2).sum(-1)


def residuals(layout: Any, pred: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Every model's residual ``(M, n, O)`` in its unit's calibration noise units (0 where a
    model's taps are not all there, and where a clipped output is at its rail: no model of the
    unit's own behaviour holds there, healthy or faulty, and its residual of thousands of noise
    units would fill every fit's memory)."""
    sigma = layout.sigma[layout.unit_of][:, None, :]
    mask = layout.out_mask[layout.unit_of][:, None, :] * ~layout.at_rail(target)[layout.unit_of]
    return np.nan_to_num((target[layout.unit_of] - pred) / sigma) * mask


def calibrate(
    layout: Any, nominal: list[np.ndarray], spread: list[np.ndarray], settings: BandSettings, denoiser: Any
) -> BandCalibration:
    """A :class:`BandCalibration` from the residuals ``(M, T, O)`` of fault-free runs of the
    nominal plant and of healthy units drawn within the spread (``denoiser()``: a fresh one)."""
    U = len(layout.base)
    F = max(int((layout.unit_of == u).sum()) - 1 for u in range(U))
    # Without restarts: calibrating with bands of 0, every mode is a candidate and the memories
    # would restart where no diagnosis would.
    settings = dataclasses.replace(settings, restart=False)
    start = max(settings.warmup, settings.noise_from) + settings.window  # every labelled sample with filled taps
    inf = np.full(U, np.inf)

    def never() -> np.ndarray:  # a test that never fires (a fresh array each: none shares another's)
        return np.full((U, F), np.inf)

    blind = BandCalibration(np.ones(U), inf, inf, np.zeros((U, F)), np.zeros((U, F)), inf, never(), never())
    envelope, envelope_long, powers = np.zeros(U), np.zeros(U), []
    for raw in nominal:
        f = BandFilter(layout, blind, settings, denoiser()).fits(raw)
        envelope = np.maximum(envelope, f["E"][start:].max(axis=0, initial=0.0))
        envelope_long = np.maximum(envelope_long, f["E_long"][start + settings.memory :].max(axis=0, initial=0.0))
        inside = slice(settings.noise_from, settings.noise_to)
        powers.append(noise_power(np.moveaxis(raw[layout.base][:, inside], 1, 0)))
    power = np.nanmedian(np.array(powers), axis=0) if powers else np.ones(U)
    power = np.where(np.isfinite(power) & (power > 0), power, 1.0)
    zeros = np.zeros((U, F))
    cal = BandCalibration(power, envelope, envelope, zeros, zeros, envelope_long, zeros, never())
    if settings.active_long and spread:
        # The long window looks for a persistent residual beyond what healthy units make (the
        # spread moves the currents that hold the rotor as a sensor bias of a few um would):
        # its envelope is the spread runs'.
        highs = [BandFilter(layout, cal, settings, denoiser()).fits(raw)["E_long"] for raw in spread]
        highs = [h[start + settings.memory :].max(axis=0, initial=0.0) for h in highs]
        cal.envelope_long = np.maximum(envelope_long, _tail(np.array(highs)))
    extra = (*(("_joint",) if settings.joint else ()), *(("_ramp",) if settings.ramps else ()))
    top, runs = envelope.copy(), {k: [] for k in ("", "_short", *extra)}
    for raw in spread or nominal:
        f = BandFilter(layout, cal, settings, denoiser()).fits(raw)
        top = np.maximum(top, f["E"][start:].max(axis=0, initial=0.0))
        for suffix, highs in runs.items():
            low = np.maximum(np.abs(f["a" + suffix]) - settings.z * f["se" + suffix], 0.0)[start:]
            low[~f["active"][start:]] = 0.0
            highs.append(low.max(axis=0, initial=0.0))
    bands = {k: _tail(np.array(v)) if v else np.zeros((U, F)) for k, v in runs.items()}
    bands.setdefault("_joint", never())  # no joint fit: no joint test
    bands.setdefault("_ramp", never())  # no ramps: no ramp test
    return BandCalibration(
        power, envelope, top, bands[""], bands["_short"], cal.envelope_long, bands["_joint"], bands["_ramp"]
    )


def _tail(highs: np.ndarray) -> np.ndarray:
    """A band from the healthy runs' largest sizes ``(runs, ...)``: their largest, or their mean
    plus ``TAIL_SIGMAS`` standard deviations where that is more. A few dozen units drawn
    within the spread seldom reach its corners, where a plant's parameters all err one way:
    the largest of 16 runs is the 94th percentile of a run's largest size, and a held-out
    unit beyond it is a false alarm."""
    spread = highs.std(axis=0, ddof=1) if len(highs) > 1 else 0.0
    return np.maximum(highs.max(axis=0), highs.mean(axis=0) + TAIL_SIGMAS * spread)
