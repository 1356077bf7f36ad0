"""casescan_io: see the package README section in the repository README."""
