"""``batch summary``: one row per complete (dive, settings) result with its settings and every
metric of its ``metrics.json`` (nested keys flattened with ``.``, lists indexed ``.0``, ``.1``,
...), written as CSV or Parquet, and a page of sweep plots (each swept setting against the key
metrics, per site; plotly)."""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from seaspline.batch.tasks import is_complete, read_task
from seaspline.errors import BatchError
from seaspline.io.atomic import atomic_open, atomic_path

Row = dict[str, Any]
#: Columns first in every table, in this order.
ID_COLUMNS = ("dive", "site", "settings", "kind", "task_seconds", "result")
#: Metrics plotted against each swept setting (those the results have).
PLOT_METRICS = (
    "smoothness.spline.p95_change_5s_deg",
    "prediction.spline.rms_m",
    "truth.perpendicularity_deg.within_2m.spline.median",
    "truth.map_rms_height_error_m",
    "filter.nis_mean",
)
SETTING_PREFIX = "set."


def flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dicts and lists as one level: ``{"a": {"b": [1, 2]}}`` -> ``{"a.b.0": 1, "a.b.1": 2}``."""
    out: dict[str, Any] = {}
    if isinstance(data, dict):
        for k, v in data.items():
            out.update(flatten(v, f"{prefix}{k}."))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            out.update(flatten(v, f"{prefix}{i}."))
    else:
        out[prefix[:-1]] = data
    return out


def _value(text: str) -> float | str:
    try:
        return float(text)
    except ValueError:
        return text


def complete_results(results: Path) -> Iterator[Path]:
    """Every complete task result under a batch folder (``DIVE/SETTINGS`` with task.json),
    sorted; hidden folders (unfinished writes) are skipped."""
    if not results.is_dir():
        raise BatchError(f"{results}: no such batch folder")
    for dive in sorted(p for p in results.iterdir() if p.is_dir() and not p.name.startswith((".", "_"))):
        for res in sorted(p for p in dive.iterdir() if p.is_dir() and not p.name.startswith(".")):
            if is_complete(res):
                yield res


def settings_order(items: list[str]) -> tuple[tuple[str, int, float, str], ...]:
    """A sort key for a task's ``NAME=VALUE`` settings: by name, then numbers by value (9
    before 16) ahead of text."""
    key = []
    for item in items:
        name, _, text = str(item).partition("=")
        value = _value(text)
        key.append((name, 0, value, "") if isinstance(value, float) else (name, 1, 0.0, text))
    return tuple(key)


def collect_rows(results: Path) -> list[Row]:
    """One row per complete result, by dive and then :func:`settings_order`:
    :data:`ID_COLUMNS`, each setting as ``set.NAME`` (a float when it reads as one), then the
    flattened metrics."""
    import json

    rows: list[Row] = []
    order: list[tuple[str, tuple[tuple[str, int, float, str], ...]]] = []
    for res in complete_results(results):
        task = read_task(res)
        order.append((str(task["dive"]), settings_order(task["settings"])))
        row: Row = {
            "dive": task["dive"],
            "site": task["site"],
            "settings": res.name,
            "kind": task["kind"],
            "task_seconds": task["seconds"],
            "result": str(res.relative_to(results)),
        }
        for item in task["settings"]:
            name, _, text = str(item).partition("=")
            row[SETTING_PREFIX + name] = _value(text)
        row.update(flatten(json.loads((res / "metrics.json").read_text(encoding="utf-8"))))
        rows.append(row)
    if not rows:
        raise BatchError(f"{results}: no complete results (run `seaspline batch run` first)")
    return [row for _, row in sorted(zip(order, rows, strict=True), key=lambda pair: pair[0])]


def columns(rows: list[Row]) -> list[str]:
    """The table's columns: the id columns, the settings, then every metric in first-seen order."""
    seen: dict[str, None] = {}
    for row in rows:
        seen.update(dict.fromkeys(row))
    rest = [c for c in seen if c not in ID_COLUMNS]
    return [
        *ID_COLUMNS,
        *(c for c in rest if c.startswith(SETTING_PREFIX)),
        *(c for c in rest if not c.startswith(SETTING_PREFIX)),
    ]


def write_csv(rows: list[Row], out: Path) -> None:
    """The table as CSV (empty cell for a metric a result lacks or null)."""
    cols = columns(rows)
    with atomic_open(out) as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(cols)
        for row in rows:
            w.writerow(["" if row.get(c) is None else row[c] for c in cols])


def write_parquet(rows: list[Row], out: Path) -> None:
    """The table as Parquet (pyarrow; a column of mixed numbers and text is stored as text)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    data: dict[str, list[Any]] = {}
    for c in columns(rows):
        values = [row.get(c) for row in rows]
        kinds = {type(v) for v in values if v is not None}
        if kinds <= {int, float, bool} and kinds - {bool}:
            data[c] = [None if v is None else float(v) for v in values]
        elif kinds and kinds != {bool}:
            data[c] = [None if v is None else str(v) for v in values]
        else:
            data[c] = values
    with atomic_path(out, suffix=".parquet") as tmp:
        pq.write_table(pa.table(data), tmp)


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def write_page(rows: list[Row], out: Path) -> int:
    """The sweep plots as one self-contained HTML page: per site, each swept setting with more
    than one numeric value against each metric of :data:`PLOT_METRICS`, one marker series per
    dive and the median over dives. Returns the number of plots."""
    import plotly.graph_objects as go
    from plotly.io import to_html

    parts: list[str] = []
    n_plots = 0
    for site in sorted({str(r["site"]) for r in rows}):
        at = [r for r in rows if str(r["site"]) == site]
        parts.append(f"<h2>{site}: {len({r['dive'] for r in at})} dives, {len(at)} results</h2>")
        settings = sorted({c for r in at for c in r if c.startswith(SETTING_PREFIX)})
        for setting in settings:
            xs = sorted({r[setting] for r in at if _finite(r.get(setting))})
            if len(xs) < 2:
                continue
            for metric in (m for m in PLOT_METRICS if any(_finite(r.get(m)) for r in at)):
                fig = go.Figure()
                for dive in sorted({str(r["dive"]) for r in at}):
                    pts = sorted(
                        (r[setting], r[metric])
                        for r in at
                        if r["dive"] == dive and _finite(r.get(setting)) and _finite(r.get(metric))
                    )
                    fig.add_trace(
                        go.Scatter(
                            x=[p[0] for p in pts],
                            y=[p[1] for p in pts],
                            mode="markers",
                            name=dive,
                            opacity=0.6,
                        )
                    )
                med = []
                for x in xs:
                    ys = sorted(r[metric] for r in at if r.get(setting) == x and _finite(r.get(metric)))
                    if ys:
                        med.append(
                            (
                                x,
                                ys[len(ys) // 2]
                                if len(ys) % 2
                                else 0.5 * (ys[len(ys) // 2 - 1] + ys[len(ys) // 2]),
                            )
                        )
                fig.add_trace(
                    go.Scatter(
                        x=[m[0] for m in med],
                        y=[m[1] for m in med],
                        mode="lines+markers",
                        name="median",
                        line={"width": 3},
                    )
                )
                name = setting[len(SETTING_PREFIX) :]
                fig.update_layout(
                    title=f"{site}: {metric} vs {name}", xaxis_title=name, yaxis_title=metric, height=420
                )
                parts.append(to_html(fig, full_html=False, include_plotlyjs=(n_plots == 0)))
                n_plots += 1
    if n_plots == 0:
        parts.append("<p>No setting was swept over two or more values: nothing to plot.</p>")
    html = (
        "<!doctype html><html><head><meta charset='utf-8'><title>seaspline batch summary</title></head>"
        f"<body><h1>seaspline batch summary</h1><p>{len(rows)} results</p>{''.join(parts)}</body></html>\n"
    )
    with atomic_open(out) as f:
        f.write(html)
    return n_plots


def write_summary(results: Path, out: Path) -> list[str]:
    """Write the table ``out`` (.csv or .parquet) and the page ``out`` + ``.html``
    (``sweep1.csv.html``: a .csv and a .parquet table each have their own); returns summary
    lines."""
    suffix = out.suffix.lower()
    if suffix not in (".csv", ".parquet"):
        raise BatchError(f"--out must end in .csv or .parquet, got {os.fspath(out)!r}")
    rows = collect_rows(results)
    if suffix == ".csv":
        write_csv(rows, out)
    else:
        write_parquet(rows, out)
    page = out.with_name(out.name + ".html")
    n = write_page(rows, page)
    return [f"{out}: {len(rows)} rows x {len(columns(rows))} columns", f"{page}: {n} sweep plots"]
