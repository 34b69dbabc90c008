"""The fault model bank's settings, typed and checked in one place.

:class:`~agents.bank.diagnoser.ModelBankDiagnoser` takes them as keywords (documented there)
and keeps them as ``params``, the dict it saves and the CLI and tests edit; a
:class:`BankConfig` is made from that dict whenever the bank needs its settings (its
construction, a fit or load, every ``reset()``), so a bad value, given or edited, is refused
with the same message.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from agents.base import check_floats, check_ints
from agents.common.residuals import MovingMean, WaveletDenoiser
from agents.common.self_sensing import check_samples

#: Integer settings and their smallest values.
INT_LOWS = {
    "horizon": 1, "in_taps": 1, "out_taps": 0, "hidden": 0, "epochs": 0, "episodes": 1, "calib_episodes": 1,
    "max_rows": 10, "adapt_noise": 0, "active_window": 1, "size_memory": 1, "hold": 0, "band_episodes": 1,
}  # fmt: skip
#: Number settings and their bounds (``None``: unbounded on that side).
FLOAT_BOUNDS: dict[str, tuple[float | None, float | None]] = {
    "a_min": (0, None), "a_max": (0, None), "prior": (0, None), "detect": (0, None), "margin": (0, 1),
    "quantile": (0, 1), "unknown_below": (0, 1), "explain_away": (None, None), "trim": (0, None),
    "active_margin": (0, None), "size_z": (0, None), "band_margin": (0, None), "explained": (0, 1), "keep": (0, None),
    "unknown_margin": (0, None), "band_spread": (0, 0.5),
}  # fmt: skip
#: Number settings that may be ``None`` (off).
OPTIONAL = ("explain_away", "trim")
#: Switches (true or false); the first three are kept as Python bools.
SWITCHES = ("adapt", "clip_outputs", "explain_unknown", "onset_signatures", "joint", "active_long", "ramps", "restart")
AS_BOOL = ("clip_outputs", "explain_unknown", "onset_signatures")


@dataclass(frozen=True)
class BankConfig:
    """Every setting of a fault model bank (see :class:`~agents.bank.diagnoser.ModelBankDiagnoser`
    for what each does). The defaults are the diagnoser's; ``collected`` is resolved (a
    ``bank-collected`` passes ``True``)."""

    collected: bool = False
    horizon: int = 5
    in_taps: int = 100
    out_taps: int = 0
    unit_taps: dict[str, dict[str, int]] = field(default_factory=dict)
    hidden: int = 0
    epochs: int = 300
    episodes: int = 4
    calib_episodes: int = 2
    size_levels: tuple[float, ...] = ()
    max_rows: int = 4000
    train_snr_db: float | None = None
    train_env: dict[str, Any] = field(default_factory=dict)
    self_sensing: int = 0
    trim: float | None = None
    clip_outputs: bool = False
    fit_from: str = "healthy"
    wavelet: str = "haar"
    wavelet_length: int = 16
    wavelet_level: int = 2
    window: int = 10
    memory: int = 10
    adapt: bool = True
    a_min: float = 0.25
    a_max: float = 4.0
    prior: float = 1.5
    detect: float = 8.0
    margin: float = 0.1
    explain_away: float | None = None
    explain_unknown: bool = False
    onset_signatures: bool = False
    adapt_noise: int = 0
    unknown_below: float = 0.4
    quantile: float = 0.999
    level_on: str = "healthy"
    decision: str = "band"
    active_window: int = 3
    size_memory: int = 100
    active_margin: float = 1.3
    size_z: float = 2.0
    joint: bool = False
    active_long: bool = False
    ramps: bool = True
    restart: bool = True
    keep: float = 0.0
    band_spread: float = 0.05
    band_margin: float = 1.2
    explained: float = 0.2
    unknown_margin: float = 3.0
    hold: int = 3
    baseline_units: tuple[str, ...] = ()
    unexplaining_units: tuple[str, ...] = ()
    band_episodes: int = 48
    seed: int = 0

    def __post_init__(self) -> None:
        # Copies of the nested settings first (None: none), as the diagnoser always stored them.
        set_ = object.__setattr__
        set_(self, "unit_taps", {k: dict(v) for k, v in (self.unit_taps or {}).items()})
        set_(self, "train_env", dict(self.train_env or {}))
        values = self.as_params()
        for name in AS_BOOL:
            values[name] = bool(values[name])  # what the integer and number checks below read
        check_ints(values, INT_LOWS)
        check_floats(values, FLOAT_BOUNDS, optional=OPTIONAL)
        for name in SWITCHES:
            value = getattr(self, name)
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{name} must be true or false, got {value!r}")
        for name in AS_BOOL:
            set_(self, name, bool(getattr(self, name)))
        if self.decision not in ("band", "fuzzy"):
            raise ValueError(f"decision must be 'band' or 'fuzzy', got {self.decision!r}")
        check_samples(self.self_sensing, "bank-collected" if self.collected else None)
        if self.self_sensing and self.decision != "band":
            raise ValueError(f"self_sensing works with decision 'band', got decision {self.decision!r}")
        set_(self, "size_levels", self._checked_levels(self.size_levels))
        set_(self, "baseline_units", self._checked_units("baseline_units", self.baseline_units))
        set_(self, "unexplaining_units", self._checked_units("unexplaining_units", self.unexplaining_units))
        a_min, a_max, quantile, margin, below = self.a_min, self.a_max, self.quantile, self.margin, self.unknown_below
        if not 0 < a_min < a_max:
            raise ValueError(f"need 0 < a_min < a_max, got a_min={a_min!r}, a_max={a_max!r}")
        if not 0 < quantile < 1 or not 0 <= margin < 1 or not 0 < below < 1:
            raise ValueError(
                f"quantile, unknown_below must be in (0, 1) and margin in [0, 1), got {quantile!r}, {below!r}, {margin!r}"
            )
        if self.explain_away is not None and not self.explain_away >= 1:
            raise ValueError(f"explain_away must be None or a ratio >= 1, got {self.explain_away!r}")
        for name in ("level_on", "fit_from"):
            if getattr(self, name) not in ("healthy", "fault-free"):
                raise ValueError(f"{name} must be 'healthy' or 'fault-free', got {getattr(self, name)!r}")
        self.denoiser()  # checks the wavelet settings
        MovingMean(self.window), MovingMean(self.memory)  # check the windows

    def _checked_levels(self, levels: Any) -> tuple[float, ...]:
        where = "size_levels (multiples of each mode's default deviation from no fault, besides 1)"
        if not isinstance(levels, (list, tuple)):
            raise ValueError(f"{where} must be a list of numbers, got {levels!r}")
        out = []
        for k in levels:
            if isinstance(k, bool) or not isinstance(k, (int, float)) or not np.isfinite(k) or k in (0, 1):
                raise ValueError(f"{where} must be finite numbers other than 0 and 1, got {k!r}")
            out.append(float(k))
        if len(set(out)) != len(out):
            raise ValueError(f"{where} must not repeat a level, got {list(levels)!r}")
        if out and (self.collected or self.decision != "band"):
            raise ValueError(
                f"{where} need a distributed bank with band decisions, got collected={self.collected}, decision={self.decision!r}"
            )
        return tuple(out)

    def _checked_units(self, key: str, names: Any) -> tuple[str, ...]:
        where = f"{key} (unit names)"
        if not isinstance(names, (list, tuple)) or not all(isinstance(n, str) for n in names):
            raise ValueError(f"{where} must be a list of unit names, got {names!r}")
        if names and self.decision != "band":
            raise ValueError(f"{where} need band decisions, got decision={self.decision!r}")
        return tuple(names)

    def as_params(self) -> dict[str, Any]:
        """The settings as the diagnoser's ``params`` (what ``save`` writes), in keyword order;
        the nested ones copied, so that editing them leaves this config as it is."""
        return {f.name: copy.deepcopy(getattr(self, f.name)) for f in fields(self)}

    def denoiser(self) -> WaveletDenoiser | None:
        """A fresh residual denoiser (streaming state), or ``None`` for ``wavelet="none"``."""
        if self.wavelet == "none":
            return None
        return WaveletDenoiser(self.wavelet_length, self.wavelet, self.wavelet_level)
