"""Plain-text tables and numbers, the way every command and report prints them.

A leaf module: it imports nothing from the project, so any module may use it.
"""

from __future__ import annotations

from collections.abc import Sequence


def table(header: Sequence[str], rows: Sequence[Sequence], align: str | None = None) -> str:
    """A Markdown-compatible table; ``align`` has one 'l' or 'r' per column."""
    cells = [[str(h) for h in header]] + [["" if c is None else str(c) for c in r] for r in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(header))]
    align = align or "l" + "r" * (len(header) - 1)

    def line(row):
        parts = [
            c.ljust(w) if a == "l" else c.rjust(w)
            for c, w, a in zip(row, widths, align, strict=True)
        ]
        return "| " + " | ".join(parts) + " |"

    rule = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(cells[0]), rule, *(line(r) for r in cells[1:])])


def decimal(value, digits: int = 3) -> str:
    """A rate or AP with ``digits`` decimals for a table; '-' when undefined."""
    return "-" if value is None else f"{value:.{digits}f}"


def figure(value: float) -> str:
    """Three significant figures, without an exponent above 100 (1844, 184, 18.4, 0.184)."""
    return f"{value:.0f}" if abs(value) >= 100 else f"{value:.3g}"


RECORD_DIGITS = 12
"""Significant digits a docs record keeps: far beyond any figure it supports, short of the
last bits that a library's summation order changes from run to run."""


def significant(doc, digits: int = RECORD_DIGITS):
    """``doc`` (JSON-like: dicts, lists, numbers, strings) with every float rounded to
    ``digits`` significant digits, so that a record rewritten on an unchanged tree is
    byte for byte the same."""
    if isinstance(doc, float):
        return float(f"{doc:.{digits}g}")
    if isinstance(doc, dict):
        return {k: significant(v, digits) for k, v in doc.items()}
    if isinstance(doc, list | tuple):
        return [significant(v, digits) for v in doc]
    return doc
