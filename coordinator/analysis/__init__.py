"""What is computed from a scenario without a fleet: design, simulation, the continuous
reference, certificates, trajectories, plots and reports."""
