"""Figures of traces and of sweeps, written as PNG files (matplotlib, Agg).

Index: `plot_signals`, `Summary`, `read_summary`, `summary_units`, `field_unit`, `plot_summary`,
`plot_map`, `summary_metrics`, `plot_sweep`, `resolve_column`, `split_pair`, `UNSTABLE`, `STABLE`, `STATUS_MARKERS`.

Traces (`cosim trace plot`): `plot_signals` draws signals of one or more traces against
simulated time, one panel per signal or all in one (``overlay``), and XY panels of one
signal against another (``xy``). Signals are named as `cosim.metrics.signal_channel` says,
plus an element of a vector field, ``dev.p[2]`` (1-based, as in the FMU's variable names);
units come from the channels' JSON schemas and are in every axis and legend label.

Sweeps (`cosim plot`, `cosim sweep --plot`): `read_summary` reads a sweep's summary.csv or
summary.parquet (`cosim.sweep.write_summary_csv`), `plot_summary` draws metrics against a
varied field, one line per value of a second field (``hue``) and of any other varied field,
each run's marker saying its status and the stability boundary (between the last stable and
the first unstable value, per line) drawn; `plot_map` colours a metric over two varied
fields; `plot_sweep` is `plot_summary` with the defaults of `cosim sweep --plot`. Units of the columns (`summary_units`) come from the summary's own ``<signal> unit``
columns, the scenario's metrics as judged on one of its traces, and for the varied fields
the scenario schema, the link model, the controllers' parameter tables and the FMUs'
variables (`field_unit`).

No axis uses matplotlib's offset notation (a time axis from 0.5 s to 0.5005 s reads
0.5000 .. 0.5005, not "+0.5"). Every function checks its input before it draws, raises
`CosimError` for what the user gave (a signal or column that is not there: the message
lists those that are) and returns the saved `matplotlib.figure.Figure`, whose Axes hold
exactly the data drawn, for a caller that adds to it or a test that reads it back.
"""

from __future__ import annotations

import csv
import difflib
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from .errors import CosimError

#: Statuses whose runs count as unstable for the stability boundary
UNSTABLE = ("unstable", "diverged")
#: Statuses whose runs count as stable (a `late` run's loop was stable; its timing was not)
STABLE = ("complete", "late")
#: The marker of each run status (`cosim.errors.STATUSES`) in `plot_summary` and `plot_map`
STATUS_MARKERS = {"complete": "o", "late": "s", "unstable": "^", "diverged": "X", "interrupted": "v",
                  "incomplete": "P", "unfinished": "d"}

_ELEMENT = re.compile(r"^(?P<name>.+)\[(?P<index>\d+)\]$")


def _pyplot():
    """matplotlib.pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _no_offset(ax) -> None:
    """No offset notation on either axis of `ax` (where the axis has a scalar formatter)."""
    for axis in (ax.xaxis, ax.yaxis):
        fmt = axis.get_major_formatter()
        if hasattr(fmt, "set_useOffset"):
            fmt.set_useOffset(False)


def _save(fig, out: str | Path) -> None:
    """Offset notation off on every axis, then write the PNG (100 dpi, tight) and close the figure."""
    import matplotlib.pyplot as plt

    for ax in fig.axes:
        _no_offset(ax)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100, bbox_inches="tight")
    plt.close(fig)


def _label(name: str, unit: str) -> str:
    """``mass.x [m]``; a dimensionless quantity ``[-]``, an unknown unit nothing."""
    return f"{name} [{unit}]" if unit else name


# ---------------------------------------------------------------------------
# traces


@dataclass
class _Series:
    """One signal of one trace as drawn: times (s), values ((N,) or (N, n)), unit(s) and names."""

    signal: str
    topic: str
    field: str
    t: np.ndarray
    y: np.ndarray
    units: list[str]          # one per column of y (one for a scalar)

    @property
    def columns(self) -> list[tuple[str, np.ndarray, str]]:
        """(name, values, unit) of each line: a vector field one per element, ``p[1]``.."""
        if self.y.ndim == 1:
            return [(self.signal, self.y, self.units[0])]
        return [(f"{self.signal}[{i + 1}]", self.y[:, i], self.units[i]) for i in range(self.y.shape[1])]


def _element_units(text: str, size: int) -> list[str]:
    """Per-element units of a field from its schema text: ``m`` for all, ``m, m, rad`` one each.

    A field whose elements have different units and whose schema lists only the distinct
    ones (``m, rad`` for five joints) gives every element that text.
    """
    parts = [p.strip() for p in text.split(",")] if text else [""]
    if len(parts) == size:
        return parts
    return [parts[0]] * size if len(parts) == 1 else [text] * size


def _read_signal(info, signal: str, start_ns: int | None, end_ns: int | None) -> _Series:
    """The `_Series` of ``instance.field``, ``instance.field[i]`` or ``/topic.field[i]`` in a trace.

    Raises
    ------
    CosimError
        No such channel, field or element; the message lists what the trace has.
    """
    from .metrics import read_series, signal_channel

    m = _ELEMENT.match(signal)
    base, element = (m["name"], int(m["index"])) if m else (signal, None)
    topic, field_ = signal_channel(info, base)
    t, y = read_series(info.path, topic, field_, start_ns=start_ns, end_ns=end_ns)
    size = y.shape[1] if y.ndim == 2 else 1
    units = _element_units(info.channels[topic].units.get(field_, ""), size)
    if element is not None:
        if not 1 <= element <= size or y.ndim != 2:
            have = f"{base}[1]..{base}[{size}]" if y.ndim == 2 else f"{base} (a scalar)"
            raise CosimError(f"signal {signal!r}: {topic}.{field_} has {size} element{'s' * (size > 1)} "
                             "(1-based)", where=info.path, fix=f"give one of {have}")
        y, units = y[:, element - 1], [units[element - 1]]
    return _Series(signal, topic, field_, t, y, units)


def _trace_title(infos) -> str:
    """The traces a figure shows: file name, scenario, status and overrides, one line each (at most 110 characters)."""
    import json

    lines = []
    for info in infos:
        meta = info.metadata.get("cosim", {})
        text = Path(info.path).name
        scen = meta.get("scenario_file")
        text += f": {Path(scen).stem}" if scen else ""
        text += f" ({info.status})"
        try:
            overrides = json.loads(meta.get("overrides", "[]"))
        except ValueError:
            overrides = []
        if overrides:
            shown = ", ".join(overrides[:3]) + (f" and {len(overrides) - 3} more" if len(overrides) > 3 else "")
            text += f", --set {shown}"
        lines.append(text if len(text) <= 110 else text[:107] + "...")
    if len(lines) > 6:
        lines = lines[:5] + [f"and {len(lines) - 5} more traces"]
    return "\n".join(lines)


def plot_signals(paths: Sequence[str | Path], signals: Sequence[str] = (), *, out: str | Path,
                 start_s: float | None = None, end_s: float | None = None,
                 labels: Sequence[str] | None = None, focus: Sequence[bool] | None = None,
                 overlay: bool = False, xy: Sequence[tuple[str, str]] = (), title: str | None = None):
    """Plot signals of every trace in ``paths`` against time (and against each other) to a PNG.

    Parameters
    ----------
    paths : sequence of path
        MCAP traces (finished or not).
    signals : sequence of str
        ``instance.field``, ``instance.field[i]`` (an element of a vector, 1-based) or
        ``/topic.field``; a whole vector field draws one line per element, ``field[1]``..
    out : path
        The PNG to write.
    start_s, end_s : float, optional
        Simulated time window, s (the whole trace by default).
    labels : sequence of str, optional
        One legend label per trace (default: the file names' stems, when there are several).
    focus : sequence of bool, optional
        One per trace: the traces whose values set each time panel's y range. The others
        are drawn dashed and may leave the panel, so that a diverged run does not flatten
        the runs being compared. Default: the traces whose status is not ``diverged`` (all,
        if every trace diverged).
    overlay : bool
        All ``signals`` in one time panel (legend entries ``signal [unit]``) instead of one
        panel each.
    xy : sequence of (str, str)
        Pairs ``(a, b)`` of scalar signals (or elements): one panel each with b against a
        (at the times both are recorded), one line per trace, equal axis scales when a and
        b have the same unit. Drawn below the time panels.
    title : str, optional
        The figure's title (default: every trace's file name, scenario, status and ``--set``
        overrides, from its metadata).

    Returns
    -------
    matplotlib.figure.Figure
        The figure (already saved): its Axes' lines hold the traces' values as read
        (`cosim.metrics.read_series`), one Line2D per trace and element.

    Raises
    ------
    CosimError
        A trace is missing, a signal (or element) is not in a trace, the window is empty
        or holds no sample of any trace, or nothing is asked for. Checked before anything
        is drawn.
    """
    from .trace import trace_info

    if not signals and not xy:
        raise CosimError("nothing to plot", fix="give at least one --signal INSTANCE.FIELD (e.g. --signal mass.x) "
                                                "or --xy A,B")
    infos = [trace_info(p) for p in paths]
    if labels is None:
        labels = [Path(info.path).stem for info in infos] if len(infos) > 1 else [None]
    elif len(labels) != len(infos):
        raise ValueError(f"{len(labels)} labels for {len(infos)} traces")
    if focus is None:
        focus = [info.status != "diverged" for info in infos]
        focus = focus if any(focus) else [True] * len(infos)
    focus = list(focus)
    if len(focus) != len(infos):
        raise ValueError(f"{len(focus)} focus flags for {len(infos)} traces")
    if start_s is not None and end_s is not None and end_s <= start_s:
        raise CosimError(f"the window --from {start_s:g} --to {end_s:g} s is empty",
                         fix="give --to later than --from (seconds of simulated time)")
    start_ns = None if start_s is None else round(start_s * 1e9)
    end_ns = None if end_s is None else round(end_s * 1e9)
    if start_ns is not None or end_ns is not None:
        spans = [(i.start_ns, i.end_ns) for i in infos if i.start_ns is not None]
        lo, hi = start_ns if start_ns is not None else -1, end_ns if end_ns is not None else 2 ** 63
        if not any(a <= hi and b >= lo for a, b in spans):
            have = ", ".join(f"{Path(i.path).name} {i.start_ns / 1e9:g} .. {i.end_ns / 1e9:g} s"
                             for i in infos if i.start_ns is not None) or "no samples"
            window = f"{'' if start_s is None else f'{start_s:g}'} .. {'' if end_s is None else f'{end_s:g}'} s"
            raise CosimError(f"no trace has samples in the window {window}", fix=f"the traces span {have}")
    # everything read (and so checked) before anything is drawn
    series = [[_read_signal(info, sig, start_ns, end_ns) for sig in signals] for info in infos]
    for j, sig in enumerate(signals):
        if not any(per_trace[j].t.size for per_trace in series):
            raise CosimError(f"signal {sig!r} has no sample in the window" if start_ns is not None or end_ns is not None
                             else f"signal {sig!r} has no sample", where=", ".join(i.path for i in infos),
                             fix="widen --from/--to (samples are at the steps of run.step x record.every)"
                             if start_ns is not None or end_ns is not None else
                             "the run stopped before recording it (cosim trace info shows the status)")
    pairs = []
    for info in infos:
        row = []
        for a, b in xy:
            sa, sb = (_read_signal(info, s, start_ns, end_ns) for s in (a, b))
            for s in (sa, sb):
                if s.y.ndim != 1:
                    raise CosimError(f"--xy {a},{b}: {s.signal} is a vector of {s.y.shape[1]} elements",
                                     where=info.path, fix=f"give one element, e.g. {s.signal}[1]")
            row.append((sa, sb))
        pairs.append(row)

    plt = _pyplot()
    n_time = (1 if overlay else len(signals)) if signals else 0
    n_panels = n_time + len(xy)
    fig, axes = plt.subplots(n_panels, 1, squeeze=False,
                             figsize=(8.0, 1.0 + 2.6 * n_time + 4.0 * len(xy)))
    axes = [row[0] for row in axes]
    for ax in axes[1:n_time]:
        ax.sharex(axes[0])
    for row in range(n_time):
        ax = axes[row]
        lo, hi = np.inf, -np.inf
        shown = range(len(signals)) if overlay else [row]
        units: list[str] = []
        for per_trace, label, focused in zip(series, labels, focus):
            for j in shown:
                s = per_trace[j]
                style = "-" if focused else "--"
                if focused and s.y.size:
                    finite = s.y[np.isfinite(s.y)]
                    if finite.size:
                        lo, hi = min(lo, float(finite.min())), max(hi, float(finite.max()))
                mixed = len(set(s.units)) > 1       # elements of different units: each says its own
                for name, values, unit in s.columns:
                    units.append(unit)
                    text = _label(name, unit) if overlay or mixed else (name if s.y.ndim == 2 else "")
                    legend = " ".join(p for p in (label, text) if p) or None
                    ax.plot(s.t, values, style, label=legend)
        if not all(focus) and lo <= hi:
            pad = 0.05 * (hi - lo) or 0.05 * abs(hi) or 1e-12
            ax.set_ylim(lo - pad, hi + pad)
        distinct = list(dict.fromkeys(u for u in units if u))
        if overlay:
            ax.set_ylabel(_label("value", ", ".join(distinct)))
        else:
            ax.set_ylabel(_label(signals[row], ", ".join(distinct)))
        ax.set_xlabel("simulated time [s]")
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[1]:
            ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    for k, (a, b) in enumerate(xy):
        ax = axes[n_time + k]
        for row, label in zip(pairs, labels):
            sa, sb = row[k]
            common, ia, ib = np.intersect1d(np.round(sa.t * 1e9).astype(np.int64),
                                            np.round(sb.t * 1e9).astype(np.int64), return_indices=True)
            ax.plot(sa.y[ia], sb.y[ib], label=label)
        sa, sb = pairs[0][k]
        ax.set_xlabel(_label(a, sa.units[0]))
        ax.set_ylabel(_label(b, sb.units[0]))
        if sa.units[0] and sa.units[0] == sb.units[0]:
            ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[1]:
            ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.suptitle(title if title is not None else _trace_title(infos), fontsize="medium")
    fig.tight_layout()
    _save(fig, out)
    return fig


# ---------------------------------------------------------------------------
# sweep summaries


@dataclass
class Summary:
    """A sweep's table (summary.csv or summary.parquet), one dict per run.

    Attributes
    ----------
    path : Path or None
        The file it was read from (its folder holds the runs' traces).
    columns : list of str
        The header, in order.
    rows : list of dict
        Column -> value: a float where the cell is a number, None where it is empty, else text.
    varied : list of str
        The varied fields' columns (those between ``run`` and ``status``).
    units : dict
        Column -> unit, filled by `summary_units` ("" dimensionless or unknown).
    """

    path: Path | None
    columns: list[str]
    rows: list[dict[str, object]]
    varied: list[str]
    units: dict[str, str] = field(default_factory=dict)

    @property
    def folder(self) -> Path:
        return self.path.parent if self.path is not None else Path(".")


def _cell(text: str) -> object:
    """A CSV cell as a float where it is a number, None where empty, else the text."""
    if text == "":
        return None
    try:
        return float(text)
    except ValueError:
        return text


def read_summary(path: str | Path) -> Summary:
    """Read a sweep's summary.csv or summary.parquet (`cosim.sweep.summary_table`'s columns).

    Raises
    ------
    CosimError
        The file is missing, unreadable, or not a sweep summary (no ``run`` and ``status`` columns).
    """
    p = Path(path)
    fix = "give the summary.csv (or summary.parquet) a cosim sweep wrote in its --out-dir"
    if not p.is_file():
        raise CosimError(f"summary {p} does not exist", where=str(p), fix=fix)
    if p.suffix == ".parquet":
        try:
            import pyarrow.parquet as pq
        except ImportError:
            raise CosimError("reading summary.parquet needs pyarrow", where=str(p),
                             fix="pip install 'cosim[study]', or give summary.csv") from None
        try:
            table = pq.read_table(p)
        except Exception as exc:          # pyarrow raises its own ArrowInvalid and OSError kinds
            raise CosimError(f"{p} is not a Parquet file ({exc})", where=str(p), fix=fix) from None
        columns = list(table.column_names)
        rows = [{k: (float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else
                     (None if v is None else str(v))) for k, v in r.items()} for r in table.to_pylist()]
        rows = [{k: (_cell(v) if isinstance(v, str) else v) for k, v in r.items()} for r in rows]
    else:
        try:
            with open(p, newline="", encoding="utf-8") as f:
                lines = list(csv.reader(f))
        except (OSError, UnicodeDecodeError, csv.Error) as exc:
            raise CosimError(f"{p} cannot be read as CSV ({exc})", where=str(p), fix=fix) from None
        if not lines:
            raise CosimError(f"{p} is empty", where=str(p), fix=fix)
        columns = lines[0]
        rows = []
        for n, line in enumerate(lines[1:], start=2):
            if not line:
                continue
            if len(line) != len(columns):
                raise CosimError(f"{p}:{n}: {len(line)} cells for {len(columns)} columns", where=f"{p}:{n}", fix=fix)
            rows.append({k: _cell(v) for k, v in zip(columns, line)})
    if "run" not in columns or "status" not in columns or columns.index("status") < columns.index("run"):
        raise CosimError(f"{p} is not a sweep summary (no run and status columns)", where=str(p), fix=fix)
    varied = columns[columns.index("run") + 1:columns.index("status")]
    return Summary(p, columns, rows, varied)


#: Link model fields (docs/links.md) and their units; a loss probability has none
_LINK_UNITS = {"delay": "s", "jitter": "s", "loss": "", "p": "", "r": "", "loss_bad": "", "loss_good": ""}


def field_unit(path: str, scenario) -> str:
    """The unit of a scenario field given as a ``--set``/``--vary`` path ("" if none or unknown).

    ``run.step``, ``connections[0].delay`` and the other keys of `cosim.scenario.SCHEMA`
    take the schema's unit; ``connections[i].link.<field>`` (and ``.link.loss.p``) the
    link model's (docs/links.md: times in s, probabilities none); ``controllers.<name>
    .parameters.<p>`` (or ``controllers[i]``) the controller class's parameter table;
    ``plants.<name>.parameters.<v>`` (``<v>[i]`` too) the FMU variable's unit (the FMU is
    located, and built if it is a project FMU not built yet).

    Parameters
    ----------
    path : str
        The field; several comma-joined paths (tied together in a sweep) take the first's unit.
    scenario : cosim.scenario.Scenario
        The scenario the path is into (for its controllers' types and plants' FMUs).
    """
    from .scenario import SCHEMA, _set_path

    segs = _set_path(path.split(",")[0].strip())
    if not segs:
        return ""
    generic = ".".join(f"{s}[]" if i + 1 < len(segs) and isinstance(segs[i + 1], int) else str(s)
                       for i, s in enumerate(segs) if not isinstance(s, int))
    for key in SCHEMA:
        if key.path == generic:
            return key.unit
    if len(segs) >= 4 and segs[0] == "connections" and segs[2] in ("link", "delay"):
        return _LINK_UNITS.get(str(segs[-1]), "")
    if len(segs) >= 4 and segs[0] in ("controllers", "plants") and segs[2] == "parameters":
        specs = scenario.controllers if segs[0] == "controllers" else scenario.plants
        spec = (specs[segs[1]] if isinstance(segs[1], int) and 0 <= segs[1] < len(specs)
                else next((s for s in specs if s.name == segs[1]), None))
        if spec is None:
            return ""
        name = str(segs[3])
        try:
            if segs[0] == "controllers":
                from .controller import resolve_controller

                return next((p.unit or "" for p in resolve_controller(spec.type).parameters if p.name == name), "")
            from .fmu import locate

            info = locate(spec.fmu, base_dir=scenario.base_dir, options=dict(spec.build))
        except Exception:                 # an FMU that does not build here, a controller that does not import
            return ""
        units = {v.name: v.unit or "" for v in info.variables}
        return units.get(name, units.get(f"{name}[1]", ""))
    return ""


def summary_units(summary: Summary) -> dict[str, str]:
    """Fill and return ``summary.units``: the unit of every column where it is known.

    ``<signal> final|peak|rms|min|max`` take the row's ``<signal> unit``; the scenario's
    metrics (``<metric> <quantity>``) the units `cosim.metrics.judge_trace` gives on the
    first run's trace that reached its stop time; ``t_end`` and ``lateness_p99_s`` s; the
    varied fields `field_unit` in that trace's effective scenario. Columns of traces that
    are gone (a summary copied without its folder) stay without a unit.
    """
    units = summary.units
    units.update({"t_end": "s", "lateness_p99_s": "s", "miss_share": "", "deadline_misses": ""})
    for col in summary.columns:
        base, _, q = col.rpartition(" ")
        if q in ("final", "peak", "rms", "min", "max") and f"{base} unit" in summary.columns:
            unit = next((r[f"{base} unit"] for r in summary.rows if isinstance(r.get(f"{base} unit"), str)), "")
            units[col] = unit
    traces = [summary.folder / str(r["trace"]) for r in summary.rows
              if isinstance(r.get("trace"), str) and r.get("status") in STABLE + ("unstable",)]
    trace = next((t for t in traces if t.is_file()), None)
    if trace is None:
        return units
    from .metrics import judge_trace
    from .scenario import parse_scenario
    from .trace import trace_info

    try:
        info = trace_info(trace)
        verdict = judge_trace(trace, info=info)
        meta = info.metadata.get("cosim", {})
        scenario = (parse_scenario(meta["effective_scenario"], file=meta.get("scenario_file", "<string>"))
                    if meta.get("effective_scenario") else None)
    except CosimError:
        return units
    if verdict is not None:
        for col, unit in verdict.units.items():
            units.setdefault(col, unit)
    if scenario is not None:
        for col in summary.varied:
            units[col] = field_unit(col, scenario)
    return units


def _summary_of(summary: Summary | str | Path) -> Summary:
    return summary if isinstance(summary, Summary) else read_summary(summary)


def _check_columns(summary: Summary, names: Sequence[str], *, option: str) -> None:
    """Raise a CosimError naming the columns there are, for a name that is not a column."""
    for name in names:
        if name not in summary.columns:
            varied = "; ".join(summary.varied) or "none"
            metrics = "; ".join(c for c in summary.columns if _numeric(summary, c) and c not in summary.varied
                                and c != "run")
            close = difflib.get_close_matches(name, summary.columns, n=1)
            raise CosimError(f"{option} {name!r}: the summary has no such column", where=str(summary.path),
                             fix=(f"did you mean {close[0]!r}? " if close else "") + f"varied fields: {varied}; "
                                 f"metrics: {metrics or 'none'}")


def resolve_column(summary: Summary, name: str, *, option: str) -> str:
    """The summary's column called `name`, or the varied column one of whose tied paths it is.

    ``connections[0].delay`` names the column ``connections[0].delay,connections[1].delay``
    of a sweep that tied the two together.

    Raises
    ------
    CosimError
        No such column; the message lists the varied fields and the metric columns.
    """
    if name in summary.columns:
        return name
    tied = [c for c in summary.varied if name.strip() in [p.strip() for p in c.split(",")]]
    if len(tied) == 1:
        return tied[0]
    _check_columns(summary, [name], option=option)
    return name


def split_pair(summary: Summary, text: str, *, option: str) -> tuple[str, str]:
    """``X,Y`` -> two columns (`resolve_column`), split at the comma that makes both columns.

    A varied column may itself hold commas (tied paths), so every comma is tried.

    Raises
    ------
    CosimError
        No comma splits `text` into two columns.
    """
    for i in [i for i, ch in enumerate(text) if ch == ","]:
        try:
            return (resolve_column(summary, text[:i].strip(), option=option),
                    resolve_column(summary, text[i + 1:].strip(), option=option))
        except CosimError:
            continue
    raise CosimError(f"{option} {text!r} is not two columns X,Y of {summary.path}", where=str(summary.path),
                     fix=f"varied fields: {'; '.join(summary.varied) or 'none'} (a tied field by one of its paths, "
                         "e.g. connections[0].delay)")


def _numeric(summary: Summary, col: str) -> bool:
    cells = [r.get(col) for r in summary.rows if r.get(col) is not None]
    return bool(cells) and all(isinstance(v, float) for v in cells)


def _filtered(summary: Summary, where: Sequence[str]) -> list[dict[str, object]]:
    """The rows whose columns equal every ``FIELD=VALUE`` of `where` (numbers compared as numbers)."""
    rows = summary.rows
    for item in where:
        col, sep, value = item.partition("=")
        col = col.strip()
        if not sep:
            raise CosimError(f"--where {item!r} is not FIELD=VALUE", fix="for example --where 'run.step=0.001'")
        col = resolve_column(summary, col, option="--where")
        want = _cell(value.strip())
        rows = [r for r in rows if r.get(col) == want or
                (isinstance(want, float) and isinstance(r.get(col), float) and math.isclose(r[col], want))]
        if not rows:
            have = [_fmt(v) for v in _axis_values(summary.rows, col)[0]]
            raise CosimError(f"--where {item!r}: no run has {col} = {value.strip()}", where=str(summary.path),
                             fix=f"its values: {', '.join(have)}")
    return rows


def _axis_values(rows, col: str) -> tuple[list[object], bool]:
    """The distinct values of a column over the rows (sorted if all numbers) and whether they are numbers."""
    values = list(dict.fromkeys(r.get(col) for r in rows))
    numeric = all(isinstance(v, float) for v in values)
    return (sorted(values) if numeric else values), numeric


def _fmt(v: object) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _short(col: str) -> str:
    """The last name of the first of comma-joined paths: ``connections[0].link.jitter,...`` -> ``jitter``."""
    return re.split(r"[.\[\]]+", col.split(",")[0].strip().strip("]"))[-1]


def _status_legend(statuses: Sequence[str]) -> list:
    """Black marker handles, one per status shown."""
    from matplotlib.lines import Line2D

    return [Line2D([], [], linestyle="", marker=STATUS_MARKERS[s], color="0.2", markersize=7, label=s)
            for s in STATUS_MARKERS if s in statuses]


def plot_summary(summary: Summary | str | Path, x: str, ys: Sequence[str], *, out: str | Path,
                 hue: str | None = None, where: Sequence[str] = (), marks: Sequence[tuple[float, str]] = (),
                 logy: bool | None = None, title: str | None = None):
    """Metrics of a sweep against a varied field, runs marked by status, stability boundary drawn.

    One panel per metric in `ys` (sharing the x axis), one line per value of `hue` and of
    every other varied field that takes more than one value among the rows drawn (its
    legend names them, with units), through the runs that have the metric, in x order.
    Each run's marker is its status's (`STATUS_MARKERS`: complete o, late s, unstable ^,
    diverged X; a legend says which). Where a line has an `UNSTABLE` run, the stability
    boundary is drawn between its last `STABLE` value of x below its first unstable one
    and that one: a dashed vertical line at their midpoint (Line2D gid
    ``stability-boundary``) over a shaded band between the two values; a line whose first
    run is already unstable has none.

    Parameters
    ----------
    summary : Summary or path
        A `read_summary` result, or the summary.csv / summary.parquet path.
    x : str
        The column on the x axis (a varied field, or any column); numbers sorted, other
        values (a loss model given as a mapping) in order of appearance as categories.
    ys : sequence of str
        Numeric columns (``track rms``, ``slave.x peak``, ``t_end``...), a panel each.
    out : path
        The PNG to write.
    hue : str, optional
        A column whose values get a line (and colour) each.
    where : sequence of str
        ``FIELD=VALUE`` filters: only the runs with these values are drawn.
    marks : sequence of (float, str)
        Reference values of x drawn as dotted black vertical lines (gid ``mark``) with a
        legend label each, e.g. an analytic stability limit.
    logy : bool, optional
        Logarithmic y axes; by default, a panel whose values are all positive and span
        more than three decades (a diverged run's peak beside stable ones) is logarithmic.
    title : str, optional
        Default: the summary's path and the number of runs drawn.

    Returns
    -------
    matplotlib.figure.Figure
        The figure (saved). ``fig.boundaries`` lists ``(panel index, line label,
        last stable x, first unstable x)`` per boundary drawn.

    Raises
    ------
    CosimError
        A column is not in the summary or not numeric (the message lists the varied
        fields and metric columns there are), a filter matches no run, or no run has a
        value to draw.
    """
    summary = _summary_of(summary)
    if not ys:
        raise CosimError("nothing to plot", fix="give --y METRIC (a column of the summary, e.g. 'track rms')")
    x = resolve_column(summary, x, option="--x")
    ys = [resolve_column(summary, y, option="--y") for y in ys]
    hue = resolve_column(summary, hue, option="--hue") if hue else None
    for y in ys:
        if not _numeric(summary, y):
            raise CosimError(f"--y {y!r} is not a numeric column of {summary.path}", where=str(summary.path),
                             fix="give a metric column: " + ", ".join(c for c in summary.columns if _numeric(summary, c)
                                                                     and c not in summary.varied and c != "run"))
    rows = _filtered(summary, where)
    units = summary_units(summary)
    xs, x_numeric = _axis_values(rows, x)
    position = {v: (v if x_numeric else float(i)) for i, v in enumerate(xs)}
    others = [c for c in summary.varied if c not in (x, hue) and len(_axis_values(rows, c)[0]) > 1]
    group_cols = ([hue] if hue else []) + others
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r.get(c) for c in group_cols), []).append(r)

    def group_label(key: tuple) -> str | None:
        if not group_cols:
            return None
        return ", ".join(f"{_short(c)} = {_fmt(v)}" + (f" {units.get(c)}" if units.get(c) else "")
                         for c, v in zip(group_cols, key))

    plt = _pyplot()
    fig, axes = plt.subplots(len(ys), 1, sharex=True, squeeze=False, figsize=(10.0, 1.2 + 2.6 * len(ys)),
                             layout="constrained")
    axes = [a[0] for a in axes]
    fig.boundaries = []
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    drawn_any = False
    statuses_shown: set[str] = set()
    for panel, (ax, y) in enumerate(zip(axes, ys)):
        values_all = []
        for g, (key, members) in enumerate(groups.items()):
            color = colors[g % len(colors)]
            pts = sorted(((position[r.get(x)], r[y], str(r.get("status"))) for r in members
                          if isinstance(r.get(y), float) and math.isfinite(r[y])), key=lambda p: p[0])
            if not pts:
                continue
            drawn_any = True
            px, py, st = zip(*pts)
            values_all += py
            ax.plot(px, py, "-", color=color, label=group_label(key), zorder=2)
            for status in dict.fromkeys(st):
                sel = [i for i, s in enumerate(st) if s == status]
                ax.plot([px[i] for i in sel], [py[i] for i in sel], linestyle="", color=color,
                        marker=STATUS_MARKERS.get(status, "."), markersize=7, markeredgecolor="0.1", zorder=3,
                        gid=f"status-{status}")
                statuses_shown.add(status)
            first_bad = next((i for i, s in enumerate(st) if s in UNSTABLE), None)
            good = [px[i] for i in range(first_bad or 0) if st[i] in STABLE] if first_bad else []
            if good:
                x_s, x_u = max(good), px[first_bad]
                ax.axvspan(x_s, x_u, color=color, alpha=0.12, zorder=1, linewidth=0)
                ax.axvline(0.5 * (x_s + x_u), color=color, linestyle="--", linewidth=1.2, zorder=1,
                           gid="stability-boundary",
                           label=f"stability boundary{' (' + group_label(key) + ')' if group_cols else ''}: "
                                 f"stable at {_fmt(x_s if x_numeric else xs[int(x_s)])}, "
                                 f"unstable at {_fmt(x_u if x_numeric else xs[int(x_u)])}")
                fig.boundaries.append((panel, group_label(key), x_s, x_u))
        for value, text in marks:
            ax.axvline(value, color="black", linestyle=":", linewidth=1.5, gid="mark", label=text)
        if logy or (logy is None and _spans_decades(values_all)):
            ax.set_yscale("log")
        ax.set_ylabel(_label(y, units.get(y, "")))
        ax.grid(True, alpha=0.3)
    if not drawn_any:
        plt.close(fig)
        raise CosimError(f"no run in {summary.path} has a value of {', '.join(ys)}", where=str(summary.path),
                         fix="the runs failed before recording it (see the status and message columns)")
    # one legend, beside the top panel: lines, boundaries and statuses are the same in every panel
    handles = axes[0].get_legend_handles_labels()[0] + _status_legend(sorted(statuses_shown))
    axes[0].legend(handles=handles, fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0),
                   borderaxespad=0.0)
    axes[-1].set_xlabel(_label(x, units.get(x, "")))
    if not x_numeric:
        axes[-1].set_xticks(range(len(xs)), [_fmt(v) for v in xs], rotation=20, ha="right")
    fig.suptitle(title if title is not None else f"{summary.path} ({len(rows)} runs)", fontsize="medium")
    _save(fig, out)
    return fig


def _spans_decades(values) -> bool:
    """All positive and more than three decades apart: a diverged run's value beside stable ones."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return bool(v.size) and bool(np.all(v > 0)) and float(v.max()) > 1e3 * float(v.min())


def _norm(values):
    """A logarithmic colour scale for values that `_spans_decades`, else None (linear); linear too
    past 200 decades (matplotlib 3.x's colour-bar tick labels overflow at about 300, a 1e300 metric)."""
    from matplotlib.colors import LogNorm

    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return LogNorm() if _spans_decades(v) and float(v.max()) <= 1e200 * float(v.min()) else None


def plot_map(summary: Summary | str | Path, x: str, y: str, z: str, *, out: str | Path,
             where: Sequence[str] = (), title: str | None = None):
    """A heat map of metric `z` over two varied fields `x` and `y`, unstable runs marked.

    The colour scale is logarithmic where the values are all positive and span more than
    three decades. On a grid (every run a distinct (x, y) pair; cells without a run stay blank) each cell is
    coloured by its run's `z` (a QuadMesh, axes in grid order with the values as tick
    labels); otherwise (``--samples`` points) each run is a dot coloured by `z`. Runs whose
    status is not ``complete`` carry their status's marker (`STATUS_MARKERS`, white on the
    cell, gid ``status-<status>``), with a legend.

    Parameters
    ----------
    summary : Summary or path
        A `read_summary` result, or the summary.csv / summary.parquet path.
    x, y : str
        The columns of the two axes.
    z : str
        A numeric column, the colour (its unit on the colour bar).
    out : path
        The PNG to write.
    where : sequence of str
        ``FIELD=VALUE`` filters, e.g. to fix a third varied field.
    title : str, optional
        Default: the summary's path and the metric.

    Returns
    -------
    matplotlib.figure.Figure
        The figure (saved); ``fig.grid`` is ``(x values, y values, Z)`` with
        ``Z[j, i]`` the z of the run at (x[i], y[j]) (NaN where none) on a grid, else None.

    Raises
    ------
    CosimError
        A column is missing or `z` not numeric, or two runs share an (x, y) pair (a third
        field varies: the message names it; fix it with ``where``).
    """
    summary = _summary_of(summary)
    x, y = (resolve_column(summary, c, option="--map") for c in (x, y))
    z = resolve_column(summary, z, option="--z")
    if not _numeric(summary, z):
        raise CosimError(f"--z {z!r} is not a numeric column of {summary.path}", where=str(summary.path),
                         fix="give a metric column, e.g. 'track rms'")
    rows = _filtered(summary, where)
    units = summary_units(summary)
    pairs: dict[tuple, dict] = {}
    for r in rows:
        key = (r.get(x), r.get(y))
        if key in pairs:
            differ = [c for c in summary.varied if c not in (x, y) and pairs[key].get(c) != r.get(c)]
            raise CosimError(f"--map {x},{y}: runs {int(pairs[key]['run'])} and {int(r['run'])} have the same "
                             f"{_short(x)} and {_short(y)}", where=str(summary.path),
                             fix=f"{', '.join(differ) or 'another field'} varies too: fix it with --where FIELD=VALUE")
        pairs[key] = r
    xs, x_num = _axis_values(rows, x)
    ys, y_num = _axis_values(rows, y)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8.0, 5.5))
    statuses = sorted({str(r.get("status")) for r in rows if r.get("status") != "complete"})
    on_grid = len(pairs) > len(xs) * len(ys) / 2 or not (x_num and y_num)
    fig.grid = None
    if on_grid:
        Z = np.full((len(ys), len(xs)), np.nan)
        for (vx, vy), r in pairs.items():
            if isinstance(r.get(z), float):
                Z[ys.index(vy), xs.index(vx)] = r[z]
        mesh = ax.pcolormesh(np.arange(len(xs) + 1) - 0.5, np.arange(len(ys) + 1) - 0.5,
                             np.ma.masked_invalid(Z), shading="flat", cmap="viridis", norm=_norm(Z[np.isfinite(Z)]))
        ax.set_xticks(range(len(xs)), [_fmt(v) for v in xs], rotation=30 if len(xs) > 8 else 0)
        ax.set_yticks(range(len(ys)), [_fmt(v) for v in ys])
        where_of = {k: (xs.index(k[0]), ys.index(k[1])) for k in pairs}
        fig.grid = (xs, ys, Z)
    else:
        pts = [(k, r) for k, r in pairs.items() if isinstance(r.get(z), float)]
        mesh = ax.scatter([k[0] for k, _ in pts], [k[1] for k, _ in pts], c=[r[z] for _, r in pts], s=120,
                          cmap="viridis", edgecolors="0.3", norm=_norm(np.array([r[z] for _, r in pts])))
        where_of = {k: k for k in pairs}
    for status in statuses:
        sel = [where_of[k] for k, r in pairs.items() if r.get("status") == status]
        ax.plot([p[0] for p in sel], [p[1] for p in sel], linestyle="", marker=STATUS_MARKERS.get(status, "."),
                color="white", markeredgecolor="black", markersize=10, gid=f"status-{status}", label=status)
    bar = fig.colorbar(mesh, ax=ax)
    bar.set_label(_label(z, units.get(z, "")))
    ax.set_xlabel(_label(x, units.get(x, "")))
    ax.set_ylabel(_label(y, units.get(y, "")))
    if statuses:
        ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.25, 1.0), borderaxespad=0.0,
                  title="runs not complete")
    fig.suptitle(title if title is not None else f"{summary.path}: {z} ({len(rows)} runs)", fontsize="medium")
    fig.tight_layout()
    _save(fig, out)
    return fig


def summary_metrics(summary: Summary | str | Path) -> list[str]:
    """The columns `plot_sweep` draws: each signal's ``peak``, then the scenario's metrics but growth flags.

    The metrics are the numeric columns after the signals' blocks that are not the
    realtime columns (`cosim.sweep.REALTIME_COLUMNS`); ``<metric> grows`` (0 or 1, which
    the status markers show) is left out.
    """
    from .sweep import REALTIME_COLUMNS

    summary = _summary_of(summary)
    signals = [c.removesuffix(" unit") for c in summary.columns if c.endswith(" unit")]
    blocks = {f"{s} {q}" for s in signals for q in ("final", "peak", "rms", "min", "max", "unit")}
    fixed = {"run", "status", "t_end", "trace", "message", *REALTIME_COLUMNS, *summary.varied}
    verdicts = [c for c in summary.columns if c not in blocks and c not in fixed and not c.endswith(" grows")
                and _numeric(summary, c)]
    return [f"{s} peak" for s in signals] + verdicts


def plot_sweep(summary: Summary | str | Path, *, out: str | Path, title: str | None = None):
    """The figure of `cosim sweep --plot`: `plot_summary` of `summary_metrics` with the sweep's defaults.

    x is the first varied field, the hue the second (if any); the other varied fields get
    a line per value too. Returns `plot_summary`'s figure.

    Raises
    ------
    CosimError
        The summary has no varied field or nothing to draw (no ``--signal`` and no
        scenario ``metrics:``).
    """
    summary = _summary_of(summary)
    ys = summary_metrics(summary)
    if not summary.varied or not ys:
        raise CosimError(f"{summary.path}: nothing to plot against a varied field", where=str(summary.path),
                         fix="sweep with --vary and a --signal (or a scenario with metrics:)")
    return plot_summary(summary, summary.varied[0], ys, out=out,
                        hue=summary.varied[1] if len(summary.varied) > 1 else None, title=title)
