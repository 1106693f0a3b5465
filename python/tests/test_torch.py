"""probrl.torch: the ARSM gradient of the PyTorch categorical VAE example is unbiased
against the exact gradient of a tiny model by enumeration; the other estimators and
bad input."""

import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import probrl.torch as pt  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
from categorical_vae import CategoricalVAE, encoder_loss, train_step  # noqa: E402


def tiny_model():
    torch.manual_seed(0)
    model = CategoricalVAE(pixels=4, dims=2, categories=3, hidden=(5,)).double()
    x = torch.tensor([[1.0, 0.0, 1.0, 1.0], [0.0, 1.0, 0.0, 0.0]], dtype=torch.float64)
    return model, x


def exact_encoder_gradient(model, x):
    """∇ of Σ_rows E_q[f(z)] w.r.t. the encoder's parameters, summing over all C^K z."""
    c, k = model.categories, model.dims
    grid = torch.tensor([[(i // c**d) % c for d in range(k)] for i in range(c**k)])
    logits = model.logits(x)
    total = 0.0
    for row in range(len(x)):
        xs = x[row : row + 1].expand(len(grid), -1)
        ls = logits[row : row + 1].expand(len(grid), -1, -1)
        log_q = torch.log_softmax(ls, -1).gather(-1, grid[..., None]).squeeze(-1).sum(1)
        total = total + (log_q.exp() * model.negative_elbo(xs, grid, ls)).sum()
    params = list(model.encoder.parameters())
    return torch.cat([g.flatten() for g in torch.autograd.grad(total, params)])


def estimated_gradients(model, x, estimator, draws):
    params = list(model.encoder.parameters())
    out = []
    for _ in range(draws):
        f, _ = encoder_loss(model, x, estimator)
        out.append(torch.cat([g.flatten() for g in torch.autograd.grad(f.sum(), params)]))
    return torch.stack(out)


@pytest.mark.parametrize("name", ["arsm", "ars", "rloo"])
def test_vae_encoder_gradient_is_unbiased(name):
    model, x = tiny_model()
    exact = exact_encoder_gradient(model, x)
    draws = 3000
    g = estimated_gradients(model, x, pt.CategoricalEstimator(name, seed=1, samples=3), draws)
    mean, se = g.mean(0), g.std(0) / draws**0.5
    z = ((mean - exact).abs() / se.clamp_min(1e-12)).max().item()
    # ~50 parameters: a 4.5-sigma bound fails by chance with probability < 1e-3.
    assert z < 4.5, z
    assert (exact.abs() > 1e-6).sum() > 10  # the check has something to check


def test_the_estimate_is_seeded_and_matches_the_numpy_estimator():
    from probrl import estimators as E

    logits = torch.randn(5, 3, 4, dtype=torch.float64, requires_grad=True)
    weights = torch.randn(3, 4, dtype=torch.float64)

    def reward(rows, actions):
        return weights[torch.arange(3), actions].sum(1) + rows

    f, z = pt.estimate(logits, reward, E.Generator(4))
    f.sum().backward()
    d = E.arsm(logits.detach().numpy(), E.Generator(4))
    g = d.estimate(lambda rows, a: (weights.numpy()[np.arange(3), a].sum(1) + rows))
    assert np.array_equal(z.numpy(), d.true_actions)
    assert np.array_equal(logits.grad.numpy(), g)


def test_a_training_step_runs_for_every_estimator():
    model, x = tiny_model()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    for name in pt.ESTIMATORS:
        loss = train_step(model, opt, x, pt.CategoricalEstimator(name, seed=0))
        assert np.isfinite(loss)


def test_bad_input_raises_clear_errors():
    reward = lambda rows, a: torch.zeros(len(rows))
    with pytest.raises(ValueError, match="unknown estimator"):
        pt.CategoricalEstimator("arsmm")
    with pytest.raises(ValueError, match=r"\(B, K, C\)"):
        pt.estimate(torch.zeros(2, 3), reward, 0)
    with pytest.raises(TypeError, match="floating point"):
        pt.estimate(torch.zeros(2, 3, 4, dtype=torch.long), reward, 0)
    with pytest.raises(ValueError, match="non-finite"):
        pt.estimate(torch.full((1, 1, 3), float("nan")), reward, 0)
    with pytest.raises(ValueError, match="reward returned shape"):
        pt.estimate(torch.zeros(2, 1, 3), lambda rows, a: torch.zeros(1), 0)
    with pytest.raises(ValueError, match="NaN"):
        pt.estimate(torch.zeros(2, 1, 3), lambda rows, a: torch.full((len(rows),), float("nan")), 0)
