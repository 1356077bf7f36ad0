"""casescan_bringup: launch, config, session runner, recorder, report (docs/session.md)."""
