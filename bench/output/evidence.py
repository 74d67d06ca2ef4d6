"""A campaign's evidence: JUnit XML for CI tools, one self-contained HTML page for people.

Both take the campaign's results as plain dicts (``bench.apps.campaign.Result`` as ``dataclasses.asdict``
gives it) and its manifest. JUnit's words for a case: passed, ``failure`` (the unit failed where it was
expected to pass), ``error`` (the bench, bus or link failed), ``skipped`` (INCONCLUSIVE: no verdict about
the unit). Each measurement is a ``<property>`` of its case: ``NAME.value``, ``.limit``, ``.margin``,
``.outcome``, ``.requirement``. The page draws with inline SVG: no script, no network, nothing fetched.
"""

from __future__ import annotations

import html
import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from typing import Any

OUTCOME_COLOURS = {"passed": "#2e7d32", "failure": "#c62828", "error": "#6a1b9a", "skipped": "#ef6c00"}
MEASUREMENT_COLOURS = {"pass": "#2e7d32", "fail": "#c62828", "inconclusive": "#ef6c00"}


def _num(v: Any) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def totals(results: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    out = {"tests": len(results), "failures": 0, "errors": 0, "skipped": 0}
    for r in results:
        key = {"failure": "failures", "error": "errors", "skipped": "skipped"}.get(r["outcome"])
        if key:
            out[key] += 1
    return out


def junit(name: str, results: Sequence[Mapping[str, Any]], manifest: Mapping[str, Any]) -> str:
    """The campaign as JUnit XML: one ``<testsuite>``, one ``<testcase>`` per case."""
    t = totals(results)
    wall = sum(float(r["wall_s"]) for r in results)
    counts = {k: str(v) for k, v in t.items()}
    suites = ET.Element("testsuites", {"name": name, "time": f"{wall:.3f}", **counts})
    suite = ET.SubElement(
        suites,
        "testsuite",
        {
            "name": name,
            "time": f"{wall:.3f}",
            "timestamp": str(manifest.get("created", "")),
            "hostname": str(manifest.get("host", {}).get("name", "")),
            **counts,
        },
    )
    props = ET.SubElement(suite, "properties")
    git = manifest.get("git", {})
    for key, value in (
        ("git.commit", git.get("commit", "")),
        ("git.dirty", str(git.get("dirty", ""))),
        ("unit", manifest.get("unit", {}).get("kind", "")),
        ("unit.sha256", manifest.get("unit", {}).get("sha256", "")),
    ):
        ET.SubElement(props, "property", name=key, value=str(value))
    for r in results:
        case = ET.SubElement(suite, "testcase", classname=f"{name}.{r['id']}", name=r["id"], time=f"{r['wall_s']:.3f}")
        cp = ET.SubElement(case, "properties")
        ET.SubElement(cp, "property", name="scenario", value=r["scenario"])
        ET.SubElement(cp, "property", name="verdict", value=r["verdict"].upper())
        ET.SubElement(cp, "property", name="expect", value=r["expect"].upper())
        for m in r["summary"].get("measurements", []):
            for field in ("value", "limit", "margin", "outcome", "requirement"):
                ET.SubElement(cp, "property", name=f"{m['name']}.{field}", value=_num(m.get(field)))
        if r["outcome"] == "failure":
            ET.SubElement(case, "failure", message=r["message"], type="FAIL").text = _details(r)
        elif r["outcome"] == "error":
            ET.SubElement(case, "error", message=r["message"], type="ERROR").text = _details(r)
        elif r["outcome"] == "skipped":
            ET.SubElement(case, "skipped", message=r["message"])
        ET.SubElement(case, "system-out").text = "\n".join(f"{k}: {v}" for k, v in r["files"].items())
    ET.indent(suites)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(suites, encoding="unicode") + "\n"


def _details(r: Mapping[str, Any]) -> str:
    s = r["summary"]
    lines = [f"verdict {r['verdict'].upper()} (expected {r['expect'].upper()})"]
    lines += [f"failure: {x}" for x in s.get("failures", [])]
    lines += [f"error: {x}" for x in s.get("errors", [])]
    lines += [f"inconclusive: {x}" for x in s.get("inconclusive", [])]
    lines += [f"diagnosis: {x}" for x in s.get("diagnoses", [])]
    return "\n".join(lines)


def requirement_rows(results: Sequence[Mapping[str, Any]]) -> list[tuple[str, str, dict[str, Any]]]:
    """(requirement, case id, measurement) for every judged measurement, by requirement (none: "-")."""
    rows = [
        (m.get("requirement") or "-", r["id"], m)
        for r in results
        for m in r["summary"].get("measurements", [])
        if m.get("outcome") in MEASUREMENT_COLOURS
    ]
    return sorted(rows, key=lambda x: (x[0] == "-", x[0], x[1]))


def svg_plot(series: Mapping[str, Sequence[float]], limits: Mapping[str, float | None], w: int = 560) -> str:
    """Heading error and tilt error against time, each in a panel with its limit as a dashed line."""
    t = series.get("t_s") or []
    if not t:
        return "<p>(no samples)</p>"
    h, pad = 150, 42
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{2 * h}" class="plot">']
    for row, (key, label, colour) in enumerate(
        (("heading_error_deg", "heading error, deg", "#1565c0"), ("tilt_error_deg", "tilt error, deg", "#00838f"))
    ):
        vals = [math.nan if v is None else float(v) for v in series.get(key, [])]  # JSON's null: no reply
        ys = [y for y in vals if math.isfinite(y)]
        lim = limits.get("max_heading_error_deg" if row == 0 else "max_tilt_error_deg")
        lo = min([*ys, 0.0, -(lim or 0.0) if row == 0 else 0.0])
        hi = max([*ys, 0.0, lim or 0.0])
        span = (hi - lo) or 1.0
        t0, t1 = t[0], t[-1] if t[-1] > t[0] else t[0] + 1.0
        y0 = row * h

        def x_of(tt: float, t0: float = t0, t1: float = t1) -> float:
            return pad + (w - pad - 8) * (tt - t0) / (t1 - t0)

        def y_of(v: float, y0: int = y0, lo: float = lo, span: float = span) -> float:
            return y0 + 12 + (h - 34) * (1 - (v - lo) / span)

        parts.append(
            f'<rect x="{pad}" y="{y0 + 12}" width="{w - pad - 8}" height="{h - 34}" fill="#fafafa" stroke="#999"/>'
        )
        parts.append(f'<text x="{pad}" y="{y0 + 10}" font-size="11">{label}</text>')
        parts.append(f'<text x="2" y="{y_of(hi) + 4:.1f}" font-size="10">{hi:.3g}</text>')
        parts.append(f'<text x="2" y="{y_of(lo) + 4:.1f}" font-size="10">{lo:.3g}</text>')
        parts.append(f'<text x="{w - 60}" y="{y0 + h - 8}" font-size="10">{t1:.0f} s</text>')
        if lim:
            for v in (lim, -lim) if row == 0 else (lim,):
                parts.append(
                    f'<line x1="{pad}" x2="{w - 8}" y1="{y_of(v):.1f}" y2="{y_of(v):.1f}" '
                    'stroke="#c62828" stroke-dasharray="4 3"/>'
                )
        pts = " ".join(f"{x_of(tt):.1f},{y_of(v):.1f}" for tt, v in zip(t, vals, strict=False) if math.isfinite(v))
        parts.append(f'<polyline class="series" fill="none" stroke="{colour}" stroke-width="1" points="{pts}"/>')
    parts.append("</svg>")
    return "".join(parts)


STYLE = """
body { font-family: sans-serif; margin: 2em; color: #222; }
table { border-collapse: collapse; margin: 1em 0; }
td, th { border: 1px solid #ccc; padding: 3px 8px; font-size: 13px; text-align: left; }
.o { color: white; font-weight: bold; }
section.case { border-top: 1px solid #ccc; margin-top: 1.5em; }
code { font-size: 12px; }
"""


def page(name: str, results: Sequence[Mapping[str, Any]], manifest: Mapping[str, Any]) -> str:
    """The campaign as one HTML page: the outcome matrix, requirement -> case -> measurement, each case's
    error plot and its files (links relative to the page)."""
    e = html.escape
    t = totals(results)
    passed = t["tests"] - t["failures"] - t["errors"] - t["skipped"]
    out = [
        f"<!doctype html><html><head><meta charset='utf-8'><title>{e(name)}</title><style>{STYLE}</style>"
        f"</head><body><h1>Campaign {e(name)}</h1>"
    ]
    git, unit, host = manifest.get("git", {}), manifest.get("unit", {}), manifest.get("host", {})
    out.append(
        f"<p id='totals'>{t['tests']} cases: {passed} passed, {t['failures']} failed, {t['errors']} errors, "
        f"{t['skipped']} inconclusive. Unit: {e(str(unit.get('kind', '')))} <code>{e(str(unit.get('path', '')))}"
        f"</code> sha256 <code>{e(str(unit.get('sha256', ''))[:16])}</code>; protocol version "
        f"{e(str(unit.get('protocol_version', '')))}. Bench: commit <code>{e(str(git.get('commit', ''))[:12])}</code>"
        f"{' (dirty)' if git.get('dirty') else ''}, host {e(str(host.get('name', '')))}, "
        f"{e(str(manifest.get('created', '')))}.</p>"
    )
    out.append(
        "<h2>Outcomes</h2><table id='matrix'><tr><th>case</th><th>scenario</th><th>expected</th>"
        "<th>verdict</th><th>outcome</th><th>why</th></tr>"
    )
    for r in results:
        c = OUTCOME_COLOURS[r["outcome"]]
        out.append(
            f"<tr><td><a href='#case-{e(r['id'])}'>{e(r['id'])}</a></td><td><code>{e(r['scenario'])}</code></td>"
            f"<td>{r['expect'].upper()}</td><td>{r['verdict'].upper()}</td>"
            f"<td class='o' style='background:{c}'>{r['outcome']}</td><td>{e(r['message'])}</td></tr>"
        )
    out.append(
        "</table><h2>Requirements</h2><table id='requirements'><tr><th>requirement</th><th>case</th>"
        "<th>measurement</th><th>value</th><th>limit</th><th>margin</th><th>outcome</th></tr>"
    )
    for req, cid, m in requirement_rows(results):
        c = MEASUREMENT_COLOURS[m["outcome"]]
        out.append(
            f"<tr><td>{e(req)}</td><td><a href='#case-{e(cid)}'>{e(cid)}</a></td><td>{e(m['name'])}</td>"
            f"<td>{_num(m.get('value'))} {e(str(m.get('unit', '')))}</td><td>{_num(m.get('limit'))}</td>"
            f"<td>{_num(m.get('margin'))}</td><td class='o' style='background:{c}'>{e(m['outcome'])}</td></tr>"
        )
    out.append("</table><h2>Cases</h2>")
    for r in results:
        s = r["summary"]
        limits = {m["name"]: m.get("limit") for m in s.get("measurements", [])}
        out.append(f"<section class='case' id='case-{e(r['id'])}'><h3>{e(r['id'])}: {r['verdict'].upper()}</h3>")
        if r["description"]:
            out.append(f"<p>{e(r['description'])}</p>")
        out.append(svg_plot(r["series"], limits))
        items = [("error", x) for x in s.get("errors", [])] + [("failure", x) for x in s.get("failures", [])]
        items += [("inconclusive", x) for x in s.get("inconclusive", [])]
        items += [("diagnosis", x) for x in s.get("diagnoses", [])]
        if items:
            out.append("<ul>" + "".join(f"<li class='{k}'><b>{k}:</b> {e(x)}</li>" for k, x in items) + "</ul>")
        links = " ".join(f"<a href='{e(p)}'>{e(k)}</a>" for k, p in r["files"].items())
        out.append(f"<p>files: {links} ({r['wall_s']:.1f} s)</p></section>")
    out.append("</body></html>\n")
    return "".join(out)
