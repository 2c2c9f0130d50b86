"""The sets of the proof of Theorem 1: G_R, B_r1, B_r2, B_delta and the point O4 (the paper's Fig. 1).

Verdes Kairuz, Orlov, Aguilar, "Convergence time estimate and tuning of
twisting algorithm", Section 3 (proof of Theorem 1), after Orlov et al. 2012:

* G_R = {x : V(x) <= R}, with V = mu2 |x1| + x2^2 / 2 (eqs. LyapTwisting,
  G1def); its boundary dG_R (eq. BG1def) is two parabolic arcs
  x1 = +-(R - x2^2/2)/mu2 meeting at (0, +-sqrt(2R));
* B_r1, the ball of radius r1 = sqrt(2R) (eq. r1f), which contains G_R;
* B_r2, the ball of radius r2 = rho R / mu2 (eq. r2f), contained in G_R;
* B_delta, the ball of radius delta (eq. Rbeta: delta > sqrt(2R)(beta+1)/(beta-1) > r1);
* O4 = (0, delta), where the vertical axis meets dB_delta. The convergence-time
  estimate T2 of eq. T2simplified is the settling time from O4, and it bounds
  the settling time from every point of dG_R (eq. comp). (0, -delta) is its
  mirror image under x -> -x, which leaves the closed loop unchanged.

Eqs. r1f and r2f are the simplified forms of eqs. r1 and r2; the
simplification needs mu2 > sqrt(R/2) and mu2 > rho sqrt(R/(2(1-rho))), both
parts of eq. C2. With gains that break eq. C2 the drawn balls are still those
of eqs. r1f and r2f, and the figure then shows where the inclusions fail.

Units: x1 in the units of the position (rad for the pendulum), x2 in those per
second (rad/s); R in those of V.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from analysis.tuning import _finite


@dataclass(frozen=True)
class ProofSets:
    """The sets of Fig. 1 for given R, rho, delta and mu2.

    Attributes
    ----------
    R : float
        Size of G_R = {V <= R} (eq. G1def).
    rho : float
        rho in (0, 1) (eq. Rbeta).
    delta : float
        Radius of B_delta (eq. Rbeta).
    mu2 : float
        The gain mu2 of eq. u2def, which shapes V.
    r1 : float
        sqrt(2R), radius of B_r1 (eq. r1f).
    r2 : float
        rho R / mu2, radius of B_r2 (eq. r2f).
    O4 : tuple of float
        (0, delta), where T2's estimate starts.
    """

    R: float
    rho: float
    delta: float
    mu2: float
    r1: float
    r2: float
    O4: tuple[float, float]

    def G_R_boundary(self, n: int = 801) -> np.ndarray:
        """Points of dG_R (eq. BG1def) as a closed counter-clockwise curve, shape (2n - 1, 2).

        The right arc x1 = (R - x2^2/2)/mu2 from x2 = -sqrt(2R) up to +sqrt(2R), then
        the left arc back down.
        """
        x2 = np.linspace(-self.r1, self.r1, n)
        x1 = (self.R - 0.5 * x2**2) / self.mu2
        x1[[0, -1]] = 0.0  # the corners (0, +-sqrt(2R)) exactly
        right = np.column_stack([x1, x2])
        left = np.column_stack([-x1[::-1], x2[::-1]])[1:]
        return np.vstack([right, left])

    @staticmethod
    def circle(r: float, n: int = 721) -> np.ndarray:
        """Points of the circle x1^2 + x2^2 = r^2 as a closed curve, shape (n, 2)."""
        a = np.linspace(0.0, 2.0 * math.pi, n)
        return np.column_stack([r * np.cos(a), r * np.sin(a)])

    def plot(self, axes=None):
        """Draw Fig. 1: the whole picture (equal axes) and a zoom on B_r2 inside G_R.

        Every drawn set has the matplotlib ``gid`` of its name ("G_R", "B_r1",
        "B_r2", "B_delta", "O4"), so that its drawn points can be read back.

        Parameters
        ----------
        axes : pair of matplotlib Axes, optional
            Where to draw; default: a new figure with two panels.

        Returns
        -------
        control.ControlPlot
            Its axes: [[whole picture, zoom near the origin]].
        """
        from analysis.plotting import control_plot
        return control_plot(self.draw(axes))

    def draw(self, axes=None, units=("rad", "rad/s")):
        """:meth:`plot` beneath its result: draws and returns the axes (whole picture, zoom).

        ``units``: of x1 and x2, on the axes (the twisting controller's errors: rad and rad/s).
        The labels name the sets in words, with no equation labels."""
        own = axes is None
        if own:
            import matplotlib.pyplot as plt
            fig, axes = plt.subplots(1, 2, figsize=(10.0, 5.6))
        ax, az = axes
        g = self.G_R_boundary()
        # the sets named in words, with their sizes (the paper's Fig. 1 and the equations of r1, r2)
        curves = [("G_R", g, dict(color="k", lw=1.2),
                   f"G_R, where V = mu2 |x1| + x2²/2 <= R = {self.R:g} (the region every start is in)"),
                  ("B_r1", self.circle(self.r1), dict(color="C0", lw=1.0),
                   f"B_r1, a disc around G_R: radius r1 = sqrt(2R) = {self.r1:.4g}"),
                  ("B_r2", self.circle(self.r2), dict(color="C2", lw=1.0),
                   f"B_r2, a disc inside G_R: radius r2 = rho R / mu2 = {self.r2:.4g}"),
                  ("B_delta", self.circle(self.delta), dict(color="C3", lw=1.0, ls="--"),
                   f"B_delta, radius delta = {self.delta:.4g}")]
        for a in (ax, az):
            for gid, pts, style, label in curves:
                a.plot(pts[:, 0], pts[:, 1], gid=gid, label=label if a is ax else None, **style)
            a.fill(g[:, 0], g[:, 1], color="0.85", zorder=0)
            a.plot([self.O4[0]], [self.O4[1]], "o", color="C3", ms=5, gid="O4",
                   label="O4 = (0, delta): its convergence time bounds T2 from the boundary of G_R"
                   if a is ax else None)
            a.axhline(0, color="0.5", lw=0.5)
            a.axvline(0, color="0.5", lw=0.5)
            a.set_aspect("equal")
            a.set_xlabel(f"x1, position error [{units[0]}]")
            a.set_ylabel(f"x2, velocity error [{units[1]}]")
        ax.annotate("O4", self.O4, xytext=(6, 4), textcoords="offset points")
        lim = 1.15 * max(self.delta, self.r1, self.R / self.mu2)
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_title("G_R, B_r1, B_r2 and B_delta", fontsize=9)
        z = 1.6 * max(self.R / self.mu2, self.r2)
        az.set_xlim(-z, z)
        az.set_ylim(-z, z)
        az.set_title("zoomed in near the origin: B_r2 lies inside G_R", fontsize=9)
        from matplotlib.ticker import MaxNLocator
        for a in (ax, az):
            a.xaxis.set_major_locator(MaxNLocator(5))
            a.yaxis.set_major_locator(MaxNLocator(5))
        fig = ax.figure
        fig.suptitle(f"Sets of the proof of Theorem 1: R = {self.R:g}, rho = {self.rho:g}, "
                     f"delta = {self.delta:g}, mu2 = {self.mu2:g}", fontsize=9)
        if own:  # the legend under both panels, clear of the sets
            fig.legend(*ax.get_legend_handles_labels(), loc="lower center", ncol=2, fontsize=8, frameon=False)
            fig.tight_layout(rect=(0, 0.14, 1, 1))
        else:
            ax.legend(fontsize=7, loc="lower left")
        return ax, az


def proof_sets(R: float, rho: float, delta: float, mu2: float) -> ProofSets:
    """The sets G_R, B_r1, B_r2, B_delta and the point O4 of the proof of Theorem 1.

    Parameters
    ----------
    R : float
        Size of G_R, > 0 (eq. Rbeta).
    rho : float
        In (0, 1) (eq. Rbeta).
    delta : float
        Radius of B_delta, > 0.
    mu2 : float
        The gain mu2, > 0.

    Returns
    -------
    ProofSets

    Raises
    ------
    ValueError
        Naming the parameter and the condition it broke.

    Examples
    --------
    >>> s = proof_sets(R=2, rho=0.5, delta=3.1, mu2=33.24)
    >>> s.r1, round(s.r2, 5), s.O4
    (2.0, 0.03008, (0.0, 3.1))
    """
    R, rho, delta, mu2 = (_finite(n, v) for n, v in (("R", R), ("rho", rho), ("delta", delta), ("mu2", mu2)))
    if R <= 0:
        raise ValueError(f"R must be > 0 (eq. Rbeta), got {R!r}")
    if not 0 < rho < 1:
        raise ValueError(f"rho must lie in (0, 1) (eq. Rbeta), got {rho!r}")
    if delta <= 0:
        raise ValueError(f"delta must be > 0, got {delta!r}")
    if mu2 <= 0:
        raise ValueError(f"mu2 must be > 0, got {mu2!r}")
    return ProofSets(R, rho, delta, mu2, r1=math.sqrt(2.0 * R), r2=rho * R / mu2, O4=(0.0, delta))
