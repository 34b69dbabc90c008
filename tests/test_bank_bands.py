"""The size-band decisions of the fault model bank on hand-made residuals: the joint fit of a
unit's signatures, sizes a fault cannot have, the long window and the start of an alarm."""

from types import SimpleNamespace

import numpy as np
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


def _filter(sign=(0.0, 0.0, 0.0), band=0.1, envelope=0.5, envelope_long=0.4, label_of=(0, 1, 2, 3), **over):
    """One unit, a healthy model and three fault models (residual rows 0..3), naming the modes
    ``label_of`` (the models of a mode's other sizes name it too)."""
    layout = SimpleNamespace(
        base=np.array([0]), unit_of=np.array([0, 0, 0, 0]), label_of=np.array(label_of), size_sign=np.array([sign])
    )
    cal = BandCalibration(
        noise_power=np.ones(1), envelope=np.array([envelope]), spread_envelope=np.array([envelope]),
        band=np.full((1, 3), band), band_short=np.full((1, 3), band), envelope_long=np.array([envelope_long]),
        band_joint=np.full((1, 3), band),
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


def test_a_size_the_fault_cannot_have_is_no_candidate():
    """A one-sided mode (a share lost) fitted at a negative size explains nothing."""
    rng = np.random.default_rng(2)
    d = rng.normal(size=(3, T)) * 5
    e = -0.6 * d[0] + 0.05 * rng.normal(size=T)
    both = _filter().step(_raw(e, d, rng))
    one_sided = _filter(sign=(1.0, 0.0, 0.0)).step(_raw(e, d, rng))
    assert (both[ONSET + 10 :, 0] == 1).mean() > 0.95
    assert not (one_sided[WARMUP:, 0] == 1).any()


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


@pytest.mark.parametrize("gap", [5, 150])
def test_an_alarm_keeps_its_start_through_a_gap_shorter_than_the_memory(gap):
    """Unit 0 alarms first, drops out for ``gap`` samples, and unit 1 alarms meanwhile, three
    times weaker: unit 0 stays the first alarm (unit 1 explained away) through a short gap; after
    a gap as long as the memory it is a new alarm."""
    layout = SimpleNamespace(models=[np.arange(3), np.arange(3)])
    f = SimpleNamespace(
        models=layout.models, unknown=np.array([3, 3]), began=np.full(2, -1), quiet=np.zeros(2, np.int64), t_first=0,
        s=SimpleNamespace(explain_away=3.0, memory=100),
    )  # fmt: skip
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
