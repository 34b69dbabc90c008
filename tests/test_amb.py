"""AMB-v0: the physics against the design's analytic values, fault signatures, the env contract."""

import re

import gymnasium as gym
import matplotlib.image
import numpy as np
import pytest
import scipy.optimize
import scipy.signal
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fdd_envs import FaultSpec
from fdd_envs.amb import physics as phys
from fdd_envs.amb.env import AMB
from fdd_envs.amb.physics import AMBParams

from conftest import check_env_contract, play

AMB_ID = "fdd_envs/AMB-v0"
P = AMBParams()
X_M, U1, U2, I1, I2, V1, V2 = range(7)
LOOP = P.k_c / (P.k_c + P.resistance)  # steady current / reference of the current loop


def run(faults=(), seed=0, **kw):
    """One episode: signals (T, 8), truth, the last info and the final plant state."""
    env = gym.make(AMB_ID, **{"snr_db": None, **kw})
    signals, truth, _, infos = play(env, seed=seed, faults=list(faults))
    return signals.astype(np.float64), truth, infos[-1], env.unwrapped._sim.state[0]


@pytest.fixture(scope="module")
def healthy():
    return run()


def one_step(x: float, i1: float, i2: float) -> float:
    """Acceleration of the rotor at position ``x`` and currents ``i1, i2`` (one plant step)."""
    s = phys.initial_state(P, 1)[0]
    s[phys.X], s[phys.V], s[phys.I1], s[phys.I2] = x, 0.0, i1, i2
    s[phys.PHASE] = 1.0  # not a controller tick
    state, _ = phys.plant_sample(tuple(s), (0, 0.0) * 5, (0.0,) * 8, 0.0, phys.kernel(P))
    return state[phys.V] / P.dt


def test_linearised_model_matches_design_values():
    assert P.k_m == pytest.approx(7.84e-6, rel=1e-3)
    assert P.inductance == pytest.approx(33.9e-3, rel=1e-3)
    assert P.k_i == pytest.approx(188.0, rel=0.01)
    assert P.open_loop_pole == pytest.approx(341.0, rel=0.01)
    assert P.i_c == pytest.approx(0.261, rel=0.01)
    # The nonlinear force of the plant step, differentiated numerically at the levitated point.
    ia, ib, h = P.i0 + P.i_c, P.i0 - P.i_c, 1e-7
    assert one_step(0.0, ia, ib) == pytest.approx(0.0, abs=1e-6)  # the weight is carried
    k_x = P.mass * (one_step(h, ia, ib) - one_step(-h, ia, ib)) / (2 * h)
    assert np.sqrt(k_x / P.mass) == pytest.approx(341.0, rel=0.01)
    dc = 1e-6
    k_i = P.mass * (one_step(0.0, ia + dc, ib - dc) - one_step(0.0, ia - dc, ib + dc)) / (2 * dc)  # dF/di_c
    assert k_i == pytest.approx(188.0, rel=0.01)


def test_healthy_steady_currents_match_the_force_balance(healthy):
    signals = healthy[0]
    i1, i2 = signals[-2000:, I1].mean(), signals[-2000:, I2].mean()
    # i_j = LOOP (i0 +- u_c) and k_m LOOP^2 4 i0 u_c / s0^2 = m g: i1 - i2 = 2 i_c / LOOP.
    assert i1 - i2 == pytest.approx(2 * P.i_c / LOOP, rel=0.01)
    assert i1 + i2 == pytest.approx(2 * LOOP * P.i0, rel=0.01)
    assert i1 == pytest.approx(P.i0 + P.i_c, rel=0.01) and i2 == pytest.approx(P.i0 - P.i_c, rel=0.01)


@pytest.mark.parametrize("snr_db", [80.0, 55.0])
def test_healthy_lift_off_settles_without_touchdown(snr_db):
    signals, _, info, state = run(snr_db=snr_db)
    x = signals[:, X_M]
    lift = np.argmax(x > -P.clearance + 5e-6)
    assert 700 < lift < 1200  # ~9.5 ms: leaves the backup bearing as the reference ramps
    assert info["lifted"] and info["touchdown"] == -1
    assert np.abs(x[5000:].mean()) < 0.5e-6  # settled at the reference by the warm-up's end
    assert np.abs(x[5000:]).max() < 4e-6 if snr_db == 55 else np.abs(x[5000:]).max() < 1e-6
    assert abs(state[phys.X]) < 2e-6


def signature(component, mode, magnitude=None, **kw):
    spec = FaultSpec(component, mode, onset=6000, duration=9000, magnitude=magnitude)
    return run([spec], **kw)


@pytest.mark.parametrize("fault", [("pa1", "failure"), ("act1", "open_circuit")])
def test_amplifier_failure_and_open_coil_drop_the_rotor(fault):
    signals, truth, info, _ = signature(*fault)
    assert 6000 < info["touchdown"] < 9000 and info["lifted"]
    end = min(info["touchdown"], len(signals))  # up to the touchdown
    if fault[0] == "pa1":  # the dead amplifier gives no voltage; the coil current decays
        assert np.abs(signals[6000:end, V1]).max() < 1e-9
        assert signals[end - 1, I1] > 0.3
    else:  # the open coil carries no current; the amplifier's loop sits at its rail
        assert np.abs(signals[6100:end, I1]).max() < 1e-3
        np.testing.assert_allclose(signals[6100:end, V1], P.v_bus)
    assert (truth[6000:end, 1 if fault[0] == "pa1" else 3] == 1).all()


def test_touchdown_terminates_unless_told_not_to():
    spec = [FaultSpec("pa1", "failure", onset=6000, duration=9000)]
    env = gym.make(AMB_ID, snr_db=None)
    signals, _, _, infos = play(env, faults=spec)
    assert len(signals) < 9000 and infos[-1]["touchdown"] > 0
    env = gym.make(AMB_ID, snr_db=None, terminate_on_touchdown=False)
    signals, _, _, infos = play(env, faults=spec)
    assert len(signals) == 15000 and infos[-1]["touchdown"] > 0
    assert signals[-1, X_M] == pytest.approx(-P.clearance, abs=20e-6)  # resting on the bearing


def test_pa_gain_and_equal_short_differ_only_in_the_current():
    gain, *_ = signature("pa1", "gain", 0.8)
    short, *_ = signature("act1", "short_circuit", 0.2)
    w = slice(8000, 15000)
    for k in (X_M, U1, U2, I2):
        assert gain[w, k].mean() == pytest.approx(short[w, k].mean(), rel=2e-3, abs=1e-8)
    # Same force: k_m (0.8 i)^2 with the gain fault, (1 - 0.2)^2 k_m i^2 with the short.
    assert gain[w, I1].mean() / short[w, I1].mean() == pytest.approx(0.8, rel=2e-3)


def test_pa_bias_in_either_amplifier_same_currents_opposite_commands(healthy):
    b1, *_ = signature("pa1", "bias", 0.3)
    b2, *_ = signature("pa2", "bias", 0.3)
    w, h = slice(10000, 15000), healthy[0]
    # Either way i_ref = (u0 + u_c + b, u0 - u_c) or (u0 + u_c, u0 - u_c + b): the force balance
    # fixes i1 - i2 and the sum carries the bias, so the currents agree and u_c differs by b.
    for k in (I1, I2):
        assert b1[w, k].mean() == pytest.approx(b2[w, k].mean(), rel=1e-4)
    assert (b1[w, I1] + b1[w, I2]).mean() == pytest.approx(LOOP * (2 * P.i0 + 0.3), rel=1e-3)
    assert b2[w, U1].mean() - b1[w, U1].mean() == pytest.approx(0.3, rel=1e-3)
    assert b1[w, U1].mean() < h[w, U1].mean() < b2[w, U1].mean()
    # The transient goes the other way: up with PA1's extra current, down with PA2's.
    assert b1[6000:6500, X_M].max() > 5e-6 and b2[6000:6500, X_M].min() < -5e-6


def test_sensor_bias_shifts_the_true_position_not_the_measured(healthy):
    signals, _, _, state = signature("sensor", "bias", 20e-6)
    assert state[phys.X] == pytest.approx(-20e-6, abs=0.5e-6)
    assert np.abs(signals[12000:, X_M]).max() < 0.5e-6
    # Off the centre the force balance needs other currents: that is what gives it away.
    assert abs(signals[12000:, I1].mean() - healthy[0][12000:, I1].mean()) > 0.01


ZERO_AT_CENTRE = {"params": {"sensor_zero": 0.0}}  # the transducer reads the deviation from the centre
ZERO_AT_REST = {"params": {"sensor_zero": P.clearance}}  # the dissertation's d(k), the default


def test_moderate_sensor_gain_at_the_centre_zero_shows_only_in_the_dynamics():
    h = run(**ZERO_AT_CENTRE)
    signals, _, info, state = signature("sensor", "gain", 1.3, **ZERO_AT_CENTRE)
    h, w = h[0], slice(12000, 15000)
    assert info["touchdown"] == -1 and abs(state[phys.X]) < 1e-7
    for k in (X_M, U1, I1, V1):
        assert signals[w, k].mean() == pytest.approx(h[w, k].mean(), rel=1e-4, abs=1e-9)
    assert np.abs(signals[6000:7000, X_M] - h[6000:7000, X_M]).max() > 0  # a transient at onset


def test_sensor_malfunction_at_the_centre_zero_opens_the_loop():
    signals, _, info, _ = signature("sensor", "malfunction", **ZERO_AT_CENTRE)
    assert np.abs(signals[6000 : info["touchdown"], X_M]).max() < 1e-9
    assert 6000 < info["touchdown"] < 10000


def test_sensor_zero_changes_nothing_healthy(healthy):
    assert P.sensor_zero == P.clearance  # the default
    np.testing.assert_allclose(run(**ZERO_AT_CENTRE)[0], healthy[0], rtol=0, atol=1e-9)  # (x + z) - z: rounding


def test_sensor_gain_with_its_zero_at_rest_moves_the_rotor():
    """x_m = g (x + z) - z: at first a jump of (g - 1) z, then the loop brings x_m back to the
    reference, x = -(g - 1) z / g (58 um low at g = 1.3); at the centre zero it stays put."""
    g, z = 1.3, P.clearance
    signals, _, info, state = signature("sensor", "gain", g, **ZERO_AT_REST)
    assert signals[6001:6011, X_M].mean() == pytest.approx((g - 1) * z, rel=0.05)
    assert state[phys.X] == pytest.approx(-(g - 1) * z / g, rel=0.02)
    assert np.abs(signals[12000:, X_M]).max() < 1e-6 and info["touchdown"] == -1


@pytest.mark.parametrize("g", [1.3, 0.8])
def test_settled_sensor_gain_is_the_bias_that_holds_the_rotor_where_it_does(g):
    """Once the loop has settled, a sensor gain ``g`` and a bias ``(g - 1) z / g`` hold the rotor
    at the same place with the same currents: only the transient after the onset (a jump of
    ``(g - 1) z`` against the bias's own size) tells them apart."""
    b = (g - 1) * P.clearance / g
    gain, _, _, end_gain = signature("sensor", "gain", g)
    bias, _, _, end_bias = signature("sensor", "bias", b)
    assert end_gain[phys.X] == pytest.approx(end_bias[phys.X], abs=1e-7)
    early = np.abs(gain[6000:6500, : V2 + 1] - bias[6000:6500, : V2 + 1]).max(axis=0)
    late = np.abs(gain[13000:, : V2 + 1] - bias[13000:, : V2 + 1]).max(axis=0)
    # The onsets differ: the jumps (g - 1) z and b are |g - 1| |b| apart.
    assert early[X_M] == pytest.approx(abs(g - 1) * abs(b), rel=0.05) and early[I1] > 0.05
    assert (late < 0.01 * early).all(), late / early  # 70 ms on, every signal agrees


def test_lost_sensor_signal_with_its_zero_at_rest_pulls_the_rotor_up():
    """A lost signal reads "at rest" (x_m = -z): the loop pulls the rotor onto the upper bearing
    within a few ms, where at the centre zero it drifts for tens of ms."""
    signals, _, info, state = signature("sensor", "malfunction", **ZERO_AT_REST)
    assert 6000 < info["touchdown"] < 6600 and state[phys.X] > 0  # the upper bearing
    end = min(info["touchdown"], len(signals))  # up to the touchdown
    assert np.abs(signals[6001:end, X_M] + P.clearance).max() < 1e-9
    assert signals[end - 1, I1] > signals[5990, I1] + 0.3  # coil 1 (up) pulls


def test_incipient_short_ramps_to_the_force_balance_of_the_short():
    f = 0.4
    spec = FaultSpec("act1", "short_circuit", onset=6000, duration=9000, magnitude=f, profile="incipient", rise=6000)
    ramp, *_ = run([spec])
    abrupt, *_ = signature("act1", "short_circuit", f)
    # Steady state with a short: (1-f)^2 (i0 + u)^2 - (i0 - u)^2 = m g s0^2 / (k_m LOOP^2).
    c = P.mass * P.gravity * P.gap**2 / (P.k_m * LOOP**2)
    u = scipy.optimize.brentq(lambda u: (1 - f) ** 2 * (P.i0 + u) ** 2 - (P.i0 - u) ** 2 - c, 0.0, P.i0)
    assert ramp[-1000:, I1].mean() == pytest.approx(LOOP * (P.i0 + u), rel=0.01)
    assert ramp[6000, I1] < ramp[8000, I1] < ramp[10000, I1] < ramp[12000, I1]
    assert np.abs(ramp[6000:, X_M]).max() < np.abs(abrupt[6000:, X_M]).max() / 4  # no jolt, unlike the step


def test_intermittent_short_comes_and_goes(healthy):
    spec = FaultSpec("act1", "short_circuit", onset=6000, duration=8000, profile="intermittent", period=2000)
    signals, truth, *_ = run([spec])
    on = (np.arange(15000) >= 6000) & (np.arange(15000) < 14000) & ((np.arange(15000) - 6000) % 2000 < 1000)
    np.testing.assert_array_equal(truth[:, 3], np.where(on, 2, 0))  # healthy truth in the off parts
    extra = signals[:, I1] - healthy[0][:, I1]
    ends_on, ends_off = extra[[6990, 8990, 10990, 12990]], extra[[7990, 9990, 11990, 13990]]
    assert (ends_on > 0.3).all() and (ends_off < 0).all()  # more current while shorted, then the integral's tail
    np.testing.assert_allclose(ends_on, ends_on[0], atol=0.02)  # the same each cycle
    assert abs(extra[-1]) < 0.01  # the short is gone: back to healthy


def test_numpy_and_numba_backends_agree():
    faults = [FaultSpec("pa2", "gain", onset=1200, duration=500, magnitude=1.4), FaultSpec("act1", "short_circuit")]
    kw = {"episode_length": 2000, "warmup": 1000, "fault_onset": 1500, "fault_duration": 300, "snr_db": 55.0}
    fast, *_ = run(faults, **kw)
    slow, *_ = run(faults, backend="numpy", **kw)
    np.testing.assert_allclose(fast, slow, rtol=1e-9, atol=1e-12)


def test_tiled_and_per_copy_loops_give_the_same_bits():
    """Copies stepped in tiles (a full tile of each kind) equal each copy stepped alone."""
    from fdd_envs.core.rng import NormalStreams

    B, K, tile = 2 * phys.TILE + 5, 300, phys.TILE
    rng = np.random.default_rng(3)
    env = gym.make(AMB_ID, snr_db=50.0)
    plant, sigma = env.unwrapped.plant, env.unwrapped._sim.sigma
    state = plant.initial_state(B)
    r = np.tile(phys.reference(P, K)[None], (B, 1)) + rng.normal(0, 1e-6, (B, K))
    modes, values = np.zeros((B, K, 5), np.int64), np.zeros((B, K, 5))
    for b in range(tile + 3):  # a tile and some of faulty copies, the rest healthy
        c = b % 5
        modes[b, 100:, c] = 1 + b % (2 if c >= 3 else 3)
        values[b, 100:, c] = 1e-5 if c == 0 else 0.3
    noise = NormalStreams(rng.integers(0, 2**63, (B, 8), dtype=np.uint64), sigma)
    ctr = noise.counters.copy()
    end, out = phys.simulate_numba(state, r, modes, values, noise, plant._kernel)
    for b in (0, tile - 1, tile + 2, tile + 3, B - 1):  # in a tile or alone, of either kind
        one = NormalStreams(ctr[b : b + 1].copy(), sigma)
        e, o = phys.simulate_numba(
            state[b : b + 1], r[b : b + 1], modes[b : b + 1], values[b : b + 1], one, plant._kernel
        )
        np.testing.assert_array_equal(e[0], end[b])
        np.testing.assert_array_equal(o[0], out[b])
        np.testing.assert_array_equal(one.counters[0], noise.counters[b])


def test_single_and_vector_env_agree_sample_for_sample():
    kw = {"episode_length": 3000, "warmup": 1000, "fault_onset": 1500, "fault_duration": 1000, "snr_db": 60.0}
    kw["random_faults"] = {"p_healthy": 0.0}
    vec = gym.make_vec(AMB_ID, num_envs=3, vectorization_mode="vector_entry_point", **kw)
    obs, infos = vec.reset(seed=7)
    singles = [gym.make(AMB_ID, **kw) for _ in range(3)]
    first = [env.reset(seed=7 + i) for i, env in enumerate(singles)]
    for i in range(3):
        np.testing.assert_array_equal(obs[i], first[i][0])
        assert infos["scenario"][i] == first[i][1]["scenario"]
    labels, done = np.zeros((3, 5), np.int64), [False] * 3
    for _ in range(40):  # 4000 samples: every copy ends (and autoresets) on the way
        obs, rewards, term, trunc, infos = vec.step(labels)
        for i, env in enumerate(singles):
            if done[i]:  # NEXT_STEP autoreset: the copy restarts from its own generator
                (o, inf), r, t, tr = env.reset(), 0.0, False, False
            else:
                o, r, t, tr, inf = env.step(labels[i])
            done[i] = t or tr
            np.testing.assert_array_equal(obs[i], o)
            assert rewards[i] == r and term[i] == t and trunc[i] == tr
            assert infos["touchdown"][i] == inf["touchdown"]


@pytest.mark.parametrize("window", [None, 150])
def test_vector_copies_out_of_step_agree_with_single_envs(window):
    """One copy drops (terminates early and restarts while the others run): the vector env's
    subset paths (a copy's streams, window and fault table) still match the single envs."""
    kw = {"episode_length": 6000, "warmup": 1000, "snr_db": 60.0, "window": window}
    faults = [[], [FaultSpec("pa1", "failure", onset=1000)], [FaultSpec("sensor", "bias", onset=1500)]]
    vec = gym.make_vec(AMB_ID, num_envs=3, vectorization_mode="vector_entry_point", **kw)
    obs, _ = vec.reset(seed=11, options={"faults": faults})
    singles = [gym.make(AMB_ID, **kw) for _ in range(3)]
    for i, env in enumerate(singles):
        np.testing.assert_array_equal(obs[i], env.reset(seed=11 + i, options={"faults": faults[i]})[0])
    labels, done, ended = np.zeros((3, 5), np.int64), [False] * 3, [False] * 3
    for _ in range(70):  # copy 1 drops within ~40 steps, restarts; copies 0 and 2 run to 60
        obs, rewards, term, trunc, infos = vec.step(labels)
        for i, env in enumerate(singles):
            if done[i]:
                (o, info), r, t, tr = env.reset(), 0.0, False, False
            else:
                o, r, t, tr, info = env.step(labels[i])
                np.testing.assert_array_equal(infos["labelled"][i], info["labelled"])
            done[i] = t or tr
            ended[i] |= bool(t)
            np.testing.assert_array_equal(obs[i], o)
            np.testing.assert_array_equal(infos["modes"][i], info["modes"])
            assert rewards[i] == r and term[i] == t and trunc[i] == tr
            assert infos["t"][i] == info["t"] and infos["touchdown"][i] == info["touchdown"]
            assert infos["active_faults"][i] == info["active_faults"]
    assert ended == [False, True, False]  # the failed amplifier dropped the rotor


def test_same_seed_same_episode():
    a = run(seed=3, snr_db=55.0)[0]
    b = run(seed=3, snr_db=55.0)[0]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, run(seed=4, snr_db=55.0)[0])


def test_noise_does_not_depend_on_the_scenario_or_the_decision_interval():
    """The fault-free twin: the reference's noise is measurement only, so its column is the
    same noise whatever the fault (and everything is equal before the onset), at any K."""
    kw = {"episode_length": 3000, "warmup": 1000, "snr_db": 60.0}
    healthy, *_ = run([], seed=5, **kw)
    faulty, *_ = run([FaultSpec("pa1", "failure", onset=1500)], seed=5, terminate_on_touchdown=False, **kw)
    cut, *_ = run([], seed=5, decision_interval=50, **kw)
    np.testing.assert_array_equal(healthy[:, -1], faulty[:, -1])
    np.testing.assert_array_equal(healthy[:1500], faulty[:1500])
    assert not np.array_equal(healthy[1500:], faulty[1500:])
    np.testing.assert_array_equal(healthy, cut)


def test_noise_sigma_per_group_matches_snr(healthy):
    w = slice(8000, 15000)
    for group, k, full_scale in (("amplifier", U1, P.i_sat / P.k_pa), ("reference", -1, P.clearance)):
        signals, _, _, state = run(snr_db={group: 40.0})
        # The noise is measured as it enters; what the loop does with it is far smaller.
        err = signals[w, k] - healthy[0][w, k]
        assert err.std() == pytest.approx(full_scale * 1e-2, rel=0.1)
        # The reference's noise is measurement only, the others' are process noise too.
        assert (state[phys.X] == healthy[3][phys.X]) == (group == "reference")


def test_schema():
    env = gym.make(AMB_ID).unwrapped
    assert env.schema.system_states[0] == ("", "healthy") and len(env.schema.system_states) == 14
    assert [c.name for c in env.components] == ["sensor", "pa1", "pa2", "act1", "act2"]
    assert list(env.action_space.nvec) == [5, 5, 5, 4, 4]
    assert env.signals[0].name == "x_m" and env.observation_space.shape == (100, 8)
    assert env.components[3].inputs == ("v1", "x_m") and env.components[3].outputs == ("i1",)
    assert not env.schema.starts_at_rest  # the rotor lifts off a bearing under a running controller
    assert [s.name for s in env.schema.signals if s.clipped] == ["v1", "v2"]  # the amplifiers' rails


def test_the_amplifier_voltages_stay_within_their_rails_and_reach_them():
    """The clipped signals are held within +-full scale (v_bus) and meet it in a fault's transient."""
    env = gym.make(AMB_ID, snr_db=None, decision_interval=1000, window=1000)
    schema = env.unwrapped.schema
    obs, _ = env.reset(seed=3, options={"faults": [FaultSpec("pa2", "bias", onset=8000, magnitude=0.5)]})
    rows = [obs]
    done = False
    while not done:
        obs, _, terminated, truncated, _ = env.step(np.zeros(5, np.int64))
        rows.append(obs)
        done = terminated or truncated
    v = np.concatenate(rows)[:, schema.signal_index(["v1", "v2"])]
    assert np.abs(v).max() <= AMBParams().v_bus * (1 + 1e-6) and np.isclose(np.abs(v).max(), AMBParams().v_bus)


def test_render_rgb_array():
    env = gym.make(AMB_ID, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (400, 400, 3)
    assert frame.std() > 10  # something is drawn
    check_env_contract(gym.make(AMB_ID, render_mode="rgb_array").unwrapped, sb3=False)  # its render checks
    env = gym.make(AMB_ID)
    env.reset(seed=0)
    assert env.render() is None


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"backend": "cuda"}, "backend"),
        ({"terminate_on_touchdown": "yes"}, "terminate_on_touchdown"),
        ({"params": {"mass": -1.0}}, "params.mass"),
        ({"params": {"k_c": 0.0}}, "params.k_c must be > 0"),
        ({"params": {"turns": 1.5}}, "params.turns"),
        ({"params": {"clearance": 0.6e-3}}, "params.clearance"),
        ({"params": {"u0": 3.0}}, "params.u0"),
        ({"params": {"pole_angle": 90.0}}, "params.pole_angle"),
        ({"params": {"sensor_zero": -1e-4}}, "params.sensor_zero"),
        ({"params": {"sensor_zero": 1e-3}}, "params.sensor_zero 0.001 must be within params.gap"),
        ({"params": {"mas": 5.0}}, "unknown AMB.params option 'mas'"),
        ({"params": {"mass": 1e-300}}, "params.mass must be in [0.01, 1000], got 1e-300"),
        ({"params": {"k_c": 1e300}}, "params.k_c must be in [0.001, 1e+06], got 1e+300"),
        ({"params": {"v_bus": 1e300}}, "params.v_bus must be in [0.001, 100000], got 1e+300"),
        ({"params": {"k_pa": 1e-300}}, "params.k_pa must be in [0.001, 1000], got 1e-300"),
        ({"params": {"dt": 1e-3}}, "params.dt must be in [1e-08, 0.0001], got 0.001"),
        ({"params": {"dt": 1e-4, "ctrl_every": 100}}, "the controller period) must be <= 1e-3 s"),
        ({"params": {"dt": 7e-5, "d_contact": 8e5, "mass": 2.0}}, "too long for the backup bearing"),
        ({"params": {"lift_margin": 3e-4}}, "params.lift_margin 0.0003 must be below params.clearance"),
        ({"params": {"kd": float("inf")}}, "params.kd must be a finite number, got inf"),
        ({"faults": [{"component": "act1", "mode": "bias"}]}, "has no mode 'bias'"),
        ({"faults": [{"component": "act1", "mode": "short_circuit", "magnitude": 1.0}]}, "outside [0.0, 0.9]"),
        ({"snr_db": {"plant": 40}}, "unknown noise groups"),
    ],
)
def test_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        gym.make(AMB_ID, **kwargs)


COMPONENTS = AMB(AMBParams()).components


@st.composite
def scenarios(draw):
    picked = draw(st.lists(st.sampled_from(range(5)), min_size=1, max_size=5, unique=True))
    specs = []
    for c in picked:
        name, mode = COMPONENTS[c].name, draw(st.sampled_from(COMPONENTS[c].faults))
        magnitude = draw(st.floats(mode.low, mode.high))
        profile = draw(st.sampled_from(["abrupt", "incipient", "intermittent"]))
        onset = draw(st.integers(0, 2500))
        specs.append(FaultSpec(name, mode.name, onset=onset, duration=2000, magnitude=magnitude, profile=profile))
    return specs


def check_finite(faults, snr, length):
    env = gym.make(AMB_ID, episode_length=length, warmup=1000, snr_db=snr, terminate_on_touchdown=False)
    signals, *_ = play(env, faults=faults)
    assert np.isfinite(signals).all() and len(signals) == length
    state = env.unwrapped._sim.state[0]
    assert np.isfinite(state).all() and abs(state[phys.X]) < P.clearance + 1e-4


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(faults=scenarios(), snr=st.one_of(st.none(), st.floats(0.0, 200.0)))
def test_no_nan_for_any_faults_magnitudes_and_snr(faults, snr):
    check_finite(faults, snr, 3000)


@pytest.mark.slow
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(faults=scenarios(), snr=st.one_of(st.none(), st.floats(0.0, 200.0)))
def test_no_nan_in_full_episodes(faults, snr):
    check_finite(faults, snr, 15000)


def linear_loop(w: np.ndarray) -> np.ndarray:
    """Loop gain of the linearised bearing: PID (filtered derivative), one controller sample of
    delay, zero-order hold, rotor ``k_i / (m s^2 - k_x)``; the current loop taken as ideal."""
    tc = P.dt * P.ctrl_every
    num, den, _ = scipy.signal.cont2discrete(([P.k_i], [P.mass, 0.0, -P.k_x]), tc, method="zoh")
    z = np.exp(1j * w * tc)
    a = np.exp(-2 * np.pi * P.f_d * tc)
    pid = P.kp + P.ki * tc / (1 - 1 / z) + P.kd / tc * (1 - 1 / z) * (1 - a) / (1 - a / z)
    return pid * P.k_pa / z * np.polyval(np.squeeze(num), z) / np.polyval(den, z)


def test_margins_of_the_simulated_loop_match_the_linear_analysis():
    w = np.logspace(1, np.log10(np.pi / (P.dt * P.ctrl_every)), 20000)
    loop = linear_loop(w)
    crossover = np.argmin(np.abs(np.abs(loop) - 1))
    assert w[crossover] / (2 * np.pi) == pytest.approx(100, rel=0.05)  # the design: ~100 Hz
    assert 180 + np.degrees(np.angle(loop[crossover])) == pytest.approx(44, abs=3)  # the design: 41-44 deg
    low = w < w[crossover]
    margin = 1 / np.abs(loop[low][np.argmin(np.abs(np.angle(loop[low]) % (2 * np.pi) - np.pi))])
    # A sensor gain scales the loop: just below the lower gain margin the oscillation grows.
    for scale, grows in ((0.93, True), (1.07, False)):
        spec = FaultSpec("sensor", "gain", onset=6000, duration=9000, magnitude=margin * scale)
        x = run([spec], **ZERO_AT_CENTRE)[0][:, X_M]  # at the rest zero a gain also moves the rotor
        assert (np.abs(x[13000:]).max() > np.abs(x[9000:11000]).max()) == grows


@pytest.mark.slow
def test_signatures_figure(tmp_path):
    from benchmarks.cli import main

    assert main(["amb-signatures", "--out", str(tmp_path)]) == 0
    image = matplotlib.image.imread(tmp_path / "amb_signatures.png")
    assert image.shape[0] > 1000 and image.std() > 0.05
