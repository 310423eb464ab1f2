"""Greedy planner latency table (issue 3); the same as ``bearingrl bench greedy``.

    OMP_NUM_THREADS=1 python benchmarks/greedy_latency.py [--quick] [--out results/bench_greedy.md]

K = 1, 4, 16 Monte Carlo bearings and N = 1000..10000 particles at B = 1 on one thread, each
next to one env step at the same N (the ratio is what survives a busy machine).
"""

import sys

from bearingrl.bench import greedy_latency


def main(argv: list[str] | None = None) -> int:
    return greedy_latency.main(argv)


if __name__ == "__main__":
    sys.exit(main())
