"""cornet.agent: an agent's fixed-step update and the process that runs it.

Imports numpy, msgpack and zenoh only; never scipy, rerun or matplotlib. Its matrices
are designed beforehand (`cornet design --bundle`, or served by the coordinator).
"""
