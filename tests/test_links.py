"""Tests of cosim.links: delay exactness, jitter, loss, profiles, replay, noise, seeds, allocation."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest

from cosim.errors import CosimError

from cosim.links import (
    Link,
    LinkBank,
    LinkSpec,
    ceil_steps,
    link_seed,
    link_spec_from_yaml,
    remaining_delay_ns,
)

H_07 = round(0.7e-3 * 1e9)  # 0.7 ms, as the scenario loader converts it


def run_link(link: Link, n: int, *, push_every: int = 1) -> list[tuple[int, float]]:
    """Push the send step itself as the value; return (k, released value) for every arrival."""
    out = np.full(link.width, np.nan)
    got = []
    for k in range(n):
        if k % push_every == 0:
            link.push(k, float(k))
        if link.release(k, out):
            got.append((k, float(out[0])))
    return got


def arrival_delays(got: list[tuple[int, float]]) -> list[int]:
    """Delay in steps of every released sample, skipping the initial fill at step 0."""
    return [k - int(v) for k, v in got[1:]]


# ----------------------------------------------------------------------- constant delay

def test_35ms_at_0p7ms_is_exactly_50_steps():
    spec = link_spec_from_yaml(0.035, base_dir=".")
    assert spec.delay_ns == 35_000_000 and H_07 == 700_000
    # The float route gives 51: 0.035 / 0.0007 == 50.00000000000001.
    assert math.ceil(0.035 / 0.0007) == 51
    assert ceil_steps(spec.delay_ns, H_07) == 50
    assert spec.min_delay_steps(H_07) == 50
    got = run_link(Link(spec, h_ns=H_07, width=1, seed=0), 200)
    assert got[0] == (0, 0.0)                       # initial fill at step 0
    assert [k for k, _ in got[1:]] == list(range(50, 200))
    assert set(arrival_delays(got)) == {50}


@pytest.mark.parametrize("delay_s, h_ns, steps", [
    (0.0, 1_000_000, 0), (1e-3, 300_000, 4), (1e-3, 1_000_000, 1), (0.0101, 1_000_000, 11),
])
def test_constant_delay_is_ceil_of_delay_over_step(delay_s, h_ns, steps):
    spec = link_spec_from_yaml({"delay": delay_s}, base_dir=".")
    assert spec.min_delay_steps(h_ns) == steps
    got = run_link(Link(spec, h_ns=h_ns, width=1, seed=0), 50)
    assert set(arrival_delays(got)) == {steps}


def test_initial_fill_then_hold_with_a_slow_sender():
    link = Link(LinkSpec(delay_ns=5_000_000), h_ns=1_000_000, width=2, seed=0)
    out = np.zeros(2)
    link.push(0, np.array([1.0, 2.0]))
    assert link.release(0, out) and out.tolist() == [1.0, 2.0]   # initial fill
    for k in range(1, 5):
        assert not link.release(k, out)
    assert link.release(5, out) and link.released_seq == 0 and link.released_t_send_ns == 0
    # A sender every 3 steps: arrivals exactly 5 steps after each push, out held between.
    got = []
    for k in range(6, 30):
        if k % 3 == 0:
            link.push(k, np.array([k, -k]))
        held = out.copy()
        if link.release(k, out):
            got.append(k)
        else:
            assert np.array_equal(out, held)
    assert got == [k + 5 for k in range(6, 25) if k % 3 == 0]


def test_release_must_be_called_every_step():
    link = Link(LinkSpec(delay_ns=0), h_ns=1000, width=1, seed=0)
    out = np.zeros(1)
    link.release(0, out)
    with pytest.raises(ValueError, match="release: step 2 after step 0"):
        link.release(2, out)


# ----------------------------------------------------------------------------- jitter

@pytest.mark.parametrize("distribution, lo, hi", [("uniform", 7, 13), ("normal", 7, 13)])
def test_jitter_is_bounded_and_does_not_reorder(distribution, lo, hi):
    # delay 10 ms, jitter 3 ms (uniform half-width) or 1 ms (normal sigma, cut at 3 sigma).
    jitter = 0.003 if distribution == "uniform" else 0.001
    spec = link_spec_from_yaml({"delay": 0.010, "jitter": jitter, "distribution": distribution},
                               base_dir=".")
    assert spec.min_delay_steps(1_000_000) == lo and spec.max_delay_steps(1_000_000) == hi
    got = run_link(Link(spec, h_ns=1_000_000, width=1, seed=3), 5000)
    delays = arrival_delays(got)
    # No reordering may hold a sample past its own draw, but never beyond the largest delay.
    assert min(delays) >= lo and max(delays) <= hi
    assert len(set(delays)) >= 4                               # the jitter does jitter
    sent = [v for _, v in got[1:]]
    assert all(b > a for a, b in zip(sent, sent[1:]))          # released in send order


def test_reorder_true_lets_an_older_sample_arrive_after_a_newer_one():
    spec = link_spec_from_yaml({"delay": 0.010, "jitter": 0.005, "reorder": True}, base_dir=".")
    got = run_link(Link(spec, h_ns=1_000_000, width=1, seed=3), 2000)
    sent = [v for _, v in got[1:]]
    assert any(b < a for a, b in zip(sent, sent[1:]))
    assert min(arrival_delays(got)) >= 5 and max(arrival_delays(got)) <= 15


# ------------------------------------------------------------------------------- loss

def test_bernoulli_loss_rate_within_binomial_tolerance():
    n, p = 20_000, 0.1
    link = Link(link_spec_from_yaml({"loss": p}, base_dir="."), h_ns=1000, width=1, seed=11)
    got = run_link(link, n)
    # 4 binomial standard deviations: sqrt(n p (1-p)) = 42 samples; fails by chance ~6e-5.
    assert abs(link.n_dropped - n * p) <= 4 * math.sqrt(n * p * (1 - p))
    # Zero delay: every sample not lost arrives at its own step; step 0 is always written
    # (its own sample or the initial fill).
    arrived_after_0 = len(got) - 1
    assert n - link.n_dropped - 1 <= arrived_after_0 <= n - link.n_dropped


def test_dropped_flag_and_receiver_holds_its_value():
    link = Link(link_spec_from_yaml({"loss": 0.5}, base_dir="."), h_ns=1000, width=1, seed=2)
    out = np.zeros(1)
    for k in range(200):
        link.push(k, float(k + 1))
        before = out.copy()
        arrived = link.release(k, out)
        if k > 0:
            assert arrived == (not link.dropped)
            if link.dropped:
                assert np.array_equal(out, before)


def test_gilbert_elliott_mean_burst_length():
    p, r = 0.02, 0.25
    spec = link_spec_from_yaml({"loss": {"model": "gilbert_elliott", "p": p, "r": r}}, base_dir=".")
    link = Link(spec, h_ns=1000, width=1, seed=5)
    lost = []
    for k in range(100_000):
        link.push(k, 0.0)
        lost.append(link.dropped)
    bursts, run = [], 0
    for x in lost + [False]:
        if x:
            run += 1
        elif run:
            bursts.append(run)
            run = 0
    # loss_bad = 1, loss_good = 0: a burst is a stay in the bad state, geometric with mean
    # 1/r = 4 and std sqrt(1-r)/r = 3.5; ~1850 bursts -> std of the mean 0.08; allow 5 of them.
    assert abs(np.mean(bursts) - 1 / r) < 0.4
    # Stationary loss rate p/(p+r) = 0.074; a loose 10 % relative bound (bursts correlate).
    assert abs(np.mean(lost) - p / (p + r)) < 0.1 * p / (p + r)


# ------------------------------------------------------------------- profile and replay

def test_step_profile_follows_the_given_delays_without_reordering():
    spec = link_spec_from_yaml({"profile": [[0, 0.010], [1.0, 0.020], [2.0, 0.005]]}, base_dir=".")
    assert spec.min_delay_steps(1_000_000) == 5 and spec.max_delay_steps(1_000_000) == 20
    got = run_link(Link(spec, h_ns=1_000_000, width=1, seed=0), 3000)
    by_send = {int(v): k - int(v) for k, v in got[1:]}
    assert by_send[500] == 10 and by_send[999] == 10 and by_send[1000] == 20
    assert by_send[2500] == 5
    # After the drop 20 ms -> 5 ms at 2 s the samples sent at 2.000..2.013 would overtake
    # the one sent at 1.999 (due at 2.019): without reordering they wait for it, and only
    # the newest due at 2.019, sent at 2.014, is released then.
    assert by_send[1998] == 20 and by_send[2014] == 5 and by_send[2015] == 5
    assert not any(s in by_send for s in range(1999, 2014))


def test_linear_profile_interpolates():
    spec = link_spec_from_yaml({"profile": [[0, 0.010], [1.0, 0.020]], "interpolation": "linear",
                                "delay": 0.001}, base_dir=".")
    assert spec.delay_at_ns(0) == 11_000_000
    assert spec.delay_at_ns(500_000_000) == 16_000_000
    assert spec.delay_at_ns(5_000_000_000) == 21_000_000        # held after the last point
    got = run_link(Link(spec, h_ns=1_000_000, width=1, seed=0), 1200)
    by_send = {int(v): k - int(v) for k, v in got[1:]}
    assert by_send[500] == 16 and by_send[1100] == 21


def test_csv_replay_follows_the_recorded_delays(tmp_path):
    (tmp_path / "traces").mkdir()
    (tmp_path / "traces" / "rtt.csv").write_text("t,delay\n0,0.004\n0.05,0.012\n0.1,0.002\n")
    spec = link_spec_from_yaml({"replay": "traces/rtt.csv"}, base_dir=str(tmp_path))
    assert spec.profile == ((0, 4_000_000), (50_000_000, 12_000_000), (100_000_000, 2_000_000))
    got = run_link(Link(spec, h_ns=1_000_000, width=1, seed=0), 200)
    by_send = {int(v): k - int(v) for k, v in got[1:]}
    assert by_send[10] == 4 and by_send[60] == 12 and by_send[150] == 2


def test_replay_errors_name_the_file(tmp_path):
    with pytest.raises(ValueError, match="replay: cannot read"):
        link_spec_from_yaml({"replay": "missing.csv"}, base_dir=str(tmp_path))
    (tmp_path / "bad.csv").write_text("t,delay\n0,0.001\n0.1,x\n")
    with pytest.raises(ValueError, match="bad.csv:3: "):
        link_spec_from_yaml({"replay": "bad.csv"}, base_dir=str(tmp_path))


# ------------------------------------------------------------------------------ noise

def test_measurement_noise_std():
    spec = link_spec_from_yaml({"noise": {"std": [0.5, 0.0, 2.0]}}, base_dir=".")
    link = Link(spec, h_ns=1000, width=3, seed=9)
    out = np.zeros(3)
    xs = np.empty((20_000, 3))
    truth = np.array([1.0, -2.0, 3.0])
    for k in range(len(xs)):
        link.push(k, truth)
        link.release(k, out)
        xs[k] = out - truth
    std = xs[1:].std(axis=0)
    # Std of a sample std is sigma / sqrt(2 n) = 0.5 % of sigma; allow 3 %.
    assert std[0] == pytest.approx(0.5, rel=0.03) and std[2] == pytest.approx(2.0, rel=0.03)
    assert std[1] == 0.0
    assert np.allclose(xs[1:].mean(axis=0), 0.0, atol=0.05)


def test_noise_width_must_match_the_port():
    with pytest.raises(CosimError, match=r"noise: 2 standard deviations \[.*\] for a port of 3"):
        Link(link_spec_from_yaml({"noise": [0.1, 0.2]}, base_dir="."), h_ns=1000, width=3, seed=0)


# ------------------------------------------------------------------------------ seeds

NOISY = {"delay": 0.005, "jitter": 0.002, "distribution": "normal", "loss": 0.05,
         "noise": 0.01}


def released_trace(seed: int) -> list[tuple[int, float]]:
    spec = link_spec_from_yaml(NOISY, base_dir=".")
    return run_link(Link(spec, h_ns=1_000_000, width=1, seed=seed), 2000)


def test_same_seed_same_output_different_seed_different():
    assert released_trace(1) == released_trace(1)
    assert released_trace(1) != released_trace(2)


def test_link_seed_is_stable_and_distinct():
    assert link_seed(42, index=0, own_seed=None) == link_seed(42, index=0, own_seed=None)
    seeds = {link_seed(42, index=i, own_seed=None) for i in range(10)}
    seeds |= {link_seed(42, index=0, own_seed=s) for s in range(10)}
    seeds.add(link_seed(43, index=0, own_seed=None))
    assert len(seeds) == 21
    assert link_seed(42, index=3, own_seed=7) == link_seed(42, index=9, own_seed=7)


def test_remaining_delay_for_compensation():
    spec = link_spec_from_yaml({"delay": 0.010, "compensate": True}, base_dir=".")
    assert spec.compensate
    assert remaining_delay_ns(spec.delay_ns, measured_ns=300_000) == 9_700_000
    assert remaining_delay_ns(spec.delay_ns, measured_ns=12_000_000) == 0


# ------------------------------------------------------------------------- allocation

def _traced_growth(link: Link, k0: int, n: int) -> int:
    out = np.zeros(link.width)
    value = np.ones(link.width)
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    for k in range(k0, k0 + n):
        link.push(k, value)
        link.release(k, out)
    after = tracemalloc.take_snapshot()
    tracemalloc.stop()
    flt = [tracemalloc.Filter(True, "*cosim/links.py")]
    stats = after.filter_traces(flt).compare_to(before.filter_traces(flt), "lineno")
    return sum(s.size_diff for s in stats)


def test_constant_delay_hot_path_does_not_grow():
    link = Link(LinkSpec(delay_ns=35_000_000), h_ns=H_07, width=6, seed=0)
    _traced_growth(link, 0, 200)                      # warm up
    g1000 = _traced_growth(link, 200, 1000)
    g10000 = _traced_growth(link, 1200, 10_000)
    # The only bytes left are the ints the link holds at the end: its sequence counter, the
    # released step, and the ring's per-slot arrival step, sequence number and send time
    # (Python lists: 3 ints of at most 32 bytes per slot, replaced, never added): bounded by
    # the ring, so 10 000 steps leave no more than 1 000.
    ring_ints = 3 * 32 * link._cap
    assert g1000 < 512 + ring_ints and g10000 <= g1000


# ------------------------------------------------------------------------------ YAML

@pytest.mark.parametrize("value, match", [
    ({"dealy": 0.01}, r"dealy: unknown link field; valid fields are delay, "),
    ({"delay": -0.01}, r"delay: -0.01 s is negative; a delay is >= 0 s"),
    ({"delay": "10ms"}, r"delay: expected a number of seconds"),
    ({"loss": 5}, r"loss: 5 is not a probability \(did you mean 0.05"),
    ({"loss": {"model": "gilbert_elliott", "p": 0.1}}, r"loss.r: missing"),
    ({"loss": {"model": "markov", "p": 0.1}}, r"loss.model: 'markov' is not known; valid"),
    ({"jitter": 0.001, "distribution": "pareto"}, r"distribution: 'pareto' is not known"),
    ({"profile": [[0, 0.01], [0, 0.02]]}, r"profile\[1\]: time 0 s does not increase"),
    ({"profile": [[0, 0.01]], "replay": "x.csv"}, r"replay: given together with profile"),
    ({"interpolation": "linear"}, r"interpolation: only used with profile or replay"),
    ({"reorder": "yes"}, r"reorder: expected true or false"),
    ({"noise": -1}, r"noise: standard deviation -1 is not a finite number >= 0"),
])
def test_yaml_errors_say_field_problem_and_fix(value, match):
    with pytest.raises(ValueError, match=match):
        link_spec_from_yaml(value, base_dir=".")


def test_yaml_defaults():
    spec = link_spec_from_yaml({"delay": 0.002}, base_dir=".")
    assert spec == LinkSpec(delay_ns=2_000_000) and spec.is_constant
    assert link_spec_from_yaml(None, base_dir=".") == LinkSpec(delay_ns=0)
    assert link_spec_from_yaml({"loss": 0}, base_dir=".").is_constant
    with pytest.raises(AttributeError):
        spec.delay_ns = 1  # type: ignore[misc]


def test_link_survives_copy_and_pickle_mid_run():
    import copy
    import pickle

    spec = link_spec_from_yaml(NOISY, base_dir=".")
    link = Link(spec, h_ns=1_000_000, width=1, seed=4)
    run_link(link, 300)
    twins = [copy.deepcopy(link), pickle.loads(pickle.dumps(link))]

    def cont(lk: Link) -> list[tuple[int, float]]:
        out, got = np.zeros(1), []
        for k in range(300, 600):
            lk.push(k, float(k))
            if lk.release(k, out):
                got.append((k, float(out[0])))
        return got

    expected = cont(link)
    assert all(cont(t) == expected for t in twins)


@pytest.mark.parametrize("seed", range(6))
def test_link_bank_gives_what_each_link_gives_step_by_step(seed):
    """LinkBank (cosim/_links.c) against `Link`'s own push and release, on random constant links.

    Each link has a random delay of 1-6 steps, width, recording and sender period, and its
    sender runs before or after its receiver at step 0 (which decides its initial fill). The
    reference calls push and release per link in that order at every step; the bank's run
    does so at step 0 only, then releases every link at the step's start and pushes at its
    end. Every received value and record field, every step, and every link's state at the
    end must be equal: the bank only copies, so to the bit.
    """
    rng = np.random.default_rng(seed)
    h_ns = 1_000_000
    n_links = 5
    specs = [LinkSpec(delay_ns=int(rng.integers(1, 7)) * h_ns - int(rng.integers(0, h_ns))) for _ in range(n_links)]
    widths = rng.integers(1, 4, n_links).tolist()
    records = rng.integers(0, 2, n_links).astype(bool).tolist()
    periods = rng.choice([1, 1, 2, 3], n_links).tolist()
    sender_first = rng.integers(0, 2, n_links).astype(bool).tolist()
    n_src = sum(widths)
    row = [w + (2 if r else 0) for w, r in zip(widths, records)]
    n_y = n_src + sum(row)
    src_at = np.cumsum([0] + widths)
    out_at = n_src + np.cumsum([0] + row)

    def setup():
        links = [Link(s, h_ns=h_ns, width=w, seed=i, record=r) for i, (s, w, r) in enumerate(zip(specs, widths, records))]
        return links, np.zeros(n_y)

    ref, Y_ref = setup()
    banked, Y = setup()
    srcs = [np.arange(src_at[i], src_at[i + 1]) for i in range(n_links)]
    outs = [Y[out_at[i]:out_at[i + 1]] for i in range(n_links)]
    outs_ref = [Y_ref[out_at[i]:out_at[i + 1]] for i in range(n_links)]
    bank = LinkBank(banked, srcs, outs, periods, Y)

    def python_step(links, Yk, outs_k, k):
        for i, link in enumerate(links):
            sends = k % periods[i] == 0
            if sender_first[i] and sends:
                link.push(k, Yk[srcs[i]])
            link.release(k, outs_k[i])
            if not sender_first[i] and sends:
                link.push(k, Yk[srcs[i]])

    for k in range(60):
        values = rng.normal(size=n_src)
        Y_ref[:n_src] = values
        Y[:n_src] = values
        python_step(ref, Y_ref, outs_ref, k)
        if k == 0:
            python_step(banked, Y, outs, k)
            bank.adopt()
        else:
            bank.release(k)
            bank.push(k)
        assert np.array_equal(Y, Y_ref), f"step {k}: {Y[n_src:]} vs {Y_ref[n_src:]}"
    bank.restore()
    for a, b in zip(ref, banked):
        for attr in ("seq", "_filled", "_last_push_k", "_last_release_k", "released_seq", "released_t_send_ns",
                     "_ring_step", "_ring_seq", "_ring_tsend"):
            assert getattr(a, attr) == getattr(b, attr), attr
        assert np.array_equal(a._ring, b._ring) and np.array_equal(a._first, b._first)


def test_link_bank_takes_only_constant_links_of_a_step_or_more():
    h_ns = 1_000_000
    assert LinkBank.eligible(Link(LinkSpec(delay_ns=h_ns), h_ns=h_ns, width=1, seed=0))
    assert not LinkBank.eligible(Link(LinkSpec(delay_ns=0), h_ns=h_ns, width=1, seed=0))
    assert not LinkBank.eligible(Link(LinkSpec(delay_ns=5 * h_ns, jitter_ns=h_ns), h_ns=h_ns, width=1, seed=0))
    assert not LinkBank.eligible(Link(LinkSpec(delay_ns=5 * h_ns, loss="bernoulli", loss_p=0.1), h_ns=h_ns,
                                      width=1, seed=0))
    assert not LinkBank.eligible(Link(LinkSpec(delay_ns=5 * h_ns, noise_std=(0.1,)), h_ns=h_ns, width=1, seed=0))
