"""The ``offboard`` command and its subcommands (fly, config, plot, identify, replay, scenario, emulate, demo)."""
