"""Bad input everywhere: parameters, PlanScan requests, mesh files, ExecuteScan goals, clouds.

Every node is started as its executable. Parameters are enumerated through the running node's
ListParameters / DescribeParameters services, so a parameter added later is covered without
touching this file. Each bad input must get a clear refusal (a reason / message), the node must
stay up, and the last good state must be kept. The table of cases is printed at the end.
"""
from __future__ import annotations

import math
import os
import time
from collections import defaultdict
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import pytest

import support.reliability as rh
from support.reliability import no_stray_processes  # noqa: F401

TABLE = rh.CaseTable('bad input')
_print_table = rh.table_fixture(TABLE)

NS = '/rel_bad'
GOAL_NS = '/rel_bad_goal'
REC_NS = '/rel_bad_rec'


@pytest.fixture(scope='module')
def ros() -> Iterator[rh.RosTestNode]:
    """One test node for the whole module."""
    node = rh.RosTestNode('casescan_reliability_bad_input')
    try:
        yield node
    finally:
        node.close()


@pytest.fixture(scope='module')
def graph(ros: rh.RosTestNode, tmp_path_factory: pytest.TempPathFactory
          ) -> Iterator[dict[str, Any]]:
    """Planner, io, simulator and recorder in one namespace, up for the whole module."""
    bag = tmp_path_factory.mktemp('bad_input') / 'bag'
    nodes = rh.NodeSet()
    try:
        nodes.start('planner', 'planner', namespace=NS)
        nodes.start('io', 'io', namespace=NS)
        nodes.start('sim', 'sim', namespace=NS, params={'trigger_source': 'plan'})
        nodes.start('recorder', 'recorder', namespace=NS, params={'bag_path': str(bag)})
        rh.wait_nodes(ros, [rh.node_fqn(k, NS) for k in rh.NODES],
                      list(nodes.procs.values()), 60.0)
        yield {'nodes': nodes, 'bag': bag}
    finally:
        codes = nodes.stop_all()
    assert codes == {k: 0 for k in nodes.procs}, codes
    for label, proc in nodes.procs.items():
        assert 'Traceback' not in proc.output(), f'{label}:\n{proc.output()[-4000:]}'


# ----------------------------------------------------------------------------- parameters
#: Simulator parameters whose bad values it accepts today (known simulator bugs): none.
SIM_KNOWN: frozenset = frozenset()


def _category(label: str) -> str:
    """Group labels for the table (``below range (0.01)`` -> ``out of range``)."""
    if label.startswith(('below range', 'above range')):
        return 'out of range'
    if label.startswith('wrong type'):
        return 'wrong type'
    if label in ('NaN', '+inf', '-inf', 'NaN member', 'inf member'):
        return 'NaN / inf'
    return label


def _try_bad_values(ros: rh.RosTestNode, key: str, skip: set = frozenset()
                    ) -> tuple[dict, list[str], int]:
    """Set every bad value of every parameter of node ``key``; check refusal and old value.

    :returns: (category -> [tried, refused and kept], failures, parameter count).
    """
    client = rh.ParamClient(ros, rh.node_fqn(key, NS))
    names = client.names()
    descs = client.describe(names)
    before = client.get(names)
    counts: dict = defaultdict(lambda: [0, 0])
    failures: list[str] = []
    for name in names:
        for bad in rh.bad_values(descs[name], before[name]):
            if (name, bad.label) in skip:
                continue
            cat = _category(bad.label)
            counts[cat][0] += 1
            res = client.set(name, bad.value)
            now = client.get([name])[name]
            kept = rh.same_value(now, before[name])
            if res.successful or not res.reason.strip() or not kept:
                failures.append(f'{key} {name} = {rh.python_value(bad.value)!r} ({bad.label}): '
                                f'successful={res.successful} reason={res.reason!r} '
                                f'value now {rh.python_value(now)!r}')
            else:
                counts[cat][1] += 1
    return counts, failures, len(names)


@pytest.mark.parametrize('key', ['planner', 'io', 'sim', 'recorder'])
def test_every_parameter_rejects_bad_values(graph: dict, ros: rh.RosTestNode, key: str) -> None:
    """Wrong type, out of range, NaN/inf, unknown choices, read-only: refused, value kept."""
    from casescan_msgs.msg import ScanPlan
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    plans: list = []
    if key == 'planner':
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        sub = ros.node.create_subscription(ScanPlan, f'{NS}/scan_plan', plans.append, qos)
        rh.wait_for(ros, lambda: len(plans) >= 1, 15.0, 'the latched plan')
    counts, failures, n_params = _try_bad_values(ros, key, SIM_KNOWN if key == 'sim' else set())
    proc = graph['nodes'].procs[key]
    assert proc.running(), proc.output()[-3000:]
    for cat, (tried, ok) in sorted(counts.items()):
        TABLE.add(f'{key} parameters ({n_params}): {cat}',
                  f'{ok}/{tried} refused with a reason, old value kept')
    if key == 'planner':
        ros.spin_for(0.3)
        ros.node.destroy_subscription(sub)
        assert len(plans) == 1, 'a refused parameter set published a new plan'
    assert not failures, '\n'.join(failures)


#: The module with each node's declaration table (docs/parameters/ is generated from them).
TABLES = {'planner': 'casescan_planner.planner_node', 'io': 'casescan_io.io_node',
          'sim': 'casescan_scanner_sim.scanner_sim_node',
          'recorder': 'casescan_bringup.recorder_node'}
#: Parameters rclpy declares on every node.
RCLPY_PARAMS = {'use_sim_time', 'start_type_description_service'}


@pytest.mark.parametrize('key', list(rh.NODES))
def test_running_nodes_declare_their_reference_tables(graph: dict, ros: rh.RosTestNode,
                                                      key: str) -> None:
    """Each running node declares exactly its table: names, types, ranges, flags, defaults."""
    import importlib

    from rclpy.parameter import parameter_value_to_python

    from casescan_common.core.params import TYPE_NAMES

    module = importlib.import_module(TABLES[key])
    table = module.declared_parameters() if hasattr(module, 'declared_parameters') \
        else module.PARAMETERS
    specs = {s.name: s for s in table}
    client = rh.ParamClient(ros, rh.node_fqn(key, NS))
    assert set(client.names()) - RCLPY_PARAMS == set(specs)
    descriptors = client.describe(sorted(specs))
    values = client.get(sorted(specs))
    overridden = set(graph['nodes'].params.get(key, {}))
    for name, spec in specs.items():
        d = descriptors[name]
        assert TYPE_NAMES[d.type] == spec.type, name
        assert (d.description, d.read_only, d.additional_constraints) == \
            (spec.description, spec.read_only, spec.additional_constraints), name
        ranges = [(r.from_value, r.to_value) for r in
                  list(d.floating_point_range) + list(d.integer_range)]
        assert ranges == ([tuple(spec.range)] if spec.range else []), name
        if name not in overridden:
            value = parameter_value_to_python(values[name])
            assert (list(value) if isinstance(value, (list, tuple)) else value) == \
                (list(spec.default) if isinstance(spec.default, (list, tuple))
                 else spec.default), name


def test_sim_rejects_a_missing_cell_file(graph: dict, ros: rh.RosTestNode) -> None:
    """cell_file = a missing file must be refused at once, the old value kept.

    (The simulator takes its casing from each plan; its file parameter is the cell file.)
    """
    client = rh.ParamClient(ros, rh.node_fqn('sim', NS))
    before = client.get(['cell_file'])['cell_file']
    try:
        res = client.set('cell_file', rh.pvalue('string', '/nonexistent/cell.yaml'))
        ok = not res.successful and 'cannot read cell file' in res.reason
        TABLE.add('sim cell_file = missing file', 'refused' if ok else 'ACCEPTED')
        assert ok, res
        assert rh.same_value(client.get(['cell_file'])['cell_file'], before)
    finally:
        client.set('cell_file', before)


# ----------------------------------------------------------------------------- PlanScan
def _geometry_cases() -> list[tuple[str, Callable[[Any], None], tuple[str, ...]]]:
    """PlanScan requests with impossible geometry: (label, mutate request, expected words).

    The refusal must name the offending field and its value (every word, lower case, must be
    in the message): what is wrong, so the caller knows what to fix.
    """
    def casing(**kw: float) -> Callable[[Any], None]:
        def apply(req: Any) -> None:
            req.casing.bottom_radius, req.casing.height = 0.425, 0.6
            req.casing.cone_angle, req.casing.wall_thickness = math.atan(1 / 8), 0.004
            for k, v in kw.items():
                setattr(req.casing, k, v)
        return apply

    def scanner(**kw: float) -> Callable[[Any], None]:
        def apply(req: Any) -> None:
            s = req.scanner
            s.standoff, s.standoff_min, s.standoff_max = 0.30, 0.20, 0.40
            s.field_width, s.field_height = 0.25, 0.275
            s.fan_angle, s.sector_angle = math.radians(45), math.radians(50)
            s.accuracy, s.point_rate = 3e-5, 480000.0
            for k, v in kw.items():
                setattr(s, k, v)
        return apply

    def field(**kw: Any) -> Callable[[Any], None]:
        def apply(req: Any) -> None:
            for k, v in kw.items():
                setattr(req, k, v)
        return apply

    return [
        ('cone angle 90 deg', casing(cone_angle=math.pi / 2), ('cone_angle', '1.5707')),
        ('cone angle 100 deg', casing(cone_angle=math.radians(100)), ('cone_angle', '1.745')),
        ('cone angle NaN', casing(cone_angle=math.nan), ('cone_angle', 'nan')),
        ('negative radius', casing(bottom_radius=-0.425), ('bottom_radius', '-0.425')),
        ('NaN radius', casing(bottom_radius=math.nan), ('bottom_radius', 'nan')),
        ('inf height', casing(height=math.inf), ('height', 'inf')),
        ('negative height', casing(height=-0.6), ('height', '-0.6')),
        ('zero wall', casing(wall_thickness=0.0), ('wall_thickness', '0.0')),
        ('wall thicker than the radius', casing(wall_thickness=1.0),
         ('wall_thickness', '1.0', 'bottom radius')),
        ('standoff above its band', scanner(standoff=0.5), ('standoff', '0.5')),
        ('standoff below its band', scanner(standoff=0.1), ('standoff', '0.1')),
        ('standoff band inverted', scanner(standoff_min=0.45), ('standoff_min', '0.45')),
        ('NaN standoff', scanner(standoff=math.nan), ('standoff', 'nan')),
        ('negative field width', scanner(field_width=-0.25), ('field_width', '-0.25')),
        ('fan angle 180 deg', scanner(fan_angle=math.pi), ('fan_angle', '3.14')),
        ('negative speed', field(speed=-0.04), ('speed', '-0.04')),
        ('NaN speed', field(speed=math.nan), ('speed', 'nan')),
        ('inf speed', field(speed=math.inf), ('speed', 'inf')),
        ('negative adjust time', field(speed=0.04, adjust_time=-1.0), ('adjust_time', '-1')),
        ('unknown method', field(method='warp_drive'), ('method', 'warp_drive')),
        ('unknown surfaces', field(surfaces='sideways'), ('surfaces', 'sideways')),
        ('NaN deflection angle', field(method='paper', deflection_angles=[math.nan] * 3),
         ('deflection_angles', 'nan')),
        ('negative deflection angle', field(method='paper', deflection_angles=[-0.1] * 3),
         ('deflection_angles', '-0.1')),
        ('zero deflection angle', field(method='paper', deflection_angles=[0.0] * 3),
         ('deflection_angles', '0.0')),
        ('NaN deflection margin', field(method='model', deflection_margin=math.nan),
         ('deflection_margin', 'nan')),
    ]


def _plan_client(ros: rh.RosTestNode) -> Any:
    from casescan_msgs.srv import PlanScan

    return ros.node.create_client(PlanScan, f'{NS}/plan_scan')


def _good_plan(ros: rh.RosTestNode, client: Any) -> str:
    """Plan with the node's defaults (an all-empty request); return the message."""
    from casescan_msgs.srv import PlanScan

    res = ros.call(client, PlanScan.Request(), 60.0)
    assert res.success, res.message
    return res.message


@pytest.mark.parametrize('label,mutate,words', _geometry_cases(),
                         ids=[c[0] for c in _geometry_cases()])
def test_plan_scan_refuses_impossible_geometry(graph: dict, ros: rh.RosTestNode, label: str,
                                               mutate: Callable[[Any], None],
                                               words: tuple[str, ...]) -> None:
    """Each impossible request: success=false with a message; the node plans afterwards."""
    from casescan_msgs.srv import PlanScan

    client = _plan_client(ros)
    req = PlanScan.Request()
    mutate(req)
    req.publish = True
    res = ros.call(client, req, 60.0)
    named = all(w in res.message.lower() for w in words)
    ok = not res.success and named
    TABLE.add(f'PlanScan: {label}', ('refused: ' + res.message[:70]) if ok else
              f'NOT REFUSED: success={res.success} {res.message[:60]!r}')
    assert not res.success, f'{label}: accepted: {res.message}'
    assert named, f'{label}: the refusal does not name {words}: {res.message!r}'
    assert words and all(w.strip() for w in words)
    assert len(res.plan.poses) == 0
    assert graph['nodes'].procs['planner'].running()


def test_plan_scan_zero_speed_takes_the_node_speed(graph: dict, ros: rh.RosTestNode) -> None:
    """speed 0 is documented as "use the node's value" (PlanScan field defaults), not an error."""
    from casescan_msgs.srv import PlanScan

    client = _plan_client(ros)
    res = ros.call(client, PlanScan.Request(speed=0.0), 60.0)
    assert res.success, res.message
    speed = rh.ParamClient(ros, rh.node_fqn('planner', NS)).get(['motion.speed'])
    assert res.plan.speed == pytest.approx(speed['motion.speed'].double_value)
    assert res.plan.speed > 0
    TABLE.add('PlanScan: zero speed', f'documented default: node speed {res.plan.speed} m/s')


# ----------------------------------------------------------------------------- meshes
def _cone_mesh(spacing: float) -> Any:
    from casescan_planner.core.casing import casing_from_parameters

    casing = casing_from_parameters(0.425, 0.6, math.atan(1 / 8), 0.004, with_features=False)
    return casing.mesh(spacing)


def _mesh_files(directory: Path) -> list[tuple[str, Path, str]]:
    """Bad mesh files: (label, path, words the refusal must contain)."""
    import trimesh

    empty = directory / 'empty.stl'
    empty.write_bytes(b'')
    garbage = directory / 'garbage.stl'
    garbage.write_text('this is not a mesh\n' * 50)
    random_bytes = directory / 'random.ply'
    random_bytes.write_bytes(np.random.default_rng(1).bytes(4096))
    cone = _cone_mesh(0.02)
    open_mesh = trimesh.Trimesh(cone.vertices, cone.faces[: len(cone.faces) // 2],
                                process=False)
    non_manifold = directory / 'open.stl'
    open_mesh.export(non_manifold)
    sphere = directory / 'sphere.stl'
    trimesh.creation.icosphere(subdivisions=3, radius=0.4).export(sphere)
    return [('missing file', directory / 'nope.stl', 'not found'),
            ('empty file', empty, 'empty'),
            ('text, not a mesh', garbage, '0 faces'),
            ('random bytes .ply', random_bytes, 'cannot read mesh file'),
            ('non-manifold (half the faces)', non_manifold, 'watertight'),
            ('closed but not a casing (sphere)', sphere, 'no axis')]


def _mesh_request(path: Path) -> Any:
    from casescan_msgs.srv import PlanScan

    req = PlanScan.Request()
    req.casing.mesh_file = str(path)
    req.casing.bottom_radius, req.casing.height = 0.425, 0.6
    req.casing.cone_angle, req.casing.wall_thickness = math.atan(1 / 8), 0.004
    req.method = 'model'
    return req


def test_bad_mesh_files_are_refused(graph: dict, ros: rh.RosTestNode, tmp_path: Path) -> None:
    """Missing, empty, garbage, non-manifold and non-conical meshes: refused with why."""
    client = _plan_client(ros)
    failures = []
    for label, path, words in _mesh_files(tmp_path):
        assert words, f'{label}: no expected words: any message would pass'
        res = ros.call(client, _mesh_request(path), 60.0)
        ok = not res.success and words in res.message.lower() and path.name in res.message
        TABLE.add(f'mesh: {label}', ('refused: ' + res.message[:70]) if ok else
                  f'NOT REFUSED: {res.success} {res.message[:60]!r}')
        if not ok:
            failures.append(f'{label}: success={res.success} {res.message!r}')
    assert graph['nodes'].procs['planner'].running()
    _good_plan(ros, client)
    assert not failures, '\n'.join(failures)


def test_mesh_in_millimetres_is_detected_and_reported(graph: dict, ros: rh.RosTestNode,
                                                      tmp_path: Path) -> None:
    """A casing mesh in mm is scaled to m and the message says so."""
    mesh = _cone_mesh(0.01)
    mesh.apply_scale(1000.0)
    path = tmp_path / 'casing_mm.stl'
    mesh.export(path)
    res = ros.call(_plan_client(ros), _mesh_request(path), 60.0)
    TABLE.add('mesh: in millimetres', f'success={res.success}: ' + res.message[-90:])
    assert res.success, res.message
    assert 'millimetres' in res.message, res.message
    assert res.plan.casing.bottom_radius == pytest.approx(0.425, abs=0.005)


#: Longest wait for the answer to the huge mesh: a hang detector, not a speed figure (planning
#: time on large meshes is measured in bench/bench_planner.py).
HUGE_BOUND_S = 120.0


def test_huge_mesh_answers_within_a_bound(graph: dict, ros: rh.RosTestNode,
                                          tmp_path: Path) -> None:
    """A huge STL of a valid casing: planned (not refused, not hung) within the bound.

    ~1.2M triangles always (about 8 s to load); ~2M triangles with ``CASESCAN_SOAK=1``. The
    mesh is the paper's cone, only finely meshed: the plan must come, for that cone.
    """
    soak = os.environ.get('CASESCAN_SOAK') == '1'
    mesh = _cone_mesh(0.0014 if soak else 0.0018)
    assert len(mesh.faces) > (1_900_000 if soak else 1_100_000)
    path = tmp_path / 'huge.stl'
    mesh.export(path)
    client = _plan_client(ros)
    start = time.monotonic()
    try:
        res = ros.call(client, _mesh_request(path), HUGE_BOUND_S)
    except TimeoutError:
        pytest.fail(f'no answer within {HUGE_BOUND_S} s to a {len(mesh.faces)}-triangle '
                    'mesh: the planner hangs')
    took = time.monotonic() - start
    TABLE.add(f'mesh: huge ({len(mesh.faces)} triangles, {path.stat().st_size >> 20} MiB)',
              f"{'planned' if res.success else 'refused'} in {took:.1f} s: {res.message[:60]}")
    assert took < HUGE_BOUND_S
    assert res.success, res.message
    assert res.plan.casing.bottom_radius == pytest.approx(0.425, abs=0.005)
    assert len(res.plan.poses) > 0
    # the node is not stuck: it answers the next request
    _good_plan(ros, client)


# ----------------------------------------------------------------------------- ExecuteScan
def _send(ros: rh.RosTestNode, client: Any, goal: Any, timeout: float = 15.0) -> Any:
    handle = ros.wait_future(client.send_goal_async(goal), 10.0)
    if not handle.accepted:
        return None
    return ros.wait_future(handle.get_result_async(), timeout).result


def test_execute_scan_bad_goals_then_a_good_one(ros: rh.RosTestNode) -> None:
    """No plan, an empty plan, a bad start index, a malformed plan: aborted with a message."""
    from casescan_msgs.action import ExecuteScan
    from casescan_msgs.msg import ScanPlan
    from rclpy.action import ActionClient
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    nodes = rh.NodeSet()
    with nodes:
        sim = nodes.start('sim', 'sim', namespace=GOAL_NS,
                          params={'trigger_source': 'plan', 'time_scale': 0.0,
                                  'point_rate': 12000.0})
        rh.wait_nodes(ros, [rh.node_fqn('sim', GOAL_NS)], [sim], 30.0)
        client = ActionClient(ros.node, ExecuteScan, f'{GOAL_NS}/execute_scan')
        rh.wait_for(ros, client.server_is_ready, 15.0, 'execute_scan server')
        good = rh.make_plan(segments=1, length=0.06)
        n = len(good.poses)
        bad_kinds = rh.make_plan(segments=1, length=0.06)
        bad_kinds.segment_kinds = bad_kinds.segment_kinds[:-1]
        nan_pose = rh.make_plan(segments=1, length=0.06)
        nan_pose.poses[1].position.x = math.nan
        bad_quat = rh.make_plan(segments=1, length=0.06)
        bad_quat.poses[1].orientation.x = bad_quat.poses[1].orientation.y = 0.0
        bad_quat.poses[1].orientation.z = bad_quat.poses[1].orientation.w = 0.0
        cases = [
            ('no plan at all (empty goal)', ExecuteScan.Goal(), 'no plan'),
            ('start index out of range', ExecuteScan.Goal(plan=good, start_index=n),
             'out of range'),
            ('start index 2^32-1', ExecuteScan.Goal(plan=good, start_index=2**32 - 1),
             'out of range'),
            ('segment kinds shorter than poses', ExecuteScan.Goal(plan=bad_kinds),
             'segment_kinds has 2 entries for 3 poses'),
            ('NaN pose', ExecuteScan.Goal(plan=nan_pose), 'NaN'),
            ('zero quaternion', ExecuteScan.Goal(plan=bad_quat), 'zero quaternion'),
            ('time_scale inf', ExecuteScan.Goal(plan=good, time_scale=math.inf), 'time_scale'),
        ]
        failures = []

        def run_case(label: str, goal: Any, words: str) -> None:
            assert words, f'{label}: no expected words: any message would pass'
            res = _send(ros, client, goal)
            ok = res is not None and not res.success and bool(res.message) and \
                words in res.message
            TABLE.add(f'ExecuteScan: {label}', ('aborted: ' + res.message[:70]) if ok else
                      f'NOT ABORTED: {None if res is None else (res.success, res.message)}')
            if not ok:
                failures.append(f'{label}: {None if res is None else (res.success, res.message)}')
            assert sim.running(), sim.output()[-3000:]

        for case in cases:
            run_case(*case)
        # an empty plan on scan_plan, then an empty goal: still nothing to run
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        pub = ros.node.create_publisher(ScanPlan, f'{GOAL_NS}/scan_plan', latched)
        rh.wait_for(ros, lambda: pub.get_subscription_count() > 0, 10.0, 'sim subscribes')
        pub.publish(ScanPlan())
        ros.spin_for(0.5)
        # the refusal must be about the received empty plan, not "no plan was received"
        run_case('empty plan on scan_plan, empty goal', ExecuteScan.Goal(),
                 'empty plan (scan_plan (0 poses')
        # and now a good goal runs to the end
        res = _send(ros, client, ExecuteScan.Goal(plan=good), 90.0)
        TABLE.add('ExecuteScan: good goal after the bad ones',
                  f'success={res.success}, {res.points} points' if res else 'rejected')
        assert res is not None and res.success, res
        assert res.points > 0
        codes = nodes.stop_all()
    assert codes == {'sim': 0}, sim.output()[-3000:]
    assert 'Traceback' not in sim.output()
    assert not failures, '\n'.join(failures)


# ----------------------------------------------------------------------------- clouds
def _clouds() -> list[tuple[str, Any, bool]]:
    """(label, PointCloud2, malformed?) sent to the recorder."""
    from sensor_msgs.msg import PointCloud2, PointField

    def cloud(n: int) -> PointCloud2:
        rec = np.zeros(n, dtype=[('x', '<f4'), ('y', '<f4'), ('z', '<f4')])
        rec['x'] = np.linspace(0, 1, n)
        msg = PointCloud2(height=1, width=n, point_step=12, row_step=12 * n, is_dense=True)
        msg.fields = [PointField(name=c, offset=4 * i, datatype=7, count=1)
                      for i, c in enumerate('xyz')]
        msg.header.frame_id = 'workpiece'
        msg.data = rec.tobytes()
        return msg

    def bad(**kw: Any) -> PointCloud2:
        msg = cloud(100)
        for k, v in kw.items():
            setattr(msg, k, v)
        return msg

    unknown_type = cloud(100)
    unknown_type.fields[2].datatype = 42
    outside = cloud(100)
    outside.fields[2].offset = 100
    return [
        ('good cloud', cloud(100), False),
        ('width larger than data', bad(width=200), True),
        ('width smaller than data', bad(width=50, row_step=600), True),
        ('empty data, width 100', bad(data=b''), True),
        ('absurd width 2^31', bad(width=2**31), True),
        ('absurd height 2^20', bad(height=2**20), True),
        ('point_step 0', bad(point_step=0), True),
        ('row_step too small', bad(row_step=10), True),
        ('field with unknown datatype', unknown_type, True),
        ('field outside point_step', outside, True),
        ('empty cloud (0 points)', cloud(0), False),
        ('good cloud at the end', cloud(100), False),
    ]


def test_recorder_survives_malformed_clouds(ros: rh.RosTestNode, tmp_path: Path) -> None:
    """Malformed PointCloud2: stored as received, counted and flagged; the bag reads back."""
    import json

    from casescan_bringup.session_bag import load_session
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import String

    bag = tmp_path / 'bag'
    nodes = rh.NodeSet()
    with nodes:
        rec = nodes.start('recorder', 'recorder', namespace=REC_NS,
                          params={'bag_path': str(bag), 'status_period': 0.1,
                                  'flush_period': 0.1})
        rh.wait_nodes(ros, [rh.node_fqn('recorder', REC_NS)], [rec], 30.0)
        status: list = []
        sub = ros.node.create_subscription(String, f'{REC_NS}/recorder/status',
                                           lambda m: status.append(json.loads(m.data)), 10)
        pub = ros.node.create_publisher(PointCloud2, f'{REC_NS}/points', 100)
        rh.wait_for(ros, lambda: pub.get_subscription_count() > 0, 15.0, 'recorder subscribes')
        clouds = _clouds()
        for _, msg, _ in clouds:
            pub.publish(msg)
            ros.spin_for(0.02)
        topic = f'{REC_NS}/points'
        rh.wait_for(ros, lambda: status and status[-1]['written'].get(topic, 0) >= len(clouds),
                    15.0, f'recorder writes {len(clouds)} clouds')
        assert rec.running()
        flagged = status[-1]['malformed_clouds'][topic]
        codes = nodes.stop_all()
        ros.node.destroy_subscription(sub)
    expected_bad = sum(1 for c in clouds if c[2])
    assert codes == {'recorder': 0}, rec.output()[-3000:]
    assert 'Traceback' not in rec.output()
    data = load_session(bag)
    for label, _, malformed in clouds:
        TABLE.add(f'recorder PointCloud2: {label}',
                  'stored, flagged malformed' if malformed else 'stored, decoded')
    assert flagged == expected_bad, status[-1]
    assert data.clouds == len(clouds)
    assert data.malformed_clouds == expected_bad, data.malformed_reasons
    assert len(data.points) == 200  # the two good 100-point clouds
    summary = json.loads((bag / 'recorder_summary.json').read_text())
    assert summary['malformed_clouds'][topic] == expected_bad
    assert sum(summary['dropped'].values()) == 0
