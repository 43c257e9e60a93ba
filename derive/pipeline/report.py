"""Text rendering of the claims report (equation, status, why), never cutting a reason."""

from __future__ import annotations

import shutil
import textwrap
from collections import Counter
from collections.abc import Sequence
from typing import Any


def _why(c: dict[str, Any]) -> str:
    parts = [c["condition"]] if c.get("condition") else []
    if c.get("note"):
        parts.append(c["note"])
    return "; ".join(parts)


def table(claims: Sequence[dict[str, Any]], width: int | None = None) -> str:
    """The claims report as a table; long reasons wrap onto indented lines (the terminal's
    width, or ``width``), so nothing is cut."""
    width = width or shutil.get_terminal_size((110, 24)).columns
    rows = [("claim", "status", "why")] + [(c["id"], c["status"], _why(c)) for c in claims]
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    room = max(40, width - w0 - w1 - 4)
    lines = []
    for i, (a, b, why) in enumerate(rows):
        wrapped = textwrap.wrap(why, room, break_long_words=False, break_on_hyphens=False) or [""]
        lines.append(f"{a:<{w0}}  {b:<{w1}}  {wrapped[0]}".rstrip())
        lines += [f"{'':<{w0}}  {'':<{w1}}  {more}" for more in wrapped[1:]]
        if i == 0:
            lines.append("-" * min(width, w0 + w1 + 4 + room))
    counts = Counter(c["status"] for c in claims)
    lines.append("")
    lines.append(", ".join(f"{n} {st}" for st, n in sorted(counts.items())))
    return "\n".join(lines)
