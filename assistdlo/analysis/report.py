"""Render a study analysis: Markdown + HTML report, LaTeX booktabs tables, CSV/JSON of every table.

Layout under ``out``::

    report.md, report.html        the report (figures embedded by relative path)
    tables.json                   every table: {"meta": {...}, "tables": {name: [row, ...]}}
    tables/<name>.csv             every table as CSV
    latex/<name>.tex              booktabs tables for a paper (:mod:`assistdlo.analysis.latex`)
    figures/*.png|pdf|svg         see :mod:`assistdlo.analysis.figures`

Every file is written atomically.
"""

from __future__ import annotations

import html
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from assistdlo.analysis.latex import to_booktabs
from assistdlo.files import atomic_write_text

__all__ = ["Block", "fmt_p", "render_html", "render_markdown", "to_booktabs", "write_tables"]


@dataclass(frozen=True)
class Block:
    """One piece of the report: ``kind`` is ``h1``/``h2``/``h3``, ``p``, ``ul``, ``table`` or ``img``."""

    kind: str
    text: str = ""
    items: tuple[str, ...] = ()
    table: pd.DataFrame | None = None


def fmt_p(p: float) -> str:
    """p-value as printed in the report: 4 decimals, '<0.0001' below."""
    if p is None or not np.isfinite(p):
        return "n/a"
    return "<0.0001" if p < 1e-4 else f"{p:.4f}"


def _cell(v: object) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (float, np.floating)):
        if not np.isfinite(v):
            return ""
        return f"{v:.4f}" if abs(v) < 1 and v != 0 else f"{v:.2f}"
    return "" if v is None else str(v)


def _md_table(df: pd.DataFrame) -> str:
    cols = [str(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for row in df.itertuples(index=False):
        lines.append("| " + " | ".join(_cell(v).replace("|", "\\|") for v in row) + " |")
    return "\n".join(lines)


def render_markdown(blocks: list[Block]) -> str:
    """Markdown text of the report blocks."""
    out = []
    for b in blocks:
        if b.kind in ("h1", "h2", "h3"):
            out.append("#" * int(b.kind[1]) + " " + b.text)
        elif b.kind == "p":
            out.append(b.text)
        elif b.kind == "ul":
            out.append("\n".join(f"- {i}" for i in b.items))
        elif b.kind == "table" and b.table is not None:
            out.append((f"*{b.text}*\n\n" if b.text else "") + _md_table(b.table))
        elif b.kind == "img":
            out.append(f"![{b.items[0] if b.items else ''}]({b.text})")
    return "\n\n".join(out) + "\n"


_CSS = """body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.4}
table{border-collapse:collapse;margin:0.5em 0 1.5em;font-size:0.85em}
th,td{border:1px solid #ccc;padding:2px 6px;text-align:right}th{background:#eee}
td:first-child,th:first-child{text-align:left}img{max-width:100%}caption{text-align:left;font-style:italic}"""


def render_html(blocks: list[Block], title: str) -> str:
    """Standalone HTML of the report blocks."""
    out = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
           f"<style>{_CSS}</style></head><body>"]
    for b in blocks:
        if b.kind in ("h1", "h2", "h3"):
            out.append(f"<{b.kind}>{html.escape(b.text)}</{b.kind}>")
        elif b.kind == "p":
            out.append(f"<p>{html.escape(b.text)}</p>")
        elif b.kind == "ul":
            out.append("<ul>" + "".join(f"<li>{html.escape(i)}</li>" for i in b.items) + "</ul>")
        elif b.kind == "table" and b.table is not None:
            rows = "".join("<tr>" + "".join(f"<td>{html.escape(_cell(v))}</td>" for v in r) + "</tr>"
                           for r in b.table.itertuples(index=False))
            head = "".join(f"<th>{html.escape(str(c))}</th>" for c in b.table.columns)
            cap = f"<caption>{html.escape(b.text)}</caption>" if b.text else ""
            out.append(f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        elif b.kind == "img":
            alt = html.escape(b.items[0] if b.items else "")
            out.append(f"<p><img src='{html.escape(b.text)}' alt='{alt}'></p>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def _json_safe(df: pd.DataFrame) -> list[dict]:
    return json.loads(df.to_json(orient="records", double_precision=10))


def write_tables(tables: dict[str, pd.DataFrame], out: Path, meta: dict,
                 extra: dict | None = None) -> list[Path]:
    """``tables/<name>.csv`` for every table and one machine-readable ``tables.json``.

    ``extra`` adds top-level JSON entries (e.g. the ``interaction`` objects per metric and model).
    """
    paths = []
    for name, df in tables.items():
        p = out / "tables" / f"{name}.csv"
        atomic_write_text(p, df.to_csv(index=False, lineterminator="\n"))
        paths.append(p)
    doc = {"meta": meta, **(extra or {}), "tables": {name: _json_safe(df) for name, df in tables.items()}}
    p = out / "tables.json"
    atomic_write_text(p, json.dumps(doc, indent=1, allow_nan=False) + "\n")
    paths.append(p)
    return paths
