"""Plain-text tables for terminal summaries (the CLI, benchmark and diagnosis reports)."""

from __future__ import annotations


def format_table(header: list[str], rows: list[list], *, floatfmt: str = ".4g") -> str:
    """A plain-text table with right-aligned columns (numbers formatted with ``floatfmt``)."""

    def cell(v) -> str:
        if isinstance(v, float):
            return format(v, floatfmt)
        return str(v)

    cells = [[cell(v) for v in row] for row in rows]
    widths = [
        max(len(h), *(len(r[i]) for r in cells)) if cells else len(h) for i, h in enumerate(header)
    ]
    lines = [
        "  ".join(h.rjust(w) for h, w in zip(header, widths, strict=True)),
        "  ".join("-" * w for w in widths),
    ]
    lines += ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in cells]
    return "\n".join(lines)
