"""Which differentiator designs the paper's real-time hardware could evaluate in one sample period (Fig. 6).

The paper gives one figure (Sec. 4.2): the MFC law (14) with N = 0, alpha = beta = 4 and omega_c = 840 rad/s,
i.e. a direct FIR of n_s = 261 taps, took 49.7 % of the 31.25 us controller cycle, "the reason for this is
the evaluation of several discrete convolutions". We scale that figure with the work of the convolutions:

* **direct FIR** (the paper's implementation): R = 4 sums (y_hat, y'_hat, the y'' sum and the input sum of
  (24b)) over a window of W = n_s + 1 samples, i.e. R W multiply-accumulates (MACs) per sample and channel;
* **recursive evaluation** (:mod:`maglev_control.recursive_fir`, "the more efficient implementation" the
  paper leaves as future work): the MACs per sample of that engine at one estimate per sample (M = 1), from
  the same products its cost model counts (:func:`maglev_control.recursive_fir.modelled_cost_us`) without
  the Python call overheads: the estimate between anchors, the shift and the anchor table once per K
  samples, and the exact re-synchronisation once per S samples -- O(alpha + beta), whatever n_s.

The time on the paper's hardware is then ``t = f T_s + (0.497 - f) T_s * MACs / MACs_direct(n_s = 261)``,
where f is a fixed share that does not scale with the window. The default is f = 0 (the whole 49.7 % is
convolution): a direct FIR exceeds T_s for ``W > 262 / 0.497``, i.e. n_s >= 527. As a sensitivity,
f = 0.116 (the MBC's whole share, as an upper bound of the work outside the convolutions) moves the
limit to n_s >= 607. A design is *realisable* when t <= T_s.
"""
from __future__ import annotations

from dataclasses import dataclass

from maglev_control import recursive_fir
from maglev_control.estimation import EstimatorConfig

T_S = 31.25e-6  #: the paper's sample period, s (32 kHz)
MFC_SHARE = 0.497  #: share of the cycle the MFC law (14) took with the direct FIR of n_s = 261 (Sec. 4.2)
MBC_SHARE = 0.116  #: the MBC's share (Sec. 4.2); the sensitivity bound of the fixed part
PAPER_N_S = 261  #: the paper's window (alpha = beta = 4, N = 0, omega_c = 840 rad/s, 32 kHz)
SUMS = 4  #: FIR sums per channel and sample of law (14): y_hat, y'_hat, y'' sum, input sum (24b)


def direct_macs(n_s: int) -> float:
    """MACs per sample and channel of the direct FIR over a window of n_s + 1 samples."""
    return float(SUMS * (n_s + 1))


def recursive_macs(diff) -> float | None:
    """MACs per sample and channel of recursive_fir's engine for a DiscreteDifferentiator at M = 1 (None when
    its weights are not polynomials, i.e. non-integer alpha or beta: no recursion, only the direct FIR)."""
    structure = recursive_fir.kernel_structure(diff, shift=1)
    if structure is None:
        return None
    W = diff.L + 1
    shape = recursive_fir.engine_shape(W, *structure)
    nz, K, S, e1, R = shape["nz"], shape["K"], shape["S"], shape["e1"], SUMS
    n_state = nz + 1 + R
    advance = n_state * (nz + 1) + n_state * K + n_state * (K + e1)
    resync = (nz + 1 + R) * W
    between = 1 % K != 0
    table = (K * R * (nz + 1) + K * R * (K + e1)) if between else 0.0
    estimate = R * K / 2 if between else 0.0
    return float(estimate + (advance + table) / K + resync / S)


def modelled_share(macs: float, fixed: float = 0.0) -> float:
    """Share of T_s on the paper's hardware for `macs` per sample and channel (fixed: the share that does not
    scale with the window, 0 by default)."""
    return fixed + (MFC_SHARE - fixed) * macs / direct_macs(PAPER_N_S)


@dataclass(frozen=True)
class Realisability:
    """One design on the paper's hardware (shares of the 31.25 us cycle)."""

    n_s: int
    direct_share: float
    recursive_share: float | None

    @property
    def direct_ok(self) -> bool:
        return self.direct_share <= 1.0

    @property
    def recursive_ok(self) -> bool:
        return self.recursive_share is not None and self.recursive_share <= 1.0


def assess(alpha: float, beta: float, wc: float, N: int = 0, fs: float = 32000.0, method: str = "midpoint",
           T: float = 0.0, fixed: float = 0.0) -> Realisability:
    """The modelled shares of one differentiator design (raises ValueError for an impossible design)."""
    diff = EstimatorConfig(alpha=float(alpha), beta=float(beta), N=int(N), wc=float(wc), T=float(T),
                           method=method).differentiator(float(fs))
    rec = recursive_macs(diff)
    return Realisability(int(diff.n_samples), modelled_share(direct_macs(diff.n_samples), fixed),
                         None if rec is None else modelled_share(rec, fixed))


def direct_limit(fixed: float = 0.0) -> int:
    """The smallest n_s whose direct FIR exceeds T_s (527 for fixed = 0, 607 for fixed = 0.116)."""
    n = 1
    while modelled_share(direct_macs(n), fixed) <= 1.0:
        n += 1
    return n
