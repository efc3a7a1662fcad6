"""The Zenoh transport of the wire's bytes (:mod:`~comms.net.zenoh_bus`), its endpoints' checks
(:mod:`~comms.net.endpoints`), and the engine-level security: a session admits only the holders of the
mission's key (:mod:`~comms.net.auth`), and so does the mission's router (:mod:`~comms.net.router`)."""
