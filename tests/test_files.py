"""Atomic writes: the destination holds the old file or the new one, and nothing temporary is left."""

from __future__ import annotations

import pytest
import torch

from bearingrl.files import atomic_torch_save, atomic_write, atomic_write_bytes, atomic_write_text, temporary_path


def test_text_bytes_and_torch_writes_replace_the_file_and_leave_nothing_else(tmp_path):
    target = tmp_path / "sub" / "a.txt"
    assert atomic_write_text(target, "first\n") == target
    atomic_write_text(target, "second\n")
    assert target.read_text() == "second\n"
    atomic_write_bytes(tmp_path / "b.bin", b"\x00\x01")
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    atomic_torch_save({"v": torch.arange(3)}, tmp_path / "c.pt")
    assert torch.equal(torch.load(tmp_path / "c.pt", weights_only=True)["v"], torch.arange(3))
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a.txt", "b.bin", "c.pt", "sub"]


def test_a_failed_write_keeps_the_previous_file_and_removes_the_temporary_one(tmp_path):
    target = tmp_path / "table.csv"
    atomic_write_text(target, "old\n")

    def half_then_fail(tmp):
        tmp.write_text("partial")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(target, half_then_fail)
    assert target.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["table.csv"]


def test_the_temporary_file_is_a_hidden_sibling_with_the_same_suffix(tmp_path):
    """Writers that choose the format from the extension (matplotlib, Pillow) need the suffix."""
    tmp = temporary_path(tmp_path / "episodes.png")
    assert tmp.parent == tmp_path and tmp.name.startswith(".episodes.") and tmp.suffix == ".png"
    seen = []
    atomic_write(tmp_path / "episodes.png", lambda p: (seen.append(p), p.write_bytes(b"png"))[-1])
    assert seen == [tmp] and (tmp_path / "episodes.png").read_bytes() == b"png"
