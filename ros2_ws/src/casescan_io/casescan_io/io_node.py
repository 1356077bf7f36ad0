"""``io_node``: the scan cell's I/O module over ROS topics and services (node ``casescan_io``).

Thin node around :class:`casescan_io.core.iomodule.IoModule`: input topics and services feed
the module with the node clock's time (simulated time when ``use_sim_time`` is true); the
module's deadlines (debounce, switching latency, watchdog, grace time) are met with one-shot
timers on that same clock. With ``use_sim_time`` the module starts at the first ``/clock``
message, so every stamp lies on the simulated time line (inputs before it are ignored,
requests refused). With ``backend:=modbus`` the inputs and outputs are exchanged with a
remote Modbus/TCP module instead of the ``io/robot|tracker|safety/*`` topics.
"""
from __future__ import annotations

import sys
import threading
from typing import Any, Dict, List, Optional, Tuple

from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.timer import Timer
from std_msgs.msg import Bool
from std_srvs.srv import SetBool, Trigger

from casescan_msgs.msg import IoEvent, IoState
from casescan_msgs.srv import InjectFault

from casescan_common.clock import clock_running, when_clock_runs
from casescan_common.core.params import ParamSpec
from casescan_common.node import run_node
from casescan_common.params import declare_parameters

from casescan_io.conversions import event_to_msg, image_to_msg
from casescan_io.core.iomodule import CONFIG_LIMITS, TRACKING_LOSS_MODES, IoConfig, IoModule
from casescan_io.core.modbus import ModbusBackend
from casescan_io.errors import IoError

BACKENDS = ('ros', 'modbus')

#: Input topics (relative names) and the input of the I/O image each one writes.
INPUT_TOPICS: Dict[str, str] = {
    'io/robot/program_running': 'program_running',
    'io/robot/scan_active': 'scan_active',
    'io/robot/protective_stop': 'protective_stop',
    'io/robot/heartbeat': 'heartbeat',
    'io/tracker/tracking': 'tracking',
    'io/safety/door_closed': 'door_closed',
    'io/safety/light_curtain_clear': 'light_curtain_clear',
    'io/scanner/trigger_feedback': 'trigger_feedback',
}

_CORE_PARAMS = ('switching_latency', 'debounce', 'heartbeat_timeout', 'tracking_grace',
                'tracking_loss_mode', 'require_heartbeat', 'auto_arm', 'trigger_feedback',
                'trigger_stuck_timeout')
_SECONDS = {
    'switching_latency': 'delay from a commanded output change to the output change, s',
    'debounce': 'time an input must hold a new level before it is accepted, s',
    'heartbeat_timeout': 'watchdog: longest allowed gap between robot heartbeats, s',
    'tracking_grace': 'how long tracking may be lost while acquiring before '
                      'tracking_loss_mode applies, s',
    'trigger_stuck_timeout': 'trigger feedback high with the trigger low this long = '
                             'trigger stuck fault, s',
}
_STATE_RATE = (0.1, 100.0)
_POLL_RATE = (1.0, 1000.0)


#: The io node's parameters (declared from this table; docs/parameters/io_node.md is
#: generated from it: python tools/gen_param_docs.py).
PARAMETERS: Tuple[ParamSpec, ...] = (
    *(ParamSpec(name, float(getattr(IoConfig(), name)), text, CONFIG_LIMITS[name])
      for name, text in _SECONDS.items()),
    ParamSpec('tracking_loss_mode', IoConfig().tracking_loss_mode,
              'tracking lost past tracking_grace while acquiring: pause (wait) or fault '
              '(latch)', choices=TRACKING_LOSS_MODES),
    ParamSpec('require_heartbeat', bool(IoConfig().require_heartbeat), 'heartbeat watchdog on'),
    ParamSpec('auto_arm', bool(IoConfig().auto_arm), 'arm switch on at start and through faults'),
    ParamSpec('trigger_feedback', bool(IoConfig().trigger_feedback),
              'watch io/scanner/trigger_feedback for a stuck trigger'),
    ParamSpec('state_rate', 10.0, 'steady publishing rate of io/state, Hz', _STATE_RATE),
    ParamSpec('backend', 'ros', 'where the I/O image lives: ros (topics) or modbus (Modbus/TCP)',
              read_only=True, choices=BACKENDS),
    ParamSpec('modbus.host', '127.0.0.1', 'address of the Modbus/TCP I/O module',
              read_only=True),
    ParamSpec('modbus.port', 502, 'TCP port of the Modbus/TCP I/O module', (1, 65535),
              read_only=True),
    ParamSpec('modbus.device_id', 1, 'Modbus device (unit) id of the I/O module', (0, 255),
              read_only=True),
    ParamSpec('modbus.poll_rate', 100.0, 'exchanges per second with the Modbus module, Hz',
              _POLL_RATE, read_only=True),
    ParamSpec('modbus.timeout', 0.2, 'time allowed for one Modbus request, s', (0.01, 10.0),
              read_only=True),
)


class IoNode(Node):
    """The I/O module node.

    :raises IoError: when the start-up parameters are invalid.
    """

    def __init__(self) -> None:
        """Declare the parameters, build the module, create topics, services and timers."""
        super().__init__('casescan_io')
        self._lock = threading.RLock()
        declare_parameters(self, PARAMETERS)
        config = self._config_from({})
        config.validate()
        self._backend_name = self.get_parameter('backend').value
        if self._backend_name not in BACKENDS:
            raise IoError(f'backend {self._backend_name!r}; allowed: {", ".join(BACKENDS)}')
        self._offset = 0.0
        self._last_core = 0.0
        # on use_sim_time the module starts at the first /clock message (its time line and
        # every stamp it publishes are then simulated time); inputs and requests before that
        # are refused
        self._started = clock_running(self)
        self._module = IoModule(config, now=self._core_now())
        self._last_key: Optional[tuple] = None
        self._last_trigger: Optional[bool] = None
        self._deadline_timer: Optional[Timer] = None
        self._deadline: Optional[float] = None
        self._modbus: Optional[ModbusBackend] = None
        self._modbus_inputs: Dict[str, bool] = {}
        self._modbus_error = ''

        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             history=HistoryPolicy.KEEP_LAST)
        events_qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL,
                                history=HistoryPolicy.KEEP_LAST)
        self._trigger_pub = self.create_publisher(Bool, 'io/scanner/trigger', latched)
        self._state_pub = self.create_publisher(IoState, 'io/state', 10)
        self._event_pub = self.create_publisher(IoEvent, 'io/events', events_qos)
        if self._backend_name == 'ros':
            for topic, name in INPUT_TOPICS.items():
                self.create_subscription(Bool, topic, self._input_callback(name), 10)
        self.create_service(SetBool, 'io/arm', self._on_arm)
        self.create_service(Trigger, 'io/reset', self._on_reset)
        self.create_service(SetBool, 'io/set_safety', self._on_set_safety)
        self.create_service(InjectFault, 'io/inject_fault', self._on_inject)
        self._state_timer = self.create_timer(
            1.0 / self.get_parameter('state_rate').value, self._on_state_timer)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        if self._backend_name == 'modbus':
            self._start_modbus()
        if self._started:
            self._start_module()
        else:
            self.get_logger().info('use_sim_time: the I/O module starts at the first /clock')
            when_clock_runs(self, self._start_module)

    def _start_module(self) -> None:
        """Start the module on the running node clock and publish its first image."""
        config = self._config_from({})
        with self._lock:
            if not self._started:
                self._module = IoModule(config, now=self._core_now())
                self._started = True
            self._after(force=True)
        self.get_logger().info(
            f'I/O module up: backend {self._backend_name}, state {self._module.state.name}, '
            f'latency {config.switching_latency} s, debounce {config.debounce} s, heartbeat '
            f'timeout {config.heartbeat_timeout} s'
            + ('' if config.require_heartbeat else ' (watchdog off)'))

    def _refused_before_clock(self, response: Any) -> bool:
        """Fill a refusal into ``response`` while the module waits for /clock."""
        if self._started:
            return False
        response.success = False
        response.message = ('the I/O module has not started: use_sim_time is true and no '
                            '/clock message arrived yet (start the simulator, or '
                            'use_sim_time:=false)')
        return True

    # ------------------------------------------------------------------ parameters
    def _config_from(self, changes: Dict[str, Any]) -> IoConfig:
        values = {name: changes.get(name, self.get_parameter(name).value)
                  for name in _CORE_PARAMS}
        return IoConfig(**values)

    def _on_set_parameters(self, params: List[Parameter]) -> SetParametersResult:
        changes = {p.name: p.value for p in params}
        problems: List[str] = []
        rate = changes.get('state_rate')
        if rate is not None and not (isinstance(rate, float)
                                     and _STATE_RATE[0] <= rate <= _STATE_RATE[1]):
            problems.append(f'state_rate = {rate!r} Hz outside {list(_STATE_RATE)} Hz')
        for p in params:
            if p.name in _CORE_PARAMS and p.name in _SECONDS \
                    and p.type_ != Parameter.Type.DOUBLE:
                problems.append(f'{p.name} must be a floating-point number of seconds')
        if problems:
            return SetParametersResult(successful=False, reason='; '.join(problems))
        try:
            config = self._config_from(changes)
        except TypeError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        problems = config.problems()
        if problems:
            return SetParametersResult(successful=False, reason='; '.join(problems))
        with self._lock:
            if self._started and any(name in changes for name in _CORE_PARAMS):
                self._module.configure(config, self._core_now())
                self._after()
            if rate is not None:
                self.destroy_timer(self._state_timer)
                self._state_timer = self.create_timer(1.0 / rate, self._on_state_timer)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ time and output
    def _core_now(self) -> float:
        """Node clock time on the module's (never decreasing) time line, s."""
        node_now = self.get_clock().now().nanoseconds * 1e-9
        if node_now + self._offset < self._last_core:
            # The clock jumped back (e.g. a simulator restarted /clock): keep the module's
            # time line continuous; every deadline keeps its remaining duration.
            self.get_logger().warning(
                f'clock jumped back by {self._last_core - node_now - self._offset:.3f} s')
            self._offset = self._last_core - node_now
        self._last_core = node_now + self._offset
        return self._last_core

    def _after(self, force: bool = False) -> None:
        """Publish what changed and schedule the next deadline (call with the lock held)."""
        module = self._module
        for event in module.take_events():
            self._event_pub.publish(event_to_msg(event, self._offset))
            self.get_logger().info(
                f'#{event.sequence} {event.source.name} -> {event.target.name}: {event.cause}')
        image = module.image()
        if force or image.key() != self._last_key:
            self._last_key = image.key()
            self._state_pub.publish(image_to_msg(image, image.time - self._offset,
                                                 self._offset))
        trigger = image.outputs['scanner_trigger']
        if force or trigger != self._last_trigger:
            self._last_trigger = trigger
            self._trigger_pub.publish(Bool(data=trigger))
        if self._modbus is not None:
            self._modbus.set_outputs(image.outputs)
        self._schedule(module.next_deadline())

    def _schedule(self, deadline: Optional[float]) -> None:
        if deadline == self._deadline and self._deadline_timer is not None:
            return
        if self._deadline_timer is not None:
            self.destroy_timer(self._deadline_timer)
            self._deadline_timer = None
        self._deadline = deadline
        if deadline is None:
            return
        delay = max(deadline - self._module.now, 1e-5)
        self._deadline_timer = self.create_timer(delay, self._on_deadline)

    def _on_deadline(self) -> None:
        with self._lock:
            if self._deadline_timer is not None:
                self.destroy_timer(self._deadline_timer)
                self._deadline_timer = None
            self._deadline = None
            self._module.update(self._core_now())
            self._after()

    def _on_state_timer(self) -> None:
        if not self._started:     # the first image goes out when the module starts
            return
        with self._lock:
            self._module.update(self._core_now())
            self._after()
            image = self._module.image()
            self._state_pub.publish(image_to_msg(image, image.time - self._offset,
                                                 self._offset))

    # ------------------------------------------------------------------ inputs
    def _input_callback(self, name: str):  # type: ignore[no-untyped-def]
        def callback(msg: Bool) -> None:
            if not self._started:
                return
            with self._lock:
                self._module.set_input(name, bool(msg.data), self._core_now())
                self._after()
        return callback

    def _start_modbus(self) -> None:
        get = self.get_parameter
        self._modbus = ModbusBackend(
            get('modbus.host').value, get('modbus.port').value,
            device_id=get('modbus.device_id').value, timeout=get('modbus.timeout').value,
            poll_rate=get('modbus.poll_rate').value)
        self._modbus.start(self._on_modbus_inputs, self._on_modbus_error)

    def _on_modbus_inputs(self, inputs: Dict[str, bool]) -> None:
        if not self._started:
            return
        with self._lock:
            if self._modbus_error:
                self.get_logger().info('Modbus module reachable again')
                self._modbus_error = ''
            now = self._core_now()
            for name, value in inputs.items():
                # Levels are written on change; the heartbeat bit counts when it toggles,
                # so its first read (a level, not a toggle) is no heartbeat.
                previous = self._modbus_inputs.get(name)
                if previous != value and not (name == 'heartbeat' and previous is None):
                    self._module.set_input(name, value, now)
            self._modbus_inputs = dict(inputs)
            self._module.update(now)
            self._after()

    def _on_modbus_error(self, message: str) -> None:
        with self._lock:
            if message != self._modbus_error:
                self.get_logger().error(message)
                self._modbus_error = message

    # ------------------------------------------------------------------ services
    def _on_arm(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        if self._refused_before_clock(response):
            return response
        with self._lock:
            result = self._module.arm(bool(request.data), self._core_now())
            self._after()
        response.success, response.message = result.ok, result.message
        return response

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self._refused_before_clock(response):
            return response
        with self._lock:
            result = self._module.reset(self._core_now())
            self._after()
        response.success, response.message = result.ok, result.message
        return response

    def _on_set_safety(self, request: SetBool.Request,
                       response: SetBool.Response) -> SetBool.Response:
        if self._backend_name != 'ros':
            response.success = False
            response.message = ('the safety circuit is read from the Modbus module '
                                f'(backend {self._backend_name}); it cannot be simulated here')
            return response
        if self._refused_before_clock(response):
            return response
        with self._lock:
            module = self._module
            module.set_input('door_closed', bool(request.data), self._core_now())
            self._after()
            curtain = module.value('light_curtain_clear')
        door = 'door closed' if request.data else 'door open'
        response.success = True
        response.message = (f'{door} (effective after the {module.config.debounce} s '
                            'debounce)' + ('' if curtain else '; light curtain interrupted'))
        return response

    def _on_inject(self, request: InjectFault.Request,
                   response: InjectFault.Response) -> InjectFault.Response:
        if self._refused_before_clock(response):
            return response
        with self._lock:
            result = self._module.inject(request.kind, self._core_now(), request.cause)
            self._after()
        response.success, response.message = result.ok, result.message
        return response

    # ------------------------------------------------------------------ shutdown
    def close(self) -> None:
        """Stop the Modbus polling and write all outputs low (safe state)."""
        if self._modbus is not None:
            self._modbus.stop()
            try:
                self._modbus.exchange({})
            except IoError as exc:
                self.get_logger().warning(f'could not write the outputs low: {exc}')
            self._modbus.stop()
            self._modbus = None


def main(args: Optional[List[str]] = None) -> int:
    """Run the io node until SIGINT or SIGTERM (both end it with exit code 0).

    :returns: process exit code: 0, or 2 when the start-up parameters are invalid.
    """
    return run_node(IoNode, label='casescan_io', errors=(IoError, ParameterException),
                    error_code=2, error_prefix='invalid parameters: ', close=IoNode.close,
                    args=args)


if __name__ == '__main__':
    sys.exit(main())
