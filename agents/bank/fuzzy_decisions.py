"""The fault model bank's decisions: from the residual energies of its models to labels.

Per decision (K samples), causally: the fuzzy likelihood of every mode, then per unit the
sequential part: a healthy unit leaves healthy only on a clear detection (its windows then
restart once every tap has passed the change, and it is ``unknown`` until isolated), after
which the most likely mode wins with hysteresis; alarms explained by another unit's (the
seed's "unknown input") are reported healthy. ``predict_episode`` gives the labels of
step-by-step ``predict`` in one vectorised pass.

:class:`FuzzyDecisions` is one episode of them: its state, over the fitted
:class:`~agents.bank.models.BankModels` (the layout and the residual pipeline) and the
settings it was started with; :class:`~agents.bank.diagnoser.ModelBankDiagnoser` starts one
at every ``reset()`` with ``decision="fuzzy"``.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from agents.bank.config import BankConfig
from agents.bank.fuzzy import INF, Mamdani
from agents.bank.models import BankModels
from fdd_envs.core.schema import UNKNOWN

# Terms of the fuzzy inputs: x (residual energy over its fault-free level), the gap to the
# smallest x (log2 of (x + 1) / (min x + 1)), the trend of log2 x per window; and the likelihood output on [0, 1].
FUZZY_INPUTS = {
    "residual": {"small": (-INF, -INF, 1.0, 2.0), "medium": (1.0, 2.0, 4.0, 8.0), "large": (4.0, 8.0, INF, INF)},
    "gap": {"near": (-INF, -INF, 1.0, 2.0)},
    "trend": {"falling": (-INF, -INF, -1.0, -0.25), "rising": (0.25, 1.0, INF, INF)},
}
FUZZY_OUTPUT = {"low": (-INF, -INF, 0.1, 0.4), "medium": (0.25, 0.5, 0.5, 0.75), "high": (0.6, 0.9, INF, INF)}
FUZZY_RULES = (
    "residual small and gap near -> high",
    "residual small and gap not near -> medium",
    "residual medium and gap near and trend falling -> medium",
    "residual medium and trend not falling -> low",
    "residual large -> low",
)
#: The classifier of those terms and rules (it keeps no state between calls).
FUZZY = Mamdani(FUZZY_INPUTS, FUZZY_OUTPUT, FUZZY_RULES)


MIN_WINDOW = 3  # samples in a restarted energy window before it decides
ENDED_FOR = 5  # decisions in a row a fault must look over before its onset label clears
HEALTHY_FIT = 0.8  # likelihood of a healthy model that fits (the "high" rule fires ~0.86)
RECOVERY = 4  # spans of the models' memory the plant takes to recover from a fault's end
UNKNOWN_RECOVERY = 16  # spans after a fault's end in which an unexplained alarm elsewhere is its echo
# (AMB, 85-sample spans: a coil's alarm 930 samples after an amplifier gain's end, the rotor still
# 35 um off; a plant differs from its fault-free twin for 1850-2870 samples after a fault ends)
CONFIRM = 3  # decisions in a row an alarm that followed another's must be isolated to be shown
CHUNK = 128  # decisions per vectorised pass of predict_episode (a restart redoes at most one)


class _ChunkFuzzy:
    """The fuzzy classifier over a chunk's decisions ``x, trend (N, M)``, run for a unit's
    models only from the first decision that needs them: in most decisions most units are
    healthy and read no likelihoods. Rows not yet needed stay zero."""

    def __init__(self, bank: FuzzyDecisions, x: np.ndarray, trend: np.ndarray):
        self.bank, self.x, self.trend = bank, x, trend
        self.like, self.gap = np.zeros_like(x), np.zeros_like(x)
        self.strengths = np.zeros((*x.shape, len(bank.fuzzy.rules)))
        self.first = np.full(len(bank.units), len(x))  # per unit, the first row done

    def rows(self, i: int, units: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Row ``i`` of the likelihoods, strengths and gaps, done for ``units`` (None: all)."""
        todo = np.flatnonzero(self.first > i) if units is None else units[self.first[units] > i]
        if len(todo) == len(self.first):  # every unit: in one call
            rows = slice(i, int(self.first.max()))
            self.like[rows], self.strengths[rows], self.gap[rows] = self.bank._fuzzy(self.x[rows], self.trend[rows])
            self.first[:], todo = i, ()
        for u in todo:
            rows, own = slice(i, int(self.first[u])), self.bank._models_of(u)
            done = self.bank._fuzzy(self.x[rows, own], self.trend[rows, own], u)
            self.like[rows, own], self.strengths[rows, own], self.gap[rows, own] = done
            self.first[u] = i
        return self.like[i], self.strengths[i], self.gap[i]


class FuzzyDecisions:
    """One episode of the Mamdani decisions (see the module docstring) over fitted ``models``,
    with the decision settings of ``config``; each decision is appended to ``trace`` when it is
    a list (``t``: samples so far)."""

    def __init__(self, models: BankModels, config: BankConfig, trace: list[dict[str, Any]] | None = None):
        self.models, self.config, self.schema, self.trace = models, config, models.schema, trace
        self.fuzzy = FUZZY
        # The layout, read at every decision (the models' arrays; nothing here changes them).
        self.units, self.unit_of, self.base = models.units, models.unit_of, models.base
        self.unit_lag, self.max_lag = models.unit_lag, models.max_lag
        self.collected = models.config.collected
        self.last_labels: np.ndarray | None = None
        self._history = np.zeros((0, len(self.schema.signals)))
        self._t = 0
        self._strengths: np.ndarray | None = None  # the rule strengths of the last likelihoods
        self._filters = models.new_filters()
        self._unit_labels = np.zeros(len(self.units), np.int64)
        self._n_modes = np.array([len(unit.modes) for unit in self.units])  # a label this high: unknown
        self._by_onset = np.zeros(len(self.units), bool)  # its label came from an onset signature
        self._ended_for = np.zeros(len(self.units), np.int64)  # decisions it has looked over (see ENDED_FOR)
        self._likelihood = np.zeros(len(self.unit_of))
        self._restart_at = np.full(len(self.units), -1)  # sample at which a unit's windows restart
        self._hold_until = np.zeros(len(self.units), np.int64)  # no decision before this sample
        self._onset = np.full(len(self.units), -1)  # sample at which a unit left healthy
        self._onset_gap = [np.full(len(u.modes), np.inf) for u in self.units]  # its onset's fit per mode
        self._peak = np.zeros(len(self.units))  # its largest healthy-model x since
        self._onset_x = np.zeros(len(self.units))  # its healthy-model x at the onset
        self._raised_at = np.full(len(self.units), -1)  # sample at which its last alarm was raised
        self._explained = np.zeros(len(self.units), bool)  # its alarm, since raised, is another's
        self._isolated_for = np.zeros(len(self.units), np.int64)  # decisions in a row with a fault label
        self._cleared = np.full(len(self.units), -(10**9))  # sample at which its last alarm cleared
        self._last: dict[str, np.ndarray] = {}
        self._noise_scale = np.ones_like(models.sigma)  # (U, O) this episode's noise over the calibration's
        self._abs_sum, self._abs_n = np.zeros_like(models.sigma), 0  # healthy |residual| before the filters start

    def predict(self, obs: np.ndarray) -> np.ndarray:
        schema = self.schema
        K = schema.decision_interval
        new = np.asarray(obs, dtype=np.float64)[-K:]
        self._history = np.vstack([self._history, new])[-(self.max_lag + K) :]
        self._restart_due(self._t)
        self._t += K
        feed = self._feed_from()
        if self._t <= feed:  # long before the first decision: nothing to filter yet
            if self._t > feed - self.config.adapt_noise:
                pred, target = self.models.predict_all(self._history)
                self._add_noise(pred[:, -K:], target[:, -K:])
            if self._t == feed:
                self._set_noise_scale()
            self.last_labels = np.zeros(len(schema.components), np.int64)
            return self.last_labels
        pred, target = self.models.predict_all(self._history)
        out = self.models.energies(
            pred[:, None, -K:], target[:, None, -K:], self._filters, np.array([K - 1]), self._noise_scale
        )
        last = {k: v[0, -1] for k, v in out.items()}
        if self._t > max(self.max_lag, schema.warmup):
            self._likelihood, self._strengths, gap = self._fuzzy(last["x"], last["trend"])
            self._update(last["x"], self._likelihood, gap, last["em"])
        self._last = last
        self.last_labels = self._component_labels()
        self._record()
        return self.last_labels

    def predict_episode(self, signals: np.ndarray) -> np.ndarray:
        """All decisions of an episode ``signals (T, S)`` at once, ``(T // K, C)``: the labels
        of ``predict()`` on each window of a fresh episode, ~50x faster.

        The networks run once over the episode, the filters and the fuzzy classifier over
        ``CHUNK`` decisions at a time: a detection restarts some windows at a later sample, so
        the filters are rewound to that sample (from the chunk's snapshot) and go on from there.
        """
        schema = self.schema
        K = schema.decision_interval
        signals = np.asarray(signals, dtype=np.float64)
        n = len(signals) // K
        decisions = np.zeros((n, len(schema.components)), np.int64)
        feed = self._feed_from()
        b = feed // K  # the blocks before are all healthy, unfiltered (as in predict)
        quiet = max(0, feed - self.config.adapt_noise) // K * K  # the noise window's first sample
        offset = max(0, min(b * K, quiet) - self.max_lag)
        pred, target = self.models.predict_all(signals[offset : n * K])
        if self.config.adapt_noise and feed <= n * K:
            self._add_noise(pred[:, quiet - offset : feed - offset], target[:, quiet - offset : feed - offset])
            self._set_noise_scale()
        gate = max(self.max_lag, schema.warmup)
        first = b * K - offset
        # No restart reaches the denoiser and the products: once over the episode, in pieces of
        # a chunk (a whole episode's temporaries would fall out of the cache).
        pieces = [
            self.models.products(
                pred[:, None, s : s + CHUNK * K],
                target[:, None, s : s + CHUNK * K],
                self._filters["denoise"],
                self._noise_scale,
            )
            for s in range(first, n * K - offset, CHUNK * K)
        ]
        products = {k: np.concatenate([piece[k] for piece in pieces], axis=1) for k in pieces[0]} if pieces else {}
        while b < n:
            self._restart_due(b * K)
            stop = min(n, b + CHUNK)
            start, snapshot = b * K - offset - first, copy.deepcopy(self._filters)
            ends = np.arange(1, stop - b + 1) * K - 1  # each block's last sample in the chunk
            out = self.models.windows(
                {k: v[:, start : start + len(ends) * K] for k, v in products.items()}, self._filters, ends
            )
            x, trend = out["x"][0], out["trend"][0]
            # A block where every unit is and stays healthy changes no state: skip its work,
            # the fuzzy classifier included until a unit leaves healthy (the last block is kept
            # for explain() and confidence()).
            trigger = (x[:, self.base] >= self.config.detect).any(axis=1)
            trigger[-1] |= stop == n
            fuzzy = _ChunkFuzzy(self, x, trend)
            restart = None
            pending = self._restart_at[self._restart_at >= 0]
            next_restart = int(pending.min()) if len(pending) else None
            for i, block in enumerate(range(b, stop)):
                if i and next_restart is not None and next_restart <= block * K:
                    restart = block
                    break
                self._t = (block + 1) * K
                if self.trace is None and not trigger[i] and not self._unit_labels.any():
                    continue  # decisions[block] stays healthy
                if self._t > gate:
                    # Only a unit off healthy reads its likelihoods, but all are kept for the
                    # last decision (explain(), confidence()) and the trace.
                    every = self.trace is not None or block == n - 1
                    like, strengths, gap = fuzzy.rows(i, None if every else np.flatnonzero(self._unit_labels))
                    self._likelihood, self._strengths = like, strengths
                    if self._update(x[i], like, gap, out["em"][0, i]):
                        pending = self._restart_at[self._restart_at >= 0]
                        next_restart = int(pending.min())
                if self.trace is not None or self.collected or block == n - 1:  # who reads it
                    self._last = {k: v[0, i] for k, v in out.items()}
                decisions[block] = self._component_labels()
                self.last_labels = decisions[block]
                self._record()
            if restart is None:
                b = stop
                continue
            self._filters = snapshot  # rewind to the restart's sample
            end = start + (restart - b) * K
            self.models.windows({k: v[:, start:end] for k, v in products.items()}, self._filters, ends[: restart - b])
            b = restart
        self.last_labels = decisions[-1] if n else np.zeros(len(schema.components), np.int64)
        return decisions

    def _feed_from(self) -> int:
        """The first sample the filters see: one energy window and the denoiser's span before
        the first decision (a multiple of K, the same for ``predict`` and ``predict_episode``)."""
        schema = self.schema
        K, p = schema.decision_interval, self.models.config  # the filters' spans
        settle = p.wavelet_length + max(p.window, *self.models.memories()) + K
        return max(0, max(self.max_lag, schema.warmup) - settle) // K * K

    def _add_noise(self, pred: np.ndarray, target: np.ndarray) -> None:
        """Accumulate the healthy models' |residual| (calibration noise units) of a block."""
        r = (target - pred[self.base]) / self.models.sigma[:, None, :]  # (U, n, O)
        ok = np.isfinite(r).all(axis=(0, 2))
        self._abs_sum += np.abs(r[:, ok]).sum(axis=1)
        self._abs_n += int(ok.sum())

    def _set_noise_scale(self) -> None:
        """The noise unit scaled up where this episode is noisier than the calibration
        (mean |r| sqrt(pi/2) estimates sigma for Gaussian noise)."""
        if self._abs_n:
            self._noise_scale = np.maximum(1.0, self._abs_sum / self._abs_n * np.sqrt(np.pi / 2))

    def _record(self) -> None:
        if self.trace is not None:
            self.trace.append(
                {**self._last, "t": self._t, "likelihood": self._likelihood.copy(), "labels": self.last_labels.copy()}
            )

    def _restart_due(self, first: int) -> None:
        """Restart the energy windows of the units due by sample ``first`` (a block's first)."""
        due = (self._restart_at >= 0) & (self._restart_at <= first)
        if due.any():
            models = np.isin(self.unit_of, np.flatnonzero(due))
            self._filters["ed"].restart(models)
            self._filters["dd"].restart(models)
            for which, ed_mean, dd_mean in self._filters["long"]:
                ed_mean.restart(models[which])
                dd_mean.restart(models[which])
            self._filters["ee"].restart(due)
            self._restart_at[due] = -1

    def _fuzzy(
        self, x: np.ndarray, trend: np.ndarray, unit: int | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Likelihoods, rule strengths and gaps of ``x (..., M)`` (vectorised over blocks), or
        of one unit's models ``x (..., M_u)``."""
        gap = np.empty_like(x)
        for u in range(len(self.units)) if unit is None else [unit]:
            own = self._models_of(u) if unit is None else slice(None)
            gap[..., own] = np.log2((x[..., own] + 1.0) / (x[..., own].min(axis=-1, keepdims=True) + 1.0))
        like, strengths = self.fuzzy.infer(residual=x, gap=gap, trend=trend)
        return like, strengths, gap

    def _models_of(self, u: int) -> slice:
        """The models of unit ``u`` (contiguous, healthy first)."""
        return slice(int(self.base[u]), int(self.base[u]) + len(self.units[u].modes))

    def _update(self, x: np.ndarray, likelihood: np.ndarray, gap: np.ndarray, em: np.ndarray) -> bool:
        """One decision per unit (the sequential part: detection, holds and hysteresis);
        ``em (U, O)``: the healthy residuals' mean over the last window. True if a unit was
        detected (its windows will restart)."""
        p = self.config
        flagged = self._unit_labels != 0
        if flagged.any():
            self._peak[flagged] = np.maximum(self._peak[flagged], x[self.base[flagged]])
        raised = []
        for u, unit in enumerate(self.units):
            if self._t < self._hold_until[u]:
                continue  # isolating: wait for the restarted windows to fill a little
            current = self._unit_labels[u]
            if current == 0:  # a healthy unit leaves healthy only on a clear detection
                if x[self.base[u]] >= p.detect:
                    self._onset_gap[u] = self._onset_gaps(u, em[u])
                    self._unit_labels[u] = self._onset_match(self._onset_gap[u])  # else unknown until isolated
                    self._by_onset[u] = self._unit_labels[u] < len(unit.modes)
                    self._ended_for[u] = 0
                    self._onset[u] = self._raised_at[u] = self._t
                    self._peak[u] = self._onset_x[u] = x[self.base[u]]
                    raised.append(u)
                    self._restart_at[u] = self._t + self.unit_lag[u]
                    self._hold_until[u] = self._t + self.unit_lag[u] + MIN_WINDOW
                continue
            own = self._models_of(u)
            like = likelihood[own]
            if self._by_onset[u]:
                self._onset_hold(u, x, like, em[u])
                continue
            best = int(np.argmax(like - 0.01 * np.minimum(gap[own], 10.0)))  # ties: the smallest residual
            candidate = best if like[best] >= p.unknown_below else len(unit.modes)
            held = like[current] if current < len(unit.modes) else p.unknown_below
            challenger = like[candidate] if candidate < len(unit.modes) else p.unknown_below + p.margin
            if candidate != current and (challenger >= held + p.margin or held < p.unknown_below):
                self._unit_labels[u] = candidate
                if candidate == 0:
                    self._onset[u], self._cleared[u], self._explained[u] = -1, self._t, False
        if raised:  # an alarm raised while a stronger one is on stays explained until it clears
            self._explained[raised] = self._explained_away()[raised]
        isolated = (self._unit_labels > 0) & (self._unit_labels < self._n_modes)
        self._isolated_for = np.where(isolated, self._isolated_for + 1, 0)
        return bool(raised)

    def _onset_hold(self, u: int, x: np.ndarray, like: np.ndarray, em: np.ndarray) -> None:
        """A label from an onset signature: kept while the healthy model explains no better
        (a fault the loop hides leaves it no worse); cleared when the healthy model clearly
        explains better (a fault that shows all along has ended) or by the reverse jump (the
        end of one the loop hides); replaced by another fault mode only when that fits
        clearly better."""
        p, current = self.config, self._unit_labels[u]
        s = self.models.signature[u, current] / self._noise_scale[u]
        ne, ns = np.linalg.norm(em), np.linalg.norm(s)
        reverse = em @ s <= -0.9 * ne * ns and p.a_min <= ne / ns <= p.a_max
        # The healthy model fits and the fault's does not, decision after decision (not just
        # in a transient after the onset, where the fault model can lag).
        ended = like[0] >= HEALTHY_FIT and like[current] < p.unknown_below
        self._ended_for[u] = self._ended_for[u] + 1 if ended else 0
        if (x[self.base[u]] >= p.detect and reverse) or self._ended_for[u] >= ENDED_FOR:
            self._unit_labels[u], self._by_onset[u] = 0, False
            self._onset[u], self._cleared[u], self._explained[u] = -1, self._t, False
            self._hold_until[u] = self._t + RECOVERY * self.unit_lag[u] + MIN_WINDOW  # the echo, the recovery
            return
        held = max(like[current], like[0])
        rivals = like.copy()
        rivals[[0, current]] = -np.inf
        # Where the onset had the size of this mode's signature (within 25%), not by a mode
        # whose signature is twice as far off: a fault model can fit the loop's transient after
        # another fault's onset better (a sensor gain's after a bias, alike there but for the
        # jump's size). A looser onset fit decides nothing (an amplifier failure's at SNR 55),
        # nor does a rival whose signature did not match the onset at all (its loose match).
        gaps = self._onset_gap[u]
        if 0.0 <= gaps[current] <= np.log(1.25):
            rivals[np.isfinite(gaps) & (gaps > gaps[current] + np.log(2.0))] = -np.inf
        best = int(np.argmax(rivals))
        if rivals[best] >= max(held + p.margin, p.unknown_below):
            self._unit_labels[u], self._by_onset[u] = best, False

    @staticmethod
    def _onset_match(gaps: np.ndarray) -> int:
        """The fault mode whose onset signature (``onset_signatures``) the healthy residual's
        mean at a detection matches in direction (cosine >= 0.9) and size (within
        ``[a_min, a_max]``), the nearest in size (``gaps``: :meth:`_onset_gaps`); else
        ``unknown`` (the index after the modes)."""
        gaps = np.where(gaps < 0, np.inf, gaps)  # healthy, and modes without an onset: not found this way
        best = int(np.argmin(gaps))
        return best if np.isfinite(gaps[best]) else len(gaps)

    def _onset_gaps(self, u: int, em: np.ndarray) -> np.ndarray:
        """Per mode of unit ``u``: how far (``|log|`` of the size ratio) the onset ``em`` is from
        the mode's onset signature where it matches (see :meth:`_onset_match`), ``inf`` where
        not; -1 for modes without an onset to speak of in training (and healthy), ``inf`` for
        all without ``onset_signatures``."""
        unit, p = self.units[u], self.config
        gaps = np.full(len(unit.modes), np.inf)
        if not p.onset_signatures:
            return gaps
        gaps[0] = -1.0
        nv = np.linalg.norm(em)
        for i in range(1, len(unit.modes)):
            s = self.models.signature[u, i] / self._noise_scale[u]  # in this episode's noise units
            ns = np.linalg.norm(s)
            if ns < p.detect**0.5:
                gaps[i] = -1.0  # no onset to speak of in training
            elif nv > 0 and em @ s / (ns * nv) >= 0.9 and p.a_min <= nv / ns <= p.a_max:
                gaps[i] = abs(np.log(nv / ns))
        return gaps

    def _explained_away(self) -> np.ndarray:
        """Per unit: its alarm is now another's consequence (see ``explain_away``)."""
        ratio = self.config.explain_away
        on = self._onset >= 0
        if ratio is None or not on.any():
            return np.zeros(len(self.units), bool)
        recent = self._recently_cleared()  # a cleared alarm still explains (an open coil's current: 100 samples)
        if on.sum() + recent.sum() < 2:
            return np.zeros(len(self.units), bool)
        earlier = recent[None, :] | (on[None, :] & (self._onset[None, :] <= self._onset[:, None]))  # [u, w]
        stronger = self._peak[None, :] >= ratio * self._peak[:, None]
        np.fill_diagonal(earlier, False)
        return on & (earlier & stronger).any(axis=1)

    def _follows_another(self) -> np.ndarray:
        """Per unit with an alarm: another unit's alarm came first (raised before it, or at the
        same decision with a larger residual) and is on, or ended within the recovery."""
        raised, onset = self._raised_at, self._onset
        first = (raised[None, :] < onset[:, None]) | (
            (raised[None, :] == onset[:, None]) & (self._onset_x[None, :] > self._onset_x[:, None])
        )  # [u, w]: w's (last) alarm came first
        on = onset >= 0
        return on & (first & (on | self._recently_cleared(UNKNOWN_RECOVERY))[None, :]).any(axis=1)

    def _unknown_consequence(self) -> np.ndarray:
        """Per unit: its alarm follows another's, now, and it is not (or not yet for ``CONFIRM``
        decisions) isolated; see ``explain_unknown``."""
        on = self._onset >= 0
        if not self.config.explain_unknown or not on.any():
            return np.zeros(len(self.units), bool)
        return on & (self._isolated_for < CONFIRM) & self._follows_another()

    def _recently_cleared(self, spans: int = RECOVERY) -> np.ndarray:
        """Per unit: its last alarm cleared within ``spans`` of the models' memory, so that its
        effect can still be in the others' taps while the plant recovers."""
        p = self.models.config  # the filters' spans
        within = spans * (self.max_lag + p.window + p.wavelet_length)
        if self._t - self._cleared.max() > within:  # the common case, in one reduction
            return np.zeros(len(self.units), bool)
        return (self._onset < 0) & (self._t - self._cleared <= within)

    def _component_labels(self) -> np.ndarray:
        schema = self.schema
        if not self.collected:
            if not self._unit_labels.any():
                return self._unit_labels.copy()
            hidden = self._explained | self._explained_away() | self._unknown_consequence()
            return np.where(hidden, 0, self._unit_labels)
        state = int(self._unit_labels[0])
        if state < len(schema.system_states):
            return schema.state_labels(state)
        # Unknown to the plant's bank: blame the component whose outputs stray most.
        labels = np.zeros(len(schema.components), np.int64)
        e = np.abs(self._last["e"][0]) if "e" in self._last else np.zeros(self.models.n_out)
        worst = self.units[0].outputs[int(np.argmax(e))]
        c = next(i for i, comp in enumerate(schema.components) if worst in comp.outputs)
        labels[c] = schema.components[c].unknown
        return labels

    def confidence(self) -> list[np.ndarray]:
        """Per component, the likelihoods (and ``1 - best`` for unknown), normalised."""
        schema = self.schema
        like = self._likelihood
        out = []
        for c, comp in enumerate(schema.components):
            if self.collected:
                w = np.zeros(len(comp.labels))
                for s, (name, mode) in enumerate(schema.system_states):
                    i = comp.mode_index(mode) if name == comp.name else 0  # a fault elsewhere: c healthy
                    w[i] = max(w[i], like[s])
            else:
                w = np.r_[like[self.unit_of == c], 0.0]
            w[-1] = max(0.0, 1.0 - w[:-1].max())
            out.append(w / w.sum() if w.sum() > 0 else np.eye(len(comp.labels))[0])
        return out

    def explain(self) -> str:
        if not self._last:
            return "no samples seen yet"
        parts = []
        rules = self.fuzzy.rules
        for u, unit in enumerate(self.units):
            own = np.flatnonzero(self.unit_of == u)
            label = self._unit_labels[u]
            name = unit.modes[label] if label < len(unit.modes) else UNKNOWN
            ranked = ", ".join(
                f"{unit.modes[i]} x={self._last['x'][m]:.2g}"
                + (f" a={self._last['a'][m]:+.2f}" if i else "")
                + f" L={self._likelihood[m]:.2f}"
                for i, m in enumerate(own)
            )
            why = ""
            if label < len(unit.modes) and self._strengths is not None:
                w = self._strengths[own[label]]
                why = f"; rule: {rules[int(np.argmax(w))]} ({w.max():.2f})"
            parts.append(f"{unit.name}: {name} ({ranked}{why})")
        return "; ".join(parts)
