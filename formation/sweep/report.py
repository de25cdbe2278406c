"""``sweep.html``: success rate and distributions per parameter value, and the worst runs with their replay
commands. Written at the end of a sweep and by ``formation report DIR`` on a sweep directory."""

from __future__ import annotations

import html
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

SWEEP_HTML = "sweep.html"
DISTRIBUTIONS = (("max_bound_ratio", "max bound ratio"), ("min_pair_distance_m", "min pair distance [m]"),
                 ("completion_s", "completion time [s]"))
WORST = 10


def _completion(row: dict[str, Any]) -> float:
    wps = row.get("waypoints_reached_s")
    try:
        vals = json.loads(wps) if isinstance(wps, str) else wps
    except ValueError:
        return math.nan
    if not vals or vals[-1] is None:
        return math.nan
    return float(vals[-1])


def _num(x: Any) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return math.nan
    return v


def write_sweep_report(out: Path) -> Path:
    """Draw the PNGs and write DIR/sweep.html; returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from formation.sweep.engine import SWEEP_JSON, read_rows

    manifest = json.loads((out / SWEEP_JSON).read_text())
    rows = read_rows(out)
    for r in rows:
        r["completion_s"] = _completion(r)
    keys = [k for k, _ in manifest["sets"]]
    figs: list[str] = []
    parts = [f"<h1>Sweep of {html.escape(manifest['config_path'])}</h1>",
             f"<p>{len(rows)} of {manifest['runs']} runs, mode {manifest['mode']}, seeds {manifest['seeds']}, "
             f"config {manifest['config_hash']}; perturbations: "
             f"{html.escape(', '.join(manifest['perturb']) or 'none')}</p>"]
    ok = [r for r in rows if r.get("status") == "ok"]
    outcomes: dict[str, int] = {}
    for r in rows:
        outcomes[str(r.get("outcome"))] = outcomes.get(str(r.get("outcome")), 0) + 1
    parts.append("<p>outcomes: " + ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items())) + "</p>")
    for key in keys or [None]:
        col = f"set.{key}" if key else None
        values = sorted({r.get(col) for r in rows}, key=lambda v: (str(type(v)), v)) if col else [None]
        label = key or "all runs"
        rate = []
        for v in values:
            sel = [r for r in rows if col is None or r.get(col) == v]
            rate.append(sum(bool(r.get("success")) for r in sel) / len(sel) if sel else math.nan)
        fig, axes = plt.subplots(1, 1 + len(DISTRIBUTIONS), figsize=(4.2 * (1 + len(DISTRIBUTIONS)), 3.6))
        xs = np.arange(len(values))
        numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
        ticks = [f"{v:g}" if numeric else str(v) for v in values]
        axes[0].plot(xs, [100 * x for x in rate], "o-")
        axes[0].set_ylim(-5, 105)
        axes[0].set_ylabel("success rate [%]")
        axes[0].set_title(f"success rate vs {label}")
        for ax, (name, title) in zip(axes[1:], DISTRIBUTIONS, strict=True):
            data = []
            for v in values:
                vals = [_num(r.get(name)) for r in ok if col is None or r.get(col) == v]
                data.append([x for x in vals if math.isfinite(x)] or [math.nan])
            ax.boxplot(data, positions=xs, widths=0.6)
            ax.set_title(title)
        for ax in axes:
            ax.set_xticks(xs, ticks, rotation=45 if len(values) > 5 else 0)
            ax.set_xlabel(label)
            ax.grid(alpha=0.3)
        fig.tight_layout()
        name = f"sweep_{(key or 'all').replace('.', '_')}.png"
        fig.savefig(out / name, dpi=90)
        plt.close(fig)
        figs.append(name)
        parts.append(f"<h2>{html.escape(label)}</h2><img src='{name}' style='max-width:100%'>")
        parts.append("<table border=1 cellpadding=3><tr><th>value</th><th>runs</th><th>success rate</th></tr>"
                     + "".join(f"<tr><td>{html.escape(t)}</td><td>{sum(col is None or r.get(col) == v for r in rows)}"
                               f"</td><td>{100 * x:.0f} %</td></tr>"
                               for t, v, x in zip(ticks, values, rate, strict=True))
                     + "</table>")

    def badness(r: dict[str, Any]) -> tuple:
        order = {"failed": 0, "contact": 1, "aborted_safely": 2, "incomplete": 3}.get(str(r.get("outcome")), 4)
        ratio = _num(r.get("max_bound_ratio"))
        return (order, -(ratio if math.isfinite(ratio) else 0.0))

    worst = sorted(rows, key=badness)[:WORST]
    parts.append("<h2>Worst runs</h2><table border=1 cellpadding=3><tr><th>run</th><th>outcome</th>"
                 "<th>max bound ratio</th><th>min pair [m]</th><th>parameters</th><th>replay</th></tr>")
    for r in worst:
        params = ", ".join(f"{k[2:] if k.startswith('p.') else k[4:]}={r[k]:.3g}" if isinstance(r[k], float)
                           else f"{k[4:] if k.startswith('set.') else k[2:]}={r[k]}"
                           for k in r if k.startswith(("set.", "p.")) and "offsets" not in k)
        err = f"<br><small>{html.escape(str(r.get('error'))[:300])}</small>" if r.get("error") else ""
        parts.append(f"<tr><td>{r['run_id']}</td><td>{html.escape(str(r.get('outcome')))}{err}</td>"
                     f"<td>{_num(r.get('max_bound_ratio')):.3f}</td><td>{_num(r.get('min_pair_distance_m')):.2f}</td>"
                     f"<td>{html.escape(params)}</td>"
                     f"<td><code>formation sweep --replay {html.escape(str(out))} {r['run_id']}</code></td></tr>")
    parts.append("</table>")
    path = out / SWEEP_HTML
    path.write_text("<!doctype html><meta charset='utf-8'><title>sweep</title>"
                    "<body style='font-family:sans-serif'>" + "\n".join(parts) + "</body>")
    return path
