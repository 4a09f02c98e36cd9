"""The paper's Section 5 reproduced: Figs. 6-9 and the analysis behind them.

It also finds what the text does not say.

:func:`reproduce` runs the shipped ``paper-*`` scenarios, plus the same
disturbed runs with the torque-level integral, and checks the paper's claims
with numbers; :meth:`PaperReproduction.write` writes the figures, the CSVs
and one Markdown report.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .._io import atomic_write_text
from ..analysis import ErrorDynamics, delta_along
from ..plots import plot_error_norms, plot_inputs, shared_limits
from ..results import DEFAULT_BAND, DEFAULT_HOLD, SimulationResult, metrics_table, rejection_text
from ..scenarios import Scenario, load_scenario

if TYPE_CHECKING:  # pragma: no cover
    from .._typing import FloatArray

PAPER_SCENARIOS = ("paper-fig6", "paper-fig7", "paper-fig8", "paper-pd-disturbed")
TORQUE_INTEGRAL = "computed-torque-torque-integral"


@dataclass
class Claim:
    """One claim of the paper (or finding of ours), and whether the run bears it out.

    Attributes:
        text: The claim.
        evidence: The numbers that bear it out, or not.
        holds: Whether they do.
    """

    text: str
    evidence: str
    holds: bool


@dataclass
class PaperReproduction:
    """The runs, their analysis, and the claims checked.

    Attributes:
        scenarios: The scenarios run, by name.
        results: Their runs, by the same names.
        claims: The claims checked, in the report's order.
    """

    scenarios: dict[str, Scenario]
    results: dict[str, SimulationResult]
    claims: list[Claim] = field(default_factory=list)

    def analysis_table(self) -> str:
        """Markdown table of each scenario's error dynamics (eq. 11-12)."""
        rows = ["| scenario | k_p | k_d | k_i | poles of s³+k_d s²+k_p s+k_i [1/s] | Routh-Hurwitz | "
                "slowest decay e^(-r t), r [1/s] | final value per unit delta |", "|" + "---|" * 8]
        for name, sc in self.scenarios.items():
            g = sc.build().controller.gains
            ed = ErrorDynamics(float(g.kp[0]), float(g.kd[0]), float(g.ki[0]))
            poles = ", ".join(_complex(p) for p in ed.poles())
            rows.append(f"| {name} | {ed.kp:g} | {ed.kd:g} | {ed.ki:g} | {poles} | "
                        f"{'stable' if ed.routh_hurwitz() else 'UNSTABLE'} | {ed.decay_rate():.3f} | "
                        f"{ed.final_value(1.0):.4g} |")
        return "\n".join(rows)

    def report(self) -> str:
        """The whole Markdown report."""
        claims = "\n".join(f"- [{'x' if c.holds else ' '}] {c.text} — {c.evidence}" for c in self.claims)
        return f"""# The paper's Section 5, reproduced by lapgrasp

Plant: the unit two-link arm (`urdf/section5_two_link.urdf.xacro`): the paper
gives no plant parameters, and its numbers (d = [1, 0.5] N m, gains of order
1) belong to a joint-space inertia of order 1 kg m². Gains are as printed in
each figure (the paper swaps K_p and K_d between Fig. 6 and Fig. 7). Every
run starts at rest at q = 0, on the reference q_d = 0.5 [sin t, cos t].

## Metrics

{metrics_table(self.results, DEFAULT_BAND, DEFAULT_HOLD)}

"Max error after settling" is the largest error over the last quarter of the
run, the window a finite rejection time must stay within the band through;
"feedback energy" is the integral of |u - u_ff|², u_ff the torque that tracks
the reference exactly without disturbance.

## Error dynamics (eq. 11-12)

{self.analysis_table()}

## Claims

{claims}
"""

    def write(self, out_dir: str | Path, format: str = "csv", *,  # noqa: A002 - the option
              full_rate: bool = False) -> list[Path]:
        """Write the figures (PNG), a run file per run (CSV with its JSON, or Parquet) and ``metrics.md``.

        Args:
            out_dir: The folder written into (made if missing).
            format: The run files' format, ``"csv"`` or ``"parquet"`` (see
                :meth:`~lapgrasp.results.SimulationResult.save`).
            full_rate: A row per step in the run files (default: the record rate of
                :meth:`~lapgrasp.results.SimulationResult.record_every`).

        Returns:
            The paths written.
        """
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        written = []
        figure_names = {"paper-fig6": "fig6", "paper-fig7": "fig7", "paper-fig8": "fig8",
                        "paper-pd-disturbed": "pd-disturbed"}
        # Figs. 7 and 8 set side by side: their error and torque axes share one scale
        compared = ("paper-fig7", "paper-fig8")
        shared = shared_limits([self.results[k] for k in compared])
        for name, res in self.results.items():
            together = name in compared
            other = "Fig. 8" if name == "paper-fig7" else "Fig. 7"
            written += res.save(out, figure_names.get(name, name), format=format, shared=shared if together else None,
                                note=f"error and torque axes shared with {other}" if together else "",
                                record_dt=res.dt if full_rate else None)
        law = self.scenarios["paper-fig8"].build().controller.name  # the law's own name: Figs. 7-9 share it
        fig9 = plot_inputs({"(a) high gain, Fig. 8": self.results["paper-fig8"],
                            "(b) low gain, Fig. 7": self.results["paper-fig7"]},
                           f"Fig. 9: control inputs, {law}")
        fig9.savefig(out / "fig9.png", dpi=110)
        written.append(out / "fig9.png")
        laws = dict.fromkeys(sc.build().controller.name for k, sc in self.scenarios.items() if k != "paper-fig6")
        residual = plot_error_norms(
            {k: v for k, v in self.results.items() if k != "paper-fig6"},
            f"{' vs '.join(laws)}, under d = [1, 0.5] N m", band=DEFAULT_BAND)
        residual.savefig(out / "residual.png", dpi=110)
        written.append(out / "residual.png")
        atomic_write_text(out / "metrics.md", self.report())
        written.append(out / "metrics.md")
        return written


def _complex(p: complex) -> str:
    return f"{p.real:.3f}" if abs(p.imag) < 1e-12 else f"{p.real:.3f}{p.imag:+.3f}j"


def predicted_error(sc: Scenario, res: SimulationResult) -> FloatArray:
    """The error the linear error dynamics predict along a run, ``(T, n)`` [rad].

    It is exact when the controller's model is the plant's.

    Args:
        sc: The scenario run (its gains and robot).
        res: Its run (the joint trajectory, the disturbance and the initial error).
    """
    gains = sc.build().controller.gains
    delta = delta_along(sc.build().robot, res.q, res.disturbance)
    return np.stack([
        ErrorDynamics(float(gains.kp[j]), float(gains.kd[j]), float(gains.ki[j])).forced_response(
            res.t, delta[:, j], res.error[0, j], res.v_ref[0, j] - res.v[0, j])
        for j in range(delta.shape[1])], axis=1)


def reproduce() -> PaperReproduction:
    """Run Section 5 and check its claims."""
    scenarios = {name: load_scenario(name) for name in PAPER_SCENARIOS}
    for name, figure in (("paper-fig7", "Fig. 7"), ("paper-fig8", "Fig. 8")):
        # its figure's title names its own law (the controller's line, lapgrasp.plots.result_title), and its
        # description does not borrow the paper's "integral action (eq. 7-8)" from the figure it varies
        scenarios[f"{name}-torque-integral"] = scenarios[name].with_changes(
            controller={"type": TORQUE_INTEGRAL},
            top={"name": f"{name}-torque-integral",
                 "description": f"{figure}'s gains and constant tremor, the integral at torque level instead of "
                                "eq. 7-8"})
    results = {name: sc.run() for name, sc in scenarios.items()}
    rep = PaperReproduction(scenarios, results)
    r = results
    claims = rep.claims

    e6 = r["paper-fig6"].error_after(15.0)
    claims.append(Claim("Fig. 6: computed torque tracks the reference without disturbance",
                        f"max |e| over t >= 15 s = {e6:.2e} rad", e6 < 1e-6))

    pd, pd_sc = r["paper-pd-disturbed"], scenarios["paper-pd-disturbed"]
    tail = pd.t >= 0.75 * pd.duration
    quasi = -delta_along(pd_sc.build().robot, pd.q, pd.disturbance)[tail] / pd_sc.build().controller.gains.kp
    exact = predicted_error(pd_sc, pd)
    dev_quasi = float(np.max(np.abs(pd.error[tail] - quasi)) / np.max(np.abs(quasi)))
    dev_exact = float(np.max(np.abs(pd.error - exact)))
    claims.append(Claim(
        "Without integral action a constant d leaves a steady error close to -M(q)^-1 d / k_p",
        f"max |e| over the last quarter = {pd.error_after(0.75 * pd.duration):.3f} rad, within "
        f"{100 * dev_quasi:.0f} % of the quasi-static -M(q)^-1 d / k_p (M varies along q_d at 1 rad/s); "
        f"the error dynamics e'' + k_d e' + k_p e = -M(q(t))^-1 d predict it to {dev_exact:.1e} rad",
        dev_quasi < 0.25 and dev_exact < 1e-5))

    res7, res8 = r["paper-fig7"].error_after(22.5), r["paper-fig8"].error_after(22.5)
    t7, t8 = r["paper-fig7-torque-integral"].error_after(22.5), r["paper-fig8-torque-integral"].error_after(22.5)
    claims.append(Claim(
        "Integral action rejects the constant tremor (eq. 12: e(inf) = 0)",
        f"holds with the integral in torque space: max |e| over t >= 22.5 s = {t7:.2e} (Fig. 7 gains), "
        f"{t8:.2e} rad (Fig. 8 gains), still decaying as e^(-0.29 t). With the paper's integral in "
        f"acceleration space, delta = M(q)^-1 d varies along q_d and a periodic residual remains: "
        f"{res7:.3g} rad (Fig. 7), {res8:.3g} rad (Fig. 8)",
        t7 < res7 and t8 < res8 and t8 < 2e-3))

    band, hold = DEFAULT_BAND, DEFAULT_HOLD  # settled: within the band to the end, through the last quarter
    rt7, rt8 = r["paper-fig7"].rejection_time(band, hold), r["paper-fig8"].rejection_time(band, hold)
    tt7 = r["paper-fig7-torque-integral"].rejection_time(band, hold)
    tt8 = r["paper-fig8-torque-integral"].rejection_time(band, hold)
    claims.append(Claim(
        "Fig. 8's high gains reject the disturbance faster than Fig. 7's: with the paper's law only Fig. 8's "
        f"error settles within {band:g} rad",
        f"with the paper's integral Fig. 7 is {rejection_text(rt7)} (its periodic residual, {res7:.3g} rad, "
        f"never stays within the band); Fig. 8 settles from {rt8:.1f} s (residual {res8:.2g} rad, "
        f"{res7 / res8:.1f}x smaller). With the torque-level integral both settle: from {tt7:.1f} s (Fig. 7 "
        f"gains) and {tt8:.1f} s (Fig. 8 gains). Settled: within {band:g} rad from then to the end of the "
        f"{r['paper-fig8'].duration:g} s run, through at least its last {100 * hold:g} %",
        rt7 == math.inf and res7 > band and math.isfinite(rt8) and res8 < band and tt8 < tt7 < math.inf))

    f7, f8 = r["paper-fig7"], r["paper-fig8"]
    claims.append(Claim(
        "Fig. 9: high gains cost more control effort (the paper's 'non-optimality')",
        f"peak torque {f8.peak_torque():.1f} vs {f7.peak_torque():.1f} N m "
        f"(x{f8.peak_torque() / f7.peak_torque():.2f}); "
        f"feedback energy {f8.feedback_energy():.1f} vs {f7.feedback_energy():.1f} N²m²s "
        f"(x{f8.feedback_energy() / f7.feedback_energy():.2f}); total energy "
        f"x{f8.control_energy() / f7.control_energy():.3f}, dominated by gravity compensation",
        f8.peak_torque() > f7.peak_torque() and f8.feedback_energy() > f7.feedback_energy()))

    ed7 = ErrorDynamics(2.4, 4.2, 1.0)
    ed8 = ErrorDynamics(12.0, 21.0, 5.0)
    claims.append(Claim(
        "Not in the text: Figs. 7 and 8 share nearly the same dominant poles",
        f"{_complex(ed7.poles()[0])} vs {_complex(ed8.poles()[0])} 1/s; both residuals decay as about "
        f"e^(-{ed7.decay_rate():.2f} t); Fig. 8 looks faster because its larger k_p shrinks the transient. "
        "Gains placing a triple pole at -p (k_d = 3p, k_p = 3p², k_i = p³) decay as e^(-p t)",
        abs(ed7.decay_rate() - ed8.decay_rate()) < 0.01))
    return rep
