"""Agents in C on zenoh-pico (docs/embedded.md): `cornet codegen`, building the generated
program against zenoh-pico, and the C agents of a `cornet run --c-agents` fleet."""
