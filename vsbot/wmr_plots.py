"""PNG figures of a wmr run in the layout of paper 1's Figs. 4-8 (matplotlib, no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from vsbot import wmr_records
from vsbot.wmr_records import TELEMETRY_COLUMNS, column


def plot_trajectory(telemetry, path: Path, title: str) -> None:
    """Fig. 4: the desired posture and velocity trajectories."""
    t = column(telemetry, TELEMETRY_COLUMNS, "t_s")
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    axes[0].plot(column(telemetry, TELEMETRY_COLUMNS, "x_r_m"), column(telemetry, TELEMETRY_COLUMNS, "y_r_m"))
    axes[0].set(xlabel="x_r [m]", ylabel="y_r [m]", title="path", aspect="equal")
    axes[1].plot(t, column(telemetry, TELEMETRY_COLUMNS, "x_r_m"), label="x_r [m]")
    axes[1].plot(t, column(telemetry, TELEMETRY_COLUMNS, "y_r_m"), "--", label="y_r [m]")
    axes[1].plot(t, column(telemetry, TELEMETRY_COLUMNS, "theta_r_rad"), ":", label="theta_r [rad]")
    axes[1].set(xlabel="t [s]", title="posture")
    axes[1].legend()
    axes[2].plot(t, column(telemetry, TELEMETRY_COLUMNS, "v_r_mps"), label="v_r [m/s]")
    axes[2].plot(t, column(telemetry, TELEMETRY_COLUMNS, "w_r_radps"), "--", label="w_r [rad/s]")
    axes[2].set(xlabel="t [s]", title="velocity")
    axes[2].legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_case(truth, telemetry, path: Path, title: str) -> None:
    """Figs. 5-8 for one case: x_ec and y_ec, theta_ec, v_e, w_e (true errors), and both wheel torques."""
    e = wmr_records.true_errors(truth, telemetry)
    t = e["t_s"]
    fig, axes = plt.subplots(2, 3, figsize=(14, 6.5))
    ax = axes[0, 0]
    ax.plot(t, e["x_ec_m"], label="x_ec")
    ax.plot(t, e["y_ec_m"], "--", label="y_ec")
    ax.set(title="(a) posture error [m]", xlabel="t [s]")
    ax.legend()
    axes[0, 1].plot(t, e["theta_ec_rad"])
    axes[0, 1].set(title="(b) theta_ec [rad]", xlabel="t [s]")
    axes[0, 2].plot(t, e["v_e_mps"])
    axes[0, 2].set(title="(c) v_e [m/s]", xlabel="t [s]")
    axes[1, 0].plot(t, e["w_e_radps"])
    axes[1, 0].set(title="(d) w_e [rad/s]", xlabel="t [s]")
    axes[1, 1].plot(t, e["tau_r_nm"], lw=0.6, label="right")
    axes[1, 1].plot(t, e["tau_l_nm"], lw=0.6, label="left")
    axes[1, 1].set(title="wheel torques [N m] (Fig. 6)", xlabel="t [s]")
    axes[1, 1].legend()
    axes[1, 2].plot(
        column(telemetry, TELEMETRY_COLUMNS, "x_r_m"), column(telemetry, TELEMETRY_COLUMNS, "y_r_m"), label="reference"
    )
    axes[1, 2].plot(
        column(truth, wmr_records.TRUTH_COLUMNS, "x_m"),
        column(truth, wmr_records.TRUTH_COLUMNS, "y_m"),
        "--",
        label="robot",
    )
    axes[1, 2].set(title="path [m]", aspect="equal")
    axes[1, 2].legend()
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
