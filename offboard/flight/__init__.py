"""The flight: the control cycle, the supervisor, in-flight reconfiguration."""
