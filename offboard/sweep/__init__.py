"""Sweeps of desired physics (and any other input): designs, resolved and hashed cases, the results table, local
and Ray executors, progress, plots, and the emulator-flight runner. Nothing here imports the simulator: the
scenario runner lives in :mod:`sim.sweep_scenario` and ``offboard sweep`` (:mod:`offboard.cli.sweep`) hands it in.
docs/sweep.md describes the command."""
