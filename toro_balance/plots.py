"""Figures in the style of the paper's plots (desired dashed, commanded and measured solid)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .analysis import RunResult, com_trajectory  # noqa: E402


def plot_result(result: RunResult, path: str) -> None:
    """CoM (desired dashed, measured red), and per end effector the normal force and
    CoP in its local frame (commanded blue, measured red), as in Figs. 8c-11c. A grasp
    (the box's welds) is bilateral: its measured force is drawn, but no measured CoP."""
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
    for i, name in enumerate(st.ee_names):
        Fm = W[:, 6 * i : 6 * i + 6]
        series = [("measured", "r-", tw, Fm)]
        if cmd is not None:
            series.insert(0, ("commanded", "b-", cmd[0], cmd[1][:, 6 * i : 6 * i + 6]))
        for label, style, t, F in series:
            fz = F[:, 2]
            safe = np.where(np.abs(fz) > 5.0, fz, np.nan)
            axes[0, 1 + i].plot(t, fz, style, label=label)
            if label == "measured" and i in grasped:
                continue
            axes[1, 1 + i].plot(t, -F[:, 4] / safe, style)
            axes[2, 1 + i].plot(t, F[:, 3] / safe, style)
        axes[0, 1 + i].set_title(name)
        axes[0, 1 + i].set_ylabel("f_z [N]")
        axes[1, 1 + i].set_ylabel("CoP x [m]")
        axes[2, 1 + i].set_ylabel("CoP y [m]")
    axes[0, 1].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(st.scenario.description if st.scenario else "")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
