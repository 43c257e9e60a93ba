"""Text rendering of the claims report (equation, status, one line of why)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any


def _why(c: dict[str, Any]) -> str:
    parts = [c["condition"]] if c.get("condition") else []
    if c.get("note"):
        parts.append(c["note"])
    return "; ".join(parts)


def table(claims: Sequence[dict[str, Any]], width: int = 110) -> str:
    """The claims report as a fixed-width table."""
    rows = [("claim", "status", "why")] + [(c["id"], c["status"], _why(c)) for c in claims]
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    room = max(20, width - w0 - w1 - 4)
    lines = []
    for i, (a, b, why) in enumerate(rows):
        why = why if len(why) <= room else why[: room - 1] + "…"
        lines.append(f"{a:<{w0}}  {b:<{w1}}  {why}")
        if i == 0:
            lines.append("-" * min(width, w0 + w1 + 4 + room))
    counts = Counter(c["status"] for c in claims)
    lines.append("")
    lines.append(", ".join(f"{n} {st}" for st, n in sorted(counts.items())))
    return "\n".join(lines)
