"""Network link models: delay lines in simulated time, seeded, allocation-free.

Index:

- `LinkSpec` -- the immutable description of one link, from the scenario.
- `link_spec_from_yaml(value, *, base_dir)` -- parse a scenario's ``link:`` value.
- `Link` -- the run state of one link (one direction of one connection).
- `LinkBank` -- the constant-delay links of a step loop, pushed and released together in C.
- `make_links(wiring, h_ns)`, `make_link(link_wiring, h_ns)` -- the one place links are made.
- `Sample` -- (value, sim send time ns, sequence number), what a link carries.
- `link_seed(scenario_seed, *, index, own_seed)` -- the seed of one link.
- `remaining_delay_ns(delay_ns, *, measured_ns)` -- realtime compensation.
- `record_fields(spec, *, record)` -- the per-step record fields a link writes next to its value.
- `transport_messages(latencies, *, h_ns)` -- a realtime link's ``/transport/<link>`` messages, integer ns.
- `write_transport_channel(writer, name, latencies, *, h_ns)` -- those messages into a trace.

All times are integer nanoseconds. A sample pushed at step ``k`` has the send
time ``k * h_ns``; a delay ``d_ns`` becomes ``ceil(d_ns / h_ns)`` steps,
computed with integers, so it lands on the step grid and never one step late
from float rounding (35 ms at h = 0.7 ms is exactly 50 steps).

See docs/links.md for the YAML reference.
"""

from __future__ import annotations

import bisect
import csv
import ctypes
import functools
import math
import os
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

__all__ = [
    "LinkSpec",
    "Link",
    "LinkBank",
    "Sample",
    "link_spec_from_yaml",
    "link_seed",
    "remaining_delay_ns",
    "ceil_steps",
    "record_fields",
    "transport_messages",
    "TRANSPORT_FIELDS",
    "write_transport_channel",
]

#: A normal jitter is truncated at this many standard deviations, so the
#: delay is bounded and the link's lookahead (its minimum delay) is known.
NORMAL_JITTER_BOUND = 3.0


class Sample(NamedTuple):
    """One message on a link.

    Attributes
    ----------
    value : numpy.ndarray, shape (width,)
        The payload, in the port's SI unit.
    t_send_ns : int
        Simulation time at which it was sent, ns (``k * h_ns``).
    seq : int
        Sequence number, 0 for the first sample pushed into the link.
    """

    value: np.ndarray
    t_send_ns: int
    seq: int


def ceil_steps(delay_ns: int, h_ns: int) -> int:
    """Return ``ceil(delay_ns / h_ns)`` with integer arithmetic.

    Parameters
    ----------
    delay_ns : int
        A delay, ns (>= 0).
    h_ns : int
        The macro step, ns (> 0).

    Returns
    -------
    int
        The number of whole steps, never one too many from float rounding.
    """
    return -(-int(delay_ns) // int(h_ns))


@dataclass(frozen=True)
class LinkSpec:
    """The immutable description of one network link.

    Attributes
    ----------
    delay_ns : int
        Base delay, ns. Added to the profile or replayed delay if one is given.
    jitter_ns : int
        Jitter, ns: the half-width of a uniform jitter, or the standard
        deviation of a normal jitter (truncated at ``NORMAL_JITTER_BOUND``
        standard deviations).
    distribution : str
        ``"uniform"`` or ``"normal"``.
    reorder : bool
        If False (default) a sample is never released before the one sent
        before it; if True jitter may reorder samples.
    loss : str
        ``"none"``, ``"bernoulli"`` or ``"gilbert_elliott"``.
    loss_p : float
        Bernoulli: the loss probability. Gilbert-Elliott: the probability of
        going from the good to the bad state, per sample.
    loss_r : float
        Gilbert-Elliott: the probability of going from bad to good, per sample.
    loss_bad : float
        Gilbert-Elliott: the loss probability in the bad state (netem's 1-h).
    loss_good : float
        Gilbert-Elliott: the loss probability in the good state (netem's 1-k).
    profile : tuple of (int, int)
        Time-varying delay: (t_ns, delay_ns) points, t strictly increasing.
    replay : str
        The CSV file the profile was read from ("" if none), for the record.
    interpolation : str
        ``"step"`` (a delay holds until the next point) or ``"linear"``.
    noise_std : tuple of float
        Additive Gaussian noise: one standard deviation (in the port's unit)
        for every element, or one per element; ``()`` for no noise.
    compensate : bool
        Realtime mode only: subtract the measured transport latency from the
        injected delay, so the total equals the scenario's delay.
    seed : int or None
        The link's own seed, combined with the scenario seed by `link_seed`.
    """

    delay_ns: int
    jitter_ns: int = 0
    distribution: str = "uniform"
    reorder: bool = False
    loss: str = "none"
    loss_p: float = 0.0
    loss_r: float = 1.0
    loss_bad: float = 1.0
    loss_good: float = 0.0
    profile: tuple[tuple[int, int], ...] = ()
    replay: str = ""
    interpolation: str = "step"
    noise_std: tuple[float, ...] = ()
    compensate: bool = False
    seed: int | None = None

    @property
    def is_constant(self) -> bool:
        """True if every sample gets the same delay and nothing random happens."""
        return (self.jitter_ns == 0 and self.loss == "none" and not self.profile
                and not self.noise_std)

    def _jitter_reach_ns(self) -> int:
        if self.distribution == "normal":
            return int(math.ceil(NORMAL_JITTER_BOUND * self.jitter_ns))
        return self.jitter_ns

    def min_delay_ns(self) -> int:
        """Return the smallest delay the link can ever apply, ns."""
        base = self.delay_ns + (min(d for _, d in self.profile) if self.profile else 0)
        return max(0, base - self._jitter_reach_ns())

    def max_delay_ns(self) -> int:
        """Return the largest delay the link can ever apply, ns."""
        base = self.delay_ns + (max(d for _, d in self.profile) if self.profile else 0)
        return base + self._jitter_reach_ns()

    def min_delay_steps(self, h_ns: int) -> int:
        """Return the link's lookahead: its smallest delay in whole steps.

        Parameters
        ----------
        h_ns : int
            The macro step, ns.

        Returns
        -------
        int
            ``ceil(min_delay_ns / h_ns)``; 0 means a zero-delay link (the
            receiver must wait for the sender within the same step).
        """
        return ceil_steps(self.min_delay_ns(), h_ns)

    def max_delay_steps(self, h_ns: int) -> int:
        """Return the largest delay in whole steps (sizes the ring buffer)."""
        return ceil_steps(self.max_delay_ns(), h_ns)

    @functools.cached_property
    def _profile_times(self) -> tuple[int, ...]:
        return tuple(t for t, _ in self.profile)

    def delay_at_ns(self, t_ns: int) -> int:
        """Return the deterministic part of the delay for a sample sent at t_ns.

        Parameters
        ----------
        t_ns : int
            Simulation send time, ns.

        Returns
        -------
        int
            ``delay_ns`` plus the profile's delay at ``t_ns`` (held before the
            first and after the last point), ns, before jitter.
        """
        if not self.profile:
            return self.delay_ns
        i = bisect.bisect_right(self._profile_times, t_ns) - 1
        if i < 0:
            return self.delay_ns + self.profile[0][1]
        t0, d0 = self.profile[i]
        if self.interpolation == "step" or i + 1 >= len(self.profile):
            return self.delay_ns + d0
        t1, d1 = self.profile[i + 1]
        return self.delay_ns + d0 + (d1 - d0) * (t_ns - t0) // (t1 - t0)


# --------------------------------------------------------------------------- YAML

_FIELDS = ("delay", "jitter", "distribution", "reorder", "loss", "profile", "replay",
           "interpolation", "noise", "compensate", "seed")
_LOSS_FIELDS = ("model", "p", "r", "loss_bad", "loss_good")


def _seconds_to_ns(value: object, field: str, *, allow_negative: bool = False) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{field}: expected a number of seconds, found {value!r}; "
                         f"write e.g. 0.035 for 35 ms")
    if not math.isfinite(value):
        raise ValueError(f"{field}: {value!r} is not finite; give a finite number of seconds")
    if value < 0 and not allow_negative:
        raise ValueError(f"{field}: {value!r} s is negative; a delay is >= 0 s")
    return round(value * 1e9)


def _probability(value: object, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{field}: expected a probability, found {value!r}; "
                         f"give a number between 0 and 1")
    if not 0.0 <= value <= 1.0:
        hint = f" (did you mean {value / 100:g}, i.e. {value:g} %?)" if 1 < value <= 100 else ""
        raise ValueError(f"{field}: {value!r} is not a probability{hint}; "
                         f"give a number between 0 and 1")
    return float(value)


def _bool(value: object, field: str) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{field}: expected true or false, found {value!r}; write true or false")
    return value


def _choice(value: object, field: str, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ValueError(f"{field}: {value!r} is not known; valid values are "
                         + ", ".join(choices))
    return str(value)


def _parse_loss(value: object) -> dict[str, object]:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        p = _probability(value, "loss")
        return {"loss": "bernoulli" if p > 0 else "none", "loss_p": p}
    if not isinstance(value, dict):
        raise ValueError(f"loss: expected a probability or a mapping, found {value!r}; "
                         f"write e.g. loss: 0.01 or loss: {{model: gilbert_elliott, p: 0.01, r: 0.3}}")
    for key in value:
        if key not in _LOSS_FIELDS:
            raise ValueError(f"loss.{key}: unknown field; valid fields are "
                             + ", ".join(_LOSS_FIELDS))
    model = _choice(value.get("model", "bernoulli"), "loss.model",
                    ("bernoulli", "gilbert_elliott"))
    if "p" not in value:
        raise ValueError("loss.p: missing; give the loss probability (bernoulli) or the "
                         "good-to-bad transition probability (gilbert_elliott)")
    p = _probability(value["p"], "loss.p")
    if model == "bernoulli":
        for key in ("r", "loss_bad", "loss_good"):
            if key in value:
                raise ValueError(f"loss.{key}: only used by model: gilbert_elliott; "
                                 f"remove it or set model: gilbert_elliott")
        return {"loss": "bernoulli" if p > 0 else "none", "loss_p": p}
    if "r" not in value:
        raise ValueError("loss.r: missing; give the bad-to-good transition probability per "
                         "sample (mean burst length is 1/r samples)")
    r = _probability(value["r"], "loss.r")
    if r == 0:
        raise ValueError("loss.r: 0 would keep the link in the bad state forever; "
                         "give 0 < r <= 1")
    return {"loss": "gilbert_elliott", "loss_p": p, "loss_r": r,
            "loss_bad": _probability(value.get("loss_bad", 1.0), "loss.loss_bad"),
            "loss_good": _probability(value.get("loss_good", 0.0), "loss.loss_good")}


def _parse_points(rows: list, field: str) -> tuple[tuple[int, int], ...]:
    points: list[tuple[int, int]] = []
    for i, row in enumerate(rows):
        if not isinstance(row, (list, tuple)) or len(row) != 2:
            raise ValueError(f"{field}[{i}]: expected a [t, delay] pair in seconds, found "
                             f"{row!r}; write e.g. [0.5, 0.020]")
        t = _seconds_to_ns(row[0], f"{field}[{i}].t")
        d = _seconds_to_ns(row[1], f"{field}[{i}].delay")
        if points and t <= points[-1][0]:
            raise ValueError(f"{field}[{i}]: time {row[0]!r} s does not increase; "
                             f"list the points in strictly increasing time")
        points.append((t, d))
    if not points:
        raise ValueError(f"{field}: empty; give at least one [t, delay] point")
    return tuple(points)


def _read_replay_csv(path: str, field: str) -> tuple[tuple[int, int], ...]:
    """The ``(t_ns, delay_ns)`` points of a replay CSV; a problem names ``path:line``.

    Lines: an optional header first (``t,delay``), ``#`` comments and blank lines
    anywhere, otherwise exactly two numbers, t and delay in seconds, t strictly
    increasing, delay >= 0.
    """
    try:
        with open(path, newline="", encoding="utf-8") as f:
            lines = list(enumerate(csv.reader(f), start=1))
    except OSError as exc:
        raise ValueError(f"{field}: cannot read {path!r} ({exc.strerror}); give the path of a CSV "
                         f"file with columns t, delay (seconds), relative to the scenario's folder")
    except (UnicodeDecodeError, csv.Error) as exc:
        what = "is not UTF-8 text" if isinstance(exc, UnicodeDecodeError) else f"is not a CSV file ({exc})"
        raise ValueError(f"{field}: {path} {what}; give a text file of lines t, delay in seconds "
                         f"(e.g. 0.5,0.020)") from None
    points: list[tuple[int, int]] = []
    seen_data = False
    for line, row in lines:
        cells = [c.strip() for c in row]
        if not any(cells) or cells[0].startswith("#"):
            continue
        where = f"{field}: {path}:{line}"
        try:
            t, d = (float(c) for c in cells) if len(cells) == 2 else (None, None)
        except ValueError:
            t = d = None
        if t is None:
            if not seen_data and not points:
                seen_data = True      # the first non-comment line may be a header such as "t,delay"
                continue
            raise ValueError(f"{where}: {','.join(row)!r} is not two numbers; every line after the "
                             f"header holds t, delay in seconds (e.g. 0.5,0.020)")
        seen_data = True
        if t < 0:
            raise ValueError(f"{where}: t = {t:g} s is negative; times start at 0 s or later")
        t_ns = _seconds_to_ns(t, f"{where}: t")
        d_ns = _seconds_to_ns(d, f"{where}: delay")
        if points and t_ns <= points[-1][0]:
            raise ValueError(f"{where}: t = {t:g} s does not increase (the delay before is at "
                             f"t = {points[-1][0] / 1e9:g} s); list the delays in strictly increasing time")
        points.append((t_ns, d_ns))
    if not points:
        raise ValueError(f"{field}: {path}: no delays in the file; give lines t, delay in seconds "
                         f"(an optional header t,delay first)")
    return tuple(points)


def link_spec_from_yaml(value: object, *, base_dir: str) -> LinkSpec:
    """Build a `LinkSpec` from a scenario's ``link:`` value.

    Parameters
    ----------
    value : float or dict
        A number (a constant delay in seconds) or a mapping with the fields
        of docs/links.md (delay, jitter, distribution, reorder, loss, profile,
        replay, interpolation, noise, compensate, seed). Times are seconds.
    base_dir : str
        The scenario's folder; a ``replay`` path is relative to it.

    Returns
    -------
    LinkSpec
        Times converted once to integer ns with ``round(value * 1e9)``.

    Raises
    ------
    ValueError
        ``"<field>: <what is wrong>; <what would be valid>"`` for the first
        bad field (the scenario loader adds file:line).
    """
    if value is None:
        return LinkSpec(delay_ns=0)
    if not isinstance(value, dict):
        return LinkSpec(delay_ns=_seconds_to_ns(value, "delay"))
    for key in value:
        if key not in _FIELDS:
            raise ValueError(f"{key}: unknown link field; valid fields are " + ", ".join(_FIELDS))
    kw: dict[str, object] = {"delay_ns": _seconds_to_ns(value.get("delay", 0.0), "delay")}
    if "jitter" in value:
        kw["jitter_ns"] = _seconds_to_ns(value["jitter"], "jitter")
    if "distribution" in value:
        kw["distribution"] = _choice(value["distribution"], "distribution", ("uniform", "normal"))
    if "reorder" in value:
        kw["reorder"] = _bool(value["reorder"], "reorder")
    if "loss" in value:
        kw.update(_parse_loss(value["loss"]))
    if "profile" in value and "replay" in value:
        raise ValueError("replay: given together with profile; keep one of them")
    if "profile" in value:
        if not isinstance(value["profile"], list):
            raise ValueError(f"profile: expected a list of [t, delay] pairs, found "
                             f"{value['profile']!r}; write e.g. [[0, 0.01], [5, 0.05]]")
        kw["profile"] = _parse_points(value["profile"], "profile")
    if "replay" in value:
        if not isinstance(value["replay"], str):
            raise ValueError(f"replay: expected a CSV path, found {value['replay']!r}; "
                             f"write e.g. replay: delays.csv")
        path = os.path.join(base_dir, value["replay"])
        kw["profile"] = _read_replay_csv(path, "replay")
        kw["replay"] = path
    if "interpolation" in value:
        if "profile" not in kw:
            raise ValueError("interpolation: only used with profile or replay; remove it")
        kw["interpolation"] = _choice(value["interpolation"], "interpolation", ("step", "linear"))
    if "noise" in value:
        noise = value["noise"]
        if isinstance(noise, dict):
            if set(noise) != {"std"}:
                raise ValueError(f"noise: expected {{std: ...}}, found {noise!r}; "
                                 f"write noise: 0.001 or noise: {{std: [0.001, 0.002]}}")
            noise = noise["std"]
        stds = noise if isinstance(noise, list) else [noise]
        for i, s in enumerate(stds):
            if isinstance(s, bool) or not isinstance(s, (int, float)) or not math.isfinite(s) or s < 0:
                raise ValueError(f"noise: standard deviation {s!r} is not a finite number >= 0; "
                                 f"give one std (in the port's unit) or one per element")
        if any(s > 0 for s in stds):
            kw["noise_std"] = tuple(float(s) for s in stds)
    if "compensate" in value:
        kw["compensate"] = _bool(value["compensate"], "compensate")
    if "seed" in value:
        seed = value["seed"]
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed: expected an integer >= 0, found {seed!r}; write e.g. seed: 7")
        kw["seed"] = seed
    return LinkSpec(**kw)


def link_seed(scenario_seed: int, *, index: int, own_seed: int | None) -> int:
    """Return the seed of one link from the scenario seed.

    Parameters
    ----------
    scenario_seed : int
        The scenario's ``seed``.
    index : int
        The connection's index in the scenario (used when it has no own seed).
    own_seed : int or None
        The link's ``seed:`` field, if any.

    Returns
    -------
    int
        A 64-bit seed; different links get independent streams, and a link
        with its own seed keeps it when connections are added or reordered.
    """
    key = [scenario_seed, 1, own_seed] if own_seed is not None else [scenario_seed, 0, index]
    return int(np.random.SeedSequence(key).generate_state(1, np.uint64)[0])


def remaining_delay_ns(delay_ns: int, *, measured_ns: int) -> int:
    """Return the delay still to inject after a measured transport latency.

    Parameters
    ----------
    delay_ns : int
        The delay the scenario asks for (this sample's, after jitter), ns.
    measured_ns : int
        The transport latency measured for this message (receive wall time
        minus send wall time), ns.

    Returns
    -------
    int
        ``max(0, delay_ns - measured_ns)``: with ``compensate: true`` the
        injected delay plus the real latency equals the scenario's delay,
        unless the network alone is already slower (then 0 is injected and
        the excess is the network's).
    """
    return max(0, int(delay_ns) - int(measured_ns))


#: What a recorded link writes next to its value, per step: the delay (ns) the delivered
#: sample really had, in whole steps, and the step it was sent at (both -1 until the first
#: sample is due: the initial fill is the first value, before its time).
DELIVERY_FIELDS = ("delay_ns", "sent_step")
#: ... and a link with loss: the samples lost in a row up to the newest one sent (0: it got
#: through; so nonzero flags a loss and its value is the burst so far), the samples lost and
#: the samples sent so far.
LOSS_FIELDS = ("dropped", "n_dropped", "n_sent")


def record_fields(spec: LinkSpec, *, record: bool) -> tuple[str, ...]:
    """The record fields a link writes into the Y slots after its value (docs/traces.md, Links).

    Parameters
    ----------
    spec : LinkSpec
        The link.
    record : bool
        False for a zero-delay hop between processes, which models no network and records nothing.

    Returns
    -------
    tuple of str
        `DELIVERY_FIELDS`, plus `LOSS_FIELDS` if the link loses samples; () if not recorded.
    """
    if not record:
        return ()
    return DELIVERY_FIELDS + (LOSS_FIELDS if spec.loss != "none" else ())


#: The fields of a realtime run's ``/transport/<link>`` messages, integer ns.
TRANSPORT_FIELDS = ("sent_step", "sent_wall_ns", "received_wall_ns", "latency_ns")


def transport_messages(latencies, *, h_ns: int, sent_offset_ns: int = 0, received_offset_ns: int = 0):
    """The ``/transport/<link>`` messages of a realtime link, from its receiver's latency record.

    Parameters
    ----------
    latencies : sequence of int
        Flat (k at receipt, sent step, send wall ns, receive wall ns), four per message
        (`cosim.node`'s ``_Incoming.latencies``).
    h_ns : int
        The macro step, ns.
    sent_offset_ns, received_offset_ns : int
        The sender's and the receiver's clock offsets (ns, measured at READY), subtracted
        so that both wall times are on the orchestrator's clock.

    Yields
    ------
    (int, int, tuple of int)
        Log time (``k * h_ns``: the step that first saw the message), publish time (the
        receive wall time) and the `TRANSPORT_FIELDS` values, all integers, so a wall time
        keeps its last nanosecond (a float of ``time.time_ns()`` has a resolution of 256 ns).
        The sent step joins a message to the link channel's ``sent_step``.
    """
    it = iter(latencies)
    for k, sent_step, sent, received in zip(it, it, it, it):
        sent, received = int(sent) - sent_offset_ns, int(received) - received_offset_ns
        yield int(k) * h_ns, received, (int(sent_step), sent, received, received - sent)


def write_transport_channel(writer, name: str, latencies, *, h_ns: int, sent_offset_ns: int = 0,
                            received_offset_ns: int = 0) -> None:
    """Write a realtime link's ``/transport/<name>`` channel: one message per `transport_messages` item.

    Parameters
    ----------
    writer : cosim.trace.TraceWriter
        The receiving process's trace.
    name : str
        The link's name (``src/port/dst/port``, as its ``/links/`` channel).
    latencies : sequence of int
        As `transport_messages` takes them.
    h_ns : int
        The macro step, ns.
    sent_offset_ns, received_offset_ns : int
        As `transport_messages` takes them.
    """
    cid, layout = writer.add_channel(f"/transport/{name}", TRANSPORT_FIELDS, [1] * len(TRANSPORT_FIELDS),
                                     ["", "ns", "ns", "ns"], kinds=["integer"] * len(TRANSPORT_FIELDS))
    for log_ns, publish_ns, values in transport_messages(latencies, h_ns=h_ns, sent_offset_ns=sent_offset_ns,
                                                         received_offset_ns=received_offset_ns):
        writer.write(cid, log_ns, layout.pack(values), publish_ns)


# --------------------------------------------------------------------------- run state

class Link:
    """The run state of one link: one direction of one connection.

    A ring of ``max_delay_steps + 1`` slots indexed by arrival step holds the
    newest sample arriving at each future step; `push` writes a sample into
    the slot of its arrival step, `release` reads the slot of the current
    step. Everything is allocated here; the constant-delay path then
    allocates nothing per step.

    Parameters
    ----------
    spec : LinkSpec
        The link's description.
    h_ns : int
        The macro step, ns.
    width : int
        The number of float64 elements of a sample.
    seed : int
        Seeds the link's generators (see `link_seed`); jitter, loss and noise
        draw from three independent streams spawned from it, so enabling
        noise does not change which samples are lost.
    record : bool
        Write `record_fields` into the slots after the value: `release`'s ``out`` is
        then ``width + len(record_fields(spec, record=True))`` long. The delivery
        fields travel in the ring with the value (one copy on release); a lossy
        link also writes its loss counters on every release.

    Notes
    -----
    Call order per step ``k`` (k = 0, 1, 2, ... without gaps for `release`):
    ``push(k, v)`` if the sender produced a sample at step k (senders slower
    than the step may skip steps), then ``release(k, out)``. Initial fill:
    the first `release` after the first `push` writes the first value ever
    pushed (before loss and noise) and returns True, so a receiver never
    starts from garbage; the orchestrator calls ``push(0, v0)`` before
    ``release(0, ...)`` for plant-sourced links.
    """

    def __init__(self, spec: LinkSpec, *, h_ns: int, width: int, seed: int, record: bool = False) -> None:
        if h_ns <= 0:
            raise ValueError(f"h_ns: {h_ns} is not positive; give the macro step in ns")
        if spec.noise_std and len(spec.noise_std) not in (1, width):
            # a user error the scenario check does not catch yet (it needs the port's size):
            # a CosimError, so that `cosim run` prints it instead of a traceback
            from .errors import CosimError

            raise CosimError(f"link noise: {len(spec.noise_std)} standard deviations "
                             f"{list(spec.noise_std)} for a port of {width} element(s)",
                             fix=f"give one standard deviation, or {width} (one per element)")
        self.spec = spec
        self.h_ns = int(h_ns)
        self.width = int(width)
        self._cap = spec.max_delay_steps(h_ns) + 1
        self.record = bool(record)
        self.n_record = len(record_fields(spec, record=self.record))
        # a ring row is the value, then (recorded) the delivery fields: delay ns, send step
        self._ring = np.zeros((self._cap, width + (len(DELIVERY_FIELDS) if self.record else 0)))
        self._values = [row[:width] for row in self._ring]    # each row's value: a view, made once
        self._rows = list(self._ring)                          # each row: a view, made once
        # per slot: the arrival step held, its sequence number and send time; Python lists,
        # whose item access is several times faster than a numpy array's in the step loop
        self._ring_step = [-1] * self._cap
        self._ring_seq = [-1] * self._cap
        self._ring_tsend = [0] * self._cap
        self._first = np.full(self._ring.shape[1], -1.0)    # the initial fill: no sample delivered yet
        self._constant_steps = (ceil_steps(spec.delay_ns, h_ns) if spec.is_constant else -1)
        if self.record and self._constant_steps >= 0:
            self._ring[:, width] = self._constant_steps * self.h_ns
        self._lossy = self.n_record > len(DELIVERY_FIELDS)
        self._out = None                  # lossy: the `out` release was last given, and its two parts
        self._deliver = self._counters = None
        jitter_ss, loss_ss, noise_ss = np.random.SeedSequence(seed).spawn(3)
        self._rng_jitter = np.random.Generator(np.random.PCG64(jitter_ss))
        self._rng_loss = np.random.Generator(np.random.PCG64(loss_ss))
        self._rng_noise = np.random.Generator(np.random.PCG64(noise_ss))
        self._noise = (np.broadcast_to(np.asarray(spec.noise_std, float), (width,)).copy()
                       if spec.noise_std else None)
        self._jitter_reach = spec._jitter_reach_ns()
        self._ge_bad = False
        self._last_arrival = -1
        self._last_push_k = -1
        self._last_release_k = -1
        self._filled = False
        #: Sequence number the next pushed sample gets (= samples pushed so far).
        self.seq = 0
        #: True if the most recently pushed sample was lost.
        self.dropped = False
        #: Samples lost so far.
        self.n_dropped = 0
        #: Samples lost in a row up to the most recently pushed one (0 if it got through).
        self.burst = 0
        #: Sequence number and send time of the sample held by the receiver (-1: none yet).
        self.released_seq = -1
        self.released_t_send_ns = -1

    def __getstate__(self) -> dict:
        """Copy and pickle without the views into the ring and `out` (a copy would cut them off)."""
        state = dict(self.__dict__)
        del state["_values"], state["_rows"]
        state["_out"] = state["_deliver"] = state["_counters"] = None
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._values = [row[:self.width] for row in self._ring]
        self._rows = list(self._ring)

    # ------------------------------------------------------------------ sender side
    def _delay_ns(self, t_send_ns: int) -> int:
        spec = self.spec
        d = spec.delay_at_ns(t_send_ns)
        if spec.jitter_ns:
            if spec.distribution == "uniform":
                j = self._rng_jitter.uniform(-spec.jitter_ns, spec.jitter_ns)
            else:
                j = self._rng_jitter.normal(0.0, spec.jitter_ns)
                j = min(max(j, -self._jitter_reach), self._jitter_reach)
            d = d + round(j)
        return max(0, d)

    def _lost(self) -> bool:
        spec = self.spec
        u = self._rng_loss.random()
        if spec.loss == "bernoulli":
            return u < spec.loss_p
        # Gilbert-Elliott: decide loss in the current state, then move.
        lost = u < (spec.loss_bad if self._ge_bad else spec.loss_good)
        v = self._rng_loss.random()
        self._ge_bad = (v >= spec.loss_r) if self._ge_bad else (v < spec.loss_p)
        return lost

    def push(self, k: int, value: np.ndarray | float) -> None:
        """Send the sample produced at step k (send time ``k * h_ns``).

        Parameters
        ----------
        k : int
            The step index; increasing from push to push.
        value : numpy.ndarray, shape (width,), or float
            The sample, in the port's unit; copied.
        """
        if k <= self._last_push_k:
            raise ValueError(f"push: step {k} after step {self._last_push_k}; "
                             f"push steps must increase")
        self._last_push_k = k
        seq = self.seq
        self.seq = seq + 1
        if seq == 0:
            self._first[:self.width] = value
        if self._constant_steps >= 0:
            arrival = k + self._constant_steps
            slot = arrival % self._cap
            self._values[slot][...] = value      # `[...] =` copies as `[:] =` does, without a slice object
            if self.record:
                self._ring[slot, -1] = k
            self._ring_step[slot] = arrival
            self._ring_seq[slot] = seq
            self._ring_tsend[slot] = k * self.h_ns
            return
        spec = self.spec
        t_send = k * self.h_ns
        if spec.loss != "none" and self._lost():
            self.dropped = True
            self.n_dropped += 1
            self.burst += 1
            return
        self.dropped = False
        self.burst = 0
        arrival = k + ceil_steps(self._delay_ns(t_send), self.h_ns)
        if not spec.reorder:
            arrival = max(arrival, self._last_arrival)
            self._last_arrival = arrival
        slot = arrival % self._cap
        if self._ring_step[slot] == arrival and self._ring_seq[slot] > seq:
            return  # reordered: a newer sample already arrives at this step
        row = self._values[slot]
        row[...] = value
        if self._noise is not None:
            row += self._rng_noise.normal(0.0, self._noise)
        if self.record:
            self._ring[slot, self.width:] = ((arrival - k) * self.h_ns, k)
        self._ring_step[slot] = arrival
        self._ring_seq[slot] = seq
        self._ring_tsend[slot] = t_send

    # ---------------------------------------------------------------- receiver side
    def release(self, k: int, out: np.ndarray) -> bool:
        """Deliver the newest sample due at step k into ``out``.

        Parameters
        ----------
        k : int
            The step index; called once per step, k = 0, 1, 2, ...
        out : numpy.ndarray, shape (width + n_record,)
            The receiver's buffer (with ``record``: the value's Y slots and the
            `record_fields` after them); the value and delivery fields are written
            only when something arrives, so on loss or when nothing is due they
            keep the last delivered sample's; a lossy link's counters every step.

        Returns
        -------
        bool
            True if ``out`` was written: a sample sent at ``t_send`` with
            ``t_send + delay <= k * h_ns`` arrived, or the initial fill.
        """
        if k != self._last_release_k + 1:
            raise ValueError(f"release: step {k} after step {self._last_release_k}; "
                             f"call release once per step, in order")
        self._last_release_k = k
        if self._lossy:
            if out is not self._out:      # the loop passes the same Y view every step: split it once
                self._out, self._deliver, self._counters = out, out[:self._ring.shape[1]], out[self._ring.shape[1]:]
            counters = self._counters
            counters[0] = self.burst
            counters[1] = self.n_dropped
            counters[2] = self.seq
            out = self._deliver
        slot = k % self._cap
        if self._ring_step[slot] == k:
            out[...] = self._rows[slot]
            self._filled = True
            self.released_seq = int(self._ring_seq[slot])
            self.released_t_send_ns = int(self._ring_tsend[slot])
            return True
        if not self._filled and self.seq > 0:
            out[:] = self._first
            self._filled = True
            return True
        return False


class LinkBank:
    """The constant-delay links of one process's step loop, pushed and released in C (cosim/_links.c).

    A `Link` whose delay is a constant ``d >= 1`` steps, with no loss, noise or jitter,
    only copies: `push` writes the sample into the ring row of step ``k + d``,
    `release` copies the row of step ``k`` out. Because ``d >= 1`` the row released at
    step k is never the one pushed at step k, so all releases of a step can run at its
    start and all pushes at the end of its controller phase (once every sender's value
    of step k is in Y: plants' since the last plant step, controllers' since their
    step), in two C calls instead of two Python calls per link. Step 0 keeps the
    interleaved Python calls, because a link's initial fill (its first `release` after
    its first `push`) depends on whether its sender ran before its receiver then;
    `adopt` then takes each link's state over, and `restore` gives it back, so the
    `Link` objects hold what they would have held (docs/architecture.md, "One step").

    Parameters
    ----------
    links : list of Link
        Links with `eligible` true.
    sources : list of int arrays
        Each link's sender Y slots.
    outs : list of float64 arrays
        Each link's receiver buffer, a view of Y (value and record fields).
    periods : list of int
        Each link's sender period in steps (a controller's; 1 for a plant).
    Y : numpy.ndarray
        The run's signal vector.
    """

    FIELDS = ("ring", "first", "out", "src", "ring_step", "ring_seq", "ring_tsend", "row", "width", "cap", "delay",
              "period", "record", "h_ns", "seq", "filled", "last_push", "last_release", "released_seq",
              "released_tsend")

    def __init__(self, links: list[Link], sources: list, outs: list, periods: list[int], Y: np.ndarray) -> None:
        from .native import fast_module

        fast = fast_module()             # cosim/_links.c is compiled into it
        n_fields = ctypes.CDLL(fast.__file__).cosim_links_fields()
        if n_fields != len(self.FIELDS):
            raise RuntimeError(f"cosim/_links.c has {n_fields} link fields, LinkBank {len(self.FIELDS)}: "
                               "make LinkBank.FIELDS list the C enum")
        self.links = list(links)
        n = len(self.links)
        col = {f: i for i, f in enumerate(self.FIELDS)}
        self._col = col
        self.table = np.zeros((n, len(self.FIELDS)), dtype=np.int64)
        # the arrays whose addresses the table holds (with the links' own and Y): sender slots,
        # and per link its ring rows' step, sequence number and send time
        self._srcs, self._books = [], []
        for i, (link, src, out, period) in enumerate(zip(self.links, sources, outs, periods)):
            if not self.eligible(link):
                raise ValueError(f"link {i}: not a constant delay of one step or more")
            src = np.ascontiguousarray(src, dtype=np.int64)
            if src.size != link.width or out.shape != (link._ring.shape[1],) or not out.flags.c_contiguous:
                raise ValueError(f"link {i}: {src.size} sender slots and a receiver buffer of {out.shape} "
                                 f"for a width {link.width}, row {link._ring.shape[1]}")
            book = np.full((3, link._cap), -1, dtype=np.int64)      # ring step, seq, send time
            self._srcs.append(src)
            self._books.append(book)
            row = self.table[i]
            row[[col["ring"], col["first"], col["out"], col["src"]]] = [
                link._ring.ctypes.data, link._first.ctypes.data, out.ctypes.data, src.ctypes.data]
            row[[col["ring_step"], col["ring_seq"], col["ring_tsend"]]] = [
                book[0].ctypes.data, book[1].ctypes.data, book[2].ctypes.data]
            row[[col["row"], col["width"], col["cap"], col["delay"], col["period"], col["record"], col["h_ns"]]] = [
                link._ring.shape[1], link.width, link._cap, link._constant_steps, int(period), int(link.record),
                link.h_ns]
        self._push_fn, self._release_fn = fast.links_push, fast.links_release
        self._table_at, self._n, self._Y_at = self.table.ctypes.data, n, Y.ctypes.data
        self._Y = Y
        self._adopted = False

    @staticmethod
    def eligible(link) -> bool:
        """True for a plain `Link` with a constant delay of one step or more (nothing random)."""
        return type(link) is Link and link._constant_steps >= 1

    def push(self, k: int) -> None:
        """Every link whose sender runs at step k sends its sender's Y slots of step k."""
        self._push_fn(self._table_at, self._n, self._Y_at, k)

    def release(self, k: int) -> None:
        """Every link writes what is due at step k into its receiver's slots (`Link.release`)."""
        self._release_fn(self._table_at, self._n, k)

    def adopt(self) -> None:
        """Take each link's state over from its `Link` (after the Python calls of step 0)."""
        c = self._col
        for link, book, row in zip(self.links, self._books, self.table):
            book[0], book[1], book[2] = link._ring_step, link._ring_seq, link._ring_tsend
            row[[c["seq"], c["filled"], c["last_push"], c["last_release"], c["released_seq"],
                 c["released_tsend"]]] = [link.seq, int(link._filled), link._last_push_k, link._last_release_k,
                                          link.released_seq, link.released_t_send_ns]
        self._adopted = True

    def restore(self) -> None:
        """Give each `Link` the state the bank left it in (at the loop's end, however it ended)."""
        if not self._adopted:
            return
        c = self._col
        for link, book, row in zip(self.links, self._books, self.table.tolist()):
            link._ring_step, link._ring_seq, link._ring_tsend = (b.tolist() for b in book)
            link.seq, link._filled = row[c["seq"]], bool(row[c["filled"]])
            link._last_push_k, link._last_release_k = row[c["last_push"]], row[c["last_release"]]
            link.released_seq, link.released_t_send_ns = row[c["released_seq"]], row[c["released_tsend"]]


def make_links(wiring, h_ns: int) -> list[Link]:
    """The run state of every link of a wiring (`cosim.wiring.Wiring.links`), in its order."""
    return [make_link(lw, h_ns) for lw in wiring.links]


def make_link(lw, h_ns: int) -> Link:
    """A new `Link` for one `cosim.wiring.LinkWiring`: its spec, width and derived seed."""
    return Link(lw.spec, h_ns=h_ns, width=lw.width, seed=lw.seed, record=lw.record)
