"""CMA-ES through EvoTorch, with the two changes this problem needs, and exact checkpoints.

Why EvoTorch's own ``CMAES`` (the paper's library) and not pycma: it is 2-3x cheaper per
generation at these sizes (measured: docs/training.md), it draws every sample from the
Problem's own seeded ``torch.Generator`` (so a run is reproducible and a resumed run is
bit-identical), and its state is a handful of tensors.

Changes:

* ``FullCMAES``: the rank-mu covariance update as one matmul over the rows with a
  non-zero weight instead of a (popsize, d, d) temporary, in preallocated buffers:
  same maths (see the class), 54 -> about 2.5 ms per generation at d = 361.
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
import warnings

import numpy as np
import torch
from evotorch import Problem
from evotorch.algorithms import CMAES

logging.getLogger("evotorch").setLevel(logging.WARNING)

STATE_KEYS = ("m", "C", "A", "sigma", "p_sigma", "p_c")
"""Tensors ``CMAES._step`` mutates; with ``_steps_count`` and the generator, its whole state."""


class FullCMAES(CMAES):
    """EvoTorch CMA-ES with a cheaper rank-mu covariance update; the same maths.

    The update is ``C + c1a (pc pc^T - C) + c_mu ((Y^T W) Y - sum(w) C)``, evaluated in
    that operation order as stock EvoTorch does, with three changes that cost nothing in
    exactness:

    * the rank-mu sum is one (d, n) @ (n, d) product, not a (popsize, d, d) temporary;
    * only the rows with a non-zero weight enter it (without active CMA the worse half of
      the population has weight 0, so those rows add exact zeros; the product of the
      kept rows, in population order, is bit-identical: tested);
    * every d x d intermediate lives in buffers allocated once and updated in place, so
      no generation allocates (and page-faults in) megabytes of temporaries.
    """

    _buf: dict[str, torch.Tensor] | None = None

    def _buffers(self, like: torch.Tensor) -> dict[str, torch.Tensor]:
        b = self._buf
        if b is None or b["r1"].shape != like.shape or b["r1"].dtype != like.dtype:
            b = {k: torch.empty_like(like, memory_format=torch.contiguous_format)
                 for k in ("r1", "rmu", "tmp")}  # fmt: skip
            self._buf = b
        return b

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
        c1a = self.c_1 * (1 - (1 - h_sig**2) * self.c_c * (2 - self.c_c))
        weighted_pc = (self.c_1 / (c1a + 1e-23)) ** 0.5
        b = self._buffers(self.C)
        r1, rmu, tmp = b["r1"], b["rmu"], b["tmp"]
        wpc = weighted_pc * self.p_c
        torch.outer(wpc, wpc, out=r1)
        r1.sub_(self.C).mul_(c1a)  # c1a * (outer - C)
        torch.matmul(ys.T * assigned_weights, ys, out=rmu)
        torch.mul(self.C, torch.sum(self.weights), out=tmp)
        rmu.sub_(tmp).mul_(self.c_mu)  # c_mu * (Y^T W Y - sum(w) C)
        # C + r1 + rmu, left to right; a fresh tensor (the old C may be referenced).
        self.C = torch.add(self.C, r1).add_(rmu)
        return None


class ResampleCMAES(FullCMAES):
    """Separable CMA-ES whose samples are redrawn coordinate-wise until inside [0, 1]."""

    max_tries = 100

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
) -> CMAES:
    """A CMA-ES over genes with float64 arithmetic and a seeded generator of its own.

    ``fitness`` maps a (popsize, dim) float64 numpy array of genes to (popsize,) losses.
    """
    if resample and not separable:
        raise ValueError("coordinate-wise resampling is exact only for a separable covariance")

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
        return cls(
            problem, stdev_init=stdev, popsize=popsize,
            center_init=np.asarray(center, dtype=np.float64), separable=separable,
        )  # fmt: skip


def get_state(s: CMAES) -> dict[str, np.ndarray]:
    """Everything a resumed searcher needs, as numpy arrays (saved with ``np.savez``)."""
    # order="K" keeps each tensor's memory layout (Cholesky factors come out column-major),
    # and BLAS results depend on it in the last bit: a resumed run must see the same layout.
    st = {f"cma_{k}": getattr(s, k).detach().cpu().numpy().copy(order="K") for k in STATE_KEYS}
    st["cma_steps"] = np.array(s._steps_count)
    st["cma_rng"] = s.problem.generator.get_state().numpy().copy()
    return st


def set_state(s: CMAES, st: dict[str, np.ndarray]) -> None:
    """Restore :func:`get_state` into a searcher built with the same arguments."""
    for k in STATE_KEYS:
        a = np.array(st[f"cma_{k}"], dtype=np.float64, copy=True, order="K")
        setattr(s, k, torch.from_numpy(a))
    s._steps_count = int(st["cma_steps"])
    s.problem.generator.set_state(torch.as_tensor(st["cma_rng"], dtype=torch.uint8).clone())
