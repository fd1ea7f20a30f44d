"""A user's plant adapter, as a test module (loaded by MODULE:FACTORY in the agent process):
the exact plant, reporting no ground truth, as hardware would."""
from agent.adapters import SimPlant


class NoTruth(SimPlant):
    def truth(self):
        return None


def no_truth(bundle, options):
    return NoTruth(bundle, options)
