"""``bank`` and ``bank-collected``: fault model bank diagnosers (seed sections 2.2.2, 4.2.1, 5.3.2).

A *unit* is what one bank explains: a component with its own input and output signals
(``bank``, distributed) or the whole plant, exogenous inputs to all outputs, with one mode per
system state (``bank-collected``). Per unit and mode a small time-delay network
(:mod:`agents.common.networks`) predicts the unit's outputs ``horizon`` samples ahead from its inputs
and its own older outputs; all models of all units train at once. At every sample, causally:

1. residuals of every model, in units of the healthy model's noise;
2. every model's residual is denoised (sliding-window Haar shrinkage,
   :class:`~agents.common.residuals.WaveletDenoiser`); ``e`` is the healthy model's, and each fault
   model's signature ``d_m = e - r_m`` is the change the fault makes to the prediction;
3. per fault model the size ``a_m`` that best explains ``e`` as ``a_m d_m`` is fitted over the
   last ``memory`` samples, and at least the unit's horizon (several operating points: over a
   few samples a gain and a bias of free sizes look alike); ``a_m = 1`` is the trained size and
   ``|a_m|`` is kept in ``[a_min, a_max]``, so a fault of another size or sign is still that
   fault and the healthy state is never a zero-size fault. The mean square of ``e - a_m d_m``
   over the last ``window`` samples is the model's residual energy ``J_m`` (``J_0`` the healthy
   one's); over its calibrated fault-free level, plus ``prior`` per octave squared of
   ``|a_m|``, it is ``x_m`` (about 1 when the model is right);
4. ``x_m``, its distance to the smallest ``x`` (the residual nearest zero) and its trend go into
   a Mamdani classifier (:mod:`agents.bank.fuzzy`) that gives each mode a likelihood;
5. the label is the most likely mode, switched only when a new mode beats the current one by
   ``margin`` (hysteresis); no mode likelier than ``unknown_below`` gives ``unknown``.

The decisions (:mod:`agents.bank.fuzzy_decisions`): a unit labelled healthy leaves healthy only when
its healthy model clearly stops explaining its residual (``x_0 >= detect``; a medium residual
with no better model is not a fault). It is labelled ``unknown`` (detected, not yet isolated)
and its energy windows restart once every tap of the models has passed the change: a window
that still held samples from before the fault would favour whichever fault model happens to
fit the mixture (and an EWMA would need many samples to forget them).

Set ``adapt=False`` for the dissertation's fixed-magnitude bank (``a_m = 1``).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from agents.bank import bands as bank_bands
from agents.bank.bands import BandCalibration, BandFilter, BandSettings
from agents.bank.fuzzy import Mamdani
from agents.bank.fuzzy_decisions import FUZZY_INPUTS, FUZZY_OUTPUT, FUZZY_RULES, BankDecisions
from agents.base import TRAIN_SEED_BASE, BaseDiagnoser, Budget, EnvMaker
from agents.common.networks import BatchedTDNN, train_bank
from agents.common.residuals import MovingMean, Trend, WaveletDenoiser
from agents.common.rollout import collect
from agents.common.units import UnitTaps, settled, unit_modes
from fdd_envs import FaultSpec

SIGNATURE_FLOOR = 1.0  # mean square of a fault model's signature (noise units^2) below which its size is not fitted


class ModelBankDiagnoser(BankDecisions, UnitTaps, BaseDiagnoser):
    """Fault model bank: a network per (unit, mode), residual energies, fuzzy likelihoods.

    Args:
        collected: one bank for the whole plant (system states) instead of one per component.
        horizon: samples ahead each model predicts (its newest output tap is ``horizon`` old).
        in_taps: input taps ``0 .. in_taps - 1``.
        out_taps: output taps ``horizon .. horizon + out_taps - 1``. The default, none, makes each
            model an output-error model (its prediction from the inputs alone): a fault's effect
            on it is then the same from the onset on, a bias a constant and a gain a share of
            the output, which a fitted size scales (with the unit's own older outputs as taps, the
            prediction takes up part of a persistent fault after ``horizon`` samples).
        unit_taps: per unit name, overrides of ``horizon``, ``in_taps``, ``out_taps`` (the
            seed's step 3: a static network where the data show no time dependence, a
            time-delay one where they do; e.g. ``{"pa1": {"in_taps": 1, "out_taps": 0}}``).
        hidden: tanh units per network (beside the linear part; 0, the default: linear models,
            whose signatures scale exactly with the fault's size).
        epochs: full-batch Adam steps after the least-squares start.
        episodes: training episodes per system state (each with the state throughout).
        calib_episodes: calibration episodes per system state.
        max_rows: training rows per model (sampled).
        train_snr_db: SNR of the training data (``None``: the env's).
        train_env: other env settings for the training and calibration runs, e.g. a test
            signal (``{"excitation": {"amplitude": 3e-5}}`` on AMB-v0): closed-loop data at one
            operating point cannot tell a model's inputs apart; the models stay valid without it.
        trim: robust fit of the networks' linear part (drop rows over ``trim`` robust sigmas,
            e.g. at a saturation); ``None``: plain least squares.
        clip_outputs: saturate each model's outputs at the range of its training targets.
        fit_from: the rows a healthy model's fit starts from: every sample its unit is healthy
            (``"healthy"``) or the fault-free ones (``"fault-free"``: the fault-free runs and
            the fault runs before their onsets). With ``trim``, the rounds then admit the other
            samples within ``trim`` robust sigmas: the regimes of other faults that the unit's
            healthy physics still explains, where one a linear model cannot represent (the
            rotor held on a backup bearing) tilts a fit of all.
        wavelet: ``"haar"`` etc., or ``"none"`` to skip the denoiser.
        wavelet_length: the denoiser's sliding window.
        wavelet_level: its decomposition depth.
        window: samples of the moving window of the residual energies (and the trend's span).
        memory: samples over which each fault's size is fitted (default: the energy window;
            400 fits other sizes better, 64% vs 20% accuracy at x0.5/x2, but then a novel
            dynamics change is taken for a known fault: see the README), and at least the
            unit's horizon: a residual ``h`` samples ahead sums ``h`` samples' noise, so over
            fewer it holds less than one independent sample (on AMB at SNR 55 the coils'
            sizes, 50 ahead, then swung from 0.3 to 1.5 and their shorts' labels with them).
        adapt: fit each fault's magnitude (else the trained magnitude only).
        a_min: the smallest allowed ``|a_m|`` (fault size relative to the trained one; fuzzy).
        a_max: the largest.
        prior: added to ``x_m`` per octave squared of ``|a_m|`` away from 1: where the data
            cannot tell two faults apart (one operating point: a gain looks like a bias), the
            one nearer its trained size wins.
        detect: healthy residual energy (over its level) that starts isolation.
        margin: likelihood a new mode must gain over the current label to replace it.
        explain_away: a unit's alarm is reported as healthy while another unit's alarm, raised
            no later (or cleared within the plant's recovery), has a healthy-model residual
            energy at least this many times larger (its fault reaching this unit through a
            shared signal, the dissertation's "unknown input"); ``None``: off. A weaker second fault
            during a first one is then missed.
        explain_unknown: a unit's alarm that none of its models explains (``unknown``, or a
            fault label for fewer than 3 decisions) is reported as healthy while an alarm raised
            before it on another unit (or at the same decision, with a larger residual) is on or
            ended less than 16 spans of the models' memory ago: the first fault's effect through
            a shared signal, which the unit's models were not trained on (a coil short moving the
            rotor under the other coil). A second, novel fault during a first one is then
            reported only once isolated.
        onset_signatures: at a detection, label at once the fault mode whose onset signature
            (the healthy residual's mean one window after its onset, from the calibration
            runs) the residual matches, instead of ``unknown``: a fault the loop soon hides (a
            sensor bias) is told by its onset.
        adapt_noise: samples before the filters start (just before the warm-up's end) over
            which each episode measures its healthy residuals' noise; a larger noise than in
            calibration scales the noise unit up (an env noisier than the training one).
            0: off.
        unknown_below: below this best likelihood the label is ``unknown``.
        quantile: of the fault-free residual energy, taken as its level (``x = 1``).
        level_on: a healthy model's level from every sample its unit is healthy (``"healthy"``,
            the other units' faults included) or from fault-free runs only (``"fault-free"``:
            more sensitive where other units' faults drive the plant far from normal).
        decision: ``"band"`` (:mod:`agents.bank.bands`: a fault is what a fault model explains at
            a size no healthy unit of the plant reaches, per sample) or ``"fuzzy"`` (the
            dissertation's: residual energies over their levels into a Mamdani classifier, with
            the sequential rules of :mod:`agents.bank.fuzzy_decisions`; the settings above from
            ``window`` to ``level_on`` are its).
        active_window: (band) samples of the short energy window that marks active samples.
        size_memory: (band) samples over which each fault's size is fitted.
        active_margin: (band) over the fault-free runs' largest short-window energy: active.
        size_z: (band) standard errors a size must lie beyond its healthy band.
        joint: (band) a mode is also a candidate where the joint fit of all its unit's signatures
            puts its size beyond that fit's healthy band: where healthy spread moves the residual
            as a fault would (an amplifier whose fast current loop amplifies a gain mismatch
            looks like one that lost its loop gain), each parameter gets its own share.
        size_prior: (band) added to the share of the residual a mode leaves, per octave squared
            of its fitted size away from the trained one, when the candidates are ranked: of modes
            that explain alike (a lost share of the signal and a gain below 1), the one trained
            nearer the size wins.
        active_long: (band) the residual energy over ``size_memory`` samples also marks active
            samples (a small persistent residual: a sensor bias the loop holds the rotor against).
        band_spread: (band) the units of the plant the healthy bands are learnt from: fault-free
            runs with ``params_spread`` this (0: the nominal plant only).
        band_margin: (band) the healthy bands times this.
        explained: (band) the share of the active residual energy a fault model may leave.
        unknown_margin: (band) an active residual this many times over the healthy units'
            largest that no model explains is ``unknown`` (a fault the bank does not know).
        hold: (band) samples a fault label holds through samples that look healthy.
        band_episodes: (band) fault-free calibration runs of the nominal plant, and as many of
            the spread.
        seed: training seeds and network initialisation.
    """

    name: ClassVar[str] = "bank"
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
        epochs: int = 300,
        episodes: int = 4,
        calib_episodes: int = 2,
        max_rows: int = 4000,
        train_snr_db: float | None = None,
        train_env: dict[str, Any] | None = None,
        trim: float | None = None,
        clip_outputs: bool = False,
        fit_from: str = "healthy",
        wavelet: str = "haar",
        wavelet_length: int = 16,
        wavelet_level: int = 2,
        window: int = 10,
        memory: int = 10,
        adapt: bool = True,
        a_min: float = 0.25,
        a_max: float = 4.0,
        prior: float = 1.5,
        detect: float = 8.0,
        margin: float = 0.1,
        explain_away: float | None = None,
        explain_unknown: bool = False,
        onset_signatures: bool = False,
        adapt_noise: int = 0,
        unknown_below: float = 0.4,
        quantile: float = 0.999,
        level_on: str = "healthy",
        decision: str = "band",
        active_window: int = 3,
        size_memory: int = 100,
        active_margin: float = 1.3,
        size_z: float = 2.0,
        joint: bool = False,
        size_prior: float = 0.0,
        active_long: bool = False,
        band_spread: float = 0.05,
        band_margin: float = 1.2,
        explained: float = 0.2,
        unknown_margin: float = 3.0,
        hold: int = 3,
        band_episodes: int = 48,
        seed: int = 0,
    ):
        collected = self.collected_default if collected is None else bool(collected)
        super().__init__(
            collected=collected, horizon=horizon, in_taps=in_taps, out_taps=out_taps,
            unit_taps={k: dict(v) for k, v in (unit_taps or {}).items()}, hidden=hidden, epochs=epochs,
            episodes=episodes, calib_episodes=calib_episodes, max_rows=max_rows, train_snr_db=train_snr_db,
            train_env=dict(train_env or {}), trim=trim, clip_outputs=bool(clip_outputs), fit_from=fit_from,
            wavelet=wavelet, wavelet_length=wavelet_length, wavelet_level=wavelet_level, window=window, memory=memory, adapt=adapt,
            a_min=a_min, a_max=a_max, prior=prior, detect=detect, margin=margin, explain_away=explain_away, explain_unknown=bool(explain_unknown), onset_signatures=bool(onset_signatures), adapt_noise=adapt_noise, unknown_below=unknown_below, quantile=quantile, level_on=level_on,
            decision=decision, active_window=active_window, size_memory=size_memory, active_margin=active_margin, size_z=size_z,
            joint=joint, size_prior=size_prior, active_long=active_long,
            band_spread=band_spread, band_margin=band_margin, explained=explained, unknown_margin=unknown_margin, hold=hold,
            band_episodes=band_episodes, seed=seed,
        )  # fmt: skip
        self.check_int_params(
            {"horizon": 1, "in_taps": 1, "out_taps": 0, "hidden": 0, "epochs": 0, "episodes": 1, "calib_episodes": 1, "max_rows": 10, "adapt_noise": 0,
             "active_window": 1, "size_memory": 1, "hold": 0, "band_episodes": 1}
        )  # fmt: skip
        self.check_float_params(
            {"a_min": (0, None), "a_max": (0, None), "prior": (0, None), "detect": (0, None), "margin": (0, 1),
             "quantile": (0, 1), "unknown_below": (0, 1), "explain_away": (None, None), "trim": (0, None),
             "active_margin": (0, None), "size_z": (0, None), "band_margin": (0, None), "explained": (0, 1),
             "unknown_margin": (0, None), "band_spread": (0, 0.5), "size_prior": (0, None)},
            optional=("explain_away", "trim"),
        )  # fmt: skip
        for name, value in (("adapt", adapt), ("clip_outputs", clip_outputs), ("explain_unknown", explain_unknown),
                            ("onset_signatures", onset_signatures), ("joint", joint), ("active_long", active_long)):  # fmt: skip
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{name} must be true or false, got {value!r}")
        if decision not in ("band", "fuzzy"):
            raise ValueError(f"decision must be 'band' or 'fuzzy', got {decision!r}")
        if not 0 < a_min < a_max:
            raise ValueError(f"need 0 < a_min < a_max, got a_min={a_min!r}, a_max={a_max!r}")
        if not 0 < quantile < 1 or not 0 <= margin < 1 or not 0 < unknown_below < 1:
            raise ValueError(
                f"quantile, unknown_below must be in (0, 1) and margin in [0, 1), got {quantile!r}, {unknown_below!r}, {margin!r}"
            )
        if explain_away is not None and not explain_away >= 1:
            raise ValueError(f"explain_away must be None or a ratio >= 1, got {explain_away!r}")
        for name, value in (("level_on", level_on), ("fit_from", fit_from)):
            if value not in ("healthy", "fault-free"):
                raise ValueError(f"{name} must be 'healthy' or 'fault-free', got {value!r}")
        self._denoiser_args()  # checks the wavelet settings
        MovingMean(window), MovingMean(memory)  # check the windows
        self.fuzzy = Mamdani(FUZZY_INPUTS, FUZZY_OUTPUT, FUZZY_RULES)
        self.net: BatchedTDNN | None = None
        self.sigma = np.zeros((0, 0))  # (U, O) healthy residual std per unit output
        self.level = np.zeros(0)  # (M,) fault-free residual energy level of each model
        self.signature = np.zeros((0, 0, 0))  # (U, modes, O) onset signatures (onset_signatures)
        self._noise_scale = np.ones(1)  # (U, O) this episode's noise over the calibration's (adapt_noise)
        self.bands: BandCalibration | None = None  # decision="band": the healthy envelopes and size bands
        # Set to [] to record every decision from the first one the filters see ("t": samples so far).
        self.trace: list[dict[str, Any]] | None = None

    # -- layout -----------------------------------------------------------------------------
    def _denoiser_args(self) -> WaveletDenoiser | None:
        p = self.params
        if p["wavelet"] == "none":
            return None
        return WaveletDenoiser(p["wavelet_length"], p["wavelet"], p["wavelet_level"])

    def _layout(self) -> None:
        self._layout_units()
        self.unit_of = np.array([u for u, unit in enumerate(self.units) for _ in unit.modes])
        self._mode_of = np.array([i for unit in self.units for i in range(len(unit.modes))])
        self.base = np.array([np.flatnonzero(self.unit_of == u)[0] for u in range(len(self.units))])
        self.size_sign = self._size_signs()

    def _size_signs(self) -> np.ndarray:
        """Per unit and fault mode ``(U, F)`` the sign a fitted size must have: +1 where the mode's
        magnitude cannot cross its neutral value (a share of a coil or amplifier lost is in
        [0, 1]; a sensor bias that a lost signal's model fits at a negative share is a bias), 0
        where it can go either way."""
        schema = self._schema()
        F = max(len(u.modes) for u in self.units) - 1
        sign = np.zeros((len(self.units), F))
        for u, unit in enumerate(self.units):
            for i, name in enumerate(unit.modes[1:]):
                comp, mode = (unit.name, name) if unit.component is not None else name.split(".", 1)
                fault = next(c for c in schema.components if c.name == comp).fault(mode)
                lo, hi = sorted(((fault.low - fault.neutral) / (fault.default - fault.neutral),
                                 (fault.high - fault.neutral) / (fault.default - fault.neutral)))  # fmt: skip
                sign[u, i] = 1.0 if lo >= 0 else -1.0 if hi <= 0 else 0.0
        return sign

    # -- training ---------------------------------------------------------------------------
    def train(self, make: EnvMaker, budget: Budget) -> None:
        """Per system state, episodes with it from a random onset on (so other components'
        models see its onset, e.g. a jump in their input); models learn from the samples
        where their unit has been in their mode for all their taps."""
        schema = self._schema()
        self._layout()
        p = self.params
        if p["train_snr_db"] is not None:
            make = EnvMaker(make, snr_db=p["train_snr_db"])
        n_states = len(schema.system_states)
        n_fit, n_cal = p["episodes"], p["calib_episodes"]
        if budget.episodes is not None:
            per_state = max(2, budget.episodes // n_states)
            n_cal = max(1, per_state // 3)  # the calibration needs a run: a small budget still gets one
            n_fit = per_state - n_cal
        rng = np.random.default_rng(p["seed"])
        T, warmup = schema.episode_length, schema.warmup
        # Band decisions: onsets anywhere in the first third after the warm-up. The fuzzy ones
        # keep the tables' rule (before a third of the episode: on AMB-v0 every fault from the
        # warm-up's end), which their onset signatures were calibrated on.
        latest = warmup + (T - warmup) // 3 if p["decision"] == "band" else T // 3
        scenarios = []
        for s in range(n_states):
            name, mode = schema.system_states[s]
            for _ in range(n_fit + n_cal):
                onset = int(rng.integers(warmup, max(warmup + 1, latest)))
                scenarios.append([FaultSpec(name, mode, onset=onset, duration=T - onset)] if s else [])
        base = TRAIN_SEED_BASE + 100_000 * p["seed"]
        seeds = np.arange(base, base + len(scenarios))
        fit = np.tile(np.r_[np.ones(n_fit, bool), np.zeros(n_cal, bool)], n_states)
        pick = [scenarios[i] for i in np.flatnonzero(fit)], [scenarios[i] for i in np.flatnonzero(~fit)]
        # The models learn from the training signal (if any); the levels come from the plant as it runs.
        runs = collect(EnvMaker(make, **p["train_env"]) if p["train_env"] else make, seeds[fit].tolist(), pick[0])
        self._fit_models(runs.signals, runs.modes, rng)
        runs = collect(make, seeds[~fit].tolist(), pick[1])
        self._calibrate(runs.signals, runs.modes)
        if p["decision"] == "band":
            self._calibrate_bands(make, int(seeds[-1]) + 1)

    def _calibrate_bands(self, make: EnvMaker, seed: int) -> None:
        """Fault-free runs of the nominal plant (the noise envelope) and of units drawn within
        ``band_spread`` (the healthy envelope and size bands)."""
        p, n = self.params, self.params["band_episodes"]
        nominal = collect(make, list(range(seed, seed + n)), [[]] * n)
        spread_make = make.spread(p["band_spread"]) if p["band_spread"] > 0 else None
        spread = None if spread_make is None else collect(spread_make, list(range(seed + n, seed + 2 * n)), [[]] * n)
        runs = [self._band_residuals(r.signals, r.length) for r in (nominal, spread) if r is not None]
        self.bands = bank_bands.calibrate(
            self, runs[0], runs[1] if len(runs) > 1 else [], self._band_settings(), self._denoiser_args
        )

    def _band_residuals(self, signals: np.ndarray, length: np.ndarray) -> list[np.ndarray]:
        out = []
        for sig, n in zip(signals, length, strict=True):
            pred, target = self._predict_all(sig[:n])
            out.append(bank_bands.residuals(self, pred, target))
        return out

    def _band_settings(self) -> BandSettings:
        p, schema = self.params, self._schema()
        # The noise is measured before the warm-up's end, over at most its last 2000 samples (an AMB
        # lift-off's transient stays out) and at least 64 once every tap is filled.
        noise_to = max(schema.warmup, self.max_lag + 65)
        return BandSettings(
            window=p["active_window"], memory=p["size_memory"], short_memory=max(1, p["size_memory"] // 5),
            margin=p["active_margin"], z=p["size_z"],
            band_margin=p["band_margin"], explained=p["explained"], unknown_margin=p["unknown_margin"], hold=p["hold"],
            explain_away=p["explain_away"], joint=p["joint"], size_prior=p["size_prior"], active_long=p["active_long"],
            warmup=schema.warmup, noise_from=max(self.max_lag + 1, noise_to - 2000), noise_to=noise_to,
        )  # fmt: skip

    def _fit_models(self, signals: np.ndarray, modes: np.ndarray, rng: np.random.Generator) -> None:
        """Sample ``max_rows`` rows per model, an episode at a time (long episodes, many taps)."""
        p, schema = self.params, self._schema()
        M, E = len(self.unit_of), len(signals)
        per_episode = -(-2 * p["max_rows"] // E)
        parts: list[list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = [[] for _ in range(M)]
        for e in range(E):
            feats, targets = self._features(signals[e])  # (U, T, F), (U, T, O)
            fault_free = ~modes[e].any(axis=-1)  # (T,) before any fault's onset too
            m = 0
            for u, unit in enumerate(self.units):
                mode = unit_modes(unit, schema, modes[e : e + 1])
                steady = settled(mode, self.max_lag)[0]
                steady[: schema.warmup] = False
                ok = steady & np.isfinite(feats[u]).all(-1) & np.isfinite(targets[u]).all(-1)
                for i in range(len(unit.modes)):
                    rows = np.flatnonzero(ok & (mode[0] == i))
                    if len(rows) > per_episode:
                        rows = rng.choice(rows, size=per_episode, replace=False)
                    parts[m].append((feats[u][rows], targets[u][rows], fault_free[rows] | (i > 0)))
                    m += 1
        x = np.zeros((M, p["max_rows"], self.n_feat))
        y = np.zeros((M, p["max_rows"], self.n_out))
        start = np.ones((M, p["max_rows"]), bool)
        for m in range(M):
            f = np.concatenate([f for f, _, _ in parts[m]])
            t = np.concatenate([t for _, t, _ in parts[m]])
            trusted = np.concatenate([ok for _, _, ok in parts[m]])
            if len(f) == 0:
                unit = self.units[self.unit_of[m]]
                raise ValueError(
                    f"no training samples for {unit.name}.{unit.modes[self._mode_of[m]]}: episodes too short for the taps"
                )
            pick = rng.choice(len(f), size=p["max_rows"], replace=len(f) < p["max_rows"])
            x[m], y[m], start[m] = f[pick], t[pick], trusted[pick]
        self.net = BatchedTDNN(M, self.n_feat, p["hidden"], self.n_out, seed=p["seed"])
        self.train_mse = train_bank(
            self.net, x, y, self.out_mask[self.unit_of], epochs=p["epochs"], trim=p["trim"], clip=p["clip_outputs"],
            start=start if p["fit_from"] == "fault-free" else None,
        )  # fmt: skip

    def _calibrate(self, signals: np.ndarray, modes: np.ndarray) -> None:
        """Noise of the healthy residuals, then each model's residual energy level in its own mode."""
        schema = self._schema()
        runs = [self._predict_all(signals[e]) for e in range(len(signals))]  # (M, T, O), (U, T, O)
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
        outs = [self._energies(pred[:, None], target[:, None]) for pred, target in runs]
        energy = np.concatenate([o["J"] for o in outs])
        self.signature = self._onset_signatures(np.concatenate([o["em"] for o in outs]), own)
        level = np.ones(len(self.unit_of))
        settle = self.max_lag + self.params["window"] + self.params["wavelet_length"]
        fault_free = ~modes.any(axis=-1)  # (E, T)
        for m, (u, i) in enumerate(zip(self.unit_of, self._mode_of, strict=True)):
            rows = settled(own[u], settle) & (own[u] == i)
            if i == 0 and self.params["level_on"] == "fault-free":
                rows &= fault_free
            rows[:, : schema.warmup] = False
            if rows.any():
                level[m] = np.quantile(energy[rows, m], self.params["quantile"])
        self.level = np.where(level > 0, level, 1.0)

    def _onset_signatures(self, em: np.ndarray, own: list[np.ndarray]) -> np.ndarray:
        """Per unit and mode ``(U, modes, O)``: the median over calibration runs of the healthy
        residual's window mean one window after the mode's onset (a sensor bias: the jump the
        loop soon hides; zeros where no run has the onset)."""
        W, warmup = self.params["window"], self._schema().warmup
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

    # -- diagnosis ---------------------------------------------------------------------------
    def reset(self) -> None:
        if self.params["decision"] == "fuzzy":
            return super().reset()
        BaseDiagnoser.reset(self)
        self._start_episode()
        if self.bands is None:
            raise RuntimeError(f"{type(self).__name__} has no size bands: fit it (or load one saved with them)")
        self._band = BandFilter(self, self.bands, self._band_settings(), self._denoiser_args())
        self._unit_labels = np.zeros(len(self.units), np.int64)

    def predict(self, obs: np.ndarray) -> np.ndarray:
        if self.params["decision"] == "fuzzy":
            return super().predict(obs)
        K = self._schema().decision_interval
        new = np.asarray(obs, dtype=np.float64)[-K:]
        self._history = np.vstack([self._history, new])[-(self.max_lag + K) :]
        self._t += K
        pred, target = self._predict_all(self._history)
        labels = self._band.step(bank_bands.residuals(self, pred[:, -K:], target[:, -K:]))
        self._unit_labels = labels[-1]
        self.last_labels = self._band_component_labels(labels[-1:], self._band.worst[-1:])[0]
        return self.last_labels

    def predict_episode(self, signals: np.ndarray) -> np.ndarray:
        if self.params["decision"] == "fuzzy":
            return super().predict_episode(signals)
        K = self._schema().decision_interval
        self.reset()
        signals = np.asarray(signals, dtype=np.float64)
        n = len(signals) // K
        pred, target = self._predict_all(signals[: n * K])
        labels = self._band.step(bank_bands.residuals(self, pred, target))[K - 1 :: K]
        self._t = n * K
        decisions = self._band_component_labels(labels, self._band.worst[K - 1 :: K])
        self.last_labels = decisions[-1] if n else np.zeros(self.n_components, np.int64)
        if n:
            self._unit_labels = labels[-1]
        return decisions

    def confidence(self) -> list[np.ndarray]:
        if self.params["decision"] == "fuzzy":
            return super().confidence()
        return BaseDiagnoser.confidence(self)

    def explain(self) -> str:
        if self.params["decision"] == "fuzzy":
            return super().explain()
        band = getattr(self, "_band", None)
        if band is None or not band.fit:
            return "no samples seen yet"
        f, parts = band.fit, []
        for u, unit in enumerate(self.units):
            label = int(self._unit_labels[u])
            name = unit.modes[label] if label < len(unit.modes) else "unknown"
            if not f["active"][u]:
                parts.append(f"{unit.name}: {name} (residual within the noise)")
                continue
            fits = ", ".join(
                f"{m} size {f['a'][u, i]:+.2f}x (left {100 * f['J'][u, i] / max(f['ee'][u], 1e-12):.0f}%)"
                for i, m in enumerate(unit.modes[1:])
            )
            parts.append(f"{unit.name}: {name} (energy {f['E'][u]:.3g} noise units; {fits})")
        return "; ".join(parts)

    def _band_component_labels(self, unit_labels: np.ndarray, worst: np.ndarray) -> np.ndarray:
        """Component labels ``(n, C)`` of unit labels ``(n, U)``: the same for a distributed bank;
        a collected bank's system state as its components' labels, its ``unknown`` on the
        component of the output that strays most (``worst (n, U)``)."""
        if not self.params["collected"]:
            return unit_labels
        schema = self._schema()
        out = np.zeros((len(unit_labels), len(schema.components)), np.int64)
        for i, (state, o) in enumerate(zip(unit_labels[:, 0], worst[:, 0], strict=True)):
            if state < len(schema.system_states):
                out[i] = schema.state_labels(int(state))
            else:
                c = next(c for c, comp in enumerate(schema.components) if self.units[0].outputs[o] in comp.outputs)
                out[i, c] = schema.components[c].unknown
        return out

    # -- the residual pipeline (one code path for calibration and diagnosis) ----------------
    def _predict_all(self, signals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Predictions of every model ``(M, T, O)`` and unit targets ``(U, T, O)`` of one
        episode's ``signals (T, S)`` (NaN where a model's taps are not all there)."""
        if not self.params["hidden"]:
            return self._predict_linear(signals)
        gaps = bool(np.isnan(signals).any())
        per_unit = self._features_by_unit(signals)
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
        """:meth:`_predict_all` of linear models, from strided windows of the signals instead of
        tapped rows (the AMB tables' 60-tap coils: 3x faster); a missing sample's NaN reaches
        the rows that tap it through the window (the taps are contiguous ranges)."""
        schema, x = self._schema(), signals / self.scale
        pred = np.empty((len(self.unit_of), len(signals), self.n_out))
        targets = np.zeros((len(self.units), len(signals), self.n_out))
        for u, unit in enumerate(self.units):
            inputs, outputs = schema.signal_index(unit.inputs), schema.signal_index(unit.outputs)
            (in_lags, out_lags), models = self.lags[u], np.flatnonzero(self.unit_of == u)
            taps = [(inputs, in_lags), *([(outputs, out_lags)] if out_lags else [])]
            pred[models] = self.net.predict_linear_taps(x, models, taps)
            pred[models, : self.unit_lag[u]] = np.nan
            targets[u, :, : len(outputs)] = x[:, outputs]
        return pred, targets

    def _new_filters(self) -> dict[str, Any]:
        window = self.params["window"]
        return {
            "denoise": self._denoiser_args(),
            "ee": MovingMean(window),
            "ed": MovingMean(window),
            "dd": MovingMean(window),
            # The size fits' means, per memory length other than the window (ed, dd are those).
            "long": [
                (models, MovingMean(length), MovingMean(length))
                for length, models in self._memories().items()
                if length != window
            ],
            "trend": Trend(window, self._schema().decision_interval),
            "em": MovingMean(window),
        }

    def _memories(self) -> dict[int, np.ndarray]:
        """The models ``(M,)`` mask of each size-fit memory: ``memory``, or the unit's horizon
        (its newest output tap) where that is longer."""
        horizon = np.array([out[0] if out else 0 for _, out in self.lags])[self.unit_of]
        length = np.maximum(self.params["memory"], horizon)
        return {int(n): length == n for n in np.unique(length)}

    def _energies(
        self,
        pred: np.ndarray,
        target: np.ndarray,
        filters: dict[str, Any] | None = None,
        at: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """Causal residual energies of a block: ``pred (M, B, n, O)``, ``target (U, B, n, O)``.

        Returns, after every sample or after the samples ``at`` only (the decisions; the
        filters see every sample either way), arrays ``(B, ., M)``: ``J`` (energy), ``x`` (J
        over its level), ``a`` (fitted magnitude), with ``at`` ``trend`` (of x, from one
        decision to the next); ``e`` ``(B, ., U, O)`` (denoised healthy residual) and ``em``
        (its mean over the last ``window`` samples).
        """
        filters = self._new_filters() if filters is None else filters
        return self._windows(self._products(pred, target, filters["denoise"]), filters, at)

    def _products(self, pred: np.ndarray, target: np.ndarray, denoise: WaveletDenoiser | None) -> dict[str, np.ndarray]:
        """The per-sample part of :meth:`_energies` (no window restarts reach it): the denoised
        healthy residuals ``e (B, n, U, O)`` and the products ``ee (B, n, U)``, ``ed``, ``dd``
        ``(B, n, M)`` whose window means make the energies."""
        sigma = (self.sigma * self._noise_scale)[self.unit_of][:, None, None, :]
        mask = self.out_mask[self.unit_of][:, None, None, :]
        r = np.moveaxis(np.nan_to_num((target[self.unit_of] - pred) / sigma) * mask, 0, 2)  # (B, n, M, O)
        if denoise is not None:
            r = denoise.step(r)
        e = r[:, :, self.base]  # (B, n, U, O) the healthy residuals
        e_m = e[:, :, self.unit_of]
        d = e_m - r  # each fault model's signature: how far it moves the prediction
        return {"e": e, "ee": (e**2).sum(-1), "ed": (e_m * d).sum(-1), "dd": (d**2).sum(-1)}

    def _windows(
        self, products: dict[str, np.ndarray], filters: dict[str, Any], at: np.ndarray | None
    ) -> dict[str, np.ndarray]:
        """The windowed part of :meth:`_energies` (what a window restart changes)."""
        ee = filters["ee"].step(products["ee"], at)[:, :, self.unit_of]
        ed, dd = filters["ed"].step(products["ed"], at), filters["dd"].step(products["dd"], at)
        ed_long, dd_long = ed, dd
        if filters["long"]:
            ed_long, dd_long = ed.copy(), dd.copy()
            for models, ed_mean, dd_mean in filters["long"]:
                ed_long[..., models] = ed_mean.step(products["ed"][..., models], at)
                dd_long[..., models] = dd_mean.step(products["dd"][..., models], at)
        p, e = self.params, products["e"]
        if p["adapt"]:
            # The size from everything since the (re)start: a short window sees one operating
            # point, where a gain and a bias of free sizes look alike.
            # Where a fault model barely moves the prediction (its signature under the noise),
            # its size is not identifiable: keep the trained one rather than a clipped guess.
            a = np.divide(ed_long, dd_long, out=np.ones_like(ed), where=dd_long > SIGNATURE_FLOOR)
            a = np.sign(a + (a == 0)) * np.clip(np.abs(a), p["a_min"], p["a_max"])
        else:
            a = np.ones_like(ed)
        a[:, :, self.base] = 0.0
        J = np.maximum(ee - 2 * a * ed + a**2 * dd, 0.0)
        x = J / self.level + p["prior"] * np.log2(np.abs(np.where(a == 0, 1.0, a))) ** 2
        out = {"J": J, "x": x, "a": a, "e": e if at is None else e[:, at], "em": filters["em"].step(e, at)}
        if at is not None:
            out["trend"] = filters["trend"].step(x)
        return out

    def residual_series(self, signals: np.ndarray) -> dict[str, Any]:
        """Every model's residual over one episode ``signals (T, S)``, for plots (seed fig. 5.4).

        Returns ``names`` (``unit.mode`` per model), ``unit`` (its unit index per model),
        ``raw`` and ``denoised`` ``(M, T)``: the residual of each model in units of its unit's
        healthy noise (root sum of squares over the unit's outputs; NaN before the taps fill).
        """
        if self.net is None:
            raise RuntimeError(f"{type(self).__name__} must be fit(env) or loaded before use")
        pred, target = self._predict_all(np.asarray(signals, dtype=np.float64))
        sigma = self.sigma[self.unit_of][:, None, :]
        mask = self.out_mask[self.unit_of][:, None, :]
        r = (target[self.unit_of] - pred) / sigma * mask  # (M, T, O)
        valid = np.isfinite(r).all(-1)
        denoiser = self._denoiser_args()
        smooth = (
            np.nan_to_num(r)
            if denoiser is None
            else denoiser.step(np.nan_to_num(r)[None].transpose(0, 2, 1, 3))[0].transpose(1, 0, 2)
        )
        names = [
            f"{self.units[u].name}.{self.units[u].modes[i]}" for u, i in zip(self.unit_of, self._mode_of, strict=True)
        ]
        raw = np.where(valid, np.sqrt((np.nan_to_num(r) ** 2).sum(-1)), np.nan)
        return {"names": names, "unit": self.unit_of.copy(), "raw": raw,
                "denoised": np.where(valid, np.sqrt((smooth**2).sum(-1)), np.nan)}  # fmt: skip

    # -- persistence ------------------------------------------------------------------------
    def get_state(self) -> dict[str, np.ndarray]:
        if self.net is None:
            return {}
        bands = {} if self.bands is None else self.bands.arrays("band.")
        return {
            **self.net.arrays("net."),
            "sigma": self.sigma,
            "level": self.level,
            "signature": self.signature,
            **bands,
        }

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        if not state:
            return
        self._layout()
        M, F, H, O = len(self.unit_of), self.n_feat, self.params["hidden"], self.n_out  # noqa: E741
        expected = {"net.lin_w": (M, F, O), "net.lin_b": (M, 1, O), "net.w1": (M, F, H), "net.b1": (M, 1, H),
                    "net.w2": (M, H, O), "sigma": (len(self.units), O), "level": (M,)}  # fmt: skip
        found = {k: tuple(state[k].shape) if k in state else None for k in expected}
        if found != expected:
            raise ValueError(f"saved bank has arrays {found}; the plant and settings need {expected}")
        net = BatchedTDNN.from_arrays(state, "net.")
        self.net, self.sigma, self.level = net, state["sigma"], state["level"]
        n_modes = max(len(u.modes) for u in self.units)
        if state["signature"].shape != (len(self.units), n_modes, O):
            raise ValueError(
                f"saved signature has shape {state['signature'].shape}, need {(len(self.units), n_modes, O)}"
            )
        self.signature = state["signature"]
        if any(k.startswith("band.") for k in state):
            self.bands = BandCalibration.from_arrays(state, "band.")


class CollectedBankDiagnoser(ModelBankDiagnoser):
    """The collected fault model bank: one bank over the system states of the whole plant."""

    name: ClassVar[str] = "bank-collected"
    collected_default: ClassVar[bool] = True
