"""The live view topside: the running vehicle (or a recording) in Foxglove, within a budget.

    budget.py    pure: per-topic rates and a token bucket for ``[live] max_kbps`` (drops counted)
    mailbox.py   the runtime's tap: the latest frame and JSON messages, preallocated, never waits
    encode.py    frames -> the recorder's Foxglove messages (edge.log.codec), scaled for the tether
    gate.py      the listening socket: client limit, per-client bounded queue (drop-oldest)
    server.py    the one place foxglove-sdk is imported: channels, the live thread

The data path: the record thread copies each frame into the :class:`~edge.live.mailbox.Mailbox`
(overwriting an unsent one is a counted drop); the live thread takes the latest, asks the
budget which topics are due and allowed, encodes those and logs them on the SDK's channels;
the SDK serves them on loopback to the gate, which alone faces the network.
"""
