"""probrl.estimators: the CLI's numbers for the same seed, unbiasedness against the
exact gradient, batches equal to row-by-row draws, and clear errors for bad input."""

import json
import subprocess

import numpy as np
import pytest

from probrl import estimators as E

LOGITS = [0.3, -0.8, 1.1, 0.0, -0.2]
REWARDS = [1.0, -0.5, 2.0, 0.25, 3.0]
KINDS = ["true", "reinforce", "rloo", "ar", "ars", "arsm", "gumbel-softmax", "st-gumbel-softmax", "relax"]


def cli_grad(probrl_bin, kind, samples, seed, extra=()):
    out = subprocess.run(
        [probrl_bin, "grad", "--estimator", kind, "--logits", ",".join(map(str, LOGITS)),
         "--rewards", ",".join(map(str, REWARDS)), "--samples", str(samples), "--seed", str(seed), "--json", *extra],
        check=True, capture_output=True, text=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("kind", KINDS)
def test_monte_carlo_equals_the_cli(probrl_bin, kind):
    assert E.monte_carlo(kind, LOGITS, REWARDS, samples=500, seed=7) == cli_grad(probrl_bin, kind, 500, 7)


def test_monte_carlo_options_reach_the_estimators(probrl_bin):
    ours = E.monte_carlo("rloo", LOGITS, REWARDS, samples=300, seed=1, rloo_samples=4)
    assert ours == cli_grad(probrl_bin, "rloo", 300, 1, ["--rloo-samples", "4"])
    ours = E.monte_carlo("gumbel-softmax", LOGITS, REWARDS, samples=300, seed=1, temperature=0.7)
    assert ours == cli_grad(probrl_bin, "gumbel-softmax", 300, 1, ["--temperature", "0.7"])


def welford_mean(gradients):
    mean = np.zeros(gradients.shape[1])
    for n, g in enumerate(gradients, start=1):
        mean += (g - mean) / n
    return mean


@pytest.mark.parametrize("kind", ["reinforce", "rloo", "ar", "ars", "arsm", "gumbel-softmax"])
def test_two_phase_draws_give_the_cli_numbers_bit_for_bit(probrl_bin, kind):
    # A batch of N rows draws what `probrl grad` draws for N samples, in order.
    n, f = 400, np.array(REWARDS)
    logits = np.tile(np.array(LOGITS), (n, 1, 1))
    rng = E.Generator(11)
    if kind in ("ars", "arsm"):
        d = (E.arsm if kind == "arsm" else E.ars)(logits, rng)
        g = d.gradient(f[d.true_actions[:, 0]], f[d.pseudo_actions[:, 0]])
    elif kind == "ar":
        d = E.ar(logits, rng)
        g = d.gradient(f[d.true_actions[:, 0]])
    elif kind == "reinforce":
        d = E.reinforce(logits, rng)
        g = d.gradient(f[d.actions[:, :, 0]])
    elif kind == "rloo":
        d = E.rloo(logits, rng, samples=2)
        g = d.gradient(f[d.actions[:, :, 0]])
    else:
        d = E.gumbel_softmax(logits, rng, temperature=0.2)
        g = d.backward(np.broadcast_to(f, (n, 1, len(f))))
    expected = cli_grad(probrl_bin, kind, n, 11)["mean"]
    assert welford_mean(g[:, 0, :]).tolist() == expected


def test_a_batch_equals_its_rows_drawn_one_by_one():
    logits = np.random.default_rng(0).normal(size=(6, 3, 4))
    batch = E.arsm(logits, E.Generator(5))
    rng = E.Generator(5)
    rows = [E.arsm(logits[b : b + 1], rng) for b in range(6)]
    assert np.array_equal(batch.true_actions, np.concatenate([r.true_actions for r in rows]))
    assert np.array_equal(batch.pseudo_actions, np.concatenate([r.pseudo_actions for r in rows]))
    f = lambda rows_, a: np.sin(a @ np.array([1.0, 2.0, 3.0]) + rows_)
    g = batch.estimate(f)
    g_rows = np.concatenate([r.estimate(lambda _, a, b=b: f(np.full(len(a), b), a)) for b, r in enumerate(rows)])
    assert np.array_equal(g, g_rows)


def enumerate_rewards(f, dims, categories):
    """f of every action vector in odometer order, the first dimension fastest."""
    index = np.arange(categories**dims)
    grid = (index[:, None] // categories ** np.arange(dims)) % categories
    return grid, f(grid)


@pytest.mark.parametrize("estimator", ["arsm", "arsm-sparse", "ars", "ar", "reinforce", "rloo"])
def test_multivariate_estimators_are_unbiased(estimator):
    dims, categories, n = 3, 4, 40_000
    rng0 = np.random.default_rng(3)
    phi = rng0.normal(size=(1, dims, categories))
    weights = rng0.normal(size=(dims, categories))
    f = lambda a: np.tanh(weights[np.arange(dims), a].sum(-1)) + 0.5 * (a[:, 0] == a[:, 1])
    grid, table = enumerate_rewards(f, dims, categories)
    exact = E.true_gradient(phi, table[None, :])[0]
    logits = np.repeat(phi, n, axis=0)
    reward = lambda rows, a: f(a)
    rng = E.Generator(2)
    if estimator.startswith("arsm"):
        g = E.arsm(logits, rng).estimate(reward, sparse=estimator.endswith("sparse"))
    elif estimator == "ars":
        g = E.ars(logits, rng).estimate(reward)
    elif estimator == "ar":
        g = E.ar(logits, rng).estimate(reward)
    elif estimator == "reinforce":
        g = E.reinforce(logits, rng).estimate(reward)
    else:
        g = E.rloo(logits, rng, samples=3).estimate(reward)
    mean, se = g.mean(0), g.std(0, ddof=1) / np.sqrt(n)
    z = np.abs(mean - exact) / np.where(se > 0, se, 1.0)
    # 12 components: a 4.5-sigma bound fails by chance with probability < 1e-4.
    assert z.max() < 4.5, (estimator, z.max(), mean, exact)


def test_exact_gradient_by_enumeration_matches_the_univariate_formula():
    phi = np.array([[[0.2, -1.0, 0.5]]])
    f = np.array([1.0, 3.0, -2.0])
    p = np.exp(phi[0, 0]) / np.exp(phi[0, 0]).sum()
    expected = p * (f - p @ f)
    assert np.allclose(E.true_gradient(phi, f[None, :])[0, 0], expected, rtol=0, atol=1e-15)


def test_sparse_arsm_zeroes_shut_down_dimensions():
    logits = np.zeros((50, 4, 3))
    logits[:, 1, 0] = 30.0  # dimension 1 is almost surely category 0: swaps rarely change it
    d = E.arsm(logits, E.Generator(0))
    g = d.estimate(lambda rows, a: a.sum(1).astype(float), sparse=True)
    assert d.shut_down[:, 1].mean() > 0.9
    assert np.all(g[d.shut_down] == 0.0)


def test_pseudo_actions_are_unique_and_differ_from_the_true_action():
    d = E.arsm(np.random.default_rng(1).normal(size=(20, 2, 6)), 4)
    for b in range(20):
        mine = d.pseudo_actions[d.offsets[b] : d.offsets[b + 1]]
        assert len({tuple(a) for a in mine}) == len(mine)
        assert not any(np.array_equal(a, d.true_actions[b]) for a in mine)
        assert len(mine) <= 6 * 5 // 2
    assert np.array_equal(d.evaluations, 1 + np.diff(d.offsets))


@pytest.mark.parametrize(
    "logits, error, message",
    [
        (np.zeros((2, 3, 4), dtype=complex), TypeError, "real numbers"),
        (np.array([["a", "b"]]), TypeError, "real numbers"),
        (np.zeros((2, 4)), ValueError, r"\(B, K, C\)"),
        (np.zeros((2, 3, 1)), ValueError, "at least 2 categories"),
        (np.zeros((0, 3, 4)), ValueError, "at least one row"),
        (np.array([[[0.0, np.nan, 1.0]]]), ValueError, "non-finite"),
        (np.array([[[0.0, np.inf, 1.0]]]), ValueError, "non-finite"),
    ],
)
def test_bad_logits_raise_clear_errors(logits, error, message):
    for draw in (E.arsm, E.ars, E.ar, E.reinforce, E.gumbel_softmax):
        with pytest.raises(error, match=message):
            draw(logits, E.Generator(0))


def test_bad_rewards_and_arguments_raise_clear_errors():
    d = E.arsm(np.zeros((2, 2, 3)), E.Generator(0))
    n = len(d.pseudo_actions)
    with pytest.raises(ValueError, match="pseudo_rewards has"):
        d.gradient(np.zeros(2), np.zeros(n + 1))
    with pytest.raises(ValueError, match="true_rewards has"):
        d.gradient(np.zeros(3), np.zeros(n))
    with pytest.raises(ValueError, match="non-finite"):
        d.gradient(np.array([0.0, np.nan]), np.zeros(n))
    with pytest.raises(ValueError, match="f returned"):
        d.estimate(lambda rows, a: np.zeros(1))
    with pytest.raises(TypeError, match="Generator or a seed"):
        E.arsm(np.zeros((1, 1, 3)), "seed")
    with pytest.raises(ValueError, match="at least 2 samples"):
        E.rloo(np.zeros((1, 1, 3)), 0, samples=1)
    with pytest.raises(ValueError, match="temperature"):
        E.gumbel_softmax(np.zeros((1, 1, 3)), 0, temperature=0.0)
    with pytest.raises(ValueError, match="unknown estimator"):
        E.monte_carlo("arsmm", LOGITS, REWARDS)
    with pytest.raises(ValueError, match=r"\(B, C\*\*K\)"):
        E.true_gradient(np.zeros((1, 2, 3)), np.zeros((1, 8)))
    with pytest.raises(OverflowError):
        E.Generator(-1)


def test_generator_state_round_trips():
    rng = E.Generator(9)
    state = rng.state
    a = E.arsm(np.zeros((3, 2, 5)), rng).true_actions
    rng.state = state
    assert np.array_equal(E.arsm(np.zeros((3, 2, 5)), rng).true_actions, a)
