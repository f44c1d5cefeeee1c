"""``OUT/batch.csv`` and ``OUT/batch.html``: one row per job, and plots against the swept parameters.

Columns (batch.csv): ``job, status, exit_code, message, scan``, the job parameters (the run
options set anywhere in the batch, plus line width, step, feed, robot and post, with their
effective values), the measures (line width mean and deviations, step mean and deviations,
coverage, passes, contact points, feasible, cycle and grinding time, ``removal_*`` when the run
reports removal), the wall time of each stage (``time_<stage>_s``, ``time_total_s``), the CPU
seconds of the worker process during the job (``cpu_s``, all its threads) and the worker (host:pid).  status: ``ok``, ``failed`` (exit code and message of the run), ``killed`` (its
worker died twice) or ``skipped`` (complete from an earlier batch; its numbers are that run's).

batch.html is self-contained (plots embedded as PNG): counts, the failed jobs with their messages,
the plots, the table with links to each job's report.html.  Plots: for each swept parameter, the
measures of the successful jobs against it, one line per scan; without a sweep, one bar per job.
"""

from __future__ import annotations

import base64
import csv
import html as _html
import io
from pathlib import Path

from .jobs import JobSpec
from .worker import STAGES

MEASURES = ("line_width_mean_mm", "line_width_max_dev_mm", "line_width_mean_dev_mm", "step_mean_mm",
            "step_max_dev_mm", "step_max_dev_in_pass_mm", "coverage", "passes", "contact_points", "feasible",
            "cycle_time_s", "grinding_time_s")
PLOTTED = (("line_width_max_dev_mm", "line width max deviation [mm]"),
           ("step_max_dev_mm", "step max deviation [mm]"),
           ("coverage", "coverage (d_w/2 + 0.1 mm)"),
           ("cycle_time_s", "cycle time [s]"),
           ("time_total_s", "run wall time [s]"),
           ("passes", "passes"))


def rows_of(specs: list[JobSpec], summaries: dict[str, dict]) -> tuple[list[str], list[dict]]:
    """(columns, rows) of the batch table, jobs in job-list order."""
    params = []
    for s in specs:
        params += [k for k in s.params if k not in params]
    removal = sorted({k for s in summaries.values() for k in (s.get("metrics") or {}) if k.startswith("removal_")})
    stages = [st for st in STAGES if any(st in (s.get("stages") or {}) for s in summaries.values())]
    columns = (["job", "status", "exit_code", "message", "scan"] + params + list(MEASURES) + removal
               + [f"time_{st}_s" for st in stages] + ["time_total_s", "cpu_s", "worker"])
    rows = []
    for spec in specs:
        s = summaries.get(spec.id, {})
        m = s.get("metrics") or {}
        row = {"job": spec.id, "status": s.get("status", "not run"), "exit_code": s.get("exit_code"),
               "message": s.get("message", ""), "scan": spec.scan, **spec.params}
        if row.get("robot") is None and m.get("robot"):
            row["robot"] = m["robot"]
        row.update({k: m.get(k) for k in MEASURES if k != "coverage"})
        row["coverage"] = s.get("coverage")
        row.update({k: m.get(k) for k in removal})
        row.update({f"time_{st}_s": (s.get("stages") or {}).get(st) for st in stages})
        row["time_total_s"] = s.get("total_s")
        row["cpu_s"] = s.get("cpu_s")
        row["worker"] = s.get("worker", "")
        rows.append(row)
    return columns, rows


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def csv_text(columns: list[str], rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in columns])
    return buf.getvalue()


def _number(v):
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def _png(fig) -> str:
    from ..preview.report import png_bytes
    return base64.b64encode(png_bytes(fig, dpi=100)).decode("ascii")


def _figure(n_panels: int, width_in: float = 12.0):
    from ..preview.report import figure
    ncol = 3
    nrow = (n_panels + ncol - 1) // ncol
    fig = figure(width_in, 3.1 * nrow, dpi=100)
    axes = fig.subplots(nrow, ncol, squeeze=False).ravel()
    for ax in axes[n_panels:]:
        ax.set_visible(False)
    return fig, axes


def sweep_plot(key: str, rows: list[dict]) -> str | None:
    """PNG (base64) of the measures of the jobs that produced numbers against ``key``, one line
    per scan; None when fewer than two values of ``key`` have numbers."""
    good = [r for r in rows if r["status"] in ("ok", "skipped")]
    xs = [r.get(key) for r in good]
    if len({str(x) for x in xs}) < 2:
        return None
    numeric = all(_number(x) is not None for x in xs)
    cats = sorted({str(x) for x in xs})
    fig, axes = _figure(len(PLOTTED))
    scans = sorted({r["scan"] for r in good})
    for ax, (metric, label) in zip(axes, PLOTTED):
        for i, scan in enumerate(scans):
            pts = [(r.get(key), _number(r.get(metric))) for r in good if r["scan"] == scan]
            pts = [(float(x) if numeric else cats.index(str(x)), y) for x, y in pts if y is not None]
            pts.sort()
            if pts:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", color=f"C{i % 10}", ms=4, lw=1,
                        label=Path(scan).stem if len(scans) > 1 else None)
        if not numeric:
            ax.set_xticks(range(len(cats)), cats, fontsize=7, rotation=20)
        ax.set_xlabel(key, fontsize=8)
        ax.set_title(label, fontsize=9)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    if len(scans) > 1:
        axes[0].legend(fontsize=7)
    fig.suptitle(f"Measures against {key}", fontsize=10)
    fig.tight_layout()
    return _png(fig)


def jobs_plot(rows: list[dict]) -> str | None:
    """PNG (base64) with one bar per job that produced numbers (no swept parameter)."""
    good = [r for r in rows if r["status"] in ("ok", "skipped")]
    if not good:
        return None
    fig, axes = _figure(len(PLOTTED))
    names = [r["job"] for r in good]
    for ax, (metric, label) in zip(axes, PLOTTED):
        vals = [_number(r.get(metric)) for r in good]
        ax.bar(range(len(names)), [v if v is not None else 0.0 for v in vals], color="C0")
        ax.set_xticks(range(len(names)), names, fontsize=6, rotation=60, ha="right")
        ax.set_title(label, fontsize=9)
        ax.tick_params(labelsize=7)
    fig.tight_layout()
    return _png(fig)


def html_text(out: Path, columns: list[str], rows: list[dict], swept: tuple[str, ...], info: dict) -> str:
    """The batch page: counts, failures, plots, table."""
    counts = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    head = ", ".join(f"{n} {k}" for k, n in sorted(counts.items()))
    plots = [(f"against {k}", sweep_plot(k, rows)) for k in swept]
    if not any(p for _, p in plots):
        plots = [("per job", jobs_plot(rows))]
    figs = "".join(f'<figure><img src="data:image/png;base64,{p}" alt="measures {_html.escape(t)}">'
                   f"<figcaption>measures {_html.escape(t)}</figcaption></figure>" for t, p in plots if p)
    failed = [r for r in rows if r["status"] in ("failed", "killed")]
    fail_html = "".join(f"<li><b>{_html.escape(r['job'])}</b> (exit {r['exit_code']}): "
                        f"{_html.escape(str(r['message']))}</li>" for r in failed)

    def cell(r, c):
        text = _html.escape(_cell(r.get(c)))
        if c == "job" and (out / r["job"] / "report.html").is_file():
            return f'<td><a href="{_html.escape(r["job"])}/report.html">{text}</a></td>'
        return f"<td>{text}</td>"

    body = "".join(f'<tr class="{_html.escape(r["status"])}">' + "".join(cell(r, c) for c in columns) + "</tr>"
                   for r in rows)
    inf = "".join(f"<tr><th>{_html.escape(k)}</th><td>{_html.escape(str(v))}</td></tr>" for k, v in info.items())
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>helmetcam batch: {_html.escape(out.name)}</title>
<style>
body {{ font: 14px/1.4 sans-serif; margin: 1.5em; color: #222; }}
table {{ border-collapse: collapse; margin: 0.4em 0; font-size: 12px; }}
th, td {{ border: 1px solid #ccc; padding: 2px 6px; text-align: left; white-space: nowrap; }}
th {{ background: #f3f3f3; font-weight: normal; }}
tr.failed td, tr.killed td {{ background: #fde8e8; }}
tr.skipped td {{ color: #555; }}
img {{ max-width: 100%; height: auto; border: 1px solid #ddd; }}
.wide {{ overflow-x: auto; }}
</style></head><body>
<h1>helmetcam batch: {_html.escape(str(out))}</h1>
<p>{len(rows)} jobs: {_html.escape(head)}. The same rows: <a href="batch.csv">batch.csv</a>.</p>
<table>{inf}</table>
{f'<h2>Failed jobs</h2><ul>{fail_html}</ul>' if fail_html else ''}
<h2>Plots</h2>
{figs or '<p>no job produced numbers to plot</p>'}
<h2>Jobs</h2>
<div class="wide"><table><tr>{''.join(f'<th>{_html.escape(c)}</th>' for c in columns)}</tr>{body}</table></div>
</body></html>
"""


def write_tables(out: Path, specs: list[JobSpec], summaries: dict[str, dict], info: dict) -> tuple[Path, Path]:
    """Write OUT/batch.csv and OUT/batch.html (atomically); returns their paths."""
    from ..io import atomic_write_text
    columns, rows = rows_of(specs, summaries)
    swept = specs[0].swept if specs else ()
    varying = [k for k in columns[5:columns.index(MEASURES[0])]
               if k not in swept and len({_cell(r.get(k)) for r in rows}) > 1]
    atomic_write_text(out / "batch.csv", csv_text(columns, rows))
    atomic_write_text(out / "batch.html", html_text(out, columns, rows, tuple(swept) + tuple(varying), info))
    return out / "batch.csv", out / "batch.html"

