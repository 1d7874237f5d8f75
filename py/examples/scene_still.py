"""Renders docs/img/scene.png: the generated workpiece, the scanner's laser fan and the
profile it measures, registered back to the mesh from a guess 3 mm and 1 deg off (ApPzE,
the library's defaults with up to 30 iterations).

    python py/examples/scene_still.py [OUT.png]     (default: the repository's docs/img/scene.png)
"""

import pathlib
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

import scanservo  # noqa: E402


def transform(pose, points):
    return points @ pose[:3, :3].T + pose[:3, 3]


def main(out=pathlib.Path(__file__).resolve().parents[2] / "docs/img/scene.png"):
    mesh = scanservo.Mesh.workpiece(triangles=20_000)
    pose_s_o = scanservo.sensor_poses(10)[3]
    pose_o_s = np.linalg.inv(pose_s_o)
    points_s, _ = scanservo.LineScanner().scan(mesh, pose_s_o, seed=1)
    points_o = transform(pose_o_s, points_s)

    a = np.radians(1.0)
    guess = np.eye(4)
    guess[:3, :3] = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
    guess[:3, 3] = [0.003, 0.0, 0.0]
    reg = scanservo.IcpTarget(mesh).register(points_o, guess, max_iterations=30)
    # The points are the truth, so the answer should be the identity.
    error_um = np.linalg.norm(reg.transform[:3, 3]) * 1e6
    error_deg = np.degrees(np.arccos(np.clip((np.trace(reg.transform[:3, :3]) - 1) / 2, -1, 1)))

    fig = plt.figure(figsize=(9, 6.5), dpi=110)
    ax = fig.add_subplot(projection="3d")
    ax.computed_zorder = False  # draw in the order given: the profile over the mesh
    v, f = mesh.vertices * 1e3, mesh.faces
    shade = 0.35 + 0.6 * np.clip(mesh.normals @ np.array([0.3, -0.4, 0.85]), 0, 1)
    colors = np.column_stack([0.55 * shade, 0.62 * shade, 0.72 * shade, np.ones_like(shade)])
    ax.add_collection3d(Poly3DCollection(v[f], facecolors=colors, edgecolor="none", zorder=1))
    sensor = pose_o_s[:3, 3] * 1e3
    ends = points_o[:: max(1, len(points_o) // 12)] * 1e3
    for e in [ends[0], *ends, ends[-1]]:
        ax.plot(*np.column_stack([sensor, e]), color="red", alpha=0.3, lw=0.8, zorder=2)
    ax.scatter(*(points_o * 1e3).T, s=4, color="red", depthshade=False, zorder=3, label=f"profile, {len(points_o)} points")
    ax.scatter(*sensor, s=40, color="black", marker="s", zorder=3, label="scanner S")
    ax.set_title(
        f"one profile, registered from 3 mm / 1 deg off: {reg.status} in {reg.iterations} "
        f"iterations,\n{error_um:.1f} µm / {error_deg:.4f} deg from the truth (σ = 65 µm noise)"
    )
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_xlim(-130, 130)
    ax.set_ylim(-130, 130)
    ax.set_zlim(-20, 360)
    ax.set_box_aspect((260, 260, 380))
    ax.view_init(elev=22, azim=-58)
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(out)
    print(f"written {out}: {reg.status}, {error_um:.2f} um / {error_deg:.5f} deg from the truth")


if __name__ == "__main__":
    main(*sys.argv[1:])
