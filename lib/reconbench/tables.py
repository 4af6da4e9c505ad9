"""What every report section (and a figure an evaluate stage draws) shares: number formatting, Markdown
tables that escape what users name, and the seeds' published numbers.

Any text a user can set (scene and source names, provenance, run names, file paths, error reasons) is
escaped by `md_table` / `esc` before it reaches the Markdown, so it cannot become HTML in index.html;
text the code writes on purpose as Markdown (bold, code, links) is wrapped in `Markup` to pass as is.
"""

from __future__ import annotations

import html
import math
from pathlib import Path
from typing import Any, Iterable

from markupsafe import Markup

__all__ = ["Markup", "esc", "esc_code", "fmt", "md_table", "published", "bold_if_unequal"]


def fmt(x: Any, scale: float = 1.0, nd: int = 3) -> str:
    """A number for a table: `x * scale` with `nd` decimals; None / NaN / inf -> 'n/a'; ints as ints.

    >>> fmt(0.12345), fmt(0.0042, 1000, 1), fmt(None), fmt(float("nan")), fmt(7)
    ('0.123', '4.2', 'n/a', 'n/a', '7')
    """
    if x is None or isinstance(x, bool):
        return "n/a" if x is None else str(x)
    if isinstance(x, int) and scale == 1.0:
        return str(x)
    if isinstance(x, (int, float)):
        return f"{x * scale:.{nd}f}" if math.isfinite(x) else "n/a"
    return esc(x)


def esc(text: Any) -> Markup:
    """User text -> Markdown-safe text: HTML special characters escaped, table pipes and Markdown
    emphasis / link characters backslashed, newlines folded.

    The result is `Markup` (already safe), so a table does not escape it twice.

    >>> str(esc("<img src=x onerror=alert(1)> a|b"))
    '&lt;img src=x onerror=alert(1)&gt; a\\\\|b'
    """
    if isinstance(text, Markup):
        return text
    s = html.escape(str(text), quote=True).replace("\r", " ").replace("\n", " ")
    for ch in "\\|*_`[]":
        s = s.replace(ch, "\\" + ch)
    return Markup(s)


def esc_code(text: Any) -> str:
    """User text for inside a Markdown code span (`...`): HTML-escaped, backticks replaced (a code span
    shows backslashes literally, so `esc` would print them).

    >>> esc_code("m3d_s<x>`")
    "m3d_s&lt;x&gt;'"
    """
    return html.escape(str(text), quote=True).replace("`", "'").replace("\n", " ")


def md_table(header: Iterable[Any], rows: Iterable[Iterable[Any]]) -> list[str]:
    """A Markdown table (list of lines). Cells: numbers through `fmt`, `Markup` as is, the rest escaped.

    >>> md_table(["run", "F1"], [["a<b", 0.5]])
    ['| run | F1 |', '|---|---|', '| a&lt;b | 0.500 |']
    """
    def cell(c: Any) -> str:
        if isinstance(c, Markup):
            return str(c)
        if isinstance(c, (int, float)) or c is None:
            return fmt(c)
        return esc(c)

    head = [cell(h) for h in header]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [cell(c) for c in r]
        cells += [""] * (len(head) - len(cells))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def bold_if_unequal(values: dict[str, Any]) -> dict[str, Markup]:
    """{run: steps} -> the same as Markup cells, bold where the runs a table compares had unequal budgets."""
    unequal = len({v for v in values.values()}) > 1
    return {k: Markup(f"**{fmt(v)}**" if unequal else fmt(v)) for k, v in values.items()}


def published_path(root: Path) -> Path:
    """`../shared/reference/published.yaml` beside the repo `root` (else beside this checkout, for tests
    that build a report in a temporary folder)."""
    from reconbench.config import REPO_ROOT

    for base in (Path(root), REPO_ROOT):
        p = base.parent / "shared" / "reference" / "published.yaml"
        if p.is_file():
            return p
    return Path(root).parent / "shared" / "reference" / "published.yaml"


EXTRA = Path(__file__).with_name("published_extra.yaml")


def published(root: Path, key: str | None = None) -> dict:
    """The seeds' published numbers (the whole file, or its block `key`): the shared
    `reference/published.yaml`, with the tables it lacks from `published_extra.yaml` beside this module
    (the shared file wins on a key both hold); {} when neither is there."""
    import yaml

    data: dict = {}
    for p in (EXTRA, published_path(root)):
        if p.is_file():
            data.update(yaml.safe_load(p.read_text()) or {})
    return data if key is None else (data.get(key) or {})
