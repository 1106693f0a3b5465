#!/usr/bin/env python3
"""A single-file, CleanRL-style SAC in PyTorch — the baseline of
scripts/bench_mujoco.py. It does per environment step exactly the work probrl's
`sac` does (Stable-Baselines3's update order): one minibatch of 256, the temperature
step, the twin-critic step against targets from the target critics, the actor step
against the updated critics, and a Polyak update of the targets with τ = 0.005 —
every network 2×256 ReLU, Adam 3e-4. (CleanRL's own default delays the actor to every
second step and uses a critic learning rate of 1e-3; here every step updates all, as
SB3 and probrl do, so that the three programs do the same arithmetic.)

Usage: python scripts/sac_pytorch.py --env HalfCheetah-v5 --learning-starts 1000
       --timed-steps 2000 [--seed 0] [--threads 1]
Prints one JSON line: {"steps_per_second": …} over the timed steps after
learning_starts.
"""

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


class SoftQ(nn.Module):
    def __init__(self, obs_dim, act_dim):
        super().__init__()
        self.fc1 = nn.Linear(obs_dim + act_dim, 256)
        self.fc2 = nn.Linear(256, 256)
        self.fc3 = nn.Linear(256, 1)

    def forward(self, x, a):
        x = torch.cat([x, a], 1)
        return self.fc3(F.relu(self.fc2(F.relu(self.fc1(x)))))


class Actor(nn.Module):
    def __init__(self, obs_dim, act_dim):
        super().__init__()
        self.fc1 = nn.Linear(obs_dim, 256)
        self.fc2 = nn.Linear(256, 256)
        self.mean = nn.Linear(256, act_dim)
        self.log_std = nn.Linear(256, act_dim)

    def forward(self, x):
        h = F.relu(self.fc2(F.relu(self.fc1(x))))
        return self.mean(h), self.log_std(h).clamp(LOG_STD_MIN, LOG_STD_MAX)

    def sample(self, x):
        mean, log_std = self(x)
        std = log_std.exp()
        u = mean + std * torch.randn_like(mean)
        a = torch.tanh(u)
        log_prob = (-0.5 * ((u - mean) / std) ** 2 - log_std - 0.5 * np.log(2 * np.pi)).sum(1)
        log_prob -= (2 * (np.log(2) - u - F.softplus(-2 * u))).sum(1)
        return a, log_prob


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--env", default="HalfCheetah-v5")
    p.add_argument("--learning-starts", type=int, default=1000)
    p.add_argument("--timed-steps", type=int, default=2000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    env = gym.make(args.env)
    obs_dim = env.observation_space.shape[0]
    act_dim = env.action_space.shape[0]
    low, high = env.action_space.low, env.action_space.high
    actor = Actor(obs_dim, act_dim)
    qf1, qf2 = SoftQ(obs_dim, act_dim), SoftQ(obs_dim, act_dim)
    qf1_t, qf2_t = SoftQ(obs_dim, act_dim), SoftQ(obs_dim, act_dim)
    qf1_t.load_state_dict(qf1.state_dict())
    qf2_t.load_state_dict(qf2.state_dict())
    q_opt = torch.optim.Adam(list(qf1.parameters()) + list(qf2.parameters()), lr=3e-4)
    a_opt = torch.optim.Adam(actor.parameters(), lr=3e-4)
    log_alpha = torch.zeros(1, requires_grad=True)
    alpha_opt = torch.optim.Adam([log_alpha], lr=3e-4)
    target_entropy = -float(act_dim)
    gamma, tau, batch = 0.99, 0.005, 256
    total = args.learning_starts + args.timed_steps
    buf_obs = np.zeros((total, obs_dim), np.float32)
    buf_next = np.zeros((total, obs_dim), np.float32)
    buf_act = np.zeros((total, act_dim), np.float32)
    buf_rew = np.zeros(total, np.float32)
    buf_done = np.zeros(total, np.float32)
    obs, _ = env.reset(seed=args.seed)
    start = None
    for step in range(total):
        if step == args.learning_starts:
            start = time.perf_counter()
        if step < args.learning_starts:
            action = rng.uniform(-1, 1, act_dim).astype(np.float32)
        else:
            with torch.no_grad():
                action = actor.sample(torch.as_tensor(obs, dtype=torch.float32)[None])[0][0].numpy()
        next_obs, reward, terminated, truncated, _ = env.step(low + 0.5 * (action + 1) * (high - low))
        buf_obs[step], buf_next[step], buf_act[step] = obs, next_obs, action
        buf_rew[step], buf_done[step] = reward, float(terminated)
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()
        if step + 1 > args.learning_starts:
            idx = rng.integers(0, step + 1, batch)
            s, a = torch.as_tensor(buf_obs[idx]), torch.as_tensor(buf_act[idx])
            r, s2, d = torch.as_tensor(buf_rew[idx]), torch.as_tensor(buf_next[idx]), torch.as_tensor(buf_done[idx])
            pi, log_pi = actor.sample(s)
            alpha = log_alpha.exp().detach()
            alpha_loss = -(log_alpha * (log_pi + target_entropy).detach()).mean()
            alpha_opt.zero_grad()
            alpha_loss.backward()
            alpha_opt.step()
            with torch.no_grad():
                a2, log_pi2 = actor.sample(s2)
                q_next = torch.min(qf1_t(s2, a2), qf2_t(s2, a2)).view(-1) - alpha * log_pi2
                y = r + gamma * (1 - d) * q_next
            q_loss = 0.5 * (F.mse_loss(qf1(s, a).view(-1), y) + F.mse_loss(qf2(s, a).view(-1), y))
            q_opt.zero_grad()
            q_loss.backward()
            q_opt.step()
            actor_loss = (alpha * log_pi - torch.min(qf1(s, pi), qf2(s, pi)).view(-1)).mean()
            a_opt.zero_grad()
            actor_loss.backward()
            a_opt.step()
            with torch.no_grad():
                for net, target in ((qf1, qf1_t), (qf2, qf2_t)):
                    for p_, t_ in zip(net.parameters(), target.parameters()):
                        t_.mul_(1 - tau).add_(p_, alpha=tau)
    secs = time.perf_counter() - start
    print(json.dumps({"steps_per_second": args.timed_steps / secs, "env": args.env}))


if __name__ == "__main__":
    main()
