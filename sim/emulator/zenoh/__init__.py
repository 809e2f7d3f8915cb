"""PX4's Zenoh side of the emulator (PX4 main's ``zenoh`` module, a zenoh-pico client of the app's router):
:mod:`~sim.emulator.zenoh.messages` (topics, layouts, tokens, the samples' values and bytes) and
:mod:`~sim.emulator.zenoh.side` (the session, publishers and subscribers over one vehicle). Needs the optional
``eclipse-zenoh`` (the extra ``zenoh``), imported only when a session opens."""
