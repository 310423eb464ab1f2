"""Evaluation: the fixed evaluation sets, metrics, comparisons, seed groups, tables and figures.

What a user calls is here; the submodules hold the rest::

    from bearingrl.evaluation import evaluate, load_eval_set

    result = evaluate("greedy", load_eval_set("v2val_default"))   # a validation set
    print(result.summary["tracking_error_burn_in_m"])

- ``evaluate(policy, eval_set_or_env_config, ...)``: one policy on seeded episodes;
- ``EvalSet``, ``load_eval_set(name)``, ``load_suite(env, suite)``: the versioned sets
  (``role`` says whether a set is for validation or a test set, scored once);
- ``run_comparison(specs, eval_set, out)``, ``run_suite(specs, sets, out)``: what ``bearingrl
  compare`` runs (tables, paired statistics, figures; ``SeedGroup`` for every seed of a recipe);
- ``prepare_policy(spec, env)``, ``parse_policy_spec(text)``, ``PolicyError``: policy specs;
- ``group_statistics``, ``paired_t_test``, ``holm``, ``non_inferior``: the statistics.

Names are imported on first use, so ``import bearingrl.evaluation`` stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

_WHERE = {
    "evaluate": "bearingrl.evaluation.evaluator",
    "EvaluationResult": "bearingrl.evaluation.evaluator",
    "EvalSet": "bearingrl.evaluation.eval_set",
    "load_eval_set": "bearingrl.evaluation.eval_set",
    "load_suite": "bearingrl.evaluation.suite",
    "run_suite": "bearingrl.evaluation.suite",
    "SUITES": "bearingrl.evaluation.suite",
    "run_comparison": "bearingrl.evaluation.compare",
    "evaluate_on_set": "bearingrl.evaluation.compare",
    "Comparison": "bearingrl.evaluation.compare",
    "SeedGroup": "bearingrl.evaluation.seed_groups",
    "parse_group": "bearingrl.evaluation.seed_groups",
    "group_statistics": "bearingrl.evaluation.seed_groups",
    "performance_profile": "bearingrl.evaluation.seed_groups",
    "prepare_policy": "bearingrl.evaluation.policy_spec",
    "parse_policy_spec": "bearingrl.evaluation.policy_spec",
    "PolicySpec": "bearingrl.evaluation.policy_spec",
    "PreparedPolicy": "bearingrl.evaluation.policy_spec",
    "PolicyError": "bearingrl.evaluation.policy_spec",
    "paired_t_test": "bearingrl.stats.power",
    "holm": "bearingrl.stats.power",
    "non_inferior": "bearingrl.stats.power",
    "NON_INFERIORITY_MARGINS": "bearingrl.stats.power",
    "Estimate": "bearingrl.stats.metrics",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'bearingrl.evaluation' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
