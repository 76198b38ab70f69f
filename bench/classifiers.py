"""Benchmark of model training on synthetic data shaped like ours (numbers are noisy on a shared 2-core box).

    .venv/bin/python bench/classifiers.py [--windows 10000] [--channels 6] [--samples 500] [--max-epochs 25] [--batch-size 128]

Prints, all measured in this run:

- CNNClassifier: full training (early stopping) on ``--windows`` windows of
  ``--channels`` x ``--samples`` raw samples: wall time, epochs, windows*epochs/s,
  held-out accuracy; and one epoch with the first conv at stride 4 against
  stride 2 (the obvious alternative) and on 2 threads against 1: ratios;
- GradientBoostingAdhesionClassifier on a 10k-window feature table: calibrated
  (isotonic, 3 folds) against the plain HistGradientBoostingClassifier it wraps:
  ratio of fit times and absolute windows/s.

Data: the class sets the amplitude ratio of "current" to "reference" channels
(pairs), with random frequencies and phases: learnable, so early stopping
triggers on a plateau, as it would on real windows.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

RATIOS = (1.0, 0.7, 0.5, 0.35)


def windows(rng, n, n_channels, length):
    """Rows channel-major; channel pairs (reference, current = ratio * reference + noise)."""
    y = rng.integers(0, 4, n)
    t = np.arange(length) / 100.0
    chans = []
    for c in range(n_channels // 2):
        ref = np.sin(2 * np.pi * rng.uniform(1, 4, (n, 1)) * t + rng.uniform(0, 6.3, (n, 1)))
        ref = ref * rng.uniform(0.5, 2.0, (n, 1)) + 0.05 * rng.standard_normal((n, length))
        cur = np.asarray(RATIOS)[y, None] * ref + 0.05 * rng.standard_normal((n, length))
        chans += [ref, cur]
    while len(chans) < n_channels:
        chans.append(rng.standard_normal((n, length)))
    return np.hstack(chans).astype(np.float32), y


def bench_cnn(args):
    from models.torch_model import CNNClassifier

    rng = np.random.default_rng(0)
    X, y = windows(rng, args.windows, args.channels, args.samples)
    Xt, yt = windows(rng, 2000, args.channels, args.samples)
    common = dict(n_channels=args.channels, batch_size=args.batch_size, random_state=0)
    times = {}
    for stride, threads in ((2, 1), (4, 1), (4, 2)):
        t0 = time.perf_counter()
        CNNClassifier(max_epochs=1, validation_fraction=0.0, first_stride=stride, n_threads=threads,
                      **common).fit(X[:3000], y[:3000])
        dt = times[stride, threads] = time.perf_counter() - t0
        print(f"cnn one epoch on 3000 windows, first_stride {stride}, {threads} thread(s): {dt:.2f} s "
              f"({3000 / dt:.0f} windows/s)")
    print(f"cnn first_stride 4 vs 2 (1 thread): {times[2, 1] / times[4, 1]:.2f}x faster")
    print(f"cnn 2 threads vs 1 thread (first_stride 4): {times[4, 1] / times[4, 2]:.2f}x faster")
    threads = min(times[4, 1], times[4, 2]) == times[4, 2] and 2 or 1
    t0 = time.perf_counter()
    clf = CNNClassifier(max_epochs=args.max_epochs, n_threads=threads, **common).fit(X, y)
    dt = time.perf_counter() - t0
    acc = float(np.mean(clf.predict(Xt) == yt))
    print(f"cnn full fit: {args.windows} windows x {args.channels} ch x {args.samples} samples: {dt:.1f} s, "
          f"{clf.n_epochs_} epochs (best {clf.best_epoch_}), "
          f"{args.windows * clf.n_epochs_ / dt:.0f} window-epochs/s, {threads} thread(s), "
          f"held-out accuracy {acc:.3f}")


def bench_gb():
    from sklearn.ensemble import HistGradientBoostingClassifier

    from models.classifier import GradientBoostingAdhesionClassifier

    rng = np.random.default_rng(1)
    n = 10_000
    y = rng.integers(0, 4, n)
    X = np.column_stack([np.array([0.0, -0.3, -0.5, -0.65])[y] + 0.1 * rng.standard_normal(n)]
                        + [rng.standard_normal(n) for _ in range(29)])
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1, user_api="openmp"):
        t0 = time.perf_counter()
        HistGradientBoostingClassifier(max_iter=200, early_stopping=False, random_state=0).fit(X, y)
        plain = time.perf_counter() - t0
    t0 = time.perf_counter()
    GradientBoostingAdhesionClassifier(max_iter=200, n_threads=1, random_state=0).fit(X, y)
    calibrated = time.perf_counter() - t0
    print(f"gb (1 OpenMP thread) plain HGB fit (10k x 30, 200 iterations): {plain:.2f} s; calibrated "
          f"(isotonic, cv=3): {calibrated:.2f} s; ratio {calibrated / plain:.2f}x; {n / calibrated:.0f} windows/s")


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--windows", type=int, default=10_000)
    p.add_argument("--channels", type=int, default=6)
    p.add_argument("--samples", type=int, default=500)
    p.add_argument("--max-epochs", type=int, default=25)
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--skip-cnn", action="store_true")
    args = p.parse_args()
    bench_gb()
    if not args.skip_cnn:
        bench_cnn(args)


if __name__ == "__main__":
    main()
