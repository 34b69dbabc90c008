"""The diagnosers' compiled and sliced per-sample code against the numpy it replaced
(tests/numpy_reference.py): the same bits on random streams fed in blocks."""

import itertools
from types import SimpleNamespace

import numpy as np
import numpy_reference as ref
import pytest

from agents.bank.band_kernel import _change_point
from agents.bank.bands import BandFilter
from agents.common.residuals import MovingMean, WaveletDenoiser
from agents.cusum.stats import cusum_path


def test_the_compiled_cusum_gives_the_numpy_recursions_bits():
    rng = np.random.default_rng(0)
    z = rng.normal(0.3, 1.5, (500, 3))
    z[rng.random(z.shape) < 0.1] = np.nan  # missing samples leave the statistics as they were
    start = np.abs(rng.normal(size=(2, 3)))
    for kwargs in ({}, {"start": start}, {"start": start, "cap": 4.0}):
        got, want = cusum_path(z, 0.5, **kwargs), ref.cusum_path(z, 0.5, **kwargs)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)
    assert not (start == 0).any()  # the start is not written to


def _filter(rng, U=4):
    """Units of 2-4 fault models, every other one with a mode of two models (size levels): its
    unknown is then one below its number of models."""
    models = [np.arange(m) for m in rng.integers(3, 6, U)]
    return SimpleNamespace(
        models=models,
        unknown=np.array([len(m) - u % 2 for u, m in enumerate(models)], np.int64),
        began=np.full(U, -1),
        named=np.zeros(U, np.bool_),
        explains=rng.random(U) < 0.8,
        quiet=np.zeros(U, np.int64),
        t_first=0,
        last=np.zeros(U, np.int64),
        since=np.zeros(U, np.int64),
        s=SimpleNamespace(explain_away=2.0, hold=3, memory=15),
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_compiled_explain_away_and_hold_give_the_numpy_loops_labels(seed):
    """Random runs of labels on several units at once (unknowns among them), in blocks of
    uneven lengths: the state carried between blocks must come out the same too."""
    rng = np.random.default_rng(seed)
    fast, slow = _filter(rng), _filter(np.random.default_rng(seed))
    U, T = len(fast.models), 3000
    unknown = fast.unknown
    runs = np.repeat(rng.random((T // 20, U)) < 0.4, 20, axis=0)  # alarms lasting a while
    labels = np.where(runs, rng.integers(1, 6, (T, U)), 0)
    labels = np.where(labels == 5, unknown, np.minimum(labels, unknown))
    labels[rng.random(labels.shape) < 0.05] = 0  # gaps the hold bridges
    evidence = rng.exponential(1.0, (T, U))
    evidence[rng.random(evidence.shape) < 0.02] = np.nan
    cuts = np.unique(np.r_[0, rng.integers(0, T, 12), T])
    got, want = [], []
    for a, b in itertools.pairwise(cuts):
        fast.t_first = slow.t_first = a
        got.append(BandFilter._hold(fast, BandFilter._explain_away(fast, labels[a:b], evidence[a:b])))
        want.append(ref.hold(slow, ref.explain_away(slow, labels[a:b], evidence[a:b])))
    got, want = np.concatenate(got), np.concatenate(want)
    np.testing.assert_array_equal(got, want)
    assert (got != labels).any() and (labels != 0).sum(axis=1).max() >= 2  # both rules acted
    for name in ("began", "named", "quiet", "last", "since"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name))


@pytest.mark.parametrize("length", [1, 7, 64])
def test_the_moving_mean_on_slices_gives_the_gathered_means_bits(length):
    rng = np.random.default_rng(length)
    x = rng.normal(size=(3, 400, 2, 2))
    fast, slow = MovingMean(length), MovingMean(length)
    cuts = [0, 1, 5, 90, 91, 300, 400]
    for a, b in itertools.pairwise(cuts):
        np.testing.assert_array_equal(fast.step(x[:, a:b]), ref.moving_mean_step(slow, x[:, a:b]))
        if a == 90:  # a restart: the general path again until the window refills
            where = np.array([[True, False], [False, False]])
            fast.restart(where)
            slow.restart(where)


@pytest.mark.parametrize("level", [1, 2, 3])
def test_the_compiled_haar_denoiser_gives_the_cumulative_sums_numbers(level):
    """Against the cumulative sums it replaced (to rounding: each block is summed afresh), and
    the same bits whatever the blocks the samples come in."""
    rng = np.random.default_rng(3)
    x = rng.standard_normal((2, 300, 3)) * 2
    x[:, 150:] += 5.0
    fast, slow, whole = (WaveletDenoiser(16, "haar", level) for _ in range(3))
    for a, b in ((0, 1), (1, 100), (100, 300)):
        data = np.concatenate([np.zeros((2, 15, 3)), x[:, :b]], axis=1)
        np.testing.assert_allclose(
            fast._haar_last(data, b - a), ref.haar_last(slow, data, b - a), rtol=1e-12, atol=1e-12
        )
    blocks = np.concatenate([fast.step(x[:, a:b]) for a, b in ((0, 7), (7, 8), (8, 300))], axis=1)
    np.testing.assert_array_equal(blocks, whole.step(x))


def _band_filter(seed, denoised, ramps, keep=0.0, levels=False, restart=False):
    """Three units of 1-3 fault models (and two outputs) with calibrations that let faults,
    unknowns and healthy samples all occur, joint fit and long window on (and ramps and keeping
    the mode named if asked); units 0 and 2 with
    their own zero (from samples 100-149), unit 1 explaining nothing away. With ``levels``, a
    mode of several models (``size_levels``): unit 1's third fault model is its first mode at
    another size, unit 2's two are one mode (the joint fit takes each mode's first model alone)."""
    from agents.bank.bands import BandCalibration, BandSettings

    counts = [2, 4, 3]  # models per unit, healthy first
    unit_of = np.repeat(np.arange(3), counts)
    layout = SimpleNamespace(
        base=np.r_[0, np.cumsum(counts)[:-1]],
        unit_of=unit_of,
        label_of=np.r_[0, 1, 0, 1, 2, 1, 0, 1, 1] if levels else np.concatenate([np.arange(c) for c in counts]),
        # one-sided modes, a bounded one and free ones (padding: free)
        size_range=np.array(
            [
                [[0, np.inf], [-np.inf, 2.0], [-np.inf, np.inf]],
                [[-3.0, 3.0], [0, np.inf], [-np.inf, np.inf]],
                [[-np.inf, np.inf]] * 3,
            ]
        ),
    )
    U, F = 3, 3
    cal = BandCalibration(
        noise_power=np.full(U, 2.0), envelope=np.full(U, 3.0), spread_envelope=np.full(U, 4.0),
        band=np.full((U, F), 0.3), band_short=np.full((U, F), 0.5), envelope_long=np.full(U, 2.5),
        band_joint=np.full((U, F), 0.4), band_ramp=np.full((U, F), 0.1),
    )  # fmt: skip
    settings = BandSettings(
        window=3, memory=50, short_memory=10, margin=1.3, z=2.0, band_margin=1.2, explained=0.2, unknown_margin=3.0,
        hold=3, explain_away=3.0, joint=True, active_long=True, warmup=200, noise_from=20, noise_to=200,
        baseline=(0, 2), zero_from=100, zero_to=150, unexplaining=(1,), ramps=ramps,
        keep=keep, restart=restart,
    )  # fmt: skip
    denoiser = WaveletDenoiser(16, "haar", 2) if denoised else None
    return BandFilter(layout, cal, settings, denoiser)


def _band_residuals(rng, T=3000, alike=None):
    """Residuals ``(M, T, 2)``: noise, then per unit runs of a fault's signature at a random
    size (either sign), of a shape no model has, or nothing. With ``alike``, a unit's signatures
    differ by that share of a common one, and a fault switches to another mode within its run
    (several modes are candidates at once: what ``keep`` decides between)."""
    counts = [2, 4, 3]
    out = []
    for n in counts:
        e = rng.normal(size=(T, 2))
        d = 3 * rng.normal(size=(n - 1, T, 2))
        if alike is not None:
            d = 3 * rng.normal(size=(T, 2)) + alike * d
        for start in range(300, T, 400):
            kind = rng.integers(3)
            seg = slice(start, start + int(rng.integers(50, 350)))
            if kind == 0:  # a known fault: the healthy residual is a multiple of a signature, ramping in
                ramp = np.minimum(1.0, np.arange(1, seg.stop - seg.start + 1) / rng.choice([1, 7, 40]))[:, None]
                size = rng.choice([-1, 1]) * rng.uniform(0.2, 2.0) * ramp
                if alike is None:
                    e[seg] += (size * d[int(rng.integers(n - 1)), seg])[: len(e[seg])]
                else:
                    k = len(e[seg])
                    mode = np.full(k, rng.integers(n - 1))
                    mode[int(rng.integers(k)) :] = rng.integers(n - 1)  # another mode from a sample on
                    e[seg] += size[:k] * d[mode, np.arange(seg.start, seg.start + k)]
            elif kind == 1:  # something else
                e[seg] += 4 * np.sin(np.arange(T)[seg] / 3)[:, None]
        out += [e, *(e - d)]
    return np.stack(out)


@pytest.mark.parametrize(
    ("seed", "denoised", "ramps", "keep", "levels"),
    [
        (0, False, True, 0.0, False),
        (1, True, True, 8.0, False),
        (6, True, False, 50.0, False),
        (3, True, True, 50.0, True),
    ],
)
def test_the_compiled_band_fits_give_the_numpy_fits_and_labels(seed, denoised, ramps, keep, levels):
    """The compiled per-sample fits and candidates (running sums) against the numpy moving means
    and candidate rules they replaced, on three units at once: the same sizes, errors and
    energies to rounding, the same labels; and the compiled filter's labels do not depend on
    how the episode is cut into blocks."""
    rng = np.random.default_rng(seed)
    raw = _band_residuals(rng, alike=0.25 if keep else None)
    T = raw.shape[1]
    fast, whole, slow = (_band_filter(seed, denoised, ramps, keep, levels) for _ in range(3))
    cuts = np.unique(
        np.r_[0, rng.integers(0, T, 15), 103, 111, 127, 138, 149, 150, 151, T]
    )  # within and around the zero
    blocks = [fast.step(raw[:, a:b]) for a, b in itertools.pairwise(cuts)]
    got = np.concatenate(blocks)
    np.testing.assert_array_equal(got, whole.step(raw))
    assert (fast.zero[[0, 2]] != 0).all() and (fast.zero[1] == 0).all()  # the units with their own zero
    np.testing.assert_array_equal(fast.zero, whole.zero)  # summed alike, however the blocks were cut
    want = ref.band_step(slow, raw)
    np.testing.assert_array_equal(got, want)
    assert len(np.unique(got)) >= 4  # healthy, faults of several modes and unknown all came out
    if keep:  # and it kept a mode somewhere that the best fit alone would have swapped
        assert (got != _band_filter(seed, denoised, ramps, levels=levels).step(raw)).sum() > 10
    f, g = (fits(_band_filter(seed, denoised, ramps, levels=levels), raw) for fits in (BandFilter.fits, ref.band_fits))
    # Fitted block by block keeping the last sample's fits alone (what labels need): those equal
    # the every-sample fits at each block's end (0 where a unit is inactive), the labels throughout.
    last = _band_filter(seed, denoised, ramps, levels=levels)
    for a, b in itertools.pairwise(cuts):
        h = last.fits(raw[:, a:b], every=False)
        for key in ("raw_labels", "active", "worst", "evidence"):
            np.testing.assert_array_equal(h[key], f[key][a:b], err_msg=key)
        for key in set(f) - {"raw_labels", "active", "worst", "evidence", "scale"}:
            assert len(h[key]) == 1, key
            np.testing.assert_array_equal(h[key][0], f[key][b - 1], err_msg=key)
    np.testing.assert_array_equal(f["active"], g["active"])
    for key in ("E", "E_long"):
        np.testing.assert_allclose(f[key], g[key], rtol=1e-7, atol=1e-9, err_msg=key)
    read = f["active"] & (np.arange(T) >= 200)[:, None]  # the fits are made where labels read them
    assert read.mean() > 0.2
    for key in ("ee", "a", "se", "J", "a_short", "se_short", "J_short"):
        np.testing.assert_allclose(f[key][read], g[key][read], rtol=1e-7, atol=1e-9, err_msg=key)
    # Compared as the share of the active energy each leaves, what the candidates are ranked by (to
    # 1e-6): a ramp's first samples weigh 1/256 of the others, and the numpy means' differences of
    # episode-long cumulative sums lose digits there (a memory of one active sample: 2e-9).
    ee = np.maximum(f["ee"], 1e-12)[..., None]
    np.testing.assert_allclose((f["J_ramp"] / ee)[read], (g["J_ramp"] / ee)[read], atol=1e-8, err_msg="J_ramp")
    if ramps:
        assert (f["J_ramp"][read] < f["J"][read] - 1e-6).mean() > 0.05  # the ramps fit better somewhere
        # The best ramp's size and its error, where a ramp fits clearly better than the constant
        # size (at a near tie, rounding may pick the other in either code): given by both codes
        # alike (but at the edge of the evidence test), and equal to rounding.
        clear = read[..., None] & (f["J"] - f["J_ramp"] > 1e-4 * ee) & (g["J"] - g["J_ramp"] > 1e-4 * ee)
        given = [clear & (h["se_ramp"] > 0) for h in (f, g)]
        both = given[0] & given[1]
        assert both.sum() >= 20 and (given[0] ^ given[1]).sum() <= 2
        for key in ("a_ramp", "se_ramp"):
            np.testing.assert_allclose(f[key][both], g[key][both], rtol=1e-6, atol=1e-9, err_msg=key)
        # Where no label reads the fits (inactive, or in the warm-up: the kernel makes none there),
        # neither code gives the ramp a size.
        labelled = (np.arange(T) >= 200)[:, None, None]
        for h in (f, g):
            assert not ((h["se_ramp"] > 0) & ~read[..., None] & labelled).any()
    else:
        np.testing.assert_array_equal(f["J_ramp"], f["J"])
        for key in ("a_ramp", "se_ramp"):
            assert not f[key].any() and not g[key].any(), key
    # The joint fit over a few active samples is singular but for its ridge: rounding moves it there.
    posed = read & (f["n"] >= 10)
    for key in ("a_joint", "se_joint"):
        np.testing.assert_allclose(f[key][posed], g[key][posed], rtol=1e-6, atol=1e-9, err_msg=key)


def _offset_residuals(rng, offset, T=3000, gaps=False, sizes=(2.0, 4.0), switch=False):
    """Residuals ``(M, T, 2)`` of units whose healthy residual from sample 250 on holds ``offset``
    times their first signature (a healthy unit off the nominal one, active but within its
    band), then runs of large faults (``sizes`` times a signature) of any mode (abrupt or ramping
    in; with ``switch``, another mode from the run's middle on) or of a shape no model has; with
    ``gaps``, every residual 0 over the two samples before each (inactive samples). Also, per
    unit, the samples where a fault's residual changes: its onset, its ramp's end, its switch."""
    out, changes = [], []
    for n in [2, 4, 3]:
        changes.append([])
        e = rng.normal(size=(T, 2))
        d = 3 * rng.normal(size=(n - 1, T, 2))
        e[250:] += offset * d[0, 250:]
        for start in range(400, T - 300, 500):
            if gaps:
                e[start - 2 : start] = d[:, start - 2 : start] = 0.0
            seg = slice(start, start + int(rng.integers(100, 300)))
            if rng.integers(3) < 2:
                rise = rng.choice([1, 20])
                ramp = np.minimum(1.0, np.arange(1, seg.stop - seg.start + 1) / rise)[:, None]
                mode = np.full(seg.stop - seg.start, rng.integers(n - 1))
                if switch:
                    mode[len(mode) // 2 :] = (mode[0] + 1 + rng.integers(max(n - 2, 1))) % (n - 1)
                changes[-1] += [start, start + rise - 1, start + len(mode) // 2]
                size = rng.choice([-1, 1]) * rng.uniform(*sizes) * ramp
                e[seg] += size * d[mode, np.arange(seg.start, seg.stop)]
            else:
                e[seg] += 6 * np.sin(np.arange(T)[seg] / 3)[:, None]
        out += [e, *(e - d)]
    return np.stack(out), changes


@pytest.mark.parametrize(
    ("seed", "ramps", "offset", "cal", "trigger", "gaps"),
    [
        # Faults that leave only the noise and change mode halfway: the memory, explained until
        # then, restarts at the change point.
        (0, True, 0.3, {"envelope": 2.2}, "change", False),
        (1, False, 0.3, {"envelope": 2.2}, "change", False),
        # One the memory's first mode explains, within a wider band: the short window's jump does
        # where no change point is found, also after a few inactive samples (which leave the
        # memory as it was).
        (2, True, 0.8, {"band": 0.8}, "jump", False),
        (3, False, 0.8, {"band": 0.8}, "jump", False),
        (2, True, 0.8, {"band": 0.8}, "jump", True),
    ],
)
def test_the_compiled_restarts_give_the_numpy_labels(seed, ramps, offset, cal, trigger, gaps, monkeypatch):
    """Units whose memory is active before each fault (a healthy offset): the long memories
    restart at the changes, the same labels and fits whatever the blocks and in the numpy code."""
    rng = np.random.default_rng(seed)
    change = trigger == "change"
    raw, changes = _offset_residuals(
        rng, offset, gaps=gaps, sizes=(20.0, 30.0) if change else (2.0, 4.0), switch=change
    )
    T = raw.shape[1]

    def band_filter(restart):
        f = _band_filter(seed, False, ramps, restart=restart)
        for key, value in cal.items():
            setattr(f.cal, key, np.full_like(getattr(f.cal, key), value))
        return f

    fast, whole, slow = (band_filter(True) for _ in range(3))
    cuts = np.unique(np.r_[0, rng.integers(0, T, 15), T])
    got = np.concatenate([fast.step(raw[:, a:b]) for a, b in itertools.pairwise(cuts)])
    np.testing.assert_array_equal(got, whole.step(raw))
    kept, onsets, fits = [], [], []
    monkeypatch.setattr(ref, "band_restart", lambda *a: kept.append((a[1], a[2], a[3])) or RESTART(*a))
    # (unit, sample, samples back) of every change point looked for
    track = lambda self, f, u: onsets.append((u, self.t - 1, CHANGE_POINT(self, f, u))) or onsets[-1][-1]  # noqa: E731
    monkeypatch.setattr(ref, "band_change_point", track)
    want = []
    for i in range(T):  # the numpy code a sample at a time, its fits after each
        want.append(ref.band_step(slow, raw[:, i : i + 1]))
        fits.append(slow.fit)
    np.testing.assert_array_equal(got, np.concatenate(want))
    found = [o for o in onsets if o[2]]
    assert set(found) <= set(kept)  # each restarted from its change point
    if change:
        assert len(found) >= 3
        for u, t, k in found:  # the samples kept: none from before the fault's last change, and
            # short of a short memory, from that change on (or from an earlier restart after it)
            last = max(c for c in changes[u] if c <= t)
            after = [t0 - n + 1 for v, t0, n in kept if v == u and last <= t0 - n + 1 and t0 < t]
            assert t - k + 1 >= last and (k == 10 or t - k + 1 == max([last, *after]))
    else:  # the rest of the restarts, from the last short window
        assert len(kept) > len(found) and [r[2] for r in kept].count(3) > [o[2] for o in found].count(3)
    assert (got != band_filter(False).step(raw)).any()  # and that changed labels
    f = band_filter(True).fits(raw)
    read = f["active"] & (np.arange(T) >= 200)[:, None]
    for key in ("n", "ee", "a", "se"):
        g = np.array([fit[key] for fit in fits])
        np.testing.assert_allclose(f[key][read], g[read], rtol=1e-7, atol=1e-9, err_msg=key)
    ee = np.maximum(f["ee"], 1e-12)[..., None]
    g = np.array([fit["J_ramp"] for fit in fits])
    np.testing.assert_allclose((f["J_ramp"] / ee)[read], (g / ee)[read], atol=1e-8, err_msg="J_ramp")


RESTART, CHANGE_POINT = ref.band_restart, ref.band_change_point


@pytest.mark.parametrize(("fault", "want"), [(2, 0), (3, 3), (7, 7), (10, 10), (15, 10)])
def test_the_change_point_is_where_one_fault_explains_every_sample_since(fault, want):
    """One fault model, its signature of unit energy: the last ``fault`` samples a size 5 of it
    (exactly: it leaves nothing), the older ones a residual it does not explain. The change point
    is the fault's first sample, from a short window (3) to a short memory (10) back."""
    Lm, Ls, Lw, F = 20, 10, 3, 1
    ring = np.zeros((Lm, 1, 2 * F + 2))
    pm = 13  # the ring slot of the last sample
    for back in range(Lm):  # rows (e.d, d.d, |e|^2, active)
        ring[(pm - back) % Lm, 0] = [5.0, 1.0, 25.0, 1.0] if back < fault else [0.0, 1.0, 25.0, 1.0]
    args = (np.zeros(F), np.full(F, 0.1), np.full((1, F), 0.5), np.array([[[-np.inf, np.inf]]]), 2.0, 1.2, 1.0, 0.005)
    assert _change_point(0, pm, Lm, Ls, Lw, F, F, ring, *args) == want
    # Not where the long memory's fit is already that size (no change).
    assert _change_point(0, pm, Lm, Ls, Lw, F, F, ring, np.full(F, 5.0), *args[1:]) == 0
