"""Human-readable renderings of check and plan reports (the JSON form is the dict itself)."""

import json
import math
from typing import Any, Optional

from .core.plain import plain_data


# Beyond this magnitude a fixed-point rendering would print dozens of digits: general form.
FIXED_LIMIT = 1e9


def fmt(value: Optional[float], unit: str = '', digits: int = 4) -> str:
    """Format a number with its unit, or 'undefined'; at most 17 significant digits."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return 'undefined'
    suffix = f' {unit}' if unit else ''
    if isinstance(value, float) and math.isinf(value):
        return ('inf' if value > 0 else '-inf') + suffix
    if abs(value) >= FIXED_LIMIT:
        return f'{value:.{min(digits + 1, 17)}g}{suffix}'
    return f'{value:.{digits}f}{suffix}'


def check_text(report: dict) -> str:
    """Readable report of a periodic check."""
    lines = [('FEASIBLE' if report['feasible'] else 'INFEASIBLE')
             + (f' at omega = {fmt(report["omega"], "rad/s")}' if report.get('omega') else '')]
    lines.append(f'  natural frequency omega_n: {fmt(report["omega_n"], "rad/s")}')
    lines.append(f'  admissible range (eq. 27): [{fmt(report["omega_min"])}, '
                 f'{fmt(report["omega_max"])}] rad/s')
    for cable in report.get('cables', []):
        lines.append(f'    cable {cable["cable"]}: [{fmt(cable["omega_min"])}, '
                     f'{fmt(cable["omega_max"])}] rad/s'
                     + (' (degenerate, eq. 28)' if cable['degenerate'] else ''))
    if 'limited' in report:
        lim = report['limited']
        lines.append(f'  range meeting the robot limits: [{fmt(lim["omega_min"])}, '
                     f'{fmt(lim["omega_max"])}] rad/s')
    lines.append(f'  below the anchor plane: {report["below_plane"]} '
                 f'(clearance {fmt(report["plane_clearance"], "m")})')
    lines.append(f'  centre in the static workspace: {report["in_static_workspace"]}')
    for key, label in (('min_tension', 'minimum'), ('max_tension', 'maximum')):
        if key in report:
            item = report[key]
            lines.append(f'  {label} tension over the period: {fmt(item["value"], "N")} '
                         f'(cable {item["cable"]}, psi = {item["psi"]:.3f} rad)')
    for reason in report['reasons']:
        lines.append(f'  reason: {reason["message"]}')
    return '\n'.join(lines)


def yaml_mapping(text: str) -> Optional[dict]:
    """Return the mapping a YAML text holds (the generator's ``~/status``), or None if none."""
    import yaml
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError:
        return None
    return data if isinstance(data, dict) else None


def to_json(report: Any) -> str:
    """JSON with inf as "inf" (-inf as "-inf"), NaN as null, every number <= 17 digits."""
    return json.dumps(plain_data(report, 'text'), indent=2)
