"""casescan_scanner_sim: the simulated cell and its node (docs/simulation.md, docs/parameters/)."""
