"""``cusum``: ARX residuals, a two-sided CUSUM per residual, and a signature isolation rule.

Per component (distributed: each sees only its own inputs and outputs):

1. an ARX model fitted by least squares on fault-free runs predicts the outputs one step ahead;
2. each output's residual, divided by its fault-free standard deviation, feeds a two-sided
   CUSUM with reference ``k``; the threshold is the larger of Siegmund's threshold for the
   target false-alarm rate and 1.1 times the largest statistic seen on fault-free
   calibration runs (the residuals are not quite white, so the analytic value alone is low);
3. from the alarm on, the ARX model is run on the inputs alone, and its output error ``e`` is
   fitted by each fault alone: a bias ``e = alpha w``, a gain fault ``e = beta w y_s`` (``y_s``
   the model's output, ``w`` a ramp from 0 to 1 over a rise that is fitted too; 1 sample: an
   abrupt fault). Each fit's likelihood ratio, in noise units and over the first ``window``
   samples after the alarm, is a feature. Each mode's signature, learnt from simulated runs of
   that mode, says which fault it is (its largest feature); the alarm is named the mode whose
   fault fits best, the signatures' cosine telling apart modes of the same fault; a cosine below
   ``unknown_below`` gives ``unknown``;
4. the label returns to healthy when both CUSUM statistics, capped at ``cap`` times the
   threshold, have decayed to 0. An alarm that follows within ``rejoin`` samples isolates on
   the previous alarm's samples too: a gain fault leaves next to nothing while its input
   rests near zero, and a fresh first window there would see a bias.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.base import TRAIN_SEED_BASE, BaseDiagnoser, Budget, EnvMaker
from agents.common.arx import ArxModel
from agents.common.ramps import ramp_weights
from agents.common.rollout import collect
from agents.cusum.stats import cusum_path, cusum_threshold
from fdd_envs import FaultSpec


def isolation_features(r: np.ndarray, p_x: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Per output, how far a bias and how far a gain fault explain ``r``, in noise units.

    ``r`` is an output error from a fault's first samples on and ``p_x`` the model output it is
    measured against. Each fault is fitted alone, ``r = alpha w`` and ``r = beta w p_x``, where
    ``w`` ramps from 0 to 1 over one of :data:`~agents.common.ramps.RISES` (1 sample: an abrupt
    fault), the rise fitted too: the
    features are the fits' likelihood-ratio amplitudes, ``|sum r v| / sqrt(sum v^2)`` over
    ``sigma`` (``v = w`` or ``w p_x``) at the best rise, so the larger one is the fault that
    leaves less of ``r`` (over one output level they are equal: a gain there is a bias). A joint
    fit ``r = alpha + beta p_x`` would not do: where ``p_x`` barely moves, its ``alpha`` takes up
    the whole error of a gain fault.
    """
    ramps = ramp_weights(np.arange(1, len(r) + 1)).T  # (rises, T)
    feats = []
    for o in range(r.shape[1]):
        ok = np.isfinite(r[:, o]) & np.isfinite(p_x[:, o])
        ro, w = r[ok, o], ramps[:, ok]
        best = []
        for v in (w, w * p_x[ok, o]):  # a bias's regressors, a gain's
            power = (v * v).sum(axis=1)
            fit = np.abs(v @ ro) / np.sqrt(np.where(power > 0, power, 1.0))
            best.append(float(fit.max()) if len(ro) else 0.0)
        # Unsigned: a bias of either sign, a gain above or below 1, is still that fault.
        feats += [best[0] / sigma[o], best[1] / sigma[o]]
    return np.array(feats)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 0 else v


class CusumDiagnoser(BaseDiagnoser):
    """Statistical baseline: ARX residual, two-sided CUSUM, signature isolation.

    Args:
        na: output lags of the ARX models.
        nb: input lags (0..nb) of the ARX models.
        k: CUSUM reference in noise units (half the smallest shift to detect fast). With
            ``calib_spread``, a larger one (e.g. 3) ignores the small persistent residual of a
            healthy unit that is not the nominal one, so that the threshold need not cover it.
        false_alarm_rate: target false alarms per healthy sample per component.
        window: samples of residual used for isolation.
        cap: statistics are capped at ``cap * h`` so the label clears soon after a fault ends.
        unknown_below: cosine to the named mode's signature below which a fault is ``unknown``.
        rejoin: an alarm starting fewer than this many samples after the last one cleared isolates
            from the last one's start (at most ``window`` samples back); 0: every alarm afresh.
        train_episodes: fault-free runs for the ARX fit.
        calib_episodes: fault-free runs for the threshold.
        signature_episodes: runs per fault mode for the isolation signatures.
        calib_spread: the calibration runs are units of the plant with ``params_spread`` this
            (0, the default: the nominal plant, the classical CUSUM's assumption), so that the
            threshold holds for a healthy unit that is not the nominal one (fewer false alarms,
            later detections); the ARX models are fitted on the nominal plant.
        seed: offset of the training seeds.
    """

    name = "cusum"

    def __init__(
        self,
        na: int = 3,
        nb: int = 3,
        k: float = 0.5,
        false_alarm_rate: float = 1e-5,
        window: int = 100,
        cap: float = 2.0,
        unknown_below: float = 0.3,
        rejoin: int = 0,
        train_episodes: int = 8,
        calib_episodes: int = 16,
        signature_episodes: int = 1,
        calib_spread: float = 0.0,
        seed: int = 0,
    ):
        super().__init__(
            na=na, nb=nb, k=k, false_alarm_rate=false_alarm_rate, window=window, cap=cap,
            unknown_below=unknown_below, rejoin=rejoin, train_episodes=train_episodes, calib_episodes=calib_episodes,
            signature_episodes=signature_episodes, calib_spread=calib_spread, seed=seed,
        )  # fmt: skip
        for name in ("na", "nb", "rejoin", "window", "train_episodes", "calib_episodes", "signature_episodes"):
            value = self.params[name]
            may_be_zero = name in ("na", "nb", "rejoin")
            if not isinstance(value, int) or isinstance(value, bool) or value < (0 if may_be_zero else 1):
                raise ValueError(
                    f"{name} must be a {'non-negative' if may_be_zero else 'positive'} integer, got {value!r}"
                )
        self.check_float_params({"k": (0, None), "false_alarm_rate": (0, 1), "cap": (1, None), "unknown_below": (0, 1)})
        if not 0 < false_alarm_rate < 1:
            raise ValueError(f"false_alarm_rate must be in (0, 1), got {false_alarm_rate!r}")
        if not (isinstance(calib_spread, (int, float)) and 0 <= calib_spread <= 0.5):
            raise ValueError(f"calib_spread must be in [0, 0.5], got {calib_spread!r}")
        if not k >= 0 or not cap >= 1:
            raise ValueError(f"need k >= 0 and cap >= 1, got k={k!r}, cap={cap!r}")
        self.models: list[ArxModel] = []
        self.sigma: list[np.ndarray] = []
        self.h: np.ndarray = np.zeros(0)
        self.signatures: list[np.ndarray] = []  # per component: (n_faults, n_features)

    # -- training ---------------------------------------------------------------------------
    def train(self, make: EnvMaker, budget: Budget) -> None:
        schema = self._schema()
        p = self.params
        counts = np.array([p["train_episodes"], p["calib_episodes"]])
        if budget.episodes is not None:
            counts = np.maximum(1, np.round(counts * budget.episodes / counts.sum())).astype(int)
        base = TRAIN_SEED_BASE + 1000 * p["seed"]
        n = int(counts.sum())
        n_fit = int(counts[0])
        healthy = collect(make, range(base, base + n_fit), [[]] * n_fit)
        # A plant that declares no parameters that vary calibrates on its nominal unit.
        calib_make = (make.spread(p["calib_spread"]) if p["calib_spread"] > 0 else None) or make
        calibration = collect(calib_make, range(base + n_fit, base + n), [[]] * (n - n_fit))
        arl0 = 1.0 / p["false_alarm_rate"]
        self.models, self.sigma, h = [], [], []
        for component in schema.components:
            x_idx, y_idx = schema.signal_index(component.inputs), schema.signal_index(component.outputs)
            xs, ys = healthy.signals[..., x_idx], healthy.signals[..., y_idx]
            model = ArxModel(p["na"], p["nb"]).fit(list(xs), list(ys), start=schema.warmup)
            r_fit = np.concatenate([model.residual(x, y)[schema.warmup :] for x, y in zip(xs, ys, strict=True)])
            sigma = np.nanstd(r_fit, axis=0)
            sigma = np.where(sigma > 0, sigma, 1e-12)
            peak = 0.0
            for sig in calibration.signals:
                x, y = sig[:, x_idx], sig[:, y_idx]
                z = model.residual(x, y)[schema.warmup :] / sigma
                up, down = cusum_path(z, p["k"])
                peak = max(peak, float(np.max(up)), float(np.max(down)))
            m = len(component.outputs)
            h.append(max(cusum_threshold(p["k"], 2 * m * arl0), 1.1 * peak))
            self.models.append(model)
            self.sigma.append(sigma)
        self.h = np.array(h)
        self._learn_signatures(make, base + n)

    def _learn_signatures(self, make: EnvMaker, seed: int) -> None:
        schema = self._schema()
        n_sig = self.params["signature_episodes"]
        specs = [FaultSpec(c, m) for c, m in schema.system_states[1:]]
        scenarios = [[s] for s in specs for _ in range(n_sig)]
        runs = collect(make, range(seed, seed + len(scenarios)), scenarios)
        self.signatures = [np.zeros((len(c.faults), 2 * len(c.outputs))) for c in schema.components]
        names = schema.component_names
        for i, scenario in enumerate(runs.scenarios):
            spec = scenario[0]
            c = names.index(spec.component)
            x, y = self._split(c, runs.signals[i])
            feats = self._features(c, x, y, spec.onset, spec.end)
            self.signatures[c][schema.components[c].mode_index(spec.mode) - 1] += _unit(feats)
        self.signatures = [np.array([_unit(s) for s in sig]) for sig in self.signatures]

    def _split(self, c: int, signals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        component = self._schema().components[c]
        return signals[:, self.schema.signal_index(component.inputs)], signals[
            :, self.schema.signal_index(component.outputs)
        ]

    def _features(self, c: int, x: np.ndarray, y: np.ndarray, start: int, stop: int, extra: int = 0) -> np.ndarray:
        """Isolation features of rows ``start`` to ``stop`` (at most ``extra`` + ``window``)."""
        stop = min(stop, start + extra + self.params["window"], len(y))
        start = max(start, self.models[c].max_lag)
        sim = self.models[c].simulate(x[:stop], y[:stop], start)
        return isolation_features((y[:stop] - sim)[start:], sim[start:], self.sigma[c])

    # -- diagnosis --------------------------------------------------------------------------
    def reset(self) -> None:
        super().reset()
        C = self.n_components
        self._history = np.zeros((0, len(self._schema().signals)))
        self._t = 0
        self._g = [np.zeros((2, len(c.outputs))) for c in self.schema.components]
        self._alarm_at: list[int | None] = [None] * C
        self._iso_from: list[int | None] = [None] * C  # where the alarm's isolation starts
        self._ended_at: list[int | None] = [None] * C  # where the last alarm cleared
        self._labels = np.zeros(C, np.int64)
        self._cos = [np.zeros(len(c.faults)) for c in self.schema.components]
        self._fit = [np.zeros(len(c.faults)) for c in self.schema.components]  # each mode's fault's fit
        self._scale = [np.ones(len(c.outputs)) for c in self.schema.components]  # this episode's noise / calibration's
        self._warm: list[np.ndarray] = []  # the warm-up's signal rows, until it ends

    def predict(self, obs: np.ndarray) -> np.ndarray:
        schema = self._schema()
        K, window = schema.decision_interval, self.params["window"]
        new = np.asarray(obs, dtype=np.float64)[-K:]
        keep = self._history_rows()
        self._history = np.vstack([self._history, new])[-keep:]
        t_new = self._t + np.arange(K)  # sample index of each new row
        self._t += K
        first = self._t - len(self._history)  # sample index of the first history row
        if t_new[0] < schema.warmup:
            self._warm.append(new[t_new < schema.warmup])
            if t_new[-1] >= schema.warmup - 1:
                self._begin(np.concatenate(self._warm))
                self._warm = []
        for c in range(self.n_components):
            x, y = self._split(c, self._history)
            z = self.models[c].residual(x, y)[-K:] / self.sigma[c] / self._scale[c]
            z[t_new < schema.warmup] = np.nan
            h = self.h[c]
            up, down = cusum_path(z, self.params["k"], self._g[c], cap=self.params["cap"] * h)
            self._g[c] = np.stack([up[-1], down[-1]])
            over = np.flatnonzero(np.maximum(up, down).max(axis=1) > h)
            self._next_alarm(c, int(t_new[over[0]]) if len(over) else None, self._g[c].max() == 0.0, self._t)
            alarm = self._alarm_at[c]
            if alarm is None:
                self._labels[c] = 0
            elif self._t - alarm <= window + K:  # isolate on the first `window` samples, then hold
                self._labels[c] = self._isolate(c, x, y, first)
        self.last_labels = self._labels.copy()
        return self.last_labels

    def predict_episode(self, signals: np.ndarray) -> np.ndarray:
        """The labels step-by-step :meth:`predict` gives over an episode ``signals (T, S)``, one
        row per decision (and its state after the last one): each component's residuals and
        CUSUMs in one pass over the episode, the alarm logic per decision on them, and the
        isolation on the very history windows the steps would hold."""
        schema = self._schema()
        K, window, warmup = schema.decision_interval, self.params["window"], schema.warmup
        self.reset()
        signals = np.asarray(signals, dtype=np.float64)
        n = len(signals) // K
        T = n * K
        keep = self._history_rows()
        decisions = np.zeros((n, self.n_components), np.int64)
        t = np.arange(T)
        if T >= warmup:  # the steps' warm-up ends within the episode
            self._begin(signals[:warmup])
        for c in range(self.n_components):
            x, y = self._split(c, signals[:T])
            z = self.models[c].residual(x, y) / self.sigma[c] / self._scale[c]
            z[t < warmup] = np.nan
            h = self.h[c]
            up, down = cusum_path(z, self.params["k"], cap=self.params["cap"] * h)
            over = (np.maximum(up, down).max(axis=1) > h).reshape(n, K)
            any_over, first_over = over.any(axis=1).tolist(), over.argmax(axis=1).tolist()
            cleared = (np.maximum(up[K - 1 :: K], down[K - 1 :: K]).max(axis=1) == 0.0).tolist()
            label = 0
            for b in range(n):
                end = (b + 1) * K  # the steps' self._t
                self._next_alarm(c, b * K + first_over[b] if any_over[b] else None, cleared[b], end)
                alarm = self._alarm_at[c]
                if alarm is None:
                    label = 0
                elif end - alarm <= window + K:
                    first = max(0, end - keep)
                    hx, hy = self._split(c, signals[first:end])
                    label = self._isolate(c, hx, hy, first)
                decisions[b, c] = label
            self._labels[c] = label
            if n:
                self._g[c] = np.stack([up[-1], down[-1]])
        self._t = T
        self._history = signals[max(0, T - keep) : T].copy()
        self.last_labels = self._labels.copy()
        return decisions

    def _history_rows(self) -> int:
        """Rows of signal history the isolation can reach back to."""
        p = self.params
        back = p["window"] if p["rejoin"] else 0  # a rejoined alarm's earlier samples
        return max(m.max_lag for m in self.models) + p["window"] + back + self._schema().decision_interval

    def _next_alarm(self, c: int, over_at: int | None, cleared: bool, end: int) -> None:
        """Component ``c``'s alarm after a decision ending before sample ``end``: ``over_at``, the
        decision's first sample over the threshold; ``cleared``, both statistics at 0 at its end."""
        if self._alarm_at[c] is None and over_at is not None:
            ended, start = self._ended_at[c], self._iso_from[c]
            again = ended is not None and start is not None and over_at - ended < self.params["rejoin"]
            # Not from an estimate of the change's start (the CUSUM's last 0): with the statistics
            # off 0 in healthy noise, it often takes in healthy samples, which no fault fits.
            self._iso_from[c] = max(start, over_at - self.params["window"]) if again else over_at
            self._alarm_at[c] = over_at
        elif self._alarm_at[c] is not None and cleared:
            self._alarm_at[c], self._ended_at[c] = None, end

    def _isolate(self, c: int, x: np.ndarray, y: np.ndarray, first: int) -> int:
        """The label of component ``c``'s alarm from history rows ``x, y`` (row 0: sample ``first``)."""
        alarm, start = self._alarm_at[c], self._iso_from[c]
        feats = self._features(c, x, y, max(start - first, 0), len(y), extra=alarm - start)
        self._cos[c] = self.signatures[c] @ _unit(feats)
        self._fit[c] = feats[np.argmax(self.signatures[c], axis=1)]
        best = int(np.argmax(self._weights(c)))
        return best + 1 if self._cos[c][best] >= self.params["unknown_below"] else self.schema.components[c].unknown

    def _weights(self, c: int) -> np.ndarray:
        """Each fault mode's weight in component ``c``'s last isolation, 1 for the one it names.

        A mode is the fault its signature's largest feature fits; the alarm takes the mode whose
        fault fits it best (the likelihood ratio), the signatures' cosine telling apart modes of
        the same fault (the cosine alone would lean on how the signature runs' outputs moved):
        a mode weighs its fault's fit over the best one's, to the 8th, times its cosine over the
        best of its fault's modes', to the 4th.
        """
        own = np.argmax(self.signatures[c], axis=1)
        fit, cos = self._fit[c], np.clip(self._cos[c], 0.0, None)
        top = fit.max()
        weights = (fit / top if top > 0 else np.ones(len(fit))) ** 8
        for f in np.unique(own):
            group = own == f
            best = cos[group].max()
            weights[group] *= (cos[group] / best if best > 0 else 1.0) ** 4
        return weights

    def _begin(self, warm: np.ndarray) -> None:
        """At the warm-up's end (its signal rows ``warm``): each component's noise unit scaled up
        where this episode is noisier than the calibration (the MAD of the warm-up's residuals:
        robust to a start-up transient)."""
        for c in range(self.n_components):
            x, y = self._split(c, warm)
            z = self.models[c].residual(x, y) / self.sigma[c]
            rows = z[np.isfinite(z).all(axis=1)]
            if len(rows) >= 8:
                mad = 1.4826 * np.median(np.abs(rows - np.median(rows, axis=0)), axis=0)
                self._scale[c] = np.maximum(1.0, mad)

    def confidence(self) -> list[np.ndarray]:
        out = []
        for c, component in enumerate(self._schema().components):
            probs = np.zeros(len(component.labels))
            if self._alarm_at[c] is None:
                fault = min(1.0, self._g[c].max() / self.h[c])
                probs[0] = 1.0 - 0.5 * fault
                probs[1:-1] = 0.5 * fault / len(component.faults)
            else:
                w = self._weights(c)
                probs[1:-1] = w / w.sum() if w.sum() > 0 else 0.0
                probs[-1] = 1.0 - probs[1:-1].sum()
            out.append(probs)
        return out

    def explain(self) -> str:
        parts = []
        for c, component in enumerate(self._schema().components):
            g, h = self._g[c].max(), self.h[c]
            if self._alarm_at[c] is None:
                parts.append(f"{component.name}: healthy (CUSUM {g:.1f} < h {h:.1f})")
            else:
                fits = ", ".join(
                    f"{f.name} {fit:.1f} (cosine {cos:.2f})"
                    for f, fit, cos in zip(component.faults, self._fit[c], self._cos[c], strict=True)
                )
                label = component.labels[self._labels[c]]
                parts.append(
                    f"{component.name}: {label} (alarm at sample {self._alarm_at[c]}, CUSUM {g:.1f} >= h {h:.1f}; "
                    f"fits in noise units {fits})"
                )
        return "; ".join(parts)

    # -- persistence ------------------------------------------------------------------------
    def get_state(self) -> dict[str, np.ndarray]:
        state: dict[str, Any] = {"h": self.h}
        for c, model in enumerate(self.models):
            state[f"theta{c}"], state[f"sigma{c}"], state[f"signature{c}"] = (
                model.theta,
                self.sigma[c],
                self.signatures[c],
            )
        return state

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        self.h = state["h"]
        n = len(self.h)
        self.models = [ArxModel(self.params["na"], self.params["nb"], state[f"theta{c}"]) for c in range(n)]
        self.sigma = [state[f"sigma{c}"] for c in range(n)]
        self.signatures = [state[f"signature{c}"] for c in range(n)]
