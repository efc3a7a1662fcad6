"""PettingZoo and Gymnasium environments over :mod:`swarm`.

Importing ``envs`` registers ``swarm/threat_search-v0`` with PettingZoo (the parallel API, and the same id
through the AEC API: ``pettingzoo.make("aec", ...)``), ``swarm/threat_search_decisions-v0`` (the AEC API asking
only the drones that decide: :mod:`envs.decisions`) and ``swarm/ThreatSearch-v0`` with Gymnasium (one drone).
"""

import gymnasium
import pettingzoo

from envs.decisions import DecisionEnv
from envs.gym_env import ThreatSearchGymEnv
from envs.policies import EnvPolicy, make_policies, rollout
from envs.threat_search import ThreatSearchEnv

__all__ = ["DecisionEnv", "EnvPolicy", "ThreatSearchEnv", "ThreatSearchGymEnv", "make_policies", "rollout"]

if "swarm/threat_search-v0" not in pettingzoo.parallel_registry:
    pettingzoo.register("parallel", "swarm/threat_search-v0", entry_point="envs.threat_search:ThreatSearchEnv")
if "swarm/threat_search-v0" not in pettingzoo.aec_registry:
    pettingzoo.register("aec", "swarm/threat_search-v0", entry_point="envs.threat_search:env")
if "swarm/threat_search_decisions-v0" not in pettingzoo.aec_registry:
    pettingzoo.register("aec", "swarm/threat_search_decisions-v0", entry_point="envs.decisions:DecisionEnv")
if "swarm/ThreatSearch-v0" not in gymnasium.registry:
    gymnasium.register("swarm/ThreatSearch-v0", entry_point="envs.gym_env:ThreatSearchGymEnv", max_episode_steps=20_000)
