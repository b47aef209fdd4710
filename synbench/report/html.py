"""A tiny document model rendered to Markdown (report.md) and standalone HTML (report.html).

Blocks: ("h", level, text), ("p", text), ("table", DataFrame of strings, caption), ("img", relative
path, caption), ("ul", [items]). Text is plain (Markdown renders **bold** and `code` only).
"""
from __future__ import annotations

import html
import re

import pandas as pd

CSS = """body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:0.6em 0 1.4em;font-size:0.85em}
th,td{border:1px solid #ccc;padding:3px 6px;text-align:right}th{background:#f3f3f3}
td:first-child,th:first-child{text-align:left}
td.supports,td.supported{background:#e3f6e3}td.contradicts,td.contradicted{background:#fbe3e3}
td.mixed{background:#fff4d6}caption{caption-side:bottom;font-size:0.85em;color:#555;text-align:left}
img{max-width:100%;border:1px solid #ddd}figure{margin:1em 0}figcaption{font-size:0.85em;color:#555}
code{background:#f3f3f3;padding:0 3px}"""

VERDICT_CLASSES = {"supports", "supported", "contradicts", "contradicted", "mixed"}


def _md_escape(s: str) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


def to_markdown(blocks: list[tuple]) -> str:
    out: list[str] = []
    for b in blocks:
        kind = b[0]
        if kind == "h":
            out.append("#" * b[1] + " " + b[2])
        elif kind == "p":
            out.append(b[1])
        elif kind == "ul":
            out.append("\n".join(f"- {item}" for item in b[1]))
        elif kind == "table":
            df: pd.DataFrame = b[1]
            head = "| " + " | ".join(_md_escape(c) for c in df.columns) + " |"
            sep = "|" + "|".join("---" if i == 0 else "---:" for i in range(len(df.columns))) + "|"
            rows = ["| " + " | ".join(_md_escape(v) for v in row) + " |" for row in df.astype(str).itertuples(index=False)]
            out.append("\n".join([head, sep, *rows]) + (f"\n\n*{b[2]}*" if b[2] else ""))
        elif kind == "img":
            out.append(f"![{b[2]}]({b[1]})\n\n*{b[2]}*")
        else:
            raise ValueError(f"unknown block {kind!r}")
    return "\n\n".join(out) + "\n"


def _inline(s: str) -> str:
    s = html.escape(str(s))
    s = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", s)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", s)


def to_html(blocks: list[tuple], title: str) -> str:
    out = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
           f"<style>{CSS}</style></head><body>"]
    for b in blocks:
        kind = b[0]
        if kind == "h":
            out.append(f"<h{b[1]}>{_inline(b[2])}</h{b[1]}>")
        elif kind == "p":
            out.append(f"<p>{_inline(b[1])}</p>")
        elif kind == "ul":
            out.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in b[1]) + "</ul>")
        elif kind == "table":
            df = b[1]
            head = "".join(f"<th>{_inline(c)}</th>" for c in df.columns)
            rows = []
            for row in df.astype(str).itertuples(index=False):
                cells = "".join(f"<td class='{v}'>{_inline(v)}</td>" if v in VERDICT_CLASSES else f"<td>{_inline(v)}</td>"
                                for v in row)
                rows.append(f"<tr>{cells}</tr>")
            cap = f"<caption>{_inline(b[2])}</caption>" if b[2] else ""
            out.append(f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>")
        elif kind == "img":
            out.append(f"<figure><img src='{html.escape(b[1])}' alt='{html.escape(b[2])}'>"
                       f"<figcaption>{_inline(b[2])}</figcaption></figure>")
        else:
            raise ValueError(f"unknown block {kind!r}")
    out.append("</body></html>")
    return "\n".join(out) + "\n"
