"""One progress protocol for every long computation of the toolbox (issue 22, item 4).

Every ``progress`` argument (``Design``, ``design_internal``, ``certify_isps``, ``local_stability``,
``Simulator.run_many``, ``sweep``, ``long_run_evidence``, ``tune``, ``run_main_job``) takes the same values:

* ``None`` or ``False``: silent;
* ``True``: ``tqdm.auto`` bars on stderr (a widget in a notebook), one per part of the work (a part reported done
  twice draws one bar);
* a callable ``progress(stage, done, total)`` (:data:`ProgressCallback`): ``stage`` says what is being done, in the
  form ``"part: detail"`` (the part before the first ``": "`` is stable while that piece of work goes on, e.g.
  ``"basins"``, ``"Section 3"``, ``"closed loop: evidence runs"`` … ), ``done`` of ``total`` units of it are done
  (runs — a run still going counts by its share of sample intervals —, candidates, evaluations, or a fraction of 1).
  ``total = 0``: a stage that only says it started (no measure of its work).

:class:`Reporter` is the one adapter: it validates the argument, calls the callback or draws the bars, and is itself
a :data:`ProgressCallback`, so a computation hands it to the computations it calls.
"""

from __future__ import annotations

import sys
from typing import Callable, Optional, Union

from .errors import InputError

__all__ = ["ProgressCallback", "Progress", "Reporter"]

#: ``progress(stage, done, total)`` (module docstring).
ProgressCallback = Callable[[str, float, float], None]
#: What a ``progress`` argument may be: None / False (silent), True (bars) or a :data:`ProgressCallback`.
Progress = Union[None, bool, ProgressCallback]


class Reporter:
    """The ``progress`` argument of a computation, as one callable ``reporter(stage, done=0, total=0)``.

    Parameters
    ----------
    progress : None, bool or callable
        See the module docstring; anything else raises :class:`~nmpnn_design.core.errors.InputError`.
    unit : str
        The unit the bars count in (``"run"``, ``"design"``; default: none, a bar of a fraction shows %).
    name : str
        The parameter named by the error.

    Notes
    -----
    The bars write to the stderr of the moment the reporter is made (the simulations divert ``sys.stderr`` while
    they run), each bar's rate is the work done over the time since it started (``smoothing=0``: a moving average
    swings with each batch's early exits), and a bar closes when its part is done or another part starts.
    """

    def __init__(self, progress: Progress, *, unit: str = "", name: str = "progress"):
        if not (progress is None or isinstance(progress, bool) or callable(progress)):
            raise InputError(f"must be None, True, False or a callable progress(stage, done, total), got "
                             f"{progress!r}", name)
        self.callback: Optional[ProgressCallback] = None if isinstance(progress, bool) else progress
        self.bars = progress is True
        self.unit = unit
        self.stream = sys.stderr
        self._bar, self._part = None, None
        self._finished = None          # (part, total) of the bar closed last at its total

    def __bool__(self) -> bool:
        """Whether anything is reported (a computation may skip the work of describing its progress)."""
        return self.bars or self.callback is not None

    def __call__(self, stage: str, done: float = 0.0, total: float = 0.0) -> None:
        """Report that ``done`` of ``total`` units of ``stage`` are done (``total = 0``: ``stage`` started)."""
        if self.callback is not None:
            self.callback(stage, float(done), float(total))
        elif self.bars:
            self._draw(stage, float(done), float(total))

    def part(self, prefix: str, offset: float = 0.0, span: float = 1.0) -> ProgressCallback:
        """A callback for a sub-computation that reports fractions of 1: its stage after ``prefix`` and its
        fraction mapped to ``offset + span·fraction`` of this reporter's part (``total`` 1)."""
        def report(stage: str, done: float, total: float) -> None:
            fraction = done / total if total > 0 else 0.0
            self(f"{prefix}{stage}", offset + span * fraction, 1.0)
        return report

    def _draw(self, stage: str, done: float, total: float) -> None:
        from tqdm.auto import tqdm

        part, _, detail = stage.partition(": ")
        if done >= total > 0 and self._finished == (part, total):
            return                      # that part was reported done already: no second bar at 100 %
        if total <= 0:
            self.close()
            tqdm.write(f"[{stage}]", file=self.stream)
            return
        if part != self._part or self._bar is None or self._bar.total != total:
            self.close()
            counted = f" {{n:.0f}}/{{total:.0f}} {self.unit}s" if self.unit else ""
            self._bar = tqdm(total=total, desc=part, file=self.stream, dynamic_ncols=True, smoothing=0, leave=True,
                             bar_format="{desc}: {percentage:3.0f}%|{bar:20}|" + counted + " [{elapsed}<{remaining}] "
                                        "{postfix}")
            self._part = part
        self._bar.n = min(done, total)
        self._bar.set_postfix_str(detail[:50], refresh=True)
        if done >= total:
            self.close()
            self._finished = (part, total)

    def close(self) -> None:
        """Close the bar drawn last (if any)."""
        if self._bar is not None:
            self._bar.close()
        self._bar, self._part = None, None
