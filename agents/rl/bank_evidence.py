"""A fault model bank's evidence as a policy's observation.

A window of residuals leaves a policy to learn what a healthy unit's residual looks like and to
add a fault's evidence up since it began; the bank's size-band filter (:mod:`agents.bank.bands`)
does both, per unit and fault model, against what healthy units of the plant's spread reach.
Its fits, read before they become a label, are what :class:`BankEvidence` gives a policy: a
hybrid in which the model-based part measures and the learnt part decides.

Per unit, for each of its fault models: the fitted size beyond its standard errors, over the
healthy units' band, over the long memory, the short one and the best ramp; the share of the
active residual's energy the model leaves over each, and over the long memory and the best ramp how much more it leaves than the
unit's best model; then the unit's residual energy over its
fault-free envelope (short and long window) and whether it is active. All non-negative, as
``log1p`` (a band crossed at 1 is 0.69; a fault a hundred bands out, 4.6).
"""

from __future__ import annotations

import numpy as np

from agents.bank.band_decisions import BandDecisions
from agents.bank.bands import BandCalibration
from agents.bank.diagnoser import ModelBankDiagnoser

#: The per-fault-model features, in order, then the per-unit ones.
PER_MODEL = (
    "size_long", "size_short", "size_ramp", "left_long", "left_short", "left_ramp", "worse_long", "worse_ramp"
)  # fmt: skip
PER_UNIT = ("energy", "energy_long", "active")


def _beyond(a: np.ndarray, se: np.ndarray, band: np.ndarray, z: float) -> np.ndarray:
    """``max(|a| - z se, 0)`` over the band; 0 where the band is off (inf), the size itself where
    no healthy unit reached any (0)."""
    low = np.maximum(np.abs(a) - z * se, 0.0)
    return np.where(np.isinf(band), 0.0, low / np.where(band > 0, band, 1.0))


def _worse(J: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """How much more each of a unit's fault models leaves than the one that leaves least
    (``J / min J - 1``; 0 for that one, and for all where the best leaves nothing: no fit yet):
    which fault explains the residual best, whatever its size."""
    best = np.min(np.where(valid, J, np.inf), axis=-1, keepdims=True)
    fitted = valid & (best > 1e-12)
    return np.where(fitted, np.maximum(J / np.where(fitted, best, 1.0) - 1.0, 0.0), 0.0)


def evidence(fit: dict[str, np.ndarray], cal: BandCalibration, z: float, valid: np.ndarray) -> np.ndarray:
    """Fits of ``n`` samples (``fit["a"]`` ``(n, U, F)``, ``fit["E"]`` ``(n, U)``; see
    :meth:`~agents.bank.bands.BandFilter.fits`) -> features ``(n, U * (8 F + 3))``; ``valid (U, F)``
    marks a unit's fault models (padding is 0)."""
    ee = np.maximum(fit["ee"], 1e-12)[..., None]
    ee_short = np.maximum(fit["ee_short"], 1e-12)[..., None]
    per_model = [
        _beyond(fit["a"], fit["se"], cal.band, z),
        _beyond(fit["a_short"], fit["se_short"], cal.band_short, z),
        _beyond(fit["a_ramp"], fit["se_ramp"], cal.band_ramp, z),
        np.minimum(fit["J"] / ee, 1.0),
        np.minimum(fit["J_short"] / ee_short, 1.0),
        np.minimum(fit["J_ramp"] / ee, 1.0),
        _worse(fit["J"], valid),
        _worse(fit["J_ramp"], valid),
    ]
    model_part = np.stack(per_model, axis=-1) * valid[..., None]  # (n, U, F, 8)
    envelope = np.where(cal.envelope > 0, cal.envelope, 1.0) * fit["scale"]
    envelope_long = np.where(np.isfinite(cal.envelope_long) & (cal.envelope_long > 0), cal.envelope_long, np.inf)
    unit_part = np.stack([fit["E"] / envelope, fit["E_long"] / envelope_long, fit["active"]], axis=-1)  # (n, U, 3)
    n = len(fit["E"])
    flat = np.concatenate([model_part.reshape(n, len(valid), -1), unit_part], axis=2).reshape(n, -1)
    return np.log1p(np.nan_to_num(flat, nan=0.0, posinf=1e6))


class BankEvidence:
    """The evidence of a fitted bank (``decision="band"``), streamed through an episode or all at once.

    Args:
        bank: a fitted :class:`~agents.bank.diagnoser.ModelBankDiagnoser` of size-band decisions.
    """

    def __init__(self, bank: ModelBankDiagnoser):
        if bank.config.decision != "band":
            raise ValueError(f"bank evidence needs a bank of decision 'band', got {bank.config.decision!r}")
        self.bank = bank
        self.models = bank._fitted()
        self.cal, self.z = self.models.bands, self.models.band_settings(bank.config).z
        # Each unit's fault models: its models after the healthy one, the rest of the row padding.
        fault_models = np.bincount(self.models.unit_of, minlength=len(self.cal.band)) - 1
        self.valid = np.arange(self.cal.band.shape[1]) < fault_models[:, None]

    @property
    def n_evidence(self) -> int:
        U, F = self.valid.shape
        return U * (len(PER_MODEL) * F + len(PER_UNIT))

    def stream(self) -> EvidenceStream:
        """A fresh episode."""
        return EvidenceStream(self)

    def features(self, fit: dict[str, np.ndarray]) -> np.ndarray:
        return evidence(fit, self.cal, self.z, self.valid)


class EvidenceStream:
    """One episode of :class:`BankEvidence`: :meth:`push` samples as they come, or give
    :meth:`episode` all of them; the features after a sample are the same either way."""

    def __init__(self, source: BankEvidence):
        self.source = source
        self.decisions = BandDecisions(source.models, source.bank.config)
        self.last = np.zeros(source.n_evidence)  # before any sample: nothing seen

    def push(self, new: np.ndarray) -> np.ndarray:
        """The next samples ``new (k, S)`` -> the features after the last of them ``(n_evidence,)``."""
        if len(new):
            self.decisions.push(np.asarray(new, np.float64))
            fit = {k: np.asarray(v)[None] for k, v in self.decisions.band.fit.items()}
            self.last = self.source.features(fit)[0]
        return self.last

    def episode(self, signals: np.ndarray) -> np.ndarray:
        """Every sample of a whole episode ``signals (T, S)`` from a fresh stream ->
        ``(T, n_evidence)``: row ``t`` the features after sample ``t``."""
        if self.decisions.band.t:
            raise RuntimeError("episode() runs on a fresh stream")
        out = self.source.features(self.decisions.episode_fits(signals))
        if len(out):
            self.last = out[-1]
        return out
