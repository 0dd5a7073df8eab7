"""
Gaps in a recording: a stamped stream that falls silent (ROS-free; the run recorder feeds it).

Rule: a topic is watched once its messages' header stamps show a steady stream: at least
``LEARN_INTERVALS`` stamp intervals among its last ``WINDOW``, the 90th percentile no more
than ``STEADY_RATIO`` times the median (a wall-clock simulator on a loaded machine skips a
tick now and then: its stamps step by 2, 4, 6 ms with the median at 2). The median of the
last steady window is its period. A watched topic whose messages stop arriving for
``GAP_PERIODS`` periods, and at least ``GAP_MIN_S``, is silent: ``check`` opens a gap while
it lasts. The next message closes it, and its stamp decides: a step from the last stamp of
more than 1.5 periods is a gap (messages missing: step / period - 1); a stamp that follows
on was only late (the recorder or the network stalled, nothing was lost), and is counted as
a delay instead.

Why the publisher's stamps and not the arrival times: the arrival times are the recorder's
callback times, and a Python process on a loaded machine takes its messages in bursts and
stalls now and then, so a 500 Hz stream arrives as clumps with 20-200 ms between them (the
worst lateness seen here is 155 ms); the stamps a timer-driven publisher puts on its
messages stay on its grid. Why not one silence timeout for every topic: the recorder takes
500 Hz streams and event topics alike (the latched status, slack events, /diagnostics from
several nodes, each sent on events too). A slack-event storm arrives at 30 Hz for seconds
and then stops for good: judged by arrivals it looks like a stream that broke. Event topics
carry no header (String) or stamps from several publishers at irregular times, so they are
never watched; the report lists which topics are. The floor keeps the recorder's own stalls
(messages delayed, none lost) from counting as gaps.
"""

from collections import deque
from typing import Deque, Dict, List, NamedTuple, Optional

from cspr_dynamic_traj.wire import NS

GAP_MIN_S = 0.5
GAP_PERIODS = 10
LEARN_INTERVALS = 20
WINDOW = 256
STEADY_RATIO = 3.0


class Gap(NamedTuple):
    """A silence on one topic: from its last message to the next (None while open)."""

    topic: str
    start_ns: int  # arrival of the last message before the gap
    end_ns: Optional[int]  # arrival of the first message after it
    period_ns: int  # the topic's period (its stamps) before the gap
    stamp_before: Optional[int] = None
    stamp_after: Optional[int] = None

    def duration_s(self, now_ns: Optional[int] = None) -> float:
        """Return the gap's length [s] (so far, at ``now_ns``, while open)."""
        end = self.end_ns if self.end_ns is not None else now_ns
        return max(0, (end or self.start_ns) - self.start_ns) / NS

    def missing(self, now_ns: Optional[int] = None) -> int:
        """Return the messages missing: by the stamps on both sides, else by the silence."""
        if self.stamp_before is not None and self.stamp_after is not None:
            step = (self.stamp_after - self.stamp_before) / NS
        else:
            step = self.duration_s(now_ns)
        return max(0, int(round(step * NS / self.period_ns)) - 1)

    def to_dict(self, now_ns: Optional[int] = None) -> dict:
        """Return the gap as plain data (times in ns since the epoch, duration in s)."""
        return {'topic': self.topic, 'start_ns': self.start_ns, 'end_ns': self.end_ns,
                'duration_s': round(self.duration_s(now_ns), 6),
                'period_s': self.period_ns / NS, 'missing': self.missing(now_ns),
                'stamp_before': self.stamp_before, 'stamp_after': self.stamp_after,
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
    """One topic's recent stamp intervals, its period once steady, its open gap."""

    def __init__(self, topic: str) -> None:
        self.topic = topic
        self.last_ns: Optional[int] = None  # arrival
        self.last_stamp: Optional[int] = None
        self.intervals: Deque[int] = deque(maxlen=WINDOW)
        self.open: Optional[Gap] = None
        self.period: Optional[int] = None  # the last steady period: kept through a rough patch
        self.delays = 0  # silences after which the stamps followed on: nothing missing

    def period_ns(self) -> Optional[int]:
        """Return the median stamp interval if the stamps show a steady stream, else None."""
        if len(self.intervals) < LEARN_INTERVALS:
            return None
        ordered = sorted(self.intervals)
        median = ordered[len(ordered) // 2]
        p90 = ordered[min(len(ordered) - 1, int(0.9 * len(ordered)))]
        return median if 0 < median and p90 <= STEADY_RATIO * median else None

    def threshold_ns(self) -> Optional[int]:
        """Return the silence that makes a gap, or None for a topic not watched."""
        period = self.period
        return None if period is None else max(int(GAP_MIN_S * NS), GAP_PERIODS * period)

    def arrival(self, t_ns: int, stamp_ns: Optional[int]) -> Optional[Gap]:
        """Take one message received at ``t_ns`` stamped ``stamp_ns``; return a gap it ends."""
        ended = None
        threshold = self.threshold_ns()
        if self.last_ns is not None and (self.open is not None or (
                threshold is not None and t_ns - self.last_ns > threshold)):
            start = self.open.start_ns if self.open is not None else self.last_ns
            ended = Gap(self.topic, start, t_ns, self.period, self.last_stamp, stamp_ns)
            self.open = None
            if ended.stamp_before is not None and stamp_ns is not None and \
                    stamp_ns - ended.stamp_before <= 1.5 * self.period:
                ended, self.delays = None, self.delays + 1  # late, not lost
        elif stamp_ns is not None and self.last_stamp is not None:
            if stamp_ns > self.last_stamp:  # a step back is another publisher or a restart
                self.intervals.append(stamp_ns - self.last_stamp)
            else:
                self.intervals.clear()
        self.last_ns = t_ns if self.last_ns is None else max(self.last_ns, t_ns)
        self.last_stamp = stamp_ns
        self.period = self.period_ns() or self.period
        return ended

    def check(self, now_ns: int) -> Optional[Gap]:
        """Open a gap if the topic is watched and silent too long; return it when opened."""
        threshold = self.threshold_ns()
        if threshold is None or self.open is not None or now_ns - self.last_ns <= threshold:
            return None
        self.open = Gap(self.topic, self.last_ns, None, self.period, self.last_stamp, None)
        return self.open


class GapDetector:
    """Gaps of every topic recorded: feed ``arrival``, call ``check`` periodically."""

    def __init__(self) -> None:
        self.topics: Dict[str, TopicRate] = {}
        self.closed: List[Gap] = []

    def arrival(self, topic: str, t_ns: int, stamp_ns: Optional[int] = None) -> Optional[Gap]:
        """Take one message of ``topic`` received at ``t_ns`` (header stamp, if it has one)."""
        rate = self.topics.get(topic)
        if rate is None:
            rate = self.topics[topic] = TopicRate(topic)
        ended = rate.arrival(t_ns, stamp_ns)
        if ended is not None:
            self.closed.append(ended)
        return ended

    def check(self, now_ns: int) -> List[Gap]:
        """Return the gaps opened now: steady topics silent longer than their threshold."""
        return [g for g in (r.check(now_ns) for r in self.topics.values()) if g is not None]

    def delays(self) -> int:
        """Return how many silences ended with the stamps following on (nothing missing)."""
        return sum(r.delays for r in self.topics.values())

    def open_gaps(self) -> List[Gap]:
        """Return the gaps still open (topics silent now)."""
        return [r.open for r in self.topics.values() if r.open is not None]

    def watched(self) -> List[str]:
        """Return the topics steady enough to be watched for gaps."""
        return sorted(t for t, r in self.topics.items() if r.threshold_ns() is not None)

    def all_gaps(self) -> List[Gap]:
        """Return every gap, closed ones first, in the order they were found."""
        return self.closed + self.open_gaps()
