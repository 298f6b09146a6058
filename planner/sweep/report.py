"""``sweep.html``: the sweep's rows on one self-contained page.

A scatter of winches against the worst Hausdorff distance (an inline SVG: validated plans
filled, the others hollow, the threshold as a dashed line when all tasks share one; each
point's tooltip names its task) and a table of every row, sortable by clicking a column
header (a few lines of inline JavaScript), each task linking to its plan's ``report.html``.
No other file and no network are needed.
"""
from __future__ import annotations

import html
import json

__all__ = ["sweep_html"]

_CSS = """
body{font-family:system-ui,sans-serif;margin:1.5em;color:#222}
table{border-collapse:collapse;font-size:13px}
th,td{border:1px solid #ccc;padding:3px 6px;text-align:right;white-space:nowrap}
td.l,th.l{text-align:left}
th{background:#eee;cursor:pointer;user-select:none}
th.asc::after{content:" \\25B2"}th.desc::after{content:" \\25BC"}
tr.failed td{background:#fde8e8}tr.pending td,tr.running td{color:#888}
td.err{white-space:normal;max-width:40em;text-align:left;font-family:monospace;font-size:12px}
"""

_JS = """
document.querySelectorAll('table.sortable th').forEach(function(th, col){
  th.addEventListener('click', function(){
    var table = th.closest('table'), body = table.tBodies[0];
    var asc = !th.classList.contains('asc');
    table.querySelectorAll('th').forEach(function(h){h.classList.remove('asc','desc');});
    th.classList.add(asc ? 'asc' : 'desc');
    var rows = Array.prototype.slice.call(body.rows);
    function key(r){var c = r.cells[col]; var v = c.getAttribute('data-v');
      if (v === null) v = c.textContent; var n = parseFloat(v);
      return (v !== '' && !isNaN(n) && isFinite(v)) ? [0, n] : [v === '' ? 2 : 1, v];}
    rows.sort(function(a, b){var x = key(a), y = key(b);
      if (x[0] !== y[0]) return x[0] - y[0];
      var c = x[1] < y[1] ? -1 : x[1] > y[1] ? 1 : 0; return asc ? c : -c;});
    rows.forEach(function(r){body.appendChild(r);});
  });
});
"""


def _fmt(v, digits=3) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def _label(row: dict, keys: list[str]) -> str:
    opts = json.loads(row["options"])
    parts = [row["pattern"].rsplit("/", 1)[-1]] + [f"{k}={opts[k]}" for k in keys if k in opts]
    return " ".join(parts)


def _threshold(rows: list[dict]) -> float | None:
    """The shared ``--threshold`` of the rows (fraction), or None when they differ."""
    values = {json.loads(r["options"]).get("threshold", 5.0) for r in rows}
    return float(values.pop()) / 100.0 if len(values) == 1 else None


def _scatter(rows: list[dict], keys: list[str]) -> str:
    pts = [r for r in rows if r["status"] == "done" and r["hausdorff_rel_max"] is not None]
    if not pts:
        return "<p>No finished plan to plot yet.</p>"
    W, H, L, R, T, B = 640, 360, 60, 20, 20, 45
    xs = [int(r["winches"] or 0) for r in pts]
    ys = [100.0 * r["hausdorff_rel_max"] for r in pts]
    thr = _threshold(rows)
    x0, x1 = min(xs) - 0.5, max(xs) + 0.5
    y1 = max(ys + ([100 * thr] if thr else [])) * 1.1 or 1.0

    def sx(x):
        return L + (x - x0) / (x1 - x0) * (W - L - R)

    def sy(y):
        return H - B - y / y1 * (H - T - B)

    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" '
           f'viewBox="0 0 {W} {H}" font-size="12">',
           f'<rect x="{L}" y="{T}" width="{W - L - R}" height="{H - T - B}" fill="none" '
           'stroke="#999"/>']
    for w in range(min(xs), max(xs) + 1):
        out.append(f'<text x="{sx(w):.1f}" y="{H - B + 16}" text-anchor="middle">{w}</text>')
    for k in range(6):
        y = y1 * k / 5
        out.append(f'<text x="{L - 6}" y="{sy(y) + 4:.1f}" text-anchor="end">{y:.2g}</text>'
                   f'<line x1="{L}" x2="{L + 4}" y1="{sy(y):.1f}" y2="{sy(y):.1f}" stroke="#999"/>')
    out.append(f'<text x="{(W + L - R) / 2}" y="{H - 8}" text-anchor="middle">winches</text>')
    out.append(f'<text x="14" y="{(H - B + T) / 2}" text-anchor="middle" '
               f'transform="rotate(-90 14 {(H - B + T) / 2})">worst Hausdorff, % of the sheet '
               'diagonal</text>')
    if thr:
        out.append(f'<line x1="{L}" x2="{W - R}" y1="{sy(100 * thr):.1f}" y2="{sy(100 * thr):.1f}" '
                   'stroke="#d62728" stroke-dasharray="5,4"/>'
                   f'<text x="{W - R - 4}" y="{sy(100 * thr) - 4:.1f}" text-anchor="end" '
                   f'fill="#d62728">threshold {100 * thr:g}%</text>')
    seen = {}
    for r, x, y in zip(pts, xs, ys):
        n = seen.get(x, 0)
        seen[x] = n + 1
        jitter = ((n * 0.618) % 1.0 - 0.5) * 0.5 * (W - L - R) / (x1 - x0)
        fill = "#1f77b4" if r["validated"] else "white"
        tip = html.escape(f"{_label(r, keys)}: {y:.2f}%, {x} winches, {r['strings']} strings"
                          + ("" if r["validated"] else " (not validated)"))
        out.append(f'<circle cx="{sx(x) + jitter:.1f}" cy="{sy(y):.1f}" r="5" fill="{fill}" '
                   f'stroke="#1f77b4" stroke-width="1.5"><title>{tip}</title></circle>')
    out.append("</svg>")
    return "\n".join(out)


def sweep_html(rows: list[dict], title: str = "stringfold sweep", meta: dict | None = None) -> str:
    """The page of a sweep's rows (:meth:`.SweepStore.rows`).

    Parameters
    ----------
    rows : list of dict
        Rows of ``sweep.sqlite``.
    title : str
    meta : dict, optional
        The store's ``meta`` (the spec's path is shown).

    Returns
    -------
    str
        The HTML.
    """
    keys = []
    for r in rows:
        for k in json.loads(r["options"]):
            if k not in keys:
                keys.append(k)
    varying = [k for k in keys if len({json.dumps(json.loads(r["options"]).get(k)) for r in rows}) > 1]
    counts = {s: sum(r["status"] == s for r in rows) for s in ("done", "failed", "pending", "running")}
    valid = sum(bool(r["validated"]) for r in rows if r["status"] == "done")
    head = ["#", "pattern"] + keys + ["status", "validated", "Hausdorff %", "strings",
                                      "threads", "winches", "faces", "chosen omega", "seconds",
                                      "worker", "finished", "error"]
    left = {"pattern", "status", "worker", "finished", "error", *keys}
    th = "".join(f'<th class="{"l" if h in left else ""}">{html.escape(h)}</th>' for h in head)
    body = []
    for i, r in enumerate(rows, 1):
        opts = json.loads(r["options"])
        folder = html.escape(r["folder"])
        name = html.escape(r["pattern"].rsplit("/", 1)[-1])
        link = (f'<a href="{folder}/report.html" title="{html.escape(r["pattern"])}">{name}</a>'
                if r["status"] == "done" else f'<span title="{html.escape(r["pattern"])}">{name}</span>')
        h = r["hausdorff_rel_max"]
        secs = "" if r["seconds"] is None else f"{r['seconds']:.1f}"
        cells = [f'<td data-v="{i}">{i}</td>', f'<td class="l">{link}</td>']
        cells += [f'<td class="l">{html.escape(_fmt(opts.get(k)))}</td>' for k in keys]
        cells += [f'<td class="l">{r["status"]}</td>',
                  "<td>" + ("" if r["validated"] is None else "yes" if r["validated"] else "no") + "</td>",
                  f'<td data-v="{"" if h is None else h}">{"" if h is None else f"{100 * h:.2f}"}</td>',
                  f'<td>{_fmt(r["strings"])}</td>', f'<td>{_fmt(r["threads"])}</td>',
                  f'<td>{_fmt(r["winches"])}</td>', f'<td>{_fmt(r["faces"])}</td>',
                  f'<td>{_fmt(r["chosen_omega"], 4)}</td>',
                  f"<td>{secs}</td>",
                  f'<td class="l">{html.escape(r["worker"] or "")}</td>',
                  f'<td class="l">{html.escape(r["finished"] or "")}</td>',
                  f'<td class="err">{html.escape(r["error"] or "")}</td>']
        body.append(f'<tr class="{r["status"]}">' + "".join(cells) + "</tr>")
    spec = html.escape((meta or {}).get("spec_path", ""))
    summary = (f"{len(rows)} tasks: {counts['done']} done ({valid} validated), "
               f"{counts['failed']} failed, {counts['pending'] + counts['running']} not run")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>{_CSS}</style></head><body>
<h1>{html.escape(title)}</h1>
<p>{summary}{f'. Spec: <code>{spec}</code>' if spec else ''}.
{('Varying: ' + ', '.join(html.escape(k) for k in varying) + '.') if varying else ''}</p>
<h2>Winches against the worst Hausdorff distance</h2>
<p>Filled: validated; hollow: not validated. Lower left is better.</p>
{_scatter(rows, varying)}
<h2>Tasks</h2>
<p>Click a column header to sort. A pattern links to its plan's report.</p>
<table class="sortable"><thead><tr>{th}</tr></thead><tbody>
{chr(10).join(body)}
</tbody></table>
<script>{_JS}</script>
</body></html>
"""
