"""Current allocation: from a law's input to the four coil currents, and back.

Forward (Sec. 3.1, 3.2): v -> forces by the pseudo-inverse V = B^+ P (11) (or its weighted form, a weight per
magnet for each law that commands v, on v's deviation from the hover: ``AllocatorConfig.w_mbc``, ``w_mfc_v``);
F~ -> forces by F_d,k = F~_k and the F_d4 rule (18); u and i likewise with (18)
applied to u and i. Forces -> currents by the inverse of (2),
i_j = d_j(h_j) sqrt(F_j) (12); u -> currents by i_j = sqrt(u_j) h_j (Sec. 3.2.3).
Limits of the test bed (Sec. 4): gaps clamped to 0.8-5.5 mm before use,
currents to 0-8 A, negative forces (or u, i) to 0. Every limit on a current is
reported (``saturated``); the clamped gaps are returned with the currents.

Backward: from the currents actually commanded (after the limits) the
allocator reconstructs what each input choice v, F~, u, i would have been, so
that the estimators of all five laws run on the applied inputs and any law can
take over without a bump.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from maglev_common.jit import kernel
from maglev_common.model import ControllerModel, magnet_current, magnet_force

from .laws import LAWS  # the law codes (a command names the law that made it)
from .layout import INPUT_KINDS  # the four input choices of Sec. 3, in the order of every array below


@kernel
def applied_inputs(currents, h_c, Minp, d0, d1, out):
    """The inputs v, F~, u, i that given currents realise at given gaps (the backward allocation).

    v = P^-1 B F (5) with F by (2); F~ = F_1..3; u = (i / h)^2 (Sec. 3.2.3); i itself.

    Parameters
    ----------
    currents : ndarray, shape (4,)
        Coil currents of magnets 1..4, A.
    h_c : ndarray, shape (4,)
        Air gaps, m (the clamped gaps the allocation used).
    Minp : ndarray, shape (3, 4)
        P^-1 B of (5), 1/kg.
    d0, d1 : ndarray, shape (4,)
        The identified force law (2), A/sqrt(N) and A/(sqrt(N) m).
    out : ndarray, shape (4, 3)
        Filled with the rows v (m/s^2), F~ (N), u (A^2/m^2), i (A) of channels 1..3, in the order of
        INPUT_KINDS.
    """
    F0, F1, F2, F3 = (magnet_force(currents[0], h_c[0], d0[0], d1[0]), magnet_force(currents[1], h_c[1], d0[1], d1[1]),
                      magnet_force(currents[2], h_c[2], d0[2], d1[2]), magnet_force(currents[3], h_c[3], d0[3], d1[3]))
    for k in range(3):
        out[0, k] = Minp[k, 0] * F0 + Minp[k, 1] * F1 + Minp[k, 2] * F2 + Minp[k, 3] * F3
    out[1, 0], out[1, 1], out[1, 2] = F0, F1, F2
    for k in range(3):
        out[2, k] = (currents[k] / h_c[k]) ** 2
        out[3, k] = currents[k]


@kernel
def allocate(kind, values, h, V, a, Minp, d0, d1, limits, currents, saturated, h_c, applied):
    """The allocation stage's arithmetic: a law's input (3,) of input choice ``kind`` -> currents (4,).

    Parameters
    ----------
    kind : int
        Index in INPUT_KINDS: v (11) and (12); F~ (18) and (12); u (18) and i = sqrt(u) h; i (18).
    values : ndarray, shape (3,)
        The law's input for channels 1..3, in the units of its kind (m/s^2, N, A^2/m^2, A).
    h : ndarray, shape (4,)
        Measured gaps, m; non-finite ones count as h_max, all are clamped to [h_min, h_max].
    V, a, Minp : ndarray
        The allocation (11) of v, (4, 4): F = V[:, :3] v + V[:, 3] (B^+ P in kg and no offset; with weights per
        magnet, :class:`Allocator`, their V and the offset in N that keeps the hover's share B^+ P's); the
        weights a_k (3,) of (18); P^-1 B (3, 4) of (5), 1/kg.
    d0, d1 : ndarray, shape (4,)
        The identified force law (2), A/sqrt(N) and A/(sqrt(N) m).
    limits : ndarray, shape (3,)
        h_min, h_max (m), i_max (A).
    currents, saturated, h_c, applied : ndarray
        Filled with the commanded currents (4, A, after the limits), 1.0 where a limit changed the
        command (a negative force or input, a non-finite current, or one above i_max; the gap
        clamp is not flagged), the gaps used (4, m), and the applied inputs (4, 3)
        (:func:`applied_inputs`).
    """
    h_min, h_max, i_max = limits[0], limits[1], limits[2]
    for j in range(4):
        x = h[j] if np.isfinite(h[j]) else h_max
        h_c[j] = min(max(x, h_min), h_max)
        if kind == 0:  # (11)
            raw = V[j, 0] * values[0] + V[j, 1] * values[1] + V[j, 2] * values[2] + V[j, 3]
        else:  # (18): x_4 = sum_k a_k x_k
            raw = values[j] if j < 3 else a[0] * values[0] + a[1] * values[1] + a[2] * values[2]
        if kind <= 1:
            i_des = magnet_current(raw, h_c[j], d0[j], d1[j])  # (12)
        elif kind == 2:
            i_des = np.sqrt(max(raw, 0.0)) * h_c[j]  # i = sqrt(u) h, Sec. 3.2.3
        else:
            i_des = max(raw, 0.0)
        finite = np.isfinite(i_des)
        currents[j] = min(max(i_des if finite else 0.0, 0.0), i_max)
        saturated[j] = 1.0 if (raw < 0 or not finite or i_des > i_max) else 0.0
    applied_inputs(currents, h_c, Minp, d0, d1, applied)


@kernel
def allocate_block(kind, values, h, V, a, Minp, d0, d1, limits, currents, saturated, h_c, applied):
    """:func:`allocate` for each input of a command: rows of inputs (R, 3) -> rows of currents (R, 4).

    R = 1 is the command of one input held over the block; R = M per-sample commands (option 2b of issue 22),
    allocated at the same measured gaps.

    Parameters
    ----------
    kind, h, V, a, Minp, d0, d1, limits
        As :func:`allocate`.
    values : ndarray, shape (R, 3)
        The law's inputs, one row per sample (oldest first).
    currents, saturated : ndarray, shape (R, 4)
        Filled per row as by :func:`allocate`.
    h_c : ndarray, shape (4,)
        Filled with the gaps used, m.
    applied : ndarray, shape (R, 4, 3)
        Filled with each row's applied inputs.
    """
    for r in range(values.shape[0]):
        allocate(kind, values[r], h, V, a, Minp, d0, d1, limits, currents[r], saturated[r], h_c, applied[r])


@dataclass(frozen=True)
class AllocatorConfig:
    """Limits and the over-actuation rule; SI units.

    Parameters
    ----------
    h_min, h_max : float
        Range the air gaps are clamped to before allocation, m (Sec. 4: 0.8-5.5 mm).
    i_max : float
        Largest coil current, A (Sec. 4: 8 A).
    a : tuple of 3 float
        Weights a_k of the F_d4 rule (18), a_k >= 0, sum 1; default (0, 0.5, 0.5): F_d4 =
        (F_2 + F_3) / 2 (Sec. 4.1).
    w_mbc, w_mfc_v : tuple of 4 float
        Weights w_j of the magnets in the allocation (11) of the input v when the MBC, or MFC-v, commands it:
        the hover's v_0 = -g (1, 1, 1) is shared as B^+ P shares it, its deviation v - v_0 by V_w = W B^T
        (B W B^T)^-1 P (``PlateModel.weighted_V``), so a magnet with a smaller weight takes a smaller share of
        every correction while the plate's weight (and a switch between laws) stays as the paper's; all equal
        (the default): V = B^+ P, the paper's. The command names its law (``law``), so each law that commands v
        gets its own weights.

    Raises
    ------
    ValueError
        If the weights or the limits are not valid.
    """

    h_min: float = 0.8e-3  #: smallest air gap used for allocation, m
    h_max: float = 5.5e-3  #: largest air gap used for allocation, m
    i_max: float = 8.0  #: largest coil current, A
    a: tuple = (0.0, 0.5, 0.5)  #: weights a_k of the F_d4 rule (18), sum 1, a_k >= 0
    w_mbc: tuple = (1.0, 1.0, 1.0, 1.0)  #: weights w_j of the magnets in (11) for the MBC; all equal: B^+ P
    w_mfc_v: tuple = (1.0, 1.0, 1.0, 1.0)  #: the same for MFC-v

    def __post_init__(self):
        a = np.asarray(self.a, dtype=float)
        if a.shape != (3,) or np.any(a < 0) or not np.isclose(a.sum(), 1.0):
            raise ValueError(f"allocator: a must be 3 non-negative weights summing to 1, got {self.a}")
        for name in ("w_mbc", "w_mfc_v"):
            w = np.asarray(getattr(self, name), dtype=float)
            if w.shape != (4,) or not np.all(np.isfinite(w)) or np.any(w <= 0):
                raise ValueError(f"allocator: {name} must be 4 positive finite weights, got {getattr(self, name)}")
        if not (0 < self.h_min < self.h_max):
            raise ValueError("allocator: need 0 < h_min < h_max")
        if not self.i_max > 0:
            raise ValueError("allocator: i_max must be positive")

    def weights(self, law: str) -> tuple:
        """The magnets' weights in (11) when `law` commands v.

        Parameters
        ----------
        law : str
            A law's name (laws.LAWS).

        Returns
        -------
        tuple of 4 float
            ``w_<law>``; all 1 for a law without weights of its own.
        """
        return getattr(self, f"w_{law}", (1.0, 1.0, 1.0, 1.0))


@dataclass
class Allocation:
    """One allocation result.

    Parameters
    ----------
    currents : ndarray, shape (4,)
        Commanded currents i_1..i_4 after the limits, A.
    saturated : ndarray of bool, shape (4,)
        True where a limit changed the command.
    h : ndarray, shape (4,)
        Gaps used (after clamping), m.
    applied : ndarray, shape (4, 3)
        Applied inputs, rows in INPUT_KINDS order (:func:`applied_inputs`).
    currents_samples : ndarray, shape (M, 4), or None
        Per-sample commands (option 2b): the currents of each sample of the coming block, A (`currents` is the
        last row, `saturated` any row's, `applied` the last row's); None for one command held over the block.
    applied_samples : ndarray, shape (M, 4, 3), or None
        Per-sample commands: each sample's applied inputs; None otherwise.
    """

    currents: np.ndarray  #: commanded currents i_1..i_4 after limits, A
    saturated: np.ndarray  #: per magnet: True where a limit changed the command
    h: np.ndarray  #: gaps used (after clamping), m
    applied: np.ndarray = field(default=None)  #: (4, 3) applied inputs, rows in INPUT_KINDS order
    currents_samples: np.ndarray | None = None  #: (M, 4) per-sample commands' currents, A; None: held
    applied_samples: np.ndarray | None = None  #: (M, 4, 3) per-sample commands' applied inputs; None: held


class AllocatorState(NamedTuple):
    """The allocation stage's state (:meth:`Allocator.checkpoint`): none, (11), (12), (18) are static maps."""


class Allocator:
    """The allocation stage: law input + gaps -> currents (+ the applied inputs); kernel :func:`allocate`.

    Parameters
    ----------
    model : ControllerModel, optional
        The controllers' model (V, P^-1 B, the force law); default ``ControllerModel()``.
    config : AllocatorConfig, optional
        Limits, the F_d4 rule and the weights of (11); default ``AllocatorConfig()``.
    """

    def __init__(self, model: ControllerModel | None = None, config: AllocatorConfig | None = None):
        self.model = model or ControllerModel()
        self.config = config or AllocatorConfig()
        plate = self.model.plate
        self.V = plate.V  #: the paper's B^+ P of (11), kg
        v0 = np.full(3, -plate.g)  # the hover's v in (5)

        def law_V(w):  # F = V_w v + (B^+ P - V_w) v_0: the hover shared as B^+ P shares it, v - v_0 by V_w
            V_w = plate.weighted_V(w)
            return np.column_stack([V_w, (self.V - V_w) @ v0])
        #: (11) per law code (laws.LAW_CODES: each law, then the landing's, B^+ P), (L + 1, 4, 4): the columns of
        #: V (kg) and the offset (N) of :func:`allocate`
        self.V_law = np.ascontiguousarray(np.stack([law_V(self.config.weights(law)) for law in LAWS]
                                                   + [law_V((1.0, 1.0, 1.0, 1.0))]))
        self.Minp = np.ascontiguousarray(self.model.plate.input_matrix)  # P^-1 B of (5)
        self.d0, self.d1 = (np.array(x, dtype=float) for x in (self.model.magnets.d0, self.model.magnets.d1))

    def checkpoint(self) -> AllocatorState:
        """The stage's state as one record: empty, the allocation keeps nothing from step to step.

        Returns
        -------
        AllocatorState
        """
        return AllocatorState()

    def restore(self, record: AllocatorState) -> None:
        """Return to a :meth:`checkpoint` (nothing to do).

        Parameters
        ----------
        record : AllocatorState
        """

    def kernel_args(self, law: int = -1) -> tuple:
        """The constants :func:`allocate` takes after (kind, values, h) for a command of law code `law`.

        Parameters
        ----------
        law : int
            The law's code (laws.LAW_CODES; -1 or the landing's: B^+ P).

        Returns
        -------
        tuple
            ``(V, a, Minp, d0, d1, limits)``.
        """
        return (self.V_law[law], *self.loop_args()[1:])

    def loop_args(self) -> tuple:
        """The constants of the compiled loop, which takes V by each step's law code.

        Returns
        -------
        tuple
            ``(V_law, a, Minp, d0, d1, limits)``, V_law of shape (L + 1, 4, 4): row c for law code c.
        """
        cfg = self.config
        return (self.V_law, np.array(cfg.a, dtype=float), self.Minp, self.d0, self.d1,
                np.array([cfg.h_min, cfg.h_max, cfg.i_max]))

    def step(self, kind: str, values, h, law: int = -1) -> Allocation:
        """Allocate a law's input (kernel :func:`allocate`).

        Parameters
        ----------
        kind : str
            Input choice, one of INPUT_KINDS.
        values : array_like, shape (3,) or (M, 3)
            The input for channels 1..3, in the units of `kind`; or per-sample commands (option 2b), one row
            per sample of the coming block (kernel :func:`allocate_block`, all at the gaps `h`).
        h : array_like, shape (4,)
            Measured air gaps, m.
        law : int
            The code of the law that commanded it (laws.LAW_CODES; the command's ``law``), which picks the
            weights of (11) for v; -1: B^+ P.

        Returns
        -------
        Allocation
            With per-sample commands, also each sample's currents and applied inputs.

        Raises
        ------
        ValueError
            For an unknown input kind or values of another shape.
        """
        if kind not in INPUT_KINDS:
            raise ValueError(f"allocator: unknown input kind {kind!r}; expected one of {INPUT_KINDS}")
        values = np.ascontiguousarray(values, dtype=float)
        if values.ndim == 2 and values.shape[0] >= 1 and values.shape[1] == 3:
            R = values.shape[0]
            currents, saturated, h_c, applied = np.empty((R, 4)), np.empty((R, 4)), np.empty(4), np.empty((R, 4, 3))
            allocate_block(INPUT_KINDS.index(kind), values, np.ascontiguousarray(h, dtype=float),
                           *self.kernel_args(law), currents, saturated, h_c, applied)
            return Allocation(currents=currents[-1].copy(), saturated=(saturated > 0.5).any(axis=0), h=h_c,
                              applied=applied[-1].copy(), currents_samples=currents, applied_samples=applied)
        if values.shape != (3,):
            raise ValueError(f"allocator: an input of shape {values.shape}, expected (3,) or (M, 3)")
        currents, saturated, h_c, applied = np.empty(4), np.empty(4), np.empty(4), np.empty((4, 3))
        allocate(INPUT_KINDS.index(kind), np.ascontiguousarray(values, dtype=float),
                 np.ascontiguousarray(h, dtype=float), *self.kernel_args(law), currents, saturated, h_c, applied)
        return Allocation(currents=currents, saturated=saturated > 0.5, h=h_c, applied=applied)

    def warm(self) -> None:
        """Load (or compile) the kernels of :meth:`step` (see SensorConditioning.warm); the stage is unchanged."""
        for kind in INPUT_KINDS:
            self.step(kind, np.zeros(3), np.full(4, self.config.h_max))
        self.step(INPUT_KINDS[0], np.zeros((2, 3)), np.full(4, self.config.h_max))  # per-sample commands

    def applied_inputs(self, currents, h_c) -> np.ndarray:
        """The inputs v, F~, u, i that the currents realise at the gaps (:func:`applied_inputs`).

        Parameters
        ----------
        currents : array_like, shape (4,)
            Coil currents, A.
        h_c : array_like, shape (4,)
            Air gaps, m.

        Returns
        -------
        ndarray, shape (4, 3)
            Rows v, F~, u, i of channels 1..3.
        """
        out = np.empty((4, 3))
        applied_inputs(np.ascontiguousarray(currents, dtype=float), np.ascontiguousarray(h_c, dtype=float),
                       self.Minp, self.d0, self.d1, out)
        return out
