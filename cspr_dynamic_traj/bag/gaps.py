"""
Gaps in a recording: a steady topic that falls silent (ROS-free; the run recorder feeds it).

Rule: a topic's period is the mean interval of its last ``WINDOW`` arrivals; its silence
threshold is ``GAP_PERIODS`` periods, never less than ``GAP_MIN_S``. A topic is watched once
it has gone ``LEARN_S`` without a silence past its threshold (at least ``LEARN_ARRIVALS``
messages); a watched topic silent past its threshold has a gap, which ends with its next
message (messages missing: duration / period - 1). After a gap the topic stays watched on
the period it had.

Why the mean and the floor: arrival times are the recorder's callback times, and a Python
process on a loaded machine takes its messages in bursts and stalls for 0.1-0.2 s now and
then (the worst lateness seen here is 155 ms): the intervals of a 500 Hz stream are then
mostly near zero with a few long ones, so neither their median nor their spread says what
the rate is, while the mean does, and a stall delays messages without losing any.

Why a learned rate and not one silence timeout for every topic: the recorder takes topics
of 500 Hz and of once in a while (the latched status, slack events) alike. A fixed timeout
short enough for the stream would flag every quiet event topic; one long enough for those
would miss a 2 s outage of the stream. An event topic's quiet spells exceed ten of its
mean intervals, so it never stays continuous long enough to be watched; the report lists
which topics are.
"""

from collections import deque
from typing import Deque, Dict, List, NamedTuple, Optional

NS = 1_000_000_000
GAP_MIN_S = 0.5
GAP_PERIODS = 10
LEARN_S = 2.0
LEARN_ARRIVALS = 5
WINDOW = 64


class Gap(NamedTuple):
    """A silence on one topic: from its last message to the next (None while open)."""

    topic: str
    start_ns: int
    end_ns: Optional[int]
    period_ns: int  # the topic's period before the gap

    def duration_s(self, now_ns: Optional[int] = None) -> float:
        """Return the gap's length [s] (so far, at ``now_ns``, while open)."""
        end = self.end_ns if self.end_ns is not None else now_ns
        return max(0, (end or self.start_ns) - self.start_ns) / NS

    def missing(self, now_ns: Optional[int] = None) -> int:
        """Return the messages the topic's period says are missing."""
        return max(0, int(round(self.duration_s(now_ns) * NS / self.period_ns)) - 1)

    def to_dict(self, now_ns: Optional[int] = None) -> dict:
        """Return the gap as plain data (times in ns since the epoch, duration in s)."""
        return {'topic': self.topic, 'start_ns': self.start_ns, 'end_ns': self.end_ns,
                'duration_s': round(self.duration_s(now_ns), 6),
                'period_s': self.period_ns / NS, 'missing': self.missing(now_ns),
                'open': self.end_ns is None}

    def text(self, now_ns: Optional[int] = None) -> str:
        """Return one line for a log or a diagnostic."""
        rate = NS / self.period_ns
        if self.end_ns is None:
            return (f'no message on {self.topic} for {self.duration_s(now_ns):.2f} s '
                    f'(steady at {rate:.3g} Hz until then)')
        return (f'gap on {self.topic}: {self.duration_s():.3f} s without messages, about '
                f'{self.missing()} missing (steady at {rate:.3g} Hz)')


class TopicRate:
    """One topic's recent arrivals, its period, whether it is watched, its open gap."""

    def __init__(self, topic: str) -> None:
        self.topic = topic
        self.last_ns: Optional[int] = None
        self.recent: Deque[int] = deque(maxlen=WINDOW)
        self.period: Optional[int] = None  # ns, the mean interval once learned
        self.continuous_since: Optional[int] = None
        self.watched = False
        self.open: Optional[Gap] = None

    def threshold_ns(self, period: Optional[int] = None) -> Optional[int]:
        """Return the silence that makes a gap, or None before the period is known."""
        period = period or self.period
        return None if period is None else max(int(GAP_MIN_S * NS), GAP_PERIODS * period)

    def _estimate(self) -> Optional[int]:
        if len(self.recent) < 2:
            return None
        return max(1, (self.recent[-1] - self.recent[0]) // (len(self.recent) - 1))

    def arrival(self, t_ns: int) -> Optional[Gap]:
        """Take one message received at ``t_ns``; return the gap it ends, if any."""
        if self.last_ns is not None and t_ns < self.last_ns:
            return None  # out of order: says nothing about silence
        ended = None
        if self.last_ns is None:
            self.continuous_since = t_ns
        else:
            threshold = self.threshold_ns(self.period or self._estimate())
            if self.open is not None or (self.watched and t_ns - self.last_ns > threshold):
                start = self.open.start_ns if self.open is not None else self.last_ns
                ended = Gap(self.topic, start, t_ns, self.period)
                self.open = None
                self.recent.clear()  # the gap is the network's, not the topic's rate
            elif threshold is not None and t_ns - self.last_ns > threshold:
                self.continuous_since = t_ns  # a quiet spell: not a steady topic (yet)
                self.recent.clear()
        self.recent.append(t_ns)
        self.last_ns = t_ns
        if len(self.recent) >= LEARN_ARRIVALS:
            self.period = self._estimate()
            self.watched = self.watched or t_ns - self.continuous_since >= LEARN_S * NS
        return ended

    def check(self, now_ns: int) -> Optional[Gap]:
        """Open a gap if the topic is watched and silent too long; return it when opened."""
        if not self.watched or self.open is not None:
            return None
        if now_ns - self.last_ns > self.threshold_ns():
            self.open = Gap(self.topic, self.last_ns, None, self.period)
            return self.open
        return None


class GapDetector:
    """Gaps of every topic recorded: feed ``arrival``, call ``check`` periodically."""

    def __init__(self) -> None:
        self.topics: Dict[str, TopicRate] = {}
        self.closed: List[Gap] = []

    def arrival(self, topic: str, t_ns: int) -> Optional[Gap]:
        """Take one message of ``topic`` received at ``t_ns``; return a gap it ends."""
        rate = self.topics.get(topic)
        if rate is None:
            rate = self.topics[topic] = TopicRate(topic)
        ended = rate.arrival(t_ns)
        if ended is not None:
            self.closed.append(ended)
        return ended

    def check(self, now_ns: int) -> List[Gap]:
        """Return the gaps opened now: steady topics silent longer than their threshold."""
        return [g for g in (r.check(now_ns) for r in self.topics.values()) if g is not None]

    def open_gaps(self) -> List[Gap]:
        """Return the gaps still open (topics silent now)."""
        return [r.open for r in self.topics.values() if r.open is not None]

    def watched(self) -> List[str]:
        """Return the topics steady enough to be watched for gaps."""
        return sorted(t for t, r in self.topics.items() if r.watched)

    def all_gaps(self) -> List[Gap]:
        """Return every gap, closed ones first, in the order they were found."""
        return self.closed + self.open_gaps()
