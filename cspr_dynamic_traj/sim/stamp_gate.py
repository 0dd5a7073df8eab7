"""Lockstep time base: successive setpoint stamps admitted, steps back and jumps refused."""

from typing import Optional, Tuple

from ..wire import NS

# A stamp step above this is a jump, not a control period (the contract's 1 s).
MAX_STAMP_STEP_NS = NS


class StampGate:
    """Admit successive stamps; reject steps back or jumps, and re-synchronise after one."""

    def __init__(self, max_step_ns: int = MAX_STAMP_STEP_NS) -> None:
        """Start without a time base; ``reset`` sets it."""
        self.max_step_ns = max_step_ns
        self.last_ns: Optional[int] = None
        self._candidate_ns: Optional[int] = None  # a rejected stamp the stream may follow

    def reset(self, stamp_ns: int) -> None:
        """Take ``stamp_ns`` as the current time."""
        self.last_ns = stamp_ns
        self._candidate_ns = None

    def admit(self, stamp_ns: int) -> Tuple[Optional[int], int, str]:
        """
        Return (step, skipped, '') for an admissible stamp, (None, 0, why) for a rejected one.

        A stamp consistent with the last admitted one is admitted with ``skipped`` 0.  A
        rejected stamp is remembered: if the next one follows it consistently, the stream
        has moved to a new time base (a restarted or paused publisher) and the gate
        re-synchronises on it; ``step`` is then counted from the rejected stamp and
        ``skipped`` is the jump that was not simulated (negative for a step back).  All in ns.
        """
        step = self._step(self.last_ns, stamp_ns)
        skipped = 0
        if step is None:
            step = self._step(self._candidate_ns, stamp_ns)
            if step is not None:
                skipped = self._candidate_ns - self.last_ns
        if step is not None:
            self.reset(stamp_ns)
            return step, skipped, ''
        why = self._why(stamp_ns - self.last_ns)
        self._candidate_ns = stamp_ns
        return None, 0, why

    def _step(self, base: Optional[int], stamp_ns: int) -> Optional[int]:
        """Return the step from base to stamp_ns if it is admissible, else None."""
        if base is None:
            return None
        step = stamp_ns - base
        return step if 0 <= step <= self.max_step_ns else None

    def _why(self, step: int) -> str:
        """Return the one-line reason a step is refused."""
        if step < 0:
            return f'stamp went back by {-step * 1e-9:.6g} s'
        return f'stamp jumped by {step * 1e-9:.6g} s (more than {self.max_step_ns * 1e-9:g} s)'
