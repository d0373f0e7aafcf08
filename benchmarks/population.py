"""Population simulator throughput: individual-steps/s per hidden type and backend.

Baselines, measured in the same run on the same parameters and inputs: a per-individual
loop in torch (one network at a time), and a batched population driven through snnTorch
neurons (``snn.Leaky`` encoders, ``snn.Synaptic`` hidden neurons with per-individual
decays and thresholds, per-individual weights through ``torch.bmm``), the way an SNN
library would be used for the same job. snnTorch is a dev dependency only; without it
that column reads n/a.
"""

from __future__ import annotations

import time

import numpy as np

from blimp_snn_core.population import simulate, torch_backend
from blimp_snn_core.spec import HIDDEN_TYPES, NetSpec, dense


def _median_time(fn, repeats: int) -> float:
    fn()  # warm-up (and numba compilation)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def snntorch_population(d: dict, recurrent: bool, adaptive: bool, errors: np.ndarray):
    """The population as snnTorch users would write it: one batch of P networks."""
    import snntorch as snn
    import torch

    t = {k: torch.as_tensor(np.asarray(v), dtype=torch.float64) for k, v in d.items()}
    err = torch.as_tensor(errors, dtype=torch.float64)
    enc = snn.Leaky(beta=t["enc_tau"], threshold=t["enc_theta"], reset_mechanism="subtract")
    hid = snn.Synaptic(alpha=t["hid_tau_syn"], beta=t["hid_tau"], threshold=t["hid_theta"],
                       reset_mechanism="subtract")  # fmt: skip
    w_h_t = t["w_h"].transpose(1, 2)
    w_rec_t = t["w_rec"].transpose(1, 2) if recurrent else None
    w_th_t = t["w_th"].transpose(1, 2) if adaptive else None
    theta, tau_th, floor = t["hid_theta"], t["tau_th"], t["th_floor"][:, None]
    n_pop = w_h_t.shape[0]
    mem_e = torch.zeros_like(t["enc_w"])
    syn_h, mem_h = torch.zeros_like(theta), torch.zeros_like(theta)
    s_h = torch.zeros_like(theta)
    th = theta.clone()
    y = torch.zeros(n_pop, dtype=torch.float64)
    out = torch.empty(n_pop, err.shape[-1], dtype=torch.float64)
    with torch.no_grad():
        for k in range(err.shape[-1]):
            s_e, mem_e = enc(t["enc_w"] * err[0, k] + t["enc_b"], mem_e)
            s_e = s_e.double()  # snnTorch's spikes come out float32
            cur = torch.bmm(s_e[:, None], w_h_t)[:, 0]
            if w_rec_t is not None:
                cur = cur + torch.bmm(s_h[:, None], w_rec_t)[:, 0]
            if w_th_t is not None:
                th = torch.maximum((th - theta) * tau_th + theta
                                   + torch.bmm(s_e[:, None], w_th_t)[:, 0], floor)  # fmt: skip
                hid.threshold = th
            s_h, syn_h, mem_h = hid(cur, syn_h, mem_h)
            s_h = s_h.double()
            y = t["dec_tau"] * y + (s_h * t["dec_w"]).sum(-1)
            out[:, k] = y
    return out


def _has_snntorch() -> bool:
    try:
        import snntorch  # noqa: F401
    except ImportError:
        return False
    return True


def bench(
    pop: int = 50, steps: int = 1150, baseline_steps: int = 115, repeats: int = 5,
    connectivities: tuple[str, ...] = ("pair", "full"),
) -> list[dict]:  # fmt: skip
    rng = np.random.default_rng(0)
    errors = np.cumsum(rng.normal(0, 0.02, (1, steps)), axis=1)
    nets = []
    for connectivity in connectivities:
        for hidden in HIDDEN_TYPES:
            spec = NetSpec.for_net("pd", hidden, connectivity)
            nets.append((f"{hidden}/{connectivity}", spec, spec.random(rng, pop)))
    # numba first, for every net, before torch has run anything: torch's OpenMP threads
    # keep spinning on both cores for a while after each of its parallel operations, and a
    # numba call timed right after the torch baselines measured 17 M/s for LIF/pair on the
    # quiet machine where the same call alone measures 32 M/s.
    fast = {name: pop * steps / _median_time(
        lambda s=spec, v=values: simulate(s, v, errors, backend="numba"), repeats)
        for name, spec, values in nets}  # fmt: skip
    fast32 = {name: pop * steps / _median_time(
        lambda s=spec, v=values: simulate(s, v, errors, backend="numba", dtype=np.float32),
        repeats) for name, spec, values in nets}  # fmt: skip
    rows = []
    for name, spec, values in nets:
        row = {"net": name, "genes": spec.size, "numba": fast[name], "numba32": fast32[name]}
        # float32's exactness on the same nets: hidden spikes that differ from float64
        a = simulate(spec, values, errors, backend="numba", record=True).hid_spikes
        b = simulate(spec, values, errors, backend="numba", record=True,
                     dtype=np.float32).hid_spikes  # fmt: skip
        row["flips32"] = float(np.mean(a != b))
        t = _median_time(lambda s=spec, v=values: simulate(s, v, errors, backend="torch"), repeats)
        row["torch"] = pop * steps / t
        d = dense(spec, spec.unflatten(values))
        short = errors[:, :baseline_steps]
        t = _median_time(
            lambda d=d, s=spec, e=short: torch_backend.simulate(
                d, s.recurrent, s.adaptive, e, naive=True
            ),
            max(1, repeats // 2),
        )
        row["baseline"] = pop * baseline_steps / t
        row["snntorch"] = float("nan")
        if _has_snntorch():
            t = _median_time(
                lambda d=d, s=spec, e=short: snntorch_population(
                    d, s.recurrent, s.adaptive, e
                ),
                max(1, repeats // 2),
            )
            row["snntorch"] = pop * baseline_steps / t
        rows.append(row)
    return rows


def report(rows: list[dict], pop: int, steps: int) -> str:
    lines = [
        f"Population simulator, P = {pop}, B = 1, T = {steps}, float64; "
        "million individual-steps/s (median)",
        f"{'net':<14}{'genes':>7}{'numba':>9}{'torch':>9}{'baseline':>10}{'snntorch':>10}"
        f"{'numba/base':>12}{'numba/snnT':>12}{'numba f32':>11}{'f32 flips':>11}",
    ]
    for r in rows:
        lines.append(
            f"{r['net']:<14}{r['genes']:>7}{r['numba'] / 1e6:>9.2f}{r['torch'] / 1e6:>9.2f}"
            f"{r['baseline'] / 1e6:>10.3f}{r['snntorch'] / 1e6:>10.3f}"
            f"{r['numba'] / r['baseline']:>11.0f}x{r['numba'] / r['snntorch']:>11.0f}x"
            f"{r['numba32'] / 1e6:>11.2f}{100 * r['flips32']:>10.3f}%"
        )
    lines.append("baseline: torch, one individual at a time (per-individual loop);")
    lines.append("snntorch: the population batched through snnTorch Leaky/Synaptic and bmm.")
    lines.append("numba f32: the same in float32 (subnormals flushed); f32 flips: hidden"
                 " neuron-steps whose spike differs from float64, same nets and inputs.")
    return "\n".join(lines)
