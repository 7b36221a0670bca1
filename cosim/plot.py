"""Plots of trace signals against simulated time, one panel per signal, one line per trace.

Index: `plot_signals`.

`cosim trace plot A.mcap [B.mcap ...] --signal mass.x --signal adm.F` draws each
signal of every trace given, so runs of a sweep, or an inline and a lockstep run
of one scenario, are compared on the same axes. Signals are named as
`cosim.metrics.signal_channel` says; units come from the channels' schemas.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np


def plot_signals(paths: Sequence[str | Path], signals: Sequence[str], *, out: str | Path,
                 start_s: float | None = None, end_s: float | None = None,
                 labels: Sequence[str] | None = None, focus: Sequence[bool] | None = None):
    """Plot ``signals`` of every trace in ``paths`` and write a PNG.

    Parameters
    ----------
    paths : sequence of path
        MCAP traces (finished or not).
    signals : sequence of str
        ``instance.field`` or ``/topic.field``; a vector field draws one line per element.
    out : path
        The PNG to write.
    start_s, end_s : float, optional
        Simulated time window, s (the whole trace by default).
    labels : sequence of str, optional
        One legend label per trace (default: the file names, when there are several).
    focus : sequence of bool, optional
        One per trace: the traces whose values set each panel's y range (default: all).
        The others are drawn dashed and may leave the panel, so that a sweep's diverged
        run does not flatten the runs being compared.

    Returns
    -------
    matplotlib.figure.Figure
        The figure (already saved), for a caller that adds to it.

    Raises
    ------
    CosimError
        A trace is missing, or a signal is not in a trace.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .errors import CosimError
    from .metrics import read_series, signal_channel
    from .trace import trace_info

    if not signals:
        raise CosimError("nothing to plot", fix="give at least one --signal INSTANCE.FIELD, e.g. --signal mass.x")
    infos = [trace_info(p) for p in paths]
    if labels is None:
        labels = [Path(info.path).stem for info in infos] if len(infos) > 1 else [None]
    elif len(labels) != len(infos):
        raise ValueError(f"{len(labels)} labels for {len(infos)} traces")
    focus = [True] * len(infos) if focus is None else list(focus)
    if len(focus) != len(infos):
        raise ValueError(f"{len(focus)} focus flags for {len(infos)} traces")
    channels = [[signal_channel(info, sig) for sig in signals] for info in infos]   # all checked first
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
    fig, axes = plt.subplots(len(signals), 1, sharex=True, squeeze=False,
                             figsize=(8.0, 2.2 + 1.8 * len(signals)))
    for row, sig in enumerate(signals):
        ax = axes[row][0]
        unit = ""
        lo, hi = np.inf, -np.inf
        for info, chans, label, focused in zip(infos, channels, labels, focus):
            topic, field = chans[row]
            unit = unit or info.channels[topic].units.get(field, "")
            t, y = read_series(info.path, topic, field, start_ns=start_ns, end_ns=end_ns)
            style = "-" if focused else "--"
            if focused and y.size:
                finite = y[np.isfinite(y)]
                if finite.size:
                    lo, hi = min(lo, float(finite.min())), max(hi, float(finite.max()))
            if y.ndim == 2:
                for i in range(y.shape[1]):
                    ax.plot(t, y[:, i], style, label=f"{label + ' ' if label else ''}{field}[{i + 1}]")
            else:
                ax.plot(t, y, style, label=label)
        if not all(focus) and lo <= hi:
            pad = 0.05 * (hi - lo) or 0.05 * abs(hi) or 1e-12
            ax.set_ylim(lo - pad, hi + pad)
        ax.set_ylabel(f"{sig}" + (f" [{unit}]" if unit else ""))
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[1]:
            ax.legend(fontsize="small")
    axes[-1][0].set_xlabel("simulated time [s]")
    fig.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return fig
