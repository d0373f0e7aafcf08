"""CMA-ES through EvoTorch, with the two changes this problem needs, and exact checkpoints.

Why EvoTorch's own ``CMAES`` (the paper's library) and not pycma: it is 2-3x cheaper per
generation at these sizes (measured: docs/training.md), it draws every sample from the
Problem's own seeded ``torch.Generator`` (so a run is reproducible and a resumed run is
bit-identical), and its state is a handful of tensors.

Changes:

* ``FullCMAES``: the rank-mu covariance update as one matmul over the rows with a
  non-zero weight instead of a (popsize, d, d) temporary, its d x d elementwise part
  as one compiled loop, and a step with fewer tensor operations: same maths, bit for
  bit (see the class; 54 -> about 2.2 ms per generation at d = 361).
* ``FullCMAES.compiled`` (opt-in, ``TrainConfig.cma_step``): the step after ranking as
  one compiled pass and one ``addmm``; EvoTorch's maths, rounded otherwise (so not bit
  for bit); 1.04-1.13x a PD-LIF generation.
* The next generation's normal numbers are drawn on a helper thread while this
  generation is ranked and the distribution updated (``prefetch``): the same draws from
  the same generator in the same order, so results do not change; a checkpoint saves
  the generator's state from before the prefetch.
* ``ResampleCMAES`` (separable only): coordinate-wise reject-and-resample of the
  samples that leave [0, 1], the paper's bound handling. Whole-vector rejection is
  hopeless at these dimensions (all of 361 coordinates inside with sigma 0.1 near a
  bound is improbable); coordinate-wise it is exact for a diagonal covariance.

EvoTorch's ``CMAES`` refuses bounded problems (its issue #114), so the problem is
declared unbounded and bounds are honoured either by resampling (above) or by evaluating
``clip(x)`` plus a quadratic penalty on the distance outside (:func:`clip_penalty`).
"""

from __future__ import annotations

import logging
import math
import os
import sys
import threading
import warnings
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np
import torch
from evotorch import Problem
from evotorch.algorithms import CMAES

logging.getLogger("evotorch").setLevel(logging.WARNING)

STATE_KEYS = ("m", "C", "A", "sigma", "p_sigma", "p_c")
"""Tensors ``CMAES._step`` mutates; with ``_steps_count`` and the generator, its whole state."""


def _c_update_kernel(c, m, wpc, c1a, c_mu, sw, out):  # pragma: no cover - numba-compiled
    """``out = (C + c1a (wpc wpc^T - C)) + c_mu (M - C sw)``, elementwise, each operation
    rounded on its own as the torch passes round it (numba without fastmath: no FMA)."""
    d = c.shape[0]
    for i in range(d):
        wi = wpc[i]
        for j in range(d):
            cij = c[i, j]
            r1 = (wi * wpc[j] - cij) * c1a
            rmu = (m[i, j] - cij * sw) * c_mu
            out[i, j] = (cij + r1) + rmu


def _after_ranking_kernel(zs, ys, w, m, p_s, p_c, sigma, c_m, one_cs, vds, expect, cs_damp,
                         csa_sq, denom, h_thr, one_cc, vdc, active, m_out, ps_out, pc_out,
                         yw, yk):  # pragma: no cover - numba-compiled
    """The step between ranking and the covariance update, in one pass (``compiled``):
    EvoTorch's ``update_m``, ``update_p_sigma``, ``update_sigma``, ``_h_sig`` and
    ``update_p_c``, and the rank-mu operands, rows ``yw[k] = w_k y_k`` and ``yk[k] = y_k``
    for the rows with a weight in population order (active CMA: negative weights scaled by
    d / |z_k|^2, as EvoTorch's ``update_C``). The same formulas; the sums run in population
    order, one rounding each (no FMA), so the last bits differ from torch's reductions.
    Returns (sigma, h_sig, rows).
    """
    n, d = zs.shape
    loc = np.zeros(d)
    sh = np.zeros(d)
    for i in range(n):  # weighted recombination: the positive weights are the top mu
        wi = w[i]
        if wi > 0.0:
            for j in range(d):
                loc[j] += wi * zs[i, j]
                sh[j] += wi * ys[i, j]
    ss = 0.0
    for j in range(d):
        m_out[j] = m[j] + c_m * sigma * sh[j]
        v = one_cs * p_s[j] + vds * loc[j]
        ps_out[j] = v
        ss += v * v
    if csa_sq:
        expo = (ss / d - 1.0) / 2.0
    else:
        expo = np.sqrt(ss) / expect - 1.0
    new_sigma = sigma * np.exp(cs_damp * expo)
    h = 1.0 if (ss / denom) / d - 1.0 < h_thr else 0.0
    for j in range(d):
        pc_out[j] = one_cc * p_c[j] + h * vdc * sh[j]
    k = 0
    for i in range(n):
        wi = w[i]
        if wi == 0.0 or (wi < 0.0 and not active):
            continue
        if wi < 0.0:
            zz = 0.0
            for j in range(d):
                zz += zs[i, j] * zs[i, j]
            wi = d * wi / zz
        for j in range(d):
            yw[k, j] = wi * ys[i, j]
            yk[k, j] = ys[i, j]
        k += 1
    return new_sigma, h, k


_compiled_kernels: dict[str, object] = {}
_prefetcher: ThreadPoolExecutor | None = None
_prefetcher_lock = threading.Lock()


def _spinning_pool() -> bool:
    """True when numba's kernels run on an OpenMP pool whose threads spin between
    launches (numba's default layer, chosen with NUMBA_THREADING_LAYER=omp): they hold the
    core a helper thread would draw on, and prefetching measured 0.91-0.96x there against
    1.05-1.18x with the default sleeping workqueue threads (docs/benchmarks.md)."""
    nb = sys.modules.get("numba")
    if nb is None:
        return False
    try:
        layer = nb.threading_layer()
    except ValueError:  # no parallel launch yet
        return False
    if layer != "omp" or os.environ.get("OMP_WAIT_POLICY", "").lower() == "passive":
        return False
    return nb.get_num_threads() > 1  # (a team of one has no other thread to spin)


def _spare_core() -> bool:
    """True when this job's numba kernels run on more than one thread, i.e. the job owns a
    core beyond the one that runs the CMA-ES step (a sweep's tasks run one thread each,
    side by side: there a helper thread only competes). Asks numba only once its pool runs
    (asking earlier would start numba's default OpenMP pool)."""
    nb = sys.modules.get("numba")
    if nb is None:
        return (os.cpu_count() or 1) > 1
    try:
        nb.threading_layer()
    except ValueError:  # no parallel launch yet
        return nb.config.NUMBA_NUM_THREADS > 1
    return nb.get_num_threads() > 1


def _helper() -> ThreadPoolExecutor:
    """The one helper thread that draws prefetched normal numbers (made on first use)."""
    global _prefetcher
    with _prefetcher_lock:
        if _prefetcher is None:
            _prefetcher = ThreadPoolExecutor(max_workers=1, thread_name_prefix="cma-normals")
        return _prefetcher


def _forget_helper() -> None:
    """In a forked child: the parent's helper thread did not come along (its pool would
    never run a task); make a new one on first use. A draw the parent had pending is
    redrawn in the child from the state saved before it (``_collect``)."""
    global _prefetcher, _prefetcher_lock
    _prefetcher, _prefetcher_lock = None, threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_helper)


def _njit(kernel):
    """``kernel`` compiled by numba (once per process), or None without numba."""
    got = _compiled_kernels.get(kernel.__name__)
    if got is None:
        try:
            import numba
        except ImportError:  # pragma: no cover - exercised where numba is absent
            got = False
        else:
            got = numba.njit(cache=True, nogil=True)(kernel)
        _compiled_kernels[kernel.__name__] = got
    return got or None


def _fused_c_update():
    """The compiled elementwise C update, or None without numba (torch passes instead)."""
    return _njit(_c_update_kernel)


def _compiled_after_ranking():
    """The compiled step after ranking (``FullCMAES.compiled``), or None without numba."""
    return _njit(_after_ranking_kernel)


class FullCMAES(CMAES):
    """EvoTorch CMA-ES with a cheaper rank-mu covariance update; the same maths.

    The update is ``C + c1a (pc pc^T - C) + c_mu ((Y^T W) Y - sum(w) C)``, evaluated in
    that operation order as stock EvoTorch does, with changes that cost nothing in
    exactness:

    * the rank-mu sum is one (d, n) @ (n, d) product, not a (popsize, d, d) temporary;
    * only the rows with a non-zero weight enter it (without active CMA the worse half of
      the population has weight 0, so those rows add exact zeros; the product of the
      kept rows, in population order, is bit-identical: tested);
    * the d x d elementwise part (eight torch passes over 1 MB each at d = 361) is one
      compiled loop where numba is installed: the same operations on the same operands,
      each rounded on its own (bit-identical to the torch passes: tested); without numba,
      torch passes in buffers allocated once;
    * the step, sampling and ranking skip EvoTorch's layers of small tensor operations
      (each costs 5-10 us, more with caches cold after the d x d work): ``fast``, below.

    Where the time goes at d = 361, popsize 50 (one thread, in a step): Cholesky 0.45-0.55
    ms, drawing 18,050 normal numbers 0.41, ``A z`` 0.25, the rank-mu product 0.2, the
    compiled elementwise update 0.12; the rest is EvoTorch's Python (docs/benchmarks.md).
    """

    _buf: dict[str, torch.Tensor] | None = None
    _cbuf: tuple[torch.Tensor, torch.Tensor] | None = None
    _k: dict[str, float] | None = None
    fused = True
    """Use the compiled elementwise update where numba is installed (False: torch passes)."""
    fast = True
    """Use the streamlined step, sampling and ranking (False: EvoTorch's own)."""
    compiled = False
    """With ``fast`` and a full covariance: the step after ranking as compiled loops
    (:meth:`_compiled_update`): EvoTorch's maths on the same samples, rounded otherwise
    (so not bit-identical to EvoTorch's step; deterministic). Why: the ~20 small torch
    operations and the elementwise passes it replaces cost 0.35-0.6 ms a generation on
    caches the simulation left cold (docs/benchmarks.md). Off by default: the default
    reproduces EvoTorch, and the shipped nets' training runs, bit for bit
    (``TrainConfig.cma_step``)."""
    prefetch: bool | None = None
    """With ``fast``: draw the next generation's normal numbers on a helper thread while
    this one is ranked and updated. Why: drawing is a fixed serial cost (torch's float64
    ``normal_`` is scalar Box-Muller, ~20 ns a number: 0.4 ms a generation at d = 361 and
    3-4 ms at d = 3601, separable), independent of the step's results, and a core is idle
    during the serial update. ``normal_`` releases the GIL. Nothing else draws from the
    Problem's generator between the two points (the resampling subclass does, so it
    turns this off), so the numbers and every result are the same as without it. None
    (default): on, except where numba's threads spin between launches
    (:func:`_spinning_pool`), and with a full covariance only where the job has a spare
    core (:func:`_spare_core`: not in a sweep's one-thread tasks). With a full covariance
    (d = 361) it measured 1.02-1.07x in PD-LIF training alone (5 same-run A/Bs) and
    0.96-1.03x with two 2-thread runs side by side, for 0.1-0.3 ms more CPU a generation
    (2026-12-16, sixth session, with the crew; before the crew it measured no gain;
    docs/benchmarks.md)."""
    _pending: Future | None = None
    _rng_before: torch.Tensor | None = None
    _pending_pid = 0

    def _buffers(self, like: torch.Tensor) -> dict[str, torch.Tensor]:
        b = self._buf
        if b is None or b["r1"].shape != like.shape or b["r1"].dtype != like.dtype:
            b = {k: torch.empty_like(like, memory_format=torch.contiguous_format)
                 for k in ("r1", "rmu", "tmp")}  # fmt: skip
            self._buf = b
        return b

    def _scalars(self) -> dict[str, float]:
        """The constant 0-d tensors the paths use (and the sum of the weights), as Python
        floats (the same IEEE doubles), computed once."""
        k = self._k
        if k is None:
            cs, cc = float(self.c_sigma), float(self.c_c)
            k = self._k = {
                "1-cs": 1 - cs, "vds": float(self.variance_discount_sigma),
                "cs/damp": cs / float(self.damp_sigma),
                "1-cc": 1 - cc, "vdc": float(self.variance_discount_c),
                "cs": cs, "c_c": cc, "c_1": float(self.c_1), "c_mu": float(self.c_mu),
                "c_m": float(self.c_m), "expect": float(self.unbiased_expectation),
                "sw": float(torch.sum(self.weights)),
            }  # fmt: skip
        return k

    def _step(self):
        """EvoTorch 0.6's ``CMAES._step`` for a full covariance, with fewer tensor operations.

        The same operations on the same values in the same order: the constant factors
        of the paths are Python floats (``+ - * /`` round as on 0-d tensors), ``|p_sigma|``
        is computed once for the step size and ``h_sig``, and the paths are inlined.
        Transcendentals and norms stay torch's. Bit-identical to EvoTorch's own step
        with this class's update (tested); ``fast = False`` runs EvoTorch's.
        """
        if self.separable or not self.fast or (self.stdev_min, self.stdev_max) != (None, None):
            return super()._step()  # (stdev limits: EvoTorch's step applies them)
        d = self._problem.solution_length
        zs, ys, xs = self.sample_distribution()
        weights = self.get_population_weights(xs)
        if self.compiled and self._compiled_update(zs, ys, weights):
            if (self._steps_count + 1) % self.decompose_C_freq == 0:
                self.decompose_C()
            return None
        local_m, shaped_m = self.update_m(zs, ys, weights)
        k = self._scalars()
        self.p_sigma = k["1-cs"] * self.p_sigma + k["vds"] * local_m  # update_p_sigma
        norm = torch.norm(self.p_sigma)
        if self.csa_squared:  # update_sigma
            expo = (norm.pow(2.0) / d - 1) / 2
        else:
            expo = norm / self.unbiased_expectation - 1
        self.sigma = self.sigma * torch.exp(k["cs/damp"] * expo)
        # _h_sig(p_sigma, c_sigma, steps)
        squared_sum = norm.pow(2.0) / (1 - (1 - self.c_sigma) ** (2 * self._steps_count + 1))
        h_sig = ((squared_sum / d) - 1 < 1 + 4.0 / (d + 1)).any().to(self.p_sigma.dtype)
        # update_p_c (h_sig is 0 or 1: h_sig * vdc is exact either way)
        self.p_c = k["1-cc"] * self.p_c + (float(h_sig) * k["vdc"]) * shaped_m
        self.update_C(zs, ys, weights, h_sig)
        if (self._steps_count + 1) % self.decompose_C_freq == 0:
            self.decompose_C()
        return None

    def _compiled_update(self, zs, ys, weights) -> bool:
        """``compiled``: everything between ranking and the Cholesky factorisation as one
        compiled call and one matrix product; False (nothing done) where it cannot run
        (no numba, not float64 on the CPU, ``c_mu`` 0), and the stock path runs instead.

        EvoTorch's formulas with EvoTorch's constants on the same samples; what differs is
        the rounding: the sums, norms and ``exp`` in population order in a compiled loop
        instead of torch's reductions, and the covariance update as one scaled product
        (``addmm``) instead of a product and elementwise passes (about 1e-16 relative a
        step; tested against the stock step from the same state). The normal draws, ``A
        z`` and the Cholesky factorisation are the stock path's.
        """
        after = _compiled_after_ranking()
        k = self._scalars()
        c_1, c_c, c_mu, cs = k["c_1"], k["c_c"], k["c_mu"], k["cs"]
        if after is None or self.C.dtype != torch.float64 or self.C.device.type != "cpu" or (
            c_mu <= 0  # (the rank-one row is scaled by 1 / c_mu)
        ):
            return False
        d, n = ys.shape[1], ys.shape[0]
        # the rank-mu and rank-one operands (its own: the stock path's d x d buffers unused)
        if self._cbuf is None or self._cbuf[0].shape != (n + 1, d):
            self._cbuf = tuple(torch.empty((n + 1, d), dtype=torch.float64) for _ in range(2))
        yw, yk = self._cbuf
        m_out, ps_out, pc_out = (torch.empty(d, dtype=torch.float64) for _ in range(3))
        sigma, h, rows = after(
            zs.numpy(), ys.numpy(), weights.numpy(), self.m.numpy(), _vector(self.p_sigma, d),
            _vector(self.p_c, d), float(self.sigma), k["c_m"], k["1-cs"], k["vds"],
            k["expect"], k["cs/damp"], bool(self.csa_squared),
            1 - (1 - cs) ** (2 * self._steps_count + 1), 1 + 4.0 / (d + 1), k["1-cc"],
            k["vdc"], bool(self.active), m_out.numpy(), ps_out.numpy(), pc_out.numpy(),
            yw.numpy(), yk.numpy(),
        )  # fmt: skip
        self.m, self.p_sigma, self.p_c = m_out, ps_out, pc_out
        self.sigma = torch.tensor(sigma, dtype=torch.float64)
        # C + c1a (pc pc^T - C) + c_mu ((Y^T W) Y - sum(w) C), EvoTorch's update, as one
        # product with the rank-one term as one more row: (1 - c1a - c_mu sum(w)) C +
        # c_mu [YW; (c1a / c_mu) pc]^T [Y; pc] (pc weighted as EvoTorch weights it).
        c1a = c_1 * (1 - (1 - h * h) * c_c * (2 - c_c))  # h_sig**2: h is 0 or 1
        wpc = math.sqrt(c_1 / (c1a + 1e-23)) * pc_out
        yk[rows] = wpc
        yw[rows] = (c1a / c_mu) * wpc
        self.C = torch.addmm(self.C, yw[: rows + 1].T, yk[: rows + 1],
                             beta=1 - c1a - c_mu * k["sw"], alpha=c_mu)  # fmt: skip
        return True

    def get_population_weights(self, xs):
        """As EvoTorch's: evaluate, rank, weight; the ranks as ``argsort`` of the sorting
        permutation (its inverse, the same integers) instead of a scatter."""
        if not self.fast:
            return super().get_population_weights(xs)
        self._population.set_values(xs)
        self.problem.evaluate(self._population)
        self._start_prefetch()  # the rest of the step overlaps the next draw
        indices = self._population.argsort(obj_index=self.obj_index)
        return self.weights[torch.argsort(indices)]

    def _c_out(self) -> torch.Tensor:
        return torch.empty_like(self.C, memory_format=torch.contiguous_format)

    def _draw(self, n: int) -> torch.Tensor:
        """``n`` standard normal rows from the Problem's generator, as EvoTorch draws them."""
        p = self._problem
        zs = torch.empty((n, p.solution_length), dtype=p.dtype, device=p.device)
        zs.normal_(generator=p.generator)
        return zs

    def _start_prefetch(self) -> None:
        """Begin drawing the next generation's normals on the helper thread."""
        on = self.prefetch
        if on is None:
            on = not _spinning_pool() and (self.separable or _spare_core())
        if not (self.fast and on) or self._pending is not None:
            return
        self._rng_before, self._pending_pid = self._problem.generator.get_state(), os.getpid()
        self._pending = _helper().submit(self._draw, self.popsize)

    def _collect(self) -> torch.Tensor | None:
        """The prefetched draw (waited for), or None: nothing pending, or the draw belongs
        to the parent of a forked process (its helper thread did not come along)."""
        fut, self._pending = self._pending, None
        if fut is None or self._pending_pid != os.getpid():
            return None
        return fut.result()

    def _rewind(self) -> None:
        """Put the generator back to before the last prefetch (as if never drawn)."""
        if self._rng_before is not None:
            self._problem.generator.set_state(self._rng_before)
            self._rng_before = None

    def _normals(self, n: int) -> torch.Tensor:
        """This generation's normals: the prefetched ones, or drawn now."""
        zs = self._collect()
        if zs is not None and zs.shape[0] == n:
            self._rng_before = None
            return zs
        self._rewind()  # (another sample size, or a forked child: as if never drawn)
        return self._draw(n)

    def drop_prefetch(self) -> None:
        """Wait for a pending draw, forget it and rewind the generator to before it."""
        self._collect()
        self._rewind()

    def rng_state(self) -> torch.Tensor:
        """The generator's state as if nothing had been prefetched (what a checkpoint saves:
        a resumed run draws the prefetched numbers again, the same ones)."""
        fut = self._pending
        if fut is not None and self._pending_pid == os.getpid():
            fut.result()  # (reading the state during a draw would race it)
        if self._rng_before is not None:
            return self._rng_before.clone()
        return self._problem.generator.get_state()

    def sample_distribution(self, num_samples=None):
        """EvoTorch's sampling without its tensor-maker layers: the same ``normal_`` draw
        from the Problem's generator into a fresh (n, d) tensor (prefetched, see
        ``prefetch``), then ``A z`` and ``m + sigma y`` as stock (bit-identical: tested)."""
        if not self.fast:
            return super().sample_distribution(num_samples)
        n = self.popsize if num_samples is None else num_samples
        zs = self._normals(n)
        if self.separable:
            ys = self.A.unsqueeze(0) * zs
        else:
            ys = (self.A @ zs.T).T
        return zs, ys, self.m.unsqueeze(0) + self.sigma * ys

    def update_C(self, zs, ys, assigned_weights, h_sig):
        if self.separable:
            return super().update_C(zs, ys, assigned_weights, h_sig)
        d = self._problem.solution_length
        if self.active:
            assigned_weights = torch.where(
                assigned_weights > 0,
                assigned_weights,
                d * assigned_weights / torch.norm(zs, dim=-1).pow(2.0),
            )
        else:  # zero-weight rows add exact zeros: leave them out (order kept)
            keep = torch.nonzero(assigned_weights).squeeze(1)
            ys, assigned_weights = ys[keep], assigned_weights[keep]
        b = self._buffers(self.C)
        r1, rmu, tmp = b["r1"], b["rmu"], b["tmp"]
        torch.matmul(ys.T * assigned_weights, ys, out=rmu)
        kernel = _fused_c_update() if self.fused else None
        if kernel is not None and self.C.dtype == torch.float64 and self.C.device.type == "cpu":
            # The scalars as Python floats: + - * / round as the 0-d tensors do; the square
            # root stays torch's (its 0-d sqrt is not always math.sqrt's).
            k = self._scalars()
            c_1, c_c, h = k["c_1"], k["c_c"], float(h_sig)
            c1a = c_1 * (1 - (1 - h * h) * c_c * (2 - c_c))  # h_sig**2: h is 0 or 1
            weighted_pc = torch.tensor(c_1 / (c1a + 1e-23), dtype=torch.float64) ** 0.5
            wpc = weighted_pc * self.p_c
            out = self._c_out()
            kernel(self.C.numpy(), rmu.numpy(), wpc.numpy(), c1a, k["c_mu"], k["sw"],
                   out.numpy())  # fmt: skip
            self.C = out
            return None
        c1a = self.c_1 * (1 - (1 - h_sig**2) * self.c_c * (2 - self.c_c))
        weighted_pc = (self.c_1 / (c1a + 1e-23)) ** 0.5
        wpc = weighted_pc * self.p_c
        torch.outer(wpc, wpc, out=r1)
        r1.sub_(self.C).mul_(c1a)  # c1a * (outer - C)
        torch.mul(self.C, torch.sum(self.weights), out=tmp)
        rmu.sub_(tmp).mul_(self.c_mu)  # c_mu * (Y^T W Y - sum(w) C)
        # C + r1 + rmu, left to right; a fresh tensor (the old C may be referenced).
        self.C = torch.add(self.C, r1).add_(rmu)
        return None


class ResampleCMAES(FullCMAES):
    """Separable CMA-ES whose samples are redrawn coordinate-wise until inside [0, 1]."""

    max_tries = 100
    prefetch = False  # resampling draws from the generator between generations

    def sample_distribution(self, num_samples=None):
        n = self.popsize if num_samples is None else num_samples
        gen = self._problem.generator
        zs = self._problem.make_gaussian(num_solutions=n)
        for _ in range(self.max_tries):
            xs = self.m + self.sigma * self.A * zs
            bad = (xs < 0.0) | (xs > 1.0)
            if not bool(bad.any()):
                break
            zs = zs.clone()
            zs[bad] = torch.randn(int(bad.sum()), generator=gen, dtype=zs.dtype)
        ys = self.A * zs
        return zs, ys, (self.m + self.sigma * ys).clamp(0.0, 1.0)


def _vector(x, d: int) -> np.ndarray:
    """An evolution path as a float64 array (EvoTorch starts them as the number 0.0)."""
    if isinstance(x, torch.Tensor) and x.dim() == 1:
        return x.numpy()
    return np.full(d, float(x))


def clip_penalty(genes: np.ndarray, weight: float) -> tuple[np.ndarray, np.ndarray]:
    """Genes clipped into [0, 1] and the penalty ``weight * |x - clip(x)|^2`` per row."""
    clipped = np.clip(genes, 0.0, 1.0)
    return clipped, weight * np.sum((genes - clipped) ** 2, axis=-1)


def make_searcher(
    fitness,
    dim: int,
    *,
    seed: int,
    center: np.ndarray,
    stdev: float,
    popsize: int,
    separable: bool,
    resample: bool,
    compiled: bool = False,
) -> CMAES:
    """A CMA-ES over genes with float64 arithmetic and a seeded generator of its own.

    ``fitness`` maps a (popsize, dim) float64 numpy array of genes to (popsize,) losses.
    ``compiled``: the compiled step after ranking (:attr:`FullCMAES.compiled`; a full
    covariance only).
    """
    if resample and not separable:
        raise ValueError("coordinate-wise resampling is exact only for a separable covariance")
    if compiled and separable:
        raise ValueError("the compiled CMA-ES step is for a full covariance")

    def evaluate(x: torch.Tensor) -> torch.Tensor:
        return torch.as_tensor(fitness(x.numpy()), dtype=x.dtype)

    problem = Problem(
        "min", evaluate, solution_length=dim, vectorized=True,
        initial_bounds=(0.0, 1.0), dtype=torch.float64, seed=seed,
        store_solution_stats=False,  # best/worst clones cost 0.7 ms a generation; unused
    )  # fmt: skip
    cls = ResampleCMAES if resample else FullCMAES
    with warnings.catch_warnings():  # evotorch copy-constructs a tensor from a tensor here
        warnings.simplefilter("ignore", UserWarning)
        searcher = cls(
            problem, stdev_init=stdev, popsize=popsize,
            center_init=np.asarray(center, dtype=np.float64), separable=separable,
        )  # fmt: skip
    searcher.compiled = compiled
    return searcher


def get_state(s: CMAES) -> dict[str, np.ndarray]:
    """Everything a resumed searcher needs, as numpy arrays (saved with ``np.savez``)."""
    # order="K" keeps each tensor's memory layout (Cholesky factors come out column-major),
    # and BLAS results depend on it in the last bit: a resumed run must see the same layout.
    st = {f"cma_{k}": getattr(s, k).detach().cpu().numpy().copy(order="K") for k in STATE_KEYS}
    st["cma_steps"] = np.array(s._steps_count)
    rng = s.rng_state() if isinstance(s, FullCMAES) else s.problem.generator.get_state()
    st["cma_rng"] = rng.numpy().copy()
    return st


def set_state(s: CMAES, st: dict[str, np.ndarray]) -> None:
    """Restore :func:`get_state` into a searcher built with the same arguments."""
    if isinstance(s, FullCMAES):
        s.drop_prefetch()
    for k in STATE_KEYS:
        a = np.array(st[f"cma_{k}"], dtype=np.float64, copy=True, order="K")
        setattr(s, k, torch.from_numpy(a))
    s._steps_count = int(st["cma_steps"])
    s.problem.generator.set_state(torch.as_tensor(st["cma_rng"], dtype=torch.uint8).clone())
