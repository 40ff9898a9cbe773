"""The closed loop linearised about its hover: the operating point, the one-step map F and its Jacobian.

The state x is the continuous part of ``ClosedLoop.checkpoint()`` (:func:`maglev_common.state.flatten`): the
plate (gaps, rates, coil currents), the sensor conditioning (the notch), the estimator (its window of
y_1..3 and the four input kinds per channel, the observer chain), and what the loop carries from one step
to the next (the commanded currents the plate receives, the applied inputs the estimator receives). One
step of F is one control step of the stages' kernels (``ClosedLoop.steps``) from ``restore(unflatten(x))``;
so F holds the plate's bending mode and current lag, the notch, the estimators, the law, the allocation,
the block hold and the transport of one block exactly as the simulator (and the lockstep graph) computes
them.

Operating point (:func:`hover`): the configuration with the plate's sensor noise and quantisation off
(``plate_sim`` ``truth.noise_std: 0``, ``truth.quant: 0``) and the frozen-reading check of the sensor stage
off (``sensor.frozen_limit: 0``: noise-free readings perturbed one at a time would count as frozen; the
check is a fault detector, not part of the loop's dynamics), lifted to 2 mm by the ``lift_off`` scenario's
reference and held there until :data:`SETTLE_S`. A loop whose own lift-off would fail (an unstable point)
still has that equilibrium: :func:`transfer` puts a loop of other controller or estimator parameters onto a
reference loop's hover (the plate, sensor and carried inputs of the hover, the estimator reset to that
steady state by its own ``reset``) and checks that it is a fixed point of its own F.

The Jacobian (:func:`jacobian`) is taken by central differences, column by column, with a step per field
scaled to the field's size (:func:`scales`), as a sparse matrix: the window is a shift register, so most
columns have a few entries. :func:`operator` gives A as a matrix-free LinearOperator (two steps of F per
product) for the dominant eigenvalues alone.
"""
from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from maglev_common.state import field_slices, flatten, unflatten
from maglev_control.trajectory import Trajectory

from .. import config as configuration
from ..errors import MaglevError
from ..offline.simulation import ClosedLoop, Log, LoopState
from ..scenarios import load as load_scenario

#: Time at which the hover is taken, s: the ``lift_off`` reference reaches 2 mm at 2 s.
SETTLE_S = 2.4
#: The hover's set-point, m.
HOVER = 2.0e-3
#: Relative step of the central differences (times each field's scale); see :func:`jacobian`.
REL_STEP = 1e-5
#: Entries of a column of the scaled Jacobian D^-1 A D below this times its largest are dropped (round-off).
DROP = 1e-13
#: The sensor stage's frozen-reading check is off in the analysis (see the module docstring).
ANALYSIS_SET = {"plate_sim": {"truth.noise_std": 0.0, "truth.quant": 0.0}, "sensor": {"frozen_limit": 0}}
#: A move of the equilibrium (scaled) above which the Jacobian is taken again at the new point.
RELINEARISE = 1e-2
#: A fixed point's residual |F(x) - x| / scale above this is no equilibrium.
MAX_RESIDUAL = 1e-4


class AnalysisError(MaglevError, ValueError):
    """A loop that cannot be linearised as asked (no hover to linearise about, a bad option)."""


@contextlib.contextmanager
def refusals():
    """Turns a stage's ValueError (a parameter it refuses) into one AnalysisError line; an AnalysisError passes."""
    try:
        yield
    except AnalysisError:
        raise
    except ValueError as exc:
        raise AnalysisError(f"the stages refused the parameters: {exc}") from None


def analysis_config(cfg: dict | None = None, law: str | None = None, block: int | None = None) -> dict:
    """A copy of a configuration with the analysis's settings (:data:`ANALYSIS_SET`), law and M applied.

    Parameters
    ----------
    cfg : dict, optional
        Parameters per node (default ``config.load()``).
    law : str, optional
        The controller's law.
    block : int, optional
        M, samples per control step, for every node.

    Returns
    -------
    dict
    """
    out = {node: dict(values) for node, values in (cfg or configuration.load()).items()}
    for node, values in ANALYSIS_SET.items():
        out.setdefault(node, {}).update(values)
    if block is not None:
        for node in out:
            out[node]["block_size"] = int(block)
    if law is not None:
        out["controller"]["law"] = law
    return out


@dataclass
class OperatingPoint:
    """A loop at its equilibrium: the loop, its checkpoint there, and how good a fixed point it is.

    Parameters
    ----------
    loop : ClosedLoop
        The loop (its stages are what F steps).
    record : LoopState
        Its checkpoint at the equilibrium.
    residual : float
        max |F(x) - x| / scale over the state (dimensionless).
    gap : float, optional
        The hover's gap (the reference's set-point), m.
    """

    loop: ClosedLoop
    record: LoopState
    residual: float
    gap: float = HOVER

    @property
    def T(self) -> float:
        """The control period M / f_s, s."""
        return self.loop.stages.M / self.loop.stages.fs

    @property
    def x(self) -> np.ndarray:
        """The state at the equilibrium (flattened)."""
        return flatten(self.record)


def _reference(gap: float = HOVER):
    """The ``lift_off`` scenario's reference, its target `gap` (m) instead of 2 mm (same start, same 2 s)."""
    sc = load_scenario("lift_off")
    if gap == HOVER:
        return sc.trajectory()
    return Trajectory.from_segments(sc.initial, [[(t0, d, gap) for t0, d, _ in seg] for seg in sc.segments])


def hover(cfg: dict, faults=(), settle_s: float = SETTLE_S, gap: float = HOVER) -> OperatingPoint:
    """The loop of `cfg` lifted to `gap` (default 2 mm) and held there: its own simulated hover.

    Parameters
    ----------
    cfg : dict
        Parameters per node (:func:`analysis_config` applied).
    faults : sequence of maglev_plant_sim.faults.Fault, optional
        Faults added to the plate's schedule (an additive fault: a new operating point).
    settle_s : float, optional
        When the hover is taken, s.
    gap : float, optional
        The hover's gap, m (the ``lift_off`` reference with this target, reached at 2 s).

    Returns
    -------
    OperatingPoint

    Raises
    ------
    AnalysisError
        If the plate is not within 10 um of `gap` and steady at `settle_s` (the loop did not lift or hold).
    """
    loop = ClosedLoop(cfg)
    loop.stages.controller.set_reference(_reference(gap))
    for fault in faults:
        loop.stages.plate.faults.add(fault)
    n = int(round(settle_s * loop.stages.fs / loop.stages.M))
    with np.errstate(all="ignore"):
        loop.step()
        loop.steps(n - 1, Log(n - 1))
    y = loop.stages.plate.gaps
    if not np.all(np.isfinite(y)) or np.max(np.abs(loop.checkpoint().estimator.window[-1, :3] - gap)) > 1e-5:
        raise AnalysisError(f"the loop did not hover at {gap * 1e3:g} mm by t = {settle_s:g} s (gaps "
                            f"{np.round(y * 1e3, 3)} mm): nothing to linearise about")
    record = loop.checkpoint()
    return OperatingPoint(loop, record, fixed_point_residual(loop, record), gap)


def transfer(cfg: dict, reference: OperatingPoint, hold_steps: int | None = None, faults=()) -> OperatingPoint:
    """The loop of `cfg` put onto the hover of a reference loop with the same plate, sensor and allocator.

    The new loop takes the reference's plate, sensor and carried inputs (currents, applied) and time; its
    estimator is reset to the steady state of the hover's measurement and applied inputs (its own
    ``EstimatorStage.reset``), its controller keeps its own gains. It then runs `hold_steps` control steps
    (default: the differentiator's window and 20 ms more) so that its estimator and observer settle.

    Parameters
    ----------
    cfg : dict
        Parameters per node (other controller or estimator parameters than the reference's).
    reference : OperatingPoint
        A hover (:func:`hover`).
    hold_steps : int, optional
        Steps after the transfer.
    faults : sequence of maglev_plant_sim.faults.Fault, optional
        Added to the new loop's plate (from t = 0: active at once); the fixed point then moves to the faulty
        loop's (:func:`linearised`).

    Returns
    -------
    OperatingPoint
    """
    loop = ClosedLoop(cfg)
    loop.stages.controller.set_reference(_reference(reference.gap))
    with np.errstate(all="ignore"):
        loop.step()  # starts every stage
    rec = reference.record
    s = loop.stages
    s.plate.restore(rec.plate)
    s.sensor.restore(rec.sensor)
    for fault in faults:
        s.plate.faults.add(fault)
    loop.k, loop.currents, loop.applied = int(rec.k), rec.currents.copy(), rec.applied.copy()
    s.estimator.reset(rec.estimator.window[-1, :3], rec.applied)
    s.estimator.n = int(rec.estimator.n)
    if hold_steps is None:
        hold_steps = int(math.ceil((s.estimator.differentiator.n_samples + 0.02 * s.fs) / s.M))
    with np.errstate(all="ignore"):
        loop.steps(hold_steps, Log(hold_steps))
    record = loop.checkpoint()
    return OperatingPoint(loop, record, fixed_point_residual(loop, record), reference.gap)


def tracking_error(op: OperatingPoint) -> np.ndarray:
    """The estimated tracking error e_hat = y_hat - y_r that the loop holds at its equilibrium, m.

    A law without integral action settles where its terms balance: an MFC law where k_p e_hat cancels the
    differentiator's estimate of y'' at rest, which its discretised weights make proportional to y (a few
    percent of the gap for some designs); the equilibrium is then off the set-point by that much. It is read
    from one step of the loop at the fixed point (the step's own e_hat).

    Parameters
    ----------
    op : OperatingPoint
        At its fixed point (:func:`linearised`).

    Returns
    -------
    ndarray, shape (3,)
    """
    loop = op.loop
    loop.restore(op.record)
    log = Log(1)
    with np.errstate(all="ignore"):
        loop.steps(1, log)
    loop.restore(op.record)
    return np.asarray(log.e_hat[0], dtype=float).copy()


def scales(record: LoopState) -> np.ndarray:
    """Each state entry's scale: the largest magnitude of its field at the equilibrium (per column of the window,
    per quantity of the plate: gaps, rates, currents), so that entry / scale is of order one.

    Parameters
    ----------
    record : LoopState

    Returns
    -------
    ndarray, shape (n,)
        Positive, in the entries' units.
    """
    x = flatten(record)
    out = np.ones_like(x)
    for name, sl in field_slices(record).items():
        part = x[sl]
        if name == "plate.x":
            groups = [np.arange(0, 4), np.arange(4, 8), np.arange(8, 12)]
            floor = [1e-3, 1e-2, 1e-1]  # m, m/s, A: the rates are zero at rest
            for g, f in zip(groups, floor):
                out[sl.start + g] = max(np.max(np.abs(part[g])), f)
        elif name == "estimator.window":
            w = record.estimator.window
            col = np.maximum(np.max(np.abs(w), axis=0), 1e-3)
            out[sl] = np.broadcast_to(col, w.shape).reshape(-1)
        else:
            out[sl] = max(float(np.max(np.abs(part))) if part.size else 0.0, 1e-3)
    return out


def step_map(op: OperatingPoint):
    """F: one control step of the stages from a state vector (restore, step, checkpoint).

    Parameters
    ----------
    op : OperatingPoint

    Returns
    -------
    callable
        ``F(x) -> x_next``, both flattened records.
    """
    loop, record = op.loop, op.record
    return _step_map(loop, record)


def _step_map(loop: ClosedLoop, record: LoopState):
    # The allocator's record has no continuous part (field_slices), nor has the controller's but for the
    # command already sent of its model prediction (laws.ControllerStage.last_command): they are restored
    # once here, and each call restores the stages that hold the state (plate, sensor, estimator, the
    # controller's command) and what the loop carries; a step at the hover changes nothing of the
    # controller's discrete state.
    loop.restore(record)
    s = loop.stages

    def F(x):
        rec = unflatten(record, x)
        s.plate.restore(rec.plate)
        s.sensor.restore(rec.sensor)
        s.estimator.restore(rec.estimator)
        s.controller.last_command[:] = rec.controller.last
        loop.k, loop.currents, loop.applied = int(rec.k), rec.currents.copy(), rec.applied.copy()
        loop.steps(1, Log(1))
        return flatten((loop.currents, loop.applied, s.plate.checkpoint(), s.sensor.checkpoint(),
                        s.estimator.checkpoint(), s.controller.checkpoint()))
    return F


def fixed_point_residual(loop: ClosedLoop, record: LoopState, kept=None) -> float:
    """max |F(x) - x| / scale at a checkpoint, with the window compared after its shift (dimensionless).

    Parameters
    ----------
    loop : ClosedLoop
    record : LoopState
    kept : array_like of int, optional
        Only these entries (default: all).

    Returns
    -------
    float
    """
    x = flatten(record)
    with np.errstate(all="ignore"):
        r = (_step_map(loop, record)(x) - x) / scales(record)
    loop.restore(record)
    if kept is not None:
        r = r[np.asarray(kept)]
    return float(np.max(np.abs(r))) if np.all(np.isfinite(r)) else math.inf


def scaled(A, op: OperatingPoint, kept):
    """D^-1 A D (D = diag of :func:`scales` on `kept`): the same eigenvalues, entries of order one.

    ARPACK's accuracy is relative to the matrix's norm, and A in SI units mixes m, A and m/s^2 (entries up
    to 1e9): the scaled matrix is what the eigenvalues and margins are computed on. A row scaled by a gain
    and each input's broken-loop response are the same in both coordinates.

    Parameters
    ----------
    A : scipy.sparse matrix, shape (n, n)
        :func:`jacobian` on `kept`.
    op : OperatingPoint
    kept : ndarray of int

    Returns
    -------
    scipy.sparse.csr_matrix
    """
    D = scales(op.record)[np.asarray(kept)]
    return (sp.diags(1.0 / D) @ A @ sp.diags(D)).tocsr()


def groups(record: LoopState) -> dict:
    """The state's entries by field, the window split by column: name -> indices into the flat vector.

    Parameters
    ----------
    record : LoopState

    Returns
    -------
    dict of str to ndarray of int
        ``estimator.window[c]`` for column c of the window (0-2: y_1..3, then the input kinds per channel).
    """
    out = {}
    for name, sl in field_slices(record).items():
        idx = np.arange(sl.start, sl.stop)
        if name == "estimator.window":
            rows, cols = record.estimator.window.shape
            for c in range(cols):
                out[f"{name}[{c}]"] = idx.reshape(rows, cols)[:, c]
        else:
            out[name] = idx
    return out


def live(op: OperatingPoint, rel_step: float = 1e-3) -> tuple[np.ndarray, list[str]]:
    """The entries that reach the loop: a group whose perturbation changes nothing outside itself is dropped.

    Each group of :func:`groups` is moved at once (a random direction, `rel_step` times its scale) and the
    rest of F(x) compared with F at the equilibrium, to the bit; twice, so that a group that only feeds a
    dropped group goes too. Such entries cannot act on the plate: A is block triangular in them, and their
    own eigenvalues (the window's unused columns: a shift register, z = 0; memories held unchanged, z = 1)
    are no modes of the loop.

    Parameters
    ----------
    op : OperatingPoint
    rel_step : float, optional

    Returns
    -------
    kept : ndarray of int
        The entries of the reduced state, ascending.
    dropped : list of str
        The groups left out.
    """
    F = step_map(op)
    x0, D = op.x, scales(op.record)
    base = F(x0)
    rng = np.random.default_rng(1)
    parts = groups(op.record)
    dropped: list[str] = []
    for _ in range(2):
        out_idx = np.concatenate([parts[g] for g in dropped]) if dropped else np.zeros(0, dtype=int)
        for name, idx in parts.items():
            if name in dropped:
                continue
            x = x0.copy()
            x[idx] += rel_step * D[idx] * rng.uniform(0.5, 1.0, idx.size)
            with np.errstate(all="ignore"):
                moved = F(x)
            outside = np.ones(x0.size, dtype=bool)
            outside[idx] = False
            outside[out_idx] = False
            if np.array_equal(moved[outside], base[outside]):
                dropped.append(name)
    op.loop.restore(op.record)
    keep = np.ones(x0.size, dtype=bool)
    for g in dropped:
        keep[parts[g]] = False
    return np.nonzero(keep)[0], dropped


def jacobian(op: OperatingPoint, kept=None, rel_step: float = REL_STEP, drop: float = DROP) -> sp.csr_matrix:
    """A = dF/dx at the operating point, by central differences column by column (2 steps of F a column).

    Parameters
    ----------
    op : OperatingPoint
    kept : array_like of int, optional
        The entries of the state to linearise (default all; :func:`live` gives those that reach the loop).
        A is then the block of those rows and columns.
    rel_step : float, optional
        The step, relative to each entry's scale (:func:`scales`). The default 1e-5 is where the two errors
        meet: round-off grows as 1/step, the truncation as step^2.
    drop : float, optional
        Entries whose scaled size (of D^-1 A D, D = :func:`scales`) is below `drop` times the column's largest
        are left out of the sparse matrix (round-off). Scaled, since a column mixes units: an entry of 1e-4
        in SI beside one of 6e8 can be as large as the largest once scaled.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n, n)
    """
    F = step_map(op)
    x0 = op.x
    kept = np.arange(x0.size) if kept is None else np.asarray(kept)
    D = scales(op.record)
    h = rel_step * D
    Dk = D[kept]
    rows, cols, vals = [], [], []
    with np.errstate(all="ignore"):
        for i, j in enumerate(kept):
            e = x0.copy()
            e[j] += h[j]
            up = F(e)[kept]
            e[j] = x0[j] - h[j]
            down = F(e)[kept]
            col = (up - down) / (2.0 * h[j])
            size = np.abs(col) * (D[j] / Dk)  # the entries of D^-1 A D: the scaled loop's
            big = np.max(size) if col.size else 0.0
            nz = np.nonzero(size > drop * big)[0] if big > 0 else np.zeros(0, dtype=int)
            rows.append(nz)
            cols.append(np.full(nz.size, i))
            vals.append(col[nz])
    op.loop.restore(op.record)
    n = kept.size
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))


def linearised(op: OperatingPoint, tol: float = 1e-7, iterations: int = 16):
    """The reduced Jacobian at the loop's own fixed point near `op`: chord-Newton on x = F(x), then A there.

    A loop transferred onto another's hover (:func:`transfer`) sits near, not at, its own equilibrium when its
    filters' steady-state gains differ by their discretisation (the differentiator's weights); the
    equilibrium moves by that little. x <- x - (A - I)^-1 (F(x) - x) on the entries that reach the loop,
    with A of the starting point, until the scaled residual is below `tol`; A is then taken again there when
    the point moved by more than :data:`RELINEARISE` (scaled), else A of the starting point is kept.

    Parameters
    ----------
    op : OperatingPoint
    tol : float, optional
        Scaled residual max |F(x) - x| / scale on the kept entries that needs no step.
    iterations : int, optional
        At most this many steps.

    Returns
    -------
    op : OperatingPoint
        At the fixed point (the same loop, a new record).
    kept : ndarray of int
        :func:`live`'s entries.
    A : scipy.sparse.csr_matrix
        :func:`jacobian` there, on `kept`.
    """
    kept, _ = live(op)
    A = jacobian(op, kept)
    D = scales(op.record)[kept]
    x = op.x
    F = step_map(op)
    moved = 0.0
    lu = None
    for _ in range(iterations):
        with np.errstate(all="ignore"):
            r = (F(x) - x)[kept]
        if not np.all(np.isfinite(r)):
            break
        if np.max(np.abs(r) / D) < tol:
            break
        if lu is None:
            lu = spla.splu((A - sp.identity(kept.size, format="csr")).tocsc())
        x = x.copy()
        dx = lu.solve(r)
        x[kept] -= dx
        moved = max(moved, float(np.max(np.abs(dx) / D)))
    if moved > 0:
        record = unflatten(op.record, x)
        op = OperatingPoint(op.loop, record, fixed_point_residual(op.loop, record), op.gap)
    if moved > RELINEARISE:
        kept, _ = live(op)
        A = jacobian(op, kept)
    op.loop.restore(op.record)
    return op, kept, A


def operator(op: OperatingPoint, kept=None, rel_step: float = REL_STEP) -> spla.LinearOperator:
    """A as a matrix-free operator in scaled coordinates (D^-1 A D, D = diag(scales)): two steps of F a product.

    The eigenvalues are A's; an eigenvector v of it is D v of A.

    Parameters
    ----------
    op : OperatingPoint
    kept : array_like of int, optional
        The entries it acts on (default all; the others stay at the equilibrium).
    rel_step : float, optional
        The step, relative (the direction is normalised to unit length).

    Returns
    -------
    scipy.sparse.linalg.LinearOperator, shape (n, n)
    """
    F = step_map(op)
    x0 = op.x
    kept = np.arange(x0.size) if kept is None else np.asarray(kept)
    D = scales(op.record)[kept]

    def matvec(v):
        v = np.asarray(v).reshape(-1)
        if np.iscomplexobj(v):
            return matvec(v.real) + 1j * matvec(v.imag)
        norm = np.linalg.norm(v)
        if norm == 0:
            return np.zeros_like(v)
        d = rel_step * D * v / norm
        up, down = x0.copy(), x0.copy()
        up[kept] += d
        down[kept] -= d
        with np.errstate(all="ignore"):
            out = (F(up)[kept] - F(down)[kept]) / (2.0 * rel_step) / D * norm
        return out

    return spla.LinearOperator((kept.size, kept.size), matvec=matvec, dtype=float)


#: The parts of the loop a mode can live in, by state field (plate.x is split by quantity and by mode).
PARTS = ("plate", "bending mode", "current lag", "notch", "estimator", "observer", "law/allocation")


def part_of(record: LoopState, plate, v) -> tuple[str, dict]:
    """Which part of the loop an eigenvector lives in: the largest mean energy per entry of each part.

    The eigenvector is taken in scaled coordinates (entry / :func:`scales`); the plate's gaps and rates are
    split into the rigid coordinates and the bending coordinate by the plate's own map h = T (z, p, q, a)
    (the bending share is |T[:, 3] a|^2 of |h|^2).

    Parameters
    ----------
    record : LoopState
    plate : maglev_plant_sim.plate.Plate
        The loop's plate (its T).
    v : ndarray of complex, shape (n,)
        An eigenvector of A.

    Returns
    -------
    part : str
        One of :data:`PARTS`.
    shares : dict of str to float
        Each part's mean energy per entry, normalised to sum 1.
    """
    D = scales(record)
    u = np.asarray(v) / D
    energy = {p: [] for p in PARTS}
    Tinv = plate._Tinv  # the plate's own modal map (Plate._build): rigid (z, p, q) and bending a
    T = np.linalg.inv(Tinv)
    for name, sl in field_slices(record).items():
        e = np.abs(u[sl]) ** 2
        if name == "plate.x":
            raw = np.asarray(v)[sl]
            for idx in (slice(0, 4), slice(4, 8)):
                h = raw[idx]
                q = Tinv @ h
                bend = np.abs(T[:, 3] * q[3]) ** 2
                rigid = np.abs(T[:, :3] @ q[:3]) ** 2
                total = np.sum(np.abs(h) ** 2)
                if total > 0:
                    share = np.sum(bend) / max(np.sum(bend) + np.sum(rigid), 1e-300)
                    energy["bending mode"].append(np.mean(e[idx]) * share)
                    energy["plate"].append(np.mean(e[idx]) * (1 - share))
            energy["current lag"].append(np.mean(e[8:12]))
        elif name.startswith("estimator.observer"):
            energy["observer"].append(np.mean(e))
        elif name.startswith("estimator"):
            energy["estimator"].append(np.mean(e))
        elif name == "sensor.notch":
            energy["notch"].append(np.mean(e))
        # sensor.last, sensor.last_raw: copies of the readings (for invalid samples), no dynamics of their own
        elif name in ("currents", "applied"):
            energy["law/allocation"].append(np.mean(e))
    means = {p: float(np.mean(v)) if v else 0.0 for p, v in energy.items()}
    total = sum(means.values()) or 1.0
    shares = {p: m / total for p, m in means.items()}
    return max(shares, key=shares.get), shares
