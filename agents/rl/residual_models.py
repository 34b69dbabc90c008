"""Residual generators: a window of measured signals -> per-component residuals in noise units.

A reinforcement-learning diagnoser can act on residuals instead of raw signals (a hybrid: the
learned decision sits on top of analytic redundancy). Anything with the small
:class:`ResidualModel` interface serves; :class:`ArxResiduals` (one ARX model per component,
fitted on fault-free runs, as the CUSUM baseline does) is the one built in. A trained fault
model bank's fits come in beside them instead (``bank_evidence``: :mod:`agents.rl.bank_evidence`).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from agents.base import EnvMaker
from agents.common.arx import ArxModel
from agents.common.onset_fits import EVIDENCE, onset_fits
from agents.common.rollout import collect
from fdd_envs import PlantSchema


@runtime_checkable
class ResidualModel(Protocol):
    """Maps a window of signals to residuals; fitted before use.

    A model may also have ``residuals_batch(windows)``: ``(n, W, n_signals)`` ->
    ``(n, W, n_residuals)``, the same numbers for every window at once. The encoder of a vector
    env calls it, when it is there, once per step instead of :meth:`residuals` once per copy
    (a Python loop over the copies at every step of training); it is optional. So is
    ``evidence_batch(windows)`` with ``n_evidence``: ``(n, W, n_signals)`` -> ``(n, n_evidence)``,
    features of the whole window (an encoder's ``evidence_window`` asks for it).
    """

    n_residuals: int  # residual channels (columns of :meth:`residuals`)

    def residuals(self, window: np.ndarray) -> np.ndarray:
        """``(W, n_signals)`` signals -> ``(W, n_residuals)`` residuals in noise units (NaN where
        a row has too little history)."""
        ...

    def get_state(self) -> dict[str, np.ndarray]: ...

    def set_state(self, state: dict[str, np.ndarray]) -> None: ...


class ArxResiduals:
    """Two residuals per output of every component, from ARX models fitted on fault-free runs
    (distributed: a component's model sees only its own inputs), in noise units:

    - the one-step prediction error, divided by its fault-free standard deviation: white-ish,
      fast to react, but a gain fault shows in it only as much as the input moves;
    - the output error over the window (the model driven by the inputs alone from the
      window's start), divided by the same sigma: a gain fault leaves ``(g - 1)`` times the
      forced response, a bias a step response, both far above the noise.

    Columns: the one-step residuals of all outputs, then their output errors.

    Args:
        schema: the plant.
        na: output lags; nb: input lags (0..nb).
    """

    def __init__(self, schema: PlantSchema, na: int = 2, nb: int = 2):
        for name, value in (("na", na), ("nb", nb)):
            if not isinstance(value, int) or value < 0:
                raise ValueError(f"ArxResiduals {name} must be a non-negative integer, got {value!r}")
        self.schema = schema
        self.models = [ArxModel(na, nb) for _ in schema.components]
        self.sigma: list[np.ndarray] = []
        self._x = [schema.signal_index(c.inputs) for c in schema.components]
        self._y = [schema.signal_index(c.outputs) for c in schema.components]

    @property
    def n_residuals(self) -> int:
        return 2 * sum(len(c.outputs) for c in self.schema.components)

    def fit(self, make: EnvMaker, seeds: range) -> ArxResiduals:
        """Fit on fault-free runs of the given seeds (past the warm-up)."""
        runs = collect(make, seeds, [[]] * len(seeds))
        warmup = self.schema.warmup
        self.sigma = []
        for model, x, y in zip(self.models, self._x, self._y, strict=True):
            xs, ys = list(runs.signals[..., x]), list(runs.signals[..., y])
            model.fit(xs, ys, start=warmup)
            r = np.concatenate([model.residual(a, b)[warmup:] for a, b in zip(xs, ys, strict=True)])
            sigma = np.nanstd(r, axis=0)
            self.sigma.append(np.where(sigma > 0, sigma, 1e-12))
        return self

    def residuals(self, window: np.ndarray) -> np.ndarray:
        if not self.sigma:
            raise RuntimeError("fit the residual model first")
        one_step, output_error = [], []
        for m, x, y, s in zip(self.models, self._x, self._y, self.sigma, strict=True):
            inputs, outputs = window[:, x], window[:, y]
            one_step.append(m.residual(inputs, outputs) / s)
            e = outputs - m.simulate(inputs, outputs, m.max_lag)
            e[: m.max_lag] = np.nan
            output_error.append(e / s)
        return np.hstack(one_step + output_error)

    def residuals_batch(self, windows: np.ndarray) -> np.ndarray:
        """:meth:`residuals` of every window of ``(n, W, S)`` at once, ``(n, W, n_residuals)``:
        a vector env's copies in a few numpy calls per component, not a loop over them."""
        if not self.sigma:
            raise RuntimeError("fit the residual model first")
        one_step, output_error = [], []
        for m, x, y, s in zip(self.models, self._x, self._y, self.sigma, strict=True):
            inputs, outputs = windows[..., x], windows[..., y]
            one_step.append(m.residual_batch(inputs, outputs) / s)
            e = outputs - m.simulate_batch(inputs, outputs, m.max_lag)
            e[:, : m.max_lag] = np.nan
            output_error.append(e / s)
        return np.concatenate(one_step + output_error, axis=2)

    @property
    def n_evidence(self) -> int:
        return 2 * len(EVIDENCE) * sum(len(c.outputs) for c in self.schema.components)

    def evidence_batch(self, windows: np.ndarray) -> np.ndarray:
        """Per output of every component, a bias's and a gain fault's fits from their best onset in
        the window, ``(n, W, S)`` -> ``(n, n_evidence)``: :func:`onset_fits` of the one-step residual
        (which a gain fault leaves as ``(g - 1)`` times the inputs' part of the prediction), then of
        the output error over the window (``(g - 1)`` times the model's output), per output.

        The one-step residual is white, so its fits are likelihood ratios in noise units; the
        output error carries a gain fault's whole effect, and a healthy unit off the nominal one's
        too. A window of a few hundred samples so sums a fault's evidence since its onset, which
        the per-sample residuals of a short window leave to the policy to add up.
        """
        if not self.sigma:
            raise RuntimeError("fit the residual model first")
        parts = []
        for m, x, y, s in zip(self.models, self._x, self._y, self.sigma, strict=True):
            inputs, outputs = windows[..., x], windows[..., y]
            drive = m.drive_batch(inputs)
            r = m.residual_batch(inputs, outputs, drive)
            sim = m.simulate_batch(inputs, outputs, m.max_lag, drive)[:, m.max_lag :]
            for o in range(outputs.shape[2]):
                parts.append(onset_fits(r[:, :, o] / s[o], drive[:, :, o]))
                parts.append(onset_fits((outputs[:, m.max_lag :, o] - sim[..., o]) / s[o], sim[..., o]))
        return np.concatenate(parts, axis=1)

    def get_state(self) -> dict[str, np.ndarray]:
        state = {}
        for c, (model, sigma) in enumerate(zip(self.models, self.sigma, strict=True)):
            state[f"arx_theta{c}"], state[f"arx_sigma{c}"] = model.theta, sigma
        return state

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        for c, model in enumerate(self.models):
            model.theta = state[f"arx_theta{c}"]
        self.sigma = [state[f"arx_sigma{c}"] for c in range(len(self.models))]
