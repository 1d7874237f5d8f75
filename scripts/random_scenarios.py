#!/usr/bin/env python3
"""Random closed-loop scenarios for the estimator (docs/estimation.md): per seed, each
joint's model error d_y uniform in +-2 mm and q in +-1 deg, the path speed uniform in
7-35 mm/s, the workpiece drawn from the cube-sphere and geodesic tessellations and an STL
file, the noise seed = seed. Runs the CLI two at a time, prints a line per run, the
distribution, and for each run beyond 0.1 mm / 0.1 deg when its largest error was and what
was going on (a dropout, a slip's aftermath, the course's start).

  cargo build --release && cargo run --release --example workpiece -- out/wp60k.stl 60000
  python3 scripts/random_scenarios.py 300 350 --preset precision --stl out/wp60k.stl
  python3 scripts/random_scenarios.py 2000 2034 --preset realistic --stl out/wp60k.stl --wide
  python3 scripts/random_scenarios.py 1300 1320 --preset precision --stl out/wp60k.stl --robot examples/ur10.toml
  python3 scripts/random_scenarios.py 1300 1320 --preset realistic --stl out/wp60k.stl --robot examples/ur10_realistic.toml
"""

import argparse
import concurrent.futures
import json
import os
import random
import statistics
import subprocess
import tomllib


def scenario(seed, stl, extra="", robot=None, wide=False):
    """The scenario of `seed`; `robot`: the keys of another arm's [robot] table (its
    model errors set how many joints draw one; the iiwa's seven without it); `wide`: model
    errors up to +-3 mm and +-1.5 deg per joint, speeds 7-40 mm/s (beyond Table 5.1's)."""
    robot = dict(robot or {})
    joints = len(robot.pop("model_error_d_y", [0.0] * 7))
    robot.pop("model_error_q_deg", None)
    r = random.Random(seed)
    (mm, deg, fastest) = (3e-3, 1.5, 0.040) if wide else (2e-3, 1.0, 0.035)
    d_y = [r.uniform(-mm, mm) for _ in range(joints)]
    q_deg = [r.uniform(-deg, deg) for _ in range(joints)]
    speed = r.uniform(0.007, fastest)
    workpiece = r.choice(["cube_sphere", "geodesic", "stl"])
    arm = "".join(f"{key} = {json.dumps(value)}\n" for key, value in robot.items())
    text = (
        f"seed = {seed}\n[robot]\n{arm}model_error_d_y = {d_y}\nmodel_error_q_deg = {q_deg}\n"
        f"[trajectory]\nspeed = {speed}\n"
    )
    if workpiece == "stl":
        text += f"[workpiece]\nfile = {json.dumps(os.path.abspath(stl))}\n"
    else:
        text += f'[workpiece.generator]\ntessellation = "{workpiece}"\n'
    return text + extra, speed, workpiece


def run(args, seed):
    text, speed, workpiece = scenario(seed, args.stl, args.extra, args.robot, args.wide)
    out = os.path.join(args.out, str(seed))
    os.makedirs(out, exist_ok=True)
    config = os.path.join(out, "scenario.toml")
    with open(config, "w") as f:
        f.write(text)
    cmd = [args.cli, "run", "--preset", args.preset, "--config", config, "--quiet", "--no-mcap", "--out", out]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout)
    except subprocess.TimeoutExpired:
        return seed, speed, workpiece, None, f"timed out after {args.timeout} s"
    if done.returncode != 0:
        return seed, speed, workpiece, None, done.stderr.strip()[-200:]
    with open(os.path.join(out, "summary.json")) as f:
        return seed, speed, workpiece, json.load(f), ""


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("first", type=int)
    p.add_argument("end", type=int, help="seeds first..end-1")
    p.add_argument("--preset", default="precision")
    p.add_argument("--stl", required=True, help="the STL workpiece (mm)")
    p.add_argument("--cli", default="target/release/scanservo")
    p.add_argument("--out", default="out/random")
    p.add_argument("--t-init", type=float, default=1.0, help="T_init of the preset (s)")
    p.add_argument("--keys", help="a TOML file of keys added to every scenario (sections other than robot, trajectory, workpiece)")
    p.add_argument("--wide", action="store_true", help="model errors up to +-3 mm / +-1.5 deg per joint, speeds up to 40 mm/s")
    p.add_argument("--timeout", type=float, default=None, help="wall-clock limit of a run (s)")
    p.add_argument("--robot", help="a TOML file whose [robot] table is another arm's (e.g. examples/ur10.toml; "
                   "the model errors are drawn for as many joints as it gives); its other tables join every scenario")
    args = p.parse_args()
    args.extra = ""
    if args.keys:
        with open(args.keys) as f:
            args.extra = "\n" + f.read()
    if args.robot:
        try:
            with open(args.robot, "rb") as f:
                arm = tomllib.load(f)
        except (OSError, tomllib.TOMLDecodeError) as e:
            p.error(f"--robot {args.robot}: {e}")
        args.robot = arm.pop("robot", None) or p.error(f"--robot {args.robot}: no [robot] table")
        # The arm's other tables (its elastic joints) join every scenario.
        args.extra = "\n" + tables(arm) + args.extra
    locked = []
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        for seed, speed, workpiece, s, err in pool.map(lambda k: run(args, k), range(args.first, args.end)):
            if s is None:
                print(f"{seed:4d} failed: {err}", flush=True)
                continue
            lock = s["lock_time_s"]
            # With slips scheduled (`realistic`), the total error outside 0.3 s after each.
            f = s.get("faults") or {}
            s["total_mm"] = f.get("max_total_error_mm_outside_slips", s["max_total_error_mm"])
            s["total_deg"] = f.get("max_total_error_deg_outside_slips", s["max_total_error_deg"])
            slips = " outside slips" if f.get("slips") else ""
            print(
                f"{seed:4d} {speed * 1e3:5.1f} mm/s {workpiece:11s} lock {lock}  "
                f"estimation {s['max_pose_estimation_error_mm']:.4f} mm {s['max_pose_estimation_error_deg']:.4f} deg  "
                f"total {s['total_mm']:.4f} mm {s['total_deg']:.4f} deg{slips}",
                flush=True,
            )
            if lock is not None and lock < args.t_init:
                locked.append(s)
    print(f"locked on before T_init: {len(locked)} of {args.end - args.first}")
    for what in ["max_pose_estimation_error", "total"]:
        for unit in ["mm", "deg"]:
            v = sorted(s[f"{what}_{unit}"] for s in locked)
            if v:
                print(f"{what} ({unit}): median {statistics.median(v):.4f}, "
                      f"90th percentile {v[int(0.9 * len(v))]:.4f}, worst {v[-1]:.4f}")
    within = sum(1 for s in locked if s["total_mm"] <= 0.1 and s["total_deg"] <= 0.1)
    print(f"total within 0.1 mm / 0.1 deg: {within} of {len(locked)}")
    misses = [s for s in locked if s["total_mm"] > 0.1 or s["total_deg"] > 0.1]
    if misses:
        print("the misses, where their largest error outside the slips was:")
    for s in misses:
        out = os.path.join(args.out, str(s["seed"]))
        print(f"{s['seed']:4d} total {s['total_mm']:.3f} mm {s['total_deg']:.3f} deg  {where(out, s, args.t_init)}")


def tables(value, name=""):
    """TOML text of parsed TOML tables holding numbers, strings, booleans and lists of them."""
    keys = "".join(f"{k} = {json.dumps(v)}\n" for k, v in value.items() if not isinstance(v, dict))
    text = f"[{name}]\n{keys}" if name and keys else keys
    for k, v in value.items():
        if isinstance(v, dict):
            text += tables(v, f"{name}.{k}" if name else k)
    return text


def where(out, summary, t_init, limit=0.1):
    """When a run's largest total error relative to `limit` (mm or deg) outside 0.3 s after
    each slip happened, and what was going on: a dropout, a slip's aftermath, the course's
    start (the recording's 10 ms samples)."""
    try:
        with open(os.path.join(out, "recording.json")) as f:
            rec = json.load(f)
    except OSError:
        return "(no recording.json)"
    faults = summary.get("faults") or {}
    slips = [x["at_s"] for x in faults.get("slips", [])]
    # A dropout still on at the end has no `to_s`.
    dropouts = [(d["from_s"], d["to_s"] or float("inf")) for d in faults.get("dropouts", [])]
    worst, at = -1.0, None
    for t, mm, deg in zip(rec["time_s"], rec["total_error_mm"], rec["total_error_deg"]):
        if t < t_init or any(a <= t < a + 0.3 for a in slips):
            continue
        if max(mm, deg) / limit > worst:
            worst, at = max(mm, deg) / limit, t
    if at is None:
        return "(no sample after T_init)"
    context = [f"over the dropout {a:.2f}-{b:.2f} s" for a, b in dropouts if a <= at <= b + 0.1]
    context += [f"{at - a:.2f} s after the slip at {a:.2f} s" for a in slips if a + 0.3 <= at < a + 1.3]
    if at < t_init + 1.0:
        context.append(f"{at - t_init:.2f} s into the course")
    return f"at {at:.2f} s" + (": " + ", ".join(context) if context else "")


if __name__ == "__main__":
    main()
