"""The emulator's telemetry messages built from their field values (:meth:`Telemetry.contents`): pymavlink's generated
message class of each kind, looked up once per dialect, then packed by the link's codec
(:meth:`offboard.link.mavlink.MavlinkCodec.encode`, pymavlink's ``pack``: its framing, its CRC — C-speed, pymavlink
depends on ``fastcrc`` — and its signing). No frame is put together by hand here.
"""

from __future__ import annotations

from typing import Any

__all__ = ["FrameEncoder"]


class FrameEncoder:
    """Messages of one pymavlink dialect module, for the links' codecs.

    Parameters
    ----------
    module : module
        The codec's pymavlink dialect (``codec.module``): where the message classes are looked up by name.
    """

    def __init__(self, module: Any) -> None:
        self.module = module
        self._classes: dict[str, Any] = {}

    def message(self, kind: str, args: tuple[Any, ...]) -> Any:
        """The pymavlink message object of ``kind`` (e.g. ``"attitude"``) with ``args``, as ``mav.attitude_encode``
        gives it."""
        cls = self._classes.get(kind)
        if cls is None:
            cls = self._classes[kind] = getattr(self.module, f"MAVLink_{kind}_message")
        return cls(*args)

    def frame(self, codec: Any, kind: str, args: tuple[Any, ...]) -> bytes:
        """``codec.encode`` of :meth:`message` (pymavlink's pack, the codec's sequence and counters)."""
        return codec.encode(self.message(kind, args))
