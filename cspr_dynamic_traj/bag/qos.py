"""
QoS profiles to and from rosbag2's ``offered_qos_profiles`` YAML (metadata version 9).

Jazzy's rosbag2 (metadata version 9) writes each policy as the lowercase rmw string
(``keep_last``, ``reliable``, ``transient_local``, ``automatic``, ...) and each
duration as ``{sec, nsec}``; versions up to 8 wrote the enum integers. In an MCAP
channel the profiles are a YAML string under the ``offered_qos_profiles`` metadata
key; in ``metadata.yaml`` version 9 they are an embedded YAML sequence.

Writing needs no rclpy: a profile is a plain dict or any object with the attributes
of ``rclpy.qos.QoSProfile``. Only ``to_qos_profile`` imports rclpy.
"""

from typing import Any, Iterable, Mapping

from cspr_dynamic_traj.bag import yamlio
from cspr_dynamic_traj.bag.errors import BagError
from cspr_dynamic_traj.wire import NS

INFINITE_NS = 2 ** 63 - 1
INFINITE = {'sec': INFINITE_NS // NS, 'nsec': INFINITE_NS % NS}
UNSPECIFIED = {'sec': 0, 'nsec': 0}
DEFAULT_DEPTH = 10

# rmw enum integers, for metadata written before version 9.
_HISTORY = {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'}
_RELIABILITY = {
    0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown', 4: 'best_available'}
_DURABILITY = {
    0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
    4: 'best_available'}
_LIVELINESS = {
    0: 'system_default', 1: 'automatic', 2: 'manual_by_node', 3: 'manual_by_topic',
    4: 'unknown', 5: 'best_available'}
_POLICIES = {
    'history': _HISTORY, 'reliability': _RELIABILITY, 'durability': _DURABILITY,
    'liveliness': _LIVELINESS}
_DURATIONS = ('deadline', 'lifespan', 'liveliness_lease_duration')
# "Infinite" as Foxy-era RMWs reported it; rosbag2 maps these to RMW_DURATION_INFINITE.
_FOXY_INFINITE = ((0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF))


def make_profile(
    history: str = 'keep_last', depth: int = DEFAULT_DEPTH, reliability: str = 'reliable',
    durability: str = 'volatile', deadline: Mapping[str, int] = UNSPECIFIED,
    lifespan: Mapping[str, int] = UNSPECIFIED, liveliness: str = 'system_default',
    liveliness_lease_duration: Mapping[str, int] = UNSPECIFIED,
    avoid_ros_namespace_conventions: bool = False,
) -> dict[str, Any]:
    """Return a profile dict in rosbag2's key order (defaults: rclpy's QoSProfile(depth=10))."""
    return normalize_profile({
        'history': history, 'depth': depth, 'reliability': reliability,
        'durability': durability, 'deadline': deadline, 'lifespan': lifespan,
        'liveliness': liveliness, 'liveliness_lease_duration': liveliness_lease_duration,
        'avoid_ros_namespace_conventions': avoid_ros_namespace_conventions,
    })


def latched_profile(depth: int = 1) -> dict[str, Any]:
    """Return a reliable, transient-local, keep-last profile (a 'latched' topic)."""
    return make_profile(depth=depth, durability='transient_local')


def _policy_name(key: str, value: Any) -> str:
    if hasattr(value, 'name'):
        value = value.name
    if isinstance(value, bool) or not isinstance(value, (int, str)):
        raise BagError(f'QoS {key}: cannot read policy {value!r}')
    if isinstance(value, int):
        return _POLICIES[key].get(value, 'unknown')
    name = value.lower()
    return name if name in _POLICIES[key].values() else 'unknown'


def _duration(key: str, value: Any) -> dict[str, int]:
    if hasattr(value, 'nanoseconds'):
        value = value.nanoseconds
    if isinstance(value, int) and not isinstance(value, bool):
        sec, nsec = divmod(min(max(value, 0), INFINITE_NS), NS)
        return {'sec': sec, 'nsec': nsec}
    try:
        sec, nsec = int(value['sec']), int(value['nsec'])
    except (KeyError, TypeError, ValueError):
        raise BagError(f'QoS {key}: expected {{sec, nsec}}, got {value!r}') from None
    if (sec, nsec) in _FOXY_INFINITE:
        return dict(INFINITE)
    return {'sec': sec, 'nsec': nsec}


def _get(profile: Any, key: str) -> Any:
    if isinstance(profile, Mapping):
        if key not in profile:
            raise BagError(f'QoS profile is missing {key!r}')
        return profile[key]
    return getattr(profile, key)


def normalize_profile(profile: Any) -> dict[str, Any]:
    """Return a rosbag2-ordered dict for a QoSProfile-like object or a (v8 or v9) dict."""
    out: dict[str, Any] = {'history': _policy_name('history', _get(profile, 'history'))}
    out['depth'] = int(_get(profile, 'depth'))
    out['reliability'] = _policy_name('reliability', _get(profile, 'reliability'))
    out['durability'] = _policy_name('durability', _get(profile, 'durability'))
    out['deadline'] = _duration('deadline', _get(profile, 'deadline'))
    out['lifespan'] = _duration('lifespan', _get(profile, 'lifespan'))
    out['liveliness'] = _policy_name('liveliness', _get(profile, 'liveliness'))
    out['liveliness_lease_duration'] = _duration(
        'liveliness_lease_duration', _get(profile, 'liveliness_lease_duration'))
    out['avoid_ros_namespace_conventions'] = bool(
        _get(profile, 'avoid_ros_namespace_conventions'))
    return out


def to_yaml(profiles: Iterable[Any]) -> str:
    """Return the ``offered_qos_profiles`` string rosbag2 Jazzy writes for ``profiles``."""
    return yamlio.dump([normalize_profile(p) for p in profiles])


def from_yaml(text: str | list | None) -> list[dict[str, Any]]:
    """Parse an ``offered_qos_profiles`` string (or v9 embedded list) into profile dicts."""
    if text is None or text == '':
        return []
    if isinstance(text, str):
        try:
            text = yamlio.load(text)
        except Exception as err:  # PyYAML raises many unrelated error types
            raise BagError(f'offered_qos_profiles is not YAML: {err}'.splitlines()[0]) from None
    if text is None:
        return []
    if not isinstance(text, list):
        raise BagError('offered_qos_profiles is not a YAML sequence')
    return [normalize_profile(p) for p in text]


def _effectively_same(profiles: list[dict[str, Any]]) -> bool:
    keys = ('reliability', 'durability', 'deadline', 'liveliness', 'liveliness_lease_duration')
    return all(all(p[k] == profiles[0][k] for k in keys) for p in profiles[1:])


def adapt_offer_to_recorded_offers(profiles: list[dict[str, Any]]) -> dict[str, Any]:
    """Return the profile to publish a replayed topic with (rosbag2 Rosbag2QoS rule)."""
    # History and lifespan are local to each publisher; the rest decides compatibility.
    if profiles and _effectively_same(profiles):
        return dict(profiles[0], history='keep_last', depth=DEFAULT_DEPTH)
    return make_profile()


def adapt_request_to_offers(profiles: list[dict[str, Any]]) -> dict[str, Any]:
    """Return the profile to subscribe with so every offer connects (rosbag2 rule)."""
    if not profiles:
        return make_profile()
    reliable = all(p['reliability'] == 'reliable' for p in profiles)
    latched = all(p['durability'] == 'transient_local' for p in profiles)
    return make_profile(
        reliability='reliable' if reliable else 'best_effort',
        durability='transient_local' if latched else 'volatile')


def _rclpy_duration(value: Mapping[str, int]):
    from rclpy.duration import Duration
    total = min(value['sec'] * NS + value['nsec'], INFINITE_NS)
    return Duration(nanoseconds=total)


def to_qos_profile(profile: Mapping[str, Any]):
    """Return an ``rclpy.qos.QoSProfile`` for a profile dict (imports rclpy)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile
    from rclpy.qos import ReliabilityPolicy
    p = normalize_profile(profile)

    def policy(enum, name):
        # rclpy refuses UNKNOWN (and knows no manual_by_node): let the RMW choose.
        member = enum.__members__.get(name.upper(), enum.SYSTEM_DEFAULT)
        return enum.SYSTEM_DEFAULT if member.name == 'UNKNOWN' else member

    return QoSProfile(
        history=policy(HistoryPolicy, p['history']),
        depth=max(p['depth'], 1) if p['history'] == 'keep_last' else p['depth'],
        reliability=policy(ReliabilityPolicy, p['reliability']),
        durability=policy(DurabilityPolicy, p['durability']),
        deadline=_rclpy_duration(p['deadline']),
        lifespan=_rclpy_duration(p['lifespan']),
        liveliness=policy(LivelinessPolicy, p['liveliness']),
        liveliness_lease_duration=_rclpy_duration(p['liveliness_lease_duration']),
        avoid_ros_namespace_conventions=p['avoid_ros_namespace_conventions'],
    )


def qos_profiles_from_yaml(text: str):
    """Return the ``offered_qos_profiles`` string as a list of rclpy QoSProfiles."""
    return [to_qos_profile(p) for p in from_yaml(text)]
