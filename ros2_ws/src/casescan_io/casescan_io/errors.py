"""Exception classes of casescan_io (one module for the whole package)."""


class IoError(Exception):
    """Base class of every error raised by casescan_io."""


class IoConfigError(IoError, ValueError):
    """A configuration value of the I/O module is out of range or of the wrong kind."""


class IoInputError(IoError, ValueError):
    """An unknown signal name, fault kind or other bad argument was given to the I/O module."""


class ModbusError(IoError):
    """A Modbus/TCP exchange with the remote I/O module failed (connection, exception reply)."""
