"""A user's plant adapter, as a test module (loaded by MODULE:FACTORY in the agent process):
the exact plant, reporting no ground truth, as hardware would."""
from agent.adapters import SimPlant


class NoTruth(SimPlant):
    def truth(self):
        return None


def no_truth(bundle, options):
    return NoTruth(bundle, options)


def exit_once(bundle, options):
    """The exact plant, except that the first time it is opened (no marker file at
    $CORNET_TEST_EXIT_MARKER yet) it writes the marker (its pid) and ends its own process
    at once, as a worker killed by the kernel would (tests/test_sweep.py: a lost worker's
    job is retried)."""
    import os
    marker = os.environ["CORNET_TEST_EXIT_MARKER"]
    if not os.path.exists(marker):
        with open(marker, "w") as f:
            f.write(str(os.getpid()))
        os._exit(17)
    return SimPlant(bundle, options)


def exact(bundle, options):
    """The exact plant with its ground truth, behind a user's MODULE:FACTORY adapter: a fleet
    of these equals the simulation bit for bit (tests/test_combinations.py)."""
    return SimPlant(bundle, options)
