"""Lump parts rigidly fixed to each other into one `RigidBody` of mechanics3d (parallel-axis theorem).

A machine's parts table (mass, CoG, inertia of each part) often lists parts that never move
relative to each other (a wheel on its axle, a counterweight on the chassis).  One `RigidBody` for
them is exact and cheaper than bodies welded by `FixedJoint`s (six stiff states each).  The body's
frame must be principal at the combined CoG, so this prints the body's parameters: mass, CoG,
principal inertias, the principal frame's start quaternion (body -> world), and the offsets of the
points you name in that frame (for `LinkPoint(rx, ry, rz)`).

    python libraries/mechanics3d/lump.py parts.json

parts.json: {"parts": [{"m": kg, "cog": [x, y, z], "J": [[..],[..],[..]]  (about the part's CoG,
world axes, kg m^2; or "J": [Jx, Jy, Jz] principal along the world axes)}, ...],
"points": {"name": [x, y, z], ...}}  (world coordinates, m).

Only numpy; no bgc import (it runs before a model exists).
"""
from __future__ import annotations

import json
import sys

import numpy as np


def combined_inertia(parts) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass (kg), CoG (m, world) and inertia tensor about the CoG (kg m^2, world axes):
    J = sum_i J_i + m_i (|d_i|^2 I - d_i d_i^T), d_i = cog_i - cog."""
    m = sum(float(p["m"]) for p in parts)
    cog = sum(float(p["m"]) * np.asarray(p["cog"], float) for p in parts) / m
    J = np.zeros((3, 3))
    for p in parts:
        Ji = np.asarray(p["J"], float)
        Ji = np.diag(Ji) if Ji.shape == (3,) else Ji
        d = np.asarray(p["cog"], float) - cog
        J += Ji + float(p["m"]) * (d @ d * np.eye(3) - np.outer(d, d))
    return m, cog, J


def principal_frame(J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal inertias and the rotation R (columns: the principal axes in world components,
    right-handed), ordered and signed to stay as close to the world axes as possible."""
    vals, vecs = np.linalg.eigh(J)
    order, free = [], [0, 1, 2]
    for axis in range(3):                       # each world axis takes the eigenvector nearest to it
        k = max(free, key=lambda j: abs(vecs[axis, j]))
        order.append(k)
        free.remove(k)
    signs = np.sign(vecs[[0, 1, 2], order])
    R = vecs[:, order] * np.where(signs == 0, 1.0, signs)
    if np.linalg.det(R) < 0:
        R[:, 2] = -R[:, 2]
    return vals[order], R


def quaternion(R: np.ndarray) -> np.ndarray:
    """(qw, qx, qy, qz) of a rotation matrix, scalar part >= 0 (Shepperd's method)."""
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0] * 4
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.array(q)
    return q if q[0] >= 0 else -q


def lump(parts, points=None) -> dict:
    """Everything a `RigidBody` and its `LinkPoint`s need for the lumped parts."""
    m, cog, J = combined_inertia(parts)
    Jp, R = principal_frame(J)
    q = quaternion(R)
    offsets = {name: R.T @ (np.asarray(p, float) - cog) for name, p in (points or {}).items()}
    return {"m": m, "cog": cog, "J": J, "principal": Jp, "R": R, "q": q, "offsets": offsets}


def bg_text(result: dict) -> str:
    """The modifiers to paste into the model."""
    m, c, Jp, q = result["m"], result["cog"], result["principal"], result["q"]
    body = (f"RigidBody body(m = {m:.12g}, Jx = {Jp[0]:.12g}, Jy = {Jp[1]:.12g}, Jz = {Jp[2]:.12g}, "
            f"x0 = {c[0]:.12g}, y0 = {c[1]:.12g}, z0 = {c[2]:.12g}, "
            f"qw0 = {q[0]:.12g}, qx0 = {q[1]:.12g}, qy0 = {q[2]:.12g}, qz0 = {q[3]:.12g});")
    lines = [body]
    for name, r in result["offsets"].items():
        lines.append(f"LinkPoint {name}(rx = {r[0]:.12g}, ry = {r[1]:.12g}, rz = {r[2]:.12g}, "
                     "qw = body.qw, qx = body.qx, qy = body.qy, qz = body.qz, x = body.x, y = body.y, z = body.z);")
    return "\n".join(lines)


def main(argv) -> int:
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[0] + "\nusage: python lump.py parts.json", file=sys.stderr)
        return 1
    spec = json.loads(open(argv[1]).read())
    print(bg_text(lump(spec["parts"], spec.get("points"))))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
