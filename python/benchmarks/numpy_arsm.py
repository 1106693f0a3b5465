"""ARSM (eq. 2.9 / A.13) written directly in vectorised NumPy — the baseline of
bench_python.py, and a check of probrl's estimator (tests/test_benchmarks.py).

For logits φ (B, K, C) and Exp(1) noise e (B, K, C), π = e / Σe: the true action
z_k = argmin_i (ln π_ki − φ_ki); for every pair c < j the pseudo action z^{c⇌j} takes
the argmin with π_kc and π_kj swapped; F_cj = f(z^{c⇌j}) (F_cc = f(z)) and
g_kc = Σ_j (F_cj − F̄_·j)(1/C − π_kj), F̄_·j = mean_c F_cj. Dense: all C(C − 1)/2 pairs
are evaluated (no deduplication), O(B·K·C²) work.
"""

import numpy as np


def arsm_numpy(logits, exponentials, reward):
    """(gradient (B, K, C), true actions (B, K)); ``reward(rows, actions (M, K))``."""
    b, k, c = logits.shape
    pi = exponentials / exponentials.sum(-1, keepdims=True)
    log_pi = np.log(pi)
    score = log_pi - logits
    z = score.argmin(-1)
    ci, ji = np.triu_indices(c, 1)
    p = len(ci)
    swapped = np.repeat(score[:, :, None, :], p, axis=2)  # (B, K, P, C)
    pairs = np.arange(p)
    swapped[:, :, pairs, ci] = log_pi[:, :, ji] - logits[:, :, ci]
    swapped[:, :, pairs, ji] = log_pi[:, :, ci] - logits[:, :, ji]
    pseudo = swapped.argmin(-1)  # (B, K, P)
    rows = np.concatenate([np.arange(b), np.repeat(np.arange(b), p)])
    actions = np.concatenate([z, pseudo.transpose(0, 2, 1).reshape(b * p, k)])
    f = reward(rows, actions)
    f_true, f_pairs = f[:b], f[b:].reshape(b, p)
    big_f = np.repeat(f_true[:, None, None], c, axis=1).repeat(c, axis=2)
    big_f[:, ci, ji] = f_pairs
    big_f[:, ji, ci] = f_pairs
    centred = big_f - big_f.mean(axis=1, keepdims=True)
    return np.einsum("bcj,bkj->bkc", centred, 1.0 / c - pi), z
