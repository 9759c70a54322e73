"""A self-contained HTML page: images embedded as data URIs, no scripts, no external requests.

The page works offline and from a file:// URL; a strict Content-Security-Policy forbids any
network access, so a browser reports a console error if anything tried.
"""

from __future__ import annotations

import base64
import html
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

_CSS = """
body { font-family: sans-serif; margin: 1.5em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 0.2em 0.5em; text-align: left; }
th { background: #eee; }
tr.failed td { background: #fbe3e3; } tr.flagged td { background: #fff4d6; }
tr.manual td { background: #e3effb; }
img { max-width: 100%; border: 1px solid #ccc; }
figure { margin: 1em 0; } figcaption { font-size: 0.9em; color: #555; }
"""
_CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"


@dataclass(frozen=True, slots=True)
class Table:
    """A titled table; ``row_classes`` (one per row, may be empty) colour rows by status."""

    title: str
    header: Sequence[str]
    rows: Sequence[Sequence[object]]
    row_classes: Sequence[str] = ()
    table_id: str = ""


def png_data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def render_page(
    *,
    title: str,
    intro: str,
    overview_png: bytes | None,
    tables: Sequence[Table],
    figures: Mapping[str, bytes],
) -> str:
    """The whole page as text. ``figures``: caption -> PNG bytes, in the given order."""
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f'<meta http-equiv="Content-Security-Policy" content="{_CSP}">',
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1><p>{html.escape(intro)}</p>",
    ]
    if overview_png is not None:
        parts.append(_figure("Overview", overview_png))
    parts.extend(_table(table) for table in tables)
    if figures:
        parts.append("<h2>Failed and flagged segments</h2>")
        parts.extend(_figure(caption, png) for caption, png in figures.items())
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def _figure(caption: str, png: bytes) -> str:
    text = html.escape(caption)
    return (
        f'<figure><img src="{png_data_uri(png)}" alt="{text}">'
        f"<figcaption>{text}</figcaption></figure>"
    )


def _table(table: Table) -> str:
    id_attr = f' id="{html.escape(table.table_id)}"' if table.table_id else ""
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in table.header)
    body = []
    for n, row in enumerate(table.rows):
        css = table.row_classes[n] if n < len(table.row_classes) else ""
        class_attr = f' class="{html.escape(css)}"' if css else ""
        cells = "".join(f"<td>{html.escape(_text(v))}</td>" for v in row)
        body.append(f"<tr{class_attr}>{cells}</tr>")
    return (
        f"<h2>{html.escape(table.title)}</h2><table{id_attr}><thead><tr>{head}</tr></thead>"
        f"<tbody>{''.join(body)}</tbody></table>"
    )


def _text(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.3f}"
    return str(value)
