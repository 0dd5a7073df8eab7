"""A watchdog on a command stream, on any one clock in integer nanoseconds (ROS-free)."""

from typing import Optional


class Watchdog:
    """
    Flags a stream silent for longer than a timeout; disarmed until the first arrival.

    ``defer_after_ns``: a check that comes this much later than the previous one (a busy
    executor serves a timer before the subscriptions of its node, so arrivals may be
    waiting in the queue) is deferred to the next check, never two in a row.  None: never.
    """

    def __init__(self, timeout_ns: int, defer_after_ns: Optional[int] = None) -> None:
        """Start disarmed: nothing is lost before the first feed."""
        self.timeout_ns = timeout_ns
        self.defer_after_ns = defer_after_ns
        self.last_feed_ns: Optional[int] = None
        self.tripped = False
        self.trips = 0
        self.tripped_at_ns: Optional[int] = None
        self._last_check_ns: Optional[int] = None
        self._deferred = False

    def feed(self, now_ns: int) -> bool:
        """Note an arrival; return True if this clears a tripped watchdog."""
        self.last_feed_ns = now_ns
        cleared = self.tripped
        self.tripped = False
        return cleared

    def check(self, now_ns: int) -> bool:
        """Return True if the watchdog trips now (False when already tripped or deferred)."""
        last, self._last_check_ns = self._last_check_ns, now_ns
        if self.defer_after_ns is not None and last is not None and not self._deferred \
                and now_ns - last > self.defer_after_ns:
            self._deferred = True
            return False
        self._deferred = False
        if self.tripped or self.last_feed_ns is None:
            return False
        if now_ns - self.last_feed_ns <= self.timeout_ns:
            return False
        self.tripped = True
        self.trips += 1
        self.tripped_at_ns = now_ns
        return True

    @property
    def state(self) -> str:
        """Return 'not armed', 'ok' or 'tripped'."""
        if self.last_feed_ns is None:
            return 'not armed'
        return 'tripped' if self.tripped else 'ok'
