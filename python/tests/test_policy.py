"""probrl.load / Policy.predict / probrl.evaluate_policy: a trained agent acts in
Python exactly as `probrl eval` (the Rust policy) does, on probrl's Gymnasium envs and
on Gymnasium's own, with SB3's conventions; bad input raises clear errors."""

import json
import subprocess

import numpy as np
import pytest

import probrl

gym = pytest.importorskip("gymnasium")


@pytest.fixture(scope="module")
def td3_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("policy") / "td3"
    probrl.train("td3", "Pendulum-v1", seed=2, total_steps=1500, out=out,
                 overrides={"eval_every": 500})
    return out


def test_evaluate_repeats_the_runs_last_evaluation_and_the_cli(probrl_bin, td3_run):
    policy = probrl.load(td3_run)
    assert (policy.algo, policy.env_id, policy.seed) == ("td3", "Pendulum-v1", 2)
    logged = probrl.read_metrics(td3_run)[-1]["charts/eval_return"]
    returns = policy.evaluate(episodes=5)
    assert float(np.mean(returns)) == logged
    cli = subprocess.run([probrl_bin, "eval", str(td3_run), "--quiet"], check=True,
                         capture_output=True, text=True)
    assert json.loads(cli.stdout.splitlines()[-1])["returns"] == returns


@pytest.mark.parametrize("make", [lambda: gym.make("probrl/Pendulum-v1"), lambda: gym.make("Pendulum-v1")],
                         ids=["probrl-env", "gymnasium-env"])
def test_predict_plays_the_cli_evaluation_bit_for_bit_on_gymnasium_envs(probrl_bin, td3_run, make):
    # `probrl eval` gives each episode's reset seed: predict on a Gymnasium env reset
    # with it plays the same episode, so the returns agree to the last bit.
    cli = subprocess.run([probrl_bin, "eval", str(td3_run), "--quiet", "--episodes", "2"],
                         check=True, capture_output=True, text=True)
    report = json.loads(cli.stdout.splitlines()[-1])
    policy = probrl.load(td3_run)
    env = make()
    for seed, expected in zip(report["reset_seeds"], report["returns"]):
        obs, _ = env.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            action, state = policy.predict(obs, deterministic=True)
            assert state is None and action.dtype == np.float32 and action.shape == (1,)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        assert total == expected


def test_predict_batches_and_samples_and_evaluate_policy_follows_sb3(td3_run):
    policy = probrl.load(td3_run)
    rng = np.random.default_rng(0)
    batch = rng.uniform(-1, 1, size=(4, 3)).astype(np.float32)
    actions, _ = policy.predict(batch, deterministic=True)
    assert actions.shape == (4, 1) and actions.dtype == np.float32
    for row, action in zip(batch, actions):
        assert np.array_equal(policy.predict(row, deterministic=True)[0], action)
    assert np.all(np.abs(actions) <= 2.0)
    sampled = np.array([policy.predict(batch[0])[0] for _ in range(5)])
    assert len({float(a[0]) for a in sampled}) > 1, "SB3's default samples"
    env = gym.make("probrl/Pendulum-v1")
    mean, std = probrl.evaluate_policy(policy, env, n_eval_episodes=2, seed=5)
    rewards, lengths = probrl.evaluate_policy(policy, env, n_eval_episodes=2, seed=5,
                                              return_episode_rewards=True)
    assert mean == pytest.approx(np.mean(rewards)) and std == pytest.approx(np.std(rewards))
    assert lengths == [200, 200]


def test_a_discrete_policy_predicts_indices(tmp_path):
    out = tmp_path / "a2c"
    probrl.train("a2c", "CartPole-v1", episodes=10, out=out)
    policy = probrl.load(out)
    obs, _ = gym.make("CartPole-v1").reset(seed=0)
    action, _ = policy.predict(obs, deterministic=True)
    assert action.dtype == np.int64 and action.shape == () and action in (0, 1)
    actions, _ = policy.predict(np.stack([obs, obs]), deterministic=True)
    assert actions.shape == (2,) and actions[0] == action


def test_bad_inputs_raise_clear_errors(td3_run, tmp_path):
    with pytest.raises(ValueError, match="not a run directory"):
        probrl.load(tmp_path)
    policy = probrl.load(td3_run)
    with pytest.raises(ValueError, match=r"takes \(3,\) or \(n, 3\)"):
        policy.predict(np.zeros(4))
    with pytest.raises(ValueError, match="finite"):
        policy.predict(np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="does not load for CartPole-v1"):
        probrl.load(td3_run, env="CartPole-v1")
    with pytest.raises(ValueError, match="at least 1"):
        policy.evaluate(episodes=0)
