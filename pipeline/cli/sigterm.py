"""SIGTERM during ``cascade run``: the run records ``interrupted`` and the command says how to
resume, as for Ctrl-C."""

from __future__ import annotations

from typing import TYPE_CHECKING, NoReturn

if TYPE_CHECKING:
    from pipeline.sweep.events import Progress, ProgressEvent


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that the run records ``interrupted``."""


class SigtermGuard:
    """The SIGTERM handler of ``cascade run``: raises :class:`Terminated` in the main thread, and
    again at the next progress event if that one was lost.

    Python discards an exception raised while the main thread runs a gc callback or a
    ``__del__`` ("Exception ignored in ..."; distributed registers gc callbacks), so a signal that
    lands there would otherwise let the run go on as if nothing had been asked.
    """

    def __init__(self) -> None:
        self.received = False

    def __call__(self, signum: int, frame: object) -> NoReturn:
        self.received = True
        raise Terminated

    def check(self) -> None:
        if self.received:
            raise Terminated

    def guarding(self, progress: Progress) -> Progress:
        """``progress`` that first raises :class:`Terminated` if a SIGTERM was received."""

        def guarded(event: ProgressEvent) -> None:
            self.check()
            progress(event)

        return guarded
