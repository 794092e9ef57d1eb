"""A self-contained HTML page: the report picture embedded as base64 PNG, and tables."""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Sequence
from typing import Any

__all__ = ["figure_png_bytes", "html_page"]


def figure_png_bytes(figure: Any, *, dpi: int = 100) -> bytes:
    """Return a matplotlib figure rendered to PNG bytes by the Agg canvas (no display)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(figure)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi)
    return buffer.getvalue()


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = "\n".join(
        "<tr>" + "".join(f"<td>{html.escape(str(cell))}</td>" for cell in row) + "</tr>"
        for row in rows
    )
    return f"<table>\n<thead><tr>{head}</tr></thead>\n<tbody>\n{body}\n</tbody>\n</table>"


def html_page(
    *,
    title: str,
    png: bytes,
    tables: Sequence[tuple[str, Sequence[str], Sequence[Sequence[Any]]]],
    texts: Sequence[tuple[str, str]] = (),
) -> str:
    """Return an HTML document with the PNG inline, then the tables, then preformatted texts.

    ``tables`` are ``(caption, header, rows)``, ``texts`` ``(caption, text)``
    (shown as is, e.g. the configuration's YAML). Everything is in the one
    file (no external images, scripts or styles), so the page can be mailed
    or archived next to the CSV.
    """
    encoded = base64.b64encode(png).decode("ascii")
    sections = "\n".join(
        [
            *(
                f"<h2>{html.escape(caption)}</h2>\n{_table(header, rows)}"
                for caption, header, rows in tables
            ),
            *(
                f"<h2>{html.escape(caption)}</h2>\n<pre>{html.escape(text)}</pre>"
                for caption, text in texts
            ),
        ]
    )
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{html.escape(title)}</title>
<style>
body {{ font-family: sans-serif; margin: 1.5em; }}
img {{ max-width: 100%; height: auto; }}
table {{ border-collapse: collapse; font-size: 0.9em; margin-bottom: 1.5em; }}
th, td {{ border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: left; }}
th {{ background: #eee; }}
pre {{ background: #f6f6f6; border: 1px solid #ddd; padding: 0.6em; font-size: 0.85em; }}
</style>
</head>
<body>
<h1>{html.escape(title)}</h1>
<img alt="{html.escape(title)}" src="data:image/png;base64,{encoded}">
{sections}
</body>
</html>
"""
