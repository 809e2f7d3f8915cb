"""What the vehicle tells the app: samples on the vehicle clock, staleness, the deadline, the motor model."""
