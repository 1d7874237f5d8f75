"""ICP latency through Python against the criterion bench of the same registration in Rust
(`cargo bench --bench icp_latency -- warm_1_thread/640`): the 1e5-triangle workpiece, the
640-beam profile of §3.4's sensor pose 3 with the 5 mm / 2 deg offset, warm-started from the
answer of the profile 0.35 mm earlier. Prints the median per variant.

    python py/benches/icp_latency.py
"""

import statistics
import time

import numpy as np

import scanservo


def transform(pose, pts):
    return pts @ pose[:3, :3].T + pose[:3, 3]


def main():
    mesh = scanservo.Mesh.workpiece()
    target = scanservo.IcpTarget(mesh)
    scanner = scanservo.LineScanner()
    iso_s_o = scanservo.sensor_poses(10)[3]
    a = np.radians(2.0)
    h_v = np.eye(4)
    h_v[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    h_v[2, 3] = -0.005
    warm = np.eye(4)
    warm[0, 3] = 0.00035
    inv = np.linalg.inv(iso_s_o)
    pts, _ = scanner.scan(mesh, iso_s_o)
    cold = transform(inv, transform(h_v, pts))
    earlier, _ = scanner.scan(mesh, iso_s_o @ warm)
    earlier = transform(inv, transform(h_v, earlier))
    print(f"{len(mesh.faces)} triangles, {len(cold)} points")
    for variant in ["approx_point_to_plane", "refined_point_to_plane", "exact_point_to_plane"]:
        prev = target.register(earlier, variant=variant).transform
        times = []
        for _ in range(2000 if variant != "exact_point_to_plane" else 300):
            t0 = time.perf_counter()
            r = target.register(cold, initial=prev, variant=variant)
            times.append(time.perf_counter() - t0)
        print(f"{variant:24s} warm: median {statistics.median(times) * 1e6:7.1f} us, {r.iterations} iterations ({r.status})")


if __name__ == "__main__":
    main()
