"""Tests of cosim.design_cache: controller designs cached on disk (issue 10 item 3)."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from controllers.aob import design_axis
from controllers.decentralized import HYDRAULIC6_ACTUATORS, free_subsystem, local_gains
from controllers.hybrid import position_loop, reference_model_matrices
from cosim import design_cache
from cosim.build import cache_dir
from cosim.design_cache import cached_design, design_key

from conftest import ROOT, TESTS


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty cache root; the designs go to <root>/designs."""
    monkeypatch.setenv("COSIM_CACHE", str(tmp_path))
    return tmp_path / "designs"


def entries(folder):
    return sorted(p for p in folder.glob("*.npz")) if folder.is_dir() else []


def counted():
    """A cached design function that counts how often it really computes."""
    calls = []

    @cached_design("tests.gain", version="1")
    def gain(a: float, *, b: np.ndarray) -> tuple[np.ndarray, float]:
        calls.append(a)
        return np.array([a, 1.0 / 3.0]) * b, a / 7.0

    return gain, calls


def test_a_hit_returns_the_stored_design_without_computing(cache):
    gain, calls = counted()
    first = gain(0.1, b=np.arange(2.0))
    second = gain(0.1, b=np.arange(2.0))
    assert calls == [0.1]
    assert len(entries(cache)) == 1
    np.testing.assert_array_equal(first[0], second[0])
    assert second[1] == first[1] and isinstance(second[1], float)


def test_any_changed_argument_or_version_is_a_new_entry(cache):
    gain, calls = counted()
    gain(0.1, b=np.arange(2.0))
    gain(float(np.nextafter(0.1, 1.0)), b=np.arange(2.0))  # the next float after 0.1
    gain(0.1, b=np.arange(2.0) + 1.0)
    gain(0.1, b=np.arange(2.0).astype(np.float32))     # same values, another dtype
    assert len(calls) == 4 and len(entries(cache)) == 4
    b = np.arange(2.0)
    assert design_key("tests.gain", "1", (0.1,), {"b": b}) != design_key("tests.gain", "2", (0.1,), {"b": b})


@pytest.mark.parametrize("garbage", [b"", b"not a zip file", b"PK\x03\x04" + b"\x00" * 40])
def test_a_corrupt_entry_is_recomputed_and_rewritten(cache, garbage):
    gain, calls = counted()
    good = gain(0.25, b=np.ones(2))
    (path,) = entries(cache)
    path.write_bytes(garbage)
    again = gain(0.25, b=np.ones(2))
    assert calls == [0.25, 0.25]
    np.testing.assert_array_equal(again[0], good[0])
    # the entry was rewritten: a third call reads it
    gain(0.25, b=np.ones(2))
    assert calls == [0.25, 0.25]


def test_an_entry_that_does_not_decode_is_recomputed(cache):
    gain, calls = counted()
    gain(0.5, b=np.ones(2))
    (path,) = entries(cache)
    np.savez(path, kind=np.array("dataclass"))  # a valid npz of the wrong shape
    gain(0.5, b=np.ones(2))
    assert calls == [0.5, 0.5]


def test_an_entry_of_any_changed_bytes_gives_the_computed_design_or_is_recomputed(cache):
    # a cache's bytes are any bytes: whatever changed in an entry, a call returns exactly what the
    # function computes, never raises. The zip's CRCs catch most changes; a changed member name or
    # central directory can leave a zip that reads, with another result (an empty tuple), and some
    # changes made zipfile raise NotImplementedError or RuntimeError ("encrypted"): the entry's
    # digest and the catch-all read turn those into a miss
    from byte_mutations import mutations

    gain, calls = counted()
    want = gain(0.25, b=np.ones(2))
    (path,) = entries(cache)
    original = path.read_bytes()
    for trial, data in enumerate(mutations(original, 400, seed=5, tail=600)):
        path.write_bytes(data)
        got = gain(0.25, b=np.ones(2))
        assert len(got) == 2 and got[1] == want[1], trial
        assert got[0].dtype == want[0].dtype and np.array_equal(got[0], want[0]), trial
    assert len(calls) > 1          # some changes were caught and recomputed...
    assert len(calls) < 400        # ...and others (a timestamp, padding) left an entry that reads right


def test_an_entry_of_another_key_is_not_taken(cache):
    # the digest covers the key: an entry copied over another's name (or a hash prefix that collides)
    # is recomputed, not returned as the other arguments' design
    gain, calls = counted()
    gain(0.25, b=np.ones(2))
    gain(0.5, b=np.ones(2))

    def entry(a):
        return cache / f"tests.gain-{design_key('tests.gain', '1', (a,), {'b': np.ones(2)})[:32]}.npz"

    entry(0.5).write_bytes(entry(0.25).read_bytes())
    again = gain(0.5, b=np.ones(2))
    assert calls == [0.25, 0.5, 0.5]
    np.testing.assert_array_equal(again[0], np.array([0.5, 1.0 / 3.0]))


def test_a_cache_that_cannot_be_written_computes_every_time(tmp_path, monkeypatch):
    not_a_folder = tmp_path / "file"
    not_a_folder.write_text("")
    monkeypatch.setenv("COSIM_CACHE", str(not_a_folder))
    gain, calls = counted()
    assert gain(1.5, b=np.ones(2))[1] == 1.5 / 7.0
    gain(1.5, b=np.ones(2))
    assert calls == [1.5, 1.5]


def test_no_temporary_file_is_left_behind(cache):
    gain, _ = counted()
    for a in (1.0, 2.0, 3.0):
        gain(a, b=np.ones(2))
    assert sorted(p.name.startswith(".") for p in cache.iterdir()) == [False] * 3


# ------------------------------------------------------------------ the project's designs


SEED001_AXIS = dict(Ks=300.0, K2=5.0, tau=0.05, h=7e-4, Td=0.0035, Q11=1e-9, Qii=1e-12, Qp=1e-3, R=100.0)


def test_cached_aob_design_equals_the_computed_one_exactly(cache):
    computed = design_axis.__wrapped__(**SEED001_AXIS)
    design_axis(**SEED001_AXIS)               # computes and stores
    cached = design_axis(**SEED001_AXIS)      # reads the entry
    assert len(entries(cache)) == 1
    for f in dataclasses.fields(computed):
        a, b = getattr(computed, f.name), getattr(cached, f.name)
        assert type(a) is type(b), f.name
        np.testing.assert_array_equal(a, b, err_msg=f.name)


def test_cached_hybrid_and_decentralized_designs_equal_the_computed_ones_exactly(cache):
    K, _, A, b = position_loop.__wrapped__(m1=1.0)
    for fn, args, kwargs in [
        (position_loop, (), {"m1": 1.0}),
        (reference_model_matrices, (K, A, b), {"dt": 0.002}),
        (local_gains, free_subsystem(HYDRAULIC6_ACTUATORS[0], 0.3, -2.0)[:2] + (np.diag([1e4, 1e2, 1e-12]), 1e4, 5.0),
         {"dt": 1e-3}),
    ]:
        computed = fn.__wrapped__(*args, **kwargs)
        fn(*args, **kwargs)
        cached = fn(*args, **kwargs)
        for a, c in zip(computed if isinstance(computed, tuple) else (computed,),
                        cached if isinstance(cached, tuple) else (cached,)):
            np.testing.assert_array_equal(a, c)
    assert len(entries(cache)) == 3


# ------------------------------------------------------------------ a run with a warm cache


RUN_AND_REPORT = textwrap.dedent("""
    import sys
    from cosim.cli import main
    sys.argv = ["cosim", "run", sys.argv[1], "--no-record", "--set", "run.stop_time=0.01"]
    try:
        main()
    except SystemExit as exc:
        assert not exc.code, exc.code
    print("CONTROL_IMPORTED", "control" in sys.modules)
""")


@pytest.mark.parametrize("scenario", ["aob_margins.yaml",
                                      pytest.param("seed003_sac.yaml", marks=pytest.mark.slow)])  # 4 s each
def test_a_run_whose_designs_are_cached_does_not_import_python_control(tmp_path, scenario):
    # a fresh design cache next to the built FMUs (linked, so that nothing is rebuilt)
    root = tmp_path / "cache"
    root.mkdir()
    for kind in ("fmus", "extracted", "stepper"):
        (cache_dir() / kind).mkdir(parents=True, exist_ok=True)
        os.symlink(cache_dir() / kind, root / kind)
    env = dict(os.environ, COSIM_CACHE=str(root),
               PYTHONPATH=os.pathsep.join([str(TESTS), str(ROOT), os.environ.get("PYTHONPATH", "")]))

    def run() -> bool:
        proc = subprocess.run([sys.executable, "-c", RUN_AND_REPORT, str(ROOT / "scenarios" / scenario)],
                              env=env, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
        return proc.stdout.split("CONTROL_IMPORTED")[-1].strip() == "True"

    assert run()            # cold: the designs are computed with python-control ...
    assert entries(root / "designs")
    assert not run()        # ... warm: read from the cache, python-control never imported


def test_design_functions_import_python_control_themselves():
    # the modules themselves do not import it at the top (what makes the warm run above possible)
    code = ("import sys; import controllers.aob, controllers.hybrid, controllers.decentralized, "
            "controllers.opspace, controllers.admittance, controllers.teleop, controllers.human; "
            "print('control' in sys.modules, 'scipy.signal' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)), cwd=ROOT)
    assert out.stdout.split() == ["False", "False"], out.stderr


def test_the_key_does_not_import_the_design_libraries():
    assert design_cache._library_versions()  # versions from metadata
    code = "import sys; from cosim.design_cache import design_key; design_key('f', '1', (1.0,), {}); print('control' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)), cwd=ROOT)
    assert out.stdout.strip() == "False", out.stderr
