"""The one check behind every "bit for bit" / "exactly" claim of README and docs/: a run's
saved trajectories (`cornet run --save`, keys ``<quantity>_<agent>``) against a simulation of
the same plan, exact float64 equality over e, x, u and z of every agent and every step (no
tolerance: lockstep runs the simulator's code path on the same inputs in the same order, so
a lost, late or used bad sample, or a switch a step off, shows as a difference)."""
import numpy as np

QUANTITIES = ("e", "x", "u", "z")


def first_difference(got: np.ndarray, ref: np.ndarray) -> str:
    """Where two arrays of one quantity first differ, and by how much (for a failure message)."""
    if got.shape != ref.shape:
        return f"shape {got.shape} against {ref.shape}"
    bad = np.argwhere(~((got == ref) | (np.isnan(got) & np.isnan(ref))))
    if bad.size == 0:
        return "equal"
    k = int(bad[0][0])
    return (f"first at step {k} ({len(np.unique(bad[:, 0]))} steps differ), "
            f"max |diff| {np.nanmax(np.abs(got - ref)):.3g}")


def assert_run_equals_simulation(got, sim, ids, quantities=QUANTITIES) -> None:
    """Every agent's e, x, u, z in `got` (an npz or dict) equal to `sim` (a SimResult kept
    with its states) at every step: no NaN (a step without telemetry) and no difference."""
    for i in ids:
        for name in quantities:
            ref = getattr(sim, name).get(i)
            assert ref is not None, f"the simulation kept no {name} for agent {i} (keep_states=False?)"
            arr = np.asarray(got[f"{name}_{i}"])
            assert not np.isnan(arr).any(), f"agent {i}: {name} has {int(np.isnan(arr).any(axis=-1).sum())} " \
                                            "steps without telemetry"
            assert np.array_equal(arr, ref), f"agent {i}: {name} differs from the simulation: " \
                                             f"{first_difference(arr, ref)}"
