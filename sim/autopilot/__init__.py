"""The emulated autopilots of :mod:`sim.emulator`.

* :mod:`sim.autopilot.core` — shared arming, modes, setpoints, failsafes, landed state and flight behaviours;
* :mod:`sim.autopilot.px4`, :mod:`sim.autopilot.ardupilot` — the personalities (wire behaviour of each);
* :mod:`sim.autopilot.control` — PX4-normalised mixer, calibrated body-rate PID, attitude and position loops;
* :mod:`sim.autopilot.params` — the parameter table and its MAVLink encoding.
"""
