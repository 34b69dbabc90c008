"""Settings of the built-in diagnosers for a plant, where its defaults do not suit it.

A preset is found by the diagnoser's short name and the plant's schema name; ``fdd-bench suite``
starts from it, and a user's ``--agent-param`` goes over it.
"""

from __future__ import annotations

import copy
from typing import Any

#: The fault model bank as the dissertation's tables run it on AMB-v0 (``fdd-bench reproduce
#: table-5.x``), at a decision every 10 samples: the dissertation's step 3 (a static model where
#: the data show no time dependence, the amplifiers; time-delay models where they do, a longer
#: horizon for the slow coils), linear models, a test signal on the reference in the training
#: runs only, and the Mamdani decisions.
BANK_AMB_TABLES: dict[str, Any] = {
    "decision": "fuzzy",
    "size_levels": (),  # one model per mode, the dissertation's (over the suite preset's, when merged)
    "self_sensing": 0,  # the sensor from the coil currents, as the dissertation's
    "baseline_units": (),  # no warm-up zero either (band decisions only)
    "unexplaining_units": (),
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
#: The whole-plant bank of the tables: the reference to every output, a model per system state,
#: 0.3 ms ahead.
BANK_AMB_TABLES_COLLECTED: dict[str, Any] = {
    **BANK_AMB_TABLES, "collected": True, "unit_taps": {}, "horizon": 30, "in_taps": 40,
}  # fmt: skip
#: The bank on AMB-v0 with size-band decisions: the tables' models, unclipped (a clipped model
#: cannot follow a fault of the other sign past its training range), and an alarm that another
#: unit's earlier, three times stronger one explains reported healthy.
BANK_AMB: dict[str, Any] = {
    **{k: v for k, v in BANK_AMB_TABLES.items() if k in ("horizon", "in_taps", "out_taps", "hidden",
                                                         "fit_from", "trim", "train_env", "episodes", "calib_episodes")},
    # The sensor as an output-error model (with its own older outputs as taps a 0.1 ms prediction
    # follows any offset, and a sensor bias or gain, which the loop then holds the rotor off its
    # rest position with, leaves no residual once the loop settles), of the position the coils'
    # flux gives (self-sensing): the currents alone tell the position mostly through the
    # controller, which reads the faulty sensor too. Fitted over the whole warm-up before the
    # noise window (3000 samples: the rotor's rest, its lift-off, whose travel makes the gap
    # identifiable, and its settling): the fit's random error, which the summed flux turns into a
    # drift over the episode, shrinks with the window.
    "unit_taps": {**BANK_AMB_TABLES["unit_taps"], "sensor": {"in_taps": 20, "out_taps": 0}},
    "self_sensing": 3000,
    "decision": "band",
    # An amplifier's fast current loop turns a healthy unit's gain spread into a residual the
    # size of a lost loop gain's: the joint fit of its signatures tells them apart.
    "joint": True,
    "active_long": True,  # a sensor bias leaves a residual of about one noise unit once the loop settles
    "clip_outputs": False,
    "explain_away": 3.0,
    # Healthy units' sensor residuals are heavy-tailed over the spread (most within the noise, one
    # in five off by what a sensor bias of 5-20 um makes): 16 runs seldom meet the tail.
    "band_episodes": 40,
    # Each mode also at minus and twice its default deviation: a coil short's effect goes with the
    # square of the turns left, and the magnets' force is not linear in the rotor's offset, so a
    # model trained at one size does not scale to the others.
    "size_levels": (-1.0, 2.0),
    # Each unit's zero is its own, from the warm-up, where a healthy unit of the plant's spread
    # holds an offset from the start: the sensor's (a model of another mass, gap or pole area reads
    # what a small sensor bias makes once the loop settles) and the coils' (one of another
    # resistance holds its current off the nominal model's, as a shorted coil's is).
    "baseline_units": ("sensor", "act1", "act2"),
    # So zeroed, the sensor alarms at other faults' onsets first and, over what healthy sensors
    # make, strongest (the rotor moves while an amplifier with a new bias sits at its rail):
    # its alarms explain no other unit's away.
    "unexplaining_units": ("sensor",),
    # Once the loop settles, the sensor's bias, gain and partial loss all hold an offset (its zero
    # makes a gain one) and leave nearly the same (a few noise variances over the memory): the
    # mode named from the onset on stays until another leaves less by the 0.1% point of a
    # chi-square of one degree, rather than swap on differences that small.
    "keep": 10.83,
}  # fmt: skip
#: The whole-plant bank: one unit of 13 fault modes, whose joint fit of 13 signatures makes each
#: calibration run dearer; 16 runs keep its training within the AMB budget.
BANK_AMB_COLLECTED: dict[str, Any] = {
    **BANK_AMB, "collected": True, "unit_taps": {}, "horizon": 30, "in_taps": 40, "band_episodes": 16,
    "size_levels": (),  # a model per system state: no sizes beside them (the distributed bank's only)
    "self_sensing": 0,  # the exogenous inputs to every output: no sensor unit to give the estimate
    "baseline_units": (),  # one unit of every output: the amplifiers have no zero of their own to learn
    "unexplaining_units": (),
    "keep": 0.0,  # not tried on the whole plant
}  # fmt: skip
#: The bank as the dissertation's chapter-4 tables run it on SeriesPlant: time-delay networks
#: with 10 tanh units and the Mamdani decisions.
BANK_SERIES_TABLES: dict[str, Any] = {"decision": "fuzzy", "horizon": 5, "in_taps": 6, "out_taps": 3, "hidden": 10}
#: The bank on SeriesPlant: input taps over 15 s, 7.5 time constants of G1 (2 s). Over the default
#: 10 s the truncated response is off by 0.7% of it, several noise sigmas at SNR 60: enough for a
#: gain fault's learnt signature to fit its samples a little worse than a bias's. The size bands
#: from 384 healthy units of the spread rather than 48: a few dozen seldom reach its corners, where
#: a unit's transient mismatch fits a ramp of a fault's signature beyond the band, and a band
#: estimated from them named such units' ramps (the calibration costs about a second).
BANK_SERIES: dict[str, Any] = {"in_taps": 150, "band_episodes": 384}
#: Pattern recognition as the chapter-4 tables run it: a time-delay healthy model with 8 tanh units.
PATTERN_SERIES_TABLES: dict[str, Any] = {"horizon": 5, "in_taps": 10, "out_taps": 3, "hidden": 8}

#: Pattern recognition on SeriesPlant: features of 16 samples (1.6 s): a short fault (20-50
#: samples) is mostly over before a 32-sample window (AMB-v0's 0.32 ms) fills. The healthy runs of
#: other units at other noise levels too, and a fault named at once where the classifier is all
#: but certain of it, rather than after five decisions where it is fairly sure: healthy units
#: within the spread leave offsets that a classifier 97% sure called a bias, while five decisions
#: are a good part of a short fault. The healthy models tap 150 samples, as the bank's: over 100,
#: G1's response is cut off at 0.7% of it, several noise sigmas at SNR 60.
PATTERN_SERIES: dict[str, Any] = {
    "feature_window": 16, "shift_spread": True, "sure": 0.999, "hold": 1, "in_taps": BANK_SERIES["in_taps"],
}  # fmt: skip

#: Pattern recognition on AMB-v0: the band bank's units (a static amplifier, a coil over 0.5 ms,
#: the sensor as an output-error model of the coils' flux position), learning what healthy is from fault-free
#: samples only: another unit's fault takes the rotor onto a backup bearing, where a healthy
#: unit's residual is no measure of its noise.
PATTERN_AMB: dict[str, Any] = {
    "horizon": 10, "in_taps": 20, "out_taps": 3, "unit_taps": BANK_AMB["unit_taps"], "fit_from": "fault-free",
    # Over the last 1000 samples before the noise window, not the bank's whole warm-up: on the
    # development split the longer fit cost its classifier a share of the lost sensor signal's
    # samples.
    "self_sensing": 1000,
    # A fault named after two decisions (0.2 ms) rather than five, where the classifier gives it
    # 99%: five decisions are most of a lost amplifier's flight to the backup bearing, and the
    # surer classifier is for the false alarms that a shorter hold lets through.
    "hold": 2, "sure": 0.99,
}  # fmt: skip
#: The whole-plant twin: the collected bank's taps (the reference to every output, 0.3 ms ahead).
PATTERN_AMB_COLLECTED: dict[str, Any] = {
    "horizon": 30, "in_taps": 40, "out_taps": 3, "fit_from": "fault-free",
}  # fmt: skip

#: CUSUM on SeriesPlant: the input (APRBS) rests 10-80 samples at a level, over which a gain fault
#: leaves what a bias would; isolating over 200 samples, and on an earlier alarm's samples when
#: the statistics cleared while a gain's input rested near zero, lets the input move first.
CUSUM_SERIES: dict[str, Any] = {"window": 200, "rejoin": 200}

#: The policies learn from residual observations (the ARX models' residuals beside the window):
#: from the raw window alone they would have to learn the plant's dynamics to see a fault.
SB3: dict[str, Any] = {"observation": "residuals"}
#: PPO on SeriesPlant-v0 reads, beside the window of signals, the fits of a fault model bank (the
#: SeriesPlant-v0 bank's settings) over the episode so far, which weigh each fault against what
#: healthy units of the spread reach: from a window of ARX residuals and their fits over 200 samples
#: it learnt that poorly, and with them beside the bank's it named tf1 a bias in nominal fault-free
#: runs where the bank saw nothing. Half its training copies run the nominal plant, whose residuals
#: are smaller than any unit's of the spread. It is charged 2 for a false alarm on top of the sample
#: it loses (3 against a missed fault's 1: it decides every sample in an episode where it trained
#: every tenth) and trains six times as long. An alarm starts and ends on three decisions in a row
#: (:mod:`agents.common.confirm`): the rare single-decision flips of a policy asked at every sample
#: were most of its false alarms.
PPO_SERIES: dict[str, Any] = {
    **SB3, "reward": {"false_alarm": 2.0, "missed": 0.0}, "timesteps": 1_200_000, "confirm": 3,
    "observation": "raw", "bank_evidence": BANK_SERIES, "train_nominal": 0.5,
}  # fmt: skip
#: DQN on SeriesPlant-v0 reads the ARX fits, confirms its alarms alike, and also reads the bank's
#: fits beside them (the same did not hurt DQN: it cannot say ``unknown``); half its training copies
#: run the nominal plant, and it trains three times its default timesteps.
DQN_SERIES: dict[str, Any] = {
    **SB3, "evidence_window": 200, "confirm": 3, "bank_evidence": BANK_SERIES, "train_nominal": 0.5,
    "timesteps": 600_000,
}  # fmt: skip
#: On AMB-v0 a touchdown ends an episode early, which the batched training env does not allow.
SB3_AMB: dict[str, Any] = {**SB3, "vec_env": "dummy"}

PRESETS: dict[tuple[str, str], dict[str, Any]] = {
    ("bank", "AMB"): BANK_AMB,
    ("bank-collected", "AMB"): BANK_AMB_COLLECTED,
    ("bank", "SeriesPlant"): BANK_SERIES,
    ("cusum", "SeriesPlant"): CUSUM_SERIES,
    ("pattern", "AMB"): PATTERN_AMB,
    ("pattern-collected", "AMB"): PATTERN_AMB_COLLECTED,
    ("pattern", "SeriesPlant"): PATTERN_SERIES,
    ("pattern-collected", "SeriesPlant"): PATTERN_SERIES,
    ("sb3-a2c", "SeriesPlant"): SB3,
    ("sb3-ppo", "SeriesPlant"): PPO_SERIES,
    ("sb3-dqn", "SeriesPlant"): DQN_SERIES,
    **{(f"sb3-{a}", "AMB"): SB3_AMB for a in ("ppo", "a2c", "dqn")},
}
#: The settings the dissertation's tables are reproduced with (``fdd-bench reproduce``).
TABLE_PRESETS: dict[tuple[str, str], dict[str, Any]] = {
    ("bank", "SeriesPlant"): BANK_SERIES_TABLES,
    ("bank-collected", "SeriesPlant"): BANK_SERIES_TABLES,
    ("pattern", "SeriesPlant"): PATTERN_SERIES_TABLES,
    ("pattern-collected", "SeriesPlant"): PATTERN_SERIES_TABLES,
    ("bank", "AMB"): BANK_AMB_TABLES,
    ("bank-collected", "AMB"): BANK_AMB_TABLES_COLLECTED,
}


def preset(agent: str, plant: str) -> dict[str, Any]:
    """The settings of diagnoser ``agent`` (short name) for plant ``plant`` (schema name); ``{}`` if none."""
    return copy.deepcopy(PRESETS.get((agent, plant), {}))


def table_preset(agent: str, plant: str) -> dict[str, Any]:
    """The settings diagnoser ``agent`` reproduces the dissertation's tables of ``plant`` with (its
    suite preset where none)."""
    return copy.deepcopy(TABLE_PRESETS.get((agent, plant), PRESETS.get((agent, plant), {})))
