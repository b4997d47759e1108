"""Known shapes as point clouds for the object tests (surface samples, metres, z up, ground at 0)."""
from __future__ import annotations

import numpy as np


def ground(rng, x=(-10, 10), y=(-10, 10), n=20_000, noise=0.01):
    pts = np.column_stack([rng.uniform(*x, n), rng.uniform(*y, n), rng.normal(0, noise, n)])
    return pts


def cylinder(rng, cx, cy, radius, z0, z1, n):
    a = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(z0, z1, n)
    return np.column_stack([cx + radius * np.cos(a), cy + radius * np.sin(a), z])


def box(rng, cx, cy, length, width, z0, z1, n, yaw=0.0):
    """Points on the four vertical faces and the top of an oriented box."""
    perim = 2 * (length + width)
    t = rng.uniform(0, perim, n)
    u = np.where(t < length, t - length / 2, np.where(t < length + width, length / 2,
                 np.where(t < 2 * length + width, length / 2 - (t - length - width), -length / 2)))
    v = np.where(t < length, -width / 2, np.where(t < length + width, -width / 2 + (t - length),
                 np.where(t < 2 * length + width, width / 2, width / 2 - (t - 2 * length - width))))
    z = rng.uniform(z0, z1, n)
    top = rng.random(n) < 0.2
    u[top] = rng.uniform(-length / 2, length / 2, top.sum())
    v[top] = rng.uniform(-width / 2, width / 2, top.sum())
    z[top] = z1
    c, s = np.cos(yaw), np.sin(yaw)
    return np.column_stack([cx + c * u - s * v, cy + s * u + c * v, z])


def wall(rng, x0, x1, y, height, n, thickness=0.05):
    return np.column_stack([rng.uniform(x0, x1, n), y + rng.normal(0, thickness / 2, n), rng.uniform(0.0, height, n)])


def ellipsoid(rng, cx, cy, cz, rx, ry, rz, n):
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.column_stack([cx + rx * d[:, 0], cy + ry * d[:, 1], cz + rz * d[:, 2]])


def pedestrian(rng, cx, cy, n=600, height=1.75):
    body = ellipsoid(rng, cx, cy, height * 0.55, 0.22, 0.14, height * 0.45, n)
    return body[body[:, 2] > 0.02]


def tree(rng, cx, cy, n=4000, trunk_height=2.5, crown_radius=2.0):
    trunk = cylinder(rng, cx, cy, 0.15, 0.0, trunk_height + 0.5, n // 8)
    crown = ellipsoid(rng, cx, cy, trunk_height + crown_radius, crown_radius, crown_radius, crown_radius * 0.9, n - n // 8)
    return np.vstack([trunk, crown])


def bush(rng, cx, cy, n=1200, radius=0.9, height=1.1):
    b = ellipsoid(rng, cx, cy, height / 2, radius, radius * 0.8, height / 2, n)
    return b[b[:, 2] > 0.05]


def pole(rng, cx, cy, n=500, height=6.0, radius=0.06):
    return cylinder(rng, cx, cy, radius, 0.0, height, n)


def scene(rng, parts):
    """Stack (points, class code, instance) parts over a ground plane: xyz, class, instance (ground 2 / 0)."""
    g = ground(rng)
    xyz = [g]
    cls = [np.full(len(g), 2)]
    inst = [np.zeros(len(g), np.int64)]
    for k, (pts, code) in enumerate(parts, start=1):
        xyz.append(pts)
        cls.append(np.full(len(pts), code))
        inst.append(np.full(len(pts), k))
    return np.vstack(xyz), np.concatenate(cls), np.concatenate(inst)
