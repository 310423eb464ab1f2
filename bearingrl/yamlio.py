"""YAML reading with numbers in every spelling: ``load_yaml`` is ``yaml.safe_load`` plus YAML 1.2's floats.

PyYAML implements YAML 1.1, where a float needs a dot: ``3e-5`` and ``1E+3`` are strings there,
so ``algo.lr=3e-5`` would be rejected and a sweep value written back by ``yaml.safe_dump`` as
``3e-05`` would come back as text. ``Loader`` adds YAML 1.2's float pattern (an exponent without
a dot), nothing else; like ``safe_load`` it builds plain data only (no Python objects).
"""

from __future__ import annotations

import re
from typing import Any

import yaml


class Loader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that also reads ``3e-5``, ``-1E+3``, ``2e10`` as floats."""


Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def load_yaml(text: str | bytes) -> Any:
    """Parse YAML text into plain data (``yaml.safe_load`` with YAML 1.2 floats)."""
    return yaml.load(text, Loader=Loader)  # noqa: S506 -- Loader is a SafeLoader


__all__ = ["Loader", "load_yaml"]
