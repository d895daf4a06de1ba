"""The engine's one error: a solver that did not reach a solution."""


class ConvergenceError(RuntimeError):
    """A solver that did not reach a solution; nothing it computed is returned."""
