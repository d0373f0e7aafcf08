r"""One spiking network advanced one control tick at a time: the numpy reference.

This is the onboard path (numpy only) and the ground truth the population simulators
are tested against. Per neuron, paper eqs. (1)-(3), current-based LIF with soft reset:

.. math::

    i_t &= \tau^{syn} i_{t-1} + \textstyle\sum_j W_{ij} s_j(t) \\
    v_t &= \tau^{mem} v_{t-1} + i_t - s_{t-1}\,\vartheta_{t-1} \\
    s_t &= H(v_t - \vartheta_t)

Layers, for an error input e (m):

* encoding: :math:`i = W^e e + b` (:math:`\tau^{syn}=0`), pairs share b and flip W^e;
* hidden: :math:`i_t = \tau^{syn} i_{t-1} + W^h s^{enc}_t + W^r s^{hid}_{t-1}`; the
  recurrent input is the previous tick's hidden spikes (causality). IWTA threshold:
  :math:`\vartheta_t = \vartheta + \tau^{th}(\vartheta_{t-1} - \vartheta) + W^{th}
  s^{enc}_t`, clamped below at the spec's ``theta_floor`` (0.05, see
  :data:`~blimp_snn_core.spec.THETA_FLOOR`), i.e. each incoming spike moves the threshold
  by :math:`W^{th}` and it decays back to its base. The soft reset subtracts the threshold
  that was crossed (:math:`\vartheta_{t-1}`).
* decoder: one leaky integrator, :math:`y_t = \tau^{dec} y_{t-1} + W^d \cdot s^{hid}_t`,
  the output (volts).

Conventions: H(0) = 0 (a spike needs v strictly above threshold, as in snnTorch); all
states start at zero and the adaptive thresholds at their base value.

Example::

    net = SNN(spec, spec.unflatten(x))
    net.reset()
    u = net.step(0.25)
"""

from __future__ import annotations

import numpy as np

from blimp_snn_core.spec import NetSpec, dense


class SNN:
    """A single encoding-hidden-decoding spiking network (float64, allocation-free step)."""

    def __init__(self, spec: NetSpec, params: dict[str, np.ndarray]) -> None:
        self.spec = spec
        d = dense(spec, params)
        c = np.ascontiguousarray
        self.enc_w, self.enc_b = c(d["enc_w"]), c(d["enc_b"])
        self.enc_tau, self.enc_theta = c(d["enc_tau"]), c(d["enc_theta"])
        self.w_h = c(d["w_h"])
        self.hid_tau_syn, self.hid_tau = c(d["hid_tau_syn"]), c(d["hid_tau"])
        self.hid_theta = c(d["hid_theta"])
        self.w_rec = c(d["w_rec"]) if spec.recurrent else None
        self.dec_w, self.dec_tau = c(d["dec_w"]), float(d["dec_tau"])
        self.th_floor = float(d["th_floor"])
        # With W^th = 0 and every base at or above the floor, the threshold stays at its
        # base exactly (theta + tau_th (theta - theta) + 0 = theta, max(theta, floor) =
        # theta), so the update is skipped: the same spikes, 6 numpy calls a tick fewer
        # (the designed integral net, training/design.py, has W^th = 0).
        adaptive = spec.adaptive and bool(np.any(d["w_th"] != 0.0)
                                          or np.any(self.hid_theta < self.th_floor))  # fmt: skip
        self.tau_th = c(d["tau_th"]) if adaptive else None
        self.w_th = c(d["w_th"]) if adaptive else None
        ne, nh = spec.n_enc, spec.n_hid
        # State and scratch buffers, allocated once.
        self.v_enc, self.s_enc = np.zeros(ne), np.zeros(ne)
        self.i_hid, self.v_hid, self.s_hid = np.zeros(nh), np.zeros(nh), np.zeros(nh)
        self.th_hid = self.hid_theta.copy()
        self._th_new = self.hid_theta.copy()
        self._tmp_e, self._tmp_h = np.zeros(ne), np.zeros(nh)
        # Comparisons write booleans here, then copy into the float spike vectors: a
        # comparison straight into a float array would allocate a casting buffer.
        self._b_e, self._b_h = np.zeros(ne, bool), np.zeros(nh, bool)
        self.output = 0.0

    def reset(self) -> None:
        """Zero every state; thresholds back to their base."""
        for a in (self.v_enc, self.s_enc, self.i_hid, self.v_hid, self.s_hid):
            a.fill(0.0)
        self.th_hid[:] = self.hid_theta
        self.output = 0.0

    def step(self, error: float) -> float:
        """Advance one tick with input ``error`` (m); return the decoder output (V)."""
        te, th = self._tmp_e, self._tmp_h
        # Encoding layer: tau_syn = 0, so the current is the weighted input plus bias.
        np.multiply(self.s_enc, self.enc_theta, out=te)  # soft reset term, s_{t-1} theta
        self.v_enc *= self.enc_tau
        self.v_enc -= te
        np.multiply(self.enc_w, error, out=te)
        te += self.enc_b
        self.v_enc += te
        np.greater(self.v_enc, self.enc_theta, out=self._b_e)
        np.copyto(self.s_enc, self._b_e)
        # Hidden layer synaptic current: feed-forward plus (previous-tick) recurrent spikes.
        self.i_hid *= self.hid_tau_syn
        if self.w_rec is not None:
            np.dot(self.w_rec, self.s_hid, out=th)
            self.i_hid += th
        np.dot(self.w_h, self.s_enc, out=th)
        self.i_hid += th
        # Membrane: soft reset by the threshold that was crossed at t-1.
        np.multiply(self.s_hid, self.th_hid, out=th)
        self.v_hid *= self.hid_tau
        self.v_hid -= th
        self.v_hid += self.i_hid
        if self.w_th is not None:
            # IWTA: th_t = theta + tau_th (th_{t-1} - theta) + W_th s_enc(t)
            nt = self._th_new
            np.subtract(self.th_hid, self.hid_theta, out=nt)
            nt *= self.tau_th
            nt += self.hid_theta
            np.dot(self.w_th, self.s_enc, out=th)
            nt += th
            np.maximum(nt, self.th_floor, out=nt)
            self.th_hid, self._th_new = nt, self.th_hid
        np.greater(self.v_hid, self.th_hid, out=self._b_h)
        np.copyto(self.s_hid, self._b_h)
        # Decoder: leaky integrator of the weighted hidden spikes.
        self.output = self.dec_tau * self.output + float(np.dot(self.dec_w, self.s_hid))
        return self.output


class StackedSNN:
    """Several SNNs advanced together in one set of state vectors: fewer numpy calls a tick.

    Why: the onboard ``snn_full`` runs a PD net and an integral net each tick, and a numpy
    call costs about as much as the arithmetic of a 40-neuron layer (0.3 us elementwise,
    0.5 us a product), so the tick is a count of calls. Two stackings cut it:

    * across nets: one elementwise call covers every net's neurons of a layer;
    * across layers: every state's decay and soft reset depends on the previous tick
      only, so it is one multiply-subtract over one state vector
      ``Z = [v_enc | i_hid | v_hid | th_hid - theta]`` at the start of the tick:
      ``Z = TAU Z - S T`` with ``S = [s_enc | 0 | s_hid | 1]`` and
      ``T = [theta_enc | 0 | th_hid | -theta]``. That is ``tau v - s theta`` for the
      membranes, ``tau i - 0`` for the current and ``tau_th (th - theta) + theta`` for
      the threshold, the same operations on the same operands, in the same order, as
      :class:`SNN`'s separate calls (``x - 0.0 == x`` and ``x - (-y) == x + y`` exactly).

    Each net keeps its own matrix products (``np.dot`` on contiguous views of the stacked
    vectors, the very operands :class:`SNN` passes), and elementwise operations do not
    depend on what sits beside an element, so every net's outputs equal its own
    :class:`SNN`'s bit for bit (tested). A non-adaptive net inside an adaptive stack gets
    ``tau_th = 0``, ``W^th s = 0`` and no floor, which leaves its threshold at its base
    exactly. 21 numpy operations a tick for the shipped ``snn_full`` pair (26 with one call
    per layer, about 50 with one net at a time); the step allocates nothing.

    ``v_enc``, ``s_enc``, ``i_hid``, ``v_hid``, ``s_hid`` and ``th_hid`` are views of the
    stacked vectors, every net's neurons in order.
    """

    def __init__(self, nets: list[SNN]) -> None:
        if not nets:
            raise ValueError("StackedSNN needs at least one net")
        self.nets = list(nets)
        cat = np.concatenate
        self.enc_w = cat([n.enc_w for n in nets])
        self.enc_b = cat([n.enc_b for n in nets])
        self.enc_theta = cat([n.enc_theta for n in nets])
        self.hid_theta = cat([n.hid_theta for n in nets])
        self.adaptive = any(n.w_th is not None for n in nets)
        nh = [n.spec.n_hid for n in nets]
        tau_th = cat([n.tau_th if n.tau_th is not None else np.zeros(k)
                      for n, k in zip(nets, nh, strict=True)])  # fmt: skip
        self.th_floor = cat([np.full(k, n.th_floor if n.w_th is not None else -np.inf)
                             for n, k in zip(nets, nh, strict=True)])  # fmt: skip
        ne, nh_tot = self.enc_w.size, self.hid_theta.size
        # The stacked state, its decays, and the two factors of its reset term.
        segs = [ne, nh_tot, nh_tot] + ([nh_tot] if self.adaptive else [])
        cut = np.cumsum([0, *segs])
        zero = np.zeros(nh_tot)
        taus = [cat([n.enc_tau for n in nets]), cat([n.hid_tau_syn for n in nets]),
                cat([n.hid_tau for n in nets])] + ([tau_th] if self.adaptive else [])  # fmt: skip
        self._tau = cat(taus)
        self._z, self._r = np.zeros(cut[-1]), np.zeros(cut[-1])
        self._s = cat([np.zeros(ne), zero, zero] + ([np.ones(nh_tot)] if self.adaptive else []))
        self._t = cat([self.enc_theta, zero, self.hid_theta]
                      + ([-self.hid_theta] if self.adaptive else []))  # fmt: skip

        def seg(a: np.ndarray, k: int) -> np.ndarray:
            return a[cut[k] : cut[k + 1]]

        self.v_enc, self.i_hid, self.v_hid = seg(self._z, 0), seg(self._z, 1), seg(self._z, 2)
        self._dth = seg(self._z, 3) if self.adaptive else None
        self.s_enc, self.s_hid = seg(self._s, 0), seg(self._s, 2)
        self.th_hid = seg(self._t, 2)
        self._te, self._th = np.zeros(ne), np.zeros(nh_tot)
        self._err = np.zeros(())  # the input as a 0-d array: a Python float costs a ufunc 0.1 us
        self._th_in = np.zeros(nh_tot)  # stays 0 where a net is not adaptive
        self._b_e, self._b_h = np.zeros(ne, bool), np.zeros(nh_tot, bool)
        # Per-net views (made once: a slice per tick would allocate), and each matrix's
        # bound ``dot`` (the same product as ``np.dot``, without its dispatch: 0.1 us less).
        self._ff, self._rec, self._thw, self._dec = [], [], [], []
        e0 = h0 = 0
        for n in nets:
            e = slice(e0, e0 + n.spec.n_enc)
            h = slice(h0, h0 + n.spec.n_hid)
            s_e, s_h, tmp, i_h = self.s_enc[e], self.s_hid[h], self._th[h], self.i_hid[h]
            self._ff.append((n.w_h.dot, s_e, tmp))
            if n.w_rec is not None:
                self._rec.append((n.w_rec.dot, s_h, tmp, i_h))
            if n.w_th is not None:
                self._thw.append((n.w_th.dot, s_e, self._th_in[h]))
            self._dec.append((n.dec_w.dot, s_h, n.dec_tau))
            e0, h0 = e.stop, h.stop
        self.outputs = [0.0] * len(nets)
        self._ops = (
            self._z, self._r, self._s, self._t, self._tau, self.enc_w, self.enc_b,
            self.v_enc, self.enc_theta, self._te, self._b_e, self.s_enc, self.i_hid,
            self._th, self.v_hid, self._dth, self.th_hid, self.hid_theta, self._th_in,
            self.th_floor, self._b_h, self.s_hid, self._rec, self._ff, self._thw, self._dec,
            self.outputs, self._err,
        )  # fmt: skip

    def reset(self) -> None:
        """Zero every state; thresholds back to their base."""
        for a in (self._z, self.s_enc, self.s_hid):
            a.fill(0.0)
        self._b_e.fill(False)
        self._b_h.fill(False)
        self.th_hid[:] = self.hid_theta
        for k in range(len(self.outputs)):
            self.outputs[k] = 0.0

    def step(self, error: float) -> float:
        """Advance every net one tick; ``outputs`` holds each net's output, returns their sum.

        The sum is ``(0.0 + y_0) + y_1 + ...``, as :class:`~blimp_snn_core.controllers.
        SumController` adds its parts.
        """
        (z, r, s, t, tau, enc_w, enc_b, v_e, enc_theta, te, b_e, s_e, i_h, th, v_h, dth,
         th_hid, hid_theta, th_in, th_floor, b_h, s_h, rec, ff, thw, dec,
         outs, err) = self._ops  # fmt: skip
        mul = np.multiply  # (positional out: a keyword costs each call ~15 ns)
        # Decay and soft reset of every state at once (previous tick's spikes/thresholds).
        if dth is not None:
            np.subtract(th_hid, hid_theta, dth)
        mul(s, t, r)
        z *= tau
        z -= r
        # Encoding: v = (tau v - s theta) + (w e + b).
        err[()] = error
        mul(enc_w, err, te)
        te += enc_b
        v_e += te
        np.greater(v_e, enc_theta, b_e)
        s_e[...] = b_e
        # Hidden current: (tau i + each net's recurrent product) + feed-forward product.
        for dot, sv, out, cur in rec:
            dot(sv, out)
            cur += out
        for dot, sv, out in ff:
            dot(sv, out)
        i_h += th
        # Membrane: (tau v - s th_{t-1}) + i.
        v_h += i_h
        if dth is not None:  # th = max((tau_th (th - theta) + theta) + W_th s, floor)
            for dot, sv, out in thw:
                dot(sv, out)
            dth += th_in
            np.maximum(dth, th_floor, out=th_hid)
        np.greater(v_h, th_hid, b_h)
        s_h[...] = b_h
        total, k, n = 0.0, 0, len(outs)
        while k < n:  # (no enumerate: its objects would be the step's only allocations)
            dot, sv, tau_d = dec[k]
            y = tau_d * outs[k] + float(dot(sv))
            outs[k] = y
            total += y
            k += 1
        return total
