"""casescan_planner: see the package README section in the repository README."""
