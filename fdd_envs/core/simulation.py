"""The episode engine shared by the single and the vector env of every sampled plant.

It keeps a batch of env copies, each with its own episode (scenario, exogenous inputs, noise
stream), advances them a decision interval at a time through the plant's batched physics,
and scores decisions against the truth.

Timing of a decision (the reason the labels are causal): the observation of step n ends at
sample ``e = (n + 1) K - 1``. The action given next labels samples ``e .. e + K - 1``: the
state *as of* the last sample seen, held until the next decision. At K = 1 a label at sample t
uses samples up to t; at any K, no label uses a sample after its own.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from fdd_envs.core.config import check_float, check_int, merge_config
from fdd_envs.core.faults import FaultSpec, FaultTable, check_random_faults, draw_scenario, resolve_scenario
from fdd_envs.core.noise import NoiseBank, signal_sigmas
from fdd_envs.core.plant import Plant, check_params_spread, draw_params
from fdd_envs.core.reward import healthy_reward, held_reward
from fdd_envs.core.rng import NormalStreams
from fdd_envs.core.schema import PlantSchema

Scenario = tuple[FaultSpec, ...]
_ONE, _NONE = np.array([0]), np.array([], np.int64)  # row sets of a batch of one
#: Longest episode: a played episode's record is ~150 bytes a sample (AMB), 1.5 GB at this length.
MAX_EPISODE_LENGTH = 10_000_000


@dataclass
class StepResult:
    """What one step did to a subset of copies (arrays over that subset)."""

    reward_components: np.ndarray  # (b, C)
    labelled: np.ndarray  # (b, 2) first and one-past-last sample the labels apply to
    truncated: np.ndarray  # (b,) the episode's last sample has been labelled
    terminated: np.ndarray  # (b,) the plant failed in this step
    modes: np.ndarray  # (b, K, C) truth of the newest K samples of the observation
    in_effect: np.ndarray  # (b, slots) scenario entries on in the new observation


def build(plant_cls: type[Plant], overrides: Mapping[str, Any], where: str) -> tuple[Plant, dict, PlantSchema]:
    """Merge and check a config; return the plant, the config and the schema."""
    config = merge_config(plant_cls.default_config(), overrides, where)
    T = config["episode_length"] = check_int("episode_length", config["episode_length"], 2, MAX_EPISODE_LENGTH)
    K = config["decision_interval"] = check_int("decision_interval", config["decision_interval"], 1, T)
    if T % K:
        raise ValueError(f"episode_length {T} must be a multiple of decision_interval {K}")
    window = K if config["window"] is None else config["window"]
    config["window"] = check_int("window", window, K, T)
    config["warmup"] = check_int("warmup", config["warmup"], 0, T - 1)
    config["fault_onset"] = check_int("fault_onset", config["fault_onset"], 0)
    config["fault_duration"] = check_int("fault_duration", config["fault_duration"], 1)
    for key, value in config["reward"].items():
        config["reward"][key] = check_float(f"reward.{key}", value, 0.0)
    plant = plant_cls.from_config(config)
    config["params_spread"] = check_params_spread(config["params_spread"], plant_cls)
    schema = PlantSchema(
        name=plant.name,
        components=plant.components,
        signals=plant.signals,
        dt=plant.dt,
        episode_length=T,
        decision_interval=K,
        window=config["window"],
        warmup=config["warmup"],
        starts_at_rest=plant.starts_at_rest,
    )
    signal_sigmas(plant.signals, config["snr_db"])  # checks snr_db
    config["random_faults"] = check_random_faults(config["random_faults"], schema)
    if config["faults"] is not None:
        config["faults"] = resolve_scenario(config["faults"], schema, config["fault_onset"], config["fault_duration"])
    return plant, config, schema


class Simulation:
    """A batch of copies of one plant env."""

    def __init__(self, plant: Plant, config: dict[str, Any], schema: PlantSchema, batch: int):
        self.plant, self.config, self.schema, self.batch = plant, config, schema, batch
        self.sigma = signal_sigmas(plant.signals, config["snr_db"])
        S, C, W = len(schema.signals), len(schema.components), schema.window
        self.t = np.zeros(batch, np.int64)  # samples simulated so far
        self.state = plant.initial_state(batch)
        self.buffer = np.zeros((batch, W, S), np.float32)  # the observation window of each copy
        self._buffer_handed_out = False  # as an observation: then copied before a write in place
        self._values: np.ndarray | None = None  # the fault magnitudes handed to the plant, reused
        self._values_written = _NONE  # its rows written last time, re-zeroed before the next
        self.last_modes = np.zeros((batch, C), np.int64)  # truth of the last sample simulated
        self.failed = np.zeros(batch, bool)
        self.exo: np.ndarray | None = None  # (batch, T, n_exo), allocated at the first start
        self.scenarios: list[Scenario] = [()] * batch
        self.scenario_array = np.empty(batch, object)  # the same, for the infos: indexed, not looped
        self.scenario_array.fill(())
        self.noise: NoiseBank | NormalStreams = (
            NormalStreams.empty(batch, self.sigma)
            if plant.draws_noise
            else NoiseBank(batch, S, schema.decision_interval)
        )
        self.table = FaultTable.build(self.scenarios, schema)
        # With a parameter spread every copy is its own unit of the plant, drawn at each restart.
        self.units: list[Plant] | None = [plant] * batch if config["params_spread"] else None
        self.unit_params: list[dict[str, Any]] = [config.get("params", {})] * batch

    def resolve(self, faults: Any) -> Scenario:
        return resolve_scenario(faults, self.schema, self.config["fault_onset"], self.config["fault_duration"])

    def restart(self, idx: np.ndarray, rngs: Sequence[np.random.Generator], faults: Sequence[Any]) -> None:
        """Begin a new episode in copies ``idx``; the next :meth:`step` simulates and shows their
        first window (the vector env's autoreset: one pass over every copy, not two).

        Each copy's generator gives three child seeds, for the scenario, the exogenous
        inputs and the noise; so a given seed has the same excitation and noise whatever
        scenario is passed, and a faulty run can be compared with its fault-free twin.
        """
        T, shared = self.schema.episode_length, self.plant.shared_exogenous
        noise_seeds = []
        for i, rng, fault in zip(idx, rngs, faults, strict=True):
            seeds = rng.integers(0, 2**63, size=3)
            if fault is None:
                fault = self.config["faults"]
            if fault is None:  # drawn resolved
                scenario = tuple(
                    draw_scenario(
                        np.random.default_rng(seeds[0]),
                        self.schema,
                        self.config["random_faults"],
                        self.config["fault_duration"],
                    )
                )
            else:
                scenario = self.resolve(fault)
            self.scenarios[i] = self.scenario_array[i] = scenario
            if self.exo is None or not shared:
                exo = self.plant.exogenous(np.random.default_rng(seeds[1]), T)
                if self.exo is None:
                    self.exo = np.zeros((1 if shared else self.batch, *exo.shape))
                self.exo[0 if shared else i] = exo
            noise_seeds.append(int(seeds[2]))
            if self.units is not None:
                self._draw_unit(int(i), int(seeds[1]))
        self.noise.restart(idx, noise_seeds)
        self.table = self.table.with_rows(idx, [self.scenarios[i] for i in idx], self.schema)
        self.t[idx] = 0
        if self.units is None:
            self.state[idx] = self.plant.initial_state(len(idx))
        else:
            for i in idx:
                self.state[i] = self.units[i].initial_state(1)[0]
        self.failed[idx] = False
        self.last_modes[idx] = 0

    def _draw_unit(self, i: int, exo_seed: int) -> None:
        """Copy ``i``'s unit of the plant, from a child of its exogenous seed: the same seed
        gives the same unit whatever the scenario (a faulty run keeps its fault-free twin)."""
        rng = np.random.default_rng(np.random.SeedSequence(exo_seed, spawn_key=(1,)))
        params = draw_params(self.config["params"], self.config["params_spread"], rng)
        self.unit_params[i] = params
        self.units[i] = type(self.plant).from_config({**self.config, "params": params})

    def start(self, rngs: Sequence[np.random.Generator], faults: Sequence[Any]) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`restart` every copy and simulate its first window.

        Returns the truth of the window's samples ``(batch, K, C)`` and the scenario entries
        on in it ``(batch, slots)``.
        """
        every = np.arange(self.batch)
        self.restart(every, rngs, faults)
        modes, in_effect = self._advance()
        self._fill_before_first(every)
        return modes, in_effect

    def _fill_before_first(self, idx: np.ndarray) -> None:
        """Before its first sample a plant is taken to have been as at its first sample."""
        K, W = self.schema.decision_interval, self.schema.window
        if W > K:
            self._own_buffer()
            self.buffer[idx, : W - K] = self.buffer[idx, W - K : W - K + 1]

    def step(self, labels: np.ndarray, fresh: np.ndarray | None = None) -> StepResult:
        """Score ``labels`` (one per component, per copy) and advance every copy.

        ``fresh``: copies :meth:`restart`-ed since the last step; they show their first window
        and score nothing. A copy's final step (it labels the last sample) shows the plant's next
        K samples, past the episode, with its inputs and faults held as at the last sample (the
        copy is restarted, or reset, before it goes on).
        """
        K, T, warmup = self.schema.decision_interval, self.schema.episode_length, self.schema.warmup
        first = self.t - 1
        if fresh is not None and len(fresh):
            ranked = first.copy()
            ranked[fresh] = warmup  # scored apart below: the running copies keep the fast path
        else:
            ranked = first
        # One copy (the single env): Python ints, not reductions of a 1-element array.
        lo, hi = (int(ranked[0]),) * 2 if len(first) == 1 else (int(ranked.min()), int(ranked.max()))
        last = self.last_modes  # truth at the last sample seen, which the labels cover (the advance rebinds it)
        at_end = first + 1 >= T
        modes, in_effect = self._advance(np.flatnonzero(at_end) if hi + 1 >= T else None)
        if fresh is not None and len(fresh):
            self._fill_before_first(fresh)
        if lo >= warmup and hi + K <= T:
            n_scored = K
        else:
            n_scored = (np.minimum(first + K, T) - np.maximum(first, warmup)).clip(0)[:, None]
        # The labels cover the last sample seen and the first K - 1 of the new window; a copy
        # with neither a fault there nor one in effect is scored without the (b, K, C) pass.
        if len(first) == 1:
            with_fault = _ONE if last.any() or in_effect.any() else _NONE
        else:
            with_fault = np.flatnonzero(last.any(axis=1) | in_effect.any(axis=1))
        reward = healthy_reward(labels, n_scored, self.config["reward"], K)
        if len(with_fault):
            reward[with_fault] = held_reward(labels, last, modes, with_fault, first, warmup, T, self.config["reward"])
        if len(first) == 1:
            labelled = np.array([[lo, min(lo + K, T)]])
        else:
            labelled = np.empty((len(first), 2), np.int64)
            labelled[:, 0], labelled[:, 1] = first, np.minimum(first + K, T)
        terminated = self.failed & ~at_end
        if fresh is not None and len(fresh):
            reward[fresh], labelled[fresh], terminated[fresh] = 0.0, 0, False
        return StepResult(
            reward_components=reward,
            labelled=labelled,
            truncated=at_end,
            terminated=terminated,
            modes=modes,
            in_effect=in_effect,
        )

    def _advance(self, past_end: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Simulate the next K samples of every copy; push them into the window. Returns the
        truth ``(batch, K, C)`` and the scenario entries on ``(batch, slots)``.

        ``past_end``: copies at their episode's end, simulated on past it with their exogenous
        inputs and their faults (and so the truth) held as at their last sample.
        """
        K, C, W = self.schema.decision_interval, len(self.schema.components), self.schema.window
        t0 = self.t.copy()
        # The magnitudes go to the plant alone: one buffer, its rows written last time re-zeroed,
        # rather than a fresh zeroed array at every step.
        if self._values is None:
            self._values = np.zeros((self.batch, K, C))
        self._values[self._values_written] = 0.0
        modes, values, in_effect = self.table.state(t0, K, C, self._values)
        if past_end is not None and len(past_end):
            held = self._table_rows(past_end).state(t0[past_end] - 1, 1, C)
            modes[past_end], values[past_end], in_effect[past_end] = held
        noise = self.noise if isinstance(self.noise, NormalStreams) else self.noise.take(slice(None), self.sigma)
        # Which copies have a fault on: the plant, and the truth below, then leave the others'
        # (fresh, untouched) zero pages unread.
        faulty = in_effect.any(axis=1) if self.batch > 1 else None  # one copy: cheaper in the plant
        self._values_written = np.flatnonzero(faulty) if faulty is not None else _ONE
        if self.units is None:
            self.state, measured, failed = self.plant.simulate(
                self.state, self._exogenous(t0), modes, values, noise, faulty
            )
        else:
            self.state, measured, failed = type(self.plant).simulate_units(
                self.units, self.state, self._exogenous(t0), modes, values, noise, faulty
            )
        if not (np.isfinite(self.state).all() and np.isfinite(measured[:, -1]).all()):
            raise self._diverged(t0, measured[:, -1])
        self.failed |= failed
        self.t = t0 + K
        if faulty is None:  # the single env: no reductions
            self.last_modes = modes[:, -1].copy()
        else:
            self.last_modes = np.zeros((self.batch, C), np.int64)
            self.last_modes[self._values_written] = modes[self._values_written, -1]
        if W == K and measured.shape == self.buffer.shape and measured.dtype == np.float32:
            self.buffer, self._buffer_handed_out = measured, False  # the plant's fresh array: adopted, not copied
        else:
            self._own_buffer()
            if W > K:
                self.buffer[:, : W - K] = self.buffer[:, K:]
            self.buffer[:, W - K :] = measured
        return modes, in_effect

    def _diverged(self, t0: np.ndarray, last: np.ndarray) -> ValueError:
        """The error of a plant whose state or signals left the finite numbers: its parameters."""
        rows = np.flatnonzero(~(np.isfinite(self.state).all(axis=1) & np.isfinite(last).all(axis=1)))
        row = int(rows[0])
        given, default = self.unit_params[row], self.plant.default_config().get("params", {})
        changed = {k: v for k, v in given.items() if default.get(k) != v}
        which = f"params {changed} (the others default)" if changed else "the default params"
        if self.units is not None:
            which += f", a unit drawn within params_spread={self.config['params_spread']}"
        return ValueError(
            f"{self.plant.name}: the simulation diverged (a non-finite state by sample "
            f"{int(t0[row]) + self.schema.decision_interval} of copy {row}) with {which}; "
            "the plant is unstable there"
        )

    def _exogenous(self, t0: np.ndarray) -> np.ndarray:
        """Every copy's exogenous inputs over the K samples from its ``t0``."""
        K, T, shared = self.schema.decision_interval, self.schema.episode_length, len(self.exo) == 1 < self.batch
        start = int(t0[0])
        if len(t0) == 1 or (t0 == start).all():  # copies in step: a slice, no gather
            block = self.exo[:, start : start + K] if start < T else np.repeat(self.exo[:, T - 1 :], K, axis=1)
            return np.repeat(block, self.batch, axis=0) if shared else block
        # Each copy's K samples from its own t0, as blocks of a sliding-window view (not an index
        # per sample). A copy past its end holds its last sample.
        blocks = sliding_window_view(self.exo, K, axis=1)  # (batch or 1, T - K + 1, n_exo, K)
        rows = np.zeros(self.batch, np.int64) if shared else np.arange(self.batch)
        out = blocks[rows, np.minimum(t0, T - K)].transpose(0, 2, 1)
        past = t0 >= T
        if past.any():
            out = out.copy()  # a view of the inputs: not to be written
            out[past] = self.exo[rows[past], T - 1][:, None]
        return out

    def _table_rows(self, idx: np.ndarray) -> FaultTable:
        if len(idx) == self.batch:
            return self.table
        return FaultTable(**{k: v[idx] for k, v in vars(self.table).items()})

    def observation(self) -> np.ndarray:
        """Every copy's window, float32.

        With a window of one decision interval every copy's window is rewritten at each step,
        so the buffer itself goes out (no copy at every step) and is copied before any write in
        place. A longer window keeps older samples: it goes out as a copy, so that an observation
        changed by its user cannot change the next one.
        """
        if self.schema.window == self.schema.decision_interval and not self._buffer_handed_out:
            self._buffer_handed_out = True
            return self.buffer
        return self.buffer.copy()

    def _own_buffer(self) -> None:
        if self._buffer_handed_out:
            self.buffer, self._buffer_handed_out = self.buffer.copy(), False
