"""probrl.envs: every registered environment passes Gymnasium's env checker, seeded
episodes equal Gymnasium's own, the vector env equals Gymnasium's SyncVectorEnv, and
bad input raises clear errors."""

import os
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import probrl  # noqa: F401  (registers probrl/…)
from probrl.envs import env_ids

IDS = sorted(env_ids())
# Tasks whose dynamics are deterministic functions of f64 arithmetic that probrl and
# Gymnasium perform in the same order: episodes agree bit for bit. Box2D's solver
# (LunarLander, BipedalWalker) agrees exactly at reset and to ~1e-5 over steps (see
# crates/envs/tests/box2d.rs), MuJoCo's as crates/envs/tests/mujoco.rs measures.
EXACT = ["CartPole-v1", "Acrobot-v1", "MountainCar-v0", "MountainCarContinuous-v0", "Pendulum-v1"]
# Box2D: (reset tolerance, tolerance over the first 10 steps), the bounds the Rust
# conformance tests measured.
BOX2D = {"LunarLander-v3": (0.0, 1e-4), "LunarLanderContinuous-v3": (0.0, 1e-4), "BipedalWalker-v3": (1e-6, 1e-2)}


def test_the_native_environments_are_registered():
    for env_id in ["CartPole-v1", "Acrobot-v1", "Pendulum-v1", "LunarLander-v3", "BipedalWalker-v3"]:
        assert env_id in IDS
        assert f"probrl/{env_id}" in gym.registry
    spec = gym.spec("probrl/CartPole-v1")
    assert spec.max_episode_steps == 500 and spec.reward_threshold == 475.0


@pytest.mark.parametrize("env_id", IDS)
def test_env_checker_passes(env_id):
    env = gym.make(f"probrl/{env_id}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # infinite Box bounds warn, as for Gymnasium's own
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


def rollout(env, seed, steps):
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs]
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        out.append((obs, reward, terminated, truncated))
        if terminated or truncated:
            break
    return out


def same_spaces(a, b):
    assert a.observation_space == b.observation_space
    assert a.action_space == b.action_space


@pytest.mark.parametrize("env_id", EXACT)
def test_seeded_episodes_equal_gymnasium(env_id):
    ours, theirs = gym.make(f"probrl/{env_id}"), gym.make(env_id)
    same_spaces(ours, theirs)
    for seed in (0, 1, 42):
        a, b = rollout(ours, seed, 1000), rollout(theirs, seed, 1000)
        assert len(a) == len(b)
        assert np.array_equal(a[0], b[0]) and a[0].dtype == b[0].dtype
        for (o1, r1, te1, tr1), (o2, r2, te2, tr2) in zip(a[1:], b[1:]):
            assert np.array_equal(o1, o2) and r1 == r2 and te1 == te2 and tr1 == tr2


@pytest.mark.parametrize("env_id", sorted(BOX2D))
def test_box2d_episodes_track_gymnasium(env_id):
    reset_tol, step_tol = BOX2D[env_id]
    ours, theirs = gym.make(f"probrl/{env_id}"), gym.make(env_id)
    same_spaces(ours, theirs)
    a, b = rollout(ours, 3, 20), rollout(theirs, 3, 20)
    assert np.allclose(a[0], b[0], rtol=0, atol=reset_tol)
    for (o1, r1, *_), (o2, r2, *_) in zip(a[1:11], b[1:11]):
        assert np.allclose(o1, o2, rtol=0, atol=step_tol)
        assert abs(r1 - r2) <= 10 * step_tol * max(1.0, abs(r2))


MUJOCO = [i for i in IDS if i.split("-")[0] in {"Ant", "HalfCheetah", "Hopper", "Humanoid", "Reacher", "Swimmer", "Walker2d"}]


def numpy_norm_is_an_fma_chain():
    """Whether this host's `np.linalg.norm` of a short vector is a chain of fused
    multiply-adds, as probrl computes it. NumPy takes sqrt(x.x) with OpenBLAS's `ddot`,
    and which kernel OpenBLAS picks follows the CPU: on the host where probrl's norm was
    matched it was an FMA chain; the Haswell kernel it picks on AVX2-only CPUs sums plain
    products (measured on an AMD EPYC without AVX-512)."""
    x, y = 0.1, 0.3  # the fused and the plain sum of squares differ for this pair
    exact_fma = _fma(y, y, _fma(x, x, 0.0))
    plain = x * x + y * y
    assert exact_fma != plain, "the probe must tell the two orders apart"
    return float(np.dot(np.array([x, y]), np.array([x, y]))) == exact_fma


def _fma(a, b, c):
    from fractions import Fraction

    return float(Fraction(a) * Fraction(b) + Fraction(c))


# The values Gymnasium derives from np.linalg.norm, per task (see numpy_norm_is_an_fma_chain).
NORM_DERIVED = {"Reacher-v5": {"reward", "reward_dist"}}


@pytest.mark.parametrize("env_id", [i for i in MUJOCO if i.endswith("-v5")])
def test_mujoco_episodes_equal_gymnasium_on_the_same_engine(env_id):
    # MuJoCo 3.17.0 steps both: transitions, rewards and info agree bit for bit, except
    # that where this host's NumPy sums a norm in another order than probrl's fixed one,
    # the values derived from a norm agree to rounding (observations stay bit for bit).
    exact = numpy_norm_is_an_fma_chain()
    norm_derived = NORM_DERIVED.get(env_id, {"distance_from_origin"})

    def same(key, ours_value, theirs_value):
        if exact or key not in norm_derived:
            return np.array_equal(ours_value, theirs_value)
        return abs(ours_value - theirs_value) <= 4 * np.spacing(max(abs(theirs_value), 1.0))

    ours, theirs = gym.make(f"probrl/{env_id}"), gym.make(env_id)
    same_spaces(ours, theirs)
    for seed in (0, 7):
        obs_a, info_a = ours.reset(seed=seed)
        obs_b, info_b = theirs.reset(seed=seed)
        assert np.array_equal(obs_a, obs_b) and obs_a.dtype == obs_b.dtype
        ours.action_space.seed(seed)
        for _ in range(200):
            action = ours.action_space.sample()
            a, b = ours.step(action), theirs.step(action)
            assert np.array_equal(a[0], b[0]) and a[2:4] == b[2:4]
            assert same("reward", a[1], b[1]), (a[1], b[1])
            for key, value in b[4].items():
                assert same(key, a[4][key], value), key
            if a[2] or a[3]:
                break


def test_mujoco_tasks_are_offered_when_built_with_them():
    if not MUJOCO:
        pytest.skip("this build of the package has no MuJoCo tasks (build with --features mujoco)")
    assert {"HalfCheetah-v5", "Hopper-v5", "Walker2d-v5", "Ant-v5", "Humanoid-v5"} <= set(MUJOCO)


def vector_rollout(envs, seed, steps, rng):
    obs, _ = envs.reset(seed=seed)
    out = [obs]
    for _ in range(steps):
        actions = np.stack([envs.single_action_space.sample() for _ in range(envs.num_envs)])
        obs, rewards, terminated, truncated, infos = envs.step(actions)
        final = infos.get("_final_obs", np.zeros(envs.num_envs, bool))
        finals = [infos["final_obs"][i] if final[i] else None for i in range(envs.num_envs)]
        out.append((obs, rewards, terminated, truncated, finals))
    return out


@pytest.mark.parametrize("env_id", ["CartPole-v1", "Pendulum-v1"])
def test_vector_env_equals_gymnasiums_sync_vector_env(env_id):
    ours = gym.make_vec(f"probrl/{env_id}", num_envs=4, vectorization_mode="vector_entry_point")
    theirs = gym.make_vec(env_id, num_envs=4, vectorization_mode="sync",
                          vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP})
    assert ours.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    assert ours.single_observation_space == theirs.single_observation_space
    assert ours.action_space == theirs.action_space
    ours.single_action_space.seed(5)
    theirs.single_action_space.seed(5)
    a = vector_rollout(ours, 0, 300, None)
    b = vector_rollout(theirs, 0, 300, None)
    assert np.array_equal(a[0], b[0])
    for x, y in zip(a[1:], b[1:]):
        for u, v in zip(x[:4], y[:4]):
            assert np.array_equal(u, v)
        for u, v in zip(x[4], y[4]):
            assert (u is None and v is None) or np.array_equal(u, v)


def test_vector_env_takes_threads_and_a_time_limit():
    envs = probrl.envs.VectorEnv("CartPole-v1", num_envs=3, threads=2, max_episode_steps=5)
    envs.reset(seed=1)
    for t in range(5):
        _, _, terminated, truncated, _ = envs.step(np.ones(3, dtype=np.int64))
    assert np.all(truncated | terminated)


def test_bad_input_raises_clear_errors():
    with pytest.raises(gym.error.Error):
        gym.make("probrl/CartPol-v1")
    with pytest.raises(KeyError, match="CartPole"):
        probrl.envs.ProbrlEnv("CartPol-v1")
    env = gym.make("probrl/CartPole-v1").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="outside Discrete"):
        env.step(2)
    with pytest.raises(TypeError, match="integer"):
        env.step(0.5)
    pend = gym.make("probrl/Pendulum-v1").unwrapped
    pend.reset(seed=0)
    with pytest.raises(ValueError, match="1"):
        pend.step(np.zeros(3))
    with pytest.raises(ValueError, match="rgb_array only"):
        probrl.envs.ProbrlEnv("CartPole-v1", render_mode="ansi")
    envs = probrl.envs.VectorEnv("CartPole-v1", num_envs=2)
    envs.reset(seed=0)
    with pytest.raises(ValueError, match="2 environments"):
        envs.step(np.zeros(3, dtype=np.int64))
    with pytest.raises(ValueError, match="at least 1"):
        probrl.envs.VectorEnv("CartPole-v1", num_envs=0)


RENDERED = ["CartPole-v1", "Acrobot-v1", "Pendulum-v1", "MountainCar-v0", "LunarLander-v3", "BipedalWalker-v3"]


@pytest.mark.parametrize("env_id", RENDERED + ["HalfCheetah-v5", "Hopper-v5"])
def test_rgb_array_frames_match_gymnasiums_along_an_episode(env_id):
    # Same seed, same actions: probrl's frames against Gymnasium's pygame ones (MuJoCo's
    # through its EGL backend), with crates/envs/tests/render.rs's tolerance for
    # classic control (anti-aliased edge pixels may differ).
    pytest.importorskip("pygame")
    if env_id not in RENDERED:
        if env_id not in MUJOCO:
            pytest.skip("a build without the MuJoCo tasks")
        os.environ.setdefault("MUJOCO_GL", "egl")
        ours = gym.make(f"probrl/{env_id}", render_mode="rgb_array")
        ours.reset(seed=3)
        try:
            ours.render()
        except RuntimeError as error:
            pytest.skip(f"no MuJoCo renderer here: {error}")
    ours = gym.make(f"probrl/{env_id}", render_mode="rgb_array")
    theirs = gym.make(env_id, render_mode="rgb_array")
    assert ours.metadata["render_fps"] == theirs.metadata["render_fps"]
    ours.reset(seed=3)
    theirs.reset(seed=3)
    ours.action_space.seed(3)
    for step in range(20):
        if env_id == "Pendulum-v1":
            # Gymnasium draws the last torque as an arrow image, which probrl does not.
            theirs.unwrapped.last_u = None
        a, b = ours.render(), theirs.render()
        assert a.shape == b.shape and a.dtype == np.uint8
        far = np.mean(np.any(np.abs(a.astype(int) - b.astype(int)) > 48, axis=2))
        assert far <= 0.001, (env_id, step, far)
        action = ours.action_space.sample()
        ours.step(action)
        theirs.step(action)


def test_rendering_modes_other_than_rgb_array_are_refused():
    # (gym.make turns "human" into Gymnasium's HumanRendering over rgb_array frames.)
    with pytest.raises(ValueError, match="rgb_array only"):
        probrl.envs.ProbrlEnv("LunarLander-v3", render_mode="depth_array")
    env = gym.make("probrl/CartPole-v1")
    env.reset(seed=0)
    assert env.render() is None
