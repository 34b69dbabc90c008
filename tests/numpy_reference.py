"""The diagnosers' per-sample code as plain numpy ran it before it was compiled or sliced
(kept here verbatim, apart from the names): the tests hold the compiled paths to these bits.

``numpy_paths(monkeypatch)`` swaps them in for the band bank and the CUSUM, so a test can run a
diagnoser step by step the way it ran before and compare its labels with the compiled one's.
"""

from __future__ import annotations

import numpy as np
import pywt

from agents.bank import band_kernel, bands
from agents.common import residuals
from agents.common.ramps import RISES, ramp_weights
from agents.common.residuals import MovingMean
from agents.cusum import diagnoser as cusum


def cusum_path(z, k, start=None, cap=np.inf):
    T, m = z.shape
    gp, gm = (np.zeros(m), np.zeros(m)) if start is None else (start[0].copy(), start[1].copy())
    up, down = np.empty((T, m)), np.empty((T, m))
    for t in range(T):
        zt = z[t]
        ok = np.isfinite(zt)
        gp = np.where(ok, np.minimum(np.maximum(0.0, gp + zt - k), cap), gp)
        gm = np.where(ok, np.minimum(np.maximum(0.0, gm - zt - k), cap), gm)
        up[t], down[t] = gp, gm
    return up, down


def explain_away(self, labels, evidence):
    out = labels.copy()
    unknown = self.unknown  # a unit's modes plus one (a mode of size levels has several models)
    for i in range(len(labels)):
        on = labels[i] != 0
        name = on & (labels[i] != unknown)  # an unknown explains nothing away
        self.quiet = np.where(on, 0, self.quiet + 1)
        gone = ~on & (self.quiet >= self.s.memory)  # an alarm's start is kept through shorter gaps
        start = (self.began < 0) | (name & ~self.named)  # an unknown's alarm begins again at its first name
        self.began = np.where(on, np.where(start, self.t_first + i, self.began), np.where(gone, -1, self.began))
        self.named = np.where(gone, False, self.named | name)
        if on.sum() < 2:
            continue
        earlier = (name & self.explains)[None, :] & (
            self.began[None, :] < self.began[:, None]
        )  # [u, w]: w began before u
        strong = evidence[i][None, :] >= self.s.explain_away * evidence[i][:, None]
        hidden = on & (earlier & (strong | (labels[i] == unknown)[:, None])).any(axis=1)
        out[i] = np.where(hidden, 0, labels[i])
    return out


def hold(self, raw_labels):
    out = raw_labels.copy()
    for i in range(len(raw_labels)):
        row = raw_labels[i]
        holding = (row == 0) & (self.last != 0) & (self.since < self.s.hold)
        out[i] = np.where(holding, self.last, row)
        self.since = np.where(holding, self.since + 1, 0)
        self.last = np.where(holding, self.last, row)
    return out


def moving_mean_step(self, x, at=None):
    if self._buffer is None:
        self._buffer = np.zeros((x.shape[0], self.length - 1, *x.shape[2:]))
        self._count = np.full((x.shape[0], *x.shape[2:]), self.length, np.int64)
    n, L = x.shape[1], self.length
    data = np.concatenate([self._buffer, x], axis=1)
    self._buffer = data[:, data.shape[1] - (L - 1) :]
    csum = np.concatenate([np.zeros_like(data[:, :1]), np.cumsum(data, axis=1)], axis=1)
    j = np.arange(n) if at is None else np.asarray(at)
    ahead = (j + 1).reshape(1, len(j), *([1] * (x.ndim - 2)))
    count = np.clip(self._count[:, None] + ahead, 1, L)
    self._count = np.minimum(self._count + n, L)
    return (csum[:, L + j] - csum[:, j]) / count


def haar_last(self, data, n):
    c = np.concatenate([np.zeros_like(data[:, :1]), np.cumsum(data, axis=1)], axis=1)
    end = np.arange(data.shape[1] - n + 1, data.shape[1] + 1)  # cumsum index after each new sample

    def block_sum(width, back):
        return c[:, end - back] - c[:, end - back - width]

    top = 2**self.level
    out = block_sum(top, 0) / top
    for level in range(1, self.level + 1):
        half = 2 ** (level - 1)
        d = (block_sum(half, half) - block_sum(half, 0)) / 2 ** (level / 2)
        out = out - pywt.threshold(d, self.threshold, mode="soft") / 2 ** (level / 2)
    return out


def band_step(self, raw):
    """Residuals ``raw (M, n, O)`` (noise units, not denoised) of the next ``n`` samples ->
    unit labels ``(n, U)`` (0 healthy, a mode index, or the unit's ``unknown``)."""
    if self.s.restart and raw.shape[1] > 1:  # a sample's restart changes the next one's memory
        labels, worst = [], []
        for i in range(raw.shape[1]):
            labels.append(band_step(self, raw[:, i : i + 1]))
            worst.append(self.worst)
        self.worst = np.concatenate(worst)
        return np.concatenate(labels)
    self.t_first = self.t
    f = band_fits(self, raw)
    s, cal = self.s, self.cal
    F = self.table.shape[1] - 1
    known = np.arange(F)[None, :] < np.array([len(m) - 1 for m in self.models])[:, None]  # (U, F)
    best, found, cost = band_candidate(self, f, "", known, joint=s.joint)
    short, found_short, _ = band_candidate(self, f, "_short", known)
    # The short memory follows a change (an onset, a ramp) the long one has not caught up
    # with; where the long one is full and no fault explains it even roughly, the residual
    # is not a fault the bank knows (another dynamics, which over a few samples looks like one).
    left = (f["J_ramp"] / np.maximum(f["ee"], 1e-12)[..., None]).min(axis=-1)
    young = f["n"] < self.s.memory / 2
    pick = short[..., None]
    da = np.take_along_axis(f["a_short"] - f["a"], pick, -1)[..., 0]
    se = np.sqrt(np.take_along_axis(f["se_short"] ** 2 + f["se"] ** 2, pick, -1)[..., 0])
    steady = ~young & ~(left <= 2 * self.s.explained)
    changed = np.abs(da) > s.z * se
    healthy_top = np.maximum(cal.spread_envelope, f["scale"] * cal.envelope)
    held = f["ee"] * s.memory / np.maximum(f["n"], 1.0)  # the memory's mean active energy
    jump = ~found_short & steady & (f["E"] > s.unknown_margin * healthy_top) & (f["E"] * s.explained > held)
    found_short &= ~steady | (changed & s.restart)
    if s.restart:  # one sample at a time (above)
        t = self.t - 1
        labelled = (f["active"] & (self.t_first + np.arange(len(short)) >= s.warmup)[:, None])[-1]
        # The last labelled sample at which some mode explained the unit's memory, even roughly.
        at = getattr(self, "explained_at", np.full(len(left[-1]), -1))
        recent = (at >= 0) & (t - at <= s.short_memory)
        # From where a fault explains every sample since (its onset), else from the short memory
        # where its fault's size changed, else at a jump.
        onset = np.zeros(len(labelled), np.int64)
        for u in np.flatnonzero(steady[-1] & labelled & recent):
            onset[u] = band_change_point(self, f, u)
            if onset[u]:
                band_restart(self, u, t, onset[u])
        for u in np.flatnonzero((found_short & steady)[-1] & labelled & (onset == 0)):
            band_restart(self, u, t, s.short_memory)
        for u in np.flatnonzero(jump[-1] & labelled & recent & (onset == 0)):
            band_restart(self, u, t, s.window)
        self.explained_at = np.where(labelled & (left[-1] <= 2 * s.explained), t, at)
    best, found = band_keep(self, f, best, found, cost, short, found_short)
    unknown = np.array([len(m) for m in self.models])
    active, strange = f["active"], f["E"] > s.unknown_margin * healthy_top
    raw_labels = np.where(active & found, best + 1, np.where(active & strange, unknown, 0))
    raw_labels[self.t_first + np.arange(len(raw_labels)) < s.warmup] = 0  # the warm-up is never labelled
    raw_labels = self.label_of[np.arange(raw_labels.shape[1]), raw_labels]  # model -> mode
    if s.explain_away is not None:
        # Evidence over what healthy units reach: units differ in how much a residual their
        # healthy spread makes (an amplifier's fast current loop makes a huge one), and an
        # amplifier fault must not explain away every other unit's alarm by that alone.
        raw_labels = self._explain_away(raw_labels, f["E"] / np.maximum(s.margin * healthy_top, 1e-12))
    labels = self._hold(raw_labels)
    self.fit = {k: v[-1] for k, v in f.items()} if len(raw[0]) else self.fit
    self.worst = f["worst"]
    return labels


def band_candidate(self, f, suffix, known, joint=False):
    """Per sample and unit the fault mode that explains the active residual at a size beyond
    its healthy band and leaves the least, and whether there is one."""
    s, (lo, hi) = self.s, np.moveaxis(self.layout.size_range, -1, 0)
    a, se, ee = (f[k + suffix] for k in ("a", "se", "ee"))
    J = f["J_short"] if suffix else f["J_ramp"]  # the long memory ranks the modes at their best ramps
    beyond = np.abs(a) - s.z * se > s.band_margin * (self.cal.band_short if suffix else self.cal.band)
    beyond &= (lo <= a) & (a <= hi)  # a size the fault cannot have (a negative share lost)
    if not suffix:
        # Or the size its best ramp has risen to beyond what healthy units' best ramps reach.
        ar, ser = f["a_ramp"], f["se_ramp"]
        ramp = (ser > 0) & (np.abs(ar) - s.z * ser > s.band_margin * self.cal.band_ramp)
        beyond |= ramp & (lo <= ar) & (ar <= hi)
    if joint:
        # Or beyond its band in the joint fit of all the unit's signatures: where healthy
        # spread already moves the residual as one fault would (an amplifier whose current
        # loop amplifies a gain mismatch looks like one whose loop gain is lost), the joint
        # fit gives each parameter its own share, and a lost loop gain stands out.
        aj, sej = f["a_joint"], f["se_joint"]
        beyond |= (np.abs(aj) - s.z * sej > s.band_margin * self.cal.band_joint) & (lo <= aj) & (aj <= hi)
    left = J / np.maximum(ee, 1e-12)[..., None]  # the share of the active energy each mode leaves
    # Rounded: modes that explain alike (a bias and a gain at one operating point, a sensor's
    # gain below one and its partial loss) tie exactly, whatever the rounding of the sums (step
    # and batch agree), and the tie goes to the model fitted nearest its trained size (a fit of
    # the other sign is near none), then the first.
    # Over a short memory any smooth residual looks like some fault: it must explain nearly all.
    explained = bands.SHORT_EXPLAINED if suffix else s.explained
    cost = np.where(beyond & (left <= explained) & known[None], np.round(left, 6), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        octaves = np.where(a > 0, np.rint(np.abs(np.log2(np.where(a > 0, a, 1.0))) * 1e9) / 1e9, np.inf)
    tied = (cost == cost.min(axis=-1, keepdims=True)) & np.isfinite(cost)
    # The first tied model nearest its trained size (all of them the other sign: the first tied).
    near = np.where(tied, octaves, np.inf)
    best = np.where(np.isfinite(near).any(-1), np.argmin(near, axis=-1), np.argmax(tied, axis=-1))  # (n, U)
    return best, np.isfinite(np.take_along_axis(cost, best[..., None], axis=-1)[..., 0]), cost


def band_change_point(self, f, u):
    """The most of unit ``u``'s last samples, up to a short memory and from a short window on,
    that one of its fault models explains (as a short-memory candidate) at a size z errors from the
    long memory's fit of it at the last sample ``f``; 0 if none."""
    s = self.s
    nf = len(self.models[u]) - 1
    lo, hi = self.layout.size_range[u, :nf, 0], self.layout.size_range[u, :nf, 1]
    rows = {k: self.means[0][k]._buffer[0, -s.short_memory :, u] for k in ("ed", "dd", "ee", "n")}
    a_long, se_long, scale = f["a"][-1, u, :nf], f["se"][-1, u, :nf], f["scale"][-1, u]
    found, total = 0, {k: 0.0 for k in rows}
    for k in range(1, s.short_memory + 1):
        total = {key: total[key] + rows[key][-k] for key in rows}
        if k < s.window or total["n"] < s.window:
            continue
        ed, ee, n = total["ed"][:nf], total["ee"], total["n"]
        dd = np.maximum(total["dd"][:nf], 1e-12)
        a = ed / dd
        J = np.maximum(ee - ed**2 / dd, 0.0)
        se = np.sqrt(np.maximum(J, scale * k) / (n * dd))
        ok = (J / max(ee, 1e-12) <= bands.SHORT_EXPLAINED) & (
            np.abs(a) - s.z * se > s.band_margin * self.cal.band_short[u, :nf]
        )
        ok &= (lo <= a) & (a <= hi) & (np.abs(a - a_long) > s.z * np.sqrt(se**2 + se_long**2))
        if ok.any():
            found = k
    return found


def band_restart(self, u, t, keep):
    """Unit ``u``'s long memory from its last ``keep`` samples on, after sample ``t``: the older
    samples dropped from every mean of the memory, the run from the oldest active sample left,
    and the ramps' products of the samples kept weighted from there."""
    s = self.s
    old = slice(0, s.memory - 1 - keep)  # the buffers hold the last memory - 1 samples, t's last
    means = [*self.means[0].values(), self.run_count, self.ramp_sums, *([self.gram] if s.joint else [])]
    for mean in means:
        if mean._buffer is not None:
            mean._buffer[:, old, u] = 0.0
    if not s.ramps:  # (the run is the ramps')
        return
    active = self.run_count._buffer[0, -keep:, u] > 0
    self.run_from[u] = t - keep + 1 + int(np.argmax(active)) if active.any() else -1
    if self.run_from[u] >= 0:
        age = t - keep + 1 + np.arange(keep) - self.run_from[u] + 1.0
        w = np.where(active[:, None] & (age[:, None] >= 1), ramp_weights(age), 0.0)  # (keep, R)
        ed, dd = (self.means[0][k]._buffer[0, -keep:, u] for k in ("ed", "dd"))  # (keep, F)
        both = np.stack([w[:, :, None] * ed[:, None], (w**2)[:, :, None] * dd[:, None]], -1)
        self.ramp_sums._buffer[0, -keep:, u] = both


def band_keep(self, f, best, found, cost, short, found_short):
    """The long memory's candidate, or the short one's where it has none; but the mode named at a
    unit's last active sample stays while one of its models is a candidate and the best leaves
    less than ``keep`` noise variances over the memory below it. Sample by sample: what was
    named carries over."""
    s = self.s
    U, F = best.shape[1], cost.shape[-1]
    if not hasattr(self, "keep_named"):  # (BandFilter.named is explain-away's)
        self.keep_named = np.full(U, -1)
    mode_of = self.label_of[:, 1 : F + 1]
    t = self.t_first + np.arange(len(best))
    best = best.copy()
    for i in range(len(best)):
        for u in range(U):
            if not f["active"][i, u] or t[i] < s.warmup:
                self.keep_named[u] = -1
                continue
            if s.keep > 0 and found[i, u] and self.keep_named[u] >= 0 and mode_of[u, best[i, u]] != self.keep_named[u]:
                own = np.where(mode_of[u] == self.keep_named[u], cost[i, u], np.inf)
                k = int(np.argmin(own))
                gain = (f["J_ramp"][i, u, k] - f["J_ramp"][i, u, best[i, u]]) * s.memory
                if np.isfinite(own[k]) and gain < s.keep * f["scale"][i, u]:
                    best[i, u] = k
            if found[i, u] or found_short[i, u]:
                self.keep_named[u] = mode_of[u, best[i, u] if found[i, u] else short[i, u]]
    return np.where(found, best, short), found | found_short


def band_fits(self, raw):
    """Steps 1-4 over the next ``n`` samples: per sample ``E``, ``active`` ``(n, U)``; the
    active energy ``ee`` ``(n, U)``; ``a``, ``se``, ``J`` ``(n, U, F)``."""
    s, lay = self.s, self.layout
    if not hasattr(self, "means"):  # the moving means the compiled sums replaced
        self.energy, self.energy_long = MovingMean(s.window), MovingMean(s.memory)
        self.means = [{k: MovingMean(m) for k in ("ed", "dd", "ee", "n")} for m in (s.memory, s.short_memory)]
        self.gram = MovingMean(s.memory)
        self.ramp_sums = MovingMean(s.memory)
        self.run_from, self.run_count = np.full(len(lay.base), -1), MovingMean(s.memory)
    n, outputs = raw.shape[1], raw.shape[2]
    t = self.t + np.arange(n)
    scale = self._noise(raw, t)  # (n, U)
    raw = self._from_zero(raw, t)
    r = raw if self.denoiser is None else np.moveaxis(self.denoiser.step(np.moveaxis(raw, 0, 1)[None])[0], 1, 0)
    e = r[lay.base]  # (U, n, O)
    D = np.zeros((len(lay.base), self.table.shape[1] - 1, n, outputs))
    for u, ms in enumerate(self.models):
        D[u, : len(ms) - 1] = e[u][None] - r[ms[1:]]
    ee = (e**2).sum(-1).T  # (n, U)
    E = self.energy.step(ee[None])[0]
    # A small persistent residual (a sensor bias the loop holds the rotor against) stays
    # under the short window's envelope at most samples; over the size memory it stands out.
    E_long = self.energy_long.step(ee[None])[0]
    loud = E > s.margin * scale * self.cal.envelope
    if s.active_long:
        loud |= (E_long > s.margin * scale * self.cal.envelope_long) & (E >= band_kernel.PAST_SHARE * E_long)
    # The fits run from the noise window on, so that the first labelled samples see full
    # memories rather than a few samples' fits (which any residual looks like some fault over).
    active = loud & (t >= min(s.warmup, s.noise_from))[:, None]
    w = active.astype(float)
    products = {
        "ed": np.einsum("ufto,uto->tuf", D, e) * w[..., None],
        "dd": np.einsum("ufto,ufto->tuf", D, D) * w[..., None],
        "ee": ee * w,
        "n": w,
    }
    out = {
        "E": E,
        "E_long": E_long,
        "active": active,
        "scale": scale,
        "worst": np.argmax(np.abs(e), axis=-1).T,
    }  # worst: the output that strays most
    out["J_ramp"] = None
    for means, suffix in zip(self.means, ("", "_short"), strict=True):
        m = {k: means[k].step(v[None])[0] for k, v in products.items()}
        if not suffix and s.joint:
            out |= band_joint(self, D, w, scale, m)
        dd = np.maximum(m["dd"], 1e-12)
        a = m["ed"] / dd
        J = np.maximum(m["ee"][..., None] - m["ed"] ** 2 / dd, 0.0)
        # The size's error from the residual's own variance (a model mismatch widens it too), at
        # least the noise's, over the signature energy of the active samples. The floor is kept
        # per memory sample rather than per active one: a young alarm's size stays wide.
        length, share = means["n"].length, np.maximum(m["n"], 1.0 / means["n"].length)[..., None]
        se = np.sqrt(np.maximum(J, scale[..., None]) / (share * length * dd))
        count = m["n"][..., None] * length
        out |= {
            "ee" + suffix: m["ee"],
            "a" + suffix: a,
            "se" + suffix: se,
            "J" + suffix: J,
            "n" + suffix: count[..., 0],
        }
        if not suffix:
            out["J_ramp"], out["a_ramp"], out["se_ramp"] = (
                band_ramps(self, products, active, t, m["ee"], J, scale, share, length)
                if s.ramps
                else (J, np.zeros_like(J), np.zeros_like(J))
            )
    self.t += n
    return out


def band_ramps(self, products, active, t, m_ee, J, scale, share, length):
    """What each mode leaves over the long memory at its best ramp, ``(n, U, F)``: a run of active
    samples begins where the memory holds no other (the count of its active samples before the
    sample, less the one leaving, is 0), and a sample ``k`` samples into its run weighs ``e.d``
    by ``w = min(1, (k + 1) / rise)`` and ``d.d`` by ``w^2``. Also the best ramp's size and its
    error where it has risen to it and leaves ``RAMP_EVIDENCE`` noise variances less than the
    constant size (else 0; a ramp counts while the memory holds one of its samples with ``w < 1``)."""
    n, U = active.shape
    # Active samples in the memory up to each sample, then without the sample itself.
    held = self.run_count.step(active.astype(float)[None])[0] * self.s.memory - active
    age = np.zeros((n, U))
    for i in range(n):
        starts = active[i] & (np.round(held[i]) == 0)
        self.run_from = np.where(starts, t[i], self.run_from)
        age[i] = t[i] - self.run_from + 1.0
    w = np.where(active[..., None], ramp_weights(age), 0.0)  # (n, U, R)
    ed, dd = products["ed"], products["dd"]  # (n, U, F), 0 where inactive
    both = np.stack([w[..., None] * ed[:, :, None], (w**2)[..., None] * dd[:, :, None]], -1)  # (n, U, R, F, 2)
    m = self.ramp_sums.step(both[None])[0]
    fit = m[..., 0] ** 2 / np.where(m[..., 1] > 1e-12, m[..., 1], 1.0)
    left = np.where(m[..., 1] > 1e-12, np.maximum(m_ee[..., None, None] - fit, 0.0), np.inf)
    # Ramps with a sample of w < 1 in the memory (k from its oldest run sample there to now).
    last_k = age - 1.0  # (n, U): the newest sample's place in its run
    first = np.maximum(last_k - self.s.memory + 1, 0.0)
    P = np.ceil(RISES.max()) - 1
    reach = np.minimum(np.minimum(last_k[..., None], np.ceil(RISES) - 2), P - 1)  # (n, U, R)
    valid = active[..., None] & (first[..., None] < P) & (first[..., None] <= reach)
    known = np.arange(J.shape[-1])[None, :] < (np.array([len(mm) - 1 for mm in self.models]))[:, None]  # (U, F)
    left_v = np.where(valid[..., None] & known[None, :, None, :], left, np.inf)  # (n, U, R, F)
    # The first of the least, rounded to a billionth of the memory's energy (as the kernel).
    best = np.argmin(np.rint(left_v * (1e9 / np.maximum(m_ee, 1e-12))[..., None, None]), axis=2)  # (n, U, F)
    least = np.take_along_axis(left_v, best[:, :, None, :], 2)[:, :, 0]
    rise = RISES[best]
    better = (
        (least < J) & (age[..., None] >= rise) & ((J - least) * length > band_kernel.RAMP_EVIDENCE * scale[..., None])
    )
    mb = np.take_along_axis(m, best[:, :, None, :, None], 2)[:, :, 0]  # (n, U, F, 2)
    dd_b = np.where(mb[..., 1] > 1e-12, mb[..., 1], 1.0)
    a_now = np.where(better, mb[..., 0] / dd_b, 0.0)
    se_now = np.where(better, np.sqrt(np.maximum(least, scale[..., None]) / (share * length * dd_b)), 0.0)
    return np.minimum(J, left.min(axis=2)), a_now, se_now


def band_joint(self, D, w, scale, m):
    """Sizes of all the unit's fault signatures fitted together over the long memory (least
    squares of ``e`` on every ``d_m`` at once, from that memory's means ``m``): ``a_joint``,
    ``se_joint`` ``(n, U, F)``."""
    # Each mode's default model alone (a unit's first models after healthy, one per mode): a
    # mode's models at other sizes have nearly its signature, and with them the fit is all but
    # singular. The others are given an all-zero signature.
    default = np.arange(D.shape[1]) < self.unknown[:, None] - 1  # (U, F)
    D = D * default[:, :, None, None]
    G = np.einsum("ufto,ugto->tufg", D, D) * w[..., None, None]
    G = self.gram.step(G[None])[0]
    ed, m_ee, m_n = m["ed"] * default, m["ee"], m["n"]
    F, length = G.shape[-1], self.means[0]["n"].length
    # Where the memory holds no active sample G and ed are 0: the size is 0 and its error the
    # noise floor's. Elsewhere the fit, with a signature that is all zeros (a padded mode, a
    # model that never moves) given a unit diagonal: its size is then 0 and it does not
    # disturb the others.
    a = np.zeros(ed.shape)
    se = np.broadcast_to(np.sqrt(scale)[..., None], ed.shape).copy()
    busy = m_n > 0
    Gb, edb = G[busy], ed[busy]
    diag = np.einsum("kff->kf", Gb)
    ridge = np.where(diag > 1e-12, band_kernel.JOINT_RIDGE * diag, 1.0)  # the ridge is a setting, not the code
    inv = inverse(Gb + ridge[..., None] * np.eye(F))
    a[busy] = np.einsum("kfg,kg->kf", inv, edb)
    J = np.maximum(m_ee[busy] - np.einsum("kf,kf->k", a[busy], edb), 0.0)
    var = np.maximum(J, scale[busy]) / (np.maximum(m_n[busy], 1.0 / length) * length)
    se[busy] = np.sqrt(var[..., None] * np.maximum(np.einsum("kff->kf", inv), 0.0))
    return {"a_joint": a, "se_joint": se}


def inverse(A):
    F = A.shape[-1]
    if F == 1:
        return 1.0 / A
    if F == 2:
        a, b, d = A[..., 0, 0], A[..., 0, 1], A[..., 1, 1]
        det = a * d - b * b
        return np.stack([np.stack([d, -b], -1), np.stack([-b, a], -1)], -2) / det[..., None, None]
    if F == 3:
        a, b, c = A[..., 0, 0], A[..., 0, 1], A[..., 0, 2]
        d, e, f = A[..., 1, 1], A[..., 1, 2], A[..., 2, 2]
        co = [d * f - e * e, c * e - b * f, b * e - c * d, a * f - c * c, b * c - a * e, a * d - b * b]
        det = a * co[0] + b * co[1] + c * co[2]
        rows = [[co[0], co[1], co[2]], [co[1], co[3], co[4]], [co[2], co[4], co[5]]]
        return np.stack([np.stack(r, -1) for r in rows], -2) / det[..., None, None]
    return np.linalg.inv(A)


def numpy_paths(monkeypatch) -> None:
    """The numpy code above in place of the compiled or sliced code, until ``monkeypatch`` undoes it."""
    monkeypatch.setattr(bands.BandFilter, "step", band_step)
    monkeypatch.setattr(bands.BandFilter, "fits", band_fits)
    monkeypatch.setattr(bands.BandFilter, "_explain_away", explain_away)
    monkeypatch.setattr(bands.BandFilter, "_hold", hold)
    monkeypatch.setattr(residuals.MovingMean, "step", moving_mean_step)
    monkeypatch.setattr(residuals.WaveletDenoiser, "_haar_last", haar_last)
    monkeypatch.setattr(cusum, "cusum_path", cusum_path)
