"""What needs no Zenoh: the messages (:mod:`~comms.wire.message`) and their bytes (:mod:`~comms.wire.codec`),
a drone's message rules (:mod:`~comms.wire.peer`), the simulated in-process links (:mod:`~comms.wire.bus`),
the keys, sealing and control payloads of the processes (:mod:`~comms.wire.protocol`), the checks of what
arrives (:mod:`~comms.wire.intake`) and the recordings of a mission (:mod:`~comms.wire.recording`).

The simulator's environment (:mod:`envs`) uses these and nothing else of :mod:`comms`.
"""
