#!/usr/bin/env python3
"""Reference for `probrl vae` speed: one ARSM training epoch of the one-layer categorical
VAE (Table A.1; K = 20, C = 10, batch 200, Adam) in PyTorch, on the same data and with
the same estimator as probrl (multivariate ARSM, Prop 7: one Dirichlet draw per variable,
swap (c, j) applied to all K dimensions at once, the unique pseudo vectors of each data
point deduplicated and decoded in one batch).

    .venv-bench/bin/python scripts/bench_vae_pytorch.py --data-dir ../shared/data/mnist

prints one JSON line: train_secs (the optimisation loop only, no evaluation), batches,
decoded rows per batch, final mean training -ELBO. `scripts/bench_vae.sh` runs it beside
`probrl vae --estimator arsm --epochs 1` in the same session.
"""
import argparse
import gzip
import json
import os
import time

import numpy as np
import torch
from torch import nn


def load_train_images(data_dir):
    path = os.path.join(data_dir, "train-images-idx3-ubyte.gz")
    opener = gzip.open if os.path.exists(path) else open
    if not os.path.exists(path):
        path = path[:-3]
    with opener(path, "rb") as f:
        raw = f.read()
    assert int.from_bytes(raw[:4], "big") == 0x803, "not an idx3 image file"
    images = np.frombuffer(raw, dtype=np.uint8, offset=16).reshape(-1, 784)
    # TF 1's read_data_sets: the first 5,000 images validate, the other 55,000 train.
    return torch.from_numpy((images[5000:] / 255.0 > 0.5).astype(np.float32))


def mlp(sizes):
    layers = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i + 2 < len(sizes):
            layers.append(nn.LeakyReLU(0.2))
    return nn.Sequential(*layers)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--data-dir", default=os.environ.get("PROBRL_DATA_DIR"))
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--batches", type=int, default=None, help="stop early")
    parser.add_argument("--lr", type=float, default=5e-4)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    K, C, B = 20, 10, 200
    x_train = load_train_images(args.data_dir)
    enc = mlp([784, 512, 256, K * (C - 1)])
    dec = mlp([K * C, 256, 512, 784])
    opt = torch.optim.Adam(list(enc.parameters()) + list(dec.parameters()), lr=args.lr)
    pairs = [(c, j) for c in range(C) for j in range(c + 1, C)]
    c_idx = torch.tensor([p[0] for p in pairs])
    j_idx = torch.tensor([p[1] for p in pairs])
    perms = torch.arange(C).repeat(len(pairs), 1)
    perms[torch.arange(len(pairs)), c_idx] = j_idx
    perms[torch.arange(len(pairs)), j_idx] = c_idx
    log_uniform = -K * np.log(C)

    def neg_elbo(x, z, phi):
        """-ln p(x|z) - ln p(z) + ln q(z|x) per row; z is (n, K) categories."""
        logits = dec(nn.functional.one_hot(z, C).float().view(-1, K * C))
        recon = nn.functional.binary_cross_entropy_with_logits(logits, x, reduction="none").sum(1)
        log_q = torch.log_softmax(phi, -1).gather(-1, z[..., None]).squeeze(-1).sum(-1)
        return recon + log_q - log_uniform, recon

    order = torch.randperm(x_train.shape[0])
    batches = x_train.shape[0] // B if args.batches is None else args.batches
    rows_total, elbo_total = 0, 0.0
    start = time.perf_counter()
    for b in range(batches):
        x = x_train[order[b * B:(b + 1) * B]]
        free = enc(x)
        phi = torch.cat([torch.zeros(B, K, 1), free.view(B, K, C - 1)], -1)
        with torch.no_grad():
            e = -torch.log(torch.rand(B, K, C).clamp_min(1e-30))
            pi = e / e.sum(-1, keepdim=True)
            log_pi = torch.log(pi)
            z = (log_pi - phi).argmin(-1)  # (B, K)
        # The true sample: its reconstruction trains the decoder.
        f_true, recon = neg_elbo(x, z, phi.detach())
        f_true_detached = f_true.detach()
        with torch.no_grad():
            pseudo = (log_pi[:, :, perms] - phi[:, :, None, :]).argmin(-1)  # (B, K, P)
            pseudo = pseudo.permute(0, 2, 1)  # (B, P, K)
            changed = (pseudo != z[:, None, :]).any(-1)  # (B, P)
            owner = torch.arange(B)[:, None].expand(B, len(pairs))[changed]
            rows = torch.cat([owner[:, None], pseudo[changed]], 1)
            unique, inverse = torch.unique(rows, dim=0, return_inverse=True)
            f_unique, _ = neg_elbo(x[unique[:, 0]], unique[:, 1:], phi[unique[:, 0]])
            F_pairs = f_true_detached[:, None].expand(B, len(pairs)).clone()
            F_pairs[changed] = f_unique[inverse]
            F = f_true_detached[:, None, None].expand(B, C, C).clone()
            F[:, c_idx, j_idx] = F_pairs
            F[:, j_idx, c_idx] = F_pairs
            F_tilde = F - F.mean(-1, keepdim=True)
            grad_phi = torch.matmul(1.0 / C - pi, F_tilde)  # (B, K, C)
        loss = recon.mean() + (phi * grad_phi).sum() / B
        opt.zero_grad()
        loss.backward()
        opt.step()
        rows_total += B + unique.shape[0]
        elbo_total += f_true.detach().mean().item()
    train_secs = time.perf_counter() - start
    print(json.dumps({
        "implementation": "pytorch",
        "torch": torch.__version__,
        "threads": args.threads,
        "batches": batches,
        "train_secs": train_secs,
        "secs_per_batch": train_secs / batches,
        "decoded_rows_per_batch": rows_total / batches,
        "train_neg_elbo": elbo_total / batches,
    }))


if __name__ == "__main__":
    main()
