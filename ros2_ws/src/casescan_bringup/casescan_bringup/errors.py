"""Exception classes of casescan_bringup (one module for the package)."""


class BringupError(Exception):
    """Base class of every error raised by casescan_bringup."""


class BagError(BringupError):
    """A bag cannot be written, read or recovered (missing, empty, corrupt, wrong layout)."""


class DiskFull(BagError):
    """The bag's file system has too little free space left to go on writing.

    :param free: free bytes (for an unprivileged writer) at the check.
    :param needed: bytes that had to stay free: ``min_free_bytes`` plus what closing the bag
        takes.
    :param where: the bag directory.
    """

    def __init__(self, free: int, needed: int, where: str) -> None:
        """Keep the figures; the message says what is full and what to do."""
        super().__init__(
            f'disk full: {free / 2**20:.1f} MiB free on the file system of {where}, '
            f'{needed / 2**20:.1f} MiB must stay free (min_free_bytes + what closing the bag '
            'needs): the bag is closed; free space or record to another disk')
        self.free = int(free)
        self.needed = int(needed)
        self.where = where


class ReportError(BringupError):
    """The report cannot be computed from the given data (no plan, no points, bad parameter)."""


class RecorderError(BringupError):
    """Bad recorder configuration (unknown message type, topic list mismatch, bad QoS name)."""


class SessionError(BringupError):
    """A scan session failed: a node did not come up, a service refused, the goal failed."""


class SimulatorDied(SessionError):
    """The simulator process died during a goal (the runner restarts it and resumes).

    :param code: the process's exit code (negative: killed by that signal).
    """

    def __init__(self, code: int) -> None:
        """Keep the exit code."""
        super().__init__(f'the simulator exited with code {code}')
        self.code = code
