"""What every maglev node shares: the main() wrapper, the executor, raw inputs, sim time and /diagnostics.

A node process reports a value it cannot start with as one line, ``maglev: error: ...``, and
exits with status 2 (:func:`error_exit`); a bad message is counted and reported, never raised
(:class:`Inbox`).
"""
from __future__ import annotations

import faulthandler
import gc
import os
import signal
import sys
import time
from typing import Callable

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, UInt8MultiArray

from . import contract, qos, scheduling
from .decimate import DecimatedCopy

try:
    from rclpy.experimental import EventsExecutor
except ImportError:  # pragma: no cover - older rclpy
    EventsExecutor = None

#: Exit status of a node process that cannot start (a bad parameter or node list).
EXIT_ERROR = 2
#: Wall seconds the spin loop of :func:`run` leaves to the executor between its checks (a signal, the context,
#: the launcher): the longest a stop waits.
SPIN_S = 0.05


def make_executor():
    """EventsExecutor where available (about 4x the message rate of the default one in Python).

    MAGLEV_EXECUTOR=single selects rclpy's SingleThreadedExecutor (for comparisons).
    """
    if os.environ.get("MAGLEV_EXECUTOR") == "single" or EventsExecutor is None:
        return SingleThreadedExecutor()
    return EventsExecutor()


def run(node_factories, args=None) -> int:
    """Create the node(s), spin until SIGINT/SIGTERM, shut down cleanly (exit status 0).

    `node_factories`: one node class (a process per node, as `ros2 run` starts it) or a
    list of them (a container: every node in this process on one executor; see
    maglev_bringup.graph.container). The EventsExecutor's spin() without a timeout never returns to
    Python, so neither rclpy's nor Python's signal handling could stop it; the nodes are spun for
    :data:`SPIN_S` at a time in a loop instead, and Python's handlers (rclpy's are switched off) end
    the loop. A node that cannot start (bad parameter file, a bad MAGLEV_RT_PRIORITY) prints one
    line and exits 2. Once the nodes are built, what they hold is moved out of the garbage
    collector's sight (gc.freeze: no 77 ms full collections while running), SIGUSR1 prints every thread's stack
    (faulthandler: where a node that does not stop is stuck), and MAGLEV_RT_PRIORITY=N
    (1-99) runs the process's threads under SCHED_FIFO (:mod:`maglev_msgs_py.scheduling`). Started by the
    launcher (:data:`~maglev_msgs_py.contract.PARENT_ENV`), the nodes stop as on SIGTERM once the launcher is
    gone, however it ended.
    On the way out each node's ``close()`` runs first (its outputs: bags, files), then rclpy's teardown
    under a watchdog: past :data:`~maglev_msgs_py.contract.TEARDOWN_LIMIT_S` seconds the process prints
    every thread's stack and ends by :data:`~maglev_msgs_py.contract.TEARDOWN_SIGNAL` (exit status
    -SIGALRM), so a stop is bounded even when the middleware's teardown is not.
    """
    factories = list(node_factories) if isinstance(node_factories, (list, tuple)) else [node_factories]
    parent = _launcher_pid()
    try:
        rt_priority = scheduling.from_env()
    except ValueError as exc:
        return error_exit(exc)
    rclpy.init(args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    # SIGUSR1: every thread's stack on stderr, from C (works while the main thread is stuck in rclpy). The launcher
    # sends it to a node that neither SIGINT nor SIGTERM stopped, before SIGKILL.
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    # The teardown's watchdog (see below): SIGALRM prints every thread's stack, then its default action ends us.
    faulthandler.register(contract.TEARDOWN_SIGNAL, all_threads=True, chain=True)
    nodes = []
    executor = None
    try:
        try:
            for factory in factories:
                nodes.append(factory())
        except ValueError as exc:
            return error_exit(exc)
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        # What the nodes built (kernels, scipy, the stages: ~110 000 objects) lives as long as the process; a
        # full collection of it took 77 ms here, a real-time stall the size of 25 blocks at M = 96. Frozen, it
        # is never scanned again: a full collection then sees only what the messages leave behind.
        gc.collect()
        gc.freeze()
        applied, line = scheduling.apply(rt_priority)
        if applied:  # two lines: rclpy ties a call site to one severity (see _LOG_AT)
            nodes[0].get_logger().info(line)
        elif line:
            nodes[0].get_logger().warning(line)
        # The EventsExecutor runs every event in C++ until a wall timer completes the round's future, every
        # SPIN_S, and then returns here (its spin_once leaves C++, checks the context from Python and re-enters at
        # every callback; its spin(), and a timeout, never return while events keep coming, as in lockstep);
        # rclpy's own executor one event at a time.
        if isinstance(executor, SingleThreadedExecutor):
            def spin():
                executor.spin_once(timeout_sec=SPIN_S)
        else:
            rounds = [Future()]
            wall_timer(nodes[0], SPIN_S, lambda: rounds[-1].set_result(True))

            def spin():
                rounds[-1] = Future()
                executor.spin_until_future_complete(rounds[-1], timeout_sec=4 * SPIN_S)
        checked = time.monotonic()
        while not stop:
            spin()
            now = time.monotonic()
            if now - checked > SPIN_S:  # rclpy.ok() at every event cost 5 % of a container's time
                checked = now
                if not rclpy.ok():
                    break
                if parent is not None and os.getppid() != parent:
                    nodes[0].get_logger().error(f"the launcher (pid {parent}) is gone: stopping")
                    break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in reversed(nodes):
            close = getattr(node, "close", None)
            if close is not None:
                try:
                    close()
                except Exception as exc:  # noqa: BLE001 - report, then shut down anyway
                    print(f"maglev: error while closing {node.get_name()}: {exc}", file=sys.stderr)
        # What the nodes wrote is closed; rclpy's teardown gets TEARDOWN_LIMIT_S. Here (rclpy 7.1.6, Fast DDS 2.14)
        # destroy_node after the EventsExecutor's shutdown never returned in two of eight runs of the tests, with
        # the GIL held (no Python handler runs then); a timer signal still ends the process, with its stacks.
        signal.setitimer(signal.ITIMER_REAL, contract.TEARDOWN_LIMIT_S)
        try:
            if executor is not None:
                executor.shutdown()
            for node in reversed(nodes):
                node.destroy_node()
            rclpy.try_shutdown()
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
    return 0


def _launcher_pid() -> int | None:
    """The pid in contract.PARENT_ENV when that launcher started this process, else None (not set, or inherited
    from a launcher that is alive but is not our parent). Read first thing: a launcher that is already gone (it
    was killed while we started) still counts, and the loop of :func:`run` then stops at once."""
    try:
        pid = int(os.environ.get(contract.PARENT_ENV, ""))
    except ValueError:
        return None
    if pid == os.getppid():
        return pid
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return pid  # gone already: we are its orphan
    except PermissionError:
        pass
    return None


def error_exit(exc: BaseException | str) -> int:
    """Print the one line ``maglev: error: <exc>`` on stderr; returns :data:`EXIT_ERROR`."""
    print(f"maglev: error: {' '.join(str(exc).split())}", file=sys.stderr)
    return EXIT_ERROR


def node_main(node_class) -> Callable:
    """The console-script `main` of a node module: runs `node_class` alone in its process.

    The class stays reachable as ``main.node_class``, so a container can host the node
    through the same entry point `ros2 run` uses (maglev_bringup.graph.container).
    """
    def main(args=None) -> int:
        return run(node_class, args)
    main.node_class = node_class
    main.__doc__ = f"Run {node_class.__name__} in this process until SIGINT/SIGTERM."
    return main


def _log_info(logger, text: str) -> None:
    logger.info(text)


def _log_warning(logger, text: str) -> None:
    logger.warning(text)


def _log_error(logger, text: str) -> None:
    logger.error(text)


#: One call site per severity. rclpy ties a call site (file, line, bytecode offset) to the severity of its first
#: log call on a logger and raises ValueError("Logger severity cannot be changed between calls") for another:
#: a shared ``log(text)`` line for a warning and an error of one node kills that node.
_LOG_AT = {"info": _log_info, "warning": _log_warning, "error": _log_error}


#: The digits Throttled's default key leaves out: a message without them is the same fault at another time or
#: value (bytes.translate: 0.09 us for a line of 60 characters, str.translate 1.1 us).
_DIGITS = b"0123456789"
_MAX_KEYS = 64  #: keys a Throttled remembers; beyond, it starts over (a text with a varying word in it)


class Throttled:
    """A log call made at most once per `period` seconds of wall time and key: ``warn = Throttled(logger,
    "warning")``, ``warn(text)``, ``warn(text, key=causes)``.

    For what a node may log at every block (a fault state, a rejected message). rclpy's own
    ``throttle_duration_sec`` throttles only after it has found its caller (``inspect.getframeinfo``,
    ``os.path.realpath``): about 1.5 ms a call here, 41 % of a real-time container's time when the
    controller warned at every step (py-spy, M = 64), which kept the graph behind real time
    and so in the state it warned about. A throttled call here costs a clock read, a dict look-up and,
    without a key, a translation of the text (0.4 us together for a line of 60 characters; python -m timeit).

    The key says what the text is about. A call of another key than those logged within the period is
    logged at once: a new fault is named when it begins, not a period later, or never when it lasted
    less than a period within another's stretch (a stale stretch of 0.4 s within the controller's
    give-up warnings); and faults that alternate log at most once a period each.

    Parameters
    ----------
    logger : rclpy logger
        ``node.get_logger()`` (anything with ``info``, ``warning`` and ``error`` methods).
    level : {"info", "warning", "error"}
        The severity; each has its own call site (see ``_LOG_AT``), so several Throttled of one logger
        may log at different severities.
    period : float
        Seconds between two calls of one key that reach the logger.

    Raises
    ------
    ValueError
        For another `level`.
    """

    def __init__(self, logger, level: str = "warning", period: float = 1.0):
        if level not in _LOG_AT:
            raise ValueError(f"log level must be one of {', '.join(_LOG_AT)}, got {level!r}")
        self.logger, self.level, self.period = logger, level, period
        self._emit = _LOG_AT[level]
        self._last: dict = {}  #: key -> monotonic time of its last call that reached the logger

    def __call__(self, text: str, key=None) -> None:
        """Log `text` unless a call of the same key reached the logger less than `period` ago.

        Parameters
        ----------
        text : str
            The line.
        key : hashable, optional
            What it is about (the controller passes its command's causes); default: `text` without its
            digits, so the same message with other numbers (times, ages, counts) is one key.
        """
        now = time.monotonic()
        if key is None:
            key = text.encode().translate(None, _DIGITS)
        if now - self._last.get(key, -float("inf")) >= self.period:
            if len(self._last) >= _MAX_KEYS:
                self._last.clear()
            self._last[key] = now
            self._emit(self.logger, text)


class BlockClock:
    """A data-path node's clock: in lockstep, sim time taken from the stamps of the blocks it receives.

    With ``use_sim_time`` (the launcher sets it in lockstep) rclpy's time source subscribes every node to
    /clock, and every /clock message (one per block) then wakes every node: an executor event, a Clock
    message object and a clock update each: a fifth to a quarter of a container's step at M = 32, more at
    smaller M (``bench/bench_graph.py --baseline``, docs/performance.md). A block's stamp is the sim time /clock
    carries for it, and a node takes each block anyway; so a BlockClock removes the node's /clock subscription
    and moves the node's ROS clock on to the newest stamp it has received (:meth:`advance`): ``use_sim_time``
    stays true, ``get_clock().now()`` is sim time and timers on sim time fire as with /clock. plate_sim still
    publishes /clock for the tools that subscribe to it (recorders, ``ros2 topic echo /clock``, rqt).

    Without ``use_sim_time`` (real time) the node keeps rclpy's clock (wall time) and :meth:`advance` does
    nothing.

    Parameters
    ----------
    node : rclpy.node.Node
        The node; its ``use_sim_time`` parameter is read once, here.

    Attributes
    ----------
    lockstep : bool
        ``use_sim_time`` was true: the clock follows the stamps.
    ns : int
        Lockstep: the newest stamp received, ns (0 before the first block, as a sim clock before its first
        /clock message).
    """

    def __init__(self, node):
        self.node = node
        self.clock = node.get_clock()
        self.lockstep = bool(node.get_parameter("use_sim_time").value)
        self.ns = 0
        if self.lockstep:  # the time source's own /clock subscription: replaced by the stamps
            for sub in list(node.subscriptions):
                if sub.topic_name == contract.CLOCK:
                    node.destroy_subscription(sub)

    def advance(self, stamp: int) -> None:
        """A block stamped `stamp` (ns) arrived: in lockstep the clock moves on to it (never back)."""
        if self.lockstep and stamp > self.ns:
            self.ns = stamp
            self.clock.set_ros_time_override(Time(nanoseconds=stamp, clock_type=self.clock.clock_type))

    def now_ns(self) -> int:
        """The node's time, ns: the newest stamp received in lockstep (no clock read), wall time otherwise."""
        return self.ns if self.lockstep else self.clock.now().nanoseconds


def decimated_copy(node, topic: str) -> DecimatedCopy:
    """The decimated copy of data topic `topic` that `node` publishes (contract.DECIMATED, qos.DECIMATED)."""
    return DecimatedCopy(node.create_publisher(UInt8MultiArray, contract.DECIMATED[topic], qos.DECIMATED))


def wall_timer(node, period: float, callback):
    """A timer on the steady clock: it ticks in wall time even when the node uses sim time."""
    return node.create_timer(period, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


class Acknowledgements:
    """A holder's acknowledgements on contract.RECORDER_ACK: how far it has everything, for lockstep back-pressure.

    :meth:`advance` publishes when the stamp moved; a wall timer publishes the last one again every
    :data:`~maglev_msgs_py.contract.ACK_REPEAT_S`, so a reader that lost it (its queue overran under another
    holder's acknowledgements, or it joined late) has it again soon: neither the plate nor the experiment's runner
    waits for good for an acknowledgement that was sent once.

    Parameters
    ----------
    node : rclpy.node.Node
        The holder; its full name is the frame_id.
    """

    def __init__(self, node):
        self.node = node
        self.name = node.get_fully_qualified_name()
        self.stamp = -1  #: the newest stamp acknowledged, ns (-1: none yet)
        self.pub = node.create_publisher(Header, contract.RECORDER_ACK, qos.LATCHED)
        self.timer = wall_timer(node, contract.ACK_REPEAT_S, self._repeat)
        self._sent = 0.0

    def advance(self, stamp: int) -> None:
        """Everything up to `stamp` (ns) is had: publish it if it moved."""
        if stamp > self.stamp:
            self.stamp = int(stamp)
            self._publish()

    def _repeat(self) -> None:
        if self.stamp >= 0 and time.monotonic() - self._sent >= 0.5 * contract.ACK_REPEAT_S:
            self._publish()

    def _publish(self) -> None:
        msg = Header(frame_id=self.name)
        msg.stamp.sec, msg.stamp.nanosec = divmod(self.stamp, contract.NS_PER_S)
        self.pub.publish(msg)
        self._sent = time.monotonic()

    def close(self) -> None:
        """Stop acknowledging: the plate stops waiting for this holder at once (it sees the publisher go)."""
        if self.pub is not None:
            self.timer.cancel()
            self.node.destroy_timer(self.timer)
            self.node.destroy_publisher(self.pub)
            self.pub = None


class Diagnostics:
    """Publishes the node's DiagnosticStatus list on /diagnostics once a second and on demand."""

    def __init__(self, node, status: Callable[[], list], period: float = 1.0):
        self.node = node
        self.status = status
        self.pub = node.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, qos.DIAGNOSTICS)
        self.timer = wall_timer(node, period, self.publish)

    def publish(self) -> None:
        """Publish the node's status list now."""
        msg = DiagnosticArray()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.status = list(self.status())
        self.pub.publish(msg)


def joint_state(data: bytes) -> JointState:
    """A JointState from CDR bytes (rclpy's deserialisation: any valid message)."""
    return deserialize_message(data, JointState)


class Inbox:
    """The raw bytes of one JointState subscription, turned into one call.

    The contract's exact layout is decoded in place (``fast``, a codec of
    :mod:`maglev_msgs_py.cdr`); any other message is deserialised and validated
    (``slow``), and one that fails is counted and reported, never raised.

    Parameters
    ----------
    what : str
        What the messages are, for the report ("raw message").
    fast : callable
        ``fast(data) -> tuple | None``: the arguments of `deliver`, or None if `data` is not the
        exact layout.
    slow : callable
        ``slow(msg) -> tuple``: the same from a JointState; raises ValueError with the reason.
    deliver : callable
        Called with the arguments of an accepted message.
    report : callable
        ``report(text)`` for a rejected message ("rejected <what>: <reason>").

    Attributes
    ----------
    rejected : int
        Messages rejected so far.
    last_error : str
        The report of the last rejected message ("" before the first).
    """

    def __init__(self, what: str, fast: Callable, slow: Callable, deliver: Callable, report: Callable):
        self.what, self.fast, self.slow, self.deliver, self.report = what, fast, slow, deliver, report
        self.rejected = 0
        self.last_error = ""

    def __call__(self, data: bytes) -> None:
        args = self.fast(data)
        if args is None:
            try:
                args = self.slow(joint_state(data))
            except ValueError as exc:
                self.rejected += 1
                self.last_error = f"rejected {self.what}: {exc}"
                self.report(self.last_error)
                return
        self.deliver(*args)
