"""opnav replay harness: command line, MCAP replay, Rerun logging, reports and Monte Carlo studies."""
