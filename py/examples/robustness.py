# %% [markdown]
# # scanservo: how robust is each estimator over random scenarios?
#
# The robustness study of `docs/sweeps.md`: the thesis's estimator and ours (`precision`,
# and `precision` with the fused instead of the calibrated control) over random scenarios
# of the thesis's magnitude: each joint's model error d_y in ±2 mm and q in ±1 deg, path
# speeds from 7 to 35 mm/s, both tessellations of the workpiece at two sizes, a noise seed
# each. Every case sees the same scenarios.
#
# The table comes from `cargo run --release -- sweep examples/robustness.toml --out
# out/robustness` (1,000 scenarios, about an hour on two cores) if it is there
# (`$SCANSERVO_ROBUSTNESS` names another results.parquet); otherwise the same spec with
# `$SCANSERVO_SAMPLES` (default 8) scenarios runs here through `scanservo.sweep`. Figures
# go to `$SCANSERVO_FIGURES` (default the repository's `out/notebook`).
#
# This file is the plain-Python twin of `robustness.ipynb` (same cells); the test suite
# runs the notebook headless from its folder.

# %%
import concurrent.futures
import os
import pathlib

try:
    import tomllib  # Python 3.11+
except ImportError:
    import tomli as tomllib

import matplotlib.pyplot as plt  # headless it falls back to Agg (or set MPLBACKEND=Agg)
import numpy as np
import pandas as pd

import scanservo

# The repository: up from this file, or from the notebook's folder (Jupyter's working
# directory), to the first folder with the spec.
HERE = pathlib.Path(__file__).resolve().parent if "__file__" in globals() else pathlib.Path.cwd()
ROOT = next((p for p in [HERE, *HERE.parents] if (p / "examples/robustness.toml").exists()), None)
if ROOT is None:
    raise FileNotFoundError(f"examples/robustness.toml is in none of {HERE} and its parents: run this from the repository")
figures = pathlib.Path(os.environ.get("SCANSERVO_FIGURES", ROOT / "out/notebook"))
figures.mkdir(parents=True, exist_ok=True)
results = pathlib.Path(os.environ.get("SCANSERVO_ROBUSTNESS", ROOT / "out/robustness/results.parquet"))

# %% [markdown]
# ## The runs
# Each row is one run: its parameters (`case`, `robot.model_error_d_y[0]`, ...,
# `trajectory.speed`, the workpiece), its summary's numbers and `error` (why it stopped
# early or could not be set up, else empty). Every run releases the GIL, so a thread pool
# runs them in parallel too, sharing one copy of each workpiece (the default, a process
# pool, needs a script's work under `if __name__ == "__main__":`).

# %%
if results.exists():
    table = pd.read_parquet(results)
else:
    spec = tomllib.loads((ROOT / "examples/robustness.toml").read_text())
    spec["samples"] = int(os.environ.get("SCANSERVO_SAMPLES", "8"))
    with concurrent.futures.ThreadPoolExecutor(os.cpu_count()) as pool:
        table = scanservo.sweep(spec, executor=pool)
cases = list(dict.fromkeys(table["case"]))
print(f"{len(table)} runs, {table['sample'].nunique()} scenarios, cases: {', '.join(cases)}")

# %% [markdown]
# ## Median, 99th percentile and maximum of each run's max total error
# Over the runs that could be set up (a scenario whose course no inverse-kinematics branch
# can follow is the same failure for every case).

# %%
ok = table[table["error"].isna()]
rows = []
for case in cases:
    runs = ok[ok["case"] == case]
    for unit in ["mm", "deg"]:
        v = runs[f"max_total_error_{unit}"]
        ranked = np.sort(v.to_numpy())  # nearest rank, as the CLI's table
        rows.append({"case": case, "unit": unit, "runs": len(runs), "median": v.median(),
                     "99th percentile": ranked[int(np.ceil(0.99 * len(ranked))) - 1], "max": ranked[-1],
                     "within 0.1": (v <= 0.1).mean()})
summary = pd.DataFrame(rows)
failed = {c: int((table["error"].notna() & (table["case"] == c)).sum()) for c in cases}
print(summary.to_string(index=False, float_format=lambda x: f"{x:.4f}"))
both = {c: float(((ok["case"] == c) & (ok["max_total_error_mm"] <= 0.05) & (ok["max_total_error_deg"] <= 0.05)).sum()
                 / max((ok["case"] == c).sum(), 1)) for c in cases}
print("within 0.05 mm and 0.05 deg:", {c: f"{v:.1%}" for c, v in both.items()})
print("runs that stopped early or could not be set up:", failed)

# %% [markdown]
# ## The distributions
# The share of scenarios at or below each max total error, translation and rotation.

# %%
fig, axes = plt.subplots(1, 2, figsize=(11, 4))
for ax, unit in zip(axes, ["mm", "deg"]):
    for case in cases:
        v = np.sort(ok[ok["case"] == case][f"max_total_error_{unit}"].to_numpy())
        ax.step(v, np.arange(1, len(v) + 1) / len(v), where="post", label=case)
    ax.set_xscale("log")
    ax.set_xlabel(f"max total error ({unit})")
    ax.set_ylabel("share of scenarios")
    ax.grid(True, which="both", alpha=0.3)
axes[0].legend()
fig.tight_layout()
fig.savefig(figures / "robustness_distribution.png", dpi=120)

# %% [markdown]
# ## What the error depends on
# Each run's max total error against its path speed and its model error (the largest
# joint offset d_y): the thesis's estimator lags at speed and fails to lock on for some
# model errors; ours should not care.

# %%
d_y = ok[[f"robot.model_error_d_y[{i}]" for i in range(7)]].abs().max(axis=1) * 1e3
fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
for case in cases:
    mine = ok["case"] == case
    axes[0].scatter(ok["trajectory.speed"][mine] * 1e3, ok["max_total_error_mm"][mine], s=8, label=case)
    axes[1].scatter(d_y[mine], ok["max_total_error_mm"][mine], s=8, label=case)
axes[0].set_xlabel("path speed (mm/s)")
axes[1].set_xlabel("largest joint offset d_y (mm)")
axes[0].set_ylabel("max total error (mm)")
for ax in axes:
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
axes[0].legend()
fig.tight_layout()
fig.savefig(figures / "robustness_dependence.png", dpi=120)

# %% [markdown]
# ## The worst scenarios of our estimator
# To rerun one: `scanservo.sweep_run("examples/robustness.toml", index)` (its scenario
# follows from the spec and the index alone), or with its MCAP and plots:
# `scanservo sweep examples/robustness.toml --scenario INDEX > run.toml`, then
# `scanservo run --config run.toml`.

# %%
best = cases[1] if len(cases) > 1 else cases[0]
worst = ok[ok["case"] == best].nlargest(5, "max_total_error_mm")
print(worst[["index", "trajectory.speed", "workpiece.generator.tessellation", "max_total_error_mm",
             "max_total_error_deg", "lock_time_s"]].to_string(index=False))
