"""A campaign's evidence: JUnit XML for CI tools (junitparser), one self-contained HTML page for people.

Both take the campaign's results as plain dicts (``bench.apps.campaign.Result`` as ``dataclasses.asdict``
gives it), its manifest (``evidence.json``: what was run, where, when, by which command) and the requirement
catalogue (``campaigns/requirements.toml``: id -> text, source). JUnit's words for a case: passed,
``failure`` (the unit failed otherwise than expected), ``error`` (the bench, bus or link failed), ``skipped``
(INCONCLUSIVE: no verdict about the unit). The XML is one ``<testsuite>`` (the campaign; classname the
campaign, name the case id), valid against the Jenkins xUnit plugin's JUnit schema: the suite's facts and each
case's measurements (with their units) are suite properties, each case's ``system-out`` says how to run and
replay it and attaches its files (``[[ATTACHMENT|path]]``). The page draws with inline SVG: no script, no
network, nothing fetched; the failures come first.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from typing import Any

import junitparser

OUTCOME_COLOURS = {"passed": "#2e7d32", "failure": "#c62828", "error": "#6a1b9a", "skipped": "#ef6c00"}
MEASUREMENT_COLOURS = {
    "pass": "#2e7d32",
    "fail": "#c62828",
    "fail (expected)": "#78909c",
    "inconclusive": "#ef6c00",
}
VERDICT_COLOURS = {"PASS": "#2e7d32", "FAIL": "#c62828", "ERROR": "#6a1b9a", "INCONCLUSIVE": "#ef6c00"}
ORDER = {"failure": 0, "error": 1, "skipped": 2, "passed": 3}  # what a reviewer reads first
JUDGED = ("pass", "fail", "inconclusive")
COMPARATOR = "<="  # every limit is an upper bound: value <= limit passes


def _num(v: Any) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def utc(t_s: float) -> str:
    """An epoch time as JUnit's timestamp: ISO 8601, UTC, to the second (``2026-12-18T12:00:00``)."""
    return datetime.fromtimestamp(t_s, tz=UTC).strftime("%Y-%m-%dT%H:%M:%S")


def totals(results: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    out = {"tests": len(results), "failures": 0, "errors": 0, "skipped": 0}
    for r in results:
        key = {"failure": "failures", "error": "errors", "skipped": "skipped"}.get(r["outcome"])
        if key:
            out[key] += 1
    return out


def verdict(results: Sequence[Mapping[str, Any]]) -> str:
    """The campaign's verdict: FAIL if a case failed, else ERROR, else INCONCLUSIVE, else PASS."""
    t = totals(results)
    return "FAIL" if t["failures"] else "ERROR" if t["errors"] else "INCONCLUSIVE" if t["skipped"] else "PASS"


def title(manifest: Mapping[str, Any]) -> str:
    """What was run, in a line: the campaign, and whether it was quick, a subset or a file not the repository's."""
    parts = [f"Campaign {manifest.get('campaign', '')}"]
    if manifest.get("quick"):
        parts.append("quick")
    run, total = manifest.get("cases_run"), manifest.get("cases_total")
    if manifest.get("subset") or (run is not None and total is not None and run != total):
        parts.append(f"subset: {run} of {total} cases")
    if manifest.get("provenance"):
        parts.append(f"campaign file {manifest['provenance']}")
    return " — ".join(parts)


def measurement_outcome(r: Mapping[str, Any], m: Mapping[str, Any]) -> str:
    """A judged measurement's outcome as the case's expectation reads it: a failure the case expected (and got,
    as it expected) is "fail (expected)"."""
    o = str(m.get("outcome", ""))
    return "fail (expected)" if o == "fail" and r["expect"] == "fail" and r["outcome"] == "passed" else o


def _judged(r: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    return [m for m in r["summary"].get("measurements", []) if m.get("outcome") in JUDGED]


def measurement_line(m: Mapping[str, Any]) -> str:
    """``max_heading_error_deg = 0.0685 deg <= 0.1 deg, margin 0.0315 deg: pass [SPEC-5-section4]``."""
    u = f" {m['unit']}" if m.get("unit") else ""
    return (
        f"{m['name']} = {_num(m.get('value'))}{u} {COMPARATOR} {_num(m.get('limit'))}{u}, margin "
        f"{_num(m.get('margin'))}{u}: {m.get('outcome')}" + (f" [{m['requirement']}]" if m.get("requirement") else "")
    )


def rollup(results: Sequence[Mapping[str, Any]], catalogue: Mapping[str, Mapping[str, str]]) -> list[dict[str, Any]]:
    """Per requirement: its text, the cases and measurements that judge it, the worst margin (relative to its
    limit) and the outcome: fail (a case failed it unexpectedly), inconclusive, fail (expected), pass. The
    catalogue's requirements no case judged are there too ("not judged")."""
    by: dict[str, dict[str, Any]] = {}
    for r in results:
        for m in _judged(r):
            req = str(m.get("requirement") or "-")
            row = by.setdefault(req, {"requirement": req, "cases": [], "measurements": 0, "outcomes": set()})
            if r["id"] not in row["cases"]:
                row["cases"].append(r["id"])
            row["measurements"] += 1
            row["outcomes"].add(measurement_outcome(r, m))
            limit, margin = m.get("limit"), m.get("margin")
            if isinstance(limit, float | int) and isinstance(margin, float | int) and math.isfinite(limit) and limit:
                rel = float(margin) / abs(float(limit))
                if "worst" not in row or rel < row["worst"][0]:
                    row["worst"] = (rel, f"{_num(margin)} {m.get('unit', '')} ({r['id']}: {m['name']})".strip())
    out = []
    for req, row in by.items():
        o = row.pop("outcomes")
        row["outcome"] = next(x for x in ("fail", "inconclusive", "fail (expected)", "pass") if x in o or x == "pass")
        worst = row.pop("worst", None)
        row["worst_margin"] = worst[1] if worst else ""
        row["worst_relative_margin"] = worst[0] if worst else math.nan
        entry = catalogue.get(req)
        row["text"] = entry["text"] if entry else "(not in the requirement catalogue)"
        row["source"] = entry["source"] if entry else ""
        out.append(row)
    for req, entry in catalogue.items():
        if req not in by:
            out.append(
                {
                    "requirement": req,
                    "cases": [],
                    "measurements": 0,
                    "outcome": "not judged",
                    "worst_margin": "",
                    "worst_relative_margin": math.nan,
                    "text": entry["text"],
                    "source": entry["source"],
                }
            )
    rank = {"fail": 0, "inconclusive": 1, "fail (expected)": 2, "pass": 3, "not judged": 4}
    return sorted(out, key=lambda x: (rank[x["outcome"]], x["requirement"]))


# ---------------------------------------------------------------- JUnit


def _system_out(r: Mapping[str, Any]) -> str:
    lines = [f"rerun: {r.get('command', '')}"]
    if r.get("replay"):
        lines.append(f"replay: {r['replay']}")
    lines.append(f"verdict {r['verdict'].upper()} (expected {r['expect'].upper()})")
    lines += [measurement_line(m) for m in _judged(r)]
    lines += [f"[[ATTACHMENT|{p}]]" for p in r["files"].values()]
    return "\n".join(lines)


def _details(r: Mapping[str, Any]) -> str:
    s = r["summary"]
    lines = [f"verdict {r['verdict'].upper()} (expected {r['expect'].upper()})"]
    lines += [f"failure: {x}" for x in s.get("failures", [])]
    lines += [f"error: {x}" for x in s.get("errors", [])]
    lines += [f"inconclusive: {x}" for x in s.get("inconclusive", [])]
    lines += [f"diagnosis: {x}" for x in s.get("diagnoses", [])]
    return "\n".join(lines)


def junit(results: Sequence[Mapping[str, Any]], manifest: Mapping[str, Any]) -> str:
    """The campaign as one JUnit ``<testsuite>``, a ``<testcase>`` per case (junitparser writes it)."""
    name = title(manifest)
    classname = str(manifest.get("campaign", "campaign")).replace(".", "_")  # a dot would split off a package
    suite = junitparser.TestSuite(name)
    suite.timestamp = utc(float(manifest.get("started_s", 0.0)))
    suite.hostname = str(manifest.get("host", {}).get("name", ""))
    git, unit = manifest.get("git", {}), manifest.get("unit", {})
    facts = {
        "campaign": manifest.get("campaign", ""),
        "campaign.file": manifest.get("campaign_file", ""),
        "campaign.sha256": manifest.get("campaign_sha256", ""),
        "campaign.quick": manifest.get("quick", False),
        "campaign.cases": f"{manifest.get('cases_run', '')} of {manifest.get('cases_total', '')}",
        "campaign.provenance": manifest.get("provenance") or "the repository's",
        "command": manifest.get("command", ""),
        "started": manifest.get("started", ""),
        "duration_s": _num(manifest.get("duration_s")),
        "timestamp.zone": "UTC",
        "git.commit": git.get("commit", ""),
        "git.dirty": git.get("dirty", ""),
        "unit": unit.get("kind", ""),
        "unit.path": unit.get("path", ""),
        "unit.sha256": unit.get("sha256", ""),
        "unit.protocol_version": unit.get("protocol_version", ""),
        **{f"package.{k}": v for k, v in manifest.get("packages", {}).items()},
        **{f"host.{k}": v for k, v in manifest.get("host", {}).items()},
    }
    for key, value in facts.items():
        suite.add_property(key, str(value))
    for r in results:
        for m in _judged(r):
            suite.add_property(f"{r['id']}.{m['name']}", measurement_line(m).split(" = ", 1)[1])
        case = junitparser.TestCase(r["id"], classname=classname, time=float(r["wall_s"]))
        if r.get("started_s"):
            case._elem.set("timestamp", utc(float(r["started_s"])))
        if r["outcome"] == "failure":
            result: Any = junitparser.Failure(r["message"], "FAIL")
        elif r["outcome"] == "error":
            result = junitparser.Error(r["message"], "ERROR")
        elif r["outcome"] == "skipped":
            result = junitparser.Skipped(r["message"])
        else:
            result = None
        if result is not None:
            result.text = _details(r)
            case.result = [result]
        case.system_out = _system_out(r)
        suite.add_testcase(case)
    suite.update_statistics()  # type: ignore[no-untyped-call]
    raw = suite.tostring()  # type: ignore[no-untyped-call]
    text = raw.decode("utf-8") if isinstance(raw, bytes) else str(raw)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + text.strip() + "\n"


# ---------------------------------------------------------------- the page


def svg_plot(
    series: Mapping[str, Sequence[float]],
    limits: Mapping[str, float | None],
    marks: Mapping[str, Any] | None = None,
    w: int = 560,
) -> str:
    """Heading error and tilt error against time, each in a panel with its limit as a dashed line (its value
    written beside it), t = 0 (ALIGN begins), NAVIGATE, the vehicle stops (shaded) and the injected faults
    (red ticks) marked."""
    t = series.get("t_s") or []
    if not t:
        return "<p>(no samples)</p>"
    marks = marks or {}
    h, pad = 150, 42
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{2 * h}" class="plot">']
    t0, t1 = min(0.0, t[0]), t[-1] if t[-1] > t[0] else t[0] + 1.0
    for row, (key, label, colour) in enumerate(
        (("heading_error_deg", "heading error, deg", "#1565c0"), ("tilt_error_deg", "tilt error, deg", "#00838f"))
    ):
        vals = [math.nan if v is None else float(v) for v in series.get(key, [])]  # JSON's null: no reply
        ys = [y for y in vals if math.isfinite(y)]
        lim = limits.get("max_heading_error_deg" if row == 0 else "max_tilt_error_deg")
        lim = lim if lim is not None and math.isfinite(lim) else None
        lo = min([*ys, 0.0, -(lim or 0.0) if row == 0 else 0.0])
        hi = max([*ys, 0.0, lim or 0.0])
        span = (hi - lo) or 1.0
        y0 = row * h

        def x_of(tt: float, t0: float = t0, t1: float = t1) -> float:
            return pad + (w - pad - 8) * (tt - t0) / (t1 - t0)

        def y_of(v: float, y0: int = y0, lo: float = lo, span: float = span) -> float:
            return y0 + 12 + (h - 34) * (1 - (v - lo) / span)

        top, bottom = y0 + 12, y0 + h - 22
        parts.append(
            f'<rect x="{pad}" y="{top}" width="{w - pad - 8}" height="{h - 34}" fill="#fafafa" stroke="#999"/>'
        )
        for a, b in marks.get("stops_s", []):
            parts.append(
                f'<rect class="stop" x="{x_of(a):.1f}" y="{top}" width="{max(x_of(b) - x_of(a), 1):.1f}" '
                f'height="{h - 34}" fill="#eceff1"/>'
            )
        for i, (tt, text) in enumerate(((0.0, "t = 0, ALIGN"), (marks.get("navigate_s"), "NAVIGATE"))):
            if tt is not None:
                parts.append(
                    f'<line class="mode" x1="{x_of(tt):.1f}" x2="{x_of(tt):.1f}" y1="{top}" y2="{bottom}" '
                    'stroke="#757575" stroke-dasharray="2 2"/>'
                )
                if row == 0:  # one label under the other: NAVIGATE may be a moment after t = 0
                    parts.append(f'<text x="{x_of(tt) + 2:.1f}" y="{top + 10 + 10 * i}" font-size="9">{text}</text>')
        for tt in marks.get("faults_s", []):
            parts.append(
                f'<line class="fault" x1="{x_of(tt):.1f}" x2="{x_of(tt):.1f}" y1="{bottom - 8}" y2="{bottom}" '
                'stroke="#c62828" stroke-width="2"/>'
            )
        parts.append(f'<text x="{pad}" y="{y0 + 10}" font-size="11">{label}</text>')
        parts.append(f'<text x="2" y="{y_of(hi) + 4:.1f}" font-size="10">{hi:.3g}</text>')
        parts.append(f'<text x="2" y="{y_of(lo) + 4:.1f}" font-size="10">{lo:.3g}</text>')
        parts.append(f'<text x="{pad}" y="{y0 + h - 8}" font-size="10">{t0:.0f} s</text>')
        parts.append(f'<text x="{w - 60}" y="{y0 + h - 8}" font-size="10">{t1:.0f} s</text>')
        if lim:
            for v in (lim, -lim) if row == 0 else (lim,):
                parts.append(
                    f'<line class="limit" x1="{pad}" x2="{w - 8}" y1="{y_of(v):.1f}" y2="{y_of(v):.1f}" '
                    'stroke="#c62828" stroke-dasharray="4 3"/>'
                )
            parts.append(
                f'<text x="{w - 110}" y="{y_of(lim) - 3:.1f}" font-size="9" fill="#c62828">limit {lim:g} deg</text>'
            )
        pts = " ".join(f"{x_of(tt):.1f},{y_of(v):.1f}" for tt, v in zip(t, vals, strict=False) if math.isfinite(v))
        parts.append(f'<polyline class="series" fill="none" stroke="{colour}" stroke-width="1" points="{pts}"/>')
    parts.append("</svg>")
    return "".join(parts)


STYLE = """
body { font-family: sans-serif; margin: 2em; color: #222; }
table { border-collapse: collapse; margin: 1em 0; }
td, th { border: 1px solid #ccc; padding: 3px 8px; font-size: 13px; text-align: left; vertical-align: top; }
.o { color: white; font-weight: bold; }
.banner { color: white; padding: 0.8em 1.2em; font-size: 20px; font-weight: bold; margin: 0 0 1em 0; }
.banner a { color: white; }
section.case { border-top: 1px solid #ccc; margin-top: 1.5em; }
code { font-size: 12px; }
@media print {
  body { margin: 0; }
  section.case, #requirements-section, #cases-section { break-before: page; }
  a { color: inherit; text-decoration: none; }
}
"""


def _measurement_table(r: Mapping[str, Any]) -> str:
    e = html.escape
    rows = [
        "<table class='measurements'><tr><th>measurement</th><th>value</th><th></th><th>limit</th><th>unit</th>"
        "<th>margin</th><th>requirement</th><th>outcome</th></tr>"
    ]
    for m in _judged(r):
        o = measurement_outcome(r, m)
        rows.append(
            f"<tr><td>{e(m['name'])}</td><td>{_num(m.get('value'))}</td><td>{COMPARATOR}</td>"
            f"<td>{_num(m.get('limit'))}</td><td>{e(str(m.get('unit', '')))}</td><td>{_num(m.get('margin'))}</td>"
            f"<td>{e(str(m.get('requirement', '')))}</td>"
            f"<td class='o' style='background:{MEASUREMENT_COLOURS[o]}'>{e(o)}</td></tr>"
        )
    return "".join(rows) + "</table>"


def page(
    results: Sequence[Mapping[str, Any]], manifest: Mapping[str, Any], catalogue: Mapping[str, Mapping[str, str]]
) -> str:
    """The campaign as one HTML page: the verdict, what was run, the cases not passed first, the requirements
    rolled up, then each case (its measurements, messages, error plot, command and files)."""
    e = html.escape
    t = totals(results)
    passed = t["tests"] - t["failures"] - t["errors"] - t["skipped"]
    name = title(manifest)
    v = verdict(results)
    ordered = sorted(results, key=lambda r: ORDER[r["outcome"]])
    out = [
        f"<!doctype html><html><head><meta charset='utf-8'><title>{e(name)}</title><style>{STYLE}</style>"
        f"</head><body><h1>{e(name)}</h1>"
    ]
    bad = [r for r in ordered if r["outcome"] != "passed"]
    said = "; ".join(
        f"<a href='#case-{e(r['id'])}'>{e(r['id'])}</a> {e(r['outcome'])}: {e(r['message'][:160])}" for r in bad
    )
    out.append(
        f"<div class='banner' id='verdict' style='background:{VERDICT_COLOURS[v]}'>{v}: {t['tests']} cases, "
        f"{passed} passed, {t['failures']} failed, {t['errors']} errors, {t['skipped']} inconclusive"
        + (f"<br><span style='font-size:14px'>{said}</span>" if said else "")
        + "</div>"
    )
    git, unit, host = manifest.get("git", {}), manifest.get("unit", {}), manifest.get("host", {})
    packages = ", ".join(f"{k} {v}" for k, v in manifest.get("packages", {}).items())
    facts = [
        ("campaign file", f"<code>{e(str(manifest.get('campaign_file', '')))}</code>"),
        ("its SHA-256", f"<code>{e(str(manifest.get('campaign_sha256', '')))}</code>"),
        (
            "run",
            f"{'quick' if manifest.get('quick') else 'full'}, {manifest.get('cases_run', '')} of "
            f"{manifest.get('cases_total', '')} cases"
            + (f", campaign file {e(manifest['provenance'])}" if manifest.get("provenance") else ""),
        ),
        ("command", f"<code>{e(str(manifest.get('command', '')))}</code>"),
        ("started", f"{e(str(manifest.get('started', '')))}, {_num(manifest.get('duration_s'))} s"),
        (
            "unit",
            f"{e(str(unit.get('kind', '')))} <code>{e(str(unit.get('path', '')))}</code> sha256 "
            f"<code>{e(str(unit.get('sha256', ''))[:16])}</code>, protocol version "
            f"{e(str(unit.get('protocol_version', '')))}",
        ),
        (
            "bench",
            f"commit <code>{e(str(git.get('commit', ''))[:12])}</code>{' (dirty)' if git.get('dirty') else ''}",
        ),
        ("host", e(f"{host.get('name', '')}, {host.get('platform', '')}, Python {host.get('python', '')}")),
        ("packages", e(packages)),
    ]
    out.append("<table id='run'>" + "".join(f"<tr><th>{k}</th><td>{val}</td></tr>" for k, val in facts) + "</table>")
    out.append(
        "<h2>Outcomes</h2><table id='matrix'><tr><th>case</th><th>scenario</th><th>expected</th>"
        "<th>verdict</th><th>outcome</th><th>why</th></tr>"
    )
    for r in ordered:
        c = OUTCOME_COLOURS[r["outcome"]]
        out.append(
            f"<tr><td><a href='#case-{e(r['id'])}'>{e(r['id'])}</a></td><td><code>{e(r['scenario'])}</code></td>"
            f"<td>{r['expect'].upper()}</td><td>{r['verdict'].upper()}</td>"
            f"<td class='o' style='background:{c}'>{r['outcome']}</td><td>{e(r['message'])}</td></tr>"
        )
    out.append(
        "</table><section id='requirements-section'><h2>Requirements</h2><table id='requirements'><tr>"
        "<th>requirement</th><th>text</th><th>cases</th><th>measurements</th><th>worst margin</th><th>outcome</th></tr>"
    )
    for row in rollup(results, catalogue):
        c = MEASUREMENT_COLOURS.get(row["outcome"], "#9e9e9e")
        cases = ", ".join(f"<a href='#case-{e(x)}'>{e(x)}</a>" for x in row["cases"])
        out.append(
            f"<tr><td><code>{e(row['requirement'])}</code></td><td>{e(row['text'])}"
            + (f" <i>({e(row['source'])})</i>" if row["source"] else "")
            + f"</td><td>{cases}</td><td>{row['measurements']}</td><td>{e(row['worst_margin'])}</td>"
            f"<td class='o' style='background:{c}'>{e(row['outcome'])}</td></tr>"
        )
    out.append("</table></section><section id='cases-section'><h2>Cases</h2></section>")
    for r in ordered:
        s = r["summary"]
        limits = {m["name"]: m.get("limit") for m in s.get("measurements", [])}
        said_v = r["verdict"].upper()
        head = f"{said_v} (expected)" if r["expect"] == "fail" and r["outcome"] == "passed" else said_v
        c = OUTCOME_COLOURS[r["outcome"]]
        out.append(
            f"<section class='case' id='case-{e(r['id'])}'><h3>{e(r['id'])}: "
            f"<span class='o' style='background:{c};padding:0 6px'>{e(head)}</span> ({r['outcome']})</h3>"
        )
        if r["description"]:
            out.append(f"<p>{e(r['description'])}</p>")
        items = [("error", x) for x in s.get("errors", [])] + [("failure", x) for x in s.get("failures", [])]
        items += [("inconclusive", x) for x in s.get("inconclusive", [])]
        items += [("diagnosis", x) for x in s.get("diagnoses", [])]
        if items:
            out.append("<ul>" + "".join(f"<li class='{k}'><b>{k}:</b> {e(x)}</li>" for k, x in items) + "</ul>")
        out.append(_measurement_table(r))
        out.append(svg_plot(r["series"], limits, r.get("marks")))
        out.append(f"<p>run it again: <code>{e(str(r.get('command', '')))}</code>")
        if r.get("replay"):
            out.append(f"<br>replay its trace: <code>{e(str(r['replay']))}</code>")
        links = " ".join(f"<a href='{e(p)}'>{e(k)}</a>" for k, p in r["files"].items())
        out.append(f"<br>files: {links} ({r['wall_s']:.1f} s)</p></section>")
    out.append("</body></html>\n")
    return "".join(out)
