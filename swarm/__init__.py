"""swarm-search: intermittent information-driven search (Ristic & Skvortsov) for one or many drones.

The model layer: parameters, sensor, log-odds threat map, expected information gain (eqs. 2-5),
the paper's strategy and baselines, an event-driven simulator and Monte Carlo evaluation. It
imports neither PettingZoo nor Zenoh.

    >>> from swarm import SearchParams, World
    >>> result = World(SearchParams(), seed=1, target=(35, 60)).run()
    >>> result.declared, result.correct
    (True, True)
"""

from swarm.actions import Action, Fly, Observation, Scan, SurfaceMove
from swarm.fusion import EvidenceUpdate, Fusion, centralised_logodds
from swarm.gain import expected_gain
from swarm.montecarlo import MonteCarloResult, Scenario, monte_carlo
from swarm.params import PRESETS, SearchParams, preset
from swarm.policies import POLICIES, Policy, make_policy
from swarm.sea import Declaration
from swarm.sensor import ScanReport, Sensor
from swarm.threatmap import ThreatMap
from swarm.world import PAPER_TARGET, Mission, SearchResult, World, simulate

__version__ = "0.1.0"

__all__ = [
    "PAPER_TARGET",
    "POLICIES",
    "PRESETS",
    "Action",
    "Declaration",
    "EvidenceUpdate",
    "Fly",
    "Fusion",
    "Mission",
    "MonteCarloResult",
    "Observation",
    "Policy",
    "Scan",
    "ScanReport",
    "Scenario",
    "SearchParams",
    "SearchResult",
    "Sensor",
    "SurfaceMove",
    "ThreatMap",
    "World",
    "centralised_logodds",
    "expected_gain",
    "make_policy",
    "monte_carlo",
    "preset",
    "simulate",
]
