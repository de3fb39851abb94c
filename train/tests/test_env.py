"""The lcx_env bindings and the PettingZoo wrapper."""

import threading
import time

import numpy as np
import pytest

import lcx_env

# the world these tests' figures were written for (the bindings default to the paper's)
BOUNDED = lcx_env.presets()["bounded"]


def acts(k, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, (k, 3)).astype(np.float32), (rng.random(k) < 0.3).astype(np.int64)


def test_shapes_dtypes_and_info():
    env = lcx_env.BatchedEnv(3, 4, 7, 5, 0.0, **BOUNDED)
    obs = env.reset(7)
    assert obs.shape == (12, *lcx_env.OBS_SHAPE) and obs.dtype == np.float32
    assert set(np.unique(obs)) <= {0.0, 1.0}
    c, d = acts(12)
    obs, rew, term, trunc, info = env.step(c, d)
    assert obs.shape == (12, *lcx_env.OBS_SHAPE)
    assert rew.shape == (12,) and rew.dtype == np.float32
    assert term.shape == trunc.shape == (12,) and term.dtype == bool
    assert info["group_rewards"].shape == (3,)
    assert info["counts"].shape == (3, 3)
    np.testing.assert_allclose(info["group_rewards"], -1.0)  # -0.2 x 5 physics steps
    assert (info["obstacles"] == 5).all()
    assert info["total_decisions"] == 3


def test_deterministic_and_seeded():
    a = lcx_env.BatchedEnv(2, 4, 1, 3, 0.0, **BOUNDED)
    b = lcx_env.BatchedEnv(2, 4, 1, 3, 0.0, threads=2, **BOUNDED)
    oa, ob = a.reset(5), b.reset(5)
    np.testing.assert_array_equal(oa, ob)
    for i in range(10):
        c, d = acts(8, i)
        ra = a.step(c, d)
        rb = b.step(c, d)
        np.testing.assert_array_equal(ra[0], rb[0])
        np.testing.assert_array_equal(ra[1], rb[1])
    a.reset(6)
    b.reset(5)
    assert (a.info()["seed"] != b.info()["seed"]).all()  # other maps


def test_observe_gives_simplex_reward():
    env = lcx_env.BatchedEnv(1, 4, 0, 0, 0.0, **BOUNDED)
    env.reset(3)
    c = np.zeros((4, 3), np.float32)
    d = np.array([1, 0, 0, 0])
    _, rew, _, _, info = env.step(c, d)
    assert rew[0] > 0 and info["observations"][0] == 1
    assert rew[1] == 0.0
    # discrete actions as bool work as well
    _, rew, _, _, _ = env.step(c, np.array([True, False, False, False]))
    assert rew[0] == -2.0  # nothing new: only the communication cost


def test_bad_shapes_are_errors():
    env = lcx_env.BatchedEnv(1, 2, 0, **BOUNDED)
    with pytest.raises(ValueError, match="actions_cont"):
        env.step(np.zeros((3, 3), np.float32), np.zeros(2, np.int64))
    with pytest.raises(ValueError, match="actions_disc"):
        env.step(np.zeros((2, 3), np.float32), np.zeros(3, np.int64))
    with pytest.raises(ValueError):
        lcx_env.BatchedEnv(0, 2, 0, **BOUNDED)


def test_autoreset_after_truncation():
    env = lcx_env.BatchedEnv(1, 2, 0, max_steps=10, **BOUNDED)
    c, d = np.zeros((2, 3), np.float32), np.zeros(2, np.int64)
    env.step(c, d)
    _, _, term, trunc, _ = env.step(c, d)
    assert trunc.all() and not term.any()
    _, rew, _, trunc, info = env.step(c, d)
    assert info["reset"][0] and info["episode"][0] == 1 and (rew == 0).all() and not trunc.any()


def _python_progress_during(call):
    """Iterations another Python thread makes strictly inside `call` (0 if `call` holds the GIL)."""
    stamps = []
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            stamps.append(time.perf_counter())

    th = threading.Thread(target=spin)
    th.start()
    time.sleep(0.01)
    t0 = time.perf_counter()
    call()
    t1 = time.perf_counter()
    stop.set()
    th.join()
    margin = 0.1 * (t1 - t0)
    return sum(1 for s in stamps if t0 + margin < s < t1 - margin), t1 - t0


def test_gil_is_released_while_stepping():
    # max_steps 5: every other step regenerates all 64 maps inside the Rust call,
    # which makes one step() long enough to watch another thread during it
    env = lcx_env.BatchedEnv(64, 4, 0, 10, 0.2, max_steps=5, **BOUNDED)
    c, d = acts(256)
    env.step(c, d)  # every world truncates
    n_step, dt = _python_progress_during(lambda: env.step(c, d))
    assert n_step > 0, f"no Python progress during a {dt:.3f} s step: GIL held?"
    n_reset, dt = _python_progress_during(lambda: env.reset(1))
    assert n_reset > 0, f"no Python progress during a {dt:.3f} s reset: GIL held?"


def test_parallel_api_test():
    from pettingzoo.test import parallel_api_test

    env = lcx_env.LcxParallelEnv(agents=3, obstacles=2, max_steps=300, **BOUNDED)
    parallel_api_test(env, num_cycles=100)


def test_pettingzoo_rewards_and_end():
    env = lcx_env.LcxParallelEnv(agents=2, max_steps=15, **BOUNDED)
    obs, infos = env.reset(seed=4)
    assert set(obs) == {"agent_0", "agent_1"} and obs["agent_0"].shape == lcx_env.OBS_SHAPE
    assert env.observation_space("agent_0").contains(obs["agent_0"])
    a = {ag: {"move": np.array([1, 0, 0], np.float32), "observe": 1 if ag == "agent_0" else 0} for ag in env.agents}
    _, r, term, trunc, info = env.step(a)
    # POCA reward: everyone gets the sum of individual rewards + the group reward
    assert r["agent_0"] == r["agent_1"]
    assert r["agent_0"] == pytest.approx(info["agent_0"]["individual_reward"] + info["agent_1"]["individual_reward"] - 1.0)
    steps = 1
    while env.agents:
        _, r, term, trunc, _ = env.step({ag: env.action_space(ag).sample() for ag in env.agents})
        steps += 1
    assert steps == 3 and all(trunc.values())
    with pytest.raises(RuntimeError):
        env.step({})


def test_the_world_preset_reaches_the_env():
    # the paper's preset: agents move much faster, and the GridSensor layout draws landmarks as disks
    fast = lcx_env.BatchedEnv(1, 4, 3, 0, 0.0, drive="unity", encoder="gridsensor")
    slow = lcx_env.BatchedEnv(1, 4, 3, 0, 0.0, **BOUNDED)
    ahead = np.tile(np.array([[1.0, 0.0, 0.0]], np.float32), (4, 1))
    for env in (fast, slow):
        env.reset(3)
        for _ in range(20):
            env.step(ahead, np.zeros(4, np.int64))
    start = lcx_env.BatchedEnv(1, 4, 3, 0, 0.0, **BOUNDED)
    start.reset(3)
    moved = [np.linalg.norm(env.poses()[:, :2] - start.poses()[:, :2], axis=1) for env in (fast, slow)]
    # 2 s of full forward: the bounded drive goes ~4 m; the unity drive tens of metres (or into a wall)
    assert (moved[1] < 4.5).all(), moved
    assert (moved[0] > 15.0).all(), moved
    with pytest.raises(ValueError, match="drive"):
        lcx_env.BatchedEnv(1, 4, 3, 0, 0.0, drive="warp")
    with pytest.raises(ValueError, match="encoder"):
        lcx_env.BatchedEnv(1, 4, 3, 0, 0.0, encoder="hex")


def test_the_defaults_are_the_rust_ones():
    paper, bounded = lcx_env.presets()["paper"], lcx_env.presets()["bounded"]
    assert lcx_env.default_preset() == paper == {"drive": "unity", "encoder": "gridsensor"}
    assert bounded == {"drive": "bounded", "encoder": "lcx"}
    r = lcx_env.default_reward()
    assert r == {"simplex_weights": [1.0, 1.5, 2.0], "comm": -2.0, "collision": -5.0, "completion": 5000.0, "per_step": -0.2,
                 "completion_fraction": 0.95}
    ahead = np.tile(np.array([[1.0, 0.0, 0.0]], np.float32), (4, 1))
    observe = np.array([1, 0, 0, 0])

    def run(env, steps=5):
        env.reset(3)
        for _ in range(steps):
            out = env.step(ahead, observe)
        return env.poses(), out[0], out[1]

    # an env built without a preset or reward weights runs in the default world with the default weights
    for a, b in zip(run(lcx_env.BatchedEnv(1, 4, 3)), run(lcx_env.BatchedEnv(1, 4, 3, **paper, **r)), strict=True):
        np.testing.assert_array_equal(a, b)
    # a weight given alone replaces that weight only
    _, _, cheap = run(lcx_env.BatchedEnv(1, 4, 3, comm=-1.0), steps=1)
    _, _, default = run(lcx_env.BatchedEnv(1, 4, 3), steps=1)
    assert cheap[0] - default[0] == pytest.approx(1.0) and cheap[1] == default[1]
