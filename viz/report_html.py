"""The index page of ``biped report``: a :class:`biped.viz.report.Report` as one HTML page.

Plain HTML with an inline style sheet: no script, no font or style sheet from the network; every
link and image source is the artefact's path relative to the page. Images are shown at the page
width and link to the full-size file; HTML animations and data files are links.
"""

from __future__ import annotations

import datetime
import html

from biped.experiments.table1 import COLUMNS, NOT_YET

_STYLE = """
body { font-family: sans-serif; max-width: 1100px; margin: 1.5em auto; padding: 0 1em; color: #222; }
h1 { font-size: 1.5em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: 0.2em; margin-top: 2em; }
table { border-collapse: collapse; font-size: 0.8em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.45em; text-align: left; vertical-align: top; }
th { background: #eef; }
td.na { color: #999; }
div.figs { display: grid; grid-template-columns: repeat(auto-fill, minmax(480px, 1fr)); gap: 1em; }
figure { margin: 0.6em 0; } figure img { width: 100%; border: 1px solid #ddd; }
.videos { display: flex; flex-wrap: wrap; gap: 1em; } .videos figure { flex: 1 1 45%; max-width: 640px; }
figcaption { font-size: 0.9em; color: #444; }
.missing { background: #fff6e6; border-left: 4px solid #e0a030; padding: 0.4em 0.8em; }
dl.facts { display: grid; grid-template-columns: max-content auto; gap: 0.2em 1em; font-size: 0.9em; }
dl.facts dt { font-weight: bold; } dl.facts dd { margin: 0; }
.small { font-size: 0.85em; color: #555; }
"""


def _e(text) -> str:
    return html.escape(str(text), quote=True)


def _table(rows: list[dict]) -> str:
    head = "".join(f"<th>{_e(c)}</th>" for c in COLUMNS)
    body = []
    for r in rows:
        cells = "".join(f'<td class="na">{_e(r[c])}</td>' if r[c] == NOT_YET else f"<td>{_e(r[c])}</td>"
                        for c in COLUMNS)
        body.append(f"<tr>{cells}</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _missing(items) -> str:
    lis = "".join(f"<li><b>{_e(m.what)}</b>: not available: {_e(m.reason)}</li>" for m in items)
    return f'<div class="missing"><ul>{lis}</ul></div>' if lis else ""


def _section(sec) -> str:
    parts = [f'<h2 id="{_e(sec.mechanism)}">{_e(sec.mechanism)}</h2>']
    if sec.facts:
        parts.append('<dl class="facts">' + "".join(f"<dt>{_e(k)}</dt><dd>{_e(v)}</dd>" for k, v in sec.facts)
                     + "</dl>")
    videos = [f'<figure><a href="{_e(a.path)}"><img src="{_e(a.path)}" alt="{_e(a.title)}"></a>'
              f"<figcaption>{_e(a.title)}</figcaption></figure>" for a in sec.artefacts if a.kind == "video"]
    if videos:
        parts.append('<div class="videos">' + "".join(videos) + "</div>")
    links = [a for a in sec.artefacts if a.kind not in ("image", "video")]
    if links:
        parts.append("<ul>" + "".join(
            f'<li><a href="{_e(a.path)}">{_e(a.title)}</a>' + (f' <span class="small">({_e(a.note)})</span>'
                                                               if a.note else "") + "</li>" for a in links) + "</ul>")
    figs = [f'<figure><a href="{_e(a.path)}"><img src="{_e(a.path)}" alt="{_e(a.title)}"></a>'
            f"<figcaption>{_e(a.title)}</figcaption></figure>" for a in sec.artefacts if a.kind == "image"]
    if figs:
        parts.append('<div class="figs">' + "".join(figs) + "</div>")
    parts.append(_missing(sec.missing))
    return "\n".join(parts)


def render(report) -> str:
    """The index page of a report (a string of HTML)."""
    when = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    nav = " | ".join(f'<a href="#{_e(s.mechanism)}">{_e(s.mechanism)}</a>' for s in report.sections)
    inputs = ", ".join(f"{_e(k)}: <code>{_e(v)}</code>" for k, v in report.inputs.items())
    summary = ""
    if report.missing:
        summary = ("<h2>Not available</h2>" + '<div class="missing"><ul>' + "".join(
            f"<li>{_e(mech)}: <b>{_e(m.what)}</b>: {_e(m.reason)}</li>" for mech, m in report.missing)
            + "</ul></div>")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>biped report</title><style>{_STYLE}</style></head>
<body>
<h1>Planar biped mechanisms: gaits, baseline and tracked walks</h1>
<p class="small">Written by <code>biped report</code> on {_e(when)}. Inputs: {inputs}.
Everything on this page is a file in this folder; it opens offline.
Machine: {_e(report.machine)}.</p>
<p>{nav}</p>
<h2>Table 1: the paper, the paper's method on our models (baseline), our method</h2>
<p class="small">COT of Eq. 12 (dimensionless); error = the periodicity error; all at 0.6 m/s.
"{_e(NOT_YET)}" = the input file is missing (see the sections below). Also as
<a href="table1.md">table1.md</a> and <a href="table1.csv">table1.csv</a>.</p>
{_table(report.rows)}
{"".join(_section(s) for s in report.sections)}
{summary}
</body></html>
"""
