"""Compile the fused backends' numba kernels into their on-disk cache before the tests start
(``tests/conftest.py`` runs it in the main pytest process, when the cache is empty, as on a
fresh clone). Without it every process the tests start in their first minute (two test
processes, Ray trials, compare workers, examples) compiles the same kernels at once, about 20 s
of CPU each.

    python tests/warm_kernels.py sim|planner
"""

from __future__ import annotations

import dataclasses
import sys


def main(part: str) -> int:
    import torch

    torch.set_num_threads(1)
    from bearingrl.evaluation import evaluate, load_eval_set

    names = {"sim": ("v2val_default", "v2val_front_back"), "planner": ("v2val_default",)}[part]
    specs = {"sim": ("random", "pretrained:sac_entropy_shield_avg5"), "planner": ("greedy",)}[part]
    for name in names:
        eval_set = load_eval_set(name).with_overrides(episodes=2, chunk_size=2)
        eval_set = dataclasses.replace(eval_set, env=dataclasses.replace(eval_set.env, n_particles=64, horizon=4))
        for spec in specs:
            if name.endswith("front_back") and spec.startswith("pretrained"):
                continue
            evaluate(spec, eval_set, record_episode=False)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
