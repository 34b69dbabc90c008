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

The diagnoser composes the parts, each with one lifetime: the settings
(:class:`~agents.bank.config.BankConfig`, from ``params``), the fitted models
(:class:`~agents.bank.models.BankModels`: layout, networks, calibration, the residual
pipeline) and, from each ``reset()`` on, one episode of decisions
(:class:`~agents.bank.fuzzy_decisions.FuzzyDecisions` or
:class:`~agents.bank.band_decisions.BandDecisions`).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from agents.bank.band_decisions import BandDecisions
from agents.bank.config import BankConfig
from agents.bank.fuzzy_decisions import FuzzyDecisions
from agents.bank.models import BankModels
from agents.base import BaseDiagnoser, Budget, EnvMaker
from agents.common.units import Unit
from fdd_envs.core.blas import one_blas_thread


class ModelBankDiagnoser(BaseDiagnoser):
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
        size_levels: (band, distributed) more fault models per mode, trained at these multiples
            of its default magnitude's deviation from no fault (where the mode's range allows;
            e.g. ``(-1, 2)``: a bias of 20 also at -20 and 40, a gain of 1.3 at 0.7 and 1.6);
            each explains the residual on its own and names its mode. For a fault whose effect
            does not scale with its size (a coil short: inductance and force go with the square
            of the turns left), the model nearest the fault's size fits; ``()``: one per mode.
        max_rows: training rows per model (sampled).
        train_snr_db: SNR of the training data (``None``: the env's).
        train_env: other env settings for the training and calibration runs, e.g. a test
            signal (``{"excitation": {"amplitude": 3e-5}}`` on AMB-v0): closed-loop data at one
            operating point cannot tell a model's inputs apart; the models stay valid without it.
        self_sensing: (band, distributed; AMB-v0) the sensor unit's only input becomes the rotor
            position its coils' flux gives (:mod:`agents.common.self_sensing`), fitted per
            episode over this many warm-up samples before the noise window; 0: off.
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
        active_long: (band) the residual energy over ``size_memory`` samples also marks active
            samples (a small persistent residual: a sensor bias the loop holds the rotor against).
        ramps: (band) what each mode leaves over ``size_memory`` samples (what ``explained`` tests
            and the candidates are ranked by) at its best ramp, a size rising from 0 over 1-256
            samples from the unit's first active sample, rather than at one size: while the memory
            holds an incipient fault's ramp no constant size fits it, and the mode whose signature
            happens to follow the ramp was named. The size the best ramp has risen to is also
            tested, against a band of the healthy units' ramps (where it fits clearly better than
            one size): over an incipient fault's ramp the constant size is its mean.
        restart: (band) the long memory (and the unit's run of active samples) starts again at a
            change, where it explains nothing even roughly. Where it was explained, even roughly,
            within the last short memory: from the change point, the most of the short memory's
            last samples (a short window at least) that one fault explains alone (as the short
            memory's candidates: beyond the short band, leaving almost nothing) at a size
            ``size_z`` errors from the long memory's fit of it. Else from the short memory's
            samples where they name a fault so (and the short memory's label is then taken); else,
            explained within the last short memory, from the short window's where its energy
            jumps over ``unknown_margin`` times what healthy units make and ``1 / explained``
            times the memory's mean. A fault on a healthy unit that differs from the nominal one
            is then fitted from its onset on, not over the unit's own offset before it as well.
            Off: the decisions as they were before restarts.
        keep: (band) noise variances over ``size_memory`` samples by which another mode must leave
            less than the one named at the unit's last active sample to take its place (0: the
            best fit alone names the mode at every sample). The named mode is the last one labelled
            before ``explain_away`` and ``hold`` (a sample labelled healthy or unknown changes it
            not, an inactive one clears it), and it stays only while one of its models is still a
            candidate. Where modes leave nearly the same (a settled sensor bias and the gain its
            zero makes one: a few noise variances over the memory), the label swapped on such
            differences; where another fits clearly better, it still takes over.
        band_spread: (band) the units of the plant the healthy bands are learnt from: fault-free
            runs with ``params_spread`` this (0: the nominal plant only).
        band_margin: (band) the healthy bands times this.
        explained: (band) the share of the active residual energy a fault model may leave.
        unknown_margin: (band) an active residual this many times over the healthy units'
            largest that no model explains is ``unknown`` (a fault the bank does not know).
        hold: (band) samples a fault label holds through samples that look healthy.
        baseline_units: (band) units (by name) whose healthy residual's mean over the second
            half of the noise window, at the fault-free end of the warm-up, is subtracted from
            their residuals after it: the unit's own zero (it ends a memory, an energy window and
            the denoiser's window before the warm-up's end where the warm-up is that long). A
            model that predicts through the plant's parameters (AMB-v0's sensor: the position from
            the currents, through the magnets' force law) sees a healthy unit of another mass, gap
            or pole area as a constant offset, what a small sensor bias makes once the loop
            settles; a fault is then a change from it.
        unexplaining_units: (band) units (by name) whose alarms explain no other unit's away
            (``explain_away``): one that every other fault's consequences reach first and, over
            what its healthy units make, strongest (AMB-v0's sensor, with its own zero: the rotor
            moves at an amplifier's onset while the amplifier sits at its rail) would otherwise
            hide the faults that cause its alarms.
        band_episodes: (band) fault-free calibration runs of the nominal plant, and as many of
            the spread.
        seed: training seeds and network initialisation.
    """

    name: ClassVar[str] = "bank"
    # +-inf: no output clip; no joint fit (joint=False) or no ramps (ramps=False), so no such band.
    UNBOUNDED_STATE: ClassVar[tuple[str, ...]] = ("y_lo", "y_hi", "band_joint", "band_ramp")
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
        size_levels: tuple[float, ...] | list[float] = (),
        max_rows: int = 4000,
        train_snr_db: float | None = None,
        train_env: dict[str, Any] | None = None,
        self_sensing: int = 0,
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
        active_long: bool = False,
        ramps: bool = True,
        restart: bool = True,
        keep: float = 0.0,
        band_spread: float = 0.05,
        band_margin: float = 1.2,
        explained: float = 0.2,
        unknown_margin: float = 3.0,
        hold: int = 3,
        baseline_units: tuple[str, ...] | list[str] = (),
        unexplaining_units: tuple[str, ...] | list[str] = (),
        band_episodes: int = 48,
        seed: int = 0,
    ):
        # Every keyword by name: the signature above is the documented API, BankConfig the same
        # fields and defaults (a test holds them equal) with the checks.
        settings = {k: v for k, v in locals().items() if k not in ("self", "__class__")}
        settings["collected"] = self.collected_default if collected is None else bool(collected)
        super().__init__(**BankConfig(**settings).as_params())  # params: what save() writes
        self.models: BankModels | None = None  # fit() or load()
        self.decisions: FuzzyDecisions | BandDecisions | None = None  # reset(): this episode's
        self._trace: list[dict[str, Any]] | None = None

    @property
    def config(self) -> BankConfig:
        """The settings, typed and checked: ``params`` as they are now. A fit or load takes the
        models' settings from it, every ``reset()`` the decisions' (so an edit of ``params``
        between episodes counts from the next one)."""
        return BankConfig(**self.params)

    @property
    def trace(self) -> list[dict[str, Any]] | None:
        """Set to ``[]`` to record every fuzzy decision from the first one the filters see
        (``"t"``: samples so far); ``None``: off."""
        return self._trace

    @trace.setter
    def trace(self, value: list[dict[str, Any]] | None) -> None:
        self._trace = value
        if isinstance(self.decisions, FuzzyDecisions):
            self.decisions.trace = value

    @property
    def units(self) -> list[Unit]:
        """The units it labels (one per component, or the plant); none before it is fitted or loaded."""
        return [] if self.models is None else self.models.units

    def _fitted(self) -> BankModels:
        if self.models is None or self.models.net is None:
            raise RuntimeError(f"{type(self).__name__} must be fit(env) or loaded before use")
        return self.models

    # -- training ---------------------------------------------------------------------------
    def train(self, make: EnvMaker, budget: Budget) -> None:
        """Fit the models (see :meth:`BankModels.fit <agents.bank.models.BankModels.fit>`)."""
        models = BankModels(self.config, self._schema())
        models.fit(make, budget)
        self.models = models

    # -- diagnosis ---------------------------------------------------------------------------
    def reset(self) -> None:
        super().reset()
        models, config = self._fitted(), self.config
        if config.decision == "fuzzy" and models.sensing is not None:
            raise ValueError("this bank was fitted with self_sensing, which works with decision 'band' only")
        if config.decision == "fuzzy":
            self.decisions = FuzzyDecisions(models, config, self._trace)
            return
        if models.bands is None:
            raise RuntimeError(f"{type(self).__name__} has no size bands: fit it (or load one saved with them)")
        self.decisions = BandDecisions(models, config)

    def _episode(self) -> FuzzyDecisions | BandDecisions:
        if self.decisions is None:
            raise RuntimeError(f"{type(self).__name__}: call reset() before predict()")
        return self.decisions

    def predict(self, obs: np.ndarray) -> np.ndarray:
        self.last_labels = self._episode().predict(obs)
        return self.last_labels

    def predict_episode(self, signals: np.ndarray) -> np.ndarray:
        """All decisions of an episode ``signals (T, S)`` at once, ``(T // K, C)``: the labels of
        ``reset()`` and ``predict()`` on each window, many times faster (on one BLAS thread: the
        models' products over an episode are too small to gain from more)."""
        self.reset()
        with one_blas_thread():
            decisions = self._episode().predict_episode(signals)
        self.last_labels = self._episode().last_labels
        return decisions

    def confidence(self) -> list[np.ndarray]:
        """Fuzzy decisions: per component, the likelihoods (and ``1 - best`` for unknown),
        normalised; band decisions: one-hot on the last labels."""
        if isinstance(self.decisions, FuzzyDecisions):
            return self.decisions.confidence()
        return super().confidence()

    def explain(self) -> str:
        if self.decisions is None:
            return "no samples seen yet"
        return self.decisions.explain()

    def residual_series(self, signals: np.ndarray) -> dict[str, Any]:
        """Every model's residual over one episode ``signals (T, S)``, for plots (seed fig. 5.4):
        see :meth:`BankModels.residual_series <agents.bank.models.BankModels.residual_series>`."""
        return self._fitted().residual_series(signals)

    # -- persistence ------------------------------------------------------------------------
    def get_state(self) -> dict[str, np.ndarray]:
        return {} if self.models is None or self.models.net is None else self.models.arrays()

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        if state:
            self.models = BankModels.from_arrays(self.config, self._schema(), state)


class CollectedBankDiagnoser(ModelBankDiagnoser):
    """The collected fault model bank: one bank over the system states of the whole plant."""

    name: ClassVar[str] = "bank-collected"
    collected_default: ClassVar[bool] = True
