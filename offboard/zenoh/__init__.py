"""PX4's Zenoh bridge, the app's side: the uORB wire codec, rmw_zenoh keys, discovery of PX4's topics, and the
router session on asyncio.

``cdr`` (layouts by RIHS01 type hash, encode/decode, the 33-byte attachment), ``keys`` (liveliness tokens and
data keys), ``discovery`` (``Px4ZenohGraph`` and what is missing, with the fix) and ``session`` (the Zenoh
session; eclipse-zenoh is the optional extra ``zenoh``, imported only when a session opens). Nothing here
imports the simulator.
"""
