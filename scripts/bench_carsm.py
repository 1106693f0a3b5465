#!/usr/bin/env python3
"""Seconds per CARSM update, in one run on this machine: a PyTorch implementation of the
same update (Ch. 3 of the dissertation, §3.3 and Algorithm 6, written here from its
equations for this benchmark) against `probrl bench-carsm` on 1 and 2 threads.

One update, as probrl's `carsm` agent does it: the on-policy targets y_t (discounted
returns, bootstrapped with V'(s) = E_{a~pi'} Q'(s, a) where a time limit cuts an
episode), L = T off-policy targets r + gamma (1 - d) V'(s') from a replay buffer (V' from
100 draws of the target policy), n_critic = 50 full-batch Adam steps of the critic on the
L + T rows, the pseudo actions of every state (the swap rule over all pairs, vectorised),
the unique pseudo action vectors that differ from the true action scored by the critic
in one batch, g_tkc = sum_j (F_cj - mean_m F_mj)(1/C - w_tkj) with shut-down dimensions
set to 0, one Adam step of the policy on -(1/TKC) sum g phi - lambda/(TK) sum H, and the
Polyak updates of both target networks. Networks: 2x64 tanh, Adam 1e-2.

Shapes: HalfCheetah (17 observations, K = 6, C = 11) and continuous CartPole (4
observations, K = 1, C = 1,001), T = 2,048, on synthetic data (standard-normal
observations and rewards, actions drawn by the policy, episodes cut every 1,000 / 200
steps), as `probrl bench-carsm` generates them.

    .venv-sb3/bin/python scripts/bench_carsm.py [--updates 3] [--large-updates 1] [--torch-threads 1 2] [--rounds 3]

`--rounds R` (`--large-rounds` for C = 1,001, whose PyTorch update takes about a minute)
times every contender R times, taking turns within each round: the table shows each
one's median and the median and range of the R same-round speed-ups (best probrl over
best PyTorch), so that a slow stretch of a shared machine falls on both sides.

Prints a markdown table and, as its last line, one JSON object (every round's times).
"""

import argparse
import copy
import json
import os
import pathlib
import statistics
import subprocess
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
PROBRL = ROOT / "target" / "release" / "probrl"
TASKS = [
    # name, obs, K, C, episode length
    ("HalfCheetah (K = 6, C = 11)", 17, 6, 11, 1000),
    ("CartPole continuous (K = 1, C = 1,001)", 4, 1, 1001, 200),
]
T, N_CRITIC, SAMPLES, GAMMA, TAU, LR, ENTROPY = 2048, 50, 100, 0.99, 0.01, 0.01, 0.01


def pseudo_actions(logw, phi):
    """Pseudo actions a^{m<->j} for every pair (m, j) of B rows of C categories: (B, C, C).

    Swapping w_m and w_j changes only the scores of m and j; the argmin is the smaller
    of those two or the best of the others (the first of the three smallest scores not
    in {m, j}).
    """
    import torch

    b, c = phi.shape
    s = logw - phi
    vals, idx = torch.topk(s, min(3, c), dim=1, largest=False)
    if c < 3:
        vals = torch.cat([vals, vals[:, -1:].expand(b, 3 - c)], 1)
        idx = torch.cat([idx, idx[:, -1:].expand(b, 3 - c)], 1)
    m = torch.arange(c).view(1, c, 1)
    j = torch.arange(c).view(1, 1, c)
    s_m = logw[:, None, :] - phi[:, :, None]  # score of m after the swap: ln w_j - phi_m
    s_j = logw[:, :, None] - phi[:, None, :]  # score of j after the swap: ln w_m - phi_j
    i1, i2, i3 = (idx[:, r].view(b, 1, 1) for r in range(3))
    v1, v2, v3 = (vals[:, r].view(b, 1, 1) for r in range(3))
    ok1 = (i1 != m) & (i1 != j)
    ok2 = (i2 != m) & (i2 != j)
    other_v = torch.where(ok1, v1, torch.where(ok2, v2, v3))
    other_i = torch.where(ok1, i1, torch.where(ok2, i2, i3))
    pair_i = torch.where(s_m < s_j, m.expand(b, c, c), j.expand(b, c, c))
    pair_v = torch.minimum(s_m, s_j)
    out = torch.where(pair_v < other_v, pair_i, other_i.expand(b, c, c))
    true = idx[:, 0].view(b, 1, 1).expand(b, c, c)
    eye = torch.eye(c, dtype=torch.bool).view(1, c, c)
    return torch.where(eye, true, out)


def check_pseudo_actions():
    """The vectorised swap rule against the definition on small random cases."""
    import torch

    g = torch.Generator().manual_seed(0)
    for c in (2, 3, 5, 9):
        w = torch.distributions.Dirichlet(torch.ones(c)).sample((20,))
        phi = torch.randn(20, c, generator=g)
        p = pseudo_actions(w.log(), phi)
        for b in range(20):
            for m in range(c):
                for jj in range(c):
                    ww = w[b].clone()
                    ww[m], ww[jj] = w[b, jj], w[b, m]
                    assert int(torch.argmin(ww.log() - phi[b])) == int(p[b, m, jj])


def torch_update_secs(obs_dim, k_dims, c, episode_len, updates, threads, seed):
    import torch
    import torch.nn as nn

    torch.set_num_threads(threads)
    torch.manual_seed(seed)

    def mlp(inputs, outputs):
        return nn.Sequential(nn.Linear(inputs, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(),
                             nn.Linear(64, outputs))

    policy, critic = mlp(obs_dim, k_dims * c), mlp(obs_dim + k_dims, 1)
    target_policy, target_critic = copy.deepcopy(policy), copy.deepcopy(critic)
    for net in (target_policy, target_critic):
        net.requires_grad_(False)
    opt_policy = torch.optim.Adam(policy.parameters(), lr=LR)
    opt_critic = torch.optim.Adam(critic.parameters(), lr=LR)
    bins = torch.linspace(-1.0, 1.0, c)
    capacity = 100_000
    buf = {
        "s": torch.zeros(capacity, obs_dim), "a": torch.zeros(capacity, k_dims),
        "r": torch.zeros(capacity), "s2": torch.zeros(capacity, obs_dim), "d": torch.zeros(capacity),
    }
    size = [0, 0]  # stored, next

    def v_target(states):
        """E_{a ~ pi'(.|s)} Q'(s, a) by SAMPLES draws."""
        with torch.no_grad():
            probs = torch.softmax(target_policy(states).view(-1, k_dims, c), -1)
            draws = torch.multinomial(probs.view(-1, c), SAMPLES, replacement=True)
            draws = draws.view(-1, k_dims, SAMPLES).transpose(1, 2)  # (n, SAMPLES, K)
            x = torch.cat([states[:, None, :].expand(-1, SAMPLES, -1), bins[draws]], -1)
            return target_critic(x.view(-1, obs_dim + k_dims)).view(-1, SAMPLES).mean(1)

    def rollout():
        s = torch.randn(T, obs_dim)
        with torch.no_grad():
            phi = policy(s).view(T, k_dims, c)
        e = torch.empty(T, k_dims, c).exponential_()
        w = e / e.sum(-1, keepdim=True)
        a = torch.argmin(w.log() - phi, -1)
        r = torch.randn(T)
        cut = torch.zeros(T, dtype=torch.bool)
        cut[episode_len - 1::episode_len] = True
        cut[-1] = True
        s2 = torch.cat([s[1:], torch.randn(1, obs_dim)])
        s2[cut] = torch.randn(int(cut.sum()), obs_dim)
        return s, phi, w, a, r, cut, s2

    def update(data):
        s, phi, w, a, r, cut, s2 = data
        a_val = bins[a]
        # Alg. 5: the transitions go to the replay buffer.
        i = (torch.arange(T) + size[1]) % capacity
        buf["s"][i], buf["a"][i], buf["r"][i], buf["s2"][i], buf["d"][i] = s, a_val, r, s2, 0.0
        size[1] = (size[1] + T) % capacity
        size[0] = min(size[0] + T, capacity)
        # On-policy targets, bootstrapped at the cuts.
        boot = torch.zeros(T)
        boot[cut] = v_target(s2[cut])
        y_on = torch.empty(T)
        g_run = 0.0
        for t in range(T - 1, -1, -1):
            g_run = float(r[t]) + GAMMA * (float(boot[t]) if cut[t] else g_run)
            y_on[t] = g_run
        # Off-policy targets (eq. 3.5 with the target networks).
        j = torch.randint(size[0], (T,))
        y_off = buf["r"][j] + GAMMA * (1 - buf["d"][j]) * v_target(buf["s2"][j])
        x = torch.cat([torch.cat([buf["s"][j], buf["a"][j]], 1), torch.cat([s, a_val], 1)])
        y = torch.cat([y_off, y_on])
        for _ in range(N_CRITIC):
            opt_critic.zero_grad()
            loss = ((critic(x).squeeze(1) - y) ** 2).mean()
            loss.backward()
            opt_critic.step()
        # Alg. 6: pseudo actions, unique vectors scored by the critic, g.
        g = torch.zeros(T, k_dims, c)
        chunk = max(1, (1 << 22) // (c * c * k_dims))
        pow_c = c ** torch.arange(k_dims)
        with torch.no_grad():
            for start in range(0, T, chunk):
                sl = slice(start, min(start + chunk, T))
                n = sl.stop - sl.start
                p = pseudo_actions(w[sl].log().reshape(-1, c), phi[sl].reshape(-1, c))
                p = p.view(n, k_dims, c, c)
                true = a[sl]
                code = (p * pow_c.view(1, k_dims, 1, 1)).sum(1)  # (n, C, C)
                true_code = (true * pow_c).sum(1).view(n, 1, 1)
                changed = code != true_code
                key = torch.arange(n).view(n, 1, 1) * (c ** k_dims) + code
                uniq, inverse = torch.unique(key[changed], return_inverse=True)
                rows = uniq // (c ** k_dims)
                acts = (uniq % (c ** k_dims)).view(-1, 1) // pow_c.view(1, -1) % c
                q = critic(torch.cat([s[sl][rows], bins[acts]], 1)).squeeze(1)
                f = y_on[sl].view(n, 1, 1).expand(n, c, c).clone()
                f[changed] = q[inverse]
                centred = f - f.mean(1, keepdim=True)
                wk = 1.0 / c - w[sl]  # (n, K, C)
                gk = torch.einsum("ncj,nkj->nkc", centred, wk)
                alive = (p != true.view(n, k_dims, 1, 1)).flatten(2).any(-1)  # Theorem 5
                g[sl] = gk * alive.unsqueeze(-1)
        logits = policy(s).view(T, k_dims, c)
        logp = torch.log_softmax(logits, -1)
        entropy = -(logp.exp() * logp).sum(-1)
        loss = -(g * logits).mean() - ENTROPY * entropy.mean()
        opt_policy.zero_grad()
        loss.backward()
        opt_policy.step()
        with torch.no_grad():
            for net, target in ((policy, target_policy), (critic, target_critic)):
                for p_on, p_t in zip(net.parameters(), target.parameters()):
                    p_t.mul_(1 - TAU).add_(p_on, alpha=TAU)

    update(rollout())  # fills the replay buffer, untimed
    total = 0.0
    for _ in range(updates):
        data = rollout()
        start = time.perf_counter()
        update(data)
        total += time.perf_counter() - start
    return total / updates


def probrl_secs(obs_dim, k_dims, c, episode_len, updates, threads, seed):
    cmd = [str(PROBRL), "bench-carsm", "--obs-dim", str(obs_dim), "--dims", str(k_dims),
           "--categories", str(c), "--episode-len", str(episode_len), "--updates", str(updates),
           "--seed", str(seed)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True,
                         env={**os.environ, "RAYON_NUM_THREADS": str(threads)})
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--updates", type=int, default=3)
    p.add_argument("--large-updates", type=int, default=1,
                   help="timed PyTorch updates for C = 1,001 (about two minutes each on one thread)")
    p.add_argument("--torch-threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rounds", type=int, default=3, help="interleaved measurements at C = 11 (median reported)")
    p.add_argument("--large-rounds", type=int, default=1, help="interleaved measurements at C = 1,001")
    args = p.parse_args()
    if not PROBRL.exists():
        raise SystemExit(f"{PROBRL} is missing: run ./setup.sh")
    if min(args.rounds, args.large_rounds) < 1:
        raise SystemExit("--rounds and --large-rounds must be at least 1")
    import torch

    check_pseudo_actions()
    results = []
    print("Medians of interleaved rounds; speed-up: median (range) of the same-round best probrl / best PyTorch.\n")
    print("| task | rounds | PyTorch (threads) s/update | probrl 1 thread | probrl 2 threads | best probrl / best PyTorch |")
    print("|---|---:|---|---|---|---|")
    for name, obs_dim, k_dims, c, ep in TASKS:
        large = c > 100
        torch_updates = args.large_updates if large else args.updates
        rounds = []
        for _ in range(args.large_rounds if large else args.rounds):
            torch_secs = {th: torch_update_secs(obs_dim, k_dims, c, ep, torch_updates, th, args.seed)
                          for th in args.torch_threads}
            ours = {th: probrl_secs(obs_dim, k_dims, c, ep, args.updates, th, args.seed) for th in (1, 2)}
            rounds.append({
                "torch_secs": {str(k): v for k, v in torch_secs.items()},
                "probrl_secs": {str(k): v["secs_per_update"] for k, v in ours.items()},
                "unique_pseudo_actions": ours[1]["unique_pseudo_actions"],
                "speedup": min(torch_secs.values()) / min(r["secs_per_update"] for r in ours.values()),
            })
        torch_med = {k: statistics.median([r["torch_secs"][k] for r in rounds]) for k in rounds[0]["torch_secs"]}
        ours_med = {k: statistics.median([r["probrl_secs"][k] for r in rounds]) for k in ("1", "2")}
        speedups = [r["speedup"] for r in rounds]
        speedup = statistics.median(speedups)
        torch_cell = ", ".join(f"{s:.3f} ({th})" for th, s in torch_med.items())
        spread = f" ({min(speedups):.2f}–{max(speedups):.2f})" if len(rounds) > 1 else ""
        print(f"| {name} | {len(rounds)} | {torch_cell} | {ours_med['1']:.3f} | "
              f"{ours_med['2']:.3f} | {speedup:.2f}x{spread} |")
        results.append({
            "task": name, "obs_dim": obs_dim, "dims": k_dims, "categories": c,
            "torch_secs": torch_med, "probrl_secs": ours_med,
            "unique_pseudo_actions": rounds[0]["unique_pseudo_actions"],
            "speedup": speedup, "speedup_min": min(speedups), "speedup_max": max(speedups),
            "rounds": rounds,
        })
    print(json.dumps({"torch": torch.__version__, "steps": T, "critic_steps": N_CRITIC,
                      "updates": args.updates, "results": results}))


if __name__ == "__main__":
    main()
