"""Routing between the emulator's links, as ArduPilot's / PX4's: everything not addressed to the autopilot itself
(1, 1) is forwarded to the other links (companion components such as the app at compid 191, broadcasts)."""

from __future__ import annotations

import pytest

from tests.e2e.harness import Client, start_emulator

pytestmark = pytest.mark.e2e


async def test_gcs_messages_for_a_companion_component_reach_the_api_link() -> None:
    api = await Client.open("udpin://127.0.0.1:0", sysid=1, compid=191, keep=True)
    async with start_emulator("--api", f"udpout://127.0.0.1:{api.conn.link.local_port}", "--gcs", "udpin://127.0.0.1:0",
                              "--speedup", "4", truth=False) as emu:
        gcs = await Client.open(f"udpout://127.0.0.1:{emu.ready['gcs_local_port']}", sysid=255, compid=190)
        try:
            await api.wait("HEARTBEAT")
            gcs.send(gcs.mav.heartbeat_encode(6, 8, 0, 0, 4))  # register as a peer of the udpin GCS link
            await gcs.wait("HEARTBEAT")

            def forwarded(tc: int):
                return lambda m: (m.get_type() == "PARAM_REQUEST_READ" and m.get_srcSystem() == 255
                                  and m.target_component == tc)

            for_191 = api.expect(forwarded(191), 20.0)
            gcs.send(gcs.mav.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1))  # for the autopilot: consumed
            gcs.send(gcs.mav.param_request_read_encode(1, 191, b"APP_PARAM", -1))
            m = await for_191
            assert m.target_system == 1 and m.param_id == "APP_PARAM"
            assert not any(forwarded(1)(x) for x in api.messages)  # what the autopilot consumed is not forwarded
            bcast = api.expect(forwarded(0), 20.0)
            gcs.send(gcs.mav.param_request_read_encode(0, 0, b"ANY", -1))
            assert (await bcast).target_system == 0
        finally:
            gcs.close()
            api.close()
