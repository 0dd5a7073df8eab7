"""``frequency_change_<n>.png``: the (psi_ddot, psi_dot^2) plane of one change (Fig. 4)."""

from typing import Any

import numpy as np

from .canvas import CABLE_COLORS, figure, with_legend_row
from .runs import Run, segment_from_dict
from ..core import coefficients as co
from ..core.bounds import omega_regions
from ..core.laws import get_frequency_law


def frequency_change_figure(run: Run, data: dict, number: int) -> Any:
    """Draw the (psi_ddot, psi_dot^2) plane of one frequency change (Fig. 4)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Rectangle

    seg = segment_from_dict(data)
    scale = seg.scale0
    ev = co.EllipseVectors(tuple(seg.center0.tolist()), tuple((scale * seg.p_dc).tolist()),
                           tuple((scale * seg.p_ds).tolist()))
    regions = omega_regions(run.robot, ev)
    big_t, w_i, w_f = seg.duration, seg.omega0, seg.omega1
    law = get_frequency_law(seg.frequency_law)
    delta = w_f - w_i
    peak = abs(delta) * law.v_e / big_t
    xi = np.linspace(0.0, 1.0, 801)
    kin = seg.local(xi * big_t)
    gamma_x = delta * np.asarray(law.v(xi)) / big_t
    gamma_w = kin.psi_dot ** 2
    w_lo, w_hi = sorted((w_i * w_i, w_f * w_f))

    fig = figure(9.0, 8.6)
    (ax,), holder = with_legend_row(fig, [1.0], 0.16)
    handles = []
    corners = [(sx * peak, w) for sx in (-1.0, 1.0) for w in (w_lo, w_hi)]
    inside = True
    limits = []
    for i, region in enumerate(regions):
        color = CABLE_COLORS[i]
        if not region.bounded:
            handles.append(Line2D([], [], color=color, label=f'$\\Omega_{i + 1}$: not an '
                                  'ellipse (centre outside the static workspace?)'))
            inside = False
            continue
        x, w = region.outline()
        ax.fill(x, w, color=color, alpha=0.10, lw=0)
        ax.plot(x, w, color=color, lw=1.5)
        inside &= all(region.value(cx, cw) <= 0.0 for cx, cw in corners)
        x_i, x_f = float(region.half_width(w_i * w_i)), float(region.half_width(w_f * w_f))
        limits += [x_i, x_f]
        ax.plot([x_i, -x_i], [w_i * w_i] * 2, 's', color=color, mec='k', ms=6)
        ax.plot([x_f, -x_f], [w_f * w_f] * 2, 'o', color=color, mec='k', ms=6)
        handles.append(Line2D([], [], color=color, lw=1.5,
                              label=f'$\\Omega_{i + 1}$ (cable {i + 1})'))
    ax.add_patch(Rectangle((-peak, w_lo), 2.0 * peak, w_hi - w_lo, facecolor='0.55',
                           edgecolor='0.25', alpha=0.45, zorder=3))
    handles.append(Rectangle((0, 0), 1, 1, facecolor='0.55', edgecolor='0.25', alpha=0.45,
                             label=f'$R_\\psi$: $|\\ddot\\psi| \\leq$ {peak:.3g} rad/s$^2$ '
                                   f'(the peak for T = {big_t:.3g} s)'))
    ax.plot(gamma_x, gamma_w, color='k', lw=2.0, zorder=4)
    handles.append(Line2D([], [], color='k', lw=2.0, label=r'$\Gamma_\psi$: $(\ddot\psi(t), '
                          r'\dot\psi(t)^2)$ of the ' + f'{seg.frequency_law} law'))
    handles.append(Line2D([], [], ls='', marker='s', color='0.6', mec='k',
                          label=r'$\partial\Omega_i$ at $w = \omega_I^2$'))
    handles.append(Line2D([], [], ls='', marker='o', color='0.6', mec='k',
                          label=r'$\partial\Omega_i$ at $w = \omega_F^2$'))
    if limits:
        paper_max = min(limits)
        for sx in (-1.0, 1.0):
            ax.axvline(sx * paper_max, color='crimson', ls='--', lw=1.0)
        label = r'$\ddot\psi_{max}$ (eq. 31, $\tau_i > 0$) = ' + f'{paper_max:.3g} rad/s$^2$'
        preload = data.get('psi_ddot_max')
        if run.tension_min and isinstance(preload, (int, float)):
            label += f'\n(with the {run.tension_min:g} N preload: {preload:.3g} rad/s$^2$)'
        handles.append(Line2D([], [], color='crimson', ls='--', lw=1.0, label=label))
    for w, name, value in ((w_i * w_i, r'$\omega_I$', w_i), (w_f * w_f, r'$\omega_F$', w_f)):
        ax.axhline(w, color='0.4', lw=0.6, ls=':')
        ax.annotate(f'{name} = {value:.3g} rad/s', (0.5, w), xycoords=('axes fraction', 'data'),
                    xytext=(6, 3), textcoords='offset points', ha='left', fontsize=8,
                    color='0.2', zorder=6)
    ax.axvline(0.0, color='0.6', lw=0.6)
    x0, x1 = ax.get_xlim()
    ax.set_xlim(x0 - 0.04 * (x1 - x0), x1 + 0.04 * (x1 - x0))
    ax.set_xlabel(r'$\ddot\psi$ [rad/s$^2$]')
    ax.set_ylabel(r'$w = \dot\psi^2$ [rad$^2$/s$^2$]')
    mode = data.get('mode')
    how = {'exact': 'the shortest that keeps the tension margin over its tolerance window '
                    '(dense tension solve)',
           'bound': "the paper's bound", 'given': 'given by the request'}.get(mode, str(mode))
    verdict = 'inside' if inside else 'NOT inside'
    ax.set_title(f'Frequency change {number}: ' + r'$\omega$' + f' {w_i:.4g} \u2192 {w_f:.4g} '
                 f'rad/s in T = {big_t:.3g} s, starting at t = {seg.t_start:.3g} s\n'
                 r'$R_\psi$ is ' + verdict + r' $\Omega_1 \cap \Omega_2 \cap \Omega_3$ (the '
                 "paper's sufficient test for positive tensions)\n"
                 f'T is {how}', fontsize=10)
    holder.legend(handles=handles, loc='center', fontsize=8, ncol=2)
    ax.grid(alpha=0.3)
    _maybe_zoom(ax, fig, peak, w_lo, w_hi, gamma_x, gamma_w)
    return fig


def _maybe_zoom(ax: Any, fig: Any, peak: float, w_lo: float, w_hi: float,
                gamma_x: np.ndarray, gamma_w: np.ndarray) -> None:
    """Add an inset around R_psi when it is too small to read in the full plane."""
    from matplotlib.patches import Rectangle

    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    if 2.0 * peak > 0.08 * (x1 - x0) and w_hi - w_lo > 0.08 * (y1 - y0):
        return
    inset = ax.inset_axes([0.64, 0.62, 0.34, 0.34])
    inset.add_patch(Rectangle((-peak, w_lo), 2.0 * peak, w_hi - w_lo, facecolor='0.55',
                              edgecolor='0.25', alpha=0.45))
    inset.plot(gamma_x, gamma_w, color='k', lw=1.5)
    dx = max(peak, 1e-9) * 0.3
    dy = max(w_hi - w_lo, 1e-9) * 0.3
    inset.set_xlim(-peak - dx, peak + dx)
    inset.set_ylim(w_lo - dy, w_hi + dy)
    inset.tick_params(labelsize=7)
    inset.set_title(r'$R_\psi$ and $\Gamma_\psi$, zoomed', fontsize=8)
    ax.indicate_inset_zoom(inset, edgecolor='0.3')
