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



@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_a_parameter_list_for_a_companion_is_the_companions_once_it_is_heard(autopilot: str) -> None:
    """PARAM_REQUEST_LIST for (1, 191): PX4 never answers it (its handler checks its own component); ArduPilot answers
    it while no link has heard 191 (nowhere to forward it) and leaves it to the companion once one has. Absence is
    judged by order on the ideal world's undelayed link: the autopilot's answers to the list would come before its
    answer to a TIMESYNC sent after it."""
    api = await Client.open("udpin://127.0.0.1:0", sysid=1, compid=191, keep=True)
    async with start_emulator("--autopilot", autopilot, "--ideal", "--api",
                              f"udpout://127.0.0.1:{api.conn.link.local_port}", "--gcs", "udpin://127.0.0.1:0",
                              "--speedup", "4", truth=False) as emu:
        gcs = await Client.open(f"udpout://127.0.0.1:{emu.ready['gcs_local_port']}", sysid=255, compid=190,
                                keep=True)
        try:
            gcs.send(gcs.mav.heartbeat_encode(6, 8, 0, 0, 4))  # register as a peer of the udpin GCS link
            await gcs.wait("HEARTBEAT")

            async def autopilot_values_for_the_list(mark: int) -> int:
                gcs.messages = []
                answered = gcs.expect(lambda m: m.get_type() == "TIMESYNC" and m.ts1 == mark, 20.0)
                gcs.send(gcs.mav.param_request_list_encode(1, 191))
                gcs.send(gcs.mav.timesync_encode(0, mark))
                await answered
                return sum(m.get_type() == "PARAM_VALUE" and m.get_srcComponent() == 1 for m in gcs.messages)

            unheard = await autopilot_values_for_the_list(111)
            api.send(api.mav.heartbeat_encode(18, 8, 0, 0, 4))  # the companion speaks on the API link
            synced = api.expect(lambda m: m.get_type() == "TIMESYNC" and m.ts1 == 333, 20.0)
            api.send(api.mav.timesync_encode(0, 333))  # answered after the heartbeat was heard (one socket, in order)
            await synced
            heard_req = api.expect(lambda m: m.get_type() == "PARAM_REQUEST_LIST" and m.get_srcSystem() == 255, 20.0)
            heard = await autopilot_values_for_the_list(222)
            assert (await heard_req).target_component == 191  # forwarded to the companion
        finally:
            gcs.close()
            api.close()
    assert heard == 0
    if autopilot == "px4":
        assert unheard == 0
    else:
        assert unheard >= 10  # the whole table
