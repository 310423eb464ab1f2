"""Simulator throughput table (issue 2); the same as ``bearingrl bench env``.

    OMP_NUM_THREADS=1 python benchmarks/env_throughput.py [--quick] [--out results/bench_env.md]
"""

import sys

from bearingrl.bench import env_throughput


def main(argv: list[str] | None = None) -> int:
    return env_throughput.main(argv)


if __name__ == "__main__":
    sys.exit(main())
