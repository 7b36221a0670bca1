"""Scenario YAML -> validated, immutable `Scenario` (errors carry file:line and YAML path).

Index: `load_scenario`, `parse_scenario`, `apply_overrides`, `check_output_path`, `Scenario`,
`RunSpec`, `PlantSpec`, `ControllerSpec`, `ConnectionSpec`, `EventSpec`, `RecordSpec`,
`MetricSpec`, `METRIC_KINDS`, `ReportSpec` (`ClaimSpec`, `FigureSpec`), `Endpoint`, `SCHEMA` (the table of keys), `Key`, `schema_reference`, `seconds_to_ns`,
`delay_steps`, `link_buffer_bytes`, `key_safe`, and the limits `MAX_FILE_BYTES`,
`MAX_NODES`, `MAX_DEPTH`, `MAX_REPLAY_BYTES`, `MEMORY_BUDGET_BYTES`.

Loading is in two stages, both before anything runs. `parse_scenario` checks
the document itself against `SCHEMA` (known keys, types, ranges, choices,
names) and what relates keys to each other (times on the step grid, names
that exist, link buffers within the memory budget). Then
`cosim.wiring.build_wiring` checks it against the FMUs and controllers it
names (variables, causality, units, sizes, double wiring, zero-delay cycles).
Each stage collects every problem and raises one `ScenarioError`.

The YAML reader is libyaml's event parser (iterative, so no nesting can
exhaust the stack) with the values built here: it keeps the line of every
node, counts the values aliases expand to, bounds the nesting, refuses tags
other than YAML's standard ones and supports merge keys (``<<: *base``).

All times are converted once to integer nanoseconds (``round(seconds * 1e9)``);
a delay becomes ``ceil(delay_ns / h_ns)`` steps in integer arithmetic, so 35 ms
at h = 0.7 ms is exactly 50 steps.
"""

from __future__ import annotations

import copy
import hashlib
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml

from .errors import CosimError, ScenarioError, cut, os_problem, suggest
from .names import INSTANCE_NAME

#: A scenario file is at most this many bytes (the shipped ones are a few KiB).
MAX_FILE_BYTES = 1 << 20
#: At most this many YAML values (scalars, lists, mappings), counting what aliases expand to.
MAX_NODES = 20_000
#: At most this many levels of nested lists and mappings.
MAX_DEPTH = 32
#: A link's replay CSV is at most this many bytes (about 3 s to read; a recorded hour at 1 kHz is ~45 MiB).
MAX_REPLAY_BYTES = 8 << 20
#: What a run's delay buffers (and a realtime run's per-step records) may take, bytes.
MEMORY_BUDGET_BYTES = 1 << 30

# ---------------------------------------------------------------------------
# YAML with line numbers

Path_ = tuple  # a YAML path: ("plants", 0, "fmu")


class _Doc:
    """A parsed YAML document and the line of every node, by YAML path."""

    def __init__(self, file: str, data: Any, lines: dict[Path_, int]) -> None:
        self.file = file
        self.data = data
        self.lines = lines

    def where(self, path: Path_) -> str:
        return where_in(self.file, self.lines, path)


def where_in(file: str, lines: Mapping[Path_, int], path: Path_) -> str:
    """"file:line: yaml.path" for a YAML path (the nearest node that has a line)."""
    p = tuple(path)
    while p and p not in lines:
        p = p[:-1]
    line = lines.get(p, 1)
    loc = "--set" if line == -1 else f"{file}:{line}"
    return f"{loc}: {format_path(path)}" if path else loc


def format_path(path: Iterable[Any]) -> str:
    """("plants", 0, "fmu") -> "plants[0].fmu"."""
    out = ""
    for seg in path:
        out += f"[{seg}]" if isinstance(seg, int) else (f".{seg}" if out else str(seg))
    return out


class _Resolver(yaml.resolver.Resolver):
    """YAML 1.1's implicit types, but `1e9` and `1.0e9` are floats (YAML 1.1 wants `1.0e+9`)."""


_Resolver.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                |[-+]?\.(?:inf|Inf|INF)
                |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))

_TAG = "tag:yaml.org,2002:"
#: The explicit tags a scenario may use; anything else (!!python/object, !!binary, !local) is refused.
_STANDARD_TAGS = tuple(_TAG + t for t in ("str", "int", "float", "bool", "null", "seq", "map"))
_MERGE = _TAG + "merge"
# what YAML 1.1 may not print: control characters, lone surrogates (PyYAML's Reader.NON_PRINTABLE)
_NON_PRINTABLE = re.compile("[^\x09\x0A\x0D\x20-\x7E\x85\xA0-\uD7FF\uE000-\uFFFD\U00010000-\U0010ffff]")
_Parser = getattr(yaml, "CSafeLoader", yaml.SafeLoader)   # libyaml's events if PyYAML has it


class _MergeKey:
    """The path segment a ``<<`` value is built under until it is merged into its mapping."""

    def __repr__(self) -> str:
        return "<<"


_MERGE_SEG = _MergeKey()


class _Frame:
    """An open list or mapping while its events arrive."""

    __slots__ = ("value", "path", "line", "anchor", "log_start", "key", "key_line", "explicit", "merges")

    def __init__(self, value, path, line, anchor, log_start) -> None:
        self.value, self.path, self.line, self.anchor, self.log_start = value, path, line, anchor, log_start
        self.key: Any = _NO_KEY
        self.key_line = 0
        self.explicit: set = set()
        self.merges: list[tuple[Any, int, int, int]] = []   # (value, line, log start, log end)


_NO_KEY = object()


class _Builder:
    """Build a value from YAML events with an explicit stack, keeping every node's line.

    `log` lists every (path, line) in the order nodes were built, so that the
    nodes an anchor spans are a slice of it: an alias copies that slice under
    its own path, and a merge key moves its slice onto the mapping it merges into.
    """

    def __init__(self, file: str) -> None:
        self.file = file
        self.lines: dict[Path_, int] = {}
        self.log: list[tuple[Path_, int]] = []
        self.anchors: dict[str, tuple[Any, Path_, int, int]] = {}
        self.stack: list[_Frame] = []
        self.root: Any = _NO_KEY
        self.resolver = _Resolver()
        self.n = 0                                    # keys and values so far, aliases expanded
        self.cache: dict[tuple[str, Any], Any] = {}   # plain scalar text -> its value (immutable ones)
        self.constructor = yaml.constructor.SafeConstructor()

    def fail(self, line: int, what: str, fix: str = "") -> None:
        raise CosimError(what, where=f"{self.file}:{line}", fix=fix)

    def count(self, n: int, line: int) -> None:
        self.n += n
        if self.n > MAX_NODES:
            self.fail(line, f"the document has more than {MAX_NODES:,} keys and values (counting what aliases "
                            f"expand to)".replace(",", " "),
                      "a scenario is far smaller: look for aliases (*name) that repeat large anchors, or split "
                      "large tables into a replay CSV (docs/links.md)")

    def path_of_next(self) -> Path_:
        if not self.stack:
            return ()
        top = self.stack[-1]
        if isinstance(top.value, list):
            return top.path + (len(top.value),)
        if top.key is _NO_KEY:   # callers handle keys before asking
            raise AssertionError("a mapping value without a key")
        return top.path + (_MERGE_SEG if top.key is _MERGE_SEG else top.key,)

    def awaiting_key(self) -> bool:
        return bool(self.stack) and isinstance(self.stack[-1].value, dict) and self.stack[-1].key is _NO_KEY

    def check_tag(self, tag: str | None, line: int, standard: tuple[str, ...]) -> None:
        if tag not in (None, "!") and tag not in standard:
            shown = "!!" + tag[len(_TAG):] if tag.startswith(_TAG) else tag
            self.fail(line, f"the YAML tag {shown} is not allowed in a scenario",
                      "remove the tag: a scenario holds plain numbers, text, lists and mappings "
                      "(tags allowed: " + ", ".join("!!" + t[len(_TAG):] for t in _STANDARD_TAGS) + ")")

    def scalar(self, ev: yaml.ScalarEvent, line: int) -> Any:
        if ev.tag is None and (hit := self.cache.get((ev.value, ev.implicit), _NO_KEY)) is not _NO_KEY:
            return hit
        value = self._scalar(ev, line)
        if ev.tag is None and type(value) in (int, float, str, bool, type(None)):
            self.cache[(ev.value, ev.implicit)] = value
        return value

    def _scalar(self, ev: yaml.ScalarEvent, line: int) -> Any:
        self.check_tag(ev.tag, line, _STANDARD_TAGS)
        tag = ev.tag if ev.tag not in (None, "!") else (
            _TAG + "str" if ev.tag == "!" else self.resolver.resolve(yaml.ScalarNode, ev.value, ev.implicit))
        if tag == _MERGE:
            return _MERGE_SEG
        construct = self.constructor.yaml_constructors.get(tag) if tag in _STANDARD_TAGS else None
        if construct is None:      # an implicit timestamp or '=': text, as written
            return ev.value
        try:
            return construct(self.constructor, yaml.ScalarNode(tag, ev.value, ev.start_mark, ev.end_mark, ev.style))
        except (ValueError, TypeError, OverflowError, yaml.YAMLError) as exc:
            self.fail(line, f"{ev.value[:40]!r} is not a valid !!{tag[len(_TAG):]} ({str(exc).splitlines()[0]})",
                      "write the value without the tag, or quote it to keep it as text")

    def key(self, value: Any, line: int) -> None:
        top = self.stack[-1]
        if value is not _MERGE_SEG:
            if isinstance(value, (list, dict)):
                self.fail(line, f"a mapping key must be a name or number, not a {type(value).__name__}",
                          "write key: value with a plain key")
            if value in top.explicit:
                raise CosimError(f"duplicate key {value!r}", where=f"{self.file}:{line}: "
                                 f"{format_path(top.path + (value,))}", fix="keep one of them")
            top.explicit.add(value)
        top.key, top.key_line = value, line

    def deliver(self, value: Any, path: Path_, line: int, log_start: int) -> None:
        """Put a finished node into its parent (or make it the root)."""
        if not self.stack:
            self.root = value
            return
        top = self.stack[-1]
        if isinstance(top.value, list):
            top.value.append(value)
            return
        if top.key is _MERGE_SEG:
            top.merges.append((value, line, log_start, len(self.log)))
        else:
            top.value[top.key] = value
            self.lines[path] = top.key_line     # a mapping entry is located at its key
        top.key = _NO_KEY

    def record(self, path: Path_, line: int) -> None:
        self.lines[path] = line
        self.log.append((path, line))

    def merge(self, frame: _Frame) -> None:
        """Apply the frame's ``<<`` values: their keys, unless the mapping gives them itself."""
        base = frame.path + (_MERGE_SEG,)
        for value, line, start, end in frame.merges:
            sources = ([(value, base)] if isinstance(value, dict) else
                       [(v, base + (i,)) for i, v in enumerate(value)] if isinstance(value, list) else [])
            if not sources or not all(isinstance(v, dict) for v, _ in sources):
                self.fail(line, "a merge key << takes a mapping or a list of mappings (usually an alias: "
                                "<<: *base)", "write <<: *name, where &name marks a mapping above")
            entries = self.log[start:end]
            for src, prefix in sources:
                n = len(prefix)
                under: dict[Any, list[tuple[Path_, int]]] = {}     # the source's entries by their key
                for p, ln in entries:
                    if len(p) > n and p[:n] == prefix:
                        under.setdefault(p[n], []).append((frame.path + p[n:], ln))
                for k, v in src.items():
                    if k in frame.value:
                        continue
                    frame.value[k] = v
                    self.count(len(under.get(k, ())), line)
                    for p, ln in under.get(k, ()):
                        self.record(p, ln)
            for p, _ in entries:
                self.lines.pop(p, None)

    def alias(self, ev: yaml.AliasEvent, line: int) -> tuple[Any, int]:
        if ev.anchor not in self.anchors:
            self.fail(line, f"the alias *{ev.anchor} names no anchor &{ev.anchor} before it (or is inside it)",
                      f"mark the value to repeat with &{ev.anchor} above this line")
        value, apath, start, end = self.anchors[ev.anchor]
        self.count(end - start, line)
        log_start = len(self.log)
        path = self.path_of_next()
        n = len(apath)
        for p, ln in self.log[start:end]:
            self.record(path + p[n:], ln)
        return copy.deepcopy(value), log_start

    def build(self, parser) -> Any:
        documents = 0
        while parser.check_event():
            ev = parser.get_event()
            line = ev.start_mark.line + 1 if ev.start_mark is not None else 1
            if isinstance(ev, yaml.DocumentStartEvent):
                documents += 1
                if documents > 1:
                    self.fail(line, "a second YAML document (---): a scenario is one document",
                              "remove the second '---' and what follows, or put it in its own file")
                continue
            if isinstance(ev, (yaml.StreamStartEvent, yaml.StreamEndEvent, yaml.DocumentEndEvent)):
                continue
            if isinstance(ev, yaml.CollectionEndEvent):
                frame = self.stack.pop()
                if frame.merges:
                    self.merge(frame)
                if frame.anchor:
                    self.anchors[frame.anchor] = (frame.value, frame.path, frame.log_start, len(self.log))
                self.deliver(frame.value, frame.path, frame.line, frame.log_start)
                continue
            if len(self.stack) >= MAX_DEPTH and isinstance(ev, yaml.CollectionStartEvent):
                self.fail(line, f"lists and mappings nested more than {MAX_DEPTH} deep",
                          "a scenario nests a few levels: check for unclosed [ or { and stray indentation")
            is_key = self.awaiting_key()
            if isinstance(ev, yaml.AliasEvent):
                if is_key:
                    self.key(self.alias_key(ev, line), line)
                    continue
                value, log_start = self.alias(ev, line)
                self.deliver(value, self.path_of_next(), line, log_start)
                continue
            if isinstance(ev, yaml.ScalarEvent):
                self.count(1, line)
                value = self.scalar(ev, line)
                top = self.stack[-1] if self.stack else None
                if top is not None and type(top.value) is list and not ev.anchor:    # the common case, fast
                    path = top.path + (len(top.value),)
                    self.lines[path] = line
                    self.log.append((path, line))
                    top.value.append("<<" if value is _MERGE_SEG else value)
                    continue
                if is_key:
                    self.key(value, line)
                    continue
                path, log_start = self.path_of_next(), len(self.log)
                if value is _MERGE_SEG:
                    value = "<<"
                self.record(path, line)
                if ev.anchor:
                    self.anchors[ev.anchor] = (value, path, log_start, len(self.log))
                self.deliver(value, path, line, log_start)
                continue
            if isinstance(ev, yaml.CollectionStartEvent):
                if is_key:
                    self.fail(line, "a mapping key must be a name or number, not a list or mapping",
                              "write key: value with a plain key (a '?' starts a complex key)")
                self.check_tag(ev.tag, line, (_TAG + ("seq" if isinstance(ev, yaml.SequenceStartEvent) else "map"),))
                self.count(1, line)
                path, log_start = self.path_of_next(), len(self.log)
                self.record(path, line)
                value = [] if isinstance(ev, yaml.SequenceStartEvent) else {}
                self.stack.append(_Frame(value, path, line, ev.anchor, log_start))
        return None if self.root is _NO_KEY else self.root

    def alias_key(self, ev: yaml.AliasEvent, line: int) -> Any:
        """The value an alias used as a mapping key stands for."""
        if ev.anchor not in self.anchors:
            self.fail(line, f"the alias *{ev.anchor} names no anchor &{ev.anchor} before it",
                      f"mark the value with &{ev.anchor} above this line")
        return self.anchors[ev.anchor][0]


def _check_text(text: str, file: str) -> None:
    """Refuse what YAML cannot read (control characters, NUL bytes) with its line and column."""
    if (bad := _NON_PRINTABLE.search(text)) is not None:
        pos = bad.start()
        line = text.count("\n", 0, pos) + 1
        column = pos - (text.rfind("\n", 0, pos) + 1) + 1
        raise ScenarioError([CosimError(
            f"character U+{ord(bad.group()):04X} (line {line}, column {column}) cannot be in a YAML file"
            + (": this looks like a binary file, not a scenario" if bad.group() == "\x00" else ""),
            where=f"{file}:{line}", fix="a scenario is UTF-8 text: remove the character, or give the YAML file")])


def _compose(text: str, file: str) -> tuple[Any, dict[Path_, int]]:
    """The value of a YAML document and the line of each node; YAMLError or CosimError."""
    _check_text(text, file)
    builder = _Builder(file)
    parser = _Parser(text)
    try:
        data = builder.build(parser)
    finally:
        parser.dispose()
    return data, builder.lines


def yaml_value(text: str) -> Any:
    """A scalar or flow value as the scenario loader reads it (for --set); YAMLError if invalid."""
    try:
        return _compose(text, "--set")[0]
    except yaml.YAMLError as exc:
        raise _python_parser_error(text) or exc from None
    except ScenarioError:
        raise
    except CosimError as exc:
        raise ScenarioError([exc]) from None


def _load_yaml(text: str, file: str) -> _Doc:
    if len(text.encode("utf-8", "surrogatepass")) > MAX_FILE_BYTES:
        raise ScenarioError([_too_large(file, len(text.encode("utf-8", "surrogatepass")))])
    try:
        data, lines = _compose(text, file)
    except yaml.YAMLError as exc:
        if "maximum nesting depth" in str(exc):    # libyaml's own limit: said as ours, no slow re-parse
            raise ScenarioError([_yaml_problem(exc, text, file)]) from None
        raise ScenarioError([_yaml_problem(_python_parser_error(text) or exc, text, file)]) from None
    except ScenarioError:
        raise
    except CosimError as exc:
        raise ScenarioError([exc]) from None
    if data is None:
        raise ScenarioError([CosimError("the scenario file is empty (or only comments)", where=f"{file}:1",
                                        fix="a scenario needs at least plants: (docs/scenarios.md has a full "
                                            "example)")])
    if not isinstance(data, dict):
        raise ScenarioError([CosimError("a scenario is a mapping with plants, connections, run, ...",
                                        where=f"{file}:1", fix="see docs/scenarios.md")])
    return _Doc(file, data, lines)


def _python_parser_error(text: str) -> yaml.YAMLError | None:
    """PyYAML's own parser's error for a text libyaml refused (its messages say what it expected).

    Only for files up to 64 KiB: the pure-Python parser reads about 100 KiB/s.
    """
    if len(text) > 1 << 16:
        return None
    try:
        for _ in yaml.parse(text, Loader=yaml.SafeLoader):
            pass
    except yaml.YAMLError as exc:
        return exc
    return None


def _too_large(file: str, size: int) -> CosimError:
    return CosimError(f"the file is {size / 2**20:.1f} MiB; a scenario is at most {MAX_FILE_BYTES // 2**20} MiB",
                      where=file, fix="give the scenario's YAML file (a few KiB); long delay tables belong in "
                                      "a replay CSV (docs/links.md)")


def _yaml_problem(exc: yaml.YAMLError, text: str, file: str) -> CosimError:
    """One message for a YAML syntax error: the line, the column and the likely cause."""
    mark = getattr(exc, "problem_mark", None)
    context = getattr(exc, "context_mark", None)
    problem = str(getattr(exc, "problem", None) or exc)
    where = f"{file}:{mark.line + 1}" if mark else file
    if "maximum nesting depth" in problem:    # libyaml >= 0.2.6 (PyYAML 6.0.5 wheels) stops at its own limit
        return CosimError(f"lists and mappings nested more than {MAX_DEPTH} deep", where=where,
                          fix="a scenario nests a few levels: check for unclosed [ or { and stray indentation")
    what = f"invalid YAML: {problem}" + (f" (column {mark.column + 1})" if mark else "")
    lines = text.splitlines()
    bad_line = lines[mark.line] if mark and mark.line < len(lines) else ""
    fix = "fix the YAML syntax"
    if "\t" in problem or "\t" in bad_line[:len(bad_line) - len(bad_line.lstrip())]:
        fix = "indent with spaces: YAML does not allow tabs in indentation"
    elif context is not None and "flow" in str(getattr(exc, "context", "")):
        opened = lines[context.line] if context.line < len(lines) else ""
        if mark is not None and context.line != mark.line:
            where = f"{file}:{context.line + 1}"
            what = (f"invalid YAML: the {{...}} or [...] opened on this line is not closed (line {mark.line + 1}, "
                    f"column {mark.column + 1}: {problem})")
        if re.search(r"\w\[\d+\]", opened):
            fix = ("quote a name with an element index inside {...}: {from: 'env.F[1]', to: mass.F_ext} "
                   "(an unquoted [ starts a list)")
        else:
            fix = f"close the brackets on line {context.line + 1}, and separate the items with ', '"
    elif "block" in problem or "block" in str(getattr(exc, "context", "")):
        fix = (f"check the indentation of line {mark.line + 1 if mark else '?'} against the lines above: "
               "the keys of one mapping line up, with spaces")
    elif "mapping values are not allowed" in problem:
        fix = "put a space after every ':' of a key, and quote values that contain ': '"
    return CosimError(what, where=where, fix=fix)


# ---------------------------------------------------------------------------
# --set PATH=VALUE

# a --set path: a key, then .key, [index] or .index, e.g. connections[2].link.delay or plants.mass.parameters.M
_SET_SEGMENT = re.compile(r"\.?([^.\[\]=]+)|\[(\d+)\]")


def _set_path(path_text: str) -> list[Any] | None:
    """Split a --set path into keys and indices; None if malformed (empty key, [name], unbalanced [])."""
    segments: list[Any] = []
    pos = 0
    while pos < len(path_text):
        m = _SET_SEGMENT.match(path_text, pos)
        if m is None or (pos == 0 and path_text.startswith(".")):
            return None
        key, index = m.groups()
        if key is not None:
            key = key.strip()
            if not key:
                return None
            segments.append(int(key) if key.isdigit() else key)
        else:
            segments.append(int(index))
        pos = m.end()
    return segments or None


def _one_link_model(doc: _Doc, segments: list[Any], value: Any) -> list[Any]:
    """The --set path into a connection's one link model: ``delay:`` and ``link:`` are the same thing.

    A path under ``connections[i].link`` (or ``connections[i].delay.<field>``, or a mapping
    set on ``delay``) turns the connection's ``delay: D`` into ``link: {delay: D}`` first, so
    jitter and loss can be set on a connection written with ``delay:``; ``delay=D`` on a
    connection with a ``link:`` mapping sets its ``delay`` field. A ``loss`` given as a number
    becomes ``{model: bernoulli, p: ...}`` when a path goes into it (``link.loss.p``).
    """
    conns = doc.data.get("connections") if isinstance(doc.data, dict) else None
    if (len(segments) < 3 or segments[0] != "connections" or segments[2] not in ("delay", "link")
            or not isinstance(conns, list) or not isinstance(segments[1], int)
            or not 0 <= segments[1] < len(conns) or not isinstance(conns[segments[1]], dict)):
        return segments
    i, item, sub = segments[1], conns[segments[1]], list(segments[3:])
    if segments[2] == "delay" and not sub and not isinstance(value, dict) and not isinstance(item.get("link"), dict):
        return segments                       # a plain delay stays a plain delay
    if segments[2] == "delay" and not sub and not isinstance(value, dict):
        sub = ["delay"]                       # the delay of the connection's link: mapping
    model = item.pop("link") if "link" in item else item.get("delay")
    item.pop("delay", None)
    base, old = ("connections", i, "link"), ("connections", i, "delay")
    for path in [p for p in doc.lines if p[:3] == old]:
        doc.lines[base + path[3:] if isinstance(model, dict) else base + ("delay",) + path[3:]] = doc.lines.pop(path)
    if sub and model is not None and not isinstance(model, dict):
        model = {"delay": model}
    if (len(sub) > 1 and sub[0] == "loss" and isinstance(model, dict) and isinstance(model.get("loss"), (int, float))
            and not isinstance(model.get("loss"), bool)):
        model["loss"] = {"model": "bernoulli", "p": model["loss"]}
    if model is not None:
        item["link"] = model
    return ["connections", i, "link", *sub]


def apply_overrides(doc: _Doc, overrides: Iterable[str]) -> list[CosimError]:
    """Apply ``PATH=VALUE`` overrides in place; list items go by name or [index] (`_one_link_model`)."""
    problems = []
    for item in overrides:
        path_text, sep, value_text = item.partition("=")
        if not sep or not path_text:
            problems.append(CosimError(f"--set {item!r} is not PATH=VALUE", where="--set",
                                       fix="for example --set run.stop_time=2 or --set plants.mass.parameters.M=3"))
            continue
        segments = _set_path(path_text)
        if segments is None:
            problems.append(CosimError(f"--set {item!r}: {path_text!r} is not a path", where="--set",
                                       fix="keys joined by '.', list items by [index] or by name: "
                                           "run.stop_time, connections[2].delay, plants.mass.parameters.M"))
            continue
        try:
            value = yaml_value(value_text) if value_text.strip() else ""
        except yaml.YAMLError as exc:
            problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
            problems.append(CosimError(f"--set {item!r}: the value is not valid YAML ({problem})", where="--set",
                                       fix=f"quote the value as YAML text inside the shell's quotes: "
                                           f"--set '{path_text}=\"{value_text}\"'"))
            continue
        except ScenarioError as exc:
            problems.extend(CosimError(f"--set {item!r}: {p.what}", where="--set", fix=p.fix) for p in exc.problems)
            continue
        segments = _one_link_model(doc, segments, value)
        node: Any = doc.data
        real_path: list[Any] = []
        ok = True
        for i, seg in enumerate(segments):
            last = i == len(segments) - 1
            if isinstance(node, list):
                if isinstance(seg, str):
                    idx = next((j for j, it in enumerate(node) if isinstance(it, dict) and it.get("name") == seg), None)
                    if idx is None:
                        names = [it.get("name") for it in node if isinstance(it, dict)]
                        problems.append(CosimError(f"--set {path_text}: no item named {seg!r} in "
                                                   f"{format_path(real_path)}", where="--set",
                                                   fix=f"use one of {', '.join(map(str, names))}"))
                        ok = False
                        break
                    seg = idx
                if not 0 <= seg < len(node):
                    problems.append(CosimError(f"--set {path_text}: index {seg} out of range", where="--set",
                                               fix=f"the list has {len(node)} item(s): use an index from 0 to "
                                                   f"{len(node) - 1}" if node else "the list is empty"))
                    ok = False
                    break
            elif not isinstance(node, dict):
                held = format_path(real_path)
                problems.append(CosimError(f"--set {path_text}: {held} is not a mapping", where="--set",
                                           fix=f"{held} holds {cut(repr(node), 60)}: set it as a whole "
                                               f"(--set {held}=...)"))
                ok = False
                break
            real_path.append(seg)
            if last:
                node[seg] = value
            else:
                if isinstance(node, dict) and seg not in node:
                    node[seg] = {}
                node = node[seg]
        if ok:
            doc.lines[tuple(real_path)] = -1
    return problems


def check_output_path(path: str, *, where: str, writable: bool = True) -> None:
    """Raise CosimError unless a trace can be written at `path` (a file, in a writable folder).

    With ``writable=False`` only what the path itself gets wrong (a directory, a
    file where a folder should be), not this machine's permissions (`cosim check`).
    """
    try:
        _check_output_path(Path(path), where=where, writable=writable)
    except OSError as exc:
        raise os_problem(exc, where=where, what="cannot write the trace") from None


def _check_output_path(p: Path, *, where: str, writable: bool) -> None:
    path = str(p)
    if p.is_dir():
        raise CosimError(f"the trace path {path} is a directory", where=where,
                         fix=f"give a file name, e.g. {p / 'run.mcap'}")
    if writable and p.exists() and not os.access(p, os.W_OK):
        raise CosimError(f"the trace file {path} exists and cannot be written", where=where,
                         fix="give another path, or make the file writable")
    folder = p.absolute().parent
    while not folder.exists():
        folder = folder.parent
    if not folder.is_dir():
        raise CosimError(f"cannot write the trace {path}: {folder} is a file, not a folder", where=where,
                         fix="give a path whose folders are folders")
    if writable and not os.access(folder, os.W_OK | os.X_OK):
        raise CosimError(f"cannot write the trace {path}: the folder {folder} is not writable", where=where,
                         fix="give a path in a folder you can write, e.g. traces/run.mcap")


def key_safe(name: str) -> str:
    """`name` as one chunk of a Zenoh key: ASCII letters, digits, '_' and '-' kept, the rest '_'.

    Instance and station names are already key-safe (`SCHEMA` restricts them);
    this is for free text such as the scenario's ``name`` in a run id.
    """
    out = "".join(c if (c.isascii() and c.isalnum()) or c in "_-" else "_" for c in name)
    return "_" + out if out.startswith("-") else out


# ---------------------------------------------------------------------------
# The immutable scenario


def seconds_to_ns(seconds: float) -> int:
    """Seconds -> integer nanoseconds, rounded once."""
    return int(round(float(seconds) * 1e9))


def delay_steps(delay_ns: int, h_ns: int) -> int:
    """ceil(delay_ns / h_ns) in integers: 35 ms at 0.7 ms -> 50."""
    return -(-delay_ns // h_ns)


@dataclass(frozen=True)
class Endpoint:
    """``instance.port`` or ``instance.port[i]`` (1-based element of a vector port)."""

    instance: str
    port: str
    element: int | None = None

    def __str__(self) -> str:
        return f"{self.instance}.{self.port}" + (f"[{self.element}]" if self.element else "")


@dataclass(frozen=True)
class RunSpec:
    stop_ns: int
    h_ns: int
    n_steps: int
    algorithm: str
    order: tuple[str, ...]
    seed: int
    mode: str
    limits: tuple[tuple[Endpoint, float, float], ...]
    timeout_s: float
    startup_timeout_s: float = 60.0
    spin_s: float = 1e-3
    max_miss_share: float = 0.01


@dataclass(frozen=True)
class PlantSpec:
    name: str
    fmu: str
    build: tuple[tuple[str, str], ...]
    parameters: tuple[tuple[str, Any], ...]
    where: str

    def params(self) -> dict[str, Any]:
        return dict(self.parameters)


@dataclass(frozen=True)
class ControllerSpec:
    name: str
    type: str
    parameters: tuple[tuple[str, Any], ...]
    period: int
    process: str
    where: str

    def params(self) -> dict[str, Any]:
        return {k: _thaw(v) for k, v in self.parameters}


@dataclass(frozen=True)
class ConnectionSpec:
    src: Endpoint
    dst: Endpoint
    link: Any  # cosim.links.LinkSpec or None for a zero-delay buffer copy
    where: str
    convert: str = "exact"     # "round": a float output may feed an integer input (cosim.wiring's type rules)


@dataclass(frozen=True)
class EventSpec:
    step: int
    target: Endpoint
    value: float | str     # str: for a String variable, or a Binary one as hex text
    where: str


@dataclass(frozen=True)
class RecordSpec:
    path: str
    variables: tuple[Endpoint, ...] | None  # None: everything
    every: int
    frames_rate: float = 60.0               # Hz: Foxglove's robot frames (cosim.foxglove); 0: none


#: The kinds of a ``metrics:`` item and the signals each needs (`cosim.metrics.evaluate_metrics`).
METRIC_KINDS: dict[str, tuple[str, ...]] = {
    "tracking": ("signal", "reference"), "peak": ("signal",), "step": ("signal",), "steady_state": ("signal",),
    "passivity": ("force", "velocity"), "growth": ("signal",), "final": ("signal",),
    "mean": ("signal",)}


@dataclass(frozen=True)
class MetricSpec:
    """One item of ``metrics:``: what a run is judged by (docs/scenarios.md, Metrics)."""

    name: str
    kind: str
    signals: tuple[tuple[str, Endpoint], ...]   # (role, endpoint): signal, reference, force, velocity
    start_s: float                              # ``from``
    target: float | None
    band: float
    window_s: float
    cycles: int
    ratio: float
    where: str

    def signal(self, role: str) -> Endpoint:
        return dict(self.signals)[role]


@dataclass(frozen=True)
class ClaimSpec:
    """One claim of ``report.claims``: a row of the paper's table (docs/reproduction/README-format.md).

    Exactly one of `metric`, `status`, `test`, `not_reproducible` is set. `tolerance` holds ``rel``,
    ``abs``, ``min``, ``max`` as given; `expected` is ``(how, value)`` or None.
    """

    claim: str
    metric: str
    status: str
    not_reproducible: str
    paper: float | None
    expected: tuple[str, float] | None
    tolerance: tuple[tuple[str, float], ...]
    why: str
    where: str
    test: str = ""                 # the test that checks it, where no metric can


@dataclass(frozen=True)
class FigureSpec:
    """One item of ``report.figures``: a PNG of signals of this run (and of the ``with`` runs)."""

    signals: tuple[str, ...]
    caption: str
    with_: tuple[str, ...]
    start_s: float | None
    end_s: float | None
    where: str


@dataclass(frozen=True)
class ReportSpec:
    """A scenario's ``report:`` section: what `cosim report` shows of it."""

    paper: str
    title: str
    notes: str                     # a path relative to the scenario file, or ""
    short: tuple[str, ...]         # ``--set`` overrides of a ``--short`` run
    claims: tuple[ClaimSpec, ...]
    figures: tuple[FigureSpec, ...]


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. Never changes after loading (run state lives elsewhere)."""

    file: str
    base_dir: str
    text: str
    name: str
    description: str
    run: RunSpec
    plants: tuple[PlantSpec, ...]
    controllers: tuple[ControllerSpec, ...]
    connections: tuple[ConnectionSpec, ...]
    events: tuple[EventSpec, ...]
    record: RecordSpec
    stations: tuple[tuple[str, tuple[str, ...]], ...]
    overrides: tuple[str, ...] = ()
    metrics: tuple[MetricSpec, ...] = ()
    report: ReportSpec | None = None     # the ``report:`` section (`cosim report`)
    effective: str = ""       # the document after the overrides, as YAML (`effective_text`)
    lines: Mapping[Path_, int] = field(repr=False, compare=False, default_factory=dict)

    @property
    def h(self) -> float:
        return self.run.h_ns * 1e-9

    @property
    def effective_sha256(self) -> str:
        """SHA-256 (hex) of `effective`: two loads that run the same scenario have the same hash."""
        return hashlib.sha256(self.effective.encode()).hexdigest()

    def where(self, *path: Any) -> str:
        """"file:line: yaml.path" of a node, e.g. where("plants", 0, "parameters", "M")."""
        return where_in(self.file, self.lines, path)


def _freeze(value: Any) -> Any:
    if isinstance(value, dict):
        return _FrozenDict((k, _freeze(v)) for k, v in value.items())
    if isinstance(value, list):
        return tuple(_freeze(v) for v in value)
    return value


class _FrozenDict(tuple):
    """A mapping frozen as a tuple of pairs (hashable, immutable)."""

    def __new__(cls, items):
        return super().__new__(cls, tuple(items))


def _thaw(value: Any) -> Any:
    if isinstance(value, _FrozenDict):
        return {k: _thaw(v) for k, v in value}
    if isinstance(value, tuple):
        return [_thaw(v) for v in value]
    return value


# ---------------------------------------------------------------------------
# The schema: one row per key. Validation, its messages and the reference in
# docs/scenarios.md (`schema_reference`) all come from this table.

REQUIRED = type("Required", (), {"__repr__": lambda self: "required"})()
_MAX_TIME_S = 1e6     # 11.6 days: any time beyond is a typo (and would overflow the step count's meaning)
_MAX_COUNT = 2 ** 31 - 1


@dataclass(frozen=True)
class Key:
    """One scenario key: where it is, what it holds, its range or choices, default, unit and meaning.

    `path` is dotted; ``plants[]`` is every item of the list ``plants``. `type` is
    one of ``section`` (a mapping of the keys below it), ``items`` (a list of
    sections), ``mapping`` (free keys, checked by the code that reads them),
    ``seconds`` and ``number`` (finite floats), ``integer``, ``choice``,
    ``name`` (an identifier), ``text``, ``endpoint`` (``instance.port``) and
    ``link`` (docs/links.md).
    """

    path: str
    type: str
    default: Any = None
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: tuple[str, ...] = ()
    unit: str = ""
    doc: str = ""

    @property
    def leaf(self) -> str:
        return self.path.rpartition(".")[2]

    def range_text(self) -> str:
        """``0 < value <= 1e+06 s``, ``1 <= value``, ``jacobi | gauss-seidel`` or ''."""
        if self.choices:
            return " | ".join(self.choices)
        if self.low is None and self.high is None:
            return ""
        text = "" if self.low is None else f"{_num(self.low)} {'<' if self.low_open else '<='} "
        text += "value" + ("" if self.high is None else f" <= {_num(self.high)}")
        return text + (f" {self.unit}" if self.unit and self.type != "integer" else "")


def _num(x: float) -> str:
    """1, 0.001, 1e+06, 2147483647: a bound as a reader writes it."""
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e7 or isinstance(x, int) else f"{x:g}"


SCHEMA: tuple[Key, ...] = (
    Key("name", "text", "<file stem>", doc="the scenario's name, in the trace's metadata and run ids"),
    Key("description", "text", "", doc="free text"),
    Key("run", "section", doc="the run: time grid, coupling, mode, limits"),
    Key("run.stop_time", "seconds", 1.0, 0, _MAX_TIME_S, True, unit="s",
        doc="simulated time; a whole number of steps"),
    Key("run.step", "seconds", 0.001, 0, 1e3, True, unit="s", doc="the macro step h (at least 1 ns)"),
    Key("run.algorithm", "choice", "jacobi", choices=("jacobi", "gauss-seidel"),
        doc="how plants read each other's outputs within a step"),
    Key("run.order", "names", [], doc="gauss-seidel: every plant once, in stepping order (default: file order)"),
    Key("run.seed", "integer", 0, 0, 2 ** 63 - 1, doc="the scenario seed; each link derives its own from it"),
    Key("run.mode", "choice", "inline", choices=("inline", "lockstep", "realtime"),
        doc="one process, or stations as processes in lockstep or in real time (docs/distributed.md)"),
    Key("run.limits", "mapping", {}, doc="divergence bounds: `instance.port: b` (|value| <= b) or `[low, high]`"),
    Key("run.timeout", "seconds", 10.0, 0, _MAX_TIME_S, True, unit="s",
        doc="distributed modes: how long to wait for a peer's sample"),
    Key("run.startup_timeout", "seconds", 60.0, 0, _MAX_TIME_S, True, unit="s",
        doc="distributed modes: how long to wait for peers to appear"),
    Key("run.spin", "seconds", 1e-3, 0, 60, unit="s",
        doc="lockstep: poll (yielding the CPU) this long for a late sample before blocking; 0: block at once"),
    Key("run.max_miss_share", "number", 0.01, 0, 1,
        doc="realtime: a process missing more than this share of its step deadlines ends the run `late`"),
    Key("plants", "items", REQUIRED, doc="the FMUs, at least one"),
    Key("plants[].name", "name", REQUIRED, doc="instance name, unique among plants and controllers; the trace "
                                               "topic `/plants/<name>`"),
    Key("plants[].fmu", "text", REQUIRED, doc="a project FMU (`cosim fmu list`) or a path to an .fmu, relative "
                                              "to the scenario file"),
    Key("plants[].build", "mapping", {}, doc="build options of a project FMU (robot: `model` or `urdf`, `tool`)"),
    Key("plants[].parameters", "mapping", {}, doc="parameters and start values by variable name; a list fills "
                                                  "a vector `name[1]..name[n]`"),
    Key("controllers", "items", [], doc="the control laws"),
    Key("controllers[].name", "name", REQUIRED, doc="instance name, unique among plants and controllers"),
    Key("controllers[].type", "text", REQUIRED, doc="a registered short name (`cosim controllers`) or "
                                                    "`module:Class`"),
    Key("controllers[].period", "integer", 1, 1, _MAX_COUNT, unit="macro steps",
        doc="runs every N macro steps (outputs hold in between); its dt is period * step"),
    Key("controllers[].process", "choice", "inline", choices=("inline", "separate"),
        doc="separate: its own process in distributed modes"),
    Key("controllers[].parameters", "mapping", {}, doc="the controller's parameters (docs/controllers.md)"),
    Key("connections", "items", [], doc="signals from an output to an input"),
    Key("connections[].from", "endpoint", REQUIRED, doc="an output, `instance.port` or `instance.port[i]`"),
    Key("connections[].to", "endpoint", REQUIRED, doc="an input"),
    Key("connections[].delay", "seconds", 0.0, 0, _MAX_TIME_S, unit="s",
        doc="a constant delay of ceil(delay / step) steps; 0: a buffer copy"),
    Key("connections[].link", "link", None, doc="the full link model instead of delay (docs/links.md)"),
    Key("connections[].convert", "choice", "exact", choices=("exact", "round"),
        doc="round: a float output may feed an FMU's integer input, rounded half away from zero "
            "(docs/fmus.md, Types)"),
    Key("events", "items", [], doc="changes at a simulated time"),
    Key("events[].at", "seconds", REQUIRED, 0, _MAX_TIME_S, unit="s",
        doc="the time, on the step grid, at most run.stop_time"),
    Key("events[].set", "mapping", REQUIRED, doc="`instance.variable: value` (a finite number; text for an FMU's String or Binary variable)"),
    Key("record", "section", doc="what the trace holds"),
    Key("record.path", "text", "traces/<file stem>.mcap",
        doc="the trace file, relative to the current directory (--out overrides it)"),
    Key("record.variables", "endpoints", "all", doc="`all`, or a list of `instance.port`"),
    Key("record.every", "integer", 1, 1, _MAX_COUNT, unit="steps", doc="record every N-th step"),
    Key("record.frames", "section", doc="Foxglove's 3D panel: robot body frames and the scene (docs/traces.md, "
                                        "Foxglove); written for scenarios with a robot plant"),
    Key("record.frames.rate", "number", 60.0, 0, 1e6, unit="Hz",
        doc="FrameTransforms of every robot body frame at this rate (the recorded step nearest each 1 / rate); "
            "0: no frames and no scene"),
    Key("stations", "mapping", {}, doc="distributed modes: `station: [instance, ...]`, who runs where"),
    Key("metrics", "items", [], doc="what a run is judged by, computed from its trace after the run "
                                    "(docs/scenarios.md, Metrics)"),
    Key("metrics[].name", "name", REQUIRED, doc="the metric's name; its values are `<name> <quantity>` in "
                                                "`cosim run`'s output and summary.csv"),
    Key("metrics[].kind", "choice", REQUIRED, choices=tuple(METRIC_KINDS),
        doc="tracking (rms, max of reference - signal), peak, step (overshoot, settling_time), steady_state "
            "(error), passivity (energy into a port), growth (`unstable` when the oscillation grows), final (value: "
            "the last value; change: last - first), mean (mean, max)"),
    Key("metrics[].signal", "endpoint", None, doc="the signal judged, `instance.field` or `instance.field[i]` "
                                                  "(every kind but passivity)"),
    Key("metrics[].reference", "endpoint", None, doc="tracking: the signal to follow"),
    Key("metrics[].force", "endpoint", None, doc="passivity: the port's force f"),
    Key("metrics[].velocity", "endpoint", None, doc="passivity: the port's velocity v (f v > 0: power into the port)"),
    Key("metrics[].from", "seconds", 0.0, 0, _MAX_TIME_S, unit="s",
        doc="judge the run from this time on (step: the time of the step)"),
    Key("metrics[].target", "number", None, doc="step: the final value (default: the last value); "
                                                "steady_state: the set-point (default 0)"),
    Key("metrics[].band", "number", 0.02, 0, 1, True, doc="step: the settling band, a fraction of the step"),
    Key("metrics[].window", "seconds", 1.0, 0, _MAX_TIME_S, True, unit="s",
        doc="steady_state: averaged over the last window; growth: the window, at least one period of the "
            "oscillation"),
    Key("metrics[].cycles", "integer", 3, 1, 1000, doc="growth: this many window-to-window growths in a row"),
    Key("metrics[].ratio", "number", 2.0, 1, 1e6, True,
        doc="growth: ... and the last window's envelope at least this many times the first's"),
    Key("report", "section", doc="what `cosim report` shows of this run: the paper's claims it checks and its "
                                 "figures (docs/reproduction/README-format.md); checked by `cosim report`"),
    Key("report.paper", "text", REQUIRED, doc="the paper's short name in docs/papers.md, e.g. `seed 002`; the "
                                              "report groups scenarios by it"),
    Key("report.title", "text", "", doc="the scenario's heading in the report (default: its description)"),
    Key("report.notes", "text", "", doc="hand-written notes on the paper (Markdown), relative to the scenario "
                                        "file; included once under the paper's table"),
    Key("report.short", "mapping", {}, doc="`--short` runs: overrides as `path: value` (default: run.stop_time "
                                           "a tenth of the full run's)"),
    Key("report.claims", "items", [], doc="one row of the paper's table each"),
    Key("report.claims[].claim", "text", REQUIRED, doc="what the paper says, and where (equation, table, figure)"),
    Key("report.claims[].metric", "text", "", doc="the reproduced value: `<metric> <quantity>` of this "
                                                  "scenario's metrics: as `cosim run` prints it (a metric "
                                                  "with one quantity: its name alone)"),
    Key("report.claims[].status", "text", "", doc="instead of metric: the status the run must end with "
                                                  "(e.g. diverged, for a law the paper's claim makes unstable)"),
    Key("report.claims[].paper", "number", None, doc="the paper's value, SI units (omitted if it prints none)"),
    Key("report.claims[].expected", "mapping", None,
        doc="`{from: how, value: v}`: a value computed independently of cosim (closed form, python-control, "
            "pinocchio); the claim is judged against it, else against paper"),
    Key("report.claims[].tolerance", "mapping", None,
        doc="`{rel: r}` or `{abs: a}` around expected (else paper), or a bound `{max: b}` / `{min: b}` "
            "(`{min: a, max: b}`: both)"),
    Key("report.claims[].why", "text", "", doc="why this tolerance (or bound)"),
    Key("report.claims[].not_reproducible", "text", "", doc="instead of metric: why the co-simulation cannot "
                                                            "check this claim"),
    Key("report.claims[].test", "text", "", doc="instead of metric: the test that checks this claim where no "
                                                "metric can (`file::name`, what it compares); named, not run"),
    Key("report.figures", "items", [], doc="PNGs of this run, drawn by `cosim.plot.plot_signals`"),
    Key("report.figures[].signals", "names", REQUIRED, doc="`instance.field` or `instance.field[i]`, one "
                                                           "panel each"),
    Key("report.figures[].caption", "text", REQUIRED, doc="which figure of the paper it corresponds to and "
                                                          "what to compare"),
    Key("report.figures[].with", "names", [], doc="names of other scenarios of the same report whose runs "
                                                  "are drawn on the same axes"),
    Key("report.figures[].from", "seconds", None, 0, _MAX_TIME_S, unit="s", doc="the plot's time window start"),
    Key("report.figures[].to", "seconds", None, 0, _MAX_TIME_S, unit="s", doc="the plot's time window end"),
)

_BY_PATH = {k.path: k for k in SCHEMA}
_STATION = re.compile(r"[A-Za-z_][A-Za-z0-9_-]*")


def _children(prefix: str) -> dict[str, Key]:
    """The keys directly under a section: "" (the top), "run", "plants[]"."""
    start = f"{prefix}." if prefix else ""
    return {k.path[len(start):]: k for k in SCHEMA
            if k.path.startswith(start) and "." not in k.path[len(start):].replace("[]", "")}


def schema_reference() -> str:
    """The reference table of every scenario key, as docs/scenarios.md shows it (Markdown)."""
    rows = ["| key | type | range or choices | default | unit | meaning |", "|---|---|---|---|---|---|"]
    for k in SCHEMA:
        default = "" if k.default is None else ("required" if k.default is REQUIRED else
                                                f"`{_yaml_text(k.default)}`")
        rng = k.range_text().removesuffix(f" {k.unit}").replace("|", r"\|")
        doc = k.doc.replace("|", r"\|")
        rows.append(f"| `{k.path}` | {k.type} | {rng} | {default} | {k.unit} | {doc} |")
    return "\n".join(rows) + "\n"


def _yaml_text(value: Any) -> str:
    if isinstance(value, str):
        return value or '""'
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()


class _Problems(list):
    def add(self, doc: _Doc, path: Path_, what: str, fix: str = "") -> None:
        self.append(CosimError(what, where=doc.where(path), fix=fix))


def _check_keys(doc: _Doc, probs: _Problems, data: Any, prefix: str, path: Path_) -> dict:
    """`data` if it is a mapping (else a problem and {}); every unknown key is a problem."""
    allowed = _children(prefix)
    if not isinstance(data, dict):
        probs.add(doc, path, f"{format_path(path) or 'the document'} must be a mapping",
                  fix=f"give a mapping with keys {', '.join(sorted(allowed))}")
        return {}
    for key in data:
        if key not in allowed:
            probs.add(doc, path + (key,), f"unknown key {key!r}", fix=suggest(key, sorted(allowed)))
    return data


def _value(doc: _Doc, probs: _Problems, data: dict, key: Key, path: Path_) -> Any:
    """`data[key.leaf]` checked against its row of SCHEMA, or the default; None if wrong (a problem)."""
    where = path + (key.leaf,)
    if data.get(key.leaf) is None:
        if key.default is REQUIRED:
            probs.add(doc, where, f"{format_path(path) or 'the scenario'} needs {key.leaf}:", fix=key.doc)
        return None if key.default is REQUIRED else copy.deepcopy(key.default)
    v = data[key.leaf]
    problem = _problem(key, v)
    if problem:
        probs.add(doc, where, *problem)
        return None
    if key.type in ("seconds", "number"):
        return float(v)
    if key.type == "text" and not isinstance(v, str):
        return str(v)
    return v


def _problem(key: Key, v: Any) -> tuple[str, str] | None:
    """(what, fix) if `v` does not fit `key`'s type, range or choices."""
    t, rng = key.type, key.range_text()
    def shown() -> str:             # a value of hundreds of digits: its start and length
        return cut(repr(v), 40, keep=24)

    if t in ("seconds", "number", "integer"):
        whole = t == "integer"
        kind = "a whole number" + (f" of {key.unit}" if whole and key.unit else "") if whole else "a number"
        if isinstance(v, bool) or not isinstance(v, int if whole else (int, float)):
            return f"must be {kind}, got {shown()}", f"give {kind}" + (f": {rng}" if rng else "")
        try:
            finite = math.isfinite(v)
        except OverflowError:       # an integer beyond a float's range: above every integer key's high bound
            finite = whole
        if not finite:
            return f"must be a finite number, got {shown()}", f"give {kind}: {rng}"
        unit = f" {key.unit}" if key.unit and not whole else ""
        if key.low is not None and (v <= key.low if key.low_open else v < key.low):
            what = ("must be positive" if key.low_open and key.low == 0 else
                    f"must be {'more than' if key.low_open else 'at least'} {_num(key.low)}{unit}")
            return f"{what}, got {shown()}", f"give {kind}: {rng}"
        if key.high is not None and v > key.high:
            return f"must be at most {_num(key.high)}{unit}, got {shown()}", f"give {kind}: {rng}"
        return None
    if t == "choice":
        if not isinstance(v, str) or v not in key.choices:
            return f"unknown {key.leaf} {v!r}", suggest(v, key.choices)
        return None
    if t == "text":
        if isinstance(v, (dict, list)) or (key.default is REQUIRED and not str(v)):
            return f"must be text, got {shown()}", key.doc
        if isinstance(v, str) and (bad := _NON_PRINTABLE.search(v)):
            return f"{cut(repr(v), 60)} holds the control character U+{ord(bad.group()):04X}", "remove it (a \\0 or " \
                "\\x.. escape in a double-quoted string makes one)"
        return None
    if t == "name":
        if not isinstance(v, str) or not INSTANCE_NAME.fullmatch(v):
            return (f"{v!r} is not a name: ASCII letters, digits and _, not starting with a digit",
                    "names become trace topics and network keys, so they are identifiers: e.g. mass, robot_2")
        return None
    if t in ("mapping", "section"):
        if not isinstance(v, dict):
            return f"must be a mapping, got {shown()}", key.doc
        return None
    if t in ("items", "names"):
        if not isinstance(v, list):
            return f"must be a list, got {shown()}", key.doc
        return None
    return None     # endpoint, endpoints, link: read by their own functions


def _section(doc: _Doc, probs: _Problems, data: Any, prefix: str, path: Path_) -> dict[str, Any]:
    """Every scalar key of a section checked against SCHEMA: leaf -> value (None if wrong)."""
    data = _check_keys(doc, probs, data, prefix, path)
    return {leaf: _value(doc, probs, data, key, path) for leaf, key in _children(prefix).items()
            if key.type not in ("endpoint", "endpoints", "link", "items", "section")}


def _endpoint(doc, probs, text, path) -> Endpoint | None:
    if not isinstance(text, str) or "." not in text:
        probs.add(doc, path, f"{format_path(path)} must be 'instance.port', got {text!r}",
                  fix="for example 'mass.x' or 'robot.q[2]'")
        return None
    inst, _, port = text.partition(".")
    element = None
    if port.endswith("]") and "[" in port:
        base, _, idx = port[:-1].partition("[")
        if idx.isdigit() and int(idx) >= 1:
            port, element = base, int(idx)
    return Endpoint(inst, port, element)


def _items(doc: _Doc, probs: _Problems, data: dict, prefix: str) -> list[tuple[int, dict[str, Any], dict]]:
    """A list section's items: (index, checked values, raw item) for each item that is a mapping."""
    items = data.get(prefix)
    key = _BY_PATH[prefix]
    if items is None:
        return []
    if not isinstance(items, list):
        probs.add(doc, (prefix,), f"{prefix} must be a list, got {cut(repr(items), 60)}",
                  fix=f"give a list of mappings: {key.doc}")
        return []
    out = []
    for i, item in enumerate(items):
        if isinstance(item, dict):
            out.append((i, _section(doc, probs, item, prefix + "[]", (prefix, i)), item))
        else:
            _check_keys(doc, probs, item, prefix + "[]", (prefix, i))
    return out


def link_buffer_bytes(link: Any, h_ns: int, *, width: int = 1) -> int:
    """Bytes of a link's ring: (max delay steps + 1) slots of `width` floats and three stamps.

    The stamps (arrival step, sequence number, send time) are Python ints in lists
    (`cosim.links.Link`): 8 bytes of list pointer and up to 32 of int object each.
    """
    return (link.max_delay_steps(h_ns) + 1) * (8 * width + 3 * (8 + 32))


def parse_scenario(text: str, *, file: str = "<string>", overrides: Iterable[str] = ()) -> Scenario:
    """Parse and check a scenario document; raise ScenarioError listing every problem."""
    overrides = tuple(overrides)
    doc = _load_yaml(text, file)
    base_dir = str(Path(file).resolve().parent) if os.path.exists(file) else os.getcwd()
    problems = []
    plant_items = doc.data.get("plants") if isinstance(doc.data, dict) else None
    if isinstance(plant_items, list) and any(isinstance(p, dict) and "ssp" in p for p in plant_items):
        from .ssp import expand_ssp_plants     # plants: - ssp: system.ssp

        problems = expand_ssp_plants(doc.data, doc.lines, file=file, base_dir=base_dir)
    probs = _Problems(problems + apply_overrides(doc, overrides))
    top = _section(doc, probs, doc.data, "", ())
    data = doc.data if isinstance(doc.data, dict) else {}
    stem = Path(file).stem if file != "<string>" else "run"

    run = _section(doc, probs, data.get("run", {}), "run", ("run",))
    raw_run = data.get("run") if isinstance(data.get("run"), dict) else {}
    h_ns, stop_ns = _time_grid(doc, probs, run)
    plants = _plants(doc, probs, data, base_dir)
    controllers = _controllers(doc, probs, data, h_ns, {p.name for p in plants})
    order = _order(doc, probs, run, [p.name for p in plants])
    connections = _connections(doc, probs, data, base_dir)
    events = _events(doc, probs, data, h_ns, stop_ns)
    limits = _limits(doc, probs, raw_run.get("limits") if run["limits"] is not None else None)
    record = _record(doc, probs, data.get("record", {}) or {}, stem)
    metrics = _metrics(doc, probs, data)
    report = _report(doc, probs, data, metrics)
    stations = _stations(doc, probs, data, [p.name for p in plants] + [c.name for c in controllers])
    _memory_budget(doc, probs, connections, h_ns, stop_ns // h_ns, run["mode"])

    if probs:
        raise ScenarioError(list(probs))
    return Scenario(
        file=file,
        base_dir=base_dir,
        text=text,
        name=stem if top["name"] == "<file stem>" else top["name"],
        description=top["description"] or "",
        run=RunSpec(stop_ns, h_ns, stop_ns // h_ns, run["algorithm"], tuple(order), run["seed"], run["mode"],
                    tuple(limits), run["timeout"], run["startup_timeout"], run["spin"], run["max_miss_share"]),
        plants=tuple(plants),
        controllers=tuple(controllers),
        connections=tuple(connections),
        events=tuple(events),
        record=record,
        stations=tuple(stations),
        overrides=tuple(overrides),
        metrics=tuple(metrics),
        report=report,
        effective=effective_text(doc.data),
        lines=dict(doc.lines),
    )


def effective_text(data: Any) -> str:
    """The scenario document after its ``--set`` overrides as YAML: keys in file order, floats as repr writes them."""
    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True, width=10 ** 6)


def _time_grid(doc: _Doc, probs: _Problems, run: dict[str, Any]) -> tuple[int, int]:
    """(h_ns, stop_ns), the stop time a whole number of steps; wrong values keep a usable grid."""
    step, stop = run["step"], run["stop_time"]
    h_ns = seconds_to_ns(step) if step else 1_000_000
    if step and h_ns < 1:
        probs.add(doc, ("run", "step"), "run.step is below 1 ns", fix="give the macro step in seconds, e.g. 0.001")
        h_ns = 1
    stop_ns = seconds_to_ns(stop) if stop else h_ns
    if stop and stop_ns % h_ns:
        probs.add(doc, ("run", "stop_time"), f"run.stop_time = {stop} s is not a whole number of steps of "
                  f"{h_ns / 1e9:g} s", fix=f"use {stop_ns // h_ns * h_ns / 1e9:g} or "
                                           f"{(stop_ns // h_ns + 1) * h_ns / 1e9:g}")
    return h_ns, max(stop_ns // h_ns, 1) * h_ns


def _names(doc: _Doc, probs: _Problems, items, kind: str) -> list[tuple[int, dict[str, Any], dict]]:
    """The items of a plants/controllers list that have a valid name, unique within the list."""
    out, seen = [], {}
    for i, item, raw in items:
        name = item["name"]
        if name is None:
            continue
        if name in seen:
            probs.add(doc, (kind, i, "name"), f"duplicate name {name!r} (also {format_path((kind, seen[name]))})",
                      fix="give every plant and controller its own name")
            continue
        seen[name] = i
        out.append((i, item, raw))
    return out


def _plants(doc: _Doc, probs: _Problems, data: dict, base_dir: str) -> list[PlantSpec]:
    plants = []
    for i, item, raw in _names(doc, probs, _items(doc, probs, data, "plants"), "plants"):
        fmu, build, params = item["fmu"], item["build"] or {}, item["parameters"] or {}
        if fmu is None:
            continue
        if fmu.endswith(".fmu") and not (Path(base_dir) / fmu).is_file():
            probs.add(doc, ("plants", i, "fmu"), f"FMU file {fmu!r} does not exist (looked in {base_dir})",
                      fix="give a path relative to the scenario file")
        if isinstance(build.get("urdf"), str):   # like fmu: relative to the scenario file
            urdf = Path(base_dir) / build["urdf"]
            if not urdf.is_file():
                probs.add(doc, ("plants", i, "build", "urdf"), f"URDF file {build['urdf']!r} does not exist "
                          f"(looked in {base_dir})", fix="give a path relative to the scenario file")
            build = {**build, "urdf": str(urdf)}
        plants.append(PlantSpec(item["name"], fmu, tuple((str(k), str(v)) for k, v in build.items()),
                                tuple((str(k), _freeze(v)) for k, v in params.items()), doc.where(("plants", i))))
    if not plants:
        probs.add(doc, ("plants",), "a scenario needs at least one plant", fix="add plants: [{name: ..., fmu: ...}]")
    return plants


def _controllers(doc: _Doc, probs: _Problems, data: dict, h_ns: int, plant_names: set[str]) -> list[ControllerSpec]:
    controllers = []
    for i, item, raw in _names(doc, probs, _items(doc, probs, data, "controllers"), "controllers"):
        if item["name"] in plant_names:
            probs.add(doc, ("controllers", i, "name"), f"duplicate name {item['name']!r}: a plant has it too",
                      fix="give every plant and controller its own name")
            continue
        period = raw.get("period")
        if item["period"] is None and isinstance(period, float) and 0 < period < 1 and \
                (period * 1e9 / h_ns).is_integer():     # a period in seconds: say what it would be in steps
            where = doc.where(("controllers", i, "period"))
            for p in probs:
                if p.where == where:
                    p.what += f" ({period} s at h = {h_ns / 1e9:g} s would be period: {period * 1e9 / h_ns:g})"
        if item["type"] is None:
            continue
        controllers.append(ControllerSpec(item["name"], item["type"],
                                          tuple((str(k), _freeze(v)) for k, v in (item["parameters"] or {}).items()),
                                          item["period"] or 1, item["process"] or "inline",
                                          doc.where(("controllers", i))))
    return controllers


def _order(doc: _Doc, probs: _Problems, run: dict[str, Any], plant_names: list[str]) -> list[str]:
    order = run["order"] or []
    if not all(isinstance(o, str) for o in order):
        probs.add(doc, ("run", "order"), "run.order must be a list of plant names",
                  fix=f"list {', '.join(plant_names)}")
        return []
    for j, o in enumerate(order):
        if o not in plant_names:
            probs.add(doc, ("run", "order", j), f"run.order names unknown plant {o!r}",
                      fix=suggest(o, sorted(plant_names)))
    if run["algorithm"] == "gauss-seidel" and order and sorted(order) != sorted(plant_names):
        probs.add(doc, ("run", "order"), "run.order must list every plant exactly once",
                  fix=f"list {', '.join(plant_names)}")
    return order


def _connections(doc: _Doc, probs: _Problems, data: dict, base_dir: str) -> list[ConnectionSpec]:
    from .links import link_spec_from_yaml

    connections = []
    for i, item, raw in _items(doc, probs, data, "connections"):
        src = _endpoint(doc, probs, raw.get("from"), ("connections", i, "from"))
        dst = _endpoint(doc, probs, raw.get("to"), ("connections", i, "to"))
        if "delay" in raw and "link" in raw:
            probs.add(doc, ("connections", i), "give delay or link, not both", fix="put the delay inside link:")
        link = None
        if (problem := _replay_problem(raw.get("link"), base_dir)) is not None:
            probs.add(doc, ("connections", i, "link", "replay"), *problem)
            continue
        if raw.get("link") is not None:
            try:
                link = link_spec_from_yaml(raw["link"], base_dir=base_dir)
            except ValueError as exc:
                probs.add(doc, ("connections", i, "link"), str(exc), fix="see docs/links.md")
                continue
            except OverflowError:      # round(1e300 * 1e9) in ns
                probs.add(doc, ("connections", i, "link"), f"a time in the link is too large: more than "
                          f"{_num(_MAX_TIME_S)} s", fix="give delays, jitters and profiles in seconds (docs/links.md)")
                continue
            except TypeError as exc:   # a value links.py does not expect
                probs.add(doc, ("connections", i, "link"), f"not a link: {exc}", fix="see docs/links.md")
                continue
            if link.max_delay_ns() > _MAX_TIME_S * 1e9:
                probs.add(doc, ("connections", i, "link"), f"the link's largest delay is "
                          f"{link.max_delay_ns() / 1e9:g} s, more than {_num(_MAX_TIME_S)} s",
                          fix="give delays, jitters and profiles in seconds")
                continue
        elif item["delay"]:
            link = link_spec_from_yaml(item["delay"], base_dir=base_dir)
        if src and dst:
            connections.append(ConnectionSpec(src, dst, link, doc.where(("connections", i)), item["convert"]))
    return connections


def _replay_problem(link: Any, base_dir: str) -> tuple[str, str] | None:
    """(what, fix) if a link's replay file is not a regular file of at most MAX_REPLAY_BYTES (before reading it)."""
    replay = link.get("replay") if isinstance(link, dict) else None
    if not isinstance(replay, str) or _NON_PRINTABLE.search(replay):
        return None if not isinstance(replay, str) else (f"{cut(repr(replay), 60)} holds a control character",
                                                          "give the CSV's path")
    path = Path(base_dir) / replay
    try:
        if not path.exists():
            return None                      # links.py says it cannot be read, with the fix
        if not path.is_file():
            return f"replay {replay!r} is not a regular file", "give the path of a CSV file (t, delay)"
        size = path.stat().st_size
    except OSError as exc:
        return f"replay {replay!r}: {exc.strerror}", "give the path of a CSV file (t, delay)"
    if size > MAX_REPLAY_BYTES:
        return (f"replay {replay!r} is {size / 2**20:.1f} MiB; a replay CSV is at most "
                f"{MAX_REPLAY_BYTES // 2**20} MiB", "resample the recorded delays (one row per change is enough)")
    return None


def _events(doc: _Doc, probs: _Problems, data: dict, h_ns: int, stop_ns: int) -> list[EventSpec]:
    events = []
    from_set = doc.lines.get(("run", "stop_time")) == -1    # a run cut short by --set skips later events
    for i, item, raw in _items(doc, probs, data, "events"):
        at, sets = item["at"], item["set"]
        if sets is not None and not sets:
            probs.add(doc, ("events", i, "set"), "set must map 'instance.variable' to a value",
                      fix="for example set: {mass.F_ext: 1.0}")
        if at is None or not sets:
            continue
        at_ns = seconds_to_ns(at)
        if at_ns > stop_ns and not from_set:
            probs.add(doc, ("events", i, "at"), f"event time {at} s is after run.stop_time = {stop_ns / 1e9} s, "
                      "so it never happens", fix=f"use a time up to {stop_ns / 1e9:g} s, or raise run.stop_time")
            continue
        if at_ns % h_ns:
            probs.add(doc, ("events", i, "at"), f"event time {at} s is not on the step grid of {h_ns / 1e9:g} s",
                      fix=f"use {at_ns // h_ns * h_ns / 1e9:g} or {(at_ns // h_ns + 1) * h_ns / 1e9:g}")
            continue
        for target, value in sets.items():
            path = ("events", i, "set", target)
            ep = _endpoint(doc, probs, target, path)
            if isinstance(value, str):     # for a String or Binary (hex text) variable: checked by the wiring
                if ep:
                    events.append(EventSpec(at_ns // h_ns, ep, value, doc.where(path)))
            elif isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                probs.add(doc, path, f"must be a finite number, got {cut(repr(value), 60)}",
                          fix="give a number in SI units")
            elif ep:
                events.append(EventSpec(at_ns // h_ns, ep, float(value), doc.where(path)))
    return events


def _limits(doc: _Doc, probs: _Problems, raw: Any) -> list[tuple[Endpoint, float, float]]:
    limits = []
    for target, bound in (raw or {}).items():
        ep = _endpoint(doc, probs, target, ("run", "limits", target))
        number = (int, float)
        if isinstance(bound, number) and not isinstance(bound, bool) and bound > 0:
            lo, hi = -float(bound), float(bound)
        elif (isinstance(bound, list) and len(bound) == 2
              and all(isinstance(b, number) and not isinstance(b, bool) for b in bound) and bound[0] < bound[1]):
            lo, hi = float(bound[0]), float(bound[1])
        else:
            probs.add(doc, ("run", "limits", target), f"limit {cut(repr(bound), 60)} is neither a positive bound nor "
                      "[low, high]", fix="for example mass.x: 1.0 or mass.x: [-0.1, 0.5]")
            continue
        if ep:
            limits.append((ep, lo, hi))
    return limits


def _record(doc: _Doc, probs: _Problems, raw: Any, stem: str) -> RecordSpec:
    rec = _section(doc, probs, raw, "record", ("record",))
    path = rec["path"] if rec["path"] not in (None, "traces/<file stem>.mcap") else os.path.join("traces",
                                                                                                  f"{stem}.mcap")
    raw = raw if isinstance(raw, dict) else {}
    variables = raw.get("variables", "all")
    rec_vars: tuple[Endpoint, ...] | None = None
    if variables != "all":
        if not isinstance(variables, list):
            probs.add(doc, ("record", "variables"), "record.variables is 'all' or a list of 'instance.variable'",
                      fix="for example variables: [mass.x, adm.F]")
        else:
            rec_vars = tuple(e for j, v in enumerate(variables)
                             if (e := _endpoint(doc, probs, v, ("record", "variables", j))))
    frames = _section(doc, probs, raw.get("frames", {}) or {}, "record.frames", ("record", "frames"))
    rate = frames["rate"] if frames["rate"] is not None else 0.0
    return RecordSpec(path, rec_vars, rec["every"] or 1, rate)


def _metrics(doc: _Doc, probs: _Problems, data: dict) -> list[MetricSpec]:
    """The ``metrics:`` items; each kind's signals are required (`METRIC_KINDS`), names unique."""
    out: list[MetricSpec] = []
    for i, item, raw in _items(doc, probs, data, "metrics"):
        if item["name"] is None or item["kind"] is None:
            continue
        if any(m.name == item["name"] for m in out):
            probs.add(doc, ("metrics", i, "name"), f"metric {item['name']!r} is defined twice",
                      fix="give every metric its own name")
            continue
        roles = METRIC_KINDS[item["kind"]]
        signals = []
        for role in ("signal", "reference", "force", "velocity"):
            if raw.get(role) is None:
                if role in roles:
                    probs.add(doc, ("metrics", i), f"a {item['kind']} metric needs {role}:",
                              fix=_BY_PATH[f"metrics[].{role}"].doc)
                continue
            if role not in roles:
                probs.add(doc, ("metrics", i, role), f"{role}: is not used by a {item['kind']} metric",
                          fix=f"a {item['kind']} metric takes {', '.join(roles)}")
                continue
            if (ep := _endpoint(doc, probs, raw[role], ("metrics", i, role))) is not None:
                signals.append((role, ep))
        if len(signals) == len(roles):
            out.append(MetricSpec(item["name"], item["kind"], tuple(signals), item["from"] or 0.0, item["target"],
                                  item["band"], item["window"], item["cycles"], item["ratio"],
                                  doc.where(("metrics", i))))
    return out


_TOLERANCES = ("rel", "abs", "min", "max")


def _report(doc: _Doc, probs: _Problems, data: dict, metrics: list[MetricSpec]) -> ReportSpec | None:
    """The ``report:`` section (docs/reproduction/README-format.md); None if there is none."""
    from .errors import STATUSES

    raw = data.get("report")
    if raw is None:
        return None
    top = _section(doc, probs, raw, "report", ("report",))
    if not isinstance(raw, dict):
        return None
    parts: dict[str, list[tuple[int, dict, dict]]] = {}
    for part in ("claims", "figures"):
        items = raw.get(part) or []
        if not isinstance(items, list):
            probs.add(doc, ("report", part), f"report.{part} must be a list, got {cut(repr(items), 60)}",
                      fix=_BY_PATH[f"report.{part}"].doc)
            items = []
        parts[part] = [(i, _section(doc, probs, item, f"report.{part}[]", ("report", part, i)), item)
                       for i, item in enumerate(items)]
    names = {m.name for m in metrics}
    claims = []
    for i, c, item in parts["claims"]:
        if not isinstance(item, dict):
            continue
        path = ("report", "claims", i)
        given = [k for k in ("metric", "status", "not_reproducible", "test") if c.get(k)]
        if len(given) != 1:
            probs.add(doc, path, f"a claim needs one of metric:, status:, test:, not_reproducible: (got "
                                 f"{', '.join(given) or 'none'})",
                      fix="metric: the reproduced value; status: the run's end; test: the test that checks it; "
                          "not_reproducible: why not")
            continue
        metric, status = c["metric"] or "", c["status"] or ""
        if metric and metric.split(" ")[0] not in names:
            probs.add(doc, path + ("metric",), f"claim metric {metric!r} is not in this scenario's metrics:",
                      fix=suggest(metric.split(" ")[0], sorted(names)) if names else "add a metrics: item")
        if status and status not in (st.name for st in STATUSES):
            probs.add(doc, path + ("status",), f"unknown status {status!r}",
                      fix=suggest(status, [st.name for st in STATUSES]))
        tol: list[tuple[str, float]] = []
        for k, v in (c["tolerance"] or {}).items():
            if k not in _TOLERANCES:
                probs.add(doc, path + ("tolerance", k), f"unknown tolerance {k!r}", fix=suggest(k, _TOLERANCES))
            elif isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or \
                    (k in ("rel", "abs") and v < 0):
                probs.add(doc, path + ("tolerance", k), f"tolerance {k} must be a finite number"
                          f"{' >= 0' if k in ('rel', 'abs') else ''}, got {v!r}", fix=_BY_PATH[
                              "report.claims[].tolerance"].doc)
            else:
                tol.append((k, float(v)))
        kinds = {k for k, _ in tol}
        if len(kinds & {"rel", "abs"}) > 1 or (kinds & {"rel", "abs"} and kinds & {"min", "max"}):
            probs.add(doc, path + ("tolerance",), "give rel or abs, or min and/or max, not several",
                      fix=_BY_PATH["report.claims[].tolerance"].doc)
        expected = None
        if c["expected"] is not None:
            e = c["expected"]
            v = e.get("value")
            if set(e) != {"from", "value"} or not isinstance(e.get("from"), str) or isinstance(v, bool) or \
                    not isinstance(v, (int, float)) or not math.isfinite(v):
                probs.add(doc, path + ("expected",), f"expected must be {{from: text, value: a finite number}}, "
                                                     f"got {cut(repr(e), 60)}",
                          fix=_BY_PATH["report.claims[].expected"].doc)
            else:
                expected = (e["from"], float(v))
        if metric and kinds & {"rel", "abs"} and expected is None and c["paper"] is None:
            probs.add(doc, path + ("tolerance",), "a rel or abs tolerance needs paper: or expected: to be "
                                                  "around", fix="give the paper's value, or a bound {max: b}")
        claims.append(ClaimSpec(c["claim"], metric, status, c["not_reproducible"] or "", c["paper"], expected,
                                tuple(tol), c["why"] or "", doc.where(path), c["test"] or ""))
    figures = []
    for i, f, item in parts["figures"]:
        if not isinstance(item, dict) or f["signals"] is None or f["caption"] is None:
            continue
        bad = [s for s in f["signals"] + (f["with"] or []) if not isinstance(s, str) or not s]
        if bad or not f["signals"]:
            probs.add(doc, ("report", "figures", i), f"figure signals and with must be non-empty lists of names, "
                      f"got {cut(repr(bad or f['signals']), 60)}", fix=_BY_PATH["report.figures[].signals"].doc)
            continue
        figures.append(FigureSpec(tuple(f["signals"]), f["caption"], tuple(f["with"] or ()), f["from"], f["to"],
                                  doc.where(("report", "figures", i))))
    short = tuple(f"{k}={yaml.safe_dump(v, default_flow_style=True).strip().removesuffix('...').strip()}"
                  for k, v in (top["short"] or {}).items())
    return ReportSpec(top["paper"] or "", top["title"] or "", top["notes"] or "", short, tuple(claims),
                      tuple(figures))


def _stations(doc: _Doc, probs: _Problems, data: dict, names: list[str]) -> list[tuple[str, tuple[str, ...]]]:
    raw = data.get("stations") if isinstance(data.get("stations"), dict) else {}
    stations, placed = [], {}
    for st, members in raw.items():
        if st == "orchestrator" or not (isinstance(st, str) and _STATION.fullmatch(st)):
            probs.add(doc, ("stations", st), f"station name {st!r} is reserved or not an identifier",
                      fix="name stations with ASCII letters, digits, _ and - (not 'orchestrator')")
            continue
        if not isinstance(members, list):
            probs.add(doc, ("stations", st), f"station {st!r} must list plant and controller names",
                      fix=f"for example {st}: [{', '.join(names[:2])}]")
            continue
        for j, m in enumerate(members):
            if not isinstance(m, str) or m not in names:
                probs.add(doc, ("stations", st, j), f"station {st!r} names unknown instance {cut(repr(m), 60)}",
                          fix=suggest(m, names))
            elif m in placed:
                probs.add(doc, ("stations", st, j), f"{m!r} is in stations {placed[m]!r} and {st!r}",
                          fix="put every instance in one station")
            else:
                placed[m] = st
        stations.append((st, tuple(str(m) for m in members)))
    return stations


def _memory_budget(doc: _Doc, probs: _Problems, connections: list[ConnectionSpec], h_ns: int, n_steps: int,
                   mode: Any) -> None:
    """Refuse a run whose delay rings (and realtime per-step records) exceed MEMORY_BUDGET_BYTES.

    A ring is sized for one element per slot here (the port sizes are the FMUs'):
    a vector port multiplies its floats, so this is the least the run needs;
    `cosim.wiring.build_wiring` checks again with the ports' sizes.
    """
    rings = [(link_buffer_bytes(c.link, h_ns), i, c) for i, c in enumerate(connections) if c.link is not None]
    per_step = 16 * (n_steps + 1) if mode == "realtime" else 0    # lateness and work, one float each a step
    if sum(b for b, _, _ in rings) + per_step <= MEMORY_BUDGET_BYTES:
        return
    budget = f"{MEMORY_BUDGET_BYTES / 2**30:g} GiB"
    largest, i, c = max(rings, key=lambda r: r[0], default=(0, -1, None))
    if largest >= per_step:
        probs.add(doc, ("connections", i), f"the link {c.src} -> {c.dst} delays up to "
                  f"{c.link.max_delay_ns() / 1e9:g} s, {c.link.max_delay_steps(h_ns)} steps of {h_ns / 1e9:g} s: "
                  f"its buffer needs {largest / 2**30:.3g} GiB or more, over the run's memory budget of {budget}",
                  fix="give a shorter delay or jitter, or a longer run.step")
    else:
        probs.add(doc, ("run", "stop_time"), f"a realtime run of {n_steps} steps keeps {per_step / 2**30:.3g} GiB "
                  f"of per-step records, over the run's memory budget of {budget}",
                  fix="give a shorter run.stop_time or a longer run.step")


def load_scenario(path: str | os.PathLike, *, overrides: Iterable[str] = ()) -> Scenario:
    """Read and parse a scenario file; ScenarioError if missing, unreadable, too large, not UTF-8 or invalid.

    An ``.ssp`` file is read as the scenario of its system (`cosim.ssp.ssp_scenario_source`).
    """
    path = str(path)
    if path.endswith(".ssp"):
        from .ssp import ssp_scenario_source

        return parse_scenario(ssp_scenario_source(path, overrides=overrides), file=path, overrides=overrides)
    try:
        if Path(path).is_dir():
            raise ScenarioError([CosimError(f"{path} is a directory, not a scenario file", where=path,
                                            fix="give a .yaml file; scenarios/ holds the shipped ones")])
        with open(path, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise ScenarioError([CosimError(f"scenario file {path} does not exist", where=path,
                                        fix="check the path; scenarios/ holds the shipped ones")])
    except OSError as exc:
        raise ScenarioError([CosimError(f"cannot read {path}: {exc.strerror}", where=path)])
    if len(data) > MAX_FILE_BYTES:
        raise ScenarioError([_too_large(path, os.path.getsize(path) if os.path.isfile(path) else len(data))])
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise ScenarioError([CosimError(
            f"not UTF-8 text: byte 0x{data[exc.start]:02x} at offset {exc.start} (line {line}) "
            + ("; this looks like a binary file" if b"\x00" in data[:1024] else ""),
            where=f"{path}:{line}", fix="save the scenario as UTF-8 (or give the YAML file, not another one)")])
    return parse_scenario(text, file=path, overrides=overrides)
