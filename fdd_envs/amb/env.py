"""A one-axis active magnetic bearing with 13 sensor, amplifier and coil faults (seed chapter 5)."""

from __future__ import annotations

import functools
from dataclasses import asdict, fields
from typing import Any, ClassVar

import numpy as np
from gymnasium.vector import AutoresetMode

from fdd_envs.amb import physics as phys
from fdd_envs.amb.physics import AMBParams
from fdd_envs.core.config import check_choice, check_float, check_int
from fdd_envs.core.env import FaultEnv
from fdd_envs.core.excitation import aprbs
from fdd_envs.core.plant import BASE_CONFIG, Plant
from fdd_envs.core.rng import NormalStreams
from fdd_envs.core.schema import Component, FaultMode, Signal
from fdd_envs.core.vector_env import FaultVectorEnv

_INT_PARAMS = ("turns", "ctrl_every")
#: Physical ranges of the parameters (units as AMBParams): wide around the design values (the dissertation's chapter 5), and
#: narrow enough that no state of the plant step overflows.
PARAM_RANGES: dict[str, tuple[float, float]] = {
    "mass": (1e-2, 1e3),
    "gravity": (0.0, 100.0),
    "gap": (1e-5, 1e-2),
    "clearance": (1e-6, 1e-2),
    "turns": (1, 10_000),
    "pole_area": (1e-6, 1e-1),
    "pole_angle": (0.0, 80.0),
    "u0": (1e-3, 1e3),
    "k_pa": (1e-3, 1e3),
    "i_sat": (1e-3, 1e3),
    "resistance": (1e-4, 1e4),
    "k_c": (1e-3, 1e6),
    "v_bus": (1e-3, 1e5),
    "kp": (0.0, 1e8),
    "ki": (0.0, 1e11),
    "kd": (0.0, 1e5),
    "f_d": (1.0, 1e6),
    "dt": (1e-8, 1e-4),
    "ctrl_every": (1, 1000),
    "k_contact": (1e3, 1e10),
    "d_contact": (0.0, 1e6),
    "ramp": (1e-6, 10.0),
    "lift_margin": (1e-7, 1e-2),
    "sensor_zero": (0.0, 1e-2),
}


class AMB(Plant):
    """Batched physics of the bearing (see :mod:`fdd_envs.amb.physics`)."""

    name = "AMB"
    draws_noise = True  # in the compiled loop (see fdd_envs.core.rng)
    # Rotor, magnets, coils and amplifiers as built; the controller and the backup bearings'
    # clearance are the design's (the transducer's zero sits at that clearance).
    spread_params = ("mass", "gap", "pole_area", "resistance", "k_pa", "k_c", "v_bus")

    def __init__(
        self,
        params: AMBParams,
        backend: str = "numba",
        terminate_on_touchdown: bool = True,
        excitation: dict[str, float] | None = None,
    ):
        self.params, self.dt = params, params.dt
        self.excitation = {**self.default_config()["excitation"], **(excitation or {})}
        self.backend, self.terminate_on_touchdown = backend, terminate_on_touchdown
        self._kernel = phys.kernel(params)
        self._simulate = phys.BACKENDS[backend]
        p = params
        pos, cmd, cur = p.clearance, p.i_sat / p.k_pa, p.i_sat
        self.signals = (
            Signal("x_m", "m", pos, "sensor", "position sensor (up +), the controller's input"),
            Signal("u1", "V", cmd, "amplifier", "command of amplifier 1 (upper magnet), as received"),
            Signal("u2", "V", cmd, "amplifier", "command of amplifier 2 (lower magnet), as received"),
            Signal("i1", "A", cur, "actuator", "coil-1 current (amplifier 1's current sensor)"),
            Signal("i2", "A", cur, "actuator", "coil-2 current (amplifier 2's current sensor)"),
            Signal("v1", "V", p.v_bus, "amplifier", "output voltage of amplifier 1", clipped=True),
            Signal("v2", "V", p.v_bus, "amplifier", "output voltage of amplifier 2", clipped=True),
            Signal("r", "m", pos, "reference", "position reference (measurement noise only)"),
        )
        sensor = (
            FaultMode("malfunction", 1.0, 0.0, 1.0, 0.0, "-", "share of the signal lost: x_m = (1 - f) x"),
            FaultMode("bias", 20e-6, -100e-6, 100e-6, 0.0, "m", "added to x_m"),
            FaultMode("gain", 1.3, 0.0, 3.0, 1.0, "x", "multiplies x_m"),
        )
        pa = (
            FaultMode("failure", 1.0, 0.0, 1.0, 0.0, "-", "share of the output stage lost: loop gain, rails x (1 - f)"),
            FaultMode("bias", 0.3, -p.i_sat / 2, p.i_sat / 2, 0.0, "A", "added to the current reference"),
            FaultMode("gain", 0.8, 0.0, 3.0, 1.0, "x", "multiplies the transconductance k_pa"),
        )
        act = (
            FaultMode("open_circuit", 1.0, 0.0, 1.0, 0.0, "-", "conductance lost: R / (1 - f), 1 = open"),
            FaultMode("short_circuit", 0.2, 0.0, 0.9, 0.0, "-", "turns shorted f: k_m, L x (1-f)^2, R x (1-f)"),
        )
        self.components = (
            Component("sensor", sensor, ("i1", "i2"), ("x_m",), "position sensor, checked by the force balance"),
            Component("pa1", pa, ("u1", "i1"), ("v1",), "power amplifier 1 (upper magnet)"),
            Component("pa2", pa, ("u2", "i2"), ("v2",), "power amplifier 2 (lower magnet)"),
            Component("act1", act, ("v1", "x_m"), ("i1",), "coil of the upper magnet"),
            Component("act2", act, ("v2", "x_m"), ("i2",), "coil of the lower magnet"),
        )

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        return {
            **BASE_CONFIG,
            "episode_length": 15000,  # samples of 10 us (0.15 s)
            "decision_interval": 100,  # samples (1 ms) per step
            "warmup": 5000,  # samples (50 ms): lift-off ~9 ms, settled within 1 um by ~49 ms
            "snr_db": 80.0,  # dB against full scale; groups sensor, amplifier, actuator, reference
            "fault_onset": 6000,  # samples (60 ms)
            "fault_duration": 4000,  # samples (40 ms)
            "terminate_on_touchdown": True,  # a touchdown after lift-off ends the episode
            "backend": "numba",  # "numba" (compiled loop) or "numpy" (the reference, far slower)
            # Test signal on the reference once levitated (0: the dissertation's fixed centre): an APRBS
            # of levels uniform in +-amplitude, for identification-grade training data.
            "excitation": {
                "amplitude": 0.0,  # [m]
                "hold_min": 0.002,  # shortest hold [s]
                "hold_max": 0.01,  # longest hold [s]
                "start": 0.05,  # [s] after the start (the lift-off ramp is over by 0.02 s)
            },
            "params": asdict(AMBParams()),  # see AMBParams for units
        }

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> AMB:
        backend = check_choice("backend", config["backend"], tuple(phys.BACKENDS))
        if backend == "numba" and phys.numba is None:
            raise ValueError("backend 'numba' needs numba installed (pip install numba); or pass backend='numpy'")
        terminate = config["terminate_on_touchdown"]
        if not isinstance(terminate, (bool, np.bool_)):
            raise ValueError(f"terminate_on_touchdown must be True or False, got {terminate!r}")
        values = {}
        for f in fields(AMBParams):
            name, value = f"params.{f.name}", config["params"][f.name]
            low, high = PARAM_RANGES[f.name]
            if f.name in _INT_PARAMS:
                values[f.name] = check_int(name, value, 1)
            elif f.name == "pole_angle":
                values[f.name] = check_float(name, value, 0.0, 80.0)
            else:
                values[f.name] = check_float(name, value, 0.0)
                if values[f.name] == 0.0 and f.name not in ("gravity", "d_contact", "sensor_zero"):
                    raise ValueError(f"{name} must be > 0, got {value!r}")
            check_float(name, values[f.name], low, high)
        params = AMBParams(**values)
        tc = params.dt * params.ctrl_every
        if tc > 1e-3:
            raise ValueError(
                f"params.dt * params.ctrl_every (the controller period) must be <= 1e-3 s to hold the "
                f"open-loop pole, got {tc:g} s"
            )
        # The rotor's explicit step on the backup bearing: its stiffness and damping resolved.
        stiff, damped = params.dt * np.sqrt(params.k_contact / params.mass), params.dt * params.d_contact / params.mass
        if stiff > 0.5 or damped > 1.0:
            raise ValueError(
                f"params.dt {params.dt:g} s is too long for the backup bearing: dt sqrt(k_contact / mass) "
                f"must be <= 0.5 and dt d_contact / mass <= 1, got {stiff:.3g} and {damped:.3g}"
            )
        if params.lift_margin >= params.clearance:
            raise ValueError(
                f"params.lift_margin {params.lift_margin} must be below params.clearance {params.clearance} [m]"
            )
        if params.clearance >= params.gap:
            raise ValueError(f"params.clearance {params.clearance} must be below params.gap {params.gap} [m]")
        if params.sensor_zero > params.gap:
            raise ValueError(f"params.sensor_zero {params.sensor_zero} must be within params.gap {params.gap} [m]")
        if params.u0 * params.k_pa >= params.i_sat:
            raise ValueError(f"params.u0 * params.k_pa (bias current) must be below params.i_sat {params.i_sat} A")
        ex = config["excitation"]
        excitation = {
            "amplitude": check_float("excitation.amplitude", ex["amplitude"], 0.0, params.clearance / 2),
            "hold_min": check_float("excitation.hold_min", ex["hold_min"], params.dt),
            "hold_max": check_float("excitation.hold_max", ex["hold_max"], params.dt),
            "start": check_float("excitation.start", ex["start"], 0.0),
        }
        if excitation["hold_max"] < excitation["hold_min"]:
            raise ValueError(
                f"excitation.hold_max {ex['hold_max']} must be >= excitation.hold_min {ex['hold_min']} [s]"
            )
        return cls(params, backend, bool(terminate), excitation)

    def exogenous(self, rng: np.random.Generator, length: int) -> np.ndarray:
        r = _reference(self.params, length).copy()  # the cached ramp stays as it is
        ex, dt = self.excitation, self.params.dt
        if ex["amplitude"] > 0:
            start = min(round(ex["start"] / dt), length)
            hold = (max(1, round(ex["hold_min"] / dt)), max(1, round(ex["hold_max"] / dt)))
            r[start:] += aprbs(rng, length - start, (-ex["amplitude"], ex["amplitude"]), hold)
        return r[:, None]

    @property
    def shared_exogenous(self) -> bool:
        return not self.excitation["amplitude"] > 0  # the ramp alone

    def initial_state(self, batch: int) -> np.ndarray:
        return phys.initial_state(self.params, batch)

    def runs_ahead(self, state: np.ndarray) -> bool:
        # The info reports lift-off (set once) and the first touchdown after it, which ends the
        # episode: once lifted, only a failure changes what a decision reports.
        s = state[0]
        return self.terminate_on_touchdown and bool(s[phys.LIFTED] > 0) and bool(s[phys.TOUCHDOWN] < 0)

    def simulate(self, state, exo, modes, values, noise: NormalStreams, sick=None):
        state, measured = self._simulate(state, exo[..., 0], modes, values, noise, self._kernel, sick)
        failed = state[:, phys.TOUCHDOWN] >= 0 if self.terminate_on_touchdown else np.zeros(len(state), bool)
        return state, measured, failed


@functools.lru_cache(maxsize=8)
def _reference(params: AMBParams, length: int) -> np.ndarray:
    """The ramp, the same for every copy: computed once, not at each copy's restart (the core
    keeps one when there is no excitation), read-only."""
    r = phys.reference(params, length)
    r.flags.writeable = False
    return r


def touchdown_info(state: np.ndarray) -> dict[str, np.ndarray]:
    """``lifted`` (the rotor has left the backup bearing) and ``touchdown`` (first sample of a
    contact after lift-off, -1 if none), per copy."""
    return {"lifted": state[:, phys.LIFTED] > 0, "touchdown": state[:, phys.TOUCHDOWN].astype(np.int64)}


def render_frame(params: AMBParams, state: np.ndarray, measured: np.ndarray, t: int) -> np.ndarray:
    """The rotor in its gap between the two magnets, with the coil currents, as RGB."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    fig = Figure(figsize=(4, 4), dpi=100)
    canvas = FigureCanvasAgg(fig)
    ax, bars = fig.add_axes((0.17, 0.1, 0.5, 0.8)), fig.add_axes((0.8, 0.1, 0.16, 0.8))
    s0, c, x = params.gap * 1e3, params.clearance * 1e3, state[phys.X] * 1e3  # mm
    ax.add_patch(Rectangle((-1, s0), 2, 0.3, color="0.4"))
    ax.add_patch(Rectangle((-1, -s0 - 0.3), 2, 0.3, color="0.4"))
    for y in (c, -c):
        ax.axhline(y, color="tab:orange", ls="--", lw=1)
    ax.plot([0], [x], "o", ms=30, color="tab:red" if state[phys.TOUCHDOWN] >= 0 else "tab:blue")
    ax.set(
        xlim=(-1, 1), ylim=(-s0 - 0.3, s0 + 0.3), xticks=[], ylabel="x [mm]", title=f"t = {t * params.dt * 1e3:.1f} ms"
    )
    i = measured[[3, 4]]
    bars.bar([0, 1], i, color=["tab:green", "tab:purple"])
    bars.set(xticks=[0, 1], xticklabels=["i1", "i2"], ylim=(0, params.i_sat), ylabel="A")
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


class AMBEnv(FaultEnv):
    """
    ## Description

    One vertical axis of an active magnetic bearing, the advanced plant of the dissertation's chapter 5
    with the dissertation's design parameters (checked to levitate). x is up; two opposing magnets at
    22.5 deg from the vertical pull the rotor up (coil 1, gap ``s0 - x``) and down (coil 2, gap
    ``s0 + x``): ``m x'' = k_m [i1^2/(s0-x)^2 - i2^2/(s0+x)^2] - m g + F_backup(x)``. Each coil
    ``L(x) di/dt = v - R i - i dL/dt``, ``L = 2 k_m/(gap cos theta)``, is driven by an amplifier
    with an analog current loop ``v = clip(K_c (i_ref - i), -V_bus, V_bus)``,
    ``i_ref = clip(K_pa u, 0, i_sat)`` and a freewheeling diode (current >= 0). A PID
    (8000 V/m, 6e5 V/(m s), 18 V s/m; derivative on the measurement, filtered at 1.5 kHz;
    anti-windup) runs at 10 kHz with one controller sample of delay and commands
    ``u1 = u0 + u_c``, ``u2 = u0 - u_c``. Backup bearings at +-0.25 mm (5e7 N/m, 2e3 N s/m).
    Plant step 10 us (semi-implicit Euler for the rotor, implicit flux step for the coils).
    Linearised at the centre: ``k_i = 188 N/A``, open-loop pole +341 rad/s, steady currents
    ``i0 +- 0.261 A``.

    | component | inputs | outputs | modes (default magnitude, range) |
    |-----------|--------|---------|----------------------------------|
    | sensor | i1, i2 | x_m | malfunction (1, [0, 1]: x_m = (1-f) (x+z) - z); bias (20 um, [-100, 100] um); gain (x1.3, [0, 3]: x_m = g (x+z) - z) |
    | pa1, pa2 | u_j, i_j | v_j | failure (1, [0, 1]: output stage x (1-f)); bias (+0.3 A, [-1.5, 1.5] A on i_ref); gain (x0.8, [0, 3] on K_pa) |
    | act1, act2 | v_j, x_m | i_j | open_circuit (1, [0, 1]: R/(1-f)); short_circuit (0.2, [0, 0.9]: turns f shorted) |

    13 fault modes, 14 system states; the split keeps every fault isolable (an amplifier maps
    ``(u_j, i_j) -> v_j``, a coil ``(v_j, x_m) -> i_j``, the sensor is checked against the force
    balance ``(i1, i2) -> x_m``). Several faults at once are allowed.

    ## Observation Space

    ``Box(-inf, inf, (window, 8), float32)``, the last ``window`` (default K = 100) samples:

    | column | signal | unit | full scale | noise group | where the noise enters |
    |--------|--------|------|------------|-------------|------------------------|
    | 0 | x_m | m | 2.5e-4 | sensor | the controller's input (process noise too) |
    | 1, 2 | u1, u2 | V | 3 | amplifier | the amplifier's command input |
    | 3, 4 | i1, i2 | A | 3 | actuator | the current sensor, inside the current loop |
    | 5, 6 | v1, v2 | V | 100 | amplifier | the coil voltage (times a failed stage's remaining share) and its sensor; held within the rails, +-100 V (``Signal.clipped``) |
    | 7 | r | m | 2.5e-4 | reference | the measurement only |

    ``sigma = full_scale * 10**(-snr_db/20)`` per group; each signal of each copy has its own
    noise stream (:mod:`fdd_envs.core.rng`), seeded from ``np_random``. ``x_m`` is sampled at the start of a
    plant step, ``i`` at its end, ``u`` and ``v`` hold over it.

    ## Action Space

    ``MultiDiscrete([5, 5, 5, 4, 4])``: one label per component (its modes, then "unknown").
    The label given after an observation is the diagnosis as of its last sample and holds for
    the next K samples.

    ## Rewards

    Per component and labelled sample past the warm-up: 1 if the label equals the true mode,
    minus ``reward.false_alarm`` / ``reward.missed`` (0 by default); averaged over the K samples
    and the components. ``info["reward_components"]`` has the per-component values.

    ## Starting State

    The rotor rests on the lower backup bearing (x = -0.25 mm), the coils carry the bias current
    and the reference ramps to the centre over 20 ms: lift-off at ~9.3 ms, ~80 um overshoot,
    within 1 um of the centre by ~49 ms (the 5000-sample warm-up). Without a given scenario one
    is drawn from ``np_random`` (fault-free with probability 0.2, else one fault, onset uniform
    in [warmup, 9000], 4000 samples, default magnitude; see ``random_faults``).

    ## Episode End

    Truncation after 15000 samples (0.15 s); that step's observation is the plant's next K
    samples, the reference and the faults held as at the last sample. Termination when the rotor
    touches a backup bearing after lift-off (a failure, e.g. after an amplifier failure or an open
    coil), unless ``terminate_on_touchdown=False`` (then the rotor stays on the bearing and the
    episode runs on).

    ## Info

    The core's ``t``, ``modes``, ``scenario``, ``active_faults`` (and after a step ``labelled``,
    ``reward_components``), plus ``lifted`` (bool: the rotor has left the backup bearing) and
    ``touchdown`` (int: the sample of the first contact after lift-off, -1 if none).

    ## Arguments

    ```python
    gym.make("fdd_envs/AMB-v0", snr_db=80.0, decision_interval=100, window=None, faults=None,
             episode_length=15000, warmup=5000, fault_onset=6000, fault_duration=4000,
             terminate_on_touchdown=True, backend="numba", render_mode=None,
             excitation={"amplitude": 0.0, "hold_min": 0.002, "hold_max": 0.01, "start": 0.05},
             random_faults={...}, reward={...}, params={...}, params_spread=0.0)
    ```
    ``excitation`` adds a test signal to the reference once levitated: an APRBS of levels
    uniform in +-amplitude [m], each held 2-10 ms (off by default, the dissertation's fixed centre).
    Closed-loop data at one operating point cannot tell a model's inputs apart (and a sensor
    gain fault is invisible at the centre); diagnosers may train on excited runs.
    ``params={"sensor_zero": z}``: the transducer sees ``x + z`` and its fixed offset takes ``z``
    off. ``z = clearance`` (2.5e-4 m, default) is the dissertation's ``d(k)``, the distance from
    the rest position: a gain of 1.3 settles the rotor 58 um low, a lost signal reads "at rest"
    and the loop pulls the rotor up onto the upper bearing, so every fault shows. ``z = 0``
    reads the deviation from the centre: a gain or a lost signal then leaves the centred rotor
    where it is (unobservable until touchdown).
    ``params_spread=s`` makes every episode another unit of the bearing: mass, air gap, pole
    area, coil resistance, amplifier gains and bus voltage each drawn in nominal x (1 +- s)
    (``info["params"]`` at reset); the controller stays the design's.
    ``render_mode="rgb_array"`` draws the rotor in its gap and the coil currents (400x400x3).
    ``backend="numpy"`` runs the same step function uncompiled (the reference; slow).

    ## Version History

    * v0: initial version. (Noise since drawn in the compiled loop from per-signal counter
      streams: a seed's noise samples differ from earlier builds. The transducer's default zero
      since at the rest position, the dissertation's, instead of the centre; ``params_spread``
      added. The schema since declares v1 and v2 clipped at +-v_bus, ``Signal.clipped``; the
      dynamics are unchanged.)
    """

    plant_cls = AMB
    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 30}

    def _info(self, modes: np.ndarray, active: tuple) -> dict[str, Any]:
        info = super()._info(modes, active)
        s = self._sim.state[0]
        info["lifted"], info["touchdown"] = bool(s[phys.LIFTED] > 0), int(s[phys.TOUCHDOWN])
        return info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        sim = self._sim
        return render_frame(self.plant.params, sim.state[0], sim.buffer[0, -1], int(sim.t[0]))


class AMBVectorEnv(FaultVectorEnv):
    """Vector version of :class:`AMBEnv`: ``num_envs`` copies, each in the compiled loop."""

    plant_cls = AMB
    metadata: ClassVar[dict[str, Any]] = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def _infos(self, modes: np.ndarray, in_effect: np.ndarray) -> dict[str, Any]:
        infos = super()._infos(modes, in_effect)
        infos.update(touchdown_info(self._sim.state))
        return infos
