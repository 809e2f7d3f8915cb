"""The plant and its world: quaternion rigid body, rotors, tool-tip contact, the paper's scenarios, and a
MAVLink 2 emulator of PX4 / ArduPilot. May import :mod:`offboard`; :mod:`offboard` never imports it."""
