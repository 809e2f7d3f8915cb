"""MAVLink link layer: connection URLs, asyncio transports, pymavlink codec."""
