"""Integration test of the planner node: the real executable as a subprocess."""
import math
import signal

import pytest

NS = '/casescan_test_planner'
BETA = math.atan(1.0 / 8.0)


def _qos():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _request(**changes):
    """Return a PlanScan request for the paper casing; ``changes`` use dotted names."""
    from casescan_msgs.srv import PlanScan
    req = PlanScan.Request()
    req.casing.bottom_radius = 0.425
    req.casing.height = 0.60
    req.casing.cone_angle = BETA
    req.casing.wall_thickness = 0.004
    req.casing.frame_id = 'workpiece'
    sc = req.scanner
    sc.standoff, sc.standoff_min, sc.standoff_max = 0.30, 0.20, 0.40
    sc.field_width, sc.field_height = 0.25, 0.275
    sc.fan_angle, sc.sector_angle = math.radians(45), math.radians(50)
    sc.accuracy, sc.point_rate = 3e-5, 480000.0
    req.speed, req.adjust_time = 0.04, 0.5
    req.method = 'paper'
    req.deflection_angles = [math.radians(g) for g in (5.5, 6.0, 6.5)]
    req.compensate_overlap = True
    req.surfaces = 'outer'
    for key, value in changes.items():
        target = req
        parts = key.split('__')
        for p in parts[:-1]:
            target = getattr(target, p)
        setattr(target, parts[-1], value)
    return req


def _bad_requests(tmp_path):
    junk = tmp_path / 'junk.stl'
    junk.write_text('solid nothing here\nthis is not an stl\n')
    return [
        (dict(casing__cone_angle=math.pi / 2), 'cone_angle must be in'),
        (dict(casing__cone_angle=float('nan')), 'cone_angle must be a finite number'),
        (dict(casing__bottom_radius=-0.1), 'bottom_radius must be > 0'),
        (dict(casing__bottom_radius=0.0), 'bottom_radius must be > 0'),
        (dict(casing__height=-1.0), 'height must be > 0'),
        (dict(casing__height=600.0), 'metres, not millimetres'),
        (dict(casing__wall_thickness=0.5), 'leaves no bore'),
        (dict(casing__mesh_file=str(tmp_path / 'missing.stl')), 'mesh file not found'),
        (dict(casing__mesh_file=str(tmp_path)), 'not a regular file'),
        (dict(casing__mesh_file=str(junk)), 'mesh'),
        (dict(scanner__standoff=0.45), 'strictly inside its band'),
        (dict(scanner__standoff_min=0.5), 'strictly inside its band'),
        (dict(scanner__fan_angle=0.0), 'fan_angle must be > 0'),
        (dict(speed=-1.0), 'speed must be in'),
        (dict(method='bogus'), 'plan.method must be one of'),
        (dict(surfaces='top'), 'plan.surfaces must be one of'),
        (dict(deflection_angles=[0.1, 0.1]), 'one deflection angle per ring'),
        (dict(deflection_angles=[0.0, 0.1, 0.1]), 'deflection_angles must each be in'),
        (dict(deflection_angles=[math.radians(60)] * 3), 'laser field leaves'),
        (dict(method='model', deflection_margin=0.45), 'leaves less than 0.5 deg'),
        (dict(casing__bottom_radius=0.25, surfaces='inner'), 'does not fit inside'),
    ]


def test_planner_node(launch_node, ros_node, tmp_path):
    from casescan_msgs.msg import ScanPlan
    from casescan_msgs.srv import PlanScan
    from geometry_msgs.msg import PoseArray
    from rcl_interfaces.srv import GetParameters, SetParameters
    from rclpy.parameter import Parameter
    from visualization_msgs.msg import MarkerArray

    proc = launch_node('casescan_planner', 'planner_node', namespace=NS,
                       params={'plan.surfaces': 'both'})
    proc.wait_for_node(NS + '/casescan_planner', timeout=30.0)
    node = ros_node.node
    plans, paths, markers = [], [], []
    node.create_subscription(ScanPlan, NS + '/scan_plan', plans.append, _qos())
    node.create_subscription(PoseArray, NS + '/scan_path', paths.append, _qos())
    node.create_subscription(MarkerArray, NS + '/scan_path_markers', markers.append, _qos())
    assert ros_node.spin_until(lambda: plans and paths and markers, 20.0), proc.output()

    # The latched default plan: paper casing, Table 4 angles, outer and inner rings.
    plan = plans[-1]
    assert plan.method == 'paper'
    assert plan.header.frame_id == 'workpiece'
    assert [r.postures for r in plan.rings] == [66, 60, 56, 66, 60, 56]
    assert [r.surface for r in plan.rings] == [0, 0, 0, 1, 1, 1]
    assert plan.posture_count == 2 * 182
    assert len(plan.poses) == len(plan.segment_kinds) == len(plan.trigger) \
        == len(plan.ring_index) == len(paths[-1].poses)
    assert plan.segment_kinds[0] == ScanPlan.KIND_APPROACH
    assert plan.estimated_duration == pytest.approx(plan.path_length / 0.04 + 364 * 0.5)
    assert plan.casing.bottom_radius == pytest.approx(0.425)
    assert len(markers[-1].markers) >= 3

    client = node.create_client(PlanScan, NS + '/plan_scan')
    good = ros_node.call(client, _request(), 20.0)
    assert good.success, good.message
    assert good.plan.posture_count == 182
    assert good.plan.path_length == pytest.approx(14.745, abs=0.01)
    # Empty request: every field takes the node's current value.
    empty = ros_node.call(client, PlanScan.Request(), 20.0)
    assert empty.success, empty.message
    assert empty.plan.posture_count == 364

    for changes, text in _bad_requests(tmp_path):
        res = ros_node.call(client, _request(**changes), 20.0)
        assert not res.success, (changes, res.message)
        assert text in res.message, (changes, res.message)
        assert len(res.plan.poses) == 0
    assert proc.running(), proc.output()

    # A good request published as the current plan.
    count = len(plans)
    res = ros_node.call(client, _request(casing__bottom_radius=0.40, casing__height=0.5,
                                         casing__cone_angle=math.radians(10),
                                         method='model', surfaces='both', publish=True), 20.0)
    assert res.success, res.message
    assert ros_node.spin_until(lambda: len(plans) > count, 10.0)
    assert plans[-1].casing.bottom_radius == pytest.approx(0.40)
    assert plans[-1].method == 'model'

    # Parameters: bad sets are rejected with the planner's reason and publish nothing.
    set_client = node.create_client(SetParameters, NS + '/casescan_planner/set_parameters')
    get_client = node.create_client(GetParameters, NS + '/casescan_planner/get_parameters')
    bad_sets = [
        (Parameter('scanner.standoff', value=0.45), 'strictly inside its band'),
        (Parameter('plan.method', value='bogus'), 'plan.method must be one of'),
        (Parameter('casing.mesh_file', value=str(tmp_path / 'none.stl')), 'mesh file not found'),
        (Parameter('plan.surfaces', value='upper'), 'plan.surfaces must be one of'),
        (Parameter('plan.deflection_angles', value=[0.1, 0.1]), 'one deflection angle per ring'),
        (Parameter('casing.cone_angle', value=2.0), 'cone_angle'),
    ]
    count = len(plans)
    for param, text in bad_sets:
        req = SetParameters.Request(parameters=[param.to_parameter_msg()])
        res = ros_node.call(set_client, req, 20.0)
        assert not res.results[0].successful, param.name
        assert text in res.results[0].reason, (param.name, res.results[0].reason)
    ros_node.spin_for(0.5)
    assert len(plans) == count
    got = ros_node.call(get_client, GetParameters.Request(names=['scanner.standoff',
                                                                 'plan.method']), 20.0)
    assert got.values[0].double_value == pytest.approx(0.30)
    assert got.values[1].string_value == 'paper'

    # A good set replans and republishes.
    rapid = tmp_path / 'scan.mod'
    req = SetParameters.Request(parameters=[
        Parameter('casing.bottom_radius', value=0.5).to_parameter_msg(),
        Parameter('export.rapid_file', value=str(rapid)).to_parameter_msg()])
    res = ros_node.call(set_client, req, 20.0)
    assert all(r.successful for r in res.results), [r.reason for r in res.results]
    assert ros_node.spin_until(lambda: len(plans) > count
                               and abs(plans[-1].casing.bottom_radius - 0.5) < 1e-9, 10.0)
    assert plans[-1].method == 'paper'
    assert rapid.read_text().startswith('MODULE CasescanScan')

    assert proc.stop(signal.SIGTERM, 10.0) == 0, proc.output()
    assert 'Traceback' not in proc.output()


def _option(name, **value):
    """``rcl_interfaces/Parameter`` with a typed value: ``_option('x', double_value=1.0)``."""
    from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
    kinds = {'bool_value': ParameterType.PARAMETER_BOOL,
             'integer_value': ParameterType.PARAMETER_INTEGER,
             'double_value': ParameterType.PARAMETER_DOUBLE,
             'string_value': ParameterType.PARAMETER_STRING,
             'string_array_value': ParameterType.PARAMETER_STRING_ARRAY}
    (field, v), = value.items()
    pv = ParameterValue(type=kinds[field])
    setattr(pv, field, v)
    return ParameterMsg(name=name, value=pv)


def test_method_options_as_parameters_and_requests(launch_node, ros_node):
    """Every registered method's options are parameters; plan_scan takes them by name."""
    from casescan_msgs.msg import ScanPlan
    from casescan_msgs.srv import PlanScan
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import DescribeParameters, ListParameters, SetParameters
    from rclpy.parameter import Parameter

    from casescan_planner.core.methods import all_methods

    proc = launch_node('casescan_planner', 'planner_node', namespace=NS,
                       params={'plan.surfaces': 'outer'})
    proc.wait_for_node(NS + '/casescan_planner', timeout=30.0)
    node = ros_node.node
    plans = []
    node.create_subscription(ScanPlan, NS + '/scan_plan', plans.append, _qos())
    assert ros_node.spin_until(lambda: plans, 20.0), proc.output()
    base = NS + '/casescan_planner/'
    listed = ros_node.call(node.create_client(ListParameters, base + 'list_parameters'),
                           ListParameters.Request(), 20.0).result.names
    want = {f'{m.name}.{s.name}': s for m in all_methods().values()
            for s in m.options_type.specs()}
    assert 'optimized.standoff_inner' in want           # the simulator is installed
    assert set(want) <= set(listed)
    desc = ros_node.call(node.create_client(DescribeParameters, base + 'describe_parameters'),
                         DescribeParameters.Request(names=['optimized.gamma_margin',
                                                           'optimized.iterations']), 20.0)
    d_margin, d_iter = desc.descriptors
    assert d_margin.type == ParameterType.PARAMETER_DOUBLE
    assert d_margin.description.endswith(', rad')
    assert d_margin.floating_point_range[0].to_value == pytest.approx(math.radians(20.0))
    assert d_iter.type == ParameterType.PARAMETER_INTEGER
    assert (d_iter.integer_range[0].from_value, d_iter.integer_range[0].to_value) == (1, 20)

    # sets: bad values refused with the reason; an option of another method is only checked
    set_client = node.create_client(SetParameters, base + 'set_parameters')
    count = len(plans)
    for param, text in ((Parameter('optimized.sector_modes', value=['spin']),
                         "optimized.sector_modes[0] must be one of ['side', 'sector']"),
                        (Parameter('optimized.gamma_margin', value=1.0), ''),
                        (Parameter('optimized.standoff_fallback', value=3), '')):
        res = ros_node.call(set_client, SetParameters.Request(
            parameters=[param.to_parameter_msg()]), 20.0)
        assert not res.results[0].successful, param.name
        assert text in res.results[0].reason, res.results[0].reason
    res = ros_node.call(set_client, SetParameters.Request(parameters=[
        Parameter('optimized.window_margin', value=0.05).to_parameter_msg()]), 20.0)
    assert res.results[0].successful, res.results[0].reason
    ros_node.spin_for(0.5)
    assert len(plans) == count                          # 'paper' is planned: no replan

    # requests: the method's options by name; unknown names and bad values refused
    client = node.create_client(PlanScan, NS + '/plan_scan')
    for method, options, text in (
            ('paper', [_option('sides', integer_value=3)],
             "unknown option 'sides': method 'paper' has no options"),
            ('optimized', [_option('iterations', integer_value=0)],
             'optimized.iterations must be in [1, 20], got 0'),
            ('optimized', [_option('optimized.gamma_margin', string_value='small')],
             'optimized.gamma_margin must be a number'),
            ('optimized', [_option('model.margin', double_value=0.1)],
             "unknown option 'model.margin'; the options of method 'optimized' are"),
            ('optimized', [_option('iterations', integer_value=2)] * 2, 'given twice'),
            ('bogus', [], "plan.method must be one of ['model', 'optimized', 'paper']")):
        req = _request(method=method)
        req.method_options = options
        res = ros_node.call(client, req, 20.0)
        assert not res.success and text in res.message, (method, res.message)
    assert proc.running(), proc.output()
    assert proc.stop(signal.SIGTERM, 10.0) == 0, proc.output()
    assert 'Traceback' not in proc.output()


def test_planner_node_plans_a_mesh_alone(launch_node, ros_node, tmp_path):
    """Issue 14: ``casing.mesh_file`` alone (no cone numbers) plans every section and face."""
    from casescan_msgs.msg import ScanPlan, ScanRing
    from casescan_msgs.srv import PlanScan
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    from casescan_planner.core.testparts import write_test_parts

    mesh = write_test_parts(str(tmp_path), ['flanged_two_section'], spacing=0.01)[
        'flanged_two_section']
    proc = launch_node('casescan_planner', 'planner_node', namespace=NS,
                       params={'casing.mesh_file': mesh, 'plan.method': 'model',
                               'plan.surfaces': 'all'})
    proc.wait_for_node(NS + '/casescan_planner', timeout=60.0)
    node = ros_node.node
    plans = []
    node.create_subscription(ScanPlan, NS + '/scan_plan', plans.append, _qos())
    assert ros_node.spin_until(lambda: plans, 180.0), proc.output()
    plan = plans[-1]
    assert plan.method == 'model'
    assert plan.casing.mesh_file == mesh
    surfaces = {r.surface for r in plan.rings}
    assert surfaces == {ScanRing.SURFACE_OUTER, ScanRing.SURFACE_INNER, ScanRing.SURFACE_FACE}
    assert all(r.section and r.segment >= 0 for r in plan.rings)
    # the part stands on its bottom flange: left out by name, the rest planned
    assert any(line.startswith('bottom flange') and 'stands on it' in line
               for line in plan.left_out), list(plan.left_out)

    # a request with only the mesh file (cone numbers 0) plans the same part
    client = node.create_client(PlanScan, NS + '/plan_scan')
    req = PlanScan.Request()
    req.casing.mesh_file = mesh
    req.casing.frame_id = 'workpiece'
    res = ros_node.call(client, req, 180.0)
    assert res.success, res.message
    assert len(res.plan.rings) == len(plan.rings)

    # a posture limit below what the part needs is refused naming the sections
    set_client = node.create_client(SetParameters, NS + '/casescan_planner/set_parameters')
    param = Parameter('plan.max_postures', value=50)
    res = ros_node.call(set_client, SetParameters.Request(
        parameters=[param.to_parameter_msg()]), 180.0)
    assert not res.results[0].successful
    assert 'plan.max_postures 50' in res.results[0].reason, res.results[0].reason
    assert 'section' in res.results[0].reason
    assert proc.running(), proc.output()
    assert proc.stop(signal.SIGTERM, 10.0) == 0, proc.output()
    assert 'Traceback' not in proc.output()
