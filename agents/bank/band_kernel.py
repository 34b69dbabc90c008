"""The size-band decisions' per-sample recursion, compiled (steps 3-5 of :mod:`agents.bank.bands`).

Every sample's fits read moving sums over the last ``window``, ``memory`` and ``short_memory``
samples; here each sum is carried from one sample to the next in a ring buffer (the sample
leaving the window subtracted, the new one added), and recomputed from its ring once per turn
so that rounding cannot build up over a long episode. A sample's result therefore depends on
the samples before it alone, not on how an episode is cut into blocks: ``predict`` a decision
at a time and ``predict_episode`` over the whole episode give the same numbers, bit for bit.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from agents.common.ramps import RISES


class BandState:
    """The ring buffers and running sums of one episode's decisions, ``U`` units of at most
    ``F`` fault models, ``F_joint`` of them in the joint fit; ``t`` samples seen."""

    def __init__(
        self,
        U: int,
        F: int,
        window: int,
        memory: int,
        short_memory: int,
        F_joint: int | None = None,
        ramps: bool = False,
    ):
        Fj = F if F_joint is None else F_joint
        self.t = np.zeros(1, np.int64)
        self.lengths = np.array([window, memory, short_memory], np.int64)
        # Energy rings (length, U) of |e|^2 over the short window and over the memory.
        self.ring_E, self.sum_E = np.zeros((window, U)), np.zeros(U)
        self.ring_El, self.sum_El = np.zeros((memory, U)), np.zeros(U)
        # Per fit memory (long, short): the active samples' e.d, d.d, |e|^2 and count.
        self.ring_long = np.zeros((memory, U, 2 * F + 2))
        self.ring_short = np.zeros((short_memory, U, 2 * F + 2))
        self.sums = np.zeros((2, U, 2 * F + 2))  # the two rings' running sums
        # The joint fit's cross products d_f . d_g over the long memory.
        self.ring_gram, self.sum_gram = np.zeros((memory, U, Fj, Fj)), np.zeros((U, Fj, Fj))
        # Where each unit's run of active samples began (-1: none), and over its first samples k
        # (those where the longest ramp is below 1) the cumulative sums of e.d, (k + 1) e.d, d.d
        # and (k + 1)^2 d.d that the ramps' fits read.
        self.run_from = np.full(U, -1, np.int64)
        # The mode each unit named at the last sample of its run of active ones (-1: none).
        self.named = np.full(U, -1, np.int64)
        # The last sample at which some mode explained each unit's memory, even roughly (-1: none;
        # restarts).
        self.explained_at = np.full(U, -1, np.int64)
        self.ramp_sums = np.zeros((U, F, int(np.ceil(RISES.max())) - 1 if ramps else 0, 4))


#: The joint fit's ridge, a share of each signature's own energy. Signatures alike to a part in a
#: million or more (a sensor's gain and its partial loss of signal are one physics) leave the fit
#: singular but for it: a smaller ridge let their joint sizes, and the bands made of them, swing
#: with the last digits of the sums; a larger one blurs signatures the fit is there to tell apart
#: (an amplifier's failure from its gain).
JOINT_RIDGE = 1e-6

#: The long window marks a sample active only while the short window holds at least this share of
#: the memory's mean energy: a persistent residual (a settled sensor bias) fills both alike, while a
#: fault that has ended leaves its energy in the older samples alone, and the memory's fits would
#: go on naming it (or another mode that explains its samples) for a whole memory after its end.
PAST_SHARE = 0.1

#: A ramp's size is tested against the ramp band only where the ramp fits the memory better than
#: the constant size by this many noise variances (a likelihood ratio; chi-squared with one degree
#: of freedom at 0.1%): the best of many ramps fits a healthy unit's transient mismatch a little
#: better by chance, and its size strays further than the constant one.
RAMP_EVIDENCE = 10.83

#: What :func:`band_fits` writes per sample besides ``active``, ``worst`` and ``raw_labels``:
#: ``(n, U)`` arrays, then ``(n, U, F)`` ones.
PER_UNIT = ("E", "E_long", "ee", "n", "ee_short", "n_short", "evidence")
PER_MODE = ("a", "se", "J", "J_ramp", "a_ramp", "se_ramp", "a_short", "se_short", "J_short", "a_joint", "se_joint")


def band_fits(
    r: np.ndarray,
    models: np.ndarray,
    n_models: np.ndarray,
    n_joint: np.ndarray,
    size_range: np.ndarray,
    scale: np.ndarray,
    cal: Any,
    s: Any,
    state: BandState,
    short_explained: float,
    mode_of: np.ndarray,
    every: bool = True,
) -> dict[str, np.ndarray]:
    """Steps 3-5 over the next samples of denoised residuals ``r (M, n, O)`` (noise units):
    ``models (U, F + 1)`` each unit's model indices (healthy first, -1 padding), ``n_models (U,)``,
    ``n_joint (U,)`` how many of its first models the joint fit takes (healthy included),
    ``size_range (U, F, 2)`` the sizes each mode can have, ``scale (n, U)`` the episode's noise scale per sample, ``cal`` a
    :class:`~agents.bank.bands.BandCalibration`, ``s`` the :class:`~agents.bank.bands.BandSettings`.
    Returns per sample the arrays named in :data:`PER_UNIT` and :data:`PER_MODE` and, per unit,
    ``active``, ``worst`` (the output that strays most) and ``raw_labels``, the labels before
    explain-away and hold (0 healthy, ``1 +`` the model's place among the unit's fault models, or
    ``n_models`` for unknown); ``evidence`` is the active energy over its threshold; ``J_ramp``
    what each mode leaves over the long memory at its best ramp (:data:`~agents.common.ramps.RISES`, from the first sample
    of the unit's run of active samples; ``J`` where ``s.ramps`` is off): what the candidates are
    ranked by and tested against ``explained`` with; ``a_ramp``, ``se_ramp`` the best ramp's size
    and its error where the ramp has risen to it and fits clearly better than the constant size
    (else 0), tested against the ramp band besides the constant size against its band. The fits (``a``, ``se``, ``J``,
    ``ee``, ``n`` and the short and joint ones) are made only where a unit is active from the
    warm-up's end on, the only samples a label or a band reads them at; they are 0 elsewhere.
    With ``every`` off, the fits of :data:`PER_UNIT` (but ``evidence``) and :data:`PER_MODE` are
    the last sample's alone, ``(1, U)`` and ``(1, U, F)``: what the labels of an episode need
    (a whole episode's are tens of MB, written and never read)."""
    U, F = size_range.shape[:2]
    n = r.shape[1]
    rows = n if every else min(n, 1)
    out = {k: np.zeros((n if k == "evidence" else rows, U)) for k in PER_UNIT}
    out |= {k: np.zeros((rows, U, F)) for k in PER_MODE}
    labels, worst = np.zeros((n, U), np.int64), np.zeros((n, U), np.int64)
    active = np.zeros((n, U), np.bool_)
    _band_fits(
        r, models, n_models, n_joint, size_range, scale,
        cal.envelope, cal.spread_envelope, cal.envelope_long, cal.band, cal.band_short, cal.band_joint, cal.band_ramp,
        s.margin, s.z, s.band_margin, s.explained, short_explained, s.unknown_margin, JOINT_RIDGE,
        s.joint, s.active_long, min(s.warmup, s.noise_from), s.warmup, s.memory, RISES if s.ramps else RISES[:0],
        state.t, state.lengths, state.ring_E, state.sum_E, state.ring_El, state.sum_El,
        state.ring_long, state.ring_short, state.sums, state.ring_gram, state.sum_gram,
        state.run_from, state.ramp_sums, mode_of, s.keep, state.named, s.restart, state.explained_at,
        out["E"], out["E_long"], active, worst, out["ee"], out["n"], out["ee_short"], out["n_short"],
        out["a"], out["se"], out["J"], out["J_ramp"], out["a_ramp"], out["se_ramp"], out["a_short"], out["se_short"], out["J_short"],
        out["a_joint"], out["se_joint"], labels, out["evidence"],
    )  # fmt: skip
    out |= {"active": active, "worst": worst, "raw_labels": labels}
    return out


@numba.njit(cache=True)
def _resum(ring, total):  # pragma: no cover (compiled)
    """``total`` afresh as the sum of the ``ring``'s rows."""
    total[:] = 0.0
    for i in range(ring.shape[0]):
        total += ring[i]


@numba.njit(cache=True)
def _ramp_left(J, m_ee, S_ed, S_dd, L, age, prefix, rises, fits, sc, share, fit):  # pragma: no cover (compiled)
    """What a mode leaves over the memory at its best ramp (at most ``J``, its constant size's):
    a sample ``k`` samples into the run weighs ``e.d`` by ``w = min(1, (k + 1) / rise)`` and ``d.d``
    by ``w^2``; the memory's sums ``S_ed``, ``S_dd`` take w = 1 everywhere, less what the ramp's
    samples still in the memory (``k`` from ``age - L + 1`` on) lack, from the run's ``prefix`` sums.
    ``fit`` gets that ramp's full size and its error where the ramp has reached it by the newest
    sample and fits the memory better than the constant size by :data:`RAMP_EVIDENCE` noise
    variances; else 0, 0."""
    fit[0], fit[1] = 0.0, 0.0
    P = prefix.shape[0]
    first = max(age - L + 1, 0)  # the oldest of the run's samples the memory holds
    if not fits or first >= P:  # (past every ramp: each fits as the constant size)
        return J
    # The best ramp picked by what it leaves rounded to a billionth of the memory's energy, the
    # shorter on a tie: ramps of neighbouring rises tie as a fault's ramp passes between them, and
    # which one is picked decides whether it has risen yet.
    J_constant, best_key, best_J, best_ed, best_dd, best_rise = J, np.inf, J, 0.0, 0.0, 0.0
    unit = 1e9 / max(m_ee, 1e-12)
    for r in range(len(rises)):
        last = min(age, int(np.ceil(rises[r])) - 2, P - 1)  # the last with w < 1
        if last < first:
            continue
        R = rises[r]
        c0, c1, d0, d2 = prefix[last, 0], prefix[last, 1], prefix[last, 2], prefix[last, 3]
        if first > 0:
            c0, c1 = c0 - prefix[first - 1, 0], c1 - prefix[first - 1, 1]
            d0, d2 = d0 - prefix[first - 1, 2], d2 - prefix[first - 1, 3]
        ed = (S_ed - c0 + c1 / R) / L
        dd = (S_dd - d0 + d2 / (R * R)) / L
        if dd > 1e-12:
            Jr = max(m_ee - ed * ed / dd, 0.0)
            J = min(J, Jr)
            key = np.rint(Jr * unit)
            if key < best_key:
                best_key, best_J, best_ed, best_dd, best_rise = key, Jr, ed, dd, R
    if best_J < J_constant and age + 1.0 >= best_rise and (J_constant - best_J) * L > RAMP_EVIDENCE * sc:
        fit[0], fit[1] = best_ed / best_dd, np.sqrt(max(best_J, sc) / (share * L * best_dd))
    return J


@numba.njit(cache=True)
def _restart(
    u, t, pm, Lm, Ls, F, nf, ring_long, sums, ring_gram, sum_gram, run_from, ramp_sums
):  # pragma: no cover (compiled)
    """Unit ``u``'s long memory from its last ``Ls`` samples on, at sample ``t`` (ring slot
    ``pm``): the older samples' rows dropped and the sums taken afresh; its run of active samples
    from the oldest active one left, with the ramps' sums over the run rebuilt from the rows."""
    for j in range(Lm):
        if (pm - j) % Lm >= Ls:
            ring_long[j, u, :] = 0.0
            ring_gram[j, u, :, :] = 0.0
    sums[0, u, :] = 0.0
    sum_gram[u, :, :] = 0.0
    for j in range(Lm):
        sums[0, u, :] += ring_long[j, u, :]
        sum_gram[u, :, :] += ring_gram[j, u, :, :]
    P = ramp_sums.shape[2]
    if P == 0:  # (the run is the ramps')
        return
    run_from[u] = -1
    for back in range(Ls - 1, -1, -1):
        if ring_long[(pm - back) % Lm, u, 2 * F + 1] == 1.0:
            run_from[u] = t - back
            break
    if run_from[u] < 0:
        return
    for k in range(min(t - run_from[u] + 1, P)):
        _ramp_step(ramp_sums, u, k, nf, F, ring_long[(run_from[u] + k) % Lm, u])


@numba.njit(cache=True)
def _beyond(a, se, band, lo, hi, z, band_margin):  # pragma: no cover (compiled)
    """Whether a fitted size ``a`` (error ``se``) lies beyond its healthy ``band`` (times
    ``band_margin``) by ``z`` errors, within the mode's range ``lo``-``hi``."""
    return abs(a) - z * se > band_margin * band and lo <= a <= hi


@numba.njit(cache=True)
def _short_candidate(a, se, left, band, lo, hi, z, band_margin, short_explained):  # pragma: no cover (compiled)
    """Whether a fit over a short memory names its mode: a size beyond the short band (see
    :func:`_beyond`), leaving at most ``short_explained``."""
    return _beyond(a, se, band, lo, hi, z, band_margin) and left <= short_explained


@numba.njit(cache=True)
def _apart(a, se, b, se_b, z):  # pragma: no cover (compiled)
    """Whether two fitted sizes differ by more than ``z`` errors of their difference."""
    return abs(a - b) > z * np.sqrt(se * se + se_b * se_b)


@numba.njit(cache=True)
def _change_point(  # pragma: no cover (compiled)
    u, pm, Lm, Ls, Lw, F, nf, ring_long, a, se, band_short, size_range, z, band_margin, sc, short_explained
):  # fmt: skip
    """The most samples back, within the short memory and from ``Lw`` on, from which one of unit
    ``u``'s fault models explains every sample since (as the short memory's candidates do: at a
    size beyond its short band by ``z`` errors, leaving at most ``short_explained`` of their
    energy) at a size ``z`` errors from the long memory's fit ``a``, ``se`` of it: where a fault
    began after an older residual (a healthy unit's own offset, the last on-phase of an
    intermittent fault), its onset; 0 where there is none."""
    S = np.zeros(2 * F + 2)
    found = 0
    for k in range(1, Ls + 1):
        slot = (pm - k + 1) % Lm
        for j in range(2 * F + 2):
            S[j] += ring_long[slot, u, j]
        n = S[2 * F + 1]
        if k < Lw or n < Lw:
            continue
        for f in range(nf):
            dd = max(S[F + f], 1e-12)
            ak = S[f] / dd
            J = max(S[2 * F] - S[f] * S[f] / dd, 0.0)
            sek = np.sqrt(max(J, sc * k) / (n * dd))
            lo, hi, left = size_range[u, f, 0], size_range[u, f, 1], J / max(S[2 * F], 1e-12)
            if _short_candidate(ak, sek, left, band_short[u, f], lo, hi, z, band_margin, short_explained) and _apart(
                ak, sek, a[f], se[f], z
            ):
                found = k
                break
    return found


@numba.njit(cache=True)
def _ramp_step(ramp_sums, u, k, nf, F, row):  # pragma: no cover (compiled)
    """The ramps' sums of unit ``u`` over its run's first ``k + 1`` samples, from those over ``k``
    and the sample's products ``row`` (``e.d`` and ``d.d`` per fault model)."""
    for f in range(nf):
        ed, dd = row[f], row[F + f]
        for j in range(4):
            ramp_sums[u, f, k, j] = ramp_sums[u, f, k - 1, j] if k > 0 else 0.0
        ramp_sums[u, f, k, 0] += ed
        ramp_sums[u, f, k, 1] += (k + 1.0) * ed
        ramp_sums[u, f, k, 2] += dd
        ramp_sums[u, f, k, 3] += (k + 1.0) * (k + 1.0) * dd


@numba.njit(cache=True)
def _octaves(a):  # pragma: no cover (compiled)
    """How far a fitted size ``a`` is from its model's trained size, in octaves, for ties: a fit of
    the other sign (beyond the neutral value from where it was trained) is near none; rounded, as
    numpy's and numba's log2 differ in the last bit."""
    return np.rint(abs(np.log2(a)) * 1e9) / 1e9 if a > 0 else np.inf


@numba.njit(cache=True)
def _inv_small(G, F, inv):  # pragma: no cover (compiled)
    """Inverse of the symmetric positive definite ``G (F, F)`` into ``inv``: the adjugate up to
    3 x 3 (a distributed unit's modes), else LAPACK."""
    if F == 1:
        inv[0, 0] = 1.0 / G[0, 0]
    elif F == 2:
        a, b, d = G[0, 0], G[0, 1], G[1, 1]
        det = a * d - b * b
        inv[0, 0], inv[0, 1], inv[1, 0], inv[1, 1] = d / det, -b / det, -b / det, a / det
    elif F == 3:
        a, b, c = G[0, 0], G[0, 1], G[0, 2]
        d, e, f = G[1, 1], G[1, 2], G[2, 2]
        c0, c1, c2 = d * f - e * e, c * e - b * f, b * e - c * d
        c3, c4, c5 = a * f - c * c, b * c - a * e, a * d - b * b
        det = a * c0 + b * c1 + c * c2
        inv[0, 0], inv[0, 1], inv[0, 2] = c0 / det, c1 / det, c2 / det
        inv[1, 0], inv[1, 1], inv[1, 2] = c1 / det, c3 / det, c4 / det
        inv[2, 0], inv[2, 1], inv[2, 2] = c2 / det, c4 / det, c5 / det
    else:
        inv[:, :] = np.linalg.inv(G)


@numba.njit(cache=True)
def _band_fits(  # pragma: no cover (compiled)
    r, models, n_models, n_joint, size_range, scale,
    envelope, spread_envelope, envelope_long, band, band_short, band_joint, band_ramp,
    margin, z, band_margin, explained, short_explained, unknown_margin, ridge,
    joint, active_long, fit_from, warmup, memory, rises,
    t0, lengths, ring_E, sum_E, ring_El, sum_El, ring_long, ring_short, sums, ring_gram, sum_gram,
    run_from, ramp_sums, mode_of, keep, named, restart, explained_at,
    E_out, El_out, active_out, worst_out, ee_out, n_out, ee_s_out, n_s_out,
    a_out, se_out, J_out, Jr_out, ar_out, ser_out, a_s_out, se_s_out, J_s_out, aj_out, sej_out, labels_out, evidence_out,
):  # fmt: skip
    U, F = size_range.shape[:2]
    Fj = sum_gram.shape[1]  # the joint fit's size: the most models of default size a unit has
    n, n_o = r.shape[1], r.shape[2]
    Lw, Lm, Ls = lengths[0], lengths[1], lengths[2]
    e = np.zeros(n_o)
    D = np.zeros((F, n_o))
    row = np.zeros(2 * F + 2)
    gram = np.zeros((Fj, Fj))
    G = np.zeros((Fj, Fj))
    inv = np.zeros((Fj, Fj))
    R, P = len(rises), ramp_sums.shape[2]
    cand = np.zeros(F)
    ramp_fit = np.zeros(2)
    reuse = a_out.shape[0] < n  # the fits of the last sample alone: one row, written over
    written = np.zeros(U, np.bool_)  # whether that row holds a unit's fits (a sample with none: 0)
    dirty = False  # whether row and gram hold an active sample's products
    for i in range(n):
        t = t0[0] + i
        pw, pm, ps = t % Lw, t % Lm, t % Ls
        q = 0 if reuse else i  # the fits' row
        for u in range(U):
            base = models[u, 0]
            nf = n_models[u] - 1
            nj = min(n_joint[u] - 1, Fj)  # of them, the joint fit's
            ee = 0.0
            big, worst = -1.0, 0
            for o in range(n_o):
                e[o] = r[base, i, o]
                ee += e[o] * e[o]
                if abs(e[o]) > big:
                    big, worst = abs(e[o]), o
            worst_out[i, u] = worst
            # Step 3: the short window's energy and the memory's; active samples.
            sum_E[u] += ee - ring_E[pw, u]
            ring_E[pw, u] = ee
            sum_El[u] += ee - ring_El[pm, u]
            ring_El[pm, u] = ee
            E, El = sum_E[u] / Lw, sum_El[u] / Lm
            sc = scale[i, u]
            loud = E > margin * sc * envelope[u]
            if active_long:
                loud = loud or (El > margin * sc * envelope_long[u] and E >= PAST_SHARE * El)
            act = loud and t >= fit_from
            # Step 4: the products each fit sums, over the long and the short memory (an inactive
            # sample adds nothing: zeros).
            # (Element loops rather than slices here and below: a slice is a view, counted in and out.)
            # An inactive sample's products are 0: cleared only after an active one wrote them.
            if act or dirty:
                for k in range(2 * F + 2):
                    row[k] = 0.0
                for f in range(Fj):
                    for g in range(Fj):
                        gram[f, g] = 0.0
            dirty = act
            if act:
                for f in range(nf):
                    for o in range(n_o):
                        D[f, o] = e[o] - r[models[u, f + 1], i, o]
                for f in range(nf):
                    ed, dd = 0.0, 0.0
                    for o in range(n_o):
                        ed += D[f, o] * e[o]
                        dd += D[f, o] * D[f, o]
                    row[f], row[F + f] = ed, dd
                for f in range(nj):
                    for g in range(nj):
                        x = 0.0
                        for o in range(n_o):
                            x += D[f, o] * D[g, o]
                        gram[f, g] = x
                row[2 * F], row[2 * F + 1] = ee, 1.0
            if R > 0:
                # A run begins where the long memory holds no other active sample; over its first
                # P samples (active or not: an inactive one adds 0) the ramps' sums grow.
                if act and sums[0, u, 2 * F + 1] - ring_long[pm, u, 2 * F + 1] == 0.0:
                    run_from[u] = t
                k = t - run_from[u]
                if run_from[u] >= 0 and k < P:
                    _ramp_step(ramp_sums, u, k, nf, F, row)
            # A memory without an active sample (its count, a sum of 0s and 1s, is exact) holds
            # zeros only: an inactive sample changes nothing there, and its sums are set to exactly
            # 0 rather than what rounding left of the samples that went (a size fitted on nothing is 0).
            if act or sums[0, u, 2 * F + 1] > 0.0:
                for k in range(2 * F + 2):
                    sums[0, u, k] += row[k] - ring_long[pm, u, k]
                    ring_long[pm, u, k] = row[k]
                for f in range(Fj):
                    for g in range(Fj):
                        sum_gram[u, f, g] += gram[f, g] - ring_gram[pm, u, f, g]
                        ring_gram[pm, u, f, g] = gram[f, g]
                if sums[0, u, 2 * F + 1] == 0.0:
                    for k in range(2 * F + 2):
                        sums[0, u, k] = 0.0
                    for f in range(Fj):
                        for g in range(Fj):
                            sum_gram[u, f, g] = 0.0
                    run_from[u] = -1  # the run has ended
            if act or sums[1, u, 2 * F + 1] > 0.0:
                for k in range(2 * F + 2):
                    sums[1, u, k] += row[k] - ring_short[ps, u, k]
                    ring_short[ps, u, k] = row[k]
                if sums[1, u, 2 * F + 1] == 0.0:
                    for k in range(2 * F + 2):
                        sums[1, u, k] = 0.0
            E_out[q, u], El_out[q, u], active_out[i, u] = E, El, act
            top = max(spread_envelope[u], sc * envelope[u])
            evidence_out[i, u] = E / max(margin * top, 1e-12)
            if not act or t < warmup:  # labelled healthy whatever the fits: none are made (0)
                if written[u]:  # as in a fresh row
                    ee_out[0, u] = n_out[0, u] = ee_s_out[0, u] = n_s_out[0, u] = 0.0
                    for f in range(F):
                        a_out[0, u, f] = se_out[0, u, f] = J_out[0, u, f] = Jr_out[0, u, f] = 0.0
                        ar_out[0, u, f] = ser_out[0, u, f] = 0.0
                        a_s_out[0, u, f] = se_s_out[0, u, f] = J_s_out[0, u, f] = aj_out[0, u, f] = sej_out[0, u, f] = (
                            0.0
                        )
                    written[u] = False
                named[u] = -1
                continue
            # Per memory: each mode's size alone, its error and what it leaves.
            for which in range(2):
                L = Lm if which == 0 else Ls
                m_ee, m_n = sums[which, u, 2 * F] / L, sums[which, u, 2 * F + 1] / L
                share = max(m_n, 1.0 / L)
                for f in range(F):
                    m_ed, dd = sums[which, u, f] / L, max(sums[which, u, F + f] / L, 1e-12)
                    a = m_ed / dd
                    J = max(m_ee - m_ed * m_ed / dd, 0.0)
                    se = np.sqrt(max(J, sc) / (share * L * dd))
                    if which == 0:
                        a_out[q, u, f], se_out[q, u, f], J_out[q, u, f] = a, se, J
                    else:
                        a_s_out[q, u, f], se_s_out[q, u, f], J_s_out[q, u, f] = a, se, J
                if which == 0:
                    ee_out[q, u], n_out[q, u] = m_ee, m_n * L
                    for f in range(F):
                        Jr_out[q, u, f] = _ramp_left(
                            J_out[q, u, f], m_ee, sums[0, u, f], sums[0, u, F + f], L, t - run_from[u],
                            ramp_sums[u, f], rises, f < nf and run_from[u] >= 0, sc, share, ramp_fit,
                        )  # fmt: skip
                        ar_out[q, u, f], ser_out[q, u, f] = ramp_fit[0], ramp_fit[1]
                else:
                    ee_s_out[q, u], n_s_out[q, u] = m_ee, m_n * L
            written[u] = reuse  # (every sample's own row needs no clearing)
            # The joint fit of the unit's signatures (its first n_joint models') over the long memory.
            m_n = sums[0, u, 2 * F + 1] / Lm
            if joint:
                if m_n > 0:
                    for f in range(Fj):
                        for g in range(Fj):
                            G[f, g] = sum_gram[u, f, g] / Lm
                    for f in range(Fj):
                        G[f, f] += ridge * G[f, f] if G[f, f] > 1e-12 else 1.0
                    _inv_small(G, Fj, inv)
                    fit = 0.0
                    for f in range(nj):
                        a = 0.0
                        for g in range(nj):
                            a += inv[f, g] * (sums[0, u, g] / Lm)
                        aj_out[q, u, f] = a
                        fit += a * (sums[0, u, f] / Lm)
                    J = max(sums[0, u, 2 * F] / Lm - fit, 0.0)
                    var = max(J, sc) / (max(m_n, 1.0 / Lm) * Lm)
                    for f in range(F):
                        sej_out[q, u, f] = np.sqrt(var * max(inv[f, f], 0.0)) if f < Fj else np.sqrt(var)
                else:
                    for f in range(F):
                        aj_out[q, u, f], sej_out[q, u, f] = 0.0, np.sqrt(sc)
            # Step 5: the candidate of each memory, then the label.
            best, best_cost, best_oct = -1, np.inf, np.inf
            short, short_cost, short_oct = -1, np.inf, np.inf
            left_min = np.inf
            ee_l = max(ee_out[q, u], 1e-12)
            ee_s = max(ee_s_out[q, u], 1e-12)
            for f in range(F):
                cand[f] = np.inf
                left = Jr_out[q, u, f] / ee_l
                left_min = min(left_min, left)
                if f >= nf:
                    continue
                lo, hi = size_range[u, f, 0], size_range[u, f, 1]
                a, se = a_out[q, u, f], se_out[q, u, f]
                beyond = _beyond(a, se, band[u, f], lo, hi, z, band_margin)
                # Or the size its best ramp has risen to, beyond what healthy units' best ramps reach:
                # while the memory holds an incipient fault's ramp, the constant size is its mean
                # over the memory, below the size the fault has come to.
                if ser_out[q, u, f] > 0:
                    beyond = beyond or _beyond(
                        ar_out[q, u, f], ser_out[q, u, f], band_ramp[u, f], lo, hi, z, band_margin
                    )
                if joint:
                    beyond = beyond or _beyond(
                        aj_out[q, u, f], sej_out[q, u, f], band_joint[u, f], lo, hi, z, band_margin
                    )
                # Rounded: modes that explain alike (a bias and a gain at one operating point, a
                # sensor's gain below one and its partial loss: one physics) tie exactly, and the
                # tie goes to the model fitted nearest its trained size (_octaves), then the first.
                if beyond and left <= explained:
                    cost = np.rint(left * 1e6) / 1e6
                    cand[f] = cost
                    octaves = _octaves(a)
                    if cost < best_cost or (cost == best_cost and octaves < best_oct):
                        best, best_cost, best_oct = f, cost, octaves
                a, se = a_s_out[q, u, f], se_s_out[q, u, f]
                left_s = J_s_out[q, u, f] / ee_s
                if _short_candidate(a, se, left_s, band_short[u, f], lo, hi, z, band_margin, short_explained):
                    cost = np.rint(left_s * 1e6) / 1e6
                    octaves = _octaves(a)
                    if cost < short_cost or (cost == short_cost and octaves < short_oct):
                        short, short_cost, short_oct = f, cost, octaves
            # The short memory follows a change the long one has not caught up with: a young alarm,
            # or (with restarts) a size the long memory's fit is z errors from. Where the long one
            # is full and no fault explains it even roughly, the residual is not a known fault; with
            # restarts the memory then starts again: from the change point, the most samples back
            # (within the short memory) that one fault explains alone, where the memory was
            # explained even roughly within the short memory (a residual no mode has explained,
            # another dynamics, looks like some fault over a few samples); else from the short
            # memory's samples where its fault's size changed. A fault on a healthy unit whose own
            # offset from the nominal one kept the memory active before the onset, an intermittent
            # fault's next on-phase.
            steady = not (n_out[q, u] < memory / 2 or left_min <= 2 * explained)  # full, and explains nothing
            onset = 0
            recent = 0 <= explained_at[u] and t - explained_at[u] <= Ls  # explained within the short memory
            if restart and steady and recent:
                onset = _change_point(
                    u, pm, Lm, Ls, Lw, F, nf, ring_long, a_out[q, u], se_out[q, u], band_short, size_range, z,
                    band_margin, sc, short_explained,
                )  # fmt: skip
                if onset > 0:
                    _restart(u, t, pm, Lm, onset, F, nf, ring_long, sums, ring_gram, sum_gram, run_from, ramp_sums)
            if short >= 0 and steady:
                if restart and _apart(
                    a_s_out[q, u, short], se_s_out[q, u, short], a_out[q, u, short], se_out[q, u, short], z
                ):
                    if onset == 0:  # the short memory's samples, where nothing else was found
                        _restart(u, t, pm, Lm, Ls, F, nf, ring_long, sums, ring_gram, sum_gram, run_from, ramp_sums)
                else:
                    short = -1
            elif restart and steady and onset == 0 and E > unknown_margin * top:
                # Or, where the memory was explained within the short memory, a residual far beyond
                # what healthy units make that jumps over what the memory holds (the short memory
                # still a blend of both): from the short window on. (A residual that no mode has
                # explained, another dynamics, is not restarted on: over a few samples it would
                # look like a fault.)
                held = sums[0, u, 2 * F] / max(sums[0, u, 2 * F + 1], 1.0)
                if recent and E * explained > held:
                    _restart(u, t, pm, Lm, Lw, F, nf, ring_long, sums, ring_gram, sum_gram, run_from, ramp_sums)
            if left_min <= 2 * explained:
                explained_at[u] = t
            # The mode named stays while one of its models is still a candidate and no other leaves
            # less by `keep` (noise variances over the memory, a likelihood ratio): where two modes
            # explain nearly alike (a settled sensor bias and a gain of its zero), a difference of a
            # few noise variances is no evidence for a swap.
            if keep > 0 and best >= 0 and named[u] >= 0 and mode_of[u, best] != named[u]:
                kept, kept_cost = -1, np.inf
                for f in range(nf):
                    if mode_of[u, f] == named[u] and cand[f] < kept_cost:
                        kept, kept_cost = f, cand[f]
                if kept >= 0 and (Jr_out[q, u, kept] - Jr_out[q, u, best]) * Lm < keep * sc:
                    best = kept
            if best < 0:
                best = short
            if best >= 0:
                labels_out[i, u] = best + 1
                named[u] = mode_of[u, best]
            elif E > unknown_margin * top:
                labels_out[i, u] = n_models[u]
        # Once per turn of a ring, its sum afresh from the ring.
        if pw == Lw - 1:
            _resum(ring_E, sum_E)
        if pm == Lm - 1:
            _resum(ring_El, sum_El)
            _resum(ring_long, sums[0])
            _resum(ring_gram, sum_gram)
        if ps == Ls - 1:
            _resum(ring_short, sums[1])
    t0[0] += n
