"""Flight records: the .tlog, the per-cycle CSV, the run's statistics and summary, port energy, plots."""
