"""`cosim report`: run scenarios, judge the papers' claims in their ``report:`` sections, write the page.

Index: `make_report`, `judge_claim`, `ClaimRow`, `ScenarioResult`, `paper_citation`.

Each scenario runs through `cosim.runner.run` (the one mode entry point); its
``metrics:`` are evaluated by `cosim.metrics.judge_run`; each claim of its ``report:``
(docs/reproduction/README-format.md) becomes a row of its paper's table, each figure a PNG
drawn by `cosim.plot.plot_signals`. The page is ``index.md`` and ``index.html`` (the
Markdown converted by the ``markdown`` package) in the output directory, naming the command
that generated it at its top.
"""

from __future__ import annotations

import math
import re
import shlex
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

from .errors import CosimError

#: A PNG larger than this is a warning: the figures are committed with the page.
MAX_PNG_BYTES = 150_000


@dataclass
class ClaimRow:
    """One claim judged: a row of its paper's table."""

    scenario: str
    claim: str
    paper: str           # the paper's value as shown ("" if it prints none)
    reproduced: str      # the reproduced value as shown
    tolerance: str       # the tolerance or bound, and why
    verdict: str         # pass | fail | shown | tested | not reproducible
    reason: str = ""     # why it fails, or is not reproducible
    value: float | None = None   # the reproduced value itself (None for status and not_reproducible claims)


@dataclass
class ScenarioResult:
    """What one scenario's run gave the report."""

    name: str
    title: str
    paper: str
    status: str
    message: str
    wall_s: float
    sim_s: float
    rows: list[ClaimRow] = field(default_factory=list)
    figures: list[tuple[str, str]] = field(default_factory=list)    # (png file name, caption)
    notes: str = ""                                                 # path of the paper's notes, or ""


def _fmt(value: float, unit: str = "") -> str:
    """A value as a table shows it: 4 significant digits and its unit."""
    if value is None:
        return ""
    if math.isinf(value) or math.isnan(value):
        text = str(value)
    else:
        text = f"{value:.4g}"
    return f"{text} {unit}".strip()


def _tolerance_text(claim, unit: str) -> str:
    tol = dict(claim.tolerance)
    if "rel" in tol:
        text = f"±{tol['rel'] * 100:g} %"
    elif "abs" in tol:
        text = f"±{_fmt(tol['abs'], unit)}"
    elif tol:
        text = " and ".join(f"{'≥' if k == 'min' else '≤'} {_fmt(v, unit)}" for k, v in sorted(tol.items(),
                                                                                           key=lambda kv: kv[0] != "min"))
    else:
        text = ""
    if claim.expected:
        text += f" of {_fmt(claim.expected[1], unit)} ({claim.expected[0]})" if text else \
            f"expected {_fmt(claim.expected[1], unit)} ({claim.expected[0]})"
    if claim.why:
        text += f": {claim.why}" if text else claim.why
    return text


def _metric_key(claim, verdict) -> str:
    """The Verdict key a claim's ``metric`` names: ``<metric> <quantity>``, or a metric's one quantity."""
    if " " in claim.metric:
        return claim.metric
    keys = [k for k in verdict.units if k.split(" ", 1)[0] == claim.metric]
    if len(keys) > 1:
        raise CosimError(f"claim metric {claim.metric!r} has several quantities", where=claim.where,
                         fix="name one: " + ", ".join(repr(k) for k in keys))
    return keys[0] if keys else claim.metric


def judge_claim(claim, *, scenario: str, status: str, verdict, notes: Sequence[str] = ()) -> ClaimRow:
    """Judge one ``report.claims`` item against a finished run (docs/reproduction/README-format.md).

    Parameters
    ----------
    claim : cosim.scenario.ClaimSpec
        The claim.
    scenario : str
        The scenario's name (the row's first column).
    status : str
        The run's status (`cosim.errors.STATUSES`).
    verdict : cosim.metrics.Verdict or None
        Its metrics' values (None if it has none).
    notes : sequence of str
        The verdict's notes (metrics the run could not compute), shown as a missing value's reason.

    Raises
    ------
    CosimError
        The claim names a quantity its metric does not have.
    """
    paper = "" if claim.paper is None else _fmt(claim.paper)
    row = ClaimRow(scenario, claim.claim, paper, "", "", "")
    if claim.not_reproducible:
        row.verdict, row.reason = "not reproducible", claim.not_reproducible
        return row
    if claim.test:
        row.verdict, row.reproduced = "tested", f"`{claim.test}`"
        return row
    if claim.status:
        row.reproduced, row.tolerance = f"run {status}", f"the run ends {claim.status}"
        row.verdict = "pass" if status == claim.status else "fail"
        if row.verdict == "fail":
            row.reason = f"the run ended {status}, not {claim.status}"
        return row
    values = verdict.values if verdict else {}
    key = _metric_key(claim, verdict) if verdict else claim.metric
    unit = verdict.units.get(key, "") if verdict else ""
    row.paper = "" if claim.paper is None else _fmt(claim.paper, unit)
    row.tolerance = _tolerance_text(claim, unit)
    if key not in values:
        known = {k.split(" ", 1)[0] for k in values}
        if claim.metric.split(" ", 1)[0] in known:
            raise CosimError(f"claim metric {claim.metric!r}: its metric has no such quantity", where=claim.where,
                             fix="quantities: " + ", ".join(k for k in values if k.startswith(
                                 claim.metric.split(' ', 1)[0] + " ")))
        row.verdict = "fail"
        row.reason = "no value: " + ("; ".join(notes) or f"the run ended {status}")
        return row
    value = values[key]
    row.value, row.reproduced = value, _fmt(value, unit)
    tol = dict(claim.tolerance)
    if not tol:
        row.verdict = "shown"
        return row
    if "rel" in tol or "abs" in tol:
        ref = claim.expected[1] if claim.expected else claim.paper
        allowed = tol["abs"] if "abs" in tol else tol["rel"] * abs(ref)
        ok = math.isfinite(value) and abs(value - ref) <= allowed
        reason = f"{_fmt(value, unit)} is {_fmt(abs(value - ref), unit)} from {_fmt(ref, unit)}, more than " \
                 f"{_fmt(allowed, unit)}"
    else:
        ok = not math.isnan(value) and tol.get("min", -math.inf) <= value <= tol.get("max", math.inf)
        reason = f"{_fmt(value, unit)} is outside the bound"
    row.verdict = "pass" if ok else "fail"
    row.reason = "" if ok else reason
    return row


def paper_citation(short_name: str, papers_md: str | Path | None = None) -> str:
    """The citation of a paper's short name (``seed 002``) in docs/papers.md's table, or ""."""
    path = Path(papers_md) if papers_md else Path(__file__).resolve().parents[1] / "docs" / "papers.md"
    try:
        text = path.read_text(encoding="utf-8")
    except OSError:
        return ""
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 2 and cells[0] == short_name:
            return cells[1]
    return ""


def _run_one(scenario, trace: Path):
    """Run a scenario to `trace`: its RunResult (a diverged run's too), its metrics' Verdict, the wall time (s)."""
    from .errors import Diverged
    from .metrics import judge_run
    from .runner import run

    t0 = time.perf_counter()
    try:
        result = run(scenario, out=str(trace))
    except Diverged as exc:
        result = getattr(exc, "result", None)
        if result is None:
            raise
        result.status = "diverged"
        result.message = result.message or exc.message()
    verdict = judge_run(scenario, result)
    return result, verdict, time.perf_counter() - t0


def make_report(paths: Sequence[str], *, out: str | Path, short: bool = False, traces: str | Path | None = None,
                command: str = "", progress: Callable[[str], None] | None = None) -> list[ScenarioResult]:
    """Run every scenario in `paths`, judge its claims, draw its figures, write index.md and index.html.

    Parameters
    ----------
    paths : sequence of str
        Scenario files; those without a ``report:`` section are named on the page and not run.
    out : path
        The directory of index.md, index.html and the PNGs (created).
    short : bool
        Run each scenario with its ``report.short`` overrides (default: a tenth of its stop time);
        its figures' signals are checked against the traces, not drawn.
    traces : path, optional
        Keep the traces here (default: a temporary directory, removed at the end).
    command : str
        The command line named at the top of the page.
    progress : callable, optional
        ``progress(line)``: one line per scenario started and finished.

    Returns
    -------
    list of ScenarioResult
        In the order of `paths`.

    Raises
    ------
    CosimError
        A scenario is missing or invalid, or none has a ``report:`` section; a figure names a scenario
        that is not in the report; a run failed for another reason than diverging.
    """
    from .scenario import load_scenario

    progress = progress or (lambda line: None)
    scenarios, skipped = [], []
    for path in paths:
        scenario = load_scenario(path)
        if scenario.report is None:       # scenarios/seed00*.yaml holds some that are no paper's claim
            skipped.append(scenario.name)
            progress(f"report: {path}: no report: section, not run")
            continue
        if short:
            scenario = load_scenario(path, overrides=scenario.report.short or (_tenth(scenario),))
        scenarios.append(scenario)
    if not scenarios:
        raise CosimError("none of the scenarios has a report: section", where=", ".join(paths),
                         fix="add one (docs/reproduction/README-format.md)")
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise CosimError(f"two scenarios are named {dup!r}", fix="give each scenario of a report its own name")
    for s in scenarios:
        notes = Path(s.file).resolve().parent / s.report.notes
        if s.report.notes and not notes.is_file():     # before the runs, not after them
            raise CosimError(f"no notes file {s.report.notes!r} ({notes})",
                             where=s.where("report", "notes"), fix="the path is relative to the scenario file")
        for fig in s.report.figures:
            for other in fig.with_:
                if other not in names:
                    raise CosimError(f"figure with: {other!r} is not a scenario of this report", where=fig.where,
                                     fix=f"scenarios in it: {', '.join(names)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="cosim-report-") as tmp:
        trace_dir = Path(traces) if traces else Path(tmp)
        trace_dir.mkdir(parents=True, exist_ok=True)
        results = []
        for i, s in enumerate(scenarios, 1):
            progress(f"report: [{i}/{len(scenarios)}] {s.name}: running {s.run.stop_ns / 1e9:g} s "
                     f"({s.run.n_steps} steps)")
            result, verdict, wall = _run_one(s, trace_dir / f"{s.name}.mcap")
            rows = [judge_claim(c, scenario=s.name, status=result.status, verdict=verdict,
                                notes=verdict.notes if verdict else ()) for c in s.report.claims]
            notes = str((Path(s.file).resolve().parent / s.report.notes).resolve()) if s.report.notes else ""
            results.append(ScenarioResult(s.name, s.report.title or s.description or s.name, s.report.paper,
                                          result.status, result.message, wall, result.sim_time, rows, [], notes))
            counts = _counts(rows)
            progress(f"report: [{i}/{len(scenarios)}] {s.name}: {result.status} in {wall:.1f} s; "
                     + (", ".join(f"{n} {v}" for v, n in counts.items()) or "no claims"))
        for s, r in zip(scenarios, results):
            for k, fig in enumerate(s.report.figures, 1):
                traces = [trace_dir / f"{n}.mcap" for n in (s.name, *fig.with_)]
                if short:             # checked, not drawn: rendering is most of a short report's time
                    _check_figure(fig, traces)
                    r.figures.append(("", fig.caption))
                    continue
                png = f"{s.name}_{k}.png"
                _figure(fig, traces, [s.name, *fig.with_], out / png)
                size = (out / png).stat().st_size
                if size > MAX_PNG_BYTES:
                    progress(f"report: warning: {png} is {size // 1000} kB (over {MAX_PNG_BYTES // 1000} kB)")
                r.figures.append((png, fig.caption))
    text = _markdown(results, command=command, short=short, out=out, skipped=skipped)
    (out / "index.md").write_text(text, encoding="utf-8")
    (out / "index.html").write_text(_html(text), encoding="utf-8")
    progress(f"report: wrote {out / 'index.md'}, {out / 'index.html'} and "
             f"{sum(len(r.figures) for r in results)} figures")
    return results


def _tenth(scenario) -> str:
    """The default ``--short`` override: run.stop_time a tenth of the full run's, on the step grid."""
    steps = max(1, scenario.run.n_steps // 10)
    return f"run.stop_time={steps * scenario.run.h_ns / 1e9!r}"


def _counts(rows: Sequence[ClaimRow]) -> dict[str, int]:
    out: dict[str, int] = {}
    for r in rows:
        out[r.verdict] = out.get(r.verdict, 0) + 1
    return out


def _figure(fig, traces: Sequence[Path], labels: Sequence[str], png: Path) -> None:
    from .plot import plot_signals

    plot_signals([str(t) for t in traces], list(fig.signals), out=png, start_s=fig.start_s, end_s=fig.end_s,
                 labels=list(labels) if len(traces) > 1 else None)


def _check_figure(fig, traces: Sequence[Path]) -> None:
    """That every signal of a figure is in each of its traces (`cosim.metrics.signal_channel`), without drawing."""
    from .metrics import signal_channel
    from .trace import trace_info

    for trace in traces:
        info = trace_info(trace)
        for sig in fig.signals:
            signal_channel(info, re.sub(r"\[\d+\]$", "", sig))


def _cell(text: str) -> str:
    return str(text).replace("|", r"\|").replace("\n", " ")


_VERDICT = {"pass": "**pass**", "fail": "**FAIL**", "shown": "shown", "tested": "tested (by the test named)",
            "not reproducible": "not reproducible"}


def _markdown(results: Sequence[ScenarioResult], *, command: str, short: bool, out: Path,
              skipped: Sequence[str] = ()) -> str:
    lines = ["<!-- Generated by cosim report: do not edit. Edit the scenarios' report: sections "
             "(docs/reproduction/README-format.md) or the notes they name, and run the command again. -->",
             "", "# The papers, reproduced", "",
             f"Generated by `{command}`." if command else "Generated by `cosim report`.", ""]
    if (out / "notes.md").is_file():
        lines += ["What no run can carry (readings of the papers, analyses, scenarios outside the report) is in "
                  "[notes.md](notes.md); each paper's own notes follow its table.", ""]
    if short:
        lines += ["**Short runs** (`--short`): every scenario ran only its `report.short` part, so the values "
                  "below are not the paper's and the verdicts say nothing of the reproduction.", ""]
    if skipped:
        lines += ["Given but not run (no `report:` section): " + ", ".join(f"`{n}`" for n in skipped) + ".", ""]
    papers: dict[str, list[ScenarioResult]] = {}
    for r in results:
        papers.setdefault(r.paper, []).append(r)
    lines += ["| paper | scenarios | pass | fail | shown | tested | not reproducible |",
              "|---|---|---|---|---|---|---|"]
    for paper, rs in sorted(papers.items()):
        c = _counts([row for r in rs for row in r.rows])
        lines.append(f"| [{paper}](#{_anchor(paper)}) | {len(rs)} | {c.get('pass', 0)} | {c.get('fail', 0)} | "
                     f"{c.get('shown', 0)} | {c.get('tested', 0)} | {c.get('not reproducible', 0)} |")
    lines.append("")
    for paper, rs in sorted(papers.items()):
        lines += [f"## {paper}", ""]
        citation = paper_citation(paper)
        if citation:
            lines += [citation, ""]
        lines += ["| scenario | claim | paper | reproduced | tolerance, and why | verdict |",
                  "|---|---|---|---|---|---|"]
        for r in rs:
            for row in r.rows:
                verdict = (f"{row.verdict} (short run)" if short else _VERDICT.get(row.verdict, row.verdict)) + (
                    f": {row.reason}" if row.reason else "")
                lines.append(f"| `{r.name}` | {_cell(row.claim)} | {_cell(row.paper)} | {_cell(row.reproduced)} | "
                             f"{_cell(row.tolerance)} | {_cell(verdict)} |")
        lines.append("")
        for r in rs:
            lines += [f"### {r.title}", "",
                      f"`{r.name}`: run {r.status} at {r.sim_s:g} s" + (f" ({r.message})" if r.message else "")
                      + ".", ""]
            for k, (png, caption) in enumerate(r.figures, 1):
                lines += ([f"![{r.name}, figure {k}]({png})", ""] if png else ["(figure not drawn in a short run)", ""]
                          ) + [caption, ""]
        seen = []
        for r in rs:
            if r.notes and r.notes not in seen:
                seen.append(r.notes)
                try:
                    text = _under_paper(Path(r.notes).read_text(encoding="utf-8"))
                    lines += [_relinked(text, Path(r.notes).parent, out).rstrip(), ""]
                except OSError as exc:
                    raise CosimError(f"cannot read the notes {r.notes}: {exc.strerror}",
                                     fix="report.notes is relative to the scenario file") from None
    return "\n".join(lines).rstrip() + "\n"


def _relinked(notes: str, notes_dir: Path, out: Path) -> str:
    """A notes file's relative links made relative to the page that includes it (`out`)."""
    import os.path

    def fix(m: re.Match) -> str:
        target, anchor = m.group(2).partition("#")[::2]
        if not target or re.match(r"[a-z]+:|/", target):
            return m.group(0)
        moved = os.path.relpath((notes_dir / target).resolve(), out.resolve())
        return f"{m.group(1)}({moved}{'#' + anchor if anchor else ''})"

    return re.sub(r"(\]\s?)\(([^)\s]+)\)", fix, notes)


def _under_paper(notes: str) -> str:
    """A notes file's Markdown with its headings moved so that the highest is ``###`` (under the paper's ``##``).

    Lines in fenced code blocks (a YAML comment, a shell prompt) are not headings and stay.
    """
    lines, fenced, levels = notes.splitlines(), False, []
    kinds = []
    for line in lines:
        if line.lstrip().startswith("```"):
            fenced = not fenced
        heading = not fenced and re.match(r"#{1,6} ", line)
        kinds.append(bool(heading))
        if heading:
            levels.append(len(line) - len(line.lstrip("#")))
    shift = 3 - min(levels) if levels else 0
    return "\n".join(("#" * max(1, min(6, len(line) - len(line.lstrip("#")) + shift)) + " "
                      + line.lstrip("#").lstrip() if heading else line)
                     for line, heading in zip(lines, kinds)) + "\n"


def _anchor(heading: str) -> str:
    """The anchor GitHub and python-markdown's toc give a heading: lower case, spaces as hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.lower()).strip().replace(" ", "-")


def _html(markdown_text: str) -> str:
    """index.md as a standalone HTML page (python-markdown with tables and heading anchors)."""
    try:
        import markdown
    except ImportError:
        raise CosimError("cosim report needs the markdown package for index.html",
                         fix="pip install -e '.[study]' (or pip install markdown)") from None
    body = markdown.markdown(markdown_text, extensions=["tables", "toc"])
    return ("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>The papers, reproduced</title>\n"
            "<style>body{font-family:sans-serif;max-width:70em;margin:auto;padding:1em}"
            "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:0.3em;vertical-align:top}"
            "img{max-width:100%}</style></head><body>\n" + body + "\n</body></html>\n")


def command_line(argv: Sequence[str], scenarios: Sequence[str] = ()) -> str:
    """``cosim report ...`` for the page's top line: `argv`, with `scenarios` as the shell glob that gives them.

    The shell expands ``scenarios/seed00*.yaml`` before cosim sees it; if the files given are
    exactly what ``DIR/PREFIX*.yaml`` matches (PREFIX their common start), the line shows that.
    """
    import glob
    import os.path

    args = [shlex.quote(a) for a in argv]
    dirs = {os.path.dirname(p) for p in scenarios}
    if len(scenarios) > 1 and len(dirs) == 1 and all(p.endswith(".yaml") for p in scenarios):
        prefix = os.path.commonprefix([os.path.basename(p) for p in scenarios])
        pattern = os.path.join(dirs.pop(), f"{glob.escape(prefix)}*.yaml")
        if prefix and sorted(glob.glob(pattern)) == sorted(scenarios):
            first = argv.index(scenarios[0])
            args[first:first + len(scenarios)] = [pattern]
    return "cosim " + " ".join(args)
