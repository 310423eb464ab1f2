"""``bearingrl zoo``: the shipped policies with their model cards.

Without a name: one row per policy (algorithm, what it was trained on, frames, its suite-v2
mean tracking error in the default and front_back worlds, what to use it for). With a name
(``bearingrl zoo sac_entropy_shield_avg5``): its whole card, every world's score and the
command that trains it. Use a policy as ``pretrained:<name>`` in any policy spec.
"""

from __future__ import annotations

import argparse

from bearingrl.cli.common import UsageError, describe


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = describe(__doc__)
    parser.add_argument("name", nargs="?", default=None, help="one policy's card (with or without 'pretrained:')")


def run(args: argparse.Namespace) -> int:
    from bearingrl.evaluation.zoo import card_text, model_cards, zoo_table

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
