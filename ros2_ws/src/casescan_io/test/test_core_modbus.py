"""Modbus/TCP round trip of the I/O image against a pymodbus server on 127.0.0.1."""
import threading
import time
from typing import Dict, Iterator, List

import pytest

from casescan_io.core.iomodule import INPUTS, OUTPUTS, IoConfig, IoModule, State
from casescan_io.core.modbus import (
    ModbusBackend, ModbusSimulator, coil_addresses, input_addresses)
from casescan_io.errors import IoInputError, ModbusError


@pytest.fixture
def sim() -> Iterator[ModbusSimulator]:
    simulator = ModbusSimulator('127.0.0.1', 0, device_id=3).start()
    try:
        yield simulator
    finally:
        simulator.stop()


def test_map_has_distinct_addresses() -> None:
    assert sorted(coil_addresses(100).values()) == list(range(100, 100 + len(OUTPUTS)))
    assert sorted(input_addresses().values()) == list(range(len(INPUTS)))


def test_exchange_round_trip(sim: ModbusSimulator) -> None:
    assert sim.port > 0
    backend = ModbusBackend('127.0.0.1', sim.port, device_id=3, timeout=1.0)
    try:
        sim.set_inputs({'scan_active': True, 'door_closed': True, 'trigger_feedback': True})
        written = {'scanner_trigger': True, 'scanner_ready': False,
                   'tracker_ok_to_robot': True, 'fault_to_robot': False}
        inputs = backend.exchange(written)
        assert sim.outputs() == written
        expected = {name: name in ('scan_active', 'door_closed', 'trigger_feedback')
                    for name in INPUTS}
        assert inputs == expected
        sim.set_input('scan_active', False)
        assert backend.exchange({})['scan_active'] is False
        assert not any(sim.outputs().values())
    finally:
        backend.stop()


def test_wrong_device_or_no_server_raises(sim: ModbusSimulator) -> None:
    wrong = ModbusBackend('127.0.0.1', sim.port, device_id=9, timeout=0.5)
    try:
        with pytest.raises(ModbusError, match='refused'):
            wrong.exchange({})
    finally:
        wrong.stop()
    port = sim.port
    sim.stop()
    gone = ModbusBackend('127.0.0.1', port, timeout=0.3)
    with pytest.raises(ModbusError):
        gone.exchange({})
    gone.stop()


def test_bad_arguments_rejected() -> None:
    with pytest.raises(IoInputError):
        ModbusBackend('127.0.0.1', 70000)
    with pytest.raises(IoInputError):
        ModbusBackend('127.0.0.1', 502, poll_rate=0.0)
    with ModbusSimulator() as simulator, pytest.raises(IoInputError):
        simulator.set_input('coffee', True)


def test_polled_module_drives_the_trigger_coil(sim: ModbusSimulator) -> None:
    """Field inputs -> Modbus -> state machine -> Modbus -> trigger coil, in a poll loop.

    The state machine runs on a clock of polls (5 ms per exchange at the 200 Hz poll rate),
    not on the wall clock: a loaded machine that stalls the poll thread stalls the module's
    time with it, so the 0.5 s watchdog measures polls, and timing is no source of failure.
    """
    lock = threading.Lock()
    module = IoModule(IoConfig(switching_latency=0.0, debounce=0.0, heartbeat_timeout=0.5),
                      now=0.0)
    backend = ModbusBackend('127.0.0.1', sim.port, device_id=3, poll_rate=200.0, timeout=1.0)

    def clock() -> float:
        return backend.exchanges * (1.0 / 200.0)
    last: Dict[str, bool] = {}
    errors: List[str] = []

    def on_inputs(inputs: Dict[str, bool]) -> None:
        with lock:
            now = clock()
            for name, value in inputs.items():
                if name == 'heartbeat':
                    if last.get(name) != value:      # a heartbeat is a toggle of the bit
                        module.set_input(name, value, now)
                elif last.get(name) != value:
                    module.set_input(name, value, now)
            last.update(inputs)
            module.update(now)
            backend.set_outputs(module.image().outputs)

    def wait_for(predicate, timeout: float = 5.0) -> bool:  # type: ignore[no-untyped-def]
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            time.sleep(0.005)
        return bool(predicate())

    beating = threading.Event()

    def robot_heartbeat() -> None:
        bit = False
        while not beating.wait(0.05):
            bit = not bit
            sim.set_input('heartbeat', bit)

    beater = threading.Thread(target=robot_heartbeat, daemon=True)
    sim.set_inputs({'door_closed': True, 'light_curtain_clear': True})
    backend.start(on_inputs, errors.append)
    beater.start()
    try:
        assert wait_for(lambda: module.image().heartbeat_ok and module.image().safety_ok)
        with lock:
            assert module.arm(True, clock()).ok
        sim.set_inputs({'program_running': True, 'tracking': True, 'scan_active': True})
        assert wait_for(lambda: sim.outputs()['scanner_trigger'])
        assert module.state == State.ACQUIRING and sim.outputs()['tracker_ok_to_robot']
        sim.set_input('door_closed', False)
        assert wait_for(lambda: sim.outputs()['fault_to_robot'])
        assert not sim.outputs()['scanner_trigger']
        assert module.state == State.FAULT and not errors
        assert backend.exchanges > 3
    finally:
        beating.set()
        beater.join(2.0)
        backend.stop()
