"""``maglev stability``: the linearised loop's verdict, its dominant poles, and its margins at the plant input.

For one configuration (law, M, parameters, an optional fault):

1. the operating point: the hover at 2 mm (:func:`operating_point`): the loop of the configuration put onto the
   hover of a reference loop (the same plate, sensor and allocation, the law's default gains and
   differentiator), so that an unstable point has its equilibrium too; the loop's own lift-off when the
   reference does not hover;
2. A = dF/dx on the entries that reach the loop (:func:`.linearise.live`, :func:`.linearise.jacobian`);
3. the verdict: stable when the spectral radius of A is below 1; the dominant poles as s = ln(z) / T with the
   part of the loop each lives in (:func:`.linearise.part_of`);
4. the margins where the plate receives the commanded currents (``LoopState.currents``, entry j per magnet):
   the gain margin [low, high] of each magnet (the gains k on that input alone between which the loop stays
   stable: the candidates k = 1 / G_j at the real-axis crossings of the broken loop's response G_j, each
   checked on the spectral radius, and bisection on it when the crossings do not bound the interval); the
   delay margin: the largest transport delay on all four inputs at once that keeps the loop stable, in whole
   control steps, by state augmentation (:func:`.lti.delay_margin_steps`: exact for the sampled loop, to one
   block); beside it each magnet's phase margin over its crossover (python-control on G_j), in s.

Faults enter the plate's own fault schedule in the transferred loop (active at once), whose fixed point then
moves to the faulty loop's (chord-Newton): a new operating point, and the fault's small-signal effect through
the kernels (``current_multiplicative``: i -> (1 + value) i, with the currents the law settles to). With
``as_gain`` a ``current_multiplicative`` fault is instead the gain 1 + value on its magnet's input at the
healthy hover (the row of A): its linear effect alone, as the gain margins measure it.
"""
from __future__ import annotations

import math
import time

import numpy as np
from threadpoolctl import threadpool_limits

from maglev_common.state import field_slices
from maglev_plant_sim.faults import KIND_SPEC, Fault

from .. import config as configuration
from . import linearise as lin
from . import lti
from .linearise import AnalysisError

#: Fault kinds the analysis takes, and how: "gain" on the magnet's input, or "operating point".
FAULTS = {"current_multiplicative": "gain", "current_additive": "operating point", "sensor_step": "operating point"}
#: Dominant poles reported.
N_POLES = 8


def reference_config(cfg: dict, base: dict | None = None) -> dict:
    """The reference loop of a configuration: its plate, sensor, allocator and M, the default controller and
    estimator of its law (what :func:`operating_point` takes the hover from).

    Parameters
    ----------
    cfg : dict
        Parameters per node (analysis settings applied).
    base : dict, optional
        The parameters file the defaults come from (default ``config.load()``).

    Returns
    -------
    dict
    """
    base = base or configuration.load()
    ref = {node: dict(values) for node, values in cfg.items()}
    for node in ("controller", "estimator"):
        keep = {k: cfg[node][k] for k in ("law", "block_size", "fs") if k in cfg[node]}
        ref[node] = {**base[node], **keep}
    return ref


def make_fault(kind: str | None, channel: int = 1, value: float | None = None, as_gain: bool = False
               ) -> Fault | None:
    """The fault of ``--fault KIND`` (channel 1..4, value default the kind's, KIND_SPEC).

    Parameters
    ----------
    kind : str or None
        One of :data:`FAULTS`.
    channel : int, optional
        Magnet (current faults) or sensor, 1..4.
    value : float, optional
        The fault's value (unit of KIND_SPEC).
    as_gain : bool, optional
        current_multiplicative only: as the gain 1 + value on the healthy hover's row of A (the linear
        effect alone), not in the plate at its own operating point (the default).

    Returns
    -------
    Fault or None

    Raises
    ------
    AnalysisError
        For a kind without a small-signal effect here.
    """
    if kind is None:
        return None
    if kind not in FAULTS:
        raise AnalysisError(f"fault {kind!r} cannot be linearised; the analysis takes {', '.join(FAULTS)}")
    if as_gain and FAULTS[kind] != "gain":
        raise AnalysisError(f"--fault-as gain is for current_multiplicative, not {kind}")
    v = KIND_SPEC[kind].default if value is None else float(value)
    try:
        return Fault(kind=kind, channel=int(channel), value=v, t_start=-1.0 if as_gain else 0.0)
    except ValueError as exc:
        raise AnalysisError(f"--fault {kind}: {exc}") from None


def is_gain(fault: Fault | None) -> bool:
    """Whether a fault enters as a gain on the healthy hover's A (make_fault's `as_gain`), not in the plate.

    Parameters
    ----------
    fault : Fault or None

    Returns
    -------
    bool
    """
    return fault is not None and fault.t_start < 0


def operating_point(cfg: dict, fault: Fault | None = None, reference=None, base: dict | None = None,
                    gap: float = lin.HOVER) -> lin.OperatingPoint:
    """The hover to linearise about (see the module docstring).

    Parameters
    ----------
    cfg : dict
        Parameters per node (:func:`.linearise.analysis_config` applied).
    fault : Fault, optional
        Added to the transferred loop's plate (active at once; a gain fault, :func:`is_gain`, is not).
    reference : OperatingPoint, optional
        A reference hover already at hand (the sweep's: one for all its points).
    base : dict, optional
        As :func:`reference_config`.
    gap : float, optional
        The hover's gap, m, when no `reference` is given (default 2 mm).

    Returns
    -------
    OperatingPoint

    Raises
    ------
    AnalysisError
        If neither the reference nor the loop itself hovers.
    """
    faults = [fault] if fault is not None and not is_gain(fault) else []
    if reference is None:
        try:
            reference = lin.hover(reference_config(cfg, base), gap=gap)
        except AnalysisError:
            reference = lin.hover(cfg, gap=gap)
    return lin.transfer(cfg, reference, faults=faults)


def equilibrium(op: lin.OperatingPoint):
    """The loop's own fixed point near `op` and its reduced Jacobian (:func:`.linearise.linearised`), checked.

    Parameters
    ----------
    op : OperatingPoint

    Returns
    -------
    op, kept, A
        As :func:`.linearise.linearised`.

    Raises
    ------
    AnalysisError
        If no fixed point was found (scaled residual above linearise.MAX_RESIDUAL on the kept entries).
    """
    op, kept, A = lin.linearised(op)
    residual = lin.fixed_point_residual(op.loop, op.record, kept)
    if not residual <= lin.MAX_RESIDUAL:
        raise AnalysisError(f"no equilibrium at the hover: |F(x) - x| = {residual:.2g} (scaled)")
    op.residual = residual
    return op, kept, A


def input_entries(op: lin.OperatingPoint, kept) -> list[int]:
    """The positions, in the reduced state, of the four commanded currents the plate receives.

    Parameters
    ----------
    op : OperatingPoint
    kept : ndarray of int

    Returns
    -------
    list of int
    """
    sl = field_slices(op.record)["currents"]
    where = {int(k): i for i, k in enumerate(kept)}
    return [where[j] for j in range(sl.start, sl.stop)]


def _gain_interval(A, j: int, omega, G, k_max: float = 1e3, power: int = 1) -> tuple[float, float]:
    """[low, high] of the gain on input j: candidates 1 / G at the real-axis crossings of G, checked."""
    def stable(k):
        return lti.spectral_radius(lti.scale_row(A, j, k), power) < 1.0

    cands = [1.0 / G[0].real] if abs(G[0].imag) < 1e-12 * max(abs(G[0]), 1e-300) and G[0].real != 0 else []
    im = G.imag
    for i in np.nonzero(np.sign(im[:-1]) * np.sign(im[1:]) < 0)[0]:
        f = im[i] / (im[i] - im[i + 1])
        re = G[i].real + f * (G[i + 1].real - G[i].real)
        if re != 0:
            cands.append(1.0 / re)
    above = sorted(k for k in cands if k > 1.0)
    below = sorted((k for k in cands if 0.0 < k < 1.0), reverse=True)
    high, low = math.inf, 0.0
    for k in above:
        if k > k_max:
            break
        if not stable(k * 1.001):
            high = k
            break
    for k in below:
        if not stable(k * 0.999):
            low = k
            break
    else:
        if not stable(0.0):  # the crossings did not bound it (a coarse grid): bisection on the radius
            low = lti.gain_margin(A, j, k_max=k_max, iterations=16, power=power)[0]
    return low, high


def analyse(cfg: dict, fault: Fault | None = None, margins: bool = True, reference=None,
            n_poles: int = N_POLES, base: dict | None = None, gap: float = lin.HOVER) -> dict:
    """The verdict, the dominant poles and the margins of one configuration.

    Parameters
    ----------
    cfg : dict
        Parameters per node (:func:`.linearise.analysis_config` applied).
    fault : Fault, optional
        :func:`make_fault`.
    margins : bool, optional
        Also the gain and delay margins (the costly part).
    reference : OperatingPoint, optional
        As :func:`operating_point`.
    n_poles : int, optional
        Dominant poles reported.
    base : dict, optional
        As :func:`reference_config`.
    gap : float, optional
        The hover's gap, m (default 2 mm).

    Returns
    -------
    dict
        ``gap_m``, ``offset_um`` (the equilibrium's max |e_hat*|, :func:`.linearise.tracking_error`),
        ``stable``, ``spectral_radius``, ``poles`` (``freq_rad_s``, ``damping``, ``part``, ``z_abs``),
        ``gain_margin`` (four [low, high]), ``delay_margin_s`` (all four inputs at once, whole steps),
        ``delay_margin_steps``, ``delay_margin_samples``, ``siso`` (per magnet: phase margin, deg, crossover,
        rad/s, delay margin, s), ``states`` (full, reduced), ``residual``, ``block``, ``law``, ``seconds``.
    """
    # one BLAS thread: the matrices are small, and BLAS's spinning threads cost more than they give
    with threadpool_limits(limits=1):
        return _analyse(cfg, fault, margins, reference, n_poles, base, gap)


def _analyse(cfg, fault, margins, reference, n_poles, base, gap) -> dict:
    t0 = time.perf_counter()
    op, kept, A = equilibrium(operating_point(cfg, fault, reference, base, gap))
    offset = float(np.max(np.abs(lin.tracking_error(op))))
    A = lin.scaled(A, op, kept)
    D = lin.scales(op.record)[kept]
    inputs = input_entries(op, kept)
    if is_gain(fault):
        A = lti.scale_row(A, inputs[fault.channel - 1], 1.0 + fault.value)
    T = op.T
    power = lti.power_for(T)
    z, V = lti.dominant(A, k=max(n_poles, 4), vectors=True, power=power)
    rho = float(np.max(np.abs(z)))
    freq, damping = lti.continuous(z, T)
    poles, seen = [], set()
    for i in range(len(z)):
        key = (round(abs(z[i]), 9), round(abs(z[i].imag), 9))
        if key in seen:  # the conjugate of a pole already listed
            continue
        seen.add(key)
        v = np.zeros(op.x.size, dtype=complex)
        v[kept] = D * V[:, i]
        part, _ = lin.part_of(op.record, op.loop.stages.plate, v)
        poles.append({"freq_rad_s": float(freq[i]), "damping": float(damping[i]), "part": part,
                      "z_abs": float(abs(z[i]))})
        if len(poles) >= n_poles:
            break
    stable = rho < 1.0
    M = op.loop.stages.M
    out = {"stable": bool(stable), "spectral_radius": rho, "poles": poles, "gain_margin": None,
           "delay_margin_s": None, "delay_margin_steps": None, "delay_margin_samples": None, "siso": None,
           "states": [int(op.x.size), int(kept.size)], "residual": op.residual, "block": int(M),
           "law": op.loop.stages.controller.law, "fault": None, "gap_m": op.gap, "offset_um": offset * 1e6}
    if fault is not None:
        out["fault"] = {"kind": fault.kind, "channel": fault.channel, "value": fault.value,
                        "as": "gain" if is_gain(fault) else "operating point"}
    if margins and stable:
        omega = np.concatenate([[0.0], np.logspace(0.0, math.log10(0.999 * math.pi / T), 200), [math.pi / T]])
        responses = lti.loop_responses(A, inputs, omega, T)
        gm, siso = [], []
        for j, G in zip(inputs, responses):
            gm.append(list(_gain_interval(A, j, omega, G, power=power)))
            m = lti.margins(G[1:-1], omega[1:-1], T)
            siso.append({"phase_margin_deg": m["phase_margin_deg"], "crossover_rad_s": m["crossover_rad_s"],
                         "delay_margin_s": m["delay_margin_s"]})
        finite = [x["delay_margin_s"] for x in siso if math.isfinite(x["delay_margin_s"]) and x["delay_margin_s"] > 0]
        guess = min(finite) / T if finite else 64  # each input's own margin brackets the joint one
        d = lti.delay_margin_steps(A, inputs, d_max=int(2 * guess) + 4, power=power)
        out.update(gain_margin=gm, siso=siso, delay_margin_steps=int(d), delay_margin_samples=int(d * M),
                   delay_margin_s=float(d * T))
    elif margins:
        out["gain_margin"] = [[math.nan, math.nan] for _ in inputs]
    out["seconds"] = time.perf_counter() - t0
    return out


def text(result: dict) -> str:
    """The analysis as lines for a terminal.

    Parameters
    ----------
    result : dict
        :func:`analyse`'s.

    Returns
    -------
    str
    """
    r = result
    lines = [f"law {r['law']}, M = {r['block']}: {'STABLE' if r['stable'] else 'UNSTABLE'} "
             f"(spectral radius {r['spectral_radius']:.6f}; {r['states'][1]} of {r['states'][0]} states reach "
             f"the loop; equilibrium residual {r['residual']:.1e})",
             f"hover at {r['gap_m'] * 1e3:g} mm; the equilibrium holds |e_hat*| = {r['offset_um']:.2f} um"]
    if r["fault"]:
        f = r["fault"]
        lines.append(f"fault: {f['kind']} on {f['channel']}, value {f['value']:g} (as a {f['as']})")
    lines.append("dominant poles:   |z|        freq rad/s   damping   part")
    for p in r["poles"]:
        lines.append(f"{'':18s}{p['z_abs']:.6f}   {p['freq_rad_s']:10.1f}   {p['damping']:7.4f}   {p['part']}")
    if r["gain_margin"] is not None and r["stable"]:
        lines.append("margins at the plant input (the commanded currents):")
        for j, ((lo, hi), s) in enumerate(zip(r["gain_margin"], r["siso"]), start=1):
            lines.append(f"  magnet {j}: gain in [{lo:.3f}, {hi:.3f}]; phase margin {s['phase_margin_deg']:.1f} deg "
                         f"at {s['crossover_rad_s']:.1f} rad/s, i.e. {s['delay_margin_s'] * 1e3:.3f} ms on this "
                         "input alone")
        lines.append(f"  delay on all four inputs at once: {r['delay_margin_steps']} steps = "
                     f"{r['delay_margin_samples']} samples = {r['delay_margin_s'] * 1e3:.3f} ms still stable")
    lines.append(f"({r['seconds']:.1f} s)")
    return "\n".join(lines)
