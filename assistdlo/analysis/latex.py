"""Paper-ready LaTeX tables (booktabs): wide tables as ``table*`` shrunk to the text width,
en dashes for ranges and contrasts, proper minus signs, no ``-0.000``, a notes line
(model, correction, data source) and the best value of a directed metric in bold.

Needs only ``booktabs`` and ``graphicx`` (``\\resizebox``) in the preamble.
"""

from __future__ import annotations

import re

import numpy as np
import pandas as pd

__all__ = ["tex_cell", "to_booktabs"]

_ESCAPE = {"&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_", "{": r"\{", "}": r"\}",
           "~": r"\textasciitilde{}", "^": r"\textasciicircum{}", "\\": r"\textbackslash{}",
           "<": r"$<$", ">": r"$>$", "±": r"$\pm$", "×": r"$\times$", "–": "--", "—": "---",
           "−": "$-$", "≥": r"$\geq$", "≤": r"$\leq$", "α": r"$\alpha$", "χ": r"$\chi$",
           "²": r"\textsuperscript{2}"}
#: a table wider than this many columns goes into ``table*`` and is scaled to the text width
WIDE_COLUMNS = 4
_NEG_ZERO = re.compile(r"-(?=0(?:\.0+)?(?![\d.]))")
_MINUS = re.compile(r"(?<![\w.])-(?=\.?\d)")


def _text(v: object) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (float, np.floating)):
        return f"{v:.4f}" if abs(v) < 1 and v != 0 else f"{v:.2f}"
    return str(v)


def tex_cell(v: object) -> str:
    """One cell as LaTeX: escaped, ``-0.000`` as ``0.000``, a number's minus as ``$-$``."""
    s = _NEG_ZERO.sub("", _text(v))
    s = _MINUS.sub("\u2212", s)
    return "".join(_ESCAPE.get(ch, ch) for ch in s)


def to_booktabs(df: pd.DataFrame, caption: str, label: str, notes: str = "",
                bold: dict[str, str] | None = None) -> str:
    """A booktabs table of ``df`` (first column left, the others right).

    Parameters
    ----------
    notes : str
        Printed under the table in small type (model, correction, data source).
    bold : dict, optional
        Column -> ``"max"`` or ``"min"``: that column's best numeric value is set in bold
        (ties all bold).
    """
    wide = len(df.columns) > WIDE_COLUMNS
    env = "table*" if wide else "table"
    spec = "l" + "r" * (len(df.columns) - 1)
    best = _best_rows(df, bold or {})
    lines = [rf"\begin{{{env}}}[t]", r"\centering", rf"\caption{{{tex_cell(caption)}}}",
             rf"\label{{{label}}}"]
    if wide:
        # shrink to the text width when wider, never enlarge
        lines.append(r"\resizebox{\ifdim\width>\textwidth\textwidth\else\width\fi}{!}{%")
    lines += [rf"\begin{{tabular}}{{{spec}}}", r"\toprule",
              " & ".join(rf"\textbf{{{tex_cell(c)}}}" if str(c) else "~" for c in df.columns) + r" \\",
              r"\midrule"]
    for i, row in enumerate(df.itertuples(index=False)):
        cells = [tex_cell(v) for v in row]
        for j, col in enumerate(df.columns):
            if i in best.get(col, ()) and cells[j]:
                cells[j] = rf"\textbf{{{cells[j]}}}"
        lines.append(" & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}" + ("}" if wide else "")]
    if notes:
        lines += [r"\par\smallskip", rf"\parbox{{\linewidth}}{{\footnotesize \textit{{Notes:}} {tex_cell(notes)}}}"]
    lines.append(rf"\end{{{env}}}")
    return "\n".join(lines) + "\n"


def _leading_number(v: object) -> float:
    if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
        return float(v)
    m = re.match(r"\s*([-\u2212]?\d+(?:\.\d+)?)", str(v))
    return float(m.group(1).replace("\u2212", "-")) if m else np.nan


def _best_rows(df: pd.DataFrame, bold: dict[str, str]) -> dict[str, set[int]]:
    out: dict[str, set[int]] = {}
    for col, how in bold.items():
        if col not in df.columns:
            continue
        vals = np.array([_leading_number(v) for v in df[col]])
        if not np.isfinite(vals).any():
            continue
        target = np.nanmax(vals) if how == "max" else np.nanmin(vals)
        out[col] = {int(i) for i in np.flatnonzero(np.isclose(vals, target))}
    return out
