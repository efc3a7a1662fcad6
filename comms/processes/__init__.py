"""The processes of a mission over Zenoh: the world (:mod:`~comms.processes.world`), a drone
(:mod:`~comms.processes.agent`), a launch of them all on loopback (:mod:`~comms.processes.launch`) and a
passive monitor (:mod:`~comms.processes.monitor`), each driven by a typed configuration
(:mod:`~comms.processes.config`) that the command line (:mod:`comms.cli`) builds."""
