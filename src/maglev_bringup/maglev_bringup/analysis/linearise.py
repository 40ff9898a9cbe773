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

The Jacobian (:func:`jacobian`) is taken by central differences with a step per field scaled to the field's
size (:func:`scales`), as a sparse matrix. The plate's, the sensor's and the carried inputs' columns are taken
one by one; the estimator's window, most of the state, is a shift register that reaches the rest of the loop
only through the estimator's sums, so its columns come from a few steps of F (each entry's move from groups
of entries perturbed at once, the law's rows from a few true columns and the sums' sensitivity: a few hundred
steps of F instead of 2 n, 3000-9000 at M = 1), checked along a random direction. :func:`operator` gives A as a
matrix-free LinearOperator (two steps of F per product) for the dominant eigenvalues alone.
"""
from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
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


def jacobian(op: OperatingPoint, kept=None, rel_step: float = REL_STEP, drop: float = DROP,
             compress: bool = True) -> sp.csr_matrix:
    """A = dF/dx at the operating point, by central differences (2 steps of F a column, or fewer compressed).

    With `compress` (the default) the columns of the estimator's window, most of the state, are not taken one
    by one (:func:`_window_columns`): the window is a shift register, so each of its entries moves to one
    other entry of it, and otherwise reaches the loop only through the estimator's sums, a few numbers; the
    other columns (plate, sensor, carried inputs) are taken one by one as without it. The compressed columns
    are checked against F along a random direction; if they miss it (a loop whose window acts otherwise),
    they are taken one by one instead.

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
    compress : bool, optional
        Take the window's columns together (above); False: every column by itself.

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
    window = field_slices(op.record)["estimator.window"]
    in_window = (kept >= window.start) & (kept < window.stop)
    rows, cols, vals = [np.zeros(0, dtype=np.int64)], [np.zeros(0, dtype=np.int64)], [np.zeros(0)]
    single = np.ones(kept.size, dtype=bool)  # the columns taken one by one
    with np.errstate(all="ignore"):
        if compress and np.count_nonzero(in_window) > 1:
            together = _window_columns(op, F, kept, np.nonzero(in_window)[0], rel_step)
            if together is not None:
                rows[0], cols[0], vals[0] = together
                single[in_window] = False
        for i in np.nonzero(single)[0]:
            j = kept[i]
            e = x0.copy()
            e[j] += h[j]
            up = F(e)[kept]
            e[j] = x0[j] - h[j]
            down = F(e)[kept]
            col = (up - down) / (2.0 * h[j])
            nz = np.nonzero(col)[0]
            rows.append(nz)
            cols.append(np.full(nz.size, i))
            vals.append(col[nz])
    op.loop.restore(op.record)
    r, c, v = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    size = np.abs(v) * (Dk[c] / Dk[r])  # the entries of D^-1 A D: the scaled loop's
    big = np.zeros(kept.size)
    np.maximum.at(big, c, size)
    keep = size > drop * big[c]
    n = kept.size
    return sp.csr_matrix((v[keep], (r[keep], c[keep])), shape=(n, n))


#: The compressed window columns must give F's central difference along a random direction to this
#: (relative, on the scaled entries); else they are taken one by one (:func:`_window_columns`).
COMPRESS_CHECK = 1e-5


def _central(F, x0, kept, delta):
    """(F(x0 + delta) - F(x0 - delta)) / 2 on the kept entries: F's change along delta, to second order."""
    return 0.5 * (F(x0 + delta)[kept] - F(x0 - delta)[kept])


def sums_sensitivity(op: OperatingPoint, entries) -> np.ndarray:
    """How the estimator's estimates after the next block move with each window entry, from the estimator
    stage's own blocks.

    The sums are linear in the window and time-invariant, the window's rows are samples (newest last) and an
    estimate is the same function of the samples whatever the blocks they came in: an entry put into the
    newest row of a checkpoint whose other continuous entries are zero, then blocks of one sample with no new
    samples (y = 0, no inputs), moves one row a sample, so the estimates after M + (newest - r) samples are
    their sensitivity to the entry at row r after a block of M. One run per window column, and the columns
    whose estimates do not overlap (found by a block with each column's entries all set) together; the same
    run without an entry is taken off (the observer's part).

    Parameters
    ----------
    op : OperatingPoint
    entries : array_like of int
        Flat indices of window entries (:func:`maglev_common.state.field_slices`'s ``estimator.window``).

    Returns
    -------
    ndarray, shape (30, len(entries))
        d(estimates vector, ``Estimates.vector``) / d(entry), in the estimates' units per the entry's.
    """
    rec = op.record
    est = op.loop.stages.estimator
    sl = field_slices(rec)
    first = min(f.start for name, f in sl.items() if name.startswith("estimator."))  # where the estimator's
    zero = np.zeros(flatten(rec.estimator).size)  # own flat vector begins in the loop's
    M = op.loop.stages.M
    y, applied = np.zeros((1, 3)), np.zeros((1, 4, 3))
    t = float(op.loop.k * M / op.loop.stages.fs)
    D = scales(rec)
    rows, ncols = rec.estimator.window.shape
    start = sl["estimator.window"].start
    entries = np.asarray(entries, dtype=np.int64)
    row, column = np.divmod(entries - start, ncols)

    def run(set_to: dict, samples: int) -> np.ndarray:
        v = zero.copy()
        for e, value in set_to.items():
            v[e - first] = value
        est.restore(unflatten(rec.estimator, v))
        return np.array([est.process_block(y, applied, t).vector() for _ in range(samples)])

    samples = rows - 1 + M
    base = run({}, samples)
    support = {}
    for c in np.unique(column).tolist():
        probe = run({int(e): D[e] for e in entries[column == c]}, M)[-1] - base[M - 1]
        support[c] = np.nonzero(probe != 0.0)[0]
    colours: list = []  # window columns whose estimates do not overlap run together
    for c in support:
        for colour in colours:
            if not np.intersect1d(colour["out"], support[c]).size:
                colour["columns"].append(c)
                colour["out"] = np.union1d(colour["out"], support[c])
                break
        else:
            colours.append({"columns": [c], "out": support[c]})
    H = np.zeros((base.shape[1], entries.size))
    for colour in colours:
        newest = {c: start + (rows - 1) * ncols + c for c in colour["columns"]}
        outs = run({e: D[e] for e in newest.values()}, samples) - base
        for c in colour["columns"]:
            here = np.nonzero(column == c)[0]
            after = M + (rows - 1 - row[here]) - 1  # the run's index after those samples
            H[np.ix_(support[c], here)] = outs[np.ix_(after, support[c])].T / D[newest[c]]
    est.restore(rec.estimator)
    return H


def _window_columns(op: OperatingPoint, F, kept, w, rel_step: float):
    """The columns of A of the window's entries `w` (positions in `kept`), from a few steps of F.

    Two parts, both central differences of F:

    * the rows that depend on one window entry alone (the shift register: each entry moves to one other),
      found with the entries perturbed in groups by the bits of their number (ceil(log2(n + 1)) pairs of
      steps): such a row changes in exactly the groups of its entry, by the same amount in each; that amount
      over the entry's step is its entry of A;
    * the other rows (those the law and the allocation write: the commanded currents, the applied inputs, the
      command already sent), which depend on the window only through the estimator's sums: their block is
      G H, H the sums' sensitivity (:func:`sums_sensitivity`), so it is the block's true columns (one pair of
      steps each) at the k entries that H's pivoted QR chooses (k = H's rank, 12 for law (14)) times the
      coefficients that give every column of H from theirs. (Probing G along an orthonormal basis of H's row
      space instead moves many entries at once, and no one step suits both the large y'' sums' directions,
      truncated, and the small y-hat sums', rounded off: 7e-6 against the simulator at M = 32, not 6e-8.)

    Returns
    -------
    tuple of ndarray, or None
        (rows, columns, values) of those columns' entries of A (positions in `kept`, SI); None when the
        check along a random direction (:data:`COMPRESS_CHECK`) fails.
    """
    x0 = op.x
    D = scales(op.record)
    Dk = D[kept]
    j = kept[w]
    n = w.size
    code = np.arange(1, n + 1)
    bits = max(1, int(np.ceil(np.log2(n + 1))))
    changes = np.empty((bits, kept.size))
    for b in range(bits):
        delta = np.zeros(x0.size)
        member = ((code >> b) & 1) == 1
        delta[j[member]] = rel_step * D[j[member]]
        changes[b] = _central(F, x0, kept, delta)
    # the rows that change in exactly the groups of one entry, by the same amount in each
    moved = changes != 0.0
    source = np.sum(moved.astype(np.int64) << np.arange(bits, dtype=np.int64)[:, None], axis=0) - 1
    value = np.max(np.where(moved, changes, -np.inf), axis=0)
    same = np.all(~moved | (changes == value), axis=0)
    single = (source >= 0) & (source < n) & same
    multi = np.nonzero((source >= 0) & ~single)[0]
    # the multi-source rows through the estimator's sums: their block is G H (scaled coordinates), so it is
    # the block's columns at a few entries whose H columns span H's (pivoted QR), times the coefficients
    # that give every H column from those
    H = sums_sensitivity(op, j) * D[j]  # per unit of each entry's scale
    H = H[np.any(H != 0.0, axis=1)]
    dense = np.zeros((multi.size, n))
    if H.size and multi.size:
        R, piv = scipy.linalg.qr(H, mode="r", pivoting=True)  # H[:, piv] = Q R
        d = np.abs(np.diag(R))
        k = int(np.sum(d > d[0] * 1e-12)) if d.size and d[0] > 0 else 0
        chosen = piv[:k]
        X = np.empty((k, n))  # H = H[:, chosen] X (on H's rank)
        X[:, piv] = scipy.linalg.solve_triangular(R[:k, :k], R[:k, :])
        cols = np.empty((multi.size, chosen.size))
        for q, i in enumerate(chosen):
            delta = np.zeros(x0.size)
            delta[j[i]] = rel_step * D[j[i]]
            cols[:, q] = _central(F, x0, kept, delta)[multi] / Dk[multi] / rel_step  # scaled
        dense = (cols @ X) * Dk[multi][:, None] / D[j][None, :]  # (multi, n), SI
    srow = np.nonzero(single)[0]
    r = np.concatenate([srow, np.repeat(multi, n)])
    c = np.concatenate([w[source[srow]], np.tile(w, multi.size)])
    v = np.concatenate([value[srow] / (rel_step * D[j[source[srow]]]), dense.reshape(-1)])
    # the check: F along a random direction of the window's entries against these columns
    u = np.random.default_rng(2).uniform(-1.0, 1.0, n)
    delta = np.zeros(x0.size)
    delta[j] = rel_step * u * D[j]
    got = _central(F, x0, kept, delta) / Dk
    step = np.zeros(kept.size)
    step[w] = rel_step * u * D[j]
    want = np.bincount(r, weights=v * step[c], minlength=kept.size) / Dk
    if not np.max(np.abs(got - want)) <= COMPRESS_CHECK * max(np.max(np.abs(got)), 1e-300):
        return None
    return r, c, v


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
