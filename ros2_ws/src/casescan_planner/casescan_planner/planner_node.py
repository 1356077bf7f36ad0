"""Planner node ``casescan_planner``: plans the scan from its parameters and publishes it.

Publishes (transient local + reliable, depth 1) ``scan_path`` (geometry_msgs/PoseArray),
``scan_plan`` (casescan_msgs/ScanPlan) and ``scan_path_markers``
(visualization_msgs/MarkerArray); serves ``plan_scan`` (casescan_msgs/srv/PlanScan).
Every parameter set is validated by planning with the new values; a set that cannot be
planned is rejected with the planner's message and the last good plan stays published.

A ``plan_scan`` request with ``publish = true`` makes its plan the current one (published on
the topics); the node's parameters are not changed by it. Request fields left at their
zero/empty defaults take the node's current values: an all-zero ``casing`` (and no
``mesh_file``), an all-zero ``scanner``, ``method`` / ``surfaces`` '', ``speed`` 0 (then also
``adjust_time``), empty ``deflection_angles``; options of the method that
``method_options`` does not name take the node's ``<method>.<option>`` parameters.

Planning methods are plug-ins (:mod:`casescan_planner.core.methods`): the node loads every
registered method at start and declares each method option as a parameter
``<method>.<option>`` from the option's declaration (type, unit, range); a set of an option
of the current method replans, a set of another method's option is only validated.
Methods that need a cell (``optimized``) get the registered cell check of the cell of
``cell_file`` (the default cell when empty) and their plans name that cell
(``ScanPlan.cell_name``/``cell_sha256``); a cell file that cannot be read or validated is
refused naming the field, for every method (the last good plan stays). The RAPID export
(``export.rapid_file``) is written for that cell.
"""
from __future__ import annotations

import math
import sys
from typing import Any, Dict, List, Optional, Tuple

from casescan_msgs.msg import ScanPlan as ScanPlanMsg
from casescan_msgs.srv import PlanScan
from geometry_msgs.msg import PoseArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import MarkerArray

from casescan_common.clock import when_clock_runs
from casescan_common.core.params import ParamSpec
from casescan_common.node import run_node
from casescan_common.params import declare_parameters

from casescan_planner.conversions import (casing_from_msg, casing_msg_is_empty,
                                          method_options_from_request,
                                          options_from_request, plan_markers,
                                          plan_to_msg, plan_to_pose_array, scanner_from_msg,
                                          scanner_msg_is_empty)
from casescan_planner.core.casing import casing_from_parameters, casing_summary, paper_casing
from casescan_planner.core.cell import cell_or_default
from casescan_planner.core.export import write_plan
from casescan_planner.core.kinds import PLAN_SURFACE_CHOICES
from casescan_planner.core.method_options import MethodOptions, OptionSpec
from casescan_planner.core.methods import (PlanMethod, get_method, method_names,
                                           method_parameter_specs)
from casescan_planner.core.plan import RING_STANDOFF_CHOICES, PlanOptions, ScanPlan, plan_scan
from casescan_planner.core.scanner import ScannerModel, paper_scanner
from casescan_planner.errors import PlannerError

_DEG = math.pi / 180.0
#: Defaults of the casing.*, scanner.* and motion.* parameters: the paper's casing and
#: scanner and the default plan options (defined in the core).
_CASING = paper_casing(with_features=False)
_SCANNER = paper_scanner()
_OPTIONS = PlanOptions()

#: The planner's parameters (declared from this table; docs/parameters/planner_node.md is
#: generated from it: python tools/gen_param_docs.py).
PARAMETERS: Tuple[ParamSpec, ...] = (
    ParamSpec('casing.bottom_radius', _CASING.bottom_radius,
              'Outer radius R0 at the bottom rim, m', (0.01, 20.0)),
    ParamSpec('casing.height', _CASING.height, 'Axial height H, m', (0.01, 20.0)),
    ParamSpec('casing.cone_angle', _CASING.cone_angle, 'Cone half-angle beta, rad (< 80 deg)',
              (0.0, 80.0 * _DEG)),
    ParamSpec('casing.wall_thickness', _CASING.wall_thickness,
              'Nominal wall thickness normal to the wall, m', (0.0001, 0.5)),
    ParamSpec('casing.mesh_file', '', 'Mesh of the real part (STL/OBJ/PLY, m or mm, any '
              "placement: its axis is fitted); '' = parametric cone"),
    ParamSpec('casing.with_features', True,
              'Parametric cone: add the milled pockets, ribs, bosses'),
    ParamSpec('scanner.standoff', _SCANNER.standoff, 'Best working distance AW, m',
              (0.01, 5.0)),
    ParamSpec('scanner.standoff_min', _SCANNER.standoff_min, 'Nearest measurable ray length, m',
              (0.0, 5.0)),
    ParamSpec('scanner.standoff_max', _SCANNER.standoff_max,
              'Farthest measurable ray length, m', (0.01, 5.0)),
    ParamSpec('scanner.field_width', _SCANNER.field_width,
              'Transverse field width at the standoff, m', (0.001, 5.0)),
    ParamSpec('scanner.field_height', _SCANNER.field_height,
              'Vertical field height at the standoff (ring pitch), m', (0.001, 5.0)),
    ParamSpec('scanner.fan_angle', _SCANNER.fan_angle, 'Transverse fan angle alpha, rad',
              (0.001, 2.96)),
    ParamSpec('scanner.sector_angle', _SCANNER.sector_angle, 'Vertical sector angle theta, rad',
              (0.001, 2.96)),
    ParamSpec('motion.speed', _OPTIONS.speed, 'Linear scanning speed v, m/s', (0.0001, 2.0)),
    ParamSpec('motion.adjust_time', _OPTIONS.adjust_time,
              'Duration of one posture adjustment t, s', (0.0, 60.0)),
    ParamSpec('plan.method', 'paper', 'Planning method: the name of a registered method '
              "(entry points casescan_planner.methods; the node's log lists them at start)"),
    ParamSpec('plan.deflection_angles', list(_OPTIONS.deflection_angles),
              "Method 'paper': deflection angle per ring, rad"),
    ParamSpec('plan.deflection_margin', 0.0, "Method 'model': margin below gamma_max, rad",
              (0.0, 30.0 * _DEG)),
    ParamSpec('plan.compensate_overlap', True, 'Repeated-area compensation (paper Eq. 16-17)'),
    ParamSpec('plan.surfaces', 'both', "What to scan: 'outer', 'inner', 'both' walls, the "
              "radial 'faces' (flanges, steps, end faces) or 'all' (both walls and the faces)",
              choices=PLAN_SURFACE_CHOICES),
    ParamSpec('plan.ring_standoff', _OPTIONS.ring_standoff,
              "Methods 'model', 'optimized': 'optimal' (standoff and ring pitch per ring for "
              "the shortest Eq. 18 time), 'fixed' (the scanner's standoff, Eq. 11 rings) or "
              "'auto' (fixed for the paper's parametric cone, optimal otherwise)",
              choices=RING_STANDOFF_CHOICES),
    ParamSpec('plan.max_postures', _OPTIONS.max_postures,
              'Refuse a plan needing more posture adjustments than this, naming the '
              'sections that need them (0 = no limit)', (0, 1_000_000)),
    ParamSpec('frame_id', 'workpiece', 'Frame of the plan (the workpiece frame)'),
    ParamSpec('cell_file', '', "Cell file (YAML, docs/cells.md) the plans are made for: "
              "robot, positioner, tracker, scanner mount and TCP, obstacles; '' = the "
              'default cell (casescan_bringup/config/cell.yaml)'),
    ParamSpec('export.rapid_file', '', 'Write the plan to this file on every replan (.mod '
              "RAPID, .csv, .json); '' = off"),
)
_DEFAULTS: Dict[str, Any] = {spec.name: spec.default for spec in PARAMETERS}


def declared_parameters() -> Tuple[ParamSpec, ...]:
    """Every parameter the node declares: :data:`PARAMETERS` and the options of the methods.

    The method options (``<method>.<option>``) come from the registered methods' option
    declarations (:func:`~casescan_planner.core.methods.method_parameter_specs`).

    :raises PlannerError: when a registered method cannot be loaded.
    """
    return PARAMETERS + tuple(method_parameter_specs())


def _qos() -> QoSProfile:
    """Return the latched QoS of the plan topics (reliable, transient local, depth 1)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def options_of(method: PlanMethod, values: Dict[str, Any]) -> MethodOptions:
    """Return the options of ``method`` from parameter values (``<method>.<option>`` names).

    :param method: the method.
    :param values: parameter name -> value (other names are ignored).
    :returns: the validated options.
    :raises PlannerError: on a bad value.
    """
    prefix = method.name + '.'
    names = {prefix + s.name for s in method.options_type.specs()}
    return method.options_type.from_values({k: v for k, v in values.items() if k in names},
                                           prefix=prefix)


def plan_from_values(values: Dict[str, Any]) -> ScanPlan:
    """Plan from a full set of planner parameter values (ROS-free; used by the node).

    :param values: parameter name -> value for every name of the planner's parameters,
        the method options (``<method>.<option>``) included.
    :returns: the plan.
    :raises PlannerError: on invalid values or an infeasible plan.
    """
    casing = casing_from_parameters(
        float(values['casing.bottom_radius']), float(values['casing.height']),
        float(values['casing.cone_angle']), float(values['casing.wall_thickness']),
        mesh_file=str(values['casing.mesh_file']),
        with_features=bool(values['casing.with_features']),
        frame_id=str(values['frame_id']) or 'workpiece')
    scanner = ScannerModel(
        standoff=float(values['scanner.standoff']),
        standoff_min=float(values['scanner.standoff_min']),
        standoff_max=float(values['scanner.standoff_max']),
        field_width=float(values['scanner.field_width']),
        field_height=float(values['scanner.field_height']),
        fan_angle=float(values['scanner.fan_angle']),
        sector_angle=float(values['scanner.sector_angle']))
    options = PlanOptions(method=str(values['plan.method']),
                          deflection_angles=tuple(float(g) for g in
                                                  values['plan.deflection_angles']),
                          deflection_margin=float(values['plan.deflection_margin']),
                          compensate_overlap=bool(values['plan.compensate_overlap']),
                          surfaces=str(values['plan.surfaces']),
                          speed=float(values['motion.speed']),
                          adjust_time=float(values['motion.adjust_time']),
                          ring_standoff=str(values['plan.ring_standoff']),
                          max_postures=int(values['plan.max_postures']))
    options.validate()
    cell = cell_or_default(str(values['cell_file']))
    plan = plan_scan(casing, scanner, options, options_of(get_method(options.method), values),
                     cell=cell)
    if values.get('export.rapid_file'):
        write_plan(plan, str(values['export.rapid_file']), cell=cell)
    return plan


class PlannerNode(Node):
    """The ``casescan_planner`` node (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        """Declare parameters, plan with them, and set up topics and the service.

        :raises PlannerError: if the initial parameters cannot be planned.
        """
        super().__init__('casescan_planner', **kwargs)
        declare_parameters(self, PARAMETERS)
        #: parameter name -> (method name, option declaration) of every method option
        self._option_params: Dict[str, Tuple[str, OptionSpec]] = {}
        self._declare_method_options()
        qos = _qos()
        self._pub_path = self.create_publisher(PoseArray, 'scan_path', qos)
        self._pub_plan = self.create_publisher(ScanPlanMsg, 'scan_plan', qos)
        self._pub_markers = self.create_publisher(MarkerArray, 'scan_path_markers', qos)
        self._plan: Optional[ScanPlan] = None
        self._to_publish: Optional[Tuple[ScanPlan, str]] = None
        self._waiting_for_clock = False
        self._frame = str(self.get_parameter('frame_id').value)
        try:
            self._options = PlanOptions()
            plan = plan_from_values(self._values())
        except PlannerError as exc:
            self.get_logger().error(f'initial parameters cannot be planned: {exc}')
            raise
        self._set_current(plan, self._frame)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._srv = self.create_service(PlanScan, 'plan_scan', self._on_plan_scan)

    def _declare_method_options(self) -> None:
        """Load every registered method and declare its options as parameters.

        A method whose package fails to load is left out (logged): the others still work.
        """
        loaded = []
        for name in method_names():
            try:
                method = get_method(name)
            except PlannerError as exc:
                self.get_logger().error(f'planning method {name!r} not available: {exc}')
                continue
            loaded.append(name)
            specs = method.options_type.specs()
            declare_parameters(self, [s.param_spec(f'{name}.{s.name}') for s in specs])
            self._option_params.update({f'{name}.{s.name}': (name, s) for s in specs})
        self.get_logger().info(f'planning methods: {loaded}; method options: '
                               f'{sorted(self._option_params)}')

    # ------------------------------------------------------------------ state
    def _values(self, overrides: Optional[List[Parameter]] = None) -> Dict[str, Any]:
        """Return the current parameter values with ``overrides`` applied.

        :param overrides: parameters about to be set.
        :returns: name -> value (the method options included).
        """
        values = {name: self.get_parameter(name).value
                  for name in list(_DEFAULTS) + list(self._option_params)}
        for p in overrides or []:
            if p.name in values:
                values[p.name] = p.value
        return values

    def _set_current(self, plan: ScanPlan, frame: str) -> None:
        """Make ``plan`` the current plan and publish it on the three topics.

        :param plan: the plan.
        :param frame: frame id of the messages.
        """
        self._plan = plan
        if plan.options is not None:
            self._options = plan.options
        self._to_publish = (plan, frame)
        if not self._waiting_for_clock:
            # on use_sim_time the plan is stamped and published once /clock runs
            self._waiting_for_clock = not when_clock_runs(self, self._publish_current)

    def _publish_current(self) -> None:
        """Publish the plan set last, stamped with the node clock, on the three topics."""
        self._waiting_for_clock = False
        plan, frame = self._to_publish
        stamp = self.get_clock().now().to_msg()
        self._pub_plan.publish(plan_to_msg(plan, stamp, frame))
        self._pub_path.publish(plan_to_pose_array(plan, stamp, frame))
        self._pub_markers.publish(plan_markers(plan, stamp, frame))
        self.get_logger().info(f'published plan: {plan.summary()}; casing '
                               f'{casing_summary(plan.casing)}')

    @property
    def plan(self) -> Optional[ScanPlan]:
        """The current plan."""
        return self._plan

    # -------------------------------------------------------------- callbacks
    def _on_set_parameters(self, params: List[Parameter]) -> SetParametersResult:
        """Validate a parameter set by planning with it; publish the new plan if it works.

        :param params: the parameters being set.
        :returns: success, or failure with the planner's reason.
        """
        for p in params:
            if p.name in self._option_params:
                try:
                    self._option_params[p.name][1].coerce(p.value, p.name)
                except PlannerError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
            if p.name not in _DEFAULTS:
                continue
            default = _DEFAULTS[p.name]
            if isinstance(default, float) and not math.isfinite(float(p.value)):
                return SetParametersResult(successful=False,
                                           reason=f'{p.name} must be finite, got {p.value}')
        try:
            values = self._values(params)
            current = str(values['plan.method'])
            others = {self._option_params[p.name][0] for p in params
                      if p.name in self._option_params} - {current}
            for name in others:                 # only validated: they do not change the plan
                options_of(get_method(name), values)
            if not any(p.name in _DEFAULTS or self._option_params.get(p.name, ('',))[0]
                       == current for p in params):
                return SetParametersResult(successful=True, reason='')
            plan = plan_from_values(values)
        except PlannerError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        except Exception as exc:  # never let a bad set crash the node
            return SetParametersResult(successful=False,
                                       reason=f'{type(exc).__name__}: {exc}')
        self._frame = str(values['frame_id']) or 'workpiece'
        self._set_current(plan, self._frame)
        return SetParametersResult(successful=True, reason='')

    def _on_plan_scan(self, request: PlanScan.Request, response: PlanScan.Response
                      ) -> PlanScan.Response:
        """Plan for the request's casing, scanner and options; never raises.

        :param request: the request.
        :param response: the response to fill.
        :returns: the response (success + message + plan).
        """
        try:
            current = self._plan
            if casing_msg_is_empty(request.casing):
                if current is None:
                    raise PlannerError('no current casing and the request has none')
                casing = current.casing
            else:
                casing = casing_from_msg(request.casing, self._frame)
            if scanner_msg_is_empty(request.scanner):
                if current is None:
                    raise PlannerError('no current scanner and the request has none')
                scanner = current.scanner
            else:
                scanner = scanner_from_msg(request.scanner)
            options = options_from_request(request, self._options)
            options.validate()
            method = get_method(options.method)
            given = method_options_from_request(request.method_options)
            method_options = method.options_type.from_values(
                given, base=options_of(method, self._values()), prefix=method.name + '.')
            cell = cell_or_default(str(self.get_parameter('cell_file').value))
            plan = plan_scan(casing, scanner, options, method_options, cell=cell)
            frame = request.casing.frame_id or self._frame
            response.plan = plan_to_msg(plan, self.get_clock().now().to_msg(), frame)
            response.success = True
            response.message = plan.summary() + ''.join(f'; {n}' for n in plan.notes)
            if request.publish:
                self._set_current(plan, frame)
                response.message += '; published'
        except PlannerError as exc:
            response.success = False
            response.message = str(exc)
            response.plan = ScanPlanMsg()
        except Exception as exc:  # a request must never crash the node
            response.success = False
            response.message = f'internal error: {type(exc).__name__}: {exc}'
            response.plan = ScanPlanMsg()
        return response


def main(args: Optional[List[str]] = None) -> int:
    """Run the planner node until SIGINT / SIGTERM.

    :returns: exit code 0 on a clean stop, 1 when the start-up parameters cannot be planned.
    """
    return run_node(PlannerNode, label='casescan_planner', errors=(PlannerError,), args=args)


if __name__ == '__main__':
    sys.exit(main())
