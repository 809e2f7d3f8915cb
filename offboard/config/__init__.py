"""Configuration: the vehicle file (airframe), the flight's TOML + command line, where the shipped files are."""
