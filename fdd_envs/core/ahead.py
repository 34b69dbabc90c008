"""The single env's episode, simulated ahead of its steps.

A diagnosis does not act on the plant, so all an episode will show is fixed at its reset. The
single env simulates it a chunk of decisions at a time: the fault truth, the noise, the plant
and the reward of every label are computed in arrays over the chunk, and a step only looks up
its labels' reward and hands out the next window. Step by step, a batch of one pays numpy's
per-call cost a dozen times a decision for a few numbers each.

What a step returns is what :class:`~fdd_envs.core.simulation.Simulation` gives step by step
(the vector env's engine), bit for bit: the same calls on the same arrays, the reward in the
same arithmetic (tests compare the two). A plant that ``plays_ahead`` is simulated a chunk per
call; any other one decision per call (its ``failed``, its state after each decision), or, from
a state its ``runs_ahead`` accepts, a run of decisions alike (healthy, or with a fault on) per
call, unless the env renders (a frame draws the state after each decision).

Blocks: block ``b`` is samples ``b K .. (b + 1) K - 1``; reset shows block 0 and the step
that shows block ``b`` labels samples ``b K - 1 ..`` (see :mod:`fdd_envs.core.simulation`).
Block ``T / K`` lies past the episode (the final step's window, inputs and faults held).
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from fdd_envs.core.fault_state import fill_slots_on
from fdd_envs.core.rng import NormalStreams
from fdd_envs.core.simulation import Simulation

#: Samples simulated per chunk (rounded up to whole decisions), and decisions at least: the
#: per-chunk costs are spread thin while a reset stays cheap and the memory small, whatever
#: the episode's length.
CHUNK_SAMPLES, CHUNK_DECISIONS = 2048, 32


class Ahead:
    """A batch-of-one :class:`Simulation`, played a chunk ahead of its steps."""

    def __init__(self, sim: Simulation, keep_states: bool = False):
        if sim.batch != 1:
            raise ValueError("Ahead plays a batch of one")
        self.sim, self.keep_states = sim, keep_states
        schema = sim.schema
        self.K, self.T, self.W = schema.decision_interval, schema.episode_length, schema.window
        self.C, self.n_labels = len(schema.components), schema.n_labels
        self.per_chunk = max(CHUNK_DECISIONS, -(-CHUNK_SAMPLES // self.K))  # blocks per chunk
        self.last_block = self.T // self.K  # the one past the episode
        self._offsets = [c * max(self.n_labels) for c in range(self.C)]  # into a flat reward table
        self.t = 0  # samples up to the end of the window shown
        # The plant's state after the block shown (kept when it does not play ahead); within a run
        # of decisions simulated in one call, the state at the run's end (its reported fields are the block's).
        self.state: np.ndarray | None = None

    # -- the episode -----------------------------------------------------------------------

    def start(self, rng: np.random.Generator, faults: Any) -> tuple[np.ndarray, np.ndarray, tuple]:
        """Restart the episode; the first window, its truth ``(K, C)`` and the faults on in it."""
        sim = self.sim
        sim.restart(np.arange(1), [rng], [faults])
        self.failed = False
        self.error: tuple[int, Exception] | None = None  # (block, what showing it raises)
        self._history = None  # the window's samples before the chunk
        self._last = np.zeros(self.C, np.int64)  # truth at the last sample before the chunk
        self._chunk(0)
        return self._show(0)

    def step(self, labels: list[int]) -> tuple:
        """Score ``labels`` (in range) and show the next block: ``(obs, reward, reward
        components, terminated, truncated, modes, faults on, labelled)``."""
        b = self.block + 1
        if b >= self.b1:
            self._chunk(b)
        i = b - self.b0
        held = self._held.get(i)
        if held is None:  # no fault near: healthy_reward, (label == 0) - false_alarm (label != 0), scaled
            scale, healthy = self._scale[i], self._healthy
            parts = [healthy[label] * scale for label in labels]
        else:
            parts = [held[offset + label] for offset, label in zip(self._offsets, labels, strict=True)]
        total = parts[0]
        for part in parts[1:]:  # numpy's order for a sum this short: left to right
            total += part
        obs, modes, active = self._show(b)
        truncated = b == self.last_block
        terminated = self._failed[i] and not truncated
        return obs, total / self.C, np.array(parts), terminated, truncated, modes, active, self._labelled[i]

    def _show(self, b: int) -> tuple[np.ndarray, np.ndarray, tuple]:
        """Block ``b``'s window (the user's: a view of no other window), truth and faults on."""
        if self.error is not None and self.error[0] == b:
            raise self.error[1]
        self.block = b
        i = b - self.b0
        K, W = self.K, self.W
        window = self._obs[i * K : i * K + W]
        if self._states is not None:  # the engine's view of the plant, in step with the windows
            sim = self.sim
            sim.state, sim.t[0], sim.buffer = self._states[i], (b + 1) * K, window[None]
            self.state = self._states[i]
        self.t = (b + 1) * K
        return (window if W == K else window.copy()), self._modes[i * K : (i + 1) * K], self._active.get(i, ())

    # -- a chunk ---------------------------------------------------------------------------

    def _chunk(self, b0: int) -> None:
        """Simulate blocks ``b0 ..`` of the chunk and everything their steps return."""
        sim, K, T, C = self.sim, self.K, self.T, self.C
        b1 = min(b0 + self.per_chunk, self.last_block + 1)
        t0, n = b0 * K, (b1 - b0) * K
        inside = min(t0 + n, T) - t0  # the rest, one block at most, is past the episode
        modes, values, _ = sim.table.state(np.array([t0]), inside, C)
        on = np.zeros((b1 - b0, sim.table.mode.shape[1]), bool)
        t = sim.table
        fill_slots_on(t0, K, t.mode, t.onset, t.end, t.profile, t.period, t.on_samples, on[: inside // K])
        exo = sim.exo[:1, t0 : t0 + inside]
        if inside < n:  # the past-end block: inputs and faults held as at the last sample
            held_modes, held_values, held_on = sim.table.state(np.array([T - 1]), 1, C)
            modes = np.concatenate([modes, np.repeat(held_modes, K, axis=1)], axis=1)
            values = np.concatenate([values, np.repeat(held_values, K, axis=1)], axis=1)
            on[-1] = held_on[0]
            exo = np.concatenate([exo, np.repeat(sim.exo[:1, T - 1 :], K, axis=1)], axis=1)
        noise = sim.noise if isinstance(sim.noise, NormalStreams) else sim.noise.draw(0, n, sim.sigma)[None]
        measured, failed, states, error_at = self._simulate(b0, exo, modes, values, noise)
        if error_at is not None:  # showing that block raises; nothing after it is shown
            b1 = error_at + 1
        self.b0, self.b1 = b0, b1
        self._failed, self._states = failed, states
        self._modes = modes[0]
        self._obs = self._windows(measured[0].astype(np.float32, copy=False))
        self._rewards(b0, modes[0], on)
        first = (b0 + np.arange(b1 - b0)) * K - 1
        self._labelled = np.stack([first, np.minimum(first + K, T)], axis=1)
        scenario, patterns = sim.scenarios[0], {}
        self._active = {}
        for i in np.flatnonzero(on.any(axis=1)).tolist():
            row = tuple(on[i].tolist())
            if row not in patterns:
                patterns[row] = tuple(f for f, o in zip(scenario, row, strict=False) if o)
            self._active[i] = patterns[row]
        self._last = modes[0, -1].copy()

    def _simulate(self, b0: int, exo, modes, values, noise) -> tuple:
        """The plant over the chunk: measured ``(1, n, S)``, failed per block, the state after
        each block (``None`` for a plant that plays ahead) and the block that diverged."""
        sim, K = self.sim, self.K
        plant = sim.units[0] if sim.units is not None else sim.plant
        blocks = exo.shape[1] // K
        counters = noise.counters.copy() if isinstance(noise, NormalStreams) else None
        if plant.plays_ahead:
            start = sim.state
            sim.state, measured, _ = plant.simulate(start, exo, modes, values, noise, None)
            if np.isfinite(sim.state).all() and np.isfinite(measured).all():
                return measured, [False] * blocks, None, None
            sim.state = start  # find the block the engine would have stopped at, one at a time
            if counters is not None:
                noise.counters[:] = counters
        parts, failed, states = [], [], []
        j, ran = 0, self.keep_states  # runs are tried once per chunk, from the first block they may
        while j < blocks:
            if not ran and plant.runs_ahead(sim.state):
                j, ran = self._runs(plant, j, exo, modes, values, noise, parts, failed, states), True
                continue
            rows = slice(j * K, (j + 1) * K)
            own = noise if counters is not None else noise[:, rows]
            sim.state, block, fail = plant.simulate(sim.state, exo[:, rows], modes[:, rows], values[:, rows], own, None)
            self.failed = self.failed or bool(fail[0])
            parts.append(block)
            failed.append(self.failed)
            states.append(sim.state)
            if self.failed:  # the episode ends at this block
                break
            j += 1
        measured = np.concatenate(parts, axis=1)
        # The engine's check after each block, on all of them at once: the state, the last sample.
        finite = np.isfinite(np.concatenate(states)).all(axis=1) & np.isfinite(measured[0, K - 1 :: K]).all(axis=1)
        error_at = None
        if not finite.all():
            j = int(np.argmin(finite))
            error_at, sim.state = b0 + j, states[j]
            self.error = (error_at, sim._diverged(np.array([error_at * K]), measured[:, (j + 1) * K - 1]))
            measured[:, j * K :] = 0.0  # never shown
        if len(failed) < blocks:  # blocks never shown: their rows only keep the shapes
            measured = np.concatenate(
                [measured, np.zeros((1, (blocks - len(failed)) * K, measured.shape[2]), measured.dtype)], 1
            )
            failed += [True] * (blocks - len(failed))
        return measured, failed, None if plant.plays_ahead and error_at is None else states, error_at

    def _runs(self, plant, first: int, exo, modes, values, noise, parts: list, failed: list, states: list) -> int:
        """Blocks ``first ..`` of the chunk in runs of blocks alike (each with a fault on, or
        none), one call a run, appended to ``parts``, ``failed`` and ``states`` (a run's state at
        its end for each of its blocks: what the env reports of it is theirs); returns the
        first block not simulated: the start of a run that failed or left the finite numbers
        (played again a block at a time)."""
        sim, K = self.sim, self.K
        blocks = exo.shape[1] // K
        sick = modes[0, first * K : blocks * K].reshape(blocks - first, -1).any(axis=1)
        edges = [first, *(first + 1 + np.flatnonzero(sick[1:] != sick[:-1])).tolist(), blocks]
        streams = isinstance(noise, NormalStreams)
        for a, b in itertools.pairwise(edges):
            rows = slice(a * K, b * K)
            start, counters = sim.state, noise.counters.copy() if streams else None
            own = noise if streams else noise[:, rows]
            state, measured, fail = plant.simulate(
                start, exo[:, rows], modes[:, rows], values[:, rows], own, sick[a - first : a - first + 1]
            )
            if fail[0] or not (np.isfinite(state).all() and np.isfinite(measured[0, K - 1 :: K]).all()):
                sim.state = start
                if streams:
                    noise.counters[:] = counters
                return a
            sim.state = state
            parts.append(measured)
            failed += [False] * (b - a)
            states += [state] * (b - a)
        return blocks

    def _windows(self, measured: np.ndarray) -> np.ndarray:
        """The chunk's samples after the last ``W - K`` before it: block ``i``'s window is
        rows ``i K .. i K + W - 1``. Before its first sample the plant is taken to have been as
        at its first sample (as :class:`Simulation` fills its window)."""
        extra = self.W - self.K
        if extra == 0:
            return measured
        history = np.repeat(measured[:1], extra, axis=0) if self._history is None else self._history
        rows = np.concatenate([history, measured])
        self._history = rows[len(rows) - extra :]
        return rows

    def _rewards(self, b0: int, modes: np.ndarray, on: np.ndarray) -> None:
        """What the reward of the step that shows each block of the chunk needs, in
        ``Simulation.step``'s arithmetic: ``healthy_reward``'s scale (scored samples / K) per
        block, and where the labelled samples or the new window have a fault, ``held_reward``
        of every label of every component, flat (a list per block only where one is needed)."""
        sim, K, T, C = self.sim, self.K, self.T, self.C
        warmup, weights = sim.schema.warmup, sim.config["reward"]
        false_alarm, missed = weights["false_alarm"], weights["missed"]
        blocks = len(on)
        L = max(self.n_labels)
        labels = np.arange(L)
        first = (b0 + np.arange(blocks)) * K - 1
        lo, hi = np.maximum(warmup - first, 0), np.minimum(T - first, K)
        n_scored = np.maximum(hi - lo, 0)
        self._scale = (n_scored / K).tolist()
        r = (labels == 0).astype(np.float64)
        if false_alarm:
            r -= false_alarm * (labels != 0)
        self._healthy = r.tolist()
        # The labelled samples: the last one seen, then the new window's first K - 1.
        last = np.empty((blocks, C), np.int64)
        last[0] = self._last
        last[1:] = modes[K - 1 : (blocks - 1) * K : K]
        with_fault = np.flatnonzero(last.any(axis=1) | on.any(axis=1))
        self._held = {}
        if len(with_fault) == 0:
            return
        span = np.empty((len(with_fault), K, C), np.int64)
        span[:, 0] = last[with_fault]
        span[:, 1:] = modes.reshape(blocks, K, C)[with_fault, : K - 1]
        ok = (np.arange(K) >= lo[with_fault, None]) & (np.arange(K) < hi[with_fault, None])  # (s, K) scored
        # (s, C, L): per block and component, the scored samples whose truth is each label.
        keys = (np.arange(len(with_fault))[:, None, None] * C + np.arange(C)) * L + span
        agree = np.bincount(keys[np.broadcast_to(ok[:, :, None], keys.shape)], minlength=len(keys) * C * L)
        agree = agree.reshape(len(with_fault), C, L)
        n_healthy = ((span == 0) & ok[:, :, None]).sum(axis=1)  # (s, C)
        wrong = np.where(
            labels != 0,
            false_alarm * n_healthy[..., None],
            missed * (n_scored[with_fault][:, None, None] - n_healthy[..., None]),
        )
        held = ((agree - wrong) / K).reshape(len(with_fault), C * L).tolist()
        self._held = dict(zip(with_fault.tolist(), held, strict=True))
