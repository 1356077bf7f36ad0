"""Moved to :mod:`casescan_planner.core.cell` (the cell description, its file and identity).

The simulator keeps the cell's models (kinematics, PyBullet world, tracker) and builds them
from that description. This module only re-exports the moved names while the modules being
changed elsewhere still import them from here; import from the planner core.
"""
from casescan_planner.core.cell import (CellLayout, PositionerGeometry,  # noqa: F401
                                        TrackerGeometry, default_cell, look_at,
                                        pose6_matrix, pose_is_inner, pose_view_azimuth,
                                        positioner_yaw_facing)
