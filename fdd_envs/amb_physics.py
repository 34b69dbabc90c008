"""Pure physics of a one-axis active magnetic bearing (seed chapter 5, DESIGN section 3.2).

One plant step (:func:`plant_sample`) is written with elementwise operations only, so the very
same function runs on scalars inside the compiled loop (numba, one copy at a time) and on
arrays of a whole batch in plain numpy: the two backends cannot drift apart, and the numpy one
is the reference the compiled one is tested and timed against.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

try:  # numba is a dependency; the numpy backend keeps the env usable where it cannot install
    import numba
    from numba.extending import register_jitable  # plain Python when called from Python
except ImportError:  # pragma: no cover
    numba = None

    def register_jitable(fn=None, **_):
        return fn if fn is not None else (lambda f: f)


MU0 = 4e-7 * np.pi  # vacuum permeability [H/m]

# State vector of one copy (column of the batch).
X, V, I1, I2, INTEG, DFILT, XM_PREV, U_APPLIED, U_PENDING, PHASE, SAMPLE, LIFTED, TOUCHDOWN = range(13)
N_STATE = 13
# Measured signals, in the env's column order.
SIGNALS = ("x_m", "u1", "u2", "i1", "i2", "v1", "v2", "r")
# Components and the order of their fault modes (mode index = position + 1).
SENSOR, PA1, PA2, ACT1, ACT2 = range(5)
MALFUNCTION, BIAS, GAIN = 1, 2, 3  # sensor modes
FAILURE = 1  # pa modes: failure, bias (2), gain (3)
OPEN, SHORT = 1, 2  # actuator modes


@dataclass(frozen=True)
class AMBParams:
    """Rotor, magnets, coils, amplifiers and controller of one bearing axis (DESIGN 3.2)."""

    mass: float = 5.0  # rotor mass per bearing [kg]
    gravity: float = 9.81  # [m/s^2]
    gap: float = 0.50e-3  # nominal air gap s0 [m]
    clearance: float = 0.25e-3  # backup-bearing clearance from the centre [m]
    turns: int = 150  # turns per pole n (a magnet has 2n)
    pole_area: float = 3.0e-4  # pole face area A [m^2]
    pole_angle: float = 22.5  # pole angle from the vertical theta [deg]
    u0: float = 1.5  # bias command [V]
    k_pa: float = 1.0  # amplifier transconductance [A/V]
    i_sat: float = 3.0  # amplifier current limit [A]
    resistance: float = 1.0  # coil resistance [ohm]
    k_c: float = 430.0  # amplifier current-loop gain [V/A]
    v_bus: float = 100.0  # amplifier bus voltage (output rails +-v_bus) [V]
    kp: float = 8000.0  # PID proportional gain [V/m] (= A/m at k_pa = 1 A/V)
    ki: float = 6.0e5  # PID integral gain [V/(m s)]
    kd: float = 18.0  # PID derivative gain [V s/m], on the measurement
    f_d: float = 1500.0  # derivative filter corner [Hz]
    dt: float = 1e-5  # plant step [s]
    ctrl_every: int = 10  # plant steps per controller sample (10 kHz)
    k_contact: float = 5e7  # backup-bearing contact stiffness [N/m]
    d_contact: float = 2e3  # backup-bearing contact damping [N s/m]
    ramp: float = 0.02  # reference ramp from rest to the centre [s]
    lift_margin: float = 20e-6  # clear of the rest position by this much: lifted off [m]

    @property
    def k_m(self) -> float:
        """Magnet constant ``mu0 n^2 A cos(theta)`` [N m^2/A^2]."""
        return MU0 * self.turns**2 * self.pole_area * np.cos(np.radians(self.pole_angle))

    @property
    def inductance(self) -> float:
        """Coil inductance at the centre ``2 k_m / (s0 cos theta)`` [H]."""
        return 2 * self.k_m / (self.gap * np.cos(np.radians(self.pole_angle)))

    @property
    def i0(self) -> float:
        """Bias current ``k_pa u0`` [A]."""
        return self.k_pa * self.u0

    @property
    def k_i(self) -> float:
        """Force-current gain at the centre ``4 k_m i0 / s0^2`` [N/A]."""
        return 4 * self.k_m * self.i0 / self.gap**2

    @property
    def k_x(self) -> float:
        """Negative stiffness of the levitated rotor at the centre, currents ``i0 +- i_c`` held [N/m]."""
        return 2 * self.k_m * ((self.i0 + self.i_c) ** 2 + (self.i0 - self.i_c) ** 2) / self.gap**3

    @property
    def open_loop_pole(self) -> float:
        """Unstable pole of the levitated rotor at fixed currents ``sqrt(k_x / m)`` [rad/s]."""
        return float(np.sqrt(self.k_x / self.mass))

    @property
    def i_c(self) -> float:
        """Control current that carries the rotor's weight at the centre [A]."""
        return self.mass * self.gravity * self.gap**2 / (4 * self.k_m * self.i0)

    @property
    def u_c_max(self) -> float:
        """Largest useful controller output: one command at the rail, the other at zero [V]."""
        return min(self.u0, self.i_sat / self.k_pa - self.u0)


# Constants of one plant step, as a float array (numba takes an array ~10x faster than a
# named tuple: it matters at one call per decision interval), indexed by these names.
(
    P_MASS,
    P_GRAVITY,
    P_GAP,
    P_CLEARANCE,
    P_K_M,
    P_L_COEF,  # L = l_coef / gap [H m]
    P_U0,
    P_K_PA,
    P_I_SAT,
    P_RESISTANCE,
    P_K_C,
    P_V_BUS,
    P_KP,
    P_KI_TC,  # ki times the controller period
    P_KD_TC,  # kd over the controller period
    P_D_POLE,  # derivative filter pole per controller sample
    P_U_MAX,
    P_DT,
    P_CTRL_EVERY,
    P_K_CONTACT,
    P_D_CONTACT,
    P_LIFT_MARGIN,
    P_INV_MASS,
    P_INV_DT,
) = range(24)


def kernel(p: AMBParams) -> np.ndarray:
    """The step constants of ``p`` (see the ``P_*`` indices; reciprocals spare divisions)."""
    tc = p.dt * p.ctrl_every
    return np.array(
        [
            p.mass,
            p.gravity,
            p.gap,
            p.clearance,
            p.k_m,
            2 * p.k_m / np.cos(np.radians(p.pole_angle)),
            p.u0,
            p.k_pa,
            p.i_sat,
            p.resistance,
            p.k_c,
            p.v_bus,
            p.kp,
            p.ki * tc,
            p.kd / tc,
            float(np.exp(-2 * np.pi * p.f_d * tc)),
            p.u_c_max,
            p.dt,
            float(p.ctrl_every),
            p.k_contact,
            p.d_contact,
            p.lift_margin,
            1.0 / p.mass,
            1.0 / p.dt,
        ]
    )


def initial_state(p: AMBParams, batch: int) -> np.ndarray:
    """Rotor at rest on the lower backup bearing, coils at the bias current's steady value."""
    s = np.zeros((batch, N_STATE))
    s[:, X] = s[:, XM_PREV] = -p.clearance
    s[:, I1] = s[:, I2] = p.k_c * p.i0 / (p.k_c + p.resistance)
    s[:, TOUCHDOWN] = -1.0
    return s


def reference(p: AMBParams, length: int) -> np.ndarray:
    """Position reference: a linear ramp from the rest position to the centre [m]."""
    t = np.arange(length) * p.dt
    return -p.clearance * np.clip(1.0 - t / p.ramp, 0.0, 1.0)


@register_jitable
def _clip(x, lo, hi):
    return np.minimum(np.maximum(x, lo), hi)


@register_jitable
def _coil(psi, L, R, g, i_ref, kc, vmax, w_i, w_v, dt, inv_dt):
    """One step of a coil on its amplifier's current loop; returns current and voltage.

    The loop is analog (far faster than the 10 us step for a shorted coil), so it is solved
    implicitly, with the flux ``psi = L i`` carried over (``L di/dt + i dL/dt = v - R i``):
    stable for any L, R and loop gain, where an explicit step would ring for a small L. ``g``
    is the share of the coil's conductance left (an open circuit: resistance ``R / g``, taken
    as ``g`` times both sides so that ``g = 0`` is exact). The amplifier is unipolar: its
    freewheeling diode stops the current at zero.
    """
    i_lin = g * (psi + dt * (kc * (i_ref - w_i) + w_v)) / (g * L + dt * (R + g * kc))
    v = _clip(kc * (i_ref - i_lin - w_i), -vmax, vmax)
    i = g * (psi + dt * (v + w_v)) / (g * L + dt * R)
    blocked = i < 0.0
    v = v - blocked * (v + w_v + psi * inv_dt)
    return np.maximum(i, 0.0), v


@register_jitable(inline="always")  # inlined in numba IR: 1.3x faster than a call per sample
def plant_sample(s, m, val, w, r, y, j, P: np.ndarray) -> None:
    """Advance sample ``j`` in place: state ``s``, measurements into ``y[j]``.

    ``s[k]``: state variable k; ``m[j, c]``/``val[j, c]``: mode and magnitude of component c,
    ``w[j, k]``: noise of signal k (already scaled), ``r[j]``: reference, ``y[j, k]``: signal
    k. Each item is a scalar (one copy, compiled) or a batch array (numpy): indexing never
    makes per-sample views, which cost the compiled loop a reference count each. Measured
    ``x_m`` is the sensor at the step's start, the controller's input; ``u``, ``v`` hold over
    the step; ``i`` is at its end.
    """
    x, vel = s[X], s[V]
    # Faults: one mode per component at a time, so each parameter reads its own mode.
    ms, mp1, mp2, ma1, ma2 = m[j, SENSOR], m[j, PA1], m[j, PA2], m[j, ACT1], m[j, ACT2]
    x_m = (1.0 - (ms == MALFUNCTION) * val[j, SENSOR]) * (1.0 + (ms == GAIN) * (val[j, SENSOR] - 1.0)) * x
    x_m = x_m + (ms == BIAS) * val[j, SENSOR] + w[j, 0]

    # Controller: every ctrl_every steps it applies the output computed one sample before
    # and computes the next from this measurement (one controller sample of delay).
    tick = s[PHASE] == 0.0
    s[PHASE] = s[PHASE] + 1.0 - (s[PHASE] + 1.0 >= P[P_CTRL_EVERY]) * P[P_CTRL_EVERY]
    u_app = s[U_APPLIED] + tick * (s[U_PENDING] - s[U_APPLIED])
    e = r[j] - x_m
    d_new = P[P_D_POLE] * s[DFILT] - (1.0 - P[P_D_POLE]) * P[P_KD_TC] * (x_m - s[XM_PREV])
    integ = s[INTEG] + P[P_KI_TC] * e
    u_raw = P[P_KP] * e + integ + d_new
    u_new = _clip(u_raw, -P[P_U_MAX], P[P_U_MAX])
    windup = (u_raw != u_new) & (e * u_raw > 0.0)  # anti-windup: hold the integral at the rail
    integ = _clip(integ - windup * P[P_KI_TC] * e, -P[P_U_MAX], P[P_U_MAX])
    s[INTEG] = s[INTEG] + tick * (integ - s[INTEG])
    s[DFILT] = s[DFILT] + tick * (d_new - s[DFILT])
    s[XM_PREV] = s[XM_PREV] + tick * (x_m - s[XM_PREV])
    s[U_PENDING] = s[U_PENDING] + tick * (u_new - s[U_PENDING])
    s[U_APPLIED] = u_app
    u1 = P[P_U0] + u_app + w[j, 1]  # the amplifiers receive (and we measure) the noisy command
    u2 = P[P_U0] - u_app + w[j, 2]

    # Rotor: magnets pull up (coil 1, gap s0 - x) and down (coil 2), gravity, backup bearing.
    i1, i2 = s[I1], s[I2]
    n1 = 1.0 - (ma1 == SHORT) * val[j, ACT1]  # a short of a fraction f of the turns leaves 1 - f
    n2 = 1.0 - (ma2 == SHORT) * val[j, ACT2]
    ks1, ks2 = n1 * n1, n2 * n2  # k_m and L go with the turns squared, R with the turns
    g_min = 0.05 * P[P_GAP]  # no real state comes near; keeps any input finite
    ig1, ig2 = 1.0 / np.maximum(P[P_GAP] - x, g_min), 1.0 / np.maximum(P[P_GAP] + x, g_min)
    pen_lo, pen_hi = np.maximum(-P[P_CLEARANCE] - x, 0.0), np.maximum(x - P[P_CLEARANCE], 0.0)
    f_bb = (pen_lo > 0.0) * np.maximum(P[P_K_CONTACT] * pen_lo - P[P_D_CONTACT] * vel, 0.0)
    f_bb = f_bb + (pen_hi > 0.0) * np.minimum(-P[P_K_CONTACT] * pen_hi - P[P_D_CONTACT] * vel, 0.0)
    force = P[P_K_M] * (ks1 * i1 * i1 * ig1 * ig1 - ks2 * i2 * i2 * ig2 * ig2) + f_bb
    vel = vel + P[P_DT] * (force * P[P_INV_MASS] - P[P_GRAVITY])
    x_new = x + P[P_DT] * vel
    s[V], s[X] = vel, x_new

    # Coils on their amplifiers.
    ref1 = _clip(
        P[P_K_PA] * (1.0 + (mp1 == GAIN) * (val[j, PA1] - 1.0)) * u1 + (mp1 == BIAS) * val[j, PA1], 0.0, P[P_I_SAT]
    )
    ref2 = _clip(
        P[P_K_PA] * (1.0 + (mp2 == GAIN) * (val[j, PA2] - 1.0)) * u2 + (mp2 == BIAS) * val[j, PA2], 0.0, P[P_I_SAT]
    )
    out1, out2 = 1.0 - (mp1 == FAILURE) * val[j, PA1], 1.0 - (mp2 == FAILURE) * val[j, PA2]
    R1, R2 = P[P_RESISTANCE] * n1, P[P_RESISTANCE] * n2
    c1, c2 = 1.0 - (ma1 == OPEN) * val[j, ACT1], 1.0 - (ma2 == OPEN) * val[j, ACT2]
    # L before and after the rotor's move, both with this sample's faults: a fault's onset
    # keeps the current continuous (the shorted turns' own currents are not modelled).
    L1_old, L2_old = ks1 * P[P_L_COEF] * ig1, ks2 * P[P_L_COEF] * ig2
    L1 = ks1 * P[P_L_COEF] / np.maximum(P[P_GAP] - x_new, g_min)
    L2 = ks2 * P[P_L_COEF] / np.maximum(P[P_GAP] + x_new, g_min)
    dt, inv_dt, kc, vb = P[P_DT], P[P_INV_DT], P[P_K_C], P[P_V_BUS]
    # The output-voltage noise comes from the output stage (a failed one drives none of it).
    i1, v1 = _coil(L1_old * i1, L1, R1, c1, ref1, out1 * kc, out1 * vb, w[j, 3], out1 * w[j, 5], dt, inv_dt)
    i2, v2 = _coil(L2_old * i2, L2, R2, c2, ref2, out2 * kc, out2 * vb, w[j, 4], out2 * w[j, 6], dt, inv_dt)
    s[I1], s[I2] = i1, i2

    # Lift-off, then the first touchdown on either backup bearing after it.
    contact = (pen_lo > 0.0) | (pen_hi > 0.0)
    first = (s[LIFTED] > 0.0) & contact & (s[TOUCHDOWN] < 0.0)
    s[TOUCHDOWN] = s[TOUCHDOWN] + first * (s[SAMPLE] - s[TOUCHDOWN])
    s[LIFTED] = np.maximum(s[LIFTED], 1.0 * (x > -P[P_CLEARANCE] + P[P_LIFT_MARGIN]))
    s[SAMPLE] = s[SAMPLE] + 1.0

    y[j, 0], y[j, 1], y[j, 2], y[j, 3], y[j, 4] = x_m, u1, u2, i1 + w[j, 3], i2 + w[j, 4]
    y[j, 5], y[j, 6], y[j, 7] = v1 + w[j, 5], v2 + w[j, 6], r[j] + w[j, 7]  # the voltage sensor: full noise


def simulate_numpy(state, r, modes, values, noise, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A block of samples, the batch vectorised in numpy (the reference backend)."""
    batch, n = r.shape
    s = np.ascontiguousarray(state.T)
    out = np.empty((batch, n, len(SIGNALS)))
    m, v, w, y = (a.transpose(1, 2, 0) for a in (modes, values, noise, out))  # y: a view, fills out
    for j in range(n):
        plant_sample(s, m, v, w, r.T, y, j, P)
    return s.T.copy(), out


if numba is not None:
    # error_model="numpy": no ZeroDivisionError check per division (2.6x faster, measured).
    @numba.njit(cache=True, error_model="numpy")
    def _simulate_jit(state, r, modes, values, noise, P):  # pragma: no cover (compiled)
        batch, n = r.shape
        out = np.empty((batch, n, noise.shape[2]))
        s = state.copy()
        for b in range(batch):
            sb, mb, vb, wb, rb, ob = s[b], modes[b], values[b], noise[b], r[b], out[b]
            for j in range(n):
                plant_sample(sb, mb, vb, wb, rb, ob, j, P)
        return s, out


def simulate_numba(state, r, modes, values, noise, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A block of samples, each copy stepped in a compiled loop (the fast backend)."""
    if numba is None:  # pragma: no cover
        raise ValueError("backend 'numba' needs numba installed (pip install numba); or use backend='numpy'")
    c = np.ascontiguousarray
    return _simulate_jit(
        c(state, np.float64), c(r, np.float64), c(modes, np.int64), c(values, np.float64), c(noise, np.float64), P
    )


BACKENDS = {"numba": simulate_numba, "numpy": simulate_numpy}
