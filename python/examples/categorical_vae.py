"""The categorical VAE of Table 2.1 (dissertation §2.4.2, Table A.1) in PyTorch, its
encoder trained with probrl's ARSM gradient (or ARS, AR, RLOO, REINFORCE).

    python python/examples/categorical_vae.py --epochs 5 --estimator arsm

Model as the ARSM authors built it: K = 20 categorical variables of C = 10 categories;
encoder 784 → 512 → 256 → K(C − 1) with LeakyReLU(0.2), each variable's first logit
pinned at 0; decoder one-hot(z) → 256 → 512 → 784 Bernoulli logits; uniform prior;
Adam 5e-4, batches of 200, MNIST binarised at 0.5, the first 5,000 training images for
validation. f(z) = −ln p(x|z) − ln p(z) + ln q(z|x) is the single-sample −ELBO; the
estimator differentiates E_q[f] through the encoder's logits (with q held fixed inside
f, which keeps it unbiased), the decoder is differentiated at the sampled z.
"""

from __future__ import annotations

import argparse
import gzip
import math
import os
import time
from pathlib import Path
from typing import Sequence, Tuple

import numpy as np
import torch
from torch import nn

import probrl.torch as pt


class CategoricalVAE(nn.Module):
    """Encoder q(z|x) and decoder p(x|z) with K variables of C categories."""

    def __init__(self, pixels: int = 784, dims: int = 20, categories: int = 10, hidden: Sequence[int] = (512, 256)):
        super().__init__()
        self.dims, self.categories = dims, categories
        widths = [pixels, *hidden]
        enc = []
        for a, b in zip(widths, widths[1:]):
            enc += [nn.Linear(a, b), nn.LeakyReLU(0.2)]
        enc.append(nn.Linear(widths[-1], dims * (categories - 1)))
        self.encoder = nn.Sequential(*enc)
        widths = [dims * categories, *reversed(hidden)]
        dec = []
        for a, b in zip(widths, widths[1:]):
            dec += [nn.Linear(a, b), nn.LeakyReLU(0.2)]
        dec.append(nn.Linear(widths[-1], pixels))
        self.decoder = nn.Sequential(*dec)
        for m in self.modules():
            if isinstance(m, nn.Linear):  # TensorFlow's defaults, as the authors used
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        """The encoder's logits (B, K, C), the first of each variable pinned at 0."""
        free = self.encoder(x).view(-1, self.dims, self.categories - 1)
        return torch.cat([torch.zeros_like(free[..., :1]), free], dim=-1)

    def negative_elbo(self, x: torch.Tensor, z: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
        """f(z) = −ln p(x|z) − ln p(z) + ln q(z|x) per row, for actions z (M, K) of the
        rows x (M, 784) with encoder logits (M, K, C)."""
        onehot = nn.functional.one_hot(z, self.categories).to(x.dtype).flatten(1)
        recon = self.decoder(onehot)
        log_px = -nn.functional.binary_cross_entropy_with_logits(recon, x, reduction="none").sum(1)
        log_q = torch.log_softmax(logits, -1).gather(-1, z[..., None]).squeeze(-1).sum(1)
        log_p = -self.dims * math.log(self.categories)
        return -log_px - log_p + log_q


def encoder_loss(model: CategoricalVAE, x: torch.Tensor, estimator: pt.CategoricalEstimator) -> Tuple[torch.Tensor, torch.Tensor]:
    """(f of the samples with the estimator's gradient to the encoder, the samples)."""
    logits = model.logits(x)
    held = logits.detach()

    def reward(rows: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return model.negative_elbo(x[rows], actions, held[rows])

    return estimator(logits, reward)


def train_step(model: CategoricalVAE, optimizer: torch.optim.Optimizer, x: torch.Tensor, estimator: pt.CategoricalEstimator) -> float:
    """One Adam step on both networks; returns the batch's mean −ELBO."""
    f, z = encoder_loss(model, x, estimator)
    if z.dim() == 3:  # RLOO: the decoder learns from every draw
        b, n, k = z.shape
        rows = torch.arange(b).repeat_interleave(n)
        decoder_f = model.negative_elbo(x[rows], z.reshape(b * n, k), model.logits(x).detach()[rows])
    else:
        decoder_f = model.negative_elbo(x, z, model.logits(x).detach())
    optimizer.zero_grad()
    (f.mean() + decoder_f.mean()).backward()
    optimizer.step()
    return float(f.detach().mean())


def load_mnist(directory: Path) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Binarised (train, validation, test) images as float32 arrays."""

    def images(name: str) -> np.ndarray:
        with gzip.open(directory / name) as f:
            data = f.read()
        n = int.from_bytes(data[4:8], "big")
        pixels = np.frombuffer(data, dtype=np.uint8, offset=16).reshape(n, 784)
        return (pixels / 255.0 > 0.5).astype(np.float32)

    train = images("train-images-idx3-ubyte.gz")
    return train[5000:], train[:5000], images("t10k-images-idx3-ubyte.gz")


def evaluate(model: CategoricalVAE, data: np.ndarray, seed: int) -> float:
    """Mean single-sample −ELBO over a split."""
    g = torch.Generator().manual_seed(seed)
    total = 0.0
    with torch.no_grad():
        for start in range(0, len(data), 1000):
            x = torch.from_numpy(data[start : start + 1000])
            logits = model.logits(x)
            probs = torch.softmax(logits, -1).flatten(0, 1)
            z = torch.multinomial(probs, 1, generator=g).view(len(x), -1)
            total += float(model.negative_elbo(x, z, logits).sum())
    return total / len(data)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--estimator", default="arsm", choices=pt.ESTIMATORS)
    parser.add_argument("--epochs", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--lr", type=float, default=5e-4)
    parser.add_argument("--batch-size", type=int, default=200)
    parser.add_argument("--rloo-samples", type=int, default=2)
    default_data = os.environ.get("PROBRL_DATA_DIR", str(Path(__file__).resolve().parents[3] / "shared" / "data" / "mnist"))
    parser.add_argument("--data-dir", type=Path, default=Path(default_data))
    args = parser.parse_args()

    torch.manual_seed(args.seed)
    train, valid, test = load_mnist(args.data_dir)
    model = CategoricalVAE()
    optimizer = torch.optim.Adam(model.parameters(), lr=args.lr)
    estimator = pt.CategoricalEstimator(args.estimator, seed=args.seed, samples=args.rloo_samples)
    order = np.random.default_rng(args.seed)
    for epoch in range(1, args.epochs + 1):
        started = time.perf_counter()
        perm = order.permutation(len(train))
        losses = [
            train_step(model, optimizer, torch.from_numpy(train[perm[i : i + args.batch_size]]), estimator)
            for i in range(0, len(train) - args.batch_size + 1, args.batch_size)
        ]
        print(
            f"epoch {epoch}: train −ELBO {np.mean(losses):.2f}, valid {evaluate(model, valid, epoch):.2f}, "
            f"test {evaluate(model, test, epoch):.2f} ({time.perf_counter() - started:.1f} s)"
        )


if __name__ == "__main__":
    main()
