"""Pure physics of a one-axis active magnetic bearing (the dissertation's chapter 5).

One plant step (:func:`plant_sample`) is written with elementwise operations only, so the very
same function runs on scalars inside the compiled loop (numba: one copy at a time, or lane by
lane across a tile of copies, which LLVM vectorises) and on arrays of a whole batch in plain
numpy: the two backends cannot drift apart, and the numpy one is the reference the compiled
one is tested and timed against. Both draw the noise from the
copies' streams of :mod:`fdd_envs.core.rng` (the compiled loop sample by sample, numpy a block
ahead), so they agree with the noise on too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fdd_envs.core.rng import GAMMA, NormalStreams, normal, normal_fast, normals_numpy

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
N_COMPONENTS = 5
MALFUNCTION, BIAS, GAIN = 1, 2, 3  # sensor modes
FAILURE = 1  # pa modes: failure, bias (2), gain (3)
OPEN, SHORT = 1, 2  # actuator modes


@dataclass(frozen=True)
class AMBParams:
    """Rotor, magnets, coils, amplifiers and controller of one bearing axis (the dissertation's design)."""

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
    # Where the transducer's fixed offset puts its zero, below the centre [m]. The clearance
    # (default): it reads the distance from the rest position less the centre's, the
    # dissertation's d(k), so a gain or a lost signal moves the levitated rotor and every fault
    # shows. 0: it reads the deviation from the centre, and a gain or a lost signal leaves the
    # centred rotor where it is until touchdown. Healthy, both read x.
    sensor_zero: float = 0.25e-3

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


# Constants of one plant step, as a float array (numba takes an array in less time than a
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
    P_SENSOR_ZERO,
) = range(25)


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
            p.sensor_zero,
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
def _coil(psi, A, gap, R, g, i_ref, kc, vmax, w_i, w_v, dt, inv_dt):
    """One step of a coil on its amplifier's current loop; returns current and voltage.

    The loop is analog (far faster than the 10 us step for a shorted coil), so it is solved
    implicitly, with the flux ``psi = L i`` carried over (``L di/dt + i dL/dt = v - R i``):
    stable for any L, R and loop gain, where an explicit step would ring for a small L. ``g``
    is the share of the coil's conductance left (an open circuit: resistance ``R / g``, taken
    as ``g`` times both sides so that ``g = 0`` is exact). The amplifier is unipolar: its
    freewheeling diode stops the current at zero. ``L = A / gap`` at the step's end.

    Written for a short dependency chain (the compiled loop is latency-bound): the two
    denominators come from the gap alone, and a clipped voltage corrects the unclipped
    solution ``i_lin`` instead of solving again.
    """
    den = g * A + dt * R * gap  # (g L + dt R) gap
    inv_lin, inv_clip = gap / (den + dt * g * kc * gap), gap / den
    i_lin = g * (psi + dt * (kc * (i_ref - w_i) + w_v)) * inv_lin
    v_lin = kc * (i_ref - i_lin - w_i)
    v = _clip(v_lin, -vmax, vmax)
    i = i_lin + g * dt * (v - v_lin) * inv_clip  # = g (psi + dt (v + w_v)) / (g L + dt R)
    blocked = i < 0.0
    v = v - blocked * (v + w_v + psi * inv_dt)
    return np.maximum(i, 0.0), v


@register_jitable(inline="always")  # inlined in numba IR: no call per sample
def plant_sample(s, f, w, r, P: np.ndarray):
    """One plant sample: returns the next state and the measured signals, both tuples.

    ``s``: the ``N_STATE`` state variables; ``f``: mode and magnitude of each component in turn
    ``(m_sensor, f_sensor, m_pa1, f_pa1, ...)``; ``w``: the noise of each signal (scaled);
    ``r``: the reference. Each item is a scalar (one copy, compiled: the state stays in
    registers, not in an array in memory) or a batch array (numpy).
    Measured ``x_m`` is the sensor at the step's start, the controller's input; ``u``, ``v``
    hold over the step; ``i`` is at its end.
    """
    x, vel, i1, i2, integ0, dfilt, xm_prev, u_applied, u_pending, phase, sample, lifted, touchdown = s
    # Faults: one mode per component at a time, so each parameter reads its own mode.
    ms, fs, mp1, fp1, mp2, fp2, ma1, fa1, ma2, fa2 = f
    # The transducer sees x + z and its offset takes z off again: g (x + z) - z, written so
    # that a healthy sensor (g = 1, folded in the compiled healthy loop) costs nothing.
    g = (1.0 - (ms == MALFUNCTION) * fs) * (1.0 + (ms == GAIN) * (fs - 1.0))
    x_m = g * x + (g - 1.0) * P[P_SENSOR_ZERO]
    x_m = x_m + (ms == BIAS) * fs + w[0]

    # Controller: every ctrl_every steps it applies the output computed one sample before
    # and computes the next from this measurement (one controller sample of delay).
    tick = phase == 0.0
    phase = phase + 1.0 - (phase + 1.0 >= P[P_CTRL_EVERY]) * P[P_CTRL_EVERY]
    u_app = u_applied + tick * (u_pending - u_applied)
    e = r - x_m
    d_new = P[P_D_POLE] * dfilt - (1.0 - P[P_D_POLE]) * P[P_KD_TC] * (x_m - xm_prev)
    integ = integ0 + P[P_KI_TC] * e
    u_raw = P[P_KP] * e + integ + d_new
    u_new = _clip(u_raw, -P[P_U_MAX], P[P_U_MAX])
    windup = (u_raw != u_new) & (e * u_raw > 0.0)  # anti-windup: hold the integral at the rail
    integ = _clip(integ - windup * P[P_KI_TC] * e, -P[P_U_MAX], P[P_U_MAX])
    integ = integ0 + tick * (integ - integ0)
    dfilt = dfilt + tick * (d_new - dfilt)
    xm_prev = xm_prev + tick * (x_m - xm_prev)
    u_pending = u_pending + tick * (u_new - u_pending)
    u1 = P[P_U0] + u_app + w[1]  # the amplifiers receive (and we measure) the noisy command
    u2 = P[P_U0] - u_app + w[2]

    # Rotor: magnets pull up (coil 1, gap s0 - x) and down (coil 2), gravity, backup bearing.
    n1 = 1.0 - (ma1 == SHORT) * fa1  # a short of a fraction f of the turns leaves 1 - f
    n2 = 1.0 - (ma2 == SHORT) * fa2
    ks1, ks2 = n1 * n1, n2 * n2  # k_m and L go with the turns squared, R with the turns
    g_min = 0.05 * P[P_GAP]  # no real state comes near; keeps any input finite
    ig1, ig2 = 1.0 / np.maximum(P[P_GAP] - x, g_min), 1.0 / np.maximum(P[P_GAP] + x, g_min)
    pen_lo, pen_hi = np.maximum(-P[P_CLEARANCE] - x, 0.0), np.maximum(x - P[P_CLEARANCE], 0.0)
    f_bb = (pen_lo > 0.0) * np.maximum(P[P_K_CONTACT] * pen_lo - P[P_D_CONTACT] * vel, 0.0)
    f_bb = f_bb + (pen_hi > 0.0) * np.minimum(-P[P_K_CONTACT] * pen_hi - P[P_D_CONTACT] * vel, 0.0)
    force = P[P_K_M] * (ks1 * i1 * i1 * ig1 * ig1 - ks2 * i2 * i2 * ig2 * ig2) + f_bb
    vel = vel + P[P_DT] * (force * P[P_INV_MASS] - P[P_GRAVITY])
    x_new = x + P[P_DT] * vel

    # Coils on their amplifiers.
    ref1 = _clip(P[P_K_PA] * (1.0 + (mp1 == GAIN) * (fp1 - 1.0)) * u1 + (mp1 == BIAS) * fp1, 0.0, P[P_I_SAT])
    ref2 = _clip(P[P_K_PA] * (1.0 + (mp2 == GAIN) * (fp2 - 1.0)) * u2 + (mp2 == BIAS) * fp2, 0.0, P[P_I_SAT])
    out1, out2 = 1.0 - (mp1 == FAILURE) * fp1, 1.0 - (mp2 == FAILURE) * fp2
    R1, R2 = P[P_RESISTANCE] * n1, P[P_RESISTANCE] * n2
    c1, c2 = 1.0 - (ma1 == OPEN) * fa1, 1.0 - (ma2 == OPEN) * fa2
    # L before and after the rotor's move, both with this sample's faults: a fault's onset
    # keeps the current continuous (the shorted turns' own currents are not modelled).
    L1_old, L2_old = ks1 * P[P_L_COEF] * ig1, ks2 * P[P_L_COEF] * ig2
    gap1, gap2 = np.maximum(P[P_GAP] - x_new, g_min), np.maximum(P[P_GAP] + x_new, g_min)
    dt, inv_dt, kc, vb = P[P_DT], P[P_INV_DT], P[P_K_C], P[P_V_BUS]
    # The output-voltage noise comes from the output stage (a failed one drives none of it).
    A1, A2 = ks1 * P[P_L_COEF], ks2 * P[P_L_COEF]
    i1, v1 = _coil(L1_old * i1, A1, gap1, R1, c1, ref1, out1 * kc, out1 * vb, w[3], out1 * w[5], dt, inv_dt)
    i2, v2 = _coil(L2_old * i2, A2, gap2, R2, c2, ref2, out2 * kc, out2 * vb, w[4], out2 * w[6], dt, inv_dt)

    # Lift-off, then the first touchdown on either backup bearing after it.
    contact = (pen_lo > 0.0) | (pen_hi > 0.0)
    first = (lifted > 0.0) & contact & (touchdown < 0.0)
    touchdown = touchdown + first * (sample - touchdown)
    lifted = np.maximum(lifted, 1.0 * (x > -P[P_CLEARANCE] + P[P_LIFT_MARGIN]))
    state = (x_new, vel, i1, i2, integ, dfilt, xm_prev, u_app, u_pending, phase, sample + 1.0, lifted, touchdown)
    # The current and voltage sensors add their noise to what the loop saw; r: measurement only.
    return state, (x_m, u1, u2, i1 + w[3], i2 + w[4], v1 + w[5], v2 + w[6], r + w[7])


def simulate_numpy(
    state, r, modes, values, noise: NormalStreams, P: np.ndarray, sick=None
) -> tuple[np.ndarray, np.ndarray]:
    """A block of samples, the batch vectorised in numpy (the reference backend; ``sick`` unused)."""
    batch, n = r.shape
    w = normals_numpy(noise.counters, noise.sigma, n)
    s = tuple(np.ascontiguousarray(state.T))
    out = np.empty((batch, n, len(SIGNALS)), np.float32)
    for j in range(n):
        f = tuple(a for c in range(N_COMPONENTS) for a in (modes[:, j, c], values[:, j, c]))
        s, y = plant_sample(s, f, tuple(w[:, j].T), r[:, j], P)
        out[:, j] = np.stack(y, axis=1)
    return np.stack(s, axis=1), out


# Fast-math without the approximate functions and reassociation, so rounding stays close to
# numpy's: nnan/ninf let min/max compile to single instructions.
_FASTMATH = {"nnan", "ninf", "nsz", "arcp", "contract"}
_HEALTHY = (0, 0.0, 0, 0.0, 0, 0.0, 0, 0.0, 0, 0.0)

if numba is not None:

    @register_jitable
    def _fast(c, sigma):
        """A draw's fast path; a noise-free signal's stream holds (and never needs the slow one)."""
        if sigma > 0.0:
            return normal_fast(c)
        return 0.0, c, True

    @register_jitable
    def _slow(x, c_old, c, ok, sigma):
        """The scaled draw, by the full ziggurat from the old counter where the fast path failed."""
        if not ok:
            x, c = normal(c_old)
        return sigma * x, c

    @register_jitable(inline="always")
    def _noise(c, sg):
        """One sample's noise of the 8 signals from their counters ``c`` (tuples: registers).

        The fast paths of all 8 first, then one branch (taken 94% of samples): the draws do
        not serialise behind 8 loops.
        """
        x0, d0, k0 = _fast(c[0], sg[0])
        x1, d1, k1 = _fast(c[1], sg[1])
        x2, d2, k2 = _fast(c[2], sg[2])
        x3, d3, k3 = _fast(c[3], sg[3])
        x4, d4, k4 = _fast(c[4], sg[4])
        x5, d5, k5 = _fast(c[5], sg[5])
        x6, d6, k6 = _fast(c[6], sg[6])
        x7, d7, k7 = _fast(c[7], sg[7])
        if k0 & k1 & k2 & k3 & k4 & k5 & k6 & k7:
            w = (sg[0] * x0, sg[1] * x1, sg[2] * x2, sg[3] * x3, sg[4] * x4, sg[5] * x5, sg[6] * x6, sg[7] * x7)
            return w, (d0, d1, d2, d3, d4, d5, d6, d7)
        w0, d0 = _slow(x0, c[0], d0, k0, sg[0])
        w1, d1 = _slow(x1, c[1], d1, k1, sg[1])
        w2, d2 = _slow(x2, c[2], d2, k2, sg[2])
        w3, d3 = _slow(x3, c[3], d3, k3, sg[3])
        w4, d4 = _slow(x4, c[4], d4, k4, sg[4])
        w5, d5 = _slow(x5, c[5], d5, k5, sg[5])
        w6, d6 = _slow(x6, c[6], d6, k6, sg[6])
        w7, d7 = _slow(x7, c[7], d7, k7, sg[7])
        return (w0, w1, w2, w3, w4, w5, w6, w7), (d0, d1, d2, d3, d4, d5, d6, d7)

    @register_jitable(inline="always")
    def _row8(a):
        return (a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7])

    # error_model="numpy": no ZeroDivisionError check per division.
    # The noise is drawn in the sample loop with the counters in registers: the draws overlap
    # the plant's latency-bound chain (rather than drawing them apart into a buffer first, or
    # keeping the counters in memory).
    @numba.njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
    def _copy_healthy(sb, rb, ob, cb, sg, eb, P):  # pragma: no cover (compiled)
        """One copy's block without faults (the fault terms fold away), into ``ob``, ``cb``, ``eb``."""
        c = _row8(cb)
        s = (sb[0], sb[1], sb[2], sb[3], sb[4], sb[5], sb[6], sb[7], sb[8], sb[9], sb[10], sb[11], sb[12])
        for j in range(len(rb)):
            w, c = _noise(c, sg)
            s, y = plant_sample(s, _HEALTHY, w, rb[j], P)
            ob[j, 0], ob[j, 1], ob[j, 2], ob[j, 3], ob[j, 4], ob[j, 5], ob[j, 6], ob[j, 7] = y
        for k in range(8):
            cb[k] = c[k]
        for k in range(N_STATE):
            eb[k] = s[k]

    @numba.njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
    def _copy_faulty(sb, rb, mb, vb, ob, cb, sg, eb, P):  # pragma: no cover (compiled)
        """One copy's block with its faults' modes ``mb`` and magnitudes ``vb``."""
        c = _row8(cb)
        s = (sb[0], sb[1], sb[2], sb[3], sb[4], sb[5], sb[6], sb[7], sb[8], sb[9], sb[10], sb[11], sb[12])
        for j in range(len(rb)):
            w, c = _noise(c, sg)
            f = (mb[j, 0], vb[j, 0], mb[j, 1], vb[j, 1], mb[j, 2], vb[j, 2], mb[j, 3], vb[j, 3], mb[j, 4], vb[j, 4])
            s, y = plant_sample(s, f, w, rb[j], P)
            ob[j, 0], ob[j, 1], ob[j, 2], ob[j, 3], ob[j, 4], ob[j, 5], ob[j, 6], ob[j, 7] = y
        for k in range(8):
            cb[k] = c[k]
        for k in range(N_STATE):
            eb[k] = s[k]

    # Tiles of TILE copies stepped side by side, the lanes innermost, so that LLVM vectorises the
    # plant across copies (AVX2/AVX-512). What that takes: one local buffer for the tile, of a
    # constant shape (LLVM then proves its rows apart, where separate arrays could alias); the step
    # constants as a tuple (no loads that the stores might overwrite); a run-time lane count (a
    # constant one gets the loop fully unrolled, and numba leaves the SLP vectoriser off); no array
    # passed to a function inside the lane loop (its reference counting stops the vectoriser). The
    # noise is stored unscaled and scaled in the plant's loop as in the per-copy loop: the same
    # operations, so the two give the same bits (tested).
    TILE = 32
    _W, _Y, _R, _F = N_STATE, N_STATE + 8, N_STATE + 16, N_STATE + 17  # rows: noise, outputs, r, faults
    _ROWS = _F + 2 * N_COMPONENTS

    @register_jitable
    def _tile_noise(buf, cb, ok, sg, T):
        """The tile's unscaled draws: the branch-free fast path across the lanes (vectorised),
        then the full ziggurat where it failed, from the counter before the draw."""
        for k in range(8):
            if sg[k] > 0.0:
                bad = 0
                for t in range(T):
                    buf[_W + k, t], cb[k, t], ok[t] = normal_fast(cb[k, t])
                    bad += not ok[t]
                if bad:
                    for t in range(T):
                        if not ok[t]:
                            buf[_W + k, t], cb[k, t] = normal(cb[k, t] - GAMMA)
            else:
                for t in range(T):
                    buf[_W + k, t] = 0.0

    @numba.njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
    def _tile(idx, faulty, state, r, modes, values, out, ctr, sigma, end, P):  # pragma: no cover (compiled)
        """The block of the TILE copies ``idx``, all healthy in it or all ``faulty`` (literal)."""
        numba.literally(faulty)  # one version of each kind: the other's loop folds away
        T, Pt, sg = len(idx), (P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8], P[9], P[10], P[11], P[12],
            P[13], P[14], P[15], P[16], P[17], P[18], P[19], P[20], P[21], P[22], P[23], P[24]), _row8(sigma)  # fmt: skip
        buf, cb, ok = np.zeros((_ROWS, TILE)), np.empty((8, TILE), np.uint64), np.empty(TILE, np.bool_)
        for t in range(T):  # element by element: a slice per copy and sample costs a view
            for k in range(N_STATE):
                buf[k, t] = state[idx[t], k]
            for k in range(8):
                cb[k, t] = ctr[idx[t], k]
        for j in range(r.shape[1]):
            for t in range(T):
                buf[_R, t] = r[idx[t], j]
                for c in range(N_COMPONENTS if faulty else 0):
                    buf[_F + 2 * c, t], buf[_F + 2 * c + 1, t] = modes[idx[t], j, c], values[idx[t], j, c]
            _tile_noise(buf, cb, ok, sigma, T)
            for t in range(T):  # the loop LLVM vectorises: the buffer and scalars only
                s = (buf[0, t], buf[1, t], buf[2, t], buf[3, t], buf[4, t], buf[5, t], buf[6, t], buf[7, t],
                     buf[8, t], buf[9, t], buf[10, t], buf[11, t], buf[12, t])  # fmt: skip
                w = (sg[0] * buf[_W, t], sg[1] * buf[_W + 1, t], sg[2] * buf[_W + 2, t], sg[3] * buf[_W + 3, t],
                     sg[4] * buf[_W + 4, t], sg[5] * buf[_W + 5, t], sg[6] * buf[_W + 6, t], sg[7] * buf[_W + 7, t])  # fmt: skip
                f = _HEALTHY
                if faulty:
                    f = (buf[_F, t], buf[_F + 1, t], buf[_F + 2, t], buf[_F + 3, t], buf[_F + 4, t],
                         buf[_F + 5, t], buf[_F + 6, t], buf[_F + 7, t], buf[_F + 8, t], buf[_F + 9, t])  # fmt: skip
                s, y = plant_sample(s, f, w, buf[_R, t], Pt)
                (buf[0, t], buf[1, t], buf[2, t], buf[3, t], buf[4, t], buf[5, t], buf[6, t], buf[7, t], buf[8, t],
                 buf[9, t], buf[10, t], buf[11, t], buf[12, t]) = s  # fmt: skip
                (buf[_Y, t], buf[_Y + 1, t], buf[_Y + 2, t], buf[_Y + 3, t], buf[_Y + 4, t], buf[_Y + 5, t],
                 buf[_Y + 6, t], buf[_Y + 7, t]) = y  # fmt: skip
            for t in range(T):
                for k in range(8):
                    out[idx[t], j, k] = buf[_Y + k, t]
        for t in range(T):
            for k in range(N_STATE):
                end[idx[t], k] = buf[k, t]
            for k in range(8):
                ctr[idx[t], k] = cb[k, t]

    # One compiled function per kind of copy: each loop gets its own registers (rather than
    # both loops sharing one function's). The copies of a kind go in full tiles; the
    # rest (fewer than a tile) one at a time. Each copy gets the same bits either way.
    @numba.njit(cache=True, error_model="numpy")
    def _simulate_jit(state, r, modes, values, ctr, sigma, P, sick):  # pragma: no cover (compiled)
        batch, n = r.shape
        out = np.empty((batch, n, 8), np.float32)  # the observation's dtype: no cast after
        end = np.empty_like(state)
        sg = _row8(sigma)
        if sick is None:  # numba prunes the branch it is not compiled for
            sick = np.empty(batch, np.bool_)
            for b in range(batch):
                sick[b] = modes[b].any()
        healthy, faulty = np.flatnonzero(~sick), np.flatnonzero(sick)
        h_full, f_full = len(healthy) - len(healthy) % TILE, len(faulty) - len(faulty) % TILE
        for b0 in range(0, h_full, TILE):
            _tile(healthy[b0 : b0 + TILE], False, state, r, modes, values, out, ctr, sigma, end, P)
        for b0 in range(0, f_full, TILE):
            _tile(faulty[b0 : b0 + TILE], True, state, r, modes, values, out, ctr, sigma, end, P)
        for b in healthy[h_full:]:
            _copy_healthy(state[b], r[b], out[b], ctr[b], sg, end[b], P)
        for b in faulty[f_full:]:
            _copy_faulty(state[b], r[b], modes[b], values[b], out[b], ctr[b], sg, end[b], P)
        return end, out


def simulate_numba(
    state, r, modes, values, noise: NormalStreams, P: np.ndarray, sick: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """A block of samples, the copies stepped in a compiled loop, in tiles (the fast backend).

    A copy with a healthy block runs a loop without the fault terms; noise is drawn in the loop.
    ``sick``: which copies have a fault on in the block (``None``: read from ``modes``).
    """
    if numba is None:  # pragma: no cover
        raise ValueError("backend 'numba' needs numba installed (pip install numba); or use backend='numpy'")
    # Any layout works (numba compiles one loop per layout); no copies to contiguous arrays.
    # The env passes ``sick``: the modes of healthy copies stay unread.
    return _simulate_jit(state, r, modes, values, noise.counters, noise.sigma, P, sick)


BACKENDS = {"numba": simulate_numba, "numpy": simulate_numpy}
