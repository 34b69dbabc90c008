"""The fault model bank's models of one plant: the unit layout, a network per (unit, mode), the
noise units and residual energy levels of calibration, the onset signatures and the size
bands; and the residual pipeline that calibration and diagnosis share (one code path).

Training (:meth:`BankModels.fit`): per system state, episodes with it from a random onset on;
every model learns from the samples where its unit has been in its mode for all its taps,
all models at once (:func:`~agents.common.networks.train_bank`). Calibration then measures
each unit's healthy noise and each model's fault-free energy level, and, for the size-band
decisions, the healthy envelopes and size bands (:func:`~agents.bank.bands.calibrate`).
The models keep the settings they were fitted or loaded with.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.bank.bands import BandCalibration, BandSettings
from agents.bank.bands import calibrate as calibrate_bands
from agents.bank.bands import residuals as band_residuals
from agents.bank.config import BankConfig
from agents.base import TRAIN_SEED_BASE, Budget, EnvMaker
from agents.common.networks import BatchedTDNN, train_bank
from agents.common.residuals import MovingMean, Trend, WaveletDenoiser
from agents.common.rollout import collect
from agents.common.self_sensing import FluxPosition, self_sensing_schema, warmup_window
from agents.common.units import Unit, UnitLayout, settled, unit_modes
from fdd_envs import FaultSpec, PlantSchema

# Half a trained size of room beyond each end of a mode's range (but one at neutral): the learnt
# signatures are not exactly linear in the size (the AMB's magnets' force law), so a size fitted
# just past the range's end may still be the fault.
RANGE_ROOM = 0.5
SIGNATURE_FLOOR = 1.0  # mean square of a fault model's signature (noise units^2) below which its size is not fitted


class BankModels:
    """A bank's models for one plant (``schema``) and its settings (``config``), unfitted until
    :meth:`fit` or :meth:`from_arrays`.

    The layout: ``units`` (:class:`~agents.common.units.UnitLayout`), then the models, unit by
    unit and healthy first, then one per mode, then those of ``size_levels`` (``levels``, per
    unit ``(mode, magnitude)``): ``unit_of``, ``mode_of`` (the model's place in its unit) and
    ``label_of`` (the mode it names) ``(M,)``, ``base`` ``(U,)`` (each unit's healthy model),
    ``size_range`` ``(U, F, 2)``. Fitted: ``net``, ``sigma`` ``(U, O)`` (healthy
    residual noise per unit output), ``level`` ``(M,)`` (fault-free residual energy level),
    ``signature`` ``(U, modes, O)`` (onset signatures) and ``bands`` (size-band decisions).
    """

    def __init__(self, config: BankConfig, schema: PlantSchema):
        self.config, self.schema = config, schema
        self.layout = UnitLayout(
            self_sensing_schema(schema) if config.self_sensing else schema,
            config.collected, config.horizon, config.in_taps, config.out_taps, config.unit_taps,
        )  # fmt: skip
        self.levels = self._level_models()
        n_slots = [len(unit.modes) + len(extra) for unit, extra in zip(self.units, self.levels, strict=True)]
        self.unit_of = np.array([u for u, n in enumerate(n_slots) for _ in range(n)])
        self.mode_of = np.array([i for n in n_slots for i in range(n)])
        self.label_of = np.array(
            [
                i
                for unit, extra in zip(self.units, self.levels, strict=True)
                for i in (*range(len(unit.modes)), *(m for m, _ in extra))
            ]
        )
        self.base = np.array([np.flatnonzero(self.unit_of == u)[0] for u in range(len(self.units))])
        self.size_range = self._size_ranges()
        settings = self.band_settings(config)  # unit names checked before any training, not after it
        # Self-sensing is fitted over the warm-up's samples just before the noise window, so that
        # the sensor unit's noise is measured on the estimate it reads.
        self.sensing = None
        if config.self_sensing:
            quiet = schema.warmup - settings.noise_from
            self.sensing = FluxPosition(schema, *warmup_window(schema.warmup, config.self_sensing, quiet))
        self.net: BatchedTDNN | None = None
        self.sigma = np.zeros((0, 0))
        self.level = np.zeros(0)
        self.signature = np.zeros((0, 0, 0))
        self.bands: BandCalibration | None = None
        self.train_mse: Any = None

    def sensed(self, signals: np.ndarray) -> np.ndarray:
        """Episodes' signals ``(..., T, S)`` from their first sample as the layout reads them:
        with the self-sensing estimate appended where the settings ask for it."""
        return signals if self.sensing is None else self.sensing.episode(signals)

    # The layout's parts that the decisions and the band filter read.
    @property
    def units(self) -> list[Unit]:
        return self.layout.units

    @property
    def lags(self) -> list[tuple[list[int], list[int]]]:
        return self.layout.lags

    @property
    def unit_lag(self) -> np.ndarray:
        return self.layout.unit_lag

    @property
    def max_lag(self) -> int:
        return self.layout.max_lag

    @property
    def n_out(self) -> int:
        return self.layout.n_out

    @property
    def n_feat(self) -> int:
        return self.layout.n_feat

    @property
    def out_mask(self) -> np.ndarray:
        return self.layout.out_mask

    @property
    def scale(self) -> np.ndarray:
        return self.layout.scale

    def at_rail(self, targets: np.ndarray) -> np.ndarray:
        return self.layout.at_rail(targets)

    def _level_models(self) -> list[list[tuple[int, float]]]:
        """Per unit the fault models beyond one per mode, ``(mode index, magnitude)``: each mode
        at ``size_levels`` times its default magnitude's deviation from neutral, where the mode's
        range holds it."""
        out: list[list[tuple[int, float]]] = []
        for unit in self.units:
            extra = []
            faults = () if unit.component is None else self.schema.components[unit.component].faults
            for i, f in enumerate(faults, start=1):
                for k in self.config.size_levels:
                    magnitude = f.magnitude_at(k)
                    if f.low <= magnitude <= f.high and magnitude != f.neutral:
                        extra.append((i, magnitude))
            out.append(extra)
        return out

    def model_name(self, m: int) -> str:
        """``unit.mode`` of model ``m``, with its magnitude for a model of ``size_levels``."""
        u, slot = int(self.unit_of[m]), int(self.mode_of[m])
        unit = self.units[u]
        name = f"{unit.name}.{unit.modes[self.label_of[m]]}"
        return name if slot < len(unit.modes) else f"{name}@{self.levels[u][slot - len(unit.modes)][1]:g}"

    def _size_ranges(self) -> np.ndarray:
        """Per unit and fault model ``(U, F, 2)``: the lowest and highest size (in multiples of
        the model's trained deviation from neutral) the mode's range allows, each end widened
        by :data:`RANGE_ROOM`. A size of no magnitude the plant can have is not that fault: a
        gain fitted well below zero to a residual where the block's output nears zero is a bias,
        a share lost fitted below zero a sensor bias. Where the range ends at neutral the size
        stops there exactly (a share of a coil or amplifier lost is in [0, 1])."""
        F = max(int((self.unit_of == u).sum()) for u in range(len(self.units))) - 1
        out = np.empty((len(self.units), F, 2))
        out[...] = (-np.inf, np.inf)  # padding: no mode there
        for m in np.flatnonzero(self.mode_of > 0):
            u, unit = int(self.unit_of[m]), self.units[self.unit_of[m]]
            name, slot = unit.modes[self.label_of[m]], int(self.mode_of[m])
            comp, mode = (unit.name, name) if unit.component is not None else name.split(".", 1)
            f = self.schema.component(comp).fault(mode)
            trained = f.default if slot < len(unit.modes) else self.levels[u][slot - len(unit.modes)][1]
            k = (trained - f.neutral) / (f.default - f.neutral)  # the model's size in the mode's multiples
            lo, hi = sorted(e / k for e in f.multiples())
            out[u, slot - 1] = (lo - RANGE_ROOM if lo else 0.0, hi + RANGE_ROOM if hi else 0.0)
        return out

    # -- training -----------------------------------------------------------------------------
    def fit(self, make: EnvMaker, budget: Budget) -> None:
        """Per system state, episodes with it from a random onset on (so other components'
        models see its onset, e.g. a jump in their input); models learn from the samples
        where their unit has been in their mode for all their taps."""
        schema = self.schema
        p = self.config
        if p.train_snr_db is not None:
            make = EnvMaker(make, snr_db=p.train_snr_db)
        # Per system state, then per model of size_levels (its mode at its magnitude, whose
        # episodes carry the model's place in its unit as their truth: the rows it learns from).
        states: list[tuple[str, str, float | None, tuple[int, int, int] | None]] = [
            (name, mode, None, None) for name, mode in schema.system_states
        ]
        for unit, extra in zip(self.units, self.levels, strict=True):
            for slot, (i, magnitude) in enumerate(extra, start=len(unit.modes)):
                states.append((unit.name, unit.modes[i], magnitude, (int(unit.component), i, slot)))
        n_fit, n_cal = p.episodes, p.calib_episodes
        if budget.episodes is not None:
            per_state = max(2, budget.episodes // len(states))
            n_cal = max(1, per_state // 3)  # the calibration needs a run: a small budget still gets one
            n_fit = per_state - n_cal
        rng = np.random.default_rng(p.seed)
        T, warmup = schema.episode_length, schema.warmup
        # Band decisions: onsets anywhere in the first third after the warm-up. The fuzzy ones
        # keep the tables' rule (before a third of the episode: on AMB-v0 every fault from the
        # warm-up's end), which their onset signatures were calibrated on.
        latest = warmup + (T - warmup) // 3 if p.decision == "band" else T // 3
        scenarios, relabel = [], []
        for s, (name, mode, magnitude, moved) in enumerate(states):
            for _ in range(n_fit + n_cal):
                onset = int(rng.integers(warmup, max(warmup + 1, latest)))
                spec = FaultSpec(name, mode, onset=onset, duration=T - onset, magnitude=magnitude)
                scenarios.append([spec] if s else [])
                relabel.append(moved)
        base = TRAIN_SEED_BASE + 100_000 * p.seed
        # The system states' runs, then the band calibration's (both as without size_levels: the
        # same healthy units calibrate a bank with or without them), then the size levels' runs.
        n_plain = len(schema.system_states) * (n_fit + n_cal)
        band_seed = base + n_plain
        seeds = np.r_[np.arange(base, band_seed), band_seed + 2 * p.band_episodes + np.arange(len(scenarios) - n_plain)]
        fit = np.tile(np.r_[np.ones(n_fit, bool), np.zeros(n_cal, bool)], len(states))
        pick = [np.flatnonzero(fit), np.flatnonzero(~fit)]
        # The models learn from the training signal (if any); the energy levels come from the plant as it runs.
        train_make = EnvMaker(make, **p.train_env) if p.train_env else make
        runs = collect(train_make, seeds[fit].tolist(), [scenarios[i] for i in pick[0]])
        self._fit_models(self.sensed(runs.signals), _relabelled(runs.modes, [relabel[i] for i in pick[0]]), rng)
        runs = collect(make, seeds[~fit].tolist(), [scenarios[i] for i in pick[1]])
        self._calibrate(self.sensed(runs.signals), _relabelled(runs.modes, [relabel[i] for i in pick[1]]))
        if p.decision == "band":
            self._calibrate_bands(make, band_seed)

    def _calibrate_bands(self, make: EnvMaker, seed: int) -> None:
        """Fault-free runs of the nominal plant (the noise envelope) and of units drawn within
        ``band_spread`` (the healthy envelope and size bands)."""
        p, n = self.config, self.config.band_episodes
        nominal = collect(make, list(range(seed, seed + n)), [[]] * n)
        spread_make = make.spread(p.band_spread) if p.band_spread > 0 else None
        spread = None if spread_make is None else collect(spread_make, list(range(seed + n, seed + 2 * n)), [[]] * n)
        runs = [self._band_residuals(r.signals, r.length) for r in (nominal, spread) if r is not None]
        self.bands = calibrate_bands(
            self, runs[0], runs[1] if len(runs) > 1 else [], self.band_settings(self.config), self.config.denoiser
        )

    def _band_residuals(self, signals: np.ndarray, length: np.ndarray) -> list[np.ndarray]:
        out = []
        for sig, n in zip(signals, length, strict=True):
            pred, target = self.predict_all(self.sensed(sig[:n]), from_start=True)
            out.append(band_residuals(self, pred, target))
        return out

    def band_settings(self, config: BankConfig) -> BandSettings:
        """The size-band decisions' settings: ``config``'s (the fit's, or an episode's) on this plant."""
        p, schema = config, self.schema
        # The noise is measured before the warm-up's end, over at most its last 2000 samples (an AMB
        # lift-off's transient stays out) and at least 64 once every tap is filled.
        filled = self.layout.filled
        noise_to = max(schema.warmup, filled + 65)
        noise_from = max(filled + 1, noise_to - 2000)
        # A baseline unit's zero ends a denoiser's window, a memory and an energy window before the
        # noise window's end (no fit from there on holds a sample before it) where the warm-up
        # allows, and comes from the noise window's second half: an AMB's rotor still settles after
        # its lift-off in the first (the residual's mean there is off by 8 noise sigmas).
        delay = p.wavelet_length if p.wavelet != "none" else 0
        zero_to = max(noise_from + 64, noise_to - p.size_memory - p.active_window - delay)
        return BandSettings(
            window=p.active_window, memory=p.size_memory, short_memory=max(1, p.size_memory // 5),
            margin=p.active_margin, z=p.size_z,
            band_margin=p.band_margin, explained=p.explained, unknown_margin=p.unknown_margin, hold=p.hold,
            explain_away=p.explain_away, joint=p.joint, active_long=p.active_long, ramps=p.ramps, keep=p.keep, restart=p.restart,
            warmup=schema.warmup, noise_from=noise_from, noise_to=noise_to,
            baseline=self._unit_indices("baseline_units", p.baseline_units),
            unexplaining=self._unit_indices("unexplaining_units", p.unexplaining_units),
            zero_from=(noise_from + zero_to) // 2,
            zero_to=zero_to,
        )  # fmt: skip

    def _unit_indices(self, key: str, names: tuple[str, ...]) -> tuple[int, ...]:
        units = [u.name for u in self.units]
        missing = [n for n in names if n not in units]
        if missing:
            raise ValueError(f"{key} names units {missing}; the units are {units}")
        return tuple(units.index(n) for n in names)

    def _fit_models(self, signals: np.ndarray, modes: np.ndarray, rng: np.random.Generator) -> None:
        """Sample ``max_rows`` rows per model, an episode at a time (long episodes, many taps),
        from up to twice as many. Band decisions: spread evenly over the episodes that hold the
        model's mode (a fault model's rows are in its own episodes only, and a failure's end in a
        touchdown); the fuzzy ones keep the tables' share per episode, the same for every model,
        which their levels and onset signatures were calibrated on."""
        p, schema = self.config, self.schema
        M, E = len(self.unit_of), len(signals)
        held = np.full(M, float(E))
        for u, unit in enumerate(self.units if p.decision == "band" else ()):
            mode = unit_modes(unit, schema, modes)
            steady = settled(mode, self.max_lag)
            steady[:, : schema.warmup] = False
            for m in np.flatnonzero(self.unit_of == u):
                held[m] = ((mode == self.mode_of[m]) & steady).any(axis=1).sum()
        per_episode = -(-2 * p.max_rows // np.maximum(held, 1)).astype(np.int64)  # rows per model and episode
        parts: list[list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = [[] for _ in range(M)]
        for e in range(E):
            feats, targets = self.layout.features(signals[e])  # (U, T, F), (U, T, O)
            fault_free = ~modes[e].any(axis=-1)  # (T,) before any fault's onset too
            m = 0
            for u, unit in enumerate(self.units):
                mode = unit_modes(unit, schema, modes[e : e + 1])
                steady = settled(mode, self.max_lag)[0]
                steady[: schema.warmup] = False
                ok = steady & np.isfinite(feats[u]).all(-1) & np.isfinite(targets[u]).all(-1)
                for i in range(int((self.unit_of == u).sum())):
                    rows = np.flatnonzero(ok & (mode[0] == i))
                    if len(rows) > per_episode[m]:
                        rows = rng.choice(rows, size=per_episode[m], replace=False)
                    parts[m].append((feats[u][rows], targets[u][rows], fault_free[rows] | (i > 0)))
                    m += 1
        x = np.zeros((M, p.max_rows, self.n_feat))
        y = np.zeros((M, p.max_rows, self.n_out))
        start = np.ones((M, p.max_rows), bool)
        for m in range(M):
            f = np.concatenate([f for f, _, _ in parts[m]])
            t = np.concatenate([t for _, t, _ in parts[m]])
            trusted = np.concatenate([ok for _, _, ok in parts[m]])
            if len(f) == 0:
                raise ValueError(f"no training samples for {self.model_name(m)}: episodes too short for the taps")
            pick = rng.choice(len(f), size=p.max_rows, replace=len(f) < p.max_rows)
            x[m], y[m], start[m] = f[pick], t[pick], trusted[pick]
        self.net = BatchedTDNN(M, self.n_feat, p.hidden, self.n_out, seed=p.seed)
        self.train_mse = train_bank(
            self.net, x, y, self.out_mask[self.unit_of], epochs=p.epochs, trim=p.trim, clip=p.clip_outputs,
            start=start if p.fit_from == "fault-free" else None,
        )  # fmt: skip

    def _calibrate(self, signals: np.ndarray, modes: np.ndarray) -> None:
        """Noise of the healthy residuals, then each model's residual energy level in its own mode."""
        schema = self.schema
        runs = [self.predict_all(signals[e]) for e in range(len(signals))]  # (M, T, O), (U, T, O)
        own = [unit_modes(unit, schema, modes) for unit in self.units]  # (E, T) each
        sigma = np.ones((len(self.units), self.n_out))
        for u in range(len(self.units)):
            rows = settled(own[u], self.max_lag) & (own[u] == 0)
            rows[:, : schema.warmup] = False
            resid = np.concatenate([(target[u] - pred[self.base[u]])[rows[e]] for e, (pred, target) in enumerate(runs)])
            # Robust (MAD): a few transients of other units' faults must not inflate the noise unit.
            sigma[u] = 1.4826 * np.nanmedian(np.abs(resid - np.nanmedian(resid, axis=0)), axis=0)
        self.sigma = np.where(sigma > 0, sigma, 1.0)
        self.level = np.ones(len(self.unit_of))
        outs = [self.energies(pred[:, None], target[:, None]) for pred, target in runs]
        energy = np.concatenate([o["J"] for o in outs])
        self.signature = self._onset_signatures(np.concatenate([o["em"] for o in outs]), own)
        level = np.ones(len(self.unit_of))
        settle = self.max_lag + self.config.window + self.config.wavelet_length
        fault_free = ~modes.any(axis=-1)  # (E, T)
        for m, (u, i) in enumerate(zip(self.unit_of, self.mode_of, strict=True)):
            rows = settled(own[u], settle) & (own[u] == i)
            if i == 0 and self.config.level_on == "fault-free":
                rows &= fault_free
            rows[:, : schema.warmup] = False
            if rows.any():
                level[m] = np.quantile(energy[rows, m], self.config.quantile)
        self.level = np.where(level > 0, level, 1.0)

    def _onset_signatures(self, em: np.ndarray, own: list[np.ndarray]) -> np.ndarray:
        """Per unit and mode ``(U, modes, O)``: the median over calibration runs of the healthy
        residual's window mean one window after the mode's onset (a sensor bias: the jump the
        loop soon hides; zeros where no run has the onset)."""
        W, warmup = self.config.window, self.schema.warmup
        out = np.zeros((len(self.units), max(len(u.modes) for u in self.units), self.n_out))
        for u, unit in enumerate(self.units):
            for i in range(1, len(unit.modes)):
                found = []
                for e, mode in enumerate(own[u]):
                    start = np.flatnonzero((mode[warmup:] == i) & (mode[warmup - 1 : -1] != i))
                    if len(start) and start[0] + warmup + W - 1 < em.shape[1]:
                        found.append(em[e, start[0] + warmup + W - 1, u])
                if found:
                    out[u, i] = np.median(found, axis=0)
        return out

    # -- the residual pipeline ----------------------------------------------------------------
    def predict_all(self, signals: np.ndarray, from_start: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Predictions of every model ``(M, T, O)`` and unit targets ``(U, T, O)`` of one
        episode's ``signals (T, S)`` as the layout reads them (:meth:`sensed`), NaN where a
        model's taps are not all there; with ``from_start`` (the signals begin at the episode's
        first sample), taps before it read the zeros of a plant that starts at rest
        (:attr:`UnitLayout.lead_in`)."""
        pad = self.layout.lead_in if from_start else 0
        if pad:
            pred, target = self.predict_all(self.layout.from_start(signals))
            return pred[:, pad:], target[:, pad:]
        if not self.config.hidden:
            return self._predict_linear(signals)
        gaps = bool(np.isnan(signals).any())
        per_unit = self.layout.features_by_unit(signals)
        T = len(signals)
        # Without a missing sample, only the rows before a unit's oldest tap miss taps.
        invalid = np.arange(T) < self.unit_lag[:, None]
        targets = np.zeros((len(self.units), T, self.n_out))
        feats = []
        for u, (f, y) in enumerate(per_unit):
            if gaps:
                invalid[u] = np.isnan(f).any(axis=-1)
            f[invalid[u]] = 0.0
            feats.append(f)
            targets[u, :, : y.shape[1]] = y
        pred = self.net.predict_groups(feats, self.unit_of)
        pred[invalid[self.unit_of]] = np.nan
        return pred, targets

    def _predict_linear(self, signals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`predict_all` of linear models (:meth:`UnitLayout.predict_linear`)."""
        models = [np.flatnonzero(self.unit_of == u) for u in range(len(self.units))]
        return self.layout.predict_linear(self.net, signals, models)

    def new_filters(self) -> dict[str, Any]:
        """Fresh streaming filters of the fuzzy decisions' energies (see :meth:`energies`)."""
        window = self.config.window
        return {
            "denoise": self.config.denoiser(),
            "ee": MovingMean(window),
            "ed": MovingMean(window),
            "dd": MovingMean(window),
            # The size fits' means, per memory length other than the window (ed, dd are those).
            "long": [
                (models, MovingMean(length), MovingMean(length))
                for length, models in self.memories().items()
                if length != window
            ],
            "trend": Trend(window, self.schema.decision_interval),
            "em": MovingMean(window),
        }

    def memories(self) -> dict[int, np.ndarray]:
        """The models ``(M,)`` mask of each size-fit memory: ``memory``, or the unit's horizon
        (its newest output tap) where that is longer."""
        horizon = np.array([out[0] if out else 0 for _, out in self.lags])[self.unit_of]
        length = np.maximum(self.config.memory, horizon)
        return {int(n): length == n for n in np.unique(length)}

    def energies(
        self,
        pred: np.ndarray,
        target: np.ndarray,
        filters: dict[str, Any] | None = None,
        at: np.ndarray | None = None,
        noise_scale: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """Causal residual energies of a block: ``pred (M, B, n, O)``, ``target (U, B, n, O)``.

        Returns, after every sample or after the samples ``at`` only (the decisions; the
        filters see every sample either way), arrays ``(B, ., M)``: ``J`` (energy), ``x`` (J
        over its level), ``a`` (fitted magnitude), with ``at`` ``trend`` (of x, from one
        decision to the next); ``e`` ``(B, ., U, O)`` (denoised healthy residual) and ``em``
        (its mean over the last ``window`` samples). ``noise_scale``: this episode's noise over
        the calibration's, per unit and output (``adapt_noise``; ``None``: the calibration's).
        """
        filters = self.new_filters() if filters is None else filters
        return self.windows(self.products(pred, target, filters["denoise"], noise_scale), filters, at)

    def products(
        self,
        pred: np.ndarray,
        target: np.ndarray,
        denoise: WaveletDenoiser | None,
        noise_scale: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """The per-sample part of :meth:`energies` (no window restarts reach it): the denoised
        healthy residuals ``e (B, n, U, O)`` and the products ``ee (B, n, U)``, ``ed``, ``dd``
        ``(B, n, M)`` whose window means make the energies."""
        sigma = (self.sigma if noise_scale is None else self.sigma * noise_scale)[self.unit_of][:, None, None, :]
        mask = self.out_mask[self.unit_of][:, None, None, :]
        r = np.moveaxis(np.nan_to_num((target[self.unit_of] - pred) / sigma) * mask, 0, 2)  # (B, n, M, O)
        if denoise is not None:
            r = denoise.step(r)
        e = r[:, :, self.base]  # (B, n, U, O) the healthy residuals
        e_m = e[:, :, self.unit_of]
        d = e_m - r  # each fault model's signature: how far it moves the prediction
        return {"e": e, "ee": (e**2).sum(-1), "ed": (e_m * d).sum(-1), "dd": (d**2).sum(-1)}

    def windows(
        self, products: dict[str, np.ndarray], filters: dict[str, Any], at: np.ndarray | None
    ) -> dict[str, np.ndarray]:
        """The windowed part of :meth:`energies` (what a window restart changes)."""
        ee = filters["ee"].step(products["ee"], at)[:, :, self.unit_of]
        ed, dd = filters["ed"].step(products["ed"], at), filters["dd"].step(products["dd"], at)
        ed_long, dd_long = ed, dd
        if filters["long"]:
            ed_long, dd_long = ed.copy(), dd.copy()
            for models, ed_mean, dd_mean in filters["long"]:
                ed_long[..., models] = ed_mean.step(products["ed"][..., models], at)
                dd_long[..., models] = dd_mean.step(products["dd"][..., models], at)
        p, e = self.config, products["e"]
        if p.adapt:
            # The size from everything since the (re)start: a short window sees one operating
            # point, where a gain and a bias of free sizes look alike.
            # Where a fault model barely moves the prediction (its signature under the noise),
            # its size is not identifiable: keep the trained one rather than a clipped guess.
            a = np.divide(ed_long, dd_long, out=np.ones_like(ed), where=dd_long > SIGNATURE_FLOOR)
            a = np.sign(a + (a == 0)) * np.clip(np.abs(a), p.a_min, p.a_max)
        else:
            a = np.ones_like(ed)
        a[:, :, self.base] = 0.0
        J = np.maximum(ee - 2 * a * ed + a**2 * dd, 0.0)
        x = J / self.level + p.prior * np.log2(np.abs(np.where(a == 0, 1.0, a))) ** 2
        out = {"J": J, "x": x, "a": a, "e": e if at is None else e[:, at], "em": filters["em"].step(e, at)}
        if at is not None:
            out["trend"] = filters["trend"].step(x)
        return out

    def residual_series(self, signals: np.ndarray) -> dict[str, Any]:
        """Every model's residual over one episode ``signals (T, S)``, for plots (seed fig. 5.4).

        Returns ``names`` (``unit.mode`` per model), ``unit`` (its unit index per model),
        ``raw`` and ``denoised`` ``(M, T)``: the residual of each model in units of its unit's
        healthy noise (root sum of squares over the unit's outputs; NaN before the taps fill, where the
        plant does not start at rest).
        """
        pred, target = self.predict_all(self.sensed(np.asarray(signals, dtype=np.float64)), from_start=True)
        sigma = self.sigma[self.unit_of][:, None, :]
        mask = self.out_mask[self.unit_of][:, None, :]
        r = (target[self.unit_of] - pred) / sigma * mask  # (M, T, O)
        valid = np.isfinite(r).all(-1)
        denoiser = self.config.denoiser()
        smooth = (
            np.nan_to_num(r)
            if denoiser is None
            else denoiser.step(np.nan_to_num(r)[None].transpose(0, 2, 1, 3))[0].transpose(1, 0, 2)
        )
        names = [self.model_name(m) for m in range(len(self.unit_of))]
        raw = np.where(valid, np.sqrt((np.nan_to_num(r) ** 2).sum(-1)), np.nan)
        return {"names": names, "unit": self.unit_of.copy(), "raw": raw,
                "denoised": np.where(valid, np.sqrt((smooth**2).sum(-1)), np.nan)}  # fmt: skip

    # -- persistence --------------------------------------------------------------------------
    def arrays(self) -> dict[str, np.ndarray]:
        """The fitted arrays, as a saved bank's ``state.npz`` holds them."""
        bands = {} if self.bands is None else self.bands.arrays("band.")
        return {
            **self.net.arrays("net."),
            "sigma": self.sigma,
            "level": self.level,
            "signature": self.signature,
            **bands,
        }

    @classmethod
    def from_arrays(cls, config: BankConfig, schema: PlantSchema, state: dict[str, np.ndarray]) -> BankModels:
        """The models of :meth:`arrays`, checked against the layout ``config`` gives ``schema``."""
        models = cls(config, schema)
        M, F, H, O = len(models.unit_of), models.n_feat, config.hidden, models.n_out  # noqa: E741
        expected = {"net.lin_w": (M, F, O), "net.lin_b": (M, 1, O), "net.w1": (M, F, H), "net.b1": (M, 1, H),
                    "net.w2": (M, H, O), "sigma": (len(models.units), O), "level": (M,)}  # fmt: skip
        found = {k: tuple(state[k].shape) if k in state else None for k in expected}
        if found != expected:
            raise ValueError(f"saved bank has arrays {found}; the plant and settings need {expected}")
        net = BatchedTDNN.from_arrays(state, "net.")
        models.net, models.sigma, models.level = net, state["sigma"], state["level"]
        n_modes = max(len(u.modes) for u in models.units)
        if state["signature"].shape != (len(models.units), n_modes, O):
            raise ValueError(
                f"saved signature has shape {state['signature'].shape}, need {(len(models.units), n_modes, O)}"
            )
        models.signature = state["signature"]
        if any(k.startswith("band.") for k in state):
            models.bands = BandCalibration.from_arrays(state, "band.")
        return models


def _relabelled(modes: np.ndarray, moves: list[tuple[int, int, int] | None]) -> np.ndarray:
    """The truth ``modes (E, T, C)`` with, in episode ``e`` where ``moves[e]`` is
    ``(component, mode, slot)``, that component's mode written as the model's place ``slot``."""
    if not any(moves):
        return modes
    out = modes.copy()
    for e, move in enumerate(moves):
        if move is not None:
            c, i, slot = move
            out[e, :, c] = np.where(out[e, :, c] == i, slot, out[e, :, c])
    return out
