"""Composed configs: a YAML file names what it builds on (``base:``) and holds only its difference.

A config file may start with ``base: NAME`` or ``base: [NAME, ...]``. Each base is read the same
way (it may have bases of its own, at most ``MAX_BASE_DEPTH`` deep), and each file once: a base
that an earlier one already brought in is not merged again (so a chain of files that each name
the same base twice costs one read per file, not two to the power of its depth). The bases are
merged in order, then the file itself, then
the command line's ``key=value`` overrides; mappings merge key by key, any other value replaces
what came before. What comes out is a plain nested dict: validating it (unknown keys, ranges) is
the job of ``bearingrl.config.from_dict``, so a delta file gets the same messages as a full one.

Every value keeps where it came from: ``sources(layers)`` maps each dotted key to the layer that
set it last (``base dqn``, ``file dqn_entropy_shield``, ``command line``); keys that no layer
sets are the dataclass defaults. ``annotated_yaml`` prints a resolved config with that as a
comment on each line (``bearingrl train --check``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from bearingrl.yamlio import load_yaml

BASE_KEY = "base"
MAX_BASE_DEPTH = 32
DEFAULT = "default"
COMMAND_LINE = "command line"


@dataclass(frozen=True)
class Layer:
    """One source of values: where it came from, and the nested dict it sets."""

    source: str
    data: dict[str, Any]


def read_yaml_mapping(path: str | Path) -> dict[str, Any]:
    """A YAML file's top-level mapping; ``ValueError`` naming the file (and the line) otherwise."""
    try:
        loaded = load_yaml(Path(path).read_text(encoding="utf-8")) or {}
    except (OSError, UnicodeDecodeError) as err:  # a folder, no permission, a binary file
        raise ValueError(f"{path}: cannot be read as a YAML file ({type(err).__name__}: {err})") from None
    except yaml.YAMLError as err:
        where = getattr(err, "problem_mark", None)
        at = f" at line {where.line + 1}, column {where.column + 1}" if where is not None else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise ValueError(f"{path}: not valid YAML{at}: {problem}") from None
    if not isinstance(loaded, dict):
        raise ValueError(f"{path}: the top level must be a mapping")
    return loaded


def next_to(path: Path) -> Callable[[str], Path]:
    """The default way to find a base: a path relative to the file that names it."""

    def find(name: str) -> Path:
        candidate = Path(name) if Path(name).is_absolute() else path.parent / name
        for p in (candidate, candidate.with_name(candidate.name + ".yaml")):
            if p.is_file():
                return p
        raise FileNotFoundError(f"{path}: base {name!r} is not a file next to it")

    return find


def file_layers(
    path: str | Path,
    find_base: Callable[[str, Path], Path] | None = None,
    label: Callable[[Path], str] = lambda p: p.as_posix(),
    *,
    _role: str = "file",
    _chain: tuple[Path, ...] = (),
    _seen: set[Path] | None = None,
) -> list[Layer]:
    """The layers of one file: those of each of its bases in order, then its own keys.

    ``find_base(name, including_file)`` turns a name in ``base:`` into a file (default: a path
    next to the including file); ``label`` names a file in the sources. A base that names itself,
    directly or through others, is a ``ValueError`` listing the chain; so is a chain of bases
    deeper than ``MAX_BASE_DEPTH``. A file already brought in by an earlier base is skipped.
    """
    path = Path(path)
    here = path.resolve()
    if here in _chain:
        chain = " -> ".join(label(p) for p in (*_chain, here))
        raise ValueError(f"{label(path)}: its bases form a cycle ({chain})")
    if len(_chain) >= MAX_BASE_DEPTH:
        raise ValueError(f"{label(path)}: its bases are more than {MAX_BASE_DEPTH} files deep")
    seen = set() if _seen is None else _seen
    seen.add(here)
    data = dict(read_yaml_mapping(path))
    bases = data.pop(BASE_KEY, None)
    if bases is None:
        bases = []
    elif isinstance(bases, str):
        bases = [bases]
    elif not (isinstance(bases, list) and bases and all(isinstance(b, str) and b for b in bases)):
        raise ValueError(f"{label(path)}: base must be a config name or a list of names, got {bases!r}")
    layers: list[Layer] = []
    for name in bases:
        base = find_base(name, path) if find_base is not None else next_to(path)(name)
        if Path(base).resolve() in seen and Path(base).resolve() not in (*_chain, here):
            continue  # already merged by an earlier base of this composition
        layers += file_layers(base, find_base, label, _role="base", _chain=(*_chain, here), _seen=seen)
    return [*layers, Layer(f"{_role} {label(path)}", data)]


def merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    """Recursive dict merge; ``extra`` wins (mappings merge key by key, other values replace)."""
    out = dict(base)
    for k, v in extra.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out


def resolve(layers: list[Layer]) -> dict[str, Any]:
    """The layers merged in order."""
    out: dict[str, Any] = {}
    for layer in layers:
        out = merge(out, layer.data)
    return out


def _leaves(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            out.update(_leaves(value, f"{dotted}."))
        else:
            out[dotted] = value
    return out


def sources(layers: list[Layer]) -> dict[str, str]:
    """Dotted key -> the source of the layer that set it last. A layer that sets a whole
    mapping sets every key under it."""
    out: dict[str, str] = {}
    for layer in layers:
        for key in _leaves(layer.data):
            out[key] = layer.source
    return out


def source_of(key: str, known: dict[str, str], default: str | None = None) -> str:
    """Where the dotted ``key`` came from: its own entry, else the nearest enclosing mapping's,
    else ``default`` (the dataclass default)."""
    parts = key.split(".")
    for n in range(len(parts), 0, -1):
        if (found := known.get(".".join(parts[:n]))) is not None:
            return found
    return default or DEFAULT


def _scalar(value: Any) -> str:
    text = yaml.safe_dump(value, default_flow_style=True, width=2**31, sort_keys=False).strip()
    return text.removesuffix("...").strip()


def annotated_yaml(
    data: dict[str, Any], known: dict[str, str], default: str | None = None, indent: int = 0, prefix: str = ""
) -> str:
    """``data`` as block YAML with ``# <source>`` after every value (it reads back to ``data``);
    ``default`` names the source of keys ``known`` lacks (the dataclass default otherwise)."""
    lines = []
    pad = " " * indent
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            lines.append(f"{pad}{key}:")
            lines.append(annotated_yaml(value, known, default, indent + 2, f"{dotted}."))
        else:
            lines.append(f"{pad}{key}: {_scalar(value)}  # {source_of(dotted, known, default)}")
    return "\n".join(lines)


__all__ = [
    "BASE_KEY",
    "COMMAND_LINE",
    "DEFAULT",
    "Layer",
    "annotated_yaml",
    "file_layers",
    "merge",
    "read_yaml_mapping",
    "resolve",
    "source_of",
    "sources",
]
