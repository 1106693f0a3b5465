#!/usr/bin/env python3
"""IDAC updates per second, in one run on this machine: a PyTorch implementation of the
same IDAC update (Algorithm 7 of the dissertation, written here from its equations for
this benchmark: twin generator critics with the quantile Huber loss against the sorted
twin-minimum targets, the semi-implicit actor with Lemma 6's entropy bound and eq.
4.16's stop-gradient, the learned temperature, Polyak targets), on 1 and 2 torch
threads, against probrl's `idac` and `sac` on 1 and 2 threads; the headline ratio is
the best probrl rate over the best PyTorch rate.

Shapes: HalfCheetah-v5 (17 observations, 6 actions), minibatch M = 256, J = K = 51,
L = 21, noise dimension 5, 2×256 ReLU networks, Adam. The PyTorch update runs on random
minibatches (the update's cost does not depend on the data); probrl's is timed inside
`probrl train idac --env HalfCheetah-v5` over `--timed` updates after `--timed` random
steps (one environment step per update, a few percent of the time).

    .venv-sb3/bin/python scripts/bench_idac.py [--timed 100] [--torch-updates 30] [--torch-threads 1 2]
        [--probrl-threads 1 2] [--products] [--profile] [--settings 51,51,21 8,8,4 8,1,4]

`--products` times the hidden layer's three products at IDAC's critic batch
(M·K = 13,056 rows × 256 × 256: forward X·W, weights Xᵀ·D, delta D·Wᵀ) by probrl's
`nn::gemm` (`crates/nn/examples/gemm_rate.rs`, which also measures the core's FMA peak)
and by PyTorch (oneDNN/MKL) on one thread. `--profile` records the one-thread probrl
IDAC run with `perf` and reports the shares of the products, the transcendental
functions and the rest. `--settings J,K,L …` adds probrl's one-thread update rate at
each setting (what J, K and L cost).

Prints markdown tables and, as its last line, one JSON object.
"""

import argparse
import copy
import json
import math
import os
import pathlib
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
PROBRL = ROOT / "target" / "release" / "probrl"
OBS, ACT, NOISE, M, J, K, L = 17, 6, 5, 256, 51, 51, 21


def torch_rate(updates, seed, threads=1):
    import torch
    import torch.nn as nn
    import torch.nn.functional as F

    torch.set_num_threads(threads)
    torch.manual_seed(seed)

    def mlp(inputs, outputs):
        return nn.Sequential(nn.Linear(inputs, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(),
                             nn.Linear(256, outputs))

    actor = mlp(OBS + NOISE, 2 * ACT)
    critics = [mlp(OBS + ACT + NOISE, 1) for _ in range(2)]
    targets = [copy.deepcopy(c) for c in critics]
    for t in targets:
        t.requires_grad_(False)
    opt_actor = torch.optim.Adam(actor.parameters(), lr=3e-4)
    opt_critic = torch.optim.Adam([p for c in critics for p in c.parameters()], lr=3e-4)
    log_alpha = torch.zeros(1, requires_grad=True)
    opt_alpha = torch.optim.Adam([log_alpha], lr=3e-4)
    taus = (torch.arange(K, dtype=torch.float32) + 0.5) / K
    gamma, tau, target_entropy = 0.99, 0.005, -float(ACT)
    half_ln_2pi = 0.5 * math.log(2 * math.pi)

    def squash(out, e):
        mu, log_std = out.chunk(2, -1)
        log_std = log_std.clamp(-20.0, 2.0)
        u = mu + log_std.exp() * e
        return u, torch.tanh(u), mu, log_std

    def tile(x, n):
        return x.unsqueeze(1).expand(x.shape[0], n, x.shape[1])

    def quantile_huber(x, y):
        # x: (M, K) generator samples, y: (M, K) sorted targets; κ = 1, τ_k on sorted x.
        x_sorted = x.sort(dim=1).values
        u = y.unsqueeze(1) - x_sorted.unsqueeze(2)
        huber = torch.where(u.abs() <= 1.0, 0.5 * u * u, u.abs() - 0.5)
        weight = (taus.view(1, K, 1) - (u < 0).float()).abs()
        return (weight * huber).mean(dim=(1, 2)).mean()

    def update(s, a, r, s2, d):
        with torch.no_grad():
            _, a2, _, _ = squash(actor(torch.cat([s2, torch.randn(M, NOISE)], 1)), torch.randn(M, ACT))
            ys = []
            for z in range(2):
                inp = torch.cat([tile(s2, K), tile(a2, K), torch.randn(M, K, NOISE)], -1)
                g = targets[z](inp).squeeze(-1)
                ys.append((r.unsqueeze(1) + gamma * (1 - d).unsqueeze(1) * g).sort(dim=1).values)
            y = torch.minimum(ys[0], ys[1])
        critic_loss = 0.0
        for z in range(2):
            inp = torch.cat([tile(s, K), tile(a, K), torch.randn(M, K, NOISE)], -1)
            critic_loss = critic_loss + quantile_huber(critics[z](inp).squeeze(-1), y)
        opt_critic.zero_grad()
        critic_loss.backward()
        opt_critic.step()
        # Actor: J actions per state, L shared ξ, gradient through the actions only.
        for c in critics:
            c.requires_grad_(False)
        alpha = log_alpha.exp().detach()
        out = actor(torch.cat([tile(s, J), torch.randn(M, J, NOISE)], -1))
        u, a_pi, mu0, log_std0 = squash(out, torch.randn(M, J, ACT))
        with torch.no_grad():
            out_l = actor(torch.cat([tile(s, L), torch.randn(M, L, NOISE)], -1))
        mu = torch.cat([mu0.detach().unsqueeze(2), out_l[..., :ACT].unsqueeze(1).expand(M, J, L, ACT)], 2)
        ls = torch.cat([log_std0.detach().unsqueeze(2),
                        out_l[..., ACT:].clamp(-20.0, 2.0).unsqueeze(1).expand(M, J, L, ACT)], 2)
        log_n = (-0.5 * ((u.unsqueeze(2) - mu) / ls.exp()) ** 2 - ls - half_ln_2pi).sum(-1)
        jacobian = (2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))).sum(-1)
        log_mix = torch.logsumexp(log_n, 2) - math.log(L + 1) - jacobian
        inp = torch.cat([tile(s, J), a_pi, torch.randn(M, J, NOISE)], -1)
        q = 0.5 * (critics[0](inp) + critics[1](inp)).squeeze(-1)
        actor_loss = (-q + alpha * log_mix).mean()
        opt_actor.zero_grad()
        actor_loss.backward()
        opt_actor.step()
        for c in critics:
            c.requires_grad_(True)
        alpha_loss = (log_alpha * (-log_mix.detach() - target_entropy)).mean()
        opt_alpha.zero_grad()
        alpha_loss.backward()
        opt_alpha.step()
        with torch.no_grad():
            for t, c in zip(targets, critics):
                for pt, p in zip(t.parameters(), c.parameters()):
                    pt.mul_(1 - tau).add_(p, alpha=tau)

    def batch():
        return (torch.randn(M, OBS), torch.rand(M, ACT) * 2 - 1, torch.randn(M), torch.randn(M, OBS),
                (torch.rand(M) < 0.01).float())

    for _ in range(3):
        update(*batch())
    data = [batch() for _ in range(updates)]
    start = time.perf_counter()
    for b in data:
        update(*b)
    return updates / (time.perf_counter() - start)


def torch_rate_in_subprocess(updates, seed, threads):
    code = (f"import sys; sys.path.insert(0, {str(ROOT / 'scripts')!r}); import bench_idac; "
            f"print(bench_idac.torch_rate({updates}, {seed}, {threads}))")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def probrl_rate(algo, steps, seed, threads, extra=()):
    with tempfile.TemporaryDirectory() as tmp:
        out = pathlib.Path(tmp) / "run"
        config = pathlib.Path(tmp) / "defaults.toml"
        config.write_text("# the algorithm's defaults\n")
        cmd = [str(PROBRL), "train", algo, "--env", "HalfCheetah-v5", "--seed", str(seed), "--out", str(out),
               "--config", str(config), "--quiet", "--total-steps", str(2 * steps),
               "--set", f"learning_starts={steps}", "--set", f"eval_every={steps}",
               "--set", "eval_episodes=1", "--set", "checkpoint_every=1000000000",
               "--set", f"buffer_size={2 * steps}", *extra]
        subprocess.run(cmd, check=True, capture_output=True, env={**os.environ, "RAYON_NUM_THREADS": str(threads)})
        rows = [line.split(",") for line in (out / "timing.csv").read_text().splitlines()[1:]]
        walls = {int(r[0]): float(r[1]) for r in rows}
        return steps / (walls[max(walls)] - walls[min(walls)])


def products_pytorch(rows=13056, width=256, reps=5):
    """GFLOP/s of PyTorch's three hidden-layer products on one thread (best of 3)."""
    code = f"""
import time, torch
torch.set_num_threads(1)
x = torch.rand({rows}, {width}); w = torch.rand({width}, {width}) * 0.01; d = torch.rand({rows}, {width})
for f in (lambda: x @ w, lambda: x.t() @ d, lambda: d @ w.t()):
    f(); best = 1e9
    for _ in range(3):
        t = time.perf_counter()
        for _ in range({reps}): f()
        best = min(best, (time.perf_counter() - t) / {reps})
    print(2 * {rows} * {width} * {width} / best / 1e9)
"""
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return [float(v) for v in out.stdout.split()]


def products_probrl(rows=13056):
    """GFLOP/s of probrl's three products on one thread, and the core's FMA peak."""
    subprocess.run(["cargo", "build", "--release", "--quiet", "-p", "probrl-nn", "--example", "gemm_rate"],
                   check=True, cwd=ROOT)
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    out = subprocess.run([str(target / "release" / "examples" / "gemm_rate"), str(rows)], check=True,
                         capture_output=True, text=True, env={**os.environ, "RAYON_NUM_THREADS": "1"}).stdout
    rates = [float(line.split()[-2]) for line in out.splitlines()]
    return rates[:3], rates[3]


# Symbol prefixes of the profile's groups (gemm's kernels and packing, probrl's own product
# routes; libm's functions).
PRODUCT_SYMBOLS = ("gemm_f32", "gemm_common", "gemm::", "probrl_nn::gemm")
MATH_SYMBOLS = ("__ieee754_exp", "exp@", "__exp", "__expm1", "__cos", "__sin", "__ieee754_log", "__log",
                "log@", "__tanh", "tanh", "expf", "logf")


def profile(timed, seed):
    """perf's shares (percent of samples) of the products, libm's functions and the rest
    in a one-thread probrl IDAC run of `timed` updates."""
    with tempfile.TemporaryDirectory() as tmp:
        data = pathlib.Path(tmp) / "perf.data"
        cmd = ["perf", "record", "-q", "-F", "499", "-o", str(data), str(PROBRL), "train", "idac", "--env",
               "HalfCheetah-v5", "--seed", str(seed), "--out", str(pathlib.Path(tmp) / "run"), "--quiet",
               "--total-steps", str(2 * timed), "--set", f"learning_starts={timed}",
               "--set", f"eval_every={10 * timed}", "--set", "eval_episodes=1"]
        subprocess.run(cmd, check=True, capture_output=True, env={**os.environ, "RAYON_NUM_THREADS": "1"})
        report = subprocess.run(["perf", "report", "-i", str(data), "--no-children", "--sort", "symbol",
                                 "--stdio"], check=True, capture_output=True, text=True).stdout
    shares = {"products": 0.0, "exp/log/cos/tanh": 0.0, "rest": 0.0}
    for line in report.splitlines():
        parts = line.split()
        if len(parts) < 3 or not parts[0].endswith("%"):
            continue
        share, symbol = float(parts[0][:-1]), parts[2]
        if symbol.startswith(PRODUCT_SYMBOLS):
            shares["products"] += share
        elif symbol.startswith(MATH_SYMBOLS):
            shares["exp/log/cos/tanh"] += share
        else:
            shares["rest"] += share
    return shares


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--timed", type=int, default=100, help="probrl IDAC updates timed")
    p.add_argument("--sac-timed", type=int, default=1000, help="probrl SAC updates timed")
    p.add_argument("--torch-updates", type=int, default=30)
    p.add_argument("--torch-threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--probrl-threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--products", action="store_true", help="time the products against PyTorch's")
    p.add_argument("--profile", action="store_true", help="perf shares of a one-thread IDAC run")
    p.add_argument("--settings", nargs="*", default=[], metavar="J,K,L",
                   help="probrl's one-thread IDAC update rate at these settings")
    args = p.parse_args()
    if not PROBRL.exists():
        raise SystemExit(f"{PROBRL} is missing: run ./setup.sh")
    # Each torch thread count in its own process: torch fixes its pool on first use.
    r = {f"pytorch_idac_{t}_thread{'s' if t > 1 else ''}": torch_rate_in_subprocess(args.torch_updates, args.seed, t)
         for t in args.torch_threads}
    def suffix(t):
        return f"{t}_thread{'s' if t > 1 else ''}"

    for t in args.probrl_threads:
        r[f"probrl_idac_{suffix(t)}"] = probrl_rate("idac", args.timed, args.seed, t)
        r[f"probrl_sac_{suffix(t)}"] = probrl_rate("sac", args.sac_timed, args.seed, t)
    torch_cols = [k for k in r if k.startswith("pytorch_idac")]
    ours = [(f"probrl IDAC {t} thread{'s' if t > 1 else ''}", f"probrl_idac_{suffix(t)}") for t in args.probrl_threads]
    sacs = [(f"probrl SAC {t} thread{'s' if t > 1 else ''}", f"probrl_sac_{suffix(t)}") for t in args.probrl_threads]
    names = [f"PyTorch IDAC {k.split('_')[2]} thread{'s' if k.endswith('s') else ''}" for k in torch_cols]
    print("| | " + " | ".join(names + [n for n, _ in ours + sacs]) + " |")
    print("|---|" + "---:|" * (len(names) + len(ours) + len(sacs)))
    print("| updates/s | " + " | ".join([f"{r[k]:.2f}" for k in torch_cols] + [f"{r[k]:.2f}" for _, k in ours] +
                                       [f"{r[k]:.1f}" for _, k in sacs]) + " |")
    print()
    best_torch = max(r[k] for k in torch_cols)
    best_ours = max(r[k] for _, k in ours)
    r["speedup"] = best_ours / best_torch
    costs = ", ".join(f"{r[f'probrl_sac_{suffix(t)}'] / r[f'probrl_idac_{suffix(t)}']:.1f}× ({t} thread{'s' if t > 1 else ''})"
                      for t in args.probrl_threads)
    print(f"best probrl IDAC / best PyTorch IDAC: {r['speedup']:.2f}×; IDAC update cost / SAC's (probrl): {costs}")
    if args.products:
        ours, peak = products_probrl()
        theirs = products_pytorch()
        r["products_gflops"] = {"probrl": ours, "pytorch": theirs, "fma_peak": peak}
        print()
        print(f"Products at M·K = {M * K:,} rows × 256 × 256, one thread, GFLOP/s (this core's FMA peak: "
              f"{peak:.1f}):")
        print()
        print("| | forward X·W | weights Xᵀ·D | delta D·Wᵀ |")
        print("|---|---:|---:|---:|")
        for name, rates in (("probrl nn::gemm", ours), ("PyTorch", theirs)):
            print(f"| {name} | " + " | ".join(f"{v:.1f} ({100 * v / peak:.0f} %)" for v in rates) + " |")
    if args.profile:
        shares = profile(args.timed, args.seed)
        r["profile_shares"] = shares
        print()
        print("Profile of the one-thread probrl IDAC run (perf, percent of samples): " +
              ", ".join(f"{k} {v:.1f} %" for k, v in shares.items()))
    if args.settings:
        rates = {}
        for setting in args.settings:
            j, k, l = (int(v) for v in setting.split(","))
            extra = ["--set", f"policy_actions={j}", "--set", f"critic_samples={k}", "--set", f"entropy_samples={l}"]
            rates[setting] = probrl_rate("idac", args.timed, args.seed, 1, extra)
        r["settings_1_thread"] = rates
        print()
        print("| J, K, L | probrl IDAC updates/s (1 thread) | cost in SAC updates |")
        print("|---|---:|---:|")
        for setting, rate in rates.items():
            print(f"| {setting.replace(',', ', ')} | {rate:.2f} | {r['probrl_sac_1_thread'] / rate:.1f} |")
    print(json.dumps({"M": M, "J": J, "K": K, "L": L, **r}))


if __name__ == "__main__":
    main()
