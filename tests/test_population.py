"""Both population backends reproduce the numpy reference: identical spike trains in float64."""

from __future__ import annotations

import numpy as np
import pytest

from blimp_snn_core.population import simulate
from blimp_snn_core.snn import SNN
from blimp_snn_core.spec import CONNECTIVITIES, HIDDEN_TYPES, NetSpec

P, B, T = 3, 2, 250


def reference(spec: NetSpec, values: np.ndarray, errors: np.ndarray):
    out = np.zeros((len(values), len(errors), errors.shape[1]))
    enc = np.zeros(out.shape + (spec.n_enc,), bool)
    hid = np.zeros(out.shape + (spec.n_hid,), bool)
    for p, x in enumerate(values):
        net = SNN(spec, spec.unflatten(x))
        for b, seq in enumerate(errors):
            net.reset()
            for t, e in enumerate(seq):
                out[p, b, t] = net.step(e)
                enc[p, b, t], hid[p, b, t] = net.s_enc > 0, net.s_hid > 0
    return out, enc, hid


@pytest.mark.parametrize("backend", ["numba", "torch"])
@pytest.mark.parametrize("connectivity", CONNECTIVITIES)
@pytest.mark.parametrize("hidden", HIDDEN_TYPES)
def test_backend_matches_numpy_reference(backend, hidden, connectivity):
    rng = np.random.default_rng(hash((hidden, connectivity)) % 2**32)
    spec = NetSpec.for_net("pd", hidden, connectivity)
    values = spec.random(rng, P)
    # errors like a flight: steps plus noise, in metres
    errors = np.repeat(rng.uniform(-1, 1, (B, 5)), T // 5, axis=1) + rng.normal(0, 0.05, (B, T))
    ref_out, ref_enc, ref_hid = reference(spec, values, errors)
    assert ref_hid.any() and not ref_hid.all(), "test needs non-trivial spiking"
    res = simulate(spec, values, errors, backend=backend, record=True)
    np.testing.assert_array_equal(res.enc_spikes, ref_enc)
    np.testing.assert_array_equal(res.hid_spikes, ref_hid)
    np.testing.assert_allclose(res.output, ref_out, rtol=0, atol=1e-9)


@pytest.mark.parametrize("backend", ["numba", "torch"])
def test_float32_population_tracks_float64(backend):
    rng = np.random.default_rng(7)
    spec = NetSpec.for_net("pd", "lif")
    values = spec.random(rng, 4)
    errors = rng.normal(0, 0.3, (1, 200))
    r64 = simulate(spec, values, errors, backend=backend).output
    r32 = simulate(spec, values, errors, backend=backend, dtype=np.float32).output
    assert r32.dtype == np.float32 and r32.shape == (4, 1, 200)
    # float32 may flip a near-threshold spike; the bulk of the trace must agree
    assert np.median(np.abs(r32 - r64)) < 1e-3


X86 = __import__("platform").machine().lower() in ("x86_64", "amd64")
TINY32, TINY64 = float(np.finfo(np.float32).tiny), float(np.finfo(np.float64).tiny)


def decaying_case(n_t: int = 1000):
    """Two nets that spike for 100 steps, then fall silent (no bias, zero error), so the
    decoder's output decays by 0.3 a step through the float32 and float64 subnormal
    ranges (< 1.2e-38 after ~70 silent steps, < 2.2e-308 after ~600)."""
    spec = NetSpec.for_net("pd", "lif", "pair")
    p = spec.unflatten(spec.random(np.random.default_rng(3), 2).copy())
    p["enc_b"][:] = 0.0
    p["dec_tau_mem"][:] = 0.3
    errors = np.zeros((1, n_t))
    errors[0, :100] = np.random.default_rng(4).normal(0, 1.0, 100)
    return spec, spec.flatten(p), errors


def subnormals(x: np.ndarray, tiny: float) -> int:
    return int(np.sum((x != 0) & (np.abs(x) < tiny)))


@pytest.mark.skipif(not X86, reason="x86 MXCSR")
def test_float32_kernels_flush_subnormals_and_float64_never():
    """float32 jobs run with subnormals flushed to zero (a decaying state would otherwise
    crawl through microcode assists); float64 kernels keep IEEE subnormals, equal to the
    numpy reference bit for bit through the subnormal range."""
    spec, values, errors = decaying_case()
    r64 = simulate(spec, values, errors, backend="numba").output
    assert subnormals(r64, TINY64) > 0  # float64 went through the subnormal range ...
    np.testing.assert_array_equal(r64, reference(spec, values, errors)[0])  # ... unflushed
    assert np.sum((np.abs(r64) > 1e-45) & (np.abs(r64) < TINY32)) > 0  # float32's range too
    from blimp_snn_core.population import numba_backend as nb

    for lanes in (True, False):
        r32 = nb.simulate(spec, values, errors, dtype=np.float32, lanes=lanes)[0]
        assert subnormals(r32, TINY32) == 0 and np.any(r32 != 0)


@pytest.mark.skipif(not X86, reason="x86 MXCSR")
def test_float32_flush_is_undone_on_every_thread_that_ran_a_job():
    """After a float32 call the calling thread and the crew's helpers are back to IEEE
    subnormals (their MXCSR has no flush bits), so numpy, torch or a float64 kernel on
    those threads is unaffected; the same with numba's own parallel loops (a fresh
    process with NUMBA_THREADING_LAYER set)."""
    import subprocess
    import sys
    import threading
    import time

    import numba

    from blimp_snn_core.population import crew
    from blimp_snn_core.population import numba_backend as nb

    nb._jit_jobs()
    read = numba.njit(lambda: nb._mxcsr_read())
    spec, values, errors = decaying_case(300)
    seen = {}

    def record():
        time.sleep(0.05)  # (long enough for the helper to join)
        seen[threading.current_thread().name] = read()

    for _ in range(3):
        nb.simulate(spec, np.repeat(values, 10, axis=0), errors, dtype=np.float32)
        crew.run(record, 2)
        assert seen and all(v >= 0 and v & nb.FLUSH_BITS == 0 for v in seen.values()), seen
    assert np.float32(TINY32) / np.float32(2) > 0  # numpy here keeps subnormals
    code = (
        "import numpy as np, numba\n"
        "from blimp_snn_core.population import numba_backend as nb\n"
        "from tests.test_population import decaying_case, subnormals, TINY32\n"
        "spec, values, errors = decaying_case()\n"
        "r = nb.simulate(spec, np.repeat(values, 10, axis=0), errors, dtype=np.float32)[0]\n"
        "assert subnormals(r, TINY32) == 0 and np.any(r != 0)\n"
        "@numba.njit(parallel=True)\n"
        "def each(n):\n"
        "    out = np.zeros(n, np.int64)\n"
        "    for i in numba.prange(n):\n"
        "        out[i] = nb._mxcsr_read()\n"
        "    return out\n"
        "nb._jit_jobs()\n"
        "assert not np.any(each(64) & nb.FLUSH_BITS)\n"
        "print(numba.threading_layer())\n"
    )
    env = {**__import__("os").environ, "NUMBA_THREADING_LAYER": "workqueue"}
    root = str(__import__("pathlib").Path(__file__).resolve().parents[1])
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=180, cwd=root)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "workqueue"


def test_wrong_parameter_width_is_refused():
    spec = NetSpec("lif")
    with pytest.raises(ValueError, match="expected"):
        simulate(spec, np.zeros((2, spec.size + 1)), np.zeros((1, 10)))
    with pytest.raises(ValueError, match="backend"):
        simulate(spec, spec.random(np.random.default_rng(0), 1), np.zeros(10), backend="jax")


@pytest.mark.parametrize("pop", [1, 2, 8, 13, 50])
def test_lane_kernel_equals_per_individual_kernel_bit_for_bit(pop, monkeypatch):
    """The population-innermost LIF/pair kernel (default there) reproduces the scalar one,
    whatever share of the population it takes (the rest run one by one)."""
    from blimp_snn_core.population import numba_backend

    rng = np.random.default_rng(pop)
    spec = NetSpec.for_net("pd", "lif", "pair")
    values = spec.random(rng, pop)
    errors = rng.normal(0, 0.4, (2, 300))
    for dtype in (np.float64, np.float32):
        lanes = numba_backend.simulate(spec, values, errors, dtype=dtype, lanes=True)[0]
        scalar = numba_backend.simulate(spec, values, errors, dtype=dtype, lanes=False)[0]
        assert lanes.dtype == dtype
        bits = f"u{lanes.itemsize}"  # (as raw bits: -0.0 and +0.0 differ too)
        np.testing.assert_array_equal(lanes.view(bits), scalar.view(bits))
        for n_lane in {*range(0, pop, numba_backend.lanes_for(dtype)), pop}:  # every split
            monkeypatch.setattr(numba_backend, "lane_share", lambda n, t, k=n_lane, **_: k)
            split = numba_backend.simulate(spec, values, errors, dtype=dtype, lanes=True)[0]
            np.testing.assert_array_equal(split.view(bits), scalar.view(bits),
                                          err_msg=f"{n_lane} in lanes")  # fmt: skip


def test_lane_share_leaves_over_only_what_one_by_one_runs_cheaper():
    from blimp_snn_core.population.numba_backend import lane_share

    # 8 lanes (float32)
    assert lane_share(48, 2, 8) == 48  # whole blocks: all in lanes
    assert lane_share(50, 2, 8) == 48  # 7 blocks would put 4 on one thread; 6 + 2 leftovers
    assert lane_share(56, 2, 8) == 56
    assert lane_share(2, 2, 8) == 0  # one padded block costs 8 lane slots; 2 one by one, 1.95
    assert lane_share(7, 1, 8) == 7  # one thread: a padded block beats 7 one by one
    assert lane_share(100, 2, 8) == 96
    # Sequences multiply the jobs: 10 individuals, 2 threads, one sequence: 2 blocks, one
    # each, beat 1 block + 2 one by one on each; with two sequences, 4 blocks (2 each)
    # lose to 1 block + 2 one by one on each.
    assert lane_share(10, 2, 8) == 10
    assert lane_share(10, 2, 8, seqs=2) == 8
    # 4 lanes (float64, the default)
    assert lane_share(50, 2) == 48  # 13 blocks: 7 on one thread (28 slots); 12 + 2: 25.95
    assert lane_share(50, 1) == 48  # one thread: 13 blocks (52 slots) against 48 + 3.9
    assert lane_share(52, 2) == 52
    assert lane_share(3, 1) == 3  # one thread: a padded block (4 slots) beats 3 x 2
    assert lane_share(6, 2) == 6  # 2 blocks, one each (4 slots), beat 1 block + 2 one by one (6)


def test_lane_jobs_take_one_256_bit_vector_of_individuals():
    from blimp_snn_core.population.numba_backend import lanes_for, to_lanes

    assert lanes_for(np.float64) == 4 and lanes_for(np.float32) == 8
    with pytest.raises(ValueError, match="float16"):
        lanes_for(np.float16)
    values = np.arange(30.0).reshape(10, 3)
    blocks = to_lanes(values)
    assert blocks.shape == (3, 3, 4)  # ceil(10 / 4) blocks, padded with the last individual
    np.testing.assert_array_equal(blocks[2, :, 2:], values[[9, 9]].T)
    assert to_lanes(values.astype(np.float32)).shape == (2, 3, 8)
    with pytest.raises(ValueError, match="4 or 8"):
        to_lanes(values, lanes=2)


def test_the_first_launch_runs_on_sleeping_workqueue_threads(tmp_path):
    """A fresh process's first kernel launch (the lane path, which asks numba for its
    thread count) picks the workqueue layer: asking before choosing would start numba's
    default OpenMP pool, whose spinning threads slowed side-by-side runs 4x."""
    import os
    import subprocess
    import sys

    code = (
        "import numpy as np, numba\n"
        "from blimp_snn_core.population import simulate\n"
        "from blimp_snn_core.spec import NetSpec\n"
        "s = NetSpec.for_net('pd', 'lif', 'pair')\n"
        "simulate(s, s.random(np.random.default_rng(0), 10), np.zeros((1, 5)))\n"
        "print(numba.threading_layer())\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_THREADING_LAYER"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=120, check=True)  # fmt: skip
    assert out.stdout.strip().splitlines()[-1] == "workqueue"


@pytest.mark.parametrize("connectivity", ["pair", "full"])
def test_crew_and_numba_parallel_loops_give_identical_outputs(connectivity, monkeypatch):
    """The crew (caller + helper threads taking jobs from an atomic counter) and numba's
    parallel loops run the same per-job code: the same outputs and spike trains."""
    from blimp_snn_core.population import numba_backend
    from blimp_snn_core.spec import HIDDEN_TYPES

    rng = np.random.default_rng(11)
    errors = rng.normal(0, 0.4, (2, 200))
    for hidden in HIDDEN_TYPES:
        spec = NetSpec.for_net("pd", hidden, connectivity)
        for pop in (1, 13):
            values = spec.random(rng, pop)
            for record in (False, True):
                got = {}
                for crew_on in (True, False):
                    monkeypatch.setattr(numba_backend, "use_crew", lambda c=crew_on: c)
                    got[crew_on] = numba_backend.simulate(spec, values, errors, record=record)
                for a, b in zip(got[True], got[False], strict=True):
                    if a is None:
                        assert b is None
                    else:
                        np.testing.assert_array_equal(a, b, err_msg=f"{hidden} P={pop}")


def test_crew_runs_each_job_once_on_every_member_and_reraises_a_helper_error():
    import threading
    import time

    from blimp_snn_core.population.crew import Crew

    crew, lock, done, who = Crew(), threading.Lock(), [], set()
    nxt = [0]
    both_in = threading.Barrier(2, timeout=30)  # (no timing luck: both members start)

    def member():
        both_in.wait()
        while True:
            with lock:
                j = nxt[0]
                nxt[0] += 1
            if j >= 200:
                return
            time.sleep(0.001)  # (a job's length: the other member takes the next)
            with lock:
                done.append(j)
                who.add(threading.current_thread().name)

    crew.run(member, 2)
    assert sorted(done) == list(range(200)) and len(who) == 2

    raised = threading.Event()

    def fails_on_helpers():
        if threading.current_thread() is not threading.main_thread():
            raised.set()
            raise RuntimeError("helper failed")
        assert raised.wait(30)

    with pytest.raises(RuntimeError, match="helper failed"):
        crew.run(fails_on_helpers, 2)
    crew.run(lambda: None, 2)  # and the crew still works after an error


def test_crew_never_runs_more_members_than_asked():
    import threading
    import time

    from blimp_snn_core.population.crew import Crew

    crew = Crew()
    crew.run(lambda: time.sleep(0.05), 4)  # three helpers exist from now on
    inside, most, lock = [0], [0], threading.Lock()

    def member():
        with lock:
            inside[0] += 1
            most[0] = max(most[0], inside[0])
        time.sleep(0.2)  # (every helper has woken by then)
        with lock:
            inside[0] -= 1

    crew.run(member, 2)
    assert most[0] <= 2


def test_crew_serialises_concurrent_calls():
    import threading
    import time

    from blimp_snn_core.population.crew import Crew

    crew, spans, lock = Crew(), [], threading.Lock()

    def member():
        t0 = time.perf_counter()
        time.sleep(0.05)
        with lock:
            spans.append((t0, time.perf_counter()))

    callers = [threading.Thread(target=crew.run, args=(member, 2)) for _ in range(3)]
    for t in callers:
        t.start()
    for t in callers:
        t.join(timeout=60)
    # members of one call overlap; members of different calls never do
    spans.sort()
    calls, cur = [], [spans[0]]
    for a, b in spans[1:]:
        if a < max(e for _, e in cur):
            cur.append((a, b))
        else:
            calls.append(cur)
            cur = [(a, b)]
    calls.append(cur)
    assert len(calls) == 3 and all(len(c) <= 2 for c in calls)


def _simulate_in_child(spec, values, errors, queue):  # (runs in a forked child)
    from blimp_snn_core.population import numba_backend

    queue.put(numba_backend.simulate(spec, values, errors)[0])


def test_a_child_forked_during_a_crew_call_gets_a_crew_of_its_own():
    """Fork while another thread is inside a crew call: the parent's call lock is held
    and its helpers do not come along; the child's crew must be a fresh one."""
    import multiprocessing
    import threading
    import time

    from blimp_snn_core.population import crew, numba_backend

    rng = np.random.default_rng(2)
    spec = NetSpec.for_net("pd", "riwta", "pair")
    values, errors = spec.random(rng, 9), rng.normal(0, 0.4, (1, 300))
    ref = numba_backend.simulate(spec, values, errors)[0]
    started = threading.Event()

    def long_call():
        started.set()
        time.sleep(1.0)

    busy = threading.Thread(target=crew.run, args=(long_call, 2))
    busy.start()
    assert started.wait(30)
    ctx = multiprocessing.get_context("fork")
    q = ctx.Queue()
    child = ctx.Process(target=_simulate_in_child, args=(spec, values, errors, q))
    child.start()
    try:
        np.testing.assert_array_equal(q.get(timeout=60), ref)
    finally:
        child.join(timeout=60)
        if child.is_alive():
            child.kill()
        busy.join(timeout=60)


@pytest.mark.parametrize(("hidden", "connectivity"), [
    ("iwta", "pair"), ("riwta", "pair"), ("rlif", "pair"), ("rlif", "full"), ("riwta", "full")])
def test_sparse_sums_match_the_reference_at_every_spike_count(hidden, connectivity):
    """The kernel's event-driven sums: the pair input of the W^th types from the spiking
    encoders alone, and W^r four spiking rows a pass (docs/benchmarks.md, fourteenth
    session), on nets made to hit every case: both encoders of a pair spiking in one step
    and one alone, and 0-3, 4-7 and 8 or more hidden spikes in a step."""
    rng = np.random.default_rng(11)
    spec = NetSpec.for_net("pd", hidden, connectivity)
    values = spec.random(rng, 6)
    for name, lo, hi in (("enc_b", 0.3, 1.0), ("enc_theta", 0.05, 0.6)):  # busy encoders
        b = spec.block(name)  # (in the first half; the rest keep random, sparser ones)
        values[:3, b.start : b.stop] = rng.uniform(lo, hi, (3, b.size))
    b = spec.block("hid_theta")  # from many hidden spikes a step (individual 0) to few (5)
    for p, top in enumerate(np.geomspace(1.0, 10.0, len(values))):
        values[p, b.start : b.stop] = rng.uniform(0.05, top, b.size)
    errors = np.repeat(rng.uniform(-1, 1, (B, 5)), T // 5, axis=1) + rng.normal(0, 0.05, (B, T))
    ref_out, ref_enc, ref_hid = reference(spec, values, errors)
    if connectivity == "pair" and spec.adaptive:  # the sparse pair input
        a, b = ref_enc[..., 0::2], ref_enc[..., 1::2]
        assert (a & b).any() and (a & ~b).any() and (~a & b).any(), "pairs together, alone"
    if spec.recurrent:  # W^r four rows a pass: 1-3 rows after 0, 1 and 2 blocks
        seen = np.bincount(ref_hid.sum(-1).ravel(), minlength=12)
        for lo, hi in ((1, 4), (4, 5), (5, 8), (8, 9), (9, 12)):
            assert seen[lo:hi].any(), f"test needs steps with {lo}-{hi - 1} hidden spikes"
    for dtype in (np.float64, np.float32):
        res = simulate(spec, values, errors, record=True, dtype=dtype)
        if dtype == np.float64:
            np.testing.assert_array_equal(res.enc_spikes, ref_enc)
            np.testing.assert_array_equal(res.hid_spikes, ref_hid)
            np.testing.assert_allclose(res.output, ref_out, rtol=0, atol=1e-9)
        else:  # float32 may flip a near-threshold spike; most of the trains agree
            assert np.mean(res.hid_spikes != ref_hid) < 0.05


def test_four_row_sum_is_the_row_by_row_loop_bit_for_bit():
    """``_add_rows`` (W^r, four rows a pass) adds in the row-by-row loop's order: the same
    bits for every count of rows, in float64 and float32, signed zeros, subnormals and
    non-finite weights included (the reference above is BLAS's, compared to 1e-9 only)."""
    numba = pytest.importorskip("numba")
    from blimp_snn_core.population import numba_backend as nb

    nb._jit_jobs()

    @numba.njit
    def row_by_row(dst, mat, idx, n, zero):
        for i in range(dst.shape[0]):
            dst[i] = zero
        for q in range(n):
            for i in range(dst.shape[0]):
                dst[i] += mat[idx[q], i]

    @numba.njit
    def four_rows(dst, mat, idx, n, zero):  # (_add_rows is inlined where it is used)
        nb._add_rows(dst, mat, idx, n, zero)

    rng = np.random.default_rng(5)
    for dtype, bits in ((np.float64, np.uint64), (np.float32, np.uint32)):
        fi = np.finfo(dtype)
        odd = np.array([0.0, -0.0, fi.tiny / 4, -fi.tiny / 4, fi.max, -fi.max, np.inf, np.nan],
                       dtype)  # fmt: skip
        zero = np.zeros(1, dtype)[0]
        for n in range(14):
            for trial in range(4):
                mat = rng.uniform(-1, 1, (16, 40)).astype(dtype)
                if trial % 2:
                    mask = rng.random(mat.shape) < 0.2
                    mat[mask] = rng.choice(odd, mask.sum())
                idx = np.sort(rng.choice(16, n, replace=False)).astype(np.int64)
                got, want = np.full(40, 7, dtype), np.full(40, 9, dtype)
                four_rows(got, mat, idx, n, zero)
                row_by_row(want, mat, idx, n, zero)
                assert np.array_equal(got.view(bits), want.view(bits)), (dtype, n, trial)
