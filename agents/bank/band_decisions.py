"""One episode of the fault model bank's size-band decisions (``decision="band"``).

The decisions themselves are :class:`~agents.bank.bands.BandFilter`'s, per sample; this is what
a diagnoser adds around them: the sample history the models' taps need, the models' residuals
fed to the filter block by block (or the whole episode at once, with the same labels), and the
unit labels mapped to component labels.
"""

from __future__ import annotations

import numpy as np

from agents.bank.bands import BandFilter, residuals
from agents.bank.config import BankConfig
from agents.bank.models import BankModels


class BandDecisions:
    """One episode of size-band decisions over fitted ``models`` (with size bands), with the
    decision settings of ``config``."""

    def __init__(self, models: BankModels, config: BankConfig):
        self.models, self.schema = models, models.schema
        self.collected = models.config.collected  # the layout's
        self.band = BandFilter(models, models.bands, models.band_settings(config), models.config.denoiser())
        self.unit_labels = np.zeros(len(models.units), np.int64)
        self.last_labels: np.ndarray | None = None
        self._history = np.zeros((models.layout.lead_in, len(models.layout.schema.signals)))  # before the first sample
        self._sensing = None if models.sensing is None else models.sensing.stream()
        self._t = 0

    def predict(self, obs: np.ndarray) -> np.ndarray:
        self.push(np.asarray(obs, dtype=np.float64)[-self.schema.decision_interval :])
        return self.last_labels

    def push(self, new: np.ndarray) -> None:
        """Decide on the next samples ``new (k, S)``: :attr:`last_labels` after the last, and the
        filter's fits of it in ``band.fit``."""
        k = len(new)
        if self._sensing is not None:
            new = self._sensing.push(new)
        self._history = np.vstack([self._history, new])[-(self.models.max_lag + k) :]
        self._t += k
        pred, target = self.models.predict_all(self._history)
        labels = self.band.step(residuals(self.models, pred[:, -k:], target[:, -k:]))
        self.unit_labels = labels[-1]
        self.last_labels = self.component_labels(labels[-1:], self.band.worst[-1:])[0]

    def episode_fits(self, signals: np.ndarray) -> dict[str, np.ndarray]:
        """The filter's fits at every sample of a whole episode ``signals (T, S)`` from this fresh
        state (what :meth:`push` leaves in ``band.fit`` after each sample)."""
        pred, target = self.models.predict_all(self.models.sensed(np.asarray(signals, np.float64)), from_start=True)
        return self.band.fits(residuals(self.models, pred, target))

    def predict_episode(self, signals: np.ndarray) -> np.ndarray:
        """All decisions of the episode ``signals (T, S)``, ``(T // K, C)``: the labels of
        ``predict()`` on each window (the filter runs per sample either way)."""
        K = self.schema.decision_interval
        signals = np.asarray(signals, dtype=np.float64)
        n = len(signals) // K
        pred, target = self.models.predict_all(self.models.sensed(signals[: n * K]), from_start=True)
        labels = self.band.step(residuals(self.models, pred, target))[K - 1 :: K]
        self._t = n * K
        decisions = self.component_labels(labels, self.band.worst[K - 1 :: K])
        self.last_labels = decisions[-1] if n else np.zeros(len(self.schema.components), np.int64)
        if n:
            self.unit_labels = labels[-1]
        return decisions

    def explain(self) -> str:
        band = self.band
        if not band.fit:
            return "no samples seen yet"
        f, parts = band.fit, []
        for u, unit in enumerate(self.models.units):
            label = int(self.unit_labels[u])
            name = unit.modes[label] if label < len(unit.modes) else "unknown"
            if not f["active"][u]:
                parts.append(f"{unit.name}: {name} (residual within the noise)")
                continue
            own = band.models[u][1:]  # the unit's fault models, in the fits' order
            fits = ", ".join(
                f"{self.models.model_name(m).split('.', 1)[1]} size {f['a'][u, i]:+.2f}x "
                f"(left {100 * f['J_ramp'][u, i] / max(f['ee'][u], 1e-12):.0f}%)"
                for i, m in enumerate(own)
            )
            parts.append(f"{unit.name}: {name} (energy {f['E'][u]:.3g} noise units; {fits})")
        return "; ".join(parts)

    def component_labels(self, unit_labels: np.ndarray, worst: np.ndarray) -> np.ndarray:
        """Component labels ``(n, C)`` of unit labels ``(n, U)``: the same for a distributed bank;
        a collected bank's system state as its components' labels, its ``unknown`` on the
        component of the output that strays most (``worst (n, U)``)."""
        if not self.collected:
            return unit_labels
        schema, outputs = self.schema, self.models.units[0].outputs
        out = np.zeros((len(unit_labels), len(schema.components)), np.int64)
        for i, (state, o) in enumerate(zip(unit_labels[:, 0], worst[:, 0], strict=True)):
            if state < len(schema.system_states):
                out[i] = schema.state_labels(int(state))
            else:
                c = next(c for c, comp in enumerate(schema.components) if outputs[o] in comp.outputs)
                out[i, c] = schema.components[c].unknown
        return out
