"""cornet.shared: what every other package agrees on.

Scenario loading and validation, the design math (pure functions, no I/O), the wire
format and the Zenoh key layout. Nothing here imports zenoh, rerun or matplotlib, and
only the design modules import scipy, so the agent process can use `shared.wire`,
`shared.keys` and `shared.bundle` with numpy and msgpack alone.
"""
