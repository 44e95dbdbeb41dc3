"""Benchmark of skylane's traffic engine vs highway-env: vehicle-substeps per second, one core.

python benchmarks/bench_traffic.py [--n-envs 4096] [--slots 10] [--actions random|idle]
"""

from __future__ import annotations

import os

# one core: keep BLAS (used by highway-env's small matrix products) single-threaded too
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import argparse

from skylane.bench.traffic import measure_traffic


def main() -> None:
    parser = argparse.ArgumentParser(description="skylane traffic engine benchmark")
    parser.add_argument("--n-envs", type=int, default=4096)
    parser.add_argument("--n-controlled", type=int, default=5)
    parser.add_argument("--n-background", type=int, default=5)
    parser.add_argument("--slots", type=int, default=10)
    parser.add_argument("--actions", choices=("random", "idle"), default="random")
    parser.add_argument("--highway-env-envs", type=int, default=4)
    args = parser.parse_args()
    result = measure_traffic(
        n_envs=args.n_envs,
        n_controlled=args.n_controlled,
        n_background=args.n_background,
        slots=args.slots,
        actions=args.actions,
        highway_env_envs=args.highway_env_envs,
    )
    for key, value in result.items():
        print(f"{key:40s} {value:,.6g}" if isinstance(value, float) else f"{key:40s} {value}")


if __name__ == "__main__":
    main()
