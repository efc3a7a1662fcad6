"""PettingZoo and Gymnasium environments over :mod:`swarm` (the swarm issue builds them here)."""
