"""Errors of the bench. One root, so ``bench`` can report any of them in one line."""


class BenchError(Exception):
    """Root of every error the bench reports to its user."""


class ScenarioError(BenchError):
    """A scenario file is malformed; the message names the file and the key."""


class LinkError(BenchError):
    """The bus failed, or a frame could not be encoded; the message names frame and signal."""


class UnitError(BenchError):
    """The unit under test is missing, silent, or not set up for the scenario."""
