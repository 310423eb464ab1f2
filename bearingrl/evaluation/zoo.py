"""The model zoo: a card for every shipped policy (``bearingrl zoo``).

A card joins three sources: the policy file (``bearingrl/data/policies/<name>.pt``: algorithm,
frames, the training world and its randomized ranges, the shield), its entry in
``bearingrl/data/policies/zoo.yaml`` (the config that trains it, the command, what to use it
for) and its suite-v2 scores (``bearingrl/data/results/suite-v2``: mean tracking error per
world with the corrected marker against greedy).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bearingrl.yamlio import load_yaml

DATA = Path(__file__).resolve().parent.parent / "data"
ZOO_FILE = DATA / "policies" / "zoo.yaml"
RESULTS = DATA / "results" / "suite-v2"


@dataclass
class ModelCard:
    """What a user needs to pick a shipped policy."""

    name: str
    algorithm: str
    frames: int
    trained_on: str
    shield: bool
    config: str
    trains_it: str
    use_for: str
    scores: dict[str, str] = field(default_factory=dict)  # world -> "3.58 [3.47, 3.69] (better)"
    # world -> "-0.30 [-0.52, -0.08] m over 5 seeds": the recipe's seed group (every seed trained)
    recipe: dict[str, str] = field(default_factory=dict)


RANGE_WORDS = {  # randomize key -> how a card says it
    "front_back_prob": "the front/back sensor in a share {low:g}-{high:g} of episodes",
    "sigma_deg": "bearing noise {low:g}-{high:g} deg",
    "target_speed_mps": "target speed {low:g}-{high:g} m/s",
}


def _trained_on(env: dict[str, Any]) -> str:
    sensor = env.get("sensor", "bearing")
    parts = [f"{sensor} sensor"]
    for key, (low, high) in (env.get("randomize") or {}).items():
        words = RANGE_WORDS.get(key, key + " in [{low:g}, {high:g}]")
        parts.append(words.format(low=low, high=high).replace(f"{low:g}-{low:g}", f"{low:g}"))
    if env.get("target_speed_mps", 1.7) != 1.7:
        parts.append(f"target {env['target_speed_mps']:g} m/s")
    if env.get("n_emitters", 1) > 1:
        parts.append(f"{env['n_emitters']} emitters")
    return ", ".join(parts)


def _scores(name: str) -> dict[str, str]:
    """The policy's mean tracking error per world on the suite-v2 *test* sets (``v2_*``, and
    the later test sets ``v2b_front_back`` and ``v2c_front_back``): from the suite run (``results/suite-v2``) first,
    then from any other shipped result folder that scored it on a test set (e.g. one world's),
    never from a validation set."""
    from bearingrl.evaluation.eval_set import is_test_set, world_name
    from bearingrl.evaluation.tables import SuiteFiles

    folders = [RESULTS, *sorted(p for p in RESULTS.parent.glob("*") if p.is_dir() and p != RESULTS)]
    label = f"pretrained:{name}"
    out: dict[str, str] = {}
    for folder in folders:
        if not (folder / "summary.csv").is_file():
            continue
        files = SuiteFiles.read(folder)
        for scenario in files.scenarios:
            row = files.summary[scenario].get(label)
            if not is_test_set(scenario) or row is None or row.get("status") != "ok":
                continue  # v2val_*: validation episodes are for choosing, not for cards
            mark = files.paired.get(scenario, {}).get(label, {}).get("d_mean_error", {}).get("marker", "")
            value, low, high = (float(row[f"tracking_error_burn_in_m{s}"]) for s in ("", "_ci_low", "_ci_high"))
            score = f"{value:.2f} [{low:.2f}, {high:.2f}]" + (f" ({mark})" if mark else "")
            out.setdefault(world_name(scenario), score)
    return out


def _recipe(entry: dict[str, Any]) -> dict[str, str]:
    """The card's recipe line per test-set world: the mean over seeds of the paired difference
    in mean error from the reference with its across-seed interval, from the entry's
    ``seed_group: {source: FOLDER, group: LABEL}`` (a shipped folder's seed_groups_summary.csv)."""
    from bearingrl.evaluation.eval_set import is_test_set, world_name
    from bearingrl.evaluation.seed_groups import ACROSS_ROW
    from bearingrl.evaluation.tables import SuiteFiles

    spec = entry.get("seed_group")
    if not spec:
        return {}
    files = SuiteFiles.read(RESULTS.parent / str(spec["source"]))
    out = {}
    for scenario in files.scenarios:
        rows = files.groups.get(scenario, {}).get(str(spec["group"]))
        if not rows or not is_test_set(scenario):
            continue
        r = rows[ACROSS_ROW]["d_mean_error"]
        value, low, high = (float(r[k]) for k in ("value", "ci_low", "ci_high"))
        out[world_name(scenario)] = f"{value:+.2f} [{low:+.2f}, {high:+.2f}] m over {r['n']} seeds vs {r['reference']}"
    return out


POLICIES = DATA / "policies"
META_FILE = POLICIES / "policy_meta.json"  # what the cards read from each policy file, by its hash


def _policy_facts(path: Path) -> dict[str, Any]:
    """What a card reads from a policy file (``torch.load``: seconds, for torch's import)."""
    import torch

    data = torch.load(path, map_location="cpu", weights_only=True)
    cfg = data["config"]
    env = cfg.get("env", {})
    return {
        "algorithm": cfg["algorithm"],
        "frames": int(data.get("frames", 0)),
        "env": {k: env[k] for k in ("sensor", "randomize", "target_speed_mps", "n_emitters") if k in env},
        "shield": bool(cfg.get("task", {}).get("shield", {}).get("enabled", False)),
    }


def policy_meta(refresh: bool = False) -> dict[str, dict[str, Any]]:
    """Every shipped policy's card facts, by name: from ``META_FILE`` where the entry's SHA-256
    is the file's (no torch import, so ``bearingrl zoo`` prints at once), else read from the
    file itself. ``refresh`` reads every file (what ``write_policy_meta`` records)."""
    import json

    from bearingrl.files import sha256_file

    saved = {} if refresh or not META_FILE.is_file() else json.loads(META_FILE.read_text(encoding="utf-8"))
    out = {}
    for path in sorted(POLICIES.glob("*.pt")):
        digest = sha256_file(path)
        entry = saved.get(path.stem)
        out[path.stem] = entry if entry and entry.get("sha256") == digest else {"sha256": digest, **_policy_facts(path)}
    return out


def write_policy_meta() -> bool:
    """Record ``policy_meta(refresh=True)`` in ``META_FILE``; True when it changed."""
    import json

    from bearingrl.files import atomic_write_text

    text = json.dumps(policy_meta(refresh=True), indent=1, sort_keys=True) + "\n"
    if META_FILE.is_file() and META_FILE.read_text(encoding="utf-8") == text:
        return False
    atomic_write_text(META_FILE, text)
    return True


def model_cards() -> list[ModelCard]:
    """A card per shipped policy, by name; ``ValueError`` naming a policy without a zoo entry
    (or an entry without a file)."""
    entries = load_yaml(ZOO_FILE.read_text(encoding="utf-8")) or {}
    meta = policy_meta()
    names = sorted(meta)
    missing = sorted(set(names) - set(entries))
    extra = sorted(set(entries) - set(names))
    if missing or extra:
        raise ValueError(f"{ZOO_FILE}: no card for {missing}, or a card without a policy file for {extra}")
    cards = []
    for name in names:
        facts = meta[name]
        entry = entries[name]
        cards.append(
            ModelCard(
                name=name,
                algorithm=facts["algorithm"].upper(),
                frames=int(facts["frames"]),
                trained_on=_trained_on(facts["env"]),
                shield=bool(facts["shield"]),
                config=str(entry["config"]),
                trains_it=str(entry["trains_it"]),
                use_for=str(entry["use_for"]),
                scores=_scores(name),
                recipe=_recipe(entry),
            )
        )
    return cards


def zoo_table(cards: list[ModelCard]) -> str:
    """One Markdown row per card: name, algorithm, trained on, frames, default-world and
    front_back mean error (suite v2), use for."""
    lines = [
        "| policy | algorithm | trained on | frames | default (m) | front_back (m) | use for |",
        "|---|---|---|---:|---|---|---|",
    ]
    for c in cards:
        algo = c.algorithm + (" + shield" if c.shield else "")
        default, fb = c.scores.get("default", "-"), c.scores.get("front_back", "-")
        lines.append(
            f"| `pretrained:{c.name}` | {algo} | {c.trained_on} | {c.frames:,} | {default} | {fb} | {c.use_for} |"
        )
    return "\n".join(lines) + "\n"


def card_text(card: ModelCard) -> str:
    """The whole card of one policy, as text."""
    lines = [
        f"pretrained:{card.name}",
        f"  algorithm:   {card.algorithm}" + (" with the safety shield" if card.shield else ""),
        f"  trained on:  {card.trained_on}, {card.frames:,} frames",
        f"  config:      {card.config}",
        f"  trains it:   {card.trains_it}",
        f"  use for:     {card.use_for}",
        "  suite v2 (test sets), mean tracking error after burn-in, m [95 % CI] (marker vs greedy):",
    ]
    lines += [f"    {world:11s} {score}" for world, score in card.scores.items()] or ["    (not scored)"]
    lines.append(
        "  the recipe, every seed trained (mean over seeds of the difference in mean error, across-seed 95 % CI):"
    )
    lines += [f"    {world:11s} {text}" for world, text in card.recipe.items()] or [
        "    (not scored as a seed group: the claims above are about this one network)"
    ]
    return "\n".join(lines) + "\n"


__all__ = ["META_FILE", "ModelCard", "card_text", "model_cards", "policy_meta", "write_policy_meta", "zoo_table"]
