"""Domain exceptions. A user's mistake is a `ScenarioError`; the CLI turns it into one
clear message and exit status 2, never a traceback."""


class ScenarioError(ValueError):
    """The scenario (or a command-line value) is invalid or the problem it states is
    unsolvable. The message names the agent, the matrix and the condition, with numbers."""


class DesignError(ScenarioError):
    """The scenario is well-formed but a design step is impossible (unstabilisable plant,
    unsolvable regulator equations, a user gain that does not stabilise, ...)."""
