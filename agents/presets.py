"""Settings of the built-in diagnosers for a plant, where its defaults do not suit it.

A preset is found by the diagnoser's short name and the plant's schema name; ``fdd-bench suite``
starts from it, and a user's ``--agent-param`` goes over it.
"""

from __future__ import annotations

import copy
from typing import Any

#: The fault model bank on AMB-v0 at a decision every 10 samples: the dissertation's step 3 (a
#: static model where the data show no time dependence, the amplifiers; time-delay models where
#: they do, a longer horizon for the slow coils), linear models, a test signal on the reference
#: in the training runs only.
BANK_AMB: dict[str, Any] = {
    "horizon": 10,  # the sensor: 0.1 ms ahead from its older outputs and 0.2 ms of currents
    "in_taps": 20,
    "out_taps": 3,
    "unit_taps": {
        "pa1": {"in_taps": 1, "out_taps": 0},  # v = clip(K_c (K_pa u - i)): static
        "pa2": {"in_taps": 1, "out_taps": 0},
        "act1": {"horizon": 50, "in_taps": 60},  # a 34 ms coil: a short shows over 0.5 ms, not 0.1
        "act2": {"horizon": 50, "in_taps": 60},
    },
    "hidden": 0,  # linear: tanh units fitted closed-loop proxies that broke under other faults
    "clip_outputs": True,  # the amplifiers' rails
    # Healthy models from the fault-free samples, admitting the other faults' samples they explain
    # (3 robust sigmas): a lost sensor holds the rotor on the upper bearing, a regime no linear
    # coil model represents, and a fit of all samples tilts towards it.
    "fit_from": "fault-free",
    "trim": 3.0,
    "train_env": {"excitation": {"amplitude": 3e-5}},  # +-30 um reference steps: identifiable data
    "level_on": "fault-free",
    "detect": 4.0,
    "explain_away": 3.0,  # other units' alarms from a sensor or amplifier fault's transient
    "explain_unknown": True,  # and unexplained ones after another's (the rotor moved by a coil short)
    "onset_signatures": True,  # a sensor bias shows only in its onset: the loop then hides it
    "adapt_noise": 2000,  # samples (20 ms) before the warm-up's end: a noisier env than the training one
    "episodes": 2,
    "calib_episodes": 1,
}
#: The whole-plant bank on AMB-v0: the reference to every output, a model per system state,
#: 0.3 ms ahead.
BANK_AMB_COLLECTED: dict[str, Any] = {**BANK_AMB, "collected": True, "unit_taps": {}, "horizon": 30, "in_taps": 40}

PRESETS: dict[tuple[str, str], dict[str, Any]] = {
    ("bank", "AMB"): BANK_AMB,
    ("bank-collected", "AMB"): BANK_AMB_COLLECTED,
}


def preset(agent: str, plant: str) -> dict[str, Any]:
    """The settings of diagnoser ``agent`` (short name) for plant ``plant`` (schema name); ``{}`` if none."""
    return copy.deepcopy(PRESETS.get((agent, plant), {}))
