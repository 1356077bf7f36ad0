"""pytest set-up of the casescan_common tests (also under ``colcon test``)."""
from casescan_common.testing.plugin import *  # noqa: F401,F403
