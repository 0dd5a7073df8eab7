"""
The robot-state watch: what the generator knows of the robot before it sends anything.

A generator may start next to a robot that is already somewhere (a restart) or moving (a
generator killed mid-motion). Until the robot's measured state (``joint_states``: lengths
and rates of cable_1..3, trilaterated to a point) says where it is, nothing is streamed:
the first setpoint would yank a robot elsewhere to the generator's rest point.

* **known at once**: at rest where the generator's ``rest_position`` says, in
  ``CONFIRMATIONS`` consecutive measurements (a fresh drive that starts there, as the winch
  simulator does by default);
* **adopted**: at rest elsewhere in the static workspace for ``REST_DWELL`` seconds (one
  slow sample is no rest: a swinging robot passes turning points); the generator then
  starts over at rest there;
* **unsafe**: moving, or resting outside the static workspace: nothing is streamed;
* **no robot spoke up**: a subscriber to the stream is there, but no measurement came and no
  subscriber or measurement publisher appeared for ``timeout`` seconds: streaming rest at
  ``rest_position`` is allowed (a WARN says so), and motion still waits for a measurement.

ROS-free (the node passes points, speeds, peer counts and its clock).
"""

from typing import Callable, NamedTuple, Optional, Tuple

import numpy as np

from .core.robot import Robot
from .core.transitions import rest_below_limit

SPEED_TOL = 5e-3      # m/s: below this the robot counts as at rest
POSITION_TOL = 0.01   # m: how far a measured rest may be from the expected one
REST_DWELL = 0.5      # s: a robot resting elsewhere is adopted after this long
CONFIRMATIONS = 3     # consecutive measurements at rest_position: known at once


class Change(NamedTuple):
    """A new robot state: its detail, how loud to log it, and a rest point to adopt."""

    state: str              # 'known', 'unsafe' or 'unknown'
    detail: str
    level: str              # 'info', 'warn' or 'error'
    adopt: Optional[np.ndarray] = None


class RobotStateWatch:
    """The robot state (unknown, known or unsafe) learnt from measurements and peers."""

    def __init__(self, robot: Robot, rest: np.ndarray, require: bool, timeout: float,
                 now: float) -> None:
        self.robot = robot
        self.rest = np.asarray(rest, dtype=float)
        self.require = require
        self.timeout = timeout
        self.state = 'unknown'
        self.detail = 'no joint_states received yet'
        self.streamed = False   # rest setpoints already went out (the timeout's assumption)
        self.heard = False      # a usable measurement came in
        self.assumed = False
        self._peers = (0, 0)
        self._silent_since = now
        self._rest_since: Optional[float] = None
        self._rest_point: Optional[np.ndarray] = None
        self._at_home = 0

    @property
    def known(self) -> bool:
        """Return whether motion may be planned: the state is known, or not required."""
        return not self.require or self.state == 'known'

    def may_stream(self, now: float,
                   peers: Callable[[], Tuple[int, int]]) -> Tuple[bool, Optional[Change]]:
        """
        Return whether anything may be streamed, and the change it makes (or None).

        ``peers()`` gives the subscribers of the generator's streams and the publishers of
        joint_states as the graph shows them now (asked only while it matters): discovery
        on a loaded machine can take seconds, and a robot found late must not get the rest
        setpoints meant for a fresh one.
        """
        if self.known or self.streamed:
            return True, None
        if self.state != 'unknown' or self.heard:
            return False, None
        seen = peers()
        if seen != self._peers:
            self._peers, self._silent_since = seen, now
        if not (seen[0] > 0 and now - self._silent_since > self.timeout):
            return False, None
        self.assumed = True
        detail = (f'no joint_states for {self.timeout:g} s: assumed a fresh robot at rest at '
                  f'{_rounded(self.rest)} m and stream rest there; motion waits for '
                  'joint_states')
        self.detail = detail
        return True, Change('unknown', detail, 'warn')

    def observe(self, point: Optional[np.ndarray], speed: float,
                now: float) -> Optional[Change]:
        """Learn from one measurement (point: trilaterated [m]; speed: max |rate| [m/s])."""
        if self.known or point is None:
            return None
        self.heard = True
        if self.streamed:
            # Our own rest setpoints went out first: the robot must be where they say.
            if np.linalg.norm(point - self.rest) <= POSITION_TOL:
                return self._set('known', 'the robot rests where the generator says')
            return self._set('unsafe', f'the robot is at {_rounded(point)} m, not at the '
                             f'commanded rest {_rounded(self.rest)} m')
        if speed > SPEED_TOL:
            self._rest_since, self._at_home = None, 0
            return self._set('unsafe', f'the robot moves (cable speed {speed:.3g} m/s) with no '
                             'plan: streaming nothing until it is at rest')
        if not bool(self.robot.in_static_workspace(point)):
            self._rest_since, self._at_home = None, 0
            return self._set('unsafe', f'the robot rests at {_rounded(point)} m, outside the '
                             'static workspace')
        return self._at_rest(point, now)

    def _at_rest(self, point: np.ndarray, now: float) -> Optional[Change]:
        """Take a measurement at rest inside the static workspace: known at once, or adopt."""
        if np.linalg.norm(point - self.rest) <= POSITION_TOL:
            self._at_home += 1
            if self._at_home >= CONFIRMATIONS:
                return self._set('known', 'the robot rests where the generator says '
                                 f'({_rounded(self.rest)} m)')
            return None
        self._at_home = 0
        if self._rest_since is None or \
                np.linalg.norm(point - self._rest_point) > POSITION_TOL:
            self._rest_since, self._rest_point = now, point
        if now - self._rest_since < REST_DWELL:
            return None
        detail = f'adopted the robot at rest at {_rounded(point)} m'
        below = rest_below_limit(self.robot, point)
        change = self._set('known', f'{detail}; {below}' if below else detail)
        # Held where it rests, as it should be; but no start can be planned from there.
        return change._replace(adopt=point, level='warn' if below else change.level)

    def _set(self, state: str, detail: str) -> Optional[Change]:
        """Enter a state; None if nothing changed (same state and detail)."""
        if (state, detail) == (self.state, self.detail):
            return None
        self.state, self.detail = state, detail
        return Change(state, detail, 'info' if state == 'known' else 'error')


def _rounded(point: np.ndarray) -> list:
    return np.round(point, 4).tolist()
