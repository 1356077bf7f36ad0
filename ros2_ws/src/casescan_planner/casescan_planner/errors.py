"""Exception classes of casescan_planner (ROS-free; the core and the node both use them).

Every error message says what is wrong and what is allowed, so the node can pass it on
unchanged as a service ``message`` or a rejected-parameter ``reason``.
"""


class PlannerError(ValueError):
    """Base class of every error raised by casescan_planner on bad input."""


class TransformError(PlannerError):
    """A rotation, quaternion or transform argument is malformed."""


class CasingError(PlannerError):
    """The casing geometry (parameters or mesh file) is invalid or unusable."""


class MeshError(CasingError):
    """A mesh file is missing, unreadable, not a mesh, not watertight or too large."""


class ScannerError(PlannerError):
    """The scanner model has invalid or inconsistent parameters."""


class PlanningError(PlannerError):
    """The options are invalid or no feasible scan plan exists for the inputs."""


class ExportError(PlannerError):
    """A plan cannot be exported (bad path, bad plan, unwritable file)."""


class CellError(PlannerError):
    """The cell description or cell file is invalid (a field, its value, what is allowed)."""
