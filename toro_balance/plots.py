"""Figures in the style of the paper's plots (desired dashed, commanded and measured solid)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .analysis import RunResult, com_trajectory, contact_transitions  # noqa: E402

# The measured wrench is averaged over this window before its CoP is taken: a point
# contact that jumps between a pad's corners (a hand on the bar) has a CoP only on
# average; the feet's, already smooth, do not change at the paper's time scale.
MEASURED_COP_WINDOW = 0.1  # [s]


def _moving_mean(t: np.ndarray, x: np.ndarray, window: float) -> np.ndarray:
    """Centred moving mean of the rows of ``x`` over ``window`` seconds (uniform ``t``)."""
    if len(t) < 2:
        return x
    k = max(1, int(round(window / float(t[1] - t[0]))))
    kernel = np.ones(k) / k
    return np.column_stack([np.convolve(c, kernel, mode="same") for c in x.T])


def plot_result(result: RunResult, path: str) -> None:
    """CoM (desired dashed, measured red), and per end effector the normal force and
    CoP in its local frame (measured red, commanded blue drawn over it), as in Figs.
    8c-11c. A CoP is drawn only while its contact carries at least half its f_min (below
    it the CoP is ill-conditioned, the paper's remark in 5.4); the measured one from the
    wrench averaged over ``MEASURED_COP_WINDOW``. A grasp (the box's welds) is bilateral:
    its measured force is drawn, but no measured CoP. Contact changes are marked: a
    release's blend shaded, a touch-down's start dotted and its contact solid green, with
    its landing error, load rise and overshoot."""
    st = result.station
    ts, com, des = com_trajectory(result)
    n_ee = len(st.ee_names)
    fig, axes = plt.subplots(3, 1 + n_ee, figsize=(3.2 * (1 + n_ee), 7), sharex=True, squeeze=False)
    for k, label in enumerate("xyz"):
        ax = axes[k, 0]
        ax.plot(ts, des[:, k], "k--", label="desired")
        ax.plot(ts, com[:, k], "r-", label="measured")
        ax.set_ylabel(f"CoM {label} [m]")
    axes[0, 0].legend(fontsize=7)
    tw, W = result.logs["contact_wrenches"]
    cmd = result.logs.get("wrench_command")
    grasped = set(st.monitor.grasped)
    f_min = {e.name: e.f_min for e in st.scenario.controller.balancer.end_effectors}
    for i, name in enumerate(st.ee_names):
        Fm = np.array(W[:, 6 * i : 6 * i + 6])
        series = [("measured", "r-", 1.6, tw, _moving_mean(tw, Fm, MEASURED_COP_WINDOW), Fm)]
        if cmd is not None:
            Fc = np.array(cmd[1][:, 6 * i : 6 * i + 6])
            series.append(("commanded", "b-", 1.0, cmd[0], Fc, Fc))
        load = 0.5 * f_min.get(name, 10.0)
        for label, style, lw, t, F_cop, F in series:
            axes[0, 1 + i].plot(t, F[:, 2], style, lw=lw, label=label)
            if label == "measured" and i in grasped:
                continue
            fz = F_cop[:, 2]
            safe = np.where(fz >= load, fz, np.nan)
            axes[1, 1 + i].plot(t, -F_cop[:, 4] / safe, style, lw=lw)
            axes[2, 1 + i].plot(t, F_cop[:, 3] / safe, style, lw=lw)
        axes[0, 1 + i].set_title(name)
        axes[0, 1 + i].set_ylabel("f_z [N]")
        axes[1, 1 + i].set_ylabel("CoP x [m]")
        axes[2, 1 + i].set_ylabel("CoP y [m]")
    # Contact changes: a release's blend shaded grey; a touch-down's approach start
    # (dotted) and contact (green), with where it landed and how its load rose.
    # A contact declared lost (magenta) and re-acquired (cyan).
    for e in contact_transitions(result):
        if e["end_effector"] not in st.ee_names:
            continue
        col = 1 + st.ee_names.index(e["end_effector"])
        for ax in axes[:, col]:
            if e["kind"] in ("loss", "reacquisition"):
                ax.axvline(e["time_s"], color="m" if e["kind"] == "loss" else "c", lw=1.0)
            elif e["kind"] == "release":
                ax.axvspan(e["start_s"], e["end_s"], color="0.85", zorder=0)
            else:
                ax.axvline(e["start_s"], color="g", ls=":", lw=1.0)
                if e["contact_s"] is not None:
                    ax.axvline(e["contact_s"], color="g", lw=1.0)
        if e["kind"] == "touchdown" and e["contact_s"] is not None:
            text = (
                f"touch-down {e['contact_s']:.2f} s, landed {e['landed_error_m'] * 1e3:.1f} mm off"
            )
            if e.get("force_rise_s") is not None:
                text += f"\nload rise {e['force_rise_s']:.2f} s, overshoot {e['force_overshoot'] * 100:.0f} %"
            axes[0, col].text(
                0.02, 0.97, text, transform=axes[0, col].transAxes, fontsize=6, va="top"
            )
    axes[0, 1].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(st.scenario.description if st.scenario else "")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
