"""Plain-text tables for the command line."""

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


def number(value, digits: int = 3) -> str:
    """A rate or AP for a table; '-' when undefined."""
    return "-" if value is None else f"{value:.{digits}f}"


def format_evaluation(result: dict) -> str:
    """The human-readable form of ``adathresh eval``."""
    out = [f"frames: {result['n_frames']}   distances: {result['distance_frame']}"]
    match = result["matching"]
    if match["mode"] == "center":
        crit = f"centre distance <= {match['max_center_m']:g} m"
    else:
        crit = f"{match['mode']} IoU >= {match['iou']}"
    out.append(f"rates matched by {crit}\n")
    rows = []
    for cls, entry in result["classes"].items():
        for metric in ("bbox", "bev", "3d", "aos"):
            for interp in ("R11", "R40"):
                ap = entry[metric][interp]
                rows.append(
                    [cls, metric, interp, *(number(ap[d], 2) for d in ("easy", "moderate", "hard"))]
                )
    out.append(table(["class", "metric", "AP", "easy", "moderate", "hard"], rows, "lllrrr"))
    o = result["overall"]
    out.append(
        "\noverall: recall {} precision {} trade-off {} F1 {} (gt {}, det {})".format(
            number(o["recall"]),
            number(o["precision"]),
            number(o["tradeoff"]),
            number(o["f1"]),
            o["n_gt"],
            o["n_det"],
        )
    )
    rows = [
        [
            f"{b['bin_m'][0]:g}-{b['bin_m'][1]:g}",
            b["n_gt"],
            b["n_det"],
            number(b["recall"]),
            number(b["precision"]),
            number(b["tradeoff"]),
        ]
        for b in result["by_distance"]
    ]
    out.append(table(["distance [m]", "gt", "det", "recall", "precision", "trade-off"], rows))
    return "\n".join(out)
