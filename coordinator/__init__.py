"""cornet.coordinator: the switching signal, the simulator and certificate, the local
fleet launcher, the Rerun recorder and fault injection."""
