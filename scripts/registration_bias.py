#!/usr/bin/env python3
"""Whether converged registrations of one profile are biased by the scanner's noise: per
sensor pose of the thesis (`scanservo.sensor_poses`), many noisy scans of the generated
workpiece at its nominal pose, each registered from the truth to convergence (exact
correspondences, lever arms from the sensor origin); the mean of the registrations'
rotation vectors and translations against their spread over sqrt(N) (z). Unbiased, |z|
stays within about 3; the line is also cut short (the first half or third of the beams),
as the tool cuts it in `realistic` (docs/faults.md).

  pip install ./py
  python3 scripts/registration_bias.py --draws 3000
  python3 scripts/registration_bias.py --draws 3000 --iterations 1 --variant projective_point_to_plane
"""

import argparse

import numpy as np

import scanservo


def rotation_vector(r):
    angle = np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))
    if angle < 1e-12:
        return np.zeros(3)
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return axis / (2.0 * np.sin(angle)) * angle


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--draws", type=int, default=1000, help="noise draws per pose and cut")
    p.add_argument("--poses", type=int, nargs="+", default=[0, 3, 6], help="indices into sensor_poses(10)")
    p.add_argument("--sigma", type=float, default=46e-6, help="the noise's sigma along the beam (m)")
    p.add_argument("--triangles", type=int, default=60000)
    p.add_argument("--variant", default="refined_point_to_plane", help="the ICP variant (projective_point_to_plane pairs along the beams)")
    p.add_argument("--iterations", type=int, default=30, help="ICP iterations from the truth (1: the tracking's step)")
    args = p.parse_args()
    mesh = scanservo.Mesh.workpiece(args.triangles, "cube_sphere")
    target = scanservo.IcpTarget(mesh)
    scanner = scanservo.LineScanner(noise_sigma=args.sigma)
    beams = scanner.params["beams"]
    poses = scanservo.sensor_poses(10)
    print("pose cut    points | rotation mean (deg), z            | translation mean (mm), z")
    for index in args.poses:
        iso_s_o = poses[index]
        iso_o_s = np.linalg.inv(iso_s_o)
        for cut, kept in [("all", beams), ("half", beams // 2), ("third", beams // 3)]:
            rows = []
            for seed in range(1, args.draws + 1):
                points, beam = scanner.scan(mesh, iso_s_o, seed)
                points = points[beam < kept]
                in_o = points @ iso_o_s[:3, :3].T + iso_o_s[:3, 3]
                r = target.register(
                    in_o, np.eye(4), iso_o_s[:3, 3],
                    variant=args.variant, max_iterations=args.iterations, prior=0.0,
                    max_rotation=0.5,
                )
                h = r.transform
                rows.append(np.concatenate([np.degrees(rotation_vector(h[:3, :3])), h[:3, 3] * 1e3]))
            rows = np.array(rows)
            mean = rows.mean(axis=0)
            z = mean / (rows.std(axis=0) / np.sqrt(len(rows)))
            fmt = lambda v, prec: np.array2string(v, precision=prec, suppress_small=True)
            print(
                f"{index:4d} {cut:5s} {len(points):6d} | {fmt(mean[:3], 4)} {fmt(z[:3], 1)} "
                f"| {fmt(mean[3:], 4)} {fmt(z[3:], 1)}",
                flush=True,
            )


if __name__ == "__main__":
    main()
