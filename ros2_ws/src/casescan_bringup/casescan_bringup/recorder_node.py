"""Recorder node ``casescan_recorder``: the session topics into a rosbag2 with MCAP storage.

Subscriptions are raw (``raw=True``): the serialized CDR bytes go into the bag as received, no
deserialise/reserialise. They live on a node of their own that no executor spins: a taker
thread takes everything that arrived on them every :data:`TAKE_PERIOD` s (one executor
wake-up per message cost about 0.2 ms of Python, and a session sends four to five messages per
simulated frame). A writer thread drains a queue bounded in bytes; the bag is flushed
(chunk closed, file flushed) every ``flush_period`` s, so a SIGKILL loses at most that much
(``casescan-report`` recovers an unclosed bag). PointCloud2 messages whose declared sizes do not
match their data are stored anyway, counted and reported.

Stop (SIGINT, SIGTERM, SIGHUP): the recorder first *drains*, then closes the bag
(``metadata.yaml`` written) and writes the summary file. In flight at the signal are the
messages their publishers had written before it (DDS source timestamp not later than the
signal) that have not been taken yet: in the reader's queue, in transit, or being repaired by
the reliable protocol. The recorder keeps taking messages until none written before the signal
has arrived for ``drain_quiet`` s, at most ``drain_timeout`` s (a second signal stops at
once); messages written after the signal that arrive meanwhile are recorded too.

Full disk: before every message the writer checks that ``min_free_bytes`` plus what closing the
bag needs would stay free on the bag's file system. When not, the recorder stops recording,
closes the bag (readable, ``metadata.yaml`` written), writes the summary (``disk_full``) and
exits with code :data:`~casescan_bringup.core.bag.EXIT_DISK_FULL` (3); the session runner then
stops the scan and says the disk is full.

Receive times are the node clock's: with ``use_sim_time:=true`` the simulated time of
``/clock`` (messages that arrive before the first clock message get its time).

Parameters: ``bag_path``, ``topics``, ``types``, ``latched_topics``, ``best_effort_topics``,
``depth``, ``flush_period``, ``max_queue_bytes``, ``min_free_bytes``, ``status_period``,
``drain_quiet``, ``drain_timeout``, ``summary_file``. Publishes ``recorder/status``
(std_msgs/String, JSON).
"""
from __future__ import annotations

import errno
import json
import math
import os
import queue
import resource
import struct
import sys
import threading
import time
from datetime import datetime
from pathlib import Path
from typing import Any, Optional

import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from std_msgs.msg import String

from casescan_common.clock import uses_sim_time
from casescan_common.core.params import ParamSpec
from casescan_common.node import run_node
from casescan_common.params import declare_parameters

from .conversions import message_class, qos_of, typestore_for
from .core.bag import EXIT_DISK_FULL, SESSION_TOPICS, BagWriter, TopicSpec
from .core.cloud import cloud_problem
from .errors import BringupError, DiskFull, RecorderError

CLOUD_TYPE = 'sensor_msgs/msg/PointCloud2'
_STOP = object()
#: Default of ``min_free_bytes``: 64 MiB, about 7 s of the scanner's full rate (480,000
#: points/s x 20 bytes per point = 9.6 MB/s in the bag; the MCAP records add < 0.1 %). Closing
#: the bag needs far less (the pending chunk of at most 1 MiB plus one message, the summary of
#: about 150 bytes per chunk written, ``metadata.yaml``: reserved on top, see
#: :meth:`~casescan_bringup.core.bag.BagWriter.close_reserve`); the margin is for the other
#: writers on the same disk (the session's logs, the report) and for whatever else fills it.
MIN_FREE_BYTES = 64 * 2**20
#: Default of ``drain_quiet``, s. Measured (tests/reliability/test_shutdown.py, 2 cores at load
#: 15-23, 30 clouds of 240 kB in flight at the signal): the messages written before the signal
#: kept arriving up to 3.0 s after it, never more than 0.17 s apart; 1 s is six times that gap.
DRAIN_QUIET = 1.0

#: Period of the taker thread, s: at the session's highest rate (time_scale 0, about 4,000
#: messages/s) a take round finds ~40 messages, far below the subscriptions' history depth.
TAKE_PERIOD = 0.01


def _rss_mb() -> float:
    """Resident set size of this process, MiB (current, from /proc; peak as fallback)."""
    try:
        with open('/proc/self/statm') as f:
            return int(f.read().split()[1]) * os.sysconf('SC_PAGE_SIZE') / 2**20
    except (OSError, ValueError, IndexError):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


#: The recorder's parameters (declared from this table; docs/parameters/recorder.md is
#: generated from it: python tools/gen_param_docs.py).
PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('bag_path', '', 'bag directory to create (must not exist); empty: '
              'casescan_<date>_<time> in the working directory', read_only=True),
    ParamSpec('topics', [t.name for t in SESSION_TOPICS],
              'topics to record (relative names resolve in the node namespace)',
              read_only=True),
    ParamSpec('types', [t.msgtype for t in SESSION_TOPICS],
              'message type of each topic, pkg/msg/Type, same order as topics', read_only=True),
    ParamSpec('latched_topics',
              [t.name for t in SESSION_TOPICS if t.durability == 'transient_local'],
              'topics subscribed transient_local (latched publishers)', read_only=True),
    ParamSpec('best_effort_topics',
              [t.name for t in SESSION_TOPICS if t.reliability == 'best_effort'],
              'topics subscribed best_effort (all others reliable)', read_only=True),
    ParamSpec('depth', 1000, 'subscription history depth of the volatile topics', (1, 100000),
              read_only=True),
    ParamSpec('flush_period', 0.5, 'close the MCAP chunk and flush the file at least this '
              'often, s', (0.01, 60.0)),
    ParamSpec('max_queue_bytes', 512 * 2**20, 'bound of the write queue, bytes; messages '
              'beyond it are dropped and counted', (2**20, 2**34)),
    ParamSpec('min_free_bytes', MIN_FREE_BYTES, 'bytes that must stay free on the file system '
              'of the bag besides what closing the bag needs; when a message would eat into '
              'them the recorder closes the bag (readable) and exits with code 3 (disk full). '
              'Default 64 MiB = about 7 s at 480,000 points/s (9.6 MB/s)', (0, 2**40)),
    ParamSpec('status_period', 1.0, 'period of recorder/status, s', (0.05, 60.0),
              read_only=True),
    ParamSpec('drain_quiet', DRAIN_QUIET, 'at a stop signal, keep recording until no message '
              'written before the signal has arrived for this long, s', (0.0, 60.0)),
    ParamSpec('drain_timeout', 10.0, 'at a stop signal, record at most this long before '
              'closing the bag, s', (0.0, 600.0)),
    ParamSpec('summary_file', '', 'JSON summary written at the end; empty: <bag_path>/'
              'recorder_summary.json', read_only=True),
)


class RecorderNode(Node):
    """Records the session topics to a rosbag2 (MCAP) through rosbags.

    :param kwargs: passed to :class:`rclpy.node.Node` (e.g. ``context``).
    :raises RecorderError: on a bad topic/type configuration or when the bag cannot be created.
    """

    def __init__(self, **kwargs: Any) -> None:
        """Declare the parameters, open the bag, subscribe the topics."""
        super().__init__('casescan_recorder', **kwargs)
        declare_parameters(self, PARAMETERS)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        topics = list(self.get_parameter('topics').value)
        types = list(self.get_parameter('types').value)
        if len(topics) != len(types) or not topics:
            raise RecorderError(f'topics ({len(topics)}) and types ({len(types)}) must be '
                                'non-empty lists of the same length')
        latched = set(self.get_parameter('latched_topics').value)
        best_effort = set(self.get_parameter('best_effort_topics').value)
        depth = int(self.get_parameter('depth').value)
        latched_depth = {t.name: t.depth for t in SESSION_TOPICS}
        self.specs: list[TopicSpec] = []
        classes = []
        for name, msgtype in zip(topics, types):
            classes.append(message_class(msgtype))
            resolved = self.resolve_topic_name(name)
            self.specs.append(TopicSpec(
                resolved, msgtype, 'transient_local' if name in latched else 'volatile',
                'best_effort' if name in best_effort else 'reliable',
                depth if name not in latched else latched_depth.get(name, 10)))
        bag_path = str(self.get_parameter('bag_path').value) or \
            datetime.now().strftime('casescan_%Y%m%d_%H%M%S')
        self.bag_path = Path(bag_path).absolute()
        summary = str(self.get_parameter('summary_file').value)
        self.summary_path = Path(summary) if summary else self.bag_path / 'recorder_summary.json'
        self.typestore = typestore_for(types)
        self.writer = BagWriter(self.bag_path, self.specs, self.typestore,
                                float(self.get_parameter('flush_period').value),
                                min_free_bytes=int(self.get_parameter('min_free_bytes').value))
        try:
            self.writer.open()
        except BringupError as exc:
            raise RecorderError(str(exc)) from exc
        self.max_queue_bytes = int(self.get_parameter('max_queue_bytes').value)
        self.received = {s.name: 0 for s in self.specs}
        self.dropped = {s.name: 0 for s in self.specs}
        self.malformed = {s.name: 0 for s in self.specs if s.msgtype == CLOUD_TYPE}
        self.malformed_last = ''
        self.write_errors = 0
        #: Set when the disk filled up: what was free, what had to stay free, the message.
        self.disk_full: Optional[dict[str, Any]] = None
        #: Messages received but not written because the disk was full, per topic.
        self.unwritten = {s.name: 0 for s in self.specs}
        #: Exit code the node asks for (:func:`casescan_common.node.run_node` returns it).
        self.exit_code = 0
        self._accepting = True
        #: During a drain: the signal time (ns since the epoch), the monotonic time the last
        #: message written before it arrived, and how many such messages arrived.
        self._drain_since: Optional[int] = None
        self._drain_last = 0.0
        self.drained = 0
        #: Seconds after the signal the last message written before it arrived, and the
        #: longest wait for one (from the signal or the one before).
        self.drain_last_s = 0.0
        self.drain_gap_s = 0.0
        self._queue: queue.Queue = queue.Queue()
        self._queued_bytes = 0
        self.max_queue_depth = 0
        self.max_queued_bytes = 0
        self._lock = threading.Lock()
        # receive times on the node clock: simulated time with use_sim_time (as
        # `ros2 bag record --use-sim-time`); messages before the first /clock wait for it
        self._sim_time = uses_sim_time(self)
        self._records_clock = any(spec.name == '/clock' for spec in self.specs)
        self._sim_latest = 0
        self._early: list[tuple[str, bytes]] = []
        self.started = time.time()
        self._closed = False
        self._thread = threading.Thread(target=self._write_loop, name='bag-writer', daemon=True)
        self._thread.start()
        # The recorded topics' subscriptions: on a node of their own (absolute names, no
        # remapping: the names are resolved above), taken by the taker thread, never by the
        # executor.
        self._data_node = rclpy.create_node(
            'casescan_recorder_data', namespace=self.get_namespace(), context=self.context,
            use_global_arguments=False, start_parameter_services=False, enable_rosout=False)
        self._subs = []
        self._takers = []
        for spec, cls in zip(self.specs, classes):
            self._takers.append(self._callback(spec.name))
            self._subs.append(self._data_node.create_subscription(
                cls, spec.name, self._takers[-1], qos_of(spec), raw=True))
        self._taking = threading.Event()
        self._taking.set()
        self.take_errors = 0        # takes or recordings that failed (logged; the taker goes on)
        self._taker = threading.Thread(target=self._take_loop, name='bag-taker', daemon=True)
        self._taker.start()
        self.status_pub = self.create_publisher(String, 'recorder/status', 10)
        self.create_timer(float(self.get_parameter('status_period').value), self._publish_status)
        self.get_logger().info(
            f'recording {len(self.specs)} topics to {self.bag_path} (MCAP, flush every '
            f'{self.writer.flush_period} s)')

    def _on_set_parameters(self, params: list) -> SetParametersResult:
        for p in params:
            if p.name == 'flush_period':
                v = p.value
                if not isinstance(v, float) or not math.isfinite(v) or not 0.01 <= v <= 60:
                    return SetParametersResult(successful=False,
                                               reason='flush_period must be in [0.01, 60] s')
                self.writer.flush_period = v
            elif p.name == 'max_queue_bytes':
                if not isinstance(p.value, int) or p.value < 2**20:
                    return SetParametersResult(successful=False,
                                               reason='max_queue_bytes must be >= 1 MiB')
                self.max_queue_bytes = p.value
            elif p.name == 'min_free_bytes':
                if not isinstance(p.value, int) or not 0 <= p.value <= 2**40:
                    return SetParametersResult(
                        successful=False, reason='min_free_bytes must be an integer in '
                        '[0, 2^40] bytes')
                self.writer.min_free_bytes = p.value
        return SetParametersResult(successful=True)

    def _receive_stamp(self, info: dict[str, Any]) -> Optional[int]:
        """Return the bag's receive time of a message, ns; None before the first ``/clock``.

        When DDS received the message (``received_timestamp``), not when it was taken (the
        taker takes every :data:`TAKE_PERIOD` s and hands a round's messages on in arrival
        order). With ``use_sim_time``: the simulated time of the last ``/clock`` message that
        arrived before it (the recorded ``/clock`` itself; the node clock when ``/clock`` is
        not recorded), as a clock following ``/clock`` would read on arrival.
        """
        if not self._sim_time:
            return int(info.get('received_timestamp') or 0) or time.time_ns()
        if self._records_clock:
            return self._sim_latest or None
        return self.get_clock().now().nanoseconds or None

    def _callback(self, topic: str) -> Any:
        def on_message(data: bytes, info: dict[str, Any]) -> None:
            if topic == '/clock' and len(data) >= 12:
                # rosgraph_msgs/Clock: int32 sec, uint32 nanosec after the CDR header
                sec, nsec = struct.unpack_from('<iI', data, 4)
                self._sim_latest = max(self._sim_latest, sec * 1_000_000_000 + nsec)
            stamp = self._receive_stamp(info)
            size = len(data)
            with self._lock:
                self.received[topic] += 1
                since = self._drain_since
                if since is not None and int(info.get('source_timestamp') or 0) <= since:
                    now = time.monotonic()
                    self.drain_gap_s = max(self.drain_gap_s, now - self._drain_last)
                    self._drain_last = now
                    self.drained += 1
                if not self._accepting:
                    self.unwritten[topic] += 1
                    return
                if self._queued_bytes + size > self.max_queue_bytes:
                    self.dropped[topic] += 1
                    return
                self._queued_bytes += size
                self.max_queued_bytes = max(self.max_queued_bytes, self._queued_bytes)
                if stamp is None:
                    # before the first /clock: kept, stamped with the first simulated time
                    self._early.append((topic, data))
                    return
                early, self._early = self._early, []
            for item in early:
                self._queue.put((item[0], stamp, item[1]))
            self._queue.put((topic, stamp, data))
            depth = self._queue.qsize()
            if depth > self.max_queue_depth:
                self.max_queue_depth = depth
        return on_message

    def drain(self, hurry: threading.Event) -> None:
        """Keep recording after a stop signal until what was written before it has arrived.

        Runs in a helper thread while the node still spins (see
        :func:`casescan_common.node.run_node`): returns once no message written before the
        call has arrived for ``drain_quiet`` s, after ``drain_timeout`` s, when ``hurry`` is
        set (a second signal) or when the recorder stopped recording (full disk).

        :param hurry: set to stop at once.
        """
        quiet = float(self.get_parameter('drain_quiet').value)
        timeout = float(self.get_parameter('drain_timeout').value)
        start = time.monotonic()
        with self._lock:
            self._drain_since = time.time_ns()
            self._drain_last = start
        while not hurry.is_set() and self._accepting:
            now = time.monotonic()
            with self._lock:
                last = self._drain_last
            if now - last >= quiet or now - start >= timeout:
                break
            hurry.wait(min(0.02, quiet))
        took = time.monotonic() - start
        self.drain_last_s = self._drain_last - start
        self.get_logger().info(f'stop: drained {self.drained} messages written before the '
                               f'signal in {took:.2f} s (the last {self.drain_last_s:.2f} s '
                               f'after the signal, the longest wait {self.drain_gap_s:.2f} s)')

    def _take_loop(self) -> None:
        """Every :data:`TAKE_PERIOD` s take all messages that arrived on every subscription."""
        pairs = list(zip(self._subs, self._takers))
        while self._taking.is_set():
            time.sleep(TAKE_PERIOD)
            taken_round = []
            for sub, on_message in pairs:
                while self._taking.is_set():
                    try:
                        with sub.handle:
                            taken = sub.handle.take_message(sub.msg_type, True)
                    except Exception as exc:  # noqa: BLE001 - shutting down, or one bad take
                        if not self._taking.is_set() or not self.context.ok():
                            return
                        self.take_errors += 1
                        self.get_logger().error(f'taking from {sub.topic_name} failed: {exc}',
                                                throttle_duration_sec=5.0)
                        break
                    if taken is None:
                        break
                    taken_round.append((int(taken[1].get('received_timestamp') or 0),
                                        on_message, taken))
            # arrival order across topics (a /clock is handled before what arrived after it)
            taken_round.sort(key=lambda item: item[0])
            for _, on_message, taken in taken_round:
                try:
                    on_message(taken[0], taken[1])
                except Exception as exc:  # noqa: BLE001 - the taker must go on recording
                    self.take_errors += 1
                    self.get_logger().error(f'recording a message failed: {exc}',
                                            throttle_duration_sec=5.0)

    def _check_cloud(self, topic: str, data: bytes) -> None:
        try:
            msg = self.typestore.deserialize_cdr(data, CLOUD_TYPE)
            problem = cloud_problem(msg)
        except Exception as exc:  # the bytes do not even decode as a PointCloud2
            problem = f'does not decode as PointCloud2: {exc}'
        if problem:
            self.malformed[topic] += 1
            self.malformed_last = problem
            self.get_logger().warning(f'malformed PointCloud2 on {topic} (stored as received): '
                                      f'{problem}', throttle_duration_sec=5.0)

    def _write_loop(self) -> None:
        period = self.writer.flush_period
        while True:
            try:
                item = self._queue.get(timeout=min(0.1, period))
            except queue.Empty:
                self.writer.maybe_flush()
                continue
            if item is _STOP:
                break
            topic, stamp, data = item
            with self._lock:
                self._queued_bytes -= len(data)
            if topic in self.malformed:
                self._check_cloud(topic, data)
            try:
                self.writer.write(topic, stamp, data)
            except DiskFull as exc:
                self._on_disk_full(exc, topic)
                break
            except OSError as exc:
                if exc.errno not in (errno.ENOSPC, errno.EDQUOT):
                    raise
                # the disk filled faster than the free-space readings showed (another writer)
                self.write_errors += 1
                self._on_disk_full(exc, topic)
                break
            except Exception as exc:  # noqa: BLE001 - count, say so, keep running
                self.write_errors += 1
                self.get_logger().error(f'cannot write to the bag: {exc}',
                                        throttle_duration_sec=5.0)

    def _on_disk_full(self, exc: Exception, topic: str) -> None:
        """Stop recording (the disk is full) and end the node: :meth:`close` closes the bag.

        :param exc: the :class:`DiskFull` refusal, or the ``ENOSPC`` error of a write.
        :param topic: topic of the message that was not written.
        """
        with self._lock:
            self._accepting = False
            self.unwritten[topic] += 1
        self.disk_full = {
            'message': str(exc), 'free_bytes': getattr(exc, 'free', None),
            'needed_bytes': getattr(exc, 'needed', None),
            'min_free_bytes': self.writer.min_free_bytes, 'time': time.time(),
            'written_bytes': self.writer.bytes_written}
        self.get_logger().error(f'{exc}' if isinstance(exc, DiskFull) else
                                f'disk full while writing: {exc}; the bag is closed')
        self.exit_code = EXIT_DISK_FULL
        self.context.try_shutdown()

    def status(self) -> dict[str, Any]:
        """Return the counts and health of the recorder as a dictionary."""
        return {
            'bag': str(self.bag_path), 'open': self.writer.is_open,
            'elapsed_s': time.time() - self.started,
            'received': dict(self.received), 'written': dict(self.writer.counts),
            'dropped': dict(self.dropped), 'malformed_clouds': dict(self.malformed),
            'malformed_last': self.malformed_last, 'write_errors': self.write_errors,
            'take_errors': self.take_errors,
            'queue_depth': self._queue.qsize(), 'queue_bytes': self._queued_bytes,
            'max_queue_depth': self.max_queue_depth, 'max_queue_bytes': self.max_queued_bytes,
            'bytes_written': self.writer.bytes_written, 'flushes': self.writer.flushes,
            'disk_full': self.disk_full, 'unwritten': dict(self.unwritten),
            'drained': self.drained, 'drain_last_s': round(self.drain_last_s, 3),
            'drain_gap_s': round(self.drain_gap_s, 3),
            'publishers': {spec.name: sub.get_publisher_count()
                           for spec, sub in zip(self.specs, self._subs)},
            'rss_mb': _rss_mb()}

    def _publish_status(self) -> None:
        self.status_pub.publish(String(data=json.dumps(self.status())))

    def close(self) -> dict[str, Any]:
        """Drain the queue, close the bag (metadata written) and write the summary file.

        :returns: the final status.
        """
        if self._closed:
            return self.status()
        self._closed = True
        self._taking.clear()
        self._taker.join()
        self._data_node.destroy_node()
        self._subs = []
        with self._lock:
            early, self._early = self._early, []
        if early:
            self.get_logger().warning(
                f'{len(early)} messages arrived before any /clock (use_sim_time): stored '
                'with the wall-clock receive time')
            now = time.time_ns()
            for topic, data in early:
                self._queue.put((topic, now, data))
        self._queue.put(_STOP)
        self._thread.join()
        while True:  # left in the queue by a writer stopped for a full disk
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                break
            if item is not _STOP:
                self.unwritten[item[0]] += 1
        final = self.status()
        self.writer.set_custom_data('casescan_recorder', json.dumps(
            {k: final[k] for k in ('received', 'dropped', 'malformed_clouds', 'disk_full',
                                   'unwritten')}))
        try:
            self.writer.close()
        except OSError as exc:
            self.get_logger().error(
                f'cannot close the bag {self.bag_path}: {exc}; casescan-report recovers it up '
                'to its last flushed chunk once there is space')
            final['close_error'] = str(exc)
        final['open'] = False
        try:
            self.summary_path.parent.mkdir(parents=True, exist_ok=True)
            self.summary_path.write_text(json.dumps(final, indent=2))
        except OSError as exc:
            self.get_logger().error(f'cannot write {self.summary_path}: {exc}')
        return final


def _close(node: RecorderNode) -> None:
    """Close the bag and say what was written and dropped."""
    final = node.close()
    lost = sum(final['dropped'].values())
    print(f"casescan_recorder: closed {final['bag']}: "
          f"{sum(final['written'].values())} messages written, {lost} dropped", file=sys.stderr)
    if final['disk_full']:
        print(f"casescan_recorder: error: {final['disk_full']['message']} "
              f"({sum(final['unwritten'].values())} messages received after it not written)",
              file=sys.stderr)


def main(args: Optional[list[str]] = None) -> int:
    """Run the recorder until SIGINT/SIGTERM; close the bag on the way out.

    :returns: exit code 0, or 1 when the bag cannot be created or the topics are bad.
    """
    return run_node(RecorderNode, label='casescan_recorder', errors=(BringupError,),
                    error_prefix='error: ', close=_close, drain=RecorderNode.drain, args=args)


if __name__ == '__main__':
    sys.exit(main())
