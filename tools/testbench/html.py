"""The HTML report of a suite: one self-contained page a person opens after a CI run.

Verdicts per scenario (failed ones first in each table, with where in the run they failed),
the fault episodes, each scenario's plots from its run folder embedded as ``data:`` URIs (the
page needs no other file), and a link to each run folder. No script, no external style.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

#: the run's figures, in the order shown (those that exist; cdc-sil run writes them)
PLOTS = ("levels.png", "currents.png", "response.png", "psd_last_window.png")

_STYLE = """body{font-family:sans-serif;margin:1.5em;max-width:80em}
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #bbb;padding:.2em .5em;text-align:left}
.pass{color:#06602a}.fail{color:#a00;font-weight:bold}.xfail{color:#875f00}
img{max-width:38em;margin:.3em;border:1px solid #ddd}section{margin-bottom:2em}"""


def _esc(x) -> str:
    return html.escape(str(x))


def _figures(out: Path) -> str:
    imgs = []
    for name in PLOTS:
        p = out / name
        if p.is_file():
            data = base64.b64encode(p.read_bytes()).decode("ascii")
            imgs.append(f'<img alt="{_esc(name)}" title="{_esc(name)}" src="data:image/png;base64,{data}">')
    return "<div>" + "".join(imgs) + "</div>" if imgs else "<p>(no plots)</p>"


def _episodes(out: Path) -> str:
    try:
        faults = json.loads((out / "faults.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return ""
    if not faults:
        return ""
    rows = "".join(f"<tr><td>{_esc(f['label'])}</td><td>{_esc(f['carrier'])}</td><td>{f['start_s']:.3f}</td>"
                   f"<td>{f['end_s']:.3f}</td></tr>" for f in faults)
    return f"<table><tr><th>fault</th><th>carried out by</th><th>start [s]</th><th>end [s]</th></tr>{rows}</table>"


def _shown(value) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def _verdict_rows(result) -> str:
    rows = []
    for v in sorted(result.verdicts, key=lambda v: v["passed"]):
        cls = "pass" if v["passed"] else ("xfail" if result.expect_fail else "fail")
        where = "" if v["t_s"] is None else f"{v['t_s']:.3f} s" + ("" if v["x_m"] is None else f", {v['x_m']:.1f} m")
        rows.append(f'<tr class="{cls}"><td>{cls}</td><td>{_esc(v["check"])}</td><td>{_esc(_shown(v["measured"]))}</td>'
                    f'<td>{_esc(v["limit"])}</td><td>{_esc(where)}</td></tr>')
    return "".join(rows)


def html_page(results) -> str:
    """The page of ``results`` (:class:`tools.testbench.runner.TestResult`)."""
    n_fail = sum(1 for r in results if not r.passed)
    head = (f"<h1>cdc-sil test: {len(results)} scenario(s), "
            + ("all passed" if not n_fail else f'<span class="fail">{n_fail} failed</span>') + "</h1>")
    index = "".join(f'<tr class="{"pass" if r.passed else "fail"}"><td>{"PASS" if r.passed else "FAIL"}</td>'
                    f'<td><a href="#s{i}">{_esc(r.name)}</a></td><td>{len(r.failed_checks)}/{len(r.verdicts)}</td>'
                    f"<td>{r.wall_s:.1f} s</td></tr>" for i, r in enumerate(results))
    parts = [head, f"<table><tr><th></th><th>scenario</th><th>failed checks</th><th>wall</th></tr>{index}</table>"]
    for i, r in enumerate(results):
        out = Path(r.out).resolve()
        state = "PASS" if r.passed else "FAIL"
        err = f'<p class="fail">{_esc(r.error)}</p>' if r.error else ""
        parts.append(
            f'<section id="s{i}"><h2 class="{state.lower()}">{state} {_esc(r.name)}</h2>'
            f'<p>{_esc(r.path)} &middot; run folder <a href="{_esc(out.as_uri())}">{_esc(out)}</a></p>{err}'
            f"<table><tr><th></th><th>check</th><th>measured</th><th>limit</th><th>where</th></tr>"
            f"{_verdict_rows(r)}</table>{_episodes(out)}{_figures(out)}</section>")
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>cdc-sil test</title>'
            f"<style>{_STYLE}</style></head><body>{''.join(parts)}</body></html>\n")


def write_html(path: str | Path, results) -> Path:
    from dbc.link.outfile import write_output_text

    write_output_text(Path(path), html_page(results))
    return Path(path)
