"""The maglev graph's interface contract: names, QoS and message layouts.

Only common_interfaces types are used, so Foxglove and PlotJuggler show every
topic without plugins:

===============================  ==============================  ===========================================
topic                            type                            content
===============================  ==============================  ===========================================
/clock                           rosgraph_msgs/Clock             sim time (lockstep mode), by plate_sim
/maglev/plate/raw                sensor_msgs/JointState          block of M raw readings of sensors 1..4, m
/maglev/sensor/conditioned       sensor_msgs/JointState          block of M samples of y1..y3 and h1..h4, m
/maglev/estimator/estimates      sensor_msgs/JointState          estimates of every law at the control instant
/maglev/controller/command       sensor_msgs/JointState          the active law's input (names say the kind);
                                                                 per-sample: M inputs in velocity
/maglev/controller/active_law    std_msgs/String (latched)       law in charge (or "<fallback> (fallback)")
/maglev/controller/reference     trajectory_msgs/JointTrajectory reference waypoints y1..y3 (input)
/maglev/allocator/currents       sensor_msgs/JointState          commanded i1..i4, saturation, applied inputs;
                                                                 per-sample: M rows in velocity
/maglev/plate/state              sensor_msgs/JointState          truth: coil currents and air gaps
/maglev/plate/faults             std_msgs/String (latched)       active and scheduled faults, JSON
/maglev/plate/driver             std_msgs/String (latched)       current driver: armed, ramping or disarmed
/diagnostics                     diagnostic_msgs/DiagnosticArray health of every node
<topic>/decimated                std_msgs/UInt8MultiArray        estimates, command, currents, state: the
                                                                 first message of every 1/250 s of stamps,
                                                                 in batches of 40 ms of stamps
===============================  ==============================  ===========================================

Blocks: a JointState whose `name` lists the C channels and whose `position`
holds M*C values sample-major (position[n*C + c] = channel c at sample n,
oldest first). header.stamp is the time of the newest sample (the control
instant); samples are 1/f_s apart, so the stamp alone detects a lost,
repeated or reordered block: consecutive stamps differ by exactly M/f_s. In
lockstep mode the stamp is sim time, an exact integer of nanoseconds.

Single-sample messages (estimates, command, currents) name every value, so
each is its own plot series; their stamp is the control instant they belong to.

Decimated copies (:data:`DECIMATED`): the node that publishes estimates,
command, currents or the plate's state also keeps the first message of every
1/:data:`DECIMATED_RATE_HZ` s of stamps, the same bytes, and sends those of each
:data:`DECIMATED_BATCH_S` s of stamps as one std_msgs/UInt8MultiArray to
``<topic>/decimated`` (best effort; the messages' CDR, each after its length:
maglev_msgs_py.cdr.batch_bytes), and only while something subscribes to it. A live
view takes those instead of the ~1 kHz originals: a subscriber in another process
costs the publishing node a send per message (about 50 us here), and the batches
are one send per 40 control steps at M = 32. Every node keeps the same stamps
(bins of the stamps themselves), so the copies of one control step arrive together.
"""
from __future__ import annotations

import signal
from functools import lru_cache
from typing import Mapping

import numpy as np

NAMESPACE = "/maglev"

# node names (all in NAMESPACE)
PLATE_NODE = "plate_sim"
SENSOR_NODE = "sensor"
ESTIMATOR_NODE = "estimator"
CONTROLLER_NODE = "controller"
ALLOCATOR_NODE = "allocator"
NODES = (PLATE_NODE, SENSOR_NODE, ESTIMATOR_NODE, CONTROLLER_NODE, ALLOCATOR_NODE)

# topics
RAW = f"{NAMESPACE}/plate/raw"
PLATE_STATE = f"{NAMESPACE}/plate/state"
FAULTS = f"{NAMESPACE}/plate/faults"
CONDITIONED = f"{NAMESPACE}/sensor/conditioned"
ESTIMATES = f"{NAMESPACE}/estimator/estimates"
COMMAND = f"{NAMESPACE}/controller/command"
ACTIVE_LAW = f"{NAMESPACE}/controller/active_law"
REFERENCE = f"{NAMESPACE}/controller/reference"
CURRENTS = f"{NAMESPACE}/allocator/currents"
EXPERIMENT = f"{NAMESPACE}/experiment"  #: std_msgs/String (latched JSON): the run a bag holds
#: std_msgs/Header (latched), by a recorder that holds a lockstep run back rather than lose a block (its ``hold``
#: parameter): frame_id its node's full name, stamp the newest block stamp up to which it has written every data
#: topic it records. plate_sim steps block k only while such a recorder is at most :data:`HOLD_WINDOW_BLOCKS`
#: behind (maglev_plant_sim.stepper.RecorderHolds). Each holder publishes it when it moves and again every
#: :data:`ACK_REPEAT_S` (node_tools.Acknowledgements); its readers use the deep "acks" profile (qos.ACKS).
RECORDER_ACK = f"{NAMESPACE}/recorder/written"
#: Wall seconds after which a holder publishes its unchanged acknowledgement again: a reader that lost the last one
#: (a queue overrun, a peer that joined late) has it again within this time, and a run never waits for it for good.
ACK_REPEAT_S = 0.5
#: The rate of the decimated copies, Hz of stamps (the live view's default rate).
DECIMATED_RATE_HZ = 250.0
#: The decimated copies' batch: the kept messages of this many s of stamps go out as one message (25 Hz).
DECIMATED_BATCH_S = 0.04
#: The decimated copy of each data topic a live view plots: topic -> its copy's topic.
DECIMATED = {t: f"{t}/decimated" for t in (ESTIMATES, COMMAND, CURRENTS, PLATE_STATE)}
DIAGNOSTICS = "/diagnostics"
CLOCK = "/clock"

# services of plate_sim (std_srvs/Trigger; their settings are parameters faults.<kind>.*)
FAULT_KINDS = ("current_additive", "current_multiplicative", "sensor_step", "magnet_loss",
               "sensor_nan", "sensor_inf", "sensor_frozen", "sensor_value")
INJECT_SERVICE = {k: f"{NAMESPACE}/{PLATE_NODE}/inject_{k}" for k in FAULT_KINDS}
CLEAR_FAULTS = f"{NAMESPACE}/{PLATE_NODE}/clear_faults"
REARM = f"{NAMESPACE}/{PLATE_NODE}/rearm"
#: std_msgs/String (latched): the current driver's state, "armed" | "ramping: why" | "disarmed: why", and after a
#: re-arm "armed: re-armed after block t=<s> s" (:func:`driver_rearmed_status`)
DRIVER = f"{NAMESPACE}/plate/driver"
#: The states of the current driver, as the first word of a DRIVER message.
DRIVER_ARMED, DRIVER_RAMPING, DRIVER_DISARMED = "armed", "ramping", "disarmed"

# ---------------------------------------------------------------- graph-wide values
#: The values every node of a graph must share, by parameter name: the sample rate f_s (Hz) and the block
#: size M (samples per message; the control period is M / f_s). The parameters file sets them once, in its
#: ``/**`` section (maglev_bringup/config/maglev.yaml); these are the defaults of a node started without it,
#: and their ranges. Fixed for the life of a graph: every node declares them read-only
#: (parameters.graph_wide_params), and a block of another M is refused with the reason.
GRAPH_WIDE = {
    "fs": (32000.0, (1000.0, 200000.0), "Sample rate f_s of the gap sensors, Hz."),
    "block_size": (32, (1, 4096), "M: samples per message; the control period is M / f_s."),
}
#: Defaults of the graph-wide values: f_s in Hz, M in samples.
DEFAULT_FS, DEFAULT_BLOCK_SIZE = GRAPH_WIDE["fs"][0], GRAPH_WIDE["block_size"][0]

# ---------------------------------------------------------------- time
#: Nanoseconds per second: stamps are integers of ns.
NS_PER_S = 1_000_000_000

#: A node process's rclpy teardown (executor shutdown, destroy_node, context shutdown) runs after its outputs
#: are closed, under a watchdog of this many seconds (node_tools.run): past it, SIGALRM prints every thread's
#: stack and ends the process, which its parent sees as the exit status -TEARDOWN_SIGNAL. Below the launcher's
#: 10 s before SIGKILL. s.
TEARDOWN_LIMIT_S = 4.0
TEARDOWN_SIGNAL = signal.SIGALRM
#: The environment variable in which the launcher gives its nodes its own pid: a node whose parent is no longer
#: that process (the launcher, an experiment or a test was killed, even by SIGKILL) stops as on SIGTERM, closing
#: its outputs, rather than live on as an orphan that holds a domain and a core (node_tools.run).
PARENT_ENV = "MAGLEV_PARENT_PID"

# channel names of the messages
RAW_NAMES = ("s1", "s2", "s3", "s4")
CONDITIONED_NAMES = ("y1", "y2", "y3", "h1", "h2", "h3", "h4")
CURRENT_NAMES = ("i1", "i2", "i3", "i4")

# Layouts of the single-sample messages: {key: length}; convert.values_to_msg names
# each element key1..keyN (or key when the length is 1).
#: Estimates of every law at the control instant (estimator -> controller).
ESTIMATES_SPEC = {"y": 3, "h": 4, "mfc_y": 3, "mfc_yd": 3, "mfc_ydd": 3, "g_s_v": 3, "g_s_F": 3, "g_s_u": 3,
                  "g_s_i": 3, "mbc_y": 3, "mbc_yd": 3, "mbc_eta": 3, "delay": 1, "valid": 1}
#: Commanded currents and what they realise (allocator -> plate, estimator).
CURRENTS_SPEC = {"i": 4, "saturated": 4, "applied_v": 3, "applied_F": 3, "applied_u": 3, "applied_i": 3}
#: Truth of the simulated plate (plate_sim -> recorders).
PLATE_STATE_SPEC = {"coil": 4, "gap": 4}


def command_spec(kind: str) -> dict:
    """The layout of a command (controller -> allocator) of one input kind.

    Parameters
    ----------
    kind : str
        The input choice: ``"v"`` (m/s^2), ``"F"`` (N), ``"u"`` ((i/h)^2, A^2/m^2, (19)) or ``"i"`` (A).

    Returns
    -------
    dict
        ``{key: length}``: the input for channels 1..3, the air gaps h_1..h_4 (m), the reference
        y_r, the filtered measurement y_hat and the error e_hat (m), the disturbance estimate
        f_hat (m/s^2), ``law`` (the index of the law that produced it into
        maglev_control.laws.LAWS, -1 for the landing) and ``fallback`` (1.0 when the fallback
        law took over).
    """
    return {kind: 3, "h": 4, "y_r": 3, "y_hat": 3, "e_hat": 3, "f_hat": 3, "law": 1, "fallback": 1}


#: Per-sample commands (option 2b of issue 22, the controller's ``per_sample``): the command and currents messages
#: keep their single-sample layouts (:func:`command_spec`, :data:`CURRENTS_SPEC`; every reader of those keeps
#: working) and carry the block's M samples in ``JointState.velocity``, sample-major, oldest first, as a block of
#: the sensor messages does in ``position``: velocity[n * W + j] = value j of sample n of the coming block, W the
#: width below. A message with an empty velocity is one command held over the block. Command (W = 3): the input of
#: channels 1..3 (its kind the message's; ``position``'s input is sample 0's). Currents (W = 16): i1..i4 (A), then
#: the applied inputs v1..3, F1..3, u1..3, i1..3 (``position``'s currents and applied inputs are sample M-1's,
#: ``saturated`` is 1.0 where any sample's limit acted).
COMMAND_SAMPLE_WIDTH = 3
CURRENTS_SAMPLE_FIELDS = {"i": 4, "applied_v": 3, "applied_F": 3, "applied_u": 3, "applied_i": 3}
CURRENTS_SAMPLE_WIDTH = sum(CURRENTS_SAMPLE_FIELDS.values())


def sample_rows(velocity, width: int, samples: int, what: str = "message"):
    """The per-sample block of a command or currents message (:data:`COMMAND_SAMPLE_WIDTH`), or None.

    Parameters
    ----------
    velocity : sequence of float
        The message's ``JointState.velocity``.
    width : int
        Values per sample: :data:`COMMAND_SAMPLE_WIDTH` or :data:`CURRENTS_SAMPLE_WIDTH`.
    samples : int
        The graph's block size M.
    what : str, optional
        The message's name in the error.

    Returns
    -------
    ndarray, shape (M, width), or None
        The samples, oldest first (a copy); None for an empty velocity (one command held over the block).

    Raises
    ------
    ValueError
        For another number of values than M * width (the reason names both), or a non-finite one.
    """
    x = np.asarray(velocity, dtype=float)
    if x.size == 0:
        return None
    if x.size != width * samples:
        raise ValueError(f"{what} of {x.size / width:g} samples ({x.size} values, {width} per sample), expected "
                         f"{samples}: per-sample commands carry one per sample of the block (block_size M)")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{what}: non-finite per-sample values")
    return x.reshape(samples, width).copy()


def flat_names(spec: Mapping[str, int]) -> list[str]:
    """The JointState names of a single-sample layout.

    Parameters
    ----------
    spec : mapping of str to int
        ``{key: length}``, e.g. :data:`ESTIMATES_SPEC`.

    Returns
    -------
    list of str
        Each element named on its own: ``{'mfc_y': 3, 'law': 1}`` gives
        ``['mfc_y1', 'mfc_y2', 'mfc_y3', 'law']``.
    """
    return list(_flat_names(tuple(spec.items())))


@lru_cache(maxsize=64)
def _flat_names(items: tuple) -> tuple:
    out = []
    for key, n in items:
        out += [key] if n == 1 else [f"{key}{i + 1}" for i in range(n)]
    return tuple(out)


def layout(spec: Mapping[str, int]) -> dict[str, slice]:
    """Where each key of a single-sample layout sits in the message's position array.

    Parameters
    ----------
    spec : mapping of str to int
        ``{key: length}``, e.g. :data:`CURRENTS_SPEC`.

    Returns
    -------
    dict of str to slice
        ``{key: slice}`` into ``position``, in the order of `spec`.
    """
    out, i = {}, 0
    for key, n in spec.items():
        out[key] = slice(i, i + n)
        i += n
    return out


def unpack(spec: Mapping[str, int], names, position) -> dict:
    """The values of a single-sample message in layout `spec`.

    Parameters
    ----------
    spec : mapping of str to int
        ``{key: length}``.
    names, position : sequence
        The message's ``name`` and ``position`` fields (an rclpy or a rosbags JointState).

    Returns
    -------
    dict
        ``{key: float}`` for a length of 1, else ``{key: ndarray}`` (a copy).

    Raises
    ------
    ValueError
        If the names are not ``flat_names(spec)`` (the message says which are missing).
    """
    expected = flat_names(spec)
    if list(names) != expected:
        missing = [n for n in expected if n not in names]
        raise ValueError(f"message does not have the expected names (missing: {missing[:5]})")
    x = np.asarray(position, dtype=float)
    return {k: (x[s.start] if spec[k] == 1 else x[s].copy()) for k, s in layout(spec).items()}


def stamp_ns(msg) -> int:
    """The header stamp of a message.

    Parameters
    ----------
    msg : message with a header
        An rclpy or a rosbags message (``msg.header.stamp.sec``, ``.nanosec``).

    Returns
    -------
    int
        The stamp, ns.
    """
    s = msg.header.stamp
    return int(s.sec) * NS_PER_S + int(s.nanosec)


def sample_ns(n: int, fs: float) -> int:
    """The stamp of sample n.

    Parameters
    ----------
    n : int
        Sample index since sample 0 of the run.
    fs : float
        Sample rate f_s, Hz.

    Returns
    -------
    int
        n / f_s in ns, rounded to the nearest ns (31250 ns per sample at 32 kHz). Every stamp
        of the graph is such a number (sim time in lockstep).
    """
    return int(round(n * NS_PER_S / fs))


def driver_state(status: str) -> str:
    """The state of the current driver in a :data:`DRIVER` message.

    Parameters
    ----------
    status : str
        The message text, ``"armed"`` (also ``"armed: re-armed after ..."``), ``"ramping: <why>"`` or
        ``"disarmed: <why>"``.

    Returns
    -------
    str
        :data:`DRIVER_ARMED`, :data:`DRIVER_RAMPING` or :data:`DRIVER_DISARMED` (the first word).
    """
    return status.split(":", 1)[0].strip()


def driver_rearmed_status(after_ns: int) -> str:
    """The :data:`DRIVER` message of a driver re-armed after block `after_ns`.

    Parameters
    ----------
    after_ns : int
        The stamp of the newest block published before the re-arm, ns: blocks up to it were stepped while
        the driver was tripped, the next one is the first after the re-arm.

    Returns
    -------
    str
        ``"armed: re-armed after block t=<s> s"`` with the stamp's nine decimals (exact ns). A node that
        missed the "ramping" and "disarmed" messages (a latched topic keeps only the last; a stalled
        node sees only that) still tells a re-arm by the text.
    """
    return f"{DRIVER_ARMED}: {driver_rearmed_note(after_ns)}"


def driver_rearmed_note(after_ns: int) -> str:
    """What follows ``"armed: "`` in :func:`driver_rearmed_status`'s message.

    Parameters
    ----------
    after_ns : int
        The stamp of the newest block published before the re-arm, ns (>= 0).

    Returns
    -------
    str
        ``"re-armed after block t=<s> s"``.
    """
    after_ns = max(0, int(after_ns))
    return f"re-armed after block t={after_ns // NS_PER_S}.{after_ns % NS_PER_S:09d} s"


def driver_rearmed_after(status: str) -> int | None:
    """The stamp of :func:`driver_rearmed_status`'s message, ns; None for any other message.

    Parameters
    ----------
    status : str
        A :data:`DRIVER` message's text.

    Returns
    -------
    int or None
        The stamp of the newest block published before the re-arm, ns.
    """
    head = f"{DRIVER_ARMED}: re-armed after block t="
    if not status.startswith(head) or not status.endswith(" s"):
        return None
    whole, _, frac = status[len(head):-2].partition(".")
    if not (whole.isdigit() and len(frac) == 9 and frac.isdigit()):
        return None
    return int(whole) * NS_PER_S + int(frac)


#: Conditioned blocks carry per-sensor counts of invalid raw samples in JointState.velocity (4 values)
#: and the block's validity (1.0 or 0.0) in JointState.effort[0].


# ---------------------------------------------------------------- QoS
#: QoS kinds of the graph as plain data (history, depth, reliability, durability), so that code without
#: rclpy (the bag writer) uses the same numbers; maglev_msgs_py.qos builds the rclpy profiles from it.
#: "data": reliable and deep, so no sample is dropped while a Python subscriber catches up (shared
#: notes: KEEP_LAST queues drop past ~5k msg/s). A reliable KEEP_LAST writer overwrites samples a slow
#: reader has not acknowledged once its history is full, so the depth is also the writer's buffer for
#: recorders and monitors that fall behind: 2000 blocks are about 4 s of lockstep (2 s of real time at
#: 1 kHz) on 2 busy cores. "latched": the last value reaches late joiners (status, references).
QOS_PROFILES = {
    "data": ("keep_last", 2000, "reliable", "volatile"),
    # the data path's subscriptions in real time: latest wins beyond 100 blocks (0.1 s at 1 kHz, the controller's
    # max_age): a node that stalled finds at most that much backlog, not seconds of it
    "data_realtime": ("keep_last", 100, "reliable", "volatile"),
    "latched": ("keep_last", 1, "reliable", "transient_local"),
    # the readers of RECORDER_ACK: latched, but deep, because several holders (the recorder, the experiment's
    # runner) write one topic, and a reader of depth 1 keeps only the newest of what arrived between two takes:
    # one holder's last acknowledgement was lost under another's, and the run waited for it for good
    "acks": ("keep_last", 100, "reliable", "transient_local"),
    # as deep as "data": a recorder that holds the run back (HOLD_WINDOW_BLOCKS) loses no /clock message either; the
    # nodes' own clock subscriptions (rclpy's time source) are best effort, depth 1, and never hold the writer back
    "clock": ("keep_last", 2000, "reliable", "volatile"),
    "diagnostics": ("keep_last", 50, "reliable", "volatile"),  # as diagnostic_updater publishes it
    # the decimated copies (DECIMATED): best effort, so a view that falls behind never holds a node back
    "decimated": ("keep_last", 100, "best_effort", "volatile"),
}

#: Lockstep back-pressure: the blocks a recorder holding the run (:data:`RECORDER_ACK`) may be behind before the plate
#: waits for it, half the "data" writers' history (so a block it has not written is still in every writer's history,
#: however long the recorder is stalled: the plate waits rather than step on).
HOLD_WINDOW_BLOCKS = QOS_PROFILES["data"][1] // 2
