"""``bearingrl zoo``: the shipped policies with their model cards.

Without a name: one row per policy (algorithm, what it was trained on, frames, its suite-v2
mean tracking error in the default and front_back worlds, what to use it for). With a name
(``bearingrl zoo sac_entropy_shield_avg5``): its whole card, every world's score and the
command that trains it. Use a policy as ``pretrained:<name>`` in any policy spec.

The cards read each policy file's facts from ``bearingrl/data/policies/policy_meta.json`` when
the file's hash matches (no torch import: the table prints at once); after adding or replacing a
policy file, ``bearingrl zoo --refresh`` records them again (a stale entry is read from the file).
"""

from __future__ import annotations

import argparse

from bearingrl.cli.common import UsageError, describe


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = describe(__doc__)
    parser.add_argument("name", nargs="?", default=None, help="one policy's card (with or without 'pretrained:')")
    parser.add_argument(
        "--refresh", action="store_true", help="read every policy file and record its facts in policy_meta.json"
    )


def run(args: argparse.Namespace) -> int:
    from bearingrl.evaluation.zoo import META_FILE, card_text, model_cards, write_policy_meta, zoo_table

    if args.refresh:
        print(f"{META_FILE}: {'updated' if write_policy_meta() else 'already current'}")
    cards = model_cards()
    if args.name is None:
        print(zoo_table(cards), end="")
        return 0
    name = args.name.removeprefix("pretrained:")
    by_name = {c.name: c for c in cards}
    if name not in by_name:
        raise UsageError("name", f"no shipped policy {name!r}; shipped: {sorted(by_name)}")
    print(card_text(by_name[name]), end="")
    return 0
