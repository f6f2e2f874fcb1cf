"""Checks of the section-8 adapters in examples/common/starvla_client.py, by hand-computed
values: AdaptiveEnsembler, Euler -> axis-angle, gripper conventions, sticky gripper, rotation."""

import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "..", "examples", "common"))
from starvla_client import (AdaptiveEnsembler, ChunkExecutor, StickyGripper, euler_to_axis_angle,  # noqa: E402
                            gripper_bridge, gripper_libero, resize_rgb, rotate180)


def rot(axis_angle):
    """Rodrigues: axis * angle -> matrix."""
    angle = np.linalg.norm(axis_angle)
    if angle < 1e-12:
        return np.eye(3)
    k = axis_angle / angle
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def euler_matrix(r, p, y):
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx  # static xyz: roll first


# Euler -> axis-angle: a pure roll is a rotation about x; random angles reproduce the matrix.
assert np.allclose(euler_to_axis_angle(0.3, 0, 0), [0.3, 0, 0])
assert np.allclose(euler_to_axis_angle(0, 0, -0.5), [0, 0, -0.5])
assert np.allclose(euler_to_axis_angle(0, 0, 0), [0, 0, 0])
rng = np.random.default_rng(0)
for _ in range(200):
    e = rng.uniform(-math.pi, math.pi, 3) * np.array([1, 0.49, 1])
    assert np.allclose(rot(euler_to_axis_angle(*e)), euler_matrix(*e), atol=1e-6), e
assert np.allclose(rot(euler_to_axis_angle(math.pi, 0, 0)), euler_matrix(math.pi, 0, 0), atol=1e-6)

# AdaptiveEnsembler: the step-t action averages every chunk's prediction for t with weights
# exp(alpha * cos(pred, newest)).
ens = AdaptiveEnsembler(pred_action_horizon=3, adaptive_ensemble_alpha=0.1)
c1 = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
c2 = np.array([[0.0, 1.0], [0.0, 2.0], [0.0, 3.0]])
assert np.allclose(ens.ensemble_action(c1), [1.0, 0.0])
out = ens.ensemble_action(c2)
preds = np.array([[2.0, 0.0], [0.0, 1.0]])  # chunk 1 at index 1, chunk 2 at index 0
w = np.exp(0.1 * np.array([0.0, 1.0]))
assert np.allclose(out, (w[:, None] * preds).sum(0) / w.sum()), out

# Gripper conventions.
assert gripper_libero(0.9) == -1.0 and gripper_libero(0.1) == 1.0
assert gripper_bridge(0.9) == 1.0 and gripper_bridge(0.2) == -1.0
sticky = StickyGripper(repeat=3)
seq = [sticky(v) for v in [1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]]
assert seq == [0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0], seq

# Images and chunks.
img = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
assert np.array_equal(rotate180(img), img[::-1, ::-1])
assert resize_rgb(np.zeros((256, 256, 3), np.uint8)).shape == (224, 224, 3)
ex = ChunkExecutor(4)
chunk = np.arange(8).reshape(8, 1)
got = [ex.step(lambda: chunk)[0] for _ in range(9)]
assert got == [0, 1, 2, 3, 0, 1, 2, 3, 0] and ex.queries == 3, got
print("adapters ok")
