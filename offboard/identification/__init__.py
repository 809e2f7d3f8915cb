"""Rate-loop and hover-thrust identification: the fits and the ``offboard identify`` command."""
