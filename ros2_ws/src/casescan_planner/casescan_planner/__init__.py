"""casescan_planner: the ring model, casings, planner node and export (docs/planning.md)."""
