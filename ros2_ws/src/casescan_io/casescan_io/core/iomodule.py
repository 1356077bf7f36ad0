"""The scan cell's I/O module: its I/O image and the trigger state machine (ROS-free).

The module sits between the robot controller, the optical tracker, the safety circuit and
the laser scanner (SPEC section 1 and 4.4). It raises the scanner's acquisition trigger only
while it is armed, the robot's scan output is on, the scanner is tracked and the cell is safe,
and it latches a fault until an operator reset once the fault's cause is gone.

Time is always an argument (``now``, seconds on any monotonic clock, e.g. the ROS node clock);
this module never reads a clock itself. Every transition of the state machine is one row of
:data:`TRANSITIONS`, which the documentation and the tests are generated from.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, fields, replace
from enum import IntEnum
from typing import Deque, Dict, List, Mapping, Optional, Tuple

from casescan_io.errors import IoConfigError, IoInputError


class State(IntEnum):
    """States of the I/O module (the values are those of ``IoState.STATE_*``)."""

    DISARMED = 0
    ARMED = 1
    ACQUIRING = 2
    PAUSED = 3
    FAULT = 4


class Fault(IntEnum):
    """Latched fault kinds (the values are those of ``IoState.FAULT_*``)."""

    NONE = 0
    SAFETY = 1
    HEARTBEAT = 2
    TRACKING = 3
    PROTECTIVE_STOP = 4
    TRIGGER_STUCK = 5
    INJECTED = 6


#: States in which the module is armed (the arm-related faults are watched only here).
ACTIVE_STATES: Tuple[State, ...] = (State.ARMED, State.ACQUIRING, State.PAUSED)

#: Input signals of the I/O image, in I/O-map order.
INPUTS: Tuple[str, ...] = (
    'program_running',      # robot -> module: robot program running
    'scan_active',          # robot -> module: scan segment active (scan start/stop output)
    'protective_stop',      # robot -> module: robot in protective stop
    'heartbeat',            # robot -> module: heartbeat bit; every write is one heartbeat
    'tracking',             # tracker -> module: scanner tracked
    'door_closed',          # safety circuit: cell door closed
    'light_curtain_clear',  # safety circuit: light curtain not interrupted
    'trigger_feedback',     # scanner -> module: read-back of the acquisition trigger
)

#: Inputs that pass through the debounce filter (the heartbeat is an event, not a level).
DEBOUNCED_INPUTS: Tuple[str, ...] = tuple(name for name in INPUTS if name != 'heartbeat')

#: Output signals of the I/O image, in I/O-map order.
OUTPUTS: Tuple[str, ...] = (
    'scanner_trigger',      # module -> scanner: acquisition trigger (high only in ACQUIRING)
    'scanner_ready',        # module -> robot: armed and not paused (ARMED or ACQUIRING)
    'tracker_ok_to_robot',  # module -> robot: the (debounced) tracking input
    'fault_to_robot',       # module -> robot: a fault is latched
)

#: Input values at start-up, before anything has been read: the safety circuit is assumed
#: closed (the simulated cell has no door); everything else is off.
INITIAL_INPUTS: Mapping[str, bool] = {
    'program_running': False, 'scan_active': False, 'protective_stop': False,
    'heartbeat': False, 'tracking': False, 'door_closed': True, 'light_curtain_clear': True,
    'trigger_feedback': False,
}

#: Fault kinds accepted by :meth:`IoModule.inject`, and the fault each one latches.
FAULT_KINDS: Mapping[str, Fault] = {
    'safety': Fault.SAFETY,
    'heartbeat': Fault.HEARTBEAT,
    'tracking': Fault.TRACKING,
    'protective_stop': Fault.PROTECTIVE_STOP,
    'trigger_stuck': Fault.TRIGGER_STUCK,
    'injected': Fault.INJECTED,
}

#: Tracking-loss modes: what happens when tracking stays lost past the grace time.
TRACKING_LOSS_MODES: Tuple[str, ...] = ('pause', 'fault')

#: Allowed closed ranges of the numeric configuration values (s).
CONFIG_LIMITS: Mapping[str, Tuple[float, float]] = {
    'switching_latency': (0.0, 1.0),
    'debounce': (0.0, 1.0),
    'heartbeat_timeout': (0.01, 60.0),
    'tracking_grace': (0.0, 60.0),
    'trigger_stuck_timeout': (0.001, 10.0),
}


@dataclass(frozen=True)
class IoConfig:
    """Configuration of the I/O module.

    :param switching_latency: delay from a commanded output change to the output's change, s.
    :param debounce: time an input must hold a new level before it is accepted, s.
    :param heartbeat_timeout: watchdog: longest allowed gap between robot heartbeats, s.
    :param tracking_grace: how long tracking may be lost while acquiring before
        ``tracking_loss_mode`` applies, s.
    :param tracking_loss_mode: ``'pause'`` (stay PAUSED until tracking returns) or
        ``'fault'`` (latch a tracking fault when the grace time is exceeded).
    :param require_heartbeat: when false the heartbeat watchdog is off.
    :param auto_arm: the arm switch is on at start and stays on through faults, so the module
        arms itself whenever the arm conditions hold (after start and after each reset).
    :param trigger_feedback: monitor the ``trigger_feedback`` input: feedback high while the
        trigger output is low for ``trigger_stuck_timeout`` latches a trigger-stuck fault.
    :param trigger_stuck_timeout: see ``trigger_feedback``, s.
    """

    switching_latency: float = 0.005
    debounce: float = 0.002
    heartbeat_timeout: float = 0.5
    tracking_grace: float = 0.2
    tracking_loss_mode: str = 'pause'
    require_heartbeat: bool = True
    auto_arm: bool = False
    trigger_feedback: bool = False
    trigger_stuck_timeout: float = 0.05

    def problems(self) -> List[str]:
        """Say what is wrong with this configuration.

        :returns: one sentence per bad value; empty when the configuration is valid.
        """
        out = []
        for name, (low, high) in CONFIG_LIMITS.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                out.append(f'{name} must be a number of seconds, got {value!r}')
            elif not math.isfinite(value) or not low <= value <= high:
                out.append(f'{name} = {value!r} s is outside [{low}, {high}] s')
        if self.tracking_loss_mode not in TRACKING_LOSS_MODES:
            out.append(f'tracking_loss_mode = {self.tracking_loss_mode!r}; allowed: '
                       + ', '.join(repr(m) for m in TRACKING_LOSS_MODES))
        for name in ('require_heartbeat', 'auto_arm', 'trigger_feedback'):
            if not isinstance(getattr(self, name), bool):
                out.append(f'{name} must be true or false, got {getattr(self, name)!r}')
        return out

    def validate(self) -> None:
        """Check every value.

        :raises IoConfigError: naming every bad value and its allowed range.
        """
        problems = self.problems()
        if problems:
            raise IoConfigError('; '.join(problems))

    def replaced(self, **changes: object) -> 'IoConfig':
        """Return a copy with some values changed (not validated).

        :raises IoConfigError: for an unknown configuration name.
        """
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise IoConfigError(f'unknown configuration {unknown}; known: {sorted(known)}')
        return replace(self, **changes)  # type: ignore[arg-type]


@dataclass(frozen=True)
class TransitionRow:
    """One row of the state machine's transition table.

    :param key: identifier of the row (used in events and tests).
    :param source: state the transition leaves.
    :param target: state the transition enters.
    :param when: what fires it, in words.
    :param cause: the cause recorded in the event (a detail may follow after ``': '``).
    :param fault: fault latched; ``None`` for the injection rows, whose fault is the one of
        the injected kind; ``Fault.NONE`` when no fault is latched.
    """

    key: str
    source: State
    target: State
    when: str
    cause: str
    fault: Optional[Fault] = Fault.NONE


def _build_table() -> Tuple[TransitionRow, ...]:
    rows: List[TransitionRow] = [
        TransitionRow('arm', State.DISARMED, State.ARMED,
                      'arm request (arm true) while the safety circuit is closed, the robot '
                      'heartbeat is OK (or not required), no protective stop and no stuck '
                      'trigger', 'operator armed'),
        TransitionRow('auto_arm', State.DISARMED, State.ARMED,
                      'arm switch still on (auto_arm) after start or reset, once the arm '
                      'conditions hold', 'auto arm'),
        TransitionRow('disarmed_trigger_stuck', State.DISARMED, State.FAULT,
                      'trigger feedback high while the trigger output is low for '
                      'trigger_stuck_timeout', 'trigger stuck', Fault.TRIGGER_STUCK),
        TransitionRow('disarmed_inject', State.DISARMED, State.FAULT,
                      'fault injection', 'injected', None),
        TransitionRow('armed_scan_start', State.ARMED, State.ACQUIRING,
                      'scan_active and program_running and tracking', 'scan segment started'),
        TransitionRow('acquiring_scan_end', State.ACQUIRING, State.ARMED,
                      'scan_active low', 'scan segment ended'),
        TransitionRow('acquiring_program_stop', State.ACQUIRING, State.ARMED,
                      'program_running low', 'robot program stopped'),
        TransitionRow('acquiring_tracking_lost', State.ACQUIRING, State.PAUSED,
                      'tracking low', 'tracking lost'),
        TransitionRow('paused_tracking_regained', State.PAUSED, State.ACQUIRING,
                      'tracking high again', 'tracking regained'),
        TransitionRow('paused_scan_end', State.PAUSED, State.ARMED,
                      'scan_active low', 'scan segment ended'),
        TransitionRow('paused_program_stop', State.PAUSED, State.ARMED,
                      'program_running low', 'robot program stopped'),
        TransitionRow('paused_grace_expired', State.PAUSED, State.FAULT,
                      'tracking lost for tracking_grace and tracking_loss_mode is fault',
                      'tracking lost longer than the grace time', Fault.TRACKING),
    ]
    for state in ACTIVE_STATES:
        prefix = state.name.lower()
        if state != State.ACQUIRING:  # the trigger is meant to be high while acquiring
            rows.append(TransitionRow(
                f'{prefix}_trigger_stuck', state, State.FAULT,
                'trigger feedback high while the trigger output is low for '
                'trigger_stuck_timeout', 'trigger stuck', Fault.TRIGGER_STUCK))
        rows += [
            TransitionRow(f'{prefix}_disarm', state, State.DISARMED,
                          'disarm request (arm false)', 'operator disarmed'),
            TransitionRow(f'{prefix}_safety', state, State.FAULT,
                          'door open or light curtain interrupted', 'safety circuit opened',
                          Fault.SAFETY),
            TransitionRow(f'{prefix}_protective_stop', state, State.FAULT,
                          'robot protective stop input high', 'robot protective stop',
                          Fault.PROTECTIVE_STOP),
            TransitionRow(f'{prefix}_heartbeat', state, State.FAULT,
                          'no robot heartbeat for heartbeat_timeout (require_heartbeat)',
                          'robot heartbeat missing', Fault.HEARTBEAT),
            TransitionRow(f'{prefix}_inject', state, State.FAULT,
                          'fault injection', 'injected', None),
        ]
    rows.append(TransitionRow('fault_reset', State.FAULT, State.DISARMED,
                              'reset request once the latched fault\'s cause is gone',
                              'fault reset'))
    order = {s: i for i, s in enumerate(State)}
    rows.sort(key=lambda r: order[r.source])
    return tuple(rows)


#: The transition table: every transition the state machine can make, and nothing else.
TRANSITIONS: Tuple[TransitionRow, ...] = _build_table()
ROWS: Mapping[str, TransitionRow] = {row.key: row for row in TRANSITIONS}


def transition_table_markdown() -> str:
    """Render :data:`TRANSITIONS` as a Markdown table (as in ``docs/io.md``).

    :returns: the table, one line per row, ending with a newline.
    """
    lines = ['| # | key | from | to | when | event cause | fault |',
             '|---|---|---|---|---|---|---|']
    for number, row in enumerate(TRANSITIONS, start=1):
        fault = 'of the injected kind' if row.fault is None else (
            '' if row.fault == Fault.NONE else row.fault.name)
        lines.append(f'| {number} | `{row.key}` | {row.source.name} | {row.target.name} | '
                     f'{row.when} | {row.cause} | {fault} |')
    return '\n'.join(lines) + '\n'


@dataclass(frozen=True)
class Result:
    """Outcome of a request (arm, reset, injection).

    :param ok: whether the request was carried out.
    :param message: what was done, or why it was refused.
    """

    ok: bool
    message: str


@dataclass(frozen=True)
class Transition:
    """One state transition (an event).

    :param sequence: 1 for the first transition, then 2, 3, ...
    :param time: when it happened, s (the clock of the ``now`` arguments).
    :param source: state left.
    :param target: state entered.
    :param cause: why, in words (the row's cause, possibly followed by ``': '`` and a detail).
    :param fault: fault latched by it, ``Fault.NONE`` if none.
    :param row: key of its row in :data:`TRANSITIONS`.
    """

    sequence: int
    time: float
    source: State
    target: State
    cause: str
    fault: Fault
    row: str


@dataclass(frozen=True)
class IoImage:
    """Snapshot of the whole I/O image.

    :param time: time of the snapshot, s.
    :param state: state machine state.
    :param inputs: debounced input levels by name (:data:`INPUTS`).
    :param heartbeat_ok: a robot heartbeat was seen within ``heartbeat_timeout``.
    :param safety_ok: door closed and light curtain clear.
    :param armed: operator arm switch.
    :param outputs: output levels by name (:data:`OUTPUTS`), after the switching latency.
    :param fault: latched fault.
    :param fault_cause: the latched fault's cause in words, empty if none.
    :param fault_cause_present: whether the latched fault's cause is still present.
    :param transition_count: number of transitions since start.
    :param state_since: time the current state was entered, s.
    """

    time: float
    state: State
    inputs: Mapping[str, bool]
    heartbeat_ok: bool
    safety_ok: bool
    armed: bool
    outputs: Mapping[str, bool]
    fault: Fault
    fault_cause: str
    fault_cause_present: bool
    transition_count: int
    state_since: float

    def key(self) -> tuple:
        """Everything but the time: two images with equal keys show the same I/O state."""
        return (self.state, tuple(sorted(self.inputs.items())), self.heartbeat_ok,
                self.safety_ok, self.armed, tuple(sorted(self.outputs.items())), self.fault,
                self.fault_cause, self.fault_cause_present, self.transition_count)


@dataclass
class _Pending:
    """An output change waiting for the switching latency."""

    time: float
    name: str
    value: bool
    order: int = field(default=0)


class IoModule:
    """The I/O module: I/O image, debounce, switching latency, watchdog and state machine.

    Call :meth:`update` whenever time has passed (at the latest at :meth:`next_deadline`);
    the other methods bring the module up to ``now`` themselves. Times passed in must not go
    backwards; an earlier time is taken as the latest time seen.

    :param config: configuration (validated).
    :param now: start time, s.
    :param initial: input levels at start (default :data:`INITIAL_INPUTS`).
    :param history: number of transitions kept in :attr:`history`.
    :raises IoConfigError: for an invalid configuration.
    :raises IoInputError: for an unknown input name in ``initial``.
    """

    def __init__(self, config: Optional[IoConfig] = None, now: float = 0.0,
                 initial: Optional[Mapping[str, bool]] = None, history: int = 1000) -> None:
        """Start DISARMED at ``now`` (armed at once with ``auto_arm`` if the conditions hold)."""
        self._config = config if config is not None else IoConfig()
        self._config.validate()
        levels = dict(INITIAL_INPUTS)
        for name, value in (initial or {}).items():
            self._check_input(name)
            levels[name] = bool(value)
        self._now = float(now)
        self._raw: Dict[str, bool] = {n: levels[n] for n in DEBOUNCED_INPUTS}
        self._value: Dict[str, bool] = dict(self._raw)
        self._accept_at: Dict[str, Optional[float]] = {n: None for n in DEBOUNCED_INPUTS}
        self._heartbeat_bit = levels['heartbeat']
        self._heartbeat_last: Optional[float] = None
        self._switch = self._config.auto_arm
        self._state = State.DISARMED
        self._since = self._now
        self._fault = Fault.NONE
        self._fault_cause = ''
        self._lost_since: Optional[float] = None
        self._stuck_since: Optional[float] = None
        self._commanded = self._desired_outputs()
        self._actual = dict(self._commanded)
        self._pending: List[_Pending] = []
        self._order = 0
        self._sequence = 0
        self.history: Deque[Transition] = deque(maxlen=history)
        self._unread: List[Transition] = []
        self._step()

    # ----------------------------------------------------------------- public interface
    @property
    def config(self) -> IoConfig:
        """The current configuration."""
        return self._config

    @property
    def state(self) -> State:
        """The current state."""
        return self._state

    @property
    def fault(self) -> Fault:
        """Latched fault; ``Fault.NONE`` when there is none."""
        return self._fault

    @property
    def now(self) -> float:
        """The latest time the module has been brought up to, s."""
        return self._now

    def output(self, name: str) -> bool:
        """Level of an output after the switching latency.

        :raises IoInputError: for an unknown output name.
        """
        if name not in OUTPUTS:
            raise IoInputError(f'unknown output {name!r}; outputs: {", ".join(OUTPUTS)}')
        return self._actual[name]

    def value(self, name: str) -> bool:
        """Debounced level of an input (the heartbeat: its last bit value).

        :raises IoInputError: for an unknown input name.
        """
        self._check_input(name)
        return self._heartbeat_bit if name == 'heartbeat' else self._value[name]

    def configure(self, config: IoConfig, now: float) -> None:
        """Replace the configuration; pending debounce and output changes keep their times.

        Turning ``auto_arm`` on also turns the arm switch on.

        :raises IoConfigError: for an invalid configuration (the old one stays).
        """
        config.validate()
        self._advance(now)
        if config.auto_arm and not self._config.auto_arm:
            self._switch = True
        self._config = config
        self._step()

    def update(self, now: float) -> List[Transition]:
        """Bring the module up to ``now``: debounce, latencies, watchdog, grace time.

        Everything due between the last call and ``now`` is processed in time order, so each
        transition carries the exact time it became due.

        :param now: current time, s.
        :returns: the transitions made during this call.
        """
        mark = self._sequence
        self._advance(now)
        return [t for t in self.history if t.sequence > mark]

    def set_input(self, name: str, value: bool, now: float) -> List[Transition]:
        """Write an input signal.

        Debounced inputs take the new level once it has held for ``debounce``; every write of
        ``'heartbeat'`` counts as one heartbeat, whatever its value.

        :param name: one of :data:`INPUTS`.
        :param value: level.
        :param now: time of the write, s.
        :returns: the transitions made during this call.
        :raises IoInputError: for an unknown input name.
        """
        self._check_input(name)
        mark = self._sequence
        self._advance(now)
        value = bool(value)
        if name == 'heartbeat':
            self._heartbeat_bit = value
            self._heartbeat_last = self._now
        elif value != self._raw[name]:
            self._raw[name] = value
            self._accept_at[name] = (None if value == self._value[name]
                                     else self._now + self._config.debounce)
        self._advance(self._now)
        return [t for t in self.history if t.sequence > mark]

    def arm(self, on: bool, now: float) -> Result:
        """Set the operator arm switch: on arms the module, off disarms it.

        :param on: true to arm, false to disarm.
        :param now: time of the request, s.
        :returns: ok and what was done, or not ok and why it was refused.
        """
        self._advance(now)
        if on:
            if self._state == State.FAULT:
                return Result(False, f'arm refused: fault latched ({self._fault.name}: '
                                     f'{self._fault_cause}); reset it first')
            if self._state != State.DISARMED:
                self._switch = True
                return Result(True, f'already armed (state {self._state.name})')
            blockers = self._arm_blockers()
            if blockers:
                return Result(False, 'arm refused: ' + '; '.join(blockers))
            self._switch = True
            self._transition('arm')
            self._step()
            return Result(True, f'armed (state {self._state.name})')
        self._switch = False
        if self._state in ACTIVE_STATES:
            self._transition(f'{self._state.name.lower()}_disarm')
            self._step()
            return Result(True, 'disarmed')
        if self._state == State.FAULT:
            return Result(True, 'arm switch off; the fault stays latched until reset')
        return Result(True, 'already disarmed')

    def reset(self, now: float) -> Result:
        """Operator reset of a latched fault; refused while the fault's cause is present.

        :param now: time of the request, s.
        :returns: ok and the new state, or not ok and what still causes the fault.
        """
        self._advance(now)
        if self._state != State.FAULT:
            return Result(True, f'no fault latched (state {self._state.name}); nothing to reset')
        present = self._cause_present()
        if present:
            return Result(False, f'reset refused: {present}')
        cleared = self._fault.name
        self._transition('fault_reset')
        self._step()
        return Result(True, f'fault {cleared} reset; state {self._state.name}')

    def inject(self, kind: str, now: float, cause: str = '') -> Result:
        """Force a fault of a given kind (tests and operator training).

        The fault latches like a real one; a reset is accepted once the real cause of that
        kind is absent (an ``'injected'`` fault has no real cause).

        :param kind: one of :data:`FAULT_KINDS`.
        :param now: time of the request, s.
        :param cause: free text added to the event's cause.
        :returns: ok, or not ok for an unknown kind or an already latched fault.
        """
        self._advance(now)
        if kind not in FAULT_KINDS:
            return Result(False, f'unknown fault kind {kind!r}; kinds: '
                                 + ', '.join(FAULT_KINDS))
        if self._state == State.FAULT:
            return Result(False, f'a fault is already latched ({self._fault.name}: '
                                 f'{self._fault_cause}); reset it first')
        detail = kind + (f' ({cause})' if cause else '')
        self._transition(f'{self._state.name.lower()}_inject', FAULT_KINDS[kind], detail)
        self._step()
        return Result(True, f'fault {FAULT_KINDS[kind].name} injected')

    def take_events(self) -> List[Transition]:
        """Return the transitions made since the last call, oldest first, and forget them."""
        out, self._unread = self._unread, []
        return out

    def next_deadline(self) -> Optional[float]:
        """Earliest future time at which something is due without any new input, s.

        :returns: the time, or ``None`` when nothing is pending.
        """
        return self._next_deadline()

    def image(self) -> IoImage:
        """Snapshot of the I/O image at the latest time seen."""
        present = self._cause_present() if self._state == State.FAULT else None
        inputs = dict(self._value)
        inputs['heartbeat'] = self._heartbeat_bit
        return IoImage(
            time=self._now, state=self._state, inputs=inputs,
            heartbeat_ok=self._heartbeat_seen(), safety_ok=self._safety_ok(),
            armed=self._switch, outputs=dict(self._actual), fault=self._fault,
            fault_cause=self._fault_cause, fault_cause_present=present is not None,
            transition_count=self._sequence, state_since=self._since)

    # ----------------------------------------------------------------- internals
    @staticmethod
    def _check_input(name: str) -> None:
        if name not in INPUTS:
            raise IoInputError(f'unknown input {name!r}; inputs: {", ".join(INPUTS)}')

    def _safety_ok(self) -> bool:
        return self._value['door_closed'] and self._value['light_curtain_clear']

    def _heartbeat_seen(self) -> bool:
        last = self._heartbeat_last
        return last is not None and self._now < last + self._config.heartbeat_timeout

    def _watchdog_ok(self) -> bool:
        return not self._config.require_heartbeat or self._heartbeat_seen()

    def _stuck_condition(self) -> bool:
        # In ACQUIRING the trigger is meant to be high: feedback high is then no fault.
        return (self._config.trigger_feedback and self._value['trigger_feedback']
                and not self._actual['scanner_trigger'] and self._state != State.ACQUIRING)

    def _arm_blockers(self) -> List[str]:
        out = []
        if not self._value['door_closed']:
            out.append('door open')
        if not self._value['light_curtain_clear']:
            out.append('light curtain interrupted')
        if not self._watchdog_ok():
            out.append(self._heartbeat_text())
        if self._value['protective_stop']:
            out.append('robot protective stop active')
        if self._stuck_condition():
            out.append('trigger feedback high while the trigger output is low')
        return out

    def _heartbeat_text(self) -> str:
        if self._heartbeat_last is None:
            return 'no robot heartbeat received yet'
        return (f'no robot heartbeat for {self._now - self._heartbeat_last:.3f} s '
                f'(timeout {self._config.heartbeat_timeout} s)')

    def _cause_present(self) -> Optional[str]:
        fault = self._fault
        if fault == Fault.SAFETY and not self._safety_ok():
            parts = [w for w, bad in (('door open', not self._value['door_closed']),
                                      ('light curtain interrupted',
                                       not self._value['light_curtain_clear'])) if bad]
            return 'safety circuit still open (' + ', '.join(parts) + ')'
        if fault == Fault.HEARTBEAT and not self._watchdog_ok():
            return 'robot heartbeat still missing: ' + self._heartbeat_text()
        if fault == Fault.TRACKING and not self._value['tracking']:
            return 'scanner still not tracked'
        if fault == Fault.PROTECTIVE_STOP and self._value['protective_stop']:
            return 'robot protective stop still active'
        if fault == Fault.TRIGGER_STUCK and self._stuck_condition():
            return 'trigger feedback still high while the trigger output is low'
        return None

    def _desired_outputs(self) -> Dict[str, bool]:
        return {
            'scanner_trigger': self._state == State.ACQUIRING,
            'scanner_ready': self._state in (State.ARMED, State.ACQUIRING),
            'tracker_ok_to_robot': self._value['tracking'],
            'fault_to_robot': self._state == State.FAULT,
        }

    def _next_deadline(self) -> Optional[float]:
        times = [t for t in self._accept_at.values() if t is not None]
        times += [p.time for p in self._pending]
        if self._state in ACTIVE_STATES and self._config.require_heartbeat \
                and self._heartbeat_last is not None:
            times.append(self._heartbeat_last + self._config.heartbeat_timeout)
        if self._state == State.PAUSED and self._config.tracking_loss_mode == 'fault' \
                and self._lost_since is not None:
            times.append(self._lost_since + self._config.tracking_grace)
        if self._stuck_since is not None and self._state != State.FAULT:
            times.append(self._stuck_since + self._config.trigger_stuck_timeout)
        return min(times) if times else None

    def _advance(self, now: float) -> None:
        now = float(now)
        if not math.isfinite(now):
            raise IoInputError(f'time must be finite, got {now!r}')
        now = max(now, self._now)
        for _ in range(100000):
            due = self._next_deadline()
            if due is None or due > now:
                break
            self._now = max(due, self._now)
            self._step()
        else:  # pragma: no cover - a deadline that is never consumed is a bug
            raise RuntimeError('I/O module deadlines do not advance')
        self._now = now
        self._step()

    def _step(self) -> None:
        """Process everything due at ``self._now``."""
        t = self._now
        for name, due in self._accept_at.items():
            if due is not None and due <= t:
                self._value[name] = self._raw[name]
                self._accept_at[name] = None
        self._apply_outputs(t)
        for _ in range(len(TRANSITIONS)):
            if not self._evaluate(t):
                break
        desired = self._desired_outputs()
        for name in OUTPUTS:
            if desired[name] != self._commanded[name]:
                self._commanded[name] = desired[name]
                self._order += 1
                self._pending.append(_Pending(t + self._config.switching_latency, name,
                                              desired[name], self._order))
        self._apply_outputs(t)
        if self._stuck_condition() and self._state != State.FAULT:
            if self._stuck_since is None:
                self._stuck_since = t
        else:
            self._stuck_since = None

    def _apply_outputs(self, t: float) -> None:
        due = sorted((p for p in self._pending if p.time <= t), key=lambda p: (p.time, p.order))
        for change in due:
            self._actual[change.name] = change.value
        self._pending = [p for p in self._pending if p.time > t]

    def _evaluate(self, t: float) -> bool:
        """Make at most one transition due at ``t``; return whether one was made."""
        state = self._state
        prefix = state.name.lower()
        stuck = (self._stuck_since is not None and self._stuck_condition()
                 and t >= self._stuck_since + self._config.trigger_stuck_timeout)
        if state == State.DISARMED:
            if stuck:
                return self._transition('disarmed_trigger_stuck')
            if self._switch and not self._arm_blockers():
                return self._transition('auto_arm')
            return False
        if state == State.FAULT:
            return False
        if not self._safety_ok():
            return self._transition(f'{prefix}_safety')
        if self._value['protective_stop']:
            return self._transition(f'{prefix}_protective_stop')
        if not self._watchdog_ok():
            return self._transition(f'{prefix}_heartbeat', detail=self._heartbeat_text())
        if stuck:
            return self._transition(f'{prefix}_trigger_stuck')
        scan, running = self._value['scan_active'], self._value['program_running']
        tracked = self._value['tracking']
        if state == State.ARMED:
            if scan and running and tracked:
                return self._transition('armed_scan_start')
            return False
        if not running:
            return self._transition(f'{prefix}_program_stop')
        if not scan:
            return self._transition(f'{prefix}_scan_end')
        if state == State.ACQUIRING:
            if not tracked:
                return self._transition('acquiring_tracking_lost')
            return False
        if tracked:
            return self._transition('paused_tracking_regained')
        if self._config.tracking_loss_mode == 'fault' and self._lost_since is not None \
                and t >= self._lost_since + self._config.tracking_grace:
            return self._transition('paused_grace_expired')
        return False

    def _transition(self, key: str, fault: Optional[Fault] = None, detail: str = '') -> bool:
        row = ROWS[key]
        if row.source != self._state:
            raise RuntimeError(f'transition {key} from {self._state.name} is not in the table')
        latched = row.fault if row.fault is not None else fault
        if latched is None:
            raise RuntimeError(f'transition {key} needs the fault kind')
        cause = row.cause + (f': {detail}' if detail else '')
        self._sequence += 1
        event = Transition(self._sequence, self._now, row.source, row.target, cause, latched,
                           key)
        self.history.append(event)
        self._unread.append(event)
        self._state = row.target
        self._since = self._now
        if row.target == State.FAULT:
            self._fault, self._fault_cause = latched, cause
            if not self._config.auto_arm:
                self._switch = False
        elif row.source == State.FAULT:
            self._fault, self._fault_cause = Fault.NONE, ''
        self._lost_since = self._now if row.target == State.PAUSED else None
        if row.target == State.FAULT:
            self._stuck_since = None
        return True
