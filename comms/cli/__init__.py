"""The command line of the mission's processes: the ``swarm-search`` commands ``world``, ``agent``,
``launch``, ``monitor``, ``replay`` and ``router`` (:mod:`comms.cli.commands`), their flags, and the
configurations the flags are read into before anything below sees them.

Every ``argparse`` thing of :mod:`comms` is here; the processes (:mod:`comms.processes`), the transport
(:mod:`comms.net`) and the wire (:mod:`comms.wire`) take typed configurations.
"""
