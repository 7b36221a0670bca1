"""Metrics over traces: series, RMS error, overshoot, settling time, trocar distance.

Index: `read_series`, `read_fields`, `signal_channel`, `rms_error`, `steady_state`, `overshoot`,
`settling_time`, `tracking_error`, `passivity_observer`, `envelope_growth`, `trocar_distances`,
`summarize`, `compare_traces`, `link_report`, `Verdict`, `evaluate_metrics`, `judge_run`,
`judge_trace`.

All take and return SI values; times in seconds. `read_series` reads one field
of one trace topic; the rest are plain functions of numpy arrays, so they work
on traces and on a test's own simulation alike.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np


def read_series(path: str | Path, topic: str, field: str, *, start_ns: int | None = None,
                end_ns: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Times (s, shape (N,)) and values ((N,) or (N, n)) of one field of one trace topic.

    Examples
    --------
    >>> t, x = read_series("traces/quickstart.mcap", "/plants/mass", "x")  # doctest: +SKIP
    """
    return read_fields(path, {topic: [field]}, start_ns=start_ns, end_ns=end_ns)[(topic, field)]


def read_fields(path: str | Path, fields: Mapping[str, Iterable[str]], *, start_ns: int | None = None,
                end_ns: int | None = None) -> dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]:
    """`read_series` of several fields of several topics (``{topic: fields}``) in one pass over the
    trace: ``{(topic, field): (times, values)}`` (`cosim.trace.read_columns`: a finished trace's CDR
    channels a chunk at a time, no per-message Python)."""
    from .trace import read_columns

    columns = read_columns(path, {topic: list(names) for topic, names in fields.items()}, start_ns=start_ns,
                           end_ns=end_ns)
    return {(topic, f): (t_ns * 1e-9, values[f]) for topic, (t_ns, values) in columns.items() for f in values}


def signal_channel(info, signal: str) -> tuple[str, str]:
    """The (topic, field) of a signal named ``instance.field`` or ``/topic.field``.

    ``instance.field`` is looked up on ``/plants/<instance>`` then
    ``/controllers/<instance>``; a full topic (``/links/master/x/coupling_s/x_m.value``)
    is taken as it is (cosim's topics contain no dots).

    Parameters
    ----------
    info : cosim.trace.TraceInfo
        The trace's `trace_info`.
    signal : str
        The signal.

    Raises
    ------
    CosimError
        No such channel or field; the message lists what the trace has.
    """
    from .errors import CosimError

    head, dot, field = signal.rpartition(".")
    if not dot or not head or not field:
        raise CosimError(f"signal {signal!r} is not INSTANCE.FIELD", where=info.path,
                         fix="for example mass.x, or a full topic and field such as "
                             "/links/master/x/coupling_s/x_m.value")
    topics = ([head] if head.startswith("/") else [f"/plants/{head}", f"/controllers/{head}"])
    topic = next((tp for tp in topics if tp in info.channels), None)
    if topic is None:
        names = sorted(tp.split("/", 2)[2] for tp in info.channels if tp.startswith(("/plants/", "/controllers/")))
        raise CosimError(f"signal {signal!r}: the trace has no channel {' or '.join(topics)}", where=info.path,
                         fix=f"instances in this trace: {', '.join(names) or 'none'}")
    if field not in info.channels[topic].fields:
        raise CosimError(f"signal {signal!r}: {topic} has no field {field!r}", where=info.path,
                         fix=f"fields of {topic}: {', '.join(info.channels[topic].fields)}")
    return topic, field


def rms_error(reference: np.ndarray, actual: np.ndarray) -> np.ndarray:
    """Root mean square of reference - actual over time (axis 0), per column, in their unit."""
    e = np.asarray(reference, dtype=float) - np.asarray(actual, dtype=float)
    return np.sqrt(np.mean(e * e, axis=0))


def steady_state(t: np.ndarray, y: np.ndarray, *, window: float) -> np.ndarray:
    """Mean of y over the last `window` seconds of the series."""
    t = np.asarray(t, dtype=float)
    return np.mean(np.asarray(y, dtype=float)[t >= t[-1] - window], axis=0)


def _step_info(t: np.ndarray, y: np.ndarray, *, initial: float, final: float, band: float) -> dict:
    """python-control's `step_info` (0.10) ``Overshoot`` (%) and ``SettlingTime`` of a response
    from `initial` to `final`, t from the step (s).

    Its definitions for time-series data with ``final_output=1`` on the normalised response
    rel = (y - initial) / (final - initial): the overshoot is 100 (max rel - 1) when positive,
    else 0; the settling time is t at the sample after the last one with |rel - 1| >= band
    (t[0] if none is). Written out here because ``import control`` costs 1.5-2.5 s (scipy.signal)
    after every run that asks for a step metric, against the few array operations it does;
    tests/test_sweep_metrics.py checks it against `control.step_info` on random responses.
    A response that never reaches 90 % of the step has no rise time, where `step_info`
    fails: its overshoot is 0 and its settling time inf; one that ends outside the band
    has not settled (inf).
    """
    step = final - initial
    if step == 0:
        raise ValueError("initial and final are equal: no step to overshoot")
    rel = (np.asarray(y, dtype=float) - initial) / step
    if not np.any(rel >= 0.9):
        return {"Overshoot": 0.0, "SettlingTime": float("inf")}
    dy = abs(rel.max()) - 1.0
    overshoot_pct = abs(100.0 * dy) if dy > 0 else 0.0
    outside = np.nonzero(np.abs(rel - 1.0) >= band)[0]
    settled = 0 if outside.size == 0 else int(outside[-1]) + 1
    settling = float(np.asarray(t, dtype=float)[settled]) if settled < len(rel) else float("inf")
    if np.abs(rel[-1] - 1.0) >= band:
        settling = float("inf")      # it ends outside the band: not settled
    return {"Overshoot": float(overshoot_pct), "SettlingTime": settling}


def overshoot(y: np.ndarray, *, initial: float, final: float) -> float:
    """Peak overshoot of a step response as a fraction of the step (0.05 is 5 %).

    Parameters
    ----------
    y : array, shape (N,)
        The response from the step on.
    initial, final : float
        The value before the step and the value it settles at.

    Notes
    -----
    python-control's `step_info` (``Overshoot``, in percent) of (y - initial) / (final - initial).
    """
    t = np.arange(len(y), dtype=float)
    return float(_step_info(t, y, initial=initial, final=final, band=0.02)["Overshoot"]) / 100.0


def settling_time(t: np.ndarray, y: np.ndarray, *, t_step: float, initial: float, final: float,
                  band: float = 0.05) -> float:
    """Time from `t_step` after which y stays within ±band · |final - initial| of final (s).

    Returns inf if the series ends outside the band. python-control's `step_info`
    (``SettlingTime``, its ``SettlingTimeThreshold`` = band) of the response from `t_step` on.
    """
    t = np.asarray(t, dtype=float)
    after = t >= t_step
    return float(_step_info(t[after] - t_step, np.asarray(y, dtype=float)[after], initial=initial, final=final,
                            band=band)["SettlingTime"])


def tracking_error(reference: np.ndarray, actual: np.ndarray) -> tuple[float, float]:
    """RMS and largest |reference - actual| over time, in their unit (vectors: of the error's norm)."""
    e = np.asarray(reference, dtype=float) - np.asarray(actual, dtype=float)
    e = np.linalg.norm(e, axis=1) if e.ndim == 2 else np.abs(e)
    return float(np.sqrt(np.mean(e * e))), float(e.max())


def passivity_observer(t: np.ndarray, force: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """The energy that has flowed into a port, E_obs(n) = dt * sum_{k <= n} f(k) v(k) (J).

    Parameters
    ----------
    t : array, shape (N,)
        Sample times, s, on a uniform grid.
    force, velocity : array, shape (N,) or (N, n)
        The port's effort and flow (N and m/s, or N m and rad/s); vectors are summed element-wise.

    Notes
    -----
    The passivity observer of Hannaford and Ryu, "Time-domain passivity control of
    haptic interfaces", IEEE Trans. Robotics and Automation 18(1), 2002 (its observer E_obs):
    the port is passive up to sample n if E_obs(n) >= 0; a negative value is energy the
    port has generated (it is active).
    """
    fv = np.asarray(force, dtype=float) * np.asarray(velocity, dtype=float)
    if fv.ndim == 2:
        fv = fv.sum(axis=1)
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    return dt * np.cumsum(fv)


def envelope_growth(t: np.ndarray, y: np.ndarray, *, window: float, cycles: int, ratio: float) -> tuple[bool, float]:
    """Whether an oscillation grows: the growth test of a ``growth`` metric (docs/scenarios.md, Metrics).

    The series is cut into consecutive windows of `window` seconds from its first sample
    (a last, shorter window is dropped); a window's envelope is half its peak-to-peak
    range. The oscillation grows if, for `cycles` windows in a row, each window's envelope
    is larger than the one before, and the last of them is at least `ratio` times the
    envelope before the first (so `cycles` + 1 windows).

    Returns
    -------
    (bool, float)
        The verdict, and the largest last-over-first envelope ratio over any `cycles`
        growths in a row (1.0 if there are none).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if y.ndim == 2:
        y = np.linalg.norm(y, axis=1)
    n = int((t[-1] - t[0]) // window) if len(t) else 0
    edges = t[0] + window * np.arange(n + 1) if n else np.zeros(0)
    env = np.array([np.ptp(y[(t >= a) & (t < a + window)]) / 2 if np.any((t >= a) & (t < a + window)) else 0.0
                    for a in edges[:-1]])
    best, grows = 1.0, False
    for j in range(len(env) - cycles):
        run = env[j:j + cycles + 1]
        if run[0] > 0 and np.all(np.diff(run) > 0):
            best = max(best, float(run[-1] / run[0]))
            grows = grows or run[-1] >= ratio * run[0]
    return grows, best


def trocar_distances(p_tool: np.ndarray, R_tool: np.ndarray, trocar: Sequence[float],
                     instrument_base: Sequence[float]) -> np.ndarray:
    """Instrument-to-trocar distance d_tr (m) at every sample.

    Parameters
    ----------
    p_tool : array, shape (N, 3)
        Tool tip positions (m), the robot FMU's ``p``.
    R_tool : array, shape (N, 9)
        Row-major tool orientations, the robot FMU's ``R``.
    trocar : 3 floats
        The trocar point (m), base frame.
    instrument_base : 3 floats
        P_init, the far point of the instrument, in the tool frame (m).

    Notes
    -----
    Implements eq. (43) of seed 001: the distance from the trocar to the line through
    P_tool and P_init = p_tool + R instrument_base.
    """
    p = np.asarray(p_tool, dtype=float)
    R = np.asarray(R_tool, dtype=float).reshape(-1, 3, 3)
    u = R @ np.asarray(instrument_base, dtype=float)
    w = p - np.asarray(trocar, dtype=float)
    return np.linalg.norm(np.cross(u, w), axis=1) / np.linalg.norm(u, axis=1)


def summarize(path: str | Path, signals: Sequence[str], *, info=None) -> dict[str, dict[str, float | str]]:
    """Final value, peak |value|, RMS, min, max and unit of `instance.field` signals of a trace.

    Signals are named as `signal_channel` says; vector fields are summarised
    by their norm (so their min and max are of the norm too). ``min``/``max``
    are signed: for a slave against a wall at x = 0.02 m, ``max`` of ``slave.x``
    is how far it went into the wall, where ``peak`` (largest |x|) may be the
    far side of its free motion. ``info``: the trace's `trace_info`, if the caller has it.

    Raises
    ------
    CosimError
        A signal is not in the trace, or the trace has no sample of it.
    """
    from .errors import CosimError
    from .trace import trace_info

    info = info or trace_info(path)
    out = {}
    for sig in signals:
        topic, field = signal_channel(info, sig)
        _, y = read_series(path, topic, field)
        if y.shape[0] == 0:
            raise CosimError(f"signal {sig!r}: the trace has no sample of {topic}", where=str(path),
                             fix="the run stopped before recording it (cosim trace info shows the status)")
        mag = np.linalg.norm(y, axis=1) if y.ndim == 2 else np.abs(y)
        val = mag if y.ndim == 2 else y
        out[sig] = {"final": float(val[-1]), "peak": float(mag.max()),
                    "rms": float(np.sqrt(np.mean(mag ** 2))), "min": float(val.min()), "max": float(val.max()),
                    "unit": info.channels[topic].units.get(field, "")}
    return out


def compare_traces(path_a: str | Path, path_b: str | Path,
                   signals: Sequence[str] = ()) -> list[dict[str, object]]:
    """Largest difference of every field two traces share, at their common sample times.

    Parameters
    ----------
    path_a, path_b : path
        Two traces, e.g. an inline and a lockstep run of one scenario, or two runs of a sweep.
    signals : sequence of str
        Only these (`signal_channel` names); default: every channel and field both have.

    Returns
    -------
    list of dict
        One per (topic, field): ``topic``, ``field``, ``samples`` (common times),
        ``max_abs`` (over elements and times, in the field's unit; 0.0: identical; inf: a text
        field (String, Binary) that differs),
        ``t`` (s, where it occurs; None if identical), ``scale`` (the field's largest
        magnitude over the common times in either trace, the yardstick of a relative
        tolerance) and ``unit``.
    """
    from .trace import read_trace, trace_info

    info_a, info_b = trace_info(path_a), trace_info(path_b)
    if signals:
        pairs = [signal_channel(info_a, sig) for sig in signals]
        for sig in signals:
            signal_channel(info_b, sig)
    else:
        pairs = [(tp, f) for tp, ch in sorted(info_a.channels.items()) if tp in info_b.channels
                 for f in ch.fields if f in info_b.channels[tp].fields]
    numeric = {tp for tp, _ in pairs if info_a.channels[tp].encoding == info_b.channels[tp].encoding == "cdr"}
    differences = _numeric_differences(path_a, path_b, [(tp, f) for tp, f in pairs if tp in numeric])
    topics = sorted({tp for tp, _ in pairs} - numeric)
    series: list[dict[str, dict[int, dict]]] = []
    for path in (path_a, path_b):
        by_topic: dict[str, dict[int, dict]] = {tp: {} for tp in topics}
        for topic, t_ns, msg in read_trace(path, topics=topics) if topics else ():
            by_topic[topic][t_ns] = msg
        series.append(by_topic)
    rows = []
    for topic, name in pairs:
        if topic in numeric:
            samples, worst, t_worst, scale = differences[(topic, name)]
            rows.append({"topic": topic, "field": name, "samples": samples, "max_abs": worst, "t": t_worst,
                         "scale": scale, "unit": info_a.channels[topic].units.get(name, "")})
            continue
        a, b = series[0][topic], series[1][topic]
        times = sorted(set(a) & set(b))
        worst, t_worst, scale = 0.0, None, 0.0
        for t_ns in times:
            if isinstance(a[t_ns][name], str) or isinstance(b[t_ns][name], str):   # String/Binary: equal or not
                if a[t_ns][name] != b[t_ns][name] and worst != float("inf"):
                    worst, t_worst = float("inf"), t_ns * 1e-9
                continue
            va, vb = np.asarray(a[t_ns][name], float), np.asarray(b[t_ns][name], float)
            d = float(np.max(np.abs(va - vb), initial=0.0))
            if d > worst or (d != d):          # NaN counts as the largest difference
                worst, t_worst = d, t_ns * 1e-9
            scale = max(scale, float(np.max(np.abs(va), initial=0.0)), float(np.max(np.abs(vb), initial=0.0)))
        rows.append({"topic": topic, "field": name, "samples": len(times), "max_abs": worst, "t": t_worst,
                     "scale": scale, "unit": info_a.channels[topic].units.get(name, "")})
    return rows


def _numeric_differences(path_a, path_b, pairs: list[tuple[str, str]]) -> dict:
    """`compare_traces`' (samples, max_abs, t, scale) of numeric fields, from `cosim.trace.read_columns`
    arrays: the same figures its message-by-message loop gives (a time recorded twice counts by
    its last message; a NaN difference is the largest, at the last time it occurs; otherwise the
    first time of the largest difference; the scale ignores a time whose values hold a NaN)."""
    from .trace import read_columns

    wanted: dict[str, list[str]] = {}
    for tp, f in pairs:
        wanted.setdefault(tp, []).append(f)
    if not wanted:
        return {}
    cols = [read_columns(path, wanted) for path in (path_a, path_b)]
    out = {}
    for tp, names in wanted.items():
        (ta, va), (tb, vb) = cols[0][tp], cols[1][tp]
        last_a = len(ta) - 1 - np.unique(ta[::-1], return_index=True)[1]   # each time's last message
        last_b = len(tb) - 1 - np.unique(tb[::-1], return_index=True)[1]
        times, ia, ib = np.intersect1d(ta[last_a], tb[last_b], assume_unique=True, return_indices=True)
        ia, ib = last_a[ia], last_b[ib]
        for f in names:
            if not len(times):            # no time in common: nothing compared (as the message loop says)
                out[(tp, f)] = (0, 0.0, None, 0.0)
                continue
            a = va[f][ia].reshape(len(times), -1)
            b = vb[f][ib].reshape(len(times), -1)
            d = np.abs(a - b).max(axis=1, initial=0.0)
            nan = np.flatnonzero(np.isnan(d))
            if nan.size:
                worst, t_worst = float("nan"), float(times[nan[-1]] * 1e-9)
            elif d.size and d.max() > 0.0:
                k = int(np.argmax(d))
                worst, t_worst = float(d[k]), float(times[k] * 1e-9)
            else:
                worst, t_worst = 0.0, None
            scales = np.concatenate([np.abs(a).max(axis=1, initial=0.0), np.abs(b).max(axis=1, initial=0.0)])
            scale = float(scales[~np.isnan(scales)].max(initial=0.0))
            out[(tp, f)] = (len(times), worst, t_worst, scale)
    return out


def link_report(path: str | Path, *, info=None) -> list[dict[str, object]]:
    """What every recorded link of a trace did: delays delivered, samples lost, transport latency.

    Parameters
    ----------
    path : path
        A trace.
    info : cosim.trace.TraceInfo, optional
        Its `trace_info`, if the caller has it.

    Returns
    -------
    list of dict
        One per ``/links/...`` channel with record fields (`cosim.links.record_fields`):
        ``topic``; ``delivered`` (distinct samples delivered: a sample shows at every step
        until the next arrives, so records are told apart by their ``sent_step``),
        ``delay_min_ns``, ``delay_p50_ns``, ``delay_p99_ns``, ``delay_max_ns`` over them
        (None if none arrived); with loss ``loss_share`` (lost / sent at the last record)
        and ``longest_burst`` (most samples lost in a row, the largest ``dropped``).
        Then one per ``/transport/<link>`` channel (realtime runs): ``topic``,
        ``messages`` and ``latency_p50_ns``, ``latency_p99_ns``, ``latency_max_ns`` over the
        paced steps' messages: a step-0 sample is sent before the common start instant t0
        and taken at the receiver's first paced step, so its latency is mostly the start
        margin (about 0.5 s), not the transport's. Steps a ``record.every`` > 1 skips are not seen.
    """
    from .trace import read_columns, trace_info

    info = info or trace_info(path)
    links = [tp for tp, ch in sorted(info.channels.items())
             if tp.startswith("/links/") and {"sent_step", "delay_ns"} <= set(ch.fields)]
    transports = sorted(tp for tp, ch in info.channels.items()
                        if tp.startswith("/transport/") and {"latency_ns", "latency"} & set(ch.fields))
    wanted = {tp: [f for f in ("sent_step", "delay_ns", "dropped", "n_sent", "n_dropped") if f in info.channels[tp].fields]
              for tp in links}
    wanted.update({tp: [f for f in ("sent_step", "latency_ns", "latency") if f in info.channels[tp].fields]
                   for tp in transports})
    columns = read_columns(path, wanted)
    rows: dict[str, dict] = {}
    latency: dict[str, np.ndarray] = {}
    for topic in transports:   # latency_ns (integers); traces before it: latency in s
        _, values = columns[topic]
        lat = values["latency_ns"] if "latency_ns" in values else values["latency"] * 1e9
        latency[topic] = lat[values["sent_step"] >= 1] if "sent_step" in values else lat  # step 0: before t0
    for topic in links:
        _, values = columns[topic]
        sent, delay = values["sent_step"], values["delay_ns"]
        arrived = sent >= 0       # a sample shows at every step until the next: the distinct ones by sent_step
        sent, delay = sent[arrived], delay[arrived]
        new = np.ones(len(sent), dtype=bool)
        new[1:] = sent[1:] != sent[:-1]
        last = {f: float(values[f][-1]) for f in ("n_sent", "n_dropped") if f in values and len(values[f])}
        rows[topic] = {"delay": delay[new], "last": last or None,
                       "burst": float(np.max(values["dropped"], initial=0.0)) if "dropped" in values else 0.0}
    out: list[dict[str, object]] = []
    for topic in links:
        r = rows[topic]
        d = np.asarray(r["delay"], dtype=float)
        row: dict[str, object] = {"topic": topic, "delivered": int(d.size)}
        for name, q in (("min", 0), ("p50", 50), ("p99", 99), ("max", 100)):
            row[f"delay_{name}_ns"] = float(np.percentile(d, q)) if d.size else None
        if {"n_sent", "n_dropped"} <= set(info.channels[topic].fields):      # a lossy link's record
            last = r["last"] or {"n_sent": 0, "n_dropped": 0}
            row["loss_share"] = last["n_dropped"] / last["n_sent"] if last["n_sent"] else 0.0
            row["longest_burst"] = int(r["burst"])
        out.append(row)
    for topic in transports:
        lat = np.asarray(latency[topic], dtype=float)
        row = {"topic": topic, "messages": len(columns[topic][0])}
        for name, q in (("p50", 50), ("p99", 99), ("max", 100)):
            row[f"latency_{name}_ns"] = float(np.percentile(lat, q)) if lat.size else None
        out.append(row)
    return out


@dataclass
class Verdict:
    """What a scenario's ``metrics:`` say of one run (`evaluate_metrics`).

    Attributes
    ----------
    values : dict
        ``"<metric> <quantity>"`` -> value, in the metrics' order (the columns of summary.csv).
    units : dict
        The same keys -> unit ("" for a ratio or a count).
    unstable : str
        Why a growth metric calls the run `unstable` ("" if none does).
    notes : list of str
        Metrics that could not be computed (a run that stopped before their ``from``).
    """

    values: dict[str, float] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    unstable: str = ""
    notes: list[str] = field(default_factory=list)


def _metric_series(path, info, ep, cache: dict) -> tuple[np.ndarray, np.ndarray, str]:
    """Times, values and unit of a metric's ``instance.field`` or ``instance.field[i]`` in a trace.

    ``cache``: (topic, field) -> (t, y) already read, so metrics on one field read the trace once.
    """
    topic, field_ = signal_channel(info, f"{ep.instance}.{ep.port}")
    if (topic, field_) not in cache:
        cache[(topic, field_)] = read_series(path, topic, field_)
    t, y = cache[(topic, field_)]
    width = y.shape[1] if y.ndim == 2 else 1
    if ep.element is not None:
        y = y[:, ep.element - 1] if y.ndim == 2 else y
    units = info.channels[topic].units.get(field_, "")
    parts = units.split(", ")
    if ep.element and len(parts) > 1:   # one unit per element, or (a mixed chain's "rad, m") a list of kinds
        units = parts[ep.element - 1] if len(parts) == width else ""
    return t, y, units


def _on_common_times(series: dict[str, tuple[np.ndarray, np.ndarray, str]]) -> dict:
    """A metric's signals at the times all of them have (a distributed run's processes may have
    recorded different numbers of steps: one that stopped or diverged first has fewer)."""
    times = [t for t, _, _ in series.values()]
    if len(times) < 2 or all(len(t) == len(times[0]) and np.array_equal(t, times[0]) for t in times[1:]):
        return series
    common = functools.reduce(np.intersect1d, times)
    return {role: (common, y[np.searchsorted(t, common)], unit) for role, (t, y, unit) in series.items()}


def evaluate_metrics(scenario, path: str | Path, *, info=None) -> Verdict:
    """Judge a run by its scenario's ``metrics:``, from its trace (docs/scenarios.md, Metrics).

    Parameters
    ----------
    scenario : cosim.scenario.Scenario
        The scenario the run ran (with its overrides).
    path : path
        The run's trace; a diverged run's trace is judged up to the step it stopped at.
    info : cosim.trace.TraceInfo, optional
        Its `trace_info`, if the caller has it.

    Returns
    -------
    Verdict
        Every metric's values; ``unstable`` says which growth metric found growth; a metric
        with no sample from its ``from`` on (the run stopped before) has no values and a note.

    Raises
    ------
    CosimError
        A metric's signal is not in the trace.
    """
    from .trace import trace_info

    info = info or trace_info(path)
    verdict = Verdict()
    needed: dict[str, list[str]] = {}     # every metric's (topic, field), read in one pass
    for m in scenario.metrics:
        for _, ep in m.signals:
            topic, field_ = signal_channel(info, f"{ep.instance}.{ep.port}")
            needed.setdefault(topic, []).append(field_)
    read: dict = read_fields(path, needed) if needed else {}
    for m in scenario.metrics:
        series = _on_common_times({role: _metric_series(path, info, ep, read) for role, ep in m.signals})
        t, y, unit = series["force" if m.kind == "passivity" else "signal"]
        keep = t >= m.start_s
        if not np.any(keep):
            verdict.notes.append(f"metric {m.name!r}: no sample from t = {m.start_s:g} s on (the run stopped at "
                                 f"t = {t[-1] if len(t) else 0:g} s)")
            continue
        t, y = t[keep], y[keep]
        out: dict[str, tuple[float, str]] = {}
        if m.kind == "tracking":
            rms, worst = tracking_error(series["reference"][1][keep], y)
            out = {"rms": (rms, unit), "max": (worst, unit)}
        elif m.kind == "peak":
            out = {"peak": (float(np.max(np.abs(y))), unit)}
        elif m.kind == "step":
            final = float(y[-1]) if m.target is None else m.target
            info_ = _step_info(t - t[0], y, initial=float(y[0]), final=final, band=m.band)
            out = {"overshoot": (float(info_["Overshoot"]) / 100.0, ""),
                   "settling_time": (float(info_["SettlingTime"]), "s")}
        elif m.kind == "steady_state":
            target = 0.0 if m.target is None else m.target
            out = {"error": (float(target - steady_state(t, y, window=m.window_s)), unit)}
        elif m.kind == "passivity":
            energy = passivity_observer(t, y, series["velocity"][1][keep])
            out = {"energy": (float(energy[-1]), "J"), "energy_min": (float(energy.min()), "J")}
        elif m.kind == "final":
            out = {"value": (float(y[-1]), unit), "change": (float(y[-1] - y[0]), unit)}
        elif m.kind == "mean":  # a vector signal: of its norm
            mag = np.linalg.norm(y, axis=1) if y.ndim == 2 else y
            out = {"mean": (float(np.mean(mag)), unit), "max": (float(np.max(mag)), unit)}
        elif m.kind == "growth":
            grows, best = envelope_growth(t, y, window=m.window_s, cycles=m.cycles, ratio=m.ratio)
            out = {"envelope_ratio": (best, ""), "grows": (1.0 if grows else 0.0, "")}
            if grows and not verdict.unstable:
                verdict.unstable = (f"metric {m.name!r}: the envelope of {m.signal('signal')} grew in "
                                    f"{m.cycles} windows of {m.window_s:g} s in a row, by {best:.3g}x "
                                    f"(>= {m.ratio:g}x)")
        for q, (value, u) in out.items():
            verdict.values[f"{m.name} {q}"] = value
            verdict.units[f"{m.name} {q}"] = u
    return verdict


def judge_run(scenario, result) -> Verdict | None:
    """Evaluate a finished run's ``metrics:`` and give it the status they call for.

    Parameters
    ----------
    scenario : cosim.scenario.Scenario
        The scenario it ran.
    result : cosim.orchestrator.RunResult
        How it ended (a diverged run's too: ``Diverged.result``); if a growth metric
        finds growth, its ``status`` becomes the one of ``unstable`` and the loop's
        status that takes precedence (`cosim.errors.worst_status`: ``diverged`` stays
        ``diverged``) and the reason is added to its ``message``.

    Returns
    -------
    Verdict or None
        None if the scenario has no metrics or the run wrote no trace.
    """
    from .errors import worst_status

    if not scenario.metrics or not result.trace_path:
        return None
    verdict = evaluate_metrics(scenario, result.trace_path)
    if verdict.unstable:
        status = worst_status(result.status, "unstable")
        if status != result.status:
            result.status = status
            result.message = "; ".join(filter(None, [result.message, verdict.unstable]))
    return verdict


def judge_trace(path: str | Path, *, info=None) -> Verdict | None:
    """Judge a trace by the ``metrics:`` of the scenario it ran (its ``effective_scenario`` metadata).

    Returns
    -------
    Verdict or None
        None if the trace holds no effective scenario (written before it was recorded) or
        its scenario has no metrics.

    Raises
    ------
    CosimError
        The recorded scenario no longer loads here (e.g. a replay file it names is gone).
    """
    from .scenario import parse_scenario
    from .trace import trace_info

    info = info or trace_info(path)
    meta = info.metadata.get("cosim", {})
    if not meta.get("effective_scenario"):
        return None
    scenario = parse_scenario(meta["effective_scenario"], file=meta.get("scenario_file", "<string>"))
    return evaluate_metrics(scenario, path, info=info) if scenario.metrics else None
