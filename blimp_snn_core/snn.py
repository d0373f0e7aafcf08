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
        self.tau_th = c(d["tau_th"]) if spec.adaptive else None
        self.w_th = c(d["w_th"]) if spec.adaptive else None
        self.dec_w, self.dec_tau = c(d["dec_w"]), float(d["dec_tau"])
        self.th_floor = float(d["th_floor"])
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
