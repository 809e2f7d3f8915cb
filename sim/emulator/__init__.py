"""The emulator: an emulated PX4 or ArduPilot flying the simulated quadrotor, on real sockets.

Run ``python -m sim --help`` (or ``offboard emulate --help``). Once serving it prints exactly one line::

    EMULATOR READY {"autopilot": "px4", "api": "udpout://127.0.0.1:14540", "api_local_port": 40123, ...}

naming every link's URL and bound local port, and flushes stdout: tests wait for it instead of sleeping.

Links (each a MAVSDK-style URL, :mod:`offboard.link.urls`):

* ``--api`` (default ``udpout://127.0.0.1:14540``, like PX4 SITL's onboard link) and ``--gcs`` (default
  ``udpout://127.0.0.1:14550``; ``none`` disables it). Both carry the vehicle (sysid 1, compid 1), several
  clients at once, and forward MAVLink between each other (a ground station on one reaches the app on the other).
* ``--truth URL`` (optional, e.g. ``tcpin://127.0.0.1:0``): the ground truth for tests and run summaries, never
  forwarded. Use TCP when the reader may be slower than the emulator (lockstep, ``--speedup max``): a UDP reader
  that is descheduled loses the datagrams its receive buffer cannot hold; TCP holds them. It streams
  DEBUG_FLOAT_ARRAY ``name="TRUTH"``, ``array_id=2`` at ``--truth-rate`` (default 50 Hz),
  ``time_usec`` = simulated time, data = [x, y, z (m, NED), vx, vy, vz (m/s, NED), qw, qx, qy, qz (body→world),
  p, q, r (rad/s, FRD), armed, landed, custom_mode, last_setpoint_time (s, NaN if none), failsafe_time (s, NaN
  if none), contact force on the tool tip fx, fy, fz (N, body FRD), sim time (s)] and ``name="EMUSTATS"``,
  ``array_id=3`` at 2 Hz with the counters of :meth:`~sim.emulator.emulator.Emulator.stats_vector`. A
  COMMAND_LONG MAV_CMD_USER_1 (31010) on the truth link with param1 = link index (0 api, 1 gcs) and param2 =
  seconds cuts that link from now on (both ways) - a scheduled-at-run-time link loss. In-process users call
  :meth:`~sim.emulator.emulator.Emulator.truth`.

Force/torque sensor: DEBUG_FLOAT_ARRAY ``name="FT_SENSOR"``, ``array_id=1`` on the API link at ``--ft-rate``
(default 100 Hz, either personality), sent as its own component (sysid 1, compid 158 = MAV_COMP_ID_PERIPHERAL:
a device on the vehicle, not the autopilot, so ArduPilot's autopilot still sends only HEARTBEAT until asked).
It measures the ceiling contact and the world file's ``[[tool_wrench]]`` loads; see :mod:`sim.sensors` for the
frames. For ArduPilot, ``failsafe_time`` in
TRUTH is the moment GUID_TIMEOUT expired (it levels and holds altitude, staying in GUIDED).

Clock: the physics runs at ``--physics-hz`` (default 1000) and the autopilot loops every ``n_ctrl`` steps
(``--rate-loop-hz``, default 500); simulated time runs ``--speedup`` times faster than wall time (``max``: as
fast as the CPU allows). Every timestamp on the wire (time_boot_ms, time_usec, TIMESYNC) is simulated time.
In real-time mode the scheduler wakes every ``--tick`` seconds of wall time (default 0.004) and then steps the
elapsed time in one go: a message that arrives meanwhile waits up to ``tick × speedup`` of simulated time, a
latency a latency-sensitive test must count (or lower with ``--tick``). With ``--lockstep`` the scheduler
(:class:`sim.scheduler.Scheduler`) also waits, after each ATTITUDE on the API link, for the client's setpoint
stamped with its time (up to ``--lockstep-timeout`` of wall time) and applies it ``--client-delay`` later in
simulated time; see docs/lockstep.md.

Bad input (garbage, bad CRC, unknown ids: counted by the codec; another target system or component; NaN/Inf or
out-of-range setpoints and command parameters) is ignored or refused with COMMAND_ACK / STATUSTEXT and counted;
none of it reaches the physics.

Modules, one concept each (this package imports none of them here; import what you use from its module):

* :mod:`sim.emulator.core`: the plant and autopilot core, one physics step, the simulated clock and event queue;
* :mod:`sim.emulator.runner`: the run loop over the :class:`~sim.scheduler.Scheduler` (pacing, lockstep holds);
* :mod:`sim.emulator.mavlink`: the MAVLink side (links, inbound protocol, outbound telemetry);
* :mod:`sim.emulator.zenoh`: PX4 main's Zenoh bridge beside it (``--zenoh ENDPOINT``: a client of the app's
  router; uORB outputs and inputs in the rmw_zenoh layout, PX4's control allocation of thrust and torque);
* :mod:`sim.emulator.emulator`: :class:`~sim.emulator.emulator.Emulator`, the parts assembled;
* :mod:`sim.emulator.config`, :mod:`sim.emulator.cli`: the command line; :mod:`sim.emulator.defs`: ids, rates,
  boot profiles, counters; :mod:`sim.emulator.world`: world files; :mod:`sim.emulator.bench`: its benchmarks.
"""
