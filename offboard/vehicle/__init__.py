"""The vehicle side: autopilot personalities, the MAVLink vehicle protocol, the parameter server, backends."""
