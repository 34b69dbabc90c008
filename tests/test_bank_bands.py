"""The size-band decisions of the fault model bank on hand-made residuals: the joint fit of a
unit's signatures, sizes a fault cannot have, the long window and the start of an alarm."""

from types import SimpleNamespace

import numpy as np
import numpy_reference as ref
import pytest

from agents.bank.bands import BandCalibration, BandFilter, BandSettings

T, WARMUP, ONSET = 600, 100, 200


def _settings(**over):
    base = dict(
        window=3, memory=100, short_memory=20, margin=1.3, z=2.0, band_margin=1.2, explained=0.2,
        unknown_margin=3.0, hold=3, explain_away=None, joint=False, active_long=False,
        warmup=WARMUP, noise_from=10, noise_to=WARMUP,
    )  # fmt: skip
    return BandSettings(**{**base, **over})


def _filter(
    size_range=((-np.inf, np.inf),) * 3, band=0.1, envelope=0.5, envelope_long=0.4, label_of=(0, 1, 2, 3), **over
):
    """One unit, a healthy model and three fault models (residual rows 0..3), naming the modes
    ``label_of`` (the models of a mode's other sizes name it too)."""
    layout = SimpleNamespace(
        base=np.array([0]),
        unit_of=np.array([0, 0, 0, 0]),
        label_of=np.array(label_of),
        size_range=np.array([size_range], float),
    )
    cal = BandCalibration(
        noise_power=np.ones(1), envelope=np.array([envelope]), spread_envelope=np.array([envelope]),
        band=np.full((1, 3), band), band_short=np.full((1, 3), band), envelope_long=np.array([envelope_long]),
        band_joint=np.full((1, 3), band), band_ramp=np.full((1, 3), band),
    )  # fmt: skip
    return BandFilter(layout, cal, _settings(**over), None)


def _raw(e, signatures, rng):
    """Model residuals ``(M, T, 1)`` for a fault's residual ``e`` from ``ONSET`` on (unit noise
    before, which sets the episode's noise) and signatures ``d_m`` (``r_m = e - d_m``)."""
    e = np.where(np.arange(T) >= ONSET, e, rng.normal(size=T) * 0.3)
    return np.stack([e, *(e - d for d in signatures)])[..., None]


def _signatures(rng):
    s = rng.normal(size=(3, T))
    s[1] = 0.9 * s[0] + 0.45 * s[1]  # two signatures alike (a bias and a gain at one operating point)
    return 5 * s


def test_the_joint_fit_gives_each_signature_its_own_size():
    rng = np.random.default_rng(0)
    d = _signatures(rng)
    e = 0.5 * d[0] - 0.8 * d[1] + 0.1 * rng.normal(size=T)
    f = _filter(joint=True).fits(_raw(e, d, rng))
    np.testing.assert_allclose(f["a_joint"][-1, 0], [0.5, -0.8, 0.0], atol=0.02)
    assert (f["se_joint"][-1, 0] < 0.1).all()  # at least the noise floor: one noise unit over the memory
    assert abs(f["a"][-1, 0, 0] - 0.5) > 0.2  # a fit of one signature alone takes the other's share


def test_a_mode_is_a_candidate_where_only_its_joint_size_leaves_the_band():
    """The residual lies along signature 0, but signature 1 alone fits it at a size inside its
    band; the joint fit then says it is mode 0 alone (the lost loop gain of an amplifier whose
    gain spread looks like it)."""
    rng = np.random.default_rng(1)
    d = _signatures(rng)
    e = 0.6 * d[0] + 0.05 * rng.normal(size=T)
    band = 2.0  # every single-fit size is inside it
    plain = _filter(band=band).step(_raw(e, d, rng))
    joint = _filter(band=band, joint=True)
    joint.cal.band_joint[:] = 0.1  # the healthy units' joint sizes stay small
    labels = joint.step(_raw(e, d, rng))
    assert not np.isin(plain[WARMUP:], [1, 2, 3]).any()  # no fault label (unknown: nothing fits)
    assert (labels[ONSET + 10 :, 0] == 1).mean() > 0.95


@pytest.mark.parametrize("size", [-0.6, 5.0])
def test_a_size_the_fault_cannot_have_is_no_candidate(size):
    """A one-sided mode (a share lost) fitted at a negative size, or a mode fitted beyond its
    range's far end (a gain below zero), explains nothing; within the range it is the fault."""
    rng = np.random.default_rng(2)
    d = rng.normal(size=(3, T)) * 5
    e = size * d[0] + 0.05 * rng.normal(size=T)
    free = _filter().step(_raw(e, d, rng))
    bounded = _filter(size_range=((0.0, 4.0), (-np.inf, np.inf), (-np.inf, np.inf))).step(_raw(e, d, rng))
    inside = _filter(size_range=((-1.0, 6.0), (-np.inf, np.inf), (-np.inf, np.inf))).step(_raw(e, d, rng))
    assert (free[ONSET + 10 :, 0] == 1).mean() > 0.95
    assert (inside[ONSET + 10 :, 0] == 1).mean() > 0.95
    assert not (bounded[WARMUP:, 0] == 1).any()


@pytest.mark.parametrize("rise", [1, 40])
def test_a_ramping_fault_is_named_by_its_ramp_not_by_a_signature_that_grows(rise):
    """A bias (a constant signature) ramping in over 40 samples, beside a gain whose signature
    grows with its output: at one size over the memory the gain follows the ramp better and was
    named; fitted at its best ramp, the bias is. An abrupt bias is named either way."""
    rng = np.random.default_rng(3)
    t = np.arange(T)
    d = np.stack([np.full(T, 5.0), 5.0 + np.clip(t - ONSET, 0, None) / 16.0, 5.0 * rng.normal(size=T)])
    e = 0.8 * np.clip((t - ONSET + 1) / rise, 0, 1) * d[0] + 0.05 * rng.normal(size=T)
    constant, ramps = (_filter(ramps=r).step(_raw(e, d, rng))[ONSET:, 0] for r in (False, True))
    assert (ramps == 1).mean() > 0.85 and (ramps == 2).mean() < 0.1
    if rise == 1:
        np.testing.assert_array_equal(constant, ramps)
    else:
        assert (constant == 2).mean() > 0.15


def test_an_incipient_fault_is_named_at_its_size_now_not_its_mean_over_the_memory():
    """A bias ramping in over 150 samples to a size just beyond its band: over the memory the
    constant size is the ramp's mean, below its size now, and names the fault only some 50
    samples after the ramp's size now leaves the band (the short memory's band is wider); an
    offset inside the band (abrupt: its best ramp is the constant size) is named by neither."""
    rng = np.random.default_rng(7)
    t = np.arange(T)
    d = np.stack([np.full(T, 20.0), 20.0 * rng.normal(size=T), 20.0 * rng.normal(size=T)])
    e = 0.35 * np.clip((t - ONSET + 1) / 150, 0, 1) * d[0] + 0.05 * rng.normal(size=T)

    def first(band_ramp, e):
        banks = [_filter(band=0.2, ramps=True) for _ in range(2)]
        for bank in banks:
            bank.cal.band_short[:] = 0.5  # a short memory's healthy sizes spread wider (fewer samples)
            bank.cal.band_ramp[:] = band_ramp
        raw = _raw(e, d, rng)
        labels = banks[0].step(raw)[:, 0]
        np.testing.assert_array_equal(labels, ref.band_step(banks[1], raw)[:, 0])  # the numpy reference's
        assert not np.isin(labels[ONSET:], [2, 3]).any()
        return int(np.argmax(labels == 1)) if (labels == 1).any() else None

    now, mean = first(0.2, e), first(np.inf, e)
    assert now is not None and mean is not None and ONSET + 80 < now < mean - 30
    offset = np.where(t >= ONSET, 0.15 * d[0], 0.0) + 0.05 * rng.normal(size=T)
    assert first(0.2, offset) is None and first(np.inf, offset) is None


def test_a_ramp_gives_its_size_once_it_has_risen_and_at_least_the_noise_in_its_error():
    """The compiled ramp fit on a noise-free ramp of rise 32 to a size of 20 (a unit signature):
    while it rises every longer ramp fits it as well, and the shortest of them has not risen, so no
    size is given; once it has, the size is 20 and its error the noise floor's (the fit leaves
    nothing, the error does not vanish)."""
    from agents.bank.band_kernel import _ramp_left
    from agents.common.ramps import RISES

    L, size, rise = 100, 20.0, 32.0
    P = int(np.ceil(RISES.max())) - 1

    def fit_at(age):
        k = np.arange(age + 1)
        e = size * np.minimum(1.0, (k + 1) / rise)  # e.d with d = 1 at every sample
        prefix = np.stack([np.cumsum(e), np.cumsum((k + 1) * e), k + 1.0, np.cumsum((k + 1.0) ** 2)], -1)
        prefix = np.vstack([prefix, np.zeros((P - len(prefix), 4))])
        held = e[max(age - L + 1, 0) :]  # the memory's samples of the run
        m_ee, S_ed, S_dd = (held**2).sum() / L, held.sum(), float(len(held))
        J = max(m_ee - (S_ed / L) ** 2 / (S_dd / L), 0.0)
        fit, share = np.zeros(2), len(held) / L
        left = _ramp_left(J, m_ee, S_ed, S_dd, L, age, prefix, RISES, True, 1.0, share, fit)
        w = np.minimum(1.0, (np.arange(age + 1)[max(age - L + 1, 0) :] + 1) / rise)
        return J, left, fit, np.sqrt(1.0 / (share * (w**2).sum()))

    J, left, fit, _ = fit_at(20)
    assert left < 1e-9 * J and (fit == 0).all()  # fitted, but not yet risen
    J, left, fit, floor = fit_at(60)
    assert left < 1e-9 * J
    np.testing.assert_allclose(fit, [size, floor], rtol=1e-9)


def test_the_long_window_marks_a_small_persistent_residual_active():
    rng = np.random.default_rng(3)
    d = rng.normal(size=(3, T))
    d[0] = 1.0  # a bias's signature: a constant
    e = rng.normal(size=T) * 0.5
    e[300:] += 1.2
    e[:ONSET] = 0  # under the short window's envelope at most samples, not over a hundred
    short = _filter(envelope=4.0).fits(_raw(e, d, rng))["active"][:, 0]
    both = _filter(envelope=4.0, active_long=True).fits(_raw(e, d, rng))["active"][:, 0]
    assert short[400:].mean() < 0.5
    assert both[400:].mean() > 0.95
    assert not both[WARMUP:300].any()


def test_the_long_window_lets_go_of_a_fault_that_has_ended():
    """A large fault along signature 0 from ONSET for 150 samples, then noise: with the long
    window on, the unit is healthy again within the short window and the hold, not after a
    whole memory of the fault's old samples (whose fits would still name it); a small
    persistent residual after it stays active."""
    rng = np.random.default_rng(6)
    d = rng.normal(size=(3, T)) * 5
    end = ONSET + 150
    e = rng.normal(size=T) * 0.3
    e[ONSET:end] += 2.0 * d[0, ONSET:end]
    labels = _filter(active_long=True).step(_raw(e, d, rng))
    assert (labels[ONSET + 10 : end, 0] == 1).mean() > 0.95
    assert not labels[end + 20 :, 0].any()  # the memory (100 samples) still holds the fault to end + 100
    small = e.copy()
    small[end:] += 0.8  # a persistent residual under the short window's envelope, over the long one's
    active = _filter(envelope=4.0, active_long=True).fits(_raw(small, d, rng))["active"][:, 0]
    assert active[end + 150 :].mean() > 0.95


def test_a_baseline_unit_takes_its_warm_up_offset_as_its_zero():
    """A healthy unit held off the nominal one from the start (a constant offset along the bias
    signature 0, what a sensor's model sees in a unit of another mass) is a fault to the bank,
    but not with its warm-up mean as its zero; a change from that zero at ONSET still is."""
    rng = np.random.default_rng(7)
    d = rng.normal(size=(3, T)) * 5
    d[0] = 1.0
    e = 0.3 * rng.normal(size=T) + 2.0 + 3.0 * (np.arange(T) >= ONSET)
    raw = np.stack([e, *(e - x for x in d)])[..., None]
    plain = _filter(band=0.5, memory=30, short_memory=6).step(raw)
    # the zero from samples 30-59: by the warm-up's end a memory of 30 holds zeroed samples only
    zeroed = _filter(band=0.5, baseline=(0,), zero_from=30, zero_to=60, memory=30, short_memory=6).step(raw)
    assert (plain[WARMUP + 10 : ONSET, 0] == 1).mean() > 0.95
    assert not zeroed[WARMUP:ONSET, 0].any()
    assert (zeroed[ONSET + 10 :, 0] == 1).mean() > 0.95
    # The zero is the mean of the samples not void (exactly 0: an output at its rail), which stay
    # void; cut into blocks around the zero's end, the residuals come out the same.
    raw[:, 40:45] = raw[:, 300:305] = 0.0
    f = _filter(baseline=(0,), zero_from=30, zero_to=60)
    t = np.arange(T)
    whole = f._from_zero(raw, t)
    np.testing.assert_allclose(f.zero[0], np.r_[raw[0, 30:40], raw[0, 45:60]].mean(axis=0))
    assert (whole[:, 300:305] == 0).all() and (whole[:, :60] == raw[:, :60]).all()
    np.testing.assert_allclose(whole[:, 60:300], raw[:, 60:300] - f.zero[0])
    g = _filter(baseline=(0,), zero_from=30, zero_to=60)
    parts = [g._from_zero(raw[:, a:b], t[a:b]) for a, b in ((0, 59), (59, 60), (60, 61), (61, T))]
    np.testing.assert_array_equal(np.concatenate(parts, axis=1), whole)


def _two_units(explains=(True, True)):
    """The explain-away's state of two units of two fault modes each (unknown: 3), memory 100."""
    return SimpleNamespace(
        models=[np.arange(3), np.arange(3)], unknown=np.array([3, 3]), began=np.full(2, -1),
        named=np.zeros(2, bool), explains=np.array(explains), quiet=np.zeros(2, np.int64), t_first=0,
        s=SimpleNamespace(explain_away=3.0, memory=100),
    )  # fmt: skip


def test_an_unknown_explains_nothing_away():
    """Unit 0 shows first as unknown, unit 1 names a fault later, ten times weaker (a sensor
    signal lost slowly, whose loop moves the rotor under the coils first): unit 1 keeps its
    label; a named fault on unit 0 instead explains it away, unless unit 0 explains nothing."""
    f = _two_units()
    labels = np.zeros((100, 2), np.int64)
    labels[:, 0], labels[20:, 1] = 3, 1
    evidence = np.tile([10.0, 1.0], (100, 1))
    np.testing.assert_array_equal(BandFilter._explain_away(f, labels, evidence), labels)
    labels[:, 0] = 2
    assert not BandFilter._explain_away(_two_units(), labels, evidence)[:, 1].any()
    unexplaining = _two_units(explains=(False, True))  # unexplaining_units: unit 0's alarms explain nothing away
    np.testing.assert_array_equal(BandFilter._explain_away(unexplaining, labels, evidence), labels)


@pytest.mark.parametrize("gap", [0, 150])
def test_an_alarm_that_began_unknown_begins_again_at_its_first_name(gap):
    """Unit 0 is unknown from sample 0, unit 1 names a fault from 20 on, unit 0 names one from 40
    on, ten times stronger: unit 0's alarm begins at 40, after unit 1's, which keeps its label.
    With a gap as long as the memory before unit 0's unknown (after a first named alarm), the
    old name is forgotten too: the same again."""
    n = gap + 100
    labels = np.zeros((n, 2), np.int64)
    if gap:
        labels[:10, 0] = 2  # an earlier alarm of unit 0 that named a fault, then quiet for the gap
    start = 10 + gap if gap else 0
    labels[start:, 0] = 3
    labels[start + 20 :, 1] = 1
    labels[start + 40 :, 0] = 2
    evidence = np.tile([10.0, 1.0], (n, 1))
    out = BandFilter._explain_away(_two_units(), labels, evidence)
    np.testing.assert_array_equal(out[:, 1], labels[:, 1])


@pytest.mark.parametrize("gap", [5, 150])
def test_an_alarm_keeps_its_start_through_a_gap_shorter_than_the_memory(gap):
    """Unit 0 alarms first, drops out for ``gap`` samples, and unit 1 alarms meanwhile, three
    times weaker: unit 0 stays the first alarm (unit 1 explained away) through a short gap; after
    a gap as long as the memory it is a new alarm."""
    f = _two_units()
    n = 100 + gap + 50
    labels = np.zeros((n, 2), np.int64)
    labels[:, 1] = 1
    labels[:, 1][:50] = 0  # unit 1 from sample 50 on
    labels[:100, 0] = labels[100 + gap :, 0] = 2  # unit 0 from 0, with a gap
    evidence = np.tile([9.0, 1.0], (n, 1))
    out = BandFilter._explain_away(f, labels, evidence)
    assert not out[50:100, 1].any()  # explained away by the earlier, stronger alarm
    if gap < f.s.memory:
        assert not out[100 + gap :, 1].any()  # unit 0 is back: still the first alarm
    else:
        assert out[100 + gap :, 1].all()  # unit 0's new alarm came after unit 1's


@pytest.mark.parametrize("F", [1, 2, 3, 5])
def test_the_small_inverses_are_lapacks(F):
    from agents.bank.band_kernel import _inv_small

    rng = np.random.default_rng(F)
    for _ in range(20):
        X = rng.normal(size=(8, F))
        A, inv = X.T @ X + 1e-3 * np.eye(F), np.zeros((F, F))
        _inv_small(A, F, inv)
        np.testing.assert_allclose(inv, np.linalg.inv(A), rtol=1e-9, atol=1e-12)


def test_the_joint_sizes_of_signatures_alike_do_not_hang_on_rounding():
    """Two signatures alike to one part in a million (a sensor's gain and partial loss of signal,
    the same physics): a change of the residuals in their twelfth digit, what another order of
    summation makes, must not move the joint fit's largest healthy size (what a band is made of)."""
    rng = np.random.default_rng(5)
    d = rng.normal(size=(3, T)) * 5
    d[1] = d[0] * (1 + 1e-6 * rng.normal(size=T))
    e = 0.3 * d[0] + 0.5 * rng.normal(size=T)  # a healthy unit of the spread: a small share of one

    def largest(raw):
        f = _filter(joint=True).fits(raw)
        low = np.abs(f["a_joint"]) - 2.0 * f["se_joint"]
        return np.where(f["active"][..., None], low, 0.0)[WARMUP:].max(axis=0)[0]

    raw = _raw(e, d, rng)
    nudged = raw * (1 + 1e-12 * rng.normal(size=raw.shape))
    np.testing.assert_allclose(largest(nudged), largest(raw), rtol=1e-3, atol=1e-6)


def test_a_model_of_another_size_names_its_mode_and_stays_out_of_the_joint_fit():
    """Models 1 and 2 are two modes at their default sizes, model 3 mode 1 at another size
    (``size_levels``): a residual along model 3's signature is labelled mode 1, never 3 (the
    unit's unknown is 3: one past its modes); the joint fit takes models 1 and 2 only."""
    rng = np.random.default_rng(4)
    d = rng.normal(size=(3, T)) * 5
    e = 0.7 * d[2] + 0.05 * rng.normal(size=T)
    plain = _filter().step(_raw(e, d, rng))
    assert (plain[ONSET + 10 :, 0] == 3).mean() > 0.95  # three modes: model 3's own label
    levelled = _filter(label_of=(0, 1, 2, 1), joint=True)
    f = levelled.fits(_raw(e, d, rng))
    assert (f["raw_labels"][ONSET + 10 :, 0] == 3).mean() > 0.95  # the kernel picks model 3 ...
    labels = _filter(label_of=(0, 1, 2, 1), joint=True).step(_raw(e, d, rng))
    assert (labels[ONSET + 10 :, 0] == 1).mean() > 0.95  # ... which names mode 1
    everything = _filter(joint=True).fits(_raw(e, d, rng))["a_joint"][-1, 0]
    np.testing.assert_allclose(everything, [0, 0, 0.7], atol=0.02)  # all three signatures: model 3 takes it
    assert (f["a_joint"][ONSET + 10 :, 0, 2] == 0).all()  # models 1 and 2 alone: it is left out
    assert np.abs(f["a_joint"][-1, 0, :2]).max() > 0.001
    unknown = _filter(label_of=(0, 1, 2, 1), envelope=0.01, band=1e3).step(_raw(5 * rng.normal(size=T), d, rng))
    assert set(np.unique(unknown[WARMUP:, 0])) <= {0, 3}  # nothing explains it: unknown is 3
    assert (unknown[ONSET:, 0] == 3).mean() > 0.9


@pytest.mark.parametrize("label_of", [(0, 1, 2, 3), (0, 2, 1, 1)])
@pytest.mark.parametrize("wiggle", [0.1, 2.0])
def test_the_mode_named_stays_until_another_leaves_clearly_less(wiggle, label_of):
    """A bias (a constant signature) named for 150 samples while a gain's signature (the constant
    plus a wiggle, an output that moves) fits badly; then its output barely moves and the residual
    is what the gain leaves, which the bias fits nearly: the best fit alone swaps the label to the
    gain; kept, the bias stays while the gain leaves less than ``keep`` noise variances over the
    memory below it (0.3 here), not where it leaves far less. Modes named through ``label_of``
    (the second layout: the gain's mode has two models)."""
    rng = np.random.default_rng(4)
    t = np.arange(T)
    switch = ONSET + 150
    moves = np.where(t < switch, 2.0, wiggle) * np.sin(t / 7.0)
    d = np.stack([np.full(T, 5.0), 5.0 + moves, 5.0 * rng.normal(size=T)])
    e = np.where(t < switch, 0.8 * d[0], 0.8 * d[1]) + 0.05 * rng.normal(size=T)
    raw = _raw(e, d, rng)
    bias, gain = label_of[1], label_of[2]
    free, kept = (_filter(keep=k, label_of=label_of).step(raw)[:, 0] for k in (0.0, 8.0))
    assert (free[ONSET + 10 : switch] == bias).mean() > 0.95 and (free[switch + 100 :] == gain).mean() > 0.95
    np.testing.assert_array_equal(kept[:switch], free[:switch])
    if wiggle < 1:
        assert (kept[ONSET + 10 :] == bias).mean() > 0.95
    else:  # a little later than the best fit alone: the gain's lead builds up as the memory turns over
        assert (kept[switch + 100 :] == gain).mean() > 0.95 and (kept[switch:] != free[switch:]).sum() < 20
    reference = ref.band_step(_filter(keep=8.0, label_of=label_of), raw)[:, 0]
    np.testing.assert_array_equal(kept, reference)  # the numpy reference's
