#!/usr/bin/env python3
"""The test NLL of the lower half of binarised MNIST under a model that ignores the
upper half: each lower-half pixel on with its frequency in the training split.

Table 2.2 scores -ln p(x_l | x_u); a stochastic network whose codes carry nothing
about x_u can do no better than this. Same data handling as probrl's `mnist.rs`
(pixel / 255 > 0.5; the first 5,000 training images are validation). Standard
library only.

    python3 scripts/mnist_marginal_nll.py [MNIST_DIR]   # default ../shared/data/mnist
"""

import gzip
import math
import sys
from pathlib import Path

PIXELS = 784
HALF = PIXELS // 2
VALID = 5_000


def images(path: Path) -> bytes:
    with gzip.open(path) as f:
        data = f.read()
    return data[16:]


def main() -> None:
    root = Path(sys.argv[1] if len(sys.argv) > 1 else "../shared/data/mnist")
    train = images(root / "train-images-idx3-ubyte.gz")
    test = images(root / "t10k-images-idx3-ubyte.gz")
    on = [0] * HALF
    n_train = len(train) // PIXELS - VALID
    for i in range(VALID, VALID + n_train):
        row = train[i * PIXELS + HALF:(i + 1) * PIXELS]
        for j, p in enumerate(row):
            if p / 255.0 > 0.5:
                on[j] += 1
    eps = 1e-6
    prob = [min(max(k / n_train, eps), 1 - eps) for k in on]
    log_on = [math.log(p) for p in prob]
    log_off = [math.log(1 - p) for p in prob]
    n_test = len(test) // PIXELS
    total = 0.0
    for i in range(n_test):
        row = test[i * PIXELS + HALF:(i + 1) * PIXELS]
        total -= sum(log_on[j] if p / 255.0 > 0.5 else log_off[j] for j, p in enumerate(row))
    print(f"test -ln p(x_l) under per-pixel training frequencies: {total / n_test:.1f} nats "
          f"({n_train} training, {n_test} test images)")


if __name__ == "__main__":
    main()
