"""``pattern`` and ``pattern-collected``: pattern-recognition diagnosers (seed 2.2.1, 4.2.2).

One model of the *healthy* unit (a component, or the whole plant for the collected twin), its
residual, causal window features of the residual (:mod:`agents.pattern.features`), and a trained
classifier from features to the unit's mode (a component's modes, or the system states).
The healthy models are the model bank's time-delay networks (:mod:`agents.common.networks`), the
units its layout (:mod:`agents.common.units`); the training data come from the envs, and making
them counts in the training time, as in the dissertation.

At every sample, causally: the healthy model's residual (in noise units) and the unit's
output over the last ``feature_window`` samples give the features; the classifier gives a
probability per mode; the label changes only when another mode has been the most probable
for ``hold`` decisions in a row (hysteresis against flicker); a best probability below
``unknown_below`` gives ``unknown``.
"""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np
import torch
from numpy.lib.stride_tricks import sliding_window_view
from torch import nn

from agents.base import TRAIN_SEED_BASE, BaseDiagnoser, Budget, EnvMaker
from agents.common.networks import BatchedTDNN, train_bank
from agents.common.rollout import collect
from agents.common.self_sensing import FluxPosition, check_samples, self_sensing_schema, warmup_window
from agents.common.units import TAP_KEYS, Unit, UnitLayout, settled, unit_modes
from agents.pattern import scenarios
from agents.pattern.features import window_features
from fdd_envs import FaultSpec

#: What counts as a healthy sample (``fit_from``): its unit healthy, or the whole plant.
FIT_FROM = ("healthy", "fault-free")
#: The bytes of tapped features built at once in training.
FEATURE_BYTES = 2 * 2**30


def _chunk(numbers_per_run: int) -> int:
    """Runs per chunk so that their float64 features stay within :data:`FEATURE_BYTES`."""
    return max(1, FEATURE_BYTES // (8 * max(numbers_per_run, 1)))


class PatternDiagnoser(BaseDiagnoser):
    """Healthy model + residual features + trained classifier, per component or for the plant.

    Args:
        collected: one model and one classifier for the whole plant (over the system states).
        horizon: samples ahead the healthy model predicts (its newest output tap).
        in_taps: input taps ``0 .. in_taps - 1``.
        out_taps: output taps ``horizon .. horizon + out_taps - 1`` (the default, none: an
            output-error model, whose residual shows a persistent fault as long as it lasts).
        unit_taps: per unit name, overrides of ``horizon``, ``in_taps``, ``out_taps`` (a static
            amplifier and a slow coil want other taps than a sensor).
        hidden: tanh units of the healthy model (beside its linear part).
        epochs: Adam steps of the healthy model.
        feature_window: samples of residual per feature vector.
        classifier_hidden: hidden units of the classifier (two layers).
        classifier_epochs: full-batch Adam steps of the classifier.
        episodes: training episodes per system state, half for the model, half for the classifier.
        max_rows: training rows per model and per classifier class.
        hold: decisions a new mode must stay the most probable before the label changes.
        release: decisions healthy must stay the most probable before a fault's (or unknown's)
            label goes back to healthy (None: ``hold``); a gain fault leaves nothing while its output
            passes zero.
        unknown_below: below this best probability the label is ``unknown``.
        healthy_weight: loss weight of the healthy class against 1 for each fault mode (None:
            twice the number of fault modes, so that healthy outweighs all faults together: a
            healthy plant is the common case, and equal weights gave false positives).
        spread_factor: the classifiers learn from this many times ``episodes`` runs per state.
        gate_margin: a unit whose windowed residual energy is within this times the largest of
            its healthy training samples is healthy without asking the classifier (a classifier
            wrong one decision in a million still raises a false alarm in most long episodes).
        sure: between the nominal plant's healthy energy and every unit's, a fault is named only
            when the classifier gives it this probability; there, one already named stays while
            the classifier finds it the most probable, however sure.
        train_spread: healthy runs of units of the plant drawn within ``params_spread`` this
            (0: none): the healthy class is every unit, not the nominal one.
        snr_shift_db: healthy runs this many dB noisier and quieter than the env (0: none).
        shift_spread: those of units drawn within ``train_spread`` too (a unit's offset from the
            nominal model reads as more or fewer noise units as the noise changes, and the classifier
            learns that as healthy; where a fault hides within what they show, it is missed).
        fit_from: the samples that count as healthy for the healthy models, their noise units
            and the gate: every sample its unit is healthy (``"healthy"``), or only those where
            the whole plant is, and for the gate only runs that never had a fault
            (``"fault-free"``: where another unit's fault takes the plant into a regime its
            healthy model was never meant for, a rotor on its backup bearing).
        self_sensing: (distributed; AMB-v0) the sensor unit's only input becomes the rotor position
            its coils' flux gives (:mod:`agents.common.self_sensing`), fitted per episode over this
            many samples before the warm-up's last 2000; 0: off.
        seed: training seeds and initialisation.
    """

    name: ClassVar[str] = "pattern"
    UNBOUNDED_STATE: ClassVar[tuple[str, ...]] = ("y_lo", "y_hi")  # no output clip: +-inf
    collected_default: ClassVar[bool] = False

    def __init__(
        self,
        collected: bool | None = None,
        horizon: int = 5,
        in_taps: int = 100,
        out_taps: int = 0,
        unit_taps: dict[str, dict[str, int]] | None = None,
        hidden: int = 0,
        epochs: int = 200,
        feature_window: int = 32,
        classifier_hidden: int = 20,
        classifier_epochs: int = 400,
        episodes: int = 6,
        max_rows: int = 4000,
        hold: int = 5,
        release: int | None = None,
        unknown_below: float = 0.4,
        healthy_weight: float | None = None,
        spread_factor: int = 4,
        gate_margin: float = 1.3,
        sure: float = 0.97,
        train_spread: float = 0.05,
        snr_shift_db: float = 10.0,
        shift_spread: bool = False,
        fit_from: str = "healthy",
        self_sensing: int = 0,
        seed: int = 0,
    ):
        if unit_taps is not None and not (
            isinstance(unit_taps, dict) and all(isinstance(v, dict) for v in unit_taps.values())
        ):
            raise ValueError(f"unit_taps must map unit names to dicts of {TAP_KEYS}, got {unit_taps!r}")
        collected = self.collected_default if collected is None else bool(collected)
        super().__init__(
            collected=collected, horizon=horizon, in_taps=in_taps, out_taps=out_taps,
            unit_taps={k: dict(v) for k, v in (unit_taps or {}).items()}, hidden=hidden, epochs=epochs,
            feature_window=feature_window, classifier_hidden=classifier_hidden, classifier_epochs=classifier_epochs,
            episodes=episodes, max_rows=max_rows, hold=hold, release=release,
            unknown_below=unknown_below,
            healthy_weight=healthy_weight, spread_factor=spread_factor, gate_margin=gate_margin, sure=sure, train_spread=train_spread,
            snr_shift_db=snr_shift_db, shift_spread=shift_spread, fit_from=fit_from, self_sensing=self_sensing, seed=seed,
        )  # fmt: skip
        self.check_int_params(
            {"horizon": 1, "in_taps": 1, "out_taps": 0, "hidden": 0, "epochs": 0, "feature_window": 4, "classifier_hidden": 1, "classifier_epochs": 1, "episodes": 2, "max_rows": 10, "hold": 1}
        )  # fmt: skip
        self.check_float_params({"unknown_below": (0, 1), "healthy_weight": (0, None)}, optional=("healthy_weight",))
        if not 0 <= unknown_below < 1:
            raise ValueError(f"unknown_below must be in [0, 1), got {unknown_below!r}")
        if healthy_weight is not None and not healthy_weight > 0:
            raise ValueError(f"healthy_weight must be > 0, got {healthy_weight!r}")
        if release is not None and (isinstance(release, bool) or not isinstance(release, int) or release < 1):
            raise ValueError(f"release must be an integer >= 1 or None, got {release!r}")
        if not isinstance(shift_spread, bool):
            raise ValueError(f"shift_spread must be True or False, got {shift_spread!r}")
        if fit_from not in FIT_FROM:
            raise ValueError(f"fit_from must be one of {FIT_FROM}, got {fit_from!r}")
        check_samples(self_sensing, "pattern-collected" if collected else None)
        self.layout: UnitLayout | None = None
        self.sensing: FluxPosition | None = None
        self.net: BatchedTDNN | None = None
        self.classifiers: list[nn.Module] = []
        self.gate = np.zeros((2, 0))  # per unit the healthy windowed residual energies (see _fit_gate)
        self.timing: dict[str, float] = {}

    # -- layout -----------------------------------------------------------------------------
    def _layout(self) -> None:
        p, schema = self.params, self._schema()
        n = p.get("self_sensing", 0)
        self.sensing = FluxPosition(schema, *warmup_window(schema.warmup, n)) if n else None
        self.layout = UnitLayout(
            self_sensing_schema(schema) if n else schema,
            p["collected"], p["horizon"], p["in_taps"], p["out_taps"], p.get("unit_taps"),
        )  # fmt: skip

    def _sensed(self, signals: np.ndarray) -> np.ndarray:
        """Episodes' signals from their first sample as the layout reads them (with the
        self-sensing estimate appended where asked for)."""
        return signals if self.sensing is None else self.sensing.episode(signals)

    @property
    def units(self) -> list[Unit]:
        """The units it labels (one per component, or the plant); none before it is fitted or loaded."""
        return [] if self.layout is None else self.layout.units

    def _residuals(self, signals: np.ndarray, from_start: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Healthy-model residuals in noise units and the outputs, each ``(U, ..., T, O)``;
        with ``from_start`` (whole episodes), taps before the first sample read the zeros of a
        plant that starts at rest (:attr:`~agents.common.units.UnitLayout.lead_in`).
        Runs ``(E, T, S)`` go through in chunks: their tapped features, ``n_feat`` numbers a
        sample and unit, would not fit in memory at once (hundreds of long AMB runs)."""
        pad = self.layout.lead_in if from_start else 0
        if pad:
            r, y = self._residuals(self.layout.from_start(signals))
            return r[..., pad:, :], y[..., pad:, :]
        if not self.params["hidden"]:
            return self._residuals_linear(signals)
        step = _chunk(signals.shape[-2] * len(self.units) * self.layout.n_feat)
        if signals.ndim == 3 and len(signals) > step:
            parts = [self._residuals(signals[i : i + step]) for i in range(0, len(signals), step)]
            return np.concatenate([r for r, _ in parts], axis=1), np.concatenate([y for _, y in parts], axis=1)
        feats, targets = self.layout.features(signals)
        lead = feats.shape[1:-1]
        pred = self.net.predict(np.nan_to_num(feats.reshape(len(self.units), -1, self.layout.n_feat)))
        pred = pred.reshape(len(self.units), *lead, self.layout.n_out)
        pred[~np.isfinite(feats).all(axis=-1)] = np.nan
        return (targets - pred) / self.sigma[:, *([None] * len(lead)), :], targets

    def _residuals_linear(self, signals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_residuals` of linear healthy models, a run at a time summed from the samples
        each row taps (:meth:`UnitLayout.predict_linear`): no tapped rows in memory."""
        runs = signals.reshape(-1, *signals.shape[-2:])
        U, n_out = len(self.units), self.layout.n_out
        r, y = (np.empty((U, len(runs), runs.shape[1], n_out)) for _ in range(2))
        models = [np.array([u]) for u in range(U)]
        for e, run in enumerate(runs):
            pred, y[:, e] = self.layout.predict_linear(self.net, run, models)
            r[:, e] = (y[:, e] - pred) / self.sigma[:, None, :]
        shape = (U, *signals.shape[:-1], n_out)
        return r.reshape(shape), y.reshape(shape)

    def _unit_features(self, u: int, r: np.ndarray, y: np.ndarray) -> np.ndarray:
        n = len(self.units[u].outputs)
        return window_features(r[..., :n], y[..., :n], self.params["feature_window"])

    def _whole_windows(self, u: int, r: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Where unit ``u``'s feature window ending at a sample is all finite ``(..., T)`` (where
        :meth:`_unit_features` is), of residuals and outputs ``(..., T, O)``, without building
        the features of every window."""
        n, L = len(self.units[u].outputs), self.params["feature_window"]
        valid = np.isfinite(r[..., :n]).all(-1) & np.isfinite(y[..., :n]).all(-1)
        ok = np.zeros(valid.shape, bool)
        if valid.shape[-1] >= L:
            ok[..., L - 1 :] = sliding_window_view(valid, L, axis=-1).all(-1)
        return ok

    # -- training ---------------------------------------------------------------------------
    def train(self, make: EnvMaker, budget: Budget) -> None:
        """Runs per system state (its fault from a random onset on), half to fit the healthy
        models on their healthy samples, half to label features for the classifiers."""
        schema, p = self._schema(), self.params
        self._layout()
        t0 = time.perf_counter()
        n_states = len(schema.system_states)
        per_state = p["episodes"] if budget.episodes is None else max(2, budget.episodes // n_states)
        rng = np.random.default_rng(p["seed"])
        T, warmup = schema.episode_length, schema.warmup
        base = TRAIN_SEED_BASE + 200_000 + 100_000 * p["seed"]
        # The healthy models from the nominal plant, its faults from a random onset on (their
        # healthy samples only count); the classifiers from the training scenarios below.
        scenarios = []
        for s, (name, mode) in enumerate(schema.system_states):
            for _ in range(per_state // 2):
                onset = int(rng.integers(warmup, max(warmup + 1, warmup + (T - warmup) // 3)))
                scenarios.append([FaultSpec(name, mode, onset=onset, duration=T - onset)] if s else [])
        model_runs = collect(make, range(base, base + len(scenarios)), scenarios)
        base += len(scenarios)
        self.timing["data_seconds"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        self._fit_models(self._sensed(model_runs.signals), model_runs.modes, rng)
        self.timing["model_seconds"] = time.perf_counter() - t1
        t0 = time.perf_counter()
        signals, modes, nominal = self._classifier_runs(make, rng, per_state * p["spread_factor"], base)
        self.timing["data_seconds"] += time.perf_counter() - t0
        t2 = time.perf_counter()
        self._fit_classifiers(signals, modes, rng)
        self._fit_gate(signals, modes, nominal)
        self.timing["classifier_seconds"] = time.perf_counter() - t2

    def _window_energy(self, r: np.ndarray) -> np.ndarray:
        """Mean square of each unit's residual over the feature window ``(U, ..., T)`` (NaN
        until the window fills), of residuals ``r (U, ..., T, O)``."""
        L = self.params["feature_window"]
        e = (r**2).sum(-1)
        bad = ~np.isfinite(e)
        out = np.full(e.shape, np.nan)
        if e.shape[-1] >= L:
            sums = sliding_window_view(np.where(bad, 0.0, e), L, axis=-1).sum(-1) / L
            out[..., L - 1 :] = np.where(sliding_window_view(bad, L, axis=-1).any(-1), np.nan, sums)
        return out

    def _fit_gate(self, signals: np.ndarray, modes: np.ndarray, nominal: np.ndarray) -> None:
        """Per unit, ``gate_margin`` times the largest windowed residual energy of its healthy
        training samples: of the nominal plant at every noise level (``gate[0]``; below it the
        unit is healthy without asking the classifier), and of every unit of the plant too
        (``gate[1]``; up to it a fault is named only when the classifier is ``sure`` of it).
        With ``fit_from="fault-free"``, of the runs that never had a fault: a fault's aftermath
        (the plant recovering once it ends) is the classifier's to call healthy."""
        schema, p = self._schema(), self.params
        r, _ = self._residuals(signals, from_start=True)
        energy = self._window_energy(r)  # (U, E, T)
        self.gate = np.zeros((2, len(self.units)))
        since = 0 if self.layout.lead_in else None  # a plant at rest was healthy before its first sample
        for u, unit in enumerate(self.units):
            mode = unit_modes(unit, schema, modes)
            # Settled over the taps and the window: a fault's aftermath is not healthy energy.
            rows = (
                settled(mode, self.layout.max_lag + p["feature_window"], since) & (mode == 0) & np.isfinite(energy[u])
            )
            if p["fit_from"] == "fault-free":
                rows &= ~modes.any(axis=(1, 2))[:, None]
            rows[:, : schema.warmup] = False
            for g, runs in enumerate((nominal, np.ones_like(nominal))):
                kept = rows & runs[:, None]
                self.gate[g, u] = p["gate_margin"] * float(energy[u][kept].max()) if kept.any() else 0.0

    def _gated(self, u: int, probs: np.ndarray, energy: np.ndarray) -> np.ndarray:
        """The classifier's probabilities ``(2, N, modes)`` where the energy ``(N,)`` asks for
        them: ``[0]`` healthy below the first gate, a fault between the gates only if it is sure
        of it; ``[1]`` between the gates where it is not sure, the probabilities that keep a
        fault already named (:meth:`_update`), NaN elsewhere."""
        out = self._undecided(u, len(energy))
        low, high = self.gate[:, u]
        sure = probs[:, 1:].max(axis=1) >= self.params["sure"]
        use = (energy > high) | ((energy > low) & sure)
        out[0, use] = probs[use]
        unsure = (energy > low) & ~use
        out[1, unsure] = probs[unsure]
        return out

    def _classifier_runs(
        self, make: EnvMaker, rng: np.random.Generator, n: int, seed: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per fault state ``n`` runs of sizes, directions, onsets and profiles over the range
        of :mod:`agents.pattern.scenarios`; ``n`` healthy runs of the nominal plant and ``n`` of units
        drawn within ``params_spread`` at the env's noise, and about ``n`` of the nominal plant (and,
        with ``shift_spread``, of the spread's units) ``snr_shift_db`` either way. Returns
        their signals, truth and whether each is the nominal plant."""
        schema, p = self._schema(), self.params
        faulty = [
            [scenarios.fault(rng, schema, name, mode, p["feature_window"] * 2)]
            for name, mode in schema.system_states[1:]
            for _ in range(n)
        ]
        parts = [collect(make, range(seed, seed + len(faulty) + n), faulty + [[]] * n)]
        nominal = [np.ones(len(faulty) + n, bool)]
        seed += len(faulty) + n
        spread = make.spread(p["train_spread"]) if p["train_spread"] > 0 else None
        if spread is not None:
            parts.append(collect(spread, range(seed, seed + n), [[]] * n))
            nominal.append(np.zeros(n, bool))
            seed += n
        snr = make.config().get("snr_db") if p["snr_shift_db"] else None
        if isinstance(snr, (int, float)):
            shifted = [(make, True)]
            if spread is not None and p["shift_spread"]:
                shifted.append((spread, False))
            for maker, is_nominal in shifted:
                for shift in (-p["snr_shift_db"], p["snr_shift_db"]):
                    k = n // 2 + 1
                    parts.append(collect(EnvMaker(maker, snr_db=snr + shift), range(seed, seed + k), [[]] * k))
                    nominal.append(np.full(k, is_nominal))
                    seed += k
        return (
            np.concatenate([self._sensed(r.signals) for r in parts]),
            np.concatenate([r.modes for r in parts]),
            np.concatenate(nominal),
        )

    def _fit_models(self, signals: np.ndarray, modes: np.ndarray, rng: np.random.Generator) -> None:
        p, U = self.params, len(self.units)
        step = _chunk(signals.shape[1] * U * self.layout.n_feat)
        rows = self._model_rows if len(signals) <= step else self._model_rows_chunked
        x, y = rows(signals, modes, rng, step)
        self.net = BatchedTDNN(U, self.layout.n_feat, p["hidden"], self.layout.n_out, seed=p["seed"])
        self.sigma = np.ones((U, self.layout.n_out))
        self.train_mse = train_bank(self.net, x, y, self.layout.out_mask, epochs=p["epochs"])
        # Noise units from the healthy training rows (the network has seen them; good enough
        # for scaling, the classifier learns the real spread).
        resid = y - self.net.predict(x)
        sigma = resid.std(axis=1)
        self.sigma = np.where(sigma > 0, sigma, 1.0)

    def _plant_ok(self, modes: np.ndarray) -> np.ndarray | bool:
        """Where ``fit_from`` lets a healthy unit's sample count as healthy ``(E, T)`` (or everywhere)."""
        return ~modes.any(axis=-1) if self.params["fit_from"] == "fault-free" else True

    def _healthy_rows(self, modes: np.ndarray) -> list[np.ndarray]:
        """Per unit, its settled healthy samples after the warm-up ``(E, T)``."""
        schema, out = self._schema(), []
        for unit in self.units:
            mode = unit_modes(unit, schema, modes)
            rows = settled(mode, self.layout.max_lag) & (mode == 0) & self._plant_ok(modes)
            rows[:, : schema.warmup] = False
            out.append(rows)
        return out

    def _model_rows(
        self, signals: np.ndarray, modes: np.ndarray, rng: np.random.Generator, step: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """``max_rows`` healthy training rows per unit ``(U, max_rows, ·)``, drawn from all of them."""
        n = self.params["max_rows"]
        feats, targets = self.layout.features(signals)
        x, y = np.zeros((len(self.units), n, self.layout.n_feat)), np.zeros((len(self.units), n, self.layout.n_out))
        for u, rows in enumerate(self._healthy_rows(modes)):
            rows = rows & np.isfinite(feats[u]).all(-1)
            f, t = feats[u][rows], targets[u][rows]
            pick = rng.choice(len(f), size=n, replace=len(f) < n)
            x[u], y[u] = f[pick], t[pick]
        return x, y

    def _model_rows_chunked(
        self, signals: np.ndarray, modes: np.ndarray, rng: np.random.Generator, step: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`_model_rows` for runs whose features would not fit in memory at once: each
        unit's healthy rows thinned at random to a few times ``max_rows`` first, then the
        features built ``step`` runs at a time."""
        n, U = self.params["max_rows"], len(self.units)
        keep = [rows & (rng.random(rows.shape) < 4.0 * n / max(rows.sum(), 1)) for rows in self._healthy_rows(modes)]
        found: list[list[tuple[np.ndarray, np.ndarray]]] = [[] for _ in range(U)]
        for i in range(0, len(signals), step):
            feats, targets = self.layout.features(signals[i : i + step])
            for u in range(U):
                rows = keep[u][i : i + step] & np.isfinite(feats[u]).all(-1)
                found[u].append((feats[u][rows], targets[u][rows]))
        x, y = np.zeros((U, n, self.layout.n_feat)), np.zeros((U, n, self.layout.n_out))
        for u in range(U):
            f, t = (np.concatenate(a) for a in zip(*found[u], strict=True))
            pick = rng.choice(len(f), size=n, replace=len(f) < n)
            x[u], y[u] = f[pick], t[pick]
        return x, y

    def _fit_classifiers(self, signals: np.ndarray, modes: np.ndarray, rng: np.random.Generator) -> None:
        schema, p = self._schema(), self.params
        r, y = self._residuals(signals, from_start=True)
        self.classifiers, self.feature_mean, self.feature_std = [], [], []
        L = p["feature_window"]
        for u, unit in enumerate(self.units):
            n = len(unit.outputs)
            ru, yu = r[u][..., :n], y[u][..., :n]  # (E, T, O)
            ok = self._whole_windows(u, ru, yu)  # only the picked samples' features are built
            mode = unit_modes(unit, schema, modes)
            ok &= mode >= 0
            ok[:, : schema.warmup] = False
            xs, ys = [], []
            for m in range(len(unit.modes)):
                rows = np.flatnonzero((ok & (mode == m)).ravel())
                if len(rows) == 0:
                    raise ValueError(f"no classifier samples for {unit.name}.{unit.modes[m]}")
                pick = rng.choice(rows, size=p["max_rows"], replace=len(rows) < p["max_rows"])
                run, end = np.divmod(pick, ok.shape[1])
                span = end[:, None] + np.arange(1 - L, 1)  # each picked sample's window
                xs.append(window_features(ru[run[:, None], span], yu[run[:, None], span], L)[:, -1])
                ys.append(np.full(len(pick), m))
            x, labels = np.concatenate(xs), np.concatenate(ys)
            mean, std = x.mean(0), x.std(0)
            std = np.where(std > 1e-12, std, 1.0)
            self.feature_mean.append(mean)
            self.feature_std.append(std)
            self.classifiers.append(self._train_classifier((x - mean) / std, labels, len(unit.modes), u))

    def _new_classifier(self, n_in: int, n_out: int) -> nn.Module:
        h = self.params["classifier_hidden"]
        return nn.Sequential(nn.Linear(n_in, h), nn.Tanh(), nn.Linear(h, h), nn.Tanh(), nn.Linear(h, n_out))

    def _train_classifier(self, x: np.ndarray, labels: np.ndarray, n_modes: int, u: int) -> nn.Module:
        torch.manual_seed(self.params["seed"] + u)
        net = self._new_classifier(x.shape[1], n_modes)
        xt, yt = torch.from_numpy(x.astype(np.float32)), torch.from_numpy(labels)
        weight = torch.ones(n_modes)
        weight[0] = 2.0 * (n_modes - 1) if self.params["healthy_weight"] is None else self.params["healthy_weight"]
        optimiser = torch.optim.Adam(net.parameters(), lr=1e-2)
        for _ in range(self.params["classifier_epochs"]):
            optimiser.zero_grad()
            loss = nn.functional.cross_entropy(net(xt), yt, weight=weight)
            loss.backward()
            optimiser.step()
        return net.eval()

    # -- diagnosis --------------------------------------------------------------------------
    def reset(self) -> None:
        super().reset()
        if self.net is None:
            raise RuntimeError(f"{type(self).__name__} must be fit(env) or loaded before use")
        self._history = np.zeros((self.layout.lead_in, len(self.layout.schema.signals)))  # before the first sample
        self._stream = None if self.sensing is None else self.sensing.stream()
        self._t = 0
        self._unit_labels = np.zeros(len(self.units), np.int64)
        self._streak = np.zeros(len(self.units), np.int64)
        self._candidate = np.zeros(len(self.units), np.int64)
        self._probs = [np.eye(len(u.modes))[0] for u in self.units]

    def predict(self, obs: np.ndarray) -> np.ndarray:
        schema, p = self._schema(), self.params
        K, L = schema.decision_interval, p["feature_window"]
        new = np.asarray(obs, dtype=np.float64)[-K:]
        if self._stream is not None:
            new = self._stream.push(new)
        self._history = np.vstack([self._history, new])[-(self.layout.max_lag + L + K) :]
        self._t += K
        if self._t > schema.warmup:
            r, y = self._residuals(self._history)
            energy = self._window_energy(r[:, -L:])[:, -1:]
            for u in range(len(self.units)):
                f = self._unit_features(u, r[u][-L:], y[u][-L:])[-1:]
                if np.isfinite(f).all():
                    probs = self._classify(u, f) if energy[u, 0] > self.gate[0, u] else self._healthy(u)[None]
                    self._update(u, *self._gated(u, probs, energy[u])[:, 0])
        self.last_labels = self._component_labels()
        return self.last_labels

    def predict_episode(self, signals: np.ndarray) -> np.ndarray:
        """All decisions of an episode at once, ``(T // K, C)``: the same labels as ``reset()``
        and ``predict()`` on each window, computed in one vectorised causal pass."""
        schema, L = self._schema(), self.params["feature_window"]
        K = schema.decision_interval
        self.reset()
        r, y = self._residuals(self._sensed(np.asarray(signals, dtype=np.float64)), from_start=True)
        ends = np.arange(K - 1, len(signals), K)  # the last sample of each decision's window
        scored = ends >= schema.warmup
        decisions = np.zeros((len(ends), len(schema.components)), np.int64)
        probs, usable = [], []
        energy = self._window_energy(r)[:, ends]
        span = np.arange(1 - L, 1)
        for u in range(len(self.units)):
            # A decision reads the features of the window that ends at it: built only for the
            # decisions that ask the classifier (a tenth of the samples or fewer), each from its
            # own window as predict() builds it.
            ok = self._whole_windows(u, r[u], y[u])[ends] & scored
            usable.append(ok)
            probs.append(self._undecided(u, len(ends)))
            ask = ok & (energy[u] > self.gate[0, u])
            if ask.any():
                window = ends[ask][:, None] + span
                f = self._unit_features(u, r[u][window], y[u][window])[:, -1]
                probs[u][:, ask] = self._gated(u, self._classify(u, f), energy[u][ask])
        for n in range(len(ends)):
            for u in range(len(self.units)):
                if usable[u][n]:
                    self._update(u, *probs[u][:, n])
            decisions[n] = self._component_labels()
        self.last_labels = decisions[-1].copy()
        return decisions

    def _healthy(self, u: int) -> np.ndarray:
        return np.eye(len(self.units[u].modes))[0]

    def _undecided(self, u: int, n: int) -> np.ndarray:
        """What :meth:`_gated` gives ``n`` decisions the classifier is not asked about ``(2, n,
        modes)``: healthy, and nothing that keeps a fault."""
        out = np.tile(self._healthy(u), (2, n, 1))
        out[1] = np.nan
        return out

    def _classify(self, u: int, feats: np.ndarray) -> np.ndarray:
        """Mode probabilities of unit ``u`` for feature rows ``(N, F)``."""
        z = ((feats - self.feature_mean[u]) / self.feature_std[u]).astype(np.float32)
        with torch.no_grad():
            return torch.softmax(self.classifiers[u](torch.from_numpy(z)), dim=-1).numpy().astype(np.float64)

    def _update(self, u: int, probs: np.ndarray, unsure: np.ndarray) -> None:
        """One decision of unit ``u``: hysteresis over the most probable mode of the gated
        probabilities ``probs``; but where the classifier is not ``sure`` between the gates
        (``unsure`` finite) and still finds the fault named the most probable, that fault is the
        candidate: being sure is asked of naming a fault (a false alarm), not of keeping one while
        the residual stays above what the nominal plant shows (a gain fault whose output nears zero)."""
        p = self.params
        label = self._unit_labels[u]
        if label != 0 and np.isfinite(unsure).all() and int(np.argmax(unsure)) == label:
            self._probs[u], candidate = unsure, int(label)
        else:
            self._probs[u] = probs
            best = int(np.argmax(probs))
            candidate = best if probs[best] >= p["unknown_below"] else len(self.units[u].modes)
        self._streak[u] = self._streak[u] + 1 if candidate == self._candidate[u] else 1
        self._candidate[u] = candidate
        back = candidate == 0 and self._unit_labels[u] != 0  # from a fault (or unknown) to healthy
        need = p["release"] if back and p["release"] is not None else p["hold"]
        if self._streak[u] >= need:
            self._unit_labels[u] = candidate

    def _component_labels(self) -> np.ndarray:
        schema = self._schema()
        if not self.params["collected"]:
            return self._unit_labels.copy()
        state = int(self._unit_labels[0])
        if state < len(schema.system_states):
            return schema.state_labels(state)
        return np.array([c.unknown for c in schema.components])  # the plant's classifier knows no more

    def confidence(self) -> list[np.ndarray]:
        schema = self._schema()
        out = []
        for c, comp in enumerate(schema.components):
            w = np.zeros(len(comp.labels))
            if self.params["collected"]:
                for s, (name, mode) in enumerate(schema.system_states):
                    w[comp.mode_index(mode) if name == comp.name else 0] += self._probs[0][s]
            else:
                w[:-1] = self._probs[c]
            out.append(w / w.sum())
        return out

    def explain(self) -> str:
        parts = []
        for u, unit in enumerate(self.units):
            probs = ", ".join(f"{m} {v:.2f}" for m, v in zip(unit.modes, self._probs[u], strict=True))
            label = (*unit.modes, "unknown")[self._unit_labels[u]]
            parts.append(f"{unit.name}: {label} (classifier: {probs})")
        return "; ".join(parts)

    @property
    def n_parameters(self) -> dict[str, int]:
        """Trainable parameters of the healthy models and of the classifiers."""
        model = sum(int(np.prod(v.shape)) for v in self.net.state_dict().values()) if self.net is not None else 0
        clf = sum(sum(q.numel() for q in c.parameters()) for c in self.classifiers)
        return {"models": model, "classifiers": clf}

    # -- persistence ------------------------------------------------------------------------
    def get_state(self) -> dict[str, np.ndarray]:
        state: dict[str, Any] = {"sigma": self.sigma, "gate": self.gate, **self.net.arrays("net.")}
        for u, clf in enumerate(self.classifiers):
            state[f"mean{u}"], state[f"std{u}"] = self.feature_mean[u], self.feature_std[u]
            for k, v in clf.state_dict().items():
                state[f"clf{u}.{k}"] = v.numpy()
        return state

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        self._layout()
        self.sigma = state["sigma"]
        self.gate = state["gate"] if "gate" in state else np.zeros((2, len(self.units)))
        self.net = BatchedTDNN.from_arrays(state, "net.")
        self.classifiers, self.feature_mean, self.feature_std = [], [], []
        for u, unit in enumerate(self.units):
            self.feature_mean.append(state[f"mean{u}"])
            self.feature_std.append(state[f"std{u}"])
            clf = self._new_classifier(len(state[f"mean{u}"]), len(unit.modes))
            prefix = f"clf{u}."
            clf.load_state_dict(
                {k[len(prefix) :]: torch.from_numpy(v) for k, v in state.items() if k.startswith(prefix)}
            )
            self.classifiers.append(clf.eval())


class CollectedPatternDiagnoser(PatternDiagnoser):
    """``pattern-collected``: one healthy model of the whole plant and one classifier over its
    system states (5 on SeriesPlant), mapped back to per-component labels."""

    name: ClassVar[str] = "pattern-collected"
    collected_default: ClassVar[bool] = True
