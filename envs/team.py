"""A team's mission without observations: the environment's drones, links and policies, run as
:class:`swarm.world.World` runs its drones.

:func:`envs.policies.rollout` drives a team through :class:`~envs.threat_search.ThreatSearchEnv`, which builds
every drone's observation at every step (a dense ``b x b`` float32 copy of its map, and its infos): at
``b = 1600`` and 256 drones that is 2.6 GB a step, and most of the time. A :class:`Team` builds the same
:class:`~swarm.world.Mission` (no record, a single drone's phase in one windowed update), the same peers, bus
and links (:meth:`PeerLinks.build <envs.links.PeerLinks.build>`) and the same policies, each on its drone's own
stream and map, and lets each ready drone decide on its own map and the intents its peer holds; at the final
declaration the declarer's last scans are handed over as the environment's ``step`` does. The missions, the
rows and the message counters are the environment's (``tests/test_team.py``).

Two things the environment does are not done: its step cap (``max_cycles``, 100 000 steps, which truncates a
mission that needs more; :class:`World` has none either), and the float32 rounding of the time in the
observation a policy reads (the drones decide at the mission's own time, as :class:`World`'s and the drone
processes' do). The time is read only by the ``flux`` phase rule, for the scans that fit before ``t_max``.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence

import numpy as np

from comms.wire.bus import CommModel
from envs.byzantine import NO_LIARS, Byzantine, Liar, turn_liars
from envs.links import PeerLinks
from swarm.params import SearchParams
from swarm.policies import PolicyKwargs, make_policy
from swarm.sensor import Cell
from swarm.world import Mission, SearchResult


class Team:
    """``n_drones`` drones running ``policy`` on mission ``seed``, linked by ``comm`` (None: they share nothing).

    The arguments are :class:`~envs.threat_search.ThreatSearchEnv`'s and :func:`~envs.policies.rollout`'s:
    ``intents``, drones announce their destinations and score their candidates against the others' (needs
    ``comm``); ``target``, fixed target cells (None: random); ``key``, the mission's key, which tags every
    message; ``policy_kwargs`` go to every drone's policy; ``navigators``, the drones that decide on their own
    scans' map alone (:class:`~swarm.world.Mission`'s: a hybrid team's drones, or some of a portfolio's);
    ``byzantine``, liars that hold the key, ``byzantine.count`` drones more after the ``n_drones`` honest ones
    (:mod:`envs.byzantine`; needs ``comm``).
    """

    def __init__(
        self,
        params: SearchParams,
        seed: int,
        *,
        n_drones: int = 1,
        comm: CommModel | None = None,
        intents: bool = False,
        target: Cell | Sequence[Cell] | None = None,
        policy: str = "intermittent",
        policy_kwargs: PolicyKwargs | None = None,
        key: bytes | None = None,
        navigators: Collection[int] = (),
        byzantine: Byzantine = NO_LIARS,
    ) -> None:
        if intents and comm is None:
            raise ValueError("intents=True needs a comm model: drones announce their destinations over it")
        liars = byzantine.count
        if liars and comm is None:
            raise ValueError("byzantine drones need a comm model: they lie over it")
        self.mission = Mission(
            params,
            seed=int(seed),
            n_drones=n_drones + liars,
            target=target,
            record=False,
            # one drone's phase is one windowed update; a team's drones scan one scan per event
            batch_scans=n_drones == 1,
            # nothing here reads a drone's record of its own scans (the env's learner views do): a third of a map,
            # kept for the corroboration rules (swarm.trust)
            keep_own=params.declarers > 1,
            navigators=navigators,
        )
        self.links: PeerLinks | None = None
        """The drones' links (with a comm model): their peers, the bus and its counters."""
        if comm is not None:
            self.links = PeerLinks.build(self.mission, comm, intents=intents, key=key)
        for drone, policy_seed in zip(self.mission.drones, self.mission.sea.policy_seeds, strict=True):
            drone.policy = make_policy(policy, params, np.random.default_rng(policy_seed), **(policy_kwargs or {}))
        self.liars: list[Liar] = []
        """The liars (:mod:`envs.byzantine`), drones ``n_drones ..``."""
        if self.links is not None:
            self.liars = turn_liars(self.links, byzantine, n_drones, key)

    def run(self) -> SearchResult:
        """Fly the mission to its end; its outcome."""
        mission = self.mission
        links = self.links
        announcing = None if links is None or not links.intents else links.peers
        ready = mission.ready()
        while ready:
            for i in ready:
                intents = () if announcing is None else announcing[i].announced()
                mission.submit(i, mission.drones[i].decide(mission.time, intents))
            ready = mission.advance()
        if mission.declaration is not None and links is not None:
            links.declared()
        return mission.result()

    def counters(self) -> dict[str, float]:
        """The team's message counters (:meth:`PeerLinks.counters <envs.links.PeerLinks.counters>`); none
        without links."""
        return {} if self.links is None else self.links.counters()
