"""Outer loops (tasks) that drive the controller through z and η*: hover, step, slide, land, identify."""
