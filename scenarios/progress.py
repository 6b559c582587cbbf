"""A dependency-free progress bar on stderr, shown only on a terminal."""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator


class ProgressBar:
    """Wraps iterables and redraws one stderr line at most ten times a second.

    Parameters
    ----------
    label : str
        Text in front of the bar.
    enabled : bool
        False (``--quiet``) or a non-terminal stderr draws nothing.
    """

    def __init__(self, label: str, enabled: bool = True, stream=None):
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()

    def __call__(self, items: Iterable, total: int | None = None) -> Iterator:
        """Yield ``items`` lazily; ``total`` defaults to ``len(items)``."""
        if total is None:
            total = len(items)  # type: ignore[arg-type]
        last = 0.0
        for i, item in enumerate(items, start=1):
            yield item
            now = time.monotonic()
            if self.enabled and (now - last > 0.1 or i == total):
                last = now
                filled = int(30 * i / max(total, 1))
                bar = "#" * filled + "." * (30 - filled)
                self.stream.write(f"\r{self.label} [{bar}] {i}/{total}")
                if i == total:
                    self.stream.write("\n")
                self.stream.flush()
