"""report.html of a replay: expectations, the comparison table and the figures."""

from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Any


def write_html(out: Path, rep: dict[str, Any], cmp: dict[str, Any] | None,
               has_compare_png: bool) -> None:
    e = html.escape
    head = (f"<!doctype html><html><head><meta charset='utf-8'><title>"
            f"{e(str(rep.get('scenario', '')))}</title><style>body{{font-family:sans-serif;"
            "margin:1.5em}table{border-collapse:collapse}td,th{border:1px solid #bbb;"
            "padding:2px 6px;text-align:right}.bad{background:#fdd}.ok{background:#dfd}"
            "</style></head><body>")
    parts = [head]
    replay = rep.get("replay", {})
    parts.append(f"<h1>{e(str(rep.get('scenario', '')))}: replay of "
                 f"{e(str(replay.get('session', '')))}</h1>")
    parts.append(f"<p>session kind {e(str(replay.get('kind')))}, joystick map "
                 f"{e(str(replay.get('joy_map')))}, start mode {e(str(replay.get('start_mode')))}"
                 f"; expectations: {'PASS' if rep.get('passed') else 'FAIL'}</p><ul>")
    for x in rep.get("expectations", []):
        parts.append(f"<li class='{'ok' if x.get('passed') else 'bad'}'>{e(x.get('name', ''))}: "
                     f"{e(x.get('detail', ''))}</li>")
    parts.append("</ul>")
    if cmp is not None:
        parts.append(f"<h2 class='{'ok' if cmp['passed'] else 'bad'}'>Baseline "
                     f"{e(cmp['baseline'])}: {cmp['verdict']}</h2>")
        if cmp["failures"]:
            parts.append("<ol>" + "".join(f"<li>{e(f['detail'])}</li>" for f in cmp["failures"])
                         + "</ol>")
        if has_compare_png:
            parts.append("<p><img src='compare.png' alt='replay vs baseline'></p>")
        parts.append("<table><tr><th>topic</th><th>channel</th><th>max |Δ|</th><th>at t (s)</th>"
                     "<th>tolerance</th><th>first divergence (s)</th><th>expected</th>"
                     "<th>measured</th></tr>")
        for tp in cmp["topics"]:
            for ch in tp["channels"]:
                bad = ch["first_diverge_s"] is not None
                def fmt(v):
                    return "" if v is None else f"{v:.4g}"
                parts.append(
                    f"<tr class='{'bad' if bad else ''}'><td>{e(tp['topic'])}</td>"
                    f"<td>{e(ch['channel'])} {e(ch['unit'])}</td><td>{fmt(ch['max_dev'])}</td>"
                    f"<td>{fmt(ch['t_max_s'])}</td><td>{fmt(ch['tolerance'])}</td>"
                    f"<td>{fmt(ch['first_diverge_s'])}</td><td>{fmt(ch.get('expected'))}</td>"
                    f"<td>{fmt(ch.get('measured'))}</td></tr>")
        parts.append("</table>")
        d = cmp["diagnostics"]
        parts.append(f"<p>/diagnostics: {'equal' if d['equal'] else 'differ'} "
                     f"({d['baseline_statuses']} baseline, {d['replay_statuses']} replay)")
        if not d["equal"]:
            parts.append(f"; first difference: {e(json.dumps(d['first_difference']))}")
        parts.append("</p>")
    parts.append("<h2>This run</h2><p><img src='report.png' alt='run'></p>"
                 "<p>bag: <code>bag/</code>, metrics: <code>report.json</code></p></body></html>")
    (out / "report.html").write_text("".join(parts), encoding="utf-8")
