"""The report's `index.html`: results.md's tables and every figure of the folder, one page.

    html = report_html(results, markdown_text, curves={"sapi-default": "curves_sapi-default.png"})

Opens from disk in any browser, with no server and nothing from the network: the styles are
inline and the images are the report's own files beside it, linked by relative paths (the
error-vs-step chart, each scenario render with its animation, each run's training curves).
The tables are results.md itself, converted (the subset of Markdown it uses: headings,
paragraphs, lists, pipe tables, `code`, **bold**), so the page and the Markdown always say
the same.
"""

from __future__ import annotations

import html
import re
from collections.abc import Mapping, Sequence
from typing import Any
from urllib.parse import quote

_STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 24px auto;
       max-width: 1180px; padding: 0 16px; color: #1d1d1f; background: #fbfbfd; }
h1 { font-size: 1.6em; border-bottom: 2px solid #d0d0d8; padding-bottom: 6px; }
h2 { font-size: 1.2em; margin-top: 1.8em; color: #2b3a67; }
table { border-collapse: collapse; margin: 10px 0 18px; font-size: 0.9em; background: #fff; }
th, td { border: 1px solid #c9c9d3; padding: 4px 9px; text-align: right; }
th { background: #e8ebf5; }
td:first-child, th:first-child { text-align: left; }
code { background: #eef0f4; padding: 1px 4px; border-radius: 3px; font-size: 0.92em; }
figure { display: inline-block; margin: 8px 14px 14px 0; vertical-align: top; }
figcaption { font-size: 0.85em; color: #555; max-width: 480px; }
img { border: 1px solid #c9c9d3; max-width: 100%; }
.pair img { width: 480px; }
"""


def _inline(text: str) -> str:
    """Escape, then `code` and **bold**."""
    out = html.escape(text, quote=False)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", out)


def _cells(line: str) -> list[str]:
    return [cell.strip() for cell in line.strip().strip("|").split("|")]


def markdown_to_html(text: str) -> str:
    """HTML of the Markdown subset results.md is written in (module docstring)."""
    out: list[str] = []
    paragraph: list[str] = []
    lines = text.splitlines()

    def flush() -> None:
        if paragraph:
            out.append(f"<p>{_inline(' '.join(paragraph))}</p>")
            paragraph.clear()

    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("#"):
            flush()
            level = min(len(line) - len(line.lstrip("#")), 6)
            out.append(f"<h{level}>{_inline(line[level:].strip())}</h{level}>")
        elif line.startswith("|"):
            flush()
            rows = []
            while i < len(lines) and lines[i].startswith("|"):
                if not re.fullmatch(r"\|(\s*:?-+:?\s*\|)+", lines[i].strip()):
                    rows.append(_cells(lines[i]))
                i += 1
            head = "".join(f"<th>{_inline(c)}</th>" for c in rows[0])
            body = "".join(
                "<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in row) + "</tr>"
                for row in rows[1:]
            )
            out.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
            continue
        elif line.startswith("- "):
            flush()
            items = []
            while i < len(lines) and lines[i].startswith("- "):
                items.append(f"<li>{_inline(lines[i][2:])}</li>")
                i += 1
            out.append("<ul>" + "".join(items) + "</ul>")
            continue
        elif not line.strip():
            flush()
        else:
            paragraph.append(line.strip())
        i += 1
    flush()
    return "\n".join(out)


def _figure(src: str, caption: str, alt: str) -> str:
    return (
        f'<figure><img src="{html.escape(quote(src))}" alt="{html.escape(alt)}">'
        f"<figcaption>{_inline(caption)}</figcaption></figure>"
    )


def report_html(
    results: Mapping[str, Any],
    markdown_text: str,
    *,
    curves: Mapping[str, str],
    realism: tuple[str, Sequence[str]] | None = None,
) -> str:
    """The whole index.html.

    Args:
        results: the content of results.json (its "renders": kind -> file, animation, ...).
        markdown_text: results.md.
        curves: run label -> file name of its training curves in the report folder.
        realism: (its results.md, its figure files) of a realism comparison written into
            the folder's `realism/` (`make eval REF=...`), shown as the last section.
    """
    ds = results["dataset"]
    title = f"sapi-sumo report: {ds['name']} ({results['split']} split)"
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>",
        markdown_to_html(markdown_text),
        "<h2>Error against prediction horizon</h2>",
        _figure(
            "error_vs_step.png",
            "Mean displacement error at each future step, per model.",
            "error vs step chart",
        ),
    ]
    renders = results.get("renders") or {}
    if renders:
        parts.append("<h2>Scenario renders and their animations</h2>")
        for kind, render in renders.items():
            caption = (
                f"{kind.replace('_', ' ')}: `{render['sample_id']}`, model `{render['model']}`, "
                f"6 s ADE {render['ade_6s']:.2f} m"
            )
            parts.append(f'<div class="pair"><h3>{html.escape(kind.replace("_", " "))}</h3>')
            parts.append(_figure(render["file"], caption, f"render {kind}"))
            if render.get("animation"):
                parts.append(
                    _figure(render["animation"], "step by step, 0.4 s a frame", f"animation {kind}")
                )
            parts.append("</div>")
    if curves:
        parts.append("<h2>Training curves</h2>")
        for label, file in curves.items():
            parts.append(_figure(file, f"run `{label}`", f"curves {label}"))
    if realism is not None:
        parts.append(realism_section_html(realism[0], realism[1], folder="realism/"))
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def realism_section_html(
    markdown_text: str, figures: Sequence[str], *, folder: str = "", standalone: bool = False
) -> str:
    """A realism comparison's results.md and histogram figures (files under `folder`), as a
    section of a page (headings one level down) or, `standalone`, a whole page."""
    lines = markdown_text.splitlines()
    if not standalone:
        lines = ["#" + line if line.startswith("#") else line for line in lines]
    figure_html = [_figure(folder + file, f"`{file}`: reference dashed", file) for file in figures]
    body = [markdown_to_html("\n".join(lines)), "<h3>Histograms</h3>", *figure_html]
    if not standalone:
        return "\n".join(body)
    title = html.escape(lines[0].lstrip("# ") if lines else "realism")
    head = f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{title}</title>'
    return f"{head}<style>{_STYLE}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n"


__all__ = ["markdown_to_html", "realism_section_html", "report_html"]
