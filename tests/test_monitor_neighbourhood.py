"""A monitor that sees no world of its mission says what its session does reach: how many peers it is linked to,
and which missions' worlds it sees.

Real Zenoh sessions on ``tcp/127.0.0.1`` (multicast scouting off): a stand-in world declares its liveliness token
as the world process does; the monitor is given another mission id, as a user who mistyped ``--mission`` is.
"""

from __future__ import annotations

import time

import pytest
import zenoh
from waiting import wait_until

from comms.net.auth import admitted
from comms.net.zenoh_bus import make_config
from comms.processes.launch import free_ports
from comms.processes.monitor import Monitor, not_seen
from comms.wire.protocol import parse_world_alive_key, world_key
from swarm.params import SearchParams

pytestmark = pytest.mark.zenoh

KEY = b"neighbourhood-test-key"
PARAMS = SearchParams(b=40)
DEADLINE = 10.0


def test_the_world_alive_key_parses_as_the_protocol_spells_it() -> None:
    assert parse_world_alive_key(world_key(7, "alive")) == 7
    assert parse_world_alive_key(world_key(2**32 - 1, "alive")) == 2**32 - 1
    for other in ("swarm/07/world/alive", "swarm/7/world/status", "swarm/7/alive/0", "swarm/-1/world/alive", "x"):
        assert parse_world_alive_key(other) is None, other
    assert parse_world_alive_key(f"swarm/{2**32}/world/alive") is None


@pytest.mark.parametrize("key", [None, KEY], ids=["insecure", "keyed"])
def test_a_monitor_of_the_wrong_mission_says_what_it_reaches(key: bytes | None) -> None:
    world_port, monitor_port = free_ports(2)
    world_conf = make_config(listen=[f"tcp/127.0.0.1:{world_port}"], multicast_scouting=False)
    monitor_conf = make_config(
        listen=[f"tcp/127.0.0.1:{monitor_port}"], connect=[f"tcp/127.0.0.1:{world_port}"], multicast_scouting=False
    )
    with (
        admitted(key, 5, world_conf),
        admitted(key, 6, monitor_conf),
        zenoh.open(world_conf) as world,
        world.liveliness().declare_token(world_key(5, "alive")),
        Monitor(monitor_conf, 6, PARAMS, key) as monitor,
    ):
        if key is None:
            # the links admit anyone: the world of mission 5 is there to be seen
            wait_until(lambda: monitor.neighbourhood(timeout=0.5) == (1, [5]), DEADLINE, "the world of mission 5")
            line = not_seen(6, *monitor.neighbourhood())
            assert "linked to 1 Zenoh peer(s), worlds seen of missions: 5" in line
        else:
            # another mission's credentials: the world refuses the link, and the monitor's session reaches no one
            time.sleep(1.0)
            assert monitor.neighbourhood(timeout=0.5) == (0, [])
            line = not_seen(6, *monitor.neighbourhood())
            assert "linked to no Zenoh peer" in line and "--mission" in line
        assert monitor.view.world_alive is None
