"""The recorder node: real processes, real DDS, bags read back by rosbags and by the independent mcap readers.

- the graph in lockstep with two recorders: one stopped by SIGINT at the end
  (every block from 0 on, same content through rosbags and mcap_ros2,
  metadata.yaml with counts, latched topics transient_local), one stopped by
  SIGTERM at a random moment (holds every message the test node saw before);
- a test publisher at a few kHz: SIGTERM mid-stream loses nothing published
  before the signal, SIGKILL leaves a file that recover_bag rebuilds; the
  rate the recorder sustains is measured (printed with -s);
- refusal to overwrite a bag; one-line read_bag errors; the pure helpers.
"""
from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from graph_harness import GraphProcess, TestNode, ros_env, unique_domain_id

from maglev_bringup.results import bag
from maglev_msgs_py import contract

NS_PER_S = 1_000_000_000
BLOCK_NS = 1_000_000  # M / f_s = 32 / 32000 s
FIRST_STAMP = 31 * NS_PER_S // 32000  # block 0: its newest sample, n = M - 1


class Recorder:
    """The recorder as its own process (`python -m maglev_bringup.graph.recorder`)."""

    def __init__(self, domain_id: int, path: Path, *args: str):
        self.path = path
        argv = [sys.executable, "-m", "maglev_bringup.graph.recorder", "--ros-args", "-r",
                f"__ns:={contract.NAMESPACE}", "-p", f"bag:={path}", *args]
        self.proc = subprocess.Popen(argv, env=ros_env(domain_id), stdin=subprocess.DEVNULL,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for raw in iter(self.proc.stdout.readline, b""):
            self.lines.append(raw.decode("utf-8", "replace").rstrip())

    def output(self) -> str:
        return "\n".join(self.lines)

    def stop(self, sig=signal.SIGINT, timeout=20.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            code = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise AssertionError(f"recorder did not stop within {timeout} s after {sig!r}:\n{self.output()}")
        self._reader.join(5)
        return code

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *_):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        if exc_type is not None:
            print(f"----- recorder {self.path}:\n{self.output()}", file=sys.stderr)


def recorder_subscribed(t: TestNode, topic: str, count: int = 1) -> bool:
    subs = t.node.get_subscriptions_info_by_topic(topic)
    return sum(1 for s in subs if s.node_name.startswith("recorder")) >= count


def stamp(msg) -> int:
    return msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec


def mcap_messages(path: Path):
    """(topic, log_time_ns, decoded message) through mcap + mcap-ros2-support (independent of rosbags)."""
    import warnings
    with warnings.catch_warnings():  # its module docstring warns about mcap_ros1 on import
        warnings.simplefilter("ignore", DeprecationWarning)
        from mcap_ros2.reader import read_ros2_messages
    files = sorted(path.glob("*.mcap"))
    assert len(files) == 1, files
    return [(m.channel.topic, m.log_time_ns, m.ros_msg) for m in read_ros2_messages(str(files[0]))]


def summary_line(rec: Recorder) -> str:
    return next((ln for ln in rec.lines if "recorded " in ln and " messages on " in ln), "")


# ---------------------------------------------------------------- the graph


@pytest.mark.graph
def test_recording_the_lockstep_graph(tmp_path):
    dom = unique_domain_id()
    stop_at = 2.0
    bag_a, bag_b = tmp_path / "a", tmp_path / "b"
    overrides = {"plate_sim.autostart": False, "plate_sim.stop_at": stop_at}
    with Recorder(dom, bag_a, "-p", "use_sim_time:=true") as rec_a, \
            Recorder(dom, bag_b, "-r", "__node:=recorder_b") as rec_b, \
            GraphProcess(mode="lockstep", overrides=overrides, domain_id=dom, args=["--container"]) as graph, \
            TestNode(dom) as t:  # one container: the recorders are what is tested, and it steps twice as fast
        from sensor_msgs.msg import JointState
        from maglev_msgs_py import qos
        seen = t.subscribe_collect(contract.CURRENTS, JointState, qos.DATA)
        graph.wait_ready(t, timeout=90)
        t.wait_for(lambda: recorder_subscribed(t, contract.CURRENTS, 2), 30, "both recorders subscribed",
                   detail=lambda: rec_a.output() + rec_b.output())
        time.sleep(0.5)  # matching of the other topics
        ok, msg = t.call_trigger(f"{contract.NAMESPACE}/{contract.PLATE_NODE}/start")
        assert ok, msg
        t_run = time.monotonic()
        # SIGTERM to recorder B at an arbitrary moment while blocks flow
        n_term = random.randint(100, 1000)
        t.wait_for(lambda: len(seen) >= n_term, 60, f"{n_term} control steps")
        before = {stamp(m) for m in list(seen)}
        assert rec_b.stop(signal.SIGTERM) == 0, rec_b.output()
        n_expected = int(round(stop_at * NS_PER_S / BLOCK_NS))
        t.wait_for(lambda: len(seen) >= n_expected, 90, f"{n_expected} control steps")
        run_s = time.monotonic() - t_run
        time.sleep(0.5)
        t0 = time.monotonic()
        assert rec_a.stop(signal.SIGINT) == 0, rec_a.output()
        stop_s = time.monotonic() - t0
        seen_stamps = [stamp(m) for m in list(seen)]

    # recorder B: everything the test node saw before the SIGTERM is in the bag, readable
    got_b = {stamp(m) for _, _, m in bag.read_bag(bag_b, [contract.CURRENTS])}
    assert before and before <= got_b, f"missing after SIGTERM: {sorted(before - got_b)[:10]}"
    assert f"to {bag_b}" in summary_line(rec_b)

    # recorder A: every block from 0 on, nothing lost, nothing repeated (a block the plate republished after a
    # lockstep timeout, e.g. the first one on a busy machine, is recorded as often as it was sent)
    republished = "republishing" in graph.output()
    assert stop_s < 5.0
    line = summary_line(rec_a)
    assert line, rec_a.output()
    ours = list(bag.read_bag(bag_a))
    counts = Counter(topic for topic, _, _ in ours)
    assert f"recorded {len(ours)} messages on {len(counts)} topics to {bag_a}" in line
    for topic in (contract.RAW, contract.CONDITIONED, contract.ESTIMATES, contract.COMMAND, contract.CURRENTS,
                  contract.PLATE_STATE):
        stamps = [stamp(m) for tp, _, m in ours if tp == topic]
        assert stamps[0] == FIRST_STAMP, (topic, stamps[:3])
        unique = sorted(set(stamps))
        assert len(unique) >= n_expected, (topic, len(unique))
        assert len(stamps) == len(unique) or (republished and len(stamps) - len(unique) <= 10), (topic, len(stamps))
        diffs = {b - a for a, b in zip(unique, unique[1:])}
        assert diffs == {BLOCK_NS}, (topic, sorted(diffs)[:5])
    assert set(seen_stamps) <= {stamp(m) for tp, _, m in ours if tp == contract.CURRENTS}
    for topic in (contract.CLOCK, contract.ACTIVE_LAW, contract.FAULTS, contract.DIAGNOSTICS):
        assert counts[topic] >= 1, topic
    print(f"\ngraph: {len(ours)} messages on {len(counts)} topics in {run_s:.1f} s of lockstep "
          f"({len(ours) / run_s:.0f} msg/s, {n_expected / run_s:.0f} control steps/s) recorded, none lost")

    # bag timestamps are receive times on the recorder's sim clock: in order, and within the run's sim time.
    # How far a receive time lags its sample depends on the load (the recorder's /clock may run behind or ahead
    # of a backlog of data), so it is not asserted here.
    cur = [(ts, stamp(m)) for tp, ts, m in ours if tp == contract.CURRENTS]
    assert all(a[0] <= b[0] for a, b in zip(cur, cur[1:]))
    assert all(0 <= ts <= cur[-1][1] + 10 ** 9 for ts, _ in cur), "receive times are sim times of the run"

    # the independent reader sees the same messages
    theirs = mcap_messages(bag_a)
    assert Counter(topic for topic, _, _ in theirs) == counts
    a = [(ts, stamp(m), list(m.position), list(m.name)) for tp, ts, m in ours if tp == contract.CURRENTS]
    b = [(ts, stamp(m), list(m.position), list(m.name)) for tp, ts, m in theirs if tp == contract.CURRENTS]
    assert a == b

    # metadata.yaml: every topic with its count, type and the publishers' QoS
    import yaml
    meta = yaml.safe_load((bag_a / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == [f"{bag_a.name}.mcap"]
    listed = {e["topic_metadata"]["name"]: e for e in meta["topics_with_message_count"]}
    assert {k: v["message_count"] for k, v in listed.items()} == dict(counts)
    assert meta["message_count"] == len(ours)
    assert listed[contract.CURRENTS]["topic_metadata"]["type"] == "sensor_msgs/msg/JointState"
    assert listed[contract.ACTIVE_LAW]["topic_metadata"]["offered_qos_profiles"][0]["durability"] == "transient_local"
    data_qos = listed[contract.CURRENTS]["topic_metadata"]["offered_qos_profiles"][0]
    assert (data_qos["reliability"], data_qos["durability"], data_qos["depth"]) == \
        ("reliable", "volatile", contract.QOS_PROFILES["data"][1])
    assert bag.bag_info(bag_a)[contract.CLOCK] == ("rosgraph_msgs/msg/Clock", counts[contract.CLOCK])


@pytest.mark.graph
def test_a_stalled_recorder_of_the_run_holds_the_plate_back_and_its_bag_is_whole_and_equals_the_simulator(tmp_path):
    """Back-pressure: recorder A (hold) is SIGSTOPped far longer than the writers' history lasts (2000 blocks, about
    a second of a container's lockstep), then SIGCONT: the plate waited for it, nothing is lost, and the bag's
    trajectory is the in-process simulator's. Recorder B (hold) gets SIGTERM while the plate steps at full speed
    and A works off its backlog: it ends (a generous timeout; the time is printed), its bag closed and readable by
    the independent mcap reader, and the plate no longer waits for it."""
    import json

    from diagnostic_msgs.msg import DiagnosticArray
    from trajectory_msgs.msg import JointTrajectory

    from maglev_bringup.offline.simulation import simulate
    from maglev_bringup.results.completeness import check_blocks
    from maglev_bringup.scenarios import load
    from maglev_msgs_py import convert, qos
    scenario, law = load("lift_off"), "mfc_v"
    stop_at = scenario.duration
    n_blocks = int(round(stop_at * NS_PER_S / BLOCK_NS))
    dom = unique_domain_id()
    bag_a, bag_b = tmp_path / "a", tmp_path / "b"
    overrides = {"plate_sim.autostart": False, "plate_sim.stop_at": stop_at, "controller.law": law}
    hold = ("-p", "hold:=true", "-p", "use_sim_time:=true")
    with Recorder(dom, bag_a, *hold) as rec_a, Recorder(dom, bag_b, *hold, "-r", "__node:=recorder_b") as rec_b, \
            GraphProcess(mode="lockstep", overrides=overrides, domain_id=dom, args=["--container"]) as graph, \
            TestNode(dom) as t:
        diags = t.subscribe_collect(contract.DIAGNOSTICS, DiagnosticArray, qos.DIAGNOSTICS)
        from std_msgs.msg import Header
        acks = t.subscribe_collect(contract.RECORDER_ACK, Header, qos.ACKS)

        def written(recorder: str) -> int:
            return max((a.stamp.sec * NS_PER_S + a.stamp.nanosec for a in list(acks) if a.frame_id == recorder),
                       default=-1)

        def plate(key: str):
            for arr in reversed(list(diags)):
                for st in arr.status:
                    if st.name == "maglev/plate_sim":
                        return {kv.key: kv.value for kv in st.values}.get(key)
            return None
        graph.wait_ready(t, timeout=90)
        t.wait_for(lambda: recorder_subscribed(t, contract.CURRENTS, 2), 30, "both recorders subscribed",
                   detail=lambda: rec_a.output() + rec_b.output())
        wp = scenario.trajectory().waypoints
        ref = t.publisher(contract.REFERENCE, JointTrajectory, qos.REFERENCE)
        ref.publish(convert.trajectory_to_msg(wp.t, wp.pos, wp.vel, wp.acc))
        t.wait_for(lambda: t.node.count_subscribers(contract.REFERENCE) >= 1, 30, "controller subscribed")
        time.sleep(0.5)  # matching of the other topics, the latched reference
        ok, msg = t.call_trigger(f"{contract.NAMESPACE}/{contract.PLATE_NODE}/start")
        assert ok, msg
        t.wait_for(lambda: float(plate("sim_time") or 0) > 0.0, 60, "the plate stepping")
        rec_a.proc.send_signal(signal.SIGSTOP)
        try:
            t.wait_for(lambda: int(plate("held_by_recorders") or 0) >= 1, 60, "the plate held by recorder A")
            held_at = float(plate("sim_time"))
            time.sleep(4.0)  # stalled on purpose: no block may be lost meanwhile
            assert float(plate("sim_time")) == held_at, "the plate waits while the recorder is stopped"
        finally:
            rec_a.proc.send_signal(signal.SIGCONT)
        t0 = time.monotonic()
        assert rec_b.stop(signal.SIGTERM, timeout=60.0) == 0, rec_b.output()
        term_s = time.monotonic() - t0
        t.wait_for(lambda: plate("state") == "finished", 240, "the run to its end",
                   detail=lambda: f"plate at t={plate('sim_time')} s, {plate('state')}")
        # the plate ends up to HOLD_WINDOW_BLOCKS ahead of A: A says when it has written the last block
        t.wait_for(lambda: written(f"{contract.NAMESPACE}/recorder") >= round(stop_at * NS_PER_S), 240,
                   "recorder A to write the last block", detail=lambda: f"written {written('/maglev/recorder')}")
        assert rec_a.stop(signal.SIGINT) == 0, rec_a.output()
        print(f"\nplate held at t={held_at:.3f} s ({int(held_at * 1e3)} of {n_blocks} blocks) while recorder A was "
              f"stopped; recorder B ended {term_s:.2f} s after SIGTERM with A working off its backlog")

    # recorder A: whole, and the trajectory is the simulator's
    check = check_blocks(bag_a, until_ns=n_blocks * BLOCK_NS)
    assert check.whole, check.lines()
    assert "lost" not in rec_a.output()
    cond, cur = {}, {}
    for topic, _, m in bag.read_bag(bag_a, [contract.CONDITIONED, contract.CURRENTS]):
        if topic == contract.CONDITIONED:
            cond[stamp(m)] = np.asarray(m.position).reshape(-1, len(contract.CONDITIONED_NAMES))[-1, :3]
        else:
            cur[stamp(m)] = contract.unpack(contract.CURRENTS_SPEC, m.name, m.position)["i"]
    stamps = sorted(cond)[:n_blocks]
    assert len(stamps) == n_blocks and sorted(cur)[:n_blocks] == stamps
    log = simulate(scenario, law=law).arrays()
    np.testing.assert_allclose(np.array([cond[s] for s in stamps]), log["y"][:n_blocks], rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.array([cur[s] for s in stamps]), log["currents"][:n_blocks], rtol=0, atol=1e-9)
    blocks = json.loads(bag.bag_custom(bag_a)[bag.BLOCKS_KEY])
    assert blocks[contract.CURRENTS]["lost"] == 0 and blocks[contract.CURRENTS]["count"] >= n_blocks

    # recorder B: closed after SIGTERM, the same messages through rosbags and the independent mcap reader
    assert f"to {bag_b}" in summary_line(rec_b)
    ours = Counter(topic for topic, _, _ in bag.read_bag(bag_b))
    assert Counter(topic for topic, _, _ in mcap_messages(bag_b)) == ours and ours[contract.CURRENTS] > 0


# ---------------------------------------------------------------- a publisher of our own


def _publish(pub, rate: float, n: int, stamps: list, stop: threading.Event):
    from sensor_msgs.msg import JointState
    t0 = time.monotonic()
    for k in range(n):
        if stop.is_set():
            return
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * 1000, NS_PER_S)
        m.name = ["k"]
        m.position = [float(k)]
        pub.publish(m)
        stamps.append(k)
        dt = t0 + (k + 1) / rate - time.monotonic()
        if dt > 0:
            time.sleep(dt)


@pytest.mark.graph
def test_sigterm_and_sigkill_while_publishing(tmp_path):
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from maglev_msgs_py import qos
    dom = unique_domain_id()
    topic = f"{contract.NAMESPACE}/test/stream"  # not in the contract: found by discovery
    rate = 4000.0
    with TestNode(dom) as t, Recorder(dom, tmp_path / "term", "-r", "__node:=recorder_term", "-p",
                                      "compression:=zstd") as rec_t, \
            Recorder(dom, tmp_path / "kill", "-r", "__node:=recorder_kill", "-p", "flush_period:=0.2") as rec_k:
        pub = t.publisher(topic, JointState, qos.DATA)
        latched = t.publisher(f"{contract.NAMESPACE}/test/latched", String,
                              QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        latched.publish(String(data="hello"))
        t.wait_for(lambda: pub.get_subscription_count() >= 2, 30, "both recorders subscribed to the stream",
                   detail=lambda: rec_t.output() + rec_k.output())
        # parameters, as `ros2 param set` sends them
        ok, reason = t.set_param("recorder_term", "bag", "elsewhere")
        assert not ok and "read-only" in reason
        ok, reason = t.set_param("recorder_term", "topics", ["maglev/test"])
        assert not ok and "absolute" in reason, reason
        ok, reason = t.set_param("recorder_term", "topics", [f"{contract.NAMESPACE}/test"])
        assert ok, reason
        assert "(absolute names)" in t.describe_param("recorder_term", "topics").description
        time.sleep(0.3)
        published: list[int] = []
        stop = threading.Event()
        th = threading.Thread(target=_publish, args=(pub, rate, 100_000, published, stop), daemon=True)
        t_start = time.monotonic()
        th.start()
        time.sleep(random.uniform(1.5, 2.5))
        before_kill = len(published)
        rec_k.proc.send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        time.sleep(random.uniform(0.0, 0.5))
        before_term = len(published)  # published before the signal: all must be in the bag
        t_term = time.monotonic()
        assert rec_t.stop(signal.SIGTERM) == 0, rec_t.output()
        stop.set()
        th.join(5)
        rec_k.proc.wait(5)
    elapsed = t_term - t_start

    got = [int(m.position[0]) for _, _, m in bag.read_bag(tmp_path / "term", [topic])]
    assert set(range(before_term)) <= set(got), f"lost {sorted(set(range(before_term)) - set(got))[:10]}"
    assert got == sorted(got) and len(got) == len(set(got))
    info = bag.bag_info(tmp_path / "term")
    assert info[f"{contract.NAMESPACE}/test/latched"] == ("std_msgs/msg/String", 1)
    theirs = Counter(tp for tp, _, _ in mcap_messages(tmp_path / "term"))
    assert theirs == {k: n for k, (_, n) in info.items()}
    print(f"\nrecorder sustained {before_term / elapsed:.0f} msg/s on one topic for {elapsed:.1f} s "
          f"(offered {rate:.0f}/s), nothing lost")

    # SIGKILL: no metadata.yaml; read_bag says what to do; recover_bag keeps all but the last flush period
    with pytest.raises(bag.BagError) as err:
        bag.read_bag(tmp_path / "kill")
    assert "not closed" in str(err.value) and "recover" in str(err.value) and "\n" not in str(err.value)
    out, n = bag.recover_bag(tmp_path / "kill")
    recovered = [int(m.position[0]) for tp, _, m in bag.read_bag(out, [topic])]
    must = int(before_kill - 1.5 * rate)  # flush_period 0.2 s, plus generous scheduling slack
    assert set(range(max(0, must))) <= set(recovered), (len(recovered), before_kill)
    assert n >= len(recovered)
    assert rec_k.proc.returncode == -signal.SIGKILL and t_kill > t_start


def test_refuses_to_overwrite_a_bag(tmp_path):
    existing = tmp_path / "old"
    existing.mkdir()
    (existing / "keep.txt").write_text("precious")
    dom = unique_domain_id()
    with Recorder(dom, existing) as rec:
        code = rec.proc.wait(30)
        rec._reader.join(5)
    assert code == 2, rec.output()
    assert f"bag {existing} already exists: refusing to overwrite it" in rec.output()
    assert os.listdir(existing) == ["keep.txt"]
    with pytest.raises(bag.BagError, match="refusing to overwrite"):
        bag.BagWriter(existing)


# ---------------------------------------------------------------- the pure helpers


def _write_small_bag(path: Path, n: int = 5, close: bool = True) -> bag.BagWriter:
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    String = store.types["std_msgs/msg/String"]
    w = bag.BagWriter(path)
    w.connect("/maglev/x", "std_msgs/msg/String", [bag.profile_qos("latched")])
    for k in range(n):
        w.write("/maglev/x", 1000 + k, store.serialize_cdr(String(data=f"m{k}"), "std_msgs/msg/String"))
    if close:
        w.close()
    return w


def test_read_bag_errors_are_one_clear_line(tmp_path):
    def error(path, topics=None) -> str:
        with pytest.raises(bag.BagError) as exc:
            bag.read_bag(path, topics)  # raises at the call, not at the first iteration
        text = str(exc.value)
        assert "\n" not in text
        return text

    assert "no bag at" in error(tmp_path / "nowhere") and "does not exist" in error(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    assert "metadata.yaml is missing" in error(tmp_path / "empty")
    _write_small_bag(tmp_path / "ok")
    text = error(tmp_path / "ok", ["/maglev/allocator/currents", "/maglev/x"])
    assert "has no topic /maglev/allocator/currents (it has: /maglev/x)" in text
    assert [(tp, ts, m.data) for tp, ts, m in bag.read_bag(tmp_path / "ok", "/maglev/x")][:2] == \
        [("/maglev/x", 1000, "m0"), ("/maglev/x", 1001, "m1")]
    (tmp_path / "ok" / "ok.mcap").write_bytes(b"garbage")
    assert "cannot read bag" in error(tmp_path / "ok")


def test_recover_a_bag_left_by_a_hard_kill(tmp_path):
    w = _write_small_bag(tmp_path / "k", n=5, close=False)
    w.flush()
    w.write("/maglev/x", 5000, b"\0\1\0\0" + b"\5\0\0\0late\0" + b"\0" * 3)  # never flushed: lost
    w._writer.storage.bio.flush()  # the partial chunk is not in the file, the flushed one is
    out, n = bag.recover_bag(tmp_path / "k")
    assert n == 5
    assert [m.data for _, _, m in bag.read_bag(out)] == [f"m{k}" for k in range(5)]
    assert bag.bag_info(out) == {"/maglev/x": ("std_msgs/msg/String", 5)}
    import yaml
    meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["topics_with_message_count"][0]["topic_metadata"]["offered_qos_profiles"][0]["durability"] == \
        "transient_local"


def test_helpers_match_the_contract():
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from maglev_msgs_py import qos
    assert bag.type_name(JointState) == "sensor_msgs/msg/JointState" == bag.type_name(JointState())
    assert bag.message_class("sensor_msgs/msg/JointState") is JointState
    for kind, profile in (("data", qos.DATA), ("latched", qos.LATCHED), ("clock", qos.CLOCK),
                          ("diagnostics", qos.DIAGNOSTICS)):
        assert bag.qos_from_profile(profile) == bag.profile_qos(kind), kind
    for topic, (name, _) in bag.KNOWN_TOPICS.items():
        assert bag.known_type(name) and bag.message_class(name) is not None, topic
    assert bag.topic_selected("/maglev/plate/raw", bag.DEFAULT_TOPICS)
    assert bag.topic_selected("/clock", bag.DEFAULT_TOPICS)
    assert not bag.topic_selected("/maglevx/a", bag.DEFAULT_TOPICS)
    assert not bag.topic_selected("/rosout", bag.DEFAULT_TOPICS)
    assert bag.check_topic_patterns(["/maglev", "/clock"]) is None
    assert "absolute" in bag.check_topic_patterns(["maglev"])
    best = bag.qos_from_profile(QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT))
    assert bag.subscription_qos([bag.profile_qos("data"), best], 50) == \
        {"history": "keep_last", "depth": 50, "reliability": "best_effort", "durability": "volatile"}
    assert bag.subscription_qos([bag.profile_qos("latched")])["durability"] == "transient_local"
    found = bag.make_qos("unknown", 0, "reliable", "volatile")  # as discovery reports a qos.DATA publisher
    assert bag.complete_offered(contract.CURRENTS, found) == bag.profile_qos("data")
    assert bag.complete_offered("/other", found) == found
    assert bag.complete_offered(contract.ACTIVE_LAW, found) == found  # not what the contract says: as found
    text = bag.qos_yaml([bag.profile_qos("latched")])
    assert "durability: transient_local" in text and "sec: 9223372036" in text
    assert bag.default_bag_path().startswith("bags/maglev_")


# ---------------------------------------------------------------- whether a bag is whole


def _write_run_bag(path: Path, n_blocks: int, cut: range = range(0)) -> None:
    """A bag as an experiment's recorder writes it: the run's description, commands and currents for n_blocks
    blocks (1 ms apart), with the blocks of `cut` cut out of the currents after the recorder counted them."""
    import json

    from rosbags.typesys import Stores, get_typestore

    from maglev_msgs_py import cdr
    store = get_typestore(Stores.ROS2_JAZZY)
    String = store.types["std_msgs/msg/String"]
    info = {"experiment": "lift_off", "law": "mfc_v", "duration": (n_blocks - 1) * BLOCK_NS * 1e-9,
            "evaluation": [0.0, (n_blocks - 1) * 1e-3], "fault_time": None}
    command = cdr.ValuesCodec(contract.command_spec("v"))
    currents = cdr.ValuesCodec(contract.CURRENTS_SPEC)
    w = bag.BagWriter(path)
    w.connect(contract.EXPERIMENT, "std_msgs/msg/String", [bag.profile_qos("latched")])
    w.write(contract.EXPERIMENT, 0, store.serialize_cdr(String(data=json.dumps(info)), "std_msgs/msg/String"))
    for topic in (contract.COMMAND, contract.CURRENTS):
        w.connect(topic, "sensor_msgs/msg/JointState", [bag.profile_qos("data")])
    for k in range(n_blocks):
        s = k * BLOCK_NS
        w.write(contract.COMMAND, s, command.encode(s, np.full(sum(contract.command_spec("v").values()), 1e-6)))
        data = currents.encode(s, np.zeros(sum(contract.CURRENTS_SPEC.values())))
        if k in cut:  # counted by the recorder, not in the file: what a gap cut out of a bag looks like
            w.blocks[contract.CURRENTS][0] += 1
        else:
            w.write(contract.CURRENTS, s, data)
    w.set_custom(bag.BLOCKS_KEY, w.blocks_summary())
    w.close()


def test_an_incomplete_bag_names_the_topic_and_the_span_and_analyze_refuses_it_unless_allowed(tmp_path, capsys):
    from maglev_bringup.cli import main
    from maglev_bringup.errors import BagError
    from maglev_bringup.results.completeness import check_blocks
    from maglev_bringup.results.runs import load_run

    _write_run_bag(tmp_path / "whole", 300)
    check = check_blocks(tmp_path / "whole")
    assert check.whole and check.blocks == {contract.COMMAND: 300, contract.CURRENTS: 300}, check.lines()
    assert main(["bag", "check", str(tmp_path / "whole")]) == 0
    assert "whole: 300 blocks on each of 2 block topics, t=0.000000 to 0.299000 s" in capsys.readouterr().out

    _write_run_bag(tmp_path / "cut", 300, cut=range(120, 170))
    check = check_blocks(tmp_path / "cut")
    assert not check.whole
    assert check.lines() == [f"{contract.CURRENTS} misses 50 blocks, t=0.120000 to 0.169000 s",
                             f"{contract.CURRENTS}: the recorder wrote 300 messages, the bag has 250"]
    assert main(["bag", "check", str(tmp_path / "cut")]) == 1
    out = capsys.readouterr().out
    assert f"INCOMPLETE: {contract.CURRENTS} misses 50 blocks, t=0.120000 to 0.169000 s (and 1 more)" in out
    main(["bag", "info", str(tmp_path / "cut")])
    assert "INCOMPLETE" in capsys.readouterr().out  # info says it too (and exits 0)

    # the end of a run missing on every topic: the run's duration says where it should end
    _write_run_bag(tmp_path / "short", 300)
    check = check_blocks(tmp_path / "short", until_ns=400 * BLOCK_NS)  # a run of 400 blocks: the last at 0.399 s
    assert [g.line() for g in check.gaps] == [f"{t} misses 100 blocks, t=0.300000 to 0.399000 s"
                                              for t in sorted((contract.COMMAND, contract.CURRENTS))]

    with pytest.raises(BagError) as exc:
        load_run(tmp_path / "cut")
    assert f"is incomplete: {contract.CURRENTS} misses 50 blocks, t=0.120000 to 0.169000 s" in str(exc.value)
    assert "--allow-gaps" in str(exc.value) and "\n" not in str(exc.value)
    assert main(["analyze", str(tmp_path / "cut")]) == 2
    assert "maglev: error: bag" in capsys.readouterr().err
    run = load_run(tmp_path / "cut", allow_gaps=True)
    assert run["missing"][0].startswith(f"{contract.CURRENTS} misses 50 blocks")
    assert len(run["t"]) == 250, "metrics over the steps the bag holds"
    assert main(["analyze", str(tmp_path / "cut"), "--allow-gaps", "--out", str(tmp_path / "report")]) == 0
    assert "INCOMPLETE BAG (--allow-gaps): /maglev/allocator/currents misses 50 blocks" in capsys.readouterr().out
    assert "INCOMPLETE BAG (blocks missing): lift_off/mfc_v" in (tmp_path / "report" / "report.md").read_text()
