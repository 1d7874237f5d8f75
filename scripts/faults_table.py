#!/usr/bin/env python3
"""Each fault of docs/faults.md alone and all together, with the thesis's estimator (preset
`estimation`, no robust weights) and the best one (`precision` with the adaptive Tukey
kernel; all together: the `realistic` preset itself). Runs the CLI two at a time and prints
the table of docs/faults.md (markdown).

  cargo build --release
  python3 scripts/faults_table.py [--cli target/release/scanservo] [--out out/faults]
"""

import argparse
import concurrent.futures
import json
import os
import subprocess

ROBUST = '[icp.robust]\nkind = "adaptive_tukey"\nfactor = 4.685\nmin = 5e-5\n'

# The realistic preset's faults (crates/sim/src/scenario.rs, `Scenario::realistic`).
OUTLIERS = "[faults.outliers]\nfraction = 0.03\nburst_probability = 0.05\n"
DROPOUTS = "[faults.dropouts]\nrate = 0.2\npartial_probability = 0.02\n"
OCCLUSION = "[faults.occlusion]\ntool = true\n"
SLIP = "[[faults.slips]]\nat = 12.0\n"
MOUNTING = "[faults.mounting]\ntranslation = [1e-5, 0.0, 0.0]\nrotation_deg = [0.0, 0.0, 0.005]\n"
TIMING = "[faults.timing]\njitter = 1e-4\n[loop]\nicp_latency_measured = true\n"
ELASTIC = (
    "[faults.elastic]\nenabled = true\ncompensation = true\n"
    "[faults.process_force]\nforce = [0.0, 0.0, -20.0]\nfrom = 0.2\nfeedforward = true\n"
)
# What realistic sets in the calibrating estimator for the elastic arm (the thesis's
# estimator has none of it).
ELASTIC_ESTIMATOR = (
    "[estimator.calibration]\ncompliance.prior = 1e-5\nkeyframes.bias_sigma_translation = 2e-5\n"
    "keyframes.bias_sigma_rotation = 3e-4\noutput.lock_on_time_constant = 0.15\n"
)

EFFECTS = [
    ("none", ""),
    ("3 % spurious points, bursts at edges in 5 % of the profiles", OUTLIERS),
    ("5 % spurious points", "[faults.outliers]\nfraction = 0.05\n"),
    ("dropouts 0.2/s of 10-200 ms, 2 % partial profiles", DROPOUTS),
    ("one 200 ms dropout at 10 s", "[faults.dropouts]\nwindows = [[10.0, 10.2]]\n"),
    ("the tool (50 mm) in the line, masked", OCCLUSION),
    ("slip 0.5 mm / 0.3 deg into the holder at 12 s", SLIP),
    (
        "slip 0.5 mm / 0.3 deg along the surface at 12 s",
        "[[faults.slips]]\nat = 12.0\ntranslation = [0.0005, 0.0, 0.0]\nrotation_deg = [0.0, 0.0, 0.3]\n",
    ),
    (
        "sensor mounting error 0.2 mm / 0.1 deg",
        "[faults.mounting]\ntranslation = [2e-4, 0.0, 0.0]\nrotation_deg = [0.0, 0.0, 0.1]\n",
    ),
    ("sensor mounting error 0.01 mm / 0.005 deg (calibrated)", MOUNTING),
    ("jitter 0.1 ms, the registrations' compute time", TIMING),
    ("elastic joints (torque-sensor compensated), 20 N process force fed forward", ELASTIC),
    ("all of the realistic preset", None),
]


def run(cli, out, name, preset, keys):
    os.makedirs(out, exist_ok=True)
    config = os.path.join(out, "scenario.toml")
    with open(config, "w") as f:
        f.write(keys)
    cmd = [cli, "run", "--preset", preset, "--config", config, "--quiet", "--no-mcap", "--out", out]
    done = subprocess.run(cmd, capture_output=True, text=True)
    try:
        with open(os.path.join(out, "summary.json")) as f:
            summary = json.load(f)
    except OSError:
        return name, preset, None, done.stderr.strip()[-200:]
    error = next((l for l in done.stderr.splitlines() if l.startswith("Error")), "run failed")
    return name, preset, summary, error if done.returncode else ""


def cell(summary, error):
    if summary is None:
        return f"failed: {error}"
    f = summary["faults"]
    text = f"{f['max_total_error_mm_outside_slips']:.3f} / {f['max_total_error_deg_outside_slips']:.3f}"
    if f["slips"]:
        text += ", slip " + ", ".join(
            "not detected"
            if s["detection_delay_s"] is None
            else f"detected in {s['detection_delay_s'] * 1e3:.0f} ms"
            + (
                f" ({s['delay_since_first_profile_s'] * 1e3:.0f} ms after the first profile since)"
                if s["first_profile_s"] - s["at_s"] > 0.005
                else ""
            )
            for s in f["slips"]
        )
    if f["losses"]:
        text += f", {len(f['losses'])} lost"
    if error:
        text += f" ({error.removeprefix('Error: ').split(' (the records')[0]})"
    return text


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cli", default="target/release/scanservo")
    p.add_argument("--out", default="out/faults")
    args = p.parse_args()
    jobs = []
    for i, (name, keys) in enumerate(EFFECTS):
        if keys is None:
            thesis = OUTLIERS + DROPOUTS + OCCLUSION + SLIP + MOUNTING + TIMING + ELASTIC
            jobs.append((name, "estimation", thesis, f"{i}-thesis"))
            jobs.append((name, "realistic", "", f"{i}-best"))
        else:
            jobs.append((name, "estimation", keys, f"{i}-thesis"))
            best = ROBUST + keys + (ELASTIC_ESTIMATOR if keys is ELASTIC else "")
            jobs.append((name, "precision", best, f"{i}-best"))
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        results = list(
            pool.map(lambda j: run(args.cli, os.path.join(args.out, j[3]), j[0], j[1], j[2]), jobs)
        )
    print("| fault | thesis's estimator (mm / deg) | calibrating, robust (mm / deg) |")
    print("|---|---|---|")
    for k in range(0, len(results), 2):
        (name, _, s1, e1), (_, _, s2, e2) = results[k], results[k + 1]
        print(f"| {name} | {cell(s1, e1)} | {cell(s2, e2)} |")


if __name__ == "__main__":
    main()
