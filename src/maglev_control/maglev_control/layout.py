"""Layouts the stages share: the input choices and the estimates vector, by name.

The estimation stage fills one vector of estimates per control step and the laws read it
(``estimation`` writes, ``laws`` reads, both import this module); the kernels of both take it
as one float64 array of :data:`EST_SIZE` entries, in the order of :data:`EST_FIELDS`:

===========  ======  ================================================  ==========
field        offset  content                                           unit
===========  ======  ================================================  ==========
mfc_y        0       differentiator y_hat, Sec. 3.3.1                  m
mfc_yd       3       differentiator y'_hat                             m/s
mfc_ydd      6       sum_j w_2[j] y[k-1-j], the y-part of (24b)        m/s^2
g_s          9       sum_j w_0[j] s[k-1-j] per input kind (4 x 3)      the input's
mbc_y        21      observer (10) y_hat after its low-pass            m
mbc_yd       24      observer y'_hat after its low-pass                m/s
mbc_eta      27      observer eta_hat after its low-pass               m/s^2
===========  ======  ================================================  ==========

Each field holds channels 1..3; ``g_s`` holds them per input kind, row by row in the order of
:data:`INPUT_KINDS` (channel c of kind k at ``G_S + 3 * k + c``).

Kernels read these names as compile-time constants, so the kernel cache must see this file:
maglev_common.jit keys each kernel's cache by the modules its module imports, this one among them.

May import: nothing (the standard library only); every stage module may import it.
"""
from __future__ import annotations

#: The four input choices of Sec. 3 (v (11), F~ (16), u (19), i (20)), in the fixed order of every array that
#: holds one row per input kind (allocation, the estimators' history, ``g_s``).
INPUT_KINDS = ("v", "F", "u", "i")
N_KINDS = len(INPUT_KINDS)
KIND_V, KIND_F, KIND_U, KIND_I = range(N_KINDS)  #: indices in INPUT_KINDS
CHANNELS = 3  #: decoupled channels y_1..y_3 of every field

#: Layout of the estimates vector (the fields of estimation.Estimates, in this order): (name, length).
EST_FIELDS = (("mfc_y", CHANNELS), ("mfc_yd", CHANNELS), ("mfc_ydd", CHANNELS), ("g_s", N_KINDS * CHANNELS),
              ("mbc_y", CHANNELS), ("mbc_yd", CHANNELS), ("mbc_eta", CHANNELS))
EST_SIZE = sum(n for _, n in EST_FIELDS)  #: length of the estimates vector
#: Offset of each field in the estimates vector, by name.
EST_OFFSET = {name: sum(n for _, n in EST_FIELDS[:i]) for i, (name, _) in enumerate(EST_FIELDS)}
MFC_Y = EST_OFFSET["mfc_y"]  #: offset of the differentiator's y_hat
MFC_YD = EST_OFFSET["mfc_yd"]  #: offset of the differentiator's y'_hat
MFC_YDD = EST_OFFSET["mfc_ydd"]  #: offset of sum_j w_2[j] y[k-1-j]
G_S = EST_OFFSET["g_s"]  #: offset of sum_j w_0[j] s[k-1-j], kind by kind
MBC_Y = EST_OFFSET["mbc_y"]  #: offset of the observer's y_hat
MBC_YD = EST_OFFSET["mbc_yd"]  #: offset of the observer's y'_hat
MBC_ETA = EST_OFFSET["mbc_eta"]  #: offset of the observer's eta_hat
MFC_SUMS = G_S + N_KINDS * CHANNELS  #: end of the differentiator sums (the MBC chain's outputs follow)
