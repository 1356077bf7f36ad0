"""Exception classes of casescan_scanner_sim.

Every error the simulator raises on bad input derives from :class:`SimError`, so a node can
catch one class and answer ``success=false`` with the message. Add new classes here.
A bad cell description raises ``casescan_planner.errors.CellError`` (the description lives in
the planner core). This module imports nothing: the bootstrap imports it with the
simulator's source alone on the path to build the native kernel.
"""


class SimError(Exception):
    """Base class of all casescan_scanner_sim errors."""


class KinematicsError(SimError):
    """Bad input to the robot kinematics (wrong shape, non-finite values, bad parameters)."""


class WorldError(SimError):
    """Failure to build or use the PyBullet world (missing URDF, bad mesh, closed world)."""


class SceneError(SimError):
    """A robot description or frame set that cannot form the cell's frame tree."""


class RayCastError(SimError):
    """A mesh cannot be put into a ray-casting scene (no faces, bad shapes, bad indices)."""


class ReachError(SimError):
    """Bad input to the reachability checker (pose array shape, yaw length, ...)."""


class MotionError(SimError):
    """A scan plan or motion option cannot be turned into a timed robot program."""


class TrackerError(SimError):
    """Bad optical tracker parameters or inputs (pose, targets, working volume, noise)."""


class ExecutionError(SimError):
    """A scan plan cannot be executed (bad plan, start index, options, trigger source)."""


class CoverageEstimateError(SimError):
    """Bad input to the coverage estimate or the plan sampling (step, positioner mode)."""


class LaserError(SimError, ValueError):
    """Bad input to the laser scanner model (mesh, pose, pattern, backend or parameters).

    Also a :class:`ValueError`, so generic callers can catch it too.
    """


class PointCloudError(SimError, ValueError):
    """Arrays that do not fit the point cloud layout (shape or length mismatch)."""


class NativeError(SimError):
    """The native Embree kernel cannot be built, loaded or called (compiler, library, ABI)."""
