"""Evidence messages and their transports (the swarm and Zenoh issues build them here)."""
