"""``Every``: periodic work in collected frames (evaluation, checkpoints)."""

from __future__ import annotations

from bearingrl.training.schedule import Every


def test_due_once_per_multiple_reached_and_once_when_a_batch_passes_several():
    every = Every(64, next_at=64)
    assert [f for f in (32, 64, 96, 128, 160) if every.due(f)] == [64, 128]
    assert every.due(400) and every.next_at == 448  # 192 ... 384 passed in one batch: due once
    assert not every.due(447) and every.due(448)


def test_interval_zero_is_never_due():
    never = Every(0, next_at=0)
    assert not any(never.due(f) for f in (0, 1, 10**9))
