"""Unit tests of the I/O module state machine (plain pytest, fake clock: time is an argument)."""
import random
from typing import Callable, Dict

import pytest

from casescan_io.core.iomodule import (
    FAULT_KINDS, INPUTS, OUTPUTS, ROWS, TRANSITIONS, Fault, IoConfig, IoModule, State)
from casescan_io.errors import IoConfigError, IoInputError


class Bench:
    """A module on a fake clock; every action moves the clock and, unless told, beats."""

    def __init__(self, config: IoConfig, beat: bool = True) -> None:
        self.config = config
        self.t = 0.0
        self.m = IoModule(config, now=self.t)
        self.beat = beat
        self.settle = max(config.debounce, config.switching_latency) + 0.001

    def tick(self, dt: float = 0.01) -> None:
        self.t += dt
        if self.beat:
            self.m.set_input('heartbeat', True, self.t)
        else:
            self.m.update(self.t)

    def set(self, name: str, value: bool) -> None:
        self.tick()
        self.m.set_input(name, value, self.t)
        self.tick(self.settle)

    def goto(self, state: State) -> None:
        self.tick()
        if state == State.DISARMED:
            return
        if state == State.FAULT:
            assert self.m.inject('injected', self.t, 'setup').ok
            return
        assert self.m.arm(True, self.t).ok
        if state == State.ARMED:
            return
        for name in ('program_running', 'tracking', 'scan_active'):
            self.set(name, True)
        if state == State.PAUSED:
            self.set('tracking', False)
        assert self.m.state == state


def _heartbeat_loss(b: Bench) -> None:
    b.beat = False
    b.tick(b.config.heartbeat_timeout)


def _stuck(b: Bench) -> None:
    b.set('trigger_feedback', True)
    b.tick(b.config.trigger_stuck_timeout)


def _auto_arm(b: Bench) -> None:
    b.beat = True
    b.tick()


FIRE: Dict[str, Callable[[Bench], None]] = {
    'disarm': lambda b: b.m.arm(False, b.t),
    'safety': lambda b: b.set('door_closed', False),
    'protective_stop': lambda b: b.set('protective_stop', True),
    'heartbeat': _heartbeat_loss,
    'trigger_stuck': _stuck,
    'inject': lambda b: b.m.inject('protective_stop', b.t, 'training'),
    'arm': lambda b: b.m.arm(True, b.t),
    'auto_arm': _auto_arm,
    'scan_start': lambda b: [b.set(n, True)
                             for n in ('program_running', 'tracking', 'scan_active')],
    'scan_end': lambda b: b.set('scan_active', False),
    'program_stop': lambda b: b.set('program_running', False),
    'tracking_lost': lambda b: b.set('tracking', False),
    'tracking_regained': lambda b: b.set('tracking', True),
    'grace_expired': lambda b: b.tick(b.config.tracking_grace + 0.01),
    'reset': lambda b: b.m.reset(b.t),
}


def _action(key: str) -> str:
    for prefix in ('disarmed_', 'armed_', 'acquiring_', 'paused_', 'fault_'):
        if key.startswith(prefix):
            return key[len(prefix):]
    return key


def _config_for(key: str) -> IoConfig:
    return IoConfig(auto_arm=key == 'auto_arm',
                    trigger_feedback=key.endswith('trigger_stuck'),
                    tracking_loss_mode='fault' if key == 'paused_grace_expired' else 'pause')


def test_every_row_has_a_scenario() -> None:
    assert {_action(row.key) for row in TRANSITIONS} <= set(FIRE)
    assert len(ROWS) == len(TRANSITIONS)


@pytest.mark.parametrize('row', TRANSITIONS, ids=[r.key for r in TRANSITIONS])
def test_transition_row(row) -> None:
    bench = Bench(_config_for(row.key), beat=row.key != 'auto_arm')
    bench.goto(row.source)
    assert bench.m.state == row.source
    before = len(bench.m.history)
    FIRE[_action(row.key)](bench)
    new = list(bench.m.history)[before:]
    assert new, f'{row.key}: no transition'
    event = new[0]
    assert (event.row, event.source, event.target) == (row.key, row.source, row.target)
    assert event.cause.startswith(row.cause)
    expected_fault = Fault.PROTECTIVE_STOP if row.fault is None else row.fault
    assert event.fault == expected_fault
    if row.target == State.FAULT:
        assert bench.m.fault == expected_fault
    # the trigger is high only in ACQUIRING
    bench.tick(bench.settle)
    assert bench.m.output('scanner_trigger') == (bench.m.state == State.ACQUIRING)


def test_switching_latency_delays_the_trigger_exactly() -> None:
    m = IoModule(IoConfig(switching_latency=0.02, debounce=0.0, require_heartbeat=False))
    assert m.arm(True, 0.0).ok
    m.set_input('program_running', True, 0.1)
    m.set_input('tracking', True, 0.1)
    m.set_input('scan_active', True, 0.2)
    assert m.state == State.ACQUIRING
    assert m.next_deadline() == pytest.approx(0.22)
    m.update(0.2199)
    assert not m.output('scanner_trigger')
    m.update(0.2200)
    assert m.output('scanner_trigger')
    m.set_input('door_closed', False, 0.5)
    assert m.state == State.FAULT
    m.update(0.5199)
    assert m.output('scanner_trigger') and not m.output('fault_to_robot')
    m.update(0.52)
    assert not m.output('scanner_trigger') and m.output('fault_to_robot')


def test_debounce_filters_glitches_and_accepts_held_levels() -> None:
    m = IoModule(IoConfig(debounce=0.01, switching_latency=0.0, require_heartbeat=False))
    assert m.arm(True, 0.0).ok
    m.set_input('door_closed', False, 1.0)
    m.set_input('door_closed', True, 1.009)      # 9 ms glitch: ignored
    m.update(1.1)
    assert m.state == State.ARMED and m.value('door_closed')
    m.set_input('door_closed', False, 2.0)
    m.update(2.0099)
    assert m.state == State.ARMED
    events = m.update(2.5)
    assert [e.row for e in events] == ['armed_safety']
    assert events[0].time == pytest.approx(2.01)


def test_watchdog_faults_exactly_at_the_timeout() -> None:
    m = IoModule(IoConfig(heartbeat_timeout=0.5, switching_latency=0.0))
    m.set_input('heartbeat', False, 0.0)
    assert m.arm(True, 0.0).ok
    m.set_input('heartbeat', True, 0.3)          # any write is a heartbeat, whatever the bit
    m.update(0.7999)
    assert m.state == State.ARMED and m.image().heartbeat_ok
    events = m.update(5.0)
    assert [(e.row, e.time) for e in events] == [('armed_heartbeat', pytest.approx(0.8))]
    result = m.reset(5.0)
    assert not result.ok and 'heartbeat' in result.message
    m.set_input('heartbeat', False, 5.1)
    assert m.reset(5.1).ok and m.state == State.DISARMED


def test_watchdog_off_when_heartbeat_not_required() -> None:
    m = IoModule(IoConfig(require_heartbeat=False))
    assert m.arm(True, 0.0).ok
    m.update(100.0)
    assert m.state == State.ARMED
    assert not m.image().heartbeat_ok


def test_tracking_loss_pause_mode_waits_for_tracking() -> None:
    m = IoModule(IoConfig(tracking_grace=0.2, debounce=0.0, require_heartbeat=False))
    m.arm(True, 0.0)
    for name in ('program_running', 'tracking', 'scan_active'):
        m.set_input(name, True, 0.0)
    m.set_input('tracking', False, 1.0)
    m.update(50.0)
    assert m.state == State.PAUSED and not m.output('scanner_trigger')
    m.set_input('tracking', True, 50.0)
    assert m.state == State.ACQUIRING


def test_tracking_loss_fault_mode_faults_after_grace() -> None:
    m = IoModule(IoConfig(tracking_grace=0.2, debounce=0.002, tracking_loss_mode='fault',
                          require_heartbeat=False))
    m.arm(True, 0.0)
    for name in ('program_running', 'tracking', 'scan_active'):
        m.set_input(name, True, 0.0)
    m.update(0.1)
    m.set_input('tracking', False, 1.0)
    m.update(1.2019)
    assert m.state == State.PAUSED
    events = m.update(2.0)
    assert [(e.row, e.time) for e in events] == [('paused_grace_expired',
                                                  pytest.approx(1.202))]
    assert not m.reset(2.0).ok
    m.set_input('tracking', True, 2.0)
    m.update(2.01)
    assert m.reset(2.01).ok


@pytest.mark.parametrize('kind,signal,bad', [
    ('safety', 'door_closed', False), ('safety', 'light_curtain_clear', False),
    ('protective_stop', 'protective_stop', True), ('tracking', 'tracking', False),
])
def test_reset_refused_while_cause_present(kind: str, signal: str, bad: bool) -> None:
    m = IoModule(IoConfig(require_heartbeat=False))
    m.set_input('tracking', True, 0.0)
    m.set_input(signal, bad, 0.0)
    m.update(0.1)
    assert m.inject(kind, 0.1).ok
    result = m.reset(0.2)
    assert not result.ok and result.message.startswith('reset refused')
    assert m.state == State.FAULT and m.image().fault_cause_present
    m.set_input(signal, not bad, 0.3)
    m.update(0.4)
    assert not m.image().fault_cause_present
    assert m.reset(0.4).ok and m.state == State.DISARMED


def test_trigger_stuck_cause_and_reset() -> None:
    m = IoModule(IoConfig(trigger_feedback=True, trigger_stuck_timeout=0.05,
                          require_heartbeat=False))
    m.set_input('trigger_feedback', True, 0.0)
    events = m.update(1.0)
    assert [(e.row, e.time) for e in events] == [('disarmed_trigger_stuck',
                                                  pytest.approx(0.052))]
    assert not m.arm(True, 1.0).ok
    assert not m.reset(1.0).ok
    m.set_input('trigger_feedback', False, 1.0)
    assert m.reset(1.1).ok


def test_feedback_following_the_trigger_is_no_fault() -> None:
    m = IoModule(IoConfig(trigger_feedback=True, require_heartbeat=False))
    m.arm(True, 0.0)
    for name in ('program_running', 'tracking', 'scan_active'):
        m.set_input(name, True, 0.0)
    m.update(0.01)
    m.set_input('trigger_feedback', True, 0.01)
    m.set_input('scan_active', False, 1.0)
    m.set_input('trigger_feedback', False, 1.02)   # feedback follows within 20 ms
    m.update(2.0)
    assert m.state == State.ARMED


def test_bad_requests_are_refused_with_a_reason() -> None:
    m = IoModule(IoConfig(require_heartbeat=False))
    result = m.inject('meteor', 0.0)
    assert not result.ok and all(kind in result.message for kind in FAULT_KINDS)
    assert m.inject('safety', 0.0).ok
    assert not m.inject('safety', 0.0).ok
    result = m.arm(True, 0.1)
    assert not result.ok and 'reset' in result.message
    assert m.reset(0.2).ok
    m.set_input('door_closed', False, 0.3)
    m.set_input('protective_stop', True, 0.3)
    result = m.arm(True, 0.4)
    assert not result.ok and 'door open' in result.message and 'protective' in result.message
    with pytest.raises(IoInputError):
        m.set_input('coffee', True, 0.5)
    with pytest.raises(IoInputError):
        m.output('coffee')


def test_auto_arm_rearms_after_reset_and_manual_disarm_stops_it() -> None:
    m = IoModule(IoConfig(auto_arm=True, require_heartbeat=False), now=0.0)
    assert m.state == State.ARMED and [e.row for e in m.history] == ['auto_arm']
    m.inject('injected', 1.0)
    assert m.reset(1.1).ok and m.state == State.ARMED
    assert m.arm(False, 1.2).ok
    m.update(2.0)
    assert m.state == State.DISARMED


@pytest.mark.parametrize('changes', [
    {'switching_latency': -0.1}, {'debounce': 2.0}, {'heartbeat_timeout': 0.0},
    {'tracking_grace': float('nan')}, {'tracking_loss_mode': 'panic'},
    {'require_heartbeat': 'yes'}, {'trigger_stuck_timeout': True},
])
def test_bad_config_rejected(changes: Dict[str, object]) -> None:
    config = IoConfig().replaced(**changes)
    assert config.problems()
    with pytest.raises(IoConfigError):
        IoModule(config)
    m = IoModule()
    with pytest.raises(IoConfigError):
        m.configure(config, 1.0)
    assert m.config == IoConfig()


def test_time_never_goes_backwards() -> None:
    m = IoModule(IoConfig(require_heartbeat=False))
    m.update(10.0)
    m.set_input('door_closed', False, 5.0)
    assert m.now == pytest.approx(10.0)
    assert m.image().time == pytest.approx(10.0)


def test_random_sequences_keep_the_invariants() -> None:
    rng = random.Random(7)
    m = IoModule(IoConfig(switching_latency=0.0, debounce=0.0, tracking_loss_mode='fault',
                          tracking_grace=0.05, trigger_feedback=True))
    t = 0.0
    kinds = list(FAULT_KINDS)
    for _ in range(3000):
        t += rng.choice((0.0, 0.001, 0.02, 0.1))
        if rng.random() < 0.9:
            m.set_input('heartbeat', True, t)
        roll = rng.random()
        if roll < 0.6:
            name = rng.choice(INPUTS)
            rare = name in ('protective_stop', 'trigger_feedback')
            m.set_input(name, rng.random() < (0.1 if rare else 0.8), t)
        elif roll < 0.75:
            m.arm(rng.random() < 0.8, t)
        elif roll < 0.9:
            m.reset(t)
        elif roll < 0.93:
            m.inject(rng.choice(kinds), t)
        else:
            m.update(t)
        image = m.image()
        assert image.outputs['scanner_trigger'] == (image.state == State.ACQUIRING)
        assert image.outputs['fault_to_robot'] == (image.state == State.FAULT)
        assert (image.fault != Fault.NONE) == (image.state == State.FAULT)
    events = list(m.history)
    assert len({e.row for e in events}) > 15
    assert [e.sequence for e in events] == list(range(1, len(events) + 1))
    assert all(a.time <= b.time for a, b in zip(events, events[1:]))
    assert all(a.target == b.source for a, b in zip(events, events[1:]))


def test_take_events_returns_each_event_once() -> None:
    m = IoModule(IoConfig(require_heartbeat=False))
    m.arm(True, 0.0)
    m.arm(False, 0.1)
    assert [e.row for e in m.take_events()] == ['arm', 'armed_disarm']
    assert m.take_events() == []


def test_image_lists_every_signal() -> None:
    image = IoModule().image()
    assert set(image.inputs) == set(INPUTS) and set(image.outputs) == set(OUTPUTS)
    assert image.state == State.DISARMED and image.safety_ok
