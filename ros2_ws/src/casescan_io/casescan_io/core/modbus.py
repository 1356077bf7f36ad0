"""Modbus/TCP mapping of the I/O image: a client backend and a small simulated module (ROS-free).

The I/O image of :mod:`casescan_io.core.iomodule` maps onto a remote I/O module or PLC as:

- coils (function codes 1/5/15, written by casescan): the outputs, in :data:`OUTPUTS` order
  from ``coil_base``;
- discrete inputs (function code 2, read by casescan): the inputs, in :data:`INPUTS` order
  from ``input_base``.

:class:`ModbusBackend` polls such a module (write all coils, then read all discrete inputs)
in a thread of its own; :class:`ModbusSimulator` is a pymodbus server holding that map, used by
the tests and for trying the backend without hardware.
"""
from __future__ import annotations

import asyncio
import threading
from typing import Callable, Dict, List, Mapping, Optional, Tuple

from pymodbus.client import ModbusTcpClient
from pymodbus.exceptions import ModbusException
from pymodbus.server import ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from casescan_io.core.iomodule import INPUTS, OUTPUTS
from casescan_io.errors import IoInputError, ModbusError

_READ_COILS = 1
_READ_DISCRETE_INPUTS = 2


def coil_addresses(coil_base: int = 0) -> Dict[str, int]:
    """Coil address of each output.

    :param coil_base: address of the first coil.
    :returns: output name -> coil address.
    """
    return {name: coil_base + i for i, name in enumerate(OUTPUTS)}


def input_addresses(input_base: int = 0) -> Dict[str, int]:
    """Discrete-input address of each input.

    :param input_base: address of the first discrete input.
    :returns: input name -> discrete-input address.
    """
    return {name: input_base + i for i, name in enumerate(INPUTS)}


def register_map_markdown(coil_base: int = 0, input_base: int = 0) -> str:
    """Render the Modbus map as a Markdown table (as in ``docs/io.md``).

    :returns: the table, ending with a newline.
    """
    lines = ['| table | address | signal | direction |', '|---|---|---|---|']
    for name, address in coil_addresses(coil_base).items():
        lines.append(f'| coil | {address} | `{name}` | casescan -> module (written) |')
    for name, address in input_addresses(input_base).items():
        lines.append(f'| discrete input | {address} | `{name}` | module -> casescan (read) |')
    return '\n'.join(lines) + '\n'


class ModbusBackend:
    """Client side: exchanges the I/O image with a remote module over Modbus/TCP.

    :param host: module address (name or IP).
    :param port: TCP port (502 on most modules).
    :param device_id: Modbus unit / device id of the module.
    :param timeout: time allowed for one request, s.
    :param poll_rate: exchanges per second of the polling thread, Hz.
    :param coil_base: address of the first output coil.
    :param input_base: address of the first discrete input.
    :raises IoInputError: for a bad port, device id, timeout or rate.
    """

    def __init__(self, host: str, port: int = 502, device_id: int = 1, timeout: float = 0.2,
                 poll_rate: float = 50.0, coil_base: int = 0, input_base: int = 0) -> None:
        """Check the arguments and create the (not yet connected) client."""
        if not 1 <= int(port) <= 65535:
            raise IoInputError(f'modbus port {port} outside 1..65535')
        if not 0 <= int(device_id) <= 255:
            raise IoInputError(f'modbus device id {device_id} outside 0..255')
        if not timeout > 0 or not poll_rate > 0:
            raise IoInputError(f'modbus timeout ({timeout} s) and poll rate ({poll_rate} Hz) '
                               'must be positive')
        self.host, self.port, self.device_id = host, int(port), int(device_id)
        self.poll_period = 1.0 / float(poll_rate)
        self.coil_base, self.input_base = int(coil_base), int(input_base)
        self._client = ModbusTcpClient(host, port=self.port, timeout=timeout, retries=0)
        self._lock = threading.Lock()
        self._outputs: Dict[str, bool] = {name: False for name in OUTPUTS}
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self.exchanges = 0
        self.errors = 0

    def exchange(self, outputs: Mapping[str, bool]) -> Dict[str, bool]:
        """Write every output coil, then read every discrete input (one round trip each).

        :param outputs: level of each output (:data:`OUTPUTS`); missing ones are written low.
        :returns: input name -> level.
        :raises ModbusError: when the module cannot be reached or answers with an exception.
        """
        try:
            if not self._client.connected and not self._client.connect():
                raise ModbusError(f'cannot connect to Modbus module {self.host}:{self.port}')
            values = [bool(outputs.get(name, False)) for name in OUTPUTS]
            reply = self._client.write_coils(self.coil_base, values, device_id=self.device_id)
            if reply.isError():
                raise ModbusError(f'write of coils {self.coil_base}.. refused: {reply}')
            reply = self._client.read_discrete_inputs(self.input_base, count=len(INPUTS),
                                                      device_id=self.device_id)
            if reply.isError():
                raise ModbusError(f'read of discrete inputs {self.input_base}.. refused: '
                                  f'{reply}')
        except ModbusException as exc:
            self._client.close()
            raise ModbusError(f'Modbus module {self.host}:{self.port}: {exc}') from exc
        self.exchanges += 1
        return {name: bool(reply.bits[i]) for i, name in enumerate(INPUTS)}

    def set_outputs(self, outputs: Mapping[str, bool]) -> None:
        """Set the outputs the polling thread writes from its next exchange on."""
        with self._lock:
            self._outputs.update({k: bool(v) for k, v in outputs.items() if k in OUTPUTS})

    def start(self, on_inputs: Callable[[Dict[str, bool]], None],
              on_error: Callable[[str], None]) -> None:
        """Start the polling thread.

        :param on_inputs: called (from the thread) with the inputs after each exchange.
        :param on_error: called (from the thread) with a message when an exchange fails; the
            thread keeps trying every poll period.
        """
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, args=(on_inputs, on_error),
                                        name='casescan_io_modbus', daemon=True)
        self._thread.start()

    def _run(self, on_inputs: Callable[[Dict[str, bool]], None],
             on_error: Callable[[str], None]) -> None:
        while not self._stop.is_set():
            with self._lock:
                outputs = dict(self._outputs)
            try:
                inputs = self.exchange(outputs)
            except ModbusError as exc:
                self.errors += 1
                on_error(str(exc))
            else:
                on_inputs(inputs)
            self._stop.wait(self.poll_period)

    def stop(self) -> None:
        """Stop the polling thread (if running) and close the connection."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None
        self._client.close()


class ModbusSimulator:
    """A simulated remote I/O module: a pymodbus TCP server with the casescan map.

    The server runs in a thread of its own; :meth:`set_input` plays the field side (robot,
    tracker, safety circuit) and :meth:`outputs` reads what casescan wrote.

    :param host: address to listen on.
    :param port: TCP port; 0 picks a free one (see :attr:`port` after :meth:`start`).
    :param device_id: Modbus device id served.
    :param coil_base: address of the first output coil.
    :param input_base: address of the first discrete input.
    """

    def __init__(self, host: str = '127.0.0.1', port: int = 0, device_id: int = 1,
                 coil_base: int = 0, input_base: int = 0) -> None:
        """Store the settings; :meth:`start` starts the server."""
        self.host, self.port, self.device_id = host, int(port), int(device_id)
        self.coil_base, self.input_base = int(coil_base), int(input_base)
        self._loop: Optional[asyncio.AbstractEventLoop] = None
        self._thread: Optional[threading.Thread] = None
        self._server: Optional[ModbusTcpServer] = None

    def start(self, timeout: float = 5.0) -> 'ModbusSimulator':
        """Start listening.

        :returns: self.
        :raises ModbusError: when the server does not start within ``timeout`` s.
        """
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever,
                                        name='casescan_io_modbus_sim', daemon=True)
        self._thread.start()
        try:
            self._call(self._serve(), timeout)
        except Exception as exc:
            self.stop()
            raise ModbusError(f'Modbus simulator on {self.host}:{self.port} did not start: '
                              f'{exc}') from exc
        return self

    async def _serve(self) -> None:
        bits = [SimData(self.coil_base, count=len(OUTPUTS), values=False,
                        datatype=DataType.BITS)]
        inputs = [SimData(self.input_base, count=len(INPUTS), values=False,
                          datatype=DataType.BITS)]
        regs = [SimData(0, count=1, values=0, datatype=DataType.REGISTERS)]
        device = SimDevice(id=self.device_id, simdata=(bits, inputs, regs, list(regs)))
        self._server = ModbusTcpServer(device, address=(self.host, self.port))
        await self._server.serve_forever(background=True)
        sockets = getattr(self._server.transport, 'sockets', None)
        if sockets:
            self.port = int(sockets[0].getsockname()[1])

    def _call(self, coroutine, timeout: float = 5.0):  # type: ignore[no-untyped-def]
        if self._loop is None:
            coroutine.close()
            raise ModbusError('Modbus simulator not started')
        return asyncio.run_coroutine_threadsafe(coroutine, self._loop).result(timeout)

    def set_inputs(self, values: Mapping[str, bool]) -> None:
        """Set discrete inputs (the field side).

        :param values: input name -> level.
        :raises IoInputError: for an unknown input name.
        """
        addresses = input_addresses(self.input_base)
        for name, value in values.items():
            if name not in addresses:
                raise IoInputError(f'unknown input {name!r}; inputs: {", ".join(INPUTS)}')
            assert self._server is not None
            self._call(self._server.async_setValues(self.device_id, _READ_DISCRETE_INPUTS,
                                                    addresses[name], [bool(value)]))

    def set_input(self, name: str, value: bool) -> None:
        """Set one discrete input (see :meth:`set_inputs`)."""
        self.set_inputs({name: value})

    def inputs(self) -> Dict[str, bool]:
        """Return the current discrete inputs by name."""
        return self._read(_READ_DISCRETE_INPUTS, self.input_base, INPUTS)

    def outputs(self) -> Dict[str, bool]:
        """Return the current coils (what the client wrote) by output name."""
        return self._read(_READ_COILS, self.coil_base, OUTPUTS)

    def _read(self, code: int, base: int, names: Tuple[str, ...]) -> Dict[str, bool]:
        assert self._server is not None
        values: List[bool] = self._call(self._server.async_getValues(self.device_id, code,
                                                                     base, len(names)))
        return {name: bool(values[i]) for i, name in enumerate(names)}

    def stop(self) -> None:
        """Stop the server and its thread."""
        if self._loop is not None:
            if self._server is not None:
                try:
                    self._call(self._server.shutdown())
                except Exception:  # noqa: BLE001 - shutting down anyway
                    pass
            self._loop.call_soon_threadsafe(self._loop.stop)
        if self._thread is not None:
            self._thread.join(5.0)
        if self._loop is not None:
            self._loop.close()
        self._loop = self._thread = self._server = None

    def __enter__(self) -> 'ModbusSimulator':
        """Start on entering a ``with`` block."""
        return self.start()

    def __exit__(self, *exc: object) -> None:
        """Stop on leaving a ``with`` block."""
        self.stop()
