"""fleet.html: the terms across a fleet's units, drawn with gyrolab's one HTML renderer (:mod:`gyrolab.page`).

The page lists the failed logs and the flagged values, then per sensor and
term a strip plot per axis of the value across the units (fleet median, spec
limits, flagged units) and a table of every log and unit with links to each
log's outputs.
"""

from __future__ import annotations

import json
import math
import re
from urllib.parse import quote

from .. import __version__, page
from ..characterize import OUTPUT_FILES
from .limits import MIN_UNITS_FOR_Z, ROBUST_Z_LIMIT
from .replicates import AGREEMENT_P

__all__ = ["render"]

_LINK_LABELS = {"characterization.json": "json", "allan.csv": "csv", "allan.png": "plot", "kalibr_imu.yaml": "kalibr"}

_esc = page.escape
_CONTROL = re.compile(r"[\x00-\x1f\x7f]")


def _name(text):
    """A log's or unit's name as HTML text: a control character (a newline in a file name) shown as its escape."""
    return _esc(_CONTROL.sub(lambda m: repr(m.group())[1:-1], str(text)))


def _fmt(v, digits=4):
    return page.format_value(v, digits, missing="")


def _left(content):
    return page.cell(content, cls="l")


def _head(labels, numbers=()):
    """The header row of `labels`: text columns left-aligned, those in `numbers` right-aligned."""
    return page.row(page.cell(label, header=True) if label in numbers else page.cell(label, cls="l", header=True)
                    for label in labels)


def _links(out, name):
    base = quote(name)
    return " ".join(f'<a href="{base}/{quote(f)}">{_LINK_LABELS.get(f, _esc(f))}</a>'
                    for f in OUTPUT_FILES if (out / name / f).is_file())


def _strip_svg(values, median, limit, flagged, labels, unit):
    """A strip plot of one term on one axis across the units: dots, the median, the spec limits."""
    width, height, pad = 560, 46, 24
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return ""
    edges = list(finite) + [median] + [v for v in (limit or (None, None)) if v is not None]
    lo, hi = min(edges), max(edges)
    if hi == lo:
        lo, hi = lo - 1.0 if lo == 0 else lo * 0.9, hi + 1.0 if hi == 0 else hi * 1.1
    span = hi - lo

    def x(v):
        return pad + (width - 2 * pad) * (v - lo) / span

    parts = [f'<svg width="{width}" height="{height}" role="img" aria-label="distribution across units">',
             f'<line x1="{pad}" x2="{width - pad}" y1="20" y2="20" stroke="#bbb"/>',
             f'<line x1="{x(median):.1f}" x2="{x(median):.1f}" y1="8" y2="32" stroke="#1f77b4" stroke-width="2">'
             f'<title>fleet median {median:.4g} {_esc(unit)}</title></line>']
    for v in (limit or (None, None)):
        if v is not None:
            parts.append(f'<line x1="{x(v):.1f}" x2="{x(v):.1f}" y1="4" y2="36" stroke="#d62728" '
                         f'stroke-dasharray="3,2"><title>spec limit {v:g}</title></line>')
    for v, bad, label in zip(values, flagged, labels):
        if math.isfinite(v):
            colour = "#d62728" if bad else "#333"
            parts.append(f'<circle cx="{x(v):.1f}" cy="20" r="3.5" fill="{colour}" fill-opacity="0.6">'
                         f'<title>{_name(label)}: {v:.4g}</title></circle>')
    parts.append(f'<text x="{pad}" y="44">{lo:.3g}</text>'
                 f'<text x="{width - pad}" y="44" text-anchor="end">{hi:.3g} {_esc(unit)}</text></svg>')
    return "".join(parts)


def render(result, limits, fingerprint):
    """fleet.html's text.

    Parameters
    ----------
    result : gyrolab.fleet.FleetResult
        Its table compared (fleet median, deviation, robust z and flags filled).
    limits : dict
        The spec's limits (:func:`gyrolab.fleet.read_spec`; empty: no spec).
    fingerprint : dict
        The run's options as run.json records them; the page states its ``characterize`` part.

    Returns
    -------
    str
    """
    t = result.table
    n_logs = len(result.results)
    failed = result.failed
    units = sorted({g for g in result.groups.values() if g is not None})
    singles = [n for n, g in result.groups.items() if g is None]
    out = [f"<h1>gyrolab fleet: {n_logs} log(s)</h1>",
           f"<p>{n_logs - len(failed)} characterised ({len(result.skipped)} up to date from an earlier run), "
           f"<span class='err'>{len(failed)} failed</span>; {len(units) + len(singles)} unit(s): "
           f"{len(units)} with replicate runs pooled, {len(singles)} single log(s). gyrolab {_esc(__version__)}, "
           f"options {_esc(json.dumps(fingerprint['characterize']))}.</p>",
           "<p class='note'>Values are the fitted noise terms (eq. 14) of each log's characterization.json: gyro in "
           "datasheet units, accelerometer in SI; uncertainties 1 sigma from the fit (optimistic: neighbouring "
           "Allan points are correlated). The fleet is its units (a pooled unit, or a log in no group); per "
           "sensor, axis and term, <em>deviation</em> is the value minus the fleet median, and a unit is "
           f"<em>far from the fleet</em> when its robust z = 0.6745 (x &minus; median) / MAD exceeds "
           f"{ROBUST_Z_LIMIT:g} in magnitude (Iglewicz &amp; Hoaglin), computed with at least "
           f"{MIN_UNITS_FOR_Z} units. Replicates are pooled by the inverse-variance weighted mean; they "
           f"<em>agree</em> when the chi-square test of their spread gives p &ge; {AGREEMENT_P:g}.</p>"]
    for note in result.notes:
        out.append(f"<p class='note'>note: {_esc(note)}</p>")
    if failed:
        rows = [page.row([_left(_name(r.name)), page.cell(_esc(r.message), cls="l err")]) for r in failed]
        out.append("<h2>Failed logs</h2>" + page.table([_head(["log", "message"]), *rows], sep="\n"))
    # plain records from here: filtering a DataFrame per unit would make the page quadratic in the fleet
    ok = [r for r in t.to_dict("records") if r["status"] == "ok"]
    flagged = [r for r in ok if r["flags"]]
    out.append(f"<h2>Flagged</h2><p>{len(flagged)} value(s) outside the spec or far from the fleet"
               + (" (no spec given)" if not limits else "") + ".</p>")
    if flagged:
        rows = [page.row([_left(_name(r["log"])), _left(_esc(r["sensor"])), _left(_esc(r["axis"])), _left(_esc(r["term"])),
                          page.cell(_fmt(r["value"])), _left(_esc(r["unit"])), _left(_esc(r["flags"]))], cls="flag")
                for r in flagged]
        out.append(page.table([_head(["log / unit", "sensor", "axis", "term", "value", "unit", "flags"], {"value"}), *rows],
                              sep="\n"))
    blocks = {}
    for r in ok:
        blocks.setdefault((r["sensor"], r["term"]), {}).setdefault(r["axis"], []).append(r)
    links = {}
    for (sensor, term), axes in blocks.items():
        first = next(iter(axes.values()))[0]
        out.append(f"<h2>{_esc(sensor)} {_esc(term)}: {_esc(first['term_name'].replace('_', ' '))} [{_esc(first['unit'])}]</h2>")
        limit = limits.get((sensor, term))
        if limit:
            out.append(f"<p class='note'>spec: min {_fmt(limit[0]) or '-'}, max {_fmt(limit[1]) or '-'}</p>")
        for axis, rows in axes.items():
            level = [r for r in rows if r["kind"] == "unit" or not r["group"]]
            median = [r["fleet_median"] for r in rows if math.isfinite(r["fleet_median"])]
            if median:
                out.append(f"<p>axis {_esc(axis)}</p>" + _strip_svg(
                    [r["value"] for r in level], median[0], limit, [bool(r["flags"]) for r in level],
                    [r["log"] for r in level], first["unit"]))
        numbers = ["value", "&plusmn; 1&sigma;", "upper limit", "deviation", "deviation [%]", "robust z"]
        lines = [_head(["log / unit", "axis", *numbers, "flags", "outputs / runs"], numbers)]
        for axis, rows in axes.items():
            # unit by unit: a log in no group, or a unit's pooled row followed by its runs
            by_unit = {}
            for r in rows:
                by_unit.setdefault(r["group"] or r["log"], []).append(r)
            for members in by_unit.values():
                members.sort(key=lambda r: r["kind"] != "unit")
                for r in members:
                    cls = ("unit" if r["kind"] == "unit" else ("run" if r["group"] else "")) + (
                        " flag" if r["flags"] else "")
                    dev_pct = (100.0 * r["deviation"] / r["fleet_median"]
                               if math.isfinite(r["deviation"]) and r["fleet_median"] else math.nan)
                    if r["kind"] == "unit":
                        what = _esc(r["message"])
                    else:
                        if r["log"] not in links:
                            links[r["log"]] = _links(result.out, r["log"])
                        what = links[r["log"]] + (f" <span class='note'>(unit {_name(r['group'])})</span>"
                                                  if r["group"] else "")
                    lines.append(page.row([
                        _left(_name(r["log"])), _left(_esc(r["axis"])), page.cell(_fmt(r["value"])),
                        page.cell(_fmt(r["uncertainty"], 2)), page.cell(_fmt(r["upper_limit"])),
                        page.cell(_fmt(r["deviation"], 3)), page.cell(_fmt(dev_pct, 3)),
                        page.cell(_fmt(r["robust_z"], 2)), _left(_esc(r["flags"])), _left(what)], cls=cls.strip()))
        out.append(page.table(lines, sep="\n"))
    out.append("<p class='note'>Tables: <a href='fleet.csv'>fleet.csv</a>, <a href='fleet.parquet'>fleet.parquet</a> "
               "(one row per log, sensor, axis and term).</p>")
    return page.document("gyrolab fleet", out, style="fleet", sep="\n")
