# %% [markdown]
# # scanservo: the closed loop of the thesis, chapter 5
#
# Runs the thesis's scenario without pose estimation (§5.2) and with it (§5.3), and plots
# what Fig. 5.3-5.5 show: the model error, the pose-estimation, control and total error,
# the path speed and the joint torques; then Table 5.2 (§5.6) as latency and error against
# the scanner's beam count. Every number comes from the Rust simulation through the
# `scanservo` package; the figures go to `$SCANSERVO_FIGURES` (default the repository's
# `out/notebook`).
#
# This file is the plain-Python twin of `closed_loop.ipynb` (same cells); the test suite
# runs the notebook headless from its folder, so the example cannot rot.

# %%
import os
import pathlib

import matplotlib.pyplot as plt  # headless it falls back to Agg (or set MPLBACKEND=Agg)
import numpy as np

import scanservo

# The repository's out/notebook, from this file or from the notebook's folder (Jupyter's
# working directory, py/examples).
HERE = pathlib.Path(__file__).resolve().parent if "__file__" in globals() else pathlib.Path.cwd()
figures = pathlib.Path(os.environ.get("SCANSERVO_FIGURES", HERE.parents[1] / "out/notebook"))
figures.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## Runs with and without pose estimation
# The same seed gives the same numbers as `cargo run --release -- run --preset ...`.

# %%
without = scanservo.simulate(preset="no-estimation")
with_est = scanservo.simulate(preset="estimation")
for name, r in [("no-estimation", without), ("estimation", with_est)]:
    s = r.summary
    print(f"{name:14s} model {s['max_model_error_mm']:6.2f} mm  total {s['max_total_error_mm']:6.3f} mm / "
          f"{s['max_total_error_deg']:5.2f} deg  control {s['max_control_error_mm']:.4f} mm  "
          f"({s['realtime_factor']:.0f}x real time)")

# %% [markdown]
# ## Fig. 5.3: the model error, and what it does to the path without the scanner

# %%
fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
for ax, unit in zip(axes, ["mm", "deg"]):
    ax.plot(without.time, getattr(without, f"model_error_{unit}"), label="model error (K~ vs K)")
    ax.plot(without.time, getattr(without, f"total_error_{unit}"), "--", label="total error (K~ vs T)")
    ax.set_ylabel(unit)
    ax.grid(alpha=0.3)
axes[0].legend()
axes[0].set_title("without pose estimation (§5.2)")
axes[-1].set_xlabel("t (s)")
fig.tight_layout()
fig.savefig(figures / "fig5_3_model_error.png", dpi=110)

# %% [markdown]
# ## Fig. 5.4 / 5.5: pose-estimation, control and total error with the scanner

# %%
fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
rows = [("pose_estimation_error", "pose estimation (K~ vs K^)"), ("control_error", "control (K^ vs T)"), ("total_error", "total (K~ vs T)")]
for i, (key, title) in enumerate(rows):
    for j, unit in enumerate(["mm", "deg"]):
        ax = axes[i, j]
        ax.plot(with_est.time, getattr(with_est, f"{key}_{unit}"), lw=0.8, color=f"C{i}")
        ax.set_title(f"{title}, {unit}", fontsize=10)
        ax.set_ylim(0, np.nanmax(getattr(with_est, f"{key}_{unit}")[with_est.time >= 1.0]) * 1.1)
        ax.grid(alpha=0.3)
for ax in axes[-1]:
    ax.set_xlabel("t (s)")
fig.suptitle("with pose estimation (§5.3)")
fig.tight_layout()
fig.savefig(figures / "fig5_4_errors.png", dpi=110)

# %% [markdown]
# ## Path speed on the real workpiece and joint torques

# %%
fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
ax1.plot(with_est.time, with_est.path_speed_mm_s, lw=0.8, label="on the real workpiece")
ax1.plot(with_est.time, with_est.desired_speed_mm_s, "--", label="desired")
ax1.set_ylabel("path speed (mm/s)")
ax1.set_ylim(0, 1.5 * with_est.desired_speed_mm_s.max())
ax1.legend()
ax1.grid(alpha=0.3)
for k in range(with_est.torques.shape[1]):
    ax2.plot(with_est.time, with_est.torques[:, k], lw=0.8, label=f"joint {k + 1}")
ax2.set_ylabel("torque (N m)")
ax2.set_xlabel("t (s)")
ax2.legend(ncol=4, fontsize=8)
ax2.grid(alpha=0.3)
fig.tight_layout()
fig.savefig(figures / "fig5_speed_torques.png", dpi=110)

# %% [markdown]
# ## Table 5.2: latency and error against the beam count (§5.6)
# The thesis: 589/295/147/73 points, 38/24/11/6 ms per ICP in MATLAB, 0/3/7/31 rejections.

# %%
rows = scanservo.beam_study()
beams = np.array([r["beams"] for r in rows])
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
ax1.plot(beams, [r["mean_latency_ms"] * 1e3 for r in rows], "o-")
ax1.set_xlabel("beams")
ax1.set_ylabel("mean ICP latency (µs)")
ax1.grid(alpha=0.3)
ax2.plot(beams, [r["max_pose_estimation_error_mm"] for r in rows], "o-", label="mm")
ax2.plot(beams, [r["max_pose_estimation_error_deg"] for r in rows], "s--", label="deg")
ax2.set_xlabel("beams")
ax2.set_ylabel("max pose-estimation error")
ax2.legend()
ax2.grid(alpha=0.3)
fig.tight_layout()
fig.savefig(figures / "table5_2_beams.png", dpi=110)
for r in rows:
    print(f"{r['beams']:4d} beams: {r['mean_points']:6.1f} points, {r['mean_latency_ms'] * 1e3:6.1f} µs, "
          f"{r['mean_iterations']:.2f} iterations, {r['rejections']} rejected")
