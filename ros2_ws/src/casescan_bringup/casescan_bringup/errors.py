"""Exception classes of casescan_bringup (one module for the package)."""


class BringupError(Exception):
    """Base class of every error raised by casescan_bringup."""


class BagError(BringupError):
    """A bag cannot be written, read or recovered (missing, empty, corrupt, wrong layout)."""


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
