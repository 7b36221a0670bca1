"""`cosim report`: the papers' claims judged against runs, as Markdown, HTML and PNGs.

The default test runs every scenario with a ``report:`` section shortened (``--short``: each
scenario's ``report.short``) through the real CLI, as CI does; the full report, whose
verdicts count, is the slow test (within 20 minutes). The rest: how a claim is judged
(docs/reproduction/README-format.md), the exit statuses, and bad report sections.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cosim.errors import ScenarioError
from cosim.metrics import Verdict
from cosim.report import MAX_PNG_BYTES, judge_claim
from cosim.scenario import parse_scenario

ROOT = Path(__file__).resolve().parents[1]
REPORT_SCENARIOS = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "scenarios").glob("*.yaml")
                          if re.search(r"^report:", p.read_text(encoding="utf-8"), re.M))

# A point mass pushed by 1 N from rest: x(t) = F t^2 / (2 M), 0.25 m at 1 s for M = 2 kg (closed form).
FALLING = """
name: {name}
run: {{stop_time: 1.0, step: 0.001}}
plants: [{{name: mass, fmu: mass1d, parameters: {{M: 2.0}}}}]
events: [{{at: 0.0, set: {{mass.F_ext: 1.0}}}}]
metrics: [{{name: moved, kind: final, signal: mass.x}}]
report:
  paper: seed 002
  title: a pushed mass
  short: {{run.stop_time: 0.1}}
  claims:
    - claim: "x = F t^2 / (2 M) at 1 s"
      metric: moved value
      expected: {{from: "closed form", value: 0.25}}
      tolerance: {{rel: 1.0e-6}}
      why: "a constant force on a point mass: the FMU's integration is exact to rounding"
{extra}
  figures:
    - signals: [mass.x, mass.v]
      caption: "no figure of the paper: the pushed mass"
"""


def _cosim(*args: str, cwd: Path = ROOT, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture
def cosim(capsys, monkeypatch):
    """``cosim ARGS`` run by `cosim.cli.main` in this process, in the project's folder: its exit status
    and its stderr, as `_cosim` gives them, without a Python start-up and cosim's imports per call."""
    from cosim.cli import main

    monkeypatch.chdir(ROOT)

    def run(*args: str) -> subprocess.CompletedProcess:
        capsys.readouterr()
        code = main(list(args))
        out, err = capsys.readouterr()
        return subprocess.CompletedProcess(list(args), code, out, err)

    return run


def _claim(**kw):
    """One parsed claim of a scenario whose metric `m` has the quantity `m q`."""
    item = ", ".join(f"{k}: {v}" for k, v in {"claim": "c", **kw}.items())
    text = ("run: {stop_time: 0.1, step: 0.001}\nplants: [{name: mass, fmu: mass1d}]\n"
            "metrics: [{name: m, kind: final, signal: mass.x}]\n"
            f"report: {{paper: seed 002, claims: [{{{item}}}]}}\n")
    return parse_scenario(text).report.claims[0]


def _verdict(value: float) -> Verdict:
    return Verdict(values={"m value": value, "m change": 0.0}, units={"m value": "m", "m change": "m"})


@pytest.mark.parametrize("kw, value, verdict", [
    ({"metric": "'m value'", "paper": 1.0, "tolerance": "{rel: 0.1}"}, 1.099, "pass"),
    ({"metric": "'m value'", "paper": 1.0, "tolerance": "{rel: 0.1}"}, 1.101, "fail"),
    ({"metric": "'m value'", "paper": -1.0, "tolerance": "{rel: 0.1}"}, -0.95, "pass"),     # |paper| scales rel
    ({"metric": "'m value'", "paper": 5.0, "expected": "{from: x, value: 1.0}", "tolerance": "{abs: 0.01}"},
     1.005, "pass"),                                                          # expected, not paper, is the reference
    ({"metric": "'m value'", "paper": 1.0, "expected": "{from: x, value: 2.0}", "tolerance": "{abs: 0.01}"},
     1.0, "fail"),
    ({"metric": "'m value'", "tolerance": "{max: 2.0}"}, 2.0, "pass"),
    ({"metric": "'m value'", "tolerance": "{max: 2.0}"}, math.inf, "fail"),
    ({"metric": "'m value'", "tolerance": "{min: 0.0, max: 2.0}"}, -1e-12, "fail"),
    ({"metric": "'m value'", "tolerance": "{min: 0.0}"}, math.nan, "fail"),
    ({"metric": "'m value'", "paper": 1.0, "tolerance": "{abs: 0.1}"}, math.nan, "fail"),
    ({"metric": "'m value'"}, 3.0, "shown"),
    ({"not_reproducible": "why"}, 0.0, "not reproducible"),
    ({"test": "tests/x.py::t"}, 0.0, "tested"),
])
def test_a_claim_is_judged_as_the_format_says(kw, value, verdict):
    row = judge_claim(_claim(**kw), scenario="s", status="complete", verdict=_verdict(value))
    assert row.verdict == verdict, row
    assert (row.reason != "") == (verdict in ("fail", "not reproducible")), row


def test_a_status_claim_and_a_missing_value():
    claim = _claim(status="diverged")
    assert judge_claim(claim, scenario="s", status="diverged", verdict=None).verdict == "pass"
    row = judge_claim(claim, scenario="s", status="complete", verdict=None)
    assert row.verdict == "fail" and "ended complete" in row.reason
    # the run stopped before the metric's from: no value, a failure that says why
    row = judge_claim(_claim(metric="'m value'", tolerance="{max: 1}"), scenario="s", status="diverged",
                      verdict=Verdict(), notes=["metric 'm': no sample from t = 1 s on"])
    assert row.verdict == "fail" and "no sample from t = 1 s" in row.reason


@pytest.mark.parametrize("extra, message", [
    ("tolerance: {rel: .inf}", "tolerance rel must be a finite number >= 0"),
    ("tolerance: {rel: 0.1, max: 1}", "give rel or abs, or min and/or max"),
    ("tolerance: {within: 1}", "unknown tolerance 'within'"),
    ("tolerance: {rel: 0.1}", "needs paper: or expected:"),
    ("paper: 1e400", "must be a finite number"),
    ("expected: {value: 1}", "expected must be {from: text, value: a finite number}"),
    ("status: exploded", "unknown status 'exploded'"),
    ("bogus: 1", "unknown key 'bogus'"),
])
def test_a_bad_claim_is_one_message_with_its_line(extra, message):
    text = ("run: {stop_time: 0.1, step: 0.001}\nplants: [{name: mass, fmu: mass1d}]\n"
            "metrics: [{name: m, kind: final, signal: mass.x}]\nreport:\n  paper: seed 002\n  claims:\n"
            f"    - {{claim: c, metric: 'm value', {extra}}}\n")
    if extra.startswith("status"):
        text = text.replace("metric: 'm value', ", "")
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, file="bad.yaml")
    assert message in info.value.message() and "bad.yaml:7: report.claims[0]" in info.value.message()


def test_a_claim_must_say_how_it_is_judged():
    text = ("run: {stop_time: 0.1, step: 0.001}\nplants: [{name: mass, fmu: mass1d}]\n"
            "report: {paper: seed 002, claims: [{claim: c}, {claim: d, metric: nothing}]}\n")
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text)
    assert "a claim needs one of metric:, status:, test:, not_reproducible:" in info.value.message()
    assert "claim metric 'nothing' is not in this scenario's metrics" in info.value.message()


def test_the_report_judges_runs_and_exits_1_when_a_claim_fails(tmp_path, cosim):
    # The pushed mass's claim passes (0.25 m, closed form); a second scenario adds one that fails.
    good = tmp_path / "pushed.yaml"
    good.write_text(FALLING.format(name="pushed", extra=""))
    bad = tmp_path / "pushed_wrong.yaml"
    bad.write_text(FALLING.format(name="pushed_wrong", extra=(
        '    - claim: "a wrong claim"\n      metric: moved value\n      paper: 0.5\n      tolerance: {rel: 0.01}\n'
        '      why: "the mass moves 0.25 m, not 0.5"')))
    out = tmp_path / "rep"
    proc = cosim("report", str(good), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "[1/1] pushed: running 1 s (1000 steps)" in proc.stderr and "1 pass" in proc.stderr
    text = (out / "index.md").read_text()
    assert f"Generated by `cosim report {good} --out {out}`." in text
    row = next(line for line in text.splitlines() if line.startswith("| `pushed`"))
    assert "| 0.25 m |" in row and "**pass**" in row
    assert "C. Ott and Y. Nakamura" in text       # the paper's citation from docs/papers.md
    assert (out / "pushed_1.png").stat().st_size < MAX_PNG_BYTES and "](pushed_1.png)" in text
    html = (out / "index.html").read_text()
    assert "<table>" in html and 'id="seed-002"' in html and 'src="pushed_1.png"' in html

    proc = cosim("report", str(good), str(bad), "--out", str(out))
    assert proc.returncode == 1 and "FAIL: pushed_wrong: a wrong claim" in proc.stderr
    assert "0.25 m is 0.25 m from 0.5 m, more than 0.005 m" in (out / "index.md").read_text()
    proc = cosim("report", str(good), "scenarios/quickstart.yaml", "--out", str(out))   # no report: named
    assert proc.returncode == 0 and "scenarios/quickstart.yaml: no report: section, not run" in proc.stderr
    assert "Given but not run (no `report:` section): `quickstart`." in (out / "index.md").read_text()
    proc = cosim("report", str(good), str(bad), "--out", str(out), "--short")   # not judged: exit 0
    assert proc.returncode == 0 and "[1/2] pushed: running 0.1 s (100 steps)" in proc.stderr
    assert "**Short runs**" in (out / "index.md").read_text()
    assert "(figure not drawn in a short run)" in (out / "index.md").read_text()


def test_a_scenario_without_a_report_section_or_a_bad_one_exits_2(tmp_path, cosim):
    proc = cosim("report", "scenarios/quickstart.yaml", "--out", str(tmp_path))
    assert proc.returncode == 2 and "none of the scenarios has a report: section" in proc.stderr
    assert "Traceback" not in proc.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text(FALLING.format(name="bad", extra="").replace(
        '      caption: "no figure', '      with: [elsewhere]\n      caption: "no figure'))
    proc = cosim("report", str(bad), "--out", str(tmp_path))
    assert proc.returncode == 2 and "figure with: 'elsewhere' is not a scenario of this report" in proc.stderr
    assert "Traceback" not in proc.stderr
    bad.write_text(FALLING.format(name="bad", extra="").replace("  short:", "  notes: gone.md\n  short:"))
    proc = cosim("report", str(bad), "--out", str(tmp_path))
    assert proc.returncode == 2 and f"{bad}:10: report.notes: no notes file 'gone.md'" in proc.stderr
    assert ": running" not in proc.stderr and "Traceback" not in proc.stderr


def _check_page(out: Path, scenarios: list[str], *, short: bool) -> str:
    text = (out / "index.md").read_text()
    assert text.splitlines()[4].startswith("Generated by `cosim report scenarios/")
    for path in scenarios:
        name = Path(path).stem
        assert f"`{name}`" in text, name
    for png in re.findall(r"\]\(([^)]+\.png)\)", text):
        size = (out / png).stat().st_size
        assert 0 < size < MAX_PNG_BYTES, (png, size)
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):      # the notes' links too
        if not re.match(r"[a-z]+:", target):
            assert (out / target).exists(), target
    assert ("**Short runs**" in text) == short
    assert (out / "index.html").stat().st_size > len(text) / 2
    return text


def test_every_report_scenario_runs_short(tmp_path):
    # CI's check that every report scenario still runs, its figures' signals are in its trace
    # and its page is written (the claims of a short run are not judged, its figures not drawn).
    # Two reports at once, one for each core, the papers alternating between them (a figure may
    # draw its paper's other scenarios: with:), each page checked for its own scenarios.
    assert len(REPORT_SCENARIOS) >= 8, REPORT_SCENARIOS
    from cosim.scenario import load_scenario

    papers = {path: load_scenario(str(ROOT / path)).report.paper for path in REPORT_SCENARIOS}
    order = sorted(set(papers.values()))
    halves = [[p for p in REPORT_SCENARIOS if order.index(papers[p]) % 2 == k] for k in (0, 1)]
    assert all(halves) and sum(map(len, halves)) == len(REPORT_SCENARIOS)
    runs = []
    for k, half in enumerate(halves):
        err = (tmp_path / f"report{k}.err").open("w+")
        runs.append((subprocess.Popen([sys.executable, "-m", "cosim.cli", "report", *half, "--out",
                                       str(tmp_path / f"report{k}"), "--short"],
                                      cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err),
                     err, half, tmp_path / f"report{k}"))
    try:
        for proc, err, half, out in runs:
            proc.wait(timeout=600)
            err.seek(0)
            stderr = err.read()
            assert proc.returncode == 0, stderr[-3000:]
            assert stderr.count(": running ") == len(half), stderr
            _check_page(out, half, short=True)
    finally:
        for proc, err, *_ in runs:
            proc.kill()
            proc.wait()
            err.close()


@pytest.mark.slow
def test_the_full_report_within_20_minutes(tmp_path):
    """The full report, as docs/reproduction/ is generated; exit 1 exactly when a claim fails.

    A paper's claim that the reproduction does not meet is a finding the page must show, so
    the report may fail claims; the scenarios' own tests say which of their claims must hold
    (seed 002's and seed 004's all do: they are asserted here too).
    """
    t0 = time.monotonic()
    proc = _cosim("report", *REPORT_SCENARIOS, "--out", str(tmp_path), timeout=1200)
    assert time.monotonic() - t0 < 1200
    assert proc.returncode in (0, 1), proc.stderr[-5000:]
    text = _check_page(tmp_path, REPORT_SCENARIOS, short=False)
    failed = [line for line in text.splitlines() if line.startswith("| `") and "**FAIL**" in line]
    assert (proc.returncode == 1) == bool(failed)
    assert not [line for line in failed if line.startswith(("| `seed002_", "| `seed004_"))], failed


def test_the_page_names_the_glob_the_shell_expanded(monkeypatch):
    from cosim.report import command_line

    monkeypatch.chdir(ROOT)
    every = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "scenarios").glob("seed00*.yaml"))
    assert command_line(["report", *every, "--out", "docs/reproduction/"], every) == \
        "cosim report scenarios/seed00*.yaml --out docs/reproduction/"
    some = every[:-1]            # not what the glob matches: the files as given
    assert command_line(["report", *some, "--out", "d"], some) == "cosim report " + " ".join(some) + " --out d"


def test_a_paper_s_notes_go_under_its_heading_whatever_their_levels():
    from cosim.report import _under_paper

    assert _under_paper("# A\ntext\n## B\n```yaml\n# a comment\n```\n### C\n") == \
        "### A\ntext\n#### B\n```yaml\n# a comment\n```\n##### C\n"
    assert _under_paper("#### X\n##### Y\n#hashtag\n") == "### X\n#### Y\n#hashtag\n"


def test_a_paper_s_notes_keep_their_links_when_included(tmp_path):
    from cosim.report import _relinked

    notes = ROOT / "docs" / "reproduction" / "notes"
    text = _relinked("[a](../../papers.md#seed-002), [w](https://x.org/a.md), [s](#here)", notes, tmp_path)
    target = re.search(r"\[a\]\(([^)#]+)#seed-002\)", text).group(1)
    assert (tmp_path / target).resolve() == ROOT / "docs" / "papers.md"
    assert "[w](https://x.org/a.md)" in text and "[s](#here)" in text
