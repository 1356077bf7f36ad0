"""Helpers of the reliability suite: node stacks, parameter services, bags, process checks.

The test modules import it (``import support.reliability as rh``; ``tests`` is on the
pytest ``pythonpath``) and pick up the fixtures defined here by importing them. Everything
that starts a process goes through :class:`casescan_common.testing.NodeProcess` (own
session, default signal dispositions, output collected), and :func:`our_node_processes`
finds every node process of this test run by its ``ROS_DOMAIN_ID``, so concurrent test
runs on the same machine never count as strays.
"""
from __future__ import annotations

import math
import os
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Optional, Sequence

import numpy as np
import pytest

from casescan_common.testing import (NodeProcess, RosTestNode, executable_path,  # noqa: F401
                                     ros_environment)
from casescan_common.testing import emit_report
from casescan_common.testing import start_node as start_executable

ROOT = Path(__file__).resolve().parents[2]
INSTALL = ROOT / 'ros2_ws' / 'install'

#: (package, executable, node name) of every node of the graph.
NODES = {
    'planner': ('casescan_planner', 'planner_node', 'casescan_planner'),
    'io': ('casescan_io', 'io_node', 'casescan_io'),
    'sim': ('casescan_scanner_sim', 'scanner_sim_node', 'casescan_scanner_sim'),
    'recorder': ('casescan_bringup', 'recorder', 'casescan_recorder'),
}


# ----------------------------------------------------------------------------- processes
def _proc_text(pid: int, name: str) -> bytes:
    """Read ``/proc/<pid>/<name>`` (empty when the process is gone or not readable)."""
    try:
        return Path(f'/proc/{pid}/{name}').read_bytes()
    except OSError:
        return b''


def process_alive(pid: int) -> bool:
    """Whether ``pid`` is a running (not zombie) process.

    :param pid: process id.
    :returns: True while it runs.
    """
    stat = _proc_text(pid, 'stat')
    if not stat:
        return False
    return stat.rsplit(b')', 1)[-1].split()[0] != b'Z'


def our_node_processes() -> dict[int, str]:
    """Node processes of this test run that are still alive.

    A process counts when its command line names ``<repo>/ros2_ws/install/`` and its
    environment carries this run's ``ROS_DOMAIN_ID`` (claimed exclusively by
    :func:`casescan_common.testing.claim_domain`), so processes of concurrent runs are never
    counted.

    :returns: pid -> command line.
    """
    domain = f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}".encode()
    marker = (str(INSTALL) + '/').encode()
    found: dict[int, str] = {}
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        pid = int(entry.name)
        if pid == os.getpid():
            continue
        cmdline = _proc_text(pid, 'cmdline')
        if marker not in cmdline:
            continue
        if domain not in _proc_text(pid, 'environ').split(b'\0'):
            continue
        if process_alive(pid):
            found[pid] = cmdline.replace(b'\0', b' ').decode(errors='replace').strip()
    return found


def wait_gone(pids: Sequence[int], timeout: float) -> list[int]:
    """Wait (bounded) until none of ``pids`` runs; return those still running.

    :param pids: process ids.
    :param timeout: longest wait, s.
    """
    end = time.monotonic() + timeout
    left = [p for p in pids if process_alive(p)]
    while left and time.monotonic() < end:
        time.sleep(0.05)
        left = [p for p in left if process_alive(p)]
    return left


@pytest.fixture(autouse=True)
def no_stray_processes() -> Iterator[None]:
    """Fail a test that leaves a node process of this run behind (and kill the stray)."""
    before = set(our_node_processes())
    yield
    new = [p for p in our_node_processes() if p not in before]
    left = wait_gone(new, 10.0)
    strays = {p: c for p, c in our_node_processes().items() if p in left}
    for pid in strays:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert not strays, f'processes left behind by the test: {strays}'


def start_node(key: str, *, namespace: str = '', params: Optional[dict[str, Any]] = None,
               ros_args: Sequence[str] = ()) -> NodeProcess:
    """Start one node executable of :data:`NODES` as ``ros2 run`` would.

    :param key: ``'planner'``, ``'io'``, ``'sim'`` or ``'recorder'``.
    :param namespace: node namespace (absolute), '' for none.
    :param params: parameter values (``-p name:=value``).
    :param ros_args: further ``--ros-args`` arguments.
    :returns: the process.
    """
    package, exe, _ = NODES[key]
    return start_executable(package, exe, namespace=namespace, params=params,
                            ros_args_extra=ros_args)


def node_fqn(key: str, namespace: str = '') -> str:
    """Fully qualified node name of a node of :data:`NODES` in ``namespace``."""
    return namespace.rstrip('/') + '/' + NODES[key][2]


class NodeSet:
    """Processes started together and stopped together (SIGTERM, then SIGKILL).

    Use as a context manager; :meth:`stop_all` returns the exit codes.
    """

    def __init__(self) -> None:
        """Start with no process."""
        self.procs: dict[str, NodeProcess] = {}
        #: label -> the ``params`` it was started with.
        self.params: dict[str, dict[str, Any]] = {}

    def start(self, label: str, key: str, **kwargs: Any) -> NodeProcess:
        """Start a node (see :func:`start_node`) under ``label``.

        :returns: the process.
        """
        proc = start_node(key, **kwargs)
        self.procs[label] = proc
        self.params[label] = dict(kwargs.get('params') or {})
        return proc

    def stop_all(self, sig: int = signal.SIGTERM, timeout: float = 15.0) -> dict[str, int]:
        """Signal every running process, wait for them; kill those that hang.

        :returns: label -> exit code.
        """
        for proc in self.procs.values():
            if proc.running():
                try:
                    os.kill(proc.proc.pid, sig)
                except ProcessLookupError:
                    pass
        codes: dict[str, int] = {}
        for label, proc in self.procs.items():
            if not _wait(proc, timeout):
                os.killpg(proc.proc.pid, signal.SIGKILL)
            codes[label] = proc.stop(signal.SIGKILL, 5.0)
        return codes

    def __enter__(self) -> 'NodeSet':
        """Enter: nothing started yet."""
        return self

    def __exit__(self, *exc: Any) -> None:
        """Stop everything still running."""
        self.stop_all()


def _wait(proc: NodeProcess, timeout: float) -> bool:
    """Wait until ``proc`` exits; True when it did within ``timeout`` s."""
    try:
        proc.proc.wait(timeout)
    except Exception:  # subprocess.TimeoutExpired
        return False
    return True


def wait_nodes(ros: RosTestNode, names: Sequence[str], procs: Sequence[NodeProcess] = (),
               timeout: float = 30.0) -> None:
    """Wait until every fully qualified node name is in the graph.

    :raises AssertionError: with the output of an exited process or the missing names.
    """
    end = time.monotonic() + timeout
    while True:
        for proc in procs:
            assert proc.running(), f'{proc.argv[0]} exited {proc.proc.returncode}:\n' \
                f'{proc.output()[-3000:]}'
        missing = set(names) - ros.node_names()
        if not missing:
            return
        assert time.monotonic() < end, f'nodes not up within {timeout} s: {sorted(missing)}'
        ros.spin_once(0.1)


# ----------------------------------------------------------------------------- parameters
class ParamClient:
    """Client of the rcl_interfaces parameter services of one remote node.

    :param ros: the test node.
    :param fqn: fully qualified name of the remote node.
    """

    def __init__(self, ros: RosTestNode, fqn: str) -> None:
        """Create the four service clients."""
        from rcl_interfaces.srv import (DescribeParameters, GetParameters, ListParameters,
                                        SetParameters)

        self.ros = ros
        self.fqn = fqn
        node = ros.node
        self._list = node.create_client(ListParameters, f'{fqn}/list_parameters')
        self._describe = node.create_client(DescribeParameters, f'{fqn}/describe_parameters')
        self._get = node.create_client(GetParameters, f'{fqn}/get_parameters')
        self._set = node.create_client(SetParameters, f'{fqn}/set_parameters')
        self._types = (ListParameters, DescribeParameters, GetParameters, SetParameters)

    def names(self) -> list[str]:
        """Every declared parameter name (ListParameters, depth unlimited)."""
        req = self._types[0].Request()
        return sorted(self.ros.call(self._list, req, 15.0).result.names)

    def describe(self, names: Sequence[str]) -> dict[str, Any]:
        """Descriptors of ``names`` (DescribeParameters).

        :returns: name -> rcl_interfaces/ParameterDescriptor.
        """
        req = self._types[1].Request(names=list(names))
        res = self.ros.call(self._describe, req, 15.0)
        return {d.name: d for d in res.descriptors}

    def get(self, names: Sequence[str]) -> dict[str, Any]:
        """Values of ``names`` (GetParameters).

        :returns: name -> rcl_interfaces/ParameterValue.
        """
        req = self._types[2].Request(names=list(names))
        res = self.ros.call(self._get, req, 15.0)
        return dict(zip(names, res.values))

    def set(self, name: str, value: Any, timeout: float = 30.0) -> Any:
        """Set one parameter (SetParameters) to an rcl_interfaces/ParameterValue.

        :returns: the rcl_interfaces/SetParametersResult.
        """
        from rcl_interfaces.msg import Parameter as ParameterMsg

        req = self._types[3].Request(parameters=[ParameterMsg(name=name, value=value)])
        return self.ros.call(self._set, req, timeout).results[0]


def pvalue(kind: str, value: Any) -> Any:
    """Build an rcl_interfaces/ParameterValue of an explicit type.

    :param kind: ``'bool'``, ``'int'``, ``'double'``, ``'string'``, ``'double_array'``,
        ``'string_array'``, ``'int_array'``.
    :param value: the value.
    """
    from rcl_interfaces.msg import ParameterType, ParameterValue

    types = {'bool': (ParameterType.PARAMETER_BOOL, 'bool_value'),
             'int': (ParameterType.PARAMETER_INTEGER, 'integer_value'),
             'double': (ParameterType.PARAMETER_DOUBLE, 'double_value'),
             'string': (ParameterType.PARAMETER_STRING, 'string_value'),
             'double_array': (ParameterType.PARAMETER_DOUBLE_ARRAY, 'double_array_value'),
             'int_array': (ParameterType.PARAMETER_INTEGER_ARRAY, 'integer_array_value'),
             'string_array': (ParameterType.PARAMETER_STRING_ARRAY, 'string_array_value')}
    ptype, attr = types[kind]
    msg = ParameterValue(type=ptype)
    setattr(msg, attr, value)
    return msg


def python_value(msg: Any) -> Any:
    """Return the Python value of an rcl_interfaces/ParameterValue (lists for arrays)."""
    from rclpy.parameter import parameter_value_to_python

    value = parameter_value_to_python(msg)
    return list(value) if hasattr(value, '__len__') and not isinstance(value, str) else value


def same_value(a: Any, b: Any) -> bool:
    """Whether two ParameterValues hold the same typed value (NaN equals NaN)."""
    if a.type != b.type:
        return False
    va, vb = python_value(a), python_value(b)
    if isinstance(va, list):
        return len(va) == len(vb) and all(_eq(x, y) for x, y in zip(va, vb))
    return _eq(va, vb)


def _eq(x: Any, y: Any) -> bool:
    if isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y):
        return True
    return bool(x == y)


#: String parameters whose value is free text (any string is valid): no bad string exists.
FREE_TEXT = {'frame_id', 'snapshot_dir', 'modbus.host'}
#: Strings that are frame ids (or a frame id prefix): a malformed id is a bad value.
FRAME_PARAMS = {'frames.world', 'frames.positioner', 'frames.tracker', 'frames.robot_prefix'}
#: Strings that are read as files: a missing file is a bad value.
FILE_PARAMS = {'casing.mesh_file', 'cell_file'}
#: Strings naming a file to write: a path in a missing directory is a bad value.
OUTPUT_FILE_PARAMS = {'export.rapid_file'}


@dataclass
class BadValue:
    """One bad value for a parameter.

    :ivar label: what is wrong (``wrong type``, ``out of range``, ``NaN`` ...).
    :ivar value: the rcl_interfaces/ParameterValue to set.
    """

    label: str
    value: Any


def bad_values(desc: Any, current: Any) -> list[BadValue]:
    """Bad values for a parameter, derived from its descriptor (type, ranges, read-only).

    Every declared type gets wrong-type values; doubles get NaN, +inf, -inf and values just
    outside their range; integers values outside their range; double arrays NaN/inf members
    and a wrong length; enumerated strings an unknown choice; read-only parameters any
    change.

    :param desc: rcl_interfaces/ParameterDescriptor.
    :param current: rcl_interfaces/ParameterValue now set.
    :returns: the values, each labelled.
    """
    from rcl_interfaces.msg import ParameterType as T

    out: list[BadValue] = []
    t = desc.type
    wrong = {T.PARAMETER_BOOL: [('wrong type: string', pvalue('string', 'yes')),
                                ('wrong type: integer', pvalue('int', 1))],
             T.PARAMETER_INTEGER: [('wrong type: double', pvalue('double', 1.5)),
                                   ('wrong type: string', pvalue('string', '12')),
                                   ('wrong type: NaN double', pvalue('double', math.nan))],
             T.PARAMETER_DOUBLE: [('wrong type: string', pvalue('string', '0.3')),
                                  ('wrong type: bool', pvalue('bool', True))],
             T.PARAMETER_STRING: [('wrong type: double', pvalue('double', 1.0)),
                                  ('wrong type: string array', pvalue('string_array', ['a']))],
             T.PARAMETER_DOUBLE_ARRAY: [('wrong type: string', pvalue('string', '[1, 2]')),
                                        ('wrong type: double', pvalue('double', 1.0))],
             T.PARAMETER_STRING_ARRAY: [('wrong type: string', pvalue('string', 'a')),
                                        ('wrong type: double array',
                                         pvalue('double_array', [1.0]))]}
    out += [BadValue(label, value) for label, value in wrong.get(t, [])]
    if t == T.PARAMETER_DOUBLE:
        out += [BadValue('NaN', pvalue('double', math.nan)),
                BadValue('+inf', pvalue('double', math.inf)),
                BadValue('-inf', pvalue('double', -math.inf))]
        for r in desc.floating_point_range:
            lo, hi = sorted((r.from_value, r.to_value))
            span = max(hi - lo, 1.0)
            out += [BadValue(f'below range ({lo})', pvalue('double', lo - 0.1 * span - 1e-3)),
                    BadValue(f'above range ({hi})', pvalue('double', hi + 0.1 * span + 1e-3))]
    elif t == T.PARAMETER_INTEGER:
        for r in desc.integer_range:
            lo, hi = sorted((r.from_value, r.to_value))
            out += [BadValue(f'below range ({lo})', pvalue('int', lo - 1)),
                    BadValue(f'above range ({hi})', pvalue('int', hi + 1))]
    elif t == T.PARAMETER_DOUBLE_ARRAY:
        n = max(len(current.double_array_value), 1)
        out += [BadValue('NaN member', pvalue('double_array', [math.nan] * n)),
                BadValue('inf member', pvalue('double_array', [math.inf] * n))]
        if n > 1 and desc.name.endswith(('_xyz', '_rpy')):
            out.append(BadValue('wrong length', pvalue('double_array', [0.0] * (n + 1))))
    elif t == T.PARAMETER_STRING:
        if desc.name in FILE_PARAMS:
            out.append(BadValue('missing file', pvalue('string', '/nonexistent/casing.stl')))
        elif desc.name in OUTPUT_FILE_PARAMS:
            out.append(BadValue('unwritable path', pvalue('string', '/nonexistent/plan.mod')))
        elif desc.name in FRAME_PARAMS:
            out += [BadValue('frame id with a leading /', pvalue('string', '/world')),
                    BadValue('frame id with a space', pvalue('string', 'a frame'))]
        elif desc.name not in FREE_TEXT and not desc.name.endswith('_file') \
                and not desc.name.endswith('_dir'):
            out.append(BadValue('unknown choice', pvalue('string', 'no_such_choice')))
    if desc.read_only:
        same_type = {T.PARAMETER_INTEGER: lambda: pvalue('int', current.integer_value + 1),
                     T.PARAMETER_DOUBLE: lambda: pvalue('double', current.double_value + 1.0),
                     T.PARAMETER_STRING: lambda: pvalue('string', current.string_value + 'x'),
                     T.PARAMETER_STRING_ARRAY: lambda: pvalue(
                         'string_array', list(current.string_array_value) + ['x'])}
        make = same_type.get(t)
        if make is not None:
            out.append(BadValue('read-only: valid value', make()))
    return out


# ----------------------------------------------------------------------------- plans
AZIMUTH = math.radians(135.0)


def facing_pose(z: float, s: float, azimuth: float = AZIMUTH, standoff: float = 0.30,
                r0: float = 0.425, tan_beta: float = 1.0 / 8.0) -> tuple[np.ndarray, np.ndarray]:
    """Scanner pose facing the outer wall of the paper casing (workpiece frame).

    :param z: height on the casing, m.
    :param s: offset along the tangent (direction of travel), m.
    :returns: position (3,) m and quaternion (x, y, z, w).
    """
    from casescan_planner.core import transforms as tf

    r = r0 + z * tan_beta + standoff
    er = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
    et = np.array([-math.sin(azimuth), math.cos(azimuth), 0.0])
    rot = np.column_stack([et, np.cross(-er, et), -er])
    return r * er + np.array([0.0, 0.0, z]) + s * et, tf.quat_from_matrix(rot)


def make_plan(segments: int = 2, length: float = 0.12, z0: float = 0.30,
              pitch: float = 0.06) -> Any:
    """Make a short hand-made plan the simulated robot reaches and the tracker sees.

    Approach, then ``segments`` scan moves of ``length`` m (alternating direction, each at
    a height ``pitch`` above the previous, joined by rises), then a retreat. Independent of
    the planner, so the fault tests exercise the I/O chain, not the planner. It names the
    casing (the paper's cone without features) and the scanner (the paper's) the simulator
    measures; no cell (it runs in any cell).

    :returns: casescan_msgs/ScanPlan.
    """
    from casescan_msgs.msg import ScanPlan
    from geometry_msgs.msg import Pose

    from casescan_planner.conversions import casing_to_msg, scanner_to_msg
    from casescan_planner.core.casing import paper_casing
    from casescan_planner.core.scanner import paper_scanner

    msg = ScanPlan()
    msg.header.frame_id = 'workpiece'
    msg.method = 'reliability-test'
    msg.casing = casing_to_msg(paper_casing(with_features=False), 'workpiece')
    msg.scanner = scanner_to_msg(paper_scanner())
    msg.speed, msg.adjust_time = 0.04, 0.5
    kinds, trig, stops = [], [], []
    half = length / 2
    stops.append((z0, -half, ScanPlan.KIND_APPROACH, False))
    for k in range(segments):
        z = z0 + k * pitch
        a, b = (-half, half) if k % 2 == 0 else (half, -half)
        if k:
            stops.append((z, a, ScanPlan.KIND_RISE, False))
        stops.append((z, b, ScanPlan.KIND_SCAN, True))
    zl, sl = stops[-1][0], stops[-1][1]
    stops.append((zl + 0.04, sl, ScanPlan.KIND_RETREAT, False))
    for z, s, kind, trigger in stops:
        p, q = facing_pose(z, s)
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = (float(v) for v in p)
        (pose.orientation.x, pose.orientation.y, pose.orientation.z,
         pose.orientation.w) = (float(v) for v in q)
        msg.poses.append(pose)
        kinds.append(kind)
        trig.append(trigger)
    msg.segment_kinds = kinds
    msg.trigger = trig
    msg.ring_index = [0] * len(kinds)
    msg.scan_length = segments * length
    msg.path_length = msg.scan_length + (segments - 1) * pitch
    msg.posture_count = 0
    msg.estimated_duration = msg.path_length / msg.speed
    return msg


# ----------------------------------------------------------------------------- bags
@dataclass
class BagContents:
    """Messages of a bag, decoded, with their receive (log) times.

    :ivar topics: topic -> list of (log time s, message).
    :ivar recovered: the bag had to be recovered (recorder killed).
    """

    topics: dict[str, list[tuple[float, Any]]] = field(default_factory=dict)
    recovered: bool = False

    def of(self, name: str) -> list[tuple[float, Any]]:
        """Messages of the topic whose name ends with ``name``."""
        for topic, items in self.topics.items():
            if topic == name or topic.endswith('/' + name.lstrip('/')):
                return items
        return []


def read_bag(bag: Path, skip_types: Sequence[str] = ()) -> BagContents:
    """Read (recovering if needed) and decode a bag with rosbags; every message must decode.

    :param bag: bag directory.
    :param skip_types: message types not to decode (kept as raw bytes, not checked).
    :returns: the contents.
    :raises AssertionError: naming the topic and the message when one does not decode.
    """
    from rosbags.highlevel import AnyReader

    from casescan_bringup.core.bag import ensure_readable

    out = BagContents()
    out.recovered = ensure_readable(Path(bag)) is not None
    with AnyReader([Path(bag)]) as reader:
        for conn, stamp, raw in reader.messages():
            items = out.topics.setdefault(conn.topic, [])
            if conn.msgtype in skip_types:
                msg: Any = raw
            else:
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                except Exception as exc:  # noqa: BLE001 - the bag is broken: say where
                    raise AssertionError(f'{bag}: message {len(items)} of {conn.topic} '
                                         f'({conn.msgtype}) does not decode: {exc}') from exc
            items.append((stamp * 1e-9, msg))
    return out


# ----------------------------------------------------------------------------- table
@dataclass
class CaseTable:
    """Cases of a module with their outcome, printed as a table at the end of the module.

    :ivar title: table title.
    :ivar rows: (case, result, data lost).
    """

    title: str
    rows: list[tuple[str, str, str]] = field(default_factory=list)

    def add(self, case: str, result: str, lost: str = '-') -> None:
        """Record one case."""
        self.rows.append((case, result, lost))

    def render(self) -> str:
        """Return the table as text (Markdown), with a count line."""
        if not self.rows:
            return f'{self.title}: no cases run'
        w = [max(len(r[i]) for r in self.rows + [('case', 'result', 'data lost')])
             for i in range(3)]
        w = [min(x, 90) for x in w]
        lines = [f'{self.title}: {len(self.rows)} cases',
                 f"| {'case'.ljust(w[0])} | {'result'.ljust(w[1])} | "
                 f"{'data lost'.ljust(w[2])} |",
                 f"|{'-' * (w[0] + 2)}|{'-' * (w[1] + 2)}|{'-' * (w[2] + 2)}|"]
        lines += [f'| {a.ljust(w[0])} | {b.ljust(w[1])} | {c.ljust(w[2])} |'
                  for a, b, c in self.rows]
        return '\n'.join(lines)


def table_fixture(table: CaseTable) -> Callable[..., Any]:
    """Make a module-scoped autouse fixture that reports ``table`` after the module's tests.

    The table is printed at the end of the run (:func:`casescan_common.testing.emit_report`,
    also from pytest-xdist workers) and, when ``CASESCAN_RELIABILITY_TABLES`` names a
    directory, written to a Markdown file in it.
    """
    @pytest.fixture(scope='module', autouse=True)
    def _print_table(request: pytest.FixtureRequest) -> Iterator[None]:
        yield
        text = table.render()
        name = table.title.split(':')[0].replace(' ', '_')
        emit_report(name, text)
        out_dir = os.environ.get('CASESCAN_RELIABILITY_TABLES')
        if out_dir:
            Path(out_dir).mkdir(parents=True, exist_ok=True)
            (Path(out_dir) / f'{name}.md').write_text(text + '\n')
    return _print_table


def wait_for(ros: RosTestNode, predicate: Callable[[], bool], timeout: float,
             what: str) -> None:
    """Spin until ``predicate`` holds; fail with ``what`` after ``timeout`` s (bounded wait)."""
    assert ros.spin_until(predicate, timeout), f'timed out after {timeout} s: {what}'
