"""What a failure means, decided once for the CLI, the job runner and the batch: the
inputs' fault (refused, saying which field and why), the knee's (a laxity outside the
model's range, or a simulation that did not converge), a cancellation, or the machine's
(transient: a job is tried again)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from pydantic import ValidationError

from .calibration.fit import LaxityOutOfRange
from .knee.errors import ConvergenceError
from .knee.schema import ModelFileError
from .parallel import Cancelled


class Outcome(StrEnum):
    INVALID = "invalid"
    OUT_OF_RANGE = "out_of_range"
    NOT_CONVERGED = "not_converged"
    CANCELLED = "cancelled"
    TRANSIENT = "transient"


EXIT_CODES = {Outcome.INVALID: 2, Outcome.OUT_OF_RANGE: 3, Outcome.NOT_CONVERGED: 3, Outcome.CANCELLED: 130,
              Outcome.TRANSIENT: 1}


@dataclass(frozen=True)
class Failure:
    outcome: Outcome
    messages: list[str]  # one a line, each naming its field where there is one

    @property
    def text(self) -> str:
        return "; ".join(self.messages)

    @property
    def exit_code(self) -> int:
        return EXIT_CODES[self.outcome]


def classify(err: BaseException) -> Failure:
    if isinstance(err, ValidationError):
        return Failure(Outcome.INVALID, [f"{'.'.join(str(x) for x in e['loc'])}: {e['msg']}" for e in err.errors()])
    if isinstance(err, ModelFileError):
        return Failure(Outcome.INVALID, list(err.problems))
    if isinstance(err, LaxityOutOfRange):
        return Failure(Outcome.OUT_OF_RANGE, [str(err)])
    if isinstance(err, ConvergenceError):
        return Failure(Outcome.NOT_CONVERGED, [f"simulation did not converge: {err}"])
    if isinstance(err, Cancelled | KeyboardInterrupt):
        return Failure(Outcome.CANCELLED, ["cancelled"])
    if isinstance(err, ValueError):
        return Failure(Outcome.INVALID, [str(err)])
    return Failure(Outcome.TRANSIENT, [f"{type(err).__name__}: {err}"])
