"""When periodic work is due: ``Every(interval, next_at)``, in collected frames."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Every:
    """Due once each time the frame count reaches the next multiple of ``interval`` frames
    (``next_at``, then ``next_at + interval``, ...; several multiples passed by one batch count
    once). ``interval = 0`` is never due: such work runs only at the end of training."""

    interval: int
    next_at: int

    def due(self, frames: int) -> bool:
        """True if ``frames`` reached ``next_at``; then ``next_at`` moves past ``frames``."""
        if not self.interval or frames < self.next_at:
            return False
        while self.next_at <= frames:
            self.next_at += self.interval
        return True


__all__ = ["Every"]
